"""Experimenter console routes (HTML): login, logout, dashboard; the router of the console.

Every page needs a login (else 303 to ``/login``); every POST carries ``csrf_token`` (else
403). A route parses the form, calls one service inside ``database.write()`` and redirects
(303) to the page showing the result; a form that does not parse is shown again with its
errors (422). The study, participant and session pages live in :mod:`studyapp.web.studies`,
:mod:`studyapp.web.participants` and :mod:`studyapp.web.sessions`, the accounts page in
:mod:`studyapp.web.accounts`, member management in :mod:`studyapp.web.members`;
:data:`router` holds them all.
"""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response

from studyapp.api.deps import client_ip as client_ip_of
from studyapp.api.deps import signed_in_experimenter
from studyapp.core.security import csrf_token, login_session
from studyapp.errors import LoginLocked, Unauthorized
from studyapp.services import accounts as accounts_svc
from studyapp.services import experimenters as experimenters_svc
from studyapp.services import memberships
from studyapp.web import views
from studyapp.web.accounts import router as accounts_router
from studyapp.web.deps import CheckedForm, CurrentUser, DatabaseDep, end_login, safe_next
from studyapp.web.forms import text
from studyapp.web.members import router as members_router
from studyapp.web.pages import DashboardPage, LoginPage
from studyapp.web.participants import router as participants_router
from studyapp.web.render import render
from studyapp.web.responses import see_other
from studyapp.web.sessions import router as sessions_router
from studyapp.web.studies import router as studies_router

router = APIRouter()


@router.get("/", include_in_schema=False)
def root() -> RedirectResponse:
    return see_other("/console")


@router.get("/login", response_class=HTMLResponse)
def login_page(request: Request, next: str = "/console") -> HTMLResponse:
    return render(request, LoginPage(csrf_token=csrf_token(request), next_url=safe_next(next)))


@router.post("/login", response_class=HTMLResponse)
def login(request: Request, database: DatabaseDep, form: CheckedForm) -> Response:
    username = text(form, "username")
    password = form.get("password")
    next_url = safe_next(text(form, "next"))
    client_ip = client_ip_of(request)
    me = signed_in_experimenter(request, database)  # a device signed in already
    try:
        with database.write() as session:
            user = experimenters_svc.authenticate(
                session=session,
                settings=request.app.state.settings,
                username=username,
                password=password if isinstance(password, str) else "",
                client_ip=client_ip,
                signed_in=me.username if me else None,
            )
            key = accounts_svc.open_login(session=session, experimenter_id=user.id or 0,
                                          client_ip=client_ip,
                                          user_agent=request.headers.get("user-agent", ""))
    except (Unauthorized, LoginLocked) as exc:
        page = LoginPage(
            csrf_token=csrf_token(request), next_url=next_url, username=username,
            error=exc.message,
        )
        resp = render(request, page, status_code=exc.status_code)
        if isinstance(exc, LoginLocked):
            resp.headers["Retry-After"] = str(int(exc.retry_after_s) + 1)
        return resp
    login_session(request, key)
    return see_other(next_url)


@router.post("/logout")
def logout(request: Request, user: CurrentUser, form: CheckedForm,
           database: DatabaseDep) -> RedirectResponse:
    end_login(request, database)
    return see_other("/login")


@router.get("/console", response_class=HTMLResponse)
def dashboard(request: Request, user: CurrentUser, database: DatabaseDep) -> HTMLResponse:
    with database.read() as session:
        rows = views.study_rows(session=session,
                                keys=memberships.visible_keys(session=session, user=user))
    return render(
        request, DashboardPage(user=user.username, csrf_token=csrf_token(request), studies=rows)
    )


router.include_router(studies_router)
router.include_router(participants_router)
router.include_router(sessions_router)
router.include_router(accounts_router)
router.include_router(members_router)
