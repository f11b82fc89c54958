"""``crowdnav loadtest``: concurrent rating submissions against a real uvicorn (a benchmark).

Creates a temporary SQLite file, migrates it, seeds the paper study with enough sessions of
6 participants, starts ``uvicorn`` in a subprocess on 127.0.0.1 (a free port), and lets
``--clients`` concurrent ``httpx.AsyncClient`` workers send ``--requests`` rating submissions
(``POST /api/p/{token}/ratings``) after one untimed warm-up request each (connection set-up),
a fraction ``--duplicates`` of them repeats of an earlier
``client_submission_id``. Prints throughput, latency percentiles, status counts and the rating
row count, which must equal the number of unique submissions (nothing lost, nothing doubled).
"""

from __future__ import annotations

import argparse
import asyncio
import datetime as dt
import os
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import httpx
import numpy as np

from planners.errors import CrowdNavError
from studyapp.core import migrate
from studyapp.core.db import Database, make_engine
from studyapp.models import ParticipantCreate, SessionCreate, StudyCreate, paper_protocol
from studyapp.services import participants, ratings, sessions, studies

ACTOR = "system:loadtest"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--requests", type=int, default=2000, help="total submissions")
    parser.add_argument("--clients", type=int, default=50, help="concurrent clients")
    parser.add_argument("--duplicates", type=float, default=0.1,
                        help="fraction of requests that repeat an earlier submission id")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--keep", action="store_true", help="keep the temporary database")


@dataclass(frozen=True)
class Job:
    token: str
    body: dict[str, object]


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def seed(db: Database, n_unique: int) -> list[Job]:
    """Enough sessions for ``n_unique`` distinct ratings; one job per (participant, block,
    item) slot, in session order."""
    proto = paper_protocol(seed=1)
    per_participant = len(proto.scenarios) * len(proto.conditions) * len(proto.item_keys)
    n_sessions = -(-n_unique // (per_participant * proto.n_participants))
    jobs: list[Job] = []
    with db.write() as s:
        study = studies.create_study(db=s, actor=ACTOR, data=StudyCreate(
            name="loadtest", protocol=proto))
        for k in range(n_sessions):
            people = [participants.register_participant(db=s, actor=ACTOR,
                                                        data=ParticipantCreate(
                study_id=study.id or 0, consent_version="v1", consent_given=True))
                for _ in range(proto.n_participants)]
            ids = [p.id or 0 for p, _ in people]
            groups = [ids[g * proto.group_size:(g + 1) * proto.group_size]
                      for g in range(proto.n_groups)]
            session = sessions.start_session(db=s, actor=ACTOR, data=SessionCreate(
                study_id=study.id or 0, session_date=dt.date(2026, 6, 1), groups=groups))
            for b in sessions.session_blocks(db=s, session_id=session.id or 0):
                for i, (p, token) in enumerate(people):
                    for item in proto.item_keys:
                        jobs.append(Job(token, {
                            "block_id": b.id, "item": item, "value": 1 + (i + k) % 7,
                            "client_submission_id": f"lt-{p.code}-{b.id}-{item}"}))
    return jobs[:n_unique]


def plan(unique: list[Job], n_requests: int, dup_fraction: float,
         rng: np.random.Generator) -> list[Job]:
    """``unique`` in a shuffled order with repeats inserted after their first occurrence."""
    order = [unique[int(i)] for i in rng.permutation(len(unique))]
    n_dup = n_requests - len(order)
    out = list(order)
    for _ in range(n_dup):
        src = int(rng.integers(len(out)))
        pos = int(rng.integers(src, len(out) + 1))
        out.insert(pos, out[src])
    assert len(out) == n_requests or dup_fraction == 0
    return out


async def drive(base_url: str, jobs: list[Job], n_clients: int) -> tuple[
    list[float], dict[int, int], float
]:
    queue: asyncio.Queue[Job] = asyncio.Queue()
    for j in jobs:
        queue.put_nowait(j)
    latencies: list[float] = []
    codes: dict[int, int] = {}
    warm = 0
    go = asyncio.Event()

    async def worker() -> None:
        nonlocal warm
        async with httpx.AsyncClient(base_url=base_url, timeout=30) as client:
            # warm-up (not timed): open this client's connection, then wait for all clients
            (await client.get("/api/codebook")).raise_for_status()
            warm += 1
            if warm == n_clients:
                go.set()
            await go.wait()
            while True:
                try:
                    job = queue.get_nowait()
                except asyncio.QueueEmpty:
                    return
                t0 = time.perf_counter()
                r = await client.post(f"/api/p/{job.token}/ratings", json=job.body)
                latencies.append(time.perf_counter() - t0)
                codes[r.status_code] = codes.get(r.status_code, 0) + 1

    tasks = [asyncio.ensure_future(worker()) for _ in range(n_clients)]
    await go.wait()
    t0 = time.perf_counter()
    await asyncio.gather(*tasks)
    return latencies, codes, time.perf_counter() - t0


async def wait_ready(base_url: str, proc: subprocess.Popen[bytes], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    async with httpx.AsyncClient(base_url=base_url, timeout=2) as client:
        while time.monotonic() < deadline:
            if proc.poll() is not None:
                raise CrowdNavError("uvicorn exited before it was ready")
            try:
                if (await client.get("/openapi.json")).status_code == 200:
                    return
            except httpx.TransportError:
                pass
            await asyncio.sleep(0.1)
    raise CrowdNavError(f"uvicorn not ready after {timeout_s} s")


def process_cpu_s(pid: int) -> float | None:
    """User + system CPU seconds of process ``pid`` (Linux ``/proc``; None elsewhere)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def run(args: argparse.Namespace) -> int:
    if args.requests < 1 or args.clients < 1 or not 0 <= args.duplicates < 1:
        raise CrowdNavError("--requests and --clients must be >= 1, --duplicates in [0, 1)")
    tmp = Path(tempfile.mkdtemp(prefix="crowdnav-loadtest-"))
    url = f"sqlite:///{tmp / 'loadtest.sqlite'}"
    migrate.upgrade(url)
    db = Database(make_engine(url))
    n_unique = max(1, round(args.requests * (1 - args.duplicates)))
    t0 = time.perf_counter()
    unique = seed(db, n_unique)
    jobs = plan(unique, args.requests, args.duplicates, np.random.default_rng(args.seed))
    print(f"seeded {len(unique)} rating slots in {time.perf_counter() - t0:.1f} s; "
          f"{len(jobs)} requests ({len(jobs) - len(unique)} repeats), {args.clients} clients")
    port = free_port()
    env = {**os.environ, "CROWDNAV_DB_URL": url}
    proc = subprocess.Popen(
        [sys.executable, "-m", "uvicorn", "--factory", "studyapp.main:create_app",
         "--host", "127.0.0.1", "--port", str(port), "--log-level", "warning",
         "--no-access-log"], env=env)
    base = f"http://127.0.0.1:{port}"
    try:
        asyncio.run(wait_ready(base, proc, 60))
        cpu0, own0 = process_cpu_s(proc.pid), time.process_time()
        latencies, codes, wall = asyncio.run(drive(base, jobs, args.clients))
        cpu1, own1 = process_cpu_s(proc.pid), time.process_time()
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    with db.read() as s:
        rows = len(ratings.list_ratings(db=s))
    db.dispose()
    lat_ms = np.asarray(latencies) * 1000
    p50, p90, p99 = np.percentile(lat_ms, [50, 90, 99])
    print(f"requests: {len(latencies)} in {wall:.2f} s = {len(latencies) / wall:.0f} req/s")
    print(f"latency ms: p50 {p50:.1f}  p90 {p90:.1f}  p99 {p99:.1f}  max {lat_ms.max():.1f}")
    print(f"status codes: {dict(sorted(codes.items()))}")
    if cpu0 is not None and cpu1 is not None:
        print(f"CPU per request: server {(cpu1 - cpu0) / len(jobs) * 1000:.2f} ms, "
              f"clients {(own1 - own0) / len(jobs) * 1000:.2f} ms; machine load average "
              f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    ok = rows == len(unique) and codes.get(200, 0) == len(jobs)
    print(f"rating rows: {rows} (unique submissions {len(unique)}): "
          f"{'nothing lost or doubled' if ok else 'MISMATCH'}")
    rate = len(latencies) / wall
    print(f"closed loop (Little's law): {args.clients} clients / {rate:.0f} req/s = "
          f"{args.clients / rate * 1000:.0f} ms mean wait; p99 < 50 ms at this concurrency "
          f"needs more than {args.clients / 0.05:.0f} req/s")
    print(f"p99 goal < 50 ms: {'met' if p99 < 50 else 'NOT met'}")
    if args.keep:
        print(f"database kept: {url}")
    else:
        for f in tmp.iterdir():
            f.unlink()
        tmp.rmdir()
    return 0 if ok else 1
