"""Audit log: hash chain verifies, tampering is found at the first broken row, append-only."""

from __future__ import annotations

import hashlib
import hmac
import json
import sqlite3
from pathlib import Path

import pytest

from studyapp.core.config import Settings
from studyapp.core.db import Database
from studyapp.models import AuditLog
from studyapp.services import audit
from tests.factories import Seeded


def test_chain_verifies_and_hash_is_hmac_of_canonical_json(
    seeded: Seeded, database: Database, settings: Settings
) -> None:
    with database.read() as s:
        result = audit.verify_chain(session=s)
        first = s.get(AuditLog, 1)
        second = s.get(AuditLog, 2)
    assert result.ok and result.first_broken_id is None and result.rows > 6
    assert first is not None and second is not None
    assert first.prev_hash == "0" * 64 and second.prev_hash == first.hash
    payload = {
        "id": 1, "at": first.at.isoformat(timespec="microseconds"),
        "utc_offset_min": first.utc_offset_min, "actor": first.actor, "entity": "study",
        "entity_id": first.entity_id, "field": "*", "old": None, "new": first.new,
        "reason": first.reason, "prev_hash": "0" * 64, "keyed": True,
    }
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    key = (settings.data_dir() / "audit.key").read_text().strip().encode()
    assert first.keyed
    assert first.hash == hmac.new(key, (text + "0" * 64).encode(), hashlib.sha256).hexdigest()
    assert first.hash != hashlib.sha256((text + "0" * 64).encode()).hexdigest()


def test_every_change_is_audited(seeded: Seeded, database: Database) -> None:
    with database.read() as s:
        entities = [e.entity for e in audit.list_entries(session=s)]
    assert entities.count("participant") == 6
    assert "session" in entities and "study" in entities


def _tamper(db_path: Path, sql: str) -> None:
    con = sqlite3.connect(db_path)
    con.execute("DROP TRIGGER audit_log_no_update")
    con.execute("DROP TRIGGER audit_log_no_delete")
    con.execute(sql)
    con.commit()
    con.close()


@pytest.mark.parametrize(
    ("sql", "broken", "problem"),
    [
        ("UPDATE audit_log SET new = '\"P-EVIL\"' WHERE id = 3", 3, "contents"),
        ("UPDATE audit_log SET hash = 'x' || substr(hash, 2) WHERE id = 4", 4, "contents"),
        ("DELETE FROM audit_log WHERE id = 5", 6, "missing"),
    ],
)
def test_tampered_row_is_detected(
    seeded: Seeded, database: Database, db_path: Path, sql: str, broken: int, problem: str
) -> None:
    database.dispose()
    _tamper(db_path, sql)
    with database.read() as s:
        result = audit.verify_chain(session=s)
    assert not result.ok
    assert result.first_broken_id == broken
    assert problem in (result.problem or "")


def test_sqlite_triggers_make_the_log_append_only(seeded: Seeded, db_path: Path) -> None:
    con = sqlite3.connect(db_path)
    with pytest.raises(sqlite3.IntegrityError, match="append-only"):
        con.execute("UPDATE audit_log SET reason = 'x' WHERE id = 1")
    with pytest.raises(sqlite3.IntegrityError, match="append-only"):
        con.execute("DELETE FROM audit_log")
    con.close()


def test_audit_api(admin_client, seeded: Seeded) -> None:
    r = admin_client.get("/api/audit/verify")
    assert r.status_code == 200 and r.json()["ok"] is True
    r = admin_client.get("/api/audit", params={"entity": "participant"})
    assert r.status_code == 200 and len(r.json()) == 6
