"""Experimenter accounts (admin only)."""

from __future__ import annotations

from fastapi import APIRouter
from pydantic import BaseModel

from studyapp.api.deps import Admin, SessionDep, actor_of
from studyapp.models import DbId, ExperimenterCreate, ExperimenterPublic, ExperimenterUpdate
from studyapp.services import experimenters as svc

router = APIRouter(prefix="/api/experimenters", tags=["experimenters"])


class LoginUnlocked(BaseModel):
    """The answer of an unlock: how many stored failed logins were cleared."""

    cleared: int


@router.get("")
def list_experimenters(session: SessionDep, _user: Admin) -> list[ExperimenterPublic]:
    return [ExperimenterPublic.model_validate(u) for u in svc.list_experimenters(session=session)]


@router.post("", status_code=201)
def create_experimenter(body: ExperimenterCreate, session: SessionDep,
                        user: Admin) -> ExperimenterPublic:
    return ExperimenterPublic.model_validate(
        svc.create_experimenter(session=session, data=body, actor=actor_of(user)))


@router.patch("/{experimenter_id}")
def update_experimenter(experimenter_id: DbId, body: ExperimenterUpdate, session: SessionDep,
                        user: Admin) -> ExperimenterPublic:
    return ExperimenterPublic.model_validate(svc.update_experimenter(
        session=session, experimenter_id=experimenter_id, data=body, actor=actor_of(user)))


@router.post("/{experimenter_id}/unlock")
def unlock_login(experimenter_id: DbId, session: SessionDep, user: Admin) -> LoginUnlocked:
    """End the account's login throttling now (its failed logins are cleared; audited)."""
    return LoginUnlocked(cleared=svc.unlock_login(session=session, experimenter_id=experimenter_id,
                                                  actor=actor_of(user)))
