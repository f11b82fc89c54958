"""Telemetry ingestion over HTTP on a real SQLite file: exactly once, in order, or refused."""

from __future__ import annotations

import gc
import json
import socket
import struct
from typing import Any

import httpx
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from pydantic import ValidationError

from studyapp.core.db import Database
from studyapp.models import StudyProtocol, TrialOutcome, TrialStatus, paper_protocol
from studyapp.models.robot import RunState
from studyapp.services import robot, sessions, telemetry
from tests.factories import Seeded, seed_study
from tests.servers import serve
from tests.studyapp.robot_helpers import TOKEN, add_robot, add_run, batch

URL = "/api/robot/telemetry"


def _post(client: TestClient, body: object, token: str | None = TOKEN):
    headers = {"Authorization": f"Bearer {token}"} if token is not None else {}
    return client.post(URL, json=body, headers=headers)


def _setup(database: Database, seeded: Seeded) -> int:
    with database.write() as s:
        add_robot(s, seeded)
        run = add_run(s, seeded)
        s.commit()
        return run.id or 0


def test_gap_repeat_out_of_order_stored_once_in_order(client: TestClient, seeded: Seeded,
                                                      database: Database) -> None:
    run_pk = _setup(database, seeded)
    assert _post(client, batch("run-a", 0)).json() == {"acked_seq": 0}
    # a gap: seq 2 before 1 -> 409 naming the seq to resend from, nothing stored
    r = _post(client, batch("run-a", 2))
    assert r.status_code == 409 and r.json()["expected_seq"] == 1
    # a repeat of 0 -> acknowledged again, stored nothing
    assert _post(client, batch("run-a", 0)).json() == {"acked_seq": 0}
    assert _post(client, batch("run-a", 1)).json() == {"acked_seq": 1}
    assert _post(client, batch("run-a", 2)).json() == {"acked_seq": 2}
    assert _post(client, batch("run-a", 1)).json() == {"acked_seq": 2}
    with database.read() as s:
        df = telemetry.samples_frame(session=s, run_pk=run_pk)
        run = robot.get_run(session=s, run_pk=run_pk)
    assert list(df["k"]) == list(range(15))
    assert run.acked_seq == 2 and run.n_samples == 15
    assert df["x_m"].iloc[-1] == 1.0 + 0.5 * 0.1 * 14
    assert df["people"].iloc[0][1][0] == 2 and df["scan"].iloc[0] is None


def test_wrong_token_401_other_study_404(client: TestClient, seeded: Seeded,
                                         database: Database) -> None:
    run_pk = _setup(database, seeded)
    assert _post(client, batch("run-a", 0), token="nope").status_code == 401
    assert _post(client, batch("run-a", 0), token=None).status_code == 401
    with database.write() as s:  # a second study with its own robot token
        other = seed_study(s, prefix="U", protocol=StudyProtocol.model_validate(
            {**paper_protocol(seed=3).model_dump(), "seed": 3}))
        add_robot(s, other, token="other-token-4567")
    r = _post(client, batch("run-a", 0), token="other-token-4567")
    assert r.status_code == 404
    assert _post(client, batch("nope", 0)).status_code == 404
    with database.read() as s:
        assert telemetry.sample_count(session=s, run_pk=run_pk) == 0


def test_bad_batch_422_names_field(client: TestClient, seeded: Seeded,
                                   database: Database) -> None:
    _setup(database, seeded)
    body = batch("run-a", 0)
    body["samples"][2]["cmd_kind"] = "tank"
    r = _post(client, body)
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["body", "samples", 2, "cmd_kind"]
    body = batch("run-a", 0)
    del body["seq"]
    assert _post(client, body).json()["detail"][0]["loc"] == ["body", "seq"]


def test_bad_numbers_422_name_their_place_nothing_stored(client: TestClient, seeded: Seeded,
                                                         database: Database) -> None:
    run_pk = _setup(database, seeded)
    body = batch("run-a", 0)
    body["samples"][1]["groups"][0][2] = [6.0, 6.0, 1.0]  # a point of three numbers
    r = _post(client, body)
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["body", "samples", 1, "groups", 0, 2]
    body = batch("run-a", 0)
    body["samples"][3]["people"][1] = [2, 5.5, 7.5, 0.1]  # a person row of four: vy missing
    detail = _post(client, body).json()["detail"][0]
    assert (detail["loc"], detail["type"]) == (["body", "samples", 3, "people", 1, 4], "missing")
    body = batch("run-a", 0, scan=True)
    body["samples"][4]["scan"][1][0] = float("inf")  # sent as the JSON extension Infinity
    r = client.post(URL, content=json.dumps(body), headers={"Authorization": f"Bearer {TOKEN}",
                                                          "Content-Type": "application/json"})
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["body", "samples", 4, "scan", 1, 0]
    assert r.json()["detail"][0]["type"] == "finite_number"
    with database.read() as s:
        assert telemetry.sample_count(session=s, run_pk=run_pk) == 0
        assert robot.get_run(session=s, run_pk=run_pk).acked_seq == -1
    assert _post(client, batch("run-a", 0)).json() == {"acked_seq": 0}


def test_parse_batch_leaves_the_collector_as_it_found_it() -> None:
    body = json.dumps(batch("run-a", 3, per=2)).encode()
    assert gc.isenabled()
    parsed = telemetry.parse_batch(body)
    assert gc.isenabled() and (parsed.seq, [s.k for s in parsed.samples]) == (3, [6, 7])
    with pytest.raises(ValidationError) as info:
        telemetry.parse_batch(body.replace(b'"unicycle"', b'"tank"', 1))
    assert gc.isenabled() and info.value.errors()[0]["loc"] == ("samples", 0, "cmd_kind")
    gc.disable()
    try:
        telemetry.parse_batch(body)
        assert not gc.isenabled()  # not switched on behind the caller's back
    finally:
        gc.enable()


def test_pack_extra_layout_by_hand() -> None:
    groups = [[(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)]]
    people = [(3.0, 2.5, 1.0, 0.1, -0.2)]
    blob = telemetry.pack_extra(groups, people, None)
    # int32 header [1 group, 3 points, 1 person, -1 = no scan], then 6 + 5 float32 values
    assert blob[:16] == struct.pack("<4i", 1, 3, 1, -1)
    assert blob[16:] == struct.pack("<11f", 0, 0, 1, 0, 1, 1, 3, 2.5, 1, 0.1, -0.2)
    assert telemetry.unpack_extra(blob) == (
        [[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]], [[3.0, 2.5, 1.0, 0.1, -0.2]], None)
    # an empty scan is recorded (S = 0), unlike None; no people is P = 0
    empty = telemetry.pack_extra([], None, [])
    assert empty == struct.pack("<3i", 0, 0, 0)
    assert telemetry.unpack_extra(empty) == ([], [], [])


def test_goal_event_fills_trial_outcome(client: TestClient, seeded: Seeded,
                                        database: Database) -> None:
    run_pk = _setup(database, seeded)
    _post(client, batch("run-a", 0, events=[{"t_s": 0.0, "kind": "start"}]))
    r = _post(client, batch("run-a", 1, events=[{"t_s": 0.9, "kind": "goal", "detail": ""}]))
    assert r.json() == {"acked_seq": 1}
    # late batch after the end is still stored (the agent flushes its spool)
    assert _post(client, batch("run-a", 2)).json() == {"acked_seq": 2}
    with database.read() as s:
        run = robot.get_run(session=s, run_pk=run_pk)
        trial = sessions.get_trial(session=s, trial_id=run.trial_id)
        events = [e.kind for e in telemetry.run_events(session=s, run_pk=run_pk)]
    assert run.state is RunState.goal and run.ended_at is not None
    assert trial.status is TrialStatus.completed and trial.outcome is TrialOutcome.reached_goal
    assert events == ["start", "goal"]


def test_estop_and_error_and_correction(client: TestClient, seeded: Seeded,
                                        database: Database, admin_client: TestClient) -> None:
    run_pk = _setup(database, seeded)
    _post(client, batch("run-a", 0, events=[{"t_s": 0.4, "kind": "estop"}]))
    with database.read() as s:
        trial = sessions.get_trial(session=s, trial_id=robot.get_run(session=s,
                                                                     run_pk=run_pk).trial_id)
    assert (trial.status, trial.outcome) == (TrialStatus.aborted, TrialOutcome.intervention)
    # correction needs a reason, and is audited
    r = admin_client.post(f"/api/trials/{trial.id}/outcome",
                          json={"outcome": "collision", "reason": ""})
    assert r.status_code == 422
    r = admin_client.post(f"/api/trials/{trial.id}/outcome",
                          json={"outcome": "collision", "reason": "video shows contact"})
    assert r.status_code == 200 and r.json()["outcome"] == "collision"
    audit = admin_client.get("/api/audit", params={"entity": "trial"}).json()
    assert any(a["field"] == "outcome" and a["reason"] == "video shows contact" for a in audit)
    assert admin_client.get("/api/audit/verify").json()["ok"] is True
    # an error ends the next run "failed": trial aborted, outcome other, the error in notes
    with database.write() as s:
        run2 = add_run(s, seeded, run_id="run-b", trial_index=1)
        s.commit()
    _post(client, batch("run-b", 0, events=[{"t_s": 0.2, "kind": "error",
                                             "detail": "step over deadline: 140 ms"}]))
    with database.read() as s:
        run2 = robot.get_run(session=s, run_pk=run2.id or 0)
        t2 = sessions.get_trial(session=s, trial_id=run2.trial_id)
    assert run2.state is RunState.failed and run2.error == "step over deadline: 140 ms"
    assert t2.status is TrialStatus.aborted and "140 ms" in t2.notes


class _CountingApp:
    """The app with every body byte it pulls through ``receive`` counted (per path)."""

    def __init__(self, app: object) -> None:
        self.app = app
        self.read: dict[str, int] = {}

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        path = scope.get("path", "")

        async def counted() -> dict[str, Any]:
            message = await receive()
            self.read[path] = self.read.get(path, 0) + len(message.get("body", b""))
            return message

        await self.app(scope, counted, send)  # type: ignore[operator]


def _raw_post(url: str, token: str, *, length: int, sent: bytes) -> tuple[int, bytes]:
    """POST telemetry announcing ``length`` bytes but sending only ``sent``; the status line
    and what the server said (it must answer without the rest: the socket's time-out would
    end a server that waits for it)."""
    host, port = url.removeprefix("http://").split(":")
    with socket.create_connection((host, int(port)), timeout=60) as sock:
        sock.sendall((f"POST {URL} HTTP/1.1\r\nHost: {host}\r\n"
                      f"Authorization: Bearer {token}\r\nContent-Type: application/json\r\n"
                      f"Content-Length: {length}\r\n\r\n").encode() + sent)
        answer = b""
        while b"\r\n\r\n" not in answer:
            piece = sock.recv(65536)
            if not piece:
                break
            answer += piece
    return int(answer.split(b" ", 2)[1]), answer


def test_wrong_token_is_401_before_the_body_is_read(app: FastAPI, seeded: Seeded,
                                                    database: Database) -> None:
    """A 7.8 MB batch with a wrong token: the server answers 401 while the client has sent
    64 KiB of it, and the app pulled none of its bytes (no parsing on the event loop). With
    the right token the same start of a body is read (and, as it is cut short, not stored)."""
    run_pk = _setup(database, seeded)
    counting = _CountingApp(app)
    big = json.dumps(batch("run-a", 0, per=1)).encode()
    length = 7_800_000
    with serve(counting) as url:
        status, answer = _raw_post(url, "wrong-token", length=length, sent=big[:65536])
        assert status == 401, answer
        assert counting.read.get(URL, 0) == 0
        # a complete bad body with the right token: read, then 422 (token first, body after)
        r = httpx.post(url + URL, content=b'{"run_id": "run-a"}',
                       headers={"Authorization": f"Bearer {TOKEN}",
                                "Content-Type": "application/json"}, timeout=60)
        assert r.status_code == 422, r.text
        assert counting.read[URL] == len(b'{"run_id": "run-a"}')
        r = httpx.post(url + URL, content=b"not json", timeout=60)  # no token, bad body: 401
        assert r.status_code == 401
    with database.read() as s:
        assert telemetry.sample_count(session=s, run_pk=run_pk) == 0
