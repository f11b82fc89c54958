"""Matching-simulation jobs of a study: start, list, status, cancel
(:mod:`studyapp.services.simjobs`). Study-scoped: members read, observers cannot start or
cancel (the membership check of every study route)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, FastAPI, Request

from studyapp.api.deps import Reader, SessionDep, SettingsDep, Writer, actor_of
from studyapp.core.db import Database
from studyapp.models import DbId
from studyapp.models.simjobs import SimJobCreate, SimJobPublic
from studyapp.services import simjobs as svc

router = APIRouter(prefix="/api/studies/{study_id}/simjobs", tags=["simulation"])


def workers_of(app: FastAPI) -> svc.Workers:
    """The app's :class:`~studyapp.services.simjobs.Workers` (``app.state.simjobs``; made on
    first use when the lifespan did not run, e.g. a TestClient used without ``with``)."""
    state = app.state
    if getattr(state, "simjobs", None) is None:
        state.simjobs = svc.Workers(state.settings)
    workers: svc.Workers = state.simjobs
    return workers


def start_up(app: FastAPI, database: Database) -> svc.Workers:
    """The app's start-up hook: its workers, after :func:`studyapp.services.simjobs.recover`
    resumed or failed the jobs whose worker is gone."""
    workers = workers_of(app)
    for job_id, what in svc.recover(database=database, workers=workers):
        print(f"simulation job {job_id}: {what}", flush=True)
    return workers


def get_workers(request: Request) -> svc.Workers:
    return workers_of(request.app)


WorkersDep = Annotated[svc.Workers, Depends(get_workers)]


@router.get("")
def list_jobs(study_id: DbId, session: SessionDep, _user: Reader) -> list[SimJobPublic]:
    return [svc.to_public(j) for j in svc.list_jobs(session=session, study_id=study_id)]


@router.post("", status_code=201)
def start_job(*, study_id: DbId, body: SimJobCreate, session: SessionDep, user: Writer,
              settings: SettingsDep, workers: WorkersDep) -> SimJobPublic:
    return svc.to_public(svc.start_job(session=session, study_id=study_id, data=body,
                                       actor=actor_of(user), settings=settings,
                                       workers=workers))


@router.get("/{job_id}")
def get_job(study_id: DbId, job_id: DbId, session: SessionDep, _user: Reader) -> SimJobPublic:
    return svc.to_public(svc.get_job(session=session, study_id=study_id, job_id=job_id))


@router.post("/{job_id}/cancel")
def cancel_job(study_id: DbId, job_id: DbId, session: SessionDep, _user: Writer) -> SimJobPublic:
    return svc.to_public(svc.cancel_job(session=session, study_id=study_id, job_id=job_id))
