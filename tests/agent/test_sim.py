"""The sim robot, the field layouts, perception and the drive conversion (no HTTP; the agent's
core steps as fast as it can, ``realtime=False``)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from planners.agent.app import RunRequest, start_run_from_request
from planners.agent.backends.base import RunSetup
from planners.agent.backends.sim import SimBackend
from planners.agent.drive import holonomic_to_unicycle
from planners.agent.field import FIELD
from planners.agent.runner import Agent
from planners.agent.spool import TelemetrySpool
from planners.agent.tracking import ScanTracker
from planners.sim.lidar import simulate_scan
from planners.types import HolonomicAction, UnicycleAction
from studyapp.schedule import SCENARIO_POSITIONS


def run_offline(agent_settings, **request) -> tuple[dict, list[dict], list[dict]]:
    """One run of the core agent, spooled but never sent: (status, samples, events).

    The step deadline is lifted (a busy shared CPU is not what these tests are about; the
    deadline has its own test)."""
    settings = agent_settings(realtime=False, heartbeat_timeout_s=3600.0,
                              step_deadline_ms=10_000.0)
    spool = TelemetrySpool(settings.spool_path)
    agent = Agent(settings, SimBackend(), spool)
    body = RunRequest(telemetry_url="http://127.0.0.1:9/unused", **request)
    run_id = start_run_from_request(agent, body)
    assert agent.wait(timeout_s=300)
    batches = [json.loads(b.body) for b in spool.batches(run_id)]
    spool.close()
    assert [b["seq"] for b in batches] == list(range(len(batches)))
    samples = [s for b in batches for s in b["samples"]]
    events = [e for b in batches for e in b["events"]]
    return agent.run_status(run_id), samples, events


def test_field_positions_are_the_study_apps_names_inside_the_space() -> None:
    for scenario, names in SCENARIO_POSITIONS.items():
        assert FIELD.position_names(scenario) == names
        for start in FIELD.starts(scenario):
            assert FIELD.contains(start.centre_m) and not FIELD.contains(start.goal_m)
    assert FIELD.contains(FIELD.robot_start[:2]) and FIELD.contains(FIELD.goal_m)
    assert not FIELD.contains((10.01, 4.0)) and not FIELD.contains((5.0, math.nan))


def test_group_members_side_by_side_across_their_way() -> None:
    # "right" of cross: centre (5.0, 0.5) walking +y; member 0 on its left (-x), 0.8 m apart
    groups = FIELD.groups("cross", [2, 0, 1])
    start, members, goals = groups[0]
    assert start.name == "right"
    np.testing.assert_allclose(members, [[4.6, 0.5], [5.4, 0.5]])
    np.testing.assert_allclose(goals, [[4.6, 10.0], [5.4, 10.0]])
    assert [g[0].name for g in groups[1:]] == ["left, front", "left, back"]
    with pytest.raises(ValueError, match="permutation"):
        FIELD.groups("cross", [0, 1, 1])


def test_sim_places_people_by_start_positions_and_they_walk() -> None:
    backend = SimBackend()
    setup = RunSetup("flow", (1, 2, 0), (1.0, 4.5, 0.0), (9.0, 4.5), seed=3, dt_s=0.1)
    obs = backend.reset(setup)
    truth = obs.people_truth
    assert truth is not None and truth.n == 6
    # group 2 started "ahead (walking away)" (3.0, 4.5) +- 0.4 across, jitter <= 0.15 m
    np.testing.assert_allclose(truth.pos_m[4:], [[3.0, 4.9], [3.0, 4.1]], atol=0.15 + 1e-9)
    # group 0 "oncoming, left" at (9.5, 5.8): walking towards -x
    np.testing.assert_allclose(truth.pos_m[:2], [[9.5, 5.4], [9.5, 6.2]], atol=0.15 + 1e-9)
    for _ in range(10):
        backend.command(UnicycleAction(0.0, 0.0))
    moved = backend.observe().people_truth.pos_m - truth.pos_m
    assert np.all(moved[:4, 0] < -0.6) and np.all(moved[4:, 0] > 0.4)  # 1 s at ~1.0 / 0.6
    # the robot stood still; the scan sees the people from where it stands
    np.testing.assert_allclose(backend.pose, [1.0, 4.5, 0.0])


def test_sim_robot_limits_and_exact_arc() -> None:
    backend = SimBackend()
    backend.reset(RunSetup("cross", (0, 1, 2), (1.0, 4.5, 0.0), (9.0, 4.5), 0, 0.1))
    for _ in range(10):  # 1 s at the yaw limit (45 deg/s) and a clipped 2 m/s
        backend.command(UnicycleAction(2.0, 3.0))
    # arc of radius 0.8 / (pi/4) through 45 degrees from (1, 4.5) heading +x
    r = 0.8 / (math.pi / 4)
    th = math.pi / 4
    np.testing.assert_allclose(backend.pose, [1.0 + r * math.sin(th), 4.5 + r * (1 - math.cos(th)),
                                              th], atol=1e-9)
    with pytest.raises(ValueError, match="differential drive"):
        backend.command(HolonomicAction(0.5, 0.0))


def test_same_seed_same_run_other_seed_other_run(agent_settings) -> None:
    req = {"planner": "edge-mpc", "scenario": "cross", "start_positions": [1, 2, 0],
           "time_limit_s": 4.0, "params": {"record_scan": True}}
    a, sa, _ = run_offline(agent_settings, seed=7, **req)
    b, sb, _ = run_offline(agent_settings, seed=7, **req)
    c, sc, _ = run_offline(agent_settings, seed=8, **req)
    assert a["state"] == b["state"] == c["state"] == "timeout", (a, b, c)
    strip = [{k: v for k, v in s.items() if k != "step_ms"} for s in sa]
    assert strip == [{k: v for k, v in s.items() if k != "step_ms"} for s in sb]
    # steps at t = 0.0, 0.1, ..., 4.0: the last one sees the time limit and stops
    assert len(sa) == 41 and [s["k"] for s in sa] == list(range(41))
    assert sa[3]["scan"] is not None and len(sa[3]["scan"]) <= 180
    assert strip != [{k: v for k, v in s.items() if k != "step_ms"} for s in sc]


@pytest.mark.parametrize("scenario", ["cross", "flow"])
def test_edge_mpc_reaches_the_goal(agent_settings, scenario: str) -> None:
    status, samples, events = run_offline(
        agent_settings, planner="edge-mpc", scenario=scenario, start_positions=[0, 1, 2],
        seed=1, time_limit_s=60.0)
    assert status["state"] == "goal", (status, events)
    assert [e["kind"] for e in events] == ["start", "goal"]
    end = np.array(samples[-1]["pose"][:2])
    assert np.hypot(*(end - np.array(FIELD.goal_m))) <= 0.5
    assert samples[-1]["cmd"] == [0.0, 0.0]
    # 0.8 m/s, 45 deg/s never exceeded; the unicycle rollouts were used
    cmds = np.array([s["cmd"] for s in samples])
    assert {s["cmd_kind"] for s in samples} == {"unicycle"}
    assert np.abs(cmds[:, 0]).max() <= 0.8 + 1e-4  # samples are rounded to 0.1 mm(/s)
    assert np.abs(cmds[:, 1]).max() <= math.radians(45) + 1e-4
    # the group spaces (pentagons) and tracked people were reported
    assert any(len(s["groups"]) >= 1 for s in samples)
    assert all(len(p) == 5 for s in samples for p in s["people"])
    # length of the run: 8 m at <= 0.8 m/s is at least 10 s (minus the 0.5 m goal radius)
    assert 7.5 / 0.8 <= samples[-1]["t_s"] < 60.0
    steps = [s["step_ms"] for s in samples if s["step_ms"] is not None]
    assert len(steps) == len(samples) - 1  # the planner ran at every step but the last


def test_tracker_ids_and_velocities_from_two_walking_people() -> None:
    tracker = ScanTracker()
    people = np.array([[3.0, 1.0], [3.0, -2.0]])
    vel = np.array([[0.0, 1.0], [-1.0, 0.0]])
    robot = np.array([0.0, 0.0, 0.0])
    seen, means = [], []
    for k in range(3):
        scan, hit = simulate_scan(robot[:2], people + vel * 0.1 * k, radius_m=0.25,
                                  noise_m=0.0)
        means.append(np.array([scan[hit == i].mean(axis=0) for i in range(2)]))
        seen.append(tracker.update(scan, t_s=0.1 * k, dt_s=0.1, robot_pose=robot))
    assert seen[0].people.n == 2 and np.allclose(seen[0].people.vel_mps, 0.0)
    last = seen[-1].people
    assert list(last.ids) == list(seen[0].people.ids)  # identities kept
    order = np.argsort(-last.pos_m[:, 1])  # the upper person (index 0) first
    # person = centroid of its points; velocity = centroid difference / 0.1 s
    np.testing.assert_allclose(last.pos_m[order], means[2], atol=1e-12)
    np.testing.assert_allclose(last.vel_mps[order], (means[2] - means[1]) / 0.1, atol=1e-9)
    # which is close to the walking velocity (the visible arc turns a little)
    np.testing.assert_allclose(last.vel_mps[order], vel, atol=0.1)
    assert seen[-1].points_m.shape == seen[-1].point_vel_mps.shape


def test_holonomic_output_to_unicycle_within_limits() -> None:
    limits = {"v_max_mps": 0.8, "omega_max_radps": math.pi / 4, "dt_s": 0.1}
    # straight ahead: full (clipped) speed, no turn
    a = holonomic_to_unicycle(HolonomicAction(1.75, 0.0), 0.0, **limits)
    assert (a.v_mps, a.omega_radps) == (0.8, 0.0)
    # 0.02 rad to the left: turn by err/dt = 0.2 rad/s, drive 0.5 cos(0.02)
    a = holonomic_to_unicycle(HolonomicAction(0.5 * math.cos(0.02), 0.5 * math.sin(0.02)), 0.0,
                              **limits)
    assert a.omega_radps == pytest.approx(0.2) and a.v_mps == pytest.approx(0.5 * math.cos(0.02))
    # 60 degrees to the right: turn at the limit, drive cos(60) = half the speed
    a = holonomic_to_unicycle(HolonomicAction(0.4, -0.4 * math.sqrt(3)), 0.0, **limits)
    assert a.omega_radps == pytest.approx(-math.pi / 4) and a.v_mps == pytest.approx(0.4)
    # behind the robot: turn on the spot, no reversing
    a = holonomic_to_unicycle(HolonomicAction(-0.5, 0.01), 0.0, **limits)
    assert a.v_mps == 0.0 and a.omega_radps == pytest.approx(math.pi / 4)
    assert holonomic_to_unicycle(HolonomicAction(0.0, 0.0), 1.0, **limits) == UnicycleAction(0, 0)
