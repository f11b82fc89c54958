"""CrowdEnv: collisions, goal, time-out, appearance grace, kinematics, determinism, LiDAR."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planners.errors import ConfigError, CrowdNavError
from planners.sim.env import CrowdEnv, SimConfig, integrate_unicycle
from planners.types import Action, BenchmarkTrial, HolonomicAction, Outcome, UnicycleAction
from tests.factories import line, make_traj

STOP = HolonomicAction(0.0, 0.0)


def trial(start=(0.0, 0.0), goal=(20.0, 0.0), start_frame=0, limit=200) -> BenchmarkTrial:
    return BenchmarkTrial(0, "test", "flow", start, goal, start_frame, limit)


def drive(env: CrowdEnv, action: Action, n: int = 10_000):
    """Step with a constant action until the episode ends; returns (steps, last info)."""
    for k in range(1, n + 1):
        _, _, term, trunc, info = env.step(action)
        if term or trunc:
            return k, info
    raise AssertionError("episode did not end")


def test_straight_robot_hits_replayed_pedestrian_at_the_right_step():
    # Pedestrian stands at x = 5.03 from frame 0; robot drives +x at 1 m/s from x = 0.
    # Distance after k steps: 5.03 - 0.1 k < 0.5 first at k = 46 (distance 0.43 m).
    env = CrowdEnv(make_traj({1: (0, line((5.03, 0), (5.03, 0), 300))}))
    env.reset(seed=0, options={"trial": trial()})
    k, info = drive(env, HolonomicAction(1.0, 0.0))
    assert k == 46
    assert info["outcome"] is Outcome.COLLISION
    assert info["min_dist_m"] == pytest.approx(0.43)
    assert info["t_s"] == pytest.approx(4.6)


def test_replay_follows_the_recording_from_start_frame():
    traj = make_traj({1: (0, line((0, 5), (10, 5), 101))})  # 0.1 m per frame
    env = CrowdEnv(traj)
    obs, _ = env.reset(options={"trial": trial(start_frame=30)})
    np.testing.assert_allclose(obs.ped_pos_m, [[3.0, 5.0]])
    np.testing.assert_allclose(obs.ped_vel_mps, [[1.0, 0.0]])
    for _ in range(4):
        obs, *_ = env.step(STOP)
    np.testing.assert_allclose(obs.ped_pos_m, [[3.4, 5.0]])
    np.testing.assert_array_equal(obs.ped_ids, [1])
    assert obs.t_s == pytest.approx(0.4)


def test_goal_detection():
    env = CrowdEnv(make_traj({1: (0, line((0, 30), (0, 30), 10))}))
    env.reset(options={"trial": trial(goal=(3.0, 0.0))})
    # 1.75 m/s (clipped from 5): 0.175 m per step; within 1.0 m of x = 3 at x >= 2.0, k = 12
    k, info = drive(env, HolonomicAction(5.0, 0.0))
    assert k == 12
    assert info["outcome"] is Outcome.SUCCESS
    assert env.robot_pos_m == pytest.approx([2.1, 0.0])


def test_timeout_at_the_limit():
    env = CrowdEnv(make_traj({1: (0, line((0, 30), (0, 30), 10))}))
    env.reset(options={"trial": trial(limit=37)})
    for _ in range(36):
        _, _, term, trunc, info = env.step(STOP)
        assert not (term or trunc)
    _, _, term, trunc, info = env.step(STOP)
    assert (term, trunc) == (False, True)
    assert info["outcome"] is Outcome.TIMEOUT
    with pytest.raises(CrowdNavError):
        env.step(STOP)


def test_recently_appeared_pedestrian_cannot_collide():
    # Pedestrian appears on top of the standing robot at frame 3 and stays until frame 30.
    traj = make_traj({1: (3, line((0.1, 0), (0.1, 0), 28)), 2: (0, line((0, 30), (0, 30), 40))})
    env = CrowdEnv(traj)
    env.reset(options={"trial": trial()})
    for k in range(1, 14):  # frames 1..13: ped 1 is 0..10 frames old at frames 3..13
        _, _, term, _, info = env.step(STOP)
        assert not term, k
        if k >= 3:
            assert math.isinf(info["min_dist_m"]) or info["min_dist_m"] > 20
            assert info["min_dist_all_m"] == pytest.approx(0.1)
    # frame 14: 11 frames after its first frame (more than 1.0 s, as the paper's code)
    _, _, term, _, info = env.step(STOP)
    assert term and info["outcome"] is Outcome.COLLISION
    assert SimConfig().grace_frames == 10


def test_grace_counts_from_first_frame_before_trial_start():
    # Appeared at frame 5, trial starts at frame 10: 0.5 s old, collides from frame 16 on.
    traj = make_traj({1: (5, line((0.2, 0), (0.2, 0), 40))})
    env = CrowdEnv(traj)
    env.reset(options={"trial": trial(start_frame=10)})
    k, info = drive(env, STOP)
    assert k == 6 and info["outcome"] is Outcome.COLLISION


def test_unicycle_integrates_arcs_exactly():
    # Quarter circle: v = 1, omega = pi/2 for 1 s -> radius 2/pi, ends at (2/pi, 2/pi), facing +y
    pos, th = np.zeros(2), 0.0
    for _ in range(10):
        pos, th = integrate_unicycle(pos, th, 1.0, math.pi / 2, 0.1)
    assert pos == pytest.approx([2 / math.pi, 2 / math.pi], abs=1e-12)
    assert th == pytest.approx(math.pi / 2)
    pos, th = integrate_unicycle(np.array([1.0, 1.0]), math.pi, 2.0, 0.0, 0.1)
    assert pos == pytest.approx([0.8, 1.0]) and th == pytest.approx(-math.pi)


def test_unicycle_env_clips_and_turns():
    cfg = SimConfig(kinematics="unicycle")
    env = CrowdEnv(make_traj({1: (0, line((0, 30), (0, 30), 10))}), cfg)
    obs, _ = env.reset(options={"trial": trial(goal=(20.0, 0.0))})
    assert obs.robot_heading_rad == pytest.approx(0.0)  # starts facing the goal
    # omega clipped to pi/4 rad/s, v to 1.75: after 10 steps, heading pi/4 along a 7/pi-radius arc
    for _ in range(10):
        obs, *_ = env.step(UnicycleAction(3.0, 10.0))
    r = 1.75 / (math.pi / 4)
    assert obs.robot_heading_rad == pytest.approx(math.pi / 4)
    expected = [r * math.sin(math.pi / 4), r * (1 - math.cos(math.pi / 4))]
    assert obs.robot_pos_m == pytest.approx(expected)
    assert obs.robot_vel_mps == pytest.approx(1.75 * np.array([1, 1]) / math.sqrt(2))
    with pytest.raises(ConfigError):
        env.step(HolonomicAction(1.0, 0.0))


def test_holonomic_speed_clipped_and_heading_follows_velocity():
    env = CrowdEnv(make_traj({1: (0, line((0, 30), (0, 30), 10))}))
    env.reset(options={"trial": trial()})
    obs, *_ = env.step(HolonomicAction(0.0, -3.0))
    assert obs.robot_vel_mps == pytest.approx([0.0, -1.75])
    assert obs.robot_pos_m == pytest.approx([0.0, -0.175])
    assert obs.robot_heading_rad == pytest.approx(-math.pi / 2)


def _crowd():
    rng = np.random.default_rng(0)
    tracks = {}
    for pid in range(12):
        p0 = rng.uniform(-4, 4, 2) + [10, 0]
        p1 = rng.uniform(-4, 4, 2) + [10, 0]
        tracks[pid] = (int(rng.integers(0, 20)), line(p0, p1, 120))
    return make_traj(tracks)


@pytest.mark.parametrize("mode", ["offline", "online"])
def test_same_seed_same_episode(mode):
    traj = _crowd()

    def run(seed):
        env = CrowdEnv(traj, SimConfig(mode=mode, perception="lidar"))
        obs, _ = env.reset(seed=seed, options={"trial": trial(start=(0, 0.3), limit=40)})
        scans = [obs.scan_m]
        for _ in range(40):
            obs, _, term, trunc, _ = env.step(HolonomicAction(1.2, 0.1))
            scans.append(obs.scan_m)
            if term or trunc:
                break
        return np.concatenate(scans), env.ped_pos_m.copy()

    a, pa = run(5)
    b, pb = run(5)
    c, _ = run(6)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(pa, pb)
    assert a.shape != c.shape or not np.array_equal(a, c)


def test_lidar_observation_shapes_and_velocities():
    traj = make_traj({
        1: (0, line((4, 0), (4, 4), 41)),  # moving +y at 1 m/s
        2: (0, line((0, -6), (-6, -6), 61)),  # moving -x at 1 m/s
    })
    env = CrowdEnv(traj, SimConfig(perception="lidar"))
    obs, _ = env.reset(seed=1, options={"trial": trial()})
    assert obs.ped_pos_m.shape == (0, 2) and obs.ped_ids.shape == (0,)
    assert obs.ped_vel_mps.shape == (0, 2)
    m = obs.scan_m.shape[0]
    assert m > 0 and obs.scan_m.shape == (m, 2) and obs.scan_vel_mps.shape == (m, 2)
    near_1 = np.hypot(*(obs.scan_m - [4, 0]).T) < 0.6
    assert near_1.any() and (~near_1).any()
    np.testing.assert_allclose(obs.scan_vel_mps[near_1], np.tile([0, 1], (near_1.sum(), 1)))
    np.testing.assert_allclose(obs.scan_vel_mps[~near_1], np.tile([-1, 0], ((~near_1).sum(), 1)))
    # Noise: every point within 0.5 + 0.05 * sqrt(2) of a centre, some off the circle.
    d = np.minimum(np.hypot(*(obs.scan_m - [4, 0]).T), np.hypot(*(obs.scan_m - [0, -6]).T))
    assert np.all(np.abs(d - 0.5) <= 0.05 * math.sqrt(2) + 1e-9)
    assert np.abs(d - 0.5).max() > 0.01


def test_online_pedestrian_avoids_the_robot_offline_does_not():
    traj = make_traj({1: (0, line((5, 0.05), (5, 0.05), 300))})
    off = CrowdEnv(traj, SimConfig(mode="offline"))
    on = CrowdEnv(traj, SimConfig(mode="online"))
    for env, expected in ((off, Outcome.COLLISION), (on, Outcome.SUCCESS)):
        env.reset(options={"trial": trial(goal=(10.0, 0.0))})
        _, info = drive(env, HolonomicAction(1.0, 0.0))
        assert info["outcome"] is expected


def test_config_and_reset_errors():
    with pytest.raises(ConfigError):
        SimConfig(mode="replay")
    with pytest.raises(ConfigError):
        SimConfig(perception="camera")
    with pytest.raises(ConfigError):
        SimConfig(dt_s=0)
    traj = make_traj({1: (0, line((5, 0), (5, 0), 3))})
    with pytest.raises(ConfigError):
        CrowdEnv(traj, SimConfig(dt_s=0.4))
    env = CrowdEnv(traj)
    with pytest.raises(ConfigError):
        env.reset()
    with pytest.raises(ConfigError):
        env.reset(options={"trial": BenchmarkTrial(0, "eth", "flow", (0, 0), (1, 1), 0, 10)})
    with pytest.raises(CrowdNavError):
        env.step(STOP)
