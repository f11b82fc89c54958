"""Where a Dask run's jobs ran: jobs, busy and CPU seconds per worker (issue 22).

:func:`analysis.bench.executor.run_dask` times each job in its worker (:class:`JobRecord`),
sums them per worker at the end of the run (:func:`worker_shares`), logs the table
(:func:`format_shares`) with a warning when a worker idled (:func:`imbalance`) and writes it to
``DIR/dask-workers.csv`` (:func:`write_shares`, read back by ``crowdnav bench-executors``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import pandas as pd


@dataclass(frozen=True)
class JobRecord:
    """Where one job ran and how long it took there (measured in the worker)."""

    worker: str
    """The worker's name (``0``, ``1``, ... on a local cluster; its address by default with
    ``dask worker``)."""
    busy_s: float
    """Wall seconds in the job."""
    cpu_s: float
    """CPU seconds of the task's thread in the job (below ``busy_s`` when it waited for a
    core)."""


@dataclass(frozen=True)
class WorkerShare:
    """One worker's part of a run (a row of ``DIR/dask-workers.csv``)."""

    worker: str
    jobs: int
    busy_s: float
    cpu_s: float
    share: float
    """Its fraction of all jobs of the run."""


def worker_shares(records: Sequence[JobRecord], workers: Sequence[str] = ()) -> list[WorkerShare]:
    """Jobs and busy seconds per worker, sorted by name; ``workers`` that ran nothing are listed
    with zeros."""
    jobs: dict[str, int] = dict.fromkeys(workers, 0)
    busy: dict[str, float] = dict.fromkeys(workers, 0.0)
    cpu: dict[str, float] = dict.fromkeys(workers, 0.0)
    for r in records:
        jobs[r.worker] = jobs.get(r.worker, 0) + 1
        busy[r.worker] = busy.get(r.worker, 0.0) + r.busy_s
        cpu[r.worker] = cpu.get(r.worker, 0.0) + r.cpu_s
    total = max(len(records), 1)
    return [WorkerShare(worker=w, jobs=jobs[w], busy_s=busy[w], cpu_s=cpu[w],
                        share=jobs[w] / total) for w in sorted(jobs, key=_name_order)]


def _name_order(name: str) -> tuple[int, int | str]:
    return (0, int(name)) if name.isdigit() else (1, name)


IMBALANCE_RATIO = 0.5
"""A worker whose busy seconds are below this fraction of the busiest worker's is reported."""


def imbalance(shares: Sequence[WorkerShare], ratio: float = IMBALANCE_RATIO) -> str | None:
    """A one-line warning when a worker's busy seconds are below ``ratio`` x the busiest
    worker's (None when the run was balanced or had one worker)."""
    if len(shares) < 2:
        return None
    top = max(s.busy_s for s in shares)
    low = [s for s in shares if s.busy_s < ratio * top]
    if top <= 0 or not low:
        return None
    named = ", ".join(f"{s.worker} ({s.busy_s:.1f} s, {s.jobs} jobs)" for s in low)
    return (f"warning: unbalanced workers: {named} busy less than {ratio:.0%} of the busiest "
            f"worker's {top:.1f} s")


def format_shares(shares: Sequence[WorkerShare]) -> list[str]:
    """The per-worker table as text lines."""
    lines = [f"{'worker':<24} {'jobs':>5} {'share':>6} {'busy s':>8} {'cpu s':>8}"]
    lines += [f"{s.worker:<24} {s.jobs:>5} {s.share:>6.1%} {s.busy_s:>8.1f} {s.cpu_s:>8.1f}"
              for s in shares]
    return lines


WORKERS_FILE = "dask-workers.csv"
"""Per-worker jobs and busy seconds of the last Dask run into ``DIR`` (:class:`WorkerShare`
columns)."""


def write_shares(out: Path, shares: Sequence[WorkerShare]) -> Path:
    """``DIR/dask-workers.csv`` (replaced by each run)."""
    path = out / WORKERS_FILE
    tmp = path.with_suffix(".csv.tmp")
    pd.DataFrame([asdict(s) for s in shares],
                 columns=[f.name for f in fields(WorkerShare)]).to_csv(tmp, index=False)
    tmp.replace(path)
    return path


def read_shares(out: Path) -> list[WorkerShare]:
    """The table :func:`write_shares` wrote (empty when the run had no Dask jobs)."""
    path = out / WORKERS_FILE
    if not path.is_file():
        return []
    df = pd.read_csv(path, dtype={"worker": str})
    return [WorkerShare(worker=r.worker, jobs=int(r.jobs), busy_s=float(r.busy_s),
                        cpu_s=float(r.cpu_s), share=float(r.share))
            for r in df.itertuples(index=False)]


