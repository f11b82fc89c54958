"""``planners.ros2.convert`` on hand-computed cases: scan beams -> base-frame points, frames,
odometry, the robot-sim's points -> LaserScan binning, Twist clipping."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planners.agent.backends.ros2 import twist_of
from planners.ros2 import msgs
from planners.ros2.convert import (
    odom_msg,
    odom_pose,
    odom_velocity,
    points_to_scan,
    scan_points,
    to_base,
    to_world,
)
from planners.ros2.node import dds_topic_name
from planners.types import UnicycleAction


def test_scan_points_keeps_returns_within_the_range_limits() -> None:
    # beams at -90, 0, 90, 180 degrees
    scan = msgs.LaserScan(angle_min=-math.pi / 2, angle_increment=math.pi / 2, range_min=0.1,
                          range_max=5.0, ranges=[2.0, 0.05, math.inf, 4.0, 7.0])
    pts = scan_points(scan)
    # beam 1 (0.05 < range_min), beam 2 (inf) and beam 4 (7 > range_max) have no return
    np.testing.assert_allclose(pts, [[0.0, -2.0], [-4.0, 0.0]], atol=1e-12)
    assert scan_points(msgs.LaserScan()).shape == (0, 2)
    nan_scan = msgs.LaserScan(range_min=0.0, range_max=10.0, ranges=[math.nan, 1.0])
    assert scan_points(nan_scan).shape == (1, 2)


def test_frames_rotate_then_translate() -> None:
    pose = np.array([1.0, 2.0, math.pi / 2])  # at (1, 2) facing +y
    # 1 m ahead of the robot is (1, 3); 1 m to its left is (0, 2)
    np.testing.assert_allclose(to_world(np.array([[1.0, 0.0], [0.0, 1.0]]), pose),
                               [[1.0, 3.0], [0.0, 2.0]], atol=1e-12)
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(7, 2))
    np.testing.assert_allclose(to_base(to_world(pts, pose), pose), pts, atol=1e-12)


def test_odometry_pose_and_world_velocity() -> None:
    odom = odom_msg(np.array([3.0, -1.0, -2.0]), 0.5, 0.3, t_s=100.25)
    assert (odom.header.stamp.sec, odom.header.stamp.nanosec) == (100, 250_000_000)
    np.testing.assert_allclose(odom_pose(odom), [3.0, -1.0, -2.0], atol=1e-12)
    assert odom.twist.twist.angular.z == 0.3
    # 0.5 m/s forward while heading -2 rad: (0.5 cos -2, 0.5 sin -2)
    np.testing.assert_allclose(odom_velocity(odom, -2.0),
                               [0.5 * math.cos(-2.0), 0.5 * math.sin(-2.0)], atol=1e-12)
    odom.twist.twist.linear.y = 0.1  # a sideways component rotates too
    np.testing.assert_allclose(odom_velocity(odom, math.pi / 2), [-0.1, 0.5], atol=1e-12)


def test_points_to_scan_round_trip_within_half_a_beam() -> None:
    header = msgs.Header(stamp=msgs.stamp_of(1.0), frame_id="base_link")
    pts = np.array([[2.0, 0.0], [0.0, -3.0], [-1.0, 1.0], [2.5, 0.001]])
    scan = points_to_scan(pts, header=header, n_beams=1440, range_min_m=0.05,
                          range_max_m=30.0, scan_time_s=0.1)
    assert len(scan.ranges) == 1440 and scan.angle_min == -math.pi
    assert scan.angle_increment == pytest.approx(math.radians(0.25))
    back = scan_points(scan)
    # (2, 0) and (2.5, 0.001) share the 0-degree beam: the nearer one is kept
    assert back.shape == (3, 2)
    for p in pts[:3]:
        d = np.hypot(*(back - p).T).min()
        assert d <= np.hypot(*p) * math.radians(0.25) / 2 + 1e-6
    assert sum(math.isinf(r) for r in scan.ranges) == 1437


def test_twist_of_clips_to_the_limits() -> None:
    t = twist_of(UnicycleAction(1.5, -2.0), 0.8, math.pi / 4)
    assert (t.linear.x, t.angular.z) == (0.8, -math.pi / 4)
    assert (t.linear.y, t.linear.z, t.angular.x, t.angular.y) == (0.0, 0.0, 0.0, 0.0)
    t = twist_of(UnicycleAction(-0.2, 0.1), 0.8, math.pi / 4)
    assert (t.linear.x, t.angular.z) == (-0.2, 0.1)


@pytest.mark.parametrize("ros, dds", [("/scan", "rt/scan"), ("scan", "rt/scan"),
                                      ("/robot1/cmd_vel", "rt/robot1/cmd_vel")])
def test_dds_topic_names(ros: str, dds: str) -> None:
    assert dds_topic_name(ros) == dds


@pytest.mark.parametrize("bad", ["", "/", "/a b"])
def test_bad_topic_names(bad: str) -> None:
    with pytest.raises(ValueError, match="topic"):
        dds_topic_name(bad)
