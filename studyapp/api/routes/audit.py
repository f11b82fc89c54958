"""Audit log: read and verify the hash chain.

Admins read every row; other accounts only the rows of the studies they are members of
(``study_id``; rows about accounts and login sessions are the admins'). ``study_id`` narrows
the list to one study (every version), 404 for a study the account is not a member of.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from studyapp.api.deps import Reader, SessionDep
from studyapp.models import MAX_ID, AuditHead, AuditLogPublic, AuditVerification, DbId
from studyapp.services import audit as svc
from studyapp.services import memberships, studies

router = APIRouter(prefix="/api/audit", tags=["audit"])
#: the largest page and offset passed on (beyond it no log has rows; PostgreSQL's LIMIT and
#: OFFSET parameters are INTEGER here)
_MAX_PAGE, _MAX_OFFSET = 10_000, 2**31 - 1


@router.get("")
def list_entries(session: SessionDep, user: Reader, *, entity: str | None = None,
                 entity_id: str | None = None, study_id: DbId | None = None,
                 limit: Annotated[int, Query(ge=0, le=MAX_ID)] = 1000,
                 offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0) -> list[AuditLogPublic]:
    keys = memberships.visible_keys(session=session, user=user)
    if study_id is not None:
        keys = {studies.get_study(session=session, study_id=study_id).key}
    study_ids = None if keys is None else [
        s.id for s in studies.list_studies(session=session, latest_only=False, keys=keys)
        if s.id is not None]
    return [AuditLogPublic.model_validate(e) for e in svc.list_entries(
        session=session, entity=entity, entity_id=entity_id, study_ids=study_ids,
        limit=min(limit, _MAX_PAGE), offset=min(offset, _MAX_OFFSET))]


@router.get("/head")
def audit_head(session: SessionDep, _user: Reader) -> AuditHead:
    """The chain's last row (id, hash) and row count: keep it outside the database, check it
    later with ``crowdnav audit verify --head FILE``."""
    return svc.head(session=session)


@router.get("/verify")
def verify(session: SessionDep, _user: Reader) -> AuditVerification:
    return svc.verify_chain(session=session)
