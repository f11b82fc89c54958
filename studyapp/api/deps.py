"""Dependencies of the JSON API.

- :data:`SettingsDep`, :data:`DatabaseDep`: the app's settings and :class:`Database`.
- :data:`SessionDep`: a database session for the request, opened on the event loop; a write
  session (``BEGIN IMMEDIATE`` + the write lock on SQLite) for POST/PUT/PATCH/DELETE, a read
  session otherwise; closed as soon as the route returns (``scope="function"``).
- :func:`signed_in_experimenter` (:data:`SignedIn`): the active experimenter of the login
  cookie or ``None``; the one login check, shared with the console's dependencies.
- :data:`CurrentExperimenter`: the signed-in experimenter, 401 without one; a
  cookie-authenticated unsafe request must also send the session's CSRF token in the
  ``X-CSRF-Token`` header (403 otherwise).
- :func:`require_role`: ``Depends(require_role(Role.admin))`` -> 403 for other roles.
  Roles: ``admin`` everything; ``experimenter`` everything but accounts; ``observer`` reads.
"""

from __future__ import annotations

from collections.abc import AsyncIterator, Callable
from typing import Annotated

from fastapi import Depends, Request
from sqlmodel import Session

from studyapp.core.config import Settings
from studyapp.core.db import Database
from studyapp.core.security import CSRF_HEADER, session_user_id, verify_csrf
from studyapp.errors import Forbidden, NotFound, Unauthorized
from studyapp.models import Experimenter, Role
from studyapp.services.experimenters import get_experimenter

_SAFE = {"GET", "HEAD", "OPTIONS"}


def get_settings(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


def get_database(request: Request) -> Database:
    database: Database = request.app.state.database
    return database


SettingsDep = Annotated[Settings, Depends(get_settings)]
DatabaseDep = Annotated[Database, Depends(get_database)]


async def get_db(request: Request, database: DatabaseDep) -> AsyncIterator[Session]:
    """The request's session, opened on the event loop (no thread hop).

    Unsafe requests on SQLite first queue on an asyncio lock (waiting costs no worker thread,
    so queued writes never starve the threadpool), then take the write lock
    (:meth:`Database.write_async`). The session closes when the route returns.
    """
    if request.method in _SAFE:
        with database.read() as session:
            yield session
        return
    if database.is_sqlite:
        async with database.loop_write_queue(), database.write_async() as session:
            yield session
    else:
        async with database.write_async() as session:
            yield session


SessionDep = Annotated[Session, Depends(get_db, scope="function")]


def signed_in_experimenter(request: Request, database: DatabaseDep) -> Experimenter | None:
    """The active experimenter of the request's login session, or ``None``.

    The one login check of the app: the JSON API (:data:`CurrentExperimenter`, 401) and the
    console (:data:`studyapp.web.deps.CurrentUser`, 303 to ``/login``) both build on it. A
    cookie naming an unknown or deactivated account is cleared.
    """
    uid = session_user_id(request)
    if uid is None:
        return None
    with database.read() as session:
        try:
            user: Experimenter | None = get_experimenter(session=session, experimenter_id=uid)
        except NotFound:
            user = None
    if user is None or not user.active:
        request.session.clear()
        return None
    return user


SignedIn = Annotated[Experimenter | None, Depends(signed_in_experimenter)]


def current_experimenter(request: Request, user: SignedIn) -> Experimenter:
    """The signed-in experimenter (401 without one); an unsafe request must also send the
    session's CSRF token in the ``X-CSRF-Token`` header (403)."""
    if user is None:
        raise Unauthorized("log in first (POST /api/auth/login)")
    if request.method not in _SAFE:
        verify_csrf(request, request.headers.get(CSRF_HEADER))
    return user


CurrentExperimenter = Annotated[Experimenter, Depends(current_experimenter)]


def require_role(*roles: Role) -> Callable[[Experimenter], Experimenter]:
    """A dependency returning the current experimenter if their role is in ``roles``."""

    def check(user: CurrentExperimenter) -> Experimenter:
        if user.role not in roles:
            raise Forbidden(f"needs role {' or '.join(r.value for r in roles)}")
        return user

    return check


Writer = Annotated[Experimenter, Depends(require_role(Role.admin, Role.experimenter))]
Admin = Annotated[Experimenter, Depends(require_role(Role.admin))]
Reader = CurrentExperimenter


def actor_of(user: Experimenter) -> str:
    """The audit-log actor string of an experimenter (JSON API and console alike)."""
    return f"experimenter:{user.username}"


def client_ip(request: Request) -> str:
    return request.client.host if request.client else "unknown"
