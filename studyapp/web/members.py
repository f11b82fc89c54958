"""Console member management on a study page (its owners and admins): add an account with a
role, change a member's role, remove a member.

The membership check of the request (:func:`studyapp.api.deps.study_permissions`) decides:
without ``manage`` the POST answers 403 (:data:`studyapp.web.deps.StudyManager`; the page
shows no member forms). Each route
calls one service of :mod:`studyapp.services.memberships` (the last owner rule lives there:
its 409 is shown as the HTML error page) and redirects to the study page (303).
"""

from __future__ import annotations

from fastapi import APIRouter, HTTPException
from fastapi.responses import Response

from studyapp.errors import Conflict, FormError, NotFound
from studyapp.models import DbId, Experimenter, StudyMemberCreate, StudyRole
from studyapp.services import memberships
from studyapp.web.deps import CheckedForm, DatabaseDep, StudyManager, actor
from studyapp.web.forms import parse_choice, parse_id
from studyapp.web.responses import http_error, see_other

router = APIRouter()


def _set(user: Experimenter, database: DatabaseDep, study_id: DbId, experimenter_id: DbId,
         role: StudyRole) -> Response:
    try:
        with database.write() as session:
            memberships.set_member(session=session, study_id=study_id, actor=actor(user),
                                   data=StudyMemberCreate(experimenter_id=experimenter_id,
                                                          role=role))
    except (NotFound, Conflict) as exc:
        raise http_error(exc) from exc
    return see_other(f"/console/studies/{study_id}#members")


def _parsed(form: CheckedForm, *, with_id: bool) -> tuple[int, StudyRole]:
    try:
        ident = parse_id(form, "experimenter_id") if with_id else 0
        return ident, parse_choice(form, "role", StudyRole)
    except FormError as exc:
        raise HTTPException(status_code=422, detail=exc.message) from exc


@router.post("/console/studies/{study_id}/members")
def member_add(study_id: DbId, user: StudyManager, database: DatabaseDep,
               form: CheckedForm) -> Response:
    ident, role = _parsed(form, with_id=True)
    return _set(user, database, study_id, ident, role)


@router.post("/console/studies/{study_id}/members/{experimenter_id}/role")
def member_role(study_id: DbId, experimenter_id: DbId, user: StudyManager,
                database: DatabaseDep, form: CheckedForm) -> Response:
    _ident, role = _parsed(form, with_id=False)
    return _set(user, database, study_id, experimenter_id, role)


@router.post("/console/studies/{study_id}/members/{experimenter_id}/remove")
def member_remove(study_id: DbId, experimenter_id: DbId, user: StudyManager,
                  database: DatabaseDep, form: CheckedForm) -> Response:
    try:
        with database.write() as session:
            memberships.remove_member(session=session, study_id=study_id,
                                      experimenter_id=experimenter_id, actor=actor(user))
    except (NotFound, Conflict) as exc:
        raise http_error(exc) from exc
    return see_other(f"/console/studies/{study_id}#members")
