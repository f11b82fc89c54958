"""Which people a tracked planner sees: the sim's truth when asked, else an external tracker's
(the ROS 2 people topic), else the scan clusters' centroids."""

import numpy as np

from planners.agent.backends.base import People, RobotObservation
from planners.agent.planning import build_observation, resolve_planner
from planners.agent.settings import AgentSettings
from planners.agent.tracking import TrackedScan


def _people(x: float, pid: int) -> People:
    return People(np.array([pid], dtype=np.int64), np.array([[x, 1.0]]), np.array([[0.5, 0.0]]))


def _obs(tracker: People | None, truth: People | None) -> RobotObservation:
    return RobotObservation(t_s=0.0, pose=np.array([0.0, 0.0, 0.0]), vel_mps=np.zeros(2),
                            scan_m=np.zeros((0, 2)), people_truth=truth,
                            people_tracked=tracker)


SCAN = TrackedScan(np.zeros((0, 2)), np.zeros((0, 2)), _people(3.0, 7))


def _ped_x(params: dict[str, bool], obs: RobotObservation,
           robot: str = "ros2") -> tuple[float, int]:
    onboard, _ = resolve_planner("ped-linear", perception="tracked", params=params,
                                 settings=AgentSettings(token="t"), robot=robot)
    observation, people = build_observation(onboard, obs, SCAN, goal_m=np.array([9.0, 0.0]),
                                            dt_s=0.1)
    assert observation.ped_pos_m is not None and observation.ped_ids is not None
    np.testing.assert_array_equal(observation.ped_pos_m, people.pos_m)
    return float(observation.ped_pos_m[0, 0]), int(observation.ped_ids[0])


def test_the_external_tracker_replaces_the_scan_clusters() -> None:
    assert _ped_x({}, _obs(tracker=_people(5.0, 2), truth=None)) == (5.0, 2)


def test_without_a_tracker_the_scan_clusters_are_the_people() -> None:
    assert _ped_x({}, _obs(tracker=None, truth=None)) == (3.0, 7)


def test_ground_truth_when_asked_wins_over_the_tracker() -> None:
    obs = _obs(tracker=_people(5.0, 2), truth=_people(4.0, 9))
    assert _ped_x({"ground_truth_people": True}, obs, robot="sim") == (4.0, 9)
    assert _ped_x({}, obs, robot="sim") == (5.0, 2)
