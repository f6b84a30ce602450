"""hpsctl run --foxglove: the live topics over the Foxglove WebSocket protocol, through the real CLI, the real
foxglove-sdk server and a real WebSocket client (websockets' own protocol code over a socket this test holds, so
that it decides when, and whether, to read)."""

from __future__ import annotations

import json
import math
import os
import pty
import re
import select
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jsonschema
import pytest
from websockets.client import ClientProtocol
from websockets.frames import Frame, Opcode
from websockets.http11 import Response
from websockets.typing import Subprotocol
from websockets.uri import parse_uri

from hpsctl.core.errors import HpsctlError
from hpsctl.log.foxglove_server import RowQueue, ServeAddress, parse_address
from hpsctl.log.rows import LogRow
from hpsctl.log.topics import TOPICS
from hpsctl.platform.clock import WallClock
from hpsctl.platform.deadline_guard import DeadlineGuard
from tests.conftest import ROOT, hpsctl, stamp_ns
from tests.log.test_export import _without

# foxglove-sdk 0.30's server accepts only this subprotocol (rust/foxglove/src/websocket/handshake.rs) and answers
# 400 to a client that offers only the older "foxglove.websocket.v1"; the messages are the protocol's v1 either way.
SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01  # the server's binary opcode: u8 opcode, u32 subscription id, u64 log time (little endian)
TIMEOUT_S = 60.0


def _start(*args: str, stdin: int | None = None) -> tuple[subprocess.Popen[str], str]:
    """`hpsctl run ... --foxglove 127.0.0.1:0` as a subprocess, and the URL it says it bound."""
    p = subprocess.Popen([sys.executable, "-m", "hpsctl", "run", "--no-log", "--no-dashboard", "--json",
                          "--foxglove", "127.0.0.1:0", *args], stdin=stdin, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, cwd=ROOT)
    assert p.stderr is not None
    said = ""
    while True:
        assert select.select([p.stderr], [], [], TIMEOUT_S)[0], said
        line = p.stderr.readline()
        assert line, said
        said += line
        found = re.search(r"foxglove: serving (ws://127\.0\.0\.1:(\d+)) ", line)
        if found:
            assert int(found.group(2)) > 0
            return p, found.group(1)


@dataclass
class Channel:
    id: int
    topic: str
    schema: dict[str, Any]
    validator: Any = None  # its schema's, checked once: jsonschema.validate checks the schema again at every call

    def __post_init__(self) -> None:
        kind = jsonschema.validators.validator_for(self.schema)
        kind.check_schema(self.schema)
        self.validator = kind(self.schema)


class Client:
    """A Foxglove WebSocket client: the handshake and frames by websockets' sans-I/O protocol, the socket ours."""

    def __init__(self, url: str, *, receive_buffer: int | None = None) -> None:
        uri = parse_uri(url)
        self.sock = socket.socket()
        if receive_buffer is not None:  # before connect, so that the window it advertises is small from the start
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, receive_buffer)
        self.sock.connect((uri.host, uri.port))
        self.protocol = ClientProtocol(uri, subprotocols=[Subprotocol(SUBPROTOCOL)])
        self.protocol.send_request(self.protocol.connect())
        self._flush()
        self.response: Response | None = None
        self._pending: deque[Frame] = deque()
        self.server_info = self._text()
        self.advertise = self._text()
        self.channels = {c["id"]: Channel(c["id"], c["topic"], json.loads(c["schema"]))
                         for c in self.advertise["channels"]}
        self.subscriptions: dict[int, Channel] = {}

    def _flush(self) -> None:
        self.sock.sendall(b"".join(self.protocol.data_to_send()))

    def frames(self, timeout_s: float = TIMEOUT_S) -> Iterator[Frame]:
        """Frames as they arrive, until the connection ends."""
        while True:
            while self._pending:  # kept here, not in a generator: a caller may stop after any frame
                yield self._pending.popleft()
            assert select.select([self.sock], [], [], timeout_s)[0], "the server went silent"
            data = self.sock.recv(1 << 16)
            if not data:
                return
            self.protocol.receive_data(data)
            self._flush()  # pongs, and the answer to a close
            for event in self.protocol.events_received():
                if isinstance(event, Response):
                    self.response = event
                    assert event.status_code == 101, event
                elif isinstance(event, Frame):
                    self._pending.append(event)

    def _text(self) -> dict[str, Any]:
        frame = next(f for f in self.frames() if f.opcode is Opcode.TEXT)
        message: dict[str, Any] = json.loads(bytes(frame.data))
        return message

    def subscribe_all(self) -> None:
        self.subscriptions = {n: c for n, c in enumerate(self.channels.values(), start=100)}
        subscribe = {"op": "subscribe", "subscriptions": [{"id": n, "channelId": c.id}
                                                          for n, c in self.subscriptions.items()]}
        self.protocol.send_text(json.dumps(subscribe).encode())
        self._flush()

    def messages(self) -> Iterator[tuple[str, int, dict[str, Any]]]:
        """(topic, log time ns, message) of each messageData frame, each checked against its advertised schema."""
        for frame in self.frames():
            if frame.opcode is not Opcode.BINARY:
                continue
            opcode, subscription, log_time = struct.unpack_from("<BIQ", frame.data)
            assert opcode == MESSAGE_DATA
            channel = self.subscriptions[subscription]
            data = json.loads(bytes(frame.data[13:]))
            channel.validator.validate(data)
            yield channel.topic, log_time, data

    def close(self) -> None:
        self.sock.close()


def test_a_client_gets_every_topic_live_valid_against_its_advertised_schema() -> None:
    master, slave = pty.openpty()  # a terminal on stdin: the speed keys, for an event in the middle of the run
    # calm: the simulated hull holds its speed, so the only speed event is the pilot's key (in a scenario whose
    # speed moves, the hull's speed log sets the input at each 0.01 m/s step)
    p, url = _start("--link", "sim", "--scenario", "calm", stdin=slave)
    os.close(slave)
    client = Client(url)
    try:
        info = client.server_info
        assert info["op"] == "serverInfo" and info["name"] == "hpsctl"
        # Only a viewer: no client publishing, services or parameters, nothing a client could send to a fin.
        assert info["capabilities"] == [] and not info.get("supportedEncodings")
        assert client.response is not None and client.response.headers["Sec-WebSocket-Protocol"] == SUBPROTOCOL
        advertised = {c.topic: c for c in client.channels.values()}
        assert set(advertised) == set(TOPICS) - {"/gps"}  # /gps only with --gps
        for raw in client.advertise["channels"]:  # the same schemas as the MCAP: one source, hpsctl.topics
            assert raw["encoding"] == "json" and raw["schemaEncoding"] == "jsonschema"
            assert raw["schemaName"] == TOPICS[raw["topic"]]["title"]
            assert json.loads(raw["schema"]) == TOPICS[raw["topic"]]
        client.subscribe_all()
        first: dict[str, dict[str, Any]] = {}
        rolls: dict[int, float] = {}
        hull_checked = typed = False
        received = 0
        deadline = time.monotonic() + TIMEOUT_S
        for topic, log_time, data in client.messages():
            received += 1
            assert time.monotonic() < deadline, f"in {TIMEOUT_S:g} s, only {sorted(first)}, hull {hull_checked}"
            assert log_time == stamp_ns(data)
            first.setdefault(topic, data)
            if not typed:  # the subscriptions are live: the pilot presses + (speed up), a logged event
                os.write(master, b"+")
                typed = True
            if topic == "/roll" and "roll_deg" in data:
                rolls[log_time] = data["roll_deg"]
            if topic == "/hull" and log_time in rolls:  # the 3D panel's hull rolls by the tick's estimate
                assert (data["parent_frame_id"], data["child_frame_id"]) == ("pool", "hull")
                q = data["rotation"]
                assert math.isclose(math.degrees(2 * math.atan2(q["x"], q["w"])), rolls[log_time], abs_tol=1e-9)
                hull_checked = True
            if topic == "/events" and "speed 0.600" in data["message"]:
                first["/events"] = data
            if set(first) == set(TOPICS) - {"/gps"} and hull_checked and "speed 0.600" in first["/events"]["message"]:
                # /gps carries fixes only with --gps
                break
        assert first["/imu"]["frame_id"] == "hull"
        assert 9.0 < math.hypot(*first["/imu"]["linear_acceleration_m_s2"].values()) < 10.6
        assert first["/fins"]["limit_deg"] > 0 and first["/link"]["samples_per_s"] > 50
        assert "speed 0.600 m/s" in first["/events"]["message"], first["/events"]
    finally:
        client.close()
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=TIMEOUT_S)
        os.close(master)
    assert p.returncode == 0, err
    s = json.loads(out)
    assert s["foxglove"] == url and s["foxglove_error"] is None and s["foxglove_dropped_rows"] == 0
    assert s["foxglove_published"] >= received
    assert "fins neutral: acknowledged" in err
    assert f"published {s['foxglove_published']} messages to subscribers on {url}" in err


def _lateness_run(*, client_reads: bool) -> dict[str, Any]:
    """A 1 kHz run on the wall clock at real-time priority, serving one subscribed client that reads or never does."""
    args = ["chrt", "-f", "10", sys.executable, "-m", "hpsctl", "run", "--link", "sim", "--no-log",
            "--no-dashboard", "--json", "--rate", "1000", "--set", "sim.sensor.odr_hz=416", "--duration", "8",
            "--foxglove", "127.0.0.1:0"]
    p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    assert p.stderr is not None
    said = ""
    while (found := re.search(r"foxglove: serving (ws://\S+) ", said)) is None:
        assert select.select([p.stderr], [], [], TIMEOUT_S)[0], said
        line = p.stderr.readline()
        assert line, said
        said += line
    client = Client(found.group(1), receive_buffer=None if client_reads else 4096)
    frames = 0

    def read_all() -> None:
        nonlocal frames
        for _ in client.frames():
            frames += 1

    reader = threading.Thread(target=read_all, name="reading-client", daemon=True)
    try:
        client.subscribe_all()
        if client_reads:
            reader.start()
        out, err = p.communicate(timeout=TIMEOUT_S)
        if client_reads:
            reader.join(TIMEOUT_S)  # the server's close ends the reader
    finally:
        client.close()
    assert p.returncode == 0, said + err
    return dict(json.loads(out), stderr=said + err, frames_read=frames)


MIN_PAIRS, MAX_PAIRS = 3, 8
STALL_COST_MS = 0.1  # what a stalled client may add to the loop's lateness p99 over a client that reads all


def _floors_agree(reading: list[dict[str, Any]], stalled: list[dict[str, Any]]) -> bool:
    """The best stalled run's lateness p99 within STALL_COST_MS of the best reading run's."""
    best = [min(float(s["loop_lateness_p99_ms"]) for s in runs) for runs in (reading, stalled)]
    return best[1] <= best[0] + STALL_COST_MS


@pytest.mark.skipif(not os.environ.get("HPSCTL_RT_TESTS"), reason=(
    "runs hpsctl at real-time priority, which starves the suite's other real-time tests run beside it (their "
    "stale counts failed 2 runs in 2 with it alongside, 0 in 2 without): run it on its own, "
    "HPSCTL_RT_TESTS=1 python -m pytest -n0 tests/log/test_foxglove.py -k never_reads"))
def test_a_client_that_never_reads_costs_the_loop_no_lateness() -> None:
    """Lateness p99 serving a subscribed client that never reads, within 0.1 ms of serving one that reads all.

    What a stalled viewer (a laptop gone out of WiFi range) must not do is hold up the loop: a server or publisher
    that waited on its full socket would add milliseconds. The baseline is a viewer that reads everything, so
    what is compared is the stall alone: serving itself costs the loop about 0.05-0.15 ms of p99 at 1 kHz over no
    server at all (docs/benchmarks.md, "Loop lateness and live servers"), with or without a stalled client, and
    CI's machine and this one both put that over a 0.1 ms bound against a run without a server. Designed against
    flakiness on a shared machine:
    real-time priority (SCHED_FIFO), so other processes' load does not decide the tails; 1 kHz, 8000 ticks a run;
    interleaved pairs, each kind compared by its best run (load only ever adds lateness), at least 3 pairs and up to
    8 until the best runs agree. A VM's own stalls reach this p99 (at 1 kHz a tick's compute was 0.35-0.44 ms on
    2026-12-24's VM, and a run of either kind read 0.5 to 16 ms): CI failed 2.24 against 0.97 ms on 3 pairs, and
    here 10 pairs read best 0.50 stalled against 0.68 reading. A stall that cost the loop time would raise every
    stalled run, which no number of pairs passes: a publisher holding the GIL 1 ms of every 50 ms only when its
    client stalls failed all 8 pairs (best 0.68 against 0.20 ms). At 1 kHz
    the client is sent about 0.7 MB/s, 5.6 MB in 8 s, more than loopback's socket buffers take (4 MB at most
    here; the stalled one's own is kept small), so it really stalls the server, which drops that client's oldest
    messages; the run still ends on time. In 5 s runs a VM stall that skipped 404 ticks left the client closed
    (10 994 messages): not stalled.
    """
    try:
        subprocess.run(["chrt", "-f", "10", "true"], check=True, capture_output=True)
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("needs chrt and SCHED_FIFO (root or CAP_SYS_NICE) to measure lateness apart from the load")
    reading: list[dict[str, Any]] = []
    stalled: list[dict[str, Any]] = []
    while len(reading) < MAX_PAIRS and not (len(reading) >= MIN_PAIRS and _floors_agree(reading, stalled)):
        reading.append(_lateness_run(client_reads=True))
        stalled.append(_lateness_run(client_reads=False))
    for s in reading + stalled:
        assert s["foxglove_error"] is None and s["foxglove_dropped_rows"] == 0 and s["foxglove_published"] > 10_000, s
    for s in reading:  # the baseline client really took the stream, and was closed at the end
        assert s["frames_read"] > 10_000 and "stopped reading was not closed" not in s["stderr"], s
    for s in stalled:  # its socket was full to the end: the server could not even send it a close
        assert "stopped reading was not closed" in s["stderr"], s["stderr"]
    assert _floors_agree(reading, stalled), ([s["loop_lateness_p99_ms"] for s in reading],
                                             [s["loop_lateness_p99_ms"] for s in stalled])


def test_the_row_queue_drops_when_full_never_a_hello_and_counts() -> None:
    q = RowQueue(3)
    for n in range(5):
        q.put(LogRow(float(n), "imu"))
    q.put(LogRow(5.0, "hello"))
    assert q.dropped == 2
    assert [r.host_time_s for r in q.take()] == [0.0, 1.0, 2.0, 5.0] and q.take() == []
    q.put(LogRow(6.0, "cmd"))
    assert [r.host_time_s for r in q.take()] == [6.0] and q.dropped == 2


def test_the_guard_keeps_off_a_deadline_at_hand_and_waits_for_a_loop_that_is_due() -> None:
    clock = WallClock(spin_s=0.0004)  # the real clock; its loop's wake-ups are set by hand
    guard = DeadlineGuard(clock, period_s=1.0)

    def cleared_in_s() -> float:
        before = time.monotonic()
        guard.wait_clear()
        return time.monotonic() - before

    assert cleared_in_s() < 0.05  # no tick yet: nothing to keep clear of
    clock.woke_for_s = clock.now() - 0.001  # the next deadline is a second off
    assert cleared_in_s() < 0.05
    clock.woke_for_s = clock.now() - 3.0  # the loop stopped ticking: no wait either
    assert cleared_in_s() < 0.05
    # The next deadline within the spin and a switch interval: the guard waits for the loop to wake for it
    # (a thread does, 0.05 s after it passed), and only then returns.
    clock.woke_for_s = clock.now() - 1.0 + 0.0003
    woke_at: list[float] = []

    def the_loop_wakes() -> None:
        due = clock.woke_for_s + 1.0  # type: ignore[operator]
        while clock.now() < due + 0.05:
            time.sleep(0.001)
        woke_at.append(time.monotonic())
        clock.woke_for_s = due

    loop = threading.Thread(target=the_loop_wakes)
    loop.start()
    waited = cleared_in_s()
    returned = time.monotonic()
    loop.join()
    assert woke_at and returned >= woke_at[0], (waited, woke_at)
    assert returned - woke_at[0] < 0.5  # not the second it would wait for a loop that does not tick


def test_the_guard_leaves_room_for_its_slowest_recent_work() -> None:
    clock = WallClock(spin_s=0.0004)
    guard = DeadlineGuard(clock, period_s=1.0)
    with guard.clear():
        time.sleep(0.02)
    assert 0.02 <= guard.cost_s <= 0.5  # at most half the period, however slow a busy machine made the work
    clock.woke_for_s = clock.now() - 1.0 + 0.015  # 15 ms to the next deadline: too little for 20 ms of work
    woke_at: list[float] = []

    def the_loop_wakes() -> None:
        due = clock.woke_for_s + 1.0  # type: ignore[operator]
        while clock.now() < due:
            time.sleep(0.001)
        woke_at.append(time.monotonic())
        clock.woke_for_s = due

    loop = threading.Thread(target=the_loop_wakes)
    loop.start()
    guard.wait_clear()
    returned = time.monotonic()
    loop.join()
    assert woke_at and returned >= woke_at[0]


@pytest.mark.parametrize(("text", "host", "port"), [
    ("8765", "127.0.0.1", 8765), ("0", "127.0.0.1", 0), ("127.0.0.1:0", "127.0.0.1", 0),
    ("0.0.0.0:8765", "0.0.0.0", 8765), ("[::1]:9000", "::1", 9000), ("localhost:8765", "localhost", 8765)])
def test_addresses(text: str, host: str, port: int) -> None:
    assert parse_address(text) == ServeAddress(host, port)
    assert parse_address(text).loopback == (host != "0.0.0.0")
    assert ServeAddress("::1", 9).url == "ws://[::1]:9"


@pytest.mark.parametrize("text", ["abc", "99999", "host:", ":8765", "::1:8765", "[::1]", "[name]:80", "-1"])
def test_a_bad_address_is_one_line_before_anything_moves(text: str, tmp_path: Path) -> None:
    with pytest.raises(HpsctlError):
        parse_address(text)
    r = hpsctl("run", "--link", "sim", "--duration", "1", "--log", "x.csv", "--foxglove", text, cwd=tmp_path)
    assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert r.stderr.startswith("hpsctl: error: --foxglove") and "e.g. --foxglove 8765" in r.stderr, r.stderr
    assert not (tmp_path / "x.csv").exists()


def test_a_port_in_use_is_one_line_and_nothing_is_written(tmp_path: Path) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        r = hpsctl("run", "--link", "sim", "--duration", "1", "--log", "x.csv", "--foxglove", f"127.0.0.1:{port}",
                   cwd=tmp_path)
    assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert f"--foxglove 127.0.0.1:{port}: cannot serve there" in r.stderr and "or 0 for any free one" in r.stderr
    assert not (tmp_path / "x.csv").exists()


def test_without_the_sdk_it_says_what_to_install(tmp_path: Path) -> None:
    r = _without(tmp_path, ("foxglove",), "run", "--link", "sim", "--duration", "1", "--log", "x.csv",
                 "--foxglove", "8765")
    assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "pip install -e '.[foxglove]'" in r.stderr
    assert not (tmp_path / "x.csv").exists()


def _leaves(node: Any) -> list[str]:
    return [node] if isinstance(node, str) else _leaves(node["first"]) + _leaves(node["second"])


def test_the_layout_shows_what_the_server_publishes() -> None:
    """docs/foxglove/hpsctl.json, in the layout format Foxglove's Import from file reads (as its SDK's own examples
    are): every panel placed, each config's keys ones the SDK's layout types know, every path a published field."""
    import foxglove.layouts as fl

    layout = json.loads((ROOT / "docs" / "foxglove" / "hpsctl.json").read_text())
    panels = layout["configById"]
    assert sorted(_leaves(layout["layout"])) == sorted(panels)
    known = {"Plot": fl.PlotConfig(), "3D": fl.ThreeDeeConfig(), "StateTransitions": fl.StateTransitionsConfig(),
             "RawMessages": fl.RawMessagesConfig(), "RosOut": fl.LogConfig()}  # RosOut: the Log panel's id
    series = {"Plot": fl.PlotSeries(), "StateTransitions": fl.StateTransitionsSeries()}
    paths = []
    for panel_id, config in panels.items():
        kind = panel_id.split("!")[0]
        assert set(config) - {"foxglovePanelTitle"} <= set(known[kind]._to_dict()), panel_id
        for s in config.get("paths", []):
            assert set(s) <= set(series[kind]._to_dict()), (panel_id, s)
            paths.append(s["value"])
        paths += [config[k] for k in ("topicPath", "topicToRender") if k in config]
    for path in paths:  # a topic, then fields down its schema, then Foxglove's math (.@negative, .@degrees)
        topic, *fields = path.split(".")
        assert topic in TOPICS, path
        schema = TOPICS[topic]
        for field in (f for f in fields if not f.startswith("@")):
            assert field in schema.get("properties", {}), path
            schema = schema["properties"][field]
        assert "properties" not in schema or not fields, f"{path}: a plot needs a number, not an object"
    assert {p.partition(".")[0] for p in paths} >= {"/roll", "/fins", "/imu", "/link", "/events"}
    three_d = panels["3D!hull"]
    assert set(three_d["scene"]) <= set(fl.BaseRendererSceneSettings()._to_dict())
    assert set(three_d["scene"]["transforms"]) <= set(fl.BaseRendererTransforms()._to_dict())
    assert set(three_d["cameraState"]) <= set(fl.ThreeDeeCameraState()._to_dict())
    assert three_d["followTf"] == "pool" and TOPICS["/hull"]["title"] == "foxglove.FrameTransform"
    assert set(three_d["topics"]) == {"/hull", "/hull_shape"}
    assert TOPICS["/hull_shape"]["title"] == "foxglove.SceneUpdate"
    assert TOPICS[panels["RosOut!events"]["topicToRender"]]["title"] == "foxglove.Log"


_PROTO_JSON_TYPES = {1: "number", 2: "number", 3: "integer", 4: "integer", 5: "integer", 6: "integer", 7: "integer",
                     8: "boolean", 9: "string", 11: "object", 13: "integer", 15: "integer", 16: "integer",
                     17: "integer", 18: "integer"}  # google.protobuf FieldDescriptorProto.Type -> JSON Schema


def _proto_messages(schema_data: bytes) -> dict[str, Any]:
    from google.protobuf import descriptor_pb2

    found: dict[str, Any] = {}

    def add(prefix: str, message: Any) -> None:
        name = f"{prefix}.{message.name}"
        found[name] = message
        for nested in message.nested_type:
            add(name, nested)
        for enum in message.enum_type:
            found[f"{name}.{enum.name}"] = enum

    for file in descriptor_pb2.FileDescriptorSet.FromString(schema_data).file:
        for message in file.message_type:
            add(f".{file.package}", message)
        for enum in file.enum_type:
            found[f".{file.package}.{enum.name}"] = enum
    return found


def _check_against_proto(where: str, ours: dict[str, Any], message: Any, known: dict[str, Any]) -> None:
    fields = {f.name: f for f in message.field}
    for name, prop in ours.get("properties", {}).items():
        assert name in fields, f"{where}.{name}: not a field of the SDK's {message.name}"
        field = fields[name]
        if field.label == 3:  # repeated
            assert prop["type"] == "array", f"{where}.{name}"
            assert prop["items"]["type"] == _PROTO_JSON_TYPES[field.type], f"{where}.{name}"
            if field.type == 11:
                _check_against_proto(f"{where}.{name}[]", prop["items"], known[field.type_name], known)
        elif field.type == 14:  # an enum: the same names for the same numbers
            theirs = {v.name: v.number for v in known[field.type_name].value}
            assert {o["title"]: o["const"] for o in prop["oneOf"]} == theirs, f"{where}.{name}"
        elif field.type == 11 and field.type_name in (".google.protobuf.Timestamp", ".google.protobuf.Duration"):
            assert set(prop["properties"]) == {"sec", "nsec"}, f"{where}.{name}"
        else:
            assert prop["type"] == _PROTO_JSON_TYPES[field.type], f"{where}.{name}"
            if field.type == 11:
                _check_against_proto(f"{where}.{name}", prop, known[field.type_name], known)


def test_the_foxglove_schemas_hpsctl_copies_agree_with_the_sdks() -> None:
    """topics.py keeps JSON copies of foxglove.FrameTransform, SceneUpdate, Log and LocationFix (the SDK ships them as
    protobuf descriptors only): every field of each copy is a field of the SDK's message of the same type, and its enums
    have the SDK's names and numbers."""
    pytest.importorskip("google.protobuf", reason="protobuf reads the SDK's schemas (in the test extra)")
    import foxglove.messages

    checked = []
    for topic, ours in TOPICS.items():
        if not ours["title"].startswith("foxglove."):
            continue
        sdk = getattr(foxglove.messages, ours["title"].removeprefix("foxglove.")).get_schema()
        assert sdk.name == ours["title"] and sdk.encoding == "protobuf"
        known = _proto_messages(sdk.data)
        _check_against_proto(topic, ours, known["." + sdk.name], known)
        checked.append(topic)
    assert checked == ["/hull", "/hull_shape", "/events", "/gps"]


def test_the_sdks_own_log_lines_are_prefixed_as_hpsctls(capfd: pytest.CaptureFixture[str]) -> None:
    """A client refused at the handshake: the SDK's "Dropping client ...: handshake failed" (its Rust server's,
    through Python's logging) is one stderr line that says it is foxglove's, not a bare line among the run's."""
    import logging

    from hpsctl.core.config import Config
    from hpsctl.log.foxglove_server import FoxgloveServer

    class Told(logging.Handler):
        """Called after hpsctl's handler, which the server adds first: its line is written when this is set."""
        def __init__(self) -> None:
            super().__init__(logging.WARNING)
            self.dropped = threading.Event()

        def emit(self, record: logging.LogRecord) -> None:
            if "Dropping client" in record.getMessage():
                self.dropped.set()

    told = Told()
    server = FoxgloveServer(ServeAddress("127.0.0.1", 0), config=Config(), calibration=None, start_ns=0)
    sdk = logging.getLogger("foxglove")
    sdk.addHandler(told)
    try:
        with socket.create_connection(("127.0.0.1", server.address.port), timeout=5) as sock:
            sock.sendall(b"GET / HTTP/1.1\r\nHost: x\r\n\r\n")  # no WebSocket upgrade: refused
            sock.recv(100)  # until the server drops it
        # Read the capture once the line is out: capfd read while the SDK's thread writes can lose bytes of it
        assert told.dropped.wait(10), "the SDK never logged the dropped client"
    finally:
        sdk.removeHandler(told)
        server.close()
    said = capfd.readouterr().err
    dropped = [line for line in said.splitlines() if "Dropping client" in line]
    assert dropped and all(line.startswith("foxglove: Dropping client 127.0.0.1:") for line in dropped), said
