"""ROS 2 bags: export read back with rosbags, import of a real bag, bad bags refused."""

from __future__ import annotations

import io
import math
import zipfile
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
from sqlmodel import select

from analysis import path_metrics
from studyapp import bags
from studyapp.core.db import Database
from studyapp.models.robot import RobotRun
from studyapp.services import robot, telemetry
from tests.factories import ACTOR, Seeded
from tests.studyapp.robot_helpers import TOKEN, add_robot, add_run, batch

STORE = get_typestore(Stores.ROS2_JAZZY)


def _logged_run(client: TestClient, database: Database, seeded: Seeded, n_batches: int = 4,
                scan: bool = True) -> int:
    with database.write() as s:
        add_robot(s, seeded)
        run = add_run(s, seeded)
        s.commit()
    for seq in range(n_batches):
        events = [{"t_s": 1.9, "kind": "goal"}] if seq == n_batches - 1 else []
        r = client.post("/api/robot/telemetry", json=batch("run-a", seq, events=events,
                                                           scan=scan),
                        headers={"Authorization": f"Bearer {TOKEN}"})
        assert r.status_code == 200, r.text
    return run.id or 0


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_export_reads_back_same_samples(client: TestClient, database: Database,
                                        seeded: Seeded, tmp_path: Path, storage: str) -> None:
    run_pk = _logged_run(client, database, seeded)
    with database.read() as s:
        folder = bags.write_run_bag(session=s, run_pk=run_pk, path=tmp_path / "bag",
                                    storage=storage)  # type: ignore[arg-type]
        stored = telemetry.samples_frame(session=s, run_pk=run_pk)
    assert (folder / "metadata.yaml").exists()
    with Reader(folder) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        odom = [STORE.deserialize_cdr(raw, c.msgtype)
                for c, _t, raw in reader.messages([x for x in reader.connections
                                                   if x.topic == "/odom"])]
        ev = [STORE.deserialize_cdr(raw, c.msgtype).data
              for c, _t, raw in reader.messages([x for x in reader.connections
                                                 if x.topic == "/events"])]
        types = {c.topic: c.msgtype for c in reader.connections}
    assert counts == {"/odom": 20, "/cmd_vel": 20, "/scan": 20, "/groups": 20, "/events": 1}
    assert types["/groups"] == "visualization_msgs/msg/MarkerArray"
    assert len(odom) == len(stored) == 20
    for msg, row in ((odom[0], stored.iloc[0]), (odom[-1], stored.iloc[-1])):
        assert msg.pose.pose.position.x == pytest.approx(row.x_m)
        assert msg.pose.pose.position.y == pytest.approx(row.y_m)
    assert '"goal"' in ev[0]
    # the round trip: the exported bag imported again gives the same trajectory
    back = bags.read_bag(folder, name="bag").samples
    assert [s.pose[0] for s in back] == pytest.approx(list(stored["x_m"]))
    assert back[5].scan is not None and len(back[5].scan) == 2


def test_export_over_http_is_a_zipped_bag(admin_client: TestClient, database: Database,
                                          seeded: Seeded, tmp_path: Path) -> None:
    run_pk = _logged_run(admin_client, database, seeded, scan=False)
    r = admin_client.get(f"/api/runs/{run_pk}/bag")
    assert r.status_code == 200
    z = zipfile.ZipFile(io.BytesIO(r.content))
    names = sorted(z.namelist())
    assert names == [f"run{run_pk}/metadata.yaml", f"run{run_pk}/run{run_pk}.mcap"]
    z.extractall(tmp_path)
    with Reader(tmp_path / f"run{run_pk}") as reader:
        assert "/scan" not in {c.topic for c in reader.connections}  # none recorded
    csv = admin_client.get(f"/api/trials/{robot_trial(database, run_pk)}/log.csv").text
    assert csv.splitlines()[0].startswith("trial_id,run_id,attempt,planner")
    assert len(csv.strip().splitlines()) == 1 + 20


def robot_trial(database: Database, run_pk: int) -> int:
    with database.read() as s:
        return robot.get_run(session=s, run_pk=run_pk).trial_id


def _square_bag(path: Path, storage: str = "mcap", with_odom: bool = True) -> Path:
    """A bag as a robot would record it: /odom around a 2 m square at 10 Hz, /cmd_vel."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    msgs = bags.Msgs()
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    corners = [(0, 0), (2, 0), (2, 2), (0, 2), (0, 0)]
    pts = []
    for (x0, y0), (x1, y1) in zip(corners, corners[1:], strict=False):
        pts += [(x0 + (x1 - x0) * i / 10, y0 + (y1 - y0) * i / 10) for i in range(10)]
    pts.append((0.0, 0.0))
    with Writer(path, version=8, storage_plugin=plugin) as w:
        odom = w.add_connection("/odom" if with_odom else "/odometry/other",
                                "nav_msgs/msg/Odometry", typestore=STORE)
        cmd = w.add_connection("/cmd_vel", "geometry_msgs/msg/Twist", typestore=STORE)
        for i, (x, y) in enumerate(pts):
            t_ns = 1_700_000_000_000_000_000 + i * 100_000_000

            class Row:
                x_m, y_m, heading_rad, vx_mps, vy_mps = x, y, 0.0, 0.0, 0.0
                cmd_kind, cmd_a, cmd_b = "unicycle", 0.8, 0.1

            w.write(odom, t_ns, STORE.serialize_cdr(msgs.odometry(t_ns, Row),
                                                    "nav_msgs/msg/Odometry"))
            w.write(cmd, t_ns, STORE.serialize_cdr(msgs.cmd(Row), "geometry_msgs/msg/Twist"))
    return path


def test_import_real_bag_gives_trajectory_and_metrics(admin_client: TestClient,
                                                      database: Database, seeded: Seeded,
                                                      tmp_path: Path) -> None:
    folder = _square_bag(tmp_path / "robot_bag")
    with database.read() as s:
        trial_id = robot.next_trial(session=s, session_id=seeded.session.id or 0).id  # type: ignore[union-attr]
    r = admin_client.post(f"/api/trials/{trial_id}/bag",
                          files={"upload": ("robot_bag.zip", bags.zip_folder(folder))})
    assert r.status_code == 201, r.text
    run = r.json()
    assert run["state"] == "imported" and run["n_samples"] == 41
    assert run["source"] == "bag:robot_bag.zip"
    m = admin_client.get(f"/api/runs/{run['id']}/metrics").json()
    assert m["path_length_m"] == pytest.approx(8.0)
    assert m["duration_s"] == pytest.approx(4.0)
    assert m["min_dist_true_people_m"] is None and m["min_dist_tracked_people_m"] is None
    # the same file again: refused, nothing added
    r = admin_client.post(f"/api/trials/{trial_id}/bag",
                          files={"upload": ("robot_bag.zip", bags.zip_folder(folder))})
    assert r.status_code == 409


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_truncated_bag_names_file_and_topic_stores_nothing(
        admin_client: TestClient, database: Database, seeded: Seeded, tmp_path: Path,
        storage: str) -> None:
    folder = _square_bag(tmp_path / "cut", storage=storage)
    data_file = next(p for p in folder.iterdir() if p.name != "metadata.yaml")
    raw = data_file.read_bytes()
    data_file.write_bytes(raw[: len(raw) // 2])
    with database.read() as s:
        trial_id = robot.next_trial(session=s, session_id=seeded.session.id or 0).id  # type: ignore[union-attr]
    r = admin_client.post(f"/api/trials/{trial_id}/bag",
                          files={"upload": ("cut.zip", bags.zip_folder(folder))})
    assert r.status_code == 422, r.text
    msg = r.json()["detail"][0]["msg"]
    assert "cut.zip" in msg and "/odom" in msg
    with database.read() as s:
        assert s.exec(select(RobotRun)).first() is None


def test_bag_without_odom_names_file_and_topic(database: Database, seeded: Seeded,
                                               tmp_path: Path) -> None:
    folder = _square_bag(tmp_path / "noodom", with_odom=False)
    with database.write() as s:
        trial_id = robot.next_trial(session=s, session_id=seeded.session.id or 0).id  # type: ignore[union-attr]
        with pytest.raises(bags.BagError, match=r"noodom: no /odom topic"):
            bags.import_bag(session=s, trial_id=trial_id or 0,
                            bag=bags.read_bag(folder, name="noodom"), name="noodom",
                            digest="0" * 64, actor=ACTOR)
    with database.read() as s:
        assert s.exec(select(RobotRun)).first() is None


def test_path_metrics_by_hand() -> None:
    # a 1 m square, 5 points; person at (0.5, 0.5) and (3, 0): nearest is the square's
    # corner-centre distance sqrt(0.5) at every corner
    import numpy as np

    xy = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]], dtype=float)
    people = [[[7, 0.5, 0.5, 0, 0], [8, 3.0, 0.0, 0, 0]]] * 5
    m = path_metrics.path_metrics(t_s=np.array([0, 1, 2, 3, 4.5]), xy_m=xy, people=people,
                           step_ms=np.array([1, 2, 3, 4, np.nan]))
    assert m["path_length_m"] == pytest.approx(4.0)
    assert m["duration_s"] == pytest.approx(4.5)
    assert m["min_dist_tracked_people_m"] == pytest.approx(math.sqrt(0.5))
    assert m["min_dist_true_people_m"] is None  # no ground truth given
    assert m["step_ms_mean"] == pytest.approx(2.5) and m["step_ms_max"] == 4
    empty = path_metrics.path_metrics(t_s=np.array([0.0]), xy_m=xy[:1], people=[[]],
                               step_ms=np.array([np.nan]))
    assert empty["path_length_m"] == 0 and empty["min_dist_tracked_people_m"] is None
    assert empty["step_ms_mean"] is None
