"""Study create/edit, freeze on the first session, new version on edits after that."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from studyapp.core.db import Database
from studyapp.errors import Conflict
from studyapp.models import StudyProtocol, StudyUpdate, paper_protocol
from studyapp.services import sessions, studies
from tests.factories import ACTOR, make_participants, make_session, make_study


def test_edit_before_freeze_changes_in_place(database: Database) -> None:
    with database.write() as s:
        study = make_study(s)
        edited = studies.edit_study(session=s, study_id=study.id, actor=ACTOR,
                                    data=StudyUpdate(name="Renamed"))
    assert edited.id == study.id and edited.version == 1 and edited.name == "Renamed"


def test_first_session_freezes_and_edit_makes_new_version(database: Database) -> None:
    with database.write() as s:
        study = make_study(s)
        people = make_participants(s, study_id=study.id, n=6)
        session = make_session(s, study=study, people=[p for p, _ in people])
        assert study.frozen_at is not None
        proto = paper_protocol(seed=7).model_copy(update={"trials_per_block": 4})
        v2 = studies.edit_study(session=s, study_id=study.id, actor=ACTOR,
                                data=StudyUpdate(protocol=proto, reason="4 trials"))
        assert (v2.id != study.id, v2.version, v2.key, v2.supersedes_id) == (
            True, 2, study.key, study.id)
        assert v2.frozen_at is None
        assert v2.get_protocol().trials_per_block == 4
        # the old version and its session are unchanged
        old = studies.get_study(session=s, study_id=study.id)
        assert old.get_protocol().trials_per_block == 3
        assert sessions.get_session(session=s, session_id=session.id).study_id == study.id
        with pytest.raises(Conflict, match="latest version"):
            studies.edit_study(session=s, study_id=study.id, actor=ACTOR,
                               data=StudyUpdate(name="again"))
        assert [v.version for v in studies.list_versions(session=s, key=study.key)] == [1, 2]
        assert [v.id for v in studies.list_studies(session=s)] == [v2.id]


def test_next_session_after_new_version_continues_rows(database: Database) -> None:
    with database.write() as s:
        study = make_study(s)
        people = make_participants(s, study_id=study.id, n=12)
        make_session(s, study=study, people=[p for p, _ in people[:6]])
        v2 = studies.edit_study(session=s, study_id=study.id, actor=ACTOR,
                                data=StudyUpdate(description="v2"))
        second = make_session(s, study=v2, people=[p for p, _ in people[6:]])
        assert (second.study_id, second.cb_row) == (v2.id, 1)


def test_protocol_validation() -> None:
    base = paper_protocol().model_dump()
    with pytest.raises(ValueError, match="unique"):
        StudyProtocol.model_validate({**base, "conditions": ["a", "a"]})
    bad_items = [{"key": "x", "prompt": "?", "anchors": {1: "lo", 8: "hi"}}]
    with pytest.raises(ValueError, match="anchor"):
        StudyProtocol.model_validate({**base, "rating_items": bad_items})


def test_study_api_roundtrip(admin_client: TestClient) -> None:
    proto = paper_protocol().model_dump(mode="json")
    r = admin_client.post("/api/studies", json={"name": "API study", "protocol": proto})
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    assert r.json()["protocol"]["rating_items"][0]["anchors"]["1"] == "very unnatural"
    r = admin_client.patch(f"/api/studies/{sid}", json={"description": "d"})
    assert r.status_code == 200 and r.json()["version"] == 1
    assert admin_client.get(f"/api/studies/{sid}").json()["description"] == "d"
    assert admin_client.get("/api/studies/12345").status_code == 404
    r = admin_client.post("/api/studies", json={"name": "", "protocol": proto})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == "name"
