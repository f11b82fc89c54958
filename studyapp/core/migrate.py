"""Alembic, configured in code (no alembic.ini needed at run time).

The scripts live in the repository's ``migrations/`` package (``env.py`` on
``SQLModel.metadata``, ``render_as_batch=True`` for SQLite). ``crowdnav db upgrade [--db URL]``
calls :func:`upgrade`; :func:`check_schema` is what ``create_app`` runs at start-up.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Engine

from crowdnav_base.resources import data_dir
from studyapp.errors import DatabaseNotMigrated

MIGRATIONS_DIR = data_dir(Path(__file__).resolve().parents[1], "migrations")  # wheel or checkout


def alembic_config(db_url: str) -> Config:
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    cfg.set_main_option("sqlalchemy.url", db_url.replace("%", "%%"))
    return cfg


@lru_cache(maxsize=1)
def head_revision() -> str:
    head = ScriptDirectory.from_config(alembic_config("sqlite://")).get_current_head()
    assert head is not None
    return head


def current_revision(engine: Engine) -> str | None:
    with engine.connect() as conn:
        return MigrationContext.configure(conn).get_current_revision()


def upgrade(db_url: str, revision: str = "head") -> None:
    command.upgrade(alembic_config(db_url), revision)


def downgrade(db_url: str, revision: str = "-1") -> None:
    command.downgrade(alembic_config(db_url), revision)


def migrate_command(db_url: str) -> str:
    return f"crowdnav db upgrade --db '{db_url}'"


def check_schema(engine: Engine, db_url: str) -> None:
    """Raise :class:`DatabaseNotMigrated` unless the database is at the head revision."""
    current = current_revision(engine)
    head = head_revision()
    if current == head:
        return
    state = "has no schema" if current is None else f"is at revision {current}, code needs {head}"
    raise DatabaseNotMigrated(
        f"the database {engine.url.render_as_string(hide_password=True)} {state}; "
        f"migrate it with: {migrate_command(db_url)}"
    )
