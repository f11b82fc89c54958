"""The agent's core: one run at a time, the 10 Hz control loop and the safety rules.

:class:`Agent` owns the backend and the current run. ``start_run`` builds and warms up the
planner, resets the backend and starts the control-loop thread; HTTP handlers only set flags
(stop, resume, e-stop, heartbeat) under the agent's lock, and the loop acts on them at its next
step. One control step (:meth:`Agent._step`), every ``1 / control_rate_hz`` seconds:

1. observe (the backend's clock ``t_s``, pose, velocity, scan);
2. safety and ends, in this order: e-stop -> zero velocity, run ``aborted`` (event ``estop``);
   stop request -> ``stopped`` (``stop``); no heartbeat for ``heartbeat_timeout_s`` (wall
   clock) -> ``paused``, "link lost" (``link_lost``), zero velocity until
   ``POST /runs/{id}/resume`` (``resumed``); goal within ``goal_radius_m`` -> ``goal``;
   a person closer than ``collision_dist_m`` (sim only) -> ``collision``; ``t_s >=
   time_limit_s`` while running -> ``timeout``;
3. running: perception (:class:`planners.agent.tracking.ScanTracker`), ``planner.act``,
   timed with ``perf_counter``; an exception or a step over ``step_deadline_ms`` -> zero
   velocity, run ``failed`` with the error (event ``error``); else the command is sent
   (holonomic output converted for a differential drive, :mod:`planners.agent.drive`);
4. one telemetry sample (the command actually sent, zero on stops and pauses).

A run's terminal step sends zero velocity; without a run nothing commands the backend (it holds
its last command, which is always zero). Before the run starts the planner is reset, run once
on the first observation (a warm-up: lazy model loading is not a control step) and reset
again; the backend is reset after the warm-up, so the seed alone decides the run.
"""

from __future__ import annotations

import contextlib
import enum
import math
import secrets
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from planners.agent.backends.base import (
    ZERO,
    EndOfRecording,
    RobotBackend,
    RobotObservation,
    RunSetup,
)
from planners.agent.drive import holonomic_to_unicycle
from planners.agent.planning import PLANNER_SCENE, OnboardPlanner, build_observation
from planners.agent.settings import AgentSettings
from planners.agent.spool import TelemetrySender, TelemetrySpool
from planners.agent.telemetry import (
    SampleListener,
    TelemetryRecorder,
    downsample_scan,
    make_sample,
    polygons,
)
from planners.agent.tracking import ScanTracker
from planners.errors import RunConflictError, RunNotFoundError
from planners.types import Action, HolonomicAction, Observation, Planner

__all__ = ["Agent", "Run", "RunState"]


class RunState(enum.StrEnum):
    RUNNING = "running"
    PAUSED = "paused"
    GOAL = "goal"
    COLLISION = "collision"
    TIMEOUT = "timeout"
    STOPPED = "stopped"
    ABORTED = "aborted"
    FAILED = "failed"
    LEFT_FIELD = "left_field"
    STUCK = "stuck"

    @property
    def live(self) -> bool:
        return self in (RunState.RUNNING, RunState.PAUSED)


@dataclass
class Run:
    """One run: what the app asked for and where it stands (``status()`` is ``RunStatus``)."""

    run_id: str
    trial_id: int | None
    onboard: OnboardPlanner
    setup: RunSetup
    time_limit_s: float
    telemetry_url: str | None
    state: RunState = RunState.RUNNING
    error: str | None = None
    paused_reason: str | None = None
    steps: int = 0
    t_s: float = 0.0
    pose: list[float] = field(default_factory=lambda: [math.nan] * 3)
    stop_requested: bool = False
    resume_requested: bool = False

    def status(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "run_id": self.run_id, "trial_id": self.trial_id, "planner": self.onboard.requested,
            "state": self.state.value, "error": self.error, "steps": self.steps,
            "t_s": round(self.t_s, 4), "pose": self.pose,
        }
        if self.onboard.stand_in is not None:
            out["planner_stand_in"] = self.onboard.stand_in
        return out


class Agent:
    """The onboard agent's state and control loop (see the module docstring).

    Parameters
    ----------
    settings : agent settings.
    backend : the robot.
    spool : the telemetry spool (None: telemetry is not kept).
    sender : the thread that empties the spool (woken after each batch).
    listeners : called with every telemetry sample on the control thread
        (:data:`planners.agent.telemetry.SampleListener`, e.g. the Foxglove live view).
    """

    def __init__(self, settings: AgentSettings, backend: RobotBackend,
                 spool: TelemetrySpool | None = None,
                 sender: TelemetrySender | None = None, *,
                 listeners: Sequence[SampleListener] = ()) -> None:
        self.settings = settings
        self.backend = backend
        self.spool = spool
        self.sender = sender
        self.listeners = tuple(listeners)
        self._lock = threading.Lock()
        self._estop = False
        self._last_heartbeat = time.monotonic()
        self._run: Run | None = None
        self._thread: threading.Thread | None = None
        self._last_step_ms: float | None = None
        self._pose: list[float] | None = None

    # ------------------------------------------------------------------ commands from the app
    def heartbeat(self) -> None:
        with self._lock:
            self._last_heartbeat = time.monotonic()

    def estop(self) -> None:
        """Latch the e-stop; the loop sends zero velocity at its next step, the run aborts."""
        with self._lock:
            self._estop = True

    def estop_reset(self) -> None:
        with self._lock:
            self._estop = False

    def _get(self, run_id: str) -> Run:
        run = self._run
        if run is None or run.run_id != run_id:
            raise RunNotFoundError(f"no run {run_id!r} on this agent")
        return run

    def stop_run(self, run_id: str, *, wait_s: float = 2.0) -> dict[str, Any]:
        """Ask the loop to stop ``run_id``; returns its status once it has stopped."""
        with self._lock:
            run = self._get(run_id)
            if not run.state.live:
                raise RunConflictError(f"run {run_id} already ended ({run.state.value})")
            run.stop_requested = True
            thread = self._thread
        if thread is not None:
            thread.join(timeout=wait_s)
        return self.run_status(run_id)

    def resume(self, run_id: str) -> dict[str, Any]:
        """The experimenter's resume of a run paused by a lost link."""
        with self._lock:
            run = self._get(run_id)
            if run.state is not RunState.PAUSED:
                raise RunConflictError(f"run {run_id} is {run.state.value}, not paused")
            run.resume_requested = True
            self._last_heartbeat = time.monotonic()
            return run.status()

    def run_status(self, run_id: str) -> dict[str, Any]:
        with self._lock:
            return self._get(run_id).status()

    def status(self) -> dict[str, Any]:
        with self._lock:
            run = self._run
            if self._estop:
                state = "estopped"
            elif run is not None and run.state.live:
                state = run.state.value
            else:
                state = "idle"
            return {
                "state": state,
                "paused_reason": run.paused_reason if run is not None and run.state.live else None,
                "run": run.status() if run is not None else None,
                "pose": self._pose,
                "last_step_ms": self._last_step_ms,
                "estop": self._estop,
                "spool_pending": self.spool.count() if self.spool is not None else 0,
                "telemetry_error": self.sender.last_error if self.sender is not None else None,
            }

    # ------------------------------------------------------------------ starting a run
    def start_run(self, *, onboard: OnboardPlanner, planner: Planner, setup: RunSetup,
                  trial_id: int | None, time_limit_s: float,
                  telemetry_url: str | None) -> str:
        """Start a run; RunConflictError while one is live or the e-stop is latched."""
        with self._lock:
            if self._estop:
                raise RunConflictError("the e-stop is latched; reset it first (POST /estop/reset)")
            if self._run is not None and self._run.state.live:
                raise RunConflictError(f"run {self._run.run_id} is live")
            if self._thread is not None and self._thread.is_alive():
                raise RunConflictError("the previous run is still finishing")
            run = Run(run_id=secrets.token_hex(8), trial_id=trial_id, onboard=onboard,
                      setup=setup, time_limit_s=time_limit_s, telemetry_url=telemetry_url)
            self._run = run  # claims the agent: a concurrent start gets 409
        try:
            self._prepare(planner, setup)
        except Exception:
            with self._lock:
                self._run = None
            raise
        recorder = TelemetryRecorder(
            run.run_id, telemetry_url, self.spool, self.settings.batch_steps,
            on_batch=self.sender.wake if self.sender is not None else (lambda: None),
            listeners=self.listeners,
        )
        with self._lock:
            self._last_heartbeat = time.monotonic()
            self._thread = threading.Thread(
                target=self._loop, args=(run, planner, recorder), name=f"run-{run.run_id}",
                daemon=True)
            self._thread.start()
        return run.run_id

    def _prepare(self, planner: Planner, setup: RunSetup) -> None:
        goal = np.asarray(setup.goal_m, float)
        dt = self.settings.dt_s
        obs0 = self.backend.reset(setup)
        planner.reset(scene=PLANNER_SCENE, goal_m=goal, dt_s=dt)
        tracker = ScanTracker()
        tracked = tracker.update(obs0.scan_m, t_s=obs0.t_s, dt_s=dt, robot_pose=obs0.pose)
        onboard = self._run.onboard if self._run is not None else None
        assert onboard is not None
        observation, _ = build_observation(onboard, obs0, tracked, goal_m=goal, dt_s=dt)
        planner.act(observation)  # warm-up, not a control step
        planner.reset(scene=PLANNER_SCENE, goal_m=goal, dt_s=dt)
        self.backend.reset(setup)

    def wait(self, timeout_s: float | None = None) -> bool:
        """Wait for the current run's loop to end; True when it has."""
        thread = self._thread
        if thread is None:
            return True
        thread.join(timeout=timeout_s)
        return not thread.is_alive()

    def shutdown(self) -> None:
        """Stop a live run (zero velocity) and wait for the loop."""
        with self._lock:
            if self._run is not None and self._run.state.live:
                self._run.stop_requested = True
        self.wait(timeout_s=5.0)

    # ------------------------------------------------------------------ the loop
    def _loop(self, run: Run, planner: Planner, recorder: TelemetryRecorder) -> None:
        tracker = ScanTracker()
        next_tick = time.monotonic()
        try:
            while run.state.live:
                if self.settings.realtime or run.state is RunState.PAUSED:
                    delay = next_tick - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                    period = self.settings.dt_s / (
                        self.settings.speed if run.state is RunState.RUNNING else 1.0)
                    next_tick = max(next_tick + period, time.monotonic())
                self._step(run, planner, tracker, recorder)
        except Exception as exc:  # a backend fault: the robot must stop all the same
            self._end(run, recorder, RunState.FAILED, "error",
                      f"{type(exc).__name__}: {exc}", t_s=run.t_s)
            self._send_zero()
        finally:
            recorder.flush()

    def _send_zero(self) -> None:
        with contextlib.suppress(Exception):  # nothing more can be done for a dead backend
            self.backend.command(ZERO)

    def _end(self, run: Run, recorder: TelemetryRecorder, state: RunState, kind: str,
             detail: str, *, t_s: float) -> None:
        recorder.event(t_s, kind, detail)
        with self._lock:
            run.state = state
            run.paused_reason = None
            if state is RunState.FAILED:
                run.error = detail

    def _safety(self, run: Run, obs: RobotObservation,
                recorder: TelemetryRecorder) -> tuple[RunState, str, str] | None:
        """Flags and ends before planning: (end state, event, detail) or None; updates pause."""
        s = self.settings
        now = time.monotonic()
        with self._lock:
            estop, stop = self._estop, run.stop_requested
            resume, run.resume_requested = run.resume_requested, False
            hb_age = now - self._last_heartbeat
        if estop:
            return RunState.ABORTED, "estop", "e-stop"
        if stop:
            return RunState.STOPPED, "stop", "stopped by the experimenter"
        if run.state is RunState.PAUSED and resume:
            with self._lock:
                run.state, run.paused_reason = RunState.RUNNING, None
            recorder.event(obs.t_s, "resumed", "resumed by the experimenter")
        elif run.state is RunState.RUNNING and hb_age > s.heartbeat_timeout_s:
            with self._lock:
                run.state, run.paused_reason = RunState.PAUSED, "link lost"
            recorder.event(obs.t_s, "link_lost", f"no heartbeat for {hb_age:.2f} s")
        dist = float(np.hypot(*(obs.xy - np.asarray(run.setup.goal_m))))
        if dist <= s.goal_radius_m:
            return RunState.GOAL, "goal", f"within {dist:.2f} m of the goal"
        truth = obs.people_truth
        if truth is not None and truth.n:
            d = float(np.hypot(*(truth.pos_m - obs.xy).T).min())
            if d < s.collision_dist_m:
                return RunState.COLLISION, "collision", f"person at {d:.2f} m"
        if run.state is RunState.RUNNING and obs.t_s >= run.time_limit_s - 1e-9:
            return RunState.TIMEOUT, "timeout", f"time limit {run.time_limit_s:g} s"
        return None

    def _plan(self, planner: Planner, observation: Observation,
              heading_rad: float) -> tuple[Action, float, list[list[list[float]]]]:
        """One planner step: (command to send, step ms, group spaces now)."""
        s = self.settings
        t0 = time.perf_counter()
        result = planner.act(observation)
        step_ms = (time.perf_counter() - t0) * 1e3
        shapes = getattr(planner, "last_shapes_", None)
        groups = polygons(shapes[0]) if shapes is not None and len(shapes) else []
        action: Action = result.action
        if isinstance(action, HolonomicAction) and self.backend.kinematics == "unicycle":
            action = holonomic_to_unicycle(action, heading_rad, v_max_mps=s.v_max_mps,
                                           omega_max_radps=s.omega_max_radps, dt_s=s.dt_s)
        return action, step_ms, groups

    def _step(self, run: Run, planner: Planner, tracker: ScanTracker,
              recorder: TelemetryRecorder) -> None:
        s = self.settings
        try:
            obs = self.backend.observe()
        except EndOfRecording as exc:
            self._send_zero()
            self._end(run, recorder, RunState.STOPPED, "stop", f"end of recording: {exc}",
                      t_s=run.t_s)
            return
        if run.steps == 0:
            recorder.event(obs.t_s, "start", f"planner {run.onboard.name}")
        tracked = tracker.update(obs.scan_m, t_s=obs.t_s, dt_s=s.dt_s, robot_pose=obs.pose)
        observation, people = build_observation(
            run.onboard, obs, tracked, goal_m=np.asarray(run.setup.goal_m), dt_s=s.dt_s)
        action: Action = ZERO
        step_ms: float | None = None
        groups: list[list[list[float]]] = []
        end = self._safety(run, obs, recorder)
        if end is None and run.state is RunState.RUNNING:
            try:
                action, step_ms, groups = self._plan(planner, observation, obs.heading_rad)
                if step_ms > s.step_deadline_ms:
                    end = (RunState.FAILED, "error",
                           f"planner step took {step_ms:.1f} ms, over the "
                           f"{s.step_deadline_ms:g} ms deadline")
            except Exception as exc:
                end = (RunState.FAILED, "error", f"planner {run.onboard.name} raised "
                       f"{type(exc).__name__}: {exc}")
            if end is not None:
                action = ZERO
        self.backend.command(action)
        if end is not None:
            self._end(run, recorder, end[0], end[1], end[2], t_s=obs.t_s)
        scan = (downsample_scan(tracked.points_m, s.scan_record_points)
                if run.onboard.record_scan else None)
        recorder.sample(make_sample(k=run.steps, obs=obs, action=action, step_ms=step_ms,
                                    groups=groups, people=people, scan=scan))
        pose = [round(float(v), 4) for v in obs.pose]
        with self._lock:
            run.steps += 1
            run.t_s = float(obs.t_s)
            run.pose = pose
            self._pose = pose
            if step_ms is not None:
                self._last_step_ms = round(step_ms, 3)
