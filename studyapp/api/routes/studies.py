"""Studies: list, create, read, edit (a frozen study gets a new version), balance."""

from __future__ import annotations

from fastapi import APIRouter

from studyapp.api.deps import Reader, SessionDep, Writer, actor_of
from studyapp.models import BalancePublic, DbId, StudyCreate, StudyPublic, StudyUpdate
from studyapp.services import memberships
from studyapp.services import sessions as session_svc
from studyapp.services import studies as svc

router = APIRouter(prefix="/api/studies", tags=["studies"])


@router.get("")
def list_studies(session: SessionDep, user: Reader,
                 all_versions: bool = False) -> list[StudyPublic]:
    keys = memberships.visible_keys(session=session, user=user)
    return [svc.to_public(s) for s in svc.list_studies(session=session,
                                                       latest_only=not all_versions, keys=keys)]


@router.post("", status_code=201)
def create_study(body: StudyCreate, session: SessionDep, user: Writer) -> StudyPublic:
    return svc.to_public(svc.create_study(session=session, data=body, actor=actor_of(user),
                                          owner_id=user.id))


@router.get("/{study_id}")
def get_study(study_id: DbId, session: SessionDep, _user: Reader) -> StudyPublic:
    return svc.to_public(svc.get_study(session=session, study_id=study_id))


@router.patch("/{study_id}")
def edit_study(study_id: DbId, body: StudyUpdate, session: SessionDep, user: Writer) -> StudyPublic:
    return svc.to_public(svc.edit_study(session=session, study_id=study_id, data=body,
                                        actor=actor_of(user)))


@router.get("/{study_id}/versions")
def list_versions(study_id: DbId, session: SessionDep, _user: Reader) -> list[StudyPublic]:
    key = svc.get_study(session=session, study_id=study_id).key
    return [svc.to_public(s) for s in svc.list_versions(session=session, key=key)]


@router.get("/{study_id}/balance")
def balance(study_id: DbId, session: SessionDep, _user: Reader) -> BalancePublic:
    return session_svc.balance(session=session, study_id=study_id)
