"""Small response helpers shared by the console's route modules."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from http import HTTPStatus
from typing import ClassVar

from fastapi import HTTPException, Request
from fastapi.responses import HTMLResponse, RedirectResponse

from studyapp.core.middleware import csp, inline_styles
from studyapp.core.security import csrf_token
from studyapp.errors import Conflict, FormError, Invalid, StudyAppError


def self_contained_html(html: str, headers: Mapping[str, str] | None = None) -> HTMLResponse:
    """A page that carries its own ``<style>`` (the reports: one file that also works saved
    to disk): served with the app's CSP plus the sha256 of exactly those styles, so the
    browser applies them and still no other inline style."""
    return HTMLResponse(html, headers={
        **(headers or {}), "Content-Security-Policy": csp(inline_styles(html))})


def see_other(url: str) -> RedirectResponse:
    """``303 See Other`` to ``url`` (after a POST that worked)."""
    return RedirectResponse(url, status_code=303)


def http_error(exc: StudyAppError) -> HTTPException:
    """A domain error as the HTTP error of its status (404, 409, 422, ...)."""
    return HTTPException(status_code=exc.status_code, detail=exc.message)


def form_errors(exc: FormError | Invalid | Conflict, *, conflict_field: str) -> dict[str, str]:
    """Field -> message for re-showing a form (a conflict goes under ``conflict_field``)."""
    if isinstance(exc, FormError):
        return exc.errors
    if isinstance(exc, Invalid):
        return {exc.field: exc.reason}
    return {conflict_field: exc.message}


@dataclass
class ErrorPage:
    """``errors/error.html``: a console error (403, 404, 409, 413, 422, ...) as a page."""

    template: ClassVar[str] = "errors/error.html"
    status_code: int
    title: str
    message: str
    csrf_token: str
    errors: list[str] = field(default_factory=list)
    back_url: str = "/console"
    user: str | None = None  # shown in the header when signed in


def wants_html(request: Request) -> bool:
    """Whether an error of this request is shown as a page (everything outside ``/api``)."""
    return not request.url.path.startswith(("/api", "/static"))


def error_page(request: Request, status_code: int, message: str, *,
               errors: list[str] | None = None,
               headers: Mapping[str, str] | None = None) -> HTMLResponse:
    """The HTML error page of a console request."""
    from studyapp.web.render import render  # render imports the page modules: load late

    try:
        title = HTTPStatus(status_code).phrase
    except ValueError:
        title = "Error"
    user = getattr(request.state, "user", None)
    page = ErrorPage(status_code=status_code, title=title,
                     message=message or title, errors=errors or [],
                     csrf_token=csrf_token(request) if "session" in request.scope else "",
                     user=user.username if user is not None else None)
    response = render(request, page, status_code=status_code)
    for name, value in (headers or {}).items():
        response.headers[name] = value
    return response
