"""The demo driver: the study app and a planner agent as two real processes (``crowdnav demo``).

- :func:`robot_sim_process`: ``crowdnav robot-sim --ros2``, the sim field as a ROS 2 robot on
  loopback-only DDS (``crowdnav demo --ros2``: the agent runs ``--robot ros2`` against it).
- :class:`DemoRun`: ``crowdnav demo``: migrate and seed the demo study
  (:func:`studyapp.services.demo.seed_demo_platform`), start both processes, print the console
  URL and login, restart the agent when it exits (:class:`RestartPolicy`: back-off, a limit;
  the console stays up); with ``auto`` drive every trial of the schedule through the app's JSON API
  (the same routes the console uses), have the simulated participants rate each block through
  the rating API, and write the exports.

The processes are started and stopped by the supervisor :mod:`crowdnav_base.processes`
(:class:`~crowdnav_base.processes.ManagedProcess`); SIGTERM is handled like Ctrl-C by
:func:`crowdnav_base.signals.sigterm_as_interrupt`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import os
import secrets
import socket
import sys
import time
import zipfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import httpx
import numpy as np

from crowdnav_base.processes import (
    ManagedProcess,
    PlatformError,
    agent_process,
    app_process,
    crowdnav_argv,
    sqlite_url,
    stop_all,
)
from crowdnav_base.signals import sigterm_as_interrupt

#: run states of the app in which a run is still going (``studyapp.models.robot.LIVE_STATES``)
LIVE = ("starting", "running", "paused")
#: a trial's sim time limit (the app's ``run_request`` default) and the wall-clock margin the
#: demo gives a run on top of it to start and settle before it gives up; a run that still
#: stores samples is given more (a loaded machine steps slower than ``--speed``: the run's
#: length is its steps, and a paused run ends at the agent's paused time-out): the demo gives
#: up on a run past that deadline that stored no sample for ``SETTLE_MARGIN_S``
TRIAL_LIMIT_S = 60.0
SETTLE_MARGIN_S = 30.0


def loopback_dds_env() -> dict[str, str]:
    """``CYCLONEDDS_URI`` of the loopback-only DDS config (``planners/ros2/loopback.xml``)."""
    from planners.ros2.node import loopback_config_uri

    return {"CYCLONEDDS_URI": loopback_config_uri()}


def robot_sim_process(*, domain_id: int, log_path: Path, speed: float = 1.0,
                      port: int | None = None) -> ManagedProcess:
    """``crowdnav robot-sim --ros2`` on ROS domain ``domain_id``, loopback-only DDS; ready
    when its ``/health`` (127.0.0.1:``port``, a free one unless given) answers."""
    if port is None:
        with socket.socket() as sock:
            sock.bind(("127.0.0.1", 0))
            port = int(sock.getsockname()[1])
    return ManagedProcess(
        "robot-sim", crowdnav_argv("robot-sim", "--ros2", "--ros-domain-id", str(domain_id),
                                   "--speed", f"{speed:g}", "--port", str(port)),
        url=f"http://127.0.0.1:{port}", log_path=log_path, env=loopback_dds_env())


# --------------------------------------------------------------------------- the demo
@dataclass(frozen=True)
class DemoConfig:
    """``crowdnav demo`` options: ports, the SQLite file (``None``: ``out_dir/demo.sqlite``,
    made fresh), the output folder, the seed (protocol and ratings), ``auto`` (run the whole
    study headless), the sim's real-time factor ``speed``, ``max_trials`` (``auto`` stops
    after this many trials; None: every trial of the schedule), the agent's planner step
    deadline ``step_deadline_ms`` (None: the agent's 100 ms), ``ros2``: the agent drives a ROS 2
    robot over DDS (``crowdnav robot-sim --ros2``, loopback only, on ``ros_domain_id``)."""

    port: int = 8000
    agent_port: int = 8100
    db_path: Path | None = None
    out_dir: Path = Path("out/demo")
    seed: int = 0
    auto: bool = False
    speed: float = 1.0
    max_trials: int | None = None
    step_deadline_ms: float | None = None
    poll_s: float = 0.2
    ros2: bool = False
    ros_domain_id: int = field(
        default_factory=lambda: int(os.environ.get("ROS_DOMAIN_ID") or 0))

    def __post_init__(self) -> None:
        if self.port == self.agent_port:
            raise PlatformError(f"--port and --agent-port are both {self.port}")
        if not 0 < self.speed <= 20:
            raise PlatformError(f"--speed {self.speed:g}: need 0 < speed <= 20")
        if self.max_trials is not None and self.max_trials < 1:
            raise PlatformError("--trials must be >= 1")

    @property
    def db(self) -> Path:
        return self.db_path or self.out_dir / "demo.sqlite"


@dataclass(frozen=True)
class TrialResult:
    """One trial the demo ran: schedule position, block, planner, scenario, the run's final
    state, the trial's outcome, the sample count."""

    seq: int
    block: int
    planner: str
    scenario: str
    run_pk: int
    state: str
    outcome: str | None
    n_samples: int


@dataclass
class DemoReport:
    """What ``--auto`` did: wall time, the trials, the ratings stored, the export files."""

    wall_s: float = 0.0
    trials: list[TrialResult] = field(default_factory=list)
    ratings: int = 0
    exports: dict[str, Path] = field(default_factory=dict)

    def outcome_counts(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for t in self.trials:
            counts[t.outcome or "none"] = counts.get(t.outcome or "none", 0) + 1
        return counts


@dataclass(frozen=True)
class RestartPolicy:
    """How ``crowdnav demo`` restarts an agent that exited: the n-th restart in a row after
    ``delays_s[n]`` seconds (back-off), at most ``len(delays_s)`` in a row; an agent that
    then ran ``stable_s`` had recovered (its next exit waits ``delays_s[0]`` again)."""

    delays_s: tuple[float, ...] = (1.0, 2.0, 4.0, 8.0, 16.0)
    stable_s: float = 60.0


class DemoRun:
    """``crowdnav demo`` (see the module docstring); ``print_fn`` gets each line of output."""

    def __init__(self, config: DemoConfig, print_fn: Callable[[str], None] = print,
                 restarts: RestartPolicy | None = None) -> None:
        self.config = config
        self.say = print_fn
        self.restarts = restarts or RestartPolicy()
        self.token = secrets.token_urlsafe(24)
        self.app: ManagedProcess | None = None
        self.agent: ManagedProcess | None = None
        self.robot: ManagedProcess | None = None  # the DDS robot-sim (--ros2)

    # ------------------------------------------------------------------ set-up
    def prepare(self) -> Any:
        """A fresh migrated database with the demo study (``DemoPlatform``)."""
        from studyapp.core import migrate
        from studyapp.core.db import Database, make_engine
        from studyapp.services.demo import seed_demo_platform

        c = self.config
        c.out_dir.mkdir(parents=True, exist_ok=True)
        for path in (c.db, c.db.with_name(c.db.name + "-wal"), c.db.with_name(c.db.name + "-shm"),
                     c.out_dir / "spool.sqlite"):
            path.unlink(missing_ok=True)
        url = sqlite_url(c.db)
        migrate.upgrade(url)
        database = Database(make_engine(url))
        try:
            with database.write() as s:
                return seed_demo_platform(session=s, agent_url=f"http://127.0.0.1:{c.agent_port}",
                                          robot_token=self.token, seed=c.seed)
        finally:
            database.dispose()

    def start(self) -> None:
        """Start the agent and the app (both on 127.0.0.1), and wait until both answer."""
        c, logs = self.config, self.config.out_dir / "logs"
        extra: tuple[str, ...] = () if c.step_deadline_ms is None else (
            "--step-deadline-ms", f"{c.step_deadline_ms:g}")
        if c.ros2:
            self.robot = robot_sim_process(domain_id=c.ros_domain_id, speed=c.speed,
                                           log_path=logs / "robot-sim.log").launch()
            extra += ("--robot", "ros2", "--ros-domain-id", str(c.ros_domain_id))
        self.agent = agent_process(token=self.token, port=c.agent_port,
                                   spool_path=c.out_dir / "spool.sqlite",
                                   log_path=logs / "agent.log", speed=c.speed,
                                   extra=extra)
        if c.ros2:
            self.agent.env = {**(self.agent.env or {}), **loopback_dds_env()}
            assert self.robot is not None
            self.robot.wait_ready()
        self.agent.launch()
        self.app = app_process(db_path=c.db, port=c.port, log_path=logs / "app.log").launch()
        self.agent.wait_ready()
        self.app.wait_ready()

    def stop(self) -> None:
        """Stop both (clean shutdown; killed if they hang)."""
        stop_all([p for p in (self.app, self.agent, self.robot) if p is not None])

    def run(self) -> DemoReport | None:
        """The whole demo; stops both processes on the way out (also on Ctrl-C / SIGTERM)."""
        c = self.config
        seeded = self.prepare()
        try:
            self.start()
            assert self.app is not None and self.agent is not None
            self.say(f"study app   {self.app.url}/console   (pid {self.app.pid}, "
                     f"log {self.app.log_path})")
            label = "ros2 agent" if c.ros2 else "sim agent"
            self.say(f"{label:<12}{self.agent.url}   (pid {self.agent.pid}, speed "
                     f"{c.speed:g}x, log {self.agent.log_path})")
            if self.robot is not None:
                self.say(f"DDS robot   crowdnav robot-sim --ros2, ROS domain {c.ros_domain_id}, "
                         f"loopback only (pid {self.robot.pid}, log {self.robot.log_path})")
            self.say(f"login       {seeded.username} / {seeded.password}")
            self.say(f"study       {seeded.study_id}, session {seeded.session_id}: 6 simulated "
                     "participants SIM-001..SIM-006; robot configured (token generated)")
            self.say(f"database    {c.db}")
            if not c.auto:
                self.say("Ctrl-C stops both processes.")
                self.wait()
                return None
            return self.auto(seeded)
        finally:
            self.stop()

    def wait(self) -> None:
        """Until Ctrl-C / SIGTERM. The app exiting ends the demo (:class:`PlatformError`); the
        agent exiting does not: the console stays up (its robot page shows the robot offline)
        and the agent is restarted as :attr:`restarts` says (:meth:`restart_agent`)."""
        in_a_row, up_since, gave_up = 0, time.monotonic(), False
        while True:
            if self.app is not None and not self.app.alive():
                raise PlatformError(f"{self.app.name} exited:\n{self.app.log_tail()}")
            if self.agent is not None and not self.agent.alive() and not gave_up:
                if time.monotonic() - up_since >= self.restarts.stable_s:
                    in_a_row = 0  # it had recovered: back-off from the start
                gave_up = not self.restart_agent(in_a_row)
                in_a_row, up_since = in_a_row + 1, time.monotonic()
            time.sleep(0.5)

    def restart_agent(self, in_a_row: int) -> bool:
        """The agent exited: print it, wait the back-off, start the same command again and
        wait until it answers. False (and printed) once :attr:`restarts` allows no more."""
        dead = self.agent
        assert dead is not None and dead.proc is not None
        name, code, limit = dead.name, dead.proc.returncode, len(self.restarts.delays_s)
        if in_a_row >= limit:
            self.say(f"{name} exited (status {code}) again after {limit} restarts in a row: "
                     f"not restarted; the robot stays offline, the console stays up "
                     f"(log {dead.log_path})")
            return False
        delay = self.restarts.delays_s[in_a_row]
        self.say(f"{name} exited (status {code}); restart {in_a_row + 1}/{limit} in {delay:g} s "
                 f"(log {dead.log_path}); the console stays up, the robot shows offline")
        time.sleep(delay)
        self.agent = dataclasses.replace(dead)  # the same command line, a new process
        try:
            self.agent.start()
        except PlatformError as exc:
            self.say(f"{name} did not come back: {str(exc).splitlines()[0]}")
            return True
        self.say(f"{name} restarted (pid {self.agent.pid})")
        return True

    # ------------------------------------------------------------------ --auto
    def auto(self, seeded: Any) -> DemoReport:
        """Every trial of the session in schedule order, each a real run on the sim robot;
        after each block the simulated participants rate it; then the exports."""
        from studyapp.services.demo import simulated_ratings

        c, report, t0 = self.config, DemoReport(), time.monotonic()
        assert self.app is not None
        rng = np.random.default_rng(c.seed)
        with httpx.Client(base_url=self.app.url, timeout=30.0) as api:
            login = _ok(api.post("/api/auth/login", json={"username": seeded.username,
                                                          "password": seeded.password}))
            api.headers["X-CSRF-Token"] = login["csrf_token"]
            items = [i["key"] for i in _ok(api.get(f"/api/studies/{seeded.study_id}"))
                     ["protocol"]["rating_items"]]
            detail = _ok(api.get(f"/api/sessions/{seeded.session_id}"))
            blocks = sorted(detail["blocks"], key=lambda b: b["order"])
            n_total = sum(len(b["trials"]) for b in blocks)
            for block in blocks:
                for trial in sorted(block["trials"], key=lambda t: t["seq"]):
                    if c.max_trials is not None and len(report.trials) >= c.max_trials:
                        break
                    result = self._run_trial(api, trial, block)
                    report.trials.append(result)
                    self.say(f"trial {result.seq + 1:2d}/{n_total} block {block['order'] + 1} "
                             f"{result.planner:12s} {result.scenario:5s} -> {result.state:9s} "
                             f"outcome {result.outcome}, {result.n_samples} samples")
                else:
                    for i, (code, token) in enumerate(seeded.participants):
                        values = simulated_ratings(rng=rng, condition=block["condition"],
                                                   items=items)
                        _ok(api.post(f"/api/p/{token}/blocks/{block['id']}/ratings", json={
                            "values": values,
                            "client_submission_id": f"demo-{block['id']}-{i}-{code}"}))
                        report.ratings += len(values)
                    continue
                break
            report.exports = self._exports(api, seeded.study_id, report.trials)
        report.wall_s = time.monotonic() - t0
        self._print_report(report)
        return report

    def _run_trial(self, api: httpx.Client, trial: Mapping[str, Any],
                   block: Mapping[str, Any]) -> TrialResult:
        run = _ok(api.post(f"/api/trials/{trial['id']}/runs"))
        t0 = time.monotonic()
        deadline = t0 + TRIAL_LIMIT_S / self.config.speed + SETTLE_MARGIN_S
        seen = run.get("n_samples", 0)
        while run["state"] in LIVE:
            time.sleep(self.config.poll_s)
            assert self.agent is not None
            if not self.agent.alive():
                raise PlatformError(f"the agent died during trial {trial['seq'] + 1}:\n"
                                    f"{self.agent.log_tail()}")
            if self.robot is not None and not self.robot.alive():
                raise PlatformError(f"the DDS robot-sim died during trial {trial['seq'] + 1}:"
                                    f"\n{self.robot.log_tail()}")
            now = time.monotonic()
            if run.get("n_samples", 0) != seen:  # progress: the run goes on, only slower
                seen = run.get("n_samples", 0)
                deadline = max(deadline, now + SETTLE_MARGIN_S)
            if now > deadline:
                raise PlatformError(
                    f"trial {trial['seq'] + 1} (run {run['run_id']}) still {run['state']} "
                    f"after {now - t0:.0f} s ({TRIAL_LIMIT_S:g} s at {self.config.speed:g}x + "
                    f"{SETTLE_MARGIN_S:g} s, no new sample for {SETTLE_MARGIN_S:g} s, "
                    f"{seen} samples); the agent's telemetry error: "
                    f"{self._agent_telemetry_error()}; app log: {self.config.out_dir}/logs")
            run = _ok(api.get(f"/api/runs/{run['id']}"))
        settled = _ok(api.get(f"/api/trials/{trial['id']}"))
        return TrialResult(seq=trial["seq"], block=block["order"], planner=block["condition"],
                           scenario=block["scenario"], run_pk=run["id"], state=run["state"],
                           outcome=settled["outcome"], n_samples=run["n_samples"])

    def _agent_telemetry_error(self) -> str | None:
        assert self.agent is not None
        with contextlib.suppress(httpx.HTTPError, ValueError):
            r = httpx.get(f"{self.agent.url}/status", timeout=3.0,
                          headers={"Authorization": f"Bearer {self.token}"})
            return str(r.json().get("telemetry_error"))
        return "(agent status unavailable)"

    def _exports(self, api: httpx.Client, study_id: int,
                 trials: Sequence[TrialResult]) -> dict[str, Path]:
        out = self.config.out_dir
        first = trials[0]
        files = {"bundle": out / f"study{study_id}-bundle.zip",
                 "trial_csv": out / f"trial{first.seq + 1}-log.csv"}
        files["bundle"].write_bytes(_get(api, f"/api/studies/{study_id}/bundle.zip"))
        trial_id = _ok(api.get(f"/api/runs/{first.run_pk}"))["trial_id"]
        files["trial_csv"].write_bytes(_get(api, f"/api/trials/{trial_id}/log.csv"))
        bag_dir = out / f"run{first.run_pk}-bag"
        with zipfile.ZipFile(io.BytesIO(_get(api, f"/api/runs/{first.run_pk}/bag"))) as z:
            z.extractall(bag_dir)
        files["mcap"] = next(bag_dir.rglob("*.mcap"))
        # the study report (issue 9): the same page the console serves, as a file
        files["report"] = out / "study-report.html"
        files["report"].write_bytes(
            _get(api, f"/console/studies/{study_id}/report?download=1"))
        return files

    def _print_report(self, report: DemoReport) -> None:
        outcomes = ", ".join(f"{k} {v}" for k, v in sorted(report.outcome_counts().items()))
        self.say(f"done: {len(report.trials)} trials in {report.wall_s:.1f} s wall "
                 f"(sim speed {self.config.speed:g}x); outcomes: {outcomes}; "
                 f"{report.ratings} ratings stored")
        for name, path in report.exports.items():
            self.say(f"export {name:9s} {path} ({path.stat().st_size / 1024:.1f} kB)")


def _ok(r: httpx.Response) -> Any:
    if r.status_code >= 300:
        raise PlatformError(f"{r.request.method} {r.request.url.path}: {r.status_code} "
                            f"{r.text[:500]}")
    return r.json()


def _get(api: httpx.Client, path: str) -> bytes:
    r = api.get(path)
    if r.status_code != 200:
        raise PlatformError(f"GET {path}: {r.status_code} {r.text[:300]}")
    return r.content


def run_demo(config: DemoConfig, out: TextIO = sys.stdout) -> int:
    """``crowdnav demo`` with ``config``; exit status 0 (130 after Ctrl-C / SIGTERM)."""

    def say(line: str) -> None:
        print(line, file=out, flush=True)

    term = None
    try:
        with sigterm_as_interrupt() as term:
            report = DemoRun(config, say).run()
    except KeyboardInterrupt:
        say("stopped: both processes shut down")
        return 130
    except Exception as exc:  # an error of the clean-up after a SIGTERM is part of the stop
        if term is not None and term.received:
            say(f"stopped: both processes shut down (the stop interrupted: {exc})")
            return 130
        raise
    if report is not None and any(t.outcome is None for t in report.trials):
        say("error: a trial has no outcome")
        return 1
    return 0
