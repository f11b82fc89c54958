"""Ratings."""

import datetime as dt

from pydantic import (
    StrictInt,
)
from sqlalchemy import UniqueConstraint
from sqlmodel import Field, SQLModel

from studyapp.models.common import KEY_PATTERN, SCALE_MAX, SCALE_MIN, DbId, _time_field


# --------------------------------------------------------------------------- rating
class RatingBase(SQLModel):
    block_id: DbId
    item: str = Field(min_length=1, max_length=32, schema_extra={"pattern": KEY_PATTERN})
    value: StrictInt = Field(ge=SCALE_MIN, le=SCALE_MAX)


class RatingCreate(RatingBase):
    client_submission_id: str = Field(min_length=8, max_length=64,
                                      schema_extra={"pattern": r"^[A-Za-z0-9_.:/-]+$"})


class BlockRatingsCreate(SQLModel):
    """One rating screen (every item of one block) from the participant form.

    ``values`` maps item key -> value 1..7; rows are stored under
    ``f"{client_submission_id}:{item}"``, so a resent screen stores nothing twice.
    """

    values: dict[str, StrictInt] = Field(max_length=32)
    client_submission_id: str = Field(min_length=8, max_length=47,
                                      schema_extra={"pattern": r"^[A-Za-z0-9_.-]+$"})


class Rating(SQLModel, table=True):
    __table_args__ = (
        UniqueConstraint("participant_id", "block_id", "item", name="uq_rating_pbi"),
    )

    id: int | None = Field(default=None, primary_key=True)
    participant_id: int = Field(foreign_key="participant.id", index=True)
    block_id: int = Field(foreign_key="block.id", index=True)
    item: str = Field(max_length=32)
    value: int = Field(ge=SCALE_MIN, le=SCALE_MAX)
    client_submission_id: str = Field(unique=True, max_length=80)
    submitted_at: dt.datetime = _time_field()
    utc_offset_min: int = 0


class RatingPublic(SQLModel):
    id: int
    participant_code: str
    block_id: int
    item: str
    value: int
    client_submission_id: str
    submitted_at: dt.datetime
