"""Safety rules against a real agent (uvicorn on 127.0.0.1, sim robot, 10 Hz wall clock).

Times are measured here with ``time.monotonic()`` against the sim backend's command log (the
arrival time of every command the robot got). The asserts are the rules, not the machine's
speed: a stop never comes before its time-out; it comes while the stalled planner still sleeps
(the sleeps are long enough for a 5x slower machine); after an e-stop or a halt, no command but
zero; the latencies themselves are printed (a benchmark: ``tests/agent/test_safety_timing.py``).
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pytest

from planners.registry import PlannerSpec, register, unregister
from planners.types import HolonomicAction, Observation, PlanResult
from tests.agent.helpers import RUN, Receiver, live_agent, serve, wait_for
from tests.timing import load_factor, scaled_s


class FaultyPlanner:
    """Drives at the goal; raises at step ``fail_at`` or sleeps ``sleep_s`` from then on.

    ``stalls`` holds the (start, end) ``time.monotonic()`` of every sleeping step."""

    kinematics = "holonomic"

    def __init__(self, name: str, fail_at: int, sleep_s: float = 0.0) -> None:
        self.name = name
        self.fail_at = fail_at
        self.sleep_s = sleep_s
        self.calls = 0
        self.stalls: list[tuple[float, float]] = []

    def reset(self, *, scene: str, goal_m: np.ndarray, dt_s: float) -> None:
        self.calls = 0

    def act(self, obs: Observation) -> PlanResult:
        self.calls += 1
        if self.calls >= self.fail_at:
            if not self.sleep_s:
                raise RuntimeError("injected planner fault")
            t0 = time.monotonic()
            time.sleep(self.sleep_s)
            self.stalls.append((t0, time.monotonic()))
        d = obs.goal_m - obs.robot_pos_m
        v = d / np.hypot(*d) * 0.5
        return PlanResult(HolonomicAction(v[0], v[1]), {"mpc": 0.0})


BUILT: dict[str, FaultyPlanner] = {}


def build(name: str, **kw: float) -> FaultyPlanner:
    BUILT[name] = FaultyPlanner(name, **kw)  # type: ignore[arg-type]
    return BUILT[name]


@pytest.fixture(autouse=True)
def faulty_planners() -> Iterator[None]:
    """Planners that fail on purpose, registered only while a test of this module runs
    (the registry's contract tests must never see them). ``test-slow`` sleeps 2 s from its
    sixth step, past the deadline; ``test-stall`` sleeps 6 s there (under a lenient deadline:
    the rule under test is another). The sleeps leave the safety thread seconds to act while
    the planner still sleeps, on a machine several times slower than an idle one."""
    register(PlannerSpec(name="test-raises", perceptions=("perfect",),
                         build=lambda spec: build(spec.name, fail_at=6)))
    register(PlannerSpec(name="test-slow", perceptions=("perfect",),
                         build=lambda spec: build(spec.name, fail_at=6, sleep_s=2.0)))
    register(PlannerSpec(name="test-stall", perceptions=("perfect",),
                         build=lambda spec: build(spec.name, fail_at=6, sleep_s=6.0)))
    yield
    for name in ("test-raises", "test-slow", "test-stall"):
        unregister(name)
    BUILT.clear()


def first_zero_after(log, t0: float):
    """The first command after monotonic time ``t0`` that is zero, with all later ones zero."""
    after = [c for c in log if c.t_mono_s > t0]
    for i, c in enumerate(after):
        if all(x.is_zero for x in after[i:]):
            return c
    return None


# The heartbeat and e-stop tests measure the stop, not the planner's deadline: on a loaded CI
# machine an edge-mpc step can exceed the default 100 ms, which would end the run "failed"
# before the rule under test fires. The deadline rule has its own test below.
LENIENT = {"step_deadline_ms": 30_000.0}  # longer than test-stall's 6 s
#: the link-lost time-out of the heartbeat tests: the test sends a heartbeat every 0.25 s (or
#: 0.05 s), and on a loaded machine a POST can take most of a second; 2 s keeps the link up
#: until the test stops the heartbeats (the default 1 s is the same rule)
HEARTBEAT_S = 2.0
#: the deadline of the planner-fault tests: the first five (instant) steps must not trip it
#: on a loaded machine; the slow step sleeps 2 s, well past it
DEADLINE_MS = 500.0


def test_heartbeat_loss_stops_the_robot_after_the_timeout(agent_settings) -> None:
    with live_agent(agent_settings(**LENIENT, heartbeat_timeout_s=HEARTBEAT_S)) as (client, app):
        backend = app.state.agent.backend
        run_id = client.post("/runs", json={**RUN, "planner": "edge-mpc"}).json()["run_id"]
        for _ in range(6):  # 1.5 s of a live link
            client.post("/heartbeat")
            time.sleep(0.25)
        assert client.get(f"/runs/{run_id}").json()["state"] == "running"
        factor = load_factor()
        client.post("/heartbeat")
        t_last = time.monotonic()  # the last heartbeat has been received by now
        assert wait_for(lambda: client.get("/status").json()["state"] == "paused", 5)
        status = client.get("/status").json()
        assert status["paused_reason"] == "link lost"
        time.sleep(0.5)
        log = backend.log.snapshot()
        moving = [c for c in log if c.t_mono_s <= t_last and c.speed > 0]
        assert moving, "the robot was driving while the link was up"
        stop = first_zero_after(log, t_last)
        assert stop is not None
        stop_delay = stop.t_mono_s - t_last
        # the safety thread sleeps until the time-out: its wake-up and halt (an idle machine:
        # well under one 0.1 s step) scaled by the load measured here
        bound_s = scaled_s(HEARTBEAT_S, slack_s=0.1, factor=max(factor, load_factor()))
        print(f"heartbeat loss -> zero velocity after {stop_delay:.3f} s "
              f"(time-out {HEARTBEAT_S:g} s, bound {bound_s:.2f} s)")
        assert HEARTBEAT_S - 0.02 <= stop_delay <= bound_s  # never before the time-out
        assert np.allclose(backend.vel_mps, 0.0)  # the robot stands
        # heartbeats alone do not resume: only the experimenter's POST /resume
        for _ in range(4):
            client.post("/heartbeat")
            time.sleep(0.1)
        assert client.get(f"/runs/{run_id}").json()["state"] == "paused"
        assert client.post(f"/runs/{run_id}/resume").status_code == 200
        t_resume = time.monotonic()

        def drives_again() -> bool:
            client.post("/heartbeat")
            return any(c.speed > 0 for c in backend.log.snapshot() if c.t_mono_s > t_resume)

        assert wait_for(drives_again, 10, every_s=0.2)
        assert client.get(f"/runs/{run_id}").json()["state"] == "running"
        client.post(f"/runs/{run_id}/stop")


def test_link_loss_stops_the_robot_while_the_planner_stalls(agent_settings) -> None:
    """The planner sleeps 6 s in its sixth step; the heartbeats stop as it starts: the safety
    thread halts the robot and pauses the run while the planner is still asleep, and the
    command the planner finally returns is not sent."""
    with live_agent(agent_settings(**LENIENT, heartbeat_timeout_s=HEARTBEAT_S)) as (client, app):
        backend = app.state.agent.backend
        run_id = client.post("/runs", json={**RUN, "planner": "test-stall"}).json()["run_id"]
        planner = BUILT["test-stall"]
        hang_guard = time.monotonic() + 120
        while planner.calls < 6:  # heartbeats until the stall begins
            client.post("/heartbeat")
            t_last = time.monotonic()  # the last heartbeat has been received by now
            assert t_last < hang_guard and client.get("/status").json()["state"] == "running"
            time.sleep(0.05)
        assert wait_for(lambda: client.get("/status").json()["state"] == "paused", 5)
        assert client.get("/status").json()["paused_reason"] == "link lost"
        assert not planner.stalls, "the run paused before the planner returned"
        assert wait_for(lambda: planner.stalls, 10)
        time.sleep(0.3)
        log = backend.log.snapshot()
        stall_start, stall_end = planner.stalls[0]
        stop = first_zero_after(log, t_last)
        assert stop is not None and stall_start < stop.t_mono_s < stall_end
        assert stop.t_mono_s - t_last >= HEARTBEAT_S - 0.02
        assert [c.is_zero for c in log[:5]] == [False] * 5
        assert all(c.is_zero for c in log[5:])  # the stalled step's command was dropped
        client.post(f"/runs/{run_id}/stop")


def test_estop_zero_before_the_answer_aborts_and_latches(agent_settings) -> None:
    receiver = Receiver()
    settings = agent_settings(**LENIENT, heartbeat_timeout_s=60.0)  # the link is not the rule
    with serve(receiver.app()) as app_url, live_agent(settings) as (client, app):
        backend = app.state.agent.backend
        body = {**RUN, "planner": "edge-mpc", "telemetry_url": f"{app_url}/api/robot/telemetry"}
        run_id = client.post("/runs", json=body).json()["run_id"]
        for _ in range(4):
            client.post("/heartbeat")
            time.sleep(0.25)
        t_sent = time.monotonic()
        assert client.post("/estop").status_code == 200
        t_answered = time.monotonic()
        assert wait_for(lambda: client.get(f"/runs/{run_id}").json()["state"] == "aborted", 5)
        log = backend.log.snapshot()
        before = [c for c in log if c.t_mono_s <= t_sent]
        assert before and before[-1].speed > 0  # it was driving
        # the handler itself halted the robot: zero before the answer, not at the next step (a
        # control step may still have sent between the request and the handler)
        stop = first_zero_after(log, t_sent)
        assert stop is not None and stop.t_mono_s < t_answered
        print(f"e-stop -> zero velocity after {(stop.t_mono_s - t_sent) * 1e3:.1f} ms")
        status = client.get("/status").json()
        assert status["state"] == "estopped" and status["estop"] is True
        # latched: no new run until reset, and the robot is not commanded again
        r = client.post("/runs", json=RUN)
        assert r.status_code == 409 and "e-stop" in r.json()["detail"]
        n = len(backend.log.snapshot())
        time.sleep(0.3)
        assert len(backend.log.snapshot()) == n
        assert client.post("/estop/reset").json() == {"estop": False}
        assert client.get("/status").json()["state"] == "idle"
        again = client.post("/runs", json=RUN)
        assert again.status_code == 201
        client.post(f"/runs/{again.json()['run_id']}/stop")
        assert wait_for(lambda: any(e["kind"] == "estop" for e in receiver.events(run_id)), 10)
        kinds = [e["kind"] for e in receiver.events(run_id)]
        assert kinds[0] == "start" and kinds[-1] == "estop"


def test_estop_while_the_planner_stalls_stops_at_once_and_aborts(agent_settings) -> None:
    with live_agent(agent_settings(**LENIENT, heartbeat_timeout_s=60.0)) as (client, app):
        backend = app.state.agent.backend
        run_id = client.post("/runs", json={**RUN, "planner": "test-stall"}).json()["run_id"]
        planner = BUILT["test-stall"]
        assert wait_for(lambda: planner.calls >= 6, 20)
        t_sent = time.monotonic()
        assert client.post("/estop").status_code == 200
        t_answered = time.monotonic()
        assert not planner.stalls  # still asleep
        assert wait_for(lambda: client.get(f"/runs/{run_id}").json()["state"] == "aborted", 10)
        log = backend.log.snapshot()
        after = [c for c in log if c.t_mono_s > t_sent]  # the planner sleeps: nothing else
        assert after and t_sent < after[0].t_mono_s < t_answered < planner.stalls[0][1]
        assert [c.is_zero for c in log] == [False] * 5 + [True] * (len(log) - 5)
        assert client.post("/estop/reset").status_code == 200


@pytest.mark.parametrize(("planner", "message"), [
    ("test-raises", "RuntimeError: injected planner fault"),
    ("test-slow", "over the 500 ms deadline; zero velocity was sent at the deadline"),
])
def test_planner_fault_fails_the_run_with_zero_velocity(agent_settings, planner: str,
                                                        message: str) -> None:
    settings = agent_settings(heartbeat_timeout_s=60.0, step_deadline_ms=DEADLINE_MS)
    with live_agent(settings) as (client, app):
        backend = app.state.agent.backend
        run_id = client.post("/runs", json={**RUN, "planner": planner}).json()["run_id"]
        client.post("/heartbeat")
        assert wait_for(lambda: client.get(f"/runs/{run_id}").json()["state"] == "failed", 30)
        status = client.get(f"/runs/{run_id}").json()
        assert message in status["error"]
        log = backend.log.snapshot()
        assert status["steps"] == 6
        assert client.get("/status").json()["state"] == "idle"
        if planner == "test-raises":
            # five good steps drove; the faulty sixth sent zero, and nothing came after it
            assert [c.is_zero for c in log] == [False] * 5 + [True]
            return
        # the slow sixth step: the safety thread's zero while the planner slept (past the
        # deadline), then the step's own zero when it returned; its command was never sent
        assert [c.is_zero for c in log] == [False] * 5 + [True, True]
        (start, end), = BUILT[planner].stalls
        halt = log[5]
        # the deadline runs from the step's start: after the fifth step's command, before the
        # planner's own clock ``start`` (later than the step's start on a loaded machine)
        assert log[4].t_mono_s + DEADLINE_MS / 1e3 <= halt.t_mono_s < end
        assert log[6].t_mono_s >= end
        print(f"planner past its deadline -> zero {(halt.t_mono_s - start) * 1e3:.1f} ms "
              "after the step began")
