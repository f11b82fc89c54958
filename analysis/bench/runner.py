"""Running the grid: one episode per job, on an executor (:mod:`analysis.bench.executor`),
resumable."""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from analysis.bench.config import BenchConfig
from analysis.bench.executor import run_dask, run_local
from analysis.bench.jobs import Job, plan_jobs
from analysis.bench.store import TRIALS_FILE, consolidate, done_keys, rows_dir, write_part
from analysis.errors import BenchConfigError, BenchJobError, CrowdNavError
from planners.registry import PLANNERS
from planners.types import BenchmarkTrial, Trajectories


@dataclass(frozen=True)
class BenchResult:
    """What :func:`run_bench` did."""

    config: BenchConfig
    trials: pd.DataFrame
    trials_path: Path
    n_jobs: int
    n_run: int
    n_skipped: int
    excluded: tuple[str, ...] = field(default_factory=tuple)


@functools.lru_cache(maxsize=8)
def _trajectories(scene: str, root: str | None, seed: int) -> Trajectories:
    from planners.sim.datasets import load_scene

    return load_scene(scene, root, seed=seed)


def load_trajectories(scene: str, root: str | None, seed: int) -> Trajectories:
    """The pedestrian tracks of ``scene`` (cached per process): what a job's simulator replays."""
    return _trajectories(scene, root, seed)


class _Same:
    """Hashes and compares by identity (an lru_cache key for one loaded Trajectories object)."""

    __slots__ = ("obj",)

    def __init__(self, obj: Trajectories) -> None:
        self.obj = obj

    def __hash__(self) -> int:
        return id(self.obj)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, _Same) and other.obj is self.obj


@functools.lru_cache(maxsize=4)
def _env_of(trajectories: _Same, *, mode: str, perception: str, kinematics: str) -> Any:
    """One simulator per scene and setting in each process (``reset`` starts every trial)."""
    from planners.sim.env import CrowdEnv, SimConfig

    sim = SimConfig(mode=mode, perception=perception, kinematics=kinematics)  # type: ignore[arg-type]
    return CrowdEnv(trajectories.obj, sim)


def trial_fields(t: BenchmarkTrial) -> dict[str, Any]:
    """A trial's columns in the results table."""
    return {
        "trial_id": int(t.trial_id),
        "source": t.source,
        "scene": t.scene,
        "task": t.task,
        "start_x_m": float(t.start_m[0]),
        "start_y_m": float(t.start_m[1]),
        "goal_x_m": float(t.goal_m[0]),
        "goal_y_m": float(t.goal_m[1]),
        "start_frame": int(t.start_frame),
        "time_limit_steps": int(t.time_limit_steps),
    }


def run_job(job: Job, trajectories: Trajectories | None = None) -> dict[str, Any]:
    """Run one episode and return its result row (the planner is built fresh).

    ``trajectories``: the scene's tracks as sent by the caller (a cluster's scattered copy);
    None loads them here from ``job.dataset_root``.
    """
    from planners.registry import make_planner
    from planners.sim.episode import run_episode

    planner = make_planner(job.planner, **dict(job.overrides))
    tracks = trajectories if trajectories is not None else _trajectories(
        job.trial.scene, job.dataset_root, job.base_seed)
    env = _env_of(_Same(tracks), mode=job.mode, perception=job.perception,
                  kinematics=planner.kinematics)
    result = run_episode(env, planner, job.trial, seed=job.seed)
    row: dict[str, Any] = {
        "planner": job.planner,
        "mode": job.mode,
        "perception": job.perception,
        **trial_fields(job.trial),
        "time_factor": float(job.time_factor),
        **result.metrics.as_row(),
        "planner_config": job.config_json,
        "sweep": job.sweep_json,
        "base_seed": int(job.base_seed),
        "seed": int(job.seed),
        "code_version": job.code_version,
        "job_key": job.key,
    }
    # a planner's own per-trial numbers (e.g. a shield's intervention rate): extra columns,
    # absent from other planners' rows (readers concatenate rows permissively)
    clash = sorted(set(result.planner_metrics) & set(row))
    if clash:
        raise BenchConfigError(f"planner {job.planner!r} reports metrics named like row "
                               f"columns: {', '.join(clash)}")
    row.update(result.planner_metrics)
    return row


def run_bench(
    config: BenchConfig,
    *,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
    jobs: tuple[list[Job], list[str]] | None = None,
) -> BenchResult:
    """Run the grid of ``config``, skipping jobs already stored in ``config.out``.

    ``log`` receives one-line notes (excluded planner/perception pairs, skipped jobs).
    ``jobs`` replaces :func:`plan_jobs` (the output of :func:`expand_jobs`).
    """
    from tqdm import tqdm

    note = log or (lambda _msg: None)
    all_jobs, excluded = jobs if jobs is not None else plan_jobs(config)
    for pair in excluded:
        planner, perception = pair.split("/", 1)
        runs = ", ".join(PLANNERS[planner].perceptions)
        note(f"skipping {planner} with {perception} perception (it runs with: {runs})")
    if not all_jobs:
        raise BenchConfigError("no jobs: no planner runs in the requested perception settings")
    out = config.out_dir
    out.mkdir(parents=True, exist_ok=True)
    done = done_keys(out)
    # One job per key (two identical trials in a list would share one row).
    unique: dict[str, Job] = {}
    for j in all_jobs:
        unique.setdefault(j.key, j)
    todo = [j for k, j in unique.items() if k not in done]
    n_skipped = len(unique) - len(todo)
    if n_skipped:
        note(f"resuming: {n_skipped} of {len(unique)} jobs already stored in {rows_dir(out)}")
    bar = tqdm(total=len(todo), desc="bench", unit="trial", disable=not progress, leave=True)

    def store(row: dict[str, Any]) -> None:
        write_part(out, row)

    try:
        if config.executor == "dask" and todo:
            run_dask(todo, config, run_one=run_named, store=store, bar=bar,
                     load=load_trajectories, log=note)
        else:
            run_local(todo, config.workers, run_one=run_named, store=store, bar=bar)
    finally:
        bar.close()
    df = consolidate(out, list(unique), fresh=[j.key for j in todo])
    return BenchResult(
        config=config,
        trials=df,
        trials_path=out / TRIALS_FILE,
        n_jobs=len(unique),
        n_run=len(todo),
        n_skipped=n_skipped,
        excluded=tuple(excluded),
    )


def run_named(j: Job, trajectories: Trajectories | None = None) -> dict[str, Any]:
    """:func:`run_job` whose failures are a BenchJobError naming the job (what executors run)."""
    try:
        return run_job(j) if trajectories is None else run_job(j, trajectories)
    except CrowdNavError:
        raise
    except Exception as exc:
        raise BenchJobError(f"{j.describe()} failed: {type(exc).__name__}: {exc}") from exc
