"""What the bag export and import share: the topics and their types, the ROS 2 distributions
whose message definitions a bag is written with, :class:`BagError`, and the message builders.
"""

from __future__ import annotations

import functools
import math
from typing import Any, Literal

import numpy as np
from rosbags.typesys import Stores, get_typestore

from studyapp.errors import Invalid

Distro = Literal["humble", "jazzy"]
#: the rosbags type store of each distribution (Humble's Marker lacks Jazzy's texture and
#: mesh_file fields, so the two write different ``/groups`` definitions and bytes)
STORES: dict[str, Stores] = {"humble": Stores.ROS2_HUMBLE, "jazzy": Stores.ROS2_JAZZY}
DEFAULT_DISTRO: Distro = "jazzy"

#: the exported topics and their types
TOPICS: dict[str, str] = {
    "/odom": "nav_msgs/msg/Odometry",
    "/cmd_vel": "geometry_msgs/msg/Twist",
    "/scan": "sensor_msgs/msg/LaserScan",
    "/groups": "visualization_msgs/msg/MarkerArray",
    "/events": "std_msgs/msg/String",
}
#: the topics the import reads and the types it accepts on each (Jazzy's nav2 publishes
#: ``TwistStamped`` on ``/cmd_vel``)
IMPORT_TYPES: dict[str, tuple[str, ...]] = {
    "/odom": ("nav_msgs/msg/Odometry",),
    "/cmd_vel": ("geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped"),
    "/scan": ("sensor_msgs/msg/LaserScan",),
}
SCAN_BEAMS = 360
SCAN_RANGE_MAX_M = 30.0


class BagError(Invalid):
    """A bag that cannot be imported: HTTP 422 on the upload field (``loc`` ends with the
    topic when one is at fault); the message names the file and the topic."""

    def __init__(self, message: str, *, topic: str | None = None) -> None:
        super().__init__(message, field="upload")
        self.topic = topic
        if topic is not None:
            self.loc = (*self.loc, topic)


@functools.cache
def typestore(distro: str = DEFAULT_DISTRO) -> Any:
    """The rosbags type store of ``distro`` (``humble`` or ``jazzy``)."""
    if distro not in STORES:
        raise Invalid(f"expected one of {', '.join(STORES)}, got {distro!r}", field="distro")
    return get_typestore(STORES[distro])


class Msgs:
    """Message builders on one distribution's type store."""

    def __init__(self, distro: str = DEFAULT_DISTRO) -> None:
        self.ts = typestore(distro)
        self.T = self.ts.types

    def serialize(self, msg: Any, topic: str) -> bytes:
        out: bytes = self.ts.serialize_cdr(msg, TOPICS[topic]).tobytes()
        return out

    def header(self, t_ns: int, frame: str) -> Any:
        return self.T["std_msgs/msg/Header"](
            stamp=self.T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9,
                                                        nanosec=t_ns % 10**9),
            frame_id=frame)

    def vec(self, x: float, y: float, z: float = 0.0) -> Any:
        return self.T["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z))

    def point(self, x: float, y: float) -> Any:
        return self.T["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0)

    def pose(self, x: float, y: float, heading: float) -> Any:
        q = self.T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(heading / 2),
                                                   w=math.cos(heading / 2))
        return self.T["geometry_msgs/msg/Pose"](position=self.point(x, y), orientation=q)

    def twist(self, lin: tuple[float, float], ang_z: float) -> Any:
        return self.T["geometry_msgs/msg/Twist"](linear=self.vec(*lin),
                                                 angular=self.vec(0.0, 0.0, ang_z))

    def odometry(self, t_ns: int, r: Any, omega: float = 0.0) -> Any:
        """Pose in ``odom`` (the field frame) from a sample row ``r`` (``x_m, y_m,
        heading_rad, vx_mps, vy_mps``); twist in ``base_link``: the field-frame velocity
        turned into the robot frame, ``angular.z`` the yaw rate ``omega``."""
        c, s = math.cos(r.heading_rad), math.sin(r.heading_rad)
        vx_b, vy_b = c * r.vx_mps + s * r.vy_mps, -s * r.vx_mps + c * r.vy_mps
        cov = np.zeros(36, dtype=np.float64)
        return self.T["nav_msgs/msg/Odometry"](
            header=self.header(t_ns, "odom"), child_frame_id="base_link",
            pose=self.T["geometry_msgs/msg/PoseWithCovariance"](
                pose=self.pose(r.x_m, r.y_m, r.heading_rad), covariance=cov),
            twist=self.T["geometry_msgs/msg/TwistWithCovariance"](
                twist=self.twist((vx_b, vy_b), float(omega)), covariance=cov.copy()))

    def cmd(self, r: Any) -> Any:
        """A sample row's command (``cmd_kind, cmd_a, cmd_b``): unicycle (v, omega) as
        linear.x, angular.z; holonomic (vx, vy) as linear.x, linear.y."""
        if r.cmd_kind == "unicycle":
            return self.twist((r.cmd_a, 0.0), r.cmd_b)
        return self.twist((r.cmd_a, r.cmd_b), 0.0)

    def scan(self, t_ns: int, r: Any, points: list[list[float]]) -> Any:
        """The field-frame ``points`` binned into :data:`SCAN_BEAMS` beams around the robot
        at the sample row ``r`` (nearest point per beam; empty beams infinite)."""
        ranges = np.full(SCAN_BEAMS, np.inf, dtype=np.float32)
        if points:
            p = np.asarray(points, dtype=float) - [r.x_m, r.y_m]
            dist = np.hypot(p[:, 0], p[:, 1])
            ang = np.mod(np.arctan2(p[:, 1], p[:, 0]) - r.heading_rad + np.pi,
                         2 * np.pi) - np.pi
            beam = np.clip(((ang + np.pi) / (2 * np.pi) * SCAN_BEAMS).astype(int), 0,
                           SCAN_BEAMS - 1)
            np.minimum.at(ranges, beam, dist.astype(np.float32))
        inc = 2 * math.pi / SCAN_BEAMS
        return self.T["sensor_msgs/msg/LaserScan"](
            header=self.header(t_ns, "base_link"), angle_min=-math.pi,
            angle_max=math.pi - inc, angle_increment=inc, time_increment=0.0, scan_time=0.1,
            range_min=0.0, range_max=SCAN_RANGE_MAX_M, ranges=ranges,
            intensities=np.zeros(0, dtype=np.float32))

    def markers(self, t_ns: int, groups: list[list[list[float]]]) -> Any:
        """DELETEALL, then one closed LINE_STRIP per group space (field frame)."""
        marker = self.T["visualization_msgs/msg/Marker"]
        fields = set(marker.__dataclass_fields__)
        empty = np.zeros(0, np.uint8)
        # Jazzy's extra fields, filled only where the distribution has them
        jazzy: dict[str, Any] = {
            "texture_resource": "", "uv_coordinates": [],
            "texture": lambda: self.T["sensor_msgs/msg/CompressedImage"](
                header=self.header(t_ns, ""), format="", data=empty),
            "mesh_file": lambda: self.T["visualization_msgs/msg/MeshFile"](
                filename="", data=empty),
        }
        base = {
            "header": self.header(t_ns, "odom"), "ns": "groups",
            "pose": self.pose(0.0, 0.0, 0.0), "scale": self.vec(0.05, 0.05, 0.05),
            "color": self.T["std_msgs/msg/ColorRGBA"](r=0.9, g=0.5, b=0.1, a=0.9),
            "lifetime": self.T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0),
            "frame_locked": False, "colors": [], "text": "", "mesh_resource": "",
            "mesh_use_embedded_materials": False,
            **{k: (v() if callable(v) else v) for k, v in jazzy.items() if k in fields},
        }

        def one(i: int, action: int, pts: list[Any]) -> Any:
            return marker(id=i, type=marker.LINE_STRIP, action=action, points=pts, **base)

        items = [one(0, marker.DELETEALL, [])]
        for i, poly in enumerate(groups):
            pts = [self.point(px, py) for px, py in poly]
            items.append(one(i + 1, marker.ADD, pts + pts[:1]))
        return self.T["visualization_msgs/msg/MarkerArray"](markers=items)

    def string(self, text: str) -> Any:
        return self.T["std_msgs/msg/String"](data=text)
