"""``crowdnav demo --ros2 --auto`` as a user runs it: the app, the agent on ``--robot ros2`` and
the DDS robot-sim as three real processes (loopback-only DDS, a random ROS domain). The first
block (3 trials at 4x): every run has an outcome, the block's ratings are stored, the exports
are written, the runs' samples came through the ROS 2 path (the agent said ``ros2``), and no
child process is left."""

from __future__ import annotations

import os
import random
import re
import sqlite3
import subprocess
import time
from pathlib import Path

import pytest

from crowdnav_base.processes import crowdnav_argv
from tests.servers import free_port

pytestmark = pytest.mark.slow

#: on this shared, loaded machine a process can be starved for more than the 0.5 s sensor
#: time-out (the stale-data pause is tested in tests/agent/test_ros2_backend.py; --auto has no
#: experimenter to resume a paused run); a starved loop makes less progress per wall second
#: (the ros2 backend's clock), so the stuck limit is lenient too
LENIENT = {"CROWDNAV_AGENT_SENSOR_TIMEOUT_S": "3", "CROWDNAV_AGENT_STUCK_AFTER_S": "60"}


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return Path(f"/proc/{pid}/stat").read_text().split()[2] == "Z"  # a zombie is gone too


def test_demo_ros2_auto_runs_the_first_block_through_dds(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    domain = random.SystemRandom().randint(30, 230)
    t0 = time.monotonic()
    done = subprocess.run(
        crowdnav_argv("demo", "--ros2", "--auto", "--trials", "3", "--speed", "4",
                      "--out", str(out), "--port", str(free_port()),
                      "--agent-port", str(free_port()), "--step-deadline-ms", "1000"),
        capture_output=True, text=True, timeout=1200, check=False,
        env={**os.environ, "ROS_DOMAIN_ID": str(domain), **LENIENT})
    wall = time.monotonic() - t0
    print(f"\n{done.stdout}\ncrowdnav demo --ros2 --auto --trials 3: {wall:.1f} s wall")
    assert done.returncode == 0, done.stdout + done.stderr
    assert re.search(r"^ros2 agent .*\(pid \d+", done.stdout, flags=re.M)
    assert re.search(rf"^DDS robot .*ROS domain {domain}, loopback only", done.stdout,
                     flags=re.M)
    assert len(re.findall(r"^trial ", done.stdout, flags=re.M)) == 3
    pids = [int(p) for p in re.findall(r"\(pid (\d+)", done.stdout)]
    assert len(pids) == 3 and all(_gone(p) for p in pids)  # app, agent, robot-sim: no orphans
    db = sqlite3.connect(out / "demo.sqlite")
    runs = db.execute("SELECT t.seq, t.outcome, r.state, r.n_samples FROM trial t JOIN "
                      "robot_run r ON r.trial_id = t.id ORDER BY t.seq").fetchall()
    n_ratings = db.execute("SELECT count(*) FROM rating").fetchone()[0]
    db.close()
    assert [r[0] for r in runs] == [0, 1, 2]
    assert all(r[1] is not None and r[3] > 30 for r in runs), runs
    assert n_ratings == 6 * 2
    robot_log = (out / "logs" / "robot-sim.log").read_text()
    assert f"ROS 2 domain {domain}" in robot_log and "loopback.xml" in robot_log
    resets = re.search(r"stopped after (\d+) field resets", robot_log)
    assert resets and 3 <= int(resets[1]) <= 6  # each run announced twice (warm-up, start)
    for name in ("bundle", "trial_csv", "mcap", "report"):
        assert f"export {name}" in done.stdout
