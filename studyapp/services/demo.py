"""Demo content: an admin account and the paper's study (``crowdnav db seed-demo``)."""

from __future__ import annotations

import secrets

from sqlmodel import Session, select

from studyapp.models import (
    Experimenter,
    ExperimenterCreate,
    Role,
    Study,
    StudyCreate,
    paper_protocol,
)
from studyapp.services.experimenters import create_experimenter
from studyapp.services.studies import create_study

DEMO_STUDY_NAME = "Edge-MPC field study (paper protocol)"


def seed_demo(
    *, session: Session, username: str = "admin", password: str | None = None
) -> tuple[Experimenter, str | None, Study]:
    """Create the admin ``username`` and the paper study unless they exist.

    Returns ``(admin, password, study)``; ``password`` is None when the account already
    existed (its password is unchanged), else the given or a generated one.
    """
    user = session.exec(select(Experimenter).where(Experimenter.username == username)).first()
    new_password = None
    if user is None:
        new_password = password or secrets.token_urlsafe(12)
        user = create_experimenter(session=session, actor="system:seed-demo",
                                   data=ExperimenterCreate(
            username=username, password=new_password, role=Role.admin))
    study = session.exec(select(Study).where(Study.name == DEMO_STUDY_NAME)).first()
    if study is None:
        study = create_study(session=session, actor="system:seed-demo", data=StudyCreate(
            name=DEMO_STUDY_NAME,
            description="REFERENCE.md section 5: 6 participants in 3 groups of 2; Cross and "
            "Flow; edge-mpc vs crowdattn-rl; 3 trials per planner per scenario; "
            "naturalness and comfort 1-7 after each planner.",
            protocol=paper_protocol(seed=2024)))
    return user, new_password, study
