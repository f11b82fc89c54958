"""The OpenAPI declares the constraints the server enforces (consent, enums, key patterns,
bounds), and the server refuses what the schema refuses (422 naming the field)."""

from __future__ import annotations

import re
from typing import Any

from fastapi.testclient import TestClient

from studyapp.models import KEY_PATTERN, STUDY_KEY_PATTERN, SessionStatus, TrialOutcome
from studyapp.services.studies import new_study_key
from tests.factories import Seeded


def _schemas(client: TestClient) -> dict[str, Any]:
    r = client.get("/openapi.json")
    assert r.status_code == 200
    schemas: dict[str, Any] = r.json()["components"]["schemas"]
    return schemas


def _prop(schemas: dict[str, Any], model: str, name: str) -> dict[str, Any]:
    """A property's schema, the non-null branch of an optional one, refs resolved."""
    prop: dict[str, Any] = schemas[model]["properties"][name]
    options = [o for o in prop.get("anyOf", [prop]) if o.get("type") != "null"]
    prop = options[0]
    if "$ref" in prop:
        prop = schemas[prop["$ref"].rsplit("/", 1)[1]]
    return prop


def test_schema_declares_the_enforced_constraints(client: TestClient) -> None:
    s = _schemas(client)
    consent = _prop(s, "ParticipantCreate", "consent_given")
    assert consent["const"] is True and consent["type"] == "boolean"
    assert "consent_given" in s["ParticipantCreate"]["required"]
    # enums
    assert _prop(s, "SessionUpdate", "status")["enum"] == [v.value for v in SessionStatus]
    assert _prop(s, "TrialUpdate", "outcome")["enum"] == [v.value for v in TrialOutcome]
    assert _prop(s, "OutcomeCorrection", "outcome")["enum"] == [v.value for v in TrialOutcome]
    assert set(_prop(s, "TrialUpdate", "status")["enum"]) >= {"running", "completed"}
    assert _prop(s, "ExperimenterCreate", "role")["enum"] == ["admin", "experimenter",
                                                                 "observer"]
    assert _prop(s, "StudyProtocol", "counterbalancing")["enum"] == ["paper", "williams"]
    assert set(_prop(s, "StudyProtocol", "flip")["enum"]) == {"between_sessions",
                                                              "within_session"}
    assert _prop(s, "Withdrawal", "mode")["enum"] == ["keep", "delete"]
    assert _prop(s, "StudyMemberCreate", "role")["enum"] == ["owner", "experimenter",
                                                                "observer"]
    # key patterns
    for model in ("RatingItem", "DemographicItem"):
        assert _prop(s, model, "key")["pattern"] == KEY_PATTERN
    assert _prop(s, "RatingCreate", "item")["pattern"] == KEY_PATTERN
    answers = _prop(s, "ParticipantCreate", "demographics")
    assert answers["propertyNames"]["pattern"] == KEY_PATTERN
    assert answers["additionalProperties"]["maxLength"] == 64
    code = _prop(s, "ParticipantCreate", "code")
    assert code["pattern"] == r"^[A-Z0-9-]+$" and code["maxLength"] == 16
    assert _prop(s, "ExperimenterCreate", "username")["pattern"] == r"^[A-Za-z0-9_.@-]+$"
    assert re.fullmatch(_prop(s, "BlockRatingsCreate", "client_submission_id")["pattern"],
                        "abc-123.x")
    for model, name in (("StudyPublic", "key"), ("StudyMemberPublic", "study_key")):
        assert _prop(s, model, name)["pattern"] == STUDY_KEY_PATTERN
    keys = {new_study_key() for _ in range(50)}
    assert len(keys) == 50 and all(re.fullmatch(STUDY_KEY_PATTERN, k) for k in keys)
    # bounds
    assert (_prop(s, "RatingCreate", "value")["minimum"],
            _prop(s, "RatingCreate", "value")["maximum"]) == (1, 7)
    assert _prop(s, "StudyProtocol", "n_groups")["maximum"] == 26
    assert _prop(s, "ExperimenterCreate", "password")["minLength"] == 8


def _loc(r: Any) -> list[object]:
    assert r.status_code == 422, r.text
    loc: list[object] = r.json()["detail"][0]["loc"]
    return loc


def test_server_refuses_what_the_schema_refuses(admin_client: TestClient,
                                                seeded: Seeded) -> None:
    base = {"study_id": seeded.study.id, "consent_version": "v1", "consent_given": True}
    r = admin_client.post("/api/participants", json=base | {"consent_given": False})
    assert _loc(r) == ["body", "consent_given"]
    r = admin_client.post("/api/participants", json=base | {"code": "bad code"})
    assert _loc(r) == ["body", "code"]
    r = admin_client.post("/api/participants", json=base | {"demographics": {"Age Band": "x"}})
    assert _loc(r)[:2] == ["body", "demographics"]
    r = admin_client.post("/api/participants", json=base | {"demographics": {
        "age_band": "x" * 65}})
    assert _loc(r)[:2] == ["body", "demographics"]
    r = admin_client.post("/api/experimenters", json={"username": "two words",
                                                      "password": "long-enough-pw"})
    assert _loc(r) == ["body", "username"]
    trial = seeded.blocks[0].id  # any id: the body is refused before the row is looked up
    r = admin_client.post(f"/api/trials/{trial}/outcome",
                          json={"outcome": "flying", "reason": "typo"})
    assert _loc(r) == ["body", "outcome"]
    # what the schema allows still goes through
    r = admin_client.post("/api/participants", json=base | {"code": "OK-01",
                                                            "demographics": {"age_band": "18-24"}})
    assert r.status_code == 201, r.text
