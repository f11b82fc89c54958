"""ROS 2 message types as Cyclone DDS IDL structs, with ROS 2's names on the wire.

A ROS 2 message ``pkg/msg/Type`` is the DDS type ``pkg::msg::dds_::Type_`` (what
``rosidl_generator_dds_idl`` generates and every ROS 2 middleware uses); its samples are plain
CDR (XCDR1, little endian), which is what these structs serialise to (``msg.serialize()``:
the 4-byte encapsulation header, then the fields). Field names, order and types follow the
``.msg`` definitions of ROS 2 Humble and Jazzy (identical for these types); the CDR bytes are
tested byte for byte against ``rosbags`` (``tests/agent/test_ros2_cdr.py``).

``people_msgs`` (wg-perception/people, ``ros2`` branch) is not a core package: its ``.msg``
text is :data:`PEOPLE_MSGS` (for a bag tool or ``rosbags`` to register).

Only the types the agent's ``ros2`` backend and the DDS robot use are here. (No
``from __future__ import annotations``: Cyclone resolves the field types at class creation.)
"""

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float32, float64, int32, sequence, uint32

if TYPE_CHECKING:  # what the fields hold, for mypy (Cyclone's IDL types are not generics to it)
    Cov6x6 = list[float]
    Float32s = list[float]
    Strings = list[str]
else:  # what Cyclone reads (annotations are evaluated when each class is made)
    Cov6x6 = array[float64, 36]
    Float32s = sequence[float32]
    Strings = sequence[str]

__all__ = [
    "PEOPLE_MSGS",
    "Header",
    "LaserScan",
    "Odometry",
    "People",
    "Person",
    "Point",
    "Pose",
    "PoseWithCovariance",
    "Quaternion",
    "String",
    "Time",
    "Twist",
    "TwistWithCovariance",
    "Vector3",
    "ros_type_name",
    "stamp_of",
    "yaw_of",
    "yaw_quaternion",
]

#: ``people_msgs/msg/Person`` and ``People`` (https://github.com/wg-perception/people, ros2)
PEOPLE_MSGS: dict[str, str] = {
    "people_msgs/msg/Person": (
        "string name\n"
        "geometry_msgs/Point position\n"
        "geometry_msgs/Point velocity\n"
        "float64 reliability\n"
        "string[] tagnames\n"
        "string[] tags\n"
    ),
    "people_msgs/msg/People": (
        "std_msgs/Header header\n"
        "people_msgs/Person[] people\n"
    ),
}


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    """``builtin_interfaces/msg/Time``."""

    sec: int32 = 0
    nanosec: uint32 = 0


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    """``std_msgs/msg/Header``."""

    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
class String(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    """``std_msgs/msg/String``."""

    data: str = ""


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    """``geometry_msgs/msg/Point``."""

    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    """``geometry_msgs/msg/Vector3``."""

    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    """``geometry_msgs/msg/Quaternion`` (the identity by default, as in ROS 2)."""

    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0
    w: float64 = 1.0


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    """``geometry_msgs/msg/Pose``."""

    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass
class PoseWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovariance_"):
    """``geometry_msgs/msg/PoseWithCovariance`` (row-major 6x6 covariance)."""

    pose: Pose = field(default_factory=Pose)
    covariance: Cov6x6 = field(default_factory=lambda: [0.0] * 36)


@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    """``geometry_msgs/msg/Twist``."""

    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@dataclass
class TwistWithCovariance(IdlStruct,
                          typename="geometry_msgs::msg::dds_::TwistWithCovariance_"):
    """``geometry_msgs/msg/TwistWithCovariance``."""

    twist: Twist = field(default_factory=Twist)
    covariance: Cov6x6 = field(default_factory=lambda: [0.0] * 36)


@dataclass
class Odometry(IdlStruct, typename="nav_msgs::msg::dds_::Odometry_"):
    """``nav_msgs/msg/Odometry``: pose in ``header.frame_id`` (odom), twist in
    ``child_frame_id`` (the robot's base frame)."""

    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    pose: PoseWithCovariance = field(default_factory=PoseWithCovariance)
    twist: TwistWithCovariance = field(default_factory=TwistWithCovariance)


@dataclass
class LaserScan(IdlStruct, typename="sensor_msgs::msg::dds_::LaserScan_"):
    """``sensor_msgs/msg/LaserScan``: beam ``i`` at ``angle_min + i * angle_increment`` (rad,
    counter-clockwise from the frame's +x), range in metres (outside
    ``[range_min, range_max]``: no return)."""

    header: Header = field(default_factory=Header)
    angle_min: float32 = 0.0
    angle_max: float32 = 0.0
    angle_increment: float32 = 0.0
    time_increment: float32 = 0.0
    scan_time: float32 = 0.0
    range_min: float32 = 0.0
    range_max: float32 = 0.0
    ranges: Float32s = field(default_factory=list)
    intensities: Float32s = field(default_factory=list)


@dataclass
class Person(IdlStruct, typename="people_msgs::msg::dds_::Person_"):
    """``people_msgs/msg/Person`` (:data:`PEOPLE_MSGS`)."""

    name: str = ""
    position: Point = field(default_factory=Point)
    velocity: Point = field(default_factory=Point)
    reliability: float64 = 0.0
    tagnames: Strings = field(default_factory=list)
    tags: Strings = field(default_factory=list)


if TYPE_CHECKING:
    Persons = list[Person]
else:
    Persons = sequence[Person]


@dataclass
class People(IdlStruct, typename="people_msgs::msg::dds_::People_"):
    """``people_msgs/msg/People`` (:data:`PEOPLE_MSGS`)."""

    header: Header = field(default_factory=Header)
    people: Persons = field(default_factory=list)


def ros_type_name(cls: type[IdlStruct]) -> str:
    """``pkg/msg/Type`` of a struct here (``sensor_msgs::msg::dds_::LaserScan_`` ->
    ``sensor_msgs/msg/LaserScan``)."""
    pkg, msg, _, name = cls.__idl_typename__.split("::")
    return f"{pkg}/{msg}/{name.removesuffix('_')}"


def stamp_of(t_s: float) -> Time:
    """A ``Time`` of ``t_s`` seconds (since the epoch of the sender's clock)."""
    sec = math.floor(t_s)
    nanosec = min(round((t_s - sec) * 1e9), 999_999_999)
    return Time(sec=int(sec), nanosec=int(nanosec))


def yaw_quaternion(yaw_rad: float) -> Quaternion:
    """The rotation by ``yaw_rad`` about +z."""
    return Quaternion(x=0.0, y=0.0, z=math.sin(yaw_rad / 2.0), w=math.cos(yaw_rad / 2.0))


def yaw_of(q: Quaternion) -> float:
    """Yaw (rad, about +z) of a quaternion (roll and pitch ignored: a ground robot)."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
