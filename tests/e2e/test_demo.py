"""``crowdnav demo`` as a user runs it (a real process that starts the app and the sim agent).

- ``--auto`` on a small configuration (the first block: 3 trials at 4x real time): every trial
  run has an outcome, the simulated participants' ratings of the block are stored, the export
  bundle, the trial CSV and the MCAP bag are written, both child processes are gone after.
- Without ``--auto``: the console answers with the printed login; SIGTERM stops both children
  and the demo (exit status 130), no orphans.
"""

from __future__ import annotations

import os
import re
import signal
import sqlite3
import subprocess
import time
import zipfile
from pathlib import Path

import httpx

from crowdnav_base.processes import crowdnav_argv
from tests.servers import free_port, wait_for


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    # a zombie (exited, not yet reaped by its parent) counts as gone
    return Path(f"/proc/{pid}/stat").read_text().split()[2] == "Z"


def _pids(out: str) -> list[int]:
    return [int(p) for p in re.findall(r"\(pid (\d+)", out)]


def test_demo_auto_runs_the_trials_rates_the_block_and_writes_the_exports(tmp_path) -> None:
    out = tmp_path / "demo"
    t0 = time.monotonic()
    done = subprocess.run(
        crowdnav_argv("demo", "--auto", "--trials", "3", "--speed", "4", "--out", str(out),
                      "--port", str(free_port()), "--agent-port", str(free_port())),
        capture_output=True, text=True, timeout=1200, check=False)  # a hang guard
    wall = time.monotonic() - t0
    print(f"\n{done.stdout}\ncrowdnav demo --auto --trials 3: {wall:.1f} s wall")
    assert done.returncode == 0, done.stdout + done.stderr
    assert len(re.findall(r"^trial ", done.stdout, flags=re.M)) == 3
    pids = _pids(done.stdout)
    assert len(pids) == 2 and all(_gone(p) for p in pids)  # no orphans
    db = sqlite3.connect(out / "demo.sqlite")
    trials = db.execute("SELECT t.seq, t.status, t.outcome, r.state FROM trial t JOIN "
                        "robot_run r ON r.trial_id = t.id ORDER BY t.seq").fetchall()
    assert [t[0] for t in trials] == [0, 1, 2]
    assert all(t[2] is not None and t[1] != "running" for t in trials), trials
    codes = [c for (c,) in db.execute("SELECT code FROM participant ORDER BY code")]
    assert codes == [f"SIM-{i:03d}" for i in range(1, 7)]  # labelled simulated
    n_ratings, n_blocks = db.execute(
        "SELECT count(*), count(DISTINCT block_id) FROM rating").fetchone()
    assert (n_ratings, n_blocks) == (6 * 2, 1)  # 6 people x 2 items, the finished block
    first_samples = db.execute("SELECT r.n_samples FROM robot_run r JOIN trial t ON "
                               "t.id = r.trial_id WHERE t.seq = 0").fetchone()[0]
    db.close()
    bundle = next(out.glob("study*-bundle.zip"))
    with zipfile.ZipFile(bundle) as z:
        assert {"robot_samples.parquet", "robot_events.parquet"} <= {
            Path(n).name for n in z.namelist()}
    csv = next(out.glob("trial1-log.csv")).read_text().splitlines()
    assert len(csv) - 1 == first_samples > 30  # header + one row per sample
    mcap = next(out.rglob("*.mcap"))
    assert mcap.stat().st_size > 10_000
    report = (out / "study-report.html").read_text()
    assert "simulated" in report.lower() and "Wilcoxon" in report  # the study report, written
    for name in ("bundle", "trial_csv", "mcap", "report"):
        assert f"export {name}" in done.stdout


def test_demo_prints_the_login_and_stops_both_processes_on_sigterm(tmp_path) -> None:
    port, agent_port = free_port(), free_port()
    log = tmp_path / "demo.out"
    with log.open("w") as fh:
        proc = subprocess.Popen(crowdnav_argv("demo", "--out", str(tmp_path / "d"), "--port",
                                              str(port), "--agent-port", str(agent_port)),
                                stdout=fh, stderr=subprocess.STDOUT)
    try:
        assert wait_for(lambda: "Ctrl-C stops" in log.read_text(), 120, 0.2), log.read_text()
        out = log.read_text()
        user, password = re.search(r"^login\s+(\S+) / (\S+)$", out, flags=re.M).groups()  # type: ignore[union-attr]
        assert f"http://127.0.0.1:{port}/console" in out
        with httpx.Client(base_url=f"http://127.0.0.1:{port}") as c:
            r = c.post("/api/auth/login", json={"username": user, "password": password})
            assert r.status_code == 200, r.text
        assert httpx.get(f"http://127.0.0.1:{agent_port}/health").json()["robot"] == "sim"
        pids = _pids(out)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=60) == 130
    finally:
        if proc.poll() is None:
            proc.kill()
    assert len(pids) == 2 and all(_gone(p) for p in pids), log.read_text()
    assert "stopped: both processes shut down" in log.read_text()
