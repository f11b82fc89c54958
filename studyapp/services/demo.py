"""Demo content: an admin account and the paper's study (``crowdnav db seed-demo``), and the
platform demo's study (``crowdnav demo``): the same study with 6 simulated participants in a
session and the robot configured (:func:`seed_demo_platform`), and the simulated
participants' ratings (:func:`simulated_ratings`)."""

from __future__ import annotations

import datetime as dt
import secrets
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from sqlmodel import Session, select

from studyapp.models import (
    SCALE_MAX,
    SCALE_MIN,
    Experimenter,
    ExperimenterCreate,
    ParticipantCreate,
    Role,
    SessionCreate,
    Study,
    StudyCreate,
    StudySession,
    paper_protocol,
)
from studyapp.models.robot import RobotSettingsUpdate
from studyapp.services.experimenters import create_experimenter
from studyapp.services.participants import register_participant
from studyapp.services.robot import set_settings
from studyapp.services.sessions import start_session
from studyapp.services.studies import create_study

DEMO_STUDY_NAME = "Edge-MPC field study (paper protocol)"
DEMO_ACTOR = "system:seed-demo"
#: participant codes of the platform demo: ``SIM-001`` ... (simulated people, not real ones)
SIMULATED_PREFIX = "SIM"
#: the mean rating (1-7 scale) a simulated participant gives a planner; others get 4
SIMULATED_MEAN = {"edge-mpc": 5.2, "crowdattn-rl": 4.4}


def seed_demo(
    *, session: Session, username: str = "admin", password: str | None = None,
    protocol_seed: int = 2024,
) -> tuple[Experimenter, str | None, Study]:
    """Create the admin ``username`` and the paper study unless they exist.

    Returns ``(admin, password, study)``; ``password`` is None when the account already
    existed (its password is unchanged), else the given or a generated one. ``protocol_seed``
    is the new study's counterbalancing seed.
    """
    user = session.exec(select(Experimenter).where(Experimenter.username == username)).first()
    new_password = None
    if user is None:
        new_password = password or secrets.token_urlsafe(12)
        user = create_experimenter(session=session, actor=DEMO_ACTOR,
                                   data=ExperimenterCreate(
            username=username, password=new_password, role=Role.admin))
    study = session.exec(select(Study).where(Study.name == DEMO_STUDY_NAME)).first()
    if study is None:
        study = create_study(session=session, actor=DEMO_ACTOR, data=StudyCreate(
            name=DEMO_STUDY_NAME,
            description="REFERENCE.md section 5: 6 participants in 3 groups of 2; Cross and "
            "Flow; edge-mpc vs crowdattn-rl; 3 trials per planner per scenario; "
            "naturalness and comfort 1-7 after each planner.",
            protocol=paper_protocol(seed=protocol_seed)))
    return user, new_password, study


@dataclass(frozen=True)
class DemoPlatform:
    """What :func:`seed_demo_platform` made: the login, the study, its session and the
    simulated participants' ``(code, rating token)`` pairs in group order."""

    username: str
    password: str | None
    study_id: int
    session_id: int
    participants: tuple[tuple[str, str], ...]


def seed_demo_platform(
    *, session: Session, agent_url: str, robot_token: str, seed: int = 0,
    username: str = "admin", password: str | None = None,
    session_date: dt.date | None = None,
) -> DemoPlatform:
    """The platform demo on a fresh database: :func:`seed_demo` (protocol seed ``seed``), 6
    simulated participants (codes ``SIM-001`` ... ``SIM-006``) registered with consent, a
    session with them in the protocol's 3 groups of 2, and the study's robot (``agent_url``,
    ``robot_token``). Every row goes through the services (audited as ``system:seed-demo``).
    """
    user, pw, study = seed_demo(session=session, username=username, password=password,
                                protocol_seed=seed)
    proto = study.get_protocol()
    people = []
    for i in range(proto.n_groups * proto.group_size):
        row, token = register_participant(session=session, actor=DEMO_ACTOR, data=(
            ParticipantCreate(study_id=study.id or 0, consent_version="v1", consent_given=True,
                              code=f"{SIMULATED_PREFIX}-{i + 1:03d}")))
        people.append((row, token))
    ids = [p.id or 0 for p, _ in people]
    groups = [ids[g * proto.group_size:(g + 1) * proto.group_size]
              for g in range(proto.n_groups)]
    study_session: StudySession = start_session(session=session, actor=DEMO_ACTOR, data=(
        SessionCreate(study_id=study.id or 0, groups=groups,
                      session_date=session_date or dt.date.today(),
                      notes="platform demo: the 6 participants (SIM-...) are simulated")))
    set_settings(session=session, study_id=study.id or 0, actor=DEMO_ACTOR,
                 data=RobotSettingsUpdate(agent_url=agent_url, token=robot_token))
    return DemoPlatform(username=user.username, password=pw, study_id=study.id or 0,
                        session_id=study_session.id or 0,
                        participants=tuple((p.code, t) for p, t in people))


def simulated_ratings(*, rng: np.random.Generator, condition: str,
                      items: Sequence[str]) -> dict[str, int]:
    """One simulated participant's ratings of one block: per item key, a normal draw around
    :data:`SIMULATED_MEAN` of the block's planner (sd 1.0), rounded and clipped to the
    scale (1-7)."""
    mean = SIMULATED_MEAN.get(condition, 4.0)
    return {key: int(np.clip(round(rng.normal(mean, 1.0)), SCALE_MIN, SCALE_MAX))
            for key in items}
