"""Shared pieces: the rating scale, protocol bounds, item keys, UTC time columns, enums."""

import datetime as dt
import re
from enum import StrEnum
from typing import Annotated, Any, TypeGuard

from pydantic import AfterValidator, WithJsonSchema
from pydantic import Field as PydField
from sqlalchemy import DateTime
from sqlalchemy.types import TypeDecorator
from sqlmodel import Field

SCALE_MIN = 1
SCALE_MAX = 7
AGE_BANDS: tuple[str, ...] = ("18-24", "25-34", "35-44", "45-54", "55-64", "65+")
#: protocol size bounds: planners, scenarios, and trials in one session
MAX_CONDITIONS = 8
MAX_SCENARIOS = 8
MAX_TRIALS_PER_SESSION = 200
#: a study's key (12 hex digits, :func:`studyapp.services.studies.new_study_key`), shared by
#: its versions; the server makes it (never an input), the OpenAPI declares its ``pattern``
STUDY_KEY_PATTERN = r"^[0-9a-f]{12}$"
#: a rating item's or demographic question's key (declared in the OpenAPI as ``pattern``)
KEY_PATTERN = r"^[a-z][a-z0-9_]{0,31}$"
_KEY_RE = re.compile(KEY_PATTERN)

#: the largest row id SQLite and PostgreSQL (``BIGINT``) hold; a larger one overflows the
#: database driver (``OverflowError``: a 500) before any query could say "no such row"
MAX_ID = 2**63 - 1
#: a row id, wherever a request names it (path, query, JSON body, form): ``1 .. MAX_ID``, so
#: anything else is a 422 naming the field (``loc`` = path, query or body, then the name)
DbId = Annotated[int, PydField(ge=1, le=MAX_ID)]


def is_db_id(value: object) -> TypeGuard[int]:
    """Whether ``value`` is an int in :data:`DbId`'s range (``bool`` is not an id)."""
    return isinstance(value, int) and not isinstance(value, bool) and 1 <= value <= MAX_ID


def check_key(v: str) -> str:
    """A rating item's or demographic question's key: lower-case letters, digits, ``_``."""
    if not _KEY_RE.match(v):
        raise ValueError("key must be lower-case letters, digits, _ (start with a letter)")
    return v


ItemKey = Annotated[str, AfterValidator(check_key),
                    WithJsonSchema({"type": "string", "pattern": KEY_PATTERN, "maxLength": 32})]


# --------------------------------------------------------------------------- time helpers
class UTCDateTime(TypeDecorator[dt.datetime]):
    """A ``DateTime`` that only accepts aware datetimes, stores UTC, returns aware UTC."""

    impl = DateTime
    cache_ok = True

    def process_bind_param(self, value: dt.datetime | None, dialect: Any) -> dt.datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError("naive datetime: pass an aware datetime (UTC)")
        return value.astimezone(dt.UTC).replace(tzinfo=None)

    def process_result_value(self, value: dt.datetime | None, dialect: Any) -> dt.datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            return value.replace(tzinfo=dt.UTC)
        return value.astimezone(dt.UTC)


def utcnow() -> dt.datetime:
    """Now, as an aware UTC datetime."""
    return dt.datetime.now(dt.UTC)


def local_utc_offset_min(at: dt.datetime | None = None) -> int:
    """The local UTC offset in minutes (east positive) at ``at`` (default now)."""
    at = at or utcnow()
    off = at.astimezone().utcoffset()
    return int(off.total_seconds() // 60) if off is not None else 0


def _time_field(nullable: bool = False) -> Any:
    return Field(default=None, sa_type=UTCDateTime, nullable=nullable)


# --------------------------------------------------------------------------- enums
class Role(StrEnum):
    admin = "admin"
    experimenter = "experimenter"
    observer = "observer"


class SessionStatus(StrEnum):
    scheduled = "scheduled"
    running = "running"
    completed = "completed"
    no_show = "no_show"
    aborted = "aborted"


class TrialStatus(StrEnum):
    scheduled = "scheduled"
    running = "running"
    completed = "completed"
    aborted = "aborted"
    interrupted = "interrupted"


class TrialOutcome(StrEnum):
    reached_goal = "reached_goal"
    collision = "collision"
    timeout = "timeout"
    intervention = "intervention"
    other = "other"
