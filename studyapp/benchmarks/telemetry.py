"""Telemetry ingestion benchmark (``crowdnav bench-telemetry``; a benchmark, not a test).

A temporary SQLite database with one paper study, its robot settings and ``runs`` robot runs;
the study app in one uvicorn process on 127.0.0.1 (as ``crowdnav loadtest`` starts it); in
this process one keep-alive connection per run posts the run's batches in order, as the
planner agent does (``seq`` 0, 1, 2, ...; each batch ``batch_samples`` samples of 10 Hz
control steps with 3 group polygons of 12 points and 6 tracked people; ``scan_points`` > 0
adds a downsampled scan). Each connection sends its next batch when the previous one is
acknowledged (closed loop: the most the app takes at that batch size). The agent posts every
0.2 s, i.e. 2 samples a batch; ``--batch-samples 2`` with many runs is that load.

The request bodies are built from a pool of pre-encoded sample tails (only ``k``, ``t_s`` and
the pose are formatted per sample), so the client's CPU, which shares the machine with the
server, stays small. Prints per phase: samples ingested per second over the phase and the
median, min and max over 10 s windows, request latency, server and client CPU per 1,000
samples, the load average before and after, and checks zero loss: samples stored == samples
acknowledged == samples sent, every run acknowledged up to its last batch. With
``baseline_batch_samples`` a second phase (same runs and duration, a fresh database and
server) runs at that batch size, and the ratio of the two window medians is printed.
"""

from __future__ import annotations

import asyncio
import datetime as dt
import json
import math
import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from sqlalchemy import func, select

from analysis.errors import AnalysisError
from studyapp.benchmarks.loadtest import (
    HOST,
    Connection,
    event_loop_factory,
    free_port,
    process_cpu_s,
    start_server,
    wait_ready,
)
from studyapp.core import migrate
from studyapp.core.db import Database, make_engine
from studyapp.models import ParticipantCreate, SessionCreate, StudyCreate, paper_protocol, utcnow
from studyapp.models.robot import RobotRun, RobotSample, RobotSettingsUpdate, RunState
from studyapp.services import participants, robot, sessions, studies

ACTOR = "bench:telemetry"
TOKEN = "bench-telemetry-token"
PATH = "/api/robot/telemetry"


@dataclass(frozen=True)
class TelemetryBenchConfig:
    """``duration_s`` of sending per phase; ``runs`` concurrent runs (one connection each);
    ``batch_samples`` samples per batch (the agent's 0.2 s batches at 10 Hz are 2);
    ``scan_points`` per sample (0: no scan recorded); ``baseline_batch_samples``: a second
    phase at this batch size, compared with the first (None: no second phase)."""

    duration_s: float = 60.0
    runs: int = 8
    batch_samples: int = 200
    scan_points: int = 0
    baseline_batch_samples: int | None = 2
    keep: bool = False

    def __post_init__(self) -> None:
        if self.duration_s <= 0 or self.runs < 1 or self.batch_samples < 1:
            raise AnalysisError("--duration > 0, --runs >= 1, --batch-samples >= 1")
        if self.scan_points < 0:
            raise AnalysisError("--scan-points >= 0")
        if self.baseline_batch_samples is not None and self.baseline_batch_samples < 1:
            raise AnalysisError("--baseline-batch-samples >= 1")


def seed(database: Database, n_runs: int) -> list[str]:
    """A study with robot settings and ``n_runs`` live runs (one per trial); their run ids."""
    proto = paper_protocol(seed=2)
    per_session = len(proto.scenarios) * len(proto.conditions) * proto.trials_per_block
    run_ids: list[str] = []
    with database.write() as s:
        study = studies.create_study(session=s, actor=ACTOR, data=StudyCreate(
            name="bench-telemetry", protocol=proto))
        robot.set_settings(session=s, study_id=study.id or 0, actor=ACTOR, data=RobotSettingsUpdate(
            agent_url="http://127.0.0.1:9", token=TOKEN))
        for k in range(-(-n_runs // per_session)):
            people = [participants.register_participant(session=s, actor=ACTOR,
                                                        data=ParticipantCreate(
                study_id=study.id or 0, consent_version="v1", consent_given=True))[0]
                for _ in range(proto.n_participants)]
            ids = [p.id or 0 for p in people]
            groups = [ids[g * proto.group_size:(g + 1) * proto.group_size]
                      for g in range(proto.n_groups)]
            session = sessions.start_session(session=s, actor=ACTOR, data=SessionCreate(
                study_id=study.id or 0, session_date=dt.date(2026, 6, 1), groups=groups))
            detail = sessions.session_detail(session=s, session_id=session.id or 0)
            for t in [t for b in detail.blocks for t in b.trials]:
                if len(run_ids) == n_runs:
                    break
                run_id = f"bench{k:02d}{t.seq:02d}"
                s.add(RobotRun(run_id=run_id, study_key=study.key, trial_id=t.id, attempt=1,
                               planner="edge-mpc", state=RunState.running, started_at=utcnow()))
                run_ids.append(run_id)
        s.commit()
    return run_ids


class Payloads:
    """Request bytes of agent-like batches: per sample ``k``, ``t_s`` and the pose are
    formatted, the rest (velocity, command, step time, group polygons, people, scan) is one
    of ``pool`` tails encoded once."""

    def __init__(self, scan_points: int, rng: np.random.Generator, pool: int = 64) -> None:
        self.tails = [self._tail(scan_points, rng) for _ in range(pool)]

    @staticmethod
    def _tail(scan_points: int, rng: np.random.Generator) -> str:
        centres = rng.uniform([2, 1], [8, 8], size=(3, 2))
        angles = np.linspace(0, 2 * math.pi, 12, endpoint=False)
        groups = [np.round(np.c_[cx + 0.8 * np.cos(angles), cy + 0.8 * np.sin(angles)], 3)
                  .tolist() for cx, cy in centres]
        people = [[j, round(cx + d, 3), round(cy, 3), 0.3, -0.1]
                  for j, (cx, cy) in enumerate(centres) for d in (-0.3, 0.3)]
        a = np.linspace(-math.pi, math.pi, scan_points, endpoint=False)
        scan = np.round(np.c_[5 + 3 * np.cos(a), 4.5 + 3 * np.sin(a)], 3).tolist()
        rest = {"vel": [0.7, 0.05], "cmd": [0.7, 0.1], "cmd_kind": "unicycle", "step_ms": 12.5,
                "groups": groups, "people": people, "scan": scan or None}
        return json.dumps(rest, separators=(",", ":"))[1:]  # without the opening brace

    def batch(self, run_id: str, seq: int, n: int) -> bytes:
        """One telemetry POST (HTTP/1.1 keep-alive, bearer token) with samples
        ``seq * n ... seq * n + n - 1``."""
        parts = []
        for k in range(seq * n, seq * n + n):
            x, y, h = 1.0 + 0.08 * k % 8.0, 4.5 + math.sin(k / 20), 0.1 * math.sin(k / 10)
            parts.append(f'{{"k":{k},"t_s":{0.1 * k:.3f},"pose":[{x:.4f},{y:.4f},{h:.4f}],'
                         + self.tails[k % len(self.tails)])
        body = (f'{{"run_id":"{run_id}","seq":{seq},"samples":[' + ",".join(parts)
                + '],"events":[]}').encode()
        head = (f"POST {PATH} HTTP/1.1\r\nHost: {HOST}\r\nContent-Type: application/json\r\n"
                f"Authorization: Bearer {TOKEN}\r\nContent-Length: {len(body)}\r\n\r\n")
        return head.encode("ascii") + body


@dataclass
class Sent:
    samples: int = 0
    acked_samples: int = 0
    errors: int = 0
    last_seq: dict[str, int] = field(default_factory=dict)


async def drive(port: int, run_ids: list[str], duration_s: float, batch_samples: int,
                payloads: Payloads) -> tuple[Sent, list[float], list[tuple[float, int]]]:
    """Post batches on one connection per run for ``duration_s``; latencies (s) and (time,
    samples acked so far) marks."""
    sent = Sent()
    latencies: list[float] = []
    marks: list[tuple[float, int]] = []
    t0 = time.perf_counter()
    stop_at = t0 + duration_s

    async def one(run_id: str) -> None:
        conn = await Connection.open(port)
        seq = 0
        try:
            while time.perf_counter() < stop_at:
                raw = payloads.batch(run_id, seq, batch_samples)
                t = time.perf_counter()
                sent.samples += batch_samples
                status, body = await conn.request(raw)
                latencies.append(time.perf_counter() - t)
                if status != 200 or json.loads(body)["acked_seq"] != seq:
                    sent.errors += 1
                    break
                sent.acked_samples += batch_samples
                marks.append((time.perf_counter() - t0, sent.acked_samples))
                sent.last_seq[run_id] = seq
                seq += 1
        finally:
            conn.close()

    await asyncio.gather(*(one(r) for r in run_ids))
    return sent, latencies, marks


@dataclass(frozen=True)
class PhaseResult:
    """One phase: ``rate`` samples/s over the phase, ``windows`` samples/s per 10 s window,
    ``ok`` zero loss and no refused batch."""

    batch_samples: int
    rate: float
    windows: list[float]
    ok: bool

    @property
    def median(self) -> float:
        return float(np.median(self.windows)) if self.windows else self.rate


def window_rates(marks: list[tuple[float, int]], duration_s: float,
                 width_s: float = 10.0) -> list[float]:
    """Samples/s acknowledged in each full ``width_s`` window of ``[0, duration_s)``, from
    (time, cumulative samples) marks in time order."""
    out = []
    times = np.array([t for t, _ in marks])
    counts = np.array([n for _, n in marks])
    for w0 in np.arange(0.0, duration_s - width_s + 1e-9, width_s):
        i0 = int(np.searchsorted(times, w0, side="left"))
        i1 = int(np.searchsorted(times, w0 + width_s, side="left"))
        before = int(counts[i0 - 1]) if i0 > 0 else 0
        upto = int(counts[i1 - 1]) if i1 > 0 else 0
        out.append((upto - before) / width_s)
    return out


def _load() -> str:
    one, five, _ = os.getloadavg()
    return f"{one:.2f} (1 min), {five:.2f} (5 min)"


def phase(config: TelemetryBenchConfig, batch_samples: int) -> PhaseResult:
    """One phase on a fresh database and server; prints its figures."""
    tmp = Path(tempfile.mkdtemp(prefix="crowdnav-bench-telemetry-"))
    url = f"sqlite:///{tmp / 'bench.sqlite'}"
    migrate.upgrade(url)
    db = Database(make_engine(url))
    run_ids = seed(db, config.runs)
    payloads = Payloads(config.scan_points, np.random.default_rng(0))
    port = free_port()
    proc = start_server(url, port)
    load_before = _load()
    try:
        wait_ready(port, proc, 30)
        cpu0, client0 = process_cpu_s(proc.pid), time.process_time()
        t_start = time.perf_counter()
        with asyncio.Runner(loop_factory=event_loop_factory()) as runner:
            sent, lat, marks = runner.run(drive(port, run_ids, config.duration_s,
                                                batch_samples, payloads))
        wall = time.perf_counter() - t_start
        cpu1, client1 = process_cpu_s(proc.pid), time.process_time()
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    with db.read() as s:
        stored = int(s.execute(select(func.count()).select_from(RobotSample)).scalar_one())
        acked = {r.run_id: r.acked_seq for r in s.execute(select(RobotRun)).scalars()}
    db.dispose()
    rate = sent.acked_samples / wall
    windows = window_rates(marks, config.duration_s)
    lat_ms = np.array(lat) * 1000
    print(f"bench-telemetry: {config.runs} runs, {batch_samples} samples/batch, "
          f"scan {config.scan_points} points, {wall:.1f} s; load average before {load_before}, "
          f"after {_load()} ({os.cpu_count()} CPUs)")
    print(f"  samples ingested: {sent.acked_samples} ({rate:,.0f} samples/s sustained, "
          f"{len(lat) / wall:,.0f} batches/s)")
    if windows:
        print(f"  per 10 s window: median {np.median(windows):,.0f}, min {min(windows):,.0f}, "
              f"max {max(windows):,.0f} samples/s")
    if len(lat_ms):
        print(f"  batch latency ms: p50 {np.percentile(lat_ms, 50):.1f}, "
              f"p95 {np.percentile(lat_ms, 95):.1f}, p99 {np.percentile(lat_ms, 99):.1f}, "
              f"max {lat_ms.max():.1f}")
    if cpu0 is not None and cpu1 is not None and sent.acked_samples:
        print(f"  CPU per 1,000 samples: server {(cpu1 - cpu0) / sent.acked_samples * 1e6:.0f} "
              f"ms, client {(client1 - client0) / sent.acked_samples * 1e6:.0f} ms")
    lost = sent.acked_samples - stored
    ok = (lost == 0 and sent.errors == 0
          and all(acked[r] == sent.last_seq.get(r, -1) for r in run_ids))
    print(f"  stored {stored} == acknowledged {sent.acked_samples} (sent {sent.samples}): "
          f"{'zero loss' if ok else f'LOSS/ERRORS: lost {lost}, errors {sent.errors}'}")
    print(f"  goal >= 5,000 samples/s: {'met' if rate >= 5000 else 'NOT met'}")
    if config.keep:
        print(f"  database kept: {tmp / 'bench.sqlite'}")
    else:
        shutil.rmtree(tmp, ignore_errors=True)
    return PhaseResult(batch_samples=batch_samples, rate=rate, windows=windows, ok=ok)


def run(config: TelemetryBenchConfig) -> int:
    results = [phase(config, config.batch_samples)]
    if config.baseline_batch_samples is not None:
        results.append(phase(config, config.baseline_batch_samples))
        main, base = results
        print(f"ratio of window medians: {main.batch_samples} vs {base.batch_samples} "
              f"samples/batch = {main.median:,.0f} / {base.median:,.0f} = "
              f"{main.median / base.median:.2f}x")
    if not all(r.ok for r in results):
        raise AnalysisError("telemetry lost or refused (see above)")
    return 0
