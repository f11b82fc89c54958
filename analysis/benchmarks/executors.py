"""Executor overhead benchmark (``crowdnav bench-executors``; a benchmark, not a test).

Runs the same benchmark grid with the local process pool and with a local Dask cluster of the
same number of workers (``analysis.bench``), ``rounds`` times, alternating (local, dask, local,
dask, ...) so that a change of the machine's load falls on both; each run writes into its own
fresh output folder. Prints per run: wall time, the mean planner step over the grid's trials,
the load average before and after; then the ratio dask / local of the median walls (issue 12's
goal: <= 1.1) and of the median planner steps (a ratio above 1 there means the episodes
themselves ran slower in the cluster's workers, not that jobs waited) and their quotient (the
wall ratio with the episodes' slow-down taken out: on a loaded machine the load changes between
rounds), and whether the two executors gave the same rows (timing columns excepted). Then
Dask's own cost per job: ``n_empty`` tasks that do nothing, and as many of ``task_ms``
milliseconds' sleep, on the same kind of cluster; the overhead per job and worker is
``(wall - ideal) * workers / n``.

After each Dask run it prints the jobs, busy and CPU seconds per worker (what
:func:`analysis.bench.executor.run_dask` wrote to the run's ``dask-workers.csv``,
:mod:`analysis.bench.shares`) and a warning when a worker's busy seconds are below half the
busiest worker's (issue 22: a worker idling half the run doubled the wall while the planner
step stayed the same). Busy seconds well above CPU seconds mean the worker waited for a core:
the machine was loaded.
"""

from __future__ import annotations

import os
import shutil
import statistics
import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import pandas as pd

from analysis.bench.config import BenchConfig
from analysis.bench.shares import WorkerShare, format_shares, imbalance, read_shares
from analysis.errors import BenchConfigError

TIMING_COLUMNS = frozenset({
    "planner_time_mean_s", "planner_time_p50_s", "planner_time_p95_s", "act_wall_mean_s",
    "perception_time_mean_s", "grouping_time_mean_s", "representation_time_mean_s",
    "prediction_time_mean_s", "mpc_time_mean_s", "code_version"})
"""Columns of ``trials.parquet`` that measure time (or name the code), left out when rows of
the two executors are compared."""


@dataclass(frozen=True)
class ExecutorBenchConfig:
    """What to run.

    Attributes
    ----------
    grid : the benchmark grid (its ``executor`` and ``out`` are replaced per run).
    rounds : local/dask pairs, alternating.
    n_empty : tasks for the per-job overhead (each of the two task lengths).
    task_ms : length of the second set of overhead tasks, milliseconds.
    keep : keep the run folders (printed) instead of removing them.
    """

    grid: BenchConfig
    rounds: int = 2
    n_empty: int = 400
    task_ms: float = 50.0
    keep: bool = False

    def __post_init__(self) -> None:
        if self.rounds < 1:
            raise BenchConfigError(f"rounds must be >= 1, got {self.rounds}")
        if self.n_empty < 0:
            raise BenchConfigError(f"n_empty must be >= 0, got {self.n_empty}")
        if self.grid.address is not None:
            raise BenchConfigError("the executor benchmark starts its own local cluster; "
                                   "--address is not used here")


@dataclass(frozen=True)
class ExecutorRun:
    """One run of the grid."""

    executor: str
    round: int
    wall_s: float
    step_mean_ms: float
    n_rows: int
    load_before: float
    load_after: float
    workers: tuple[WorkerShare, ...] = ()
    """Jobs and busy seconds per worker (Dask runs)."""

    @property
    def busy_balance(self) -> float:
        """Least over most busy seconds of its workers (1: even; nan without workers)."""
        busy = [w.busy_s for w in self.workers]
        return min(busy) / max(busy) if busy and max(busy) > 0 else float("nan")

    @property
    def warning(self) -> str | None:
        """The imbalance warning of a Dask run (None when every worker had its share)."""
        return imbalance(self.workers)


@dataclass
class ExecutorBenchResult:
    """All runs, the ratios and the per-job overhead."""

    runs: list[ExecutorRun] = field(default_factory=list)
    rows_identical: bool = True
    overhead_ms: dict[float, float] = field(default_factory=dict)
    """task length ms -> Dask's overhead per job and worker, ms."""
    cluster_start_s: float = float("nan")

    def median_wall(self, executor: str) -> float:
        return statistics.median(r.wall_s for r in self.runs if r.executor == executor)

    def median_step(self, executor: str) -> float:
        return statistics.median(r.step_mean_ms for r in self.runs if r.executor == executor)

    @property
    def wall_ratio(self) -> float:
        """Median wall of the Dask runs over the local runs'."""
        return self.median_wall("dask") / self.median_wall("local")

    @property
    def step_ratio(self) -> float:
        """Median mean planner step in the Dask runs over the local runs'."""
        return self.median_step("dask") / self.median_step("local")

    @property
    def adjusted_ratio(self) -> float:
        """``wall_ratio / step_ratio``: the wall ratio with the episodes' own slow-down taken
        out (on a loaded machine the load differs between rounds); above 1, time was lost
        between episodes (a worker waiting for a job, Dask's overhead)."""
        return self.wall_ratio / self.step_ratio


def _comparable(df: pd.DataFrame) -> pd.DataFrame:
    cols = sorted(c for c in df.columns if c not in TIMING_COLUMNS)
    return df[cols].sort_values("job_key").reset_index(drop=True)


def _noop(i: int, seconds: float) -> int:
    if seconds > 0:
        time.sleep(seconds)
    return i


def measure_overhead(workers: int, n: int, task_ms: float) -> tuple[dict[float, float], float]:
    """Dask's cost per job on a local cluster of ``workers`` single-threaded processes started
    as ``--executor dask`` starts one: ``({0: ms, task_ms: ms}, cluster start + first task s)``."""
    import dask
    from distributed import Client, LocalCluster

    from analysis.bench.executor import LOCAL_WORKER_CONFIG

    t0 = time.perf_counter()
    out: dict[float, float] = {}
    with dask.config.set(LOCAL_WORKER_CONFIG), LocalCluster(  # type: ignore[no-untyped-call]
            n_workers=workers, threads_per_worker=1, processes=True,
            dashboard_address=None) as cluster, \
            Client(cluster) as client:  # type: ignore[no-untyped-call]
        client.submit(_noop, -1, 0.0).result()
        start_s = time.perf_counter() - t0
        for ms in (0.0, task_ms):
            t = time.perf_counter()
            futures = [client.submit(_noop, i, ms / 1000, pure=False) for i in range(n)]
            client.gather(futures)
            wall = time.perf_counter() - t
            ideal = n * ms / 1000 / workers
            out[ms] = (wall - ideal) * workers / n * 1000 if n else float("nan")
    return out, start_s


def run(config: ExecutorBenchConfig, *, echo: bool = True) -> ExecutorBenchResult:
    """Run the benchmark; prints its table when ``echo``."""
    from analysis.bench.runner import run_bench

    say = print if echo else (lambda *_a, **_k: None)
    result = ExecutorBenchResult()
    root = Path(tempfile.mkdtemp(prefix="crowdnav-executors-"))
    frames: dict[str, pd.DataFrame] = {}
    try:
        say(f"{'executor':<8} {'round':>5} {'wall s':>8} {'step ms':>8} {'rows':>5} "
            f"{'load before':>11} {'after':>6}")
        for rnd in range(1, config.rounds + 1):
            for executor in ("local", "dask"):
                out = root / f"{executor}-{rnd}"
                grid = replace(config.grid, executor=executor, out=str(out))
                load0 = os.getloadavg()[0]
                t0 = time.perf_counter()
                res = run_bench(grid, progress=False)
                wall = time.perf_counter() - t0
                df = res.trials
                run_row = ExecutorRun(
                    executor=executor, round=rnd, wall_s=wall,
                    step_mean_ms=float(df["planner_time_mean_s"].mean() * 1000),
                    n_rows=len(df), load_before=load0, load_after=os.getloadavg()[0],
                    workers=tuple(read_shares(out)) if executor == "dask" else ())
                result.runs.append(run_row)
                say(f"{executor:<8} {rnd:>5} {wall:>8.1f} {run_row.step_mean_ms:>8.3f} "
                    f"{len(df):>5} {load0:>11.2f} {run_row.load_after:>6.2f}")
                for line in format_shares(run_row.workers) if run_row.workers else ():
                    say(f"    {line}")
                if run_row.workers:
                    say(f"    busy least/most: {run_row.busy_balance:.3f}")
                if run_row.warning:
                    say(f"    {run_row.warning}")
                frames.setdefault(executor, _comparable(df))
                if not _comparable(df).equals(frames[executor]):
                    result.rows_identical = False
        result.rows_identical = result.rows_identical and frames["local"].equals(frames["dask"])
        walls = f"{result.median_wall('dask'):.1f} / {result.median_wall('local'):.1f} s"
        say(f"ratio dask/local: wall {result.wall_ratio:.3f} (medians {walls}), "
            f"planner step {result.step_ratio:.3f}, wall/step {result.adjusted_ratio:.3f}")
        say(f"rows identical (timing columns excepted): {'yes' if result.rows_identical else 'NO'}")
        if config.n_empty:
            result.overhead_ms, result.cluster_start_s = measure_overhead(
                config.grid.workers, config.n_empty, config.task_ms)
            for ms, over in result.overhead_ms.items():
                say(f"dask per-job overhead, {config.n_empty} tasks of {ms:.0f} ms on "
                    f"{config.grid.workers} workers: {over:.1f} ms per job per worker")
            say(f"dask local cluster start + first task: {result.cluster_start_s:.1f} s")
    finally:
        if config.keep:
            say(f"run folders kept in {root}")
        else:
            shutil.rmtree(root, ignore_errors=True)
    return result
