"""Rendering pages: one template per page context dataclass (see :mod:`studyapp.web.pages`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fastapi import Request
from fastapi.responses import HTMLResponse
from fastapi.templating import Jinja2Templates

from crowdnav_base.resources import data_dir
from studyapp.api.deps import study_permissions
from studyapp.web.pages import ConsoleContext

STATIC_DIR = Path(__file__).resolve().parents[1] / "static"
TEMPLATES_DIR = data_dir(Path(__file__).resolve().parents[1], "templates")  # wheel or checkout

templates = Jinja2Templates(directory=TEMPLATES_DIR)


def render(
    request: Request, page: Any, *, status_code: int = 200, template: str | None = None
) -> HTMLResponse:
    """Render ``page`` (a page dataclass) with its template as ``{"page": page}``.

    Console pages also expose ``user`` and ``csrf_token`` at the top level for
    ``base.html`` and the ``_partials/csrf.html`` partial, ``can`` (the
    :class:`~studyapp.services.memberships.StudyPermissions` of the study the request names,
    the decision the server's 403s follow: write forms show only where ``can`` allows) and
    ``account_role`` (the signed-in account's role: the New study and Accounts links).
    """
    context: dict[str, Any] = {"page": page}
    if isinstance(page, ConsoleContext):
        context["user"] = page.user
        context["csrf_token"] = page.csrf_token
        context["can"] = study_permissions(request)
    elif hasattr(page, "csrf_token"):
        context["csrf_token"] = page.csrf_token
    if "user" not in context and getattr(page, "user", None):
        context["user"] = page.user
    account = request.state._state.get("user")
    context["account_role"] = account.role.value if account is not None else ""
    response = templates.TemplateResponse(
        request, template or page.template, context, status_code=status_code
    )
    response.headers.setdefault("Cache-Control", "no-store")
    return response
