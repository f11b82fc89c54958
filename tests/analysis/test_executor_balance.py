"""The Dask executor keeps every worker busy (issue 22): with 2 workers and a few dozen jobs of
equal length each worker runs at least 40 % of them, in both data modes, on a local cluster and
on a cluster started the way a user starts one (``dask scheduler`` and two ``dask worker``
processes on 127.0.0.1, reached by ``--address``); on that cluster the real grid gives the local
executor's rows and uses both workers. Also the per-worker bookkeeping (docs/scale-out.md).

Before the fix a task took the scattered tracks as a Dask dependency and, with 5 or more track
sets (a real sweep's 5 scenes), was assigned to a worker when submitted, by the scheduler's
guess of each worker's backlog, and stayed there (no work stealing). Jobs of equal length were
still split evenly that way, so the equal-length tests alone would not have caught it; jobs of
unequal length on 5 track sets were not (one worker busy 13-43 % of the total in 6 runs of the
old code), which :func:`check_uneven` checks. Jobs sleep (0.1-0.4 s: long enough for the
scheduler to hand them out one by one; a sleeping job's length does not depend on the machine's
load), and no assertion bounds a wall time.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import distributed
import pandas as pd
import pytest
from tqdm import tqdm

from analysis.bench import BenchConfig, plan_jobs, run_bench
from analysis.bench.executor import run_dask, scheduler_saturation
from analysis.bench.jobs import Job
from analysis.bench.runner import load_trajectories
from analysis.bench.shares import (
    WORKERS_FILE,
    JobRecord,
    WorkerShare,
    format_shares,
    imbalance,
    read_shares,
    worker_shares,
    write_shares,
)
from planners.types import Trajectories

from .test_executor import comparable, grid

JOB_S = 0.25
ROOT = Path(__file__).resolve().parents[2]


def equal_job(job: Job, trajectories: Trajectories | None = None) -> dict[str, Any]:
    """A job of fixed length (a sleep); its row says which tracks it was given."""
    time.sleep(JOB_S)
    return {"job_key": job.key,
            "tracks_rows": -1 if trajectories is None else int(trajectories.frame.shape[0])}


def uneven_job(job: Job, trajectories: Trajectories | None = None) -> dict[str, Any]:
    """A job of 0.4 s (trials 0, 4, 8, ...) or 0.1 s."""
    time.sleep(0.4 if job.trial.trial_id % 4 == 0 else 0.1)
    return {"job_key": job.key}


def equal_jobs(tmp: Path, **kw: Any) -> tuple[BenchConfig, list[Job]]:
    """40 jobs: 2 planners x the synthetic scene's first 10 flow and 10 cross trials."""
    cfg = grid(tmp, tasks=("flow", "cross"), per_scenario=10, executor="dask", workers=2, **kw)
    jobs, _ = plan_jobs(cfg)
    assert len(jobs) == 40
    return cfg, jobs


def run_equal(cfg: BenchConfig, jobs: list[Job], job: Any = equal_job,
              ) -> tuple[list[dict[str, Any]], list[WorkerShare]]:
    rows: list[dict[str, Any]] = []
    cfg.out_dir.mkdir(parents=True, exist_ok=True)
    with tqdm(disable=True) as bar:
        shares = run_dask(jobs, cfg, run_one=job, store=rows.append, bar=bar,
                          load=load_trajectories, log=lambda _m: None)
    return rows, shares


def check_uneven(tmp: Path, **kw: Any) -> list[WorkerShare]:
    """40 jobs of unequal length on 5 scattered track sets (the synthetic scene under 5 seeds,
    as a real sweep has 5 scenes): each worker is busy >= 40 % of the total. The old executor
    (tasks depending on the scattered tracks, assigned when submitted) gave 13-43 % here."""
    cfg = grid(tmp, tasks=("flow", "cross"), per_scenario=2, executor="dask", workers=2,
               data="scatter", **kw)
    jobs = [j for seed in range(5) for j in plan_jobs(replace(cfg, seed=seed))[0]]
    assert len(jobs) == 40 and len({j.base_seed for j in jobs}) == 5
    rows, shares = run_equal(cfg, jobs, uneven_job)
    assert sorted(r["job_key"] for r in rows) == sorted(j.key for j in jobs)
    total = sum(s.busy_s for s in shares)
    print(*format_shares(shares), sep="\n")
    assert len(shares) == 2 and all(s.busy_s >= 0.4 * total for s in shares), shares
    return shares


def check_balance(cfg: BenchConfig, jobs: list[Job], rows: list[dict[str, Any]],
                  shares: list[WorkerShare]) -> None:
    assert sorted(r["job_key"] for r in rows) == sorted(j.key for j in jobs)
    # scatter: each job got the scene's tracks from the worker plugin; path: none were sent
    n_rows = int(load_trajectories("synthetic", None, 0).frame.shape[0])
    assert {r["tracks_rows"] for r in rows} == ({n_rows} if cfg.data == "scatter" else {-1})
    print(*format_shares(shares), sep="\n")
    assert len(shares) == 2, shares
    assert sum(s.jobs for s in shares) == 40
    for s in shares:
        assert s.jobs >= 16, shares  # >= 40 % of the 40 jobs
        assert s.busy_s >= s.jobs * JOB_S * 0.99  # the sleep was timed in the worker
    assert read_shares(cfg.out_dir) == shares  # DIR/dask-workers.csv round trip
    assert imbalance(shares) is None


@pytest.mark.parametrize("data", ["scatter", "path"])
def test_local_cluster_shares_equal_jobs(tmp_path: Path, data: str) -> None:
    """No --address: run_dask starts its own 2-worker cluster (LOCAL_WORKER_CONFIG, no work
    stealing)."""
    cfg, jobs = equal_jobs(tmp_path / data, data=data)
    rows, shares = run_equal(cfg, jobs)
    check_balance(cfg, jobs, rows, shares)
    assert [s.worker for s in shares] == ["0", "1"]  # LocalCluster's worker names


def test_local_cluster_shares_uneven_jobs_on_five_track_sets(tmp_path: Path) -> None:
    check_uneven(tmp_path / "u")


def test_a_scheduler_that_does_not_queue_is_named_and_the_table_logged(tmp_path: Path) -> None:
    import dask

    cfg, jobs = equal_jobs(tmp_path / "inf", data="path")
    cfg.out_dir.mkdir(parents=True)
    lines: list[str] = []
    with dask.config.set({"distributed.scheduler.worker-saturation": "inf"}), \
            tqdm(disable=True) as bar:
        shares = run_dask(jobs[:4], cfg, run_one=equal_job, store=lambda _r: None, bar=bar,
                          load=load_trajectories, log=lines.append)
    assert any("does not queue tasks" in line for line in lines), lines
    head = lines.index(next(line for line in lines if line.split()[:3] == ["dask:", "worker",
                                                                             "jobs"]))
    assert [line.split()[1] for line in lines[head + 1:head + 3]] == ["0", "1"]
    assert sum(s.jobs for s in shares) == 4


# --------------------------------------------------------------------------- a user's cluster


def _dask_cli() -> str:
    found = shutil.which("dask", path=str(Path(sys.executable).parent))
    assert found, "the dask command is installed with the project (pyproject: dask)"
    return found


@pytest.fixture(scope="module")
def user_cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """``dask scheduler`` on 127.0.0.1 (a free port, written to a scheduler file) and two
    ``dask worker ADDRESS --nthreads 1`` processes, as docs/scale-out.md tells a user; yields
    the scheduler's address; every process is stopped at the end."""
    folder = tmp_path_factory.mktemp("cluster")
    scheduler_file = folder / "scheduler.json"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)}
    dask = _dask_cli()
    procs: list[subprocess.Popen[bytes]] = []
    logs = []

    def start(args: list[str], name: str) -> None:
        log = (folder / f"{name}.log").open("wb")
        logs.append(log)
        procs.append(subprocess.Popen([dask, *args], cwd=ROOT, env=env, stdout=log,
                                      stderr=subprocess.STDOUT))

    try:
        start(["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
               "--scheduler-file", str(scheduler_file)], "scheduler")
        deadline = time.monotonic() + 180  # a readiness wait on a loaded machine, not a bound
        while not scheduler_file.is_file() and time.monotonic() < deadline:
            assert procs[0].poll() is None, (folder / "scheduler.log").read_text()
            time.sleep(0.1)
        time.sleep(0.2)  # the file is written in one go, but give it a moment
        address = json.loads(scheduler_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for i in range(2):
            start(["worker", address, "--nthreads", "1", "--host", "127.0.0.1",
                   "--no-dashboard", "--name", f"user-{i}"], f"worker-{i}")
        with distributed.Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=180)
        yield address
    finally:
        for p in procs[::-1]:
            p.terminate()
        for p in procs[::-1]:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for log in logs:
            log.close()


@pytest.mark.parametrize("data", ["scatter", "path"])
def test_user_cluster_shares_equal_jobs(tmp_path: Path, user_cluster: str, data: str) -> None:
    cfg, jobs = equal_jobs(tmp_path / data, data=data, address=user_cluster)
    rows, shares = run_equal(cfg, jobs)
    check_balance(cfg, jobs, rows, shares)
    assert [s.worker for s in shares] == ["user-0", "user-1"]
    with distributed.Client(user_cluster) as client:  # the tracks' plugins left with the run
        plugins = client.run(lambda dask_worker: sorted(dask_worker.plugins))
        assert scheduler_saturation(client) == pytest.approx(1.1)  # Dask's default: queuing
    assert all(not any(n.startswith("crowdnav-tracks-") for n in names)
               for names in plugins.values()), plugins


def test_user_cluster_shares_uneven_jobs_on_five_track_sets(tmp_path: Path,
                                                           user_cluster: str) -> None:
    check_uneven(tmp_path / "u", address=user_cluster)


def test_two_runs_at_once_on_one_cluster_keep_their_tracks(tmp_path: Path,
                                                            user_cluster: str) -> None:
    """Each run ships and removes its own tracks' plugins: the first to finish does not take
    the tracks from under the other (with one plugin name per scene it did: the long run's
    jobs then failed, "no plugin")."""
    import threading

    results: dict[str, tuple[list[dict[str, Any]], list[WorkerShare]]] = {}
    errors: list[BaseException] = []

    def one(name: str, n: int) -> None:
        try:
            cfg, jobs = equal_jobs(tmp_path / name, data="scatter", address=user_cluster)
            results[name] = run_equal(cfg, jobs[:n])
        except BaseException as exc:  # reported by the assertion below
            errors.append(exc)

    # the short run's jobs are queued first, so it ends (and removes its plugins) while the
    # long run still has jobs to run
    runs = [threading.Thread(target=one, args=("short", 16)),
            threading.Thread(target=one, args=("long", 40))]
    runs[0].start()
    with distributed.Client(user_cluster) as client:
        deadline = time.monotonic() + 120  # a readiness wait, not a bound
        while not any(client.processing().values()) and time.monotonic() < deadline:
            time.sleep(0.02)
    runs[1].start()
    for t in runs:
        t.join(timeout=600)
    assert not errors, errors
    assert [len(results[k][0]) for k in ("short", "long")] == [16, 40]


def test_user_cluster_gives_the_local_rows_on_both_workers(tmp_path: Path,
                                                            user_cluster: str) -> None:
    """The real grid (episodes) through ``run_bench(address=...)``: the local executor's rows,
    and both workers ran some of them."""
    base = grid(tmp_path / "local", per_scenario=8)
    local = run_bench(base, progress=False).trials
    cfg = grid(tmp_path / "user", per_scenario=8, executor="dask", address=user_cluster)
    result = run_bench(cfg, progress=False)
    assert result.n_run == len(local) == 16
    pd.testing.assert_frame_equal(comparable(result.trials), comparable(local))
    shares = read_shares(cfg.out_dir)
    assert [s.worker for s in shares] == ["user-0", "user-1"]
    assert sum(s.jobs for s in shares) == 16
    assert all(s.jobs >= 1 for s in shares), shares


# --------------------------------------------------------------------------- bookkeeping


def test_worker_shares_sum_jobs_and_seconds_per_worker(tmp_path: Path) -> None:
    records = [JobRecord("1", 2.0, 1.5), JobRecord("0", 1.0, 1.0), JobRecord("1", 3.0, 2.5),
               JobRecord("10", 0.5, 0.5)]
    shares = worker_shares(records, ["0", "1", "2", "10"])
    assert shares == [WorkerShare("0", 1, 1.0, 1.0, 0.25), WorkerShare("1", 2, 5.0, 4.0, 0.5),
                      WorkerShare("2", 0, 0.0, 0.0, 0.0), WorkerShare("10", 1, 0.5, 0.5, 0.25)]
    lines = format_shares(shares)
    assert lines[0].split() == ["worker", "jobs", "share", "busy", "s", "cpu", "s"]
    assert lines[2].split() == ["1", "2", "50.0%", "5.0", "4.0"]
    path = write_shares(tmp_path, shares)
    assert path == tmp_path / WORKERS_FILE
    assert read_shares(tmp_path) == shares
    assert read_shares(tmp_path / "nothing") == []


def test_imbalance_names_the_idle_worker() -> None:
    def share(name: str, busy: float) -> WorkerShare:
        return WorkerShare(name, 10, busy, busy, 0.5)

    assert imbalance([share("0", 10.0), share("1", 5.0)]) is None  # half: not below
    assert imbalance([share("0", 10.0)]) is None  # one worker
    warning = imbalance([share("0", 10.0), share("1", 4.9), share("2", 9.0)])
    assert warning is not None
    assert "1 (4.9 s, 10 jobs)" in warning and "10.0 s" in warning and "2 (" not in warning
    assert imbalance([share("0", 0.0), share("1", 0.0)]) is None  # nothing ran
