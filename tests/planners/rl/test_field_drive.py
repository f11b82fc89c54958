"""Issue 23 item 6: the field-drive training environment (differential drive 0.8 m/s, 45 deg/s)
and the policy's people seen through a camera tracker (planners.camera)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from planners.camera import FIELD_CAMERA, CameraConfig, in_view
from planners.rl.checkpoint import env_config_from_dict, env_config_to_dict
from planners.rl.env import TrainEnvConfig, VecCrowdEnv, field_drive_config


def _roll(env: VecCrowdEnv, steps: int):
    """Straight at the goal, a little noise (so episodes end: goals and collisions)."""
    rng = np.random.default_rng(11)
    obs = env.reset()
    masks, humans, rewards, finished = [obs.mask.copy()], [obs.humans.copy()], [], []
    for _ in range(steps):
        obs, r, _, f = env.step(np.array([1.0, 0.0]) + rng.normal(0, 0.2, (env.n_envs, 2)))
        masks.append(obs.mask.copy())
        humans.append(obs.humans.copy())
        rewards.append(r)
        finished += f
    return np.stack(masks), np.stack(humans), np.stack(rewards), finished


def test_field_drive_config_is_the_field_robot() -> None:
    cfg = field_drive_config()
    env = VecCrowdEnv(cfg, 4, seed=2)
    env.reset()
    assert cfg.tracker == FIELD_CAMERA
    assert env.unicycle.all() and np.allclose(env.v_max_mps, 0.8)
    assert cfg.omega_max_radps == pytest.approx(math.radians(45))


def test_the_tracker_changes_what_the_policy_sees_not_what_happens() -> None:
    """Same seed and actions: a camera that misses everyone leaves the people, the rewards and
    every episode's end (collisions included) exactly as they are; only the mask empties."""
    base = TrainEnvConfig()
    blind = replace(base, tracker=CameraConfig(p_dropout=1.0))
    m0, h0, r0, f0 = _roll(VecCrowdEnv(base, 6, seed=4), 150)
    m1, h1, r1, f1 = _roll(VecCrowdEnv(blind, 6, seed=4), 150)
    np.testing.assert_array_equal(r0, r1)
    assert f0 == f1 and any(f.outcome.value == "collision" for f in f0)
    assert m0.any() and not m1.any()


def test_a_perfect_camera_sees_what_no_tracker_sees() -> None:
    base = TrainEnvConfig()
    m0, h0, r0, _ = _roll(VecCrowdEnv(base, 2, seed=9), 30)
    m1, h1, r1, _ = _roll(VecCrowdEnv(replace(base, tracker=CameraConfig()), 2, seed=9), 30)
    np.testing.assert_array_equal(m0, m1)
    np.testing.assert_array_equal(h0, h1)


def test_the_field_camera_sees_only_ahead_and_the_same_seed_sees_the_same() -> None:
    cfg = field_drive_config()
    env = VecCrowdEnv(cfg, 8, seed=3)
    env.reset()
    pos, vel, present = env.people()
    tpos, _, seen = env.tracked()
    rel = tpos - env.pos_m[:, None, :]
    assert seen.any() and (present & ~seen).any()  # some people are out of view
    assert not (seen & ~present).any()
    assert in_view(rel, env.heading_rad, replace(FIELD_CAMERA, fov_deg=90.2))[seen].all()
    off = np.abs(tpos - pos)[seen]
    assert 0 < off.max() < 0.3  # 5 cm noise
    a = _roll(VecCrowdEnv(cfg, 3, seed=5), 40)
    b = _roll(VecCrowdEnv(cfg, 3, seed=5), 40)
    np.testing.assert_array_equal(a[1], b[1])


def test_the_camera_is_stored_with_the_checkpoints_environment() -> None:
    cfg = field_drive_config(camera=replace(FIELD_CAMERA, fov_deg=70.0))
    back = env_config_from_dict(env_config_to_dict(cfg))
    assert back == cfg and back.tracker is not None and back.tracker.fov_deg == 70.0
    assert env_config_from_dict(env_config_to_dict(TrainEnvConfig())).tracker is None
