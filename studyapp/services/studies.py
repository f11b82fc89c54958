"""Studies: create, read, edit with versioning.

A study version is *frozen* once its first session starts (:func:`freeze`, called by
:func:`studyapp.services.sessions.start_session`). Editing an unfrozen version changes it in
place; editing a frozen one creates a new version row (same ``key``, ``version + 1``,
``supersedes_id`` -> the old row) and old sessions keep pointing at theirs. Only the latest
version of a study can be edited (409 otherwise). Every change is audited.
"""

from __future__ import annotations

import uuid

from sqlmodel import Session, col, select

from studyapp.errors import Conflict, Invalid, NotFound
from studyapp.models import (
    Study,
    StudyCreate,
    StudyProtocol,
    StudyPublic,
    StudyUpdate,
    local_utc_offset_min,
    utcnow,
)
from studyapp.services import audit, memberships
from studyapp.services.common import get_or_404


def to_public(study: Study) -> StudyPublic:
    return StudyPublic.model_validate(
        {**study.model_dump(exclude={"protocol"}), "protocol": study.get_protocol()}
    )


def check_protocol(protocol: StudyProtocol) -> None:
    """422 on ``conditions`` when a planner name is not in :data:`planners.registry.PLANNERS`
    (the sizes are bounded by :class:`StudyProtocol` itself)."""
    from planners.registry import PLANNERS  # the registry imports the planners: load late

    unknown = [c for c in protocol.conditions if c not in PLANNERS]
    if unknown:
        raise Invalid(f"unknown planner(s) {', '.join(map(repr, unknown))}; registered: "
                      f"{', '.join(sorted(PLANNERS))}", field="conditions",
                      loc=("body", "protocol"))


def new_study_key() -> str:
    """A fresh study key: 12 random hex digits (:data:`studyapp.models.STUDY_KEY_PATTERN`)."""
    return uuid.uuid4().hex[:12]


def create_study(*, session: Session, data: StudyCreate, actor: str,
                 owner_id: int | None = None) -> Study:
    """A new study (version 1) with a fresh ``key``; its planners must be registered;
    ``owner_id`` becomes its owner (:mod:`studyapp.services.memberships`)."""
    check_protocol(data.protocol)
    now = utcnow()
    study = Study(
        key=new_study_key(),
        version=1,
        name=data.name,
        description=data.description,
        protocol=data.protocol.model_dump(mode="json"),
        created_at=now,
        utc_offset_min=local_utc_offset_min(now),
    )
    session.add(study)
    session.flush()
    audit.append(session=session, actor=actor, entity="study", entity_id=study.id, field="*",
                 new={"name": study.name, "key": study.key, "version": 1,
                      "protocol": study.protocol})
    if owner_id is not None:
        memberships.add_owner(session=session, study_key=study.key, experimenter_id=owner_id)
    session.commit()
    return study


def get_study(*, session: Session, study_id: int) -> Study:
    return get_or_404(session, Study, study_id, "study")


def latest_version(*, session: Session, key: str) -> Study:
    study = session.exec(
        select(Study).where(Study.key == key).order_by(col(Study.version).desc()).limit(1)
    ).first()
    if study is None:
        raise NotFound(f"study {key!r} not found")
    return study


def list_studies(*, session: Session, latest_only: bool = True,
                 keys: set[str] | None = None) -> list[Study]:
    """All studies by id; with ``latest_only`` one row (the newest version) per key; only
    those with a key in ``keys`` unless it is None (:func:`memberships.visible_keys`)."""
    q = select(Study)
    if keys is not None:
        q = q.where(col(Study.key).in_(keys))
    rows = list(session.exec(q.order_by(col(Study.key), col(Study.version))))
    if latest_only:
        newest: dict[str, Study] = {}
        for r in rows:
            newest[r.key] = r
        rows = list(newest.values())
    return sorted(rows, key=lambda r: r.id or 0)


def list_versions(*, session: Session, key: str) -> list[Study]:
    return list(session.exec(select(Study).where(Study.key == key).order_by(col(Study.version))))


def freeze(*, session: Session, study: Study, actor: str) -> None:
    """Mark ``study`` frozen (no commit: part of the caller's transaction)."""
    if study.frozen_at is None:
        study.frozen_at = utcnow()
        session.add(study)
        audit.append(session=session, actor=actor, entity="study", entity_id=study.id,
                     field="frozen_at", new=study.frozen_at.isoformat(),
                     reason="first session started")


def edit_study(*, session: Session, study_id: int, data: StudyUpdate, actor: str) -> Study:
    """Apply ``data``; returns the edited row (a new version row if the study was frozen)."""
    study = get_study(session=session, study_id=study_id)
    newest = latest_version(session=session, key=study.key)
    if newest.id != study.id:
        raise Conflict(
            f"study {study_id} is version {study.version}; edit the latest version "
            f"(id {newest.id}, version {newest.version})"
        )
    changes: dict[str, object] = {}
    if data.name is not None and data.name != study.name:
        changes["name"] = data.name
    if data.description is not None and data.description != study.description:
        changes["description"] = data.description
    if data.protocol is not None:
        check_protocol(data.protocol)
        proto = data.protocol.model_dump(mode="json")
        if proto != study.protocol:
            changes["protocol"] = proto
    if not changes:
        return study
    target = study
    if study.frozen_at is not None:
        now = utcnow()
        target = Study(
            key=study.key,
            version=study.version + 1,
            name=study.name,
            description=study.description,
            protocol=dict(study.protocol),
            supersedes_id=study.id,
            created_at=now,
            utc_offset_min=local_utc_offset_min(now),
        )
        session.add(target)
        session.flush()
        audit.append(session=session, actor=actor, entity="study", entity_id=target.id,
                     field="version",
                     old=study.version, new=target.version,
                     reason=data.reason or f"edit of frozen version {study.version}")
    for name, value in changes.items():
        audit.append(session=session, actor=actor, entity="study", entity_id=target.id, field=name,
                     old=getattr(target, name), new=value, reason=data.reason)
        setattr(target, name, value)
    session.add(target)
    session.commit()
    return target
