"""Per-study membership: non-members get 404 (list filtered), observers members read only."""

from __future__ import annotations

from fastapi import FastAPI

from studyapp.core.db import Database
from studyapp.models import Role, StudyMemberCreate, StudyRole, paper_protocol
from studyapp.services import audit, memberships
from tests.factories import ACTOR, make_experimenter
from tests.studyapp.clients import api_client


def test_only_members_see_a_study(app: FastAPI, database: Database) -> None:
    with database.write() as s:
        for name in ("ann", "bob"):
            make_experimenter(s, username=name, role=Role.experimenter)
    ann, bob = api_client(app, "ann"), api_client(app, "bob")
    body = {"name": "Ann's study", "protocol": paper_protocol(seed=1).model_dump(mode="json")}
    r = ann.post("/api/studies", json=body)
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    assert [s["id"] for s in ann.get("/api/studies").json()] == [sid]
    assert bob.get("/api/studies").json() == []
    assert bob.get(f"/api/studies/{sid}").status_code == 404
    assert bob.get(f"/console/studies/{sid}").status_code == 404
    assert bob.get(f"/api/participants?study_id={sid}").status_code == 404
    assert bob.get("/api/participants").status_code == 422  # must name a study
    assert bob.patch(f"/api/studies/{sid}", json={"name": "mine"}).status_code == 404
    with database.write() as s:
        bob_id = memberships.list_members(session=s, study_id=sid)[0].experimenter_id + 1
        memberships.set_member(session=s, study_id=sid, actor=ACTOR, data=StudyMemberCreate(
            experimenter_id=bob_id, role=StudyRole.observer))
    assert bob.get(f"/api/studies/{sid}").status_code == 200
    assert bob.patch(f"/api/studies/{sid}", json={"name": "mine"}).status_code == 403
    assert ann.patch(f"/api/studies/{sid}", json={"name": "Ann's, renamed"}).status_code == 200


def test_last_owner_stays(app: FastAPI, database: Database) -> None:
    with database.write() as s:
        ann = make_experimenter(s, username="ann", role=Role.experimenter)
    c = api_client(app, "ann")
    sid = c.post("/api/studies", json={"name": "x", "protocol": paper_protocol().model_dump(
        mode="json")}).json()["id"]
    with database.write() as s:
        try:
            memberships.remove_member(session=s, study_id=sid, experimenter_id=ann.id or 0,
                                      actor=ACTOR)
            status = 200
        except Exception as exc:
            status = getattr(exc, "status_code", 0)
    assert status == 409


def test_members_api(app: FastAPI, database: Database) -> None:
    """Owners (and admins) manage a study's members through the JSON API; members read the
    list; the last owner stays (409); every change is audited on the study."""
    with database.write() as s:
        ann = make_experimenter(s, username="ann", role=Role.experimenter)
        bob = make_experimenter(s, username="bob", role=Role.experimenter)
    owner, other = api_client(app, "ann"), api_client(app, "bob")
    sid = owner.post("/api/studies", json={"name": "x", "protocol": paper_protocol(
        ).model_dump(mode="json")}).json()["id"]
    url = f"/api/studies/{sid}/members"
    assert other.get(url).status_code == 404  # not a member: the study does not exist
    r = owner.put(url, json={"experimenter_id": bob.id, "role": "observer"})
    assert r.status_code == 200 and r.json()["role"] == "observer"
    assert [(m["username"], m["role"]) for m in other.get(url).json()] == [
        ("ann", "owner"), ("bob", "observer")]
    assert other.put(url, json={"experimenter_id": bob.id, "role": "owner"}).status_code == 403
    assert owner.put(url, json={"experimenter_id": bob.id, "role": "boss"}).status_code == 422
    assert owner.put(url, json={"experimenter_id": 2**40, "role": "observer"}).status_code == 404
    r = owner.put(url, json={"experimenter_id": bob.id, "role": "experimenter"})
    assert r.status_code == 200
    assert other.delete(f"{url}/{ann.id}").status_code == 403  # experimenters don't manage
    r = owner.put(url, json={"experimenter_id": ann.id, "role": "observer"})
    assert r.status_code == 409  # the last owner
    assert owner.delete(f"{url}/{ann.id}").status_code == 409
    assert owner.delete(f"{url}/{bob.id}").status_code == 204
    assert other.get(url).status_code == 404
    assert owner.delete(f"{url}/{bob.id}").status_code == 404
    assert owner.get(f"/api/studies/{2**40}/members").status_code == 404
    with database.read() as s:
        fields = [e.field for e in audit.list_entries(session=s, entity="study",
                                                      entity_id=sid)]
    assert fields.count("member:bob") == 3
