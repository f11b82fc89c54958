"""A session survives what goes wrong on the robot link (issue 19 §3), each fault reproduced
with the study app on a real uvicorn and the real planner agent (``planners.agent``, sim
backend) on another, both on 127.0.0.1; the agent restarts on the same port (a new process
state: it knows no run of before).

- Orphan run: a start the app refuses (another trial of the session marked running by hand)
  never reaches the agent; a rule broken while the agent builds the planner stops the agent's
  run, and nothing is stored.
- Agent restart: stop and e-stop answered 404 settle the run ``interrupted``; the heartbeat
  finds the restarted agent; the next trial starts; "Mark run interrupted" (console, API).
- E-stop reset (API and console), audited; starts work again.
- One start path: with a robot, the run sheet's Start goes through the robot, the manual start
  is 409, and every startable trial (aborted and interrupted: re-run) has its button on the
  robot page.
- The heartbeat answer's contract (``run.known``; an agent that says nothing).
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi import FastAPI

from planners.agent.app import create_agent_app
from planners.agent.backends import make_backend
from planners.agent.settings import AgentSettings
from studyapp.core.db import Database
from studyapp.models import TrialStatus
from studyapp.models.robot import LIVE_STATES, RobotRun, RunState
from studyapp.services import robot, robot_link, sessions
from studyapp.services.agent_client import LinkConfig
from tests.factories import PASSWORD, Seeded, make_experimenter
from tests.servers import ManagedProcess, agent_process, free_port, serve, wait_for
from tests.studyapp.robot_helpers import TOKEN

CSRF = re.compile(r'name="csrf_token" value="([^"]+)"')
AUTH = {"Authorization": f"Bearer {TOKEN}"}


class HookedBackend:
    """The sim backend; ``on_reset`` (once) runs when the agent resets it to warm the planner
    up, i.e. while ``POST /runs`` is being answered."""

    def __init__(self, inner: Any, owner: HookedAgent) -> None:
        self._inner, self._owner = inner, owner

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)

    def reset(self, *args: Any, **kwargs: Any) -> Any:
        hook, self._owner.on_reset = self._owner.on_reset, None
        if hook is not None:
            hook()
        return self._inner.reset(*args, **kwargs)


#: the agent's link-lost time-out (default 1 s): the app here runs in the test's process, and on
#: a loaded machine its 0.25 s heartbeats can lapse past 1 s, pausing a run a test expects
#: running (issue 20 §3); the tests of a pause wait for it (the rule: tests/agent)
AGENT_HEARTBEAT_TIMEOUT_S = 5.0


class Agent:
    """The planner agent as a real process (``crowdnav agent --robot sim``) on a fixed port;
    :meth:`crash` is SIGKILL (no shutdown code runs), :meth:`restart` a crash and a fresh
    process on the same port: it knows no run of before."""

    def __init__(self, tmp: Path, env: dict[str, str] | None = None) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.tmp = tmp
        self.env = env
        self.starts = 0
        self.proc: ManagedProcess | None = None

    def start(self) -> Agent:
        self.starts += 1
        # a lenient step deadline: the machine is loaded (the rule is tested in tests/agent)
        self.proc = agent_process(token=TOKEN, port=self.port,
                                  spool_path=self.tmp / f"spool{self.starts}.sqlite",
                                  log_path=self.tmp / f"agent{self.starts}.log",
                                  extra=("--step-deadline-ms", "5000", "--heartbeat-timeout-s",
                                         f"{AGENT_HEARTBEAT_TIMEOUT_S:g}"))
        self.proc.env = self.env
        self.proc.start(timeout_s=300)  # a hang guard: the imports take long on a loaded machine
        return self

    def crash(self) -> None:
        if self.proc is not None:
            self.proc.kill()

    def stop(self) -> None:
        if self.proc is not None:
            self.proc.stop()

    def restart(self) -> None:
        self.crash()
        self.start()

    def get(self, path: str) -> dict[str, Any]:
        r = httpx.get(self.url + path, headers=AUTH, timeout=10)
        return {"status_code": r.status_code, **r.json()}


class HookedAgent(Agent):
    """The agent in this process (a real uvicorn in a thread) with :class:`HookedBackend`."""

    def __init__(self, tmp: Path) -> None:
        super().__init__(tmp)
        self.on_reset: Callable[[], None] | None = None
        self._stack = ExitStack()

    def start(self) -> HookedAgent:
        settings = AgentSettings(token=TOKEN, realtime=True, telemetry_batch_s=0.2,
                                 step_deadline_ms=5000.0, spool_path=self.tmp / "spool.sqlite",
                                 heartbeat_timeout_s=AGENT_HEARTBEAT_TIMEOUT_S)
        app = create_agent_app(settings, lambda s: HookedBackend(make_backend(s), self))
        self._stack.enter_context(serve(app, port=self.port))
        return self

    def stop(self) -> None:
        self._stack.close()


def link_config(**kw: float) -> LinkConfig:
    return LinkConfig(**{"heartbeat_interval_s": 0.25, "agent_lost_after_s": 30.0, **kw})


@pytest.fixture
def agent(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Agent]:
    """The agent process (indirect parameter "hooked": :class:`HookedAgent` instead; a dict:
    the agent process's environment)."""
    param = getattr(request, "param", None)
    a = HookedAgent(tmp_path) if param == "hooked" else Agent(
        tmp_path, env=param if isinstance(param, dict) else None)
    a.start()
    try:
        yield a
    finally:
        a.stop()


def _serve_app(app: FastAPI, config: LinkConfig, port: int = 0) -> Any:
    app.state.robot_link_config = config  # before start-up: the heartbeats are made then
    return serve(app, port=port)


@pytest.fixture
def server(request: pytest.FixtureRequest, app: FastAPI) -> Iterator[str]:
    """The app on uvicorn with the test's link timing (indirect parameter: LinkConfig's
    fields)."""
    with _serve_app(app, link_config(**getattr(request, "param", {}))) as url:
        yield url


def _login(base: str, database: Database) -> httpx.Client:
    from sqlmodel import select

    from studyapp.models import Experimenter

    with database.write() as s:
        if s.exec(select(Experimenter).where(Experimenter.username == "exp")).first() is None:
            make_experimenter(s, username="exp")
    c = httpx.Client(base_url=base, timeout=60, follow_redirects=False)
    r = c.post("/api/auth/login", json={"username": "exp", "password": PASSWORD})
    assert r.status_code == 200, r.text
    c.headers["X-CSRF-Token"] = r.json()["csrf_token"]
    return c


@pytest.fixture
def api(server: str, database: Database, seeded: Seeded, agent: Agent) -> Iterator[httpx.Client]:
    """A logged-in client of the app (JSON and console), the study's robot set to ``agent``."""
    with database.write() as s:
        robot.set_settings(session=s, study_id=seeded.study.id or 0, actor="t",
                           data=robot.RobotSettingsUpdate(agent_url=agent.url, token=TOKEN))
    c = _login(server, database)
    yield c
    c.close()


def _trials(database: Database, seeded: Seeded) -> list[int]:
    with database.read() as s:
        detail = sessions.session_detail(session=s, session_id=seeded.session.id or 0)
    return [t.id for t in sorted((t for b in detail.blocks for t in b.trials),
                                 key=lambda t: t.seq)]


def _runs(database: Database) -> list[RobotRun]:
    from sqlmodel import select

    with database.read() as s:
        return list(s.exec(select(RobotRun)))


def _run(database: Database, run_pk: int) -> RobotRun:
    with database.read() as s:
        return robot.get_run(session=s, run_pk=run_pk)


def _trial_status(database: Database, trial_id: int) -> TrialStatus:
    with database.read() as s:
        return sessions.get_trial(session=s, trial_id=trial_id).status


def _wait_settled(database: Database, run_pk: int, timeout_s: float = 60) -> RobotRun:
    assert wait_for(lambda: _run(database, run_pk).state not in LIVE_STATES, timeout_s, 0.1), \
        _run(database, run_pk)
    return _run(database, run_pk)


def _start(api: httpx.Client, trial_id: int) -> dict[str, Any]:
    """Start the trial's run; while the agent's previous run thread is still finishing (it
    answers 409 for a moment after the run ended) try again, for up to 15 s."""
    deadline = time.monotonic() + 15
    while True:
        r = api.post(f"/api/trials/{trial_id}/runs")
        if r.status_code == 409 and "still finishing" in r.text \
                and time.monotonic() < deadline:
            time.sleep(0.2)
            continue
        assert r.status_code == 201, r.text
        return dict(r.json())


def _wait_samples(database: Database, run_pk: int, n: int = 5) -> None:
    assert wait_for(lambda: _run(database, run_pk).n_samples >= n, 60, 0.1)


def _audit(database: Database, entity: str, field: str) -> list[Any]:
    from sqlalchemy import text

    with database.read() as s:
        return list(s.connection().execute(text(
            "SELECT actor, entity_id, old, new, reason FROM audit_log WHERE entity = :e AND "
            "field = :f ORDER BY id"), {"e": entity, "f": field}))


# --------------------------------------------------------------------------- orphan run
def test_start_refused_by_an_app_rule_never_reaches_the_agent(
        api: httpx.Client, agent: Agent, database: Database, seeded: Seeded) -> None:
    first, second = _trials(database, seeded)[:2]
    # the failing steps: trial 1 marked running by hand, then "Start trial" of trial 2
    r = api.patch(f"/api/trials/{first}", json={"status": "running", "reason": "by hand"})
    assert r.status_code == 200, r.text
    r = api.post(f"/api/trials/{second}/runs")
    assert r.status_code == 409, r.text
    assert f"trial {first} of this session is still running" in r.text
    status = agent.get("/status")
    assert status["run"] is None and status["state"] == "idle"  # the robot never drove
    assert _runs(database) == []
    assert _trial_status(database, second) is TrialStatus.scheduled


@pytest.mark.parametrize("agent", ["hooked"], indirect=True)
def test_rule_broken_while_the_agent_builds_the_planner_stops_the_agents_run(
        api: httpx.Client, agent: HookedAgent, database: Database, seeded: Seeded) -> None:
    first, second = _trials(database, seeded)[:2]
    marked: list[int] = []

    def mark_second_by_hand() -> None:  # on the run sheet, while the agent warms up
        with httpx.Client(base_url=str(api.base_url), cookies=api.cookies,
                          headers=api.headers, timeout=30) as other:
            marked.append(other.patch(f"/api/trials/{second}",
                                      json={"status": "running"}).status_code)

    agent.on_reset = mark_second_by_hand
    r = api.post(f"/api/trials/{first}/runs")
    assert marked == [200]
    assert r.status_code == 409, r.text
    assert f"trial {second} of this session is still running" in r.text
    run = agent.get("/status")["run"]  # the agent had accepted: the app stopped it
    assert run is not None and run["trial_id"] == first and run["state"] == "stopped"
    assert _runs(database) == []  # nothing stored half-written
    assert _trial_status(database, first) is TrialStatus.scheduled


@pytest.mark.parametrize("server", [{"start_timeout_s": 1.0}], indirect=True)
@pytest.mark.parametrize("agent", ["hooked"], indirect=True)
def test_a_start_the_agent_answers_too_late_is_stopped_there(
        api: httpx.Client, agent: HookedAgent, database: Database, seeded: Seeded) -> None:
    first = _trials(database, seeded)[0]
    agent.on_reset = lambda: time.sleep(2.0)  # the planner's warm-up outlasts the app's 1 s
    r = api.post(f"/api/trials/{first}/runs")
    assert r.status_code == 502 and "unreachable" in r.text, r.text
    run = agent.get("/status")["run"]  # it started after the app gave up: stopped at once
    assert run is not None and run["trial_id"] == first and run["state"] == "stopped"
    assert _runs(database) == []
    assert _trial_status(database, first) is TrialStatus.scheduled


# --------------------------------------------------------------------------- agent restart
@pytest.mark.parametrize("server", [{"heartbeat_interval_s": 20.0, "agent_lost_after_s": 60.0}],
                         indirect=True)
def test_after_an_agent_restart_stop_and_estop_settle_the_run_and_the_next_trial_starts(
        api: httpx.Client, agent: Agent, database: Database, seeded: Seeded) -> None:
    first = _trials(database, seeded)[0]
    run = _start(api, first)
    _wait_samples(database, run["id"])
    agent.restart()  # the agent forgot the run; no heartbeat is due for 20 s
    r = api.post(f"/api/runs/{run['id']}/stop")
    assert r.status_code == 200, r.text
    assert r.json()["state"] == "interrupted"
    settled = _run(database, run["id"])
    assert settled.state is RunState.interrupted
    assert settled.error == f"the agent no longer knows run {run['run_id']} (restarted?)"
    assert _trial_status(database, first) is TrialStatus.interrupted
    # the trial runs again (a new attempt), then the agent restarts once more: e-stop
    run2 = _start(api, first)
    assert run2["attempt"] == 2
    agent.restart()
    r = api.post(f"/api/runs/{run2['id']}/estop")
    assert r.status_code == 200, r.text
    assert _run(database, run2["id"]).state is RunState.interrupted
    assert agent.get("/status")["estop"] is True  # latched on the new agent all the same
    assert api.post(f"/api/studies/{seeded.study.id}/robot/estop-reset").status_code == 200
    run3 = _start(api, first)
    assert api.post(f"/api/runs/{run3['id']}/stop").status_code == 200
    assert _wait_settled(database, run3["id"]).state is RunState.stopped


def test_the_heartbeat_settles_a_run_the_restarted_agent_does_not_know(
        api: httpx.Client, agent: Agent, database: Database, seeded: Seeded) -> None:
    first = _trials(database, seeded)[0]
    run = _start(api, first)
    _wait_samples(database, run["id"])
    agent.restart()
    t0 = time.monotonic()
    settled = _wait_settled(database, run["id"], timeout_s=20)  # well before 30 s lost
    print(f"\nagent restart: run settled {time.monotonic() - t0:.2f} s after the new agent "
          "answered")
    assert settled.state is RunState.interrupted
    assert "no longer knows" in (settled.error or "")
    assert _trial_status(database, first) is TrialStatus.interrupted
    run2 = _start(api, first)  # robot trials of the session start again
    assert api.post(f"/api/runs/{run2['id']}/stop").status_code == 200


def test_app_start_up_reconciles_live_runs_and_resumes_their_heartbeats(
        settings: Any, agent: Agent, database: Database, seeded: Seeded, app: FastAPI) -> None:
    from studyapp.main import create_app

    config, port = link_config(heartbeat_interval_s=0.25), free_port()  # the telemetry URL
    with database.write() as s:
        robot.set_settings(session=s, study_id=seeded.study.id or 0, actor="t",
                           data=robot.RobotSettingsUpdate(agent_url=agent.url, token=TOKEN))
    first, second = _trials(database, seeded)[:2]
    with _serve_app(app, config, port) as url:
        api = _login(url, database)
        run = _start(api, first)
        _wait_samples(database, run["id"])
    # the app is down: the agent pauses the run (link lost); the app comes back, nobody
    # opens the live view; the experimenter resumes the run on the robot itself
    assert wait_for(lambda: agent.get(f"/runs/{run['run_id']}")["state"] == "paused", 10)
    app2 = create_app(settings)
    with _serve_app(app2, config, port) as url:
        assert agent.get(f"/runs/{run['run_id']}")["state"] == "paused"
        r = httpx.post(f"{agent.url}/runs/{run['run_id']}/resume", headers=AUTH)
        assert r.status_code == 200, r.text
        # > the agent's heartbeat time-out: the app's heartbeats go on
        time.sleep(AGENT_HEARTBEAT_TIMEOUT_S + 1.0)
        assert agent.get(f"/runs/{run['run_id']}")["state"] == "running"
        assert app2.state.robot_heartbeats.running() == [run["id"]]
        api = _login(url, database)
        assert api.post(f"/api/runs/{run['id']}/stop").status_code == 200
        assert _wait_settled(database, run["id"]).state is RunState.stopped
        run2 = _start(api, second)
    # down again, and the agent restarts meanwhile: at start-up the run is settled
    agent.restart()
    app3 = create_app(settings)
    with _serve_app(app3, config, port):
        settled = _wait_settled(database, run2["id"], timeout_s=20)
    assert settled.state is RunState.interrupted
    assert settled.error == f"the agent no longer knows run {run2['run_id']} (restarted?)"
    app2.state.database.dispose()
    app3.state.database.dispose()


def test_mark_run_interrupted_by_hand_console_and_api(
        api: httpx.Client, agent: Agent, database: Database, seeded: Seeded) -> None:
    first, second = _trials(database, seeded)[:2]
    run = _start(api, first)
    page = api.get(f"/console/sessions/{seeded.session.id}/robot").text
    assert 'id="interrupt-run-form"' in page and "Mark run interrupted" in page
    csrf = CSRF.search(page).group(1)  # type: ignore[union-attr]
    url = f"/console/runs/{run['id']}/interrupt"
    r = api.post(url, data={"csrf_token": csrf, "reason": "robot switched off"})
    assert r.status_code == 422 and "confirm" in r.text  # the box not ticked: nothing done
    assert _run(database, run["id"]).state is RunState.running
    r = api.post(url, data={"csrf_token": csrf, "reason": "robot switched off",
                            "confirm": "yes"})
    assert r.status_code == 303, r.text
    settled = _run(database, run["id"])
    assert settled.state is RunState.interrupted
    assert settled.error == "marked interrupted by hand: robot switched off"
    assert _trial_status(database, first) is TrialStatus.interrupted
    # the agent was asked to stop it: the robot does not drive a run the console gave up
    assert wait_for(lambda: agent.get(f"/runs/{run['run_id']}")["state"] == "stopped", 10)
    rows = _audit(database, "robot_run", "state")
    assert [(str(r.entity_id), r.old, r.new, r.reason) for r in rows] == [
        (str(run["id"]), '"running"', '"interrupted"', "robot switched off")]  # JSON values
    # the JSON route: a reason is required, a settled run is 409
    run2 = _start(api, second)
    assert api.post(f"/api/runs/{run2['id']}/interrupt", json={"reason": ""}).status_code == 422
    r = api.post(f"/api/runs/{run2['id']}/interrupt", json={"reason": "test"})
    assert r.status_code == 200 and r.json()["state"] == "interrupted"
    assert api.post(f"/api/runs/{run2['id']}/interrupt",
                    json={"reason": "again"}).status_code == 409


@pytest.mark.parametrize("server", [{"heartbeat_interval_s": 20.0, "agent_lost_after_s": 60.0}],
                         indirect=True)
@pytest.mark.parametrize("agent", [{"CROWDNAV_AGENT_PAUSED_TIMEOUT_S": "2"}], indirect=True)
def test_a_paused_run_that_times_out_shows_the_agents_reason(
        api: httpx.Client, agent: Agent, database: Database, seeded: Seeded) -> None:
    first = _trials(database, seeded)[0]
    run = _start(api, first)  # one heartbeat, then none for 20 s: the agent pauses the run
    settled = _wait_settled(database, run["id"], timeout_s=30)
    assert settled.state is RunState.timeout, (settled.state, settled.error)
    # paused for the 2 s time-out, never less (more: a loaded machine's paused steps are late)
    paused = re.fullmatch(r"paused for (\d+\.\d) s \(link lost\)", settled.error or "")
    assert paused is not None and float(paused.group(1)) >= 2.0, settled.error
    page = api.get(f"/console/sessions/{seeded.session.id}/robot").text
    assert settled.error in page.split('id="runs"')[1]
    with database.read() as s:
        trial = sessions.get_trial(session=s, trial_id=first)
    assert trial.status is TrialStatus.completed and trial.outcome is not None
    assert trial.outcome.value == "timeout"


# --------------------------------------------------------------------------- e-stop reset
def test_estop_reset_from_the_robot_page_and_the_api(
        api: httpx.Client, agent: Agent, database: Database, seeded: Seeded) -> None:
    first = _trials(database, seeded)[0]
    run = _start(api, first)
    assert api.post(f"/api/runs/{run['id']}/estop").status_code == 200
    assert _wait_settled(database, run["id"]).state is RunState.aborted
    # the failing step: every start is 409 "e-stop latched"
    r = api.post(f"/api/trials/{first}/runs")
    assert r.status_code == 409 and "e-stop is latched" in r.text
    robot_page = f"/console/sessions/{seeded.session.id}/robot"
    page = api.get(robot_page).text
    assert 'id="estop-latched"' in page and 'id="estop-reset-form"' in page
    csrf = CSRF.search(page).group(1)  # type: ignore[union-attr]
    url = f"/console/studies/{seeded.study.id}/robot/estop-reset"
    assert api.post(url, data={"csrf_token": csrf}).status_code == 422  # not confirmed
    assert agent.get("/status")["estop"] is True
    r = api.post(url, data={"csrf_token": csrf, "confirm": "yes", "reason": "area clear",
                            "session_id": str(seeded.session.id)})
    assert r.status_code == 303 and r.headers["location"] == robot_page
    assert agent.get("/status")["estop"] is False
    assert 'id="estop-reset-form"' not in api.get(robot_page).text
    rows = _audit(database, "robot_settings", "estop")
    assert len(rows) == 1 and rows[0].reason == "area clear" and "reset" in rows[0].new
    # the API route (latched again by an e-stop of a live run)
    run2 = _start(api, first)
    assert api.post(f"/api/runs/{run2['id']}/estop").status_code == 200
    assert api.post(f"/api/studies/{seeded.study.id}/robot/estop-reset",
                    json={"reason": "api"}).json() == {"estop": False}
    assert len(_audit(database, "robot_settings", "estop")) == 2
    # the aborted run settles through the agent's estop event (its telemetry): only then is
    # the trial startable again
    assert _wait_settled(database, run2["id"]).state is RunState.aborted
    run3 = _start(api, first)
    assert api.post(f"/api/runs/{run3['id']}/stop").status_code == 200


# --------------------------------------------------------------------------- one start path
def test_with_a_robot_the_run_sheet_starts_through_it_and_every_trial_is_reachable(
        api: httpx.Client, agent: Agent, database: Database, seeded: Seeded) -> None:
    trials = _trials(database, seeded)
    sheet = api.get(f"/console/sessions/{seeded.session.id}").text
    assert f'action="/console/trials/{trials[0]}/robot/start"' in sheet
    assert f'action="/console/trials/{trials[0]}/start"' not in sheet
    csrf = CSRF.search(sheet).group(1)  # type: ignore[union-attr]
    # the manual start would mark it running without the robot: refused
    r = api.post(f"/console/trials/{trials[0]}/start", data={"csrf_token": csrf})
    assert r.status_code == 409 and "robot page" in r.text
    assert _trial_status(database, trials[0]) is TrialStatus.scheduled
    # trial 3 aborted by hand (afterwards on the run sheet), trial 1 run and stopped
    r = api.post(f"/console/trials/{trials[2]}/mark",
                 data={"csrf_token": csrf, "status": "aborted", "outcome": "other"})
    assert r.status_code == 303, r.text
    r = api.post(f"/console/trials/{trials[0]}/robot/start", data={"csrf_token": csrf})
    assert r.status_code == 303 and "/live" in r.headers["location"]
    run_pk = int(r.headers["location"].split("/")[3])
    page = api.get(f"/console/sessions/{seeded.session.id}/robot").text
    assert "Start trial" not in page.split('id="robot-trials"')[1]  # one run at a time
    assert api.post(f"/api/runs/{run_pk}/stop").status_code == 200
    _wait_settled(database, run_pk)
    page = api.get(f"/console/sessions/{seeded.session.id}/robot").text
    table = page.split('id="robot-trials"')[1]
    for seq, label in ((1, "Re-run trial 1"), (2, "Start trial 2"), (3, "Re-run trial 3"),
                       (4, "Start trial 4")):
        row = table.split(f'id="robot-trial-{seq}"')[1].split("</tr>")[0]
        assert label in row, (seq, row)
    # the aborted trial 3 runs from its button
    assert wait_for(lambda: agent.get("/status")["state"] == "idle", 15)
    r = api.post(f"/console/trials/{trials[2]}/robot/start", data={"csrf_token": csrf})
    for _ in range(50):  # the agent's run thread may still be finishing for a moment
        if r.status_code != 409 or "still finishing" not in r.text:
            break
        time.sleep(0.2)
        r = api.post(f"/console/trials/{trials[2]}/robot/start", data={"csrf_token": csrf})
    assert r.status_code == 303, r.text
    run_pk = int(r.headers["location"].split("/")[3])
    assert _run(database, run_pk).trial_id == trials[2]
    assert api.post(f"/api/runs/{run_pk}/stop").status_code == 200


def test_the_robot_page_shows_the_robot_offline(
        api: httpx.Client, agent: Agent, database: Database, seeded: Seeded) -> None:
    robot_page = f"/console/sessions/{seeded.session.id}/robot"
    assert 'badge ok">online' in api.get(robot_page).text
    agent.crash()
    page = api.get(robot_page).text
    assert 'badge bad">offline' in page and "does not answer" in page
    agent.start()
    assert 'badge ok">online' in api.get(robot_page).text


# --------------------------------------------------------------------------- the contract
@pytest.mark.parametrize(("answer", "known"), [
    ({"ok": True}, None),  # an agent before the run field: says nothing
    ({"ok": True, "run": None}, None),
    ({"ok": True, "run": {"run_id": "a", "known": True, "state": "running"}}, True),
    ({"ok": True, "run": {"run_id": "a", "known": False, "state": None}}, False),
    ({"ok": True, "run": {"run_id": "a", "known": "no"}}, None),
    (["not", "a", "dict"], None),
])
def test_heartbeat_verdict(answer: object, known: bool | None) -> None:
    assert robot_link.heartbeat_verdict(answer) is known


# --------------------------------------------------------------------------- test connection
SECRET = "S3CRET-BODY-0123"


def _not_an_agent() -> FastAPI:
    """An internal service an agent URL might point at: answers carry a secret."""
    from fastapi.responses import JSONResponse, RedirectResponse

    other = FastAPI()
    hits: list[str] = []
    other.state.hits = hits

    @other.get("/health")
    def health() -> dict[str, str]:
        return {"ok": "yes", "secret": SECRET}

    @other.get("/status")
    def status() -> JSONResponse:
        return JSONResponse({"detail": SECRET}, status_code=500)

    @other.get("/moved/health")
    def moved() -> RedirectResponse:
        return RedirectResponse("/target", status_code=307)

    @other.get("/target")
    def target() -> dict[str, str]:
        hits.append("target")
        return {"ok": "true", "robot": "sim", "secret": SECRET}

    @other.get("/half/health")
    def half_health() -> dict[str, object]:
        return {"ok": True, "robot": "sim", "version": "1"}

    @other.get("/half/status")
    def half_status() -> JSONResponse:
        return JSONResponse({"detail": SECRET}, status_code=401)

    return other


@pytest.mark.parametrize("path", ["", "/moved", "/half"])
def test_test_connection_never_echoes_a_body_nor_follows_a_redirect(
        server: str, database: Database, seeded: Seeded, path: str) -> None:
    other = _not_an_agent()
    with serve(other) as url:
        with database.write() as s:
            robot.set_settings(session=s, study_id=seeded.study.id or 0, actor="t",
                               data=robot.RobotSettingsUpdate(agent_url=url + path,
                                                              token=TOKEN))
        api = _login(server, database)
        r = api.post(f"/api/studies/{seeded.study.id}/robot/check")
        assert r.status_code == 200 and r.json()["ok"] is False, r.text
        assert SECRET not in r.text
        page = api.get(f"/console/studies/{seeded.study.id}/robot")
        csrf = CSRF.search(page.text).group(1)  # type: ignore[union-attr]
        r = api.post(f"/console/studies/{seeded.study.id}/robot/check",
                     data={"csrf_token": csrf})
        assert "badge bad" in r.text and SECRET not in r.text
        assert SECRET not in api.get(f"/console/sessions/{seeded.session.id}/robot").text
    assert other.state.hits == []  # the redirect was not followed
    expected = {"": "not a planner agent", "/moved": "HTTP 307 (redirects are not followed)",
                "/half": "GET /status: HTTP 401"}[path]
    assert expected in r.text


def test_test_connection_of_the_real_agent_shows_its_checked_fields(
        api: httpx.Client, agent: Agent, seeded: Seeded) -> None:
    check = api.post(f"/api/studies/{seeded.study.id}/robot/check").json()
    assert check["ok"] is True and check["error"] is None
    assert check["health"]["robot"] == "sim" and set(check["health"]) == {"ok", "robot",
                                                                          "version"}
    assert check["status"]["state"] == "idle" and check["status"]["estop"] is False
