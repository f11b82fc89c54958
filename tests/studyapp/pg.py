"""Throwaway PostgreSQL databases for the study-app tests (one migrated template, cloned)."""

from __future__ import annotations

import itertools
import os

from sqlalchemy import Engine, text
from sqlalchemy.engine import make_url

from studyapp.core import migrate
from studyapp.core.db import make_engine


class PgDatabases:
    """Databases named ``<prefix>_<n>`` on the server of ``server_url``.

    The first :meth:`create` migrates ``<prefix>_tpl`` to the head revision; each database is
    then a ``CREATE DATABASE ... TEMPLATE`` copy of it (a file copy on the server, much faster
    than migrating each). :meth:`close` drops them all.
    """

    def __init__(self, server_url: str, *, prefix: str) -> None:
        self.server_url = server_url
        self.prefix = prefix.replace("-", "_").lower()
        self._admin: Engine = make_engine(server_url)
        self._count = itertools.count()
        self._template: str | None = None
        self._made: set[str] = set()

    def url_of(self, name: str) -> str:
        return make_url(self.server_url).set(database=name).render_as_string(
            hide_password=False)

    def _run(self, sql: str) -> None:
        with self._admin.connect().execution_options(isolation_level="AUTOCOMMIT") as c:
            c.execute(text(sql))

    def empty(self) -> str:
        """A new empty database (no schema); returns its URL."""
        name = f"{self.prefix}_{next(self._count)}"
        self._run(f'CREATE DATABASE "{name}"')
        self._made.add(name)
        return self.url_of(name)

    def create(self) -> str:
        """A new database at the head revision; returns its URL."""
        if self._template is None:
            url = self.empty()
            migrate.upgrade(url)
            self._template = make_url(url).database
        name = f"{self.prefix}_{next(self._count)}"
        self._run(f'CREATE DATABASE "{name}" TEMPLATE "{self._template}"')
        self._made.add(name)
        return self.url_of(name)

    def drop(self, url: str) -> None:
        name = make_url(url).database
        self._run(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
        self._made.discard(str(name))

    def close(self) -> None:
        for name in sorted(self._made):
            self._run(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
        self._made.clear()
        self._admin.dispose()


PG_ENV = "CROWDNAV_TEST_PG_URL"
"""A PostgreSQL server URL whose user may create databases (``.ci/run`` starts one and sets it,
e.g. ``postgresql+psycopg://postgres@127.0.0.1:55432/postgres``)."""


def pg_server_url() -> str | None:
    return os.environ.get(PG_ENV) or None
