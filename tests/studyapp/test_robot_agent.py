"""The console drives the real planner agent (``planners.agent``, sim backend, a real uvicorn
in a thread) on 127.0.0.1: robot settings, test connection, start trial, telemetry back,
outcome from the events, live and replay pages, stop, a second start refused, re-run as a new
attempt. The same with both sides as real processes, and the faults (app killed, agent
killed, heartbeat loss, e-stop): ``tests/e2e/``."""

from __future__ import annotations

import re
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from planners.agent.app import create_agent_app
from planners.agent.backends import make_backend
from planners.agent.settings import AgentSettings
from studyapp.core.db import Database
from studyapp.models import TrialStatus
from studyapp.models.robot import LIVE_STATES, RobotRun, RunState
from studyapp.services import robot, sessions, telemetry
from tests.factories import PASSWORD, Seeded, make_experimenter
from tests.servers import serve
from tests.studyapp.robot_helpers import TOKEN

CSRF = re.compile(r'name="csrf_token" value="([^"]+)"')


@pytest.fixture
def agent(tmp_path: Path) -> Iterator[str]:
    # a lenient step deadline: on a loaded machine an edge-mpc step can pass 100 ms and end the
    # run "failed" after a few samples; a lenient heartbeat time-out: at load ~10 the app's
    # heartbeat can be more than 1 s late, the run pauses "link lost" and waits for an
    # experimenter's resume (its paused time-out is 120 s), so the wait below ran out (both
    # rules are tested in tests/agent and tests/e2e/test_faults.py)
    settings = AgentSettings(token=TOKEN, realtime=True, telemetry_batch_s=0.2,
                             step_deadline_ms=5000.0, heartbeat_timeout_s=60.0,
                             spool_path=tmp_path / "spool.sqlite")
    with serve(create_agent_app(settings, make_backend)) as url:
        yield url


@pytest.fixture
def console(live_server: str, database: Database) -> Iterator[httpx.Client]:
    with database.write() as s:
        make_experimenter(s, username="exp")
    c = httpx.Client(base_url=live_server, timeout=30, follow_redirects=False)
    token = CSRF.search(c.get("/login").text).group(1)  # type: ignore[union-attr]
    r = c.post("/login", data={"csrf_token": token, "username": "exp", "password": PASSWORD})
    assert r.status_code == 303
    c.headers["X-Test"] = "1"
    yield c
    c.close()


def _csrf(c: httpx.Client, url: str) -> str:
    return CSRF.search(c.get(url).text).group(1)  # type: ignore[union-attr]


def _wait(database: Database, run_pk: int, stalled_s: float = 60.0) -> RobotRun:
    """The run once it ended. It is given as long as it makes progress (new samples stored):
    a run's length is its steps (sim time), and a loaded machine takes longer per step; it
    fails when no sample came for ``stalled_s`` (a pause, a hang) or past 15 min."""
    start = last_change = time.monotonic()
    last = -1
    while time.monotonic() - last_change < stalled_s and time.monotonic() - start < 900:
        with database.read() as s:
            run = robot.get_run(session=s, run_pk=run_pk)
        if run.state not in LIVE_STATES:
            return run
        if run.n_samples != last:
            last, last_change = run.n_samples, time.monotonic()
        time.sleep(0.2)
    raise AssertionError(f"run {run_pk} still {run.state.value} ({run.error!r}) with "
                         f"{run.n_samples} samples, none for {stalled_s} s")


def test_console_runs_a_trial_on_the_sim_agent(console: httpx.Client, agent: str,
                                               seeded: Seeded, database: Database) -> None:
    study = f"/console/studies/{seeded.study.id}/robot"
    csrf = _csrf(console, study)
    r = console.post(study, data={"csrf_token": csrf, "agent_url": agent, "token": TOKEN})
    assert r.status_code == 303
    page = console.get(study).text
    assert TOKEN not in page and "stored; leave empty to keep it" in page
    assert TOKEN not in console.get(f"/api/studies/{seeded.study.id}/robot").text
    page = console.post(f"{study}/check", data={"csrf_token": csrf}).text
    assert "badge ok" in page and "\"robot\": \"sim\"" in page, page[-1500:]

    session_page = f"/console/sessions/{seeded.session.id}/robot"
    with database.read() as s:
        first = robot.next_trial(session=s, session_id=seeded.session.id or 0)
    assert first is not None
    r = console.post(f"/console/trials/{first.id}/robot/start", data={"csrf_token": csrf})
    assert r.status_code == 303, r.text
    live_url = r.headers["location"]
    run_pk = int(live_url.split("/")[3])
    live = console.get(live_url).text
    assert 'id="estop"' in live and 'id="stop"' in live
    # the SSE stream answers with frames while the run goes
    with console.stream("GET", f"/console/runs/{run_pk}/stream") as sse:
        lines = []
        for line in sse.iter_lines():
            if line.startswith("data: "):
                lines.append(line)
            if len(lines) >= 3:
                break
    assert '"state"' in lines[0]
    run = _wait(database, run_pk)
    with database.read() as s:
        trial = sessions.get_trial(session=s, trial_id=run.trial_id)
        n = telemetry.sample_count(session=s, run_pk=run_pk)
        metrics = robot.run_metrics(session=s, run_pk=run_pk)
    status = httpx.get(f"{agent}/runs/{run.run_id}",
                       headers={"Authorization": f"Bearer {TOKEN}"}).json()
    assert run.state.value == status["state"]
    assert abs(n - status["steps"]) <= 1 and n > 10
    assert trial.status in (TrialStatus.completed, TrialStatus.aborted)
    assert trial.outcome is not None
    assert metrics.duration_s == pytest.approx(status["t_s"], abs=0.25)
    if run.planner == "crowdattn-rl" and status.get("planner_stand_in"):
        assert run.planner_stand_in == status["planner_stand_in"]
        assert f"stand-in: {run.planner_stand_in}" in console.get(f"{session_page}?blind=0").text
    assert "replay" in console.get(session_page).text
    assert console.get(f"/console/runs/{run_pk}/replay").status_code == 200
    log = console.get(f"/console/runs/{run_pk}/log.json").json()
    assert len(log["samples"]) == n


def test_stop_then_second_start_refused_then_rerun(console: httpx.Client, agent: str,
                                                  seeded: Seeded, database: Database) -> None:
    with database.write() as s:
        robot.set_settings(session=s, study_id=seeded.study.id or 0, actor="t",
                           data=robot.RobotSettingsUpdate(agent_url=agent, token=TOKEN))
        first = robot.next_trial(session=s, session_id=seeded.session.id or 0)
    assert first is not None
    csrf = _csrf(console, f"/console/sessions/{seeded.session.id}/robot")
    r = console.post(f"/console/trials/{first.id}/robot/start", data={"csrf_token": csrf})
    run_pk = int(r.headers["location"].split("/")[3])
    # a second start while it is live: 409, nothing started
    r2 = console.post(f"/console/trials/{first.id}/robot/start", data={"csrf_token": csrf})
    assert r2.status_code == 409
    assert f"trial {first.id} is running; only a scheduled" in r2.text
    time.sleep(0.5)
    r = console.post(f"/console/runs/{run_pk}/stop", data={"csrf_token": csrf})
    assert r.status_code == 303
    run = _wait(database, run_pk, stalled_s=20)
    with database.read() as s:
        trial = sessions.get_trial(session=s, trial_id=run.trial_id)
    assert run.state is RunState.stopped
    assert trial.status is TrialStatus.aborted
    assert trial.outcome is not None and trial.outcome.value == "intervention"
    # re-run: a new attempt of the same trial, both kept
    r = console.post(f"/console/trials/{trial.id}/robot/start", data={"csrf_token": csrf})
    assert r.status_code == 303, r.text
    run2_pk = int(r.headers["location"].split("/")[3])
    time.sleep(0.3)
    assert console.post(f"/console/runs/{run2_pk}/stop",
                        data={"csrf_token": csrf}).status_code == 303
    run2 = _wait(database, run2_pk, stalled_s=20)
    with database.read() as s:
        runs = robot.trial_runs(session=s, trial_id=trial.id or 0)
    assert [r.attempt for r in runs] == [1, 2]
    assert run2.state is RunState.stopped and run2.id != run.id
