"""Audit log: read and verify the hash chain."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from studyapp.api.deps import Reader, SessionDep
from studyapp.models import AuditHead, AuditLogPublic, AuditVerification
from studyapp.services import audit as svc

router = APIRouter(prefix="/api/audit", tags=["audit"])
#: the largest page and offset passed on (beyond it no log has rows; PostgreSQL's LIMIT and
#: OFFSET parameters are INTEGER here)
_MAX_PAGE, _MAX_OFFSET = 10_000, 2**31 - 1


@router.get("")
def list_entries(session: SessionDep, _user: Reader, entity: str | None = None,
                 entity_id: str | None = None, limit: Annotated[int, Query(ge=0)] = 1000,
                 offset: Annotated[int, Query(ge=0)] = 0) -> list[AuditLogPublic]:
    return [AuditLogPublic.model_validate(e) for e in svc.list_entries(
        session=session, entity=entity, entity_id=entity_id, limit=min(limit, _MAX_PAGE),
        offset=min(offset, _MAX_OFFSET))]


@router.get("/head")
def audit_head(session: SessionDep, _user: Reader) -> AuditHead:
    """The chain's last row (id, hash) and row count: keep it outside the database, check it
    later with ``crowdnav audit verify --head FILE``."""
    return svc.head(session=session)


@router.get("/verify")
def verify(session: SessionDep, _user: Reader) -> AuditVerification:
    return svc.verify_chain(session=session)
