"""Telemetry from the planner agent: ingest batches, read a run's log back.

Ingest rules (docs/robot-link.md, "Telemetry"): a batch is stored in one transaction; each
(run, seq) exactly once; ``seq <= acked_seq`` is a repeat (acknowledged again, nothing
stored); ``seq == acked_seq + 1`` is stored and acknowledged; anything further is a gap
(:class:`SeqGap`, HTTP 409 with ``expected_seq``). The bearer token must be the robot token of
the study the run belongs to: a token of no study -> 401; a token of another study, or an
unknown run -> 404.

The hot path: the batch is parsed and checked in one pydantic pass (:class:`TelemetryBatchIn`,
no Python validator per sample), samples go in as one ``executemany`` of prepared SQL on the
session's connection (no ORM objects), group spaces, people and scan packed per sample
(:func:`pack_extra`); a batch with a terminal event also settles the run's outcome
(:func:`robot.finish_run`).
"""

from __future__ import annotations

import functools
import gc
import hmac
import json
import sqlite3
import struct
import sys
from array import array
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from itertools import chain
from typing import Any

import numpy as np
import pandas as pd
from sqlalchemy import Dialect, func, text
from sqlmodel import Session, col, select

from studyapp.codebook import Column
from studyapp.errors import Conflict, NotFound, Unauthorized
from studyapp.models import UTCDateTime, utcnow
from studyapp.models.robot import (
    TERMINAL_EVENTS,
    RobotEvent,
    RobotRun,
    RobotSample,
    SampleIn,
    TelemetryBatchIn,
)

_SAMPLES = RobotSample.__table__  # type: ignore[attr-defined]  # SQLModel sets it at class creation

#: the scalar columns of ``robot_sample``, in order (units in :class:`RobotSample`)
_SCALAR_COLUMNS: tuple[str, ...] = (
    "k", "t_s", "x_m", "y_m", "heading_rad", "vx_mps", "vy_mps", "cmd_a", "cmd_b", "cmd_kind",
    "step_ms",
)
#: what the ``extra`` blob holds, as :func:`samples_frame` columns
_EXTRA_COLUMNS: tuple[str, ...] = ("groups", "people", "scan", "people_truth")
#: the columns of :func:`samples_frame`, in order (units in :class:`RobotSample`)
SAMPLE_COLUMNS: tuple[str, ...] = _SCALAR_COLUMNS + _EXTRA_COLUMNS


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


# --------------------------------------------------------------------------- packing
_flat = chain.from_iterable
_SWAP = sys.byteorder != "little"  # the blob is little-endian; array writes native order
assert array("i").itemsize == 4 and array("f").itemsize == 4
_TRAILER = struct.Struct("<i")  # the ground-truth trailer's count


def pack_extra(groups: Sequence[Sequence[Sequence[float]]],
               people: Sequence[Sequence[float]] | None,
               scan: Sequence[Sequence[float]] | None,
               people_truth: Sequence[Sequence[float]] | None = None) -> bytes:
    """Groups (polygons of M_i [x, y] points), people (P rows [id, x, y, vx, vy]; None: none)
    and scan (S [x, y] points, or None: not recorded) as one blob: int32 header
    ``[n_groups, M_0, ..., M_{n-1}, P, S or -1]`` then the float32 values in that order
    (little-endian). Ground-truth people (T rows as people's; None: no ground truth) follow
    as a trailer, int32 ``T`` then their float32 values; without them the blob ends after the
    scan, as blobs stored before the trailer existed do (both read back by
    :func:`unpack_extra` / :func:`unpack_people_truth`). Lists or arrays; rows must have
    their widths (2, 5, 2, 5): the caller validated them (:class:`SampleIn` does)."""
    people = () if people is None else people
    header = array("i", [len(groups), *map(len, groups), len(people),
                         -1 if scan is None else len(scan)])
    values = array("f", _flat(_flat(groups)))
    values.extend(_flat(people))
    if scan is not None:
        values.extend(_flat(scan))
    if _SWAP:
        header.byteswap()
        values.byteswap()
    blob = header.tobytes() + values.tobytes()
    if people_truth is None:
        return blob
    truth = array("f", _flat(people_truth))
    if _SWAP:
        truth.byteswap()
    return blob + _TRAILER.pack(len(people_truth)) + truth.tobytes()


def _layout(blob: bytes) -> tuple[np.ndarray, int, int, int]:
    """(group lengths, P, S or -1, byte offset of the values) of a non-empty blob."""
    n = int(np.frombuffer(blob, "<i4", count=1)[0])
    head = np.frombuffer(blob, "<i4", count=n + 3)
    return head[1:n + 1], int(head[n + 1]), int(head[n + 2]), 4 * (n + 3)


def unpack_extra(blob: bytes) -> tuple[list[Any], list[Any], list[Any] | None]:
    """:func:`pack_extra` back as lists (groups, people, scan or None), values rounded to
    float32 precision (the ground-truth trailer: :func:`unpack_people_truth`)."""
    if not blob:
        return [], [], None
    lens, n_people, n_scan, offset = _layout(blob)
    n_vals = 2 * int(lens.sum()) + 5 * n_people + 2 * max(n_scan, 0)
    vals = np.frombuffer(blob, "<f4", count=n_vals, offset=offset).astype(np.float64)
    pos, groups = 0, []
    for m in lens:
        groups.append(np.round(vals[pos:pos + 2 * m], 6).reshape(-1, 2).tolist())
        pos += 2 * int(m)
    people = np.round(vals[pos:pos + 5 * n_people], 6).reshape(-1, 5).tolist()
    pos += 5 * n_people
    scan = None if n_scan < 0 else np.round(vals[pos:pos + 2 * n_scan], 6).reshape(-1, 2).tolist()
    return groups, people, scan


def unpack_people_truth(blob: bytes) -> list[Any] | None:
    """The ground-truth people of a :func:`pack_extra` blob (``[[id, x, y, vx, vy], ...]``),
    or None where it has none (no ground truth, or a blob stored before the trailer)."""
    if not blob:
        return None
    lens, n_people, n_scan, offset = _layout(blob)
    end = offset + 4 * (2 * int(lens.sum()) + 5 * n_people + 2 * max(n_scan, 0))
    if len(blob) <= end:
        return None
    n_truth = int(np.frombuffer(blob, "<i4", count=1, offset=end)[0])
    vals = np.frombuffer(blob, "<f4", count=5 * n_truth, offset=end + 4).astype(np.float64)
    return list(np.round(vals, 6).reshape(-1, 5).tolist())


# --------------------------------------------------------------------------- the hot path
# Plain SQL with named parameters, prepared once: on SQLite it runs straight on the session's
# sqlite3 connection (inside the session's transaction; SQLAlchemy's statement machinery cost
# more per batch than the inserts), on any other database through ``text()``.
_SQL_RUN = ("SELECT r.id AS id, r.acked_seq AS acked_seq, r.n_samples AS n_samples, "
            "s.token AS token FROM robot_run r "
            "LEFT JOIN robot_settings s ON s.study_key = r.study_key WHERE r.run_id = :run_id")
_SQL_TOKENS = "SELECT token FROM robot_settings"
_SAMPLE_FIELDS = ("run_pk", "k", "t_s", "x_m", "y_m", "heading_rad", "vx_mps", "vy_mps",
                  "cmd_a", "cmd_b", "cmd_kind", "step_ms", "extra")
_SQL_SAMPLE = (f"INSERT INTO robot_sample ({', '.join(_SAMPLE_FIELDS)}) "
               f"VALUES ({', '.join(':' + f for f in _SAMPLE_FIELDS)})")
_SQL_EVENT = ("INSERT INTO robot_event (run_pk, t_s, kind, detail) "
              "VALUES (:run_pk, :t_s, :kind, :detail)")
_SQL_BATCH = ("INSERT INTO telemetry_batch (run_pk, seq, n_samples, n_events, received_at) "
              "VALUES (:run_pk, :seq, :n_samples, :n_events, :received_at)")
_SQL_ACK = ("UPDATE robot_run SET acked_seq = :seq, n_samples = n_samples + :n "
            "WHERE id = :run_pk")


class _Statements:
    """The session's connection for the hot path's SQL: its sqlite3 connection on SQLite (the
    session's transaction begun), ``text()`` through the session elsewhere."""

    def __init__(self, session: Session) -> None:
        conn = session.connection()
        self.session, self.dialect = session, conn.dialect
        raw = conn.connection.driver_connection if conn.dialect.name == "sqlite" else None
        assert raw is None or isinstance(raw, sqlite3.Connection)
        self.raw: sqlite3.Connection | None = raw

    def fetch(self, sql: str, params: Mapping[str, object]) -> list[Mapping[str, Any]]:
        if self.raw is None:
            return [dict(r) for r in self.session.execute(text(sql), params).mappings()]
        cur = self.raw.cursor()
        cur.row_factory = sqlite3.Row
        return list(cur.execute(sql, params))

    def write(self, sql: str, rows: list[dict[str, object]]) -> None:
        """One statement over ``rows`` (``executemany``)."""
        if self.raw is None:
            self.session.execute(text(sql), rows)
        elif len(rows) == 1:
            self.raw.execute(sql, rows[0])
        else:
            self.raw.executemany(sql, rows)


@functools.cache
def _time_binder(dialect: Dialect) -> Callable[[Any], Any]:
    """How this dialect stores a :class:`UTCDateTime` (the ORM's own conversion)."""
    proc = UTCDateTime().bind_processor(dialect)
    assert proc is not None  # a TypeDecorator always has one (its process_bind_param)
    return proc


def sample_row(run_pk: int, s: SampleIn) -> dict[str, object]:
    """The ``robot_sample`` row of one validated sample (:data:`_SQL_SAMPLE` parameters)."""
    return {"run_pk": run_pk, "k": s.k, "t_s": s.t_s, "x_m": s.pose[0], "y_m": s.pose[1],
            "heading_rad": s.pose[2], "vx_mps": s.vel[0], "vy_mps": s.vel[1],
            "cmd_a": s.cmd[0] if s.cmd else None, "cmd_b": s.cmd[1] if s.cmd else None,
            "cmd_kind": s.cmd_kind, "step_ms": s.step_ms,
            "extra": pack_extra(s.groups, s.people, s.scan, s.people_truth)}


def _token_ok(given: str | None, stored: str | None) -> bool:
    if not given or stored is None:
        return False
    return hmac.compare_digest(given.encode(), stored.encode())


def _known_token(sql: _Statements, token: str | None) -> bool:
    return bool(token) and any(_token_ok(token, r["token"]) for r in sql.fetch(_SQL_TOKENS, {}))


def check_token(*, session: Session, token: str | None) -> None:
    """Raise :class:`Unauthorized` unless ``token`` is a study's robot token: the telemetry
    route asks this before it reads the body, so a wrong token costs no parsing (a 7.8 MB
    batch is ~0.9 s of the event loop). :func:`ingest_batch` still checks the run's own."""
    if not _known_token(_Statements(session), token):
        raise Unauthorized("wrong or missing robot token")


def parse_batch(body: bytes) -> TelemetryBatchIn:
    """``body`` (JSON) as a checked batch; pydantic's ``ValidationError`` if it is not one.

    The cyclic garbage collector is paused while pydantic builds the batch: a 200-sample
    batch is ~40,000 new lists and tuples, which set off collections that walk the whole
    app's heap (measured 75 -> 45 us of CPU per sample, parse + store, in the app's
    process). The objects hold no reference cycles, and collection resumes right after."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        return TelemetryBatchIn.model_validate_json(body)
    finally:
        if was_enabled:
            gc.enable()


def ingest_batch(*, session: Session, token: str | None, batch: TelemetryBatchIn) -> IngestResult:
    """Store ``batch`` once (one commit), see the module doc; raises :class:`Unauthorized`,
    :class:`NotFound` or :class:`SeqGap`. Call in a write session."""
    sql = _Statements(session)
    found = sql.fetch(_SQL_RUN, {"run_id": batch.run_id})
    row = found[0] if found else None
    if row is None or not _token_ok(token, row["token"]):
        if not _known_token(sql, token):
            raise Unauthorized("wrong or missing robot token")
        raise NotFound(f"run {batch.run_id} not found for this robot")
    run_pk, acked = int(row["id"]), int(row["acked_seq"])
    if batch.seq <= acked:
        return IngestResult(run_pk=run_pk, acked_seq=acked, stored=False)
    if batch.seq > acked + 1:
        raise SeqGap(f"batch {batch.seq} of run {batch.run_id} arrived before {acked + 1}",
                     expected_seq=acked + 1)
    if batch.samples:
        sql.write(_SQL_SAMPLE, [sample_row(run_pk, s) for s in batch.samples])
    if batch.events:
        sql.write(_SQL_EVENT, [{"run_pk": run_pk, "t_s": e.t_s, "kind": e.kind,
                                "detail": e.detail} for e in batch.events])
    received = _time_binder(sql.dialect)(utcnow())
    sql.write(_SQL_BATCH, [{"run_pk": run_pk, "seq": batch.seq, "n_samples": len(batch.samples),
                            "n_events": len(batch.events), "received_at": received}])
    sql.write(_SQL_ACK, [{"seq": batch.seq, "n": len(batch.samples), "run_pk": run_pk}])
    terminal = next((e for e in reversed(batch.events) if e.kind in TERMINAL_EVENTS), None)
    result = IngestResult(run_pk=run_pk, acked_seq=batch.seq, stored=True,
                          terminal=terminal.kind if terminal else None,
                          terminal_detail=terminal.detail if terminal else "")
    if terminal is None:
        session.commit()
    # else: the caller settles the outcome (robot.finish_run), whose commit stores it all
    return result


# --------------------------------------------------------------------------- reading the log
def _decode(extras: Iterable[bytes]) -> tuple[list[Any], list[Any], list[Any], list[Any]]:
    g: list[Any] = []
    p: list[Any] = []
    sc: list[Any] = []
    tr: list[Any] = []
    for raw in extras:
        groups, people, scan = unpack_extra(raw)
        g.append(groups)
        p.append(people)
        sc.append(scan)
        tr.append(unpack_people_truth(raw))
    return g, p, sc, tr


def samples_frame(*, session: Session, run_pk: int, after_id: int = 0,
                  limit: int | None = None) -> pd.DataFrame:
    """The run's samples in step order, columns :data:`SAMPLE_COLUMNS` (+ ``id``);
    ``groups``/``people``/``scan``/``people_truth`` are Python lists (``scan`` None when not
    recorded, ``people_truth`` None without ground truth)."""
    q = (select(_SAMPLES).where(_SAMPLES.c.run_pk == run_pk, _SAMPLES.c.id > after_id)
         .order_by(_SAMPLES.c.k, _SAMPLES.c.id))
    if limit is not None:
        q = q.limit(limit)
    rows = session.execute(q).mappings().all()
    df = pd.DataFrame([dict(r) for r in rows],
                      columns=["id", "run_pk", *_SCALAR_COLUMNS, "extra"])
    g, p, s, tr = _decode(df["extra"])
    df["groups"], df["people"], df["scan"], df["people_truth"] = g, p, s, tr
    return df.drop(columns=["extra", "run_pk"])


def run_events(*, session: Session, run_pk: int) -> list[RobotEvent]:
    """The run's events in time order."""
    return list(session.exec(select(RobotEvent).where(col(RobotEvent.run_pk) == run_pk)
                        .order_by(col(RobotEvent.t_s), col(RobotEvent.id))))


def sample_count(*, session: Session, run_pk: int) -> int:
    return int(session.execute(select(func.count()).select_from(_SAMPLES)
                          .where(_SAMPLES.c.run_pk == run_pk)).scalar_one())


def store_samples(*, session: Session, run_pk: int, samples: list[SampleIn]) -> None:
    """Insert samples (no commit): the bag import's path into the same table."""
    if samples:
        _Statements(session).write(_SQL_SAMPLE, [sample_row(run_pk, s) for s in samples])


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
        Column("cmd_a", "float", "command: v (unicycle) or vx (holonomic); empty when none "
               "was recorded (an imported bag without /cmd_vel)", unit="m/s", nullable=True),
        Column("cmd_b", "float", "command: omega (unicycle, rad/s) or vy (holonomic, m/s); "
               "empty as cmd_a", nullable=True),
        Column("cmd_kind", "str", "command type", allowed="unicycle, holonomic"),
        Column("step_ms", "float", "planner step time", unit="ms", nullable=True),
        Column("groups", "str", "group spaces: JSON [[[x, y], ...], ...] polygons", unit="m"),
        Column("people", "str", "tracked people, as the planner got them (scan-cluster "
               "centroids unless told otherwise): JSON [[id, x, y, vx, vy], ...]",
               unit="m, m/s"),
        Column("scan", "str", "downsampled scan points: JSON [[x, y], ...]", unit="m",
               nullable=True),
        Column("people_truth", "str", "ground-truth people (simulator only; empty on a robot "
               "or a bag): JSON [[id, x, y, vx, vy], ...]", unit="m, m/s", nullable=True),
    ),
    "robot_events": (
        Column("trial_id", "int", "trial id"),
        Column("run_id", "str", "run id"),
        Column("attempt", "int", "attempt at the trial"),
        Column("t_s", "float", "time since the run's start", unit="s"),
        Column("kind", "str", "event", allowed="start, goal, collision, timeout, stop, estop, "
               "link_lost, paused, resumed, error, left_field, stuck, interrupted, warning"),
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
                        .order_by(col(RobotRun.trial_id), col(RobotRun.attempt))))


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
            truth = unpack_people_truth(r["extra"])
            samples.append({**meta, **{k: r[k] for k in _SCALAR_COLUMNS},
                            "groups": _dumps(groups), "people": _dumps(people),
                            "scan": None if scan is None else _dumps(scan),
                            "people_truth": None if truth is None else _dumps(truth)})
        for e in run_events(session=session, run_pk=run.id or 0):
            events.append({**meta, "t_s": e.t_s, "kind": e.kind, "detail": e.detail})
    return _coerce_log(pd.DataFrame(samples), "robot_samples"), \
        _coerce_log(pd.DataFrame(events), "robot_events")
