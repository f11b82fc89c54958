"""Data model of the study app (SQLModel).

One family per resource: ``XBase`` (shared fields), ``XCreate`` / ``XUpdate`` (request bodies),
``X(table=True)`` (the row), ``XPublic`` (what the API returns).

Times: every timestamp column holds UTC (``UTCDateTime``: stored naive-UTC, read back as an
aware UTC ``datetime``); a row that records times also stores ``utc_offset_min``, the local UTC
offset of the machine (minutes east of UTC) when the row was written, so local wall-clock time
is ``at + timedelta(minutes=utc_offset_min)``.

Identity: participants are known by a pseudonymous ``code`` only; no names are stored anywhere.
"""

import datetime as dt
import re
from enum import StrEnum
from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    StrictInt,
    field_validator,
    model_validator,
)
from sqlalchemy import JSON, Column, DateTime, Index, UniqueConstraint
from sqlalchemy.types import TypeDecorator
from sqlmodel import Field, SQLModel

SCALE_MIN = 1
SCALE_MAX = 7
AGE_BANDS: tuple[str, ...] = ("18-24", "25-34", "35-44", "45-54", "55-64", "65+")
#: protocol size bounds: planners, scenarios, and trials in one session
MAX_CONDITIONS = 8
MAX_SCENARIOS = 8
MAX_TRIALS_PER_SESSION = 200
_KEY_RE = re.compile(r"^[a-z][a-z0-9_]{0,31}$")


def check_key(v: str) -> str:
    """A rating item's or demographic question's key: lower-case letters, digits, ``_``."""
    if not _KEY_RE.match(v):
        raise ValueError("key must be lower-case letters, digits, _ (start with a letter)")
    return v


ItemKey = Annotated[str, AfterValidator(check_key)]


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


# --------------------------------------------------------------------------- protocol
class RatingItem(BaseModel):
    """One rating item on the 1-7 scale, e.g. ``naturalness``.

    ``anchors`` labels scale points (keys 1..7; 1 and 7 are required, the others optional).
    """

    model_config = ConfigDict(frozen=True)

    key: ItemKey
    prompt: str
    anchors: dict[int, str]


    @field_validator("anchors")
    @classmethod
    def _anchors(cls, v: dict[int, str]) -> dict[int, str]:
        bad = [k for k in v if not SCALE_MIN <= k <= SCALE_MAX]
        if bad:
            raise ValueError(f"anchor keys must be in {SCALE_MIN}..{SCALE_MAX}, got {bad}")
        if SCALE_MIN not in v or SCALE_MAX not in v:
            raise ValueError(f"anchors need labels for {SCALE_MIN} and {SCALE_MAX}")
        return dict(sorted(v.items()))


class DemographicItem(BaseModel):
    """One demographic question asked at registration: a choice among ``choices``.

    ``key`` is the export column (``age_band``); ``choices`` the allowed answers in display
    order (the answer is optional: a participant may leave it blank).
    """

    model_config = ConfigDict(frozen=True)

    key: ItemKey
    label: str = Field(min_length=1, max_length=200)
    choices: list[str] = Field(min_length=1, max_length=32)


    @field_validator("choices")
    @classmethod
    def _choices(cls, v: list[str]) -> list[str]:
        if len(set(v)) != len(v) or any(not c.strip() or len(c) > 64 for c in v):
            raise ValueError("choices must be unique, non-empty, at most 64 characters")
        return v


#: what registration asks by default: the age band and familiarity with robots (1-7)
DEFAULT_DEMOGRAPHICS: tuple[DemographicItem, ...] = (
    DemographicItem(key="age_band", label="Age band", choices=list(AGE_BANDS)),
    DemographicItem(key="robot_familiarity",
                    label="Familiarity with robots (1 none - 7 daily work)",
                    choices=[str(i) for i in range(SCALE_MIN, SCALE_MAX + 1)]),
)


class StudyProtocol(BaseModel):
    """The design of a study (stored as JSON on :class:`Study`).

    ``conditions`` are planner names (``edge-mpc``, ``crowdattn-rl``); a block is one
    (scenario, condition) pair with ``trials_per_block`` trials; participants come in
    ``n_groups`` groups of ``group_size``; ``counterbalancing`` picks the block order scheme
    (``paper``: scenario order and per-scenario planner order rotated; ``williams``: a Williams
    Latin square over all blocks), see :mod:`studyapp.schedule`. ``sessions_planned`` is how
    many sessions the study means to run: the design is checked for balance over that many
    (:func:`studyapp.services.design.planned_balance`); the default ``flip``
    (``within_session``) is balanced for any number of sessions, one included.
    ``demographics`` are the questions asked at registration (exported per participant).

    Sizes are bounded: at most :data:`MAX_CONDITIONS` planners, :data:`MAX_SCENARIOS`
    scenarios and :data:`MAX_TRIALS_PER_SESSION` trials per session
    (planners x scenarios x trials_per_block).
    """

    model_config = ConfigDict(frozen=True)

    conditions: list[str] = Field(min_length=1, max_length=MAX_CONDITIONS)
    scenarios: list[str] = Field(min_length=1, max_length=MAX_SCENARIOS)
    trials_per_block: int = Field(ge=1, le=100)
    n_groups: int = Field(ge=1, le=26)
    group_size: int = Field(ge=1, le=50)
    rating_items: list[RatingItem] = Field(min_length=1)
    counterbalancing: Literal["paper", "williams"] = "paper"
    flip: Literal["between_sessions", "within_session"] = "within_session"
    seed: int = 0
    sessions_planned: int = Field(default=1, ge=1, le=1000)
    demographics: list[DemographicItem] = Field(
        default_factory=lambda: list(DEFAULT_DEMOGRAPHICS), max_length=16)

    @model_validator(mode="after")
    def _unique(self) -> "StudyProtocol":
        for name in ("conditions", "scenarios"):
            vals = getattr(self, name)
            if len(set(vals)) != len(vals) or any(not v.strip() for v in vals):
                raise ValueError(f"{name} must be unique, non-empty names")
        keys = [i.key for i in self.rating_items]
        if len(set(keys)) != len(keys):
            raise ValueError("rating item keys must be unique")
        dkeys = [d.key for d in self.demographics]
        if len(set(dkeys)) != len(dkeys):
            raise ValueError("demographic keys must be unique")
        n_trials = len(self.conditions) * len(self.scenarios) * self.trials_per_block
        if n_trials > MAX_TRIALS_PER_SESSION:
            raise ValueError(
                f"trials_per_block: planners x scenarios x trials_per_block = {n_trials} trials "
                f"per session, at most {MAX_TRIALS_PER_SESSION}")
        return self

    @property
    def item_keys(self) -> list[str]:
        return [i.key for i in self.rating_items]

    @property
    def n_participants(self) -> int:
        return self.n_groups * self.group_size


def paper_protocol(seed: int = 0) -> StudyProtocol:
    """The paper's field study (REFERENCE.md section 5): 6 participants in 3 groups of 2,
    Cross and Flow, edge-mpc vs crowdattn-rl, 3 trials per block, naturalness and comfort 1-7."""
    return StudyProtocol(
        conditions=["edge-mpc", "crowdattn-rl"],
        scenarios=["cross", "flow"],
        trials_per_block=3,
        n_groups=3,
        group_size=2,
        rating_items=[
            RatingItem(
                key="naturalness",
                prompt="How natural was the robot's motion?",
                anchors={1: "very unnatural", 4: "neutral", 7: "very natural"},
            ),
            RatingItem(
                key="comfort",
                prompt="How comfortable did you feel near the robot?",
                anchors={1: "very uncomfortable", 4: "neutral", 7: "very comfortable"},
            ),
        ],
        counterbalancing="paper",
        seed=seed,
    )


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
    key: str
    version: int
    protocol: StudyProtocol
    supersedes_id: int | None
    created_at: dt.datetime
    frozen_at: dt.datetime | None


# --------------------------------------------------------------------------- experimenter
class ExperimenterBase(SQLModel):
    username: str = Field(min_length=2, max_length=64, regex=r"^[A-Za-z0-9_.@-]+$")
    role: Role = Role.experimenter


class ExperimenterCreate(ExperimenterBase):
    password: str = Field(min_length=8, max_length=256)


class ExperimenterUpdate(SQLModel):
    role: Role | None = None
    password: str | None = Field(default=None, min_length=8, max_length=256)
    active: bool | None = None


class Experimenter(ExperimenterBase, table=True):
    id: int | None = Field(default=None, primary_key=True)
    username: str = Field(unique=True, index=True, max_length=64)
    password_hash: str
    active: bool = True
    created_at: dt.datetime = _time_field()


class ExperimenterPublic(ExperimenterBase):
    id: int
    active: bool
    created_at: dt.datetime


class LoginAttempt(SQLModel, table=True):
    """A failed login (for throttling); deleted on success or once outside the window."""

    __tablename__ = "login_attempt"
    __table_args__ = (Index("ix_login_attempt_user_ip", "username", "client_ip"),)

    id: int | None = Field(default=None, primary_key=True)
    username: str = Field(max_length=64)
    client_ip: str = Field(max_length=64)
    at: dt.datetime = _time_field()


# --------------------------------------------------------------------------- participant
class ParticipantBase(SQLModel):
    age_band: str | None = Field(default=None, max_length=8)
    robot_familiarity: int | None = Field(default=None, ge=SCALE_MIN, le=SCALE_MAX)

    @field_validator("age_band", check_fields=False)
    @classmethod
    def _age_band(cls, v: str | None) -> str | None:
        if v is not None and v not in AGE_BANDS:
            raise ValueError(f"age_band must be one of {', '.join(AGE_BANDS)}")
        return v


class ParticipantCreate(ParticipantBase):
    """``demographics`` answers the study's demographic items (key -> one of its choices;
    a key left out is unanswered); ``age_band`` / ``robot_familiarity`` are the same answers
    for the default items, kept for older clients."""

    study_id: int
    consent_version: str = Field(min_length=1, max_length=64)
    consent_given: bool
    code: str | None = Field(default=None, min_length=2, max_length=16, regex=r"^[A-Z0-9-]+$")
    demographics: dict[str, str] = Field(default_factory=dict, max_length=16)
    registration_key: str | None = Field(default=None, min_length=8, max_length=64,
                                         regex=r"^[A-Za-z0-9_-]+$",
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


# --------------------------------------------------------------------------- session
class SessionBase(SQLModel):
    session_date: dt.date
    notes: str = Field(default="", max_length=5000)


class SessionCreate(SessionBase):
    study_id: int
    groups: list[list[int]] = Field(
        description="participant ids per group: n_groups lists of group_size ids"
    )


class SessionUpdate(SQLModel):
    """``confirm_unmarked``: end the session although some trials are not marked (then a
    ``reason`` is required too)."""

    status: SessionStatus | None = None
    notes: str | None = Field(default=None, max_length=5000)
    reason: str = Field(default="", max_length=2000)
    confirm_unmarked: bool = False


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


# --------------------------------------------------------------------------- rating
class RatingBase(SQLModel):
    block_id: int
    item: str = Field(min_length=1, max_length=32)
    value: StrictInt = Field(ge=SCALE_MIN, le=SCALE_MAX)


class RatingCreate(RatingBase):
    client_submission_id: str = Field(min_length=8, max_length=64, regex=r"^[A-Za-z0-9_.:/-]+$")


class BlockRatingsCreate(SQLModel):
    """One rating screen (every item of one block) from the participant form.

    ``values`` maps item key -> value 1..7; rows are stored under
    ``f"{client_submission_id}:{item}"``, so a resent screen stores nothing twice.
    """

    values: dict[str, StrictInt] = Field(max_length=32)
    client_submission_id: str = Field(min_length=8, max_length=47, regex=r"^[A-Za-z0-9_.-]+$")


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


class AuditVerification(SQLModel):
    ok: bool
    rows: int
    first_broken_id: int | None = None
    problem: str | None = None


# --------------------------------------------------------------------------- access
class StudyRole(StrEnum):
    """A member's role in one study: ``owner`` also manages the members."""

    owner = "owner"
    experimenter = "experimenter"
    observer = "observer"


class StudyMemberCreate(SQLModel):
    experimenter_id: int = Field(ge=1, le=2**63 - 1)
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
    study_key: str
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
