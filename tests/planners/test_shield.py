"""The velocity-obstacle shield: geometry on hand-computed cases, the stage on hand-made
states, the composed planner (``crowdattn-rl-shield``) and its per-trial columns."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from analysis.bench import BenchConfig, run_bench
from planners.errors import ConfigError
from planners.geometry.velocity_obstacle import (
    candidate_velocities,
    choose_velocity,
    earliest_collision,
    time_to_collision,
)
from planners.registry import StraightPlanner, get_spec, make_planner
from planners.shield import ShieldConfig, ShieldedPlanner, VelocityObstacleShield
from planners.sim.datasets import load_scene
from planners.sim.env import CrowdEnv, SimConfig
from planners.sim.episode import run_episode
from planners.types import BenchmarkTrial, HolonomicAction, Observation

V_MAX = 1.75


def _obs(ped_pos, ped_vel, *, goal=(10.0, 0.0)) -> Observation:
    pos = np.asarray(ped_pos, float).reshape(-1, 2)
    return Observation(t_s=0.0, dt_s=0.1, robot_pos_m=np.zeros(2), robot_vel_mps=np.zeros(2),
                       robot_heading_rad=0.0, goal_m=np.asarray(goal, float),
                       ped_ids=np.arange(pos.shape[0]), ped_pos_m=pos,
                       ped_vel_mps=np.asarray(ped_vel, float).reshape(-1, 2))


def _shield(**kw) -> VelocityObstacleShield:
    return VelocityObstacleShield(ShieldConfig(**kw), V_MAX)


# ----------------------------------------------------------------------------- geometry


def test_time_to_collision_hand_computed():
    # head-on along x: |(5, 0) - (1, 0) t| = 1 at t = 4
    assert time_to_collision(np.array([5.0, 0.0]), np.array([1.0, 0.0]), 1.0) == pytest.approx(4)
    # 0.6 m off the line: (5 - t)^2 + 0.36 = 1 -> t = 5 - 0.8
    assert time_to_collision(np.array([5.0, 0.6]), np.array([1.0, 0.0]), 1.0) == pytest.approx(4.2)
    # 1.2 m off the line passes; moving apart and standing still never meet
    d = np.array([[5.0, 1.2], [5.0, 0.0], [5.0, 0.0]])
    w = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 0.0]])
    assert np.isinf(time_to_collision(d, w, 1.0)).all()
    # already overlapping: closing is a collision now, backing off or standing is not
    inside = time_to_collision(np.array([0.5, 0.0]), w, 1.0)  # w = (1, 0), (-1, 0), (0, 0)
    assert inside.tolist() == [0.0, math.inf, math.inf]


def test_earliest_collision_is_the_minimum_over_people_and_inf_with_nobody():
    v = np.array([[1.0, 0.0], [0.0, 1.0]])
    peds = np.array([[5.0, 0.0], [0.0, 3.0]])
    vel = np.zeros((2, 2))
    got = earliest_collision(v, np.zeros(2), peds, vel, 1.0)
    assert got == pytest.approx([4.0, 2.0])
    assert np.isinf(earliest_collision(v, np.zeros(2), np.zeros((0, 2)), np.zeros((0, 2)), 1.0)
                    ).all()
    # a robot elsewhere: positions are relative to it
    got = earliest_collision(v, np.array([1.0, 0.0]), peds, vel, 1.0)
    assert got[0] == pytest.approx(3.0)


def test_candidates_are_zero_plus_speeds_times_headings_around_the_command():
    c = candidate_velocities(np.array([0.0, 1.0]), np.array([1.0, 0.0]), 2.0, 4, 8)
    assert c.shape == (1 + 4 * 8, 2)
    assert (c[0] == 0).all()
    assert np.hypot(*c[1:].T).max() == pytest.approx(2.0)
    assert sorted(set(np.round(np.hypot(*c[1:].T), 9))) == [0.5, 1.0, 1.5, 2.0]
    # the command's direction (+y) at every speed: braking is a candidate
    assert c[1] == pytest.approx([0.0, 0.5]) and c[1 + 8] == pytest.approx([0.0, 1.0])
    # a zero command: headings around the goal direction
    z = candidate_velocities(np.zeros(2), np.array([0.0, -1.0]), 1.0, 1, 4)
    assert z[1] == pytest.approx([0.0, -1.0])


def test_choose_closest_admissible_and_ties_go_to_progress():
    cand = np.array([[0.0, 0.0], [0.9, 0.5], [0.5, 0.9], [1.0, 1.0]])
    ttc = np.array([np.inf, np.inf, np.inf, 0.5])  # the command itself is blocked
    u = np.array([1.0, 1.0])
    # (0.9, 0.5) and (0.5, 0.9) are both 0.51 m/s away: the goal direction decides
    assert choose_velocity(u, cand, ttc, horizon_s=2.0, goal_dir=np.array([1.0, 0.0]),
                           tie_tol_mps=0.01) == 1
    assert choose_velocity(u, cand, ttc, horizon_s=2.0, goal_dir=np.array([0.0, 1.0]),
                           tie_tol_mps=0.01) == 2
    # nothing admissible: the latest collision
    late = np.array([0.1, 1.5, 0.2, 0.5])
    assert choose_velocity(u, cand, late, horizon_s=2.0, goal_dir=np.array([1.0, 0.0]),
                           tie_tol_mps=0.01) == 1


# ----------------------------------------------------------------------------- the stage


def test_head_on_person_replaces_the_command_by_one_outside_the_vo():
    sh = _shield(horizon_s=2.0, margin_m=0.1)  # combined radius 0.6 m
    obs = _obs([[4.0, 0.0]], [[-1.0, 0.0]])
    u = np.array([V_MAX, 0.0])
    d = sh.check(obs, u)
    # full speed ahead meets the person at (4 - 0.6) / 2.75 = 1.236 s < 2 s
    assert d.command_ttc_s == pytest.approx(3.4 / 2.75)
    assert d.replaced
    new_ttc = earliest_collision(d.velocity_mps[None], np.zeros(2), obs.ped_pos_m,
                                 obs.ped_vel_mps, 0.6)[0]
    assert new_ttc >= 2.0
    # closest admissible: 1.5 m/s at +-22.5 deg (0.680 m/s away) ties with 1.75 m/s at
    # +-22.5 deg (0.683 m/s away, inside the 0.02 tolerance); the tie goes to progress
    a = math.radians(22.5)
    assert d.velocity_mps[0] == pytest.approx(V_MAX * math.cos(a))
    assert abs(d.velocity_mps[1]) == pytest.approx(V_MAX * math.sin(a))


def test_nobody_near_leaves_the_command_unchanged():
    sh = _shield()
    u = np.array([V_MAX, 0.0])
    for obs in (_obs([[20.0, 20.0]], [[0.0, 0.0]]), _obs(np.zeros((0, 2)), np.zeros((0, 2)))):
        d = sh.check(obs, u)
        assert not d.replaced and (d.velocity_mps == u).all()


def test_person_walking_away_leaves_the_command_unchanged():
    sh = _shield(horizon_s=3.0)
    u = np.array([V_MAX, 0.0])
    # 2 m ahead at 2 m/s, faster than the robot: the gap only grows
    d = sh.check(_obs([[2.0, 0.0]], [[2.0, 0.0]]), u)
    assert not d.replaced and np.isinf(d.command_ttc_s)
    # the same person walking towards the robot is replaced
    assert sh.check(_obs([[2.0, 0.0]], [[-2.0, 0.0]]), u).replaced


def test_zero_is_admissible_when_every_motion_is_blocked():
    sh = _shield(horizon_s=2.0, margin_m=0.1)
    ang = 2 * np.pi * np.arange(16) / 16  # 16 people standing 0.9 m around the robot
    ring = 0.9 * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    obs = _obs(ring, np.zeros((16, 2)))
    cand = candidate_velocities(np.array([V_MAX, 0.0]), np.array([1.0, 0.0]), V_MAX, 7, 16)
    ttc = earliest_collision(cand, np.zeros(2), ring, np.zeros((16, 2)), 0.6)
    assert np.isinf(ttc[0]) and (ttc[1:] < 2.0).all()  # every motion collides within 2 s
    d = sh.check(obs, np.array([V_MAX, 0.0]))
    assert d.replaced and (d.velocity_mps == 0).all()


def test_config_is_validated():
    with pytest.raises(ConfigError, match="horizon_s"):
        ShieldConfig(horizon_s=0.0)
    with pytest.raises(ConfigError, match="n_speeds"):
        ShieldConfig(n_headings=0)
    assert ShieldConfig(margin_m=0.15).radius_m == pytest.approx(0.65)


# ----------------------------------------------------------------------------- the planner


def _shielded_straight() -> ShieldedPlanner:
    return ShieldedPlanner(name="straight-shield", policy=StraightPlanner(),
                           shield=_shield(horizon_s=2.0, margin_m=0.1))


def test_planner_counts_interventions_per_trial():
    p = _shielded_straight()
    p.reset(scene="eth", goal_m=np.array([10.0, 0.0]), dt_s=0.1)
    head_on = _obs([[4.0, 0.0]], [[-1.0, 0.0]])
    clear = _obs([[20.0, 20.0]], [[0.0, 0.0]])
    a = p.act(clear).action
    assert a == HolonomicAction(V_MAX, 0.0)  # the straight planner's command, unchanged
    assert p.act(head_on).action != HolonomicAction(V_MAX, 0.0)
    p.act(clear)
    p.act(head_on)
    assert p.episode_metrics() == {"shield_interventions": 2.0, "shield_steps": 4.0,
                                   "shield_intervention_rate": 0.5}
    p.reset(scene="eth", goal_m=np.array([10.0, 0.0]), dt_s=0.1)
    assert p.act(clear).action == a
    assert p.episode_metrics()["shield_intervention_rate"] == 0.0


def test_planner_rejects_a_unicycle_policy():
    with pytest.raises(ConfigError, match="holonomic"):
        ShieldedPlanner(name="x", policy=StraightPlanner(kinematics="unicycle"), shield=_shield())


def test_registered_variant_is_the_policy_plus_the_shield():
    spec = get_spec("crowdattn-rl-shield")
    assert spec.perceptions == ("perfect",)
    assert spec.describe()["shield"] == "velocity-obstacle"
    assert spec.describe()["controller"] == get_spec("crowdattn-rl").describe()["controller"]
    p = make_planner("crowdattn-rl-shield", shield_margin_m=0.3, shield_horizon_s=1.5)
    assert isinstance(p, ShieldedPlanner)
    assert p.policy.name == "crowdattn-rl"
    assert (p.shield.config.margin_m, p.shield.config.horizon_s) == (0.3, 1.5)
    assert p.shield.v_max_mps == 1.75
    # the committed policy, a person head-on 1.5 m ahead: what goes out is outside the VO
    p.reset(scene="eth", goal_m=np.array([10.0, 0.0]), dt_s=0.1)
    obs = _obs([[1.5, 0.0]], [[-1.2, 0.0]])
    a = p.act(obs).action
    v = np.array([[a.vx_mps, a.vy_mps]])
    ttc = earliest_collision(v, np.zeros(2), obs.ped_pos_m, obs.ped_vel_mps, 0.8)[0]
    assert ttc >= 1.5 or (p.interventions_ == 1 and np.isfinite(ttc))  # or the latest one
    with pytest.raises(TypeError):
        make_planner("crowdattn-rl-shield", shield_nope=1.0)


def test_bench_rows_carry_the_intervention_rate(tmp_path):
    """The variant's benchmark rows have the shield's columns (interventions / steps of the
    same episode); another planner's rows in the same table have none (NaN)."""
    cfg = BenchConfig(planners=("crowdattn-rl-shield", "straight"), scenes=("synthetic",),
                      trials="generated", per_scenario=1, modes=("offline",),
                      out=str(tmp_path / "b"))
    df = run_bench(cfg, progress=False).trials
    shield = df[df.planner == "crowdattn-rl-shield"]
    assert len(shield) == 2
    assert (shield.shield_steps == shield.steps).all()
    assert shield.shield_intervention_rate.to_numpy() == pytest.approx(
        (shield.shield_interventions / shield.steps).to_numpy())
    assert df[df.planner == "straight"].shield_intervention_rate.isna().all()
    stored = pd.read_parquet(cfg.out_dir / "trials.parquet")
    assert set(stored.columns) == set(df.columns)


def test_a_planner_metric_named_like_a_fixed_one_is_an_error():
    class Clashing(StraightPlanner):
        def episode_metrics(self) -> dict[str, float]:
            return {"steps": 1.0}

    scene = load_scene("synthetic", None, seed=0)
    env = CrowdEnv(scene, SimConfig(mode="offline"))
    trial = BenchmarkTrial(0, "synthetic", "flow", (0.0, 0.0), (3.0, 0.0), 0, 40)
    with pytest.raises(ConfigError, match="steps"):
        run_episode(env, Clashing(), trial)
