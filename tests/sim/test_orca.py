"""ORCA pedestrians: avoidance, appearance, departure, preferred velocity."""

from __future__ import annotations

import numpy as np
import pytest

from planners.errors import ConfigError
from planners.sim.orca import OrcaConfig, OrcaCrowd, PedestrianTracks
from tests.factories import line, make_traj


def test_tracks_summary():
    traj = make_traj({7: (3, line((0, 0), (3, 4), 51)), 2: (0, line((1, 1), (1, 1), 5))})
    t = PedestrianTracks.from_trajectories(traj)
    np.testing.assert_array_equal(t.ped_id, [2, 7])
    np.testing.assert_array_equal(t.first_frame, [0, 3])
    np.testing.assert_array_equal(t.last_frame, [4, 53])
    np.testing.assert_allclose(t.goal_m, [[1, 1], [3, 4]])
    # 5 m in 50 steps of 0.1 s = 1 m/s
    assert t.mean_speed_mps == pytest.approx([0.0, 1.0])


def test_preferred_velocity_towards_goal_at_mean_speed():
    traj = make_traj({1: (0, line((0, 0), (0, 6), 41))})  # 6 m in 4 s: 1.5 m/s, +y
    crowd = OrcaCrowd(traj, OrcaConfig())
    crowd.reset(0)
    np.testing.assert_allclose(crowd.preferred_velocity(), [[0.0, 1.5]], atol=1e-12)
    crowd.pos_m = np.array([[0.0, 5.95]])  # 5 cm short of the goal: slows to 0.05 / 0.1
    np.testing.assert_allclose(crowd.preferred_velocity(), [[0.0, 0.5]], atol=1e-9)


def test_preferred_velocity_at_the_robots_speed_zero_near_the_goal():
    """The paper's code: everyone prefers 1.75 m/s (the robot's top speed) towards the goal, and
    stands once within 1 m of it."""
    traj = make_traj({1: (0, line((0, 0), (0, 6), 41))})  # recorded at 1.5 m/s, +y
    crowd = OrcaCrowd(traj, OrcaConfig.paper_code())
    crowd.reset(0)
    np.testing.assert_allclose(crowd.preferred_velocity(), [[0.0, 1.75]], atol=1e-12)
    crowd.pos_m = np.array([[0.0, 5.01]])  # 0.99 m short of the goal
    np.testing.assert_allclose(crowd.preferred_velocity(), [[0.0, 0.0]], atol=1e-12)
    crowd.pos_m = np.array([[3.0, 2.0]])  # 5 m away: 1.75 m/s along (-3, 4) / 5
    np.testing.assert_allclose(crowd.preferred_velocity(), [[-1.05, 1.4]], atol=1e-12)


def test_free_agent_walks_at_the_robots_speed():
    traj = make_traj({1: (0, line((0, 0), (10, 0), 101))})  # recorded at 1 m/s
    crowd = OrcaCrowd(traj, OrcaConfig.paper_code())
    crowd.reset(0)
    for _ in range(20):
        crowd.step(None, None)
    np.testing.assert_allclose(crowd.pos_m, [[3.5, 0.0]], atol=1e-5)  # 20 x 0.175 m
    np.testing.assert_allclose(crowd.vel_mps, [[1.75, 0.0]], atol=1e-5)


def test_free_agent_walks_its_line():
    traj = make_traj({1: (0, line((0, 0), (10, 0), 101))})  # 1 m/s
    crowd = OrcaCrowd(traj, OrcaConfig())
    crowd.reset(0)
    for _ in range(20):
        crowd.step(None, None)
    np.testing.assert_allclose(crowd.pos_m, [[2.0, 0.0]], atol=1e-5)
    np.testing.assert_allclose(crowd.vel_mps, [[1.0, 0.0]], atol=1e-5)


def test_head_on_agents_keep_apart_and_pass():
    # Recorded tracks walk straight through each other; ORCA must separate them. A 2 cm lateral
    # offset breaks the exact symmetry (a perfectly symmetric head-on pair is ORCA's one
    # degenerate case, absent from real data).
    traj = make_traj({
        1: (0, line((-5, 0.01), (5, 0.01), 101)),
        2: (0, line((5, -0.01), (-5, -0.01), 101)),
    })
    cfg = OrcaConfig(hold_until_track_end=False)
    crowd = OrcaCrowd(traj, cfg)
    crowd.reset(0)
    gaps, xs = [], []
    for _ in range(120):
        crowd.step(None, None)
        if crowd.ids.size == 2:
            gaps.append(float(np.hypot(*(crowd.pos_m[0] - crowd.pos_m[1]))))
            xs.append(crowd.pos_m[:, 0].copy())
    # ORCA's guarantee is for the continuous problem; RVO2 solves it in float32 and the linear
    # program's constraints are tight to about 1e-6 m, so 1 mm of tolerance is ample.
    assert min(gaps) >= 2 * cfg.radius_m - 1e-3
    assert xs[-1][0] > 3.5 and xs[-1][1] < -3.5  # they swapped sides
    assert crowd.ids.size == 0  # and left within 1 m of their goals


def test_goal_seeking_robot_is_seen_standing():
    """The paper's code adds the robot with velocity zero (and a preferred velocity towards its
    goal, which only ORCA's discarded answer for the robot reads): the pedestrians' step depends
    on where the robot is, not on its command nor its goal; ours used the command."""
    traj = make_traj({1: (0, line((0, 0), (6, 0), 61))})  # walks +x into the robot
    robot, goal = np.array([1.2, 0.05]), np.array([-5.0, 0.05])

    def one_step(cfg: OrcaConfig, vel: tuple[float, float], goal_m: np.ndarray) -> np.ndarray:
        crowd = OrcaCrowd(traj, cfg)
        crowd.reset(0)
        crowd.step(robot, np.array(vel), goal_m)
        return crowd.pos_m.copy()

    paper, ours = OrcaConfig.paper_code(), OrcaConfig()
    a = one_step(paper, (-1.75, 0.0), goal)
    np.testing.assert_array_equal(a, one_step(paper, (1.75, 0.0), goal))
    np.testing.assert_array_equal(a, one_step(paper, (-1.75, 0.0), -goal))
    free = OrcaCrowd(traj, paper)
    free.reset(0)
    free.step(None, None)
    assert a[0, 1] < free.pos_m[0, 1] - 1e-3  # it does avoid the robot (steps to -y)
    # the same step as a robot commanded to stand, under our earlier rule's speeds
    standing = one_step(OrcaConfig(pref_speed="robot-speed", hold_until_track_end=False),
                        (0.0, 0.0), goal)
    np.testing.assert_allclose(a, standing, atol=1e-6)
    assert not np.array_equal(one_step(ours, (-1.75, 0.0), goal),
                              one_step(ours, (1.75, 0.0), goal))


def test_robot_is_a_neighbour():
    traj = make_traj({1: (0, line((0, 0), (0, 0), 200))})  # stands at the origin
    crowd = OrcaCrowd(traj, OrcaConfig())
    crowd.reset(0)
    robot = np.array([-4.0, 0.02])
    v = np.array([1.0, 0.0])
    gaps = []
    for _ in range(80):
        crowd.step(robot, v)
        robot = robot + 0.1 * v
        gaps.append(float(np.hypot(*(crowd.pos_m[0] - robot))))
    # The pedestrian steps aside: it keeps the combined radius (0.5 + 0.5 m) from the robot.
    assert min(gaps) >= 1.0 - 1e-3
    assert np.abs(crowd.pos_m[0, 1]) > 0.3


def test_appearance_and_departure():
    traj = make_traj({
        1: (0, line((0, 0), (1, 0), 11)),  # 1 m in 1 s; starts 1 m from its goal
        2: (5, line((5, 5), (8, 5), 31)),  # appears at frame 5
        3: (0, line((9, 9), (9, 9), 30)),  # stands still until frame 29
    })
    crowd = OrcaCrowd(traj, OrcaConfig())
    crowd.reset(0)
    np.testing.assert_array_equal(crowd.ids, [1, 3])
    for _ in range(5):
        crowd.step(None, None)
    np.testing.assert_array_equal(crowd.ids, [1, 2, 3])
    np.testing.assert_allclose(crowd.pos_m[1], [5, 5])
    assert crowd.first_frame.tolist() == [0, 5, 0]
    for _ in range(6):  # frame 11: ped 1 is past its last frame and at its goal
        crowd.step(None, None)
    np.testing.assert_array_equal(crowd.ids, [2, 3])
    for _ in range(19):  # frame 30: ped 3's track has ended
        crowd.step(None, None)
    np.testing.assert_array_equal(crowd.ids, [2])


def test_paper_departure_rule():
    """Leave within 1 m of the goal after a step, whatever the track; nobody leaves at the
    reset; those who leave go before the frame's newcomers come (a newcomer next to its goal
    stays one step)."""
    traj = make_traj({
        1: (0, line((0, 0), (1, 0), 11)),  # starts 1.0 m from its goal (not within)
        2: (1, line((5, 5), (5.5, 5), 11)),  # appears at frame 1, 0.5 m from its goal
        3: (0, line((9, 9), (9, 9), 30)),  # stands still until frame 29
    })
    crowd = OrcaCrowd(traj, OrcaConfig.paper_code())
    crowd.reset(0)
    np.testing.assert_array_equal(crowd.ids, [1, 3])  # 3 stands on its goal, still here
    crowd.step(None, None)  # 1 moves 0.175 m on; 3 is within 1 m: both leave; 2 comes
    np.testing.assert_array_equal(crowd.ids, [2])
    crowd.step(None, None)
    assert crowd.ids.size == 0


def test_config_validation():
    with pytest.raises(ConfigError):
        OrcaConfig(max_neighbors=0)
    with pytest.raises(ConfigError):
        OrcaConfig(time_horizon_s=0)
    with pytest.raises(ConfigError, match="pref_speed"):
        OrcaConfig(pref_speed="fast")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="robot_as"):
        OrcaConfig(robot_as="ghost")  # type: ignore[arg-type]
