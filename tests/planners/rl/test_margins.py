"""The training margins of issue 23 (item 4), each on a hand-made state."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from planners.errors import ConfigError
from planners.rl.env import TrainEnvConfig, VecCrowdEnv, margin_mix_config
from planners.rl.features import predict_constant_velocity
from planners.rl.reward import RewardConfig, compute_reward

MARGIN = margin_mix_config().reward


def _reward(cfg, before, after, robot, peds, vels=None):
    peds = np.asarray(peds, float).reshape(1, -1, 2)
    vels = np.zeros_like(peds) if vels is None else np.asarray(vels, float).reshape(1, -1, 2)
    traj = predict_constant_velocity(peds, vels, 5, 0.25)
    return compute_reward(np.array([before]), np.array([after]), np.array([robot], float), traj,
                          np.ones(peds.shape[:2], bool), config=cfg)


def test_training_collision_at_0_6_m() -> None:
    assert MARGIN.collision_dist_m == 0.6
    r = _reward(MARGIN, 3.0, 2.9, (0.0, 0.0), [(0.55, 0.0)])  # 0.55 m: a collision now
    assert r.collided[0] and r.reward[0] == -20.0
    r = _reward(RewardConfig(), 3.0, 2.9, (0.0, 0.0), [(0.55, 0.0)])  # not by the 0.5 m rule
    assert not r.collided[0]
    r = _reward(MARGIN, 3.0, 2.9, (0.0, 0.0), [(0.61, 0.0)])
    assert not r.collided[0]


def test_discomfort_replaces_progress_up_to_0_95_m() -> None:
    # 0.8 m from a standing person, progress 0.17 m: clearance 0.2 m inside the 0.35 m zone;
    # reward = discomfort only: -0.5 x (0.35 - 0.2) = -0.075, no +0.34 of progress
    r = _reward(MARGIN, 5.0, 4.83, (0.0, 0.0), [(0.0, 0.8)])
    assert r.reward[0] == pytest.approx(-0.075)
    assert r.progress[0] == 0.0 and r.discomfort[0] == pytest.approx(-0.075)
    # the default reward adds them (0.7 m: clearance 0.2 m < 0.25 m): 0.34 - 0.025
    d = _reward(RewardConfig(), 5.0, 4.83, (0.0, 0.0), [(0.0, 0.7)])
    assert d.reward[0] == pytest.approx(0.34 - 0.5 * (0.25 - 0.2))
    # 0.96 m: outside the zone, the progress is paid
    r = _reward(MARGIN, 5.0, 4.83, (0.0, 0.0), [(0.0, 0.96)])
    assert r.reward[0] == pytest.approx(0.34) and r.discomfort[0] == 0.0
    # at 0.94 m: inside
    r = _reward(MARGIN, 5.0, 4.83, (0.0, 0.0), [(0.0, 0.94)])
    assert r.reward[0] == pytest.approx(-0.5 * (0.35 - 0.34))


def test_predicted_collision_test_at_0_6_m() -> None:
    # a person 2 m ahead walking at the robot at 1.55 m/s: predicted positions after
    # 0.25 s ... 1.25 s are 1.6125, 1.225, 0.8375, 0.45, 0.0625 m away (step 4: 0.45 < 0.6,
    # but 0.8375 > 0.6) -> the earliest overlap is k = 4: 0.2 x -20 / 2^4 = -0.25
    far = (0.0, 0.0)
    r = _reward(MARGIN, 5.0, 5.0, far, [(2.0, 3.0)], vels=[(0.0, 0.0)])
    assert r.predicted[0] == 0.0
    r = _reward(MARGIN, 5.0, 5.0, far, [(2.0, 0.0)], vels=[(-1.55, 0.0)])
    assert r.predicted[0] == pytest.approx(0.2 * -20 / 2**4)
    # a person passing 0.55 m to the side at step 1 counts at 0.6 m but not at 0.5 m
    r = _reward(MARGIN, 5.0, 5.0, far, [(0.5, 1.2)], vels=[(-2.0, -2.6)])  # at 0.25 s: (0, 0.55)
    assert r.predicted[0] == pytest.approx(0.2 * -20 / 2)
    cfg05 = RewardConfig(predicted_weight=0.2)
    r = _reward(cfg05, 5.0, 5.0, far, [(0.5, 1.2)], vels=[(-2.0, -2.6)])
    assert r.predicted[0] != pytest.approx(0.2 * -20 / 2)


def test_time_limit_is_six_times_the_travel_time() -> None:
    cfg = margin_mix_config(TrainEnvConfig())
    assert cfg.time_limit_factor == 6.0
    env = VecCrowdEnv(TrainEnvConfig(time_limit_factor=6.0), 1, seed=0)
    env.reset()
    sc = env.scenario(0, 0)
    d = float(np.hypot(*(sc.goal_m - sc.start_m)))
    expected = math.ceil(max(10.0, 6.0 * d / sc.v_max_mps) / 0.1)
    assert env.time_limit_steps[0] == expected
    env3 = VecCrowdEnv(TrainEnvConfig(), 1, seed=0)
    env3.reset()
    assert env3.time_limit_steps[0] == math.ceil(max(10.0, 3.0 * d / sc.v_max_mps) / 0.1)


def test_people_who_just_appeared_cannot_cause_a_collision() -> None:
    peds = np.array([[[0.3, 0.0], [3.0, 0.0]]])
    traj = predict_constant_velocity(peds, np.zeros_like(peds), 5, 0.25)
    args = (np.array([5.0]), np.array([4.9]), np.zeros((1, 2)), traj, np.ones((1, 2), bool))
    hit = compute_reward(*args, config=MARGIN)
    assert hit.collided[0]
    young = compute_reward(*args, config=MARGIN, collidable=np.array([[False, True]]))
    assert not young.collided[0]
    # still inside the discomfort zone: clearance 0.3 - 0.6 = -0.3 -> -0.5 x (0.35 + 0.3)
    assert young.reward[0] == pytest.approx(-0.5 * 0.65 + young.predicted[0])


def _ttc_reward(robot_vel, ped, ped_vel, *, horizon=1.0, weight=0.5):
    cfg = RewardConfig(collision_dist_m=0.6, ttc_horizon_s=horizon, ttc_weight=weight,
                       predicted_weight=0.0, discomfort_dist_m=0.0)
    peds = np.asarray([ped], float).reshape(1, 1, 2)
    vels = np.asarray([ped_vel], float).reshape(1, 1, 2)
    traj = predict_constant_velocity(peds, vels, 5, 0.25)
    return compute_reward(np.array([5.0]), np.array([5.0]), np.zeros((1, 2)), traj,
                          np.ones((1, 1), bool), config=cfg,
                          robot_vel_mps=np.asarray([robot_vel], float), ped_vel_mps=vels)


def test_time_to_collision_penalty_by_hand() -> None:
    # head-on: gap 2.0 m centre to centre, closing at 1.75 + 1.0 m/s; contact at 0.6 m:
    # t* = (2.0 - 0.6) / 2.75 = 0.509 s -> -0.5 x (1 - 0.509 / 1.0)
    r = _ttc_reward((1.75, 0.0), (2.0, 0.0), (-1.0, 0.0))
    assert r.ttc[0] == pytest.approx(-0.5 * (1 - 1.4 / 2.75))
    assert r.reward[0] == pytest.approx(r.ttc[0])  # no progress, no other term
    # braking to 0.2 m/s: t* = 1.4 / 1.2 = 1.167 s, beyond the 1 s horizon: no penalty
    assert _ttc_reward((0.2, 0.0), (2.0, 0.0), (-1.0, 0.0)).ttc[0] == 0.0
    # a person walking away faster than the robot follows: never closer, no penalty
    assert _ttc_reward((1.0, 0.0), (1.0, 0.0), (1.5, 0.0)).ttc[0] == 0.0
    # passing 0.7 m to the side (more than 0.6 m): never a contact
    assert _ttc_reward((1.75, 0.0), (2.0, 0.7), (0.0, 0.0)).ttc[0] == 0.0
    # off by default, and it needs the velocities when on
    off = _reward(RewardConfig(), 5.0, 5.0, (0.0, 0.0), [(2.0, 0.0)], [(-1.0, 0.0)])
    assert off.ttc[0] == 0.0
    with pytest.raises(ValueError, match="velocities|robot_vel_mps"):
        _reward(RewardConfig(ttc_horizon_s=1.0, ttc_weight=0.5), 5.0, 5.0, (0.0, 0.0),
                [(2.0, 0.0)])


def test_the_training_env_passes_the_velocities_to_the_ttc_term() -> None:
    base = margin_mix_config()
    on = VecCrowdEnv(replace(base, reward=replace(base.reward, ttc_horizon_s=1.0,
                                                  ttc_weight=0.5)), 4, seed=3)
    off = VecCrowdEnv(base, 4, seed=3)
    on.reset()
    off.reset()
    full = np.tile([1.0, 0.0], (4, 1))
    diffs = []
    for _ in range(40):
        _, r_on, d_on, _ = on.step(full)
        _, r_off, d_off, _ = off.step(full)
        assert np.array_equal(d_on, d_off)  # the same episodes: the term changes no motion
        diffs.append(r_on - r_off)
    diffs = np.concatenate(diffs)
    assert (diffs <= 1e-12).all() and (diffs < -1e-6).any()


def test_a_step_away_from_the_goal_in_the_zone_still_costs() -> None:
    # 0.8 m from a standing person (clearance 0.2 m, discomfort -0.075), backing 0.17 m away
    # from the goal: with the flag the progress lost is charged, 2 x -0.17
    assert not MARGIN.zone_keeps_regress  # the preset: the run behind the measured states
    keep = replace(MARGIN, zone_keeps_regress=True)
    r = _reward(keep, 4.83, 5.0, (0.0, 0.0), [(0.0, 0.8)])
    assert r.progress[0] == pytest.approx(-0.34)
    assert r.reward[0] == pytest.approx(-0.34 - 0.075)
    # the gained progress is still replaced
    assert _reward(keep, 5.0, 4.83, (0.0, 0.0), [(0.0, 0.8)]).progress[0] == 0.0
    # without the flag: backing away in the zone is free
    assert _reward(MARGIN, 4.83, 5.0, (0.0, 0.0), [(0.0, 0.8)]).reward[0] == pytest.approx(-0.075)


def test_a_loop_through_the_zone_earns_no_progress() -> None:
    # back 1 m from the goal beside a person, then the same metre forward in the open: the
    # progress paid sums to 0 with the flag and to +2 (a reward for looping) without it
    near, far = [(0.0, 0.8)], [(0.0, 5.0)]
    steps = [(5.0 + 0.1 * i, 5.1 + 0.1 * i, near) for i in range(10)]
    steps += [(6.0 - 0.1 * i, 5.9 - 0.1 * i, far) for i in range(10)]
    for cfg, total in ((replace(MARGIN, zone_keeps_regress=True), 0.0), (MARGIN, 2.0)):
        paid = sum(_reward(cfg, b, a, (0.0, 0.0), p).progress[0] for b, a, p in steps)
        assert paid == pytest.approx(total)


def _speed_reward(robot_vel, ped, *, weight=0.2):
    cfg = replace(MARGIN, near_speed_weight=weight)
    peds = np.asarray([ped], float).reshape(1, 1, 2)
    traj = predict_constant_velocity(peds, np.zeros_like(peds), 5, 0.25)
    return compute_reward(np.array([5.0]), np.array([5.0]), np.zeros((1, 2)), traj,
                          np.ones((1, 1), bool), config=cfg,
                          robot_vel_mps=np.array([robot_vel], float))


def test_speed_near_people_costs_in_the_zone_only() -> None:
    # 0.8 m from a standing person: clearance 0.2 m of the 0.35 m zone, closeness 1 - 0.2/0.35;
    # at 1.75 m/s: -0.2 x 1.75 x (3/7) = -0.15
    r = _speed_reward((1.75, 0.0), (0.0, 0.8))
    assert r.near_speed[0] == pytest.approx(-0.2 * 1.75 * (1 - 0.2 / 0.35))
    assert r.reward[0] == pytest.approx(r.near_speed[0] + r.discomfort[0])  # nothing else
    # braking to 0.5 m/s lifts it in proportion; standing costs nothing; any direction counts
    assert _speed_reward((0.0, 0.5), (0.0, 0.8)).near_speed[0] == pytest.approx(
        r.near_speed[0] * 0.5 / 1.75)
    assert _speed_reward((0.0, 0.0), (0.0, 0.8)).near_speed[0] == 0.0
    # outside the zone (0.96 m): nothing; off by default
    assert _speed_reward((1.75, 0.0), (0.0, 0.96)).near_speed[0] == 0.0
    assert _reward(MARGIN, 5.0, 5.0, (0.0, 0.0), [(0.0, 0.8)]).near_speed[0] == 0.0
    with pytest.raises(ConfigError, match="near_speed_weight"):
        RewardConfig(near_speed_weight=-1.0)
    with pytest.raises(ConfigError, match="robot_vel_mps"):
        _reward(replace(MARGIN, near_speed_weight=0.2), 5.0, 5.0, (0.0, 0.0), [(0.0, 0.8)])
