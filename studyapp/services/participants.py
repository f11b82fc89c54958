"""Participants: registration with consent, lookup by rating token, withdrawal.

A participant is known by a pseudonymous ``code`` (``P-`` + 5 characters) only. The rating
token is returned once, by :func:`register_participant`; the database keeps its sha256.

Withdrawal (:func:`withdraw_participant`) sets ``withdrawn_at`` (the token stops working) and,
with ``mode=delete``, deletes the participant's ratings and clears the optional demographics
(``age_band``, ``robot_familiarity``); the row itself (code, consent record, withdrawal time)
and the session-group membership stay, because trials happened with them. Both are audited
(the audit row records how many ratings were deleted). The audit log never holds rating
values or demographics (they are logged as ``***`` / "stored"), so deleting really deletes.
"""

from __future__ import annotations

import secrets

from sqlalchemy import delete, func
from sqlmodel import Session, col, select

from studyapp.core.security import hash_token, new_token, token_matches
from studyapp.errors import AlreadyRegistered, Conflict, Invalid, NotFound
from studyapp.models import (
    AGE_BANDS,
    Participant,
    ParticipantCreate,
    ParticipantUpdate,
    Rating,
    StudyProtocol,
    WithdrawMode,
    local_utc_offset_min,
    utcnow,
)
from studyapp.services import audit
from studyapp.services.common import get_or_404, set_audited
from studyapp.services.studies import get_study

_CODE_ALPHABET = "ABCDEFGHJKLMNPQRSTUVWXYZ23456789"  # no 0/O, 1/I


def new_code() -> str:
    return "P-" + "".join(secrets.choice(_CODE_ALPHABET) for _ in range(5))


def demographic_answers(protocol: StudyProtocol, data: ParticipantCreate) -> dict[str, str]:
    """``data``'s answers to the protocol's demographic items (422 naming the key of an
    unknown item or of an answer that is not one of its choices); ``age_band`` and
    ``robot_familiarity`` given as their own fields count as answers to those keys."""
    answers = {k: v.strip() for k, v in data.demographics.items() if v.strip()}
    legacy = {"age_band": data.age_band, "robot_familiarity": data.robot_familiarity}
    items = {d.key: d for d in protocol.demographics}
    for key, value in legacy.items():
        if value is not None and key in items:
            answers.setdefault(key, str(value))
    for key, value in answers.items():
        if key not in items:
            raise Invalid(f"not a demographic item of this study ({', '.join(items)})",
                          field=key, loc=("body", "demographics"))
        if value not in items[key].choices:
            raise Invalid(f"one of {', '.join(items[key].choices)}", field=key,
                          loc=("body", "demographics"))
    return answers


def register_participant(
    *, session: Session, data: ParticipantCreate, actor: str
) -> tuple[Participant, str]:
    """Register with consent; returns ``(participant, token)`` (the token is not stored).

    The study's demographic answers are checked (:func:`demographic_answers`) and stored;
    a ``registration_key`` used before raises :class:`AlreadyRegistered` (a resent form adds
    no participant)."""
    if not data.consent_given:
        raise Invalid("consent is required to take part", field="consent_given")
    study = get_study(session=session, study_id=data.study_id)
    if data.registration_key is not None:
        prior = session.exec(select(Participant).where(
            Participant.registration_key == data.registration_key)).first()
        if prior is not None:
            raise AlreadyRegistered(f"already registered as {prior.code}",
                                    participant_id=prior.id or 0)
    answers = demographic_answers(study.get_protocol(), data)
    familiarity = answers.get("robot_familiarity")
    code = data.code
    if code is not None:
        if session.exec(select(Participant).where(Participant.code == code)).first():
            raise Conflict(f"participant code {code!r} is taken")
    else:
        code = new_code()
        while session.exec(select(Participant).where(Participant.code == code)).first():
            code = new_code()
    token = new_token()
    now = utcnow()
    p = Participant(
        code=code,
        study_id=data.study_id,
        age_band=answers.get("age_band") if answers.get("age_band") in AGE_BANDS else None,
        robot_familiarity=int(familiarity) if familiarity and familiarity.isdigit() else None,
        demographics=answers,
        registration_key=data.registration_key,
        consent_version=data.consent_version,
        consented_at=now,
        utc_offset_min=local_utc_offset_min(now),
        token_hash=hash_token(token),
        created_at=now,
    )
    session.add(p)
    session.flush()
    audit.append(session=session, actor=actor, entity="participant", entity_id=p.id, field="*",
                 new={"code": code, "study_id": p.study_id,
                      "consent_version": p.consent_version})  # demographics not logged
    session.commit()
    return p, token


def get_participant(*, session: Session, participant_id: int) -> Participant:
    return get_or_404(session, Participant, participant_id, "participant")


def get_by_code(*, session: Session, code: str) -> Participant:
    p = session.exec(select(Participant).where(Participant.code == code)).first()
    if p is None:
        raise NotFound(f"participant {code!r} not found")
    return p


def list_participants(*, session: Session, study_id: int | None = None) -> list[Participant]:
    q = select(Participant)
    if study_id is not None:
        q = q.where(Participant.study_id == study_id)
    return list(session.exec(q.order_by(col(Participant.id))))


def participant_by_token(*, session: Session, token: str) -> Participant:
    """The (not withdrawn) participant holding ``token``; 404 otherwise."""
    digest = hash_token(token)
    p = session.exec(select(Participant).where(Participant.token_hash == digest)).first()
    if p is None or not token_matches(token, p.token_hash) or p.withdrawn_at is not None:
        raise NotFound("unknown or expired participant link")
    return p


def reissue_token(*, session: Session, participant_id: int, actor: str) -> tuple[Participant, str]:
    """A new rating token for the participant (the old link stops working); audited."""
    p = get_participant(session=session, participant_id=participant_id)
    if p.withdrawn_at is not None:
        raise Conflict(f"participant {p.code} has withdrawn")
    token = new_token()
    p.token_hash = hash_token(token)
    session.add(p)
    audit.append(session=session, actor=actor, entity="participant", entity_id=p.id,
                 field="token_hash",
                 old="***", new="***", reason="new rating link")
    session.commit()
    return p, token


def update_participant(
    *, session: Session, participant_id: int, data: ParticipantUpdate, actor: str
) -> Participant:
    p = get_participant(session=session, participant_id=participant_id)
    if p.withdrawn_at is not None:
        raise Conflict(f"participant {p.code} has withdrawn")
    for name in sorted(data.model_fields_set & {"age_band", "robot_familiarity"}):
        set_audited(session, p, entity="participant", field=name, value=getattr(data, name),
                    actor=actor, redact=True)
    session.add(p)
    session.commit()
    return p


def withdraw_participant(
    *, session: Session, participant_id: int, mode: WithdrawMode, actor: str, reason: str = ""
) -> Participant:
    """Withdraw (409 if already withdrawn); ``mode=delete`` also deletes their data."""
    p = get_participant(session=session, participant_id=participant_id)
    if p.withdrawn_at is not None:
        raise Conflict(f"participant {p.code} already withdrew")
    p.withdrawn_at = utcnow()
    audit.append(session=session, actor=actor, entity="participant", entity_id=p.id,
                 field="withdrawn_at", new=p.withdrawn_at.isoformat(),
                 reason=reason or f"withdrawal ({mode.value} data)")
    if mode is WithdrawMode.delete:
        n = session.exec(
            select(func.count()).select_from(Rating).where(Rating.participant_id == p.id)
        ).one()
        session.exec(delete(Rating).where(col(Rating.participant_id) == p.id))
        audit.append(session=session, actor=actor, entity="participant", entity_id=p.id,
                     field="ratings", old=f"{n} ratings", new="deleted", reason=reason)
        for name in ("age_band", "robot_familiarity"):
            if getattr(p, name) is not None:
                audit.append(session=session, actor=actor, entity="participant", entity_id=p.id,
                             field=name, old="***", new=None, reason="withdrawal: delete data")
                setattr(p, name, None)
        if p.demographics:
            audit.append(session=session, actor=actor, entity="participant", entity_id=p.id,
                         field="demographics", old="***", new=None,
                         reason="withdrawal: delete data")
            p.demographics = {}
        p.data_deleted = True
    session.add(p)
    session.commit()
    return p
