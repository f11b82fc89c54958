"""A bag recorded on a robot attached to a trial as a run (state ``imported``).

:func:`read_bag` reads and checks everything before anything is stored:

- ``/odom`` (``nav_msgs/msg/Odometry``) is required: the trajectory, one sample per message,
  ``t_s`` from the first one; ``/cmd_vel`` (``geometry_msgs/msg/Twist`` or ``TwistStamped``)
  and ``/scan`` (``sensor_msgs/msg/LaserScan``) are used when present. Another type on one of
  these topics is refused naming the topic and both types.
- Every read topic must hold exactly as many messages as the bag's metadata lists (a bag cut
  short, or whose file was swapped, is refused), and must read to its end.
- A sample's command is the latest ``/cmd_vel`` at or before it; None before the first one
  and in a bag without ``/cmd_vel``. Its scan is the latest ``/scan`` at or before it, put
  into the field frame with the ``/odom`` pose at or before the scan (the first pose for a
  scan before it). A bag without ``/scan`` is imported with a warning.
- The run's ``started_at`` / ``ended_at`` are the first and last ``/odom`` log times.

:func:`import_upload` runs the whole path: the trial checked, the upload unpacked
(:mod:`studyapp.bags.unpack`) and read outside the write lock, then one transaction stores the
run, its samples, its warnings (events of kind ``warning``) and the audit row.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import math
import tempfile
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag2 import Reader
from sqlmodel import Session, select

from studyapp.bags.messages import IMPORT_TYPES, BagError, typestore
from studyapp.bags.unpack import UnpackLimits, unpack
from studyapp.core.db import Database
from studyapp.errors import Conflict
from studyapp.models import Block
from studyapp.models.robot import RobotEvent, RobotRun, RunState, SampleIn
from studyapp.services import audit, telemetry
from studyapp.services.common import get_or_404
from studyapp.services.robot import next_run_attempt
from studyapp.services.sessions import get_session, get_trial
from studyapp.services.studies import get_study

#: a recording whose clock reads before this is on sim time or an unset clock (a warning)
_PLAUSIBLE_FROM = dt.datetime(2000, 1, 1, tzinfo=dt.UTC)


@dataclass(frozen=True)
class RecordedBag:
    """What :func:`read_bag` found: the samples, the first and last ``/odom`` log times
    (ns since the epoch), the message count per read topic and the warnings."""

    samples: list[SampleIn]
    first_ns: int
    last_ns: int
    counts: dict[str, int]
    warnings: list[str] = field(default_factory=list)

    @property
    def started_at(self) -> dt.datetime:
        return _utc(self.first_ns)

    @property
    def ended_at(self) -> dt.datetime:
        return _utc(self.last_ns)


@dataclass(frozen=True)
class BagImport:
    """An attached bag: the run stored and what the import warns about."""

    run: RobotRun
    warnings: list[str]


def _utc(t_ns: int) -> dt.datetime:
    return (dt.datetime.fromtimestamp(t_ns // 10**9, dt.UTC)
            + dt.timedelta(microseconds=(t_ns % 10**9) // 1000))


def _yaw(q: Any) -> float:
    return math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))


def _read(reader: Reader, name: str) -> tuple[dict[str, list[tuple[int, Any]]], dict[str, int]]:
    """The messages of the import's topics, checked for type and count."""
    by_topic: dict[str, list[Any]] = {}
    for c in reader.connections:
        if c.topic in IMPORT_TYPES:
            by_topic.setdefault(c.topic, []).append(c)
    if "/odom" not in by_topic:
        have = ", ".join(sorted({c.topic for c in reader.connections})) or "none"
        raise BagError(f"{name}: no /odom topic (nav_msgs/msg/Odometry) in the bag "
                       f"(topics: {have})", topic="/odom")
    for topic, conns in by_topic.items():
        for c in conns:
            if c.msgtype not in IMPORT_TYPES[topic]:
                raise BagError(f"{name}: {topic}: {c.msgtype}, expected "
                               f"{' or '.join(IMPORT_TYPES[topic])}", topic=topic)
    want = {topic: sum(c.msgcount for c in conns) for topic, conns in by_topic.items()}
    ts = typestore()
    got: dict[str, list[tuple[int, Any]]] = {topic: [] for topic in by_topic}
    seen: Counter[str] = Counter()
    last = "/odom"
    try:
        for conn, t_ns, raw in reader.messages(
                connections=[c for conns in by_topic.values() for c in conns]):
            last = conn.topic
            seen[conn.topic] += 1
            got[conn.topic].append((t_ns, ts.deserialize_cdr(raw, conn.msgtype)))
    except Exception as exc:  # rosbags/sqlite3/mcap errors: a truncated or corrupt file
        raise BagError(f"{name}: {last}: unreadable after {seen[last]} of {want[last]} "
                       f"messages (truncated or corrupt bag: {exc})", topic=last) from exc
    for topic in sorted(by_topic, key=list(IMPORT_TYPES).index):
        n = len(got[topic])
        if n != want[topic]:
            why = "truncated bag" if n < want[topic] else "the metadata does not match the file"
            raise BagError(f"{name}: {topic}: the file holds {n} messages, the metadata "
                           f"lists {want[topic]} ({why})", topic=topic)
    for msgs in got.values():
        msgs.sort(key=lambda m: m[0])
    return got, want


def _scan_points(s: Any, x: float, y: float, h: float) -> list[tuple[float, float]]:
    rng = np.asarray(s.ranges, dtype=float)
    ang = s.angle_min + s.angle_increment * np.arange(len(rng)) + h
    ok = np.isfinite(rng) & (rng >= s.range_min) & (rng <= s.range_max)
    return [(float(x + r * math.cos(t)), float(y + r * math.sin(t)))
            for r, t in zip(rng[ok], ang[ok], strict=True)]


def read_bag(path: Path, *, name: str) -> RecordedBag:
    """The trajectory of the bag at ``path`` (a folder with ``metadata.yaml``, or a bare
    ``.mcap``/``.db3``) as samples; :class:`BagError` naming ``name`` and the topic."""
    try:
        try:
            reader = Reader(path)
            reader.open()
        except Exception as exc:
            raise BagError(f"{name}: not a readable ROS 2 bag, topic /odom not reached "
                           f"(truncated or corrupt: {exc})", topic="/odom") from exc
        try:
            got, want = _read(reader, name)
        finally:
            reader.close()
    except BagError as exc:  # rosbags names the temporary file: not the uploader's business
        raise BagError(exc.reason.replace(f"{path.parent}/", ""), topic=exc.topic) from exc
    odom, cmds, scans = got["/odom"], got.get("/cmd_vel"), got.get("/scan")
    if not odom:
        raise BagError(f"{name}: /odom has no messages", topic="/odom")
    warnings = []
    if not scans:
        warnings.append("no /scan in the bag: the run has no scan points (the replay shows "
                        "the path only; people cannot be tracked from it)")
    if not cmds:
        warnings.append("no /cmd_vel in the bag: the run's commands are empty (null)")
    if _utc(odom[0][0]) < _PLAUSIBLE_FROM:
        warnings.append(f"the recording's clock reads {_utc(odom[0][0]).isoformat()} (sim "
                        "time or an unset clock?): started_at is taken from it as it is")
    t0 = odom[0][0]
    odom_t = np.array([t for t, _ in odom], dtype=np.int64)
    poses = [(m.pose.pose.position.x, m.pose.pose.position.y, _yaw(m.pose.pose.orientation))
             for _, m in odom]
    cmd_t = np.array([t for t, _ in cmds or []], dtype=np.int64)
    scan_t = np.array([t for t, _ in scans or []], dtype=np.int64)
    scan_pts: dict[int, list[tuple[float, float]]] = {}
    samples = []
    for k, (t_ns, msg) in enumerate(odom):
        p = msg.pose.pose.position
        h = poses[k][2]
        tw = msg.twist.twist.linear
        vx, vy = math.cos(h) * tw.x - math.sin(h) * tw.y, math.sin(h) * tw.x + math.cos(h) * tw.y
        cmd = None
        i = int(np.searchsorted(cmd_t, t_ns, side="right")) - 1
        if cmds and i >= 0:
            c = cmds[i][1]
            c = getattr(c, "twist", c)  # TwistStamped
            cmd = (float(c.linear.x), float(c.angular.z))
        scan = None
        j = int(np.searchsorted(scan_t, t_ns, side="right")) - 1
        if scans and j >= 0:
            if j not in scan_pts:  # into the field frame with the pose the scan was taken at
                at = max(int(np.searchsorted(odom_t, scans[j][0], side="right")) - 1, 0)
                scan_pts[j] = _scan_points(scans[j][1], *poses[at])
            scan = scan_pts[j]
        samples.append(SampleIn(k=k, t_s=(t_ns - t0) / 1e9, pose=(p.x, p.y, h), vel=(vx, vy),
                                cmd=cmd, cmd_kind="unicycle", scan=scan))
    return RecordedBag(samples=samples, first_ns=odom[0][0], last_ns=odom[-1][0],
                       counts=want, warnings=warnings)


def import_bag(*, session: Session, trial_id: int, bag: RecordedBag, name: str, digest: str,
               actor: str) -> RobotRun:
    """Attach ``bag`` to the trial as a run (state ``imported``); one commit, nothing stored
    on any error (409 when the same file is attached already)."""
    trial = get_trial(session=session, trial_id=trial_id)
    run_id = f"bag-{digest[:24]}"
    if session.exec(select(RobotRun).where(RobotRun.run_id == run_id)).first() is not None:
        raise Conflict(f"{name} is already attached (run {run_id})")
    study_session = get_session(session=session, session_id=trial.session_id)
    study = get_study(session=session, study_id=study_session.study_id)
    block = get_or_404(session, Block, trial.block_id, "block")
    attempt = next_run_attempt(session=session, trial_id=trial_id)
    run = RobotRun(run_id=run_id, study_key=study.key, trial_id=trial_id, attempt=attempt,
                   planner=block.condition, state=RunState.imported, source=f"bag:{name}",
                   n_samples=len(bag.samples), started_at=bag.started_at,
                   ended_at=bag.ended_at)
    session.add(run)
    session.flush()
    run_pk = run.id or 0
    telemetry.store_samples(session=session, run_pk=run_pk, samples=bag.samples)
    for text in bag.warnings:
        session.add(RobotEvent(run_pk=run_pk, t_s=0.0, kind="warning", detail=text))
    audit.append(session=session, actor=actor, entity="robot_run", entity_id=run.id, field="*",
                 new={"run_id": run_id, "trial_id": trial_id, "source": name,
                      "samples": len(bag.samples), "warnings": bag.warnings})
    session.commit()
    return run


def import_upload(*, database: Database, trial_id: int, filename: str, data: bytes, actor: str,
                  limits: UnpackLimits | None = None) -> BagImport:
    """Attach an uploaded zip / ``.mcap`` / ``.db3`` to the trial: 404 for an unknown trial,
    413 for a zip over ``limits``, 422 for a bag that does not pass :func:`read_bag`, 409 if
    attached already; the bag is read before the write lock is taken."""
    with database.read() as s:
        get_trial(session=s, trial_id=trial_id)
    name = Path(filename).name or "upload"
    with tempfile.TemporaryDirectory() as tmp:
        bag = read_bag(unpack(filename, data, Path(tmp), limits), name=name)
    with database.write() as s:
        run = import_bag(session=s, trial_id=trial_id, bag=bag, name=name,
                         digest=hashlib.sha256(data).hexdigest(), actor=actor)
    return BagImport(run=run, warnings=bag.warnings)
