"""The study app on a real PostgreSQL server (``CROWDNAV_TEST_PG_URL``, started by ``.ci/run``):
migrations up and down, the write path's lock, two app processes rating at once, the audit chain.

The rest of the study-app suite runs on PostgreSQL too through the ``db_backend`` parameter
(tests/studyapp/conftest.py)."""

from __future__ import annotations

import asyncio
import threading
import time

import numpy as np
import pytest
from sqlalchemy import inspect, text

from studyapp.benchmarks import loadtest
from studyapp.core import migrate
from studyapp.core.db import Database, make_engine
from studyapp.errors import DatabaseBusy
from studyapp.services import audit
from tests.studyapp.pg import PG_ENV, pg_server_url

pytestmark = pytest.mark.skipif(pg_server_url() is None,
                                reason=f"no PostgreSQL server ({PG_ENV} unset)")
AUDIT_KEY = "k" * 40


def _types(url: str) -> set[str]:
    engine = make_engine(url)
    try:
        with engine.connect() as c:
            return set(c.execute(text("SELECT typname FROM pg_type t JOIN pg_namespace n ON "
                                      "n.oid = t.typnamespace WHERE n.nspname = 'public' "
                                      "AND t.typtype = 'e'")).scalars())
    finally:
        engine.dispose()


def _tables(url: str) -> set[str]:
    engine = make_engine(url)
    try:
        return set(inspect(engine).get_table_names())
    finally:
        engine.dispose()


def test_migrations_up_down_up(pg_databases):
    url = pg_databases.empty()
    migrate.upgrade(url)
    engine = make_engine(url)
    assert migrate.current_revision(engine) == migrate.head_revision()
    engine.dispose()
    assert {"audit_log", "rating", "participant", "robot_run"} <= _tables(url)
    assert {"role", "runstate"} <= _types(url)
    migrate.downgrade(url, "base")
    assert _tables(url) <= {"alembic_version"} and _types(url) == set()  # nothing left behind
    migrate.upgrade(url)  # and again: no type "already exists"
    assert "rating" in _tables(url)


def test_write_sessions_take_turns_across_connections(pg_databases):
    """The advisory lock: a second writer waits for the first's commit, or is DatabaseBusy."""
    url = pg_databases.create()
    patient, hasty = Database(make_engine(url)), Database(make_engine(url, busy_timeout_ms=200))
    inside = threading.Event()
    spans: list[tuple[str, float, float]] = []

    def hold(db: Database, name: str, hold_s: float) -> None:
        with db.write() as s:
            s.execute(text("SELECT 1"))
            t0 = time.monotonic()
            inside.set()
            time.sleep(hold_s)
            s.commit()
            spans.append((name, t0, time.monotonic()))

    # the first holds 2 s: the hasty writer's 200 ms try falls inside it on a loaded machine
    # too, the patient one's 5 s busy time-out outlasts it
    first = threading.Thread(target=hold, args=(patient, "first", 2.0))
    first.start()
    inside.wait(10)
    with pytest.raises(DatabaseBusy, match="within 200 ms"), hasty.write() as s:
        s.execute(text("SELECT 1"))
    hold(patient, "second", 0.0)
    first.join()
    (_, _, end1), (_, start2, _) = sorted(spans, key=lambda x: x[1])
    assert start2 >= end1  # the second writer got in only after the first committed
    with patient.read() as s:  # reads never wait
        assert s.execute(text("SELECT 1")).scalar_one() == 1
    patient.dispose()
    hasty.dispose()


def test_two_app_processes_rate_at_once(pg_databases, monkeypatch):
    """Every submission sent to both uvicorn processes at the same time: each stored once,
    one audit entry each, and the chain verifies."""
    monkeypatch.setenv("CROWDNAV_AUDIT_KEY", AUDIT_KEY)
    url = pg_databases.create()
    db = Database(make_engine(url), audit_key=AUDIT_KEY.encode())
    unique = loadtest.seed(db, 120)
    ports = [loadtest.free_port(), loadtest.free_port()]
    procs = [loadtest.start_server(url, port) for port in ports]
    try:
        for port, proc in zip(ports, procs, strict=True):
            loadtest.wait_ready(port, proc, 60)

        async def both() -> list[loadtest.Outcome]:
            return await asyncio.gather(*(
                loadtest.drive(port, jobs, 4, rate=None, duration_s=120,
                               rng=np.random.default_rng(0))
                for port, jobs in zip(ports, (unique, unique[::-1]), strict=True)))

        outcomes = asyncio.run(both())
    finally:
        for proc in procs:
            proc.terminate()
        for proc in procs:
            proc.wait(timeout=30)
    for out in outcomes:
        assert len(out.sent) == len(unique) and out.codes == {200: len(unique)}, out.codes
        assert not out.errors
    rows, n_audit = loadtest.stored(db)
    assert set(rows) == {str(j.body["client_submission_id"]) for j in unique}
    assert set(rows.values()) == {1}  # nothing doubled
    assert n_audit == len(unique)
    with db.read() as s:
        check = audit.verify_chain(session=s)
    # the hash chain holds: every row links to the one before, ids without gaps, across both
    # processes' appends (the advisory lock makes them one sequence)
    assert check.first_broken_id is None and check.rows > n_audit, check
    db.dispose()


def test_loadtest_reports_both_backends(pg_databases, capsys):
    code = loadtest.run(loadtest.LoadtestConfig(requests=60, clients=4, duration_s=30,
                                                pg_url=pg_databases.server_url, servers=2))
    out = capsys.readouterr().out
    assert code == 0, out
    table = out[out.index("backend"):].splitlines()
    assert [line.split()[0] for line in table[1:3]] == ["sqlite", "postgresql"]
    assert all(line.split()[-1] == "OK" for line in table[1:3])
