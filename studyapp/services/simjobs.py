"""Matching-simulation jobs: start, list, read, cancel; the worker processes; start-up recovery.

A job runs :func:`analysis.matching.run_matching` for a study's protocol in a separate
worker process, ``crowdnav simjob run JOB_ID`` (its body: :mod:`studyapp.matching_worker`;
the database URL in ``CROWDNAV_DB_URL``, never on the command line), started by the app
(:class:`Workers`) in its own process session. The results go to
``<data dir>/simjobs/job-<id>/`` (:func:`jobs_root`).

States: ``queued`` (written, no worker running it) -> ``running`` (a worker took it; it
writes ``done`` / ``total`` / ``phase`` and ``heartbeat_at`` every :data:`HEARTBEAT_S`) ->
``done``, ``cancelled`` or ``failed``. One live (queued or running) job per study
(``study_key``, every version): a second start is :class:`Conflict` (409).

Cancel: ``cancel_requested`` is set; the worker's progress thread sees it within
:data:`HEARTBEAT_S` (from any app process) and sends its own process one SIGTERM; the worker
stops, keeps and summarises its partial results, and marks the job ``cancelled`` (a job
without a live worker is marked at once).

App shutdown: the app's own workers get SIGTERM without a cancel; they go back to ``queued``
("resumes at the next start"). Start-up (:func:`recover`): a live job whose worker is gone (no
such process, or no heartbeat for :data:`STALE_AFTER_S`) is resumed by a new worker (both parts
skip the runs already stored) unless it cannot be: its folder is gone, or its worker was lost
:data:`MAX_LOST` times; then it is marked ``failed`` with the reason. Never silently lost.
"""

from __future__ import annotations

import datetime as dt
import os
import secrets
import signal
import subprocess
import threading
from contextlib import suppress
from pathlib import Path
from typing import TYPE_CHECKING, cast

from sqlmodel import Session, col, select

from studyapp.core.config import DB_URL_ENV, Settings
from studyapp.errors import Conflict, Invalid, NotFound
from studyapp.models import Study, utcnow
from studyapp.models.simjobs import (
    LIVE_JOB_STATES,
    SimJob,
    SimJobCreate,
    SimJobPublic,
    SimJobStatus,
    SimSummaryRow,
)
from studyapp.services.common import get_or_404

if TYPE_CHECKING:
    from analysis.matching import MatchingConfig
    from studyapp.core.db import Database

__all__ = ["HEARTBEAT_S", "MAX_LOST", "STALE_AFTER_S", "Workers", "cancel_job", "get_job",
           "jobs_root", "latest_finished", "list_jobs", "live_job", "matching_config",
           "finish_job", "job_study", "pid_alive", "recover", "start_job", "to_public"]

DB_ENV = DB_URL_ENV[0]
"""The environment variable that hands the worker its database URL (the others are cleared)."""
HEARTBEAT_S = 1.0
STALE_AFTER_S = 60.0
MAX_LOST = 3
WORKER_COMMAND = "simjob"


def jobs_root(settings: Settings) -> Path:
    """Where job folders go: ``<data dir>/simjobs`` (the SQLite file's folder)."""
    return settings.data_dir() / "simjobs"


def job_study(session: Session, study_id: int) -> Study:
    return get_or_404(session, Study, study_id, "study")


def matching_config(job: SimJob, study: Study) -> MatchingConfig:
    """The :class:`analysis.matching.MatchingConfig` of ``job`` (``study`` is its version): the
    field part runs the assignments of the groups the study's schedule uses."""
    from analysis.matching import BenchSource, MatchingConfig, MatchingError
    from studyapp.services.design import planned_assignments

    proto = study.get_protocol()
    try:
        assignments = planned_assignments(proto)
    except Invalid as exc:  # no schedule, so no assignments to simulate
        raise MatchingError(f"protocol: its sessions cannot be scheduled: {exc}") from None
    return MatchingConfig(planners=tuple(proto.conditions), scenarios=tuple(proto.scenarios),
                          out=job.out_dir, seeds=job.seeds, bench_per_scenario=job.bench_trials,
                          base_seed=proto.seed,
                          bench_source=cast(BenchSource, job.bench_source),
                          camera=job.camera,
                          assignments=assignments)


# --------------------------------------------------------------------------- reading
def to_public(job: SimJob) -> SimJobPublic:
    """The job with its summary rows (read from its folder's ``summary.csv`` when there)."""
    from analysis.matching import load_summary

    rows: list[SimSummaryRow] = []
    if job.out_dir and Path(job.out_dir).is_dir():
        df = load_summary(job.out_dir)
        df = df.astype(object).where(df.notna(), None)
        rows = [SimSummaryRow.model_validate(r) for r in df.to_dict(orient="records")]
    return SimJobPublic.model_validate({**job.model_dump(), "summary": rows})


def list_jobs(*, session: Session, study_id: int) -> list[SimJob]:
    """The jobs of the study (every version), newest first."""
    study = job_study(session, study_id)
    return list(session.exec(select(SimJob).where(SimJob.study_key == study.key)
                             .order_by(col(SimJob.id).desc())))


def get_job(*, session: Session, study_id: int, job_id: int) -> SimJob:
    """Job ``job_id`` of the study (404 when it is another study's)."""
    study = job_study(session, study_id)
    job = session.get(SimJob, job_id)
    if job is None or job.study_key != study.key:
        raise NotFound(f"simulation job {job_id} not found in study {study_id}")
    return job


def live_job(*, session: Session, study_key: str) -> SimJob | None:
    return session.exec(select(SimJob).where(SimJob.study_key == study_key,
                                             col(SimJob.status).in_(LIVE_JOB_STATES))).first()


def latest_finished(*, session: Session, study_id: int) -> SimJob | None:
    """The study's newest ``done`` job (None without one)."""
    study = job_study(session, study_id)
    return session.exec(select(SimJob).where(SimJob.study_key == study.key,
                                             SimJob.status == SimJobStatus.done)
                        .order_by(col(SimJob.id).desc())).first()


# --------------------------------------------------------------------------- processes
def pid_alive(pid: int | None) -> bool:
    """Whether ``pid`` is a running (not zombie) process; on Linux also that it is a
    ``simjob`` worker (a recycled pid is not)."""
    if not pid or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    proc = Path(f"/proc/{pid}")
    if proc.is_dir():
        try:
            state = (proc / "stat").read_text().rsplit(")", 1)[1].split()[0]
            cmdline = (proc / "cmdline").read_bytes().split(b"\0")
        except OSError:
            return False
        return state not in ("Z", "X") and WORKER_COMMAND.encode() in cmdline
    return True


class Workers:
    """The worker processes one app started (``app.state.simjobs``): launched with
    :meth:`launch`, reaped by a thread each, sent SIGTERM by :meth:`stop_all` at shutdown."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self._procs: dict[int, subprocess.Popen[bytes]] = {}
        self._lock = threading.Lock()

    def launch(self, job: SimJob) -> int:
        """Start ``crowdnav simjob run <id>`` for ``job``; returns its pid."""
        from crowdnav_base.processes import crowdnav_argv

        folder = Path(job.out_dir)
        folder.mkdir(parents=True, exist_ok=True)
        env = {k: v for k, v in os.environ.items() if k not in DB_URL_ENV}
        env[DB_ENV] = self.settings.db_url
        with open(folder / "worker.log", "ab") as log:
            proc = subprocess.Popen(crowdnav_argv(WORKER_COMMAND, "run", str(job.id)), env=env,
                                    stdin=subprocess.DEVNULL, stdout=log,
                                    stderr=subprocess.STDOUT, start_new_session=True)
        with self._lock:
            self._procs[job.id or 0] = proc
        threading.Thread(target=proc.wait, name=f"simjob-{job.id}-reaper", daemon=True).start()
        return proc.pid

    def running(self) -> dict[int, int]:
        """job id -> pid of this app's workers still running."""
        with self._lock:
            return {j: p.pid for j, p in self._procs.items() if p.poll() is None}

    def stop_all(self, timeout_s: float = 10.0) -> None:
        """SIGTERM to every running worker (each goes back to ``queued``), then wait."""
        with self._lock:
            procs = [p for p in self._procs.values() if p.poll() is None]
        for p in procs:
            p.send_signal(signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                p.kill()


# --------------------------------------------------------------------------- changes
def start_job(*, session: Session, study_id: int, data: SimJobCreate, actor: str,
              settings: Settings, workers: Workers) -> SimJob:
    """Create a job for the study's protocol and start its worker.

    409 while another job of the study is queued or running; 422 (``conditions`` or
    ``scenarios``) when the protocol cannot be simulated.
    """
    from analysis.matching import MatchingError

    study = job_study(session, study_id)
    other = live_job(session=session, study_key=study.key)
    if other is not None:
        raise Conflict(f"simulation job {other.id} of this study is {other.status.value}; "
                       "one job at a time per study: wait for it or cancel it")
    job = SimJob(study_id=study.id or 0, study_key=study.key, seeds=data.seeds,
                 bench_trials=data.bench_trials, bench_source=data.bench_source,
                 camera=data.camera,
                 created_by=actor, created_at=utcnow(), message="waiting for its worker")
    session.add(job)
    session.flush()
    # a random suffix: two databases (or a re-created one) sharing a data folder never share
    # a job folder
    job.out_dir = str((jobs_root(settings) / f"job-{job.id}-{secrets.token_hex(4)}").resolve())
    try:
        config = matching_config(job, study)
    except MatchingError as exc:
        field, _, reason = str(exc).partition(": ")
        raise Invalid(reason or str(exc), field=field if field in ("scenarios", "planners")
                      else "protocol", loc=("protocol",)) from None
    job.synthetic = config.synthetic
    session.commit()
    session.refresh(job)
    workers.launch(job)
    return job


def finish_job(job: SimJob, status: SimJobStatus, message: str, error: str = "") -> None:
    job.status = status
    job.message = message[:2000]
    job.error = error[:4000]
    job.pid = None
    job.finished_at = utcnow()


def _collect_quietly(job: SimJob, study: Study) -> None:
    """Summarise the stored runs of an ended job (best effort: a broken folder is noted by
    the caller's message, not raised)."""
    from analysis.matching import collect

    with suppress(Exception):  # the job's end is recorded whatever its folder holds
        if Path(job.out_dir).is_dir():
            collect(matching_config(job, study))


def cancel_job(*, session: Session, study_id: int, job_id: int) -> SimJob:
    """Cancel a live job: its worker stops and marks it ``cancelled`` (partial results kept);
    one without a live worker is marked now. 409 for a job that has ended."""
    job = get_job(session=session, study_id=study_id, job_id=job_id)
    if job.status not in LIVE_JOB_STATES:
        raise Conflict(f"simulation job {job_id} has ended ({job.status.value})")
    job.cancel_requested = True
    if pid_alive(job.pid):  # its progress thread sees the flag within HEARTBEAT_S
        job.message = "cancelling: the worker is stopping"
        session.commit()
    else:
        _collect_quietly(job, job_study(session, job.study_id))
        finish_job(job, SimJobStatus.cancelled, "cancelled (no worker was running it); its "
                "stored runs are kept")
        session.commit()
    session.refresh(job)
    return job


def _stale(job: SimJob, now: dt.datetime) -> bool:
    beat = job.heartbeat_at or job.started_at
    return beat is not None and (now - beat).total_seconds() > STALE_AFTER_S


def recover(*, database: Database, workers: Workers) -> list[tuple[int, str]]:
    """At app start: resume or fail every live job whose worker is gone (see the module
    docstring); returns (job id, what was done) for each one handled."""
    done: list[tuple[int, str]] = []
    now = utcnow()
    with database.write() as session:
        jobs = list(session.exec(select(SimJob).where(col(SimJob.status).in_(LIVE_JOB_STATES))))
        for job in jobs:
            if pid_alive(job.pid):
                if not _stale(job, now):
                    continue  # its worker is still at work (it outlived an app that was killed)
                pid = job.pid
                assert pid is not None and pid > 0  # (pid_alive): never 0, the process group
                with suppress(ProcessLookupError):  # alive but silent: hung, replace it
                    os.kill(pid, signal.SIGKILL)
            lost = job.status is SimJobStatus.running  # queued: stopped cleanly, or never ran
            reason = ""
            if job.cancel_requested:
                _collect_quietly(job, job_study(session, job.study_id))
                finish_job(job, SimJobStatus.cancelled, "cancelled; its worker ended before "
                        "marking it")
                done.append((job.id or 0, "cancelled"))
                continue
            if job.attempts > 0 and not Path(job.out_dir).is_dir():
                reason = f"its results folder {job.out_dir} is gone, nothing to resume"
            elif lost and job.attempts >= MAX_LOST:
                reason = f"its worker was lost {job.attempts} times"
            if reason:
                finish_job(job, SimJobStatus.failed, "failed at app start-up: " + reason,
                        error=reason)
                done.append((job.id or 0, "failed: " + reason))
                continue
            job.status = SimJobStatus.queued
            job.pid = None
            job.message = ("resumed at app start-up: its worker was gone; stored runs are "
                           "kept" if lost else "resumed at app start-up")
            session.commit()
            session.refresh(job)
            workers.launch(job)
            done.append((job.id or 0, "resumed"))
        session.commit()
    return done
