"""Engine and sessions: one engine per app, created by ``create_app`` (never module-global).

SQLite: every new connection gets ``journal_mode=WAL``, ``busy_timeout`` and
``synchronous=NORMAL`` and ``foreign_keys=ON``; pysqlite's own transaction handling is turned
off so that SQLAlchemy's ``BEGIN`` is real, and sessions from :meth:`Database.write` start with
``BEGIN IMMEDIATE`` (the write lock is taken up front, so concurrent writers queue on
``busy_timeout`` instead of failing on a read-to-write upgrade).

PostgreSQL (``postgresql+psycopg://...``): a pool of :data:`PG_POOL_SIZE` connections (plus
:data:`PG_MAX_OVERFLOW` on demand, checked with a ping before use, recycled after
:data:`PG_POOL_RECYCLE_S`), each with ``lock_timeout`` = the busy timeout. The write path's
``BEGIN IMMEDIATE`` becomes ``pg_advisory_xact_lock(PG_WRITE_LOCK)`` as the
transaction's first statement: one writer at a time across every app process on the database,
held until commit or rollback, so the audit chain's read-last-then-append stays a single
sequence; a lock not granted within ``lock_timeout`` is :class:`DatabaseBusy` (HTTP 503). Any
other SQLAlchemy URL is used as is.
"""

from __future__ import annotations

import asyncio
import sqlite3
import threading
import weakref
from collections.abc import AsyncIterator, Iterator
from contextlib import asynccontextmanager, contextmanager
from typing import Any

import anyio.to_thread
from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.exc import DBAPIError
from sqlmodel import Session

from studyapp.core.config import Settings
from studyapp.errors import DatabaseBusy

_IMMEDIATE = "crowdnav_begin_immediate"
PG_WRITE_LOCK = 0x63726F77  # "crow": the advisory lock id of the write path
PG_POOL_SIZE = 10
PG_MAX_OVERFLOW = 30  # with the pool: one connection per worker thread of the app at most
PG_POOL_RECYCLE_S = 1800


def make_engine(db_url: str, *, busy_timeout_ms: int = 5000, echo: bool = False) -> Engine:
    """A new engine for ``db_url`` with the SQLite or PostgreSQL set-up described above."""
    url = make_url(db_url)
    if url.get_backend_name() == "postgresql":
        return _postgres_engine(db_url, lock_timeout_ms=busy_timeout_ms, echo=echo)
    if url.get_backend_name() != "sqlite":
        return create_engine(url, echo=echo, pool_pre_ping=True)
    if url.database and url.database != ":memory:":
        from pathlib import Path

        Path(url.database).parent.mkdir(parents=True, exist_ok=True)
    engine = create_engine(url, echo=echo, connect_args={"check_same_thread": False})

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_conn: Any, _record: Any) -> None:
        dbapi_conn.isolation_level = None  # we emit BEGIN ourselves
        cur = dbapi_conn.cursor()
        cur.execute("PRAGMA journal_mode=WAL")
        cur.execute(f"PRAGMA busy_timeout={int(busy_timeout_ms)}")
        cur.execute("PRAGMA synchronous=NORMAL")
        cur.execute("PRAGMA foreign_keys=ON")
        cur.close()

    @event.listens_for(engine, "begin")
    def _on_begin(conn: Any) -> None:
        immediate = conn.get_execution_options().get(_IMMEDIATE, False)
        # straight on the sqlite3 connection: exec_driver_sql's statement machinery cost more
        # than the BEGIN itself on the rating hot path (echo does not show this line)
        sql = "BEGIN IMMEDIATE" if immediate else "BEGIN"
        try:
            conn.connection.driver_connection.execute(sql)
        except sqlite3.Error as exc:  # the same wrapped error exec_driver_sql raises
            raise DBAPIError.instance(sql, None, exc, sqlite3.Error) from exc

    return engine


def _postgres_engine(db_url: str, *, lock_timeout_ms: int, echo: bool) -> Engine:
    engine = create_engine(
        db_url, echo=echo, pool_pre_ping=True, pool_size=PG_POOL_SIZE,
        max_overflow=PG_MAX_OVERFLOW, pool_recycle=PG_POOL_RECYCLE_S,
        connect_args={"options": f"-c lock_timeout={int(lock_timeout_ms)}"})

    @event.listens_for(engine, "begin")
    def _on_begin(conn: Any) -> None:
        if not conn.get_execution_options().get(_IMMEDIATE, False):
            return
        import psycopg

        # the driver opens the transaction with this statement (psycopg is not in autocommit)
        try:
            conn.connection.driver_connection.execute(
                "SELECT pg_advisory_xact_lock(%s)", (PG_WRITE_LOCK,))
        except psycopg.errors.LockNotAvailable as exc:
            raise DatabaseBusy(f"the database's write lock was not granted within "
                               f"{lock_timeout_ms} ms; retry") from exc

    return engine


class Database:
    """The app's engine plus session factories (``app.state.database``)."""

    def __init__(self, engine: Engine, *, lock_timeout_s: float = 30.0,
                 audit_key: bytes | None = None) -> None:
        self.engine = engine
        # sessions carry the audit chain's HMAC key (studyapp.services.audit.session_key)
        self._info: dict[str, object] = {"audit_key": audit_key} if audit_key else {}
        self.lock_timeout_s = lock_timeout_s
        self.is_sqlite = engine.dialect.name == "sqlite"
        self._write_engine = engine.execution_options(**{_IMMEDIATE: True})
        # one writer at a time in this process (the database has one anyway: SQLite's lock, or
        # the advisory lock on PostgreSQL): waiting here is a FIFO wake-up instead of a
        # sleeping busy handler, and holds no pooled connection
        self._write_lock = threading.Lock()
        self._queues: weakref.WeakKeyDictionary[asyncio.AbstractEventLoop, asyncio.Lock] = (
            weakref.WeakKeyDictionary())

    def loop_write_queue(self) -> asyncio.Lock:
        """An asyncio lock per running event loop, for queueing writes on the loop (an
        ``asyncio.Lock`` must not be shared between loops, e.g. successive test clients)."""
        return self._queues.setdefault(asyncio.get_running_loop(), asyncio.Lock())

    @classmethod
    def from_settings(cls, settings: Settings) -> Database:
        from studyapp.core.security import audit_key

        return cls(make_engine(settings.db_url, busy_timeout_ms=settings.sqlite_busy_timeout_ms),
                   lock_timeout_s=settings.write_lock_timeout_s, audit_key=audit_key(settings))

    @contextmanager
    def read(self) -> Iterator[Session]:
        """A session for reads (a plain deferred transaction)."""
        with Session(self.engine, expire_on_commit=False, info=dict(self._info)) as s:
            yield s

    @contextmanager
    def write(self) -> Iterator[Session]:
        """A session whose transactions take the write lock first (``BEGIN IMMEDIATE``).

        Services commit themselves (one commit per change); anything left open is rolled back.
        The session also holds the database's in-process write lock: do not nest
        write sessions (the inner one would wait for the outer forever).
        """
        if not self._write_lock.acquire(timeout=self.lock_timeout_s):
            raise self._busy()
        with self._locked_session() as s:
            yield s

    @asynccontextmanager
    async def write_async(self) -> AsyncIterator[Session]:
        """:meth:`write` for the event loop: waits for the lock in a worker thread only when
        it is taken (the free case costs no thread hop); the session itself is synchronous."""
        if not self._write_lock.acquire(blocking=False):
            acquired = False

            def take() -> None:
                nonlocal acquired
                acquired = self._write_lock.acquire(timeout=self.lock_timeout_s)

            try:
                await anyio.to_thread.run_sync(take)
            except BaseException:
                if acquired:  # cancelled after the thread got the lock
                    self._write_lock.release()
                raise
            if not acquired:
                raise self._busy()
        with self._locked_session() as s:
            yield s

    @contextmanager
    def _locked_session(self) -> Iterator[Session]:
        """A write session; releases the (already acquired) in-process write lock at the end."""
        try:
            with Session(self._write_engine, expire_on_commit=False,
                         info=dict(self._info)) as s:
                try:
                    yield s
                except BaseException:
                    s.rollback()
                    raise
        finally:
            self._write_lock.release()

    def _busy(self) -> DatabaseBusy:
        return DatabaseBusy(f"the database stayed busy for {self.lock_timeout_s:g} s; retry")

    def dispose(self) -> None:
        self.engine.dispose()
