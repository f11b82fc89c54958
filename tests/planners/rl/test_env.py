"""The vectorised training crowd: seeding, scenarios, motion, episode ends."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from planners.errors import ConfigError
from planners.rl.env import EVAL_STREAM, TrainEnvConfig, VecCrowdEnv
from planners.rl.scenarios import ScenarioConfig, sample_scenario
from planners.types import Outcome


def _run(env: VecCrowdEnv, steps: int, seed: int = 5):
    rng = np.random.default_rng(seed)
    obs = env.reset()
    out = [obs.humans.copy()]
    rewards, finished = [], []
    for _ in range(steps):
        obs, r, _, f = env.step(rng.uniform(-1, 1, (env.n_envs, 2)))
        out.append(obs.humans.copy())
        rewards.append(r)
        finished += f
    return np.stack(out), np.stack(rewards), finished


def test_same_seed_same_episodes_other_seed_differs():
    cfg = TrainEnvConfig()
    a = _run(VecCrowdEnv(cfg, 3, seed=7), 40)
    b = _run(VecCrowdEnv(cfg, 3, seed=7), 40)
    c = _run(VecCrowdEnv(cfg, 3, seed=8), 40)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert a[2] == b[2]
    assert not np.array_equal(a[0], c[0])


def test_evaluation_stream_differs_from_training():
    cfg = TrainEnvConfig()
    train = VecCrowdEnv(cfg, 2, seed=0).scenario(1, 3)
    held = VecCrowdEnv(cfg, 2, seed=0, stream=EVAL_STREAM).scenario(1, 3)
    assert not np.array_equal(train.ped_pos_m, held.ped_pos_m)


def test_scenarios_respect_their_ranges():
    cfg = ScenarioConfig()
    rng = np.random.default_rng(0)
    counts = []
    for _ in range(200):
        sc = sample_scenario(rng, cfg)
        p = sc.ped_pos_m
        counts.append(p.shape[0])
        assert 1 <= p.shape[0] <= 20
        d = float(np.hypot(*(sc.goal_m - sc.start_m)))
        assert 6.0 <= d <= 12.0 and 0.8 <= sc.v_max_mps <= 1.75
        assert (np.hypot(*(p - sc.start_m).T) >= cfg.start_clear_m).all()
        gaps = np.hypot(*(p[:, None] - p[None]).transpose(2, 0, 1))
        assert (gaps[~np.eye(len(p), dtype=bool)] >= 1.05).all()
        assert (sc.ped_speed_mps[sc.ped_standing] == 0).all()
    assert min(counts) <= 7 and max(counts) >= 18  # the whole 5-20 range is used


def test_holonomic_step_moves_v_max_dt_towards_the_goal():
    cfg = TrainEnvConfig(scenario=replace(ScenarioConfig(), p_unicycle=0.0))
    env = VecCrowdEnv(cfg, 4, seed=1)
    env.reset()
    before = np.hypot(*(env.goal_m - env.pos_m).T)
    env.step(np.tile([2.0, 0.0], (4, 1)))  # clipped to |a| = 1: full speed at the goal
    after = np.hypot(*(env.goal_m - env.pos_m).T)
    np.testing.assert_allclose(before - after, env.v_max_mps * 0.1, atol=1e-9)


def test_unicycle_step_respects_its_limits():
    cfg = TrainEnvConfig(scenario=replace(ScenarioConfig(), p_unicycle=1.0))
    env = VecCrowdEnv(cfg, 4, seed=2)
    env.reset()
    h0, p0 = env.heading_rad.copy(), env.pos_m.copy()
    env.step(np.tile([0.0, -1.0], (4, 1)))  # 90 deg right of the goal
    turn = (env.heading_rad - h0 + math.pi) % (2 * math.pi) - math.pi
    assert (np.abs(turn) <= cfg.omega_max_radps * cfg.dt_s + 1e-9).all()
    assert (np.hypot(*(env.pos_m - p0).T) <= env.v_max_mps * cfg.dt_s + 1e-9).all()


def test_time_out_ends_and_restarts_the_episode():
    cfg = TrainEnvConfig(scenario=replace(ScenarioConfig(), p_robot_invisible=0.0),
                         time_limit_factor=0.01, min_time_limit_s=0.5)
    env = VecCrowdEnv(cfg, 3, seed=3)
    env.reset()
    for _ in range(4):
        _, _, done, finished = env.step(np.zeros((3, 2)))
        assert not done.any() and not finished
    _, _, done, finished = env.step(np.zeros((3, 2)))
    assert done.all()
    assert [(f.env_index, f.episode, f.outcome, f.steps) for f in finished] == [
        (i, 0, Outcome.TIMEOUT, 5) for i in range(3)]
    np.testing.assert_array_equal(env.episode_counters, [1, 1, 1])
    assert (env.steps == 0).all()


def test_an_episode_records_its_path_and_straight_line():
    # 2 steps sideways, 2 back, 1 standing, then the time-out: a path of 4 x v_max x dt, and
    # the start-goal distance as the straight line (validation's path_ratio)
    cfg = TrainEnvConfig(scenario=replace(ScenarioConfig(), p_robot_invisible=0.0,
                                          p_unicycle=0.0),
                         time_limit_factor=0.01, min_time_limit_s=0.5)
    env = VecCrowdEnv(cfg, 3, seed=3)
    env.reset()
    straight = np.hypot(*(env.goal_m - env.pos_m).T)
    v = env.v_max_mps.copy()
    for a in ([0.0, 1.0], [0.0, 1.0], [0.0, -1.0], [0.0, -1.0], [0.0, 0.0]):
        _, _, _, finished = env.step(np.tile(a, (3, 1)))
    assert [f.outcome for f in finished] == [Outcome.TIMEOUT] * 3
    np.testing.assert_allclose([f.path_m for f in finished], 4 * v * cfg.dt_s, rtol=1e-12)
    np.testing.assert_allclose([f.straight_m for f in finished], straight, rtol=1e-12)
    assert (env.path_m == 0).all()  # the next episodes start at 0


def test_bad_config_is_rejected():
    with pytest.raises(ConfigError, match="n_people"):
        ScenarioConfig(n_people=(5, 2))
    with pytest.raises(ConfigError, match="n_envs"):
        VecCrowdEnv(TrainEnvConfig(), 0, seed=0)
