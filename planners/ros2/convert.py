"""Between ROS 2 messages and the agent's arrays (metres, radians, the odom frame).

Frames: ``/odom``'s pose is the robot's base frame in the odom frame (the agent's world frame);
its twist is in the base frame (``child_frame_id``), as ``nav_msgs/msg/Odometry`` defines. A
``LaserScan`` is in the robot's base frame (the scanner at the robot's centre, aligned with it:
the field robot's set-up). Pure functions on arrays, shapes in the docstrings.
"""

from __future__ import annotations

import math

import numpy as np

from planners.ros2.msgs import Header, LaserScan, Odometry, Point, stamp_of, yaw_of, yaw_quaternion

__all__ = ["odom_msg", "odom_pose", "odom_velocity", "points_to_scan", "scan_points",
           "to_base", "to_world"]


def odom_pose(odom: Odometry) -> np.ndarray:
    """(3,) x_m, y_m, heading_rad of the robot in the odom frame."""
    p = odom.pose.pose.position
    return np.array([p.x, p.y, yaw_of(odom.pose.pose.orientation)])


def odom_velocity(odom: Odometry, heading_rad: float) -> np.ndarray:
    """(2,) odom-frame velocity of the robot (the base-frame twist rotated by the heading)."""
    lin = odom.twist.twist.linear
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    return np.array([c * lin.x - s * lin.y, s * lin.x + c * lin.y])


def to_world(points_base: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """(M, 2) base-frame points -> (M, 2) odom-frame points, for the robot at ``pose`` (3,)."""
    c, s = math.cos(float(pose[2])), math.sin(float(pose[2]))
    rot = np.array([[c, -s], [s, c]])
    return np.asarray(points_base, float).reshape(-1, 2) @ rot.T + np.asarray(pose[:2], float)


def to_base(points_world: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """(M, 2) odom-frame points -> (M, 2) base-frame points (the inverse of :func:`to_world`)."""
    c, s = math.cos(float(pose[2])), math.sin(float(pose[2]))
    rot = np.array([[c, -s], [s, c]])
    return (np.asarray(points_world, float).reshape(-1, 2) - np.asarray(pose[:2], float)) @ rot


def scan_points(scan: LaserScan) -> np.ndarray:
    """(M, 2) base-frame points of the beams with a return: beam ``i`` at angle
    ``angle_min + i * angle_increment``, kept when its range is finite and within
    ``[range_min, range_max]``."""
    r = np.asarray(scan.ranges, dtype=np.float64)
    if r.size == 0:
        return np.zeros((0, 2))
    a = float(scan.angle_min) + np.arange(r.size) * float(scan.angle_increment)
    keep = np.isfinite(r) & (r >= float(scan.range_min)) & (r <= float(scan.range_max))
    r, a = r[keep], a[keep]
    return np.column_stack([r * np.cos(a), r * np.sin(a)])


def points_to_scan(points_base: np.ndarray, *, header: Header, n_beams: int,
                   range_min_m: float, range_max_m: float, scan_time_s: float) -> LaserScan:
    """A 360-degree ``LaserScan`` of ``n_beams`` beams from ``angle_min = -pi`` holding
    base-frame points (M, 2): each point in the beam nearest its bearing, the nearest point of
    a beam kept; beams without one are ``inf`` (no return, as REP 117 says)."""
    inc = 2.0 * math.pi / n_beams
    ranges = np.full(n_beams, np.inf)
    pts = np.asarray(points_base, float).reshape(-1, 2)
    if pts.shape[0]:
        r = np.hypot(pts[:, 0], pts[:, 1])
        beam = np.rint((np.arctan2(pts[:, 1], pts[:, 0]) + math.pi) / inc).astype(np.int64)
        beam %= n_beams
        np.minimum.at(ranges, beam, r)
    return LaserScan(
        header=header, angle_min=-math.pi, angle_max=math.pi - inc, angle_increment=inc,
        time_increment=0.0, scan_time=scan_time_s, range_min=range_min_m,
        range_max=range_max_m, ranges=ranges.astype(np.float32).tolist(), intensities=[],
    )


def odom_msg(pose: np.ndarray, v_mps: float, omega_radps: float, *, t_s: float,
             frame_id: str = "odom", child_frame_id: str = "base_link") -> Odometry:
    """``/odom`` of the robot at ``pose`` (3,) driving ``(v, omega)`` (base frame), stamped
    ``t_s`` (seconds of the sender's clock)."""
    odom = Odometry(header=Header(stamp=stamp_of(t_s), frame_id=frame_id),
                    child_frame_id=child_frame_id)
    odom.pose.pose.position = Point(float(pose[0]), float(pose[1]), 0.0)
    odom.pose.pose.orientation = yaw_quaternion(float(pose[2]))
    odom.twist.twist.linear.x = float(v_mps)
    odom.twist.twist.angular.z = float(omega_radps)
    return odom
