"""The matching-simulation worker's body (``crowdnav simjob run JOB_ID``): take a queued job of
:mod:`studyapp.services.simjobs`, run :func:`analysis.matching.run_matching` with a progress
thread that writes the counts and the heartbeat (and turns a cancel into SIGTERM), and record
how it ended. The job's states and the app side (start, cancel, recovery) are in
:mod:`studyapp.services.simjobs`.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from contextlib import suppress
from typing import TYPE_CHECKING, Any

from crowdnav_base.signals import Terminated, sigterm_as_interrupt
from studyapp.errors import NotFound
from studyapp.models import utcnow
from studyapp.models.simjobs import LIVE_JOB_STATES, SimJob, SimJobStatus
from studyapp.services.simjobs import (
    HEARTBEAT_S,
    finish_job,
    job_study,
    matching_config,
    pid_alive,
)

if TYPE_CHECKING:
    from analysis.matching import MatchingConfig
    from studyapp.core.db import Database


class _Beat(threading.Thread):
    """The worker's progress thread: counts stored runs, writes progress and heartbeat, and
    turns a cancel flag set in the database into SIGTERM to its own process."""

    def __init__(self, database: Database, job_id: int, config: MatchingConfig) -> None:
        super().__init__(name=f"simjob-{job_id}-beat", daemon=True)
        from analysis.matching import bench_config

        self.database, self.job_id, self.config = database, job_id, config
        self.phase = "field"
        self.stop_event = threading.Event()
        self._signalled = False
        bc = bench_config(config)
        if bc is not None:
            from analysis.bench import plan_jobs

            self._bench: Any = plan_jobs(bc)
        else:
            self._bench = None

    def beat(self) -> bool:
        """One progress write; whether a cancel was requested."""
        from analysis.matching import progress_counts

        done, total = progress_counts(self.config, self._bench)
        with self.database.write() as s:
            job = s.get(SimJob, self.job_id)
            if job is None:
                return False
            job.done, job.total, job.phase = done, total, self.phase
            job.heartbeat_at = utcnow()
            cancel = job.cancel_requested
            s.commit()
        return cancel

    def run(self) -> None:
        while not self.stop_event.wait(HEARTBEAT_S):
            try:
                if self.beat() and not self._signalled:
                    self._signalled = True
                    os.kill(os.getpid(), signal.SIGTERM)
            except Exception as exc:  # a busy database: try again next beat
                print(f"simjob {self.job_id}: progress not written: {exc}", file=sys.stderr)


def _take(database: Database, job_id: int) -> MatchingConfig | int:
    """Mark the job running in this process; its config, or the exit status when there is
    nothing to run."""
    from analysis.matching import MatchingError

    with database.write() as s:
        job = s.get(SimJob, job_id)
        if job is None:
            raise NotFound(f"simulation job {job_id} not found")
        if job.status not in LIVE_JOB_STATES:
            print(f"simjob {job_id}: already {job.status.value}; nothing to do")
            return 0
        if pid_alive(job.pid) and job.pid != os.getpid():
            print(f"simjob {job_id}: worker {job.pid} is running it; nothing to do")
            return 0
        study = job_study(s, job.study_id)
        try:
            config = matching_config(job, study)
        except MatchingError as exc:
            finish_job(job, SimJobStatus.failed, "failed: the protocol cannot be simulated",
                    error=str(exc))
            s.commit()
            return 1
        job.status, job.pid, job.attempts = SimJobStatus.running, os.getpid(), job.attempts + 1
        job.synthetic = config.synthetic
        job.started_at = job.started_at or utcnow()
        job.heartbeat_at = utcnow()
        job.message = f"running (worker {os.getpid()}, start {job.attempts})"
        s.commit()
    return config


def ended_by(exc: BaseException, *, terminated: bool) -> tuple[SimJobStatus, str, str]:
    """How a run that raised ``exc`` ended: ``queued`` (stopped; :func:`_settle` makes it
    ``cancelled`` or ``queued``) for the interrupt of a SIGTERM, and for any error raised
    after a SIGTERM came (``terminated``): clean-up cut short between two steps fails with its
    own error (e.g. ``cannot join thread before it is started``), and that is the stop, not a
    failure of the job. Otherwise ``failed`` with the error."""
    if isinstance(exc, KeyboardInterrupt) or terminated:
        return SimJobStatus.queued, "", ""
    error = f"{type(exc).__name__}: {exc}"
    return SimJobStatus.failed, "failed: " + error, error


def _run(database: Database, job_id: int, config: MatchingConfig,
         term: Terminated) -> tuple[SimJobStatus, str, str]:
    """Run the job with its progress thread: (status, message, error); ``queued`` when a
    SIGTERM stopped it (see :func:`ended_by`)."""
    from analysis.matching import run_matching

    beat: _Beat | None = None
    try:
        beat = _Beat(database, job_id, config)
        beat.beat()
        beat.start()

        def on_phase(phase: str, beat: _Beat = beat) -> None:
            beat.phase = phase

        result = run_matching(config, on_phase=on_phase,
                              log=lambda m: print(f"simjob {job_id}: {m}", flush=True))
    except (KeyboardInterrupt, Exception) as exc:  # cancelled, stopped with the app, failed
        if term.received and not isinstance(exc, KeyboardInterrupt):
            print(f"simjob {job_id}: stopping on SIGTERM raised {type(exc).__name__}: {exc}",
                  file=sys.stderr, flush=True)
        return ended_by(exc, terminated=term.received)
    finally:
        if beat is not None:
            beat.stop_event.set()
            beat.join(timeout=5)
    why = "as asked" if config.bench_source == "synthetic" else "no ETH/UCY data"
    return SimJobStatus.done, (
        f"done: {result.n_run} runs now, {result.n_skipped} stored before"
        + (f"; benchmark on the synthetic scene ({why})"
           if config.synthetic and config.bench_per_scenario else "")), ""


def _settle(database: Database, job_id: int, config: MatchingConfig,
            ended: tuple[SimJobStatus, str, str]) -> None:
    """Record how the run ended: summarise partial results, final counts, final state (a
    job this process no longer holds is left as it is)."""
    from analysis.matching import collect, progress_counts

    status, message, error = ended
    if status is not SimJobStatus.done:
        with suppress(Exception):  # the end is recorded whatever the folder holds
            collect(config)
    counts: tuple[int, int] | None = None
    with suppress(Exception):  # a broken folder: the last counts written stay
        counts = progress_counts(config)
    with database.write() as s:
        job = s.get(SimJob, job_id)
        if job is None or job.pid != os.getpid():
            return
        if counts is not None:
            job.done, job.total = counts
        if status is SimJobStatus.queued:
            if job.cancel_requested:
                finish_job(job, SimJobStatus.cancelled,
                        f"cancelled after {job.done} of {job.total} runs; those are kept")
            else:
                job.status, job.pid = SimJobStatus.queued, None
                job.message = (f"stopped with the app after {job.done} of {job.total} runs; "
                               "resumes at its next start")
        else:
            finish_job(job, status, message, error)
        s.commit()


def run_worker(*, database: Database, job_id: int) -> int:
    """The worker's body (``crowdnav simjob run JOB_ID``): take the job, run it, record how
    it ended. Returns the exit status (0 also for a cancelled job, 1 for a failed one).

    SIGTERM (a cancel, seen by the progress thread, or the app's shutdown) stops the run;
    once it has, further SIGTERMs are ignored until the end is recorded."""
    config: MatchingConfig | int = 0
    ended: tuple[SimJobStatus, str, str] = (SimJobStatus.queued, "", "")
    with sigterm_as_interrupt() as term:  # SIGTERM: KeyboardInterrupt in this (main) thread
        try:
            config = _take(database, job_id)
            if not isinstance(config, int):
                ended = _run(database, job_id, config, term)
        except KeyboardInterrupt:
            pass  # before the run began: settled below if this process had taken the job
    if isinstance(config, int):
        return config
    previous = signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        _settle(database, job_id, config, ended)
    finally:
        signal.signal(signal.SIGTERM, previous)
    return 1 if ended[0] is SimJobStatus.failed else 0
