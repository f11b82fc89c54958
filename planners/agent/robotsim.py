"""A ROS 2 robot on DDS for tests and rehearsals: the sim field behind ``/scan``, ``/odom``,
``/cmd_vel`` (``crowdnav robot-sim --ros2``).

:class:`RobotSim` is the ``sim`` backend's field (:class:`planners.agent.backends.sim.SimBackend`:
six ORCA people, the differential-drive robot, the simulated LiDAR) as a ROS 2 robot would show
it, on its own wall-paced clock (``rate_hz`` ticks a second, times ``speed``):

- publishes ``/odom`` (``nav_msgs/msg/Odometry``, frame ``odom``, child ``base_link``,
  reliable) and ``/scan`` (``sensor_msgs/msg/LaserScan`` in ``base_link``, 1,440 beams from
  -pi, sensor-data QoS) every tick, stamped with the wall clock; with ``people_topic`` the
  sim's true people as ``people_msgs/msg/People`` (frame ``odom``, names ``person-<id>``);
- subscribes ``/cmd_vel`` (``geometry_msgs/msg/Twist``): each tick drives the latest Twist for
  one 0.1 s step (clipped to 0.8 m/s, 45 deg/s). No Twist for ``cmd_timeout_s`` (0.5 s, wall):
  the base's own time-out, the robot stands; the whole field waits (the people do not walk)
  until Twists come again, so people stand at their starts until a run drives the robot.

Trials and resets: the field starts as the flags say (``scenario``, ``start_positions``,
``seed``; the robot at the layout's start). It is reset whenever a message arrives on
:data:`TRIAL_TOPIC` (``std_msgs/msg/String``, JSON ``{"id", "scenario", "start_positions",
"seed"}``): the agent's ``ros2`` backend publishes its run's set-up there at every run start,
so each trial gets the crowd the study schedule gives it (the ``sim`` backend's, seed for
seed). After the reset it answers on :data:`TRIAL_READY_TOPIC` (JSON ``{"id", "stamp_s"}``;
every ``/odom`` stamped ``>= stamp_s`` shows the new field). A real robot has no subscriber
on that topic and the agent does not wait for an answer there.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from planners.agent.backends.base import RunSetup
from planners.agent.backends.ros2 import TRIAL_READY_TOPIC, TRIAL_TOPIC
from planners.agent.backends.sim import SimBackend, SimRobotConfig
from planners.agent.field import FIELD
from planners.errors import ConfigError
from planners.ros2 import msgs
from planners.ros2.convert import odom_msg, points_to_scan, to_base
from planners.ros2.node import RELIABLE, SENSOR_DATA, Ros2Node
from planners.types import UnicycleAction

__all__ = ["MAX_CATCH_UP_S", "TRIAL_READY_TOPIC", "TRIAL_TOPIC", "RobotSim", "RobotSimConfig"]

#: How far (wall seconds) the tick loop catches up after this process was starved.
MAX_CATCH_UP_S = 2.0

@dataclass(frozen=True)
class RobotSimConfig:
    """``crowdnav robot-sim --ros2`` options.

    Attributes
    ----------
    domain_id : ROS 2 domain.
    scenario, start_positions, seed : the field until the first trial message.
    speed : real-time factor (ticks every ``1 / (rate_hz * speed)`` wall seconds).
    rate_hz : publishing and control rate (10 Hz).
    cmd_timeout_s : no Twist for this long (wall) -> the robot stands, the field waits.
    scan_topic, odom_topic, cmd_topic : the robot's topics.
    people_topic : publish the true people here (None: not published).
    n_beams : beams of a scan (1,440: 0.25 degrees).
    frame_odom, frame_base : ``/odom``'s frame and child frame (the scan's frame).
    """

    domain_id: int = 0
    scenario: str = "cross"
    start_positions: tuple[int, ...] = (0, 1, 2)
    seed: int = 0
    speed: float = 1.0
    rate_hz: float = 10.0
    cmd_timeout_s: float = 0.5
    scan_topic: str = "/scan"
    odom_topic: str = "/odom"
    cmd_topic: str = "/cmd_vel"
    people_topic: str | None = None
    n_beams: int = 1440
    frame_odom: str = "odom"
    frame_base: str = "base_link"

    def __post_init__(self) -> None:
        FIELD.check_start_positions(self.scenario, self.start_positions)
        if not (0 < self.speed <= 20 and 0 < self.rate_hz <= 100 and self.cmd_timeout_s > 0):
            raise ConfigError("robot-sim needs 0 < speed <= 20, 0 < rate_hz <= 100, "
                              "cmd_timeout_s > 0")
        if self.n_beams < 8:
            raise ConfigError("robot-sim needs at least 8 beams")

    @property
    def dt_s(self) -> float:
        return 1.0 / self.rate_hz


class RobotSim:
    """The DDS robot (see the module docstring). :meth:`run` until ``stop`` is set, or
    :meth:`tick` one step at a time.

    Parameters
    ----------
    config : options.
    sim : the simulated field (default: the ``sim`` backend's robot and people).
    """

    def __init__(self, config: RobotSimConfig, sim: SimBackend | None = None) -> None:
        self.config = config
        self.sim = sim or SimBackend(SimRobotConfig())
        self._lock = threading.Lock()
        self._twist: msgs.Twist | None = None
        self._twist_t = -math.inf
        self._pending: list[dict[str, Any]] = []
        self.trials = 0
        self.ticks = 0
        self.last_trial: dict[str, Any] | None = None
        c = config
        self.node = Ros2Node(c.domain_id)
        self.node.subscribe(c.cmd_topic, msgs.Twist, RELIABLE, on_message=self._on_twist)
        self.node.subscribe(TRIAL_TOPIC, msgs.String, RELIABLE, on_message=self._on_trial)
        self.node.advertise(c.odom_topic, msgs.Odometry, RELIABLE)
        self.node.advertise(c.scan_topic, msgs.LaserScan, SENSOR_DATA)
        self.node.advertise(TRIAL_READY_TOPIC, msgs.String, RELIABLE)
        if c.people_topic is not None:
            self.node.advertise(c.people_topic, msgs.People, RELIABLE)
        self.reset({"scenario": c.scenario, "start_positions": list(c.start_positions),
                    "seed": c.seed})

    # ------------------------------------------------------------------ inputs (reader thread)
    def _on_twist(self, twist: msgs.Twist) -> None:
        with self._lock:
            self._twist, self._twist_t = twist, time.monotonic()

    def _on_trial(self, message: msgs.String) -> None:
        try:
            trial = json.loads(message.data)
            scenario = str(trial["scenario"])
            positions = [int(p) for p in trial["start_positions"]]
            FIELD.check_start_positions(scenario, positions)
            setup = {"id": str(trial.get("id", "")), "scenario": scenario,
                     "start_positions": positions, "seed": int(trial["seed"])}
        except (ValueError, KeyError, TypeError, ConfigError) as exc:
            print(f"crowdnav robot-sim: ignored a bad {TRIAL_TOPIC} message: {exc}", flush=True)
            return
        with self._lock:
            self._pending.append(setup)

    # ------------------------------------------------------------------ the field
    def reset(self, trial: dict[str, Any]) -> None:
        """The field of ``trial`` (scenario, start_positions, seed): robot at the start."""
        self.sim.reset(RunSetup(
            scenario=trial["scenario"], start_positions=tuple(trial["start_positions"]),
            robot_start=FIELD.robot_start, goal_m=FIELD.goal_m, seed=int(trial["seed"]),
            dt_s=self.config.dt_s))
        with self._lock:
            self._twist, self._twist_t = None, -math.inf  # a new field starts standing
        self.last_trial = dict(trial)

    def tick(self) -> None:
        """One step: a pending trial resets the field (and is acknowledged); a fresh Twist
        drives the robot (and the people walk) for one period; then ``/odom``, ``/scan`` (and
        people) are published."""
        c = self.config
        with self._lock:
            pending, self._pending = self._pending, []
            twist, twist_t = self._twist, self._twist_t
        if pending:
            trial = pending[-1]
            self.reset(trial)
            self.trials += 1
            stamp = time.time()
            self.node.publish(TRIAL_READY_TOPIC, msgs.String(
                data=json.dumps({"id": trial["id"], "stamp_s": stamp})))
            twist = None
        v = w = 0.0
        if twist is not None and time.monotonic() - twist_t <= c.cmd_timeout_s:
            rc = self.sim.config
            v = float(np.clip(twist.linear.x, -rc.v_max_mps, rc.v_max_mps))
            w = float(np.clip(twist.angular.z, -rc.omega_max_radps, rc.omega_max_radps))
            self.sim.command(UnicycleAction(v, w))
        self._publish(v, w)
        self.ticks += 1

    def _publish(self, v: float, w: float) -> None:
        c = self.config
        obs = self.sim.observe()
        stamp = time.time()
        header = msgs.Header(stamp=msgs.stamp_of(stamp), frame_id=c.frame_base)
        self.node.publish(c.odom_topic, odom_msg(obs.pose, v, w, t_s=stamp,
                                                 frame_id=c.frame_odom,
                                                 child_frame_id=c.frame_base))
        lidar = self.sim.config.lidar
        points = to_base(obs.scan_m, obs.pose) if obs.scan_m is not None else np.zeros((0, 2))
        self.node.publish(c.scan_topic, points_to_scan(
            points, header=header, n_beams=c.n_beams, range_min_m=0.05,
            range_max_m=lidar.max_range_m, scan_time_s=c.dt_s))
        truth = obs.people_truth
        if c.people_topic is not None and truth is not None:
            self.node.publish(c.people_topic, msgs.People(
                header=msgs.Header(stamp=msgs.stamp_of(stamp), frame_id=c.frame_odom),
                people=[msgs.Person(name=f"person-{int(i)}",
                                    position=msgs.Point(float(p[0]), float(p[1]), 0.0),
                                    velocity=msgs.Point(float(u[0]), float(u[1]), 0.0),
                                    reliability=1.0)
                        for i, p, u in zip(truth.ids, truth.pos_m, truth.vel_mps, strict=True)]))

    def status(self) -> dict[str, Any]:
        """``{"ok", "domain_id", "trials", "ticks", "trial", "pose"}`` (the health answer)."""
        return {"ok": True, "domain_id": self.config.domain_id, "trials": self.trials,
                "ticks": self.ticks, "trial": self.last_trial,
                "pose": [round(float(v), 4) for v in self.sim.pose]}

    def run(self, stop: threading.Event, on_tick: Callable[[], None] | None = None) -> None:
        """Tick every ``1 / (rate_hz * speed)`` wall seconds until ``stop`` is set. Like a real
        base, the robot moves in wall time: ticks this process missed (it was starved by a
        loaded machine) are caught up at once, each driving the latest Twist if it is still
        fresh, up to :data:`MAX_CATCH_UP_S` behind (beyond that the missed time is dropped)."""
        period = self.config.dt_s / self.config.speed
        next_t = time.monotonic()
        while not stop.is_set():
            self.tick()
            if on_tick is not None:
                on_tick()
            now = time.monotonic()
            next_t = max(next_t + period, now - MAX_CATCH_UP_S)
            stop.wait(max(0.0, next_t - now))

    def close(self) -> None:
        self.node.close()
