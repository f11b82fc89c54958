"""Telemetry ingestion benchmark (``crowdnav bench-telemetry``; a benchmark, not a test).

A temporary SQLite database with one paper study, its robot settings and ``runs`` robot runs;
the study app in one uvicorn process on 127.0.0.1 (as ``crowdnav loadtest`` starts it); in
this process one keep-alive connection per run posts the run's batches in order, as the
planner agent does (``seq`` 0, 1, 2, ...; each batch ``batch_samples`` samples of 10 Hz
control steps with 3 group polygons and 6 tracked people; ``scan_points`` > 0 adds a
downsampled scan). Each connection sends its next batch when the previous one is
acknowledged. Prints samples ingested per second over the whole run and per 10 s window, the
request latency, server CPU per 1,000 samples, and checks zero loss: samples stored ==
samples acknowledged == samples sent, every run acknowledged up to its last batch.
"""

from __future__ import annotations

import asyncio
import datetime as dt
import json
import math
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from sqlalchemy import func, select

from analysis.benchmarks.loadtest import (
    HOST,
    Connection,
    event_loop_factory,
    free_port,
    process_cpu_s,
    start_server,
    wait_ready,
)
from crowdnav.errors import CrowdNavError
from studyapp.core import migrate
from studyapp.core.db import Database, make_engine
from studyapp.models import ParticipantCreate, SessionCreate, StudyCreate, paper_protocol, utcnow
from studyapp.robot_models import RobotRun, RobotSample, RobotSettingsUpdate, RunState
from studyapp.services import participants, robot, sessions, studies

ACTOR = "bench:telemetry"
TOKEN = "bench-telemetry-token"
PATH = "/api/robot/telemetry"


@dataclass(frozen=True)
class TelemetryBenchConfig:
    """``duration_s`` of sending; ``runs`` concurrent runs (one connection each);
    ``batch_samples`` samples per batch (the agent's default 0.5 s at 10 Hz is 5);
    ``scan_points`` per sample (0: no scan recorded)."""

    duration_s: float = 60.0
    runs: int = 8
    batch_samples: int = 20
    scan_points: int = 0
    keep: bool = False

    def __post_init__(self) -> None:
        if self.duration_s <= 0 or self.runs < 1 or self.batch_samples < 1:
            raise ValueError("duration_s > 0, runs >= 1, batch_samples >= 1")
        if self.scan_points < 0:
            raise ValueError("scan_points >= 0")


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


def encode_batch(run_id: str, seq: int, n: int, scan_points: int,
                 rng: np.random.Generator) -> bytes:
    """One telemetry POST (HTTP/1.1 keep-alive, bearer token) with ``n`` agent-like samples."""
    samples = []
    for i in range(n):
        k = seq * n + i
        x, y, h = 1.0 + 0.08 * k % 8.0, 4.5 + math.sin(k / 20), 0.1 * math.sin(k / 10)
        centres = rng.uniform([2, 1], [8, 8], size=(3, 2))
        groups = [[[round(cx + 0.8 * math.cos(a), 3), round(cy + 0.8 * math.sin(a), 3)]
                   for a in np.linspace(0, 2 * math.pi, 12, endpoint=False)]
                  for cx, cy in centres]
        people = [[j, round(cx + d, 3), round(cy, 3), 0.3, -0.1]
                  for j, (cx, cy) in enumerate(centres) for d in (-0.3, 0.3)]
        scan = [[round(x + 3 * math.cos(a), 3), round(y + 3 * math.sin(a), 3)]
                for a in np.linspace(-math.pi, math.pi, scan_points, endpoint=False)]
        samples.append({"k": k, "t_s": round(0.1 * k, 3), "pose": [x, y, h], "vel": [0.7, 0.05],
                        "cmd": [0.7, 0.1], "cmd_kind": "unicycle", "step_ms": 12.5,
                        "groups": groups, "people": people, "scan": scan or None})
    body = json.dumps({"run_id": run_id, "seq": seq, "samples": samples, "events": []},
                      separators=(",", ":")).encode()
    head = (f"POST {PATH} HTTP/1.1\r\nHost: {HOST}\r\nContent-Type: application/json\r\n"
            f"Authorization: Bearer {TOKEN}\r\nContent-Length: {len(body)}\r\n\r\n")
    return head.encode("ascii") + body


@dataclass
class Sent:
    samples: int = 0
    acked_samples: int = 0
    errors: int = 0
    last_seq: dict[str, int] | None = None


async def drive(port: int, run_ids: list[str], config: TelemetryBenchConfig,
                ) -> tuple[Sent, list[float], list[tuple[float, int]]]:
    """Post batches on one connection per run for ``duration_s``; latencies and (time,
    samples acked) marks."""
    sent = Sent(last_seq={})
    latencies: list[float] = []
    marks: list[tuple[float, int]] = []
    rng = np.random.default_rng(0)
    # a pool of prepared payload shapes: encoding is not what is measured
    t0 = time.perf_counter()
    stop_at = t0 + config.duration_s

    async def one(run_id: str) -> None:
        conn = await Connection.open(port)
        seq = 0
        try:
            while time.perf_counter() < stop_at:
                raw = encode_batch(run_id, seq, config.batch_samples, config.scan_points, rng)
                t = time.perf_counter()
                sent.samples += config.batch_samples
                status, body = await conn.request(raw)
                latencies.append(time.perf_counter() - t)
                if status != 200 or json.loads(body)["acked_seq"] != seq:
                    sent.errors += 1
                    break
                sent.acked_samples += config.batch_samples
                marks.append((time.perf_counter() - t0, sent.acked_samples))
                assert sent.last_seq is not None
                sent.last_seq[run_id] = seq
                seq += 1
        finally:
            conn.close()

    await asyncio.gather(*(one(r) for r in run_ids))
    return sent, latencies, marks


def run(config: TelemetryBenchConfig) -> int:
    tmp = Path(tempfile.mkdtemp(prefix="crowdnav-bench-telemetry-"))
    url = f"sqlite:///{tmp / 'bench.sqlite'}"
    migrate.upgrade(url)
    db = Database(make_engine(url))
    run_ids = seed(db, config.runs)
    port = free_port()
    proc = start_server(url, port)
    try:
        wait_ready(port, proc, 30)
        cpu0 = process_cpu_s(proc.pid)
        t_start = time.perf_counter()
        with asyncio.Runner(loop_factory=event_loop_factory()) as runner:
            sent, lat, marks = runner.run(drive(port, run_ids, config))
        wall = time.perf_counter() - t_start
        cpu1 = process_cpu_s(proc.pid)
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    with db.read() as s:
        stored = int(s.execute(select(func.count()).select_from(RobotSample)).scalar_one())
        acked = {r.run_id: r.acked_seq for r in s.execute(select(RobotRun)).scalars()}
    db.dispose()
    rate = sent.acked_samples / wall
    windows = []
    for w0 in np.arange(0, config.duration_s, 10.0):
        inside = [n for t, n in marks if w0 <= t < w0 + 10]
        before = [n for t, n in marks if t < w0]
        if inside:
            windows.append((inside[-1] - (before[-1] if before else 0)) / 10.0)
    lat_ms = np.array(lat) * 1000
    print(f"bench-telemetry: {config.runs} runs, {config.batch_samples} samples/batch, "
          f"scan {config.scan_points} points, {wall:.1f} s")
    print(f"  samples ingested: {sent.acked_samples} ({rate:,.0f} samples/s sustained, "
          f"{len(lat) / wall:,.0f} batches/s)")
    if windows:
        print(f"  per 10 s window: min {min(windows):,.0f}, max {max(windows):,.0f} samples/s")
    print(f"  batch latency ms: p50 {np.percentile(lat_ms, 50):.1f}, "
          f"p95 {np.percentile(lat_ms, 95):.1f}, p99 {np.percentile(lat_ms, 99):.1f}, "
          f"max {lat_ms.max():.1f}")
    if cpu0 is not None and cpu1 is not None and sent.acked_samples:
        print(f"  server CPU: {(cpu1 - cpu0) / sent.acked_samples * 1e6:.0f} ms per 1,000 "
              "samples")
    assert sent.last_seq is not None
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
    if not ok:
        raise CrowdNavError("telemetry lost or refused (see above)")
    return 0
