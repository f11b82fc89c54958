"""Faults of the robot link with real processes (app and sim agent on 127.0.0.1).

- The app is SIGKILLed mid-run and restarted on the same database: the agent resends from its
  spool; the run's batches are stored with seqs 0..n, no gap, no repeat, its samples with
  steps 0..m once each, as many as the agent ran.
- The heartbeats stop with the app: the robot's commanded speed is 0 within the agent's
  link-lost time-out (``--heartbeat-timeout-s``, the stack's 5 s) + one 0.1 s step of the kill
  (measured from the agent's ``/status`` and the stored commands; the step's slack scaled by the
  load factor measured in the test, :mod:`tests.timing`).
- The agent process dies (SIGKILL): the trial ends ``interrupted`` with its data so far.
- E-stop from the console (the live view's form): latency to the first zero command, measured.
- The app and the agent both restarted mid-run: at the app's start-up the live run is
  reconciled with the new agent (it does not know the run: ``interrupted``), and the trial
  runs again.
- In Chromium: the run sheet's Start sends the trial to the robot (live view); the robot page:
  "Reset e-stop" after an e-stop (confirmation box), the aborted trial's "Re-run", "Mark run
  interrupted" on a live run, the interrupted trial's "Re-run" button.
- ``crowdnav demo``: the agent SIGKILLed; the demo prints the restart, the console stays up
  and shows the robot offline, the agent answers again, SIGTERM still stops everything; the
  robot token is on neither agent's command line (it is in their environment).
"""

from __future__ import annotations

import os
import re
import signal
import sqlite3
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from crowdnav_base.processes import crowdnav_argv
from studyapp.models import TrialOutcome, TrialStatus
from studyapp.models.robot import RunState
from studyapp.services import sessions
from tests.browser import CHROMIUM, CHROMIUM_ARGS, DESKTOP, HANG_GUARD_MS, require_browser
from tests.e2e.stack import HEARTBEAT_TIMEOUT_S, Stack
from tests.factories import csrf_of
from tests.servers import free_port, wait_for
from tests.timing import load_factor, scaled_s

STEP_S = 0.1
#: hang guard of an agent poll (a failure bound, not a measured one; the stack's waits scale
#: their own, like tests.servers.wait_for)
HANG_S = 120.0


def _start(stack: Stack, api: httpx.Client) -> dict[str, object]:
    r = api.post(f"/api/trials/{stack.first_trial_id()}/runs")
    assert r.status_code == 201, r.text
    return dict(r.json())


def _poll_agent(agent: httpx.Client, run_id: str, until: str, timeout_s: float,
                every_s: float = 0.005) -> float:
    """Poll ``GET /runs/{run_id}`` until its state is ``until``; the monotonic time seen."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if agent.get(f"/runs/{run_id}").json()["state"] == until:
            return time.monotonic()
        time.sleep(every_s)
    raise AssertionError(f"agent run {run_id} not {until} after {timeout_s} s")


def test_app_killed_mid_run_then_restarted_resends_without_gap_or_repeat(stack: Stack) -> None:
    with stack.api() as api:
        run = _start(stack, api)
    run_pk, run_id = int(run["id"]), str(run["run_id"])  # type: ignore[call-overload]
    stack.wait_samples(run_pk, 15)
    assert stack.app is not None
    with stack.agent_client() as agent:
        factor = load_factor()
        stack.app.kill()
        killed = time.monotonic()
        # heartbeats stopped with the app: the agent pauses, zero velocity
        paused = _poll_agent(agent, run_id, "paused", timeout_s=HANG_S)
        status = agent.get("/status").json()
        stop_s = paused - killed
        # the time-out is the rule; one step + polling and HTTP slack scale with the load
        factor = max(factor, load_factor())
        bound_s = scaled_s(HEARTBEAT_TIMEOUT_S, slack_s=STEP_S + 0.05, factor=factor)
        print(f"\nheartbeat loss: robot stopped {stop_s:.3f} s after the app was killed "
              f"(time-out {HEARTBEAT_TIMEOUT_S:g} s; bound {bound_s:.2f} s at load factor "
              f"{factor:.1f})")
        assert stop_s <= bound_s
        assert status["paused_reason"] == "link lost"
        time.sleep(1.0)  # the agent keeps logging (and spooling) the paused steps
        assert agent.get("/status").json()["spool_pending"] > 0
        stack.start_app()  # same port, same database
        # the agent's sender retries with back-off (<= 5 s) and resends its spool
        assert wait_for(lambda: agent.get("/status").json()["spool_pending"] == 0, 30, 0.1)
        with stack.api() as api:
            r = api.post(f"/api/runs/{run_pk}/resume")  # the experimenter's click
            assert r.status_code == 200, r.text
        settled = stack.wait_settled(run_pk, timeout_s=90)
        steps = agent.get(f"/runs/{run_id}").json()["steps"]
    assert settled.state is RunState.goal, (settled.state, settled.error)
    seqs = [r.seq for r in stack.rows(
        "SELECT seq FROM telemetry_batch WHERE run_pk = :pk ORDER BY seq", pk=run_pk)]
    assert seqs == list(range(len(seqs))) and settled.acked_seq == seqs[-1]
    ks = [r.k for r in stack.rows(
        "SELECT k FROM robot_sample WHERE run_pk = :pk ORDER BY id", pk=run_pk)]
    assert ks == list(range(steps))  # every step once, in order, none lost
    kinds = [r.kind for r in stack.rows(
        "SELECT kind FROM robot_event WHERE run_pk = :pk ORDER BY id", pk=run_pk)]
    assert kinds == ["start", "link_lost", "resumed", "goal"]
    # the commands while paused are zero, and the robot stands still
    cmds = stack.rows("SELECT k, cmd_a, cmd_b, vx_mps, vy_mps, x_m, y_m FROM robot_sample "
                      "WHERE run_pk = :pk ORDER BY k", pk=run_pk)
    t_lost = stack.rows("SELECT t_s FROM robot_event WHERE run_pk = :pk AND kind = "
                        "'link_lost'", pk=run_pk)[0].t_s
    t_resumed = stack.rows("SELECT t_s FROM robot_event WHERE run_pk = :pk AND kind = "
                           "'resumed'", pk=run_pk)[0].t_s
    k_lost, k_resumed = round(t_lost / STEP_S), round(t_resumed / STEP_S)
    # the safety thread stamps link_lost with the run clock of the step it cut short (that
    # step's command went out before the loss): zero from the next step on
    paused_rows = cmds[k_lost + 1:k_resumed]
    # >= 2 s paused on the wall clock (the restart); a starved loop steps less often than 10 Hz
    assert len(paused_rows) >= 10
    assert all(r.cmd_a == 0 and r.cmd_b == 0 for r in paused_rows)
    assert all(r.x_m == paused_rows[1].x_m for r in paused_rows[1:])
    print(f"SIGKILL/restart: {len(seqs)} batches, seqs 0..{seqs[-1]} contiguous; "
          f"{len(ks)} samples, k 0..{ks[-1]} once each; paused {len(paused_rows)} steps")


def test_agent_killed_mid_run_ends_the_trial_interrupted_with_its_data(stack: Stack) -> None:
    with stack.api() as api:
        run = _start(stack, api)
    run_pk = int(run["id"])  # type: ignore[call-overload]
    before = stack.wait_samples(run_pk, 15)
    assert stack.agent is not None
    stack.agent.kill()
    killed = time.monotonic()
    settled = stack.wait_settled(run_pk, timeout_s=20)
    print(f"\nagent killed: run {settled.state.value} {time.monotonic() - killed:.1f} s later "
          f"(app's agent_lost_after_s 3 s), {settled.n_samples} samples kept")
    assert settled.state is RunState.interrupted
    assert "unreachable" in (settled.error or "")
    with stack.database.read() as s:
        trial = sessions.get_trial(session=s, trial_id=settled.trial_id)
    assert trial.status is TrialStatus.interrupted
    ks = [r.k for r in stack.rows("SELECT k FROM robot_sample WHERE run_pk = :pk ORDER BY k",
                                  pk=run_pk)]
    assert len(ks) >= before and ks == list(range(len(ks)))  # the data so far, intact
    with stack.api() as api:  # the metrics of the data so far
        assert api.get(f"/api/runs/{run_pk}/metrics").json()["n_samples"] == len(ks)


def test_estop_from_the_console_zero_command_latency(stack: Stack) -> None:
    with stack.api() as api:
        run = _start(stack, api)
        run_pk, run_id = int(run["id"]), str(run["run_id"])  # type: ignore[call-overload]
        stack.wait_samples(run_pk, 10)
        live = api.get(f"/console/runs/{run_pk}/live")
        assert 'id="estop"' in live.text
        csrf = csrf_of(live.text)
        seen: dict[str, float] = {}
        with stack.agent_client() as agent:
            watcher = threading.Thread(target=lambda: seen.setdefault(
                "aborted", _poll_agent(agent, run_id, "aborted", timeout_s=HANG_S,
                                       every_s=0.002)))
            watcher.start()
            t0 = time.monotonic()
            r = api.post(f"/console/runs/{run_pk}/estop", data={"csrf_token": csrf},
                         follow_redirects=False)
            sent = time.monotonic()
            watcher.join(timeout=HANG_S + 10)
            assert r.status_code == 303, r.text
            status = agent.get("/status").json()
            assert status["estop"] is True and status["state"] == "estopped"
            assert agent.post("/estop/reset").status_code == 200
    latency, after_answer = seen["aborted"] - t0, seen["aborted"] - sent
    print(f"\ne-stop: first zero command {1e3 * latency:.0f} ms after the click (the console's "
          f"request app -> agent took {1e3 * (sent - t0):.0f} ms; then "
          f"{1e3 * after_answer:.0f} ms to the control step)")
    # the agent latched it before the console answered (its status says estopped, above) and
    # the run ended aborted after the click; the latencies are the machine's load, printed as a
    # benchmark (the agent's own e-stop -> zero timing is tests/agent/test_safety.py's); the
    # answer may reach the test after the abort (a loaded app), so no order with it
    assert "aborted" in seen and latency > 0
    settled = stack.wait_settled(run_pk, timeout_s=20)
    assert settled.state is RunState.aborted
    last = stack.rows("SELECT cmd_a, cmd_b FROM robot_sample WHERE run_pk = :pk "
                      "ORDER BY k DESC LIMIT 1", pk=run_pk)[0]
    assert last.cmd_a == 0 and last.cmd_b == 0
    with stack.database.read() as s:
        trial = sessions.get_trial(session=s, trial_id=settled.trial_id)
    assert trial.status is TrialStatus.aborted and trial.outcome is TrialOutcome.intervention


def test_app_and_agent_restarted_mid_run_the_run_is_reconciled_at_start_up(stack: Stack) -> None:
    with stack.api() as api:
        run = _start(stack, api)
    run_pk, run_id = int(run["id"]), str(run["run_id"])  # type: ignore[call-overload]
    stack.wait_samples(run_pk, 10)
    assert stack.app is not None and stack.agent is not None
    stack.app.kill()  # both crash; the agent comes back first, knowing no run
    stack.agent.kill()
    stack.start_agent("--step-deadline-ms", "1000")
    with stack.agent_client() as agent:
        assert agent.get(f"/runs/{run_id}").status_code == 404
    assert stack.run(run_pk).state is RunState.running  # what the database still says
    stack.start_app()
    t0 = time.monotonic()
    settled = stack.wait_settled(run_pk, timeout_s=30)
    print(f"\nstart-up reconciliation: run {settled.state.value} "
          f"{time.monotonic() - t0:.2f} s after the app answered")
    assert settled.state is RunState.interrupted
    assert settled.error == f"the agent no longer knows run {run_id} (restarted?)"
    with stack.database.read() as s:
        assert sessions.get_trial(session=s, trial_id=settled.trial_id).status is \
            TrialStatus.interrupted
    with stack.api() as api:  # the session goes on: the trial runs again
        r = api.post(f"/api/trials/{settled.trial_id}/runs")
        assert r.status_code == 201, r.text
        assert r.json()["attempt"] == 2
        assert api.post(f"/api/runs/{r.json()['id']}/stop").status_code == 200


@pytest.fixture
def browser_page() -> Iterator[object]:
    require_browser()
    import playwright.sync_api as pw

    with pw.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS,
                                    headless=True)
        try:
            context = browser.new_context(**DESKTOP)  # type: ignore[arg-type]
            # a hang guard, not a bound (a loaded machine: see test_console_e2e.py)
            context.set_default_timeout(HANG_GUARD_MS)
            yield context.new_page()
        finally:
            browser.close()


@pytest.mark.browser
def test_robot_page_reset_estop_mark_interrupted_and_rerun_in_chromium(
        stack: Stack, browser_page: object) -> None:
    page: Any = browser_page
    base, sid = stack.app_url, stack.seeded.session.id
    trial_id = stack.first_trial_id()
    stack.console_login(page)
    # the run sheet's Start goes through the robot: the live view opens
    page.goto(f"{base}/console/sessions/{sid}")
    first_pk = stack.start_from_console(
        page, "#next-trial button:has-text('Start trial 1 on the robot')")
    assert stack.run(first_pk).trial_id == trial_id
    with stack.api() as api:  # the run e-stopped: the e-stop stays latched on the agent
        assert api.post(f"/api/runs/{first_pk}/estop").status_code == 200
    stack.wait_settled(first_pk)
    robot_page = f"{base}/console/sessions/{sid}/robot"
    page.goto(robot_page)
    assert page.is_visible("#estop-latched")
    page.check("#estop-reset-form input[name=confirm]")
    page.fill("#estop-reset-form input[name=reason]", "area clear")
    page.click("#estop-reset-form button[type=submit]")
    page.wait_for_url(robot_page)
    assert not page.is_visible("#estop-latched")
    assert "online" in page.inner_text("#robot-state")
    # the e-stopped (aborted) trial comes back in the trial list: re-run it
    run_pk = stack.start_from_console(page, "#robot-trial-1 button:has-text('Re-run trial 1')")
    page.goto(robot_page)
    page.click("#interrupt-run summary")
    page.check("#interrupt-run-form input[name=confirm]")
    page.fill("#interrupt-run-form input[name=reason]", "robot switched off")
    page.click("#interrupt-run-form button[type=submit]")
    page.wait_for_url(robot_page)
    settled = stack.run(run_pk)
    assert settled.state is RunState.interrupted and settled.trial_id == trial_id
    assert "marked interrupted by hand: robot switched off" in page.inner_text("#runs")
    assert page.is_visible("#robot-trial-1 button:has-text('Re-run trial 1')")
    with stack.agent_client() as agent:  # the agent stopped the run the console gave up
        assert wait_for(lambda: agent.get(f"/runs/{settled.run_id}").json()["state"]
                        == "stopped", 10)


def _demo_pids(out: str) -> dict[str, int]:
    return {m.group(1): int(m.group(2)) for m in
            re.finditer(r"^(study app|sim agent) .*\(pid (\d+)", out, flags=re.M)}


def test_demo_restarts_a_crashed_agent_and_keeps_the_console_up(tmp_path: Path) -> None:
    port, agent_port = free_port(), free_port()
    log = tmp_path / "demo.out"
    with log.open("w") as fh:
        proc = subprocess.Popen(crowdnav_argv("demo", "--out", str(tmp_path / "d"), "--port",
                                              str(port), "--agent-port", str(agent_port)),
                                stdout=fh, stderr=subprocess.STDOUT)
    base = f"http://127.0.0.1:{port}"
    try:
        assert wait_for(lambda: "Ctrl-C stops" in log.read_text(), 120, 0.2), log.read_text()
        out = log.read_text()
        user, password = re.search(r"^login\s+(\S+) / (\S+)$", out, flags=re.M).groups()  # type: ignore[union-attr]
        session_id = re.search(r"session (\d+):", out).group(1)  # type: ignore[union-attr]
        pids = _demo_pids(out)
        db = sqlite3.connect(tmp_path / "d" / "demo.sqlite")
        token = db.execute("SELECT token FROM robot_settings").fetchone()[0]
        db.close()
        cmdline = Path(f"/proc/{pids['sim agent']}/cmdline").read_bytes().decode()
        assert token not in cmdline and "--token" not in cmdline  # ps shows no token
        with httpx.Client(base_url=base, timeout=30) as c:
            assert c.post("/api/auth/login", json={"username": user,
                                                   "password": password}).status_code == 200
            os.kill(pids["sim agent"], signal.SIGKILL)  # the agent crashes
            killed = time.monotonic()
            page = c.get(f"/console/sessions/{session_id}/robot")
            assert page.status_code == 200  # the console is up
            assert 'badge bad">offline' in page.text
            assert wait_for(lambda: "restart 1/5 in 1 s" in log.read_text(), 30, 0.1), \
                log.read_text()
            assert wait_for(lambda: "planner agent restarted (pid" in log.read_text(), 90,
                            0.2), log.read_text()
            print(f"\ndemo: agent back {time.monotonic() - killed:.1f} s after the SIGKILL")
            assert httpx.get(f"http://127.0.0.1:{agent_port}/health").json()["robot"] == "sim"
            assert 'badge ok">online' in c.get(f"/console/sessions/{session_id}/robot").text
        new_pid = int(re.search(r"planner agent restarted \(pid (\d+)",  # type: ignore[union-attr]
                                log.read_text()).group(1))
        assert token not in Path(f"/proc/{new_pid}/cmdline").read_bytes().decode()
        assert proc.poll() is None
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=60) == 130
    finally:
        if proc.poll() is None:
            proc.kill()
    for pid in (pids["study app"], new_pid):
        assert not Path(f"/proc/{pid}").exists() or \
            Path(f"/proc/{pid}/stat").read_text().split()[2] == "Z"
