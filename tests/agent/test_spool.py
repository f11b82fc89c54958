"""The telemetry spool and sender against a real receiver (uvicorn on 127.0.0.1): acked,
refused, down; batches survive an agent restart and are resent in order, exactly once."""

from __future__ import annotations

import json
import sqlite3
import time

import httpx

from planners.agent.app import RunRequest, create_agent_app, start_run_from_request
from planners.agent.backends import make_backend
from planners.agent.backends.sim import SimBackend
from planners.agent.runner import Agent
from planners.agent.spool import TelemetrySender, TelemetrySpool
from tests.agent.helpers import TOKEN, Receiver, auth, free_port, serve, wait_for

PATH = "/api/robot/telemetry"


def spool_a_run(settings, url: str, *, time_limit_s: float = 3.0) -> tuple[str, int]:
    """Run the core agent offline with a sender that cannot reach ``url``; stop it there.

    Returns (run id, number of samples)."""
    spool = TelemetrySpool(settings.spool_path)
    sender = TelemetrySender(spool, TOKEN, timeout_s=1.0, retry_max_s=0.2)
    sender.start()
    agent = Agent(settings, SimBackend(), spool, sender)
    run_id = start_run_from_request(agent, RunRequest(
        planner="ped-linear", scenario="flow", seed=2, time_limit_s=time_limit_s,
        telemetry_url=url))
    assert agent.wait(timeout_s=120)
    # the sender tries (and fails) meanwhile
    assert wait_for(lambda: "ConnectError" in (sender.last_error or ""), 10)
    n = agent.run_status(run_id)["steps"]
    sender.stop()
    spool.close()
    return run_id, n


def test_spool_file_is_sqlite_wal_and_keeps_batches_in_order(tmp_path) -> None:
    spool = TelemetrySpool(tmp_path / "s.sqlite")
    for seq in range(3):
        spool.put(run_id="r1", seq=seq, url="http://x/t", batch={"run_id": "r1", "seq": seq})
    spool.put(run_id="r1", seq=1, url="http://x/t", batch={"changed": True})  # a repeat
    spool.close()
    db = sqlite3.connect(tmp_path / "s.sqlite")
    assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    rows = db.execute("SELECT seq, body FROM batch ORDER BY id").fetchall()
    assert [r[0] for r in rows] == [0, 1, 2]
    assert json.loads(rows[1][1]) == {"run_id": "r1", "seq": 1}
    again = TelemetrySpool(tmp_path / "s.sqlite")
    assert again.delete_through("r1", 1) == 2 and again.pending() == [("r1", 2)]


def test_batches_survive_an_agent_restart_and_are_resent_in_order(agent_settings) -> None:
    port = free_port()
    url = f"http://127.0.0.1:{port}{PATH}"
    settings = agent_settings(realtime=False, heartbeat_timeout_s=3600.0,
                              step_deadline_ms=10_000.0)
    run_id, n = spool_a_run(settings, url)  # the app is down the whole run
    assert n == 31  # 3 s at 10 Hz, both ends included
    spool = TelemetrySpool(settings.spool_path)
    assert spool.pending() == [(run_id, s) for s in range(16)]  # 31 samples in batches of 2
    spool.close()

    receiver = Receiver()
    # the app is back; the restarted agent (a new app on the same spool file) sends it all
    with serve(receiver.app(), port=port), \
            serve(create_agent_app(settings, make_backend)) as agent_url:
        assert wait_for(lambda: httpx.get(f"{agent_url}/status", headers=auth())
                        .json()["spool_pending"] == 0, 20)
    assert [s for r, s, c in receiver.posts if r == run_id] == list(range(16))
    assert all(c == 200 for *_, c in receiver.posts)
    assert [s["k"] for s in receiver.samples(run_id)] == list(range(31))
    kinds = [e["kind"] for e in receiver.events(run_id)]
    assert kinds == ["start", "timeout"]


def test_refused_batches_stay_until_acknowledged(agent_settings, tmp_path) -> None:
    receiver = Receiver(refuse=True)
    with serve(receiver.app()) as base:
        spool = TelemetrySpool(tmp_path / "r.sqlite")
        for seq in range(4):
            spool.put(run_id="r9", seq=seq, url=f"{base}{PATH}",
                      batch={"run_id": "r9", "seq": seq, "samples": [], "events": []})
        sender = TelemetrySender(spool, TOKEN, retry_max_s=0.2)
        sender.start()
        assert wait_for(lambda: len(receiver.posts) >= 3, 10)
        assert spool.count() == 4 and "HTTP 503" in (sender.last_error or "")
        assert {s for _, s, _ in receiver.posts} == {0}  # never past the first unacked batch
        receiver.refuse = False
        assert wait_for(lambda: spool.count() == 0, 10)
        sender.stop()
    assert len(receiver.batches["r9"]) == 4
    assert [b["seq"] for b in receiver.batches["r9"]] == [0, 1, 2, 3]


def test_a_lost_ack_is_a_repeat_and_stored_once(tmp_path) -> None:
    receiver = Receiver()
    receiver.batches["r5"] = [{"run_id": "r5", "seq": s, "samples": [], "events": []}
                              for s in range(3)]  # 0..2 arrived, their acks were lost
    with serve(receiver.app()) as base:
        spool = TelemetrySpool(tmp_path / "a.sqlite")
        for seq in range(5):
            spool.put(run_id="r5", seq=seq, url=f"{base}{PATH}",
                      batch={"run_id": "r5", "seq": seq, "samples": [], "events": []})
        sender = TelemetrySender(spool, TOKEN)
        sender.start()
        assert wait_for(lambda: spool.count() == 0, 10)
        sender.stop()
    # seq 0 was acknowledged as "2": 1 and 2 were never sent again; 3 and 4 were stored
    assert [s for _, s, _ in receiver.posts] == [0, 3, 4]
    assert [b["seq"] for b in receiver.batches["r5"]] == [0, 1, 2, 3, 4]


def test_a_gap_at_the_app_keeps_the_batches_parks_the_run_and_says_so(tmp_path) -> None:
    receiver = Receiver()  # the app lost everything; the agent holds 3 and 4 only
    with serve(receiver.app()) as base:
        spool = TelemetrySpool(tmp_path / "g.sqlite")
        for seq in (3, 4):
            spool.put(run_id="r7", seq=seq, url=f"{base}{PATH}",
                      batch={"run_id": "r7", "seq": seq, "samples": [], "events": []})
        sender = TelemetrySender(spool, TOKEN, retry_max_s=0.2)
        sender.start()
        assert wait_for(lambda: sender.parked() == ["r7"], 10)
        time.sleep(0.5)  # parked: not retried within park_retry_s (30 s)
        sender.stop()
    assert receiver.posts == [("r7", 3, 409)]
    assert "expects seq 0" in sender.last_error and spool.pending() == [("r7", 3), ("r7", 4)]


def put_run(spool: TelemetrySpool, run_id: str, n: int, url: str) -> None:
    for seq in range(n):
        spool.put(run_id=run_id, seq=seq, url=url,
                  batch={"run_id": run_id, "seq": seq, "samples": [{"k": seq}], "events": []})


def test_an_orphan_run_is_parked_and_never_blocks_the_next_run(agent_settings, tmp_path) -> None:
    """Issue 19 §3 "spool head-of-line": the app answers 404 for a run it does not know (the
    orphan, spooled first); the next run's batches are all delivered all the same, the
    orphan's stay in the spool, parked (``/status`` ``telemetry_parked``), retried rarely, and
    go out once the app knows the run."""
    receiver = Receiver(unknown={"orphan"})
    with serve(receiver.app()) as base:
        spool = TelemetrySpool(tmp_path / "o.sqlite")
        put_run(spool, "orphan", 4, f"{base}{PATH}")
        put_run(spool, "next", 6, f"{base}{PATH}")
        sender = TelemetrySender(spool, TOKEN, retry_max_s=0.2, park_retry_s=1.0)
        agent = Agent(agent_settings(), SimBackend(), spool, sender)
        t_started = time.monotonic()
        sender.start()
        assert wait_for(lambda: spool.pending("next") == [], 10)
        assert [b["seq"] for b in receiver.batches["next"]] == list(range(6))
        assert [s["k"] for s in receiver.samples("next")] == list(range(6))
        assert spool.pending("orphan") == [("orphan", s) for s in range(4)]
        status = agent.status()
        assert status["telemetry_parked"] == ["orphan"] and status["spool_pending"] == 4
        assert "orphan" in status["telemetry_error"] and "404" in status["telemetry_error"]
        time.sleep(1.5)  # one retry a second at most, each of the lowest seq only
        orphan_posts = [(s, c) for r, s, c in receiver.posts if r == "orphan"]
        # the first try, then at most one per park_retry_s of the time the sender ran (read
        # after the posts: a loaded machine stretches it, the bound with it)
        ran_s = time.monotonic() - t_started
        assert 1 <= len(orphan_posts) <= 1 + ran_s / 1.0 and set(orphan_posts) == {(0, 404)}
        receiver.unknown.clear()  # the app learns the run (e.g. it was reconciled)
        assert wait_for(lambda: spool.count() == 0, 10)
        assert agent.status()["telemetry_parked"] == []
        sender.stop()
        spool.close()
    assert [b["seq"] for b in receiver.batches["orphan"]] == list(range(4))


def test_a_batch_the_app_refuses_as_it_is_parks_its_run_only(tmp_path) -> None:
    """422 (here: an event kind the app does not know yet) is refused again on every resend:
    the run is parked at that batch, the other run goes on; an app that learns the kind gets
    the rest at the next retry of the parked run."""
    receiver = Receiver(bad_kinds={"left_field"})
    with serve(receiver.app()) as base:
        spool = TelemetrySpool(tmp_path / "k.sqlite")
        url = f"{base}{PATH}"
        spool.put(run_id="r1", seq=0, url=url, batch={"run_id": "r1", "seq": 0, "samples": [],
                                                      "events": [{"kind": "start"}]})
        spool.put(run_id="r1", seq=1, url=url, batch={"run_id": "r1", "seq": 1, "samples": [],
                                                      "events": [{"kind": "left_field"}]})
        put_run(spool, "r2", 3, url)
        sender = TelemetrySender(spool, TOKEN, retry_max_s=0.2, park_retry_s=1.0)
        sender.start()
        assert wait_for(lambda: spool.pending("r2") == [] and sender.parked() == ["r1"], 10)
        assert spool.pending("r1") == [("r1", 1)] and "HTTP 422" in sender.last_error
        receiver.bad_kinds.clear()
        assert wait_for(lambda: spool.count() == 0, 10)
        sender.stop()
    assert [b["seq"] for b in receiver.batches["r1"]] == [0, 1]
    codes = [c for r, _, c in receiver.posts if r == "r1"]
    assert codes[0] == 200 and codes[-1] == 200 and set(codes[1:-1]) == {422}


def test_runs_retry_apart_a_refused_run_does_not_hold_up_another(tmp_path) -> None:
    """Two apps: one refuses (503) every batch, the other takes them: the second run's batches
    arrive while the first run's wait with their own back-off."""
    down, up = Receiver(refuse=True), Receiver()
    with serve(down.app()) as base_down, serve(up.app()) as base_up:
        spool = TelemetrySpool(tmp_path / "two.sqlite")
        put_run(spool, "r1", 3, f"{base_down}{PATH}")
        put_run(spool, "r2", 5, f"{base_up}{PATH}")
        sender = TelemetrySender(spool, TOKEN, retry_max_s=0.2)
        sender.start()
        assert wait_for(lambda: spool.pending("r2") == [], 10)
        assert [b["seq"] for b in up.batches["r2"]] == list(range(5))
        assert spool.pending("r1") == [("r1", s) for s in range(3)]
        assert sender.parked() == []  # refused is retried with back-off, not parked
        down.refuse = False
        assert wait_for(lambda: spool.count() == 0, 10)
        sender.stop()
    assert [b["seq"] for b in down.batches["r1"]] == list(range(3))


def test_a_wrong_token_is_refused_and_kept(tmp_path) -> None:
    receiver = Receiver(token="another-study")
    with serve(receiver.app()) as base:
        spool = TelemetrySpool(tmp_path / "t.sqlite")
        spool.put(run_id="r1", seq=0, url=f"{base}{PATH}", batch={"run_id": "r1", "seq": 0})
        sender = TelemetrySender(spool, TOKEN, retry_max_s=0.2)
        assert sender.send_one(spool.first()) is False
        assert "HTTP 401" in sender.last_error and spool.count() == 1
        sender.stop()
