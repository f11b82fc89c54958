"""``crowdnav loadtest``: concurrent rating submissions against a real uvicorn (a benchmark).

Creates a temporary SQLite file, migrates it, seeds the paper study with enough sessions of
6 participants, starts ``uvicorn`` (``--loop uvloop --http httptools``, log level warning, no
access log) in a subprocess on 127.0.0.1 (a free port) and lets ``--clients`` keep-alive
HTTP/1.1 connections send ``--requests`` rating submissions (``POST /api/p/{token}/ratings``),
a fraction ``--duplicates`` of them repeats of an earlier ``client_submission_id``.

The clients run in this process (the server is its own process) on a small asyncio client
over raw sockets: each request is a pre-encoded byte string and each response is read by its
``content-length``, which costs a few tens of microseconds of client CPU per request instead of
the milliseconds an ``httpx`` request costs; on a 2-core machine the load generator would
otherwise take the CPU the server needs.

Two modes, both bounded by ``--requests`` and ``--duration`` (no new request is sent after it):

- closed loop (default): each client sends its next request when the previous one answered:
  the saturation throughput; by Little's law the mean latency is ``clients / throughput``.
- open loop (``--rate R``): requests are scheduled at Poisson arrival times of total rate
  ``R`` req/s and handed to the first free client; latency counts from the scheduled time, so
  the wait for a free connection (queueing) is included.

Prints req/s, latency p50/p95/p99/max, errors, server and client CPU per request, and checks
the database afterwards: the rating rows must be exactly the unique submissions sent (nothing
lost, nothing doubled) with one rating audit entry each.
"""

from __future__ import annotations

import asyncio
import datetime as dt
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from sqlalchemy import func
from sqlmodel import col, select

from analysis.errors import AnalysisError, CrowdNavError
from studyapp.core import migrate
from studyapp.core.db import Database, make_engine
from studyapp.models import (
    AuditLog,
    ParticipantCreate,
    Rating,
    SessionCreate,
    StudyCreate,
    TrialOutcome,
    TrialStatus,
    paper_protocol,
)
from studyapp.services import participants, sessions, studies

ACTOR = "system:loadtest"
HOST = "127.0.0.1"
GOAL_P99_MS = 50.0
STALL_S = 60.0  # give up this long after --duration with requests still open


@dataclass(frozen=True)
class LoadtestConfig:
    """One load benchmark (``crowdnav loadtest`` flags of the same names).

    requests : total submissions; clients : concurrent keep-alive connections; rate : open
    loop total arrival rate in req/s (Poisson), None for closed loop; duration_s : no new
    request after this many seconds; duplicates : fraction of requests that repeat an earlier
    ``client_submission_id``; seed : seeds the plan; keep : keep the temporary database;
    pg_url : a PostgreSQL server (its user may create databases): the same run on a fresh
    database there too, reported beside SQLite's; servers : app processes on the database,
    the clients split between them.
    """

    requests: int = 3000
    clients: int = 50
    rate: float | None = None
    duration_s: float = 20.0
    duplicates: float = 0.1
    seed: int = 0
    keep: bool = False
    pg_url: str | None = None
    servers: int = 1

    def __post_init__(self) -> None:
        if self.requests < 1 or self.clients < 1 or not 0 <= self.duplicates < 1:
            raise AnalysisError("--requests and --clients must be >= 1, --duplicates in [0, 1)")
        if not 1 <= self.servers <= self.clients:
            raise AnalysisError("--servers must be between 1 and --clients")
        if self.pg_url is not None and not self.pg_url.startswith("postgresql"):
            raise AnalysisError(f"--pg-url must be a postgresql+psycopg:// URL, got "
                                f"{self.pg_url!r}")
        if self.rate is not None and self.rate <= 0:
            raise AnalysisError("--rate must be > 0 req/s")
        if self.duration_s <= 0:
            raise AnalysisError("--duration must be > 0 s")


@dataclass(frozen=True)
class Job:
    token: str
    body: dict[str, object]


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind((HOST, 0))
        return int(sock.getsockname()[1])


def seed(database: Database, n_unique: int) -> list[Job]:
    """Enough sessions for ``n_unique`` distinct ratings; one job per (participant, block,
    item) slot, in session order."""
    proto = paper_protocol(seed=1)
    per_participant = len(proto.scenarios) * len(proto.conditions) * len(proto.item_keys)
    n_sessions = -(-n_unique // (per_participant * proto.n_participants))
    jobs: list[Job] = []
    with database.write() as s:
        study = studies.create_study(session=s, actor=ACTOR, data=StudyCreate(
            name="loadtest", protocol=proto))
        for k in range(n_sessions):
            people = [participants.register_participant(session=s, actor=ACTOR,
                                                        data=ParticipantCreate(
                study_id=study.id or 0, consent_version="v1", consent_given=True))
                for _ in range(proto.n_participants)]
            ids = [p.id or 0 for p, _ in people]
            groups = [ids[g * proto.group_size:(g + 1) * proto.group_size]
                      for g in range(proto.n_groups)]
            session = sessions.start_session(session=s, actor=ACTOR, data=SessionCreate(
                study_id=study.id or 0, session_date=dt.date(2026, 6, 1), groups=groups))
            for block in sessions.session_detail(session=s, session_id=session.id or 0).blocks:
                for t in block.trials:  # ratings wait until a block's trials have ended
                    sessions.record_trial_outcome(
                        session=s, trial_id=t.id, status=TrialStatus.completed,
                        outcome=TrialOutcome.reached_goal, notes="", reason="", actor=ACTOR)
            for b in sessions.session_blocks(session=s, session_id=session.id or 0):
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


# --------------------------------------------------------------------------- HTTP client
def encode_post(path: str, body: dict[str, object], host: str) -> bytes:
    """One HTTP/1.1 keep-alive JSON POST as bytes."""
    payload = json.dumps(body, separators=(",", ":")).encode()
    head = (f"POST {path} HTTP/1.1\r\nHost: {host}\r\nContent-Type: application/json\r\n"
            f"Content-Length: {len(payload)}\r\n\r\n")
    return head.encode("ascii") + payload


def encode_get(path: str, host: str) -> bytes:
    return f"GET {path} HTTP/1.1\r\nHost: {host}\r\n\r\n".encode("ascii")


def parse_head(head: bytes) -> tuple[int, int]:
    """``(status, content_length)`` of a response head (status line + headers + blank line).

    Raises ``ValueError`` for anything this client does not read (no ``content-length``, e.g.
    chunked bodies, or a malformed status line)."""
    lines = head.split(b"\r\n")
    parts = lines[0].split(b" ", 2)
    if len(parts) < 2 or not parts[0].startswith(b"HTTP/1.") or not parts[1].isdigit():
        raise ValueError(f"bad status line {lines[0]!r}")
    for line in lines[1:]:
        name, sep, value = line.partition(b":")
        if sep and name.strip().lower() == b"content-length":
            return int(parts[1]), int(value.strip())
    raise ValueError("response without content-length")


class Connection:
    """One keep-alive connection; one request at a time."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.reader, self.writer = reader, writer

    @classmethod
    async def open(cls, port: int) -> Connection:
        reader, writer = await asyncio.open_connection(HOST, port)
        sock = writer.get_extra_info("socket")
        if sock is not None:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return cls(reader, writer)

    async def request(self, raw: bytes) -> tuple[int, bytes]:
        self.writer.write(raw)
        head = await self.reader.readuntil(b"\r\n\r\n")
        status, length = parse_head(head)
        return status, await self.reader.readexactly(length)

    def close(self) -> None:
        self.writer.close()


@dataclass
class Outcome:
    """What the clients saw: per answered request its latency (s), plus status counts."""

    latencies: list[float] = field(default_factory=list)
    send_lags: list[float] = field(default_factory=list)  # open loop: send - scheduled
    codes: Counter[int] = field(default_factory=Counter)
    errors: Counter[str] = field(default_factory=Counter)
    sent: list[Job] = field(default_factory=list)
    wall_s: float = 0.0
    server_cpu_s: float | None = None  # over the timed part only (after the warm-up)
    client_cpu_s: float = 0.0


async def drive(port: int, jobs: list[Job], n_clients: int, *, rate: float | None,
                duration_s: float, rng: np.random.Generator,
                server_pid: int | None = None) -> Outcome:
    """Send ``jobs`` over ``n_clients`` connections, closed loop (``rate=None``) or open loop
    at Poisson arrivals of ``rate`` req/s; nothing new is sent after ``duration_s``. One
    untimed warm-up request per connection first."""
    host = f"{HOST}:{port}"
    raws = [encode_post(f"/api/p/{j.token}/ratings", j.body, host) for j in jobs]
    conns = await asyncio.gather(*(Connection.open(port) for _ in range(n_clients)))
    warm = encode_get("/api/codebook", host)
    for status, _ in await asyncio.gather(*(c.request(warm) for c in conns)):
        if status != 200:
            raise CrowdNavError(f"warm-up request answered {status}")
    out = Outcome()
    queue: asyncio.Queue[tuple[int, float]] = asyncio.Queue()
    clock = time.perf_counter
    cpu0 = None if server_pid is None else process_cpu_s(server_pid)
    own0 = time.process_time()
    t_start = clock()
    deadline = t_start + duration_s

    def check(i: int, status: int, body: bytes) -> None:
        out.codes[status] += 1
        if status == 200:
            got = json.loads(body).get("client_submission_id")
            if got != jobs[i].body["client_submission_id"]:
                out.errors["answer for another submission"] += 1

    async def one(conn: Connection, i: int, t_sched: float) -> bool:
        out.sent.append(jobs[i])
        try:
            status, body = await conn.request(raws[i])
        except (OSError, ValueError, asyncio.IncompleteReadError) as exc:
            out.errors[type(exc).__name__] += 1
            return False
        out.latencies.append(clock() - t_sched)
        check(i, status, body)
        return True

    async def closed_worker(conn: Connection, next_job: Callable[[], int | None]) -> None:
        while (i := next_job()) is not None and clock() < deadline:
            if not await one(conn, i, clock()):
                return

    async def open_worker(conn: Connection) -> None:
        while True:
            i, t_sched = await queue.get()
            if i < 0:
                return
            out.send_lags.append(clock() - t_sched)
            if not await one(conn, i, t_sched):
                return

    if rate is None:
        it = iter(range(len(jobs)))

        def next_job() -> int | None:
            return next(it, None)

        await asyncio.gather(*(closed_worker(c, next_job) for c in conns))
    else:
        gaps = rng.exponential(1.0 / rate, size=len(jobs))
        when = t_start + np.cumsum(gaps) - gaps[0]  # the first request at t_start
        workers = [asyncio.ensure_future(open_worker(c)) for c in conns]
        for i, t in enumerate(when.tolist()):
            if t >= deadline:
                break
            delay = t - clock()
            if delay > 0:
                await asyncio.sleep(delay)
            queue.put_nowait((i, t))
        for _ in conns:
            queue.put_nowait((-1, 0.0))
        await asyncio.gather(*workers)
    out.wall_s = clock() - t_start
    out.client_cpu_s = time.process_time() - own0
    cpu1 = None if server_pid is None else process_cpu_s(server_pid)
    if cpu0 is not None and cpu1 is not None:
        out.server_cpu_s = cpu1 - cpu0
    for c in conns:
        c.close()
    return out


def event_loop_factory() -> Callable[[], asyncio.AbstractEventLoop]:
    try:
        import uvloop
    except ImportError:  # not on this platform: the standard loop
        return asyncio.new_event_loop
    return uvloop.new_event_loop


# --------------------------------------------------------------------------- server
def wait_ready(port: int, proc: subprocess.Popen[bytes], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise CrowdNavError("uvicorn exited before it was ready (are uvicorn[standard]'s "
                                "uvloop and httptools installed?)")
        try:
            with socket.create_connection((HOST, port), timeout=1):
                return
        except OSError:
            time.sleep(0.1)
    raise CrowdNavError(f"uvicorn not ready after {timeout_s} s")


def start_server(url: str, port: int) -> subprocess.Popen[bytes]:
    env = {**os.environ, "CROWDNAV_DATABASE_URL": url}
    return subprocess.Popen(
        [sys.executable, "-m", "uvicorn", "--factory", "studyapp.main:create_app",
         "--host", HOST, "--port", str(port), "--loop", "uvloop", "--http", "httptools",
         "--log-level", "warning", "--no-access-log", "--timeout-keep-alive", "120"],
        env=env)


def process_cpu_s(pid: int) -> float | None:
    """User + system CPU seconds of process ``pid`` (Linux ``/proc``; None elsewhere)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


# --------------------------------------------------------------------------- report
def stored(database: Database) -> tuple[Counter[str], int]:
    """Rating rows per ``client_submission_id`` and the number of rating audit entries."""
    with database.read() as s:
        cids = Counter(s.exec(select(Rating.client_submission_id)).all())
        n_audit = s.exec(select(func.count()).select_from(AuditLog).where(
            col(AuditLog.entity) == "rating")).one()
    return cids, int(n_audit)


def report(config: LoadtestConfig, out: Outcome, rows: Counter[str], n_audit: int) -> bool:
    n = len(out.latencies)
    mode = ("closed loop" if config.rate is None
            else f"open loop, Poisson arrivals at {config.rate:g} req/s")
    print(f"{mode}, {config.clients} clients: {n} answered of {len(out.sent)} sent "
          f"in {out.wall_s:.2f} s = {n / out.wall_s:.0f} req/s")
    if n:
        lat = np.asarray(out.latencies) * 1000
        p50, p95, p99 = np.percentile(lat, [50, 95, 99])
        print(f"latency ms: p50 {p50:.1f}  p95 {p95:.1f}  p99 {p99:.1f}  max {lat.max():.1f}"
              + ("" if config.rate is None else "  (from the scheduled send time)"))
    else:
        p99 = float("inf")
    if out.send_lags:
        lag = np.asarray(out.send_lags) * 1000
        print(f"wait for a free client ms: p50 {np.percentile(lag, 50):.1f}  "
              f"p99 {np.percentile(lag, 99):.1f}")
    n_err = sum(out.errors.values()) + sum(v for k, v in out.codes.items() if k != 200)
    print(f"status codes: {dict(sorted(out.codes.items()))}; errors: {n_err}"
          + (f" {dict(out.errors)}" if out.errors else ""))
    if out.server_cpu_s is not None and out.sent:
        print(f"CPU per request: server {out.server_cpu_s / len(out.sent) * 1000:.2f} ms, "
              f"clients {out.client_cpu_s / len(out.sent) * 1000:.2f} ms; load average "
              f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    sent = {str(j.body["client_submission_id"]) for j in out.sent}
    doubled = sum(1 for c in rows.values() if c > 1)
    lost = len(sent - set(rows))
    extra = len(set(rows) - sent)
    ok = n_err == 0 and not (doubled or lost or extra) and n_audit == len(rows)
    print(f"rating rows: {sum(rows.values())} for {len(sent)} unique submissions sent "
          f"({len(out.sent) - len(sent)} repeats): lost {lost}, doubled {doubled}, "
          f"unexpected {extra}; rating audit entries {n_audit}: "
          f"{'OK' if ok else 'MISMATCH'}")
    if config.rate is None and n:
        rate = n / out.wall_s
        print(f"Little's law: {config.clients} clients / {rate:.0f} req/s = "
              f"{config.clients / rate * 1000:.0f} ms mean latency; p99 < {GOAL_P99_MS:g} ms "
              f"with {config.clients} clients always busy needs more than "
              f"{config.clients / GOAL_P99_MS * 1000:.0f} req/s")
    print(f"p99 goal < {GOAL_P99_MS:g} ms: {'met' if p99 < GOAL_P99_MS else 'NOT met'}")
    return ok


async def drive_servers(ports: list[int], jobs: list[Job], n_clients: int, *,
                        rate: float | None, duration_s: float, rng: np.random.Generator,
                        pids: list[int]) -> Outcome:
    """:func:`drive` against several app processes at once: server ``k`` gets every
    ``len(ports)``-th job and its share of the clients (repeats can land on another process)."""
    n = len(ports)
    if n == 1:
        return await drive(ports[0], jobs, n_clients, rate=rate, duration_s=duration_s,
                           rng=rng, server_pid=pids[0])
    parts = await asyncio.gather(*(
        drive(port, jobs[k::n], n_clients // n + (k < n_clients % n),
              rate=None if rate is None else rate / n, duration_s=duration_s, rng=rng,
              server_pid=pid) for k, (port, pid) in enumerate(zip(ports, pids, strict=True))))
    out = Outcome(wall_s=max(p.wall_s for p in parts),
                  client_cpu_s=max(p.client_cpu_s for p in parts))
    for p in parts:
        out.latencies += p.latencies
        out.send_lags += p.send_lags
        out.codes.update(p.codes)
        out.errors.update(p.errors)
        out.sent += p.sent
    cpus = [p.server_cpu_s for p in parts]
    out.server_cpu_s = None if None in cpus else sum(c or 0.0 for c in cpus)
    return out


@dataclass(frozen=True)
class BackendResult:
    """One backend's figures for the side-by-side table."""

    backend: str
    req_per_s: float
    p50_ms: float
    p99_ms: float
    ok: bool


def run_backend(config: LoadtestConfig, url: str, backend: str) -> BackendResult:
    """The benchmark on the migrated, empty database ``url``; prints its report."""
    migrate.upgrade(url)
    db = Database(make_engine(url))
    n_unique = max(1, round(config.requests * (1 - config.duplicates)))
    rng = np.random.default_rng(config.seed)
    t0 = time.perf_counter()
    unique = seed(db, n_unique)
    jobs = plan(unique, config.requests, config.duplicates, rng)
    print(f"[{backend}] seeded {len(unique)} rating slots in {time.perf_counter() - t0:.1f} s; "
          f"{len(jobs)} requests ({len(jobs) - len(unique)} repeats)")
    ports = [free_port() for _ in range(config.servers)]
    procs = [start_server(url, port) for port in ports]
    try:
        for port, proc in zip(ports, procs, strict=True):
            wait_ready(port, proc, 60)
        print(f"server: {len(procs)} uvicorn process(es) (uvloop + httptools) on {HOST}, "
              f"ports {', '.join(map(str, ports))}; clients: pid {os.getpid()}, "
              f"{config.clients} keep-alive connections")
        with asyncio.Runner(loop_factory=event_loop_factory()) as runner:
            try:
                out = runner.run(asyncio.wait_for(
                    drive_servers(ports, jobs, config.clients, rate=config.rate,
                                  duration_s=config.duration_s, rng=rng,
                                  pids=[p.pid for p in procs]),
                    config.duration_s + STALL_S))
            except TimeoutError:
                raise CrowdNavError(f"requests still unanswered {STALL_S:g} s after "
                                    f"--duration; the server stalled") from None
    finally:
        for proc in procs:
            proc.terminate()
        for proc in procs:
            proc.wait(timeout=30)
    rows, n_audit = stored(db)
    db.dispose()
    ok = report(config, out, rows, n_audit)
    lat = np.asarray(out.latencies) * 1000 if out.latencies else np.asarray([np.inf])
    return BackendResult(backend, len(out.latencies) / out.wall_s, float(np.percentile(lat, 50)),
                         float(np.percentile(lat, 99)), ok)


def run(config: LoadtestConfig) -> int:
    """Run the benchmark of ``config`` on SQLite (and PostgreSQL with ``pg_url``), print each
    report and the side-by-side table; 0 if every database check holds."""
    tmp = Path(tempfile.mkdtemp(prefix="crowdnav-loadtest-"))
    url = f"sqlite:///{tmp / 'loadtest.sqlite'}"
    results = [run_backend(config, url, "sqlite")]
    if config.keep:
        print(f"database kept: {url}")
    else:
        for f in tmp.iterdir():
            f.unlink()
        tmp.rmdir()
    if config.pg_url is not None:
        results.append(_run_postgres(config, config.pg_url))
    print(f"{'backend':<12}{'req/s':>8}{'p50 ms':>9}{'p99 ms':>9}  check   "
          f"(load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs)")
    for r in results:
        print(f"{r.backend:<12}{r.req_per_s:>8.0f}{r.p50_ms:>9.1f}{r.p99_ms:>9.1f}  "
              f"{'OK' if r.ok else 'MISMATCH'}")
    return 0 if all(r.ok for r in results) else 1


def _run_postgres(config: LoadtestConfig, server_url: str) -> BackendResult:
    """:func:`run_backend` on a fresh database of the server, dropped afterwards."""
    from sqlalchemy import text
    from sqlalchemy.engine import make_url

    name = f"crowdnav_loadtest_{os.getpid()}_{int(time.time())}"
    admin = make_engine(server_url)

    def ddl(sql: str) -> None:
        with admin.connect().execution_options(isolation_level="AUTOCOMMIT") as c:
            c.execute(text(sql))

    ddl(f'CREATE DATABASE "{name}"')
    url = make_url(server_url).set(database=name).render_as_string(hide_password=False)
    try:
        return run_backend(config, url, "postgresql")
    finally:
        if config.keep:
            print(f"database kept: {make_url(url).render_as_string(hide_password=True)}")
        else:
            ddl(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
        admin.dispose()
