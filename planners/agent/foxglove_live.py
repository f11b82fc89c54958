"""The live trial for Foxglove: each control step's sample on foxglove's WebSocket server.

``crowdnav agent --foxglove-port 8765`` (settings ``foxglove_port``; 0, the default, is off)
starts a :class:`FoxgloveLive` with the agent: foxglove-sdk's WebSocket server on the agent's
host, one :class:`foxglove.Context` of its own (never the SDK's global one). The agent gives it
every telemetry sample (a :data:`planners.agent.telemetry.SampleListener`); the control thread
only hands the sample to a bounded queue (the oldest is dropped when it is full, never a wait),
and the publisher thread turns it into messages. Every message of one sample carries the same
log time and header timestamp (the wall clock when the sample was recorded), so a client can
put them together.

Topics (frame ``odom``: the robot's odometry frame, metres; ``base_link``: the robot):

=========== ======================== ===================================================
topic       schema                   what
=========== ======================== ===================================================
``/tf``     foxglove.FrameTransforms ``odom`` -> ``base_link``: the robot's pose
``/pose``   foxglove.PoseInFrame     the robot's pose ``(x, y, heading)`` in ``odom``
``/scan``   foxglove.PointCloud      the sample's scan points (float32 ``x``, ``y``) in
                                     ``odom`` (every step: the recorder hands
                                     listeners the live scan of runs that record none)
``/cmd``    JSON                     ``k``, ``t_s`` (run clock), ``cmd_kind``, ``cmd``,
                                     ``vel``, ``step_ms`` as in the sample
``/groups`` foxglove.SceneUpdate     the group spaces, one closed line each
                                     (``group-0`` ...)
``/people`` foxglove.SceneUpdate     the people, a 0.6 m sphere and the track id each
                                     (``person-<id>``)
=========== ======================== ===================================================

Each scene update deletes the previous entities first, so the scene shows this step's only.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from typing import Any

import foxglove
import numpy as np
from foxglove.channels import (
    FrameTransformsChannel,
    PointCloudChannel,
    PoseInFrameChannel,
    SceneUpdateChannel,
)
from foxglove.messages import (
    Color,
    FrameTransform,
    FrameTransforms,
    LinePrimitive,
    LinePrimitiveLineType,
    PackedElementField,
    PackedElementFieldNumericType,
    Point3,
    PointCloud,
    Pose,
    PoseInFrame,
    Quaternion,
    SceneEntity,
    SceneEntityDeletion,
    SceneEntityDeletionType,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    Vector3,
)

from planners.errors import ConfigError

__all__ = ["CMD_SCHEMA", "FRAME_ODOM", "FRAME_ROBOT", "TOPICS", "FoxgloveLive"]

_log = logging.getLogger(__name__)

FRAME_ODOM = "odom"
FRAME_ROBOT = "base_link"
TOPICS: tuple[str, ...] = ("/tf", "/pose", "/scan", "/cmd", "/groups", "/people")
PERSON_DIAMETER_M = 0.6
GROUP_COLOR = Color(r=1.0, g=0.55, b=0.0, a=1.0)
PERSON_COLOR = Color(r=0.2, g=0.5, b=1.0, a=0.8)
TEXT_COLOR = Color(r=1.0, g=1.0, b=1.0, a=1.0)

CMD_SCHEMA: dict[str, Any] = {
    "title": "crowdnav.Command",
    "type": "object",
    "properties": {
        "k": {"type": "integer", "description": "control step"},
        "t_s": {"type": "number", "description": "run clock, s"},
        "cmd_kind": {"type": "string", "enum": ["unicycle", "holonomic"]},
        "cmd": {"type": "array", "items": {"type": "number"},
                "description": "[v m/s, omega rad/s] (unicycle) or [vx, vy] m/s (holonomic)"},
        "vel": {"type": "array", "items": {"type": "number"},
                "description": "robot velocity [vx, vy] m/s, odom frame"},
        "step_ms": {"type": ["number", "null"], "description": "planner step time"},
    },
}

_STOP = object()


def _yaw(heading_rad: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(heading_rad / 2), w=math.cos(heading_rad / 2))


class FoxgloveLive:
    """foxglove-sdk's WebSocket server fed with the agent's samples (module docstring).

    Parameters
    ----------
    host, port : where the WebSocket server listens (``ws://host:port``).
    name : the server name Foxglove shows.
    queue_size : samples waiting for the publisher; when full the oldest is dropped.

    Attributes
    ----------
    published_ : samples published; dropped_ : samples dropped from a full queue;
    failed_ : samples whose publishing raised (logged).
    """

    def __init__(self, *, host: str = "127.0.0.1", port: int = 8765,
                 name: str = "crowdnav agent", queue_size: int = 32) -> None:
        self.host = host
        self.port = port
        self.name = name
        self.queue_size = queue_size
        self.published_ = 0
        self.dropped_ = 0
        self.failed_ = 0
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=max(1, queue_size))
        self._server: Any = None
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------------ life
    def start(self) -> FoxgloveLive:
        """Start the server and the publisher thread; ConfigError when the port is taken."""
        if self._server is not None:
            return self
        # the context must live as long as its channels (a dropped one closes them)
        self._context = context = foxglove.Context()
        self._tf = FrameTransformsChannel("/tf", context=context)
        self._pose = PoseInFrameChannel("/pose", context=context)
        self._scan = PointCloudChannel("/scan", context=context)
        self._cmd = foxglove.Channel("/cmd", schema=CMD_SCHEMA, context=context)
        self._groups = SceneUpdateChannel("/groups", context=context)
        self._people = SceneUpdateChannel("/people", context=context)
        try:
            self._server = foxglove.start_server(name=self.name, host=self.host, port=self.port,
                                                 context=context)
        except Exception as exc:  # the SDK raises a plain RuntimeError (address in use, ...)
            raise ConfigError(f"foxglove server on {self.host}:{self.port}: {exc}") from None
        self._thread = threading.Thread(target=self._run, name="foxglove-live", daemon=True)
        self._thread.start()
        return self

    @property
    def url(self) -> str:
        """``ws://host:port`` of the running server."""
        port = self._server.port if self._server is not None else self.port
        return f"ws://{self.host}:{port}"

    def stop(self) -> None:
        """Publish what is queued, stop the thread and the server."""
        if self._thread is not None:
            self._put(_STOP)
            self._thread.join(timeout=5.0)
            self._thread = None
        if self._server is not None:
            self._server.stop()
            self._server = None

    # ------------------------------------------------------------------ the listener
    def __call__(self, sample: dict[str, Any]) -> None:
        """Hand ``sample`` to the publisher (never blocks; called on the control thread)."""
        self._put((time.time_ns(), sample))

    def _put(self, item: Any) -> None:
        while True:
            try:
                self._queue.put_nowait(item)
                return
            except queue.Full:
                try:
                    old = self._queue.get_nowait()
                except queue.Empty:
                    continue
                if old is _STOP:  # never drop the stop request
                    item = _STOP
                else:
                    self.dropped_ += 1

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is _STOP:
                return
            t_ns, sample = item
            try:
                self.publish(sample, t_ns)
                self.published_ += 1
            except Exception:
                self.failed_ += 1
                if self.failed_ == 1:
                    _log.exception("foxglove: publishing sample k=%s failed", sample.get("k"))

    # ------------------------------------------------------------------ messages
    def publish(self, sample: dict[str, Any], t_ns: int) -> None:
        """The messages of one sample, logged at ``t_ns`` (ns since the epoch)."""
        stamp = Timestamp(t_ns // 1_000_000_000, t_ns % 1_000_000_000)
        x, y, heading = (float(v) for v in sample["pose"])
        pose = Pose(position=Vector3(x=x, y=y, z=0.0), orientation=_yaw(heading))
        self._tf.log(FrameTransforms(transforms=[FrameTransform(
            timestamp=stamp, parent_frame_id=FRAME_ODOM, child_frame_id=FRAME_ROBOT,
            translation=Vector3(x=x, y=y, z=0.0), rotation=_yaw(heading))]), log_time=t_ns)
        self._pose.log(PoseInFrame(timestamp=stamp, frame_id=FRAME_ODOM, pose=pose),
                       log_time=t_ns)
        if sample.get("scan") is not None:
            self._scan.log(self._cloud(sample["scan"], stamp), log_time=t_ns)
        self._cmd.log({key: sample.get(key) for key in CMD_SCHEMA["properties"]}, log_time=t_ns)
        self._groups.log(self._scene(stamp, [
            SceneEntity(timestamp=stamp, frame_id=FRAME_ODOM, id=f"group-{i}", lines=[
                LinePrimitive(type=LinePrimitiveLineType.LineLoop, thickness=0.05,
                              points=[Point3(x=float(px), y=float(py), z=0.0)
                                      for px, py in polygon],
                              color=GROUP_COLOR)])
            for i, polygon in enumerate(sample.get("groups") or [])]), log_time=t_ns)
        self._people.log(self._scene(stamp, [
            SceneEntity(
                timestamp=stamp, frame_id=FRAME_ODOM, id=f"person-{int(pid)}",
                spheres=[SpherePrimitive(
                    pose=Pose(position=Vector3(x=float(px), y=float(py),
                                               z=PERSON_DIAMETER_M / 2),
                              orientation=Quaternion(w=1.0)),
                    size=Vector3(x=PERSON_DIAMETER_M, y=PERSON_DIAMETER_M,
                                 z=PERSON_DIAMETER_M),
                    color=PERSON_COLOR)],
                texts=[TextPrimitive(
                    pose=Pose(position=Vector3(x=float(px), y=float(py),
                                               z=PERSON_DIAMETER_M + 0.2),
                              orientation=Quaternion(w=1.0)),
                    billboard=True, font_size=14.0, scale_invariant=True, color=TEXT_COLOR,
                    text=str(int(pid)))])
            for pid, px, py, *_ in sample.get("people") or []]), log_time=t_ns)

    @staticmethod
    def _scene(stamp: Timestamp, entities: list[SceneEntity]) -> SceneUpdate:
        return SceneUpdate(
            deletions=[SceneEntityDeletion(timestamp=stamp, type=SceneEntityDeletionType.All)],
            entities=entities)

    @staticmethod
    def _cloud(points: list[list[float]], stamp: Timestamp) -> PointCloud:
        data = np.asarray(points, dtype="<f4").reshape(-1, 2).tobytes()
        return PointCloud(
            timestamp=stamp, frame_id=FRAME_ODOM,
            pose=Pose(position=Vector3(), orientation=Quaternion(w=1.0)), point_stride=8,
            fields=[PackedElementField(name="x", offset=0,
                                       type=PackedElementFieldNumericType.Float32),
                    PackedElementField(name="y", offset=4,
                                       type=PackedElementFieldNumericType.Float32)],
            data=data)
