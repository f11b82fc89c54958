"""POST /api/sessions/{id}/reopen: admins reopen an ended session (audited), others 403."""

from __future__ import annotations

from fastapi import FastAPI
from fastapi.testclient import TestClient

from studyapp.core.db import Database
from studyapp.models import Role, SessionStatus, SessionUpdate, StudyMemberCreate, StudyRole
from studyapp.services import audit, memberships, sessions
from tests.factories import ACTOR, Seeded, make_experimenter
from tests.studyapp.clients import api_client


def test_reopen_is_admin_only_and_audited(app: FastAPI, database: Database, seeded: Seeded,
                                          admin_client: TestClient) -> None:
    sid = seeded.session.id or 0
    url = f"/api/sessions/{sid}/reopen"
    assert admin_client.post(url, json={"reason": "not ended yet"}).status_code == 409
    with database.write() as s:
        sessions.update_session(session=s, session_id=sid, actor=ACTOR, data=SessionUpdate(
            status=SessionStatus.aborted, reason="rain", confirm_unmarked=True))
        exp = make_experimenter(s, username="exp", role=Role.experimenter)
        memberships.set_member(session=s, study_id=seeded.study.id or 0, actor=ACTOR,
                               data=StudyMemberCreate(experimenter_id=exp.id or 0,
                                                      role=StudyRole.owner))
    # a study owner who is not an admin: 403, nothing changes
    r = api_client(app, "exp").post(url, json={"reason": "rain stopped"})
    assert r.status_code == 403
    r = admin_client.post(url, json={"reason": ""})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "reason"]
    r = admin_client.post(url, json={"reason": "rain stopped"})
    assert r.status_code == 200, r.text
    assert (r.json()["status"], r.json()["ended_at"]) == ("running", None)
    with database.read() as s:
        rows = audit.list_entries(session=s, entity="session", entity_id=sid)
        assert audit.verify_chain(session=s).ok
    last = [e for e in rows if e.field == "status"][-1]
    assert (last.old, last.new, last.reason) == ('"aborted"', '"running"',
                                                 "reopened: rain stopped")
    assert last.actor.startswith("experimenter:") and last.study_id == seeded.study.id
    assert admin_client.post(url, json={"reason": "again"}).status_code == 409  # running now
