"""The ROS 2 message types of ``planners.ros2.msgs`` against an independent CDR implementation.

For every type the ``ros2`` backend and the DDS robot put on the wire, the bytes Cyclone DDS
serialises (``msg.serialize()``) are the bytes ``rosbags`` serialises for the same message
(Humble and Jazzy message definitions), and Cyclone reads rosbags' bytes back to the same
message. Values are chosen so alignment matters: odd-length float32 sequences before 8-byte
fields, strings of lengths 0..7, stamps with both parts non-zero.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest
from cyclonedds.idl import IdlStruct
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from planners.ros2 import msgs as m

STORES = {"humble": Stores.ROS2_HUMBLE, "jazzy": Stores.ROS2_JAZZY}


def _typestore(store: Stores) -> Typestore:
    ts = get_typestore(store)
    types: dict[str, Any] = {}
    for name, text in m.PEOPLE_MSGS.items():
        types.update(get_types_from_msg(text, name))
    ts.register(types)
    return ts


@pytest.fixture(params=sorted(STORES), scope="module")
def typestore(request: pytest.FixtureRequest) -> Typestore:
    return _typestore(STORES[request.param])


def to_rosbags(ts: Typestore, msg: IdlStruct) -> Any:
    """The rosbags message of ``msg``, built field by field from rosbags' own definitions (a
    field rosbags does not know, or one it expects and ``msg`` lacks, raises)."""
    typename = m.ros_type_name(type(msg))
    _, fields = ts.fielddefs[typename]
    ours = [f.name for f in dataclasses.fields(msg)]  # type: ignore[arg-type]
    theirs = [name for name, _ in fields]
    assert ours == theirs, typename  # names and order
    values = {}
    for name, (nodetype, spec) in fields:
        values[name] = _value(ts, getattr(msg, name), nodetype.name, spec)
    return ts.types[typename](**values)


def _value(ts: Typestore, value: Any, nodetype: str, spec: Any) -> Any:
    if nodetype == "BASE":
        return value
    if nodetype == "NAME":
        return to_rosbags(ts, value)
    (sub_type, sub_spec), _ = spec
    if sub_type.name == "BASE" and sub_spec[0] != "string":
        return np.array(value, dtype=np.dtype(sub_spec[0]))
    return [_value(ts, v, sub_type.name, sub_spec) for v in value]


def header(sec: int, nanosec: int, frame: str) -> m.Header:
    return m.Header(stamp=m.Time(sec=sec, nanosec=nanosec), frame_id=frame)


def odometry() -> m.Odometry:
    return m.Odometry(
        header=header(1_766_570_000, 123_456_789, "odom"),
        child_frame_id="base_link",
        pose=m.PoseWithCovariance(
            pose=m.Pose(position=m.Point(1.25, -4.5, 0.0625), orientation=m.yaw_quaternion(2.0)),
            covariance=[0.01 * i for i in range(36)]),
        twist=m.TwistWithCovariance(
            twist=m.Twist(linear=m.Vector3(0.7, -0.01, 0.0), angular=m.Vector3(0.0, 0.0, -0.3)),
            covariance=[-1.0 / (i + 1) for i in range(36)]),
    )


def f32(x: float) -> float:
    """``x`` as float32 holds it (so a float32 field reads back equal)."""
    return float(np.float32(x))


def laser_scan(n: int) -> m.LaserScan:
    return m.LaserScan(
        header=header(1_766_570_001, 5, "base_laser"),
        angle_min=f32(-math.pi), angle_max=f32(math.pi - 2 * math.pi / n),
        angle_increment=f32(2 * math.pi / n), time_increment=f32(1e-5), scan_time=f32(0.1),
        range_min=f32(0.05), range_max=30.0,
        ranges=[f32(0.5 + 0.01 * i) if i % 4 else math.inf for i in range(n)],
        intensities=[float(i % 7) for i in range(n // 2)],
    )


def people() -> m.People:
    return m.People(
        header=header(1_766_570_002, 999_999_999, "odom"),
        people=[
            m.Person(name="p", position=m.Point(1.0, 2.0, 0.0), velocity=m.Point(-0.5, 0.25, 0.0),
                     reliability=0.9, tagnames=["group", "id7"], tags=["1", "seven"]),
            m.Person(name="person-1234567", position=m.Point(-3.0, 0.5, 0.0),
                     velocity=m.Point(0.0, 0.0, 0.0), reliability=1.0, tagnames=[], tags=[]),
            m.Person(name="", reliability=0.125, tagnames=["abc"], tags=["de"]),
        ],
    )


MESSAGES: dict[str, m.IdlStruct] = {
    "Time": m.Time(sec=1_766_570_000, nanosec=42),
    "Header": header(17, 3, "odom-frame"),
    "String": m.String(data='{"scenario": "cross"}'),
    "Point": m.Point(0.1, -2.0, 3.5),
    "Vector3": m.Vector3(-0.25, 1e-9, 7.0),
    "Quaternion": m.yaw_quaternion(-1.0),
    "Pose": m.Pose(position=m.Point(9.0, 4.5, 0.0), orientation=m.yaw_quaternion(0.3)),
    "PoseWithCovariance": odometry().pose,
    "Twist": m.Twist(linear=m.Vector3(0.8, 0.0, 0.0), angular=m.Vector3(0.0, 0.0, 0.785)),
    "TwistWithCovariance": odometry().twist,
    "Odometry": odometry(),
    "LaserScan": laser_scan(1441),
    "LaserScan-short": laser_scan(3),
    "Person": people().people[0],
    "People": people(),
    "People-empty": m.People(header=header(1, 1, "a")),
}


@pytest.mark.parametrize("name", sorted(MESSAGES))
def test_cdr_is_byte_identical_to_rosbags(typestore: Typestore, name: str) -> None:
    msg = MESSAGES[name]
    ours = msg.serialize()
    theirs = bytes(typestore.serialize_cdr(to_rosbags(typestore, msg), m.ros_type_name(type(msg))))
    assert ours[:4] == b"\x00\x01\x00\x00"  # CDR, little endian: what ROS 2 nodes send
    assert ours == theirs
    assert type(msg).deserialize(theirs) == msg


def test_every_wire_type_is_checked() -> None:
    structs = {v for v in vars(m).values()
               if isinstance(v, type) and issubclass(v, IdlStruct) and v is not IdlStruct}
    assert structs == {type(v) for v in MESSAGES.values()}


@pytest.mark.parametrize("cls, typename", [
    (m.LaserScan, "sensor_msgs::msg::dds_::LaserScan_"),
    (m.Odometry, "nav_msgs::msg::dds_::Odometry_"),
    (m.Twist, "geometry_msgs::msg::dds_::Twist_"),
    (m.People, "people_msgs::msg::dds_::People_"),
])
def test_dds_type_names_are_ros2s(cls: type[IdlStruct], typename: str) -> None:
    assert cls.__idl_typename__ == typename


@pytest.mark.parametrize("yaw", [0.0, 1.0, -2.5, math.pi - 1e-6])
def test_yaw_round_trip(yaw: float) -> None:
    assert m.yaw_of(m.yaw_quaternion(yaw)) == pytest.approx(yaw, abs=1e-9)


def test_stamp_of() -> None:
    t = m.stamp_of(12.25)
    assert (t.sec, t.nanosec) == (12, 250_000_000)
    t = m.stamp_of(1.9999999999)
    assert (t.sec, t.nanosec) == (1, 999_999_999)
