"""Trajectory figures of benchmark trials: robot paths, people and group spaces at a few moments.

A stored trial row (``trials.parquet``) holds everything needed to run the episode again with
the same seed (:func:`rerun_trial`); the rerun records the robot's and the pedestrians'
positions and, at chosen steps, the planner's group spaces (``PipelinePlanner.last_shapes_``,
the shapes of the current step). :func:`trajectory_figure` draws one panel per planner (the
paper's qualitative figure).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from analysis.report.figures import colour, new_figure, to_data_uri
from planners.types import BenchmarkTrial, Observation, PlanResult

MOMENT_COLOURS: tuple[str, ...] = ("#1b9e77", "#7570b3", "#d95f02", "#e7298a")


@dataclass(frozen=True, eq=False)
class TrialRun:
    """A rerun trial: ``robot_xy`` (T+1, 2) m; ``ped_step``/``ped_id``/``ped_xy`` as in
    ``EpisodeResult``; ``shapes[step]`` the group spaces (G, V, 2) m at that step;
    ``outcome`` of the rerun and ``stored_outcome`` of the stored row."""

    planner: str
    trial: BenchmarkTrial
    robot_xy: np.ndarray
    ped_step: np.ndarray
    ped_id: np.ndarray
    ped_xy: np.ndarray
    shapes: dict[int, np.ndarray]
    outcome: str
    stored_outcome: str
    steps: int


class _ShapeRecorder:
    """A planner wrapper that keeps the planner's current group spaces at ``at`` steps."""

    def __init__(self, planner: Any, at: set[int]) -> None:
        self._planner = planner
        self.name = planner.name
        self.kinematics = planner.kinematics
        self._at = at
        self._step = 0
        self.shapes: dict[int, np.ndarray] = {}

    def reset(self, *, scene: str, goal_m: np.ndarray, dt_s: float) -> None:
        self._step = 0
        self._planner.reset(scene=scene, goal_m=goal_m, dt_s=dt_s)

    def act(self, obs: Observation) -> PlanResult:
        plan: PlanResult = self._planner.act(obs)
        shapes = getattr(self._planner, "last_shapes_", None)
        if self._step in self._at and shapes is not None and len(shapes):
            self.shapes[self._step] = np.asarray(shapes[0], float).copy()
        self._step += 1
        return plan


def trial_of(row: pd.Series) -> BenchmarkTrial:
    """The :class:`BenchmarkTrial` of a stored row (``analysis.bench.trial_fields``)."""
    return BenchmarkTrial(
        trial_id=int(row["trial_id"]), scene=str(row["scene"]), task=row["task"],
        start_m=(float(row["start_x_m"]), float(row["start_y_m"])),
        goal_m=(float(row["goal_x_m"]), float(row["goal_y_m"])),
        start_frame=int(row["start_frame"]), time_limit_steps=int(row["time_limit_steps"]),
        source=str(row["source"]),
    )


def moments(steps: int, n: int = 3) -> list[int]:
    """``n`` steps spread over an episode of ``steps`` steps (first quarter to the end)."""
    if steps <= 1:
        return [0]
    return sorted({int(round(s)) for s in np.linspace(steps * 0.2, steps - 1, n)})


def rerun_trial(row: pd.Series, *, dataset_root: str | None = None,
                n_moments: int = 3) -> TrialRun:
    """Run the stored trial ``row`` again (same planner, setting and seed), recording it."""
    from planners.registry import make_planner
    from planners.sim.datasets import load_scene
    from planners.sim.env import CrowdEnv, SimConfig
    from planners.sim.episode import run_episode

    trial = trial_of(row)
    planner = make_planner(str(row["planner"]))
    at = set(moments(int(row["steps"]), n_moments))
    rec = _ShapeRecorder(planner, at)
    traj = load_scene(trial.scene, dataset_root, seed=int(row["base_seed"]))
    env = CrowdEnv(traj, SimConfig(mode=row["mode"], perception=row["perception"],
                                   kinematics=planner.kinematics))
    res = run_episode(env, rec, trial, seed=int(row["seed"]), record=True)
    assert res.robot_xy is not None and res.ped_step is not None
    assert res.ped_id is not None and res.ped_xy is not None
    return TrialRun(str(row["planner"]), trial, res.robot_xy, res.ped_step, res.ped_id,
                    res.ped_xy, rec.shapes, res.metrics.outcome, str(row["outcome"]),
                    res.metrics.steps)


PANELS_PER_ROW = 3
"""Trajectory panels side by side (more planners wrap onto further rows)."""


def trajectory_figure(runs: Sequence[TrialRun], *, dt_s: float = 0.1) -> str:
    """One panel per run: pedestrian tracks (grey), the robot path (planner colour), and at
    each recorded moment the people (dots), their group spaces (outlines) and the robot (a
    ringed dot), coloured by moment; at most :data:`PANELS_PER_ROW` panels a row, so that
    each stays readable on a page. Returns a PNG data URI."""
    n = len(runs)
    ncols = min(n, PANELS_PER_ROW)
    nrows = -(-n // ncols)
    fig, grid = new_figure(4.2 * ncols, 4.4 * nrows, ncols=ncols, nrows=nrows, squeeze=False)
    for ax in grid.ravel()[n:]:
        ax.set_visible(False)
    axes = grid.ravel()[:n]
    pts = [r.robot_xy for r in runs] + [np.asarray([r.trial.start_m, r.trial.goal_m])
                                         for r in runs]
    pts += [r.ped_xy[np.isin(r.ped_step, list(r.shapes) or moments(r.steps))] for r in runs]
    xy_all = np.concatenate([p.reshape(-1, 2) for p in pts])
    lo, hi = xy_all.min(axis=0) - 1.5, xy_all.max(axis=0) + 1.5
    for i, (ax, run) in enumerate(zip(axes, runs, strict=True)):
        for pid in np.unique(run.ped_id):
            m = run.ped_id == pid
            ax.plot(run.ped_xy[m, 0], run.ped_xy[m, 1], color="0.82", lw=0.7, zorder=1)
        ax.plot(run.robot_xy[:, 0], run.robot_xy[:, 1], color=colour(i), lw=2.2, zorder=4,
                label="robot path")
        for j, step in enumerate(sorted(run.shapes) or moments(run.steps)):
            c = MOMENT_COLOURS[j % len(MOMENT_COLOURS)]
            people = run.ped_xy[run.ped_step == step]
            ax.scatter(people[:, 0], people[:, 1], s=14, color=c, zorder=3)
            for poly in run.shapes.get(step, np.zeros((0, 0, 2))):
                closed = np.vstack([poly, poly[:1]])
                ax.fill(closed[:, 0], closed[:, 1], color=c, alpha=0.12, zorder=2)
                ax.plot(closed[:, 0], closed[:, 1], color=c, lw=1.0, zorder=2)
            k = min(step, len(run.robot_xy) - 1)
            ax.scatter(*run.robot_xy[k], s=70, color=c, edgecolor="k", lw=1.2, zorder=5,
                       label=f"t = {step * dt_s:.1f} s")
        ax.scatter(*run.trial.start_m, marker="o", s=40, color="k", zorder=6)
        ax.scatter(*run.trial.goal_m, marker="*", s=140, color="k", zorder=6, label="goal")
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        note = "" if run.outcome == run.stored_outcome else f"; stored: {run.stored_outcome}"
        ax.set_title(f"{run.planner}: {run.outcome}{note}")
        ax.legend(loc="best", fontsize=7, framealpha=0.85)
    fig.tight_layout()
    return to_data_uri(fig, "png")
