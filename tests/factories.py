"""Factories for study-app tests: settings on a temp SQLite file, studies, people, sessions.

Every factory goes through the real services (so audit rows and invariants are real).
Mutating factories take a SQLModel session from ``Database.write()``.
"""

from __future__ import annotations

import datetime as dt
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from sqlmodel import Session

from studyapp.core import migrate
from studyapp.core.config import Settings
from studyapp.models import (
    Block,
    Experimenter,
    ExperimenterCreate,
    Participant,
    ParticipantCreate,
    Role,
    SessionCreate,
    Study,
    StudyCreate,
    StudyProtocol,
    StudySession,
    paper_protocol,
)
from studyapp.services import experimenters, participants, sessions, studies

ACTOR = "experimenter:factory"
PASSWORD = "correct-horse-battery"
SECRET = "test-secret-key-0123456789abcdef"


def sqlite_url(path: Path) -> str:
    return f"sqlite:///{path}"


def make_settings(db_path: Path, **overrides: object) -> Settings:
    """Settings on ``db_path`` with a fixed secret (no environment needed)."""
    values: dict[str, object] = {"db_url": sqlite_url(db_path), "secret_key": SECRET}
    values.update(overrides)
    return Settings(**values)  # type: ignore[arg-type]


def migrated_db(path: Path, template: Path | None = None) -> Path:
    """A database file at ``path`` at the head revision (copied from ``template`` if given)."""
    if template is not None:
        shutil.copyfile(template, path)
    else:
        migrate.upgrade(sqlite_url(path))
    return path


def make_study(
    db: Session, *, protocol: StudyProtocol | None = None, name: str = "Field study"
) -> Study:
    return studies.create_study(
        db=db, data=StudyCreate(name=name, protocol=protocol or paper_protocol(seed=7)),
        actor=ACTOR,
    )


def make_experimenter(
    db: Session, *, username: str = "alice", password: str = PASSWORD,
    role: Role = Role.admin,
) -> Experimenter:
    return experimenters.create_experimenter(
        db=db, data=ExperimenterCreate(username=username, password=password, role=role),
        actor=ACTOR,
    )


def make_participants(
    db: Session, *, study_id: int, n: int, prefix: str = "T"
) -> list[tuple[Participant, str]]:
    """``n`` consenting participants with codes ``{prefix}-001``...; returns (row, token)."""
    out = []
    for i in range(n):
        out.append(participants.register_participant(
            db=db,
            data=ParticipantCreate(study_id=study_id, consent_version="v1", consent_given=True,
                                   code=f"{prefix}-{i + 1:03d}", age_band="25-34",
                                   robot_familiarity=3),
            actor=ACTOR,
        ))
    return out


def make_session(
    db: Session, *, study: Study, people: list[Participant],
    session_date: dt.date = dt.date(2026, 5, 4),
) -> StudySession:
    """A session with ``people`` split into the protocol's groups in order."""
    proto = study.get_protocol()
    ids = [p.id or 0 for p in people]
    groups = [ids[g * proto.group_size:(g + 1) * proto.group_size]
              for g in range(proto.n_groups)]
    return sessions.start_session(
        db=db, data=SessionCreate(study_id=study.id or 0, session_date=session_date,
                                  groups=groups), actor=ACTOR)


@dataclass
class Seeded:
    """A paper study with one session of 6 participants (and their rating tokens)."""

    study: Study
    session: StudySession
    participants: list[Participant]
    tokens: list[str]
    blocks: list[Block] = field(default_factory=list)

    @property
    def items(self) -> list[str]:
        return self.study.get_protocol().item_keys


def seed_study(db: Session, *, prefix: str = "T", protocol: StudyProtocol | None = None,
               ) -> Seeded:
    study = make_study(db, protocol=protocol)
    n = study.get_protocol().n_participants
    people = make_participants(db, study_id=study.id or 0, n=n, prefix=prefix)
    session = make_session(db, study=study, people=[p for p, _ in people])
    blocks = sessions.session_blocks(db=db, session_id=session.id or 0)
    return Seeded(study=study, session=session, participants=[p for p, _ in people],
                  tokens=[t for _, t in people], blocks=blocks)
