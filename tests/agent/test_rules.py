"""The control loop's end rules and pauses against the real core agent and the sim robot:
collision before goal, the geofence, the stuck rule, stale sensor data, a paused run's
time-out, and the e-stop while paused.

The agent runs without HTTP (``Agent`` with a real SQLite spool; events are read back from the
spooled batches). Planners are small scripted ones (each a real :class:`planners.types.Planner`).
The robot is :class:`SimBackend` or a subclass of it that changes one thing: a person standing
where the test needs one, or the sensor ages a ROS 2 robot would report (the sim has no stale
data of its own).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from typing import Any

import numpy as np
import pytest

from planners.agent.backends.base import People, RobotObservation, RunSetup
from planners.agent.backends.sim import SimBackend
from planners.agent.planning import OnboardPlanner
from planners.agent.runner import Agent
from planners.agent.spool import TelemetrySpool
from planners.types import Observation, PlanResult, UnicycleAction
from tests.agent.helpers import wait_for
from tests.timing import load_factor, scaled_s

URL = "http://127.0.0.1:9/api/robot/telemetry"  # never sent: the agent has no sender here


class Scripted:
    """A unicycle planner: ``v`` m/s straight ahead for its first ``n_moves`` steps, then 0."""

    kinematics = "unicycle"

    def __init__(self, v: float = 0.8, n_moves: int = 10**9) -> None:
        self.name = "scripted"
        self.v = v
        self.n_moves = n_moves
        self.calls = 0

    def reset(self, *, scene: str, goal_m: np.ndarray, dt_s: float) -> None:
        self.calls = 0

    def act(self, obs: Observation) -> PlanResult:
        self.calls += 1
        return PlanResult(UnicycleAction(self.v if self.calls <= self.n_moves else 0.0, 0.0))


class Bystander(SimBackend):
    """The sim field with one more person standing at ``xy`` (seen by the scan, in the truth)."""

    def __init__(self, xy: tuple[float, float]) -> None:
        super().__init__()
        self.xy = np.asarray(xy, float)

    def _people(self) -> People:
        p = super()._people()
        return People(np.r_[p.ids, 99], np.vstack([p.pos_m, self.xy]),
                      np.vstack([p.vel_mps, np.zeros(2)]))


class AgedSensors(SimBackend):
    """The sim field reporting ``ages`` as its sensor ages (set by the test at any time)."""

    def __init__(self) -> None:
        super().__init__()
        self.ages: dict[str, float] = {"scan": 0.05, "odom": 0.02}

    def observe(self) -> RobotObservation:
        return dataclasses.replace(super().observe(), sensor_age_s=dict(self.ages))


def start(agent: Agent, planner: Scripted, *, robot_start=(1.0, 4.5, 0.0), goal=(9.0, 4.5),
          time_limit_s: float = 60.0) -> str:
    onboard = OnboardPlanner(requested="scripted", name="scripted", perception="tracked",
                             ground_truth_people=False, record_scan=False, overrides={})
    setup = RunSetup(scenario="cross", start_positions=(0, 1, 2), robot_start=robot_start,
                     goal_m=goal, seed=1, dt_s=agent.settings.dt_s)
    return agent.start_run(onboard=onboard, planner=planner, setup=setup, trial_id=None,
                           time_limit_s=time_limit_s, telemetry_url=URL)


def batches(spool: TelemetrySpool, run_id: str) -> list[dict[str, Any]]:
    return [json.loads(b.body) for b in spool.batches(run_id)]


def events(spool: TelemetrySpool, run_id: str) -> list[tuple[str, str]]:
    return [(e["kind"], e["detail"]) for b in batches(spool, run_id) for e in b["events"]]


def samples(spool: TelemetrySpool, run_id: str) -> list[dict[str, Any]]:
    return [s for b in batches(spool, run_id) for s in b["samples"]]


@pytest.fixture
def make_agent(agent_settings):
    made: list[tuple[Agent, TelemetrySpool]] = []

    def make(backend: SimBackend | None = None, **overrides: Any) -> tuple[Agent, TelemetrySpool]:
        values = {"realtime": False, "heartbeat_timeout_s": 3600.0, "step_deadline_ms": 10_000.0,
                  **overrides}
        settings = agent_settings(**values)
        spool = TelemetrySpool(settings.spool_path)
        agent = Agent(settings, backend or SimBackend(), spool)
        made.append((agent, spool))
        return agent, spool

    yield make
    for agent, spool in made:
        agent.shutdown()
        spool.close()


@pytest.mark.parametrize(("person_x", "outcome"), [(9.2, "collision"), (9.45, "goal")])
def test_collision_is_checked_before_the_goal(make_agent, person_x: float, outcome: str) -> None:
    # The robot starts 0.2 m from its goal (within the 0.5 m radius) with a person standing
    # 0.4 m from it (closer than 0.5 m: both ends hold at step 0): collision. The person at
    # 0.65 m: goal.
    agent, spool = make_agent(Bystander((person_x, 4.5)))
    run_id = start(agent, Scripted(), robot_start=(8.8, 4.5, 0.0))
    assert agent.wait(120)
    status = agent.run_status(run_id)
    assert status["state"] == outcome and status["steps"] == 1
    kinds = [k for k, _ in events(spool, run_id)]
    assert kinds == ["start", outcome]
    if outcome == "collision":
        assert events(spool, run_id)[-1][1] == "person at 0.40 m"
    assert agent.backend.log.snapshot()[-1].is_zero


def test_leaving_the_field_stops_the_robot_and_ends_left_field(make_agent) -> None:
    # 0.3 m from the field's left edge, facing out, at 0.8 m/s: x = 0.3 - 0.08 k, outside
    # (x < 0) first at k = 4 (x = -0.02, t = 0.4 s).
    agent, spool = make_agent()
    run_id = start(agent, Scripted(), robot_start=(0.3, 4.5, math.pi))
    assert agent.wait(120)
    status = agent.run_status(run_id)
    assert status["state"] == "left_field" and status["steps"] == 5
    assert status["pose"][0] == pytest.approx(-0.02, abs=1e-9)
    kind, detail = events(spool, run_id)[-1]
    assert kind == "left_field"
    assert detail == "robot at (-0.02, 4.50) m, outside the field [0, 10] x [0, 9] m"
    log = agent.backend.log.snapshot()
    assert [c.is_zero for c in log] == [False] * 4 + [True]
    assert samples(spool, run_id)[-1]["t_s"] == pytest.approx(0.4)


def test_a_smaller_field_is_the_fence(make_agent) -> None:
    # --field 0,0,2,9: the robot driving +x from x = 1 leaves at x > 2: k = 13 (x = 2.04)
    agent, spool = make_agent(field=(0.0, 0.0, 2.0, 9.0))
    run_id = start(agent, Scripted(), goal=(1.9, 8.0))
    assert agent.wait(120)
    status = agent.run_status(run_id)
    assert status["state"] == "left_field" and status["steps"] == 14
    assert status["pose"][0] == pytest.approx(2.04, abs=1e-9)


def test_no_progress_for_stuck_after_s_ends_stuck(make_agent) -> None:
    # 0.8 m/s straight at the goal 8 m ahead for 10 steps, then standing. Distance 8 - 0.08 k;
    # progress of 0.3 m is counted at k = 4 (0.32 m) and k = 8 (0.64 m); k = 10 adds 0.16 m
    # only. The last progress at t = 0.8 s: stuck at t = 0.8 + 2.0 = 2.8 s (k = 28).
    agent, spool = make_agent(stuck_after_s=2.0, stuck_progress_m=0.3)
    run_id = start(agent, Scripted(n_moves=10))
    assert agent.wait(120)
    status = agent.run_status(run_id)
    assert status["state"] == "stuck" and status["steps"] == 29
    kind, detail = events(spool, run_id)[-1]
    assert kind == "stuck"
    assert detail == "no 0.3 m of progress towards the goal for 2.0 s (7.20 m from it)"
    assert samples(spool, run_id)[-1]["t_s"] == pytest.approx(2.8)


def test_progress_keeps_a_slow_run_from_being_stuck(make_agent) -> None:
    # 0.1 m/s: 0.3 m of progress every 3 s, so a 3.5 s stuck limit never fires; the run goes
    # on to its time limit
    agent, spool = make_agent(stuck_after_s=3.5, stuck_progress_m=0.3)
    run_id = start(agent, Scripted(v=0.1), time_limit_s=12.0)
    assert agent.wait(60)
    assert agent.run_status(run_id)["state"] == "timeout"


def test_stale_sensor_data_pauses_until_the_experimenter_resumes(make_agent) -> None:
    backend = AgedSensors()
    agent, spool = make_agent(backend, realtime=True)
    run_id = start(agent, Scripted(v=0.2))
    assert wait_for(lambda: agent.run_status(run_id)["steps"] >= 3, 20)
    backend.ages = {"scan": 0.6, "odom": 0.02}
    assert wait_for(lambda: agent.status()["state"] == "paused", 10)
    assert agent.status()["paused_reason"] == "no scan for 0.6 s"
    t_paused = time.monotonic()
    backend.ages = {"scan": 0.05, "odom": 0.02}  # fresh again: the run stays paused
    time.sleep(0.5)
    assert agent.run_status(run_id)["state"] == "paused"
    log = backend.log.snapshot()
    assert all(c.is_zero for c in log if c.t_mono_s > t_paused)
    agent.resume(run_id)
    assert wait_for(lambda: agent.run_status(run_id)["state"] == "running", 10)
    t_resumed = time.monotonic()
    assert wait_for(lambda: any(not c.is_zero for c in backend.log.snapshot()
                                if c.t_mono_s > t_resumed), 10)
    # resumed while /odom is stale: paused again at once, with that reason
    backend.ages = {"scan": 0.05, "odom": math.inf}
    assert wait_for(lambda: agent.status()["state"] == "paused", 10)
    assert agent.status()["paused_reason"] == "no odom yet"
    agent.stop_run(run_id)
    kinds = [(k, d) for k, d in events(spool, run_id) if k != "start"]
    assert kinds == [("paused", "no scan for 0.6 s"), ("resumed", "resumed by the experimenter"),
                     ("paused", "no odom yet"), ("stop", "stopped by the experimenter")]


def test_a_paused_run_times_out_after_paused_timeout_s(make_agent) -> None:
    agent, spool = make_agent(realtime=True, heartbeat_timeout_s=0.3, paused_timeout_s=0.5)
    factor = load_factor()
    run_id = start(agent, Scripted(v=0.2))  # no heartbeat ever comes: paused after 0.3 s
    assert wait_for(lambda: agent.status()["state"] == "paused", 10)
    assert agent.wait(60)
    assert agent.run_status(run_id)["state"] == "timeout"
    (k1, d1), (k2, d2) = events(spool, run_id)[-2:]
    assert k1 == "link_lost" and d1.startswith("no heartbeat for ") and d1.endswith(" s")
    assert k2 == "timeout" and d2.startswith("paused for ") and d2.endswith(" s (link lost)")
    # each never before its time-out; after it by at most a step (0.1 s) or so: the safety
    # thread's wake-up, the paused loop's step, scaled by the load measured here
    factor = max(factor, load_factor())
    lost_s, paused_s = float(d1.split()[3]), float(d2.split()[2])
    assert 0.3 <= lost_s <= scaled_s(0.3, slack_s=0.1, factor=factor), d1
    assert 0.5 <= paused_s <= scaled_s(0.5, slack_s=0.2, factor=factor), d2


def test_estop_while_paused_aborts_with_no_command_after_but_zero(make_agent) -> None:
    agent, spool = make_agent(realtime=True, heartbeat_timeout_s=0.3)
    run_id = start(agent, Scripted(v=0.5))
    assert wait_for(lambda: agent.status()["state"] == "paused", 10)
    log = agent.backend.log.snapshot()
    first_zero = next(i for i, c in enumerate(log) if c.is_zero)
    assert first_zero > 0 and all(not c.is_zero for c in log[:first_zero])
    # paused steps: zero (two of them, however slow the machine)
    assert wait_for(lambda: len(agent.backend.log.snapshot()) >= first_zero + 3, 10)
    agent.estop()
    assert agent.wait(60)
    assert agent.run_status(run_id)["state"] == "aborted"
    log = agent.backend.log.snapshot()
    assert all(c.is_zero for c in log[first_zero:])
    assert len(log) - first_zero >= 4  # the halt, paused steps, the e-stop's halt, the last
    kinds = [k for k, _ in events(spool, run_id)]
    assert kinds == ["start", "link_lost", "estop"]
    assert agent.status()["state"] == "estopped"


def test_an_estop_reset_at_once_still_ends_the_run_aborted(make_agent) -> None:
    # found in the app's e-stop/reset test: the reset came before the loop's next step, the
    # latch was gone when the loop looked, and the run drove on to its goal
    agent, spool = make_agent(realtime=True, heartbeat_timeout_s=60.0)
    run_id = start(agent, Scripted(v=0.5))
    assert wait_for(lambda: agent.run_status(run_id)["steps"] >= 3, 10)
    agent.estop()
    n_before = len(agent.backend.log.snapshot())
    agent.estop_reset()
    assert agent.wait(60)
    assert agent.run_status(run_id)["state"] == "aborted"
    log = agent.backend.log.snapshot()
    assert log[n_before - 1].is_zero  # the e-stop's halt
    assert all(c.is_zero for c in log[n_before - 1:])
    assert [k for k, _ in events(spool, run_id)] == ["start", "estop"]
    assert agent.status()["state"] == "idle"  # reset: the next run may start


def test_heartbeat_says_whether_the_agent_knows_a_run(make_agent) -> None:
    agent, _ = make_agent()
    assert agent.heartbeat() is None
    assert agent.heartbeat("0123456789abcdef") == {"run_id": "0123456789abcdef",
                                                   "known": False, "state": None}
    first = start(agent, Scripted(), robot_start=(0.3, 4.5, math.pi))
    assert agent.wait(120)
    second = start(agent, Scripted(n_moves=0), time_limit_s=0.5)
    assert agent.wait(120)
    # the earlier run is still known (ended), with its own state
    assert agent.heartbeat(first) == {"run_id": first, "known": True, "state": "left_field"}
    assert agent.heartbeat(second) == {"run_id": second, "known": True, "state": "timeout"}
    assert agent.run_status(first)["state"] == "left_field"
