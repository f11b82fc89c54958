"""Study membership, login sessions and the exported audit head."""

import datetime as dt
from enum import StrEnum

from sqlalchemy import UniqueConstraint
from sqlmodel import Field, SQLModel

from studyapp.models.common import STUDY_KEY_PATTERN, DbId, _time_field


# --------------------------------------------------------------------------- access
class StudyRole(StrEnum):
    """A member's role in one study: ``owner`` also manages the members."""

    owner = "owner"
    experimenter = "experimenter"
    observer = "observer"


class StudyMemberCreate(SQLModel):
    experimenter_id: DbId
    role: StudyRole = StudyRole.experimenter


class StudyMember(SQLModel, table=True):
    """Who may see (and, unless observer, change) a study: one row per (study key, account);
    the key covers every version of the study."""

    __tablename__ = "study_member"
    __table_args__ = (UniqueConstraint("study_key", "experimenter_id", name="uq_study_member"),)

    id: int | None = Field(default=None, primary_key=True)
    study_key: str = Field(index=True, max_length=32)
    experimenter_id: int = Field(foreign_key="experimenter.id", index=True)
    role: StudyRole = StudyRole.experimenter
    added_at: dt.datetime = _time_field()


class StudyMemberPublic(SQLModel):
    study_key: str = Field(schema_extra={"json_schema_extra": {"pattern": STUDY_KEY_PATTERN}})
    experimenter_id: int
    username: str
    role: StudyRole


class LoginSession(SQLModel, table=True):
    """A server-side login session: the cookie holds a random key, only its sha256 is here.
    Logging out or an admin's revoke sets ``revoked_at``; the cookie then logs nobody in."""

    __tablename__ = "login_session"

    id: int | None = Field(default=None, primary_key=True)
    key_hash: str = Field(max_length=64, unique=True)
    experimenter_id: int = Field(foreign_key="experimenter.id", index=True)
    created_at: dt.datetime = _time_field()
    client_ip: str = Field(default="", max_length=64)
    user_agent: str = Field(default="", max_length=200)
    revoked_at: dt.datetime | None = _time_field(nullable=True)


class LoginSessionPublic(SQLModel):
    id: int
    experimenter_id: int
    username: str
    created_at: dt.datetime
    client_ip: str
    user_agent: str
    revoked_at: dt.datetime | None


class AuditHead(SQLModel):
    """The last row of the audit chain: keep a copy outside the database; ``crowdnav audit
    verify --head FILE`` then detects a deleted or rewritten tail."""

    rows: int
    last_id: int
    head_hash: str
    at: dt.datetime | None = None
