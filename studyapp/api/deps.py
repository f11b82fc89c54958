"""Dependencies of the JSON API.

- :data:`SettingsDep`, :data:`DatabaseDep`: the app's settings and :class:`Database`.
- :data:`SessionDep`: a database session for the request, opened on the event loop; a write
  session (``BEGIN IMMEDIATE`` + the write lock on SQLite) for POST/PUT/PATCH/DELETE, a read
  session otherwise; closed as soon as the route returns (``scope="function"``). An
  ``async def`` route runs its database work with :func:`off_loop` (in a worker thread).
- :func:`signed_in_experimenter` (:data:`SignedIn`): the active experimenter of the login
  cookie or ``None``; the one login check, shared with the console's dependencies.
- :data:`CurrentExperimenter`: the signed-in experimenter, 401 without one; a
  cookie-authenticated unsafe request must also send the session's CSRF token in the
  ``X-CSRF-Token`` header (403 otherwise).
- :func:`require_role`: ``Depends(require_role(Role.admin))`` -> 403 for other roles.
  Roles: ``admin`` everything; ``experimenter`` everything but accounts; ``observer`` reads.
- :func:`study_access`: the per-study membership check, added to every study-scoped router
  in :func:`studyapp.main.create_app`: the study behind the id a route names (path, query or
  JSON body ``study_id``) must be one the user is a member of (404 otherwise), with a
  non-observer role for unsafe methods (403), see :mod:`studyapp.services.memberships`;
  :func:`study_permissions` hands the same decision to the console's pages;
  :data:`StudyManager` (and the console's ``StudyWriter`` / ``StudyManager``) refuse with it.
"""

from __future__ import annotations

import json
from collections.abc import AsyncIterator, Callable
from typing import Annotated, TypeVar

import anyio.to_thread
from fastapi import Depends, Request
from sqlmodel import Session

from studyapp.core.config import Settings
from studyapp.core.db import Database
from studyapp.core.security import CSRF_HEADER, logout_session, session_login_key, verify_csrf
from studyapp.errors import Forbidden, Invalid, Unauthorized
from studyapp.models import Experimenter, Role, is_db_id
from studyapp.services import accounts, memberships

_SAFE = {"GET", "HEAD", "OPTIONS"}
T = TypeVar("T")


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


async def off_loop(session: Session, work: Callable[[], T]) -> T:
    """Run ``work`` (the database work of an ``async def`` route on ``session``) in a worker
    thread and end the session there too (commit is the service's; a failure rolls back, the
    connection goes back to the pool), so no query, lock wait or round trip of it blocks the
    event loop, on SQLite or PostgreSQL. One thread hop; the session's dependency then exits
    on the loop with nothing left to do."""

    def run() -> T:
        try:
            return work()
        finally:
            session.close()

    return await anyio.to_thread.run_sync(run)


def signed_in_experimenter(request: Request, database: DatabaseDep) -> Experimenter | None:
    """The active experimenter of the request's login session, or ``None``.

    The one login check of the app: the JSON API (:data:`CurrentExperimenter`, 401) and the
    console (:data:`studyapp.web.deps.CurrentUser`, 303 to ``/login``) both build on it. A
    cookie naming an ended (logged out, revoked, expired) login session or a deactivated
    account is cleared.
    """
    if "user" in request.state._state:
        cached: Experimenter | None = request.state.user
        return cached
    key = session_login_key(request)
    user: Experimenter | None = None
    if key is not None:
        with database.read() as session:
            user = accounts.resolve_login(
                session=session, key=key,
                max_age_s=request.app.state.settings.session_max_age_s)
        if user is None:
            request.session.clear()
    request.state.user = user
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


def end_login(request: Request, database: Database) -> None:
    """Logout: end the server-side login session, then clear the cookie (API and console)."""
    key = session_login_key(request)
    if key is not None:
        with database.write() as session:
            accounts.close_login(session=session, key=key)
    logout_session(request)


def actor_of(user: Experimenter) -> str:
    """The audit-log actor string of an experimenter (JSON API and console alike)."""
    return f"experimenter:{user.username}"


def client_ip(request: Request) -> str:
    """The client address (a trusted proxy's ``X-Forwarded-For`` already applied by
    :class:`studyapp.core.middleware.GuardMiddleware`)."""
    return request.client.host if request.client else "unknown"


def public_url(request: Request, path: str) -> str:
    """``path`` (``/r/<token>``, ...) under the app's public address: the ``public_base_url``
    setting when set (a LAN or proxy address participants and the robot reach), else the
    address this request came in at."""
    base = get_settings(request).public_base_url or str(request.base_url)
    return base.rstrip("/") + path


#: lists that non-admins must narrow to one study (path -> the query parameter)
_LISTS_NEEDING_STUDY = {"/api/participants": "study_id", "/api/sessions": "study_id",
                        "/api/ratings": "session_id"}
#: participant routes (a rating token, not a login): no membership check
_PARTICIPANT_PREFIXES = ("/api/p/", "/r/")


async def _named_ids(request: Request) -> list[tuple[str, int]]:
    """The (parameter, id) pairs of the request that name study-scoped rows."""
    found: list[tuple[str, int]] = []
    for source in (request.path_params, request.query_params):
        for name in memberships.ID_PARAMS:
            raw = source.get(name)
            # only ids in range (a bigger one would overflow the database driver here,
            # before the route's own validation answers 422 for it)
            if isinstance(raw, str) and raw.isdigit() and len(raw) <= 19 and is_db_id(int(raw)):
                found.append((name, int(raw)))
    if request.method not in _SAFE and request.headers.get("content-type", "").startswith(
            "application/json"):
        try:
            body = json.loads(await request.body() or b"null")
        except ValueError:
            body = None
        ident = body.get("study_id") if isinstance(body, dict) else None
        if is_db_id(ident):
            found.append(("study_id", ident))
    return found


async def check_study_access(request: Request, database: Database,
                             user: Experimenter) -> None:
    """Membership check of one request (shared by the JSON API and the console)."""
    path = request.url.path
    if path.startswith(_PARTICIPANT_PREFIXES):
        return
    named = await _named_ids(request)
    if (not named and user.role is not Role.admin and request.method in _SAFE
            and path in _LISTS_NEEDING_STUDY):
        raise Invalid("required unless you are an admin", field=_LISTS_NEEDING_STUDY[path],
                      loc=("query",))
    with database.read() as session:
        for param, ident in named:
            key = memberships.study_key_of(session, param, ident)
            if key is not None:  # a missing row is the route's own 404
                request.state.study_permissions = memberships.check_access(
                    session=session, user=user, study_key=key,
                    write=request.method not in _SAFE)


def study_permissions(request: Request) -> memberships.StudyPermissions:
    """What the user may do on the study the request names, as decided by
    :func:`check_study_access` for this request (:data:`memberships.NO_STUDY` when it names
    none): the console shows a study's write forms only where this allows them."""
    can = request.state._state.get("study_permissions")
    return can if isinstance(can, memberships.StudyPermissions) else memberships.NO_STUDY


def require_study_permission(request: Request, *, manage: bool = False) -> None:
    """403 unless :func:`study_permissions` allows writing (``manage``: managing the
    members); a request naming no existing study passes (the route answers its 404)."""
    can = study_permissions(request)
    if can.role is None:
        return
    if manage and not can.manage:
        raise Forbidden("only the study's owners and admins manage its members")
    if not can.write:
        raise Forbidden("observers cannot change the study")


def study_role_guard(current: Callable[..., Experimenter], *,
                     manage: bool = False) -> Callable[..., Experimenter]:
    """A dependency: the experimenter ``current`` gives if :func:`require_study_permission`
    allows the request (``manage``: managing the study's members), 403 otherwise. The JSON
    API guards with :func:`current_experimenter` (401), the console with its login redirect
    (:func:`studyapp.web.deps.current_user`): one rule, two ways to ask who is signed in."""

    def guard(request: Request, user: Experimenter = Depends(current)) -> Experimenter:
        require_study_permission(request, manage=manage)
        return user

    return guard


#: the signed-in experimenter if they manage the members of the study the request names
study_manager = study_role_guard(current_experimenter, manage=True)


StudyManager = Annotated[Experimenter, Depends(study_manager)]


async def study_access(request: Request, database: DatabaseDep, user: SignedIn) -> None:
    """Router dependency: :func:`check_study_access` for a signed-in user (the routes' own
    dependencies answer 401 without one)."""
    if user is not None:
        await check_study_access(request, database, user)
