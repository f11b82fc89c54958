"""Audit log: append-only, hash-chained, keyed.

Each row's ``hash`` is ``HMAC-SHA256(key, canonical_json(row) + prev_hash)`` (hex), the key
being the server's audit key (:func:`studyapp.core.security.audit_key`: the ``audit_key``
setting, else ``audit.key`` in the data folder, generated on first start). ``canonical_json``
covers every column except ``hash`` (``id``, ``at`` as ISO-8601 UTC with microseconds,
``utc_offset_min``, ``actor``, ``entity``, ``entity_id``, ``field``, ``old``, ``new``,
``reason``, ``prev_hash``, ``keyed``) serialised with sorted keys and no spaces; the first
row's ``prev_hash`` is 64 zeros. Rows written before migration 0004 carry ``keyed = false``
and a plain ``sha256`` (their canonical JSON has no ``keyed``); they may only precede keyed
rows, and the first keyed row's HMAC pins them. Without the key nobody can write a row that
verifies, so editing, deleting or reordering any row breaks the chain at that row.

Values: a trial's ``outcome`` row holds the outcome itself; a rating's ``value`` row holds a
:func:`seal` of the value (an HMAC of entity, id and value, so the log keeps no personal data
that a withdrawal must delete), stored like every ``new`` through :func:`encode_value` (a JSON
string). :func:`verify_chain` checks every stored rating and trial
outcome against its latest audited value, and, given an exported :class:`AuditHead`, that the
chain still reaches that head (a deleted tail is detected).

:func:`append` does not commit: it joins the caller's transaction, so a change and its audit
rows are stored together or not at all.

Study attribution: :func:`append` stores in ``study_id`` the study the row is about (given by
the caller, else derived from the entity by :func:`studyapp.services.scope.study_of_entity`;
NULL for accounts and login sessions), so a study's export holds only its rows
(:func:`list_entries` with ``study_ids``). ``study_id`` is not part of the hashed payload
(migration 0006 back-filled it on rows already hashed); the chain stays one global chain, and
an exported subset is checked row by row against it: each row carries its ``hash`` and
``prev_hash``, and the full log (``crowdnav audit verify``, with an exported head) proves
every hash in it.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import hmac
import json
from collections.abc import Sequence
from typing import Any

from sqlalchemy import func, insert
from sqlmodel import Session, col, select

from studyapp.core.security import audit_key_for_url
from studyapp.models import (
    AuditHead,
    AuditLog,
    AuditVerification,
    Rating,
    Trial,
    local_utc_offset_min,
    utcnow,
)
from studyapp.services.scope import study_of_entity

GENESIS_HASH = "0" * 64
_LAST = select(AuditLog.id, AuditLog.hash).order_by(col(AuditLog.id).desc()).limit(1) \
    .with_for_update()
_INSERT = insert(AuditLog)


def encode_value(value: Any) -> str | None:
    """How old/new values are stored: None stays None, everything else canonical JSON."""
    if value is None:
        return None
    if hasattr(value, "value") and not isinstance(value, (int, float, str)):
        value = value.value  # Enum
    return json.dumps(value, sort_keys=True, separators=(",", ":"), default=str)


def _iso(at: dt.datetime) -> str:
    return at.astimezone(dt.UTC).isoformat(timespec="microseconds")


_HASHED = ("id", "at", "utc_offset_min", "actor", "entity", "entity_id", "field", "old", "new",
           "reason", "prev_hash")
AUDIT_KEY_INFO = "audit_key"  # Session.info entry holding the key (set by Database)


def session_key(session: Session) -> bytes:
    """The audit key of ``session`` (``session.info``, else resolved from its database URL)."""
    key = session.info.get(AUDIT_KEY_INFO)
    if not isinstance(key, bytes):
        bind = session.get_bind()
        key = audit_key_for_url(bind.engine.url.render_as_string(hide_password=False))
        session.info[AUDIT_KEY_INFO] = key
    return key


def canonical_json(entry: AuditLog | dict[str, Any]) -> str:
    """The hashed serialisation of ``entry`` (every column but ``hash``)."""
    row = entry if isinstance(entry, dict) else entry.model_dump()
    payload = {k: row[k] for k in _HASHED}
    payload["at"] = _iso(row["at"])
    if row.get("keyed"):
        payload["keyed"] = True
    return json.dumps(payload, sort_keys=True, separators=(",", ":"), ensure_ascii=False)


def compute_hash(entry: AuditLog | dict[str, Any], key: bytes | None = None) -> str:
    """The row's hash: HMAC-SHA256 with ``key`` for keyed rows, sha256 for legacy rows."""
    row = entry if isinstance(entry, dict) else entry.model_dump()
    data = (canonical_json(row) + row["prev_hash"]).encode("utf-8")
    if row.get("keyed"):
        if key is None:
            raise ValueError("a keyed audit row needs the audit key")
        return hmac.new(key, data, hashlib.sha256).hexdigest()
    return hashlib.sha256(data).hexdigest()


def seal(key: bytes, *, entity: str, entity_id: object, value: Any) -> str:
    """``hmac:<32 hex>``: the audited form of a value the log must not hold in the clear."""
    msg = f"{entity}:{entity_id}:{encode_value(value)}".encode()
    return "hmac:" + hmac.new(key, msg, hashlib.sha256).hexdigest()[:32]


def seal_value(*, session: Session, entity: str, entity_id: object, value: Any) -> str:
    """:func:`seal` with the session's key."""
    return seal(session_key(session), entity=entity, entity_id=entity_id, value=value)


def append(
    *,
    session: Session,
    actor: str,
    entity: str,
    entity_id: object,
    field: str,
    old: Any = None,
    new: Any = None,
    reason: str = "",
    study_id: int | None = None,
) -> int:
    """Add one audit row to the current transaction (no commit); returns its id.

    ``study_id``: the study the row is about; derived from ``entity`` / ``entity_id`` when
    not given (:func:`studyapp.services.scope.study_of_entity`).

    Call inside a write session (``BEGIN IMMEDIATE`` on SQLite) so the last row read here is
    still the last row at commit; on other back-ends the last row is read ``FOR UPDATE``.
    """
    last = session.exec(_LAST).first()
    last_id, last_hash = last if last is not None else (0, GENESIS_HASH)
    now = utcnow()
    row: dict[str, Any] = {
        "id": (last_id or 0) + 1,
        "at": now,
        "utc_offset_min": local_utc_offset_min(now),
        "actor": actor,
        "entity": entity,
        "entity_id": str(entity_id),
        "field": field,
        "old": encode_value(old),
        "new": encode_value(new),
        "reason": reason,
        "prev_hash": last_hash,
        "keyed": True,
        "study_id": study_id if study_id is not None else study_of_entity(
            session, entity, entity_id),
    }
    row["hash"] = compute_hash(row, session_key(session))
    session.execute(_INSERT, row)
    return int(row["id"])


def head(*, session: Session) -> AuditHead:
    """The chain's last row (id, hash) and row count, to keep outside the database."""
    last = session.exec(select(AuditLog).order_by(col(AuditLog.id).desc()).limit(1)).first()
    if last is None:
        return AuditHead(rows=0, last_id=0, head_hash=GENESIS_HASH)
    rows = session.exec(select(func.count()).select_from(AuditLog)).one()
    return AuditHead(rows=int(rows), last_id=last.id or 0, head_hash=last.hash, at=last.at)


def _chain_problem(entry: AuditLog, prev_id: int, prev_hash: str, seen_keyed: bool,
                   key: bytes) -> str | None:
    if entry.id != prev_id + 1:
        return f"id {entry.id} follows {prev_id}: a row is missing"
    if entry.prev_hash != prev_hash:
        return "prev_hash does not match the previous row's hash"
    if seen_keyed and not entry.keyed:
        return "an unkeyed row after keyed rows"
    if not hmac.compare_digest(compute_hash(entry, key), entry.hash):
        return "hash does not match the row's contents (or the audit key is not this server's)"
    return None


def _value_problems(*, session: Session, key: bytes,
                    latest: dict[tuple[str, str, str], AuditLog]) -> str | None:
    """The first stored rating value or trial outcome that differs from its audited value."""
    for rating in session.exec(select(Rating).order_by(col(Rating.id))):
        entry = latest.get(("rating", str(rating.id), "value"))
        if entry is None:
            return f"rating {rating.id} has no audit row"
        if entry.keyed and entry.new != encode_value(
                seal(key, entity="rating", entity_id=rating.id, value=rating.value)):
            return f"rating {rating.id}: stored value differs from the audited value"
    for trial in session.exec(select(Trial).order_by(col(Trial.id))):
        entry = latest.get(("trial", str(trial.id), "outcome"))
        stored = encode_value(trial.outcome)
        audited = entry.new if entry is not None else None
        if stored != audited:
            return f"trial {trial.id}: stored outcome {stored} differs from the audited {audited}"
    return None


def verify_chain(*, session: Session, expected_head: AuditHead | None = None,
                 key: bytes | None = None) -> AuditVerification:
    """Walk the log in id order; report the first row whose link or hash is wrong, then any
    rating value or trial outcome that differs from its audited value, then whether the
    chain still holds ``expected_head`` (an exported head: a shorter chain lost its tail)."""
    key = key if key is not None else session_key(session)
    rows = 0
    prev_hash, prev_id, seen_keyed = GENESIS_HASH, 0, False
    latest: dict[tuple[str, str, str], AuditLog] = {}
    hashes: dict[int, str] = {}
    for entry in session.exec(select(AuditLog).order_by(col(AuditLog.id))):
        rows += 1
        problem = _chain_problem(entry, prev_id, prev_hash, seen_keyed, key)
        if problem:
            return AuditVerification(ok=False, rows=rows, first_broken_id=entry.id, problem=problem)
        latest[(entry.entity, entry.entity_id, entry.field)] = entry
        prev_hash, prev_id, seen_keyed = entry.hash, entry.id or 0, seen_keyed or entry.keyed
        if expected_head is not None and entry.id == expected_head.last_id:
            hashes[prev_id] = entry.hash
    problem = _value_problems(session=session, key=key, latest=latest)
    if problem:
        return AuditVerification(ok=False, rows=rows, problem=problem)
    if expected_head is not None and expected_head.last_id > 0:
        got = hashes.get(expected_head.last_id)
        if got is None:
            return AuditVerification(ok=False, rows=rows, problem=(
                f"the exported head is row {expected_head.last_id} but the log ends at row "
                f"{prev_id}: its tail was deleted"))
        if got != expected_head.head_hash:
            return AuditVerification(ok=False, rows=rows, first_broken_id=expected_head.last_id,
                                     problem="row of the exported head has another hash now")
    return AuditVerification(ok=True, rows=rows)


def list_entries(
    *,
    session: Session,
    entity: str | None = None,
    entity_id: object | None = None,
    study_ids: Sequence[int] | None = None,
    limit: int | None = 1000,
    offset: int = 0,
) -> list[AuditLog]:
    """Audit rows in id order, optionally for one entity (and id) and/or attributed to one of
    ``study_ids`` (the versions of a study); ``limit=None``: all."""
    q = select(AuditLog)
    if study_ids is not None:
        q = q.where(col(AuditLog.study_id).in_(list(study_ids)))
    if entity is not None:
        q = q.where(AuditLog.entity == entity)
    if entity_id is not None:
        q = q.where(AuditLog.entity_id == str(entity_id))
    q = q.order_by(col(AuditLog.id)).offset(offset)
    return list(session.exec(q.limit(limit) if limit is not None else q))
