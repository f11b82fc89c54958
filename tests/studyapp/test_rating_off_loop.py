"""The rating hot path is ``async def`` (its write queue is waited for on the event loop), but
none of its database work may run there: every statement, commit, rollback and pool check-in
of a rating request happens in a worker thread, on SQLite and PostgreSQL, over a real uvicorn.
A query on the loop would stall every other request (and the robot's heartbeats) for as long
as the database takes."""

from __future__ import annotations

import asyncio
import threading
from typing import Any

import httpx
from sqlalchemy import event

from studyapp.core.db import Database
from tests.factories import Seeded, end_all_trials


def _on_loop() -> bool:
    try:
        asyncio.get_running_loop()
    except RuntimeError:
        return False
    return True


class Recorder:
    """Database events of the engine and its pool, each with whether it ran on a loop."""

    def __init__(self, database: Database) -> None:
        self.events: list[tuple[str, bool, str]] = []
        self.lock = threading.Lock()
        engine, pool = database.engine, database.engine.pool
        for target, names in ((engine, ("before_cursor_execute", "commit", "rollback")),
                              (pool, ("checkout", "checkin", "reset"))):
            for name in names:
                event.listen(target, name, self._listener(name))

    def _listener(self, name: str) -> Any:
        def record(*args: Any, **kw: Any) -> None:
            text = str(args[2])[:60] if name == "before_cursor_execute" else ""
            with self.lock:
                self.events.append((name, _on_loop(), text))
        return record

    def clear(self) -> None:
        with self.lock:
            self.events.clear()


def test_rating_routes_do_no_database_work_on_the_event_loop(
        database: Database, seeded: Seeded, live_server: str) -> None:
    with database.write() as s:
        end_all_trials(s, seeded.session.id or 0)
    rec = Recorder(database)
    block = seeded.blocks[0].id
    items = seeded.items
    with httpx.Client(base_url=live_server, timeout=30) as c:
        rec.clear()
        one = {"block_id": block, "item": items[0], "value": 5,
               "client_submission_id": "cid-one-0001"}
        answers = [
            c.post(f"/api/p/{seeded.tokens[0]}/ratings", json=one),  # stored
            c.post(f"/api/p/{seeded.tokens[0]}/ratings", json=one),  # a repeat: same row
            c.post("/api/p/no-such-token/ratings", json=one),  # 404: rolled back
            c.post(f"/api/p/{seeded.tokens[0]}/ratings",
                   json=one | {"item": "nope", "client_submission_id": "cid-bad-0001"}),
            c.post(f"/api/p/{seeded.tokens[1]}/blocks/{block}/ratings",
                   json={"values": {k: 4 for k in items}, "client_submission_id": "cid-blk-1"}),
            c.post(f"/api/p/{seeded.tokens[1]}/blocks/{block}/ratings",
                   json={"values": {items[0]: 4}, "client_submission_id": "cid-blk-2"}),
        ]
    assert [r.status_code for r in answers] == [200, 200, 404, 422, 200, 422], \
        [r.text for r in answers]
    assert answers[0].json()["id"] == answers[1].json()["id"]
    with rec.lock:
        events = list(rec.events)
    statements = [e for e in events if e[0] == "before_cursor_execute"]
    assert len(statements) >= 10 and any(e[0] == "checkin" for e in events), events
    on_loop = [e for e in events if e[1]]
    assert on_loop == [], on_loop
