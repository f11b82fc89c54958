"""A run's log as a ROS 2 bag (:func:`write_run_bag`), MCAP by default or sqlite3.

Metadata as ``rosbags`` writes it (bag format version 8; ``custom_data`` names the
distribution), message definitions from the ROS 2 Humble or Jazzy type store (``distro``).
Topics: ``/odom``, ``/cmd_vel`` (samples with a command), ``/scan`` (only when recorded),
``/groups``, ``/events`` (see :mod:`studyapp.bags`). Every message is written in log-time
order (time, then the topic order above), events sorted by their run time.
"""

from __future__ import annotations

import datetime as dt
import io
import json
import tempfile
import zipfile
from pathlib import Path
from typing import Literal

import numpy as np
import pandas as pd
from rosbags.rosbag2 import StoragePlugin, Writer
from sqlmodel import Session

from studyapp.bags.messages import DEFAULT_DISTRO, STORES, TOPICS, Distro, Msgs
from studyapp.errors import Invalid
from studyapp.services import telemetry
from studyapp.services.robot import get_run

Storage = Literal["mcap", "sqlite3"]
PLUGINS: dict[str, StoragePlugin] = {"mcap": StoragePlugin.MCAP,
                                     "sqlite3": StoragePlugin.SQLITE3}
_ORDER = {topic: i for i, topic in enumerate(TOPICS)}
_EPOCH = dt.datetime(1970, 1, 1, tzinfo=dt.UTC)


def epoch_ns(t: dt.datetime) -> int:
    """An aware datetime as integer nanoseconds since the epoch (exact to the microsecond,
    unlike ``timestamp() * 1e9``)."""
    return (t - _EPOCH) // dt.timedelta(microseconds=1) * 1000


def yaw_rate(t_s: np.ndarray, heading_rad: np.ndarray) -> np.ndarray:
    """The heading's rate (rad/s) at each sample: central differences of the unwrapped
    heading over ``t_s`` (one-sided at the ends); 0 for a single sample or a zero time step.

    Shapes: ``t_s`` and ``heading_rad`` (N,) -> (N,).
    """
    if len(t_s) < 2:
        return np.zeros(len(t_s))
    h = np.unwrap(heading_rad.astype(float))
    t = t_s.astype(float)
    out = np.zeros(len(t))
    dt = np.diff(t)
    dh = np.diff(h)
    with np.errstate(divide="ignore", invalid="ignore"):
        fwd = np.where(dt > 0, dh / dt, 0.0)
        mid = np.where(t[2:] > t[:-2], (h[2:] - h[:-2]) / (t[2:] - t[:-2]), 0.0)
    out[0], out[-1] = fwd[0], fwd[-1]
    out[1:-1] = mid
    return out


def write_run_bag(*, session: Session, run_pk: int, path: Path, storage: Storage = "mcap",
                  distro: Distro = DEFAULT_DISTRO) -> Path:
    """Write the run's log as a ROS 2 bag folder at ``path`` (must not exist)."""
    if storage not in PLUGINS:
        raise Invalid("expected mcap or sqlite3", field="storage")
    if distro not in STORES:
        raise Invalid(f"expected one of {', '.join(STORES)}", field="distro")
    run = get_run(session=session, run_pk=run_pk)
    df = telemetry.samples_frame(session=session, run_pk=run_pk)
    events = telemetry.run_events(session=session, run_pk=run_pk)
    t0 = epoch_ns(run.started_at)
    m = Msgs(distro)
    out: list[tuple[int, int, int, str, bytes]] = []  # (t_ns, topic order, n, topic, bytes)

    def put(t_ns: int, topic: str, data: bytes) -> None:
        out.append((t_ns, _ORDER[topic], len(out), topic, data))

    omega = yaw_rate(df["t_s"].to_numpy(dtype=float), df["heading_rad"].to_numpy(dtype=float))
    for r, w in zip(df.itertuples(index=False), omega, strict=True):
        t_ns = t0 + round(r.t_s * 1e9)
        put(t_ns, "/odom", m.serialize(m.odometry(t_ns, r, float(w)), "/odom"))
        if not (pd.isna(r.cmd_a) or pd.isna(r.cmd_b)):
            put(t_ns, "/cmd_vel", m.serialize(m.cmd(r), "/cmd_vel"))
        if r.scan is not None:
            put(t_ns, "/scan", m.serialize(m.scan(t_ns, r, r.scan), "/scan"))
        put(t_ns, "/groups", m.serialize(m.markers(t_ns, r.groups), "/groups"))
    for e in sorted(events, key=lambda e: (e.t_s, e.id or 0)):
        text = json.dumps({"kind": e.kind, "detail": e.detail, "t_s": e.t_s})
        put(t0 + round(e.t_s * 1e9), "/events", m.serialize(m.string(text), "/events"))
    out.sort()
    present = {topic for *_, topic, _ in out} | {"/odom", "/groups", "/events"}
    with Writer(path, version=8, storage_plugin=PLUGINS[storage]) as writer:
        writer.set_custom_data("crowdnav.ros_distro", distro)
        conns = {topic: writer.add_connection(topic, typ, typestore=m.ts)
                 for topic, typ in TOPICS.items() if topic in present}
        for t_ns, _o, _n, topic, data in out:
            writer.write(conns[topic], t_ns, data)
    return path


def zip_folder(folder: Path) -> bytes:
    """A bag folder as zip bytes (``<folder name>/metadata.yaml``, ``<folder name>/...``)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as z:
        for f in sorted(folder.iterdir()):
            z.write(f, f"{folder.name}/{f.name}")
    return buf.getvalue()


def export_run_zip(*, session: Session, run_pk: int, storage: Storage = "mcap",
                   distro: Distro = DEFAULT_DISTRO) -> bytes:
    """:func:`write_run_bag` into a temporary folder, returned zipped."""
    with tempfile.TemporaryDirectory() as tmp:
        folder = write_run_bag(session=session, run_pk=run_pk, path=Path(tmp) / f"run{run_pk}",
                               storage=storage, distro=distro)
        return zip_folder(folder)
