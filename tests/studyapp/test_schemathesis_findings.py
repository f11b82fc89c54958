"""What ``python -m tests.studyapp.schemathesis_cli --checks all`` (every phase) found, held:
the server refuses what the document refuses, and a method a path does not offer is a 405
naming the path's methods (issue 20 §2)."""

from __future__ import annotations

from typing import Any

import jsonschema_rs  # schemathesis' own validator (dev extra)
import pytest
from fastapi.testclient import TestClient
from sqlmodel import func, select

from studyapp.core.db import Database
from studyapp.models import AGE_BANDS, MAX_ID, Experimenter, Participant, Rating, StudySession
from studyapp.models.robot import TOKEN_PATTERN, RobotSettings
from tests.factories import Seeded, make_experimenter
from tests.studyapp.robot_helpers import TOKEN, add_robot, add_run, batch
from tests.studyapp.schemathesis_rules import ends_the_login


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


def test_age_band_choices_are_in_the_document(admin_client: TestClient, database: Database,
                                              seeded: Seeded) -> None:
    """``age_band`` is one of :data:`AGE_BANDS`: the document said any string up to 8, the
    server refused "" with a 422 (a schema-valid request rejected). Now both say the same."""
    schemas = admin_client.get("/openapi.json").json()["components"]["schemas"]
    for model in ("ParticipantCreate", "ParticipantUpdate", "ParticipantPublic"):
        options = schemas[model]["properties"]["age_band"]["anyOf"]
        assert [o.get("enum") for o in options] == [list(AGE_BANDS), None], model
    pid = seeded.participants[0].id
    for band in AGE_BANDS:
        r = admin_client.patch(f"/api/participants/{pid}", json={"age_band": band})
        assert r.status_code == 200 and r.json()["age_band"] == band, r.text
    r = admin_client.patch(f"/api/participants/{pid}", json={"age_band": ""})
    assert _names(r, ["body", "age_band"]), r.text
    with database.read() as s:
        stored = s.get(Participant, pid)
        assert stored is not None and stored.age_band == AGE_BANDS[-1]


def test_rating_screen_of_a_block_that_does_not_exist_is_404(client: TestClient,
                                                             database: Database,
                                                             seeded: Seeded) -> None:
    """The block id in the form route's path names no block: 404 (it was a 422 naming
    ``body.block_id``, a field the body does not have); the one-item route, whose body names
    the block, still answers 422 naming ``block_id``. Nothing is stored."""
    token, (first, second) = seeded.tokens[0], seeded.items
    missing = max(b.id or 0 for b in seeded.blocks) + 1
    for block in (MAX_ID - 1, missing):  # (PostgreSQL's INTEGER ids: MAX_ID - 1 is beyond them,
        # also a 404, "no row has this id")
        r = client.post(f"/api/p/{token}/blocks/{block}/ratings", json={
            "values": {first: 5, second: 6}, "client_submission_id": "screen-000001"})
        assert r.status_code == 404, r.text
    assert f"block {missing} does not exist" in r.json()["detail"]
    r = client.post(f"/api/p/{token}/ratings", json={
        "block_id": missing, "item": first, "value": 5, "client_submission_id": "item-00001"})
    assert _names(r, ["body", "block_id"]), r.text
    with database.read() as s:
        assert s.exec(select(func.count()).select_from(Rating)).one() == 0
    real = seeded.blocks[0].id  # a real block gets past the check: its trials are not run yet
    r = client.post(f"/api/p/{token}/blocks/{real}/ratings", json={
        "values": {first: 5, second: 6}, "client_submission_id": "screen-000002"})
    assert r.status_code == 409, r.text


def _conforms(doc: dict[str, Any], schema: dict[str, Any], value: object) -> bool:
    """Whether ``value`` is valid against ``schema`` (its ``$ref``s into ``doc``)."""
    whole = {**schema, "components": doc["components"]}
    return bool(jsonschema_rs.Draft202012Validator(whole).is_valid(value))


def test_telemetry_body_and_answers_are_in_the_document(client: TestClient, database: Database,
                                                        seeded: Seeded) -> None:
    """The telemetry route reads its body itself (the token first), so FastAPI documented no
    body and "any JSON" back: the document now declares the batch, the 200 ``Ack`` and the
    409's ``expected_seq``; real batches and answers conform, a batch with a wrong field
    does not."""
    doc = client.get("/openapi.json").json()
    op = doc["paths"]["/api/robot/telemetry"]["post"]
    body = op["requestBody"]["content"]["application/json"]["schema"]
    ok = op["responses"]["200"]["content"]["application/json"]["schema"]
    gap = op["responses"]["409"]["content"]["application/json"]["schema"]
    assert {"400", "401", "404", "409", "413", "422"} <= set(op["responses"])
    with database.write() as s:
        add_robot(s, seeded)
        add_run(s, seeded)
        s.commit()
    auth = {"Authorization": f"Bearer {TOKEN}"}
    first, skipped = batch("run-a", 0), batch("run-a", 2)
    assert _conforms(doc, body, first) and _conforms(doc, body, skipped)
    assert not _conforms(doc, body, {**first, "seq": -1})
    assert not _conforms(doc, body, {**first, "samples": [{"k": 0}]})
    r = client.post("/api/robot/telemetry", json=first, headers=auth)
    assert r.status_code == 200 and _conforms(doc, ok, r.json()) and r.json() == {"acked_seq": 0}
    r = client.post("/api/robot/telemetry", json=skipped, headers=auth)
    assert r.status_code == 409 and _conforms(doc, gap, r.json())
    assert r.json()["expected_seq"] == 1
    assert not _conforms(doc, gap, {"detail": "x"})
    r = client.post("/api/robot/telemetry", json=batch("no-such-run", 0), headers=auth)
    assert r.status_code == 404


@pytest.mark.parametrize("change", [{"token": "tok-\U000b3950"}, {"token": "a\nb"},
                                    {"agent_url": "http://\U000b3950"},
                                    {"agent_url": "http://[::1"},
                                    {"agent_url": "http://127.0.0.1:port"}])
def test_robot_settings_the_agent_client_cannot_send_are_422(
        admin_client: TestClient, database: Database, seeded: Seeded,
        change: dict[str, str]) -> None:
    """Found on PostgreSQL: a non-ASCII robot token (or a URL httpx cannot build) was stored,
    then "Test connection" (and every request to the agent) was a 500 building the request.
    Now PUT refuses it (422 naming the field), the stored settings stay, the check runs."""
    with database.write() as s:
        add_robot(s, seeded)
        s.commit()
    study = seeded.study.id
    body = {"agent_url": "http://127.0.0.1:9", **change}
    r = admin_client.put(f"/api/studies/{study}/robot", json=body)
    field = next(iter(change))
    assert _names(r, ["body", field]), r.text
    with database.read() as s:
        row = s.exec(select(RobotSettings)).one()
        assert (row.token, row.agent_url) == (TOKEN, "http://127.0.0.1:9")
    r = admin_client.post(f"/api/studies/{study}/robot/check")
    assert r.status_code == 200 and r.json()["ok"] is False, r.text
    schema = admin_client.get("/openapi.json").json()["components"]["schemas"]
    assert schema["RobotSettingsUpdate"]["properties"]["token"]["pattern"] == TOKEN_PATTERN
