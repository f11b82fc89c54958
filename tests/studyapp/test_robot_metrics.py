"""Run metrics a paper can use: the minimum distance to the true people (simulator) apart from
the one to the tracked people, driving and paused time apart; hand-computed cases, the blob's
ground-truth trailer byte for byte, and the ingest -> metrics / exports round trip on a real
SQLite file (old batches without ground truth still valid)."""

from __future__ import annotations

import csv
import io
import math
import struct

import numpy as np
import pytest
from fastapi.testclient import TestClient

from analysis import path_metrics
from studyapp.core.db import Database
from studyapp.services import robot, telemetry
from tests.factories import Seeded
from tests.studyapp.robot_helpers import TOKEN, add_robot, add_run, sample

URL = "/api/robot/telemetry"


# --------------------------------------------------------------------------- the blob
def test_truth_trailer_layout_by_hand_and_old_blobs_still_read() -> None:
    people = [(3.0, 2.5, 1.0, 0.1, -0.2)]
    truth = [(1.0, 2.0, 1.5, 0.0, 1.0), (2.0, 4.0, 4.0, -1.0, 0.0)]
    old = telemetry.pack_extra([], people, None)
    blob = telemetry.pack_extra([], people, None, truth)
    # the old layout first (int32 [0 groups, P = 1, S = -1], 5 float32), then the trailer:
    # int32 T = 2 and 10 float32
    assert blob[:len(old)] == old == struct.pack("<3i5f", 0, 1, -1, 3, 2.5, 1, 0.1, -0.2)
    assert blob[len(old):] == struct.pack("<i10f", 2, 1, 2, 1.5, 0, 1, 2, 4, 4, -1, 0)
    assert telemetry.unpack_extra(blob) == telemetry.unpack_extra(old)
    assert telemetry.unpack_people_truth(blob) == [[1.0, 2.0, 1.5, 0.0, 1.0],
                                                   [2.0, 4.0, 4.0, -1.0, 0.0]]
    assert telemetry.unpack_people_truth(old) is None  # stored before the trailer: no truth
    assert telemetry.unpack_people_truth(b"") is None
    # ground truth with nobody in it (T = 0) is not "no ground truth"
    nobody = telemetry.pack_extra([], None, [(1.0, 1.0)], [])
    assert nobody == struct.pack("<3i2fi", 0, 0, 1, 1, 1, 0)
    assert telemetry.unpack_people_truth(nobody) == []
    assert telemetry.unpack_extra(nobody) == ([], [], [[1.0, 1.0]])


# --------------------------------------------------------------------------- by hand
def test_min_distances_true_and_tracked_by_hand() -> None:
    # the robot drives +x along y = 0 from x = 0 to 4 (t = 0..4 s); a true person stands at
    # (2, 1) (nearest at x = 2: 1.0 m); its tracked centroid sits 0.2 m nearer, at (2, 0.8)
    # (0.8 m); a second tracked cluster at (5, 0.3) is nearest at x = 4: hypot(1, 0.3)
    xy = np.array([[0, 0], [1, 0], [2, 0], [3, 0], [4, 0]], dtype=float)
    tracked = [[[1, 2.0, 0.8, 0, 0], [2, 5.0, 0.3, 0, 0]]] * 5
    truth = [[[10, 2.0, 1.0, 0, 0]]] * 5
    m = path_metrics.path_metrics(t_s=np.arange(5.0), xy_m=xy, people=tracked, people_truth=truth,
                           step_ms=np.full(5, np.nan))
    assert m["min_dist_true_people_m"] == pytest.approx(1.0)
    assert m["min_dist_tracked_people_m"] == pytest.approx(0.8)
    # steps without ground truth (None) or with nobody count for nothing
    part = path_metrics.path_metrics(t_s=np.arange(5.0), xy_m=xy, people=[[]] * 5,
                              people_truth=[None, None, [], [[3, 4.0, 2.0, 0, 0]], None],
                              step_ms=np.full(5, np.nan))
    # only step 3 has anyone: the robot at (3, 0), the person at (4, 2)
    assert part["min_dist_true_people_m"] == pytest.approx(math.hypot(1.0, 2.0))
    assert part["min_dist_tracked_people_m"] is None
    none = path_metrics.path_metrics(t_s=np.arange(5.0), xy_m=xy, people=tracked,
                              step_ms=np.full(5, np.nan))
    assert none["min_dist_true_people_m"] is None  # a robot without ground truth
    assert none["min_dist_tracked_people_m"] == pytest.approx(0.8)


def test_driving_and_paused_time_by_hand() -> None:
    t = np.arange(0.0, 10.01, 0.5)  # samples over 10 s
    xy = np.zeros((len(t), 2))
    # link lost at 2.0, resumed at 3.5 (1.5 s); a second loss at 6.0 repeated at 6.5 (one
    # pause), ended by the e-stop at 7.0 (1.0 s); a third at 9.0 never resumed: to the last
    # sample at 10.0 (1.0 s)
    events = [(0.0, "start"), (2.0, "link_lost"), (3.5, "resumed"), (6.0, "link_lost"),
              (6.5, "link_lost"), (7.0, "estop"), (9.0, "paused")]
    m = path_metrics.path_metrics(t_s=t, xy_m=xy, people=[[]] * len(t),
                                  step_ms=np.full(len(t), 1.0), events=events)
    assert m["duration_s"] == pytest.approx(10.0)
    assert m["paused_s"] == pytest.approx(1.5 + 1.0 + 1.0)
    assert m["driving_s"] == pytest.approx(10.0 - 3.5)
    # a resume without a pause is nothing; a pause before the first sample counts from it
    assert path_metrics.paused_time([(1.0, "resumed")], t0_s=0.0, t1_s=5.0) == 0.0
    assert path_metrics.paused_time([(-1.0, "link_lost"), (2.0, "resumed")], t0_s=0.5,
                             t1_s=5.0) == pytest.approx(1.5)
    still = path_metrics.path_metrics(t_s=t, xy_m=xy, people=[[]] * len(t),
                               step_ms=np.full(len(t), 1.0))
    assert (still["paused_s"], still["driving_s"]) == (0.0, pytest.approx(10.0))


# --------------------------------------------------------------------------- ingest round trip
def _setup(database: Database, seeded: Seeded) -> int:
    with database.write() as s:
        add_robot(s, seeded)
        run = add_run(s, seeded)
        s.commit()
        return run.id or 0


def _post(client: TestClient, body: object):
    return client.post(URL, json=body, headers={"Authorization": f"Bearer {TOKEN}"})


def test_truth_ingested_metrics_and_exports(admin_client: TestClient, seeded: Seeded,
                                            database: Database) -> None:
    run_pk = _setup(database, seeded)
    # batch 0: an agent from before ground truth existed (no key at all): still valid
    old = [sample(k) for k in range(5)]
    assert all("people_truth" not in s for s in old)
    assert _post(admin_client, {"run_id": "run-a", "seq": 0, "samples": old,
                                "events": [{"t_s": 0.0, "kind": "start"}]}).status_code == 200
    # batch 1: with the simulator's people; the robot is at x = 1.0 + 0.05 k, y = 4.5; the
    # true person at (1.55, 5.5) is nearest at k = 10 and 11 (x = 1.5, 1.55): 1.0 m
    new = []
    for k in range(5, 12):
        s = sample(k)
        s["people_truth"] = [[7, 1.55, 5.5, 0.0, 0.0], [8, 9.0, 1.0, 0.0, 0.0]]
        new.append(s)
    events = [{"t_s": 0.6, "kind": "link_lost", "detail": "no heartbeat for 1.01 s"},
              {"t_s": 0.9, "kind": "resumed"}, {"t_s": 1.1, "kind": "goal"}]
    r = _post(admin_client, {"run_id": "run-a", "seq": 1, "samples": new, "events": events})
    assert r.json() == {"acked_seq": 1}
    with database.read() as s:
        df = telemetry.samples_frame(session=s, run_pk=run_pk)
    assert list(df["people_truth"][:5]) == [None] * 5
    assert df["people_truth"].iloc[5] == [[7.0, 1.55, 5.5, 0.0, 0.0], [8.0, 9.0, 1.0, 0.0, 0.0]]
    m = admin_client.get(f"/api/runs/{run_pk}/metrics").json()
    assert m["min_dist_true_people_m"] == pytest.approx(1.0, abs=1e-6)
    # tracked people of robot_helpers.sample: (5.5, 6.5), (5.5, 7.5); nearest at k = 11
    # (x = 1.55): hypot(3.95, 2.0)
    assert m["min_dist_tracked_people_m"] == pytest.approx(math.hypot(3.95, 2.0), abs=1e-5)
    assert m["duration_s"] == pytest.approx(1.1)
    assert m["paused_s"] == pytest.approx(0.3) and m["driving_s"] == pytest.approx(0.8)
    assert "min_dist_people_m" not in m  # the old, unlabelled metric is gone
    # the trial's CSV log carries the column: empty where the agent sent none
    r = admin_client.get(f"/api/trials/{_trial_of(database, run_pk)}/log.csv")
    assert r.status_code == 200
    rows = list(csv.DictReader(io.StringIO(r.text)))
    assert rows[0]["people_truth"] == "" and rows[5]["people_truth"].startswith("[[7.0,1.55")


def _trial_of(database: Database, run_pk: int) -> int:
    with database.read() as s:
        return robot.get_run(session=s, run_pk=run_pk).trial_id


def test_bad_truth_row_422_names_its_place(client: TestClient, seeded: Seeded,
                                           database: Database) -> None:
    run_pk = _setup(database, seeded)
    s = sample(0)
    s["people_truth"] = [[7, 1.0, 2.0, 0.0]]  # four numbers: vy missing
    r = _post(client, {"run_id": "run-a", "seq": 0, "samples": [s]})
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["body", "samples", 0, "people_truth", 0, 4]
    with database.read() as ss:
        assert telemetry.sample_count(session=ss, run_pk=run_pk) == 0


def test_the_metrics_rule_knows_every_terminal_event_of_the_app() -> None:
    from studyapp.models.robot import TERMINAL_EVENTS

    # a pause ends at a terminal event: both lists must name the same event kinds
    assert set(TERMINAL_EVENTS) == path_metrics.TERMINAL_KINDS
