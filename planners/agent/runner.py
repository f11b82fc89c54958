"""The agent's core: one run at a time, the 10 Hz control loop, and a safety thread beside it.

:class:`Agent` owns the backend and the current run. ``start_run`` builds and warms up the
planner, resets the backend and starts two threads: the control loop and the run's safety
thread (the watchdog). HTTP handlers set flags (stop, resume, heartbeat) under the agent's lock;
the e-stop does not wait for anyone: the handler latches it and calls ``backend.halt()`` (zero
velocity now) itself.

The safety thread runs beside the loop (wall clock; it sleeps until the nearer of the heartbeat's
and the running step's deadline, at most :data:`WATCH_PERIOD_S`, and the loop wakes it when a
planner step starts):

- no heartbeat for ``heartbeat_timeout_s`` while running -> ``backend.halt()`` at once, run
  ``paused`` "link lost" (event ``link_lost``); only ``POST /runs/{id}/resume`` continues
  (``resumed``), heartbeats alone do not;
- a planner step running longer than ``step_deadline_ms`` -> ``backend.halt()`` while the planner
  still runs; when the step returns, its command is dropped and the run ends ``failed``.

Every command the loop sends goes through one guard, under the lock: with the e-stop latched,
the run not ``running`` (paused, or ended this step), a stop requested or the step halted by the
watchdog, zero is sent instead. The watchdog's halt and the loop's command take the same lock, so
after an e-stop or a link loss no non-zero command reaches the robot.

One control step (:meth:`Agent._step`), every ``1 / control_rate_hz`` seconds:

1. observe (the backend's clock ``t_s``, pose, velocity, scan, sensor ages);
2. flags and ends, in this order: e-stop -> run ``aborted`` (event ``estop``); stop request ->
   ``stopped`` (``stop``); a requested resume -> ``running`` (``resumed``); a sensor stream older
   than ``sensor_timeout_s`` while running -> ``paused`` with the reason, e.g. "no scan for
   0.6 s" (event ``paused``; resumed by the experimenter like a lost link, and paused again at
   once if the data is still stale); a person closer than ``collision_dist_m`` (sim only) ->
   ``collision``; the robot outside ``settings.field`` -> ``left_field``; goal within
   ``goal_radius_m`` -> ``goal`` (collision first, as in the simulator and REFERENCE); while
   running: no ``stuck_progress_m`` of progress towards the goal for ``stuck_after_s`` (run
   clock; restarted on resume) -> ``stuck``, ``t_s >= time_limit_s`` -> ``timeout``; while
   paused: paused for ``paused_timeout_s`` (wall clock) -> ``timeout`` "paused for N s";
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
from collections import OrderedDict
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

__all__ = ["WATCH_PERIOD_S", "Agent", "Run", "RunState"]

WATCH_PERIOD_S = 0.01
"""The longest the safety thread sleeps between checks of the heartbeat and the planner step (s)."""

KNOWN_RUNS = 1000
"""How many runs (live or ended) an agent remembers for ``GET /runs/{id}`` and heartbeats."""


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
    """One run: what the app asked for and where it stands (``status()`` is ``RunStatus``).

    ``paused_since`` is the wall clock (``time.monotonic``) of the current pause;
    ``progress_ref`` the (distance to the goal, ``t_s``) of the stuck rule's last progress;
    ``step_t0`` is the wall clock at which the running planner step began (None between steps),
    ``step_halted`` says the safety thread stopped the robot during the current planner step;
    ``pending`` holds events raised outside the control loop (the safety thread's link loss),
    recorded by the loop at its next step."""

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
    estop_requested: bool = False  # an e-stop hit this run: it ends aborted, even if reset first
    resume_requested: bool = False
    paused_since: float | None = None
    progress_ref: tuple[float, float] | None = None
    step_t0: float | None = None
    step_halted: bool = False
    pending: list[tuple[float, str, str]] = field(default_factory=list)

    def status(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "run_id": self.run_id, "trial_id": self.trial_id, "planner": self.onboard.requested,
            "state": self.state.value, "error": self.error, "steps": self.steps,
            "t_s": round(self.t_s, 4), "pose": self.pose,
        }
        out.update(self.onboard.status_fields())  # planner_drive, planner_stand_in
        return out


class Agent:
    """The onboard agent's state, control loop and safety thread (see the module docstring).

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
        self._wake = threading.Condition(self._lock)  # wakes the safety thread
        self._estop = False
        self._last_heartbeat = time.monotonic()
        self._run: Run | None = None
        self._runs: OrderedDict[str, Run] = OrderedDict()
        self._thread: threading.Thread | None = None
        self._watchdog: threading.Thread | None = None
        self._last_step_ms: float | None = None
        self._pose: list[float] | None = None

    # ------------------------------------------------------------------ commands from the app
    def heartbeat(self, run_id: str | None = None) -> dict[str, Any] | None:
        """Note a heartbeat; with ``run_id``, say whether this agent knows that run.

        Returns None without ``run_id``, else ``{"run_id", "known", "state"}``: ``known`` when
        the run was started by this agent process (live or ended), ``state`` its state (None
        when unknown, e.g. after an agent restart)."""
        with self._lock:
            self._last_heartbeat = time.monotonic()
            if run_id is None:
                return None
            run = self._runs.get(run_id)
            return {"run_id": run_id, "known": run is not None,
                    "state": run.state.value if run is not None else None}

    def estop(self) -> None:
        """Latch the e-stop and stop the robot now (``backend.halt()`` from the caller's thread,
        not waiting for the loop or the planner); the loop ends a live run ``aborted``."""
        with self._lock:
            self._estop = True
            if self._run is not None and self._run.state.live:
                self._run.estop_requested = True  # a reset before the loop's next step
                # must not let this run drive on
            self._halt_locked()

    def estop_reset(self) -> None:
        with self._lock:
            self._estop = False

    def _get(self, run_id: str) -> Run:
        run = self._runs.get(run_id)
        if run is None:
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
        if thread is not None and thread.ident is not None:  # (started: see wait)
            thread.join(timeout=wait_s)
        return self.run_status(run_id)

    def resume(self, run_id: str) -> dict[str, Any]:
        """The experimenter's resume of a paused run (a lost link, stale sensor data)."""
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
                "telemetry_parked": self.sender.parked() if self.sender is not None else [],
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
            self._runs[run.run_id] = run
            while len(self._runs) > KNOWN_RUNS:
                self._runs.popitem(last=False)
            self._last_heartbeat = time.monotonic()
            self._thread = threading.Thread(
                target=self._loop, args=(run, planner, recorder), name=f"run-{run.run_id}",
                daemon=True)
            self._watchdog = threading.Thread(
                target=self._watch, args=(run, self._thread), name=f"safety-{run.run_id}",
                daemon=True)
            self._thread.start()
            self._watchdog.start()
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
        """Wait for the current run's loop (and its safety thread) to end; True when they have."""
        thread, watchdog = self._thread, self._watchdog
        if thread is None or thread.ident is None:  # none, or made but never started (an
            return True  # interrupt between the two steps of start_run): nothing runs
        thread.join(timeout=timeout_s)
        if watchdog is not None and watchdog.ident is not None:
            watchdog.join(timeout=1.0)
        return not thread.is_alive()

    def shutdown(self) -> None:
        """Stop a live run (zero velocity) and wait for the loop."""
        with self._lock:
            if self._run is not None and self._run.state.live:
                self._run.stop_requested = True
        self.wait(timeout_s=5.0)

    # ------------------------------------------------------------------ the safety thread
    def _halt_locked(self) -> None:
        """Zero velocity now; the caller holds the lock (so no command is on its way)."""
        with contextlib.suppress(Exception):  # nothing more can be done for a dead backend
            self.backend.halt()

    def _watch(self, run: Run, loop: threading.Thread) -> None:
        """The run's safety thread: link loss and the step deadline. It sleeps until the nearer
        of the two (or WATCH_PERIOD_S); the loop wakes it when a planner step starts."""
        s = self.settings
        deadline_s = s.step_deadline_ms / 1e3
        with self._wake:
            while loop.is_alive():
                now = time.monotonic()
                waits = [WATCH_PERIOD_S]
                if run.state is RunState.RUNNING and not run.resume_requested:
                    hb_age = now - self._last_heartbeat
                    if hb_age > s.heartbeat_timeout_s:
                        self._halt_locked()
                        run.state, run.paused_reason, run.paused_since = (
                            RunState.PAUSED, "link lost", now)
                        run.pending.append((run.t_s, "link_lost",
                                            f"no heartbeat for {hb_age:.2f} s"))
                    else:
                        waits.append(s.heartbeat_timeout_s - hb_age)
                t0 = run.step_t0
                if t0 is not None and not run.step_halted:
                    if now - t0 >= deadline_s:
                        self._halt_locked()
                        run.step_halted = True
                    else:
                        waits.append(t0 + deadline_s - now)
                self._wake.wait(max(min(waits), 1e-4))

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
            with contextlib.suppress(Exception):  # nothing more can be done for a dead backend
                self._send(run, ZERO, final=True)
        finally:
            self._drain(run, recorder)
            recorder.flush()

    def _send(self, run: Run, action: Action, *, final: bool = False) -> Action:
        """The only way the loop commands the robot: zero instead of ``action`` when the e-stop
        is latched, the run is not running (or ``final``: it ends this step), a stop is requested
        or the safety thread halted this step; checked under the lock the safety thread halts
        with. Returns what was sent."""
        with self._lock:
            if (final or self._estop or run.estop_requested or run.state is not RunState.RUNNING
                    or run.stop_requested or run.step_halted):
                action = ZERO
            self.backend.command(action)
        return action

    def _drain(self, run: Run, recorder: TelemetryRecorder) -> None:
        """Record the events the safety thread raised since the last step."""
        with self._lock:
            pending, run.pending = run.pending, []
        for t_s, kind, detail in pending:
            recorder.event(t_s, kind, detail)

    def _end(self, run: Run, recorder: TelemetryRecorder, state: RunState, kind: str,
             detail: str, *, t_s: float) -> None:
        self._drain(run, recorder)
        recorder.event(t_s, kind, detail)
        with self._lock:
            run.state = state
            run.paused_reason = None
            run.paused_since = None
            if state is RunState.FAILED:
                run.error = detail

    def _stale(self, obs: RobotObservation) -> str | None:
        """The pause reason when a sensor stream is older than ``sensor_timeout_s``, else None."""
        ages = obs.sensor_age_s
        if not ages:
            return None
        name, age = max(ages.items(), key=lambda kv: kv[1])
        if not age > self.settings.sensor_timeout_s:
            return None
        return f"no {name} yet" if math.isinf(age) else f"no {name} for {age:.1f} s"

    def _pause(self, run: Run, recorder: TelemetryRecorder, reason: str, kind: str,
               t_s: float) -> None:
        with self._lock:
            run.state, run.paused_reason, run.paused_since = (
                RunState.PAUSED, reason, time.monotonic())
        recorder.event(t_s, kind, reason)

    def _safety(self, run: Run, obs: RobotObservation,
                recorder: TelemetryRecorder) -> tuple[RunState, str, str] | None:
        """Flags and ends before planning: (end state, event, detail) or None; updates pause."""
        s = self.settings
        with self._lock:
            estop, stop = self._estop or run.estop_requested, run.stop_requested
            resume, run.resume_requested = run.resume_requested, False
        self._drain(run, recorder)
        if estop:
            return RunState.ABORTED, "estop", "e-stop"
        if stop:
            return RunState.STOPPED, "stop", "stopped by the experimenter"
        if run.state is RunState.PAUSED and resume:
            with self._lock:
                run.state, run.paused_reason, run.paused_since = RunState.RUNNING, None, None
                run.progress_ref = None  # the stuck rule starts again
            recorder.event(obs.t_s, "resumed", "resumed by the experimenter")
        stale = self._stale(obs)
        if stale is not None and run.state is RunState.RUNNING:
            self._pause(run, recorder, stale, "paused", obs.t_s)
        truth = obs.people_truth
        if truth is not None and truth.n:
            d = float(np.hypot(*(truth.pos_m - obs.xy).T).min())
            if d < s.collision_dist_m:
                return RunState.COLLISION, "collision", f"person at {d:.2f} m"
        if not s.field_contains((float(obs.xy[0]), float(obs.xy[1]))):
            x0, y0, x1, y1 = s.field
            return (RunState.LEFT_FIELD, "left_field",
                    f"robot at ({obs.xy[0]:.2f}, {obs.xy[1]:.2f}) m, outside the field "
                    f"[{x0:g}, {x1:g}] x [{y0:g}, {y1:g}] m")
        dist = float(np.hypot(*(obs.xy - np.asarray(run.setup.goal_m))))
        if dist <= s.goal_radius_m:
            return RunState.GOAL, "goal", f"within {dist:.2f} m of the goal"
        if run.state is RunState.RUNNING:
            ref = run.progress_ref
            if ref is None or ref[0] - dist >= s.stuck_progress_m:
                run.progress_ref = (dist, float(obs.t_s))
            elif obs.t_s - ref[1] >= s.stuck_after_s - 1e-9:
                return (RunState.STUCK, "stuck",
                        f"no {s.stuck_progress_m:g} m of progress towards the goal for "
                        f"{obs.t_s - ref[1]:.1f} s ({dist:.2f} m from it)")
            if obs.t_s >= run.time_limit_s - 1e-9:
                return RunState.TIMEOUT, "timeout", f"time limit {run.time_limit_s:g} s"
        elif run.paused_since is not None:
            paused_s = time.monotonic() - run.paused_since
            if paused_s >= s.paused_timeout_s:
                return (RunState.TIMEOUT, "timeout",
                        f"paused for {paused_s:.1f} s ({run.paused_reason})")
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

    def _timed_plan(self, run: Run, planner: Planner, observation: Observation,
                    heading_rad: float
                    ) -> tuple[Action, float | None, list[list[list[float]]],
                               tuple[RunState, str, str] | None]:
        """``_plan`` under the safety thread's eye: (action, step ms, groups, end or None)."""
        s = self.settings
        with self._lock:
            run.step_halted = False
            run.step_t0 = time.monotonic()
            self._wake.notify_all()  # the safety thread times this step from now
        try:
            action, step_ms, groups = self._plan(planner, observation, heading_rad)
        except Exception as exc:
            return ZERO, None, [], (RunState.FAILED, "error", f"planner {run.onboard.name} "
                                    f"raised {type(exc).__name__}: {exc}")
        finally:
            with self._lock:
                run.step_t0 = None
                halted = run.step_halted
        if halted or step_ms > s.step_deadline_ms:
            zero = "; zero velocity was sent at the deadline" if halted else ""
            return ZERO, step_ms, groups, (
                RunState.FAILED, "error", f"planner step took {step_ms:.1f} ms, over the "
                f"{s.step_deadline_ms:g} ms deadline{zero}")
        return action, step_ms, groups, None

    def _step(self, run: Run, planner: Planner, tracker: ScanTracker,
              recorder: TelemetryRecorder) -> None:
        s = self.settings
        try:
            obs = self.backend.observe()
        except EndOfRecording as exc:
            self._send(run, ZERO, final=True)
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
            action, step_ms, groups, end = self._timed_plan(run, planner, observation,
                                                            obs.heading_rad)
        action = self._send(run, action, final=end is not None)
        if end is not None:
            self._end(run, recorder, end[0], end[1], end[2], t_s=obs.t_s)
        scan = (downsample_scan(tracked.points_m, s.scan_record_points)
                if run.onboard.record_scan else None)
        live_scan = (downsample_scan(tracked.points_m, s.scan_record_points)
                     if scan is None and recorder.listeners else None)
        recorder.sample(make_sample(k=run.steps, obs=obs, action=action, step_ms=step_ms,
                                    groups=groups, people=people, scan=scan),
                        live_scan=live_scan)
        pose = [round(float(v), 4) for v in obs.pose]
        with self._lock:
            run.steps += 1
            run.t_s = float(obs.t_s)
            run.pose = pose
            self._pose = pose
            if step_ms is not None:
                self._last_step_ms = round(step_ms, 3)
