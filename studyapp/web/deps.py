"""Dependencies of the HTML routes: database, logged-in experimenter, CSRF-checked forms.

- :data:`DatabaseDep`: the app's :class:`~studyapp.core.db.Database` (the JSON API's); a
  route opens ``with database.read() as session`` / ``database.write()`` itself.

- :data:`CurrentUser`: the logged-in experimenter; without a login session a console page
  answers ``303 See Other`` to ``/login?next=<path>`` (the JSON API answers 401 instead).
- :data:`CurrentWriter`: as :data:`CurrentUser`, 403 for the read-only ``observer`` role.
- :data:`StudyWriter`: as :data:`CurrentUser`, 403 unless the user may change the study the
  request names (:func:`studyapp.api.deps.study_permissions`: the pages that only hold a
  write form, such as the protocol editor, answer an observer with 403);
  :data:`StudyManager`: 403 unless they manage its members.
- :data:`CheckedForm`: the POSTed form after :func:`studyapp.core.security.verify_csrf`; a
  missing or wrong ``csrf_token`` field answers 403 before anything else runs.
"""

from __future__ import annotations

from typing import Annotated
from urllib.parse import quote

from fastapi import Depends, HTTPException, Request
from starlette.datastructures import FormData

from studyapp.api.deps import (
    DatabaseDep,
    SignedIn,
    actor_of,
    end_login,
    study_permissions,
    study_role_guard,
)
from studyapp.core.security import csrf_token, verify_csrf
from studyapp.errors import Forbidden
from studyapp.models import Experimenter, Role

__all__ = ["CheckedForm", "CurrentUser", "CurrentWriter", "DatabaseDep", "StudyManager",
           "StudyWriter", "actor", "checked_form", "current_user", "current_writer",
           "end_login", "page_csrf", "safe_next", "study_manager", "study_permissions",
           "study_writer"]


def _login_redirect(request: Request) -> HTTPException:
    target = request.url.path
    if request.method == "GET" and request.url.query:
        target += "?" + request.url.query
    return HTTPException(status_code=303, headers={"Location": f"/login?next={quote(target)}"})


def current_user(request: Request, user: SignedIn) -> Experimenter:
    """The signed-in experimenter (:func:`studyapp.api.deps.signed_in_experimenter`), or a
    303 redirect to ``/login``."""
    if user is None:
        raise _login_redirect(request)
    return user


CurrentUser = Annotated[Experimenter, Depends(current_user)]


def current_writer(user: CurrentUser) -> Experimenter:
    """The logged-in experimenter if allowed to change things (admin, experimenter): an
    ``observer`` gets 403 on every console POST."""
    if user.role not in (Role.admin, Role.experimenter):
        raise HTTPException(status_code=403, detail="observers cannot change the study")
    return user


CurrentWriter = Annotated[Experimenter, Depends(current_writer)]


#: the logged-in experimenter if they may change the study the request names (the membership
#: check's decision for this request); 403 otherwise
study_writer = study_role_guard(current_user)


StudyWriter = Annotated[Experimenter, Depends(study_writer)]


#: the logged-in experimenter if they manage the members of the study the request names
study_manager = study_role_guard(current_user, manage=True)


StudyManager = Annotated[Experimenter, Depends(study_manager)]


#: the audit-log actor of a console action (the JSON API's function)
actor = actor_of


async def checked_form(request: Request) -> FormData:
    """The request's form, after the CSRF check (403 when the token is missing or wrong)."""
    form = await request.form()
    token = form.get("csrf_token")
    try:
        verify_csrf(request, token if isinstance(token, str) else None)
    except Forbidden as exc:
        raise HTTPException(status_code=403, detail=exc.message) from exc
    return form


CheckedForm = Annotated[FormData, Depends(checked_form)]


def page_csrf(request: Request) -> str:
    """The session's CSRF token for the forms of the page being rendered."""
    return csrf_token(request)


def safe_next(url: str | None) -> str:
    """A same-site path to go to after login (anything else -> ``/console``)."""
    if not url or not url.startswith("/") or url.startswith("//") or "\\" in url:
        return "/console"
    return url
