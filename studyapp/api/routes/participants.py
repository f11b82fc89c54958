"""Participants: register (returns the rating token once), read, edit, withdraw."""

from __future__ import annotations

from fastapi import APIRouter

from studyapp.api.deps import Reader, SessionDep, Writer, actor_of
from studyapp.models import (
    DbId,
    ParticipantCreate,
    ParticipantPublic,
    ParticipantRegistered,
    ParticipantUpdate,
    Withdrawal,
)
from studyapp.services import participants as svc

router = APIRouter(prefix="/api/participants", tags=["participants"])


@router.get("")
def list_participants(session: SessionDep, _user: Reader,
                      study_id: DbId | None = None) -> list[ParticipantPublic]:
    return [ParticipantPublic.model_validate(p)
            for p in svc.list_participants(session=session, study_id=study_id)]


@router.post("", status_code=201)
def register(body: ParticipantCreate, session: SessionDep, user: Writer) -> ParticipantRegistered:
    p, token = svc.register_participant(session=session, data=body, actor=actor_of(user))
    return ParticipantRegistered(**ParticipantPublic.model_validate(p).model_dump(), token=token)


@router.get("/{participant_id}")
def get_participant(participant_id: DbId, session: SessionDep, _user: Reader) -> ParticipantPublic:
    return ParticipantPublic.model_validate(svc.get_participant(session=session,
                                                                participant_id=participant_id))


@router.patch("/{participant_id}")
def update_participant(participant_id: DbId, body: ParticipantUpdate, session: SessionDep,
                       user: Writer) -> ParticipantPublic:
    return ParticipantPublic.model_validate(svc.update_participant(
        session=session, participant_id=participant_id, data=body, actor=actor_of(user)))


@router.post("/{participant_id}/withdraw")
def withdraw(participant_id: DbId, body: Withdrawal, session: SessionDep,
             user: Writer) -> ParticipantPublic:
    return ParticipantPublic.model_validate(svc.withdraw_participant(
        session=session, participant_id=participant_id, mode=body.mode, reason=body.reason,
        actor=actor_of(user)))
