"""Engine set-up (WAL etc.), settings validation, migrations, start-up schema check."""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import pytest
from pydantic import ValidationError
from sqlalchemy import inspect, text

from studyapp.core import migrate
from studyapp.core.config import Settings, user_data_dir
from studyapp.core.db import Database, make_engine
from studyapp.errors import DatabaseNotMigrated
from studyapp.main import create_app
from studyapp.models import Trial
from tests.factories import make_settings, make_study, seed_study, sqlite_url


def test_sqlite_connection_pragmas(database: Database, db_path: Path) -> None:
    with database.engine.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        assert conn.exec_driver_sql("PRAGMA busy_timeout").scalar() == 5000
        assert conn.exec_driver_sql("PRAGMA synchronous").scalar() == 1  # NORMAL
        assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
    with database.write() as s:
        make_study(s)
        assert Path(f"{db_path}-wal").stat().st_size > 0  # the write went to the WAL file


def test_engine_is_per_app(settings: Settings) -> None:
    a, b = create_app(settings), create_app(settings)
    assert a.state.database.engine is not b.state.database.engine
    assert a.state.settings is settings


def test_write_session_failure_stores_nothing(database: Database) -> None:
    from tests.factories import make_study

    with pytest.raises(RuntimeError), database.write() as s:
        from studyapp.models import Study

        s.add(Study(key="k", name="x", protocol={}, created_at=dt.datetime.now(dt.UTC)))
        s.flush()
        raise RuntimeError("boom")
    with database.write() as s:
        make_study(s)
    with database.read() as s:
        assert s.exec(text("SELECT count(*) FROM study")).scalar() == 1


def test_settings_from_environment(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv("CROWDNAV_DATABASE_URL", raising=False)
    monkeypatch.setenv("CROWDNAV_DB_URL", sqlite_url(tmp_path / "x.sqlite"))
    monkeypatch.setenv("CROWDNAV_PORT", "8123")
    s = Settings()
    assert s.port == 8123 and s.db_url.endswith("x.sqlite") and s.host == "127.0.0.1"
    assert s.sqlite_path() == tmp_path / "x.sqlite"
    with pytest.raises(ValidationError, match="secret_key"):
        Settings(secret_key="short")


def test_database_url_from_either_variable(monkeypatch: pytest.MonkeyPatch,
                                           tmp_path: Path) -> None:
    """CROWDNAV_DATABASE_URL (documented) and CROWDNAV_DB_URL (older) both set the URL; the
    documented one wins when both are set; the field name still works in code."""
    for name in ("CROWDNAV_DATABASE_URL", "CROWDNAV_DB_URL"):
        monkeypatch.delenv(name, raising=False)
    assert not Settings.db_url_in_env()
    monkeypatch.setenv("CROWDNAV_DB_URL", sqlite_url(tmp_path / "old.sqlite"))
    assert Settings().sqlite_path() == tmp_path / "old.sqlite"
    assert Settings.db_url_in_env()
    monkeypatch.setenv("CROWDNAV_DATABASE_URL", sqlite_url(tmp_path / "new.sqlite"))
    assert Settings().sqlite_path() == tmp_path / "new.sqlite"
    monkeypatch.delenv("CROWDNAV_DB_URL")
    assert Settings().sqlite_path() == tmp_path / "new.sqlite"
    assert Settings(db_url=sqlite_url(tmp_path / "arg.sqlite")).sqlite_path() == (
        tmp_path / "arg.sqlite")
    monkeypatch.setenv("CROWDNAV_DATABASE_URL", "not a url")
    with pytest.raises(ValidationError, match="not an SQLAlchemy database URL"):
        Settings()
    with pytest.raises(ValidationError, match="port"):
        Settings(port=70000)
    with pytest.raises(ValidationError, match="db_url"):
        Settings(db_url="not a url")


def test_data_folder_setting(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """The app's files go to CROWDNAV_DATA_FOLDER when set, else beside the SQLite file, else
    to the user data folder (a PostgreSQL database has no file of its own)."""
    monkeypatch.delenv("CROWDNAV_DATA_FOLDER", raising=False)
    db = sqlite_url(tmp_path / "db" / "x.sqlite")
    assert Settings(db_url=db).data_dir() == tmp_path / "db"
    pg = "postgresql+psycopg://u@localhost/study"
    assert Settings(db_url=pg).data_dir() == user_data_dir()
    monkeypatch.setenv("CROWDNAV_DATA_FOLDER", str(tmp_path / "files"))
    assert Settings(db_url=pg).data_dir() == tmp_path / "files"
    assert Settings(db_url=db).data_dir() == tmp_path / "files"


def test_postgres_url_is_accepted_without_connecting() -> None:
    s = Settings(db_url="postgresql+psycopg://u:p@localhost/study")
    assert not s.is_sqlite and s.sqlite_path() is None


def test_upgrade_from_empty_gives_all_tables(tmp_path: Path) -> None:
    url = sqlite_url(tmp_path / "new.sqlite")
    migrate.upgrade(url)
    engine = make_engine(url)
    assert migrate.current_revision(engine) == migrate.head_revision()
    tables = set(inspect(engine).get_table_names())
    assert {"study", "experimenter", "participant", "study_session", "session_group",
            "group_member", "block", "trial", "rating", "audit_log", "study_member",
            "login_session", "alembic_version"} <= tables
    engine.dispose()


def test_downgrade_one_step_and_upgrade_keeps_data(tmp_path: Path) -> None:
    path = tmp_path / "d.sqlite"
    url = sqlite_url(path)
    migrate.upgrade(url)
    db = Database(make_engine(url))
    with db.write() as s:
        seeded = seed_study(s)
    n_trials = len(seeded.blocks) * 3
    db.dispose()

    migrate.downgrade(url, "0001")
    engine = make_engine(url)
    assert migrate.current_revision(engine) == "0001"
    cols = {c["name"] for c in inspect(engine).get_columns("trial")}
    assert "notes" not in cols
    with engine.connect() as conn:
        assert conn.exec_driver_sql("SELECT count(*) FROM trial").scalar() == n_trials
        assert conn.exec_driver_sql("SELECT count(*) FROM participant").scalar() == 6
    engine.dispose()
    with pytest.raises(DatabaseNotMigrated, match="0001"):
        create_app(make_settings(path))

    migrate.upgrade(url)
    db = Database(make_engine(url))
    with db.read() as s:
        trials = list(s.exec(text("SELECT notes FROM trial")))
        assert len(trials) == n_trials and all(t[0] == "" for t in trials)
        assert s.get(Trial, 1) is not None
    db.dispose()


def test_simjob_camera_migration_keeps_the_stored_jobs(tmp_path: Path) -> None:
    """0010 adds ``sim_job.camera``: a job stored before it reads false (it ran without the
    camera); the downgrade drops the column and keeps the job."""
    url = sqlite_url(tmp_path / "j.sqlite")
    migrate.upgrade(url, "0009_sample_cmd_nullable")
    db = Database(make_engine(url))
    with db.write() as s:
        study_id = make_study(s).id
        s.execute(text(
            "INSERT INTO sim_job (study_id, study_key, status, phase, done, total, seeds, "
            "bench_trials, bench_source, synthetic, out_dir, attempts, cancel_requested, "
            "message, error, created_by, created_at) VALUES (:sid, 'k', 'done', '', 4, 4, 1, 1, "
            "'synthetic', 1, '/tmp/x', 1, 0, '', '', 'a', '2026-12-24 10:00:00')"),
            {"sid": study_id})
        s.commit()
    db.dispose()
    migrate.upgrade(url)
    engine = make_engine(url)
    with engine.connect() as conn:
        assert conn.exec_driver_sql("SELECT camera, seeds FROM sim_job").all() == [(0, 1)]
    engine.dispose()
    migrate.downgrade(url, "0009_sample_cmd_nullable")
    engine = make_engine(url)
    assert "camera" not in {c["name"] for c in inspect(engine).get_columns("sim_job")}
    with engine.connect() as conn:
        assert conn.exec_driver_sql("SELECT seeds, done FROM sim_job").all() == [(1, 4)]
    engine.dispose()


def test_create_app_refuses_unmigrated_database(tmp_path: Path) -> None:
    path = tmp_path / "empty.sqlite"
    with pytest.raises(DatabaseNotMigrated) as err:
        create_app(make_settings(path))
    assert f"crowdnav db upgrade --db '{sqlite_url(path)}'" in str(err.value)


def test_auto_migrate_setting(tmp_path: Path) -> None:
    app = create_app(make_settings(tmp_path / "auto.sqlite", auto_migrate=True))
    assert migrate.current_revision(app.state.database.engine) == migrate.head_revision()


def test_write_lock_times_out_instead_of_hanging(database: Database) -> None:
    from studyapp.errors import DatabaseBusy

    database.lock_timeout_s = 0.05
    with database.write(), pytest.raises(DatabaseBusy), database.write():
        pass  # nested write sessions: the inner one cannot get the lock
