"""The ``ros2`` backend against a ROS 2 robot on real DDS: ``crowdnav robot-sim --ros2`` and
``crowdnav agent --robot ros2`` as real processes, a DDS reader in the test watching
``/cmd_vel`` on the wire, telemetry to a real uvicorn receiver.

Loopback only (``planners/ros2/loopback.xml``: interface lo, multicast off, peer 127.0.0.1),
a random ROS domain per module so parallel runs do not meet. Both processes run at 2x real
time with a generous step deadline and heartbeat time-out (this machine is shared and loaded;
the safety rules themselves are tested in test_safety.py).
"""

from __future__ import annotations

import math
import os
import random
import statistics
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from cyclonedds.qos import Policy, Qos

from crowdnav_base.processes import ManagedProcess, crowdnav_argv
from planners.agent.backends.base import RunSetup
from planners.agent.backends.ros2 import Ros2Backend
from planners.agent.field import FIELD
from planners.errors import ConfigError
from planners.ros2 import msgs
from planners.ros2.node import RELIABLE, Ros2Node, loopback_config_uri
from planners.types import HolonomicAction, UnicycleAction
from tests.agent.helpers import TOKEN, Receiver, auth, free_port, serve, wait_for

SPEED = 2.0
#: a process on this loaded machine can be starved past the 0.5 s sensor time-out, and the
#: ros2 backend's clock is the wall clock (a starved loop makes less progress per second of it):
#: lenient sensor and stuck limits keep the runs going (the sensor rule has its own test here,
#: the stuck rule its own in test_safety.py)
LENIENT = {"CROWDNAV_AGENT_SENSOR_TIMEOUT_S": "2", "CROWDNAV_AGENT_STUCK_AFTER_S": "60"}
pytestmark = pytest.mark.slow
#: the test's own /cmd_vel reader: the default profile with a history deep enough for a run
WIRE_QOS = Qos(Policy.History.KeepLast(10000), base=RELIABLE)


@pytest.fixture(scope="module", autouse=True)
def loopback_dds() -> Iterator[None]:
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("CYCLONEDDS_URI", loopback_config_uri())
        yield


@pytest.fixture(scope="module")
def domain() -> int:
    return random.SystemRandom().randint(30, 230)


def robot_sim(domain: int, log_path: Path, *extra: str) -> ManagedProcess:
    port = free_port()
    return ManagedProcess(
        "robot-sim", crowdnav_argv("robot-sim", "--ros2", "--ros-domain-id", str(domain),
                                   "--speed", f"{SPEED:g}", "--port", str(port), *extra),
        url=f"http://127.0.0.1:{port}", log_path=log_path,
        env={"CYCLONEDDS_URI": loopback_config_uri()}).start()


def ros2_agent(domain: int, tmp: Path, *extra: str) -> ManagedProcess:
    port = free_port()
    return ManagedProcess(
        "planner agent", crowdnav_argv(
            "agent", "--robot", "ros2", "--ros-domain-id", str(domain), "--port", str(port),
            "--token", TOKEN, "--spool", str(tmp / "spool.sqlite"), "--speed", f"{SPEED:g}",
            "--step-deadline-ms", "1000", "--heartbeat-timeout-s", "60", *extra),
        url=f"http://127.0.0.1:{port}", log_path=tmp / "agent.log",
        env={"CYCLONEDDS_URI": loopback_config_uri(), **LENIENT}).start(timeout_s=120)


@dataclass
class Wire:
    """Every Twist on ``/cmd_vel`` as this process's DDS reader saw it: (arrival, v, omega)."""

    node: Ros2Node
    twists: list[tuple[float, float, float]] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def on_twist(self, t: msgs.Twist) -> None:
        with self.lock:
            self.twists.append((time.monotonic(), t.linear.x, t.angular.z))

    def since(self, t0: float) -> list[tuple[float, float, float]]:
        with self.lock:
            return [tw for tw in self.twists if tw[0] >= t0]

    def wait_moving(self, t0: float, n: int = 5, timeout_s: float = 30) -> bool:
        """Wait for ``n`` Twists with v > 0.05 m/s arrived since ``t0``."""
        return wait_for(lambda: sum(1 for _, v, _ in self.since(t0) if v > 0.05) >= n,
                        timeout_s)

    def first_zero(self, t0: float, timeout_s: float = 10) -> float | None:
        """Arrival of the first zero Twist since ``t0`` (None if none within the time-out)."""
        found: list[float] = []

        def seen() -> bool:
            found[:] = [t for t, v, w in self.since(t0) if (v, w) == (0.0, 0.0)][:1]
            return bool(found)

        wait_for(seen, timeout_s, every_s=0.001)
        return found[0] if found else None


@pytest.fixture(scope="module")
def wire(domain: int) -> Iterator[Wire]:
    node = Ros2Node(domain)
    w = Wire(node)
    # a deep reader history: this process may be starved for seconds on a loaded machine, and
    # keep-last 10 (the default profile) would then overwrite Twists before they are read
    node.subscribe("/cmd_vel", msgs.Twist, WIRE_QOS, on_message=w.on_twist)
    yield w
    node.close()


@pytest.fixture(scope="module")
def receiver() -> Iterator[tuple[Receiver, str]]:
    rec = Receiver()
    with serve(rec.app()) as url:
        yield rec, f"{url}/api/robot/telemetry"


@pytest.fixture(scope="module")
def robot(domain: int, tmp_path_factory: pytest.TempPathFactory) -> Iterator[ManagedProcess]:
    with robot_sim(domain, tmp_path_factory.mktemp("robot") / "robot.log") as proc:
        yield proc


@pytest.fixture(scope="module")
def agent(domain: int, robot: ManagedProcess, wire: Wire,
          tmp_path_factory: pytest.TempPathFactory) -> Iterator[httpx.Client]:
    with ros2_agent(domain, tmp_path_factory.mktemp("agent")) as proc, httpx.Client(
            base_url=proc.url, headers=auth(), timeout=60) as client:
        yield client


def start(client: httpx.Client, telemetry_url: str, **body: Any) -> str:
    request = {"trial_id": 1, "planner": "edge-mpc", "scenario": "cross",
               "start_positions": [0, 1, 2], "seed": 3, "goal": [9.0, 4.5],
               "time_limit_s": 60.0, "telemetry_url": telemetry_url, **body}
    r = client.post("/runs", json=request)
    assert r.status_code == 201, r.text
    return str(r.json()["run_id"])


def wait_ended(client: httpx.Client, run_id: str, timeout_s: float = 120) -> dict[str, Any]:
    status: dict[str, Any] = {}

    def ended() -> bool:
        status.update(client.get(f"/runs/{run_id}").json())
        return status["state"] not in ("running", "paused")

    assert wait_for(ended, timeout_s=timeout_s, every_s=0.1), status
    return status


def test_edge_mpc_drives_the_dds_robot_to_the_goal(
        agent: httpx.Client, wire: Wire, receiver: tuple[Receiver, str],
        robot: ManagedProcess) -> None:
    rec, url = receiver
    assert agent.get("/health").json()["robot"] == "ros2"
    t0 = time.monotonic()
    run_id = start(agent, url)
    status = wait_ended(agent, run_id)
    path = [(s["t_s"], *s["pose"], *s["cmd"]) for s in rec.samples(run_id)[::10]]
    assert status["state"] == "goal", (  # a string: pytest shortens a long tuple's repr
        f"{status}\nevents {rec.events(run_id)}\npath (t, x, y, yaw, v, w) {path}\n"
        f"robot log: {robot.log_tail()}")
    assert wait_for(lambda: any(e["kind"] == "goal" for e in rec.events(run_id)), 30)
    samples = rec.samples(run_id)
    assert len(samples) == status["steps"] >= 20
    assert [s["k"] for s in samples] == list(range(len(samples)))
    # the start pose is the robot's (odom), the end within the goal radius
    assert samples[0]["pose"][:2] == pytest.approx(FIELD.robot_start[:2], abs=0.02)
    assert math.dist(samples[-1]["pose"][:2], (9.0, 4.5)) <= 0.5
    # t_s is the backend's clock (2x wall): it only grows, and the loop, paced at one step per
    # 0.1 s of it, never runs ahead of it (a starved loop falls behind: more than 0.1 s a step)
    t = [s["t_s"] for s in samples]
    assert all(a < b for a, b in zip(t, t[1:], strict=False))
    assert t[-1] >= 0.1 * (len(samples) - 1) * 0.65
    print(f"\nros2 run: {len(samples)} steps over {t[-1]:.2f} s of the backend's clock "
          f"({t[-1] / (0.1 * max(1, len(samples) - 1)):.2f} x the 10 Hz pace)")
    moving = [s for s in samples if s["cmd"][0] > 0.05]
    assert len(moving) > len(samples) / 2
    over = [s["cmd"] for s in samples
            if abs(s["cmd"][0]) > 0.8 + 1e-4 or abs(s["cmd"][1]) > math.pi / 4 + 1e-4]  # 4 digits
    assert not over
    # the scan reached the planner as odom-frame points (the people of the field)
    assert any(s["people"] for s in samples)
    # what went on the wire: the commands of the run, ending with a zero Twist
    assert wait_for(lambda: len(wire.since(t0)) >= len(samples), 10)
    twists = wire.since(t0)
    assert sum(1 for _, v, _ in twists if v > 0.05) >= len(moving) * 0.9
    assert twists[-1][1:] == (0.0, 0.0)
    sent = {(round(s["cmd"][0], 4), round(s["cmd"][1], 4)) for s in moving}  # telemetry's digits
    seen = {(round(v, 4), round(w, 4)) for _, v, w in twists}
    assert len(sent & seen) >= 0.9 * len(sent)

    # the next run starts on a fresh field: the robot-sim reset to the run's set-up
    run2 = start(agent, url, seed=4, scenario="flow", start_positions=[1, 0, 2],
                 time_limit_s=2.0)
    status2 = wait_ended(agent, run2)
    assert status2["state"] == "timeout"
    first = rec.samples(run2)[0]
    assert first["pose"][:2] == pytest.approx(FIELD.robot_start[:2], abs=0.02)
    assert httpx.get(f"{robot.url}/health").json()["trial"]["scenario"] == "flow"


def test_stop_sends_zero_and_nothing_after(agent: httpx.Client, wire: Wire,
                                           receiver: tuple[Receiver, str]) -> None:
    _, url = receiver
    run_id = start(agent, url)
    t0 = time.monotonic()
    assert wire.wait_moving(t0)
    stopped = agent.post(f"/runs/{run_id}/stop").json()
    t_stop = time.monotonic()
    assert stopped["state"] == "stopped"
    time.sleep(0.5)
    after = wire.since(t_stop)
    assert all((v, w) == (0.0, 0.0) for _, v, w in after)
    last = wire.since(t0)[-1]
    assert last[1:] == (0.0, 0.0)


def test_goal_outside_the_field_is_422_goal(agent: httpx.Client,
                                            receiver: tuple[Receiver, str]) -> None:
    _, url = receiver
    for goal in ([10.5, 4.5], [5.0, -0.2]):
        r = agent.post("/runs", json={"planner": "edge-mpc", "goal": goal, "telemetry_url": url})
        assert r.status_code == 422
        assert ["body", "goal"] in [d["loc"] for d in r.json()["detail"]]
    # robot_start is the robot's own (odom): not checked against the field, not used
    run_id = start(agent, url, robot_start=[-50.0, 0.0, 0.0], time_limit_s=0.5)
    assert wait_ended(agent, run_id)["state"] == "timeout"
    assert agent.get(f"/runs/{run_id}").json()["pose"][:2] != [-50.0, 0.0]


def test_estop_to_first_zero_twist_on_the_wire(agent: httpx.Client, wire: Wire,
                                               receiver: tuple[Receiver, str]) -> None:
    """E-stop request -> the first zero Twist the test's DDS reader receives (ms): printed
    (median, max), asserted only to happen at all and before the run ends."""
    _, url = receiver
    latencies = []
    for seed in range(5):
        run_id = start(agent, url, seed=seed)
        assert wire.wait_moving(time.monotonic())
        t0 = time.monotonic()
        assert agent.post("/estop").status_code == 200
        first_zero = wire.first_zero(t0)
        assert first_zero is not None
        latencies.append((first_zero - t0) * 1e3)
        assert wait_ended(agent, run_id)["state"] == "aborted"
        t_end = time.monotonic()
        time.sleep(0.3)
        assert all((v, w) == (0.0, 0.0) for _, v, w in wire.since(t_end))
        assert agent.post("/estop/reset").status_code == 200
    print(f"\ne-stop -> first zero Twist on the wire: median {statistics.median(latencies):.1f}"
          f" ms, max {max(latencies):.1f} ms over {len(latencies)} "
          f"({', '.join(f'{x:.1f}' for x in latencies)})")


def test_close_sends_a_zero_twist(domain: int, robot: ManagedProcess, wire: Wire,
                                  receiver: tuple[Receiver, str], tmp_path: Path) -> None:
    _, url = receiver
    proc = ros2_agent(domain, tmp_path)
    try:
        with httpx.Client(base_url=proc.url, headers=auth(), timeout=60) as client:
            start(client, url)
            assert wire.wait_moving(time.monotonic())
        t0 = time.monotonic()
        assert proc.stop() == 0
    finally:
        proc.kill()
    after = wire.since(t0)
    assert after and after[-1][1:] == (0.0, 0.0)


def test_observe_in_the_odom_frame_with_people(domain: int,
                                               tmp_path: Path, agent_settings: Any) -> None:
    """The backend in this process against a robot-sim with a people topic (its own domain):
    odom pose, scan points in the odom frame on the people's circles, people with stable ids,
    sensor ages."""
    d = domain + 1 if domain < 232 else domain - 1
    settings = agent_settings(robot="ros2", ros_domain_id=d, people_topic="/people")
    backend = Ros2Backend(settings)
    try:
        assert backend.node.age_s("/scan") == math.inf
        with robot_sim(d, tmp_path / "robot.log", "--people-topic", "/people",
                       "--scenario", "flow", "--start-positions", "2,0,1", "--seed", "5"):
            setup = RunSetup(scenario="cross", start_positions=(0, 1, 2),
                             robot_start=(5.0, 5.0, 1.0), goal_m=(9.0, 4.5), seed=2, dt_s=0.1)
            obs = backend.reset(setup)
            assert obs.pose == pytest.approx([*FIELD.robot_start[:2], 0.0], abs=1e-9)
            assert obs.t_s == pytest.approx(0.0, abs=0.1)
            assert wait_for(lambda: getattr(backend.observe().people_tracked, "n", 0) == 6, 10)
            obs = backend.observe()
            people = obs.people_tracked
            assert people is not None and obs.people_truth is None
            assert sorted(people.ids.tolist()) == [1, 2, 3, 4, 5, 6]
            assert obs.scan_m is not None and obs.scan_m.shape[0] > 20
            # every scan point lies on a person's 0.25 m circle (+-2 cm noise, float32, beams)
            d_min = np.min(np.hypot(*(obs.scan_m[:, None, :] - people.pos_m[None]).transpose(
                2, 0, 1)), axis=1)
            assert np.all(np.abs(d_min - 0.25) < 0.06)
            assert obs.sensor_age_s is not None
            # fresh: the robot-sim publishes at 20 Hz (a starved robot-sim process: later)
            assert 0 <= obs.sensor_age_s["scan"] < 5.0 and 0 <= obs.sensor_age_s["odom"] < 5.0
            ids_by_name = dict(backend._people_ids)
            backend.observe()
            assert backend._people_ids == ids_by_name
            with pytest.raises(ConfigError, match="takes \\(v, omega\\)"):
                backend.command(HolonomicAction(0.1, 0.0))
            backend.command(UnicycleAction(2.0, -3.0))  # clipped to the limits on the wire
            assert backend.log.snapshot()[-1].action == UnicycleAction(2.0, -3.0)
        time.sleep(1.5)
        ages = backend.observe().sensor_age_s
        assert ages is not None and ages["odom"] > 1.0  # the robot is gone: stale
    finally:
        backend.close()
    assert os.environ["CYCLONEDDS_URI"] == loopback_config_uri()


def test_a_silent_robot_pauses_the_run_with_the_reason(
        domain: int, wire: Wire, receiver: tuple[Receiver, str], tmp_path: Path) -> None:
    """The DDS robot dies mid-run: ``/scan`` and ``/odom`` go stale, the run pauses "no ...
    for ... s" and only zero Twists go out (its own domain, robot and agent)."""
    _, url = receiver
    d = domain + 2 if domain < 231 else domain - 2
    watch = Ros2Node(d)
    seen = Wire(watch)
    watch.subscribe("/cmd_vel", msgs.Twist, RELIABLE, on_message=seen.on_twist)
    robot = robot_sim(d, tmp_path / "robot.log")
    agent_proc = ros2_agent(d, tmp_path)
    try:
        with httpx.Client(base_url=agent_proc.url, headers=auth(), timeout=60) as client:
            run_id = start(client, url)
            assert seen.wait_moving(time.monotonic())
            robot.kill()
            t_dead = time.monotonic()
            status: dict[str, Any] = {}

            def paused() -> bool:
                status.update(client.get("/status").json())
                return bool(status["state"] == "paused")

            assert wait_for(paused, 10, every_s=0.05), status
            assert status["paused_reason"].startswith(("no scan for", "no odom for"))
            time.sleep(0.3)
            t_paused = time.monotonic()
            time.sleep(0.5)
            assert all((v, w) == (0.0, 0.0) for _, v, w in seen.since(t_paused))
            assert seen.since(t_dead)[-1][1:] == (0.0, 0.0)
            assert client.post(f"/runs/{run_id}/stop").json()["state"] == "stopped"
    finally:
        agent_proc.stop()
        robot.kill()
        watch.close()


def test_no_odom_refuses_the_run_naming_topic_and_domain(domain: int, agent_settings: Any,
                                                        receiver: tuple[Receiver, str]) -> None:
    """No robot on the domain: ``reset`` waits FIRST_ODOM_WAIT_S, then 409 through the app."""
    from planners.agent.app import RunRequest, start_run_from_request
    from planners.agent.runner import Agent
    from planners.errors import RunConflictError

    d = domain + 3 if domain < 229 else domain - 3
    settings = agent_settings(robot="ros2", ros_domain_id=d, odom_topic="/robot1/odom")
    backend = Ros2Backend(settings)
    agent = Agent(settings, backend)
    try:
        t0 = time.monotonic()
        with pytest.raises(RunConflictError, match=rf"no /robot1/odom .* ROS domain {d}"):
            start_run_from_request(agent, RunRequest(planner="edge-mpc", goal=(9.0, 4.5),
                                                         time_limit_s=5.0))
        assert time.monotonic() - t0 >= 3.0
        assert agent.status()["state"] == "idle" and agent.status()["run"] is None
        assert [r.is_zero for r in backend.log.snapshot()] == []  # nothing was commanded
    finally:
        agent.shutdown()
        backend.close()
    assert backend.log.snapshot()[-1].is_zero  # close: a zero Twist
