"""Audit log: read and verify the hash chain."""

from __future__ import annotations

from fastapi import APIRouter

from studyapp.api.deps import Reader, SessionDep
from studyapp.models import AuditLogPublic, AuditVerification
from studyapp.services import audit as svc

router = APIRouter(prefix="/api/audit", tags=["audit"])


@router.get("")
def list_entries(session: SessionDep, _user: Reader, entity: str | None = None,
                 entity_id: str | None = None, limit: int = 1000,
                 offset: int = 0) -> list[AuditLogPublic]:
    return [AuditLogPublic.model_validate(e) for e in svc.list_entries(
        session=session, entity=entity, entity_id=entity_id, limit=min(limit, 10_000),
        offset=offset)]


@router.get("/verify")
def verify(session: SessionDep, _user: Reader) -> AuditVerification:
    return svc.verify_chain(session=session)
