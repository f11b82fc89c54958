"""``crowdnav db``, ``crowdnav audit verify``, ``crowdnav serve`` settings."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pytest
from alembic.script import ScriptDirectory

from crowdnav.cli import main
from crowdnav.commands.serve import add_arguments, build_settings
from studyapp.core import migrate
from studyapp.core.config import DB_URL_ENV
from tests.factories import sqlite_url


def test_db_upgrade_current_seed_and_audit_verify(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    url = sqlite_url(tmp_path / "cli.sqlite")
    # the head and the revision before it, from the migration scripts themselves
    scripts = ScriptDirectory.from_config(migrate.alembic_config(url))
    head = migrate.head_revision()
    previous = scripts.get_revision(head).down_revision
    assert main(["db", "current", "--db", url]) == 0
    assert f"revision (none) (head {head})" in capsys.readouterr().out
    assert main(["db", "seed-demo", "--db", url]) == 2  # refused: not migrated
    assert "crowdnav db upgrade --db" in capsys.readouterr().err
    assert main(["db", "upgrade", "--db", url]) == 0
    assert f"revision {head}" in capsys.readouterr().out
    assert main(["db", "seed-demo", "--db", url, "--password", "demo-password"]) == 0
    out = capsys.readouterr().out
    assert "login: admin / demo-password" in out and "paper protocol" in out
    assert main(["db", "seed-demo", "--db", url]) == 0
    assert "password unchanged" in capsys.readouterr().out
    assert main(["audit", "verify", "--db", url]) == 0
    assert "audit log OK: 2 rows" in capsys.readouterr().out

    con = sqlite3.connect(tmp_path / "cli.sqlite")
    con.execute("DROP TRIGGER audit_log_no_update")
    con.execute("UPDATE audit_log SET actor = 'someone-else' WHERE id = 2")
    con.commit()
    con.close()
    assert main(["audit", "verify", "--db", url]) == 1
    assert "BROKEN at row 2" in capsys.readouterr().out

    assert main(["db", "downgrade", "--db", url]) == 0
    assert f"revision {previous}" in capsys.readouterr().out


def test_audit_head_exported_then_a_deleted_tail_is_detected(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    url = sqlite_url(tmp_path / "head.sqlite")
    assert main(["db", "upgrade", "--db", url]) == 0
    assert main(["db", "seed-demo", "--db", url, "--password", "demo-password"]) == 0
    head_file = tmp_path / "head.json"
    capsys.readouterr()
    assert main(["audit", "head", "--db", url, "--out", str(head_file)]) == 0
    exported = json.loads(head_file.read_text())
    assert exported["rows"] == exported["last_id"] == 2 and len(exported["head_hash"]) == 64
    assert main(["audit", "head", "--db", url]) == 0
    assert json.loads(capsys.readouterr().out.split("\n", 1)[1]) == exported  # same head
    assert main(["audit", "verify", "--db", url, "--head", str(head_file)]) == 0

    con = sqlite3.connect(tmp_path / "head.sqlite")
    con.execute("DROP TRIGGER audit_log_no_delete")
    con.execute("DELETE FROM audit_log WHERE id = 2")
    con.commit()
    con.close()
    capsys.readouterr()
    assert main(["audit", "verify", "--db", url]) == 0  # the shorter chain is self-consistent
    assert main(["audit", "verify", "--db", url, "--head", str(head_file)]) == 1
    assert "tail was deleted" in capsys.readouterr().out

    bad = tmp_path / "bad.json"
    bad.write_text('{\n  "rows": 2,\n  "last_id": \n}')
    assert main(["audit", "verify", "--db", url, "--head", str(bad)]) == 2
    assert f"{bad}:4: not JSON" in capsys.readouterr().err  # the value missing before "}"
    bad.write_text('{"rows": 2}')
    assert main(["audit", "verify", "--db", url, "--head", str(bad)]) == 2
    assert "not an audit head: last_id" in capsys.readouterr().err


def test_serve_settings(monkeypatch: pytest.MonkeyPatch) -> None:
    import argparse

    for name in DB_URL_ENV:
        monkeypatch.delenv(name, raising=False)
    p = argparse.ArgumentParser()
    add_arguments(p)
    settings, embedded = build_settings(p.parse_args([]))
    assert (settings.host, settings.port, embedded) == ("127.0.0.1", 8000, True)
    assert settings.db_url.endswith("crowdnav-study.sqlite")
    settings, embedded = build_settings(p.parse_args(["--db", "sqlite:///x.db", "--port", "9"]))
    assert (settings.db_url, settings.port, embedded) == ("sqlite:///x.db", 9, False)
    # either variable names an explicit database (never migrated implicitly)
    for name in DB_URL_ENV:
        monkeypatch.setenv(name, f"sqlite:///{name}.db")
        settings, embedded = build_settings(p.parse_args([]))
        assert (settings.db_url, embedded) == (f"sqlite:///{DB_URL_ENV[0]}.db", False)


def test_seed_demo_rejects_a_short_password(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    url = sqlite_url(tmp_path / "pw.sqlite")
    assert main(["db", "upgrade", "--db", url]) == 0
    assert main(["db", "seed-demo", "--db", url, "--password", "short"]) == 2
    assert "password" in capsys.readouterr().err
