"""The telemetry spool (SQLite) and the sender that empties it into the study app.

Every batch is written to the spool, one committed row, before anything is sent. The spool is
kept per run: the sender thread posts each run's batches in ``seq`` order, the runs side by side
(one batch of each run that is due per pass), with the robot's bearer token, and deletes them
when acknowledged:

* 200 ``{"acked_seq": n}``: every batch of that run with ``seq <= n`` is deleted;
* 404 (the app does not know the run: an orphan run, or another study's): the run is *parked*:
  its batches stay in the spool, it is retried every ``park_retry_s`` (30 s) only, and it never
  holds up the other runs; ``TelemetrySender.parked()`` (``/status`` ``telemetry_parked``)
  lists the parked runs; a later 200 unparks it;
* 409 ``{"expected_seq": e}``: the app is missing ``e .. first-1`` of that run and the spool no
  longer has them (the sender always posts a run's lowest spooled ``seq``, so the app's
  ``e`` is below it): acknowledged data was lost at the app. The batches stay, the run is
  parked and ``last_error`` says so;
* 413 or 422 (the app refuses the batch itself, e.g. an event kind it does not know yet): the
  run is parked likewise (a resend is refused again until the app changes);
* a connection error, a time-out, any other answer (401 included: a token fixed in the app's
  settings is picked up at the next try): the batch stays, and that run is retried
  after a back-off that doubles from 0.1 s up to ``retry_max_s`` (other runs go on).

The spool is a file (``--spool PATH``) in WAL mode with ``synchronous=FULL`` (a committed batch
survives a power cut); a restarted agent's sender resends whatever the file still holds.
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx

__all__ = ["SpooledBatch", "TelemetrySender", "TelemetrySpool"]

_SCHEMA = """
CREATE TABLE IF NOT EXISTS batch (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    run_id TEXT NOT NULL,
    seq INTEGER NOT NULL,
    url TEXT NOT NULL,
    body TEXT NOT NULL,
    UNIQUE (run_id, seq)
)
"""


@dataclass(frozen=True)
class SpooledBatch:
    """One spooled batch: its row id, run, ``seq``, target URL and JSON body."""

    row_id: int
    run_id: str
    seq: int
    url: str
    body: str


class TelemetrySpool:
    """Unacknowledged telemetry batches in a SQLite file (thread-safe; one connection)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=FULL")
        self._db.execute("PRAGMA busy_timeout=5000")
        self._db.execute(_SCHEMA)

    def put(self, *, run_id: str, seq: int, url: str, batch: dict[str, Any]) -> None:
        """Store one batch (committed on return); a repeat of (run_id, seq) is ignored."""
        body = json.dumps(batch, separators=(",", ":"), allow_nan=False)
        with self._lock:
            self._db.execute(
                "INSERT OR IGNORE INTO batch (run_id, seq, url, body) VALUES (?, ?, ?, ?)",
                (run_id, int(seq), url, body),
            )

    def first(self) -> SpooledBatch | None:
        """The oldest spooled batch, or None when the spool is empty."""
        with self._lock:
            row = self._db.execute(
                "SELECT id, run_id, seq, url, body FROM batch ORDER BY id LIMIT 1"
            ).fetchone()
        return SpooledBatch(*row) if row else None

    def heads(self) -> list[SpooledBatch]:
        """The lowest-``seq`` spooled batch of every run, runs in the order they were spooled."""
        with self._lock:
            rows = self._db.execute(
                "SELECT id, run_id, seq, url, body FROM batch b WHERE seq = "
                "(SELECT min(seq) FROM batch WHERE run_id = b.run_id) ORDER BY id").fetchall()
        return [SpooledBatch(*r) for r in rows]

    def delete_through(self, run_id: str, seq: int) -> int:
        """Delete the batches of ``run_id`` with ``seq <= seq``; returns how many."""
        with self._lock:
            cur = self._db.execute("DELETE FROM batch WHERE run_id = ? AND seq <= ?",
                                   (run_id, int(seq)))
        return cur.rowcount

    def pending(self, run_id: str | None = None) -> list[tuple[str, int]]:
        """(run_id, seq) of every spooled batch (of one run), in sending order."""
        sql = "SELECT run_id, seq FROM batch"
        args: tuple[Any, ...] = ()
        if run_id is not None:
            sql, args = sql + " WHERE run_id = ?", (run_id,)
        with self._lock:
            return [(r, int(s)) for r, s in self._db.execute(sql + " ORDER BY id", args)]

    def batches(self, run_id: str) -> list[SpooledBatch]:
        """The spooled batches of ``run_id`` in ``seq`` order."""
        with self._lock:
            rows = self._db.execute(
                "SELECT id, run_id, seq, url, body FROM batch WHERE run_id = ? ORDER BY seq",
                (run_id,)).fetchall()
        return [SpooledBatch(*r) for r in rows]

    def count(self) -> int:
        with self._lock:
            return int(self._db.execute("SELECT count(*) FROM batch").fetchone()[0])

    def close(self) -> None:
        with self._lock:
            self._db.close()


@dataclass
class _RunState:
    """The sender's view of one run: when it may be tried next, its back-off, parked or not."""

    due_s: float = 0.0
    backoff_s: float = 0.1
    parked: bool = False


class TelemetrySender:
    """A thread that posts the spool's batches, per run in ``seq`` order (see the module
    docstring).

    Parameters
    ----------
    spool : where the batches wait.
    token : the robot's bearer token.
    timeout_s : HTTP timeout of one post.
    retry_max_s : longest back-off between retries of one run.
    park_retry_s : how often a parked run (404, a gap the spool cannot fill, a refused batch) is
        tried again.
    """

    def __init__(self, spool: TelemetrySpool, token: str, *, timeout_s: float = 5.0,
                 retry_max_s: float = 5.0, park_retry_s: float = 30.0) -> None:
        self.spool = spool
        self.retry_max_s = retry_max_s
        self.park_retry_s = park_retry_s
        self._client = httpx.Client(timeout=timeout_s,
                                    headers={"Authorization": f"Bearer {token}",
                                             "Content-Type": "application/json"})
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self._runs: dict[str, _RunState] = {}
        self._errors: dict[str, str] = {}  # run -> its latest error, latest last
        self.sent = 0

    @property
    def last_error(self) -> str | None:
        """The latest error of a run whose batches are still waiting (None when every run's
        last post went through): a parked orphan stays reported while other runs flow."""
        with self._lock:
            return next(reversed(self._errors.values()), None)

    def _error(self, run_id: str, message: str | None) -> None:
        with self._lock:
            self._errors.pop(run_id, None)
            if message is not None:
                self._errors[run_id] = message

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="telemetry-sender",
                                            daemon=True)
            self._thread.start()

    def wake(self) -> None:
        """Tell the sender a batch was spooled."""
        self._wake.set()

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop the thread (spooled batches stay for the next start)."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=timeout_s)
            self._thread = None
        self._client.close()

    def parked(self) -> list[str]:
        """The runs set aside (the app does not know them, or lost their data), sorted."""
        with self._lock:
            return sorted(r for r, st in self._runs.items() if st.parked)

    def post(self, batch: SpooledBatch) -> str:
        """Post ``batch`` once: ``"acked"`` (it, or a later seq, was acknowledged and deleted),
        ``"park"`` (404, a 409 gap the spool cannot fill, 413, 422) or ``"retry"``."""
        try:
            r = self._client.post(batch.url, content=batch.body)
        except httpx.HTTPError as exc:
            self._error(batch.run_id, f"{batch.url}: {type(exc).__name__}: {exc}")
            return "retry"
        answer = _json_or_empty(r)
        if r.status_code == 200 and isinstance(answer.get("acked_seq"), int):
            self.spool.delete_through(batch.run_id, answer["acked_seq"])
            self.sent += 1
            self._error(batch.run_id, None)
            return "acked"
        if r.status_code == 404:
            self._error(batch.run_id, f"run {batch.run_id}: the app does not know it (HTTP "
                        f"404); parked, retried every {self.park_retry_s:g} s")
            return "park"
        if r.status_code == 409 and isinstance(answer.get("expected_seq"), int):
            self._error(batch.run_id, f"run {batch.run_id}: the app expects seq "
                        f"{answer['expected_seq']}, the spool starts at {batch.seq}; parked")
            return "park"
        if r.status_code in (413, 422):  # the app refuses this batch as it is: a resend as
            self._error(batch.run_id, f"{batch.url}: HTTP {r.status_code}: {r.text[:200]}; "
                        "parked")  # it is refused again until the app changes
            return "park"
        self._error(batch.run_id, f"{batch.url}: HTTP {r.status_code}: {r.text[:200]}")
        return "retry"

    def send_one(self, batch: SpooledBatch) -> bool:
        """Post ``batch`` once; True when the app acknowledged it (or a later seq)."""
        return self.post(batch) == "acked"

    def _run(self) -> None:
        while not self._stop.is_set():
            heads = self.spool.heads()
            now = time.monotonic()
            with self._lock:  # forget runs whose batches are all gone
                for run_id in set(self._runs) - {b.run_id for b in heads}:
                    del self._runs[run_id]
                    self._errors.pop(run_id, None)
                states = {b.run_id: self._runs.setdefault(b.run_id, _RunState())
                          for b in heads}
            progressed = False
            for batch in heads:
                if self._stop.is_set():
                    return
                st = states[batch.run_id]
                if st.due_s > now:
                    continue
                outcome = self.post(batch)
                with self._lock:
                    if outcome == "acked":
                        st.parked, st.backoff_s, st.due_s = False, 0.1, 0.0
                        progressed = True
                    elif outcome == "park":
                        st.parked, st.due_s = True, time.monotonic() + self.park_retry_s
                    else:
                        st.due_s = time.monotonic() + st.backoff_s
                        st.backoff_s = min(st.backoff_s * 2.0, self.retry_max_s)
            if progressed:
                continue
            with self._lock:
                waits = [st.due_s - time.monotonic() for st in states.values()]
            timeout = min([1.0, *waits]) if waits else 1.0
            if self._wake.wait(timeout=max(timeout, 0.0)):
                self._wake.clear()


def _json_or_empty(r: httpx.Response) -> dict[str, Any]:
    try:
        data = r.json()
    except ValueError:
        return {}
    return data if isinstance(data, dict) else {}
