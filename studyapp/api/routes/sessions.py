"""Sessions: start (counterbalancing row, groups, blocks, trials), read, change status,
reopen (admins)."""

from __future__ import annotations

from fastapi import APIRouter

from studyapp.api.deps import Admin, Reader, SessionDep, Writer, actor_of
from studyapp.models import (
    DbId,
    ParticipantProgress,
    SessionCreate,
    SessionDetail,
    SessionPublic,
    SessionReopen,
    SessionUpdate,
)
from studyapp.services import sessions as svc

router = APIRouter(prefix="/api/sessions", tags=["sessions"])


@router.get("")
def list_sessions(session: SessionDep, _user: Reader,
                  study_id: DbId | None = None) -> list[SessionPublic]:
    return [SessionPublic.model_validate(s)
            for s in svc.list_sessions(session=session, study_id=study_id)]


@router.post("", status_code=201)
def start_session(body: SessionCreate, session: SessionDep, user: Writer) -> SessionDetail:
    s = svc.start_session(session=session, data=body, actor=actor_of(user))
    return svc.session_detail(session=session, session_id=s.id or 0)


@router.get("/{session_id}")
def get_session(session_id: DbId, session: SessionDep, _user: Reader) -> SessionDetail:
    return svc.session_detail(session=session, session_id=session_id)


@router.get("/{session_id}/progress")
def get_progress(session_id: DbId, session: SessionDep, _user: Reader) -> list[ParticipantProgress]:
    return svc.session_progress(session=session, session_id=session_id)


@router.patch("/{session_id}")
def update_session(session_id: DbId, body: SessionUpdate, session: SessionDep,
                   user: Writer) -> SessionPublic:
    return SessionPublic.model_validate(svc.update_session(session=session, session_id=session_id,
                                                           data=body, actor=actor_of(user)))


@router.post("/{session_id}/reopen")
def reopen_session(session_id: DbId, body: SessionReopen, session: SessionDep,
                   user: Admin) -> SessionPublic:
    """An admin reopens an ended (completed or aborted) session: back to ``running``, the
    reason audited (the console's reopen calls the same service); 409 for a session that
    has not ended, 403 for other roles."""
    return SessionPublic.model_validate(svc.reopen_session(
        session=session, session_id=session_id, reason=body.reason, actor=actor_of(user)))
