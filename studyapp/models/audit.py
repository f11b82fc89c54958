"""The audit log."""

import datetime as dt

from sqlalchemy import Index
from sqlmodel import Field, SQLModel

from studyapp.models.common import _time_field


# --------------------------------------------------------------------------- audit
class AuditLog(SQLModel, table=True):
    """Append-only change log with a hash chain.

    ``hash = sha256(canonical_json(row without hash) + prev_hash)``, see
    :mod:`studyapp.services.audit`. On SQLite triggers refuse UPDATE and DELETE.
    """

    __tablename__ = "audit_log"
    __table_args__ = (Index("ix_audit_log_entity", "entity", "entity_id"),)

    id: int | None = Field(default=None, primary_key=True)
    at: dt.datetime = _time_field()
    utc_offset_min: int = 0
    actor: str = Field(max_length=128)
    entity: str = Field(max_length=64)
    entity_id: str = Field(max_length=64)
    field: str = Field(max_length=64)
    old: str | None = None
    new: str | None = None
    reason: str = ""
    prev_hash: str = Field(max_length=64)
    hash: str = Field(max_length=64, unique=True)
    keyed: bool = False  # HMAC-SHA256 with the server's audit key (rows before 0004: sha256)
    #: the study the row is about (set by :func:`studyapp.services.audit.append`; NULL for
    #: accounts and login sessions); not hashed: the export's filter, see the service
    study_id: int | None = Field(default=None, index=True)


class AuditLogPublic(SQLModel):
    id: int
    at: dt.datetime
    utc_offset_min: int
    actor: str
    entity: str
    entity_id: str
    field: str
    old: str | None
    new: str | None
    reason: str
    prev_hash: str
    hash: str
    study_id: int | None = None


class AuditVerification(SQLModel):
    ok: bool
    rows: int
    first_broken_id: int | None = None
    problem: str | None = None
