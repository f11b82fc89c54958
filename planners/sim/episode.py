"""The one benchmark loop: run a planner through a trial in a :class:`CrowdEnv`.

``run_episode(env, planner, trial, seed=0)`` resets the env and the planner, then calls
``planner.act(obs)`` and ``env.step(action)`` until the episode ends, and summarises it as a
:class:`TrialMetrics` (one benchmark row, flat fields for a DataFrame).

Definitions:

- ``min_ped_dist_m``: smallest robot-pedestrian centre distance over the whole trial (the
  initial state and every step, the final one included), over the pedestrians that *can*
  collide, i.e. not those that appeared ``appear_grace_s`` (10 frames) ago or less; a
  pedestrian spawning next to the robot is excluded here just as it is from the collision check.
  ``min_ped_dist_all_m`` includes them (the paper's MinD: every pedestrian in every frame, the
  initial state included). NaN when no pedestrian was ever counted.
- ``path_length_m``: sum of the robot's step displacements.
- ``nav_time_s``: ``steps * dt_s`` (the time-out time for time-outs).
- planner time per step: the sum of the planner's reported ``timings_s`` (its perception,
  grouping, representation, prediction and MPC stages); mean, median and 95th percentile over
  the steps, and the mean of each stage (0.0 for stages a planner does not report).
  ``act_wall_mean_s`` is the wall-clock time of ``planner.act`` itself, as a check on it.
- ``planner_metrics`` (of :class:`EpisodeResult`, not of the fixed :class:`TrialMetrics`): a
  planner's own per-trial numbers (:class:`~planners.types.ReportsEpisodeMetrics`, e.g. a
  shield's ``shield_intervention_rate``), read after the last step; empty for other planners.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from planners.errors import ConfigError
from planners.sim.env import CrowdEnv
from planners.types import STAGES, BenchmarkTrial, Outcome, Planner, ReportsEpisodeMetrics

__all__ = ["EpisodeResult", "TrialMetrics", "run_episode"]


@dataclass(frozen=True)
class TrialMetrics:
    """Summary of one trial (see the module docstring for the definitions)."""

    trial_id: int
    scene: str
    task: str
    success: bool
    collision: bool
    timeout: bool
    outcome: str
    min_ped_dist_m: float
    min_ped_dist_all_m: float
    path_length_m: float
    nav_time_s: float
    steps: int
    planner_time_mean_s: float
    planner_time_p50_s: float
    planner_time_p95_s: float
    act_wall_mean_s: float
    perception_time_mean_s: float
    grouping_time_mean_s: float
    representation_time_mean_s: float
    prediction_time_mean_s: float
    mpc_time_mean_s: float

    def as_row(self) -> dict[str, Any]:
        """Plain dict (one DataFrame row)."""
        return asdict(self)


@dataclass(frozen=True, eq=False)
class EpisodeResult:
    """Metrics plus, with ``record=True``, the trajectories for plots.

    Attributes
    ----------
    metrics : the summary row.
    robot_xy : (T + 1, 2) robot positions from the start to the last step, or None.
    ped_step : (K,) int64 step index of each recorded pedestrian state, or None.
    ped_id : (K,) int64 pedestrian ids, or None.
    ped_xy : (K, 2) pedestrian positions, or None.
    planner_metrics : the planner's own per-trial numbers (module docstring); their names
        never repeat a :class:`TrialMetrics` field.
    """

    metrics: TrialMetrics
    robot_xy: np.ndarray | None = None
    ped_step: np.ndarray | None = None
    ped_id: np.ndarray | None = None
    ped_xy: np.ndarray | None = None
    planner_metrics: Mapping[str, float] = field(default_factory=dict)


def _nanmin(values: list[float]) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return min(finite) if finite else math.nan


def run_episode(
    env: CrowdEnv, planner: Planner, trial: BenchmarkTrial, *, seed: int = 0, record: bool = False
) -> EpisodeResult:
    """Run ``planner`` on ``trial`` until success, collision or time-out.

    Parameters
    ----------
    env : the simulator (its config fixes mode, perception and kinematics).
    planner : a fresh or reusable planner; ``reset`` is called here.
    trial : the trial to run.
    seed : seeds the env (LiDAR noise).
    record : keep robot and pedestrian positions per step in the result.
    """
    if planner.kinematics != env.config.kinematics:
        raise ConfigError(
            f"planner {planner.name!r} is {planner.kinematics!r}, "
            f"the simulator is {env.config.kinematics!r}"
        )
    obs, info = env.reset(seed=seed, options={"trial": trial})
    planner.reset(scene=trial.scene, goal_m=np.asarray(trial.goal_m, float), dt_s=env.config.dt_s)

    mins, mins_all = [info["min_dist_m"]], [info["min_dist_all_m"]]
    totals: list[float] = []
    walls: list[float] = []
    stage_sums = dict.fromkeys(STAGES, 0.0)
    path = 0.0
    robot = [env.robot_pos_m.copy()]
    peds: list[tuple[int, np.ndarray, np.ndarray]] = []
    if record:
        peds.append((0, env.ped_ids.copy(), env.ped_pos_m.copy()))

    done = False
    while not done:
        t0 = time.perf_counter()
        plan = planner.act(obs)
        walls.append(time.perf_counter() - t0)
        totals.append(plan.total_s)
        for k, v in plan.timings_s.items():
            if k in stage_sums:
                stage_sums[k] += float(v)
        prev = env.robot_pos_m
        obs, _, terminated, truncated, info = env.step(plan.action)
        path += float(np.hypot(*(env.robot_pos_m - prev)))
        mins.append(info["min_dist_m"])
        mins_all.append(info["min_dist_all_m"])
        if record:
            robot.append(env.robot_pos_m.copy())
            peds.append((env.steps, env.ped_ids.copy(), env.ped_pos_m.copy()))
        done = terminated or truncated

    outcome: Outcome = info["outcome"]
    steps = env.steps
    tot = np.asarray(totals)
    metrics = TrialMetrics(
        trial_id=trial.trial_id,
        scene=trial.scene,
        task=trial.task,
        success=outcome is Outcome.SUCCESS,
        collision=outcome is Outcome.COLLISION,
        timeout=outcome is Outcome.TIMEOUT,
        outcome=outcome.value,
        min_ped_dist_m=_nanmin(mins),
        min_ped_dist_all_m=_nanmin(mins_all),
        path_length_m=path,
        nav_time_s=steps * env.config.dt_s,
        steps=steps,
        planner_time_mean_s=float(tot.mean()),
        planner_time_p50_s=float(np.percentile(tot, 50)),
        planner_time_p95_s=float(np.percentile(tot, 95)),
        act_wall_mean_s=float(np.mean(walls)),
        **{f"{k}_time_mean_s": stage_sums[k] / steps for k in STAGES},
    )
    extra = _planner_metrics(planner)
    if not record:
        return EpisodeResult(metrics, planner_metrics=extra)
    counts = [ids.size for _, ids, _ in peds]
    return EpisodeResult(
        metrics,
        robot_xy=np.asarray(robot),
        ped_step=np.repeat(np.array([s for s, _, _ in peds], dtype=np.int64), counts),
        ped_id=np.concatenate([ids for _, ids, _ in peds]).astype(np.int64),
        ped_xy=np.concatenate([xy.reshape(-1, 2) for _, _, xy in peds]),
        planner_metrics=extra,
    )


def _planner_metrics(planner: Planner) -> dict[str, float]:
    """The planner's own per-trial numbers; a name of a fixed metric is a ConfigError."""
    if not isinstance(planner, ReportsEpisodeMetrics):
        return {}
    extra = dict(planner.episode_metrics())
    clash = sorted(set(extra) & set(TrialMetrics.__dataclass_fields__))
    if clash:
        raise ConfigError(f"planner {planner.name!r} reports metrics named like fixed ones: "
                          f"{', '.join(clash)}")
    return extra
