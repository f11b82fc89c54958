"""Audit chain: keyed (HMAC), covers a trial's outcome and a rating's value, head checks tail."""

from __future__ import annotations

import sqlite3
from pathlib import Path

from fastapi.testclient import TestClient

from studyapp.core.db import Database
from studyapp.models import AuditHead, TrialOutcome, TrialStatus, TrialUpdate
from studyapp.services import audit, ratings, sessions
from tests.factories import ACTOR, Seeded, end_all_trials


def _drop_triggers(con: sqlite3.Connection) -> None:
    con.execute("DROP TRIGGER audit_log_no_update")
    con.execute("DROP TRIGGER audit_log_no_delete")


def _end_first_trial(seeded: Seeded, database: Database) -> int:
    with database.write() as s:
        trial = sessions.session_detail(session=s, session_id=seeded.session.id or 0
                                        ).blocks[0].trials[0]
        sessions.mark_trial(session=s, trial_id=trial.id, actor=ACTOR, data=TrialUpdate(
            status=TrialStatus.completed, outcome=TrialOutcome.reached_goal))
    return trial.id


def test_edited_trial_outcome_is_detected(seeded: Seeded, database: Database,
                                          db_path: Path) -> None:
    trial_id = _end_first_trial(seeded, database)
    with database.read() as s:
        assert audit.verify_chain(session=s).ok
    con = sqlite3.connect(db_path)
    con.execute("UPDATE trial SET outcome = 'collision' WHERE id = ?", (trial_id,))
    con.commit()
    con.close()
    with database.read() as s:
        result = audit.verify_chain(session=s)
    assert not result.ok and f"trial {trial_id}" in (result.problem or "")


def test_edited_rating_value_is_detected(seeded: Seeded, database: Database,
                                         db_path: Path) -> None:
    with database.write() as s:
        end_all_trials(s, seeded.session.id or 0)
        stored = ratings.submit_block_ratings(
            session=s, token=seeded.tokens[0], block_id=seeded.blocks[0].id,
            values={"naturalness": 6, "comfort": 2}, client_submission_id="edit-check-1")
    with database.read() as s:
        assert audit.verify_chain(session=s).ok  # the sealed values match what is stored
    con = sqlite3.connect(db_path)
    con.execute("UPDATE rating SET value = 7 WHERE id = ?", (stored[0].id,))
    con.commit()
    con.close()
    with database.read() as s:
        result = audit.verify_chain(session=s)
    assert not result.ok and result.problem == (
        f"rating {stored[0].id}: stored value differs from the audited value")


def test_rewritten_row_without_the_key_is_detected(seeded: Seeded, database: Database,
                                                   db_path: Path) -> None:
    """An attacker recomputing the old unkeyed sha256 for an edited row is still caught."""
    with database.read() as s:
        row = audit.list_entries(session=s)[2]
    forged = row.model_dump() | {"new": '"P-EVIL"', "keyed": False}
    forged_hash = audit.compute_hash(forged)  # sha256, what today's code would accept
    con = sqlite3.connect(db_path)
    _drop_triggers(con)
    con.execute("UPDATE audit_log SET new = ?, hash = ?, keyed = 0 WHERE id = ?",
                ('"P-EVIL"', forged_hash, row.id))
    con.commit()
    con.close()
    with database.read() as s:
        result = audit.verify_chain(session=s)
    assert not result.ok and result.first_broken_id == row.id


def test_wrong_key_fails(seeded: Seeded, database: Database) -> None:
    with database.read() as s:
        assert audit.verify_chain(session=s).ok
        assert not audit.verify_chain(session=s, key=b"x" * 64).ok


def test_deleted_tail_is_detected_against_an_exported_head(
        seeded: Seeded, database: Database, db_path: Path) -> None:
    with database.read() as s:
        head = audit.head(session=s)
    assert head.rows == head.last_id > 6
    exported = AuditHead.model_validate_json(head.model_dump_json())  # kept outside the db
    con = sqlite3.connect(db_path)
    _drop_triggers(con)
    con.execute("DELETE FROM audit_log WHERE id >= ?", (head.last_id - 1,))
    con.commit()
    con.close()
    with database.read() as s:
        assert audit.verify_chain(session=s).ok  # the shortened chain is self-consistent
        result = audit.verify_chain(session=s, expected_head=exported)
    assert not result.ok and "tail was deleted" in (result.problem or "")


def test_rating_value_is_sealed_not_stored() -> None:
    key = b"k" * 32
    sealed = {v: audit.seal(key, entity="rating", entity_id=5, value=v) for v in range(1, 8)}
    assert len(set(sealed.values())) == 7
    assert all(s.startswith("hmac:") and len(s) == 5 + 32 for s in sealed.values())
    assert audit.seal(key, entity="rating", entity_id=6, value=3) != sealed[3]
    assert audit.seal(b"j" * 32, entity="rating", entity_id=5, value=3) != sealed[3]


def test_audit_head_over_the_api_matches_the_chain(admin_client: TestClient,
                                                   seeded: Seeded, database: Database) -> None:
    r = admin_client.get("/api/audit/head")
    assert r.status_code == 200, r.text
    got = AuditHead.model_validate(r.json())
    with database.read() as s:
        rows = audit.list_entries(session=s)
        assert audit.verify_chain(session=s, expected_head=got).ok
    assert (got.rows, got.last_id, got.head_hash) == (len(rows), rows[-1].id, rows[-1].hash)
