"""Measured (issue 19, "Show"): e-stop request -> first zero command, and a stalled planner
-> first zero command, on the sim robot behind a real agent (uvicorn on 127.0.0.1).

A benchmark that runs as a test: it prints median and max over ``TRIES`` tries, e.g.
``python -m pytest -q -n 0 -s tests/agent/test_safety_timing.py``. The asserts are causal,
not timings (a loaded machine must not fail them): the e-stop's zero reaches the robot before
the HTTP answer does (the handler halts the robot itself), and a stalled planner's zero comes
after the deadline and while the planner still sleeps. The DDS wire (ros2 backend) is measured
in tests/agent/test_ros2_backend.py.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Iterator

import numpy as np
import pytest

from planners.registry import PlannerSpec, register, unregister
from planners.types import HolonomicAction, Observation, PlanResult
from tests.agent.helpers import RUN, live_agent, wait_for
from tests.agent.test_safety import first_zero_after

TRIES = 5
STALL_S = 2.0

pytestmark = pytest.mark.slow


class Staller:
    """Drives at the goal; its ``stall_at``-th step sleeps ``STALL_S`` (start, end kept)."""

    kinematics = "holonomic"

    def __init__(self, name: str, stall_at: int) -> None:
        self.name = name
        self.stall_at = stall_at
        self.calls = 0
        self.stalls: list[tuple[float, float]] = []

    def reset(self, *, scene: str, goal_m: np.ndarray, dt_s: float) -> None:
        self.calls = 0

    def act(self, obs: Observation) -> PlanResult:
        self.calls += 1
        if self.calls == self.stall_at:
            t0 = time.monotonic()
            time.sleep(STALL_S)
            self.stalls.append((t0, time.monotonic()))
        d = obs.goal_m - obs.robot_pos_m
        v = d / np.hypot(*d) * 0.5
        return PlanResult(HolonomicAction(v[0], v[1]))


BUILT: list[Staller] = []


@pytest.fixture(autouse=True)
def staller() -> Iterator[None]:
    def build(spec: PlannerSpec) -> Staller:
        BUILT.append(Staller(spec.name, stall_at=6))
        return BUILT[-1]

    register(PlannerSpec(name="bench-stall", perceptions=("perfect",), build=build))
    yield
    unregister("bench-stall")
    BUILT.clear()


def summary(label: str, ms: list[float]) -> str:
    return (f"{label}: median {statistics.median(ms):.1f} ms, max {max(ms):.1f} ms over "
            f"{len(ms)} tries ({', '.join(f'{v:.1f}' for v in ms)})")


def test_estop_to_first_zero_ms(agent_settings) -> None:
    lat: list[float] = []
    with live_agent(agent_settings(step_deadline_ms=5000.0, heartbeat_timeout_s=60.0)) as (
            client, app):
        backend = app.state.agent.backend
        for _ in range(TRIES):
            run_id = client.post("/runs", json=RUN).json()["run_id"]
            assert wait_for(lambda r=run_id: client.get(f"/runs/{r}").json()["steps"] >= 5, 20)
            t_sent = time.monotonic()
            assert client.post("/estop").status_code == 200
            t_answered = time.monotonic()
            # a control step may still send between the request and the handler: the stop is
            # the first zero after which every command is zero
            stop = first_zero_after(backend.log.snapshot(), t_sent)
            assert stop is not None and stop.t_mono_s < t_answered
            lat.append((stop.t_mono_s - t_sent) * 1e3)
            assert wait_for(lambda r=run_id: client.get(f"/runs/{r}").json()["state"] == "aborted",
                            10)
            # nothing but zero from the stop on (a step in flight before the handler may have
            # sent one non-zero command after t_sent: that one is before the stop)
            assert all(c.is_zero for c in backend.log.snapshot() if c.t_mono_s >= stop.t_mono_s)
            client.post("/estop/reset")
    print("\n" + summary("e-stop request -> first zero (sim)", lat))


def test_planner_stall_to_first_zero_ms(agent_settings) -> None:
    lat: list[float] = []
    with live_agent(agent_settings(heartbeat_timeout_s=60.0)) as (client, app):
        backend = app.state.agent.backend
        for _ in range(TRIES):
            run_id = client.post("/runs", json={**RUN, "planner": "bench-stall"}).json()[
                "run_id"]
            assert wait_for(lambda r=run_id: client.get(f"/runs/{r}").json()["state"] == "failed",
                            30)
            (start, end), = BUILT[-1].stalls
            log = backend.log.snapshot()
            i = next(i for i, c in enumerate(log) if c.t_mono_s > start)
            zero = log[i]
            # the deadline runs from the step's start, which lies between the previous step's
            # command and the planner's own clock (``start``; on a loaded machine later)
            assert zero.is_zero and log[i - 1].t_mono_s + 0.1 <= zero.t_mono_s < end
            lat.append((zero.t_mono_s - start) * 1e3)
    print("\n" + summary("planner stall (2 s act) -> first zero (sim; 100 ms deadline)", lat))
