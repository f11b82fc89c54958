"""ROS 2 bags of trial logs (``rosbags``): export a run, import a bag recorded on a robot.

Export (:func:`write_run_bag`), MCAP by default or sqlite3, metadata as ``rosbags`` writes
it (bag format version 8), message definitions from the ROS 2 Jazzy type store:

- ``/odom`` ``nav_msgs/msg/Odometry``: pose (frame ``odom`` = the field frame), twist in
  ``base_link``;
- ``/cmd_vel`` ``geometry_msgs/msg/Twist``: unicycle linear.x = v, angular.z = omega;
  holonomic linear.x/y = vx/vy (field frame);
- ``/scan`` ``sensor_msgs/msg/LaserScan``: only when recorded; the downsampled points binned
  into 360 beams around the robot;
- ``/groups`` ``visualization_msgs/msg/MarkerArray``: DELETEALL, then one closed LINE_STRIP
  per group space;
- ``/events`` ``std_msgs/msg/String``: JSON ``{"kind", "detail", "t_s"}``.

Timestamps: the run's start (UTC) + ``t_s``.

Import (:func:`import_bag`): ``/odom`` is required (the trajectory); ``/cmd_vel`` and
``/scan`` are used when present. Everything is read and checked before anything is stored; a
missing topic, or a bag whose storage is truncated or holds fewer messages than its metadata
says, raises :class:`BagError` naming the file and the topic.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import tempfile
import zipfile
from pathlib import Path
from typing import Any, Literal

import numpy as np
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from sqlmodel import Session, select

from studyapp.errors import Conflict, Invalid
from studyapp.models import Block, utcnow
from studyapp.models.robot import RobotRun, RunState, SampleIn
from studyapp.services import audit, telemetry
from studyapp.services.common import get_or_404
from studyapp.services.robot import get_run, next_run_attempt
from studyapp.services.sessions import get_session, get_trial
from studyapp.services.studies import get_study

Storage = Literal["mcap", "sqlite3"]
_PLUGINS: dict[str, StoragePlugin] = {"mcap": StoragePlugin.MCAP,
                                      "sqlite3": StoragePlugin.SQLITE3}
TOPICS: dict[str, str] = {
    "/odom": "nav_msgs/msg/Odometry",
    "/cmd_vel": "geometry_msgs/msg/Twist",
    "/scan": "sensor_msgs/msg/LaserScan",
    "/groups": "visualization_msgs/msg/MarkerArray",
    "/events": "std_msgs/msg/String",
}
SCAN_BEAMS = 360
SCAN_RANGE_MAX_M = 30.0


class BagError(Invalid):
    """A bag that cannot be imported: HTTP 422 (field ``bag``), the message names the file
    and the topic."""

    def __init__(self, message: str) -> None:
        super().__init__(message, field="bag")


def _store() -> Any:
    return get_typestore(Stores.ROS2_JAZZY)


# --------------------------------------------------------------------------- export
class _Msgs:
    """Message builders on one type store."""

    def __init__(self) -> None:
        self.ts = _store()
        self.T = self.ts.types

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

    def odometry(self, t_ns: int, r: Any) -> Any:
        c, s = math.cos(r.heading_rad), math.sin(r.heading_rad)
        vx_b, vy_b = c * r.vx_mps + s * r.vy_mps, -s * r.vx_mps + c * r.vy_mps
        cov = np.zeros(36, dtype=np.float64)
        return self.T["nav_msgs/msg/Odometry"](
            header=self.header(t_ns, "odom"), child_frame_id="base_link",
            pose=self.T["geometry_msgs/msg/PoseWithCovariance"](
                pose=self.pose(r.x_m, r.y_m, r.heading_rad), covariance=cov),
            twist=self.T["geometry_msgs/msg/TwistWithCovariance"](
                twist=self.twist((vx_b, vy_b), 0.0), covariance=cov.copy()))

    def cmd(self, r: Any) -> Any:
        if r.cmd_kind == "unicycle":
            return self.twist((r.cmd_a, 0.0), r.cmd_b)
        return self.twist((r.cmd_a, r.cmd_b), 0.0)

    def scan(self, t_ns: int, r: Any, points: list[list[float]]) -> Any:
        ranges = np.full(SCAN_BEAMS, np.inf, dtype=np.float32)
        if points:
            p = np.asarray(points, dtype=float) - [r.x_m, r.y_m]
            dist = np.hypot(p[:, 0], p[:, 1])
            ang = np.mod(np.arctan2(p[:, 1], p[:, 0]) - r.heading_rad + np.pi, 2 * np.pi) - np.pi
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
        marker = self.T["visualization_msgs/msg/Marker"]
        dur = self.T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0)
        color = self.T["std_msgs/msg/ColorRGBA"](r=0.9, g=0.5, b=0.1, a=0.9)

        def one(i: int, action: int, pts: list[Any], kind: int) -> Any:
            return marker(
                header=self.header(t_ns, "odom"), ns="groups", id=i, type=kind, action=action,
                pose=self.pose(0.0, 0.0, 0.0), scale=self.vec(0.05, 0.05, 0.05), color=color,
                lifetime=dur, frame_locked=False, points=pts, colors=[],
                texture_resource="", texture=self.T["sensor_msgs/msg/CompressedImage"](
                    header=self.header(t_ns, ""), format="", data=np.zeros(0, np.uint8)),
                uv_coordinates=[], text="", mesh_resource="",
                mesh_file=self.T["visualization_msgs/msg/MeshFile"](
                    filename="", data=np.zeros(0, np.uint8)),
                mesh_use_embedded_materials=False)

        items = [one(0, marker.DELETEALL, [], marker.LINE_STRIP)]
        for i, poly in enumerate(groups):
            pts = [self.point(x, y) for x, y in poly]
            items.append(one(i + 1, marker.ADD, pts + pts[:1], marker.LINE_STRIP))
        return self.T["visualization_msgs/msg/MarkerArray"](markers=items)

    def string(self, text: str) -> Any:
        return self.T["std_msgs/msg/String"](data=text)


def write_run_bag(*, session: Session, run_pk: int, path: Path, storage: Storage = "mcap") -> Path:
    """Write the run's log as a ROS 2 bag folder at ``path`` (must not exist)."""
    if storage not in _PLUGINS:
        raise Invalid("mcap or sqlite3", field="storage")
    run = get_run(session=session, run_pk=run_pk)
    df = telemetry.samples_frame(session=session, run_pk=run_pk)
    events = telemetry.run_events(session=session, run_pk=run_pk)
    t0 = int(run.started_at.timestamp() * 1e9)
    m = _Msgs()
    with Writer(path, version=8, storage_plugin=_PLUGINS[storage]) as w:
        conns = {}
        has_scan = bool(df["scan"].map(lambda v: v is not None).any()) if len(df) else False
        for topic, typ in TOPICS.items():
            if topic == "/scan" and not has_scan:
                continue
            conns[topic] = w.add_connection(topic, typ, typestore=m.ts)
        for r in df.itertuples(index=False):
            t_ns = t0 + int(round(r.t_s * 1e9))
            w.write(conns["/odom"], t_ns, m.ts.serialize_cdr(m.odometry(t_ns, r), TOPICS["/odom"]))
            w.write(conns["/cmd_vel"], t_ns, m.ts.serialize_cdr(m.cmd(r), TOPICS["/cmd_vel"]))
            if has_scan and r.scan is not None:
                w.write(conns["/scan"], t_ns,
                        m.ts.serialize_cdr(m.scan(t_ns, r, r.scan), TOPICS["/scan"]))
            w.write(conns["/groups"], t_ns,
                    m.ts.serialize_cdr(m.markers(t_ns, r.groups), TOPICS["/groups"]))
        for e in events:
            t_ns = t0 + int(round(e.t_s * 1e9))
            text = json.dumps({"kind": e.kind, "detail": e.detail, "t_s": e.t_s})
            w.write(conns["/events"], t_ns, m.ts.serialize_cdr(m.string(text), TOPICS["/events"]))
    return path


def zip_folder(folder: Path) -> bytes:
    """A bag folder as zip bytes (``<folder name>/metadata.yaml``, ``<folder name>/...``)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as z:
        for f in sorted(folder.iterdir()):
            z.write(f, f"{folder.name}/{f.name}")
    return buf.getvalue()


def export_run_zip(*, session: Session, run_pk: int, storage: Storage = "mcap") -> bytes:
    """:func:`write_run_bag` into a temporary folder, returned zipped."""
    with tempfile.TemporaryDirectory() as tmp:
        folder = write_run_bag(session=session, run_pk=run_pk, path=Path(tmp) / f"run{run_pk}",
                               storage=storage)
        return zip_folder(folder)


# --------------------------------------------------------------------------- import
def _yaw(q: Any) -> float:
    return math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))


def _read_topic(reader: Reader, name: str, topic: str, ts: Any) -> list[tuple[int, Any]]:
    conns = [c for c in reader.connections if c.topic == topic]
    if not conns:
        have = ", ".join(sorted({c.topic for c in reader.connections})) or "none"
        raise BagError(f"{name}: no {topic} topic ({TOPICS[topic]}) in the bag "
                       f"(topics: {have})")
    want = sum(c.msgcount for c in conns)
    out = []
    try:
        for conn, t_ns, raw in reader.messages(connections=conns):
            out.append((t_ns, ts.deserialize_cdr(raw, conn.msgtype)))
    except Exception as exc:  # rosbags/sqlite3/mcap errors: a truncated or corrupt file
        raise BagError(f"{name}: topic {topic} unreadable after {len(out)} of {want} "
                       f"messages (truncated or corrupt bag: {exc})") from exc
    if want and len(out) < want:
        raise BagError(f"{name}: topic {topic} has {len(out)} of the {want} messages the "
                       "metadata lists (truncated bag)")
    return out


def read_bag(folder: Path, *, name: str) -> list[SampleIn]:
    """The trajectory of a bag folder as samples (``t_s`` from the first ``/odom``)."""
    ts = _store()
    try:
        reader = Reader(folder)
        reader.open()
    except Exception as exc:
        raise BagError(f"{name}: not a readable ROS 2 bag, topic /odom not reached "
                       f"({exc})") from exc
    try:
        odom = _read_topic(reader, name, "/odom", ts)
        topics = {c.topic for c in reader.connections}
        cmds = _read_topic(reader, name, "/cmd_vel", ts) if "/cmd_vel" in topics else []
        scans = _read_topic(reader, name, "/scan", ts) if "/scan" in topics else []
    finally:
        reader.close()
    if not odom:
        raise BagError(f"{name}: topic /odom has no messages")
    t0 = odom[0][0]
    cmd_t = np.array([t for t, _ in cmds], dtype=np.int64)
    scan_t = np.array([t for t, _ in scans], dtype=np.int64)
    samples = []
    for k, (t_ns, msg) in enumerate(odom):
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        h = _yaw(q)
        tw = msg.twist.twist.linear
        vx, vy = math.cos(h) * tw.x - math.sin(h) * tw.y, math.sin(h) * tw.x + math.cos(h) * tw.y
        a = b = 0.0
        i = int(np.searchsorted(cmd_t, t_ns, side="right")) - 1
        if i >= 0:
            a, b = cmds[i][1].linear.x, cmds[i][1].angular.z
        scan = None
        j = int(np.searchsorted(scan_t, t_ns, side="right")) - 1
        if j >= 0:
            s = scans[j][1]
            rng = np.asarray(s.ranges, dtype=float)
            ang = s.angle_min + s.angle_increment * np.arange(len(rng)) + h
            ok = np.isfinite(rng) & (rng >= s.range_min) & (rng <= s.range_max)
            scan = [(float(p.x + r * math.cos(t)), float(p.y + r * math.sin(t)))
                    for r, t in zip(rng[ok], ang[ok], strict=True)]
        samples.append(SampleIn(k=k, t_s=(t_ns - t0) / 1e9, pose=(p.x, p.y, h), vel=(vx, vy),
                                cmd=(a, b), cmd_kind="unicycle", scan=scan))
    return samples


def _unpack(filename: str, data: bytes, into: Path) -> Path:
    """The bag folder inside an upload: a zip of the folder, or one ``.mcap``/``.db3``."""
    name = Path(filename).name
    if zipfile.is_zipfile(io.BytesIO(data)):
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            z.extractall(into)
        metas = sorted(into.rglob("metadata.yaml"))
        if not metas:
            raise BagError(f"{name}: the zip holds no metadata.yaml (topic /odom not reached)")
        return metas[0].parent
    if name.endswith((".mcap", ".db3")):
        folder = into / "bag"
        folder.mkdir()
        (folder / name).write_bytes(data)
        return folder
    raise BagError(f"{name}: expected a zipped bag folder, an .mcap or a .db3 file")


def import_bag(*, session: Session, trial_id: int, folder: Path, name: str, digest: str,
               actor: str) -> RobotRun:
    """Attach the bag at ``folder`` to the trial as a run (state ``imported``); one commit,
    nothing stored on any error."""
    trial = get_trial(session=session, trial_id=trial_id)
    samples = read_bag(folder, name=name)
    run_id = f"bag-{digest[:24]}"
    if session.exec(select(RobotRun).where(RobotRun.run_id == run_id)).first() is not None:
        raise Conflict(f"{name} is already attached (run {run_id})")
    study_session = get_session(session=session, session_id=trial.session_id)
    study = get_study(session=session, study_id=study_session.study_id)
    block = get_or_404(session, Block, trial.block_id, "block")
    attempt = next_run_attempt(session=session, trial_id=trial_id)
    now = utcnow()
    run = RobotRun(run_id=run_id, study_key=study.key, trial_id=trial_id, attempt=attempt,
                   planner=block.condition, state=RunState.imported, source=f"bag:{name}",
                   n_samples=len(samples), started_at=now, ended_at=now)
    session.add(run)
    session.flush()
    telemetry.store_samples(session=session, run_pk=run.id or 0, samples=samples)
    audit.append(session=session, actor=actor, entity="robot_run", entity_id=run.id, field="*",
                 new={"run_id": run_id, "trial_id": trial_id, "source": name,
                      "samples": len(samples)})
    session.commit()
    return run


def import_upload(*, session: Session, trial_id: int, filename: str, data: bytes,
                  actor: str) -> RobotRun:
    """:func:`import_bag` of an uploaded zip / ``.mcap`` / ``.db3``."""
    with tempfile.TemporaryDirectory() as tmp:
        folder = _unpack(filename, data, Path(tmp))
        return import_bag(session=session, trial_id=trial_id, folder=folder,
                          name=Path(filename).name,
                          digest=hashlib.sha256(data).hexdigest(), actor=actor)
