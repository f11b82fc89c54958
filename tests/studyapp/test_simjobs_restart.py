"""Matching-simulation jobs survive a server restart: a real ``crowdnav serve`` process is
killed (SIGKILL, no shutdown code) together with the job workers (a machine crash), then
started again on the same database. Job A is resumed by a new worker (the runs stored before
the crash are kept, not rerun) and finishes; job B, whose results folder was lost, is marked
failed with that reason."""

from __future__ import annotations

import os
import shutil
import signal
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx
import pandas as pd

from analysis.matching import FIELD_DIR
from crowdnav_base.processes import ManagedProcess
from studyapp.core.db import Database, make_engine
from studyapp.models import StudyProtocol, paper_protocol
from studyapp.models.simjobs import SimJob
from studyapp.services import simjobs as svc
from tests.factories import PASSWORD, SECRET, make_experimenter, make_study
from tests.servers import app_process, free_port, migrate_file, wait_for

JOB = {"seeds": 2, "bench_trials": 1, "bench_source": "synthetic"}


def field_runs(protocol: StudyProtocol, seeds: int = 2) -> int:
    """Field runs of a job: planners x the group assignments the study's schedule uses (the
    design service's) x seeds."""
    from studyapp.services.design import planned_assignments

    per_planner = sum(len(a) for a in planned_assignments(protocol).values())
    return len(protocol.conditions) * per_planner * seeds


@contextmanager
def _client(base: str) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=base, timeout=20) as c:
        r = c.post("/api/auth/login", json={"username": "alice", "password": PASSWORD})
        assert r.status_code == 200, r.text
        c.headers["X-CSRF-Token"] = r.json()["csrf_token"]
        yield c


def _row(database: Database, job_id: int) -> SimJob:
    with database.read() as s:
        row = s.get(SimJob, job_id)
        assert row is not None
        return row


def _app(db: Path, port: int, tmp: Path) -> ManagedProcess:
    return app_process(db_path=db, port=port, log_path=tmp / "app.log", secret_key=SECRET)


def test_restart_resumes_a_lost_job_and_fails_one_it_cannot(tmp_path: Path) -> None:
    db = migrate_file(tmp_path / "study.sqlite")
    database = Database(make_engine(f"sqlite:///{db}"))
    protocol = paper_protocol(seed=5).model_copy(update={"conditions": ["straight",
                                                                        "ped-linear"]})
    with database.write() as s:
        make_experimenter(s)
        a = make_study(s, protocol=protocol, name="A").id
        b = make_study(s, protocol=protocol, name="B").id
    port = free_port()
    app = _app(db, port, tmp_path).start()
    jobs: list[int] = []
    try:
        with _client(app.url) as c:
            ja = c.post(f"/api/studies/{a}/simjobs", json=JOB).json()["id"]
            jb = c.post(f"/api/studies/{b}/simjobs", json=JOB).json()["id"]
        jobs += [ja, jb]
        assert wait_for(lambda: _row(database, ja).done >= 3 and _row(database, jb).done >= 1,
                        timeout_s=90, every_s=0.3)
        app.kill()  # the server dies: no shutdown code runs
        for j in (ja, jb):
            pid = _row(database, j).pid
            assert pid is not None and svc.pid_alive(pid)  # the workers outlived it
            os.kill(pid, signal.SIGKILL)  # ... until the machine goes down too
            assert wait_for(lambda p=pid: not svc.pid_alive(p), timeout_s=10)
        before = _row(database, ja)
        assert before.status.value == "running" and before.attempts == 1
        parts = {p.name: p.stat().st_mtime_ns
                 for p in (Path(before.out_dir) / FIELD_DIR / "rows").glob("*.parquet")}
        assert len(parts) >= 3
        shutil.rmtree(_row(database, jb).out_dir)  # job B's results are lost

        app = _app(db, port, tmp_path).start()  # the restart
        with _client(app.url) as c:
            failed = c.get(f"/api/studies/{b}/simjobs/{jb}").json()
            assert failed["status"] == "failed", failed
            assert "folder" in failed["error"] and "gone" in failed["error"]
            assert wait_for(lambda: c.get(f"/api/studies/{a}/simjobs/{ja}").json()["status"]
                            in ("done", "failed"), timeout_s=120, every_s=0.5)
            done = c.get(f"/api/studies/{a}/simjobs/{ja}").json()
        assert done["status"] == "done", done
        assert done["attempts"] == 2 and done["done"] == done["total"] == field_runs(protocol) + 4
        after = Path(_row(database, ja).out_dir) / FIELD_DIR
        kept = {n: (after / "rows" / n).stat().st_mtime_ns for n in parts}
        assert kept == parts  # stored runs were not run again
        assert len(pd.read_parquet(after / "trials.parquet")) == field_runs(protocol) == 36
    finally:
        app.kill()
        for j in jobs:
            pid = _row(database, j).pid
            if pid is not None and svc.pid_alive(pid):
                os.kill(pid, signal.SIGKILL)
        database.dispose()


def test_clean_shutdown_requeues_and_the_next_start_resumes(tmp_path: Path) -> None:
    """A clean stop of the app stops its workers without cancelling: the job goes back to
    ``queued`` and the next app start resumes it to the end."""
    from studyapp.main import create_app
    from tests.factories import make_settings
    from tests.servers import serve

    db = migrate_file(tmp_path / "study.sqlite")
    settings = make_settings(db)
    first = create_app(settings)
    database: Database = first.state.database
    # one planner: a Williams design (the paper's counterbalances exactly two)
    protocol = paper_protocol(seed=9).model_copy(update={"conditions": ["straight"],
                                                         "counterbalancing": "williams"})
    with database.write() as s:
        make_experimenter(s)
        sid = make_study(s, protocol=protocol).id
    with serve(first) as url, _client(url) as c:
        # three times the other tests' job: the stop must come while it still has runs left,
        # also when this process is starved for seconds between two polls (a loaded machine)
        posted = c.post(f"/api/studies/{sid}/simjobs", json=JOB | {"seeds": 6})
        assert posted.status_code == 201, posted.text
        job = posted.json()["id"]
        assert wait_for(lambda: _row(database, job).done >= 2, timeout_s=60, every_s=0.1)
        pid = _row(database, job).pid
    # the server stopped cleanly: its worker stopped, the job waits for the next start
    assert pid is not None and not svc.pid_alive(pid)
    stopped = _row(database, job)
    assert stopped.status.value == "queued" and "resumes" in stopped.message
    assert 2 <= stopped.done < stopped.total == field_runs(protocol, seeds=6) + 2 == 36 + 2
    second = create_app(settings)
    with serve(second) as url, _client(url) as c:
        assert wait_for(lambda: c.get(f"/api/studies/{sid}/simjobs/{job}").json()["status"]
                        == "done", timeout_s=90, every_s=0.3)
        done = c.get(f"/api/studies/{sid}/simjobs/{job}").json()
    assert done["done"] == done["total"] == 38 and done["attempts"] == 2


def test_recover_replaces_a_silent_worker_and_fails_a_job_lost_too_often(
        tmp_path: Path) -> None:
    """``recover`` directly: a job whose worker process is alive but silent (no heartbeat
    for longer than STALE_AFTER_S) gets that process killed and a new worker; a job whose
    worker was lost MAX_LOST times is failed with that reason."""
    import datetime as dt
    import subprocess
    import sys

    from studyapp.models import utcnow
    from tests.factories import make_settings

    db = migrate_file(tmp_path / "study.sqlite")
    settings = make_settings(db)
    database = Database(make_engine(settings.db_url))
    protocol = paper_protocol(seed=1).model_copy(update={"conditions": ["straight"],
                                                         "counterbalancing": "williams"})
    # a stand-in for a hung worker: a live process with "simjob" on its command line
    hung = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)", "simjob"])
    workers = svc.Workers(settings)
    try:
        with database.write() as s:
            study = make_study(s, protocol=protocol)
            sid, key = study.id or 0, study.key
            old = utcnow() - dt.timedelta(seconds=svc.STALE_AFTER_S + 30)
            rows = [SimJob(study_id=sid, study_key=key, status=svc.SimJobStatus.running,
                           seeds=1, bench_trials=0, pid=pid, attempts=n, created_at=old,
                           started_at=old, heartbeat_at=old) for pid, n in
                    ((hung.pid, 1), (None, svc.MAX_LOST))]
            for r in rows:
                s.add(r)
            s.flush()
            for r in rows:
                r.out_dir = str(tmp_path / f"job-{r.id}")
                Path(r.out_dir).mkdir()
            s.commit()
            silent, lost = rows[0].id or 0, rows[1].id or 0
        assert svc.pid_alive(hung.pid)
        done = dict(svc.recover(database=database, workers=workers))
        assert done[silent] == "resumed" and done[lost].startswith("failed")
        assert hung.wait(timeout=10) == -signal.SIGKILL
        assert "lost 3 times" in _row(database, lost).error
        assert wait_for(lambda: _row(database, silent).status.value == "done", timeout_s=180,
                        every_s=0.3), _row(database, silent)
        # 1 planner x the 3 + 3 assignments of the schedule of seed 1 x 1 seed
        assert _row(database, silent).done == field_runs(protocol, seeds=1) == 6
    finally:
        hung.kill()
        workers.stop_all()
        database.dispose()
