"""Where the grid's jobs run: ``local`` (this process or a process pool) or ``dask``.

Both executors take the jobs still to run and two callables, ``run_one(job, trajectories)``
(one episode -> its row; :func:`analysis.bench.runner.run_named`) and ``store(row)`` (writes
the row's part file): rows are stored by this process as they arrive, so ``DIR/rows/``, resume
and ``trials.parquet`` are the same whatever ran the jobs, and workers need no access to
``DIR``.

Dask distributed (``executor="dask"``): without ``address`` a :class:`distributed.LocalCluster`
of ``workers`` single-threaded worker processes is started for the run; with it the run
connects to that scheduler. Each job is one task keyed by its job key (a job is submitted once,
so no row can be computed twice into the table). A task that raises is retried ``retries``
times; the tasks of a worker that dies are rescheduled on the others by the scheduler. The
progress bar counts finished jobs of the cluster and shows its current worker count.

Balance: the tasks have no Dask dependencies, so the scheduler queues them (its default
``distributed.scheduler.worker-saturation``, 1.1) and hands each to the next worker with a free
thread, a worker that joins later included. Tasks that took the scattered tracks as
arguments were, instead, each assigned to a worker when submitted, by the scheduler's guess of
the worker's backlog, and without work stealing they stayed there: on a 2-worker cluster one
worker ran 70-100 % of the jobs while the other idled (issue 22, ``docs/scale-out.md``). At the
end of a run the jobs, busy and CPU seconds per worker are logged and written to
``DIR/dask-workers.csv`` (:mod:`analysis.bench.shares`), with a warning when a worker's busy time is
below half the busiest worker's.

What workers need besides the code (``data``):

- ``scatter`` (default): this process loads each scene's pedestrian tracks once and sends
  them to every worker in a worker plugin (:class:`analysis.bench.dask_plugin.ShippedTracks`,
  one per scene, removed from the cluster at the end of the run); the official Social-GAN
  checkpoints (when this process has them) go to every worker once, by a worker plugin that
  writes them to a worker-local temporary folder and points ``CROWDNAV_SGAN_ROOT`` there (a
  worker started later, or restarted after a crash, gets them too). The project's own
  checkpoints are inside the installed package. No shared filesystem is needed.
- ``path``: each worker reads the dataset and checkpoints itself, from ``job.dataset_root`` or
  its own ``CROWDNAV_*`` settings: a path every worker has (a shared or copied folder).
"""

from __future__ import annotations

import logging
import time
import uuid
import zlib
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from contextlib import ExitStack
from pathlib import Path
from typing import TYPE_CHECKING, Any

from analysis.bench.jobs import Job
from analysis.bench.shares import (
    JobRecord,
    WorkerShare,
    format_shares,
    imbalance,
    worker_shares,
    write_shares,
)
from analysis.errors import BenchConfigError, BenchJobError

if TYPE_CHECKING:
    from analysis.bench.config import BenchConfig
    from planners.types import Trajectories

RunOne = Callable[..., dict[str, Any]]
"""``run_one(job)`` or ``run_one(job, trajectories)`` -> the job's result row."""
Store = Callable[[dict[str, Any]], None]
Load = Callable[[str, "str | None", int], "Trajectories"]
"""``load(scene, dataset_root, seed)`` -> the scene's tracks (scattered by ``dask``)."""

PLUGIN_NAME = "crowdnav-shipped-files"


# --------------------------------------------------------------------------- local


LOCAL_WORKER_CONFIG: dict[str, Any] = {
    # Dask's statistical profiler samples every worker thread's stack every 10 ms; an episode
    # is a tight Python loop, and the sampling cost it 20-25 % of its speed (measured:
    # docs/scale-out.md). A benchmark job needs no task profile.
    "distributed.worker.profile.enabled": False,
    # The nanny's default environment also sets MALLOC_TRIM_THRESHOLD_=65536, which turns off
    # glibc's adaptive mmap threshold: every numpy array over 128 KiB is then a fresh mmap and
    # page faults. Keep the thread limits (one thread per worker, as the forked pool's planners
    # run), leave malloc alone.
    "distributed.nanny.pre-spawn-environ": {
        "OMP_NUM_THREADS": 1, "MKL_NUM_THREADS": 1, "OPENBLAS_NUM_THREADS": 1},
    # Housekeeping timers of the scheduler, nannies and workers: an idle 2-worker cluster used
    # 9 % of a core with the defaults (event-loop tick 20 ms, memory monitor 100 ms, system
    # monitor 500 ms, work stealing every 100 ms), taken from the episodes on a machine whose
    # cores the workers fill; 1.5 % with these. Jobs are queued on the scheduler and handed to
    # a worker when it is free (run_dask submits them without Dask dependencies, so that they
    # are queued), so there is nothing to steal; a lost worker's jobs are rescheduled without
    # it.
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.scheduler.work-stealing": False,
}
"""Configuration of the workers of the local cluster ``--executor dask`` starts; for a cluster
of your own, start its workers the same way (``docs/scale-out.md``)."""


def one_thread_per_worker() -> None:
    """Limit a forked worker's native thread pools (BLAS, OpenMP, torch) to one thread: the
    setting Dask's nanny gives its workers (``OMP_NUM_THREADS=1``, ...), so that both executors
    run the same code the same way, and ``workers`` processes never oversubscribe as many
    cores."""
    import os
    import sys

    from threadpoolctl import threadpool_limits

    for var in LOCAL_WORKER_CONFIG["distributed.nanny.pre-spawn-environ"]:
        os.environ[var] = "1"  # for libraries loaded later in the worker
    threadpool_limits(1)  # the libraries already loaded (numpy's BLAS, OpenMP)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def run_local(todo: Sequence[Job], workers: int, *, run_one: RunOne, store: Store,
              bar: Any) -> None:
    """Run ``todo`` in this process (``workers == 1``) or in a pool of forked processes."""
    if workers == 1 or len(todo) <= 1:
        for j in todo:
            store(run_one(j))
            bar.update(1)
        return
    import multiprocessing as mp

    # fork keeps planners registered at run time (and the loaded modules) in the workers.
    methods = mp.get_all_start_methods()
    ctx = mp.get_context("fork" if "fork" in methods else None)
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                               initializer=one_thread_per_worker)
    try:
        futures: list[Future[dict[str, Any]]] = [pool.submit(run_one, j) for j in todo]
        stored: set[Future[dict[str, Any]]] = set()
        for fut in as_completed(futures):  # each result is stored as soon as it arrives
            if fut.exception() is not None:
                for other in futures:  # keep what else has finished, then fail
                    if other not in stored and other.done() and not other.cancelled() \
                            and other.exception() is None:
                        store(other.result())
                raise fut.exception()  # type: ignore[misc]
            store(fut.result())
            stored.add(fut)
            bar.update(1)
    except BaseException:
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


# --------------------------------------------------------------------------- dask


def shipped_files(root: Path | None) -> dict[str, bytes]:
    """Every file under ``root`` as relative path -> bytes (empty for None or a missing root)."""
    if root is None or not root.is_dir():
        return {}
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file()}


def connect(config: BenchConfig, stack: ExitStack) -> Any:
    """A :class:`distributed.Client` on ``config.address``, or on a local cluster of
    ``config.workers`` single-threaded worker processes (closed with ``stack``)."""
    from distributed import Client, LocalCluster

    if config.address is None:
        import dask

        # Set for the whole run (the scheduler runs in this process); the workers inherit it
        # (the nanny sends it to each worker it starts).
        stack.enter_context(dask.config.set(LOCAL_WORKER_CONFIG))
        cluster = stack.enter_context(LocalCluster(  # type: ignore[no-untyped-call]
            n_workers=config.workers, threads_per_worker=1, processes=True,
            dashboard_address=None, silence_logs=logging.ERROR))
        return stack.enter_context(Client(cluster))  # type: ignore[no-untyped-call]
    try:
        return stack.enter_context(
            Client(config.address, timeout=30))  # type: ignore[no-untyped-call]
    except OSError as exc:
        raise BenchConfigError(f"--address {config.address}: no Dask scheduler answered "
                               f"({exc})") from exc


def tracks_plugin_name(scene: str, dataset_root: str | None, seed: int, run: str) -> str:
    """The name of the worker plugin that carries one scene's tracks in run ``run`` (two runs on
    one cluster each have and remove their own)."""
    root = zlib.crc32(str(dataset_root).encode())
    return f"crowdnav-tracks-{scene}-{seed}-{root:08x}-{run}"


def _timed(run_one: RunOne, job: Job, tracks: str | None) -> tuple[dict[str, Any], JobRecord]:
    """What a task runs: ``run_one(job)``, or ``run_one(job, trajectories)`` with the tracks
    of the worker plugin named ``tracks``; returns the row and where and how long it ran."""
    from distributed import get_worker

    worker = get_worker()
    t0, c0 = time.perf_counter(), time.thread_time()
    if tracks is None:
        row = run_one(job)
    else:
        plugin = worker.plugins.get(tracks)
        if plugin is None:
            raise BenchJobError(f"{job.describe()}: worker {worker.name} has no plugin "
                                f"{tracks} (the scene's tracks)")
        row = run_one(job, plugin.tracks)  # type: ignore[attr-defined]
    record = JobRecord(worker=str(worker.name), busy_s=time.perf_counter() - t0,
                       cpu_s=time.thread_time() - c0)
    return row, record


def scheduler_saturation(client: Any) -> float:
    """The scheduler's ``distributed.scheduler.worker-saturation`` (inf: no task queuing)."""

    def read(dask_scheduler: Any) -> float:
        return float(dask_scheduler.WORKER_SATURATION)

    return float(client.run_on_scheduler(read))


def _unregister(client: Any, shipped: dict[Any, str]) -> None:
    """Take the tracks' plugins off the cluster (a cluster of your own outlives the run)."""
    for name in shipped.values():
        try:
            client.unregister_worker_plugin(name)
        except Exception as exc:  # a closing cluster may refuse; nothing to keep
            logging.getLogger(__name__).debug("unregister %s: %s", name, exc)


def run_dask(todo: Sequence[Job], config: BenchConfig, *, run_one: RunOne, store: Store,
             bar: Any, load: Load, log: Callable[[str], None]) -> list[WorkerShare]:
    """Run ``todo`` on a Dask cluster (module docstring); rows are stored as they arrive."""
    from distributed import as_completed as dask_completed

    with ExitStack() as stack:
        client = connect(config, stack)
        n_workers = len(client.nthreads())
        log(f"dask: {n_workers} workers at {client.scheduler.address}, data by {config.data}")
        saturation = scheduler_saturation(client)
        if saturation == float("inf"):
            log("dask: warning: the scheduler does not queue tasks "
                "(distributed.scheduler.worker-saturation: inf): every job is assigned to a "
                "worker when submitted, and workers may idle while others have a backlog")
        shipped: dict[tuple[str, str | None, int], str] = {}  # scene's tracks -> plugin name
        stack.callback(_unregister, client, shipped)
        if config.data == "scatter":
            from analysis.bench.dask_plugin import ShippedTracks
            from planners.paths import ENV_SGAN, sgan_models_root

            run = uuid.uuid4().hex[:12]
            for j in todo:
                where = (j.trial.scene, j.dataset_root, j.base_seed)
                if where not in shipped:
                    name = tracks_plugin_name(*where, run)
                    client.register_plugin(ShippedTracks(load(*where)), name=name)
                    shipped[where] = name
            sgan = shipped_files(sgan_models_root())
            if sgan:
                from analysis.bench.dask_plugin import ShippedFiles

                client.register_plugin(ShippedFiles({ENV_SGAN: sgan}), name=PLUGIN_NAME)
        futures = {}
        for j in todo:
            tracks = shipped.get((j.trial.scene, j.dataset_root, j.base_seed))
            # no Dask dependency (module docstring): the scheduler queues these tasks and
            # hands each to the next worker with a free thread
            fut = client.submit(_timed, run_one, j, tracks, key=f"bench-{j.key}",
                                retries=config.retries)
            futures[fut] = j
        shown = time.monotonic()
        records: list[JobRecord] = []
        for fut in dask_completed(list(futures)):  # type: ignore[no-untyped-call]
            # only an error or a cancellation fails the grid: a finished result that a killed
            # worker took with it reads "lost"/"pending" here, and result() waits while the
            # scheduler recomputes it elsewhere
            if fut.status in ("error", "cancelled"):
                failure = _failure(fut, futures[fut])
                client.cancel([f for f in futures if not f.done()])
                raise failure
            row, record = fut.result()
            store(row)
            records.append(record)
            bar.update(1)
            if time.monotonic() - shown > 1.0:  # the cluster's size, at most once a second
                bar.set_postfix(workers=len(client.nthreads()), refresh=False)
                shown = time.monotonic()
        shares = worker_shares(records, [str(w["name"]) for w in
                                         client.scheduler_info()["workers"].values()])
    write_shares(config.out_dir, shares)
    for line in format_shares(shares):
        log(f"dask: {line}")
    warning = imbalance(shares)
    if warning:
        log(f"dask: {warning}")
    return shares


def _failure(fut: Any, job: Job) -> BaseException:
    """The error of a failed task: the job's own BenchJobError, or one naming the job."""
    try:
        exc = fut.exception()
    except BaseException as err:  # a cancelled future raises instead of returning
        exc = err
    if isinstance(exc, BenchJobError):
        return exc
    return BenchJobError(f"{job.describe()} failed on the cluster: {type(exc).__name__}: {exc}")
