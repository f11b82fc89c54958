"""Small helpers shared by the services."""

from __future__ import annotations

from typing import Any, TypeVar

from sqlmodel import Session, SQLModel

from studyapp.errors import NotFound
from studyapp.services import audit

M = TypeVar("M", bound=SQLModel)


def get_or_404(session: Session, model: type[M], ident: int, label: str) -> M:
    """The ``model`` row with primary key ``ident``; :class:`NotFound` naming ``label``."""
    row = session.get(model, ident)
    if row is None:
        raise NotFound(f"{label} {ident} not found")
    return row


def set_audited(
    session: Session, row: Any, *, entity: str, field: str, value: Any, actor: str,
    reason: str = "",
    redact: bool = False,
) -> bool:
    """Set ``row.<field> = value`` with an audit row, if it changes; whether it changed.

    ``redact`` logs ``***`` instead of the values (personal data that a withdrawal may have
    to delete must not survive in the append-only log).
    """
    old = getattr(row, field)
    if value == old:
        return False
    audit.append(session=session, actor=actor, entity=entity, entity_id=row.id, field=field,
                 old="***" if redact and old is not None else old,
                 new="***" if redact and value is not None else value, reason=reason)
    setattr(row, field, value)
    return True
