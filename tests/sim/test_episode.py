"""run_episode: metrics against hand-computed trials, timings, recording."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planners.errors import ConfigError
from planners.registry import StraightPlanner, make_planner
from planners.sim.env import CrowdEnv, SimConfig
from planners.sim.episode import TrialMetrics, run_episode
from planners.types import (
    BenchmarkTrial,
    HolonomicAction,
    Observation,
    PlanResult,
    UnicycleAction,
)
from tests.factories import line, make_traj


class FixedPlanner:
    """Constant velocity with made-up stage timings (checks the timing statistics)."""

    name = "fixed"
    kinematics = "holonomic"

    def __init__(self, v=(1.0, 0.0)):
        self.v = v
        self.calls = 0
        self.reset_args = None

    def reset(self, *, scene, goal_m, dt_s):
        self.reset_args = (scene, tuple(goal_m), dt_s)
        self.calls = 0

    def act(self, obs: Observation) -> PlanResult:
        self.calls += 1
        # step k (1-based) reports perception k ms and mpc 1 ms
        return PlanResult(
            HolonomicAction(*self.v), {"perception": self.calls * 1e-3, "mpc": 1e-3}
        )


def _trial(goal=(10.0, 0.0), limit=200, start=(0.0, 0.0)) -> BenchmarkTrial:
    return BenchmarkTrial(3, "test", "cross", start, goal, 0, limit)


def test_success_metrics_hand_computed():
    # Pedestrian stands at (5, 2): closest approach 2.0 m when the robot passes x = 5.
    traj = make_traj({1: (0, line((5, 2), (5, 2), 300))})
    planner = FixedPlanner((1.0, 0.0))
    res = run_episode(CrowdEnv(traj), planner, _trial(goal=(10.05, 0.0)), seed=0)
    m = res.metrics
    # 1 m/s, goal within 1 m once x >= 9.05 -> 91 steps
    assert (m.success, m.collision, m.timeout, m.outcome) == (True, False, False, "success")
    assert m.steps == 91 and planner.calls == 91
    assert m.nav_time_s == pytest.approx(9.1)
    assert m.path_length_m == pytest.approx(9.1)
    assert m.min_ped_dist_m == pytest.approx(2.0)
    assert planner.reset_args == ("test", (10.05, 0.0), 0.1)
    # planner time per step: k ms + 1 ms, k = 1..91
    tot = (np.arange(1, 92) + 1) * 1e-3
    assert m.planner_time_mean_s == pytest.approx(tot.mean())
    assert m.planner_time_p50_s == pytest.approx(np.percentile(tot, 50))
    assert m.planner_time_p95_s == pytest.approx(np.percentile(tot, 95))
    assert m.perception_time_mean_s == pytest.approx(46e-3)
    assert m.mpc_time_mean_s == pytest.approx(1e-3)
    assert m.grouping_time_mean_s == 0.0 and m.prediction_time_mean_s == 0.0
    # act_wall is measured around act(), not taken from the reported timings: this planner
    # returns at once (microseconds) while it reports 47 ms per step on average (half of that
    # as the bound: a wall time, which a loaded machine stretches, never to 23 ms a call)
    assert 0.0 < m.act_wall_mean_s < 0.5 * m.planner_time_mean_s
    row = m.as_row()
    assert row["trial_id"] == 3 and row["task"] == "cross"
    assert set(row) == {f.name for f in TrialMetrics.__dataclass_fields__.values()}
    assert res.robot_xy is None


def test_collision_and_timeout_outcomes():
    traj = make_traj({1: (0, line((3.05, 0), (3.05, 0), 300))})
    m = run_episode(CrowdEnv(traj), FixedPlanner((1.0, 0.0)), _trial()).metrics
    assert (m.collision, m.success, m.outcome) == (True, False, "collision")
    assert m.steps == 26  # 3.05 - 0.1 k < 0.5 at k = 26
    assert m.min_ped_dist_m == pytest.approx(0.45)

    m = run_episode(CrowdEnv(traj), FixedPlanner((0.0, 0.5)), _trial(limit=30)).metrics
    assert (m.timeout, m.outcome, m.steps) == (True, "timeout", 30)
    assert m.nav_time_s == pytest.approx(3.0)
    assert m.path_length_m == pytest.approx(1.5)
    # The pedestrian appeared at frame 0, so it counts from frame 11 on (robot at y = 0.55);
    # min_ped_dist_all_m also counts the start, 3.05 m away.
    assert m.min_ped_dist_m == pytest.approx(math.hypot(3.05, 0.55))
    assert m.min_ped_dist_all_m == pytest.approx(3.05)


def test_unicycle_path_length_is_the_arc():
    traj = make_traj({1: (0, line((0, 30), (0, 30), 300))})
    env = CrowdEnv(traj, SimConfig(kinematics="unicycle"))

    class Arc:
        name, kinematics = "arc", "unicycle"

        def reset(self, **_):
            pass

        def act(self, obs):
            return PlanResult(UnicycleAction(1.0, math.pi / 4), {"mpc": 0.0})

    m = run_episode(env, Arc(), _trial(goal=(50.0, 50.0), limit=20)).metrics
    # chords of a circle of radius 4/pi, 0.1 rad-steps of pi/40: 20 chords
    chord = 2 * (4 / math.pi) * math.sin(math.pi / 80)
    assert m.path_length_m == pytest.approx(20 * chord)
    assert m.path_length_m == pytest.approx(2.0, rel=1e-3)


def test_record_trajectories():
    traj = make_traj({1: (0, line((5, 2), (5, 2), 300)), 2: (4, line((0, 5), (5, 5), 51))})
    res = run_episode(CrowdEnv(traj), FixedPlanner((1.0, 0.0)), _trial(), record=True)
    steps = res.metrics.steps
    assert res.robot_xy.shape == (steps + 1, 2)
    np.testing.assert_allclose(res.robot_xy[0], [0, 0])
    np.testing.assert_allclose(res.robot_xy[10], [1.0, 0.0])
    # ped 1 at every step 0..steps, ped 2 at frames 4..54
    assert res.ped_step.shape == res.ped_id.shape == (res.ped_xy.shape[0],)
    assert (res.ped_id == 1).sum() == steps + 1
    np.testing.assert_array_equal(res.ped_step[res.ped_id == 2], np.arange(4, 55))


def test_min_distance_excludes_just_appeared_pedestrians():
    # Pedestrian 2 pops up 0.3 m from the robot (at x = 0.2) at frame 20 and leaves after
    # 5 frames (0.5 s).
    traj = make_traj({1: (0, line((5, 2), (5, 2), 300)), 2: (20, line((0.5, 0), (0.5, 0), 5))})
    m = run_episode(CrowdEnv(traj), FixedPlanner((0.1, 0.0)), _trial(limit=40)).metrics
    assert not m.collision
    assert m.min_ped_dist_m > 2.0
    assert m.min_ped_dist_all_m < 0.5


def test_straight_planner_on_the_synthetic_scene_all_settings():
    from planners.sim.datasets import load_scene
    from planners.sim.trials import trials_for

    traj = load_scene("synthetic")
    trial = trials_for("synthetic", "generated")[0]
    for mode in ("offline", "online"):
        for perception in ("perfect", "lidar"):
            env = CrowdEnv(traj, SimConfig(mode=mode, perception=perception))
            a = run_episode(env, make_planner("straight"), trial, seed=4).metrics
            b = run_episode(env, make_planner("straight"), trial, seed=4).metrics
            untimed = [k for k in a.as_row() if not k.endswith("time_mean_s")
                       and "p50" not in k and "p95" not in k and k != "act_wall_mean_s"]
            assert {k: a.as_row()[k] for k in untimed} == {k: b.as_row()[k] for k in untimed}
            assert a.steps >= 1 and a.outcome in ("success", "collision", "timeout")
            assert a.path_length_m <= a.steps * 0.175 + 1e-9


def test_kinematics_mismatch_is_an_error():
    traj = make_traj({1: (0, line((5, 2), (5, 2), 30))})
    env = CrowdEnv(traj, SimConfig(kinematics="unicycle"))
    with pytest.raises(ConfigError):
        run_episode(env, StraightPlanner(kinematics="holonomic"), _trial())
