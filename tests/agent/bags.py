"""Real ROS 2 bags for the replay tests, written with ``rosbags`` (MCAP or sqlite3).

:func:`write_field_bag` drives the sim robot along a fixed arc through the Cross layout and
records what it saw: ``sensor_msgs/msg/LaserScan`` on ``/scan`` (a noise-free 0.5-degree scan,
ranges in the robot frame) and ``nav_msgs/msg/Odometry`` on ``/odom``, each at its own rate.
It returns the recorded truth so a replay can be checked against it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from planners.agent.backends.base import RunSetup
from planners.agent.backends.sim import SimBackend
from planners.sim.lidar import simulate_scan
from planners.types import UnicycleAction

TS = get_typestore(Stores.ROS2_HUMBLE)
N_RAYS = 720
INC = 2 * math.pi / N_RAYS
T0_NS = 1_700_000_000_000_000_000


@dataclass
class Recorded:
    """What went into the bag: per scan (time s, (M, 2) world points, pose)."""

    scan_t_s: list[float]
    scan_world: list[np.ndarray]
    poses: list[np.ndarray]


def _stamp(t_ns: int):
    return TS.types["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)


def _header(t_ns: int, frame: str):
    return TS.types["std_msgs/msg/Header"](stamp=_stamp(t_ns), frame_id=frame)


def laser_scan(t_ns: int, pose: np.ndarray, people_xy: np.ndarray):
    """A LaserScan of circles of radius 0.25 m seen from ``pose``; its ranges and the world
    points they stand for. Ray k points at world angle k * INC (angle_min = -heading)."""
    pts, _ = simulate_scan(pose[:2], people_xy, radius_m=0.25, resolution_deg=0.5, noise_m=0.0)
    d = pts - pose[:2]
    k = np.round(np.mod(np.arctan2(d[:, 1], d[:, 0]), 2 * math.pi) / INC).astype(int) % N_RAYS
    ranges = np.full(N_RAYS, np.inf, dtype=np.float32)
    ranges[k] = np.hypot(d[:, 0], d[:, 1])
    msg = TS.types["sensor_msgs/msg/LaserScan"](
        header=_header(t_ns, "base_link"), angle_min=float(-pose[2]),
        angle_max=float(-pose[2] + INC * (N_RAYS - 1)), angle_increment=INC, time_increment=0.0,
        scan_time=0.05, range_min=0.05, range_max=30.0, ranges=ranges,
        intensities=np.zeros(0, dtype=np.float32),
    )
    return msg, pts


def odometry(t_ns: int, pose: np.ndarray, v: float, w: float):
    g = TS.types
    q = g["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(pose[2] / 2),
                                          w=math.cos(pose[2] / 2))
    p = g["geometry_msgs/msg/Pose"](
        position=g["geometry_msgs/msg/Point"](x=float(pose[0]), y=float(pose[1]), z=0.0),
        orientation=q)
    twist = g["geometry_msgs/msg/Twist"](
        linear=g["geometry_msgs/msg/Vector3"](x=v, y=0.0, z=0.0),
        angular=g["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=w))
    return g["nav_msgs/msg/Odometry"](
        header=_header(t_ns, "odom"), child_frame_id="base_link",
        pose=g["geometry_msgs/msg/PoseWithCovariance"](pose=p, covariance=np.zeros(36)),
        twist=g["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)))


def write_field_bag(path: Path, *, storage: str = "mcap", duration_s: float = 2.0,
                    scan_hz: float = 20.0, odom_hz: float = 40.0,
                    topics: tuple[str, ...] = ("/scan", "/odom"),
                    silent: tuple[str, ...] = ()) -> Recorded:
    """Record ``duration_s`` of the sim robot (0.6 m/s, 0.2 rad/s) in the Cross layout.

    Only ``topics`` are in the bag; those also in ``silent`` are declared with no messages.
    """
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    backend = SimBackend()
    dt = 1.0 / odom_hz
    backend.reset(RunSetup("cross", (0, 1, 2), (1.0, 4.5, 0.0), (9.0, 4.5), 0, dt))
    rec = Recorded([], [], [])
    every = round(odom_hz / scan_hz)
    if abs(every * scan_hz - odom_hz) > 1e-9:
        raise ValueError("odom_hz must be a multiple of scan_hz")
    with Writer(path, version=9, storage_plugin=plugin) as w:
        types = {"/scan": "sensor_msgs/msg/LaserScan", "/odom": "nav_msgs/msg/Odometry"}
        conns = {t: w.add_connection(t, types[t], typestore=TS) for t in topics}
        topics = tuple(t for t in topics if t not in silent)
        for i in range(round(duration_s * odom_hz) + 1):
            t_ns = T0_NS + round(i * dt * 1e9)
            obs = backend.observe()
            if "/odom" in topics:
                msg = odometry(t_ns, obs.pose, 0.6 if i else 0.0, 0.2 if i else 0.0)
                w.write(conns["/odom"], t_ns, TS.serialize_cdr(msg, msg.__msgtype__))
            if i % every == 0:
                msg, pts = laser_scan(t_ns, obs.pose, obs.people_truth.pos_m)
                if "/scan" in topics:
                    w.write(conns["/scan"], t_ns, TS.serialize_cdr(msg, msg.__msgtype__))
                rec.scan_t_s.append(i * dt)
                rec.scan_world.append(pts)
                rec.poses.append(obs.pose.copy())
            backend.command(UnicycleAction(0.6, 0.2))
    return rec
