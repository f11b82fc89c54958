"""A global ``observer`` account never writes, whatever its role in a study.

The console's write-form pages (``StudyWriter``: the protocol editor, the new-session form)
rest on :func:`memberships.permissions` alone, so a global observer made a study experimenter
must still get 403 there and on the form posts, and see no write form, while a global
experimenter with the same study role writes.
"""

from __future__ import annotations

from fastapi import FastAPI
from fastapi.testclient import TestClient
from sqlalchemy import func
from sqlmodel import select

from studyapp.core.db import Database
from studyapp.models import Experimenter, Participant, Role, Study, StudyRole
from studyapp.services import memberships
from tests.factories import Console, login, make_experimenter
from tests.studyapp.test_web_access import forms_of

REGISTER = {"consent_version": "v1", "consent_given": "yes"}


def _user(database: Database, username: str) -> Experimenter:
    with database.read() as s:
        return s.exec(select(Experimenter).where(Experimenter.username == username)).one()


def _participants(database: Database) -> int:
    with database.read() as s:
        return s.exec(select(func.count()).select_from(Participant)).one()


def test_global_observer_as_study_experimenter_cannot_write(
        app: FastAPI, database: Database, console: Console) -> None:
    with database.write() as s:
        make_experimenter(s, username="exp2", role=Role.experimenter)
    study_url = console.create_paper_study()
    study_id = int(study_url.rsplit("/", 1)[1])
    for username in ("obs", "exp2"):
        r = console.post(f"{study_url}/members", {
            "experimenter_id": str(_user(database, username).id),
            "role": StudyRole.experimenter.value})
        assert r.status_code == 303, r.text
    obs = login(TestClient(app), "obs")
    before = _participants(database)
    r = obs.post(f"{study_url}/participants", REGISTER)
    assert r.status_code == 403, r.text
    assert obs.post(f"{study_url}/edit", {}).status_code == 403
    assert _participants(database) == before
    # the pages that only hold a write form rest on the study permission alone (StudyWriter)
    for url in (f"{study_url}/edit", f"{study_url}/sessions/new"):
        assert obs.get(url).status_code == 403, url
    page = obs.get(study_url)
    assert page.status_code == 200 and forms_of(page.text) == []
    # the same study role on a global experimenter writes
    exp2 = login(TestClient(app), "exp2")
    assert f"{study_url}/participants" in forms_of(exp2.get(study_url).text)
    r = exp2.post(f"{study_url}/participants", REGISTER)
    assert r.status_code == 303, r.text
    assert _participants(database) == before + 1
    # the one decision behind both: the study role, capped by the global role
    with database.read() as s:
        study = s.get(Study, study_id)
        assert study is not None
        can = memberships.permissions(session=s, user=_user(database, "obs"),
                                      study_key=study.key)
    assert can.role is StudyRole.experimenter and not can.write and not can.manage
