"""Telemetry from the planner agent: ingest batches, read a run's log back.

Ingest rules (docs/robot-link.md, "Telemetry"): a batch is stored in one transaction; each
(run, seq) exactly once; ``seq <= acked_seq`` is a repeat (acknowledged again, nothing
stored); ``seq == acked_seq + 1`` is stored and acknowledged; anything further is a gap
(:class:`SeqGap`, HTTP 409 with ``expected_seq``). The bearer token must be the robot token of
the study the run belongs to: a token of no study -> 401; a token of another study, or an
unknown run -> 404.

The hot path uses prebuilt Core statements and one ``executemany`` per batch (no ORM objects);
a batch with a terminal event also settles the run's outcome (:func:`robot.finish_run`).
"""

from __future__ import annotations

import hmac
import json
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
from sqlalchemy import func, insert, select, update
from sqlmodel import Session, col

from studyapp.errors import Conflict, NotFound, Unauthorized
from studyapp.exports import Column
from studyapp.models import utcnow
from studyapp.robot_models import (
    TERMINAL_EVENTS,
    RobotEvent,
    RobotRun,
    RobotSample,
    RobotSettings,
    SampleIn,
    TelemetryBatch,
    TelemetryBatchIn,
)

_SAMPLES = RobotSample.__table__  # type: ignore[attr-defined]
_EVENTS = RobotEvent.__table__  # type: ignore[attr-defined]
_BATCHES = TelemetryBatch.__table__  # type: ignore[attr-defined]
_RUNS = RobotRun.__table__  # type: ignore[attr-defined]
_SETTINGS = RobotSettings.__table__  # type: ignore[attr-defined]

_RUN_BY_ID = (
    select(_RUNS.c.id, _RUNS.c.acked_seq, _RUNS.c.n_samples, _SETTINGS.c.token)
    .select_from(_RUNS.outerjoin(_SETTINGS, _SETTINGS.c.study_key == _RUNS.c.study_key))
)
_INSERT_SAMPLES = insert(_SAMPLES)
_INSERT_EVENTS = insert(_EVENTS)
_INSERT_BATCH = insert(_BATCHES)

#: the columns of :func:`samples_frame`, in order (units in :class:`RobotSample`)
SAMPLE_COLUMNS: tuple[str, ...] = (
    "k", "t_s", "x_m", "y_m", "heading_rad", "vx_mps", "vy_mps", "cmd_a", "cmd_b", "cmd_kind",
    "step_ms", "groups", "people", "scan",
)


def _dumps(value: object) -> str:
    return json.dumps(value, separators=(",", ":"))


class SeqGap(Conflict):
    """A batch past ``acked_seq + 1``: HTTP 409; the agent resends from ``expected_seq``."""

    def __init__(self, message: str, *, expected_seq: int) -> None:
        super().__init__(message)
        self.expected_seq = expected_seq


@dataclass(frozen=True)
class IngestResult:
    """``acked_seq`` after the batch; ``stored`` False for a repeat; ``terminal`` the last
    terminal event kind in the batch, if any."""

    run_pk: int
    acked_seq: int
    stored: bool
    terminal: str | None = None
    terminal_detail: str = ""


def _token_ok(given: str | None, stored: str | None) -> bool:
    return bool(given) and stored is not None and hmac.compare_digest(
        given.encode(), stored.encode())


def _known_token(session: Session, token: str | None) -> bool:
    if not token:
        return False
    return any(_token_ok(token, t) for t in session.exec(select(_SETTINGS.c.token)).scalars())


def pack_extra(groups: list[np.ndarray], people: np.ndarray, scan: np.ndarray | None) -> bytes:
    """Groups (polygons (M_i, 2)), people (P, 5) and scan (S, 2) or None as one blob:
    int32 header ``[n_groups, M_0, ..., M_{n-1}, P, S or -1]`` then the float32 values in
    that order (little-endian)."""
    header = np.array([len(groups), *(len(g) for g in groups), len(people),
                       -1 if scan is None else len(scan)], dtype="<i4")
    parts = [header.tobytes(), *(np.asarray(g, "<f4").tobytes() for g in groups),
             np.asarray(people, "<f4").tobytes()]
    if scan is not None:
        parts.append(np.asarray(scan, "<f4").tobytes())
    return b"".join(parts)


def unpack_extra(blob: bytes) -> tuple[list[Any], list[Any], list[Any] | None]:
    """:func:`pack_extra` back as lists (groups, people, scan or None), values rounded to
    float32 precision."""
    if not blob:
        return [], [], None
    n = int(np.frombuffer(blob, "<i4", count=1)[0])
    head = np.frombuffer(blob, "<i4", count=n + 3)
    lens, n_people, n_scan = head[1:n + 1], int(head[n + 1]), int(head[n + 2])
    vals = np.frombuffer(blob, "<f4", offset=4 * (n + 3)).astype(np.float64)
    pos, groups = 0, []
    for m in lens:
        groups.append(np.round(vals[pos:pos + 2 * m], 6).reshape(-1, 2).tolist())
        pos += 2 * int(m)
    people = np.round(vals[pos:pos + 5 * n_people], 6).reshape(-1, 5).tolist()
    pos += 5 * n_people
    scan = None if n_scan < 0 else np.round(vals[pos:pos + 2 * n_scan], 6).reshape(-1, 2).tolist()
    return groups, people, scan


_SAMPLE_SQL = ("INSERT INTO robot_sample (run_pk, k, t_s, x_m, y_m, heading_rad, vx_mps, vy_mps, "
               "cmd_a, cmd_b, cmd_kind, step_ms, extra) VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?)")


def sample_tuple(run_pk: int, s: SampleIn) -> tuple[object, ...]:
    """The ``robot_sample`` row of one validated sample, in :data:`_SAMPLE_SQL` order."""
    return (run_pk, s.k, s.t_s, s.pose[0], s.pose[1], s.pose[2], s.vel[0], s.vel[1], s.cmd[0],
            s.cmd[1], s.cmd_kind, s.step_ms, pack_extra(s.groups, s.people, s.scan))


def _insert_samples(session: Session, run_pk: int, samples: list[SampleIn]) -> None:
    rows = [sample_tuple(run_pk, s) for s in samples]
    conn = session.connection()
    if conn.dialect.name == "sqlite":  # straight executemany on sqlite3: the hot path
        conn.connection.driver_connection.executemany(_SAMPLE_SQL, rows)  # type: ignore[union-attr]
        return
    names = ("run_pk", "k", "t_s", "x_m", "y_m", "heading_rad", "vx_mps", "vy_mps", "cmd_a",
             "cmd_b", "cmd_kind", "step_ms", "extra")
    session.execute(_INSERT_SAMPLES, [dict(zip(names, r, strict=True)) for r in rows])


def ingest_batch(*, session: Session, token: str | None, batch: TelemetryBatchIn) -> IngestResult:
    """Store ``batch`` once (one commit), see the module doc; raises :class:`Unauthorized`,
    :class:`NotFound` or :class:`SeqGap`. Call in a write session."""
    row = session.execute(_RUN_BY_ID.where(_RUNS.c.run_id == batch.run_id)).first()
    if row is None or not _token_ok(token, row.token):
        if not _known_token(session, token):
            raise Unauthorized("wrong or missing robot token")
        raise NotFound(f"run {batch.run_id} not found for this robot")
    run_pk, acked = int(row.id), int(row.acked_seq)
    if batch.seq <= acked:
        return IngestResult(run_pk=run_pk, acked_seq=acked, stored=False)
    if batch.seq > acked + 1:
        raise SeqGap(f"batch {batch.seq} of run {batch.run_id} arrived before {acked + 1}",
                     expected_seq=acked + 1)
    if batch.samples:
        _insert_samples(session, run_pk, batch.samples)
    if batch.events:
        session.execute(_INSERT_EVENTS, [{"run_pk": run_pk, "t_s": e.t_s, "kind": e.kind,
                                     "detail": e.detail} for e in batch.events])
    session.execute(_INSERT_BATCH, {"run_pk": run_pk, "seq": batch.seq,
                               "n_samples": len(batch.samples), "n_events": len(batch.events),
                               "received_at": utcnow()})
    session.execute(update(_RUNS).where(_RUNS.c.id == run_pk).values(
        acked_seq=batch.seq, n_samples=int(row.n_samples) + len(batch.samples)))
    terminal = next((e for e in reversed(batch.events) if e.kind in TERMINAL_EVENTS), None)
    result = IngestResult(run_pk=run_pk, acked_seq=batch.seq, stored=True,
                          terminal=terminal.kind if terminal else None,
                          terminal_detail=terminal.detail if terminal else "")
    if terminal is None:
        session.commit()
    # else: the caller settles the outcome (robot.finish_run), whose commit stores it all
    return result


# --------------------------------------------------------------------------- reading the log
def _decode(extras: Iterable[bytes]) -> tuple[list[Any], list[Any], list[Any]]:
    g: list[Any] = []
    p: list[Any] = []
    sc: list[Any] = []
    for raw in extras:
        groups, people, scan = unpack_extra(raw)
        g.append(groups)
        p.append(people)
        sc.append(scan)
    return g, p, sc


def samples_frame(*, session: Session, run_pk: int, after_id: int = 0,
                  limit: int | None = None) -> pd.DataFrame:
    """The run's samples in step order, columns :data:`SAMPLE_COLUMNS` (+ ``id``);
    ``groups``/``people``/``scan`` are Python lists (``scan`` None when not recorded)."""
    q = (select(_SAMPLES).where(_SAMPLES.c.run_pk == run_pk, _SAMPLES.c.id > after_id)
         .order_by(_SAMPLES.c.k, _SAMPLES.c.id))
    if limit is not None:
        q = q.limit(limit)
    rows = session.execute(q).mappings().all()
    df = pd.DataFrame([dict(r) for r in rows],
                      columns=["id", "run_pk", *SAMPLE_COLUMNS[:-3], "extra"])
    g, p, s = _decode(df["extra"])
    df["groups"], df["people"], df["scan"] = g, p, s
    return df.drop(columns=["extra", "run_pk"])


def run_events(*, session: Session, run_pk: int) -> list[RobotEvent]:
    """The run's events in time order."""
    return list(session.exec(select(RobotEvent).where(col(RobotEvent.run_pk) == run_pk)
                        .order_by(col(RobotEvent.t_s), col(RobotEvent.id))).scalars())


def sample_count(*, session: Session, run_pk: int) -> int:
    return int(session.execute(select(func.count()).select_from(_SAMPLES)
                          .where(_SAMPLES.c.run_pk == run_pk)).scalar_one())


def store_samples(*, session: Session, run_pk: int, samples: list[SampleIn]) -> None:
    """Insert samples (no commit): the bag import's path into the same table."""
    if samples:
        _insert_samples(session, run_pk, samples)


# --------------------------------------------------------------------------- log tables
#: the trial-log tables of the exports (one row per sample / per event), for the codebook
LOG_CODEBOOK: dict[str, tuple[Column, ...]] = {
    "robot_samples": (
        Column("trial_id", "int", "trial id (see the trials table)"),
        Column("run_id", "str", "run id given by the planner agent (or bag-... if imported)"),
        Column("attempt", "int", "attempt at the trial (1, 2, ...; every attempt is kept)"),
        Column("planner", "str", "planner the agent was asked to run"),
        Column("planner_stand_in", "str", "planner that actually ran, when a stand-in did",
               nullable=True),
        Column("k", "int", "control step index (10 Hz)"),
        Column("t_s", "float", "time since the run's start", unit="s"),
        Column("x_m", "float", "robot position x in the field frame", unit="m"),
        Column("y_m", "float", "robot position y in the field frame", unit="m"),
        Column("heading_rad", "float", "robot heading, counter-clockwise from +x", unit="rad"),
        Column("vx_mps", "float", "robot velocity x", unit="m/s"),
        Column("vy_mps", "float", "robot velocity y", unit="m/s"),
        Column("cmd_a", "float", "command: v (unicycle) or vx (holonomic)", unit="m/s"),
        Column("cmd_b", "float", "command: omega (unicycle, rad/s) or vy (holonomic, m/s)"),
        Column("cmd_kind", "str", "command type", allowed="unicycle, holonomic"),
        Column("step_ms", "float", "planner step time", unit="ms", nullable=True),
        Column("groups", "str", "group spaces: JSON [[[x, y], ...], ...] polygons", unit="m"),
        Column("people", "str", "tracked people: JSON [[id, x, y, vx, vy], ...]",
               unit="m, m/s"),
        Column("scan", "str", "downsampled scan points: JSON [[x, y], ...]", unit="m",
               nullable=True),
    ),
    "robot_events": (
        Column("trial_id", "int", "trial id"),
        Column("run_id", "str", "run id"),
        Column("attempt", "int", "attempt at the trial"),
        Column("t_s", "float", "time since the run's start", unit="s"),
        Column("kind", "str", "event", allowed="start, goal, collision, timeout, stop, estop, "
               "link_lost, resumed, error, interrupted"),
        Column("detail", "str", "free text from the agent"),
    ),
}
_LOG_DTYPES = {"int": "Int64", "str": "string", "float": "Float64"}


def _coerce_log(df: pd.DataFrame, table: str) -> pd.DataFrame:
    out = pd.DataFrame(index=range(len(df)))
    for c in LOG_CODEBOOK[table]:
        s = df[c.name].reset_index(drop=True) if c.name in df else pd.Series([None] * len(df))
        out[c.name] = s.astype("object").where(s.notna(), None).astype(_LOG_DTYPES[c.type])
    return out


def _runs_of(session: Session, trial_ids: list[int]) -> list[RobotRun]:
    return list(session.exec(select(RobotRun).where(col(RobotRun.trial_id).in_(trial_ids))
                        .order_by(col(RobotRun.trial_id), col(RobotRun.attempt))).scalars())


def log_frames(*, session: Session, trial_ids: list[int]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(samples, events) of every run of the trials, columns as :data:`LOG_CODEBOOK`;
    ``groups``/``people``/``scan`` as JSON text."""
    samples, events = [], []
    for run in _runs_of(session, trial_ids):
        meta = {"trial_id": run.trial_id, "run_id": run.run_id, "attempt": run.attempt,
                "planner": run.planner, "planner_stand_in": run.planner_stand_in}
        rows = session.execute(select(_SAMPLES).where(_SAMPLES.c.run_pk == run.id)
                          .order_by(_SAMPLES.c.k, _SAMPLES.c.id)).mappings().all()
        for r in rows:
            groups, people, scan = unpack_extra(r["extra"])
            samples.append({**meta, **{k: r[k] for k in SAMPLE_COLUMNS[:11]},
                            "groups": _dumps(groups), "people": _dumps(people),
                            "scan": None if scan is None else _dumps(scan)})
        for e in run_events(session=session, run_pk=run.id or 0):
            events.append({**meta, "t_s": e.t_s, "kind": e.kind, "detail": e.detail})
    return _coerce_log(pd.DataFrame(samples), "robot_samples"), \
        _coerce_log(pd.DataFrame(events), "robot_events")


def study_trial_ids(*, session: Session, study_id: int) -> list[int]:
    """Every trial of the study (all versions), for the study-wide log export."""
    from studyapp.exports import trials_frame

    return [int(i) for i in trials_frame(session=session, study_id=study_id)["trial_id"]]
