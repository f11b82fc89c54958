"""Sessions, groups, blocks, trials and their attempts, progress and balance."""

import datetime as dt

from pydantic import StrictBool
from sqlalchemy import JSON, Column, UniqueConstraint
from sqlmodel import Field, SQLModel

from studyapp.models.common import DbId, SessionStatus, TrialOutcome, TrialStatus, _time_field


# --------------------------------------------------------------------------- session
class SessionBase(SQLModel):
    session_date: dt.date
    notes: str = Field(default="", max_length=5000)


class SessionCreate(SessionBase):
    study_id: DbId
    groups: list[list[DbId]] = Field(
        description="participant ids per group: n_groups lists of group_size ids"
    )


class SessionUpdate(SQLModel):
    """``confirm_unmarked``: end the session although some trials are not marked (then a
    ``reason`` is required too)."""

    status: SessionStatus | None = None
    notes: str | None = Field(default=None, max_length=5000)
    reason: str = Field(default="", max_length=2000)
    confirm_unmarked: StrictBool = False  # JSON true/false only (not 0/1, "yes")


class SessionReopen(SQLModel):
    reason: str = Field(min_length=1, max_length=2000)


class StudySession(SessionBase, table=True):
    """One study session (``session`` clashes with the DB session, hence the name)."""

    __tablename__ = "study_session"

    id: int | None = Field(default=None, primary_key=True)
    study_id: int = Field(foreign_key="study.id", index=True)
    cb_row: int = Field(ge=0, description="counterbalancing row index")
    status: SessionStatus = SessionStatus.scheduled
    created_at: dt.datetime = _time_field()
    started_at: dt.datetime | None = _time_field(nullable=True)
    ended_at: dt.datetime | None = _time_field(nullable=True)
    utc_offset_min: int = 0


class SessionPublic(SessionBase):
    id: int
    study_id: int
    cb_row: int
    status: SessionStatus
    created_at: dt.datetime
    started_at: dt.datetime | None
    ended_at: dt.datetime | None


class SessionGroup(SQLModel, table=True):
    __tablename__ = "session_group"
    __table_args__ = (UniqueConstraint("session_id", "index", name="uq_group_session_index"),)

    id: int | None = Field(default=None, primary_key=True)
    session_id: int = Field(foreign_key="study_session.id", index=True)
    index: int = Field(ge=0)
    label: str = Field(max_length=8)


class GroupMember(SQLModel, table=True):
    __tablename__ = "group_member"
    __table_args__ = (
        UniqueConstraint("session_id", "participant_id", name="uq_member_session_participant"),
    )

    group_id: int = Field(foreign_key="session_group.id", primary_key=True)
    participant_id: int = Field(foreign_key="participant.id", primary_key=True)
    session_id: int = Field(foreign_key="study_session.id", index=True)


class GroupPublic(SQLModel):
    id: int
    index: int
    label: str
    participant_codes: list[str]


class Block(SQLModel, table=True):
    __table_args__ = (UniqueConstraint("session_id", "order", name="uq_block_session_order"),)

    id: int | None = Field(default=None, primary_key=True)
    session_id: int = Field(foreign_key="study_session.id", index=True)
    order: int = Field(ge=0)
    scenario: str = Field(max_length=64)
    condition: str = Field(max_length=64)
    code: str = Field(max_length=8, description="blind code shown to participants (A, B, ...)")


class BlockPublic(SQLModel):
    id: int
    session_id: int
    order: int
    scenario: str
    condition: str
    code: str


class TrialUpdate(SQLModel):
    status: TrialStatus
    outcome: TrialOutcome | None = None
    notes: str | None = Field(default=None, max_length=5000)
    reason: str = Field(default="", max_length=2000)


class Trial(SQLModel, table=True):
    """One trial; ``start_positions[g]`` is the starting-position index of group ``g``."""

    __table_args__ = (UniqueConstraint("block_id", "repetition", name="uq_trial_block_rep"),)

    id: int | None = Field(default=None, primary_key=True)
    block_id: int = Field(foreign_key="block.id", index=True)
    session_id: int = Field(foreign_key="study_session.id", index=True)
    seq: int = Field(ge=0, description="0-based position of the trial in its session")
    repetition: int = Field(ge=0)
    start_positions: list[int] = Field(sa_column=Column(JSON, nullable=False))
    status: TrialStatus = TrialStatus.scheduled
    outcome: TrialOutcome | None = None
    started_at: dt.datetime | None = _time_field(nullable=True)
    ended_at: dt.datetime | None = _time_field(nullable=True)
    utc_offset_min: int = 0
    notes: str = Field(default="", max_length=5000)


class TrialAttempt(SQLModel, table=True):
    """One attempt at a trial (1, 2, ... per trial; every attempt is kept): written by
    :func:`studyapp.services.sessions.mark_trial` on each start (``Start``, a re-run of an
    aborted or interrupted trial, a robot run) and closed when the trial ends. A trial marked
    without a start (run sheet filled in afterwards) gets one attempt with no ``started_at``.
    ``status`` is the trial's status when the attempt ended (``running`` while it runs)."""

    __tablename__ = "trial_attempt"
    __table_args__ = (UniqueConstraint("trial_id", "attempt", name="uq_trial_attempt"),)

    id: int | None = Field(default=None, primary_key=True)
    trial_id: int = Field(foreign_key="trial.id", index=True)
    session_id: int = Field(foreign_key="study_session.id", index=True)
    attempt: int = Field(ge=1)
    status: TrialStatus = TrialStatus.running
    outcome: TrialOutcome | None = None
    started_at: dt.datetime | None = _time_field(nullable=True)
    ended_at: dt.datetime | None = _time_field(nullable=True)
    utc_offset_min: int = 0
    notes: str = Field(default="", max_length=5000)


class TrialPublic(SQLModel):
    id: int
    block_id: int
    session_id: int
    seq: int
    repetition: int
    start_positions: list[int]
    status: TrialStatus
    outcome: TrialOutcome | None
    started_at: dt.datetime | None
    ended_at: dt.datetime | None
    notes: str


class BlockDetail(BlockPublic):
    trials: list[TrialPublic]


class SessionDetail(SessionPublic):
    groups: list[GroupPublic]
    blocks: list[BlockDetail]


class PairCount(SQLModel):
    first: str
    then: str
    count: int


class BalancePublic(SQLModel):
    """Counterbalancing so far (sessions that are not no-shows/aborted), from
    :func:`studyapp.schedule.balance_report` over the per-(session, scenario) planner orders."""

    study_key: str
    n_sessions: int
    n_sequences: int
    next_cb_row: int
    position_counts: dict[str, list[int]]
    pair_counts: list[PairCount]
    balanced: bool
    sessions_to_balance: int | None


class BlockProgress(SQLModel):
    block_id: int
    order: int
    rated_items: list[str]
    complete: bool


class ParticipantProgress(SQLModel):
    """Which of a session's blocks a participant has rated (items in key order)."""

    participant_id: int
    participant_code: str
    group_label: str
    withdrawn: bool
    blocks: list[BlockProgress]
    blocks_complete: int
