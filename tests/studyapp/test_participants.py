"""Participant registration (consent, token) and withdrawal keep vs delete."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from pydantic import ValidationError
from sqlmodel import select

from studyapp.core.db import Database
from studyapp.core.security import hash_token
from studyapp.errors import Conflict, Invalid, NotFound
from studyapp.models import ParticipantCreate, ParticipantUpdate, Rating, WithdrawMode
from studyapp.services import audit, participants, ratings
from tests.factories import ACTOR, Seeded, end_all_trials


def _rate_all(database: Database, seeded: Seeded, who: int) -> None:
    with database.write() as s:
        end_all_trials(s, seeded.session.id or 0)
        for b in seeded.blocks:
            ratings.submit_block_ratings(session=s, token=seeded.tokens[who], block_id=b.id,
                                         values={"naturalness": 5, "comfort": 2},
                                         client_submission_id=f"w-{who}-{b.id:05d}")


def _ratings_of(database: Database, pid: int) -> int:
    with database.read() as s:
        return len(list(s.exec(select(Rating).where(Rating.participant_id == pid))))


@pytest.mark.parametrize("mode", [WithdrawMode.keep, WithdrawMode.delete])
def test_withdrawal(seeded: Seeded, database: Database, mode: WithdrawMode) -> None:
    _rate_all(database, seeded, 0)
    _rate_all(database, seeded, 1)
    pid = seeded.participants[0].id
    with database.write() as s:
        p = participants.withdraw_participant(session=s, participant_id=pid, mode=mode, actor=ACTOR,
                                              reason="asked to stop")
    assert p.withdrawn_at is not None
    expected = 0 if mode is WithdrawMode.delete else 8
    assert _ratings_of(database, pid) == expected
    assert _ratings_of(database, seeded.participants[1].id) == 8  # others untouched
    with database.read() as s:
        p = participants.get_participant(session=s, participant_id=pid)
        assert p.code == "T-001" and p.consent_version == "v1"
        assert (p.age_band, p.robot_familiarity, p.data_deleted) == (
            (None, None, True) if mode is WithdrawMode.delete else ("25-34", 3, False))
        fields = [e.field for e in audit.list_entries(session=s, entity="participant",
                                                      entity_id=pid)]
        assert "withdrawn_at" in fields and (("ratings" in fields) == (mode == "delete"))
        assert audit.verify_chain(session=s).ok
    with database.write() as s, pytest.raises(Conflict):
        participants.withdraw_participant(session=s, participant_id=pid, mode=mode, actor=ACTOR)


def test_register_requires_consent_and_stores_only_token_hash(
    seeded: Seeded, database: Database
) -> None:
    with pytest.raises(ValidationError, match="consent_given"):  # the model (and OpenAPI)
        ParticipantCreate(study_id=seeded.study.id, consent_version="v1", consent_given=False)
    with database.write() as s:
        with pytest.raises(Invalid) as err:  # the service's own check, for unvalidated input
            participants.register_participant(session=s, actor=ACTOR, data=ParticipantCreate
                                              .model_construct(study_id=seeded.study.id,
                                                               consent_version="v1",
                                                               consent_given=False))
        assert err.value.field == "consent_given"
        p, token = participants.register_participant(session=s, actor=ACTOR, data=ParticipantCreate(
            study_id=seeded.study.id, consent_version="v2", consent_given=True))
    assert len(token) >= 43 and p.token_hash == hash_token(token) and token not in p.token_hash
    assert p.code.startswith("P-") and len(p.code) == 7


def test_participant_api(admin_client: TestClient, seeded: Seeded) -> None:
    r = admin_client.post("/api/participants", json={
        "study_id": seeded.study.id, "consent_version": "v1", "consent_given": True,
        "age_band": "35-44", "robot_familiarity": 2})
    assert r.status_code == 201, r.text
    assert "token" in r.json() and "token_hash" not in r.json()
    pid = r.json()["id"]
    listed = admin_client.get("/api/participants").json()
    assert all("token" not in p and "token_hash" not in p for p in listed)
    r = admin_client.post("/api/participants", json={
        "study_id": seeded.study.id, "consent_version": "v1", "consent_given": True,
        "robot_familiarity": 8})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == "robot_familiarity"
    r = admin_client.post(f"/api/participants/{pid}/withdraw", json={"mode": "delete"})
    assert r.status_code == 200 and r.json()["data_deleted"] is True
    r = admin_client.post(f"/api/participants/{pid}/withdraw", json={"mode": "keep"})
    assert r.status_code == 409


def test_reissue_token_kills_the_old_link(seeded: Seeded, database: Database) -> None:
    old = seeded.tokens[0]
    with database.write() as s:
        p, new = participants.reissue_token(session=s, participant_id=seeded.participants[0].id,
                                            actor=ACTOR)
        assert new != old
        assert participants.participant_by_token(session=s, token=new).id == p.id
        with pytest.raises(NotFound):
            participants.participant_by_token(session=s, token=old)


def test_deleted_data_does_not_survive_in_the_audit_log(
    seeded: Seeded, database: Database
) -> None:
    with database.write() as s:
        end_all_trials(s, seeded.session.id or 0)
        ratings.submit_block_ratings(session=s, token=seeded.tokens[0],
                                     block_id=seeded.blocks[0].id,
                                     values={"naturalness": 6, "comfort": 2},
                                     client_submission_id="audit-value-1")
        participants.update_participant(session=s, participant_id=seeded.participants[0].id,
                                        actor=ACTOR, data=ParticipantUpdate(age_band="65+"))
        participants.withdraw_participant(session=s, participant_id=seeded.participants[0].id,
                                          mode=WithdrawMode.delete, actor=ACTOR)
        rows = [e for e in audit.list_entries(session=s)
                if e.entity in ("rating", "participant") and e.entity_id in (
                    str(seeded.participants[0].id), "1", "2")]
    logged = " ".join(f"{e.old} {e.new}" for e in rows if e.entity == "rating" or
                      e.field in ("age_band", "robot_familiarity"))
    assert "65+" not in logged and "25-34" not in logged
    sealed = [e for e in rows if e.entity == "rating"]
    assert len(sealed) == 2  # the audit rows stay, holding seals, not values
    assert all(e.new is not None and e.new.startswith('"hmac:') and len(e.new) == 2 + 5 + 32
               for e in sealed)
