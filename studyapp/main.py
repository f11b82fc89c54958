"""The study app: ``create_app(settings) -> FastAPI``.

JSON API under ``/api`` (OpenAPI at ``/docs``), the HTML console and rating form from
:mod:`studyapp.web`, one engine per app (``app.state.database``), settings in
``app.state.settings``.
Start-up refuses a database that is not at the latest migration (``crowdnav db upgrade``)
unless ``settings.auto_migrate``. The console is part of the app: if :mod:`studyapp.web`
does not import, neither does this module.
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse
from starlette.middleware.sessions import SessionMiddleware

from studyapp import web
from studyapp.api.routes import (
    audit,
    auth,
    experimenters,
    exports,
    participants,
    ratings,
    robot,
    sessions,
    studies,
    trials,
)
from studyapp.core import migrate
from studyapp.core.config import Settings
from studyapp.core.db import Database
from studyapp.errors import Invalid, LoginLocked, StudyAppError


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


async def _handle(_request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, StudyAppError)
    return error_response(exc)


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
        yield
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
        https_only=settings.https_only,
    )
    app.add_exception_handler(StudyAppError, _handle)
    for module in (auth, experimenters, studies, participants, sessions, trials, ratings,
                   exports, audit, robot):
        app.include_router(module.router)
    app.include_router(web.router)
    web.mount_static(app)
    return app
