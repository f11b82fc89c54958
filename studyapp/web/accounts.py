"""Console accounts page (admins): list, create, change role, deactivate / reactivate.

Each POST calls one service of :mod:`studyapp.services.experimenters` (the last active admin
rule lives there: its 409 is shown as the HTML error page) and redirects back (303).
"""

from __future__ import annotations

import math
from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, Request
from fastapi.responses import HTMLResponse, Response

from studyapp.core.security import csrf_token
from studyapp.errors import Conflict, FormError, NotFound
from studyapp.models import DbId, Experimenter, ExperimenterUpdate, Role
from studyapp.services import accounts as accounts_svc
from studyapp.services import experimenters as experimenters_svc
from studyapp.web.deps import CheckedForm, CurrentUser, DatabaseDep, actor
from studyapp.web.forms import parse_account_create, parse_choice, text
from studyapp.web.pages import AccountRow, AccountsPage
from studyapp.web.render import render
from studyapp.web.responses import form_errors, http_error, see_other

router = APIRouter()
ACCOUNTS_URL = "/console/accounts"


def current_admin(user: CurrentUser) -> Experimenter:
    """The logged-in experimenter if an admin; 403 otherwise."""
    if user.role is not Role.admin:
        raise HTTPException(status_code=403, detail="only admins manage accounts")
    return user


CurrentAdmin = Annotated[Experimenter, Depends(current_admin)]


def accounts_page(request: Request, user: Experimenter, database: DatabaseDep, *,
                  errors: dict[str, str] | None = None,
                  values: dict[str, str] | None = None) -> AccountsPage:
    """The accounts page's context."""
    settings = request.app.state.settings
    with database.read() as session:
        last = accounts_svc.last_logins(session=session)
        rows = []
        for a in experimenters_svc.list_experimenters(session=session):
            lock = experimenters_svc.login_lock(session=session, settings=settings,
                                                username=a.username)
            rows.append(AccountRow(
                id=a.id or 0, username=a.username, role=a.role.value, active=a.active,
                last_login=last[a.id].isoformat(timespec="seconds") if a.id in last else "",
                failed_logins=lock.failures, locked_min=math.ceil(lock.locked_s / 60)))
    return AccountsPage(user=user.username, csrf_token=csrf_token(request), accounts=rows,
                        errors=errors or {}, values=values or {})


@router.get(ACCOUNTS_URL, response_class=HTMLResponse)
def accounts(request: Request, user: CurrentAdmin, database: DatabaseDep) -> HTMLResponse:
    return render(request, accounts_page(request, user, database))


@router.post(ACCOUNTS_URL, response_class=HTMLResponse)
def account_create(request: Request, user: CurrentAdmin, database: DatabaseDep,
                   form: CheckedForm) -> Response:
    try:
        data = parse_account_create(form)
        with database.write() as session:
            experimenters_svc.create_experimenter(session=session, data=data, actor=actor(user))
    except (FormError, Conflict) as exc:
        page = accounts_page(request, user, database,
                             errors=form_errors(exc, conflict_field="username"),
                             values={"username": text(form, "username"),
                                     "role": text(form, "role")})
        return render(request, page, status_code=409 if isinstance(exc, Conflict) else 422)
    return see_other(ACCOUNTS_URL)


def _update(user: Experimenter, database: DatabaseDep, experimenter_id: DbId,
            data: ExperimenterUpdate) -> Response:
    try:
        with database.write() as session:
            experimenters_svc.update_experimenter(session=session, experimenter_id=experimenter_id,
                                                  data=data, actor=actor(user))
    except (NotFound, Conflict) as exc:  # the last active admin: 409 as the error page
        raise http_error(exc) from exc
    return see_other(ACCOUNTS_URL)


@router.post(ACCOUNTS_URL + "/{experimenter_id}/role")
def account_role(experimenter_id: DbId, user: CurrentAdmin, database: DatabaseDep,
                 form: CheckedForm) -> Response:
    try:
        role = parse_choice(form, "role", Role)
    except FormError as exc:
        raise HTTPException(status_code=422, detail=exc.message) from exc
    return _update(user, database, experimenter_id, ExperimenterUpdate(role=role))


@router.post(ACCOUNTS_URL + "/{experimenter_id}/active")
def account_active(experimenter_id: DbId, user: CurrentAdmin, database: DatabaseDep,
                   form: CheckedForm) -> Response:
    """``active=yes`` reactivates, ``active=no`` deactivates (its login sessions end)."""
    raw = text(form, "active")
    if raw not in ("yes", "no"):
        raise HTTPException(status_code=422, detail=f"active: yes or no, got {raw!r}")
    return _update(user, database, experimenter_id, ExperimenterUpdate(active=raw == "yes"))


@router.post(ACCOUNTS_URL + "/{experimenter_id}/unlock")
def account_unlock(experimenter_id: DbId, user: CurrentAdmin, database: DatabaseDep,
                   form: CheckedForm) -> Response:
    """End the account's login throttling now (its failed logins cleared; audited)."""
    try:
        with database.write() as session:
            experimenters_svc.unlock_login(session=session, experimenter_id=experimenter_id,
                                           actor=actor(user))
    except NotFound as exc:
        raise http_error(exc) from exc
    return see_other(ACCOUNTS_URL)
