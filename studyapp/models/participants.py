"""Participants and withdrawal."""

import datetime as dt
from enum import StrEnum
from typing import Annotated, Any, Literal

from pydantic import Field as PydField
from pydantic import field_validator
from sqlalchemy import JSON, Column
from sqlmodel import Field, SQLModel

from studyapp.models.common import (
    AGE_BANDS,
    KEY_PATTERN,
    SCALE_MAX,
    SCALE_MIN,
    DbId,
    ItemKey,
    _time_field,
)


# --------------------------------------------------------------------------- participant
def _age_band_schema(schema: dict[str, Any]) -> None:
    """``age_band`` in the OpenAPI: one of :data:`AGE_BANDS` (or null), as the validator says."""
    for option in schema.get("anyOf", [schema]):
        if option.get("type") == "string":
            option["enum"] = list(AGE_BANDS)


class ParticipantBase(SQLModel):
    age_band: str | None = Field(default=None, max_length=8,
                                 schema_extra={"json_schema_extra": _age_band_schema})
    robot_familiarity: int | None = Field(default=None, ge=SCALE_MIN, le=SCALE_MAX)

    @field_validator("age_band", check_fields=False)
    @classmethod
    def _age_band(cls, v: str | None) -> str | None:
        if v is not None and v not in AGE_BANDS:
            raise ValueError(f"age_band must be one of {', '.join(AGE_BANDS)}")
        return v


def _answers_schema(schema: dict[str, Any]) -> None:
    """Demographic answers in the OpenAPI: keys by ``propertyNames`` (every key must match,
    unlike ``patternProperties``), answers up to 64 characters."""
    schema.pop("patternProperties", None)
    schema["propertyNames"] = {"type": "string", "pattern": KEY_PATTERN, "maxLength": 32}
    schema["additionalProperties"] = {"type": "string", "maxLength": 64}


class ParticipantCreate(ParticipantBase):
    """``demographics`` answers the study's demographic items (key -> one of its choices;
    a key left out is unanswered); ``age_band`` / ``robot_familiarity`` are the same answers
    for the default items, kept for older clients."""

    study_id: DbId
    consent_version: str = Field(min_length=1, max_length=64)
    consent_given: Literal[True] = Field(
        description="must be true: nobody takes part without consent (422 otherwise)")
    code: str | None = Field(default=None, min_length=2, max_length=16,
                             schema_extra={"pattern": r"^[A-Z0-9-]+$"})
    demographics: dict[ItemKey, Annotated[str, PydField(max_length=64)]] = Field(
        default_factory=dict, max_length=16,
        schema_extra={"json_schema_extra": _answers_schema})
    registration_key: str | None = Field(default=None, min_length=8, max_length=64,
                                         schema_extra={"pattern": r"^[A-Za-z0-9_-]+$"},
                                         description="a resent registration with the same "
                                         "key adds no participant (409)")


class ParticipantUpdate(ParticipantBase):
    pass


class Participant(ParticipantBase, table=True):
    id: int | None = Field(default=None, primary_key=True)
    code: str = Field(unique=True, index=True, max_length=16)
    study_id: int = Field(foreign_key="study.id", index=True)
    consent_version: str = Field(max_length=64)
    consented_at: dt.datetime = _time_field()
    utc_offset_min: int = 0
    withdrawn_at: dt.datetime | None = _time_field(nullable=True)
    data_deleted: bool = False
    token_hash: str = Field(unique=True, index=True, max_length=64)
    created_at: dt.datetime = _time_field()
    demographics: dict[str, str] = Field(
        default_factory=dict, sa_column=Column(JSON, nullable=False, server_default="{}"))
    registration_key: str | None = Field(default=None, unique=True, max_length=64)


class ParticipantPublic(ParticipantBase):
    id: int
    code: str
    study_id: int
    consent_version: str
    consented_at: dt.datetime
    withdrawn_at: dt.datetime | None
    data_deleted: bool
    demographics: dict[str, str] = Field(default_factory=dict)


class ParticipantRegistered(ParticipantPublic):
    """Returned once at registration: ``token`` is the participant's rating link secret."""

    token: str


class WithdrawMode(StrEnum):
    keep = "keep"
    delete = "delete"


class Withdrawal(SQLModel):
    mode: WithdrawMode
    reason: str = Field(default="", max_length=2000)
