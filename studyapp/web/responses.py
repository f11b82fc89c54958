"""Small response helpers shared by the console's route modules."""

from __future__ import annotations

from fastapi import HTTPException
from fastapi.responses import RedirectResponse

from studyapp.errors import Conflict, FormError, Invalid, StudyAppError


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


