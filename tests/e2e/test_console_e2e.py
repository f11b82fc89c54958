"""The whole robot link end to end, as an experimenter sees it: a real app process and a real
sim agent process on 127.0.0.1, the console in Debian's Chromium (Playwright).

Log in, set the study's robot (agent URL + token), "test connection", open the session's robot
page, "start trial", watch the live view update, the sim robot reaches its goal; then the
stored log: one sample per 0.1 s of the run (count = duration x 10 Hz, +-1), steps 0..n-1 once
each, the trial's outcome set from the agent's events, and the MCAP export read back with
``rosbags`` holding the same samples. Screenshots of the live view (mid-run) and the replay go
to ``out/screens/``.
"""

from __future__ import annotations

import io
import math
import time
import zipfile
from collections.abc import Iterator
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader

from studyapp.models import TrialOutcome, TrialStatus
from studyapp.services import sessions
from tests.browser import CHROMIUM, CHROMIUM_ARGS, DESKTOP, HANG_GUARD_MS, SCREENS, require_browser
from tests.e2e.stack import TOKEN, Stack

pytestmark = pytest.mark.browser
require_browser()

import playwright.sync_api as pw  # noqa: E402  (after the capability check)


@pytest.fixture
def page() -> Iterator[pw.Page]:
    with pw.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS,
                                    headless=True)
        try:
            context = browser.new_context(**DESKTOP)  # type: ignore[arg-type]
            # a hang guard, not a bound: at load 5-10 a 20 s navigation wait failed once
            context.set_default_timeout(HANG_GUARD_MS)
            yield context.new_page()
        finally:
            browser.close()


def _read_odom(zip_bytes: bytes, into: Path) -> list[tuple[float, float]]:
    """The ``/odom`` positions of a zipped bag folder, in order (rosbags' reader)."""
    with zipfile.ZipFile(io.BytesIO(zip_bytes)) as z:
        z.extractall(into)
    folder = next(p.parent for p in into.rglob("metadata.yaml"))
    assert any(folder.glob("*.mcap")), list(folder.iterdir())
    out = []
    with AnyReader([folder]) as reader:
        conns = [c for c in reader.connections if c.topic == "/odom"]
        assert conns and conns[0].msgtype == "nav_msgs/msg/Odometry"
        for conn, _t, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            out.append((msg.pose.pose.position.x, msg.pose.pose.position.y))
    return out


def test_console_runs_a_trial_to_the_goal_end_to_end(stack: Stack, page: pw.Page,
                                                     tmp_path: Path) -> None:
    t_start = time.monotonic()
    base, study_id = stack.app_url, stack.seeded.study.id
    # the test set the robot beforehand (Stack.start); the experimenter sets it again here
    stack.console_login(page)

    page.goto(f"{base}/console/studies/{study_id}/robot")
    page.fill("#agent_url", stack.agent_url)
    page.fill("#token", TOKEN)
    page.click("#robot-settings-form button[type=submit]")
    page.wait_for_url(f"{base}/console/studies/{study_id}/robot")
    assert page.input_value("#agent_url") == stack.agent_url
    assert TOKEN not in page.content()  # the token is never shown back
    page.click("text=Test connection")
    page.wait_for_selector("#connection-check .badge.ok")
    assert '"robot": "sim"' in page.inner_text("#connection-check")

    page.goto(f"{base}/console/sessions/{stack.seeded.session.id}/robot")
    trial_id = stack.first_trial_id()
    run_pk = stack.start_from_console(page, "#next-trial button[type=submit]")
    assert page.is_visible("#estop") and page.is_visible("#stop")

    # the live view moves: the clock and the sample count advance over the stream
    page.wait_for_function(
        "() => /samples/.test(document.getElementById('clock').textContent)")
    first = page.inner_text("#clock")
    page.wait_for_function(
        "() => parseFloat(document.getElementById('clock').textContent) >= 4.0")
    assert page.inner_text("#clock") != first
    SCREENS.mkdir(parents=True, exist_ok=True)
    page.locator("main").screenshot(path=str(SCREENS / "live.png"))
    run = stack.wait_settled(run_pk, timeout_s=100)
    assert run.state.value == "goal", (run.state, run.error, run.n_samples)
    page.wait_for_selector("#done:not([hidden])")
    assert "goal" in page.inner_text("#state")
    assert page.is_hidden("#live-controls")

    # ---- the stored log
    with stack.database.read() as s:
        trial = sessions.get_trial(session=s, trial_id=trial_id)
    assert run.state.value == "goal" and run.outcome == "goal"
    assert trial.status is TrialStatus.completed
    assert trial.outcome is TrialOutcome.reached_goal
    rows = stack.rows("SELECT k, t_s, x_m, y_m FROM robot_sample WHERE run_pk = :pk "
                      "ORDER BY k", pk=run_pk)
    ks = [r.k for r in rows]
    assert ks == list(range(len(rows)))  # every step once, in order
    duration_s = rows[-1].t_s - rows[0].t_s
    print(f"\ne2e: {len(rows)} samples over {duration_s:.2f} s of run "
          f"({duration_s * 10:.1f} expected at 10 Hz)")
    assert abs(len(rows) - duration_s * 10) <= 1
    assert run.n_samples == len(rows)
    assert math.dist((rows[-1].x_m, rows[-1].y_m), (9.0, 4.5)) <= 0.5  # at the goal
    with stack.agent_client() as agent:
        status = agent.get(f"/runs/{run.run_id}").json()
    assert status["state"] == "goal" and status["steps"] == len(rows)

    # ---- the MCAP export, read back with rosbags: the same samples
    with stack.api() as api:
        r = api.get(f"/api/runs/{run_pk}/bag")
        assert r.status_code == 200, r.text
        odom = _read_odom(r.content, tmp_path / "bag")
        metrics = api.get(f"/api/runs/{run_pk}/metrics").json()
    assert len(odom) == len(rows)
    assert odom[0] == pytest.approx((rows[0].x_m, rows[0].y_m), abs=1e-9)
    assert odom[-1] == pytest.approx((rows[-1].x_m, rows[-1].y_m), abs=1e-9)
    assert metrics["duration_s"] == pytest.approx(duration_s)

    # ---- the replay page animates it (slider to the middle for the screenshot)
    page.click("#done a")
    page.wait_for_url(f"{base}/console/runs/{run_pk}/replay")
    page.wait_for_function("() => +document.getElementById('slider').max > 0")
    assert int(page.get_attribute("#slider", "max") or 0) == len(rows) - 1
    page.eval_on_selector("#slider", "(s) => { s.value = Math.floor(s.max * 0.55); "
                          "s.dispatchEvent(new Event('input')); }")
    assert page.locator("#events li").count() >= 2  # start ... goal
    page.locator("main").screenshot(path=str(SCREENS / "replay.png"))
    wall = time.monotonic() - t_start
    print(f"e2e wall time (from login to replay): {wall:.1f} s")
    # ~35 s on an idle 2-core machine: a benchmark number (printed), not a bound
