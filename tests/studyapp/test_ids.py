"""Ids a request names, wherever they come from (path, query, JSON body, form), share one
bound (:data:`studyapp.models.DbId`: 1 .. 2**63 - 1): outside it a 422 naming the field (a
path segment above it: 404 before routing), never a 500 from the database driver, and
nothing stored. On SQLite and PostgreSQL."""

from __future__ import annotations

from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func
from sqlmodel import select

from studyapp.core.db import Database
from studyapp.models import MAX_ID, Participant, Rating, Role, StudySession
from tests.factories import PASSWORD, Seeded, make_experimenter

TOO_BIG = [MAX_ID + 1, 10**19, 0, -1]
QUERIES = [("/api/participants", "study_id"), ("/api/sessions", "study_id"),
           ("/api/audit", "study_id"), ("/api/ratings", "session_id")]


def _names(r: Any, loc: list[object]) -> bool:
    """Whether a 422 body names ``loc`` (FastAPI's shape, without the input echoed)."""
    return r.status_code == 422 and any(e["loc"] == loc for e in r.json()["detail"])


def _count(database: Database, model: type) -> int:
    with database.read() as s:
        return int(s.exec(select(func.count()).select_from(model)).one())


@pytest.fixture
def member_client(client: TestClient, database: Database, seeded: Seeded) -> TestClient:
    """A non-admin (their lists go through the membership check, which reads the ids)."""
    with database.write() as s:
        make_experimenter(s, username="erin", role=Role.experimenter)
    r = client.post("/api/auth/login", json={"username": "erin", "password": PASSWORD})
    assert r.status_code == 200, r.text
    client.headers["X-CSRF-Token"] = r.json()["csrf_token"]
    return client


@pytest.mark.parametrize("path,param", QUERIES)
def test_query_ids_out_of_range_are_422_naming_the_parameter(
        admin_client: TestClient, seeded: Seeded, path: str, param: str) -> None:
    for ident in TOO_BIG:
        r = admin_client.get(path, params={param: str(ident)})
        assert _names(r, ["query", param]), (path, ident, r.status_code, r.text)
        assert str(ident) not in r.text  # the input is not echoed
    # the largest id is in range: no such row (PostgreSQL's INTEGER columns: 404)
    r = admin_client.get(path, params={param: str(MAX_ID)})
    assert r.status_code in (200, 404), r.text
    assert r.status_code == 404 or r.json() == []


@pytest.mark.parametrize("path,param", QUERIES)
def test_query_ids_out_of_range_are_422_for_members_too(
        member_client: TestClient, path: str, param: str) -> None:
    """The membership check reads the ids before the route validates them."""
    r = member_client.get(path, params={param: str(MAX_ID + 1)})
    assert _names(r, ["query", param]), (path, r.status_code, r.text)


def test_body_ids_out_of_range_are_422_and_store_nothing(
        admin_client: TestClient, database: Database, seeded: Seeded) -> None:
    people = _count(database, Participant)
    for ident in TOO_BIG:
        r = admin_client.post("/api/participants", json={
            "study_id": ident, "consent_version": "v1", "consent_given": True})
        assert _names(r, ["body", "study_id"]), (ident, r.status_code, r.text)
    assert _count(database, Participant) == people
    sessions = _count(database, StudySession)
    ids = [p.id for p in seeded.participants]
    cases: list[tuple[dict[str, object], list[object]]] = [
        ({"study_id": MAX_ID + 1, "groups": [ids[:2], ids[2:4], ids[4:]]}, ["body", "study_id"]),
        ({"study_id": seeded.study.id, "groups": [[MAX_ID + 1, ids[1]], ids[2:4], ids[4:]]},
         ["body", "groups", 0, 0])]
    for body, loc in cases:
        r = admin_client.post("/api/sessions", json={"session_date": "2026-05-05", **body})
        assert _names(r, loc), (loc, r.status_code, r.text)
    assert _count(database, StudySession) == sessions


def test_rating_block_id_out_of_range_is_422_without_login(
        client: TestClient, database: Database, seeded: Seeded) -> None:
    client.cookies.clear()
    ratings = _count(database, Rating)
    for ident in (MAX_ID + 1, 0):
        r = client.post(f"/api/p/{seeded.tokens[0]}/ratings", json={
            "block_id": ident, "item": seeded.items[0], "value": 4,
            "client_submission_id": "sub-000001"})
        assert _names(r, ["body", "block_id"]), (ident, r.status_code, r.text)
    r = client.post(f"/api/p/{seeded.tokens[0]}/blocks/0/ratings",
                    json={"values": {seeded.items[0]: 4}, "client_submission_id": "sub-000002"})
    assert _names(r, ["path", "block_id"]), r.text
    assert _count(database, Rating) == ratings


def test_path_ids_share_the_bound(admin_client: TestClient, seeded: Seeded) -> None:
    """Below the bound a path id is 422; above it the guard answers 404 before routing."""
    for url in ("/api/studies/0", "/api/participants/0", "/api/sessions/0", "/api/trials/0"):
        r = admin_client.get(url)
        param = {"studies": "study_id"}.get(url.split("/")[2], url.split("/")[2][:-1] + "_id")
        assert _names(r, ["path", param]), (url, r.text)
    for url in ("/console/studies/0", "/console/sessions/0", "/console/participants/0"):
        r = admin_client.get(url)
        assert r.status_code == 422 and r.headers["content-type"].startswith("text/html"), url
    assert admin_client.get(f"/api/studies/{MAX_ID + 1}").status_code == 404
    assert admin_client.get(f"/api/studies/{MAX_ID}").status_code == 404  # in range: no row


def test_openapi_declares_the_id_bound(client: TestClient) -> None:
    doc = client.get("/openapi.json").json()
    schemas = doc["components"]["schemas"]
    for model, name in (("ParticipantCreate", "study_id"), ("SessionCreate", "study_id"),
                        ("RatingCreate", "block_id"), ("StudyMemberCreate", "experimenter_id")):
        prop = schemas[model]["properties"][name]
        assert (prop["minimum"], prop["maximum"]) == (1, MAX_ID), (model, prop)
    assert schemas["SessionCreate"]["properties"]["groups"]["items"]["items"]["maximum"] == MAX_ID
    params = {p["name"]: p for p in doc["paths"]["/api/participants"]["get"]["parameters"]}
    study = [o for o in params["study_id"]["schema"]["anyOf"] if o.get("type") == "integer"][0]
    assert (study["minimum"], study["maximum"]) == (1, MAX_ID)


def test_audit_paging_bounds_are_enforced(admin_client: TestClient) -> None:
    """``limit`` / ``offset`` are declared with the ids' maximum: beyond it a 422, not a page."""
    for name in ("limit", "offset"):
        r = admin_client.get("/api/audit", params={name: str(MAX_ID + 1)})
        assert _names(r, ["query", name]), (name, r.text)
        assert admin_client.get("/api/audit", params={name: str(MAX_ID)}).status_code == 200


def test_405_allows_every_documented_method_of_the_path(admin_client: TestClient) -> None:
    """``Allow`` lists what the path offers (the document's methods), not only the first
    route's: /api/participants has GET and POST as two routes."""
    doc = admin_client.get("/openapi.json").json()["paths"]
    for url, path in (("/api/participants", "/api/participants"),
                      ("/api/studies/1/robot", "/api/studies/{study_id}/robot"),
                      ("/api/trials/1/runs", "/api/trials/{trial_id}/runs")):
        r = admin_client.request("OPTIONS", url)
        assert r.status_code == 405, url
        documented = sorted(m.upper() for m in doc[path])
        assert sorted(r.headers["allow"].split(", ")) == documented, (url, r.headers["allow"])
        assert len(documented) >= 2
    r = admin_client.delete("/api/participants")
    assert r.status_code == 405 and r.headers["allow"] == "GET, POST"


def test_bodies_that_do_not_parse_are_declared(client: TestClient) -> None:
    """Operations with a body declare the 400 the body parser can answer."""
    paths = client.get("/openapi.json").json()["paths"]
    ops = [op for item in paths.values() for m, op in item.items() if m in ("post", "put",
                                                                           "patch")]
    with_body = [op for op in ops if op.get("requestBody")]
    assert with_body and all("400" in op["responses"] for op in with_body)


#: every robot route with an id in its path (the JSON API and the console's pages and forms)
ROBOT_API = [("GET", "/api/studies/{}/robot", "study_id"), ("PUT", "/api/studies/{}/robot",
                                                              "study_id"),
             ("POST", "/api/studies/{}/robot/check", "study_id"),
             ("POST", "/api/studies/{}/robot/estop-reset", "study_id"),
             ("POST", "/api/trials/{}/runs", "trial_id"), ("GET", "/api/trials/{}/runs",
                                                            "trial_id"),
             ("GET", "/api/runs/{}", "run_pk"), ("POST", "/api/runs/{}/interrupt", "run_pk"),
             ("POST", "/api/runs/{}/stop", "run_pk"), ("POST", "/api/runs/{}/resume", "run_pk"),
             ("GET", "/api/runs/{}/metrics", "run_pk"), ("POST", "/api/trials/{}/outcome",
                                                         "trial_id"),
             ("GET", "/api/trials/{}/log.csv", "trial_id"), ("GET", "/api/runs/{}/bag", "run_pk"),
             ("POST", "/api/trials/{}/bag", "trial_id")]
ROBOT_CONSOLE = [("GET", "/console/studies/{}/robot"), ("POST", "/console/studies/{}/robot"),
                 ("POST", "/console/studies/{}/robot/check"),
                 ("POST", "/console/studies/{}/robot/estop-reset"),
                 ("GET", "/console/sessions/{}/robot"), ("POST", "/console/sessions/{}/robot/bag"),
                 ("POST", "/console/trials/{}/robot/start"),
                 ("POST", "/console/trials/{}/robot/outcome"), ("GET", "/console/runs/{}/live"),
                 ("POST", "/console/runs/{}/interrupt"), ("POST", "/console/runs/{}/stop"),
                 ("GET", "/console/runs/{}/stream"), ("GET", "/console/runs/{}/replay"),
                 ("GET", "/console/runs/{}/log.json")]


@pytest.mark.parametrize("method,url,param", ROBOT_API)
def test_robot_api_path_ids_share_the_bound(admin_client: TestClient, seeded: Seeded,
                                            method: str, url: str, param: str) -> None:
    """0 and -1 are 422 naming the path parameter (before the body, the agent or the
    database is asked); above the bound the guard's 404; nothing written."""
    audit = admin_client.get("/api/audit").json()
    for ident in (0, -1):
        r = admin_client.request(method, url.format(ident))
        assert _names(r, ["path", param]), (method, url, ident, r.status_code, r.text)
    r = admin_client.request(method, url.format(MAX_ID + 1))
    assert r.status_code == 404, (method, url, r.status_code, r.text)
    assert admin_client.get("/api/audit").json() == audit


@pytest.mark.parametrize("method,url", ROBOT_CONSOLE)
def test_robot_console_path_ids_share_the_bound(admin_client: TestClient, seeded: Seeded,
                                                method: str, url: str) -> None:
    """The console's robot pages and forms: the 422 page for 0 (not a 500, not a page of a
    study that is not there); above the bound the guard's 404."""
    csrf = {"csrf_token": admin_client.headers["X-CSRF-Token"]} if method == "POST" else None
    r = admin_client.request(method, url.format(0), data=csrf)
    assert r.status_code == 422 and r.headers["content-type"].startswith("text/html"), (
        method, url, r.status_code, r.text[:300])
    assert admin_client.request(method, url.format(MAX_ID + 1), data=csrf).status_code == 404
