"""The live trial for Foxglove (``planners/agent/foxglove_live.py``).

A real agent (sim robot, real uvicorn) with foxglove-sdk's WebSocket server on 127.0.0.1 and a
real WebSocket client speaking the Foxglove protocol (subprotocol ``foxglove.sdk.v1``: JSON
``serverInfo`` and ``advertise``, the client's ``subscribe``, binary ``messageData`` frames:
opcode 1, u32 subscription id, u64 log time ns, payload). The protobuf payloads are decoded by a
small decoder of our own, driven by the FileDescriptorSet each channel advertises (the
``protobuf`` package is not installed), and checked against the run's telemetry samples.
"""

from __future__ import annotations

import argparse
import base64
import json
import logging
import math
import socket
import struct
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from websockets.sync.client import connect

from crowdnav.commands.agent import add_arguments, build_settings
from crowdnav.errors import CrowdNavError
from planners.agent.app import RunRequest, start_run_from_request
from planners.agent.backends.sim import SimBackend
from planners.agent.foxglove_live import TOPICS, FoxgloveLive
from planners.agent.runner import Agent
from planners.agent.settings import AgentSettings
from planners.agent.telemetry import TelemetryRecorder
from planners.errors import ConfigError
from tests.agent.helpers import RUN, TOKEN, Receiver, free_port, live_agent, serve, wait_for

SUBPROTOCOL = "foxglove.sdk.v1"
SCHEMAS = {"/tf": "foxglove.FrameTransforms", "/pose": "foxglove.PoseInFrame",
           "/scan": "foxglove.PointCloud", "/groups": "foxglove.SceneUpdate",
           "/people": "foxglove.SceneUpdate"}


# ---------------------------------------------------------------------- a tiny protobuf reader
def _varint(buf: bytes, i: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        b = buf[i]
        i += 1
        value |= (b & 0x7F) << shift
        shift += 7
        if not b & 0x80:
            return value, i


def _fields(buf: bytes) -> list[tuple[int, int, Any]]:
    """(field number, wire type, raw value) of one protobuf message, in order."""
    out, i = [], 0
    while i < len(buf):
        key, i = _varint(buf, i)
        number, wire = key >> 3, key & 7
        value: Any
        if wire == 0:
            value, i = _varint(buf, i)
        elif wire == 1:
            value, i = buf[i:i + 8], i + 8
        elif wire == 2:
            n, i = _varint(buf, i)
            value, i = buf[i:i + n], i + n
        elif wire == 5:
            value, i = buf[i:i + 4], i + 4
        else:
            raise ValueError(f"wire type {wire}")
        out.append((number, wire, value))
    return out


_FIXED = {1: "<d", 2: "<f", 7: "<I", 6: "<Q"}  # double, float, fixed32, fixed64
_VARINT = {3, 4, 5, 8, 13, 14}  # int64, uint64, int32, bool, uint32, enum


class ProtoSchema:
    """The messages of a FileDescriptorSet: ``decode(type, payload) -> dict`` (proto3 defaults
    for absent fields: 0, "", b"", None for a message, [] for a repeated field)."""

    def __init__(self, descriptor_set: bytes) -> None:
        self.messages: dict[str, dict[int, tuple[str, int, str, bool]]] = {}
        for number, _, file in _fields(descriptor_set):  # FileDescriptorSet.file = 1
            assert number == 1
            parts = _fields(file)
            package = next(v.decode() for n, _, v in parts if n == 2)
            for n, _, message in parts:
                if n == 4:  # message_type
                    self._add(package, message)

    def _add(self, prefix: str, message: bytes) -> None:
        parts = _fields(message)
        name = f"{prefix}.{next(v.decode() for n, _, v in parts if n == 1)}"
        fields: dict[int, tuple[str, int, str, bool]] = {}
        for n, _, v in parts:
            if n == 2:  # FieldDescriptorProto: name 1, number 3, label 4, type 5, type_name 6
                f = {k: val for k, _, val in _fields(v)}
                fields[f[3]] = (f[1].decode(), f[5], f.get(6, b"").decode().lstrip("."),
                                f.get(4) == 3)
            elif n == 3:  # nested_type
                self._add(name, v)
        self.messages[name] = fields

    def decode(self, type_name: str, payload: bytes) -> dict[str, Any]:
        spec = self.messages[type_name]
        out: dict[str, Any] = {}
        for name, ftype, _, repeated in spec.values():
            out[name] = ([] if repeated else None if ftype == 11 else "" if ftype == 9
                         else b"" if ftype == 12 else 0)
        for number, wire, raw in _fields(payload):
            name, ftype, sub, repeated = spec[number]
            if ftype == 11:
                values: list[Any] = [self.decode(sub, raw)]
            elif ftype == 9:
                values = [raw.decode()]
            elif ftype == 12:
                values = [raw]
            elif ftype in _FIXED:
                fmt = _FIXED[ftype]
                size = struct.calcsize(fmt)
                values = [struct.unpack_from(fmt, raw, j)[0] for j in range(0, len(raw), size)]
            elif ftype in _VARINT and wire == 2:  # packed
                values, j = [], 0
                while j < len(raw):
                    v, j = _varint(raw, j)
                    values.append(v)
            elif ftype in _VARINT:
                values = [raw]
            else:
                raise ValueError(f"field type {ftype} of {type_name}.{name}")
            if repeated:
                out[name].extend(values)
            else:
                out[name] = values[0]
        return out


def test_the_proto_reader_on_a_hand_encoded_message() -> None:
    # Vector3 {x: 1.5, z: -2} by hand: key (1 << 3 | 1), 8 bytes; key (3 << 3 | 1), 8 bytes
    from foxglove.messages import Vector3

    schema = ProtoSchema(Vector3.get_schema().data)
    payload = bytes([0x09]) + struct.pack("<d", 1.5) + bytes([0x19]) + struct.pack("<d", -2.0)
    assert schema.decode("foxglove.Vector3", payload) == {"x": 1.5, "y": 0, "z": -2.0}
    assert Vector3(x=1.5, z=-2.0).encode() == payload  # the SDK writes the same bytes


# ---------------------------------------------------------------------- the live agent
def _collect(ws: Any, subs: dict[int, str], done: Any, quiet_s: float = 1.5,
             limit_s: float = 120.0) -> dict[str, dict[int, bytes]]:
    """topic -> {log time ns: payload}, until ``done()`` and no message for ``quiet_s``."""
    got: dict[str, dict[int, bytes]] = defaultdict(dict)
    deadline = time.monotonic() + limit_s
    while time.monotonic() < deadline:
        try:
            msg = ws.recv(timeout=quiet_s)
        except TimeoutError:
            if done():
                break
            continue
        if isinstance(msg, bytes) and msg[0] == 1:  # messageData
            sub_id, t_ns = struct.unpack_from("<IQ", msg, 1)
            got[subs[sub_id]][t_ns] = msg[13:]
    return got


def test_a_foxglove_client_sees_scan_pose_command_groups_and_people(
        agent_settings: Callable[..., AgentSettings]) -> None:
    port = free_port()
    receiver = Receiver()
    settings = agent_settings(foxglove_port=port, heartbeat_timeout_s=3600.0,
                              step_deadline_ms=2000.0, speed=4.0)
    with serve(receiver.app()) as app_url, live_agent(settings) as (client, app), \
            connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL],  # type: ignore[list-item]
                    open_timeout=20) as ws:
        assert ws.subprotocol == SUBPROTOCOL
        info = json.loads(ws.recv(timeout=10))
        assert info["op"] == "serverInfo" and info["name"] == "crowdnav agent"
        advertise = json.loads(ws.recv(timeout=10))
        assert advertise["op"] == "advertise"
        channels = {c["topic"]: c for c in advertise["channels"]}
        assert set(channels) == set(TOPICS)
        for topic, schema_name in SCHEMAS.items():
            assert (channels[topic]["encoding"], channels[topic]["schemaName"]) == (
                "protobuf", schema_name)
        assert channels["/cmd"]["encoding"] == "json"
        assert json.loads(channels["/cmd"]["schema"])["properties"]["k"]["type"] == "integer"
        subs = dict(enumerate(channels))
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": i, "channelId": channels[topic]["id"]} for i, topic in subs.items()]}))
        time.sleep(0.3)  # the server takes the subscriptions before the run starts
        body = {**RUN, "planner": "edge-mpc", "params": {"record_scan": True},
                "time_limit_s": 6.0, "telemetry_url": f"{app_url}/api/robot/telemetry"}
        r = client.post("/runs", json=body)
        assert r.status_code == 201, r.text
        run_id = r.json()["run_id"]

        def ended() -> bool:
            return bool(client.get(f"/runs/{run_id}").json()["state"] == "timeout")

        got = _collect(ws, subs, ended)
        assert wait_for(lambda: client.get("/status").json()["spool_pending"] == 0, 30)
        live = app.state.foxglove
        assert live.dropped_ == 0 and live.failed_ == 0
    samples = {s["k"]: s for s in receiver.samples(run_id)}
    assert sorted(samples) == list(range(61))  # t = 0.0 ... 6.0 s

    # one message of each topic per sample, every sample from the subscription on
    assert all(got[topic] for topic in TOPICS), {t: len(got[t]) for t in TOPICS}
    cmd = {t: json.loads(p) for t, p in got["/cmd"].items()}
    ks = [c["k"] for c in sorted(cmd.values(), key=lambda c: c["k"])]
    assert ks == list(range(ks[0], 61)) and len(ks) >= 20
    for topic in TOPICS:
        assert set(got[topic]) == set(cmd), topic  # the same log times: one per sample
    schemas = {t: ProtoSchema(base64.b64decode(channels[t]["schema"])) for t in SCHEMAS}

    def decode(topic: str, t_ns: int) -> dict[str, Any]:
        return schemas[topic].decode(SCHEMAS[topic], got[topic][t_ns])

    # a step with group spaces and people: every topic's payload against its sample
    t_ns, c = next((t, c) for t, c in sorted(cmd.items())
                   if samples[c["k"]]["groups"] and samples[c["k"]]["people"])
    s = samples[c["k"]]
    assert {k: c[k] for k in ("t_s", "cmd_kind", "cmd", "vel", "step_ms")} == {
        k: s[k] for k in ("t_s", "cmd_kind", "cmd", "vel", "step_ms")}
    x, y, heading = s["pose"]
    pose = decode("/pose", t_ns)
    assert pose["frame_id"] == "odom"
    stamp = pose["timestamp"]
    assert stamp["seconds"] * 10**9 + stamp["nanos"] == t_ns
    assert pose["pose"]["position"] == {"x": x, "y": y, "z": 0}  # exact: the sample's floats
    q = pose["pose"]["orientation"]
    assert math.isclose(q["z"], math.sin(heading / 2), abs_tol=1e-12)
    assert math.isclose(q["w"], math.cos(heading / 2), abs_tol=1e-12)
    assert math.isclose(2 * math.atan2(q["z"], q["w"]), heading, abs_tol=1e-9)
    (tf,) = decode("/tf", t_ns)["transforms"]
    assert (tf["parent_frame_id"], tf["child_frame_id"]) == ("odom", "base_link")
    assert (tf["translation"]["x"], tf["translation"]["y"]) == (x, y)

    cloud = decode("/scan", t_ns)
    assert cloud["frame_id"] == "odom" and cloud["point_stride"] == 8
    assert [(f["name"], f["offset"], f["type"]) for f in cloud["fields"]] == [
        ("x", 0, 7), ("y", 4, 7)]  # 7: FLOAT32
    points = np.frombuffer(cloud["data"], "<f4").reshape(-1, 2)
    np.testing.assert_array_equal(points, np.asarray(s["scan"], np.float32))

    groups = decode("/groups", t_ns)
    assert [d["type"] for d in groups["deletions"]] == [1]  # ALL: the last step's go first
    assert [e["id"] for e in groups["entities"]] == [f"group-{i}" for i in range(len(s["groups"]))]
    for entity, polygon in zip(groups["entities"], s["groups"], strict=True):
        (line,) = entity["lines"]
        assert line["type"] == 1 and entity["frame_id"] == "odom"  # LINE_LOOP
        assert [[p["x"], p["y"]] for p in line["points"]] == polygon

    people = decode("/people", t_ns)
    assert [e["id"] for e in people["entities"]] == [f"person-{p[0]}" for p in s["people"]]
    for entity, (_, px, py, *_) in zip(people["entities"], s["people"], strict=True):
        (sphere,) = entity["spheres"]
        assert (sphere["pose"]["position"]["x"], sphere["pose"]["position"]["y"]) == (px, py)
        assert sphere["size"]["x"] == pytest.approx(0.6)


# ---------------------------------------------------------------------- robot safety first
def test_a_failing_listener_is_logged_and_the_others_still_get_the_sample(
        caplog: pytest.LogCaptureFixture) -> None:
    seen: list[int] = []

    def broken(sample: dict[str, Any]) -> None:
        raise RuntimeError("viewer down")

    recorder = TelemetryRecorder("r1", None, None, 2,
                                 listeners=[broken, lambda s: seen.append(s["k"])])
    with caplog.at_level(logging.ERROR, logger="planners.agent.telemetry"):
        for k in range(3):
            recorder.sample({"k": k})
    assert seen == [0, 1, 2] and recorder.n_samples == 3 and recorder.seq == 1
    assert len(caplog.records) == 3 and "viewer down" in caplog.text


def test_listeners_see_the_live_scan_the_stored_sample_does_not_keep() -> None:
    seen: list[dict[str, Any]] = []
    recorder = TelemetryRecorder("r1", None, None, 10, listeners=[seen.append])
    live = [[1.0, 2.0], [3.0, 4.0]]
    recorder.sample({"k": 0, "scan": None}, live_scan=live)  # a run that records no scan
    recorder.sample({"k": 1, "scan": [[5.0, 6.0]]}, live_scan=live)  # one that does
    recorder.sample({"k": 2, "scan": None})
    assert [s["scan"] for s in seen] == [live, [[5.0, 6.0]], None]
    assert [s["scan"] for s in recorder._samples] == [None, [[5.0, 6.0]], None]


def test_the_listener_never_waits_a_full_queue_drops_the_oldest() -> None:
    live = FoxgloveLive(port=free_port(), queue_size=8)  # not started: nothing empties it
    sample = {"k": 0, "t_s": 0.0, "pose": [1.0, 2.0, 0.0], "vel": [0.0, 0.0], "cmd": [0.0, 0.0],
              "cmd_kind": "unicycle", "step_ms": None, "groups": [], "people": [], "scan": None}
    for k in range(100):  # a put that waited would hang here: nothing takes from the queue
        live({**sample, "k": k})
    assert live.dropped_ == 92
    queued = [live._queue.get_nowait()[1]["k"] for _ in range(8)]
    assert queued == list(range(92, 100))  # the newest stay
    live.start()
    try:
        live(sample)
        assert wait_for(lambda: live.published_ == 1, 10)
    finally:
        live.stop()


def test_a_taken_port_is_an_error_naming_it() -> None:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        port = sock.getsockname()[1]
        with pytest.raises(ConfigError, match=f"127.0.0.1:{port}"):
            FoxgloveLive(port=port).start()


def test_the_flag_and_its_default(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CROWDNAV_AGENT_TOKEN", TOKEN)
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    assert build_settings(parser.parse_args([])).foxglove_port == 0  # off
    assert build_settings(parser.parse_args(["--foxglove-port", "8765"])).foxglove_port == 8765
    with pytest.raises(CrowdNavError, match="foxglove_port"):
        build_settings(parser.parse_args(["--foxglove-port", "70000"]))


def test_a_failing_listener_does_not_touch_the_run(
        agent_settings: Callable[..., AgentSettings]) -> None:
    calls: list[int] = []

    def broken(sample: dict[str, Any]) -> None:
        calls.append(sample["k"])
        raise RuntimeError("viewer down")

    settings = agent_settings(realtime=False, heartbeat_timeout_s=3600.0,
                              step_deadline_ms=10_000.0)
    agent = Agent(settings, SimBackend(), listeners=[broken])
    run_id = start_run_from_request(agent, RunRequest(**{**RUN, "time_limit_s": 1.0}))
    assert agent.wait(timeout_s=120)
    status = agent.run_status(run_id)
    assert (status["state"], status["steps"], status["error"]) == ("timeout", 11, None)
    assert calls == list(range(11))
