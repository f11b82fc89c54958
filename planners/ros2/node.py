"""A small ROS 2 node over Cyclone DDS: one participant, ROS 2's topic names and QoS.

:class:`Ros2Node` joins DDS domain ``domain_id`` (ROS 2's ``ROS_DOMAIN_ID``) the way a ROS 2
node does: topic ``/name`` is the DDS topic ``rt/name``, the type is ``pkg::msg::dds_::Type_``
(:mod:`planners.ros2.msgs`), samples are plain CDR (XCDR1, ``DataRepresentation`` XCDR1 as
``rmw_cyclonedds`` uses). The DDS network is configured the standard way, ``CYCLONEDDS_URI``
(:func:`loopback_config_uri`: this machine only), read when the process's first participant
of a domain is created.

QoS, as ROS 2's ``rclcpp`` profiles: :data:`SENSOR_DATA` (best effort, keep last 5, volatile:
``/scan``) and :data:`RELIABLE` (reliable, keep last 10, volatile: the default profile, for
``/odom``, ``/cmd_vel`` and people). A reliable reader does not match a best-effort writer.

Reading: one daemon thread waits on a DDS wait set for every reader and takes what arrives;
:meth:`Ros2Node.latest` gives the newest sample of a topic and the ``time.monotonic()`` of its
arrival (:meth:`Ros2Node.age_s`), so a consumer sees how stale each stream is. Callbacks
(``on_message``) run on that thread. Writing is thread-safe (a lock per writer).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from typing import Any

from cyclonedds.core import (
    InstanceState,
    Policy,
    Qos,
    ReadCondition,
    SampleState,
    ViewState,
    WaitSet,
)
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from planners.errors import ConfigError

__all__ = ["RELIABLE", "SENSOR_DATA", "Ros2Node", "dds_topic_name", "loopback_config_uri"]

_XCDR1 = Policy.DataRepresentation(use_cdrv0_representation=True)

#: rclcpp's ``SensorDataQoS``: best effort, keep last 5, volatile
SENSOR_DATA = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5),
                  Policy.Durability.Volatile, _XCDR1)
#: rclcpp's default QoS: reliable, keep last 10, volatile
RELIABLE = Qos(Policy.Reliability.Reliable(duration(milliseconds=100)),
               Policy.History.KeepLast(10), Policy.Durability.Volatile, _XCDR1)


def dds_topic_name(ros_topic: str) -> str:
    """The DDS topic of a ROS 2 topic: ``/scan`` -> ``rt/scan`` (names are absolute; ``scan``
    is ``/scan`` in the root namespace)."""
    name = ros_topic.strip()
    if not name or name == "/" or any(c.isspace() for c in name):
        raise ConfigError(f"bad ROS 2 topic name {ros_topic!r}")
    return "rt/" + name.lstrip("/")


def loopback_config_uri() -> str:
    """``file://`` URI of ``loopback.xml`` (interface ``lo``, multicast off, peer 127.0.0.1):
    the ``CYCLONEDDS_URI`` of the tests and of ``crowdnav demo --ros2``."""
    path = resources.files("planners.ros2").joinpath("loopback.xml")
    return f"file://{path}"


@dataclass
class _Inbox:
    reader: DataReader[Any]
    condition: ReadCondition
    on_message: Callable[[Any], None] | None
    latest: Any = None
    t_mono_s: float = float("-inf")
    count: int = 0


class Ros2Node:
    """One DDS participant speaking ROS 2 conventions (see the module docstring).

    Parameters
    ----------
    domain_id : the ROS 2 domain (0..232).
    """

    def __init__(self, domain_id: int) -> None:
        if not 0 <= domain_id <= 232:
            raise ConfigError(f"ROS 2 domain id {domain_id} is outside 0..232")
        self.domain_id = domain_id
        self.participant = DomainParticipant(domain_id)
        self._waitset = WaitSet(self.participant)
        self._topics: dict[str, Topic[Any]] = {}
        self._inboxes: dict[str, _Inbox] = {}
        self._writers: dict[str, tuple[DataWriter[Any], threading.Lock]] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------------ endpoints
    def _topic(self, ros_topic: str, msg_type: type[IdlStruct]) -> Topic[Any]:
        name = dds_topic_name(ros_topic)
        topic = self._topics.get(name)
        if topic is None:
            topic = Topic(self.participant, name, msg_type)
            self._topics[name] = topic
        return topic

    def subscribe(self, ros_topic: str, msg_type: type[IdlStruct], qos: Qos,
                  on_message: Callable[[Any], None] | None = None) -> None:
        """Read ``ros_topic``; ``on_message(sample)`` (optional) runs on the reader thread."""
        if ros_topic in self._inboxes:
            raise ConfigError(f"already subscribed to {ros_topic}")
        reader: DataReader[Any] = DataReader(self.participant, self._topic(ros_topic, msg_type),
                                             qos=qos)
        mask = SampleState.Any | ViewState.Any | InstanceState.Any
        condition = ReadCondition(reader, mask)
        self._waitset.attach(condition)
        with self._lock:
            self._inboxes[ros_topic] = _Inbox(reader, condition, on_message)
        if self._thread is None:
            self._thread = threading.Thread(target=self._read_loop, name="ros2-node-reader",
                                            daemon=True)
            self._thread.start()

    def advertise(self, ros_topic: str, msg_type: type[IdlStruct], qos: Qos) -> None:
        """Create the writer of ``ros_topic``."""
        if ros_topic in self._writers:
            raise ConfigError(f"already advertising {ros_topic}")
        writer: DataWriter[Any] = DataWriter(self.participant,
                                             self._topic(ros_topic, msg_type), qos=qos)
        self._writers[ros_topic] = (writer, threading.Lock())

    def publish(self, ros_topic: str, msg: IdlStruct) -> None:
        """Write ``msg`` on ``ros_topic`` (any thread)."""
        writer, lock = self._writers[ros_topic]
        with lock:
            writer.write(msg)

    def matched_subscribers(self, ros_topic: str) -> int:
        """How many readers (of any participant) the writer of ``ros_topic`` has matched."""
        writer, _ = self._writers[ros_topic]
        return len(writer.get_matched_subscriptions())

    def matched_publishers(self, ros_topic: str) -> int:
        """How many writers the reader of ``ros_topic`` has matched."""
        return len(self._inboxes[ros_topic].reader.get_matched_publications())

    # ------------------------------------------------------------------ reading
    def latest(self, ros_topic: str) -> tuple[Any, float]:
        """(newest sample or None, its arrival ``time.monotonic()``; -inf before the first)."""
        with self._lock:
            box = self._inboxes[ros_topic]
            return box.latest, box.t_mono_s

    def age_s(self, ros_topic: str, now_mono_s: float | None = None) -> float:
        """Seconds since the newest sample of ``ros_topic`` arrived (inf before the first)."""
        _, t = self.latest(ros_topic)
        return (time.monotonic() if now_mono_s is None else now_mono_s) - t

    def count(self, ros_topic: str) -> int:
        """Samples received on ``ros_topic`` so far."""
        with self._lock:
            return self._inboxes[ros_topic].count

    def _read_loop(self) -> None:
        timeout = duration(milliseconds=50)
        while not self._stop.is_set():
            self._waitset.wait(timeout)
            with self._lock:
                boxes = list(self._inboxes.values())
            for box in boxes:
                samples = [s for s in box.reader.take(N=256, condition=box.condition)
                           if s.sample_info.valid_data]
                if not samples:
                    continue
                now = time.monotonic()
                with self._lock:
                    box.latest, box.t_mono_s = samples[-1], now
                    box.count += len(samples)
                if box.on_message is not None:
                    for s in samples:
                        box.on_message(s)

    # ------------------------------------------------------------------ shutdown
    def close(self) -> None:
        """Stop the reader thread and delete the participant (and with it every reader,
        writer and topic; reliable data already written is still delivered, Cyclone lingers
        on a deleted writer until it is acknowledged)."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        for writer, lock in self._writers.values():
            with lock:
                writer.wait_for_acks(duration(milliseconds=200))
        with self._lock:
            self._inboxes.clear()
        self._writers.clear()
        self._topics.clear()
        # Entity.__del__ is Cyclone's delete (a deleted participant deletes its children)
        self._waitset.__del__()
        self.participant.__del__()
