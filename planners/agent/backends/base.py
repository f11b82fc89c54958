"""The robot backend interface: ``reset``, ``observe``, ``command``, ``close``.

A backend is the robot as the control loop sees it. It is built once when the agent starts
(``backend_factory(settings)``) and :meth:`RobotBackend.reset` is called at the start of
every run. One control step is ``observe()`` then ``command(action)``; the backend's clock
(``RobotObservation.t_s``, seconds since the run's reset) advances by one control period per
``command``. Backends are driven from the control-loop thread only.

A ROS 2 live bridge would be one more class with this interface: ``observe`` returns the
latest ``/scan`` (``sensor_msgs/msg/LaserScan``) and ``/odom`` (``nav_msgs/msg/Odometry``),
``command`` publishes a ``geometry_msgs/msg/Twist`` on ``/cmd_vel`` (``linear.x = v``,
``angular.z = omega``), ``close`` publishes a zero Twist and shuts the node down.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from planners.types import Action, Kinematics, UnicycleAction

__all__ = [
    "ZERO",
    "CommandLog",
    "CommandRecord",
    "EndOfRecording",
    "People",
    "RobotBackend",
    "RobotObservation",
    "RunSetup",
]

ZERO = UnicycleAction(0.0, 0.0)
"""The stop command."""


class EndOfRecording(Exception):  # noqa: N818 (a signal, like StopIteration)
    """Raised by ``observe`` of a replaying backend when its recording has ended.

    A control-flow signal, not an error (hence not a :class:`crowdnav.errors.CrowdNavError`):
    the end of a bag is how a replay run ends normally, and the runner turns it into the
    run's "stop" event; deriving it from the error base would let an ``except CrowdNavError``
    report a finished replay as a failure."""


@dataclass(frozen=True, eq=False)
class People:
    """People at one instant.

    Attributes
    ----------
    ids : (n,) int64 track ids.
    pos_m : (n, 2) positions.
    vel_mps : (n, 2) velocities.
    """

    ids: np.ndarray
    pos_m: np.ndarray
    vel_mps: np.ndarray

    @classmethod
    def empty(cls) -> People:
        return cls(np.zeros(0, dtype=np.int64), np.zeros((0, 2)), np.zeros((0, 2)))

    @property
    def n(self) -> int:
        return int(self.ids.shape[0])

    def rows(self) -> list[list[float]]:
        """``[[id, x, y, vx, vy], ...]`` (telemetry's ``people``), rounded to mm."""
        return [
            [int(i), *(round(float(v), 3) for v in (*p, *u))]
            for i, p, u in zip(self.ids, self.pos_m, self.vel_mps, strict=True)
        ]


@dataclass(frozen=True, eq=False)
class RobotObservation:
    """What the robot senses at one control step.

    Attributes
    ----------
    t_s : seconds since the run's reset (the backend's clock).
    pose : (3,) x_m, y_m, heading_rad (counter-clockwise from +x).
    vel_mps : (2,) world-frame velocity.
    scan_m : (M, 2) world points of the 2D scan, or None without a scan.
    people_truth : the simulator's people (ground truth), None on a real robot or a bag.
    people_tracked : people from an external tracker (the ROS 2 people topic), None without.
    sensor_age_s : wall seconds since the latest message of each live sensor stream
        (``{"scan": 0.1, "odom": 0.02}``; ``inf`` before the first one); None where the data
        cannot go stale (sim, bag). The runner pauses a run when one is older than
        ``AgentSettings.sensor_timeout_s``.
    """

    t_s: float
    pose: np.ndarray
    vel_mps: np.ndarray
    scan_m: np.ndarray | None = None
    people_truth: People | None = None
    people_tracked: People | None = None
    sensor_age_s: Mapping[str, float] | None = None

    @property
    def xy(self) -> np.ndarray:
        return self.pose[:2]

    @property
    def heading_rad(self) -> float:
        return float(self.pose[2])


@dataclass(frozen=True)
class RunSetup:
    """What a backend needs to start a run.

    Attributes
    ----------
    scenario : ``cross`` or ``flow``.
    start_positions : group g starts at position ``start_positions[g]``.
    robot_start : (x, y, heading_rad).
    goal_m : (x, y).
    seed : seeds every random draw of the run (simulated people, LiDAR noise).
    dt_s : control period.
    """

    scenario: str
    start_positions: tuple[int, ...]
    robot_start: tuple[float, float, float]
    goal_m: tuple[float, float]
    seed: int
    dt_s: float


@dataclass(frozen=True)
class CommandRecord:
    """One command as the backend received it.

    ``t_mono_s`` is ``time.monotonic()`` on arrival, ``t_s`` the backend's clock.
    """

    t_mono_s: float
    t_s: float
    action: Action

    @property
    def speed(self) -> float:
        """Commanded speed (|v| for unicycle, |(vx, vy)| for holonomic), m/s."""
        a = self.action
        if isinstance(a, UnicycleAction):
            return abs(a.v_mps)
        return math.hypot(a.vx_mps, a.vy_mps)

    @property
    def is_zero(self) -> bool:
        a = self.action
        values = (a.v_mps, a.omega_radps) if isinstance(a, UnicycleAction) else (
            a.vx_mps, a.vy_mps)
        return all(v == 0.0 for v in values)


@dataclass
class CommandLog:
    """The last ``maxlen`` commands a backend received (the bag backend's output; a record
    of what the robot was told, for checks of the safety rules)."""

    maxlen: int = 100_000
    records: deque[CommandRecord] = field(init=False)

    def __post_init__(self) -> None:
        self.records = deque(maxlen=self.maxlen)

    def add(self, t_s: float, action: Action) -> None:
        self.records.append(CommandRecord(time.monotonic(), float(t_s), action))

    def snapshot(self) -> list[CommandRecord]:
        return list(self.records)


class RobotBackend(Protocol):
    """A robot the control loop drives (see the module docstring).

    ``kinematics`` says which commands it takes; the loop turns a planner's holonomic output
    into ``(v, omega)`` for a ``unicycle`` robot. ``log`` records every command received.
    """

    name: str
    kinematics: Kinematics
    log: CommandLog

    def reset(self, setup: RunSetup) -> RobotObservation: ...

    def observe(self) -> RobotObservation: ...

    def command(self, action: Action) -> None: ...

    def halt(self) -> None:
        """Zero velocity now, from any thread (the safety thread's e-stop, link loss, a planner
        past its deadline), without advancing the backend's clock; logged like a command."""
        ...

    def close(self) -> None: ...
