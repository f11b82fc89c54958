"""The registered crowdattn-rl planner on the committed checkpoint."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from planners.errors import DataFileError
from planners.rl.checkpoint import DEFAULT_CHECKPOINT, load_policy
from planners.rl.env import VecCrowdEnv
from planners.rl.features import action_to_world
from planners.rl.planner import CrowdAttnPlanner
from planners.rl.policy import CrowdAttnPolicy, as_tensors
from planners.rl.train import evaluate
from planners.types import STAGES, HolonomicAction, Observation, Planner, UnicycleAction


def _obs(**kw) -> Observation:
    base = dict(
        t_s=0.0, dt_s=0.1, robot_pos_m=np.zeros(2), robot_vel_mps=np.zeros(2),
        robot_heading_rad=0.0, goal_m=np.array([8.0, 0.0]),
        ped_ids=np.arange(3), ped_pos_m=np.array([[2.0, 0.3], [4.0, -1.0], [1.0, 3.0]]),
        ped_vel_mps=np.array([[-1.0, 0.0], [0.0, 1.0], [0.0, -1.2]]),
    )
    base.update(kw)
    return Observation(**base)


@pytest.fixture(scope="module")
def planner() -> CrowdAttnPlanner:
    return CrowdAttnPlanner()


def test_committed_checkpoint_is_small_and_loads():
    assert DEFAULT_CHECKPOINT.stat().st_size <= 5e6
    policy, env_config, ckpt = load_policy(DEFAULT_CHECKPOINT)
    assert ckpt["record"]["heldout"]["success"] > 0
    assert env_config.features.n_humans == 20 and policy.config.heads == 8


def test_one_step_holonomic(planner):
    assert isinstance(planner, Planner)
    planner.reset(scene="eth", goal_m=np.array([8.0, 0.0]), dt_s=0.1)
    res = planner.act(_obs())
    assert isinstance(res.action, HolonomicAction)
    assert set(res.timings_s) <= set(STAGES) and res.total_s > 0
    assert math.hypot(res.action.vx_mps, res.action.vy_mps) <= 1.75 + 1e-9
    # deterministic (mean action) and reset clears the GRU state
    planner.reset(scene="eth", goal_m=np.array([8.0, 0.0]), dt_s=0.1)
    assert planner.act(_obs()).action == res.action
    # nobody around: still an answer
    empty = planner.act(_obs(ped_ids=np.zeros(0, np.int64), ped_pos_m=np.zeros((0, 2)),
                             ped_vel_mps=np.zeros((0, 2))))
    assert math.isfinite(empty.action.vx_mps)


def test_unicycle_within_limits():
    p = CrowdAttnPlanner(kinematics="unicycle", v_max_mps=0.8, omega_max_radps=math.pi / 4)
    p.reset(scene="field", goal_m=np.array([0.0, -8.0]), dt_s=0.1)
    for heading in np.linspace(-math.pi, math.pi, 9):
        res = p.act(_obs(goal_m=np.array([0.0, -8.0]), robot_heading_rad=float(heading)))
        assert isinstance(res.action, UnicycleAction)
        assert 0.0 <= res.action.v_mps <= 0.8 + 1e-9
        assert abs(res.action.omega_radps) <= math.pi / 4 + 1e-9


def test_planner_sees_what_the_training_env_showed(planner):
    """The planner's features of an env state give the policy's mean action on the env's obs."""
    env = VecCrowdEnv(planner.env_config_, 1, seed=3)
    obs = env.reset()
    pos, vel, present = env.people()
    p = CrowdAttnPlanner(kinematics="holonomic", v_max_mps=float(env.v_max_mps[0]))
    p.reset(scene="rl", goal_m=env.goal_m[0], dt_s=0.1)
    holo = bool(not env.unicycle[0])
    if not holo:  # the state carries the kinematics flag: compare like with like
        p = CrowdAttnPlanner(kinematics="unicycle", v_max_mps=float(env.v_max_mps[0]))
    res = p.act(Observation(
        t_s=0.0, dt_s=0.1, robot_pos_m=env.pos_m[0], robot_vel_mps=env.vel_mps[0],
        robot_heading_rad=float(env.heading_rad[0]), goal_m=env.goal_m[0],
        ped_ids=np.arange(int(present[0].sum())), ped_pos_m=pos[0][present[0]],
        ped_vel_mps=vel[0][present[0]],
    ))
    with torch.inference_mode():
        mean = p.policy_(*as_tensors(obs.robot, obs.humans, obs.mask),
                         p.policy_.initial_state(1))[0].numpy()
    delta = env.goal_m - env.pos_m
    u = action_to_world(mean.astype(float), delta / np.hypot(*delta.T)[:, None], env.v_max_mps)
    if holo:
        assert (res.action.vx_mps, res.action.vy_mps) == pytest.approx(tuple(u[0]), abs=1e-5)
    else:
        assert res.action.v_mps <= np.hypot(*u[0]) + 1e-6


def test_trained_policy_beats_an_untrained_one():
    """12 fixed held-out episodes (routes of 6-8 m at 1.2-1.75 m/s, the short end of training,
    to keep the test fast): the committed policy must be far better than a random
    initialisation (which stands about until the time-out)."""
    trained, env_config, _ = load_policy(DEFAULT_CHECKPOINT)
    env_config = replace(env_config, scenario=replace(
        env_config.scenario, route_length_m=(6.0, 8.0), v_max_mps=(1.2, 1.75),
        p_robot_invisible=0.3))
    torch.manual_seed(0)
    untrained = CrowdAttnPolicy(trained.config).eval()
    good = evaluate(trained, env_config, episodes=12, n_envs=12, seed=123)
    bad = evaluate(untrained, env_config, episodes=12, n_envs=12, seed=123)
    assert good["success"] >= 0.6
    assert good["success"] >= bad["success"] + 0.5
    assert good["mean_return"] >= bad["mean_return"] + 10.0


def test_missing_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(DataFileError, match="not found"):
        CrowdAttnPlanner(checkpoint=tmp_path / "none.pt")
    bad = tmp_path / "bad.pt"
    bad.write_text("not a checkpoint")
    with pytest.raises(DataFileError, match="bad.pt"):
        CrowdAttnPlanner(checkpoint=bad)


def test_policy_runs_on_the_threads_setting_and_restores():
    before = torch.get_num_threads()
    torch.set_num_threads(2)  # a bench worker's default pool
    try:
        for setting, expected in ((1, 1), (None, 2)):
            seen: list[int] = []
            planner = CrowdAttnPlanner(num_threads=setting)
            hook = planner.policy_.register_forward_pre_hook(
                lambda module, args, seen=seen: seen.append(torch.get_num_threads()))
            try:
                planner.act(_obs())
            finally:
                hook.remove()
            assert seen == [expected] and torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)
