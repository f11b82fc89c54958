"""Audit rows carry their study: a study's bundle holds only its own rows (deleted ratings'
rows included), and migration 0007 back-fills the attribution the service writes."""

from __future__ import annotations

import io
import sqlite3
import zipfile

import pandas as pd
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from sqlalchemy import text
from sqlmodel import Session

from studyapp import exports
from studyapp.core import migrate
from studyapp.core.db import Database, make_engine
from studyapp.models import ExperimenterCreate, Role, StudyMemberCreate, StudyRole, WithdrawMode
from studyapp.services import audit, experimenters, memberships, participants, ratings
from tests.factories import (
    ACTOR,
    PASSWORD,
    Seeded,
    end_all_trials,
    make_experimenter,
    seed_study,
)
from tests.studyapp.clients import api_client

BACKFILLED_FROM = "0006_simjobs"  # the revision before 0007_audit_study


def _two_rated_studies(s: Session) -> tuple[Seeded, Seeded, list[int]]:
    """Studies A and B, each with its session's trials ended and block 0 rated by its first
    participant; A's first participant then withdraws with data deletion. Returns A, B and
    the ids of A's deleted ratings."""
    a = seed_study(s, prefix="A")
    b = seed_study(s, prefix="B")
    deleted: list[int] = []
    for seeded in (a, b):
        end_all_trials(s, seeded.session.id or 0)
        out = ratings.submit_block_ratings(
            session=s, token=seeded.tokens[0], block_id=seeded.blocks[0].id,
            values={"naturalness": 5, "comfort": 3},
            client_submission_id=f"audit-{seeded.study.id:04d}")
        if seeded is a:
            deleted = [r.id for r in out if r.id is not None]
    participants.withdraw_participant(session=s, participant_id=a.participants[0].id or 0,
                                      mode=WithdrawMode.delete, actor=ACTOR, reason="asked")
    experimenters.create_experimenter(session=s, actor=ACTOR, data=ExperimenterCreate(
        username="carol", password=PASSWORD, role=Role.experimenter))
    return a, b, deleted


def _bundle_audit(database: Database, study_id: int) -> pd.DataFrame:
    with database.read() as s:
        blob = exports.study_bundle(session=s, study_id=study_id)
    z = zipfile.ZipFile(io.BytesIO(blob))
    assert exports.AUDIT_NOTE in z.read("codebook.md").decode()
    return pd.read_csv(io.BytesIO(z.read("audit_log.csv")), dtype=str, keep_default_na=False)


def test_bundle_holds_only_its_studys_audit_rows(database: Database) -> None:
    with database.write() as s:
        a, b, deleted = _two_rated_studies(s)
    assert len(deleted) == 2
    with database.read() as s:
        assert ratings.count_ratings(session=s, participant_id=a.participants[0].id or 0) == 0
        everything = audit.list_entries(session=s, limit=None)
        a_ids = {str(p.id) for p in a.participants}
        b_ids = {str(p.id) for p in b.participants}
    log_a = _bundle_audit(database, a.study.id or 0)
    log_b = _bundle_audit(database, b.study.id or 0)
    assert set(log_a["study_id"]) == {str(a.study.id)}
    assert set(log_b["study_id"]) == {str(b.study.id)}
    # the deleted ratings' rows stay in A's export (their rows no longer exist)
    rated = log_a[log_a["entity"] == "rating"]
    assert set(rated["entity_id"]) == {str(i) for i in deleted}
    assert rated["new"].str.contains("hmac:").all()  # sealed: no value in the log
    assert {"withdrawn_at", "ratings"} <= set(
        log_a.loc[log_a["entity"] == "participant", "field"])
    # each side holds its own participants' rows and none of the other's
    assert set(log_a.loc[log_a["entity"] == "participant", "entity_id"]) == a_ids
    assert set(log_b.loc[log_b["entity"] == "participant", "entity_id"]) == b_ids
    # A, B and the unattributed account rows partition the one chain
    ids_a, ids_b = set(log_a["id"].astype(int)), set(log_b["id"].astype(int))
    unattributed = {e.id for e in everything if e.study_id is None}
    assert not ids_a & ids_b
    assert ids_a | ids_b | unattributed == {e.id for e in everything}
    assert {e.entity for e in everything if e.study_id is None} == {"experimenter"}
    # each exported row is the chain's row: same hash, and linked to its predecessor there
    by_id = {e.id: e for e in everything}
    for row in log_a.itertuples(index=False):
        entry = by_id[int(row.id)]
        assert (row.hash, row.prev_hash) == (entry.hash, entry.prev_hash)
        if entry.id and entry.id > 1:
            assert by_id[entry.id - 1].hash == entry.prev_hash


def test_migration_backfills_what_the_service_writes(db_url: str, db_backend: str) -> None:
    """On a migrated database (SQLite file or PostgreSQL): rows written by the service, then
    the column dropped (downgrade) and back-filled (upgrade) hold the same study ids."""
    url = db_url
    db = Database(make_engine(url))
    with db.write() as s:
        a, b, deleted = _two_rated_studies(s)
    with db.read() as s:
        written = {e.id: e.study_id for e in s.exec(text("SELECT id, study_id FROM audit_log"))}
    db.dispose()
    assert sum(sid is not None for sid in written.values()) > 20
    migrate.downgrade(url, BACKFILLED_FROM)
    migrate.upgrade(url)
    db = Database(make_engine(url))
    with db.read() as s:
        backfilled = {e.id: e.study_id for e in s.exec(text("SELECT id, study_id FROM audit_log"))}
        assert audit.verify_chain(session=s).ok  # study_id is not hashed
        rating_rows = audit.list_entries(session=s, entity="rating")
    assert backfilled == written
    assert {e.study_id for e in rating_rows if int(e.entity_id) in deleted} == {a.study.id}
    assert b.study.id in set(backfilled.values())
    db.dispose()
    if db_backend != "sqlite":
        return
    # the append-only triggers are back
    path = make_engine(url).url.database
    assert path is not None
    con = sqlite3.connect(path)
    for sql in ("UPDATE audit_log SET study_id = NULL WHERE id = 1",
                "DELETE FROM audit_log WHERE id = 1"):
        with pytest.raises(sqlite3.IntegrityError, match="append-only"):
            con.execute(sql)
    con.close()


def test_audit_api_shows_members_only_their_studies_rows(
        app: FastAPI, database: Database, admin_client: TestClient) -> None:
    with database.write() as s:
        a, b, _deleted = _two_rated_studies(s)
        ann = make_experimenter(s, username="ann", role=Role.experimenter)
        memberships.set_member(session=s, study_id=a.study.id or 0, actor=ACTOR,
                               data=StudyMemberCreate(experimenter_id=ann.id or 0,
                                                      role=StudyRole.observer))
    c = api_client(app, "ann")
    rows = c.get("/api/audit", params={"limit": 10_000}).json()
    assert rows and {e["study_id"] for e in rows} == {a.study.id}
    assert c.get("/api/audit", params={"study_id": a.study.id}).json() == rows[:1000]
    assert c.get("/api/audit", params={"study_id": b.study.id}).status_code == 404
    everything = admin_client.get("/api/audit", params={"limit": 10_000}).json()
    assert {e["study_id"] for e in everything} == {a.study.id, b.study.id, None}
    only_b = admin_client.get("/api/audit", params={"study_id": b.study.id,
                                                    "limit": 10_000}).json()
    assert only_b and {e["study_id"] for e in only_b} == {b.study.id}
