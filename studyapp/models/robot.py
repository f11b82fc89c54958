"""Tables and API models of the robot link (docs/robot-link.md): robot settings per study,
robot runs (one per attempt at a trial), telemetry batches, samples and events.

Size: a sample is one row with scalar columns (``t_s``, pose, velocity, command, step time)
and the variable-size parts (group polygons, tracked people, downsampled scan) packed as float32
in one blob column ``extra``. 10 Hz x 60 s x 36 trials is ~22k rows a study; a season of studies
is millions of rows, which SQLite keeps at ~60-200 bytes a row without scans.

Times: ``t_s`` are seconds on the agent's run clock (0 at the run's start); wall-clock columns
are UTC (``UTCDateTime``) like the rest of the app.
"""


import datetime as dt
from enum import StrEnum
from typing import Annotated, Literal

from pydantic import BaseModel
from pydantic import Field as PydField
from sqlalchemy import Column, Index, LargeBinary, Text, UniqueConstraint
from sqlmodel import Field, SQLModel

from studyapp.models.common import TrialOutcome, _time_field


class RunState(StrEnum):
    """A run as the app knows it: the agent's states (``left_field``: the geofence stopped the
    robot outside the study area; ``stuck``: no progress towards the goal for the agent's
    ``stuck_after_s``) plus ``interrupted`` (agent lost, or the agent no longer knows the run)
    and ``imported`` (a bag recorded on a robot)."""

    starting = "starting"
    running = "running"
    paused = "paused"
    goal = "goal"
    collision = "collision"
    timeout = "timeout"
    stopped = "stopped"
    aborted = "aborted"
    failed = "failed"
    left_field = "left_field"
    stuck = "stuck"
    interrupted = "interrupted"
    imported = "imported"


LIVE_STATES = frozenset({RunState.starting, RunState.running, RunState.paused})


class RobotSettings(SQLModel, table=True):
    """The robot of a study (all versions share it through ``study_key``). ``token`` is kept
    in clear because the app must send it; it is never rendered in pages or JSON."""

    __tablename__ = "robot_settings"

    id: int | None = Field(default=None, primary_key=True)
    study_key: str = Field(max_length=32, unique=True, index=True)
    agent_url: str = Field(max_length=500)
    token: str = Field(max_length=200)
    updated_at: dt.datetime = _time_field()


class RobotRun(SQLModel, table=True):
    """One attempt at a trial through the agent (``attempt`` 1, 2, ... per trial; every
    attempt is kept), or an imported bag (``source`` names the file)."""

    __tablename__ = "robot_run"
    __table_args__ = (UniqueConstraint("trial_id", "attempt", name="uq_robot_run_attempt"),)

    id: int | None = Field(default=None, primary_key=True)
    run_id: str = Field(max_length=64, unique=True, index=True)
    study_key: str = Field(max_length=32, index=True)
    trial_id: int = Field(foreign_key="trial.id", index=True)
    attempt: int = Field(ge=1)
    planner: str = Field(max_length=64)
    planner_stand_in: str | None = Field(default=None, max_length=64)
    state: RunState = RunState.starting
    outcome: str | None = Field(default=None, max_length=32)
    error: str | None = Field(default=None, max_length=2000)
    source: str = Field(default="agent", max_length=500)
    acked_seq: int = -1
    n_samples: int = 0
    started_at: dt.datetime = _time_field()
    ended_at: dt.datetime | None = _time_field(nullable=True)


class TelemetryBatch(SQLModel, table=True):
    """One stored batch: (run, seq) is unique, so a batch is stored exactly once."""

    __tablename__ = "telemetry_batch"
    __table_args__ = (UniqueConstraint("run_pk", "seq", name="uq_telemetry_batch_run_seq"),)

    id: int | None = Field(default=None, primary_key=True)
    run_pk: int = Field(foreign_key="robot_run.id")
    seq: int = Field(ge=0)
    n_samples: int
    n_events: int
    received_at: dt.datetime = _time_field()


class RobotSample(SQLModel, table=True):
    """One control step. ``cmd_a, cmd_b`` = (v_mps, omega_radps) for ``cmd_kind`` unicycle,
    (vx_mps, vy_mps) for holonomic. ``extra`` = groups, people, scan and ground-truth people
    packed as float32 (:func:`studyapp.services.telemetry.pack_extra`: groups
    ``[[[x, y], ...], ...]``, tracked people ``[[id, x, y, vx, vy], ...]``, scan
    ``[[x, y], ...]`` or None, the simulator's people as people's rows or None), metres and
    m/s in the field frame."""

    __tablename__ = "robot_sample"
    __table_args__ = (Index("ix_robot_sample_run_k", "run_pk", "k"),)

    id: int | None = Field(default=None, primary_key=True)
    run_pk: int = Field(foreign_key="robot_run.id")
    k: int
    t_s: float
    x_m: float
    y_m: float
    heading_rad: float
    vx_mps: float
    vy_mps: float
    cmd_a: float | None = None  # None: no command recorded (a bag without /cmd_vel)
    cmd_b: float | None = None
    cmd_kind: str = Field(max_length=16)
    step_ms: float | None = None
    extra: bytes = Field(default=b"", sa_column=Column(LargeBinary, nullable=False))


class RobotEvent(SQLModel, table=True):
    """An agent event (start, goal, collision, timeout, stop, estop, link_lost, resumed,
    error, interrupted) at run time ``t_s``."""

    __tablename__ = "robot_event"
    __table_args__ = (Index("ix_robot_event_run", "run_pk"),)

    id: int | None = Field(default=None, primary_key=True)
    run_pk: int = Field(foreign_key="robot_run.id")
    t_s: float
    kind: str = Field(max_length=32)
    detail: str = Field(default="", sa_column=Column(Text, nullable=False))


# --------------------------------------------------------------------------- API models
#: a bearer token as an HTTP header can carry it: printable ASCII (a non-ASCII token was
#: stored, then every request to the agent failed with a 500 building its header)
TOKEN_PATTERN = r"^[\x20-\x7e]*$"


class RobotSettingsUpdate(SQLModel):
    agent_url: str = Field(min_length=1, max_length=500)
    token: str | None = Field(default=None, max_length=200,
                              # declared only: set_settings checks it (422 naming token,
                              # also for the console's form)
                              schema_extra={"json_schema_extra": {"pattern": TOKEN_PATTERN}},
                              description="leave out to keep the stored token; printable "
                              "ASCII (it is sent as an HTTP header)")


class RobotSettingsPublic(SQLModel):
    """The robot settings without the token (``has_token`` says whether one is stored)."""

    study_key: str
    agent_url: str
    has_token: bool
    updated_at: dt.datetime


class ConnectionCheck(SQLModel):
    """The answer of "test connection": ``/health`` (no token) and ``/status`` (token)."""

    ok: bool
    health: dict[str, object] | None = None
    status: dict[str, object] | None = None
    error: str | None = None


class RunPublic(SQLModel):
    id: int
    run_id: str
    trial_id: int
    attempt: int
    planner: str
    planner_stand_in: str | None
    state: RunState
    outcome: str | None
    error: str | None
    source: str
    acked_seq: int
    n_samples: int
    started_at: dt.datetime
    ended_at: dt.datetime | None


class BagImportPublic(RunPublic):
    """The run made from an attached bag and what the import warns about (e.g. no /scan)."""

    warnings: list[str]


class TrialMetrics(SQLModel):
    """Per-run metrics from the log (:func:`analysis.path_metrics.path_metrics`).

    ``duration_s`` first to last sample, split into ``driving_s`` and ``paused_s`` (link
    lost or another pause until resumed or the end); ``path_length_m``;
    ``min_dist_true_people_m``: the smallest robot-centre to person-centre distance to the
    simulator's people (ground truth; None without it: a real robot, a bag);
    ``min_dist_tracked_people_m``: the same to the people the planner was given (scan-cluster
    centroids, which sit on the near side of a person and merge neighbours, so it reads lower
    than the true one; None without tracked people); planner step time (ms; None if absent).
    """

    run_pk: int
    n_samples: int
    duration_s: float
    driving_s: float
    paused_s: float
    path_length_m: float
    min_dist_true_people_m: float | None
    min_dist_tracked_people_m: float | None
    step_ms_mean: float | None
    step_ms_p95: float | None
    step_ms_max: float | None


class OutcomeCorrection(SQLModel):
    outcome: TrialOutcome
    reason: str = Field(min_length=1, max_length=2000)


class RunInterrupt(SQLModel):
    """"Mark run interrupted": why (audited)."""

    reason: str = Field(min_length=1, max_length=2000)


class EstopReset(SQLModel):
    """"Reset e-stop": why (optional; audited)."""

    reason: str = Field(default="", max_length=2000)


class Ack(SQLModel):
    acked_seq: int


# --------------------------------------------------------------------------- telemetry in
CmdKind = Literal["unicycle", "holonomic"]
EventKind = Literal["start", "goal", "collision", "timeout", "stop", "estop", "link_lost",
                    "paused", "resumed", "error", "left_field", "stuck", "interrupted"]
#: event kinds that end a run, and what the run's state becomes
TERMINAL_EVENTS: dict[str, RunState] = {
    "goal": RunState.goal, "collision": RunState.collision, "timeout": RunState.timeout,
    "stop": RunState.stopped, "estop": RunState.aborted, "error": RunState.failed,
    "left_field": RunState.left_field, "stuck": RunState.stuck,
    "interrupted": RunState.interrupted,
}


#: a finite float (no NaN or infinity), checked by pydantic's core while parsing
Finite = Annotated[float, PydField(allow_inf_nan=False)]
#: an [x, y] point in metres
Point = tuple[Finite, Finite]
#: a tracked person [id, x, y, vx, vy] (m, m/s)
PersonRow = tuple[Finite, Finite, Finite, Finite, Finite]


class SampleIn(BaseModel):
    """One control step as the agent sends it (docs/robot-link.md, ``Sample``).

    ``groups`` (polygons of [x, y]), ``people`` ([id, x, y, vx, vy] rows) and ``scan``
    ([x, y] rows) are typed down to the number, so pydantic's core checks them (row widths,
    finite numbers) in the same pass that parses the JSON: no Python validator runs per
    sample (this is the telemetry hot path); a bad value is a 422 naming its place, e.g.
    ``samples.3.groups.0.5.1``. ``people`` None is read as no people. ``people_truth``: the
    simulator's people (ground truth, same rows); None (or absent, as in batches from agents
    before it existed) where the robot has no ground truth.
    """

    k: int = PydField(ge=0)
    t_s: float
    pose: tuple[float, float, float]
    vel: tuple[float, float]
    cmd: tuple[float, float] | None  # None: not recorded (an imported bag without /cmd_vel)
    cmd_kind: CmdKind
    step_ms: float | None = None
    groups: list[list[Point]] = []
    people: list[PersonRow] | None = None
    people_truth: list[PersonRow] | None = None
    scan: list[Point] | None = None


class EventIn(BaseModel):
    t_s: float
    kind: EventKind
    detail: str = PydField(default="", max_length=2000)


class TelemetryBatchIn(BaseModel):
    """A telemetry batch: ``seq`` counts the run's batches from 0 without gaps."""

    run_id: str = PydField(min_length=1, max_length=64)
    seq: int = PydField(ge=0)
    samples: list[SampleIn] = PydField(default=[], max_length=100_000)
    events: list[EventIn] = PydField(default=[], max_length=10_000)
