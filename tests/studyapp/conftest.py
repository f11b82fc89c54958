"""Shared study-app fixtures (documented in docs/studyapp.md).

- ``fast_argon2`` (autouse): argon2id with minimal cost parameters (hashes stay real).
- ``migrated_template``: a head-revision SQLite file, migrated once per test session.
- ``db_path``: a fresh migrated database file in ``tmp_path`` (copied from the template).
- ``settings``: :class:`Settings` on ``db_path`` (fixed secret).
- ``app``: ``create_app(settings)``; ``database``: its :class:`Database`.
- ``client``: a ``TestClient`` on ``app`` (lifespan run).
- ``admin`` / ``admin_client``: an admin account and a client logged in as it, with the
  ``X-CSRF-Token`` header set for JSON writes.
- ``seeded``: a paper study with a started session of 6 participants (:class:`Seeded`).
- ``live_server``: the same ``app`` served by a real uvicorn on 127.0.0.1 (free port) in a
  thread (:func:`tests.servers.serve`); yields the base URL.
- HTML console: ``web_accounts`` (accounts ``exp`` and ``obs``), ``anon`` (a client without a
  login, the accounts exist), ``console`` (a :class:`tests.factories.Console` logged in as
  ``exp``).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest
from argon2 import PasswordHasher
from fastapi import FastAPI
from fastapi.testclient import TestClient

from studyapp.core import security
from studyapp.core.config import Settings
from studyapp.core.db import Database
from studyapp.main import create_app
from studyapp.models import Experimenter
from tests.factories import (
    PASSWORD,
    Console,
    Seeded,
    add_console_accounts,
    login,
    make_experimenter,
    make_settings,
    migrated_db,
    seed_study,
    sqlite_url,
)
from tests.servers import serve
from tests.studyapp.pg import PgDatabases, pg_server_url


@pytest.fixture(autouse=True)
def fast_argon2(monkeypatch: pytest.MonkeyPatch) -> None:
    """Real argon2id with minimal cost parameters, so account tests stay fast."""
    monkeypatch.setattr(security, "_hasher",
                        PasswordHasher(time_cost=1, memory_cost=1024, parallelism=1))


@pytest.fixture(scope="session")
def migrated_template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return migrated_db(tmp_path_factory.mktemp("template") / "template.sqlite")


@pytest.fixture
def db_path(tmp_path: Path, migrated_template: Path) -> Path:
    return migrated_db(tmp_path / "study.sqlite", template=migrated_template)


# --------------------------------------------------------------------------- backends
def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    """``db_backend``: sqlite, plus postgresql when :data:`PG_ENV` is set, for every test that
    does not ask for the SQLite file itself (``db_path``)."""
    if "db_backend" not in metafunc.fixturenames:
        return
    backends = ["sqlite"]
    if pg_server_url() and "db_path" not in metafunc.fixturenames:
        backends.append("postgresql")
    metafunc.parametrize("db_backend", backends, indirect=True)


@pytest.fixture
def db_backend(request: pytest.FixtureRequest) -> str:
    return str(getattr(request, "param", "sqlite"))


@pytest.fixture(scope="session")
def pg_databases(worker_id: str) -> Iterator[PgDatabases | None]:
    """Fresh PostgreSQL databases cloned from one migrated template (None without a server)."""
    url = pg_server_url()
    if url is None:
        yield None
        return
    dbs = PgDatabases(url, prefix=f"crowdnav_{worker_id}_{os.getpid()}")
    try:
        yield dbs
    finally:
        dbs.close()


@pytest.fixture
def db_url(db_backend: str, request: pytest.FixtureRequest,
           pg_databases: PgDatabases | None) -> Iterator[str]:
    """The test's database: a migrated SQLite file (``db_path``) or a fresh PostgreSQL one."""
    if db_backend == "sqlite":
        yield sqlite_url(request.getfixturevalue("db_path"))
        return
    assert pg_databases is not None
    url = pg_databases.create()
    try:
        yield url
    finally:
        pg_databases.drop(url)


@pytest.fixture
def settings(db_url: str, tmp_path: Path) -> Settings:
    return make_settings(tmp_path / "unused.sqlite", db_url=db_url)


@pytest.fixture
def app(settings: Settings) -> FastAPI:
    return create_app(settings)


@pytest.fixture
def database(app: FastAPI) -> Database:
    return app.state.database


@pytest.fixture
def client(app: FastAPI) -> Iterator[TestClient]:
    with TestClient(app) as c:
        yield c


@pytest.fixture
def admin(database: Database) -> Experimenter:
    with database.write() as s:
        return make_experimenter(s)


@pytest.fixture
def admin_client(client: TestClient, admin: Experimenter) -> TestClient:
    r = client.post("/api/auth/login", json={"username": admin.username, "password": PASSWORD})
    assert r.status_code == 200, r.text
    client.headers["X-CSRF-Token"] = r.json()["csrf_token"]
    return client


@pytest.fixture
def seeded(database: Database) -> Seeded:
    with database.write() as s:
        return seed_study(s)


@pytest.fixture
def live_server(app: FastAPI) -> Iterator[str]:
    with serve(app) as url:
        yield url


# --------------------------------------------------------------------------- console (HTML)
@pytest.fixture
def web_accounts(database: Database) -> None:
    add_console_accounts(database)


@pytest.fixture
def anon(client: TestClient, web_accounts: None) -> TestClient:
    """A client without a login (the accounts exist)."""
    return client


@pytest.fixture
def console(anon: TestClient) -> Console:
    """A client logged in to the console as ``exp``."""
    return login(anon)
