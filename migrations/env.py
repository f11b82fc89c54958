"""Alembic environment on ``SQLModel.metadata`` (the study app's models).

The URL comes from the Alembic config (``studyapp.core.migrate.alembic_config``, or
``sqlalchemy.url`` in ``alembic.ini``), else ``CROWDNAV_DATABASE_URL``
(or ``CROWDNAV_DB_URL``), else the app default.
SQLite gets ``render_as_batch=True`` so ALTERs become table copies.
"""

from __future__ import annotations

from typing import Any

from alembic import context
from sqlalchemy import DateTime
from sqlmodel import SQLModel

import studyapp.models
import studyapp.models.robot  # noqa: F401  (the robot-link tables)
from studyapp.core.config import Settings
from studyapp.core.db import make_engine
from studyapp.models import UTCDateTime

config = context.config
target_metadata = SQLModel.metadata


def _url() -> str:
    url = config.get_main_option("sqlalchemy.url")
    return url or Settings().db_url


def _render_item(type_: str, obj: Any, autogen_context: Any) -> str | bool:
    """Render the app's UTCDateTime as a plain DateTime in revision scripts."""
    if type_ == "type" and isinstance(obj, UTCDateTime):
        return "sa.DateTime()"
    if type_ == "type" and isinstance(obj, DateTime):
        return "sa.DateTime()"
    return False


def _configure(**kw: Any) -> None:
    url = _url()
    context.configure(
        target_metadata=target_metadata,
        render_as_batch=url.startswith("sqlite"),
        render_item=_render_item,
        compare_type=True,
        **kw,
    )


def run_offline() -> None:
    _configure(url=_url(), literal_binds=True, dialect_opts={"paramstyle": "named"})
    with context.begin_transaction():
        context.run_migrations()


def run_online() -> None:
    engine = make_engine(_url())
    try:
        with engine.connect() as connection:
            _configure(connection=connection)
            with context.begin_transaction():
                context.run_migrations()
    finally:
        engine.dispose()


if context.is_offline_mode():
    run_offline()
else:
    run_online()
