"""Trials: read, mark (running, completed, aborted, interrupted; outcome, notes)."""

from __future__ import annotations

from fastapi import APIRouter

from studyapp.api.deps import Reader, SessionDep, Writer, actor_of
from studyapp.models import DbId, TrialPublic, TrialUpdate
from studyapp.services import sessions as svc

router = APIRouter(prefix="/api/trials", tags=["trials"])


@router.get("/{trial_id}")
def get_trial(trial_id: DbId, session: SessionDep, _user: Reader) -> TrialPublic:
    return TrialPublic.model_validate(svc.get_trial(session=session, trial_id=trial_id))


@router.patch("/{trial_id}")
def mark_trial(trial_id: DbId, body: TrialUpdate, session: SessionDep, user: Writer) -> TrialPublic:
    return TrialPublic.model_validate(svc.mark_trial(session=session, trial_id=trial_id, data=body,
                                                     actor=actor_of(user)))
