"""The ``bag`` backend: a recorded ROS 2 bag replayed through perception and the planner.

The bag (a bag directory with ``metadata.yaml``, or a single ``.mcap`` / ``.db3`` file; MCAP or
sqlite3 storage, read with ``rosbags``) must hold ``sensor_msgs/msg/LaserScan`` on ``/scan``
and ``nav_msgs/msg/Odometry`` on ``/odom``. Everything is read and checked when the backend is
built, so a bad bag fails at start-up with :class:`planners.errors.BagFileError` naming
the file and the topic (a missing topic, a wrong type, no messages, a truncated or unreadable
file).

Timing is the bag's own: the replay clock starts at the first scan's record time and advances
one control period per ``command``; ``observe`` returns the latest scan recorded at or before
the clock and the latest odometry at or before it (the first one before any). The replay ends
(:class:`EndOfRecording`) once the clock passes the last scan.
Commands are logged (``log``), not executed: the robot moved as recorded.

Frames: ``/odom`` gives the pose (x, y, yaw of the quaternion) and the body-frame twist
(``linear.x``, ``linear.y``) rotated into the world velocity; the scanner is taken to sit at
the robot's centre, aligned with it (the middle ring of the field robot's LiDAR), so a range
``r`` at angle ``a`` is the world point ``(x, y) + r (cos(yaw + a), sin(yaw + a))``. Ranges
outside ``[range_min, range_max]`` or not finite give no point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from planners.agent.backends.base import (
    ZERO,
    CommandLog,
    EndOfRecording,
    RobotObservation,
    RunSetup,
)
from planners.errors import BagFileError
from planners.types import Action, Kinematics

__all__ = ["BagBackend", "BagRecording", "read_bag"]

SCAN_TOPIC, SCAN_TYPE = "/scan", "sensor_msgs/msg/LaserScan"
ODOM_TOPIC, ODOM_TYPE = "/odom", "nav_msgs/msg/Odometry"


@dataclass(frozen=True, eq=False)
class BagRecording:
    """The bag's scans and odometry, times in seconds from the first scan.

    Attributes
    ----------
    path : the bag.
    scan_t_s : (S,) record times of the scans, ascending.
    scans : S arrays (M_i, 2) of points in the scanner frame, metres.
    odom_t_s : (O,) record times of the odometry, ascending.
    odom : (O, 5) x_m, y_m, yaw_rad, vx_mps, vy_mps (world-frame velocity).
    """

    path: Path
    scan_t_s: np.ndarray
    scans: tuple[np.ndarray, ...]
    odom_t_s: np.ndarray
    odom: np.ndarray

    @property
    def duration_s(self) -> float:
        return float(self.scan_t_s[-1]) if self.scan_t_s.size else 0.0


def _yaw(q: Any) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _scan_points(msg: Any) -> np.ndarray:
    r = np.asarray(msg.ranges, dtype=float)
    a = msg.angle_min + msg.angle_increment * np.arange(r.size)
    ok = np.isfinite(r) & (r >= msg.range_min) & (r <= msg.range_max)
    return np.stack([r[ok] * np.cos(a[ok]), r[ok] * np.sin(a[ok])], axis=1)


def _odom_row(msg: Any) -> list[float]:
    p = msg.pose.pose.position
    yaw = _yaw(msg.pose.pose.orientation)
    vx_b, vy_b = msg.twist.twist.linear.x, msg.twist.twist.linear.y
    c, s = math.cos(yaw), math.sin(yaw)
    return [p.x, p.y, yaw, c * vx_b - s * vy_b, s * vx_b + c * vy_b]


def read_bag(path: str | Path) -> BagRecording:
    """Read and check ``path`` (see the module docstring); BagFileError naming file and topic."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    if not path.exists():
        raise BagFileError(path, "no such bag")
    typestore = get_typestore(Stores.ROS2_HUMBLE)
    where = f"topics {SCAN_TOPIC} and {ODOM_TOPIC}"
    scans: list[tuple[int, np.ndarray]] = []
    odom: list[tuple[int, list[float]]] = []
    try:
        with Reader(path) as reader:
            by_topic = {c.topic: c for c in reader.connections}
            for name, msgtype in ((SCAN_TOPIC, SCAN_TYPE), (ODOM_TOPIC, ODOM_TYPE)):
                conn = by_topic.get(name)
                if conn is None:
                    known = ", ".join(sorted(by_topic)) or "none"
                    raise BagFileError(path, f"topic {name} ({msgtype}) is not in the bag "
                                             f"(topics: {known})")
                if conn.msgtype != msgtype:
                    raise BagFileError(path, f"topic {name} has type {conn.msgtype}, "
                                             f"expected {msgtype}")
            wanted = [by_topic[SCAN_TOPIC], by_topic[ODOM_TOPIC]]
            for conn, t_ns, raw in reader.messages(connections=wanted):
                where = f"topic {conn.topic}"
                msg = typestore.deserialize_cdr(raw, conn.msgtype)
                if conn.topic == SCAN_TOPIC:
                    scans.append((t_ns, _scan_points(msg)))
                else:
                    odom.append((t_ns, _odom_row(msg)))
    except BagFileError:
        raise
    except Exception as exc:  # rosbags, sqlite3, struct, lz4 ...: translated at the boundary
        raise BagFileError(path, f"cannot read {where}: the bag is truncated or corrupt "
                                 f"({type(exc).__name__}: {exc})") from exc
    for name, rows in ((SCAN_TOPIC, scans), (ODOM_TOPIC, odom)):
        if not rows:
            raise BagFileError(path, f"topic {name} has no messages")
    scans.sort(key=lambda m: m[0])
    odom.sort(key=lambda m: m[0])
    t0 = scans[0][0]
    return BagRecording(
        path=path,
        scan_t_s=np.array([(t - t0) * 1e-9 for t, _ in scans]),
        scans=tuple(p for _, p in scans),
        odom_t_s=np.array([(t - t0) * 1e-9 for t, _ in odom]),
        odom=np.array([row for _, row in odom], dtype=float),
    )


class BagBackend:
    """Replays a :class:`BagRecording` (see the module docstring).

    Parameters
    ----------
    path : the bag; read and checked here.
    """

    name = "bag"
    kinematics: Kinematics = "unicycle"

    def __init__(self, path: str | Path) -> None:
        self.recording = read_bag(path)
        self.log = CommandLog()
        self._dt_s = 0.1
        self.t_s = 0.0

    def reset(self, setup: RunSetup) -> RobotObservation:
        """Rewind to the first scan (the run's start and goal do not move a recording)."""
        self._dt_s = float(setup.dt_s)
        self.t_s = 0.0
        return self.observe()

    def observe(self) -> RobotObservation:
        rec = self.recording
        if self.t_s > rec.duration_s + 1e-6:
            raise EndOfRecording(f"{rec.path} ends at {rec.duration_s:.2f} s")
        eps = 1e-9
        i = int(np.searchsorted(rec.scan_t_s, self.t_s + eps, side="right")) - 1
        j = max(0, int(np.searchsorted(rec.odom_t_s, self.t_s + eps, side="right")) - 1)
        x, y, yaw, vx, vy = rec.odom[j]
        local = rec.scans[max(i, 0)]
        c, s = math.cos(yaw), math.sin(yaw)
        world = local @ np.array([[c, s], [-s, c]]) + np.array([x, y])
        return RobotObservation(self.t_s, np.array([x, y, yaw]), np.array([vx, vy]),
                                world, None)

    def command(self, action: Action) -> None:
        """Log ``action`` (not executed) and advance the replay clock one period."""
        self.log.add(self.t_s, action)
        self.t_s += self._dt_s

    def halt(self) -> None:
        """Log a zero command (any thread); the replay clock does not move."""
        self.log.add(self.t_s, ZERO)

    def close(self) -> None:
        """Nothing to release (the bag was read at start-up)."""
