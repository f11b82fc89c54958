"""What ``python -m tests.studyapp.schemathesis_cli --checks all`` (every phase) found, held:
the server refuses what the document refuses, and a method a path does not offer is a 405
naming the path's methods (issue 20 §2)."""

from __future__ import annotations

from typing import Any

import pytest
from fastapi.testclient import TestClient

from studyapp.core.db import Database
from studyapp.models import Experimenter, StudySession
from tests.factories import Seeded, make_experimenter
from tests.studyapp.schemathesis_hooks import ends_the_login


def _names(r: Any, loc: list[object]) -> bool:
    """Whether a 422 body names ``loc`` (FastAPI's shape)."""
    return r.status_code == 422 and any(e["loc"] == loc for e in r.json()["detail"])


@pytest.mark.parametrize("flag", [0, 1, "yes", "false", "off", None])
def test_account_flag_takes_only_json_booleans(admin_client: TestClient, database: Database,
                                               flag: object) -> None:
    """``active`` is ``boolean`` in the document: 0, 1, "yes", "false" are refused (pydantic's
    lax mode read 0 as false and deactivated the account), nothing changes."""
    with database.write() as s:
        other = make_experimenter(s, username="bob")
    r = admin_client.patch(f"/api/experimenters/{other.id}", json={"active": flag})
    if flag is None:  # null: "leave it" (the field is optional and nullable)
        assert r.status_code == 200 and r.json()["active"] is True
        return
    assert _names(r, ["body", "active"]), r.text
    with database.read() as s:
        stored = s.get(Experimenter, other.id)
        assert stored is not None and stored.active is True
    r = admin_client.patch(f"/api/experimenters/{other.id}", json={"active": False})
    assert r.status_code == 200 and r.json()["active"] is False


@pytest.mark.parametrize("flag", [0, 1, "yes", "true"])
def test_session_confirm_flag_takes_only_json_booleans(admin_client: TestClient,
                                                       database: Database, seeded: Seeded,
                                                       flag: object) -> None:
    session_id = seeded.session.id
    r = admin_client.patch(f"/api/sessions/{session_id}",
                           json={"notes": "changed", "confirm_unmarked": flag})
    assert _names(r, ["body", "confirm_unmarked"]), r.text
    with database.read() as s:
        stored = s.get(StudySession, session_id)
        assert stored is not None and stored.notes != "changed"
    r = admin_client.patch(f"/api/sessions/{session_id}",
                           json={"notes": "changed", "confirm_unmarked": False})
    assert r.status_code == 200 and r.json()["notes"] == "changed"


def test_run_actions_route_leaves_sibling_paths_to_their_own_methods(
        admin_client: TestClient) -> None:
    """``POST /api/runs/{run_pk}/{action}`` matched ``POST /api/runs/1/bag`` and answered 422
    ("action: 'stop', 'estop' or 'resume'"): the document offers only GET there, so 405 with
    ``Allow: GET``. The actions themselves still reach the route (404: no such run)."""
    for sibling in ("bag", "metrics"):
        r = admin_client.post(f"/api/runs/1/{sibling}")
        assert r.status_code == 405, (sibling, r.text)
        assert r.headers["allow"] == "GET", sibling
    for action in ("stop", "estop", "resume"):
        r = admin_client.post(f"/api/runs/1/{action}")
        assert r.status_code == 404, (action, r.text)
        r = admin_client.get(f"/api/runs/1/{action}")
        assert r.status_code == 405 and r.headers["allow"] == "POST", action
    assert admin_client.post("/api/runs/1/interrupt", json={}).status_code != 405
    assert admin_client.post("/api/runs/1/nothing").status_code == 404
    doc = admin_client.get("/openapi.json").json()["paths"]
    params = doc["/api/runs/{run_pk}/{action}"]["post"]["parameters"]
    action = next(p for p in params if p["name"] == "action")
    assert action["schema"]["enum"] == ["stop", "estop", "resume"]


def test_schemathesis_run_keeps_its_own_admin(monkeypatch: pytest.MonkeyPatch) -> None:
    """The CLI's filter drops only the cases that demote or deactivate the run's admin."""
    monkeypatch.setenv("CROWDNAV_ST_ADMIN_ID", "7")
    path = "/api/experimenters/{experimenter_id}"
    assert ends_the_login("PATCH", path, {"experimenter_id": 7}, {"active": False})
    assert ends_the_login("PATCH", path, {"experimenter_id": 7}, {"role": "observer"})
    assert not ends_the_login("PATCH", path, {"experimenter_id": 7}, {"role": "admin"})
    assert not ends_the_login("PATCH", path, {"experimenter_id": 7}, {"active": 0})
    assert not ends_the_login("PATCH", path, {"experimenter_id": 8}, {"active": False})
    assert not ends_the_login("GET", path, {"experimenter_id": 7}, None)
