"""The platform as real processes for the end-to-end tests: a study app (``crowdnav serve`` on
a temp SQLite file migrated by ``crowdnav db upgrade``) and a sim agent (``crowdnav agent
--robot sim`` with a token and a spool file), both on 127.0.0.1 (:mod:`tests.servers`).

:class:`Stack` seeds the paper study with a session of 6 participants (through the services,
on the same file, before the app starts), holds the app's and the agent's processes, reads the
database the way the app wrote it, and gives a logged-in JSON client and agent client.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import httpx

from studyapp.core.db import Database, make_engine
from studyapp.models import paper_protocol
from studyapp.models.robot import LIVE_STATES, RobotRun
from studyapp.services import robot
from tests.factories import PASSWORD, Seeded, make_experimenter, seed_study
from tests.servers import (
    HANG_GUARD_SCALE,
    ManagedProcess,
    agent_process,
    app_process,
    free_port,
    migrate_file,
    sqlite_url,
)

TOKEN = "e2e-robot-token-0123"
USER = "exp"
SECRET = "e2e-secret-key-0123456789abcdef0123"
PROTOCOL_SEED = 6
STEP_DEADLINE_MS = 1000
#: the agent's link-lost time-out (its default is 1 s): the app heartbeats every 0.25 s, but on
#: a loaded machine its process can be starved past 1 s, and a run paused "link lost" mid-test
#: waits for an experimenter who never comes (issue 20 §3); test_faults.py measures the pause
HEARTBEAT_TIMEOUT_S = 5.0
#: how long a process may take to answer after its start (a hang guard: imports under load)
START_TIMEOUT_S = 300.0


class ConsolePage(Protocol):
    """What the console helpers use of a Playwright page (``playwright.sync_api.Page``; this
    module is imported by tests without a browser too, so it does not import Playwright)."""

    @property
    def url(self) -> str: ...

    def goto(self, url: str) -> object: ...

    def fill(self, selector: str, value: str) -> None: ...

    def click(self, selector: str) -> None: ...

    def wait_for_url(self, url: str) -> None: ...


@dataclass
class Stack:
    """App + agent processes on ``tmp`` (see the module docstring)."""

    tmp: Path
    db_path: Path = field(init=False)
    app_port: int = field(default_factory=free_port)
    agent_port: int = field(default_factory=free_port)
    app: ManagedProcess | None = None
    agent: ManagedProcess | None = None
    database: Database = field(init=False)
    seeded: Seeded = field(init=False)
    _app_starts: int = 0

    def __post_init__(self) -> None:
        self.db_path = migrate_file(self.tmp / "study.sqlite")
        self.database = Database(make_engine(sqlite_url(self.db_path)))
        with self.database.write() as s:
            make_experimenter(s, username=USER)
        with self.database.write() as s:  # protocol seed 6: the first block is edge-mpc, Cross
            self.seeded = seed_study(s, protocol=paper_protocol(seed=PROTOCOL_SEED))

    # ------------------------------------------------------------------ processes
    @property
    def app_url(self) -> str:
        return f"http://127.0.0.1:{self.app_port}"

    @property
    def agent_url(self) -> str:
        return f"http://127.0.0.1:{self.agent_port}"

    def start_app(self) -> ManagedProcess:
        """(Re)start the app on the same port and database (same secret: logins survive)."""
        self._app_starts += 1
        self.app = app_process(db_path=self.db_path, port=self.app_port, secret_key=SECRET,
                               log_path=self.tmp / f"app{self._app_starts}.log").start(
                                   START_TIMEOUT_S)
        return self.app

    def start_agent(self, *extra: str) -> ManagedProcess:
        self.agent = agent_process(token=TOKEN, port=self.agent_port,
                                   spool_path=self.tmp / "spool.sqlite",
                                   log_path=self.tmp / "agent.log",
                                   extra=("--heartbeat-timeout-s", f"{HEARTBEAT_TIMEOUT_S:g}",
                                          *extra)).start(START_TIMEOUT_S)
        return self.agent

    def start(self) -> Stack:
        """Both processes, the study's robot set to the agent. The agent's step deadline is
        :data:`STEP_DEADLINE_MS`: on this shared 2-core machine an edge-mpc step under load
        was measured at 216 ms (the 100 ms rule itself is tested in ``tests/agent``); its
        link-lost time-out :data:`HEARTBEAT_TIMEOUT_S`."""
        self.start_agent("--step-deadline-ms", str(STEP_DEADLINE_MS))
        self.start_app()
        with self.database.write() as s:
            robot.set_settings(session=s, study_id=self.seeded.study.id or 0, actor="test",
                               data=robot.RobotSettingsUpdate(agent_url=self.agent_url,
                                                              token=TOKEN))
        return self

    def close(self) -> None:
        for proc in (self.app, self.agent):
            if proc is not None:
                proc.stop()
        self.database.dispose()

    # ------------------------------------------------------------------ clients
    @contextmanager
    def api(self) -> Iterator[httpx.Client]:
        """A JSON client of the app logged in as ``exp`` (CSRF header set)."""
        with httpx.Client(base_url=self.app_url, timeout=30) as c:
            r = c.post("/api/auth/login", json={"username": USER, "password": PASSWORD})
            assert r.status_code == 200, r.text
            c.headers["X-CSRF-Token"] = r.json()["csrf_token"]
            yield c

    def agent_client(self) -> httpx.Client:
        return httpx.Client(base_url=self.agent_url, timeout=30,
                            headers={"Authorization": f"Bearer {TOKEN}"})

    # ------------------------------------------------------------------ the console (Chromium)
    def console_login(self, page: ConsolePage) -> None:
        """Sign the browser ``page`` in to the console as ``exp`` (its login form)."""
        page.goto(f"{self.app_url}/console")
        page.fill("#username", USER)
        page.fill("#password", PASSWORD)
        page.click("button[type=submit]")
        page.wait_for_url(f"{self.app_url}/console")

    def start_from_console(self, page: ConsolePage, button: str) -> int:
        """Click the console ``button`` that sends a trial to the robot, wait for the live view
        it opens (``/console/runs/<pk>/live``, a query string allowed) and return the run's pk."""
        page.click(button)
        page.wait_for_url(f"{self.app_url}/console/runs/*/live*")
        return int(page.url.split("?")[0].split("/")[-2])

    # ------------------------------------------------------------------ the database
    def first_trial_id(self) -> int:
        with self.database.read() as s:
            trial = robot.next_trial(session=s, session_id=self.seeded.session.id or 0)
        assert trial is not None and trial.id is not None
        return trial.id

    def run(self, run_pk: int) -> RobotRun:
        with self.database.read() as s:
            return robot.get_run(session=s, run_pk=run_pk)

    def wait_settled(self, run_pk: int, timeout_s: float = 90.0) -> RobotRun:
        """The run once it is no longer live; ``timeout_s`` a hang guard on an idle machine
        (scaled like :func:`tests.servers.wait_for`'s)."""
        deadline = time.monotonic() + HANG_GUARD_SCALE * timeout_s
        while time.monotonic() < deadline:
            run = self.run(run_pk)
            if run.state not in LIVE_STATES:
                return run
            time.sleep(0.1)
        raise AssertionError(f"run {run_pk} still {run.state.value} after "
                             f"{HANG_GUARD_SCALE * timeout_s:g} s")

    def wait_samples(self, run_pk: int, n: int, timeout_s: float = 60.0) -> int:
        deadline = time.monotonic() + HANG_GUARD_SCALE * timeout_s
        while time.monotonic() < deadline:
            got = self.run(run_pk).n_samples
            if got >= n:
                return got
            time.sleep(0.05)
        raise AssertionError(f"run {run_pk}: fewer than {n} samples after "
                             f"{HANG_GUARD_SCALE * timeout_s:g} s")

    def rows(self, sql: str, **params: Any) -> list[Any]:
        """Raw rows (read by column name) from the app's database."""
        from sqlalchemy import text

        with self.database.read() as s:
            return list(s.connection().execute(text(sql), params))
