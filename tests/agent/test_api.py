"""The agent's HTTP API against a real agent (uvicorn on 127.0.0.1, the sim robot)."""

from __future__ import annotations

import signal
import subprocess
import sys
from collections.abc import Iterator

import httpx
import pytest
from fastapi import FastAPI

from planners.registry import PLANNERS
from tests.agent.helpers import RUN, TOKEN, auth, free_port, live_agent, wait_for


@pytest.fixture
def agent(agent_settings) -> Iterator[tuple[httpx.Client, FastAPI]]:
    # The API tests are not about the watchdogs (tests/agent/test_safety.py is): a loaded CI
    # machine must not pause a run (1 s without heartbeat) or fail it (100 ms step) mid-test.
    settings = agent_settings(heartbeat_timeout_s=60.0, step_deadline_ms=5000.0)
    with live_agent(settings) as pair:
        yield pair


def test_health_is_open_and_everything_else_needs_the_token(agent) -> None:
    client, _ = agent
    base = str(client.base_url)
    r = httpx.get(f"{base}/health")
    assert r.status_code == 200 and r.json()["ok"] is True and r.json()["robot"] == "sim"
    calls = [("GET", "/status"), ("POST", "/runs"), ("POST", "/estop"),
             ("POST", "/estop/reset"), ("POST", "/heartbeat"), ("GET", "/runs/abc"),
             ("POST", "/runs/abc/stop"), ("POST", "/runs/abc/resume")]
    for headers in ({}, auth("wrong-token"), {"Authorization": "Basic eDp5"}):
        for method, path in calls:
            r = httpx.request(method, f"{base}{path}", headers=headers, json=RUN)
            assert r.status_code == 401, (method, path, headers)
    # nothing was started or latched by the refused calls
    status = client.get("/status").json()
    assert status["state"] == "idle" and status["run"] is None and status["estop"] is False


def _loc(r: httpx.Response) -> list[list]:
    assert r.status_code == 422, r.text
    return [d["loc"] for d in r.json()["detail"]]


def test_bad_run_requests_name_the_field_and_start_nothing(agent) -> None:
    client, app = agent
    assert ["body", "planner"] in _loc(client.post("/runs", json={**RUN, "planner": "nope"}))
    r = client.post("/runs", json={**RUN, "planner": "nope"})
    assert "edge-mpc" in r.json()["detail"][0]["msg"]  # the known names are listed
    assert ["body", "goal"] in _loc(client.post("/runs", json={**RUN, "goal": [12.0, 4.5]}))
    assert ["body", "goal"] in _loc(client.post("/runs", json={**RUN, "goal": [5.0, -0.1]}))
    assert ["body", "robot_start"] in _loc(
        client.post("/runs", json={**RUN, "robot_start": [-1.0, 4.5, 0.0]}))
    assert ["body", "start_positions"] in _loc(
        client.post("/runs", json={**RUN, "start_positions": [0, 0, 1]}))
    assert ["body", "scenario"] in _loc(client.post("/runs", json={**RUN, "scenario": "x"}))
    # ped-linear runs on tracked people only
    assert ["body", "perception"] in _loc(
        client.post("/runs", json={**RUN, "perception": "lidar"}))
    assert ["body", "params"] in _loc(
        client.post("/runs", json={**RUN, "params": {"horizon": 0}}))
    # a policy file that is not there: 422 naming params and the file, not a 500
    r = client.post("/runs", json={**RUN, "planner": "crowdattn-rl",
                                   "params": {"checkpoint": "/nonexistent/policy.pt"}})
    assert ["body", "params"] in _loc(r) and "/nonexistent/policy.pt" in r.text
    assert client.get("/status").json()["run"] is None
    assert app.state.agent.backend.log.snapshot() == []  # never commanded


def test_one_run_at_a_time_then_stop(agent) -> None:
    client, app = agent
    r = client.post("/runs", json=RUN)
    assert r.status_code == 201
    run_id = r.json()["run_id"]
    assert len(run_id) == 16 and int(run_id, 16) >= 0
    client.post("/heartbeat", json={"t_s": 0.0})
    second = client.post("/runs", json={**RUN, "trial_id": 4})
    assert second.status_code == 409 and run_id in second.json()["detail"]
    assert wait_for(lambda: client.get(f"/runs/{run_id}").json()["steps"] >= 5, 20)
    status = client.get("/status").json()
    assert status["state"] == "running" and status["run"]["run_id"] == run_id
    assert status["run"]["trial_id"] == 3 and status["last_step_ms"] is not None
    assert len(status["pose"]) == 3
    stopped = client.post(f"/runs/{run_id}/stop")
    assert stopped.status_code == 200 and stopped.json()["state"] == "stopped"
    assert app.state.agent.backend.log.snapshot()[-1].is_zero
    assert client.post(f"/runs/{run_id}/stop").status_code == 409  # already ended
    assert client.get("/runs/unknown").status_code == 404
    again = client.post("/runs", json={**RUN, "trial_id": 4})
    assert again.status_code == 201 and again.json()["run_id"] != run_id
    client.post(f"/runs/{again.json()['run_id']}/stop")


def test_crowdattn_rl_runs_under_its_own_name(agent) -> None:
    client, _ = agent
    assert "crowdattn-rl" in PLANNERS  # registered: no stand-in runs in its place
    r = client.post("/runs", json={**RUN, "planner": "crowdattn-rl"})
    assert r.status_code == 201, r.text
    status = client.get(f"/runs/{r.json()['run_id']}").json()
    assert status["planner"] == "crowdattn-rl"
    assert "planner_stand_in" not in status
    assert client.post(f"/runs/{r.json()['run_id']}/stop").json()["state"] == "stopped"


def test_resume_only_from_paused(agent) -> None:
    client, _ = agent
    run_id = client.post("/runs", json=RUN).json()["run_id"]
    client.post("/heartbeat")
    r = client.post(f"/runs/{run_id}/resume")
    assert r.status_code == 409 and "not paused" in r.json()["detail"]
    client.post(f"/runs/{run_id}/stop")


def test_the_agent_command_serves_the_api_as_a_process(tmp_path) -> None:
    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "crowdnav.cli", "agent", "--robot", "sim", "--port", str(port),
         "--token", TOKEN, "--spool", str(tmp_path / "spool.sqlite"),
         # a loaded machine: no link-lost pause, no failed step mid-test (rules: test_safety)
         "--heartbeat-timeout-s", "60", "--step-deadline-ms", "5000"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    base = f"http://127.0.0.1:{port}"
    try:
        def up() -> bool:
            try:
                return httpx.get(f"{base}/health", timeout=1).status_code == 200
            except httpx.HTTPError:
                return False

        assert wait_for(up, 60, 0.2), proc.stderr.read() if proc.poll() is not None else ""
        with httpx.Client(base_url=base, headers=auth(), timeout=60) as client:
            run_id = client.post("/runs", json=RUN).json()["run_id"]
            client.post("/heartbeat")
            assert wait_for(lambda: client.get(f"/runs/{run_id}").json()["steps"] >= 3, 20)
            assert client.post(f"/runs/{run_id}/stop").json()["state"] == "stopped"
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=120)  # a hang guard
    assert proc.returncode == 0
    assert f"robot sim on http://127.0.0.1:{port}" in out
    assert (tmp_path / "spool.sqlite").exists()


def test_heartbeat_answers_whether_the_agent_knows_the_run(agent_settings) -> None:
    """The app names its live run in each heartbeat; the agent says whether it has it (live or
    ended) and its state. After an agent restart (a new agent process on the same spool) the
    run is unknown: the app marks it interrupted (issue 19 §3, "agent restart")."""
    settings = agent_settings(heartbeat_timeout_s=60.0, step_deadline_ms=5000.0)
    with live_agent(settings) as (client, _):
        # the body of older apps (t_s only), or none at all: no run in the answer
        assert client.post("/heartbeat", json={"t_s": 1.5}).json() == {"ok": True, "run": None}
        assert client.post("/heartbeat").json() == {"ok": True, "run": None}
        run_id = client.post("/runs", json=RUN).json()["run_id"]
        r = client.post("/heartbeat", json={"t_s": 0.25, "run_id": run_id})
        assert r.status_code == 200
        assert r.json() == {"ok": True,
                            "run": {"run_id": run_id, "known": True, "state": "running"}}
        assert client.post(f"/runs/{run_id}/stop").json()["state"] == "stopped"
        assert client.post("/heartbeat", json={"t_s": None, "run_id": run_id}).json()["run"] == {
            "run_id": run_id, "known": True, "state": "stopped"}
        assert client.post("/heartbeat", json={"run_id": "feedfacefeedface"}).json()["run"] == {
            "run_id": "feedfacefeedface", "known": False, "state": None}
        for bad in ("", "x" * 65, 7):
            assert ["body", "run_id"] in _loc(client.post("/heartbeat", json={"run_id": bad}))
    with live_agent(settings) as (client, _):  # the agent restarted
        assert client.post("/heartbeat", json={"t_s": 3.0, "run_id": run_id}).json() == {
            "ok": True, "run": {"run_id": run_id, "known": False, "state": None}}
