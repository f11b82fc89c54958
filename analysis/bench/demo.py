"""The benchmark demo (``crowdnav bench demo``): a short grid on the embedded synthetic scene.

Runs ``straight`` and whichever of ``edge-mpc``, ``group-linear``, ``ped-linear`` are
registered (or the planners given), offline and online with perfect perception, on the first
``trials`` generated trials of each task; writes ``DIR/trials.parquet``, ``DIR/summary.csv``
and ``DIR/trajectories.png`` (the crowd's tracks and each planner's robot path on the first
trial, offline). Every run starts fresh (the demo's stored rows are cleared first). Each
planner is first run for a few steps; if any of them raises, the demo stops before the grid
with a :class:`BenchJobError` naming every failing planner and its error.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.bench.config import BenchConfig
from analysis.bench.jobs import Job, job_seed, plan_jobs
from analysis.bench.runner import BenchResult, run_bench, run_job
from analysis.bench.store import ROWS_DIR
from analysis.errors import BenchJobError
from analysis.summary import write_summary
from planners.registry import PLANNERS
from planners.types import TASKS, BenchmarkTrial

DEMO_SCENE = "synthetic"
DEMO_CANDIDATES: tuple[str, ...] = ("straight", "edge-mpc", "group-linear", "ped-linear")
FIGURE_FILE = "trajectories.png"
PROBE_STEPS = 3


def demo_planners() -> tuple[str, ...]:
    """``straight`` plus those of edge-mpc, group-linear, ped-linear that are registered."""
    return tuple(
        n for n in DEMO_CANDIDATES if n in PLANNERS and "perfect" in PLANNERS[n].perceptions
    )


def demo_config(
    out: str, trials: int, workers: int, planners: Sequence[str] | None = None
) -> BenchConfig:
    """The demo's grid: ``trials`` generated trials per task of the synthetic scene."""
    return BenchConfig(
        planners=tuple(planners) if planners else demo_planners(),
        scenes=(DEMO_SCENE,),
        tasks=TASKS,
        modes=("offline", "online"),
        perceptions=("perfect",),
        trials="generated",
        per_scenario=trials,
        workers=workers,
        out=out,
    )


def plot_trial(
    trial: BenchmarkTrial, planners: Sequence[str], path: Path, *, base_seed: int = 0
) -> Path:
    """Draw the crowd and each planner's robot path on ``trial`` (offline, perfect) to ``path``.

    Pedestrian tracks (grey, a dot where each is when the robot starts) are those recorded in
    the longest of the episodes; robot paths in colour, a cross where one collided.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from planners.registry import make_planner
    from planners.sim.datasets import load_scene
    from planners.sim.env import CrowdEnv, SimConfig
    from planners.sim.episode import run_episode

    traj = load_scene(trial.scene, seed=base_seed)
    seed = job_seed(base_seed, trial.scene, trial.trial_id)
    results = {}
    for name in planners:
        planner = make_planner(name)
        env = CrowdEnv(traj, SimConfig(mode="offline", perception="perfect",
                                       kinematics=planner.kinematics))
        results[name] = run_episode(env, planner, trial, seed=seed, record=True)
    longest = max(results.values(), key=lambda r: r.metrics.steps)
    fig, ax = plt.subplots(figsize=(7, 6), dpi=120)
    step, pid, xy = longest.ped_step, longest.ped_id, longest.ped_xy
    assert step is not None and pid is not None and xy is not None  # record=True
    for p in np.unique(pid):
        m = pid == p
        ax.plot(xy[m, 0], xy[m, 1], color="0.7", lw=0.8, zorder=1)
    now = xy[step == 0]
    if len(now):
        ax.scatter(now[:, 0], now[:, 1], s=12, color="0.45", zorder=2, label="pedestrians at start")
    for i, (name, res) in enumerate(results.items()):
        colour = f"C{i}"
        outcome = res.metrics.outcome
        p = res.robot_xy
        assert p is not None
        ax.plot(p[:, 0], p[:, 1], color=colour, lw=2, zorder=3, label=f"{name} ({outcome})")
        if outcome == "collision":
            ax.scatter(p[-1, 0], p[-1, 1], marker="x", s=60, color=colour, zorder=4)
    ax.scatter(*trial.start_m, marker="o", s=50, color="k", zorder=5, label="start")
    ax.scatter(*trial.goal_m, marker="*", s=120, color="k", zorder=5, label="goal")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{trial.scene} {trial.task} trial {trial.trial_id} (offline, perfect)")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def probe(job: Job) -> str | None:
    """Run ``job`` for a few steps; the error as one line if the planner raises."""
    short = replace(job, trial=replace(job.trial, time_limit_steps=PROBE_STEPS))
    try:
        run_job(short)
    except Exception as exc:  # reported, then raised again by check_planners
        return f"{type(exc).__name__}: {exc}"
    return None


def check_planners(jobs: Sequence[Job]) -> None:
    """Probe each planner on its first job; raise :class:`BenchJobError` naming every failure."""
    first: dict[str, Job] = {}
    for j in jobs:
        first.setdefault(j.planner, j)
    failures = {name: error for name, job in first.items() if (error := probe(job)) is not None}
    if failures:
        listed = "; ".join(f"{name}: {error}" for name, error in failures.items())
        raise BenchJobError(f"{len(failures)} of {len(first)} planners cannot run: {listed}")


@dataclass(frozen=True)
class DemoResult:
    """What :func:`run_demo` wrote: bench result, summary table (and its CSV), figure."""

    bench: BenchResult
    summary: pd.DataFrame
    summary_path: Path
    figure_path: Path


def run_demo(
    config: BenchConfig, *, progress: bool = True, log: Callable[[str], None] | None = None
) -> DemoResult:
    """Check every planner of ``config``, clear its stored rows, run it, write table and figure."""
    jobs, excluded = plan_jobs(config)
    check_planners(jobs)
    rows = config.out_dir / ROWS_DIR
    if rows.is_dir():
        shutil.rmtree(rows)
    result = run_bench(config, progress=progress, log=log, jobs=(jobs, excluded))
    summary, summary_path = write_summary(result.trials, config.out_dir)
    figure = plot_trial(jobs[0].trial, config.planners, config.out_dir / FIGURE_FILE)
    return DemoResult(result, summary, summary_path, figure)
