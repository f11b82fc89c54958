"""The study app: ``create_app(settings) -> FastAPI``.

JSON API under ``/api`` (OpenAPI at ``/docs``), the HTML console and rating form from
:mod:`studyapp.web`, one engine per app (``app.state.database``), settings in
``app.state.settings``.
Start-up refuses a database that is not at the latest migration (``crowdnav db upgrade``)
unless ``settings.auto_migrate``. The console is part of the app: if :mod:`studyapp.web`
does not import, neither does this module.

Errors: under ``/api`` JSON (422 in FastAPI's shape but without the ``input`` echo); console
pages get an HTML error page (:mod:`studyapp.web.errors`). Every study-scoped router runs the
membership check :func:`studyapp.api.deps.study_access`. The outer
:class:`~studyapp.core.middleware.GuardMiddleware` applies the body limit, id bound, proxy
rule and security headers; :func:`studyapp.api.openapi.build_openapi` documents it all.
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import Depends, FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from sqlalchemy.exc import DataError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.middleware.sessions import SessionMiddleware

from studyapp import web
from studyapp.api.deps import study_access
from studyapp.api.openapi import allowed_methods, build_openapi
from studyapp.api.routes import (
    audit,
    auth,
    experimenters,
    exports,
    members,
    participants,
    ratings,
    robot,
    sessions,
    simjobs,
    studies,
    trials,
)
from studyapp.core import migrate
from studyapp.core.config import Settings
from studyapp.core.db import Database
from studyapp.core.middleware import GuardMiddleware
from studyapp.errors import Invalid, LoginLocked, NotFound, StudyAppError
from studyapp.web.responses import error_page, wants_html


def error_response(exc: StudyAppError) -> JSONResponse:
    """The JSON body for a domain error (422 in FastAPI's validation-error shape)."""
    headers = {}
    if isinstance(exc, LoginLocked):
        headers["Retry-After"] = str(int(exc.retry_after_s) + 1)
    if isinstance(exc, Invalid):
        body: object = [{"loc": list(exc.loc), "msg": exc.reason, "type": "value_error"}]
    else:
        body = exc.message
    return JSONResponse({"detail": body}, status_code=exc.status_code, headers=headers)


async def _handle(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, StudyAppError)
    if wants_html(request):
        return error_page(request, exc.status_code, exc.message)
    return error_response(exc)


def validation_errors(errors: object) -> list[dict[str, object]]:
    """FastAPI's validation errors without the offending input (never echoed back)."""
    out: list[dict[str, object]] = []
    for e in errors if isinstance(errors, list | tuple) else []:
        if isinstance(e, dict):
            out.append({"loc": list(e.get("loc", ())), "msg": str(e.get("msg", ""))[:300],
                        "type": e.get("type", "value_error")})
    return out


async def _handle_validation(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, RequestValidationError)
    errors = validation_errors(exc.errors())
    if wants_html(request):
        lines = [f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in errors]  # type: ignore[call-overload]
        return error_page(request, 422, "the request does not parse", errors=lines)
    return JSONResponse({"detail": errors}, status_code=422)


#: SQLSTATE numeric_value_out_of_range: PostgreSQL's ids are INTEGER (int4), so an id the API
#: accepts (<= 2**63 - 1) may not fit the column; no row has it
_OUT_OF_RANGE = "22003"


#: psycopg's refusal of a NUL character in a text parameter (PostgreSQL text cannot hold one)
_NUL = "cannot contain NUL (0x00)"


async def _handle_data_error(request: Request, exc: Exception) -> Response:
    """The database refused a value: an id beyond its range is 404, a NUL in text 422."""
    assert isinstance(exc, DataError)
    if getattr(exc.orig, "sqlstate", None) == _OUT_OF_RANGE:
        return await _handle(request, NotFound("no row has this id (beyond the database's "
                                               "range)"))
    if _NUL in str(exc.orig):
        return await _handle(request, Invalid("must not contain NUL (0x00) characters",
                                              field="text", loc=("request",)))
    raise exc


async def _handle_http(request: Request, exc: Exception) -> Response:
    assert isinstance(exc, StarletteHTTPException)
    if exc.status_code == 405:  # Allow: every method of the path, not the first route's
        methods = allowed_methods(request.app, request.url.path)
        if methods:
            exc.headers = {**(exc.headers or {}), "Allow": ", ".join(methods)}
    if exc.status_code >= 400 and wants_html(request):
        detail = exc.detail if isinstance(exc.detail, str) else ""
        return error_page(request, exc.status_code, detail, headers=exc.headers)
    return JSONResponse({"detail": exc.detail}, status_code=exc.status_code,
                        headers=exc.headers)


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the app on ``settings`` (default: ``Settings()`` from the environment)."""
    settings = settings or Settings()
    database = Database.from_settings(settings)
    try:
        if settings.auto_migrate:
            migrate.upgrade(settings.db_url)
        migrate.check_schema(database.engine, settings.db_url)
    except BaseException:
        database.dispose()
        raise

    @asynccontextmanager
    async def lifespan(_app: FastAPI) -> AsyncIterator[None]:
        workers = simjobs.start_up(_app, database)  # resumes or fails jobs left running
        # live robot runs: reconciled with their agent and heartbeats again, with no live view
        # open (studyapp.services.robot_link)
        beats = robot.link_of(_app)[1]
        beats.resume_live()
        yield
        await beats.stop_all()
        workers.stop_all()
        database.dispose()

    app = FastAPI(
        title="crowdnav-study",
        summary="Field-study app: studies, sessions, trials, participant ratings, exports.",
        lifespan=lifespan,
        debug=settings.debug,
    )
    app.state.settings = settings
    app.state.database = database
    app.add_middleware(
        SessionMiddleware,
        secret_key=settings.secret_key.get_secret_value(),
        session_cookie=settings.session_cookie,
        max_age=settings.session_max_age_s,
        same_site="lax",
        https_only=settings.cookie_secure,
    )
    app.add_middleware(GuardMiddleware, settings=settings)
    app.add_exception_handler(StudyAppError, _handle)
    app.add_exception_handler(RequestValidationError, _handle_validation)
    app.add_exception_handler(StarletteHTTPException, _handle_http)
    app.add_exception_handler(DataError, _handle_data_error)
    member_check = [Depends(study_access)]
    for module in (auth, experimenters):
        app.include_router(module.router)
    for module in (audit, studies, members, participants, sessions, trials, ratings, exports,
                   robot, simjobs):
        app.include_router(module.router, dependencies=member_check)
    app.include_router(web.router, dependencies=member_check)
    web.mount_static(app)
    app.openapi = lambda: build_openapi(app)  # type: ignore[method-assign]
    return app
