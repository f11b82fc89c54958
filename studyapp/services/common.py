"""Small helpers shared by the services."""

from __future__ import annotations

from typing import Any, TypeVar

from sqlmodel import Session, SQLModel

from studyapp.errors import NotFound
from studyapp.services import audit

M = TypeVar("M", bound=SQLModel)


def get_or_404(db: Session, model: type[M], ident: int, label: str) -> M:
    """The ``model`` row with primary key ``ident``; :class:`NotFound` naming ``label``."""
    row = db.get(model, ident)
    if row is None:
        raise NotFound(f"{label} {ident} not found")
    return row


def set_audited(
    db: Session, row: Any, *, entity: str, field: str, value: Any, actor: str, reason: str = ""
) -> bool:
    """Set ``row.<field> = value`` with an audit row, if it changes; whether it changed."""
    old = getattr(row, field)
    if value == old:
        return False
    audit.append(db=db, actor=actor, entity=entity, entity_id=row.id, field=field, old=old,
                 new=value, reason=reason)
    setattr(row, field, value)
    return True
