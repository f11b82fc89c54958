"""ROS 2 bags both ways, on real files written and read back with rosbags: bare .mcap/.db3
import, type and count checks, recording time, missing topics, zip limits, the console
form; export's yaw rate, log-time order and distributions, the CLI."""

from __future__ import annotations

import datetime as dt
import io
import math
import re
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from fastapi.testclient import TestClient
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from sqlalchemy import func, text
from sqlmodel import select

from studyapp import bags
from studyapp.core.config import Settings
from studyapp.core.db import Database
from studyapp.main import create_app
from studyapp.models import Experimenter
from studyapp.models.robot import RobotEvent, RobotRun, RobotSample
from studyapp.services import robot, telemetry
from tests.factories import PASSWORD, Seeded, login, make_experimenter, make_settings
from tests.studyapp.robot_helpers import TOKEN, add_robot, add_run

JAZZY = get_typestore(Stores.ROS2_JAZZY)
HUMBLE = get_typestore(Stores.ROS2_HUMBLE)
T0_NS = 1_700_000_000_000_000_000  # 2023-11-14T22:13:20Z
T0 = dt.datetime(2023, 11, 14, 22, 13, 20, tzinfo=dt.UTC)


# --------------------------------------------------------------------------- bag writing
def _odom(t_ns: int, x: float, y: float, heading: float) -> Any:
    g = JAZZY.types
    q = g["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(heading / 2),
                                          w=math.cos(heading / 2))
    vec = g["geometry_msgs/msg/Vector3"]
    return g["nav_msgs/msg/Odometry"](
        header=g["std_msgs/msg/Header"](
            stamp=g["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9),
            frame_id="odom"),
        child_frame_id="base_link",
        pose=g["geometry_msgs/msg/PoseWithCovariance"](
            pose=g["geometry_msgs/msg/Pose"](
                position=g["geometry_msgs/msg/Point"](x=x, y=y, z=0.0), orientation=q),
            covariance=np.zeros(36)),
        twist=g["geometry_msgs/msg/TwistWithCovariance"](
            twist=g["geometry_msgs/msg/Twist"](linear=vec(x=0.5, y=0.0, z=0.0),
                                               angular=vec(x=0.0, y=0.0, z=0.0)),
            covariance=np.zeros(36)))


def _pose_stamped(t_ns: int, x: float, y: float) -> Any:
    g = JAZZY.types
    return g["geometry_msgs/msg/PoseStamped"](
        header=g["std_msgs/msg/Header"](
            stamp=g["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9),
            frame_id="odom"),
        pose=g["geometry_msgs/msg/Pose"](
            position=g["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
            orientation=g["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))


def _twist(v: float, w: float) -> Any:
    vec = JAZZY.types["geometry_msgs/msg/Vector3"]
    return JAZZY.types["geometry_msgs/msg/Twist"](linear=vec(x=v, y=0.0, z=0.0),
                                                  angular=vec(x=0.0, y=0.0, z=w))


def _scan(t_ns: int) -> Any:
    g = JAZZY.types
    ranges = np.full(8, np.inf, dtype=np.float32)
    ranges[0] = 2.0  # a point 2 m straight ahead
    return g["sensor_msgs/msg/LaserScan"](
        header=g["std_msgs/msg/Header"](
            stamp=g["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9),
            frame_id="base_link"),
        angle_min=0.0, angle_max=7 * math.pi / 4, angle_increment=math.pi / 4,
        time_increment=0.0, scan_time=0.1, range_min=0.05, range_max=30.0, ranges=ranges,
        intensities=np.zeros(0, dtype=np.float32))


def robot_bag(path: Path, *, storage: str = "mcap", n: int = 21, cmd_vel: bool = True,
              scan: bool = True, odom_type: str = "nav_msgs/msg/Odometry",
              cmd_from: int = 0) -> Path:
    """A bag as a robot records it: ``n`` /odom at 10 Hz driving +x at 0.5 m/s from
    (1, 4.5), /cmd_vel (0.5, 0.1) from message ``cmd_from`` on, /scan at 5 Hz."""
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as w:
        odom = w.add_connection("/odom", odom_type, typestore=JAZZY)
        cmd = w.add_connection("/cmd_vel", "geometry_msgs/msg/Twist",
                               typestore=JAZZY) if cmd_vel else None
        sc = w.add_connection("/scan", "sensor_msgs/msg/LaserScan",
                              typestore=JAZZY) if scan else None
        for i in range(n):
            t_ns = T0_NS + i * 100_000_000
            x = 1.0 + 0.05 * i
            msg = (_odom(t_ns, x, 4.5, 0.0) if odom_type.endswith("Odometry")
                   else _pose_stamped(t_ns, x, 4.5))
            w.write(odom, t_ns, JAZZY.serialize_cdr(msg, odom_type))
            if cmd is not None and i >= cmd_from:
                w.write(cmd, t_ns, JAZZY.serialize_cdr(_twist(0.5, 0.1),
                                                       "geometry_msgs/msg/Twist"))
            if sc is not None and i % 2 == 0:
                w.write(sc, t_ns, JAZZY.serialize_cdr(_scan(t_ns), "sensor_msgs/msg/LaserScan"))
    return path


def data_file(folder: Path) -> Path:
    return next(p for p in folder.iterdir() if p.name != "metadata.yaml")


def counts(database: Database) -> dict[str, int]:
    """Rows of every table the import writes (nothing may change on a refusal)."""
    with database.read() as s:
        return {t: int(s.execute(text(f"SELECT count(*) FROM {t}")).scalar_one())
                for t in ("robot_run", "robot_sample", "robot_event", "audit_log")}


def trial_id(database: Database, seeded: Seeded, index: int = 0) -> int:
    with database.read() as s:
        t = robot.next_trial(session=s, session_id=seeded.session.id or 0)
        assert t is not None and t.id is not None
        return t.id


def upload(client: TestClient, tid: int, name: str, data: bytes) -> Any:
    return client.post(f"/api/trials/{tid}/bag", files={"upload": (name, data)})


# --------------------------------------------------------------------------- import
@pytest.mark.parametrize(("storage", "suffix"), [("mcap", ".mcap"), ("sqlite3", ".db3")])
def test_bare_file_imports_with_recording_time(admin_client: TestClient, database: Database,
                                               seeded: Seeded, tmp_path: Path, storage: str,
                                               suffix: str) -> None:
    raw = data_file(robot_bag(tmp_path / "rec", storage=storage, cmd_from=3)).read_bytes()
    tid = trial_id(database, seeded)
    r = upload(admin_client, tid, f"robot{suffix}", raw)
    assert r.status_code == 201, r.text
    run = r.json()
    assert run["state"] == "imported" and run["n_samples"] == 21
    assert run["source"] == f"bag:robot{suffix}" and run["warnings"] == []
    # started_at / ended_at: the first and last /odom, not the upload time
    assert dt.datetime.fromisoformat(run["started_at"]) == T0
    assert dt.datetime.fromisoformat(run["ended_at"]) == T0 + dt.timedelta(seconds=2)
    with database.read() as s:
        df = telemetry.samples_frame(session=s, run_pk=run["id"])
    assert list(df["x_m"]) == pytest.approx([1.0 + 0.05 * i for i in range(21)])
    assert list(df["t_s"]) == pytest.approx([0.1 * i for i in range(21)])
    # the command is the latest /cmd_vel at or before the sample; none before the first
    assert df["cmd_a"][:3].isna().all() and df["cmd_b"][:3].isna().all()
    assert list(df["cmd_a"][3:]) == pytest.approx([0.5] * 18)
    assert list(df["cmd_b"][3:]) == pytest.approx([0.1] * 18)
    # the scan (5 Hz) held for the odometry in between: the point 2 m ahead of the robot
    assert np.allclose(df["scan"][1], [[1.0 + 2.0, 4.5]])
    assert np.allclose(df["scan"][2], [[1.1 + 2.0, 4.5]])


def test_pose_stamped_on_odom_is_422_naming_topic_and_type(
        admin_client: TestClient, database: Database, seeded: Seeded, tmp_path: Path) -> None:
    folder = robot_bag(tmp_path / "ps", odom_type="geometry_msgs/msg/PoseStamped")
    tid = trial_id(database, seeded)
    before = counts(database)
    for name, data in (("ps.zip", bags.zip_folder(folder)),
                       ("ps.mcap", data_file(folder).read_bytes())):
        r = upload(admin_client, tid, name, data)
        assert r.status_code == 422, r.text
        err = r.json()["detail"][0]
        assert err["loc"] == ["body", "upload", "/odom"]
        assert err["msg"] == (f"{name}: /odom: geometry_msgs/msg/PoseStamped, expected "
                              "nav_msgs/msg/Odometry")
    assert counts(database) == before


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_metadata_promising_more_messages_is_refused(
        admin_client: TestClient, database: Database, seeded: Seeded, tmp_path: Path,
        storage: str) -> None:
    """The file holds all 21 /odom (every one readable) but the metadata lists 25: the count
    check must be exact (a check for "at least one message" lets this through)."""
    folder = robot_bag(tmp_path / "short", storage=storage)
    meta_path = folder / "metadata.yaml"
    meta = yaml.safe_load(meta_path.read_text())
    info = meta["rosbag2_bagfile_information"]
    for t in info["topics_with_message_count"]:
        if t["topic_metadata"]["name"] == "/odom":
            assert t["message_count"] == 21
            t["message_count"] = 25
    info["message_count"] += 4
    meta_path.write_text(yaml.safe_dump(meta))
    with Reader(folder) as reader:  # rosbags itself reads all 21 without complaint
        odom = [c for c in reader.connections if c.topic == "/odom"]
        assert odom[0].msgcount == 25 and sum(1 for _ in reader.messages(odom)) == 21
    before = counts(database)
    r = upload(admin_client, trial_id(database, seeded), "short.zip", bags.zip_folder(folder))
    assert r.status_code == 422, r.text
    err = r.json()["detail"][0]
    assert err["loc"] == ["body", "upload", "/odom"]
    assert err["msg"] == ("short.zip: /odom: the file holds 21 messages, the metadata lists 25 "
                          "(truncated bag)")
    assert counts(database) == before


def test_no_cmd_vel_and_no_scan_imports_with_warnings(
        admin_client: TestClient, database: Database, seeded: Seeded, tmp_path: Path) -> None:
    folder = robot_bag(tmp_path / "odomonly", cmd_vel=False, scan=False)
    r = upload(admin_client, trial_id(database, seeded), "odomonly.zip",
               bags.zip_folder(folder))
    assert r.status_code == 201, r.text
    run = r.json()
    assert len(run["warnings"]) == 2
    assert run["warnings"][0].startswith("no /scan in the bag")
    assert run["warnings"][1].startswith("no /cmd_vel in the bag")
    with database.read() as s:
        nulls = s.execute(select(func.count()).select_from(RobotSample).where(
            RobotSample.run_pk == run["id"], RobotSample.cmd_a.is_(None),  # type: ignore[union-attr]
            RobotSample.cmd_b.is_(None))).scalar_one()  # type: ignore[union-attr]
        events = s.exec(select(RobotEvent).where(RobotEvent.run_pk == run["id"])).all()
    assert nulls == 21
    assert [(e.kind, e.detail) for e in events] == [("warning", w) for w in run["warnings"]]
    # the trial log shows no command (empty), not a made-up zero
    csv = admin_client.get(f"/api/trials/{run['trial_id']}/log.csv").text.splitlines()
    header = csv[0].split(",")
    first = next(csv_row for csv_row in csv[1:])
    assert first.split(",")[header.index("cmd_a")] == ""
    # and its bag has no /cmd_vel (nor /scan)
    z = zipfile.ZipFile(io.BytesIO(admin_client.get(f"/api/runs/{run['id']}/bag").content))
    z.extractall(tmp_path / "back")
    with Reader(next((tmp_path / "back").iterdir())) as reader:
        assert {c.topic for c in reader.connections} == {"/odom", "/groups", "/events"}


def test_console_upload_form_attaches_and_shows_warning(
        client: TestClient, admin: Experimenter, database: Database, seeded: Seeded,
        tmp_path: Path) -> None:
    console = login(client, admin.username)
    sid = seeded.session.id or 0
    page = console.get(f"/console/sessions/{sid}/robot")
    assert page.status_code == 200
    assert f'action="/console/sessions/{sid}/robot/bag"' in page.text
    assert 'enctype="multipart/form-data"' in page.text
    raw = data_file(robot_bag(tmp_path / "noscan", scan=False)).read_bytes()
    files = {"upload": ("noscan.mcap", raw)}
    # without the CSRF token: 403, nothing stored
    before = counts(database)
    r = console.client.post(f"/console/sessions/{sid}/robot/bag", data={"trial": "2"},
                            files=files)
    assert r.status_code == 403 and counts(database) == before
    # a trial number the session does not have: 422 on the page, nothing stored
    r = console.post(f"/console/sessions/{sid}/robot/bag", {"trial": "99"}, files=files)
    assert r.status_code == 422 and "trial: a trial number 1 to 12" in r.text
    assert counts(database) == before
    r = console.post(f"/console/sessions/{sid}/robot/bag", {"trial": "2"}, files=files)
    assert r.status_code == 200, r.text
    assert "Attached to trial 2, attempt 1" in r.text and "21 samples" in r.text
    assert "recorded 2023-11-14 22:13:20 to 22:13:22 UTC" in r.text
    warning = re.search(r'id="bag-warning-1">(.*?)</p>', r.text, re.S)
    assert warning and "no /scan in the bag" in warning.group(1)
    with database.read() as s:
        runs = s.exec(select(RobotRun)).all()
    assert len(runs) == 1 and runs[0].source == "bag:noscan.mcap"
    # the same file again: refused with the reason on the page
    r = console.post(f"/console/sessions/{sid}/robot/bag", {"trial": "2"}, files=files)
    assert r.status_code == 409 and "already attached" in r.text and 'id="bag-error"' in r.text


# --------------------------------------------------------------------------- zips
def _zip(members: dict[str, bytes], compression: int = zipfile.ZIP_DEFLATED) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=compression) as z:
        for name, data in members.items():
            z.writestr(name, data)
    return buf.getvalue()


@pytest.fixture
def small_limits_client(settings: Settings, database: Database, tmp_path: Path,
                        seeded: Seeded) -> Any:
    """A second app on the same database whose bag zips may unpack to 1 MiB."""
    small = make_settings(tmp_path / "unused2.sqlite", db_url=settings.db_url,
                          bag_max_unpacked_bytes=1 << 20)
    with database.write() as s:
        user = make_experimenter(s, username="bagadmin")
    with TestClient(create_app(small)) as c:
        r = c.post("/api/auth/login", json={"username": user.username, "password": PASSWORD})
        c.headers["X-CSRF-Token"] = r.json()["csrf_token"]
        yield c


def test_zip_bomb_is_413_and_nothing_stored(small_limits_client: TestClient, database: Database,
                                            seeded: Seeded, tmp_path: Path) -> None:
    bomb = _zip({"bag/metadata.yaml": b"x", "bag/bag.mcap": bytes(4 << 20)})
    assert len(bomb) < 10_000  # 4 MiB of zeros compress to a few kB
    tid = trial_id(database, seeded)
    before = counts(database)
    r = upload(small_limits_client, tid, "bomb.zip", bomb)
    assert r.status_code == 413, r.text
    assert "unpacks to 4194305 bytes, at most 1048576" in r.text
    assert counts(database) == before
    # a real bag under the limit passes on the same app
    ok = bags.zip_folder(robot_bag(tmp_path / "fine", n=5))
    assert upload(small_limits_client, tid, "fine.zip", ok).status_code == 201


def test_zip_members_limit_and_path_traversal(admin_client: TestClient, database: Database,
                                             seeded: Seeded, tmp_path: Path) -> None:
    tid = trial_id(database, seeded)
    before = counts(database)
    many = _zip({f"bag/f{i}.txt": b"" for i in range(65)})
    r = upload(admin_client, tid, "many.zip", many)
    assert r.status_code == 413 and "65 members, at most 64" in r.text
    for evil in ("../../escaped.mcap", "/tmp/escaped.mcap", "bag/../../escaped.mcap"):
        r = upload(admin_client, tid, "evil.zip", _zip({evil: b"data"}))
        assert r.status_code == 422, (evil, r.text)
        assert "points outside the bag folder" in r.json()["detail"][0]["msg"]
    # a symlink member
    info = zipfile.ZipInfo("bag/link.mcap")
    info.external_attr = (0o120777 << 16)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr(info, "/etc/passwd")
    r = upload(admin_client, tid, "link.zip", buf.getvalue())
    assert r.status_code == 422 and "is a link" in r.text
    assert counts(database) == before
    assert not (tmp_path.parent / "escaped.mcap").exists()


def test_unpack_limits_in_place(tmp_path: Path) -> None:
    """unpack() writes nothing outside its folder and stops a member at the byte limit."""
    limits = bags.UnpackLimits(max_unpacked_bytes=1000, max_members=3)
    with pytest.raises(bags.BagError, match="outside"):
        bags.unpack("e.zip", _zip({"a/../../x": b"1"}), tmp_path / "u1", limits)
    assert not (tmp_path / "x").exists()
    (tmp_path / "u2").mkdir()
    folder = bags.unpack("ok.zip", _zip({"r/metadata.yaml": b"m", "r/r.mcap": b"d"}),
                         tmp_path / "u2", limits)
    assert folder.name == "r" and (folder / "r.mcap").read_bytes() == b"d"
    (tmp_path / "u3").mkdir()
    bare = bags.unpack("rec.mcap", b"\x89MCAP0\r\n", tmp_path / "u3", limits)
    assert bare.suffix == ".mcap" and bare.parent == tmp_path / "u3"


# --------------------------------------------------------------------------- export
def _ingest(client: TestClient, database: Database, seeded: Seeded,
            batches: list[dict[str, Any]]) -> int:
    with database.write() as s:
        add_robot(s, seeded)
        run = add_run(s, seeded)
        s.commit()
    for b in batches:
        r = client.post("/api/robot/telemetry", json=b,
                        headers={"Authorization": f"Bearer {TOKEN}"})
        assert r.status_code == 200, r.text
    return run.id or 0


def _turning(k: int, rate: float = 0.3) -> dict[str, Any]:
    """Step k at 10 Hz of a robot turning at ``rate`` rad/s from heading 2.9 rad (it
    crosses +-pi at t = 0.81 s; the heading is logged wrapped to [-pi, pi))."""
    t = 0.1 * k
    h = (2.9 + rate * t + math.pi) % (2 * math.pi) - math.pi
    return {"k": k, "t_s": round(t, 6), "pose": [2.0, 3.0, h], "vel": [0.0, 0.0],
            "cmd": [0.0, 0.25], "cmd_kind": "unicycle", "groups": [], "people": []}


def test_export_odom_yaw_rate_and_events_in_log_time(client: TestClient, database: Database,
                                                     seeded: Seeded, tmp_path: Path) -> None:
    # events sent out of time order across batches
    batches = [
        {"run_id": "run-a", "seq": 0, "samples": [_turning(k) for k in range(10)],
         "events": [{"t_s": 1.2, "kind": "resumed"}, {"t_s": 0.5, "kind": "link_lost"}]},
        {"run_id": "run-a", "seq": 1, "samples": [_turning(k) for k in range(10, 20)],
         "events": [{"t_s": 0.0, "kind": "start"}]},
    ]
    run_pk = _ingest(client, database, seeded, batches)
    with database.read() as s:
        folder = bags.write_run_bag(session=s, run_pk=run_pk, path=tmp_path / "turn")
        started = robot.get_run(session=s, run_pk=run_pk).started_at
    with Reader(folder) as reader:
        stamps = [t for _c, t, _raw in reader.messages()]
        odom = [JAZZY.deserialize_cdr(raw, c.msgtype) for c, _t, raw in
                reader.messages([c for c in reader.connections if c.topic == "/odom"])]
        events = [(t, JAZZY.deserialize_cdr(raw, c.msgtype).data) for c, t, raw in
                  reader.messages([c for c in reader.connections if c.topic == "/events"])]
    assert stamps == sorted(stamps)  # the whole bag in log-time order
    # the yaw rate is the logged heading's rate: 0.3 rad/s throughout, across the wrap
    assert [m.twist.twist.angular.z for m in odom] == pytest.approx([0.3] * 20, abs=1e-9)
    assert [m.twist.twist.linear.x for m in odom] == pytest.approx([0.0] * 20)
    t0 = bags.epoch_ns(started)
    assert [t - t0 for t, _ in events] == [0, 500_000_000, 1_200_000_000]
    assert ['"start"' in d for d, in [(d,) for _t, d in events]] == [True, False, False]
    assert '"link_lost"' in events[1][1] and '"resumed"' in events[2][1]


def test_yaw_rate_by_hand() -> None:
    t = np.array([0.0, 0.1, 0.3, 0.4])
    h = np.array([3.1, -3.1, -2.9, -2.9])  # +0.0832 rad across the wrap, then +0.2, then 0
    w = bags.yaw_rate(t, h)
    two_pi = 2 * math.pi
    assert w[0] == pytest.approx((two_pi - 6.2) / 0.1)
    assert w[1] == pytest.approx((two_pi - 6.2 + 0.2) / 0.3)
    assert w[2] == pytest.approx(0.2 / 0.3)
    assert w[3] == pytest.approx(0.0)
    assert list(bags.yaw_rate(np.array([1.0]), np.array([0.5]))) == [0.0]


def test_export_distro_humble_and_jazzy(admin_client: TestClient, database: Database,
                                        seeded: Seeded, tmp_path: Path) -> None:
    samples = [{**_turning(k), "groups": [[[5.0, 6.0], [6.0, 6.0], [6.0, 7.0]]]}
               for k in range(5)]
    run_pk = _ingest(admin_client, database, seeded,
                     [{"run_id": "run-a", "seq": 0, "samples": samples, "events": []}])
    raw: dict[str, bytes] = {}
    for distro, store in (("humble", HUMBLE), ("jazzy", JAZZY)):
        r = admin_client.get(f"/api/runs/{run_pk}/bag?distro={distro}")
        assert r.status_code == 200, r.text
        z = zipfile.ZipFile(io.BytesIO(r.content))
        z.extractall(tmp_path / distro)
        folder = tmp_path / distro / f"run{run_pk}"
        meta = yaml.safe_load((folder / "metadata.yaml").read_text())
        assert meta["rosbag2_bagfile_information"]["custom_data"] == {
            "crowdnav.ros_distro": distro}
        with Reader(folder) as reader:
            conn = next(c for c in reader.connections if c.topic == "/groups")
            # the message definitions written are the distribution's own: of the types
            # exported only Marker's differ (Jazzy adds the ARROW_STRIP constant); the
            # CDR bytes are the same
            assert ("ARROW_STRIP" in conn.msgdef.data) == (distro == "jazzy")
            assert conn.msgdef.data == store.generate_msgdef(conn.msgtype, ros_version=2)[0]
            _c, _t, data = next(reader.messages([conn]))
            raw[distro] = bytes(data)
            msg = store.deserialize_cdr(data, conn.msgtype)
        assert [m.action for m in msg.markers] == [3, 0]  # DELETEALL, ADD
        assert [(p.x, p.y) for p in msg.markers[1].points] == [
            (5.0, 6.0), (6.0, 6.0), (6.0, 7.0), (5.0, 6.0)]
    assert raw["humble"] == raw["jazzy"]
    r = admin_client.get(f"/api/runs/{run_pk}/bag?distro=iron")
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["query", "distro"]


def test_export_import_round_trip_keeps_recording_time(
        admin_client: TestClient, database: Database, seeded: Seeded, tmp_path: Path) -> None:
    samples = [_turning(k) for k in range(12)]
    run_pk = _ingest(admin_client, database, seeded,
                     [{"run_id": "run-a", "seq": 0, "samples": samples, "events": []}])
    with database.read() as s:
        folder = bags.write_run_bag(session=s, run_pk=run_pk, path=tmp_path / "rt",
                                    storage="sqlite3", distro="humble")
        original = robot.get_run(session=s, run_pk=run_pk)
        stored = telemetry.samples_frame(session=s, run_pk=run_pk)
    back = bags.read_bag(folder, name="rt")
    assert back.started_at == original.started_at  # t_s of the first sample is 0
    assert [s.pose[2] for s in back.samples] == pytest.approx(list(stored["heading_rad"]))
    assert [s.cmd for s in back.samples] == [pytest.approx((0.0, 0.25))] * 12
    assert back.counts == {"/odom": 12, "/cmd_vel": 12}


def test_cli_bag_export(database: Database, settings: Settings, client: TestClient,
                        seeded: Seeded, tmp_path: Path, capsys: pytest.CaptureFixture[str]
                        ) -> None:
    from crowdnav.cli import main

    run_pk = _ingest(client, database, seeded, [
        {"run_id": "run-a", "seq": 0, "samples": [_turning(k) for k in range(3)], "events": []}])
    out = tmp_path / "cli-bag"
    rc = main(["bag", "export", "--db", settings.db_url, "--run", str(run_pk), "--out",
               str(out), "--distro", "humble", "--storage", "sqlite3"])
    assert rc == 0
    assert capsys.readouterr().out.strip() == (
        f"wrote {out} (cli-bag.db3, metadata.yaml; sqlite3, ROS 2 humble)")
    with Reader(out) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == {
            "/odom": 3, "/cmd_vel": 3, "/groups": 3, "/events": 0}
    assert main(["bag", "export", "--db", settings.db_url, "--run", str(run_pk), "--out",
                 str(out)]) == 2
    assert "exists already" in capsys.readouterr().out
    assert main(["bag", "export", "--db", settings.db_url, "--run", "999", "--out",
                 str(tmp_path / "none")]) == 2
    assert "run 999:" in capsys.readouterr().out


def test_twist_stamped_commands_unknown_trial_and_a_large_bare_file(
        admin_client: TestClient, database: Database, seeded: Seeded, tmp_path: Path) -> None:
    """Jazzy's nav2 records TwistStamped on /cmd_vel: read as the twist. An unknown trial is
    404 before the bag is read. A 300-message bare .mcap (past the 64 KiB body limit of
    ordinary requests) goes through the bag route."""
    path = tmp_path / "stamped"
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        odom = w.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=JAZZY)
        cmd = w.add_connection("/cmd_vel", "geometry_msgs/msg/TwistStamped", typestore=JAZZY)
        for i in range(300):
            t_ns = T0_NS + i * 100_000_000
            w.write(odom, t_ns, JAZZY.serialize_cdr(_odom(t_ns, 0.01 * i, 1.0, 0.0),
                                                    "nav_msgs/msg/Odometry"))
            stamped = JAZZY.types["geometry_msgs/msg/TwistStamped"](
                header=_odom(t_ns, 0, 0, 0).header, twist=_twist(0.3, -0.2))
            w.write(cmd, t_ns, JAZZY.serialize_cdr(stamped, "geometry_msgs/msg/TwistStamped"))
    raw = data_file(path).read_bytes()
    assert len(raw) > 64 * 1024
    before = counts(database)
    assert upload(admin_client, 999_999, "stamped.mcap", raw).status_code == 404
    assert counts(database) == before
    r = upload(admin_client, trial_id(database, seeded), "stamped.mcap", raw)
    assert r.status_code == 201, r.text
    assert r.json()["n_samples"] == 300 and r.json()["warnings"][0].startswith("no /scan")
    with database.read() as s:
        df = telemetry.samples_frame(session=s, run_pk=r.json()["id"])
    assert list(df["cmd_a"]) == pytest.approx([0.3] * 300)
    assert list(df["cmd_b"]) == pytest.approx([-0.2] * 300)


@pytest.mark.parametrize(("storage", "suffix"), [("mcap", ".mcap"), ("sqlite3", ".db3")])
def test_truncated_bare_file_is_422_without_server_paths(
        admin_client: TestClient, database: Database, seeded: Seeded, tmp_path: Path,
        storage: str, suffix: str) -> None:
    raw = data_file(robot_bag(tmp_path / "cut", storage=storage)).read_bytes()
    before = counts(database)
    r = upload(admin_client, trial_id(database, seeded), f"cut{suffix}", raw[: len(raw) // 2])
    assert r.status_code == 422, r.text
    err = r.json()["detail"][0]
    assert err["loc"] == ["body", "upload", "/odom"]
    assert err["msg"].startswith(f"cut{suffix}: not a readable ROS 2 bag, topic /odom not "
                                 "reached (truncated or corrupt: ")
    assert "/tmp" not in err["msg"] and str(tmp_path) not in err["msg"]
    assert counts(database) == before


def test_zip_of_one_bare_file_imports(admin_client: TestClient, database: Database,
                                      seeded: Seeded, tmp_path: Path) -> None:
    raw = data_file(robot_bag(tmp_path / "one", storage="sqlite3", n=7)).read_bytes()
    r = upload(admin_client, trial_id(database, seeded), "one.zip",
               _zip({"recorded/one.db3": raw}))
    assert r.status_code == 201, r.text
    assert r.json()["n_samples"] == 7 and r.json()["source"] == "bag:one.zip"
