"""The executor benchmark (``crowdnav bench-executors``): its bookkeeping, on a tiny grid."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from analysis.bench.config import BenchConfig
from analysis.bench.shares import WorkerShare
from analysis.benchmarks.executors import (
    ExecutorBenchConfig,
    ExecutorBenchResult,
    ExecutorRun,
    _comparable,
    run,
)
from analysis.errors import BenchConfigError


def _run(executor: str, wall: float, step: float) -> ExecutorRun:
    return ExecutorRun(executor=executor, round=1, wall_s=wall, step_mean_ms=step, n_rows=1,
                       load_before=0.0, load_after=0.0)


def test_ratios_are_medians_of_each_executor() -> None:
    res = ExecutorBenchResult(runs=[_run("local", 10, 2), _run("dask", 12, 2.2),
                                    _run("local", 14, 3), _run("dask", 11, 2.4),
                                    _run("local", 11, 2.5), _run("dask", 30, 9)])
    assert res.wall_ratio == pytest.approx(12 / 11)  # medians 12 (dask) and 11 (local)
    assert res.step_ratio == pytest.approx(2.4 / 2.5)
    assert res.adjusted_ratio == pytest.approx((12 / 11) / (2.4 / 2.5))


def test_rows_are_compared_without_timing_columns() -> None:
    a = pd.DataFrame({"job_key": ["b", "a"], "success": [True, False],
                      "planner_time_mean_s": [0.1, 0.2], "code_version": ["x", "x"]})
    b = a.iloc[::-1].assign(planner_time_mean_s=[9.0, 8.0], code_version=["y", "y"])
    assert _comparable(a).equals(_comparable(b))
    assert not _comparable(a).equals(_comparable(b.assign(success=[True, True])))


def test_a_dask_run_warns_when_a_worker_idles() -> None:
    def run(*busy: float) -> ExecutorRun:
        shares = tuple(WorkerShare(str(i), 10, b, b, 0.5) for i, b in enumerate(busy))
        return ExecutorRun(executor="dask", round=1, wall_s=1.0, step_mean_ms=1.0, n_rows=20,
                           load_before=0.0, load_after=0.0, workers=shares)

    even, idle = run(40.0, 38.0), run(83.0, 26.0)  # the CPU times of the 2 workers
    assert even.warning is None and even.busy_balance == pytest.approx(0.95)
    assert idle.busy_balance == pytest.approx(26 / 83)
    assert idle.warning is not None and "1 (26.0 s, 10 jobs)" in idle.warning
    assert math.isnan(_run("dask", 1.0, 1.0).busy_balance)


def test_an_external_cluster_is_refused() -> None:
    grid = BenchConfig(planners=("straight",), scenes=("synthetic",), trials="generated",
                       executor="dask", address="tcp://127.0.0.1:1")
    with pytest.raises(BenchConfigError, match="--address"):
        ExecutorBenchConfig(grid=grid)


def test_tiny_grid_on_both_executors_gives_the_same_rows() -> None:
    grid = BenchConfig(planners=("straight",), scenes=("synthetic",), trials="generated",
                       per_scenario=1, workers=2)
    res = run(ExecutorBenchConfig(grid=grid, rounds=1, n_empty=10, task_ms=5.0), echo=False)
    assert [r.executor for r in res.runs] == ["local", "dask"]
    assert all(r.n_rows == 2 for r in res.runs)  # one trial of each task
    assert res.rows_identical
    assert res.wall_ratio == pytest.approx(res.runs[1].wall_s / res.runs[0].wall_s)
    local, dask = res.runs
    assert local.workers == () and local.warning is None
    assert [w.worker for w in dask.workers] == ["0", "1"]  # the local cluster's 2 workers
    assert sum(w.jobs for w in dask.workers) == 2
    assert all(w.busy_s >= w.cpu_s * 0.9 for w in dask.workers)
    assert set(res.overhead_ms) == {0.0, 5.0}
    assert res.cluster_start_s > 0
