"""Running the grid: one episode per job, in-process or in worker processes, resumable."""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from analysis.bench.config import BenchConfig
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


@functools.lru_cache(maxsize=4)
def _env(
    scene: str, root: str | None, seed: int, *, mode: str, perception: str, kinematics: str
) -> Any:
    """One simulator per scene and setting in each process (``reset`` starts every trial)."""
    from planners.sim.env import CrowdEnv, SimConfig

    sim = SimConfig(mode=mode, perception=perception, kinematics=kinematics)  # type: ignore[arg-type]
    return CrowdEnv(_trajectories(scene, root, seed), sim)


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


def run_job(job: Job) -> dict[str, Any]:
    """Run one episode and return its result row (the planner is built fresh)."""
    from planners.registry import make_planner
    from planners.sim.episode import run_episode

    planner = make_planner(job.planner)
    env = _env(job.trial.scene, job.dataset_root, job.base_seed, mode=job.mode,
               perception=job.perception, kinematics=planner.kinematics)
    result = run_episode(env, planner, job.trial, seed=job.seed)
    row: dict[str, Any] = {
        "planner": job.planner,
        "mode": job.mode,
        "perception": job.perception,
        **trial_fields(job.trial),
        "time_factor": float(job.time_factor),
        **result.metrics.as_row(),
        "planner_config": job.config_json,
        "base_seed": int(job.base_seed),
        "seed": int(job.seed),
        "code_version": job.code_version,
        "job_key": job.key,
    }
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
    try:
        if config.workers == 1 or len(todo) <= 1:
            for j in todo:
                write_part(out, _run_named(j))
                bar.update(1)
        else:
            _run_pool(todo, config.workers, out, bar)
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


def _describe_job(j: Job) -> str:
    t = j.trial
    return f"{j.planner} {j.mode}/{j.perception} on {t.scene} {t.task} trial {t.trial_id}"


def _run_named(j: Job) -> dict[str, Any]:
    try:
        return run_job(j)
    except CrowdNavError:
        raise
    except Exception as exc:
        raise BenchJobError(f"{_describe_job(j)} failed: {type(exc).__name__}: {exc}") from exc


def _run_pool(todo: Sequence[Job], workers: int, out: Path, bar: Any) -> None:
    import multiprocessing as mp

    # fork keeps planners registered at run time (and the loaded modules) in the workers.
    methods = mp.get_all_start_methods()
    ctx = mp.get_context("fork" if "fork" in methods else None)
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx)
    try:
        futures: list[Future[dict[str, Any]]] = [pool.submit(_run_named, j) for j in todo]
        stored: set[Future[dict[str, Any]]] = set()
        for fut in as_completed(futures):  # each result is stored as soon as it arrives
            if fut.exception() is not None:
                for other in futures:  # keep what else has finished, then fail
                    if other not in stored and other.done() and not other.cancelled() \
                            and other.exception() is None:
                        write_part(out, other.result())
                raise fut.exception()  # type: ignore[misc]
            write_part(out, fut.result())
            stored.add(fut)
            bar.update(1)
    except BaseException:
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
