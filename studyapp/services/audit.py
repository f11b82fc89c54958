"""Audit log: append-only, hash-chained.

Each row's ``hash`` is ``sha256(canonical_json(row) + prev_hash)`` where ``canonical_json``
covers every column except ``hash`` (``id``, ``at`` as ISO-8601 UTC with microseconds,
``utc_offset_min``, ``actor``, ``entity``, ``entity_id``, ``field``, ``old``, ``new``,
``reason``, ``prev_hash``) serialised with sorted keys and no spaces; the first row's
``prev_hash`` is 64 zeros. Editing, deleting or reordering any row breaks the chain at that
row, which :func:`verify_chain` reports.

:func:`append` does not commit: it joins the caller's transaction, so a change and its audit
rows are stored together or not at all.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
from typing import Any

from sqlalchemy import insert
from sqlmodel import Session, col, select

from studyapp.models import AuditLog, AuditVerification, local_utc_offset_min, utcnow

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


def canonical_json(entry: AuditLog | dict[str, Any]) -> str:
    """The hashed serialisation of ``entry`` (every column but ``hash``)."""
    row = entry if isinstance(entry, dict) else entry.model_dump()
    payload = {k: row[k] for k in _HASHED}
    payload["at"] = _iso(row["at"])
    return json.dumps(payload, sort_keys=True, separators=(",", ":"), ensure_ascii=False)


def compute_hash(entry: AuditLog | dict[str, Any]) -> str:
    prev = entry["prev_hash"] if isinstance(entry, dict) else entry.prev_hash
    return hashlib.sha256((canonical_json(entry) + prev).encode("utf-8")).hexdigest()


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
) -> int:
    """Add one audit row to the current transaction (no commit); returns its id.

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
    }
    row["hash"] = compute_hash(row)
    session.execute(_INSERT, row)
    return int(row["id"])


def verify_chain(*, session: Session) -> AuditVerification:
    """Walk the log in id order; report the first row whose link or hash is wrong."""
    rows = 0
    prev_hash = GENESIS_HASH
    prev_id = 0
    for entry in session.exec(select(AuditLog).order_by(col(AuditLog.id))):
        rows += 1
        problem = None
        if entry.id != prev_id + 1:
            problem = f"id {entry.id} follows {prev_id}: a row is missing"
        elif entry.prev_hash != prev_hash:
            problem = "prev_hash does not match the previous row's hash"
        elif compute_hash(entry) != entry.hash:
            problem = "hash does not match the row's contents"
        if problem:
            return AuditVerification(ok=False, rows=rows, first_broken_id=entry.id, problem=problem)
        prev_hash, prev_id = entry.hash, entry.id or 0
    return AuditVerification(ok=True, rows=rows)


def list_entries(
    *,
    session: Session,
    entity: str | None = None,
    entity_id: object | None = None,
    limit: int = 1000,
    offset: int = 0,
) -> list[AuditLog]:
    """Audit rows in id order, optionally for one entity (and id)."""
    q = select(AuditLog)
    if entity is not None:
        q = q.where(AuditLog.entity == entity)
    if entity_id is not None:
        q = q.where(AuditLog.entity_id == str(entity_id))
    return list(session.exec(q.order_by(col(AuditLog.id)).offset(offset).limit(limit)))
