"""The study app's reports: the study report, the power report and the pre-registration.

Each reads the study from the app's database (its services and exports) and renders with the
library under it (:mod:`analysis.report.render`, :mod:`analysis.report.figures`,
:mod:`analysis.stats`).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any


@contextmanager
def reading(database_or_session: Any) -> Iterator[Any]:
    """A read session: ``database_or_session`` itself when it is a ``Session`` (the caller's,
    left open), else a new read session of that :class:`studyapp.core.db.Database`."""
    from sqlmodel import Session

    if isinstance(database_or_session, Session):
        yield database_or_session
    else:
        with database_or_session.read() as session:
            yield session
