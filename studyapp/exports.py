"""Exports: the ratings and trials tables (CSV and Parquet), their codebook, a study bundle.

Tables are long (one row per rating / per trial) and cover every version of a study.
Participants appear only as their pseudonymous ``participant_code``. Column types come from
:data:`CODEBOOK` (``int`` -> pandas ``Int64``, ``str`` -> ``string``, ``datetime`` ->
``datetime64[us, UTC]``), applied both when a frame is built and when a file is read back with
:func:`read_table`, so DB -> CSV/Parquet -> DataFrame round-trips exactly. In CSV a missing
value is an empty field; times are ISO-8601 UTC.
"""

from __future__ import annotations

import io
import json
import zipfile
from dataclasses import asdict
from pathlib import Path
from typing import Literal

import pandas as pd
from sqlalchemy import func
from sqlmodel import Session, col, select

from studyapp.codebook import FORMATS, Column, Format
from studyapp.models import (
    SCALE_MAX,
    SCALE_MIN,
    AuditLog,
    Block,
    GroupMember,
    Participant,
    Rating,
    SessionStatus,
    Study,
    StudySession,
    Trial,
    TrialAttempt,
    TrialOutcome,
    TrialStatus,
)
from studyapp.models import SessionGroup as GroupRow
from studyapp.services.audit import list_entries, verify_chain
from studyapp.services.studies import get_study

TableName = Literal["ratings", "trials", "attempts", "participants"]
TABLES: tuple[TableName, ...] = ("ratings", "trials", "attempts", "participants")


_SESSION_COLS = (
    Column("study_key", "str", "stable id shared by all versions of the study"),
    Column("study_version", "int", "protocol version the session ran under", allowed=">= 1"),
    Column("session_id", "int", "session id"),
    Column("session_date", "str", "date of the session (local)", unit="YYYY-MM-DD"),
    Column("cb_row", "int", "counterbalancing row index of the session", allowed=">= 0"),
    Column("session_status", "str", "session status",
           allowed=", ".join(s.value for s in SessionStatus)),
    Column("block_order", "int", "0-based position of the block in the session"),
    Column("scenario", "str", "scenario of the block (e.g. cross, flow)"),
    Column("condition", "str", "planner of the block (e.g. edge-mpc, crowdattn-rl)"),
    Column("condition_code", "str", "blind code the participants saw", allowed="A, B, ..."),
)
_BLOCK_FLAG = Column("block_trials_completed", "int",
                     "1 if every trial of the block completed; 0 flags a block with an aborted, "
                     "interrupted or unmarked trial", allowed="0, 1")

CODEBOOK: dict[TableName, tuple[Column, ...]] = {
    "ratings": (
        Column("rating_id", "int", "rating id"),
        *_SESSION_COLS,
        Column("block_id", "int", "block id"),
        Column("participant_code", "str", "pseudonymous participant code", allowed="P-XXXXX"),
        Column("group_label", "str", "the participant's group in the session", allowed="A, B, C"),
        Column("item", "str", "rating item key (see protocol rating_items)"),
        Column("value", "int", "rating", unit="Likert points",
               allowed=f"{SCALE_MIN}..{SCALE_MAX}"),
        Column("submitted_at", "datetime", "when the rating was stored", unit="UTC"),
        Column("utc_offset_min", "int", "local UTC offset when stored", unit="minutes"),
        Column("participant_withdrawn", "int", "1 if the participant withdrew (kept data)",
               allowed="0, 1"),
        Column("client_submission_id", "str", "idempotency key sent by the rating form"),
        _BLOCK_FLAG,
    ),
    "trials": (
        Column("trial_id", "int", "trial id"),
        *_SESSION_COLS,
        Column("block_id", "int", "block id"),
        Column("seq", "int", "0-based position of the trial in the session"),
        Column("repetition", "int", "0-based trial number within the block"),
        Column("start_positions", "str",
               "starting position index per group (A, B, ...), comma-separated",
               allowed="a permutation of 0..n_groups-1"),
        Column("status", "str", "trial status", allowed=", ".join(s.value for s in TrialStatus)),
        Column("outcome", "str", "trial outcome", nullable=True,
               allowed=", ".join(o.value for o in TrialOutcome)),
        Column("started_at", "datetime", "when the trial started", unit="UTC", nullable=True),
        Column("ended_at", "datetime", "when the trial ended", unit="UTC", nullable=True),
        Column("utc_offset_min", "int", "local UTC offset at the last status change",
               unit="minutes"),
        Column("notes", "str", "experimenter notes"),
        Column("attempts", "int", "how many times the trial was started (re-runs included)",
               allowed=">= 0"),
        _BLOCK_FLAG,
    ),
    "attempts": (
        Column("trial_id", "int", "trial id"),
        Column("session_id", "int", "session id"),
        Column("attempt", "int", "1, 2, ... per trial; every attempt is kept", allowed=">= 1"),
        Column("status", "str", "how the attempt ended (running while it runs)",
               allowed=", ".join(s.value for s in TrialStatus)),
        Column("outcome", "str", "outcome of the attempt", nullable=True,
               allowed=", ".join(o.value for o in TrialOutcome)),
        Column("started_at", "datetime", "Start of the attempt (empty: recorded afterwards)",
               unit="UTC", nullable=True),
        Column("ended_at", "datetime", "End of the attempt", unit="UTC", nullable=True),
        Column("notes", "str", "experimenter notes on the attempt"),
    ),
    "participants": (
        Column("participant_code", "str", "pseudonymous participant code", allowed="P-XXXXX"),
        Column("study_key", "str", "stable id shared by all versions of the study"),
        Column("consent_version", "str", "version of the consent text agreed to"),
        Column("consented_at", "datetime", "when consent was recorded", unit="UTC"),
        Column("withdrawn_at", "datetime", "when the participant withdrew", unit="UTC",
               nullable=True),
        Column("data_deleted", "int", "1 if the data were deleted at withdrawal",
               allowed="0, 1"),
        Column("session_id", "int", "the participant's session", nullable=True),
        Column("group_label", "str", "the participant's group in the session",
               allowed="A, B, C"),
        Column("demographics", "str", "answers to the study's demographic items (protocol "
               "demographics), a JSON object key -> answer; unanswered keys are absent"),
    ),
}

_DTYPES = {"int": "Int64", "str": "string", "datetime": "datetime64[us, UTC]",
           "float": "Float64"}


def coerce(df: pd.DataFrame, table: TableName) -> pd.DataFrame:
    """``df`` with exactly the codebook's columns, in order, with the codebook's dtypes."""
    out = pd.DataFrame(index=range(len(df)))
    for c in CODEBOOK[table]:
        s = df[c.name].reset_index(drop=True) if c.name in df else pd.Series([None] * len(df))
        if c.type == "datetime":
            out[c.name] = pd.to_datetime(s, utc=True, format="ISO8601").astype(_DTYPES["datetime"])
        elif c.type == "str":
            s = s.astype("object").where(s.notna(), None)
            s = s.where(s != "", None) if c.nullable else s.fillna("")
            out[c.name] = s.astype("string")
        else:
            out[c.name] = pd.to_numeric(s).astype("Int64")
    return out


def _session_meta(
    session: Session, study_id: int
) -> tuple[list[int], dict[int, dict[str, object]]]:
    study = get_study(session=session, study_id=study_id)
    versions = {s.id: s for s in session.exec(select(Study).where(Study.key == study.key))}
    meta: dict[int, dict[str, object]] = {}
    for s in session.exec(select(StudySession).where(col(StudySession.study_id).in_(list(versions)))
                     .order_by(col(StudySession.id))):
        meta[s.id or 0] = {
            "study_key": study.key,
            "study_version": versions[s.study_id].version,
            "session_id": s.id,
            "session_date": s.session_date.isoformat(),
            "cb_row": s.cb_row,
            "session_status": s.status.value,
        }
    return [v for v in versions if v is not None], meta


def _block_cols(meta: dict[str, object], b: Block) -> dict[str, object]:
    return {**meta, "block_id": b.id, "block_order": b.order, "scenario": b.scenario,
            "condition": b.condition, "condition_code": b.code}


def ratings_frame(*, session: Session, study_id: int) -> pd.DataFrame:
    """One row per rating of the study (every version), in rating id order."""
    _ids, meta = _session_meta(session, study_id)
    flags = _block_flags(session, list(meta))
    labels = {
        (m.session_id, m.participant_id): g.label
        for m, g in session.exec(select(GroupMember, GroupRow).join(
            GroupRow, col(GroupRow.id) == col(GroupMember.group_id))
            .where(col(GroupMember.session_id).in_(list(meta))))
    }
    rows = []
    for r, b, p in session.exec(
        select(Rating, Block, Participant)
        .join(Block, col(Block.id) == col(Rating.block_id))
        .join(Participant, col(Participant.id) == col(Rating.participant_id))
        .where(col(Block.session_id).in_(list(meta)))
        .order_by(col(Rating.id))
    ):
        rows.append({
            "rating_id": r.id, **_block_cols(meta[b.session_id], b),
            "participant_code": p.code, "group_label": labels.get((b.session_id, p.id or 0), ""),
            "item": r.item, "value": r.value, "submitted_at": r.submitted_at,
            "utc_offset_min": r.utc_offset_min,
            "participant_withdrawn": int(p.withdrawn_at is not None),
            "client_submission_id": r.client_submission_id,
            "block_trials_completed": flags.get(b.id or 0, 0),
        })
    return coerce(pd.DataFrame(rows, columns=[c.name for c in CODEBOOK["ratings"]]), "ratings")


def trials_frame(*, session: Session, study_id: int) -> pd.DataFrame:
    """One row per trial of the study (every version), by session then seq."""
    _ids, meta = _session_meta(session, study_id)
    flags = _block_flags(session, list(meta))
    n_attempts = dict(session.exec(
        select(TrialAttempt.trial_id, func.count()).where(
            col(TrialAttempt.session_id).in_(list(meta))).group_by(col(TrialAttempt.trial_id))
    ).all())
    rows = []
    for t, b in session.exec(
        select(Trial, Block).join(Block, col(Block.id) == col(Trial.block_id))
        .where(col(Trial.session_id).in_(list(meta)))
        .order_by(col(Trial.session_id), col(Trial.seq))
    ):
        rows.append({
            "trial_id": t.id, **_block_cols(meta[b.session_id], b), "seq": t.seq,
            "repetition": t.repetition,
            "start_positions": ",".join(str(int(p)) for p in t.start_positions),
            "status": t.status.value, "outcome": t.outcome.value if t.outcome else None,
            "started_at": t.started_at, "ended_at": t.ended_at,
            "utc_offset_min": t.utc_offset_min, "notes": t.notes,
            "attempts": n_attempts.get(t.id or 0, 0),
            "block_trials_completed": flags.get(b.id or 0, 0),
        })
    return coerce(pd.DataFrame(rows, columns=[c.name for c in CODEBOOK["trials"]]), "trials")


def _block_flags(session: Session, session_ids: list[int]) -> dict[int, int]:
    """Block id -> 1 if every trial of the block completed, else 0."""
    flags: dict[int, int] = {}
    for block_id, status in session.exec(select(Trial.block_id, Trial.status).where(
            col(Trial.session_id).in_(session_ids))):
        ok = int(status is TrialStatus.completed)
        flags[block_id] = min(flags.get(block_id, 1), ok)
    return flags


def attempts_frame(*, session: Session, study_id: int) -> pd.DataFrame:
    """One row per attempt at a trial of the study (every version), by trial then attempt."""
    from studyapp.services.attempts import list_attempts

    _ids, meta = _session_meta(session, study_id)
    trial_ids = [t for t in session.exec(select(Trial.id).where(
        col(Trial.session_id).in_(list(meta)))) if t is not None]
    rows = [{"trial_id": a.trial_id, "session_id": a.session_id, "attempt": a.attempt,
             "status": a.status.value, "outcome": a.outcome.value if a.outcome else None,
             "started_at": a.started_at, "ended_at": a.ended_at, "notes": a.notes}
            for a in list_attempts(session=session, trial_ids=trial_ids)]
    return coerce(pd.DataFrame(rows, columns=[c.name for c in CODEBOOK["attempts"]]),
                  "attempts")


def participants_frame(*, session: Session, study_id: int) -> pd.DataFrame:
    """One row per participant of the study (every version), by id: consent, withdrawal,
    session and group, demographics."""
    ids, meta = _session_meta(session, study_id)
    study = get_study(session=session, study_id=study_id)
    where = {}
    for m, g in session.exec(select(GroupMember, GroupRow).join(
            GroupRow, col(GroupRow.id) == col(GroupMember.group_id))
            .where(col(GroupMember.session_id).in_(list(meta))).order_by(col(GroupRow.id))):
        where[m.participant_id] = (m.session_id, g.label)
    rows = []
    for p in session.exec(select(Participant).where(col(Participant.study_id).in_(ids))
                          .order_by(col(Participant.id))):
        sid, label = where.get(p.id or 0, (None, ""))
        rows.append({"participant_code": p.code, "study_key": study.key,
                     "consent_version": p.consent_version, "consented_at": p.consented_at,
                     "withdrawn_at": p.withdrawn_at, "data_deleted": int(p.data_deleted),
                     "session_id": sid, "group_label": label,
                     "demographics": json.dumps(p.demographics, sort_keys=True)})
    return coerce(pd.DataFrame(rows, columns=[c.name for c in CODEBOOK["participants"]]),
                  "participants")


def table_frame(*, session: Session, study_id: int, table: TableName) -> pd.DataFrame:
    build = {"ratings": ratings_frame, "trials": trials_frame, "attempts": attempts_frame,
             "participants": participants_frame}[table]
    return build(session=session, study_id=study_id)


#: a text cell starting with one of these is a formula to a spreadsheet (or, after a quote,
#: pasted as one): CSV exports write it behind an apostrophe
FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r")
FORMULA_NOTE = ("CSV text cells that begin with = + - @, a tab, a carriage return or an apostrophe "
                "are written with one leading apostrophe (') so that spreadsheets do not run them "
                "as formulas; drop that one apostrophe from a text cell that begins with one to "
                "get the value (read_table does); Parquet holds the values as they are.")


def formula_safe(value: object) -> object:
    """``value`` with a leading ``'`` when it is text starting like a formula (or with ``'``,
    so that reading back is unambiguous)."""
    if isinstance(value, str) and value.startswith((*FORMULA_STARTS, "'")):
        return "'" + value
    return value


def _formula_unsafe(value: object) -> object:
    """The inverse of :func:`formula_safe` on a CSV cell read back."""
    if isinstance(value, str) and value.startswith("'"):
        return value[1:]
    return value


def csv_text(df: pd.DataFrame) -> str:
    """The frame as CSV text: ISO-8601 times, empty = missing, formula-safe text cells."""
    out = df.copy()
    for name in out.columns:
        if isinstance(out[name].dtype, pd.DatetimeTZDtype):
            out[name] = out[name].map(lambda v: v.isoformat() if pd.notna(v) else None)
        elif out[name].dtype == object or isinstance(out[name].dtype, pd.StringDtype):
            out[name] = out[name].map(formula_safe)
    return str(out.to_csv(index=False, na_rep=""))


def to_bytes(df: pd.DataFrame, fmt: Format) -> bytes:
    """The frame as CSV (UTF-8, see :func:`csv_text`) or Parquet bytes."""
    buf = io.BytesIO()
    if fmt == "csv":
        buf.write(csv_text(df).encode("utf-8"))
    else:
        df.to_parquet(buf, index=False, engine="pyarrow")
    return buf.getvalue()


def read_table(source: str | Path | bytes, *, table: TableName, fmt: Format) -> pd.DataFrame:
    """Read an exported file (path or bytes) back with the codebook dtypes."""
    data = io.BytesIO(source) if isinstance(source, bytes) else source
    if fmt == "csv":
        df = pd.read_csv(data, dtype=str, keep_default_na=False)
        df = df.replace({"": None}) if not df.empty else df
        df = df.map(_formula_unsafe) if not df.empty else df
        for c in CODEBOOK[table]:
            if c.type == "str" and not c.nullable and c.name in df:
                df[c.name] = df[c.name].fillna("")
    else:
        df = pd.read_parquet(data, engine="pyarrow")
    return coerce(df, table)


def _all_tables() -> dict[str, tuple[Column, ...]]:
    from studyapp.services.telemetry import LOG_CODEBOOK  # the robot trial logs

    tables: dict[str, tuple[Column, ...]] = {name: cols for name, cols in CODEBOOK.items()}
    return tables | LOG_CODEBOOK


def codebook_dict() -> dict[str, list[dict[str, object]]]:
    return {t: [{**asdict(c), "dtype": _DTYPES[c.type]} for c in cols]
            for t, cols in _all_tables().items()}


def codebook_markdown() -> str:
    lines = ["# Codebook", "", "Missing values: empty in CSV, null in Parquet. Times: UTC.", "",
             FORMULA_NOTE, "", AUDIT_NOTE, ""]
    for t, cols in _all_tables().items():
        lines += [f"## {t}", "", "| column | type | unit | allowed values | description |",
                  "|---|---|---|---|---|"]
        for c in cols:
            typ = c.type + (" (nullable)" if c.nullable else "")
            lines.append(f"| {c.name} | {typ} | {c.unit} | {c.allowed} | {c.description} |")
        lines.append("")
    return "\n".join(lines)


AUDIT_NOTE = ("audit_log.csv holds the audit rows attributed to this study (study_id is one of "
              "its versions' ids; rows about accounts and login sessions are not in it). They "
              "are a subset of the server's one global hash chain, so ids have gaps: each row "
              "carries its own hash (HMAC-SHA256 with the server's audit key over the row and "
              "its prev_hash) and the prev_hash of the row before it in the whole chain. To "
              "check the subset, run `crowdnav audit verify --head HEAD.json` on the server "
              "(with an exported head, `crowdnav audit head`) and compare: every exported row's "
              "id and hash must be in the verified log. study_id itself is not hashed. "
              "audit_verification.json is that check of the whole chain at export time.")


def audit_frame(*, session: Session, study_id: int) -> pd.DataFrame:
    """The audit rows attributed to the study (any of its versions), in id order."""
    study = get_study(session=session, study_id=study_id)
    versions = [v for v in session.exec(select(Study.id).where(Study.key == study.key))
                if v is not None]
    rows = [e.model_dump() for e in list_entries(session=session, study_ids=versions,
                                                 limit=None)]
    return pd.DataFrame(rows, columns=list(AuditLog.model_fields))


def study_bundle(*, session: Session, study_id: int) -> bytes:
    """A zip: ratings and trials (CSV + Parquet), robot_samples and robot_events (the trial
    logs, Parquet), codebook (JSON + Markdown), protocol.json
    (every version), audit_log.csv (the study's audit rows, :data:`AUDIT_NOTE`) and
    audit_verification.json (the whole chain's check)."""
    study = get_study(session=session, study_id=study_id)
    versions = list(session.exec(select(Study).where(Study.key == study.key)
                            .order_by(col(Study.version))))
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for table in TABLES:
            df = table_frame(session=session, study_id=study_id, table=table)
            for fmt in FORMATS:
                z.writestr(f"{table}.{fmt}", to_bytes(df, fmt))
        from studyapp.services.telemetry import log_frames

        trial_ids = [int(i) for i in trials_frame(session=session, study_id=study_id)["trial_id"]]
        for name, df in zip(("robot_samples", "robot_events"),
                            log_frames(session=session, trial_ids=trial_ids), strict=True):
            z.writestr(f"{name}.parquet", to_bytes(df, "parquet"))
        z.writestr("codebook.json", json.dumps(codebook_dict(), indent=2))
        z.writestr("codebook.md", codebook_markdown())
        z.writestr("protocol.json", json.dumps([
            {"study_id": v.id, "key": v.key, "version": v.version, "name": v.name,
             "description": v.description, "frozen_at":
             v.frozen_at.isoformat() if v.frozen_at else None, "protocol": v.protocol}
            for v in versions], indent=2))
        z.writestr("audit_log.csv", csv_text(audit_frame(session=session, study_id=study_id)))
        z.writestr("audit_verification.json",
                   verify_chain(session=session).model_dump_json(indent=2))
    return buf.getvalue()
