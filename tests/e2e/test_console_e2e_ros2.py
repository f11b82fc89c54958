"""The console e2e trial once more through the real robot's path: the agent runs ``--robot
ros2`` and drives ``crowdnav robot-sim --ros2`` (the sim field as a ROS 2 robot) over
loopback-only DDS, a third real process. The experimenter's steps in Chromium: log in, test
the connection (the agent says ``ros2``), start the session's next trial on the robot page,
the live view ends at the goal. Then the stored log (one sample per step, in order, at the
goal), the trial's outcome, and the MCAP export read back with ``rosbags``: the same poses,
the commands that went to ``/cmd_vel``.
"""

from __future__ import annotations

import io
import math
import random
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from rosbags.highlevel import AnyReader

from crowdnav.platform import loopback_dds_env, robot_sim_process
from crowdnav_base.processes import ManagedProcess, agent_process
from studyapp.models import TrialOutcome, TrialStatus
from studyapp.services import sessions
from tests.browser import CHROMIUM, CHROMIUM_ARGS, DESKTOP, HANG_GUARD_MS, require_browser
from tests.e2e.stack import HEARTBEAT_TIMEOUT_S, START_TIMEOUT_S, TOKEN, Stack

pytestmark = [pytest.mark.browser, pytest.mark.slow]
require_browser()

import playwright.sync_api as pw  # noqa: E402  (after the capability check)


@dataclass
class Ros2Stack(Stack):
    """:class:`Stack` with the agent on ``--robot ros2`` and the DDS robot-sim (its own random
    ROS domain, loopback-only DDS for both)."""

    domain: int = field(default_factory=lambda: random.SystemRandom().randint(30, 230))
    robot: ManagedProcess | None = None

    def start_agent(self, *extra: str) -> ManagedProcess:
        self.robot = robot_sim_process(domain_id=self.domain,
                                       log_path=self.tmp / "robot-sim.log").start(
                                           START_TIMEOUT_S)
        agent = agent_process(token=TOKEN, port=self.agent_port,
                              spool_path=self.tmp / "spool.sqlite",
                              log_path=self.tmp / "agent.log",
                              extra=("--heartbeat-timeout-s", f"{HEARTBEAT_TIMEOUT_S:g}",
                                     *extra, "--robot", "ros2", "--ros-domain-id",
                                     str(self.domain)))
        # a process on this loaded machine can be starved past the 0.5 s sensor time-out, and
        # a starved loop makes less progress per wall second (the ros2 clock): lenient sensor
        # and stuck limits (both rules are tested in tests/agent)
        agent.env = {**loopback_dds_env(), "CROWDNAV_AGENT_SENSOR_TIMEOUT_S": "2",
                     "CROWDNAV_AGENT_STUCK_AFTER_S": "60"}
        self.agent = agent.start(START_TIMEOUT_S)
        return self.agent

    def close(self) -> None:
        super().close()
        if self.robot is not None:
            self.robot.stop()


@pytest.fixture
def ros2_stack(tmp_path: Path) -> Iterator[Ros2Stack]:
    s = Ros2Stack(tmp_path)
    try:
        s.start()
        yield s
    finally:
        s.close()


@pytest.fixture
def page() -> Iterator[pw.Page]:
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


def read_bag(zip_bytes: bytes, into: Path) -> dict[str, list[tuple[float, float]]]:
    """``/odom`` positions and ``/cmd_vel`` (linear.x, angular.z) of a zipped bag folder."""
    with zipfile.ZipFile(io.BytesIO(zip_bytes)) as z:
        z.extractall(into)
    folder = next(p.parent for p in into.rglob("metadata.yaml"))
    assert any(folder.glob("*.mcap")), list(folder.iterdir())
    out: dict[str, list[tuple[float, float]]] = {"/odom": [], "/cmd_vel": []}
    with AnyReader([folder]) as reader:
        conns = [c for c in reader.connections if c.topic in out]
        for conn, _t, raw in reader.messages(connections=conns):
            msg: Any = reader.deserialize(raw, conn.msgtype)
            if conn.topic == "/odom":
                out["/odom"].append((msg.pose.pose.position.x, msg.pose.pose.position.y))
            else:
                out["/cmd_vel"].append((msg.linear.x, msg.angular.z))
    return out


def test_console_trial_through_the_ros2_backend_and_the_dds_robot(
        ros2_stack: Ros2Stack, page: pw.Page, tmp_path: Path) -> None:
    stack = ros2_stack
    base = stack.app_url
    stack.console_login(page)
    page.goto(f"{base}/console/studies/{stack.seeded.study.id}/robot")
    page.click("text=Test connection")
    page.wait_for_selector("#connection-check .badge.ok")
    assert '"robot": "ros2"' in page.inner_text("#connection-check")

    page.goto(f"{base}/console/sessions/{stack.seeded.session.id}/robot")
    trial_id = stack.first_trial_id()
    run_pk = stack.start_from_console(page, "#next-trial button[type=submit]")
    page.wait_for_function(
        "() => /samples/.test(document.getElementById('clock').textContent)")
    run = stack.wait_settled(run_pk, timeout_s=120)
    assert run.state.value == "goal", (run.state, run.error, run.n_samples,
                                       stack.agent.log_tail() if stack.agent else "")
    page.wait_for_selector("#done:not([hidden])")
    assert "goal" in page.inner_text("#state")

    # the stored log: every step once, in order, from the robot's start to the goal
    with stack.database.read() as s:
        trial = sessions.get_trial(session=s, trial_id=trial_id)
    assert trial.status is TrialStatus.completed
    assert trial.outcome is TrialOutcome.reached_goal
    rows = stack.rows("SELECT k, t_s, x_m, y_m, cmd_a, cmd_b, cmd_kind FROM robot_sample "
                      "WHERE run_pk = :pk ORDER BY k", pk=run_pk)
    assert [r.k for r in rows] == list(range(len(rows))) and len(rows) >= 50
    assert run.n_samples == len(rows)
    assert (rows[0].x_m, rows[0].y_m) == pytest.approx((1.0, 4.5), abs=0.02)
    assert math.dist((rows[-1].x_m, rows[-1].y_m), (9.0, 4.5)) <= 0.5
    assert {r.cmd_kind for r in rows} == {"unicycle"}
    assert sum(1 for r in rows if r.cmd_a > 0.05) > len(rows) / 2

    # the MCAP export: the same poses and commands
    with stack.api() as api:
        r = api.get(f"/api/runs/{run_pk}/bag")
        assert r.status_code == 200, r.text
    bag = read_bag(r.content, tmp_path / "bag")
    assert len(bag["/odom"]) == len(rows)
    assert bag["/odom"][0] == pytest.approx((rows[0].x_m, rows[0].y_m), abs=1e-9)
    assert bag["/odom"][-1] == pytest.approx((rows[-1].x_m, rows[-1].y_m), abs=1e-9)
    assert [c[0] for c in bag["/cmd_vel"]] == pytest.approx([r.cmd_a for r in rows], abs=1e-9)
