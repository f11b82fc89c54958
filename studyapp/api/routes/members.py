"""A study's members: list (any member), add or change a role, remove (owners and admins).

Membership is per study key (every version); the last owner stays (409), see
:mod:`studyapp.services.memberships`. The console's member forms call the same services.
"""

from __future__ import annotations

from fastapi import APIRouter, Response

from studyapp.api.deps import Reader, SessionDep, StudyManager, actor_of
from studyapp.models import DbId, StudyMemberCreate, StudyMemberPublic
from studyapp.services import memberships as svc

router = APIRouter(prefix="/api/studies/{study_id}/members", tags=["members"])


@router.get("")
def list_members(study_id: DbId, session: SessionDep, _user: Reader) -> list[StudyMemberPublic]:
    return svc.list_members(session=session, study_id=study_id)


@router.put("")
def set_member(study_id: DbId, body: StudyMemberCreate, session: SessionDep,
               user: StudyManager) -> StudyMemberPublic:
    """Add the account with ``role``, or change its role (audited)."""
    return svc.set_member(session=session, study_id=study_id, data=body, actor=actor_of(user))


@router.delete("/{experimenter_id}", status_code=204)
def remove_member(study_id: DbId, experimenter_id: DbId, session: SessionDep,
                  user: StudyManager) -> Response:
    svc.remove_member(session=session, study_id=study_id, experimenter_id=experimenter_id,
                      actor=actor_of(user))
    return Response(status_code=204)
