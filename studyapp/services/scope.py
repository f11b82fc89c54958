"""Which study a row belongs to: the one home of the id -> study rule.

:func:`study_id_of` serves the membership check (:mod:`studyapp.services.memberships`, by the
id parameter a route names) and the audit log's study attribution
(:func:`study_of_entity`, by the entity an audit row names), so both follow the same path
(participant -> study; session -> study; block, trial -> session; robot run -> trial; rating
-> participant; robot settings -> the study key's first version).
"""

from __future__ import annotations

from sqlmodel import Session, col, select

from studyapp.models import Block, Participant, Rating, Study, StudySession, Trial
from studyapp.models.robot import RobotRun, RobotSettings

#: path or query parameter -> how to reach the study from it
ID_PARAMS = ("study_id", "participant_id", "session_id", "block_id", "trial_id", "run_pk")
#: audit ``entity`` -> the id parameter of :func:`study_id_of` it is reached by
_ENTITY_PARAMS = {"study": "study_id", "participant": "participant_id",
                  "session": "session_id", "block": "block_id", "trial": "trial_id",
                  "robot_run": "run_pk"}


def _session_study(session: Session, session_id: int | None) -> int | None:
    row = session.get(StudySession, session_id) if session_id else None
    return row.study_id if row else None


def study_id_of(session: Session, param: str, ident: int) -> int | None:
    """The study id behind ``param=ident`` (``None`` when the row does not exist)."""
    if param == "study_id":
        return ident if session.get(Study, ident) else None
    if param == "participant_id":
        p = session.get(Participant, ident)
        return p.study_id if p else None
    if param == "session_id":
        return _session_study(session, ident)
    if param == "block_id":
        b = session.get(Block, ident)
        return _session_study(session, b.session_id) if b else None
    if param == "trial_id":
        t = session.get(Trial, ident)
        return _session_study(session, t.session_id) if t else None
    if param == "run_pk":
        r = session.get(RobotRun, ident)
        t = session.get(Trial, r.trial_id) if r else None
        return _session_study(session, t.session_id) if t else None
    raise ValueError(f"unknown id parameter {param!r}")


def study_of_entity(session: Session, entity: str, entity_id: object) -> int | None:
    """The study of an audited ``entity`` row (``None``: not study-scoped, e.g. accounts and
    login sessions, or no such row)."""
    raw = str(entity_id)
    if not raw.isdigit() or len(raw) > 18:
        return None
    ident = int(raw)
    if entity in _ENTITY_PARAMS:
        return study_id_of(session, _ENTITY_PARAMS[entity], ident)
    if entity == "rating":
        r = session.get(Rating, ident)
        return study_id_of(session, "participant_id", r.participant_id) if r else None
    if entity == "robot_settings":
        rs = session.get(RobotSettings, ident)
        if rs is None:
            return None
        return session.exec(select(Study.id).where(Study.key == rs.study_key)
                            .order_by(col(Study.id)).limit(1)).first()
    return None
