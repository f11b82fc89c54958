"""The ``bag`` backend on real ROS 2 bags (written here with ``rosbags``, MCAP and sqlite3)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time

import numpy as np
import pytest

from planners.agent.app import RunRequest, start_run_from_request
from planners.agent.backends import make_backend
from planners.agent.backends.bag import BagBackend, read_bag
from planners.agent.backends.base import EndOfRecording, RunSetup
from planners.agent.runner import Agent
from planners.agent.spool import TelemetrySpool
from planners.errors import BagFileError
from planners.types import UnicycleAction
from tests.agent.bags import write_field_bag
from tests.agent.helpers import TOKEN

SETUP = RunSetup("cross", (0, 1, 2), (1.0, 4.5, 0.0), (9.0, 4.5), 0, 0.1)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_replay_gives_back_the_recorded_scans_and_poses(tmp_path, storage: str) -> None:
    rec = write_field_bag(tmp_path / "bag", storage=storage, scan_hz=20.0, odom_hz=40.0)
    backend = BagBackend(tmp_path / "bag")
    assert backend.recording.scan_t_s.size == 41 and backend.recording.odom.shape == (81, 5)
    obs = backend.reset(SETUP)
    seen = 0
    while True:
        try:
            obs = backend.observe()
        except EndOfRecording as end:
            assert str(tmp_path / "bag") in str(end)
            break
        # at 10 Hz the loop sees every other 20 Hz scan: the one recorded at its clock
        i = round(obs.t_s * 20)
        np.testing.assert_allclose(obs.pose, rec.poses[i], atol=1e-9)
        got, want = obs.scan_m, rec.scan_world[i]
        assert got.shape == want.shape
        np.testing.assert_allclose(got, want, atol=1e-5)  # ranges are float32
        # the odometry twist (0.6 m/s forward) rotated into the world frame
        if obs.t_s > 0:
            np.testing.assert_allclose(obs.vel_mps, 0.6 * np.array(
                [math.cos(obs.pose[2]), math.sin(obs.pose[2])]), atol=1e-9)
        backend.command(UnicycleAction(0.1, 0.0))
        seen += 1
    assert seen == 21  # t = 0.0, 0.1, ..., 2.0
    log = backend.log.snapshot()
    assert len(log) == 21 and all(c.action == UnicycleAction(0.1, 0.0) for c in log)


def test_a_run_replays_through_perception_and_the_planner(tmp_path, agent_settings) -> None:
    write_field_bag(tmp_path / "bag", storage="mcap", duration_s=2.0)
    settings = agent_settings(robot="bag", bag_path=tmp_path / "bag", realtime=True,
                              heartbeat_timeout_s=3600.0, step_deadline_ms=10_000.0)
    spool = TelemetrySpool(settings.spool_path)
    agent = Agent(settings, make_backend(settings), spool)
    run_id = start_run_from_request(agent, RunRequest(
        planner="edge-mpc", telemetry_url="http://127.0.0.1:9/t", params={"record_scan": True}))
    t0 = time.monotonic()  # the planner is built and warmed up; the loop runs from here
    assert agent.wait(timeout_s=60)
    wall = time.monotonic() - t0
    status = agent.run_status(run_id)
    assert status["state"] == "stopped" and status["steps"] == 21
    batches = [json.loads(b.body) for b in spool.batches(run_id)]
    samples = [s for b in batches for s in b["samples"]]
    events = [e for b in batches for e in b["events"]]
    assert [e["kind"] for e in events] == ["start", "stop"]
    assert "end of recording" in events[-1]["detail"]
    # the bag's own timing paces the loop: 2 s of recording takes at least ~2 s (an upper
    # bound is the machine's load, not the rule: printed, not asserted)
    assert wall >= 1.9, wall
    print(f"2 s of bag replayed in {wall:.2f} s")
    assert [s["t_s"] for s in samples] == [round(0.1 * k, 4) for k in range(21)]
    # commands were computed (and logged) from the scans: the planner saw the people
    assert all(s["step_ms"] is not None for s in samples)  # the end came with no scan left
    assert any(s["people"] for s in samples) and any(s["groups"] for s in samples)
    assert samples[3]["scan"] and len(samples[3]["scan"]) <= 180
    logged = agent.backend.log.snapshot()
    # one command per step, then the zero velocity at the end of the recording
    assert len(logged) == 22 and logged[-1].is_zero and any(c.speed > 0 for c in logged)
    assert [s["cmd"][0] for s in samples] == [round(c.action.v_mps, 4) for c in logged[:-1]]


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_truncated_bag_names_file_and_topics(tmp_path, storage: str) -> None:
    write_field_bag(tmp_path / "bag", storage=storage)
    data_file = next(p for p in (tmp_path / "bag").iterdir() if p.suffix in (".mcap", ".db3"))
    data = data_file.read_bytes()
    data_file.write_bytes(data[: len(data) // 2])
    with pytest.raises(BagFileError) as err:
        read_bag(tmp_path / "bag")
    msg = str(err.value)
    assert msg.startswith(f"{tmp_path / 'bag'}: ") and "/scan" in msg and "truncated" in msg


def test_bag_without_scan_names_file_and_topic(tmp_path) -> None:
    write_field_bag(tmp_path / "noscan", topics=("/odom",))
    with pytest.raises(BagFileError) as err:
        BagBackend(tmp_path / "noscan")
    assert str(err.value) == (f"{tmp_path / 'noscan'}: topic /scan (sensor_msgs/msg/LaserScan) "
                              "is not in the bag (topics: /odom)")


def test_bag_with_a_silent_scan_topic_names_it(tmp_path) -> None:
    write_field_bag(tmp_path / "quiet", silent=("/scan",))
    with pytest.raises(BagFileError, match=r"quiet: topic /scan has no messages$"):
        read_bag(tmp_path / "quiet")


def test_agent_command_refuses_a_bad_bag_with_its_path(tmp_path) -> None:
    write_field_bag(tmp_path / "noscan", topics=("/odom",))
    proc = subprocess.run(
        [sys.executable, "-m", "crowdnav.cli", "agent", "--robot", "bag", "--bag",
         str(tmp_path / "noscan"), "--token", TOKEN, "--spool", str(tmp_path / "s.sqlite")],
        check=False, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert f"{tmp_path / 'noscan'}: topic /scan" in proc.stderr
    assert not (tmp_path / "s.sqlite").exists()  # nothing started, nothing stored
