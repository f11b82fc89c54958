"""Matching-simulation jobs (:mod:`analysis.matching` run in a background worker process).

One row per job; its results live in the job's folder ``out_dir`` (under the app's data
folder). ``study_key`` ties the job to every version of its study (one live job per key);
``study_id`` is the version whose protocol it runs. Progress (``done`` / ``total`` runs,
``phase``) and ``heartbeat_at`` are written by the worker; ``pid`` is the worker's process.
"""

import datetime as dt
from enum import StrEnum
from typing import Literal

from pydantic import BaseModel
from sqlmodel import Field, SQLModel

from studyapp.models.common import _time_field


class SimJobStatus(StrEnum):
    queued = "queued"
    running = "running"
    done = "done"
    cancelled = "cancelled"
    failed = "failed"


LIVE_JOB_STATES = frozenset({SimJobStatus.queued, SimJobStatus.running})


class SimJobCreate(SQLModel):
    """The start form: seeds per planner x scenario x starting-position rotation, benchmark
    trials per scene x task (0: field simulation only), the benchmark's scenes (``auto``:
    ETH/UCY when the data is present, else the synthetic scene; ``synthetic``: always it), and
    ``camera``: the sim field robot also has the simulated camera tracker
    (:data:`planners.camera.FIELD_CAMERA`), so planners on tracked people (crowdattn-rl) see
    people as the field robot's camera gives them (:attr:`analysis.matching.MatchingConfig.
    camera`)."""

    seeds: int = Field(default=5, ge=1, le=50)
    bench_trials: int = Field(default=1, ge=0, le=50)
    bench_source: Literal["auto", "synthetic"] = "auto"
    camera: bool = False


class SimJob(SQLModel, table=True):
    """One matching-simulation job."""

    __tablename__ = "sim_job"

    id: int | None = Field(default=None, primary_key=True)
    study_id: int = Field(foreign_key="study.id", index=True)
    study_key: str = Field(max_length=32, index=True)
    status: SimJobStatus = SimJobStatus.queued
    phase: str = Field(default="", max_length=16)
    done: int = 0
    total: int = 0
    seeds: int = 5
    bench_trials: int = 1
    bench_source: str = Field(default="auto", max_length=16)
    camera: bool = False
    synthetic: bool = False
    out_dir: str = Field(default="", max_length=1000)
    pid: int | None = None
    attempts: int = 0
    cancel_requested: bool = False
    message: str = Field(default="", max_length=2000)
    error: str = Field(default="", max_length=4000)
    created_by: str = Field(default="", max_length=200)
    created_at: dt.datetime = _time_field()
    started_at: dt.datetime | None = _time_field(nullable=True)
    heartbeat_at: dt.datetime | None = _time_field(nullable=True)
    finished_at: dt.datetime | None = _time_field(nullable=True)


class SimSummaryRow(BaseModel):
    """One row of a job's ``summary.csv`` (:data:`analysis.matching.SUMMARY_COLUMNS`)."""

    part: str
    planner: str
    runs_as: str
    scenario: str
    n: int
    SR: float
    collisions: int
    timeouts: int
    MinD_m: float | None
    PL_m: float | None
    duration_s: float | None
    step_ms: float | None


class SimJobPublic(SQLModel):
    id: int
    study_id: int
    status: SimJobStatus
    phase: str
    done: int
    total: int
    seeds: int
    bench_trials: int
    bench_source: str
    camera: bool
    synthetic: bool
    attempts: int
    cancel_requested: bool
    message: str
    error: str
    created_by: str
    created_at: dt.datetime
    started_at: dt.datetime | None
    finished_at: dt.datetime | None
    summary: list[SimSummaryRow] = Field(default_factory=list)
