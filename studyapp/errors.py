"""Every error class of :mod:`studyapp` (one module, under :class:`crowdnav.errors.CrowdNavError`,
which lives in :mod:`crowdnav_base.errors`).

Services raise these; one exception handler in :mod:`studyapp.main` maps each to its HTTP
status (``status_code``). ``Invalid`` carries the offending field so the 422 body names it in
the same shape as FastAPI's own validation errors (``{"detail": [{"loc": [...], ...}]}``).
:class:`ScheduleError` (pure schedule code; the services turn it into ``Invalid``) and
:class:`FormError` (console forms, re-shown with the messages) are also importable from
:mod:`studyapp.schedule` and :mod:`studyapp.web.forms`, where they are raised.
"""

from __future__ import annotations

from crowdnav_base.errors import CrowdNavError


class StudyAppError(CrowdNavError):
    """Base of every error raised by the study app."""

    status_code = 400

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message


class NotFound(StudyAppError):  # noqa: N818
    """The entity does not exist (or is not visible to the caller): HTTP 404."""

    status_code = 404


class Conflict(StudyAppError):  # noqa: N818
    """The request conflicts with the stored state (duplicate, frozen, wrong state): HTTP 409."""

    status_code = 409


class TooLarge(StudyAppError):  # noqa: N818
    """An upload that unpacks past a limit (members, bytes): HTTP 413."""

    status_code = 413


class AlreadyRegistered(Conflict):
    """A registration resent with a ``registration_key`` already used: HTTP 409 (no new
    participant); ``participant_id`` is the one registered the first time."""

    def __init__(self, message: str, *, participant_id: int) -> None:
        super().__init__(message)
        self.participant_id = participant_id


class Invalid(StudyAppError):  # noqa: N818
    """A value is out of range or inconsistent with the study: HTTP 422 naming ``field``."""

    status_code = 422

    def __init__(self, message: str, *, field: str, loc: tuple[str, ...] = ("body",)) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field
        self.loc = (*loc, field)
        self.reason = message


class Unauthorized(StudyAppError):  # noqa: N818
    """Missing or wrong credentials: HTTP 401."""

    status_code = 401


class Forbidden(StudyAppError):  # noqa: N818
    """Authenticated but not allowed (role, CSRF token): HTTP 403."""

    status_code = 403


class LoginLocked(StudyAppError):  # noqa: N818
    """Too many failed logins for this username and address: HTTP 429."""

    status_code = 429

    def __init__(self, message: str, *, retry_after_s: float) -> None:
        super().__init__(message)
        self.retry_after_s = retry_after_s


class DatabaseBusy(StudyAppError):  # noqa: N818
    """The write lock was not free within the busy timeout: HTTP 503 (try again)."""

    status_code = 503


class DatabaseNotMigrated(StudyAppError):  # noqa: N818
    """The database schema is missing or older than the code; the message names the command."""

    status_code = 500


class ScheduleError(StudyAppError, ValueError):
    """An impossible schedule request (bad counts, duplicate names, unknown flip mode)."""

    status_code = 422


class FormError(StudyAppError):
    """A console form that does not parse: ``errors`` maps field name -> message (422)."""

    status_code = 422

    def __init__(self, errors: dict[str, str]) -> None:
        super().__init__("; ".join(f"{k}: {v}" for k, v in errors.items()))
        self.errors = errors


class HeadFileError(StudyAppError):
    """An exported audit head file (``crowdnav audit verify --head FILE``) that does not read:
    the message names the file (and the line of a JSON error)."""
