"""The app behind a real uvicorn on 127.0.0.1 (the ``live_server`` fixture)."""

from __future__ import annotations

import asyncio

import httpx

from studyapp.core.db import Database
from studyapp.services import ratings
from tests.factories import Seeded, end_all_trials


def test_concurrent_submissions_over_http(live_server: str, seeded: Seeded,
                                          database: Database) -> None:
    block = seeded.blocks[1]
    with database.write() as s:  # ratings wait until the block's trials have ended
        end_all_trials(s, seeded.session.id or 0)

    async def main() -> list[int]:
        async with httpx.AsyncClient(base_url=live_server, timeout=10) as c:
            jobs = []
            for i, token in enumerate(seeded.tokens):
                for item in ("naturalness", "comfort"):
                    body = {"block_id": block.id, "item": item, "value": 1 + i,
                            "client_submission_id": f"live-{i}-{item}"}
                    # each submission sent twice at once: the repeat must not add a row
                    jobs += [c.post(f"/api/p/{token}/ratings", json=body) for _ in range(2)]
            return [r.status_code for r in await asyncio.gather(*jobs)]

    codes = asyncio.run(main())
    assert codes == [200] * 24
    with database.read() as s:
        stored = ratings.list_ratings(session=s)
    assert len(stored) == 12
    assert sorted(r.value for r in stored) == sorted([1 + i for i in range(6)] * 2)
    r = httpx.get(f"{live_server}/docs")
    assert r.status_code == 200 and "swagger" in r.text.lower()
