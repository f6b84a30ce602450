"""hpsctl run --mavlink: the run as a MAVLink 2 submarine, seen by pymavlink as a ground station would see it (its
own `udpin` connection string and parser, over a real UDP socket), against the real CLI in a subprocess; and
export --tlog read back by pymavlink's own .tlog reader."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from collections import defaultdict
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from hpsctl.core.config import build_config
from hpsctl.core.station import ControlState
from hpsctl.core.tuning import PARAMS, params_for, tune_from_event
from hpsctl.log.mavlink import CUSTOM_MODE, MavlinkStream, new_mav, require_mavlink, severity_of
from hpsctl.log.reader import open_rows
from hpsctl.log.rows import CmdRow, EventRow
from tests.conftest import ROOT, hpsctl_here

TIMEOUT_S = 60.0
MAV_TYPE_SUBMARINE = 12


@pytest.fixture
def ground_station(monkeypatch: pytest.MonkeyPatch) -> Iterator[Any]:
    """pymavlink listening where QGroundControl would, on a free loopback port (MAVLink 2)."""
    monkeypatch.setenv("MAVLINK20", "1")
    from pymavlink import mavutil

    mavutil.set_dialect("common")
    conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190)
    yield conn
    conn.close()


@dataclass
class Seen:
    by_type: dict[str, list[Any]] = field(default_factory=lambda: defaultdict(list))
    params: dict[str, float] = field(default_factory=dict)
    texts: list[str] = field(default_factory=list)


def _port(conn: Any) -> int:
    port: int = conn.port.getsockname()[1]
    return port


def _start(port: int, log: Path, *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "hpsctl", "run", "--no-dashboard", "--json", "--log", str(log),
                             "--mavlink", f"udpout:127.0.0.1:{port}", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT, env=dict(os.environ, COLUMNS="120"))


def _receive(conn: Any, seen: Seen, until: Any, proc: subprocess.Popen[str]) -> None:
    """Messages until `until(seen)` holds; fails if hpsctl exits or nothing comes for TIMEOUT_S."""
    deadline = time.monotonic() + TIMEOUT_S
    while not until(seen):
        assert time.monotonic() < deadline, f"timed out; seen {sorted(seen.by_type)}"
        m = conn.recv_match(blocking=True, timeout=0.2)
        if m is None:
            assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
            continue
        kind = m.get_type()
        seen.by_type[kind].append(m)
        if kind == "PARAM_VALUE":
            seen.params[m.param_id] = m.param_value
        elif kind == "STATUSTEXT":
            seen.texts.append(m.text)


def _receive_the_rest(conn: Any, seen: Seen) -> None:
    """What hpsctl sent before it exited (it has: the socket holds all of it)."""
    while (m := conn.recv_match(blocking=True, timeout=0.5)) is not None:
        seen.by_type[m.get_type()].append(m)


def _interrupt(proc: subprocess.Popen[str]) -> dict[str, Any]:
    """Ctrl-C, once the test has seen what it needs, as a user would end the run; its summary."""
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=TIMEOUT_S)
    assert proc.returncode == 0, err
    summary: dict[str, Any] = json.loads(out)
    assert summary["interrupted"], summary
    return summary


def test_a_ground_station_sees_the_submarine_reads_its_gains_and_tunes_one_within_range(
        ground_station: Any, tmp_path: Path) -> None:
    conn, log = ground_station, tmp_path / "run.csv"
    proc = _start(_port(conn), log, "--mavlink-tune", "--duration", "60")  # a bound: it is stopped (Ctrl-C) below
    seen = Seen()
    _receive(conn, seen, lambda s: s.by_type["HEARTBEAT"], proc)
    hb = seen.by_type["HEARTBEAT"][0]
    assert hb.type == MAV_TYPE_SUBMARINE and hb.get_srcSystem() == 1

    conn.mav.param_request_list_send(1, 1)
    shown = params_for(build_config())
    _receive(conn, seen, lambda s: len(s.params) == len(shown), proc)
    assert seen.params["IN_KP"] == pytest.approx(build_config().control.inner.kp, rel=1e-6)
    assert "THS_KP" not in seen.params  # only the gains of the controller in use

    conn.mav.param_set_send(1, 1, b"IN_KP", 3.2, 9)  # within 0..100: applied at the next tick
    _receive(conn, seen, lambda s: s.params["IN_KP"] == pytest.approx(3.2), proc)
    conn.mav.param_set_send(1, 1, b"IN_KI", 5000.0, 9)  # outside 0..1000: refused, the value unchanged
    conn.mav.param_set_send(1, 1, b"FIN_LIMIT", 40.0, 9)  # a limit: read-only
    _receive(conn, seen, lambda s: sum("refused" in t for t in s.texts) >= 2, proc)
    conn.write(b"\xfd\x09\x00\x00\x07\x01\x01garbage, not MAVLink" * 3)
    _receive(conn, seen, lambda s: _span_s(s.by_type["ATTITUDE"]) > 2.5, proc)  # what the attitude check needs
    summary = _interrupt(proc)
    _receive_the_rest(conn, seen)

    assert seen.params["IN_KI"] == pytest.approx(build_config().control.inner.ki, rel=1e-6)
    assert summary["mavlink_param_sets"] == 1 and summary["mavlink_param_refused"] == 2
    assert summary["mavlink_bad_messages"] >= 1
    for kind in ("SERVO_OUTPUT_RAW", "SYS_STATUS", "STATUSTEXT", "NAMED_VALUE_FLOAT"):
        assert seen.by_type[kind], kind
    _attitude_matches_the_log(seen.by_type["ATTITUDE"], log)

    _, rows = open_rows(log)
    events = [r.text for r in rows if isinstance(r, EventRow)]
    assert [tune_from_event(t) for t in events if tune_from_event(t)] == [("control.inner.kp", 3.2)]
    replayed = json.loads(hpsctl_here("replay", str(log), "--json", cwd=ROOT).stdout)
    assert replayed["max_command_diff_deg"] == 0.0


def _span_s(attitude: list[Any]) -> float:
    """The run time that ATTITUDE messages span."""
    return (attitude[-1].time_boot_ms - attitude[0].time_boot_ms) / 1e3 if attitude else 0.0


def _attitude_matches_the_log(attitude: list[Any], log: Path) -> None:
    """ATTITUDE at 20 Hz or more of the run's time, each roll the log's within 0.01 deg."""
    ms = [m.time_boot_ms for m in attitude]
    span_s = _span_s(attitude)
    assert span_s > 2.0 and (len(ms) - 1) / span_s >= 20.0
    _, rows = open_rows(log)
    logged = {int(r.t_s * 1e3): r.roll_deg for r in rows if isinstance(r, CmdRow) and r.roll_deg is not None}
    worst = max(abs(math.degrees(m.roll) - logged[m.time_boot_ms]) for m in attitude)
    assert worst < 0.01


def test_without_mavlink_tune_a_param_set_is_refused_and_nothing_changes(ground_station: Any,
                                                                           tmp_path: Path) -> None:
    conn, log = ground_station, tmp_path / "run.csv"
    proc = _start(_port(conn), log, "--duration", "60")  # a bound: it is stopped (Ctrl-C) below
    seen = Seen()
    _receive(conn, seen, lambda s: s.by_type["HEARTBEAT"], proc)
    conn.mav.param_set_send(1, 1, b"IN_KP", 3.2, 9)
    _receive(conn, seen, lambda s: any("read-only" in t for t in s.texts) and "IN_KP" in s.params, proc)
    assert seen.params["IN_KP"] == pytest.approx(build_config().control.inner.kp, rel=1e-6)
    summary = _interrupt(proc)
    assert summary["mavlink_param_sets"] == 0 and summary["mavlink_param_refused"] == 1
    _, rows = open_rows(log)
    assert not any(isinstance(r, EventRow) and tune_from_event(r.text) for r in rows)


def test_heartbeat_says_the_controller_state_in_its_modes() -> None:
    stream = MavlinkStream(new_mav(require_mavlink()), build_config())
    active = stream.heartbeat(ControlState.ACTIVE.value)
    stale = stream.heartbeat(ControlState.STALE.value)
    waiting = stream.heartbeat(ControlState.WAITING.value)
    assert active.custom_mode == CUSTOM_MODE[ControlState.ACTIVE] and active.base_mode & 128 and active.base_mode & 16
    assert not stale.base_mode & 128 and stale.system_status == 5  # MAV_STATE_CRITICAL: no fresh data
    assert not waiting.base_mode & 128 and waiting.system_status == 3  # standby


def test_a_long_event_goes_out_as_statustext_chunks_with_one_id() -> None:
    mav = new_mav(require_mavlink())
    stream = MavlinkStream(mav, build_config())
    text = "the board refused 3 host frames so far (last: stale counter) and more words to pass fifty"
    chunks = stream.statustext(text, severity_of(text))
    assert len(chunks) == 2 and {c.id for c in chunks} == {1} and [c.chunk_seq for c in chunks] == [0, 1]
    back = b"".join(c.text if isinstance(c.text, bytes) else c.text.encode() for c in chunks)
    assert back.rstrip(b"\x00").decode() == text
    assert chunks[0].severity == 4  # warning


def test_every_tunable_parameter_is_a_gain_of_a_controller_and_fits_mavlink() -> None:
    assert all(len(p.param_id) <= 16 for p in PARAMS)
    assert {p.controller for p in PARAMS if p.tunable} == {"cascade", "thesis", "px4-uuv-pd"}


def test_export_tlog_is_read_back_by_pymavlink_with_the_run_s_attitude(tmp_path: Path,
                                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    log, tlog = tmp_path / "run.csv", tmp_path / "run.tlog"
    assert hpsctl_here("run", "--fast", "--duration", "3", "--log", str(log), cwd=ROOT).returncode == 0
    done = hpsctl_here("export", str(log), "--tlog", str(tlog), cwd=ROOT)
    assert done.returncode == 0, done.stderr
    monkeypatch.setenv("MAVLINK20", "1")
    from pymavlink import mavutil

    mavutil.set_dialect("common")
    reader = mavutil.mavlink_connection(str(tlog))
    kinds: dict[str, int] = defaultdict(int)
    stamps = []
    while (m := reader.recv_match()) is not None:
        kinds[m.get_type()] += 1
        stamps.append(m._timestamp)
    assert kinds["HEARTBEAT"] >= 3 and kinds["ATTITUDE"] >= 100 and kinds["SERVO_OUTPUT_RAW"] >= 20
    assert stamps == sorted(stamps) and stamps[-1] - stamps[0] == pytest.approx(3.0, abs=0.1)


@pytest.mark.parametrize(("text", "level", "severity"), [
    ("non-finite command (delta nan): sent neutral and reset the controller", "ERROR", 3),
    ("the control loop stopped: OSError()", "ERROR", 3),
    ("data stale: fins neutral", "WARNING", 4),
    ("the board refused 3 host frames so far (last: stale counter)", "WARNING", 4),
    ("fins neutral: acknowledged by the board in 10 ms", "INFO", 5),
    ("data fresh: control on", "INFO", 6),
])
def test_an_event_s_level_is_the_same_in_foxglove_and_mavlink(text: str, level: str, severity: int) -> None:
    from hpsctl.log.topics import LOG_LEVELS, event_level

    assert event_level(text) == LOG_LEVELS[level] and severity_of(text) == severity
