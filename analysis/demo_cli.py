"""``crowdnav demo``: the main job for a fresh machine (no shared data needed).

Runs the benchmark on the embedded synthetic scene with ``straight`` and whichever of
``edge-mpc``, ``group-linear``, ``ped-linear`` are registered, offline and online with perfect
perception, on the first ``--trials`` generated trials of each task; writes
``DIR/trials.parquet``, ``DIR/summary.csv`` and ``DIR/trajectories.png`` (the crowd's tracks
and each planner's robot path on the first trial, offline) and prints the summary table.
Every run starts fresh (the demo's stored rows are cleared first). A default planner that
cannot run on this machine (it fails within its first steps) is left out with a one-line note;
an explicit ``--planners`` list is run as given.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from analysis.bench import ROWS_DIR, BenchConfig, Job, job_seed, plan_jobs, run_bench, run_job
from analysis.bench_cli import _names, _positive_int
from analysis.summary import format_summary, write_summary
from planners.registry import PLANNERS
from planners.types import TASKS, BenchmarkTrial

DEMO_SCENE = "synthetic"
DEMO_CANDIDATES: tuple[str, ...] = ("straight", "edge-mpc", "group-linear", "ped-linear")
FIGURE_FILE = "trajectories.png"


def demo_planners() -> tuple[str, ...]:
    """``straight`` plus those of edge-mpc, group-linear, ped-linear that are registered."""
    return tuple(
        n for n in DEMO_CANDIDATES if n in PLANNERS and "perfect" in PLANNERS[n].perceptions
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="out/demo", metavar="DIR",
                        help="output directory (default out/demo)")
    parser.add_argument("--trials", type=_positive_int, default=3, metavar="N",
                        help="trials per task (flow, cross) of the synthetic scene (default 3)")
    parser.add_argument("--workers", type=_positive_int, default=1, help="worker processes")
    parser.add_argument("--planners", type=_names, default=None,
                        help="override the planner list (default: " + ", ".join(
                            DEMO_CANDIDATES) + " where registered)")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def demo_config(
    out: str, trials: int, workers: int, planners: Sequence[str] | None = None
) -> BenchConfig:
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


PROBE_STEPS = 3


def probe(job: Job) -> str | None:
    """Run ``job`` for a few steps; the error as one line if the planner cannot run here."""
    short = replace(job, trial=replace(job.trial, time_limit_steps=PROBE_STEPS))
    try:
        run_job(short)
    except Exception as exc:
        return f"{type(exc).__name__}: {exc}"
    return None


def run(args: argparse.Namespace) -> int:
    config = demo_config(args.out, args.trials, args.workers, args.planners)
    jobs, excluded = plan_jobs(config)
    if args.planners is None:  # the default list: leave out planners that cannot run here
        first: dict[str, Job] = {}
        for j in jobs:
            first.setdefault(j.planner, j)
        usable = []
        for name, job in first.items():
            error = probe(job)
            if error is None:
                usable.append(name)
            else:
                print(f"crowdnav demo: leaving out {name}: {error}", file=sys.stderr)
        config = replace(config, planners=tuple(usable))
        jobs = [j for j in jobs if j.planner in usable]
    rows = config.out_dir / ROWS_DIR
    if rows.is_dir():
        shutil.rmtree(rows)
    print(f"crowdnav demo: {', '.join(config.planners)} on the synthetic scene, "
          f"{args.trials} trial(s) per task, offline + online, perfect perception")
    result = run_bench(config, progress=not args.no_progress, jobs=(jobs, excluded))
    summary, summary_path = write_summary(result.trials, config.out_dir)
    figure = plot_trial(jobs[0].trial, config.planners, config.out_dir / FIGURE_FILE)
    print(format_summary(summary))
    print(f"wrote {result.trials_path}, {summary_path}, {figure}")
    return 0
