"""Studies."""

import datetime as dt
from typing import Any

from sqlalchemy import JSON, Column, UniqueConstraint
from sqlmodel import Field, SQLModel

from studyapp.models.common import STUDY_KEY_PATTERN, _time_field
from studyapp.models.protocol import StudyProtocol


# --------------------------------------------------------------------------- study
class StudyBase(SQLModel):
    name: str = Field(min_length=1, max_length=200)
    description: str = Field(default="", max_length=5000)


class StudyCreate(StudyBase):
    protocol: StudyProtocol


class StudyUpdate(SQLModel):
    name: str | None = Field(default=None, min_length=1, max_length=200)
    description: str | None = Field(default=None, max_length=5000)
    protocol: StudyProtocol | None = None
    reason: str = Field(default="", max_length=2000)


class Study(StudyBase, table=True):
    """One version of a study. ``key`` is shared by all versions of the same study."""

    __table_args__ = (UniqueConstraint("key", "version", name="uq_study_key_version"),)

    id: int | None = Field(default=None, primary_key=True)
    key: str = Field(index=True, max_length=32)
    version: int = Field(default=1, ge=1)
    protocol: dict[str, Any] = Field(sa_column=Column(JSON, nullable=False))
    supersedes_id: int | None = Field(default=None, foreign_key="study.id")
    created_at: dt.datetime = _time_field()
    utc_offset_min: int = 0
    frozen_at: dt.datetime | None = _time_field(nullable=True)

    def get_protocol(self) -> StudyProtocol:
        return StudyProtocol.model_validate(self.protocol)


class StudyPublic(StudyBase):
    id: int
    key: str = Field(schema_extra={"json_schema_extra": {"pattern": STUDY_KEY_PATTERN}})
    version: int
    protocol: StudyProtocol
    supersedes_id: int | None
    created_at: dt.datetime
    frozen_at: dt.datetime | None
