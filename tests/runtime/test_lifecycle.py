"""The edges of a session, on every transport that runs here (docs/protocol.md, "Session lifecycle").

Transports: `sim` (the simulated board in-process, on the simulated clock), `serial` (an `hpsctl simboard`
on a real pseudo-terminal), `udp` (an `hpsctl simboard` on a loopback socket), and `virtual` (the
firmware's own main loop, firmware/test/virtual_board.cpp, on a pty). The boards are steered through
their control lines (reboot, reboot-same, forge-hello); hpsctl is the real CLI in a subprocess.

Each test asserts the outcome the spec promises: a reboot is a new board session with control back within
0.5 s, a restarted keyed host has control within 1 s, a wrong key ends the run with one line, forged
HELLOs change nothing, and every way a run ends leaves the fins neutral and says so.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from hpsctl.core import protocol as p
from hpsctl.core.errors import HpsctlError
from hpsctl.core.metrics import RunMetrics
from hpsctl.core.station import Station
from hpsctl.links.sim import SimLink
from hpsctl.log.rows import bad_frames_in
from hpsctl.platform.clock import SimClock
from hpsctl.runtime.config_file import load_config
from hpsctl.runtime.loop import ControlLoop
from hpsctl.sim.board import SimBoard
from hpsctl.sim.scenarios import make_scenario
from tests.conftest import ListLog
from tests.simboards import NEUTRAL, LiveRun, SimBoardProcess, VirtualBoard, build_virtual_board, ports_env

KEY = "00112233445566778899aabbccddeeff"
OTHER_KEY = "ffeeddccbbaa99887766554433221100"
ENGAGED = {"deadband", "active", "saturated"}
WIRED = ["serial", "udp", "virtual"]
RESUME_S = 0.5  # the spec: control back within 0.5 s of the new board session's HELLO
RESTART_S = 1.0  # the spec: a restarted keyed host has control within 1 s
# The stretch of control a test checks after its last event (a reboot, the forged HELLOs, the watchdog's reset):
# the second the reboot test's final stretch always was, counted from the event in the log, not from the run's start.
HELD_S = 1.0
UPPER_BOUND = ["--duration", "60"]  # a run the test ends with SIGINT: only so a broken build fails, not hangs


def _keyed_config(tmp: Path, key: str) -> Path:
    path = tmp / f"key-{key[:6]}.toml"
    path.write_text(f'[link]\nkey_hex = "{key}"\n')
    return path


class Board:
    """One board of any wired transport, and how hpsctl reaches it."""

    def __init__(self, kind: str, tmp: Path, key: str | None, binary: Path | None) -> None:
        self.kind = kind
        self.tmp = tmp
        self.virtual: VirtualBoard | None = None
        self.sim: SimBoardProcess | None = None
        config = ["--config", str(_keyed_config(tmp, key))] if key else []
        if kind == "virtual":
            assert binary is not None
            self.virtual = VirtualBoard(binary, tmp, "--roll-deg", "5", *(["--key", key] if key else []))
            self.host = ["--link", "serial", "--port", self.virtual.pty]
        elif kind == "serial":
            self.sim = SimBoardProcess(["--serial-pty", "--control-stdin", *config], ports_env(tmp))
            self.host = ["--link", "serial", "--port", self.sim.pty]
        else:
            self.sim = SimBoardProcess(["--udp-port", "0", "--control-stdin", *config], ports_env(tmp))
            self.host = ["--link", "udp", "--host", "127.0.0.1", "--udp-port", str(self.sim.udp_port)]

    def control(self, line: str) -> None:
        (self.virtual or self.sim).control(line)  # type: ignore[union-attr]

    def stop(self) -> None:
        (self.virtual or self.sim).stop()  # type: ignore[union-attr]


@pytest.fixture(scope="module")
def firmware_bin() -> Path:
    return build_virtual_board()


@contextmanager
def board(kind: str, tmp: Path, firmware: Path, key: str | None = None) -> Iterator[Board]:
    b = Board(kind, tmp, key, firmware if kind == "virtual" else None)
    try:
        yield b
    finally:
        b.stop()


class HostRun(LiveRun):
    """`hpsctl run` in a subprocess, its log read as it runs (simboards.LiveRun). Its `--duration`, if any, is only
    an upper bound: a test ends the run with SIGINT (`interrupt`) once the log shows what it asserts on."""

    def __init__(self, args: list[str], tmp: Path, log: Path) -> None:
        super().__init__(args, cwd=tmp, env=ports_env(tmp), log=log)

    def until(self, what: str, found: Callable[[list[dict[str, str]]], float | None], timeout_s: float = 30.0) -> float:
        """Until `found(rows so far)` gives a host time (of the event it looks for), which it returns."""
        seen: list[float] = []

        def done() -> bool:
            t = found(self.rows())
            if t is not None:
                seen.append(t)
            return t is not None

        self.wait_for(done, f"the log showing {what}", timeout_s)
        return seen[-1]

    def controlling(self, session: int = 1) -> float:
        """Until the log has an engaged command in the `session`-th board session: its host time."""
        return self.until(f"control in board session {session}", lambda rows: _engaged_in(rows, session))

    def held(self, since_s: float, *, what: str) -> None:
        """Until the log has control ticks HELD_S past `since_s` (what the test then checks of them)."""
        self.until(what, lambda rows: _last_tick_at(rows, since_s + HELD_S))


def _new_sessions(rows: list[dict[str, str]]) -> list[float]:
    """Host times of the HELLOs that started a board session."""
    return [float(r["host_time_s"]) for r in rows if r["kind"] == "hello" and r["state"].startswith("new board")]


def _engaged_in(rows: list[dict[str, str]], session: int) -> float | None:
    """The host time of the first engaged command of the `session`-th board session, once the log has one."""
    starts = _new_sessions(rows)
    if len(starts) < session:
        return None
    return next((float(r["host_time_s"]) for r in rows if r["kind"] == "cmd" and r["state"] in ENGAGED
                 and float(r["host_time_s"]) > starts[session - 1]), None)


def _last_tick_at(rows: list[dict[str, str]], t_s: float) -> float | None:
    """The host time of the log's last command, if it is `t_s` or later."""
    last = next((float(r["host_time_s"]) for r in reversed(rows) if r["kind"] == "cmd"), None)
    return last if last is not None and last >= t_s else None


def _rows(log: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(log.read_text().splitlines()[2:]))


def _resume_times(rows: list[dict[str, str]]) -> list[float]:
    """For every new board session after the first: seconds from its HELLO to the first engaged command."""
    starts = [float(r["host_time_s"]) for r in rows if r["kind"] == "hello" and r["state"].startswith("new board")]
    out = []
    for t in starts[1:]:
        first = next(float(r["host_time_s"]) for r in rows if r["kind"] == "cmd" and r["state"] in ENGAGED
                     and float(r["host_time_s"]) > t)
        out.append(first - t)
    return out


def _acknowledged(rows: list[dict[str, str]]) -> float | None:
    """The host time of the first STATUS in which the board says it applied one of this run's engaged commands
    (its last_command: a counter's low 16 bits), once the log has one."""
    sent: dict[int, float] = {}
    for r in rows:
        t = float(r["host_time_s"])
        if r["kind"] == "cmd" and r["state"] in ENGAGED:
            sent.setdefault(int(r["seq"]) & 0xFFFF, t)
        elif r["kind"] == "status":
            status = p.decode(bytes.fromhex(r["detail"]))
            assert isinstance(status, p.Status)
            if sent.get(status.last_command, math.inf) <= t:
                return t
    return None


def _deflected(vb: VirtualBoard) -> None:
    """Until the virtual board has driven a fin off neutral."""
    vb.wait_for(lambda: any(us != NEUTRAL for _, _, us in vb.pulses()), "a deflected fin")


def _assert_clean(code: int, summary: dict[str, Any] | None, text: str) -> dict[str, Any]:
    assert code == 0 and summary is not None, text
    assert "Traceback" not in text and "non-finite" not in text
    assert summary["fins_neutral_acknowledged"] and "fins neutral: acknowledged by the board" in text
    return summary


# -- wired transports -------------------------------------------------------------------------

@pytest.mark.parametrize("kind", WIRED)
def test_a_reboot_new_nonce_or_same_is_a_new_board_session(kind: str, tmp_path: Path, firmware_bin: Path) -> None:
    log = tmp_path / "reboot.csv"
    with board(kind, tmp_path, firmware_bin) as b:
        run = HostRun([*b.host, *UPPER_BOUND], tmp_path, log)
        # A second of control before each reboot, as when the test waited for status lines: the old boot's clock
        # has run on by then, so a host that carried its map of that clock into the new board session is late
        # to resume (with the first reboot at once, it was not always).
        run.held(run.controlling(), what="a second of control")
        b.control("reboot")
        run.held(run.controlling(session=2), what="a further second of control")
        b.control("reboot-same")
        back = run.controlling(session=3)
        run.held(back, what="a second of control after the second reboot")
        code, summary, text = run.interrupt()
    s = _assert_clean(code, summary, text)
    assert s["interrupted"] and s["board_sessions"] == 3, text
    rows = _rows(log)
    resumed = _resume_times(rows)
    assert len(resumed) == 2 and max(resumed) <= RESUME_S, resumed
    # After each reboot the estimate started afresh and control came back: the stretch after it is held
    # (a busy machine may delay a datagram past the stale time now and then: a few stale ticks at most).
    late = [r["state"] for r in rows if r["kind"] == "cmd" and float(r["host_time_s"]) >= back]
    assert late and set(late) <= ENGAGED | {"stale"} and late.count("stale") <= 0.05 * len(late)
    reasons = [r["detail"] for r in rows if r["kind"] == "event" and r["detail"].startswith("board session")]
    assert len(reasons) == 3 and "reset cause watchdog," in reasons[1]  # HELLO's reset cause, in words


@pytest.mark.parametrize("kind", WIRED)
def test_a_restarted_keyed_host_has_control_at_once(kind: str, tmp_path: Path, firmware_bin: Path) -> None:
    config = str(_keyed_config(tmp_path, KEY))
    with board(kind, tmp_path, firmware_bin, key=KEY) as b:
        results = []
        for k in range(2):
            log = tmp_path / f"run{k}.csv"
            run = HostRun([*b.host, "--config", config, *UPPER_BOUND], tmp_path, log)
            run.until("a STATUS acknowledging an engaged command", _acknowledged)
            results.append((run.interrupt(), log))
    for (code, summary, text), log in results:
        s = _assert_clean(code, summary, text)
        assert s["board_refused"] == 0, text  # the second run's counter continued above the first's
        rows = _rows(log)
        first = next(float(r["host_time_s"]) for r in rows if r["kind"] == "cmd" and r["state"] in ENGAGED)
        assert first <= RESTART_S, (first, text)


@pytest.mark.parametrize("kind", WIRED)
def test_a_wrong_key_ends_the_run_with_one_line(kind: str, tmp_path: Path, firmware_bin: Path) -> None:
    with board(kind, tmp_path, firmware_bin, key=KEY) as b:
        run = HostRun([*b.host, "--config", str(_keyed_config(tmp_path, OTHER_KEY)), "--duration", "10"], tmp_path,
                      tmp_path / "wrong.csv")
        code, summary, text = run.finish()
        pulses = b.virtual.pulses() if b.virtual else []
    assert code == 1 and "Traceback" not in text
    errors = [ln for ln in text.splitlines() if ln.startswith("hpsctl: error")]
    assert len(errors) == 1 and "does not verify with [link] key_hex" in errors[0], text
    # --json: one object however the run ends (issue 24: a refused run printed none), with the counters so far
    assert summary is not None and summary["exit_code"] == 1 and summary["error"] in errors[0], summary
    assert summary["samples"] == 0 and summary["unauthenticated_frames"] + summary["bad_hellos"] > 0
    assert {us for _, _, us in pulses} <= {NEUTRAL}  # the fins never moved


@pytest.mark.parametrize("keyed", [False, True], ids=["no-key", "key"])
@pytest.mark.parametrize("kind", WIRED)
def test_forged_board_hellos_change_nothing(kind: str, keyed: bool, tmp_path: Path, firmware_bin: Path) -> None:
    log = tmp_path / "forged.csv"
    key = KEY if keyed else None
    extra = ["--config", str(_keyed_config(tmp_path, KEY))] if keyed else []
    with board(kind, tmp_path, firmware_bin, key=key) as b:
        run = HostRun([*b.host, *extra, *UPPER_BOUND], tmp_path, log)
        run.controlling()
        engaged_at = time.monotonic()
        b.control("forge-hello 0x0BADF00D 0x69")  # another "boot", in the board's own name
        b.control("forge-hello 0x0BADF00E 0x00")  # an IMU that would refuse the run
        b.control("forge-hello 0x0BADF00F 0x69")
        forged_in = time.monotonic() - engaged_at
        # Control is checked for a second after the log shows the host has taken all three (keyed, the row that
        # counts them comes up to a second after them, so the stretch after the HELLOs is longer still).
        run.held(run.until("the three forged HELLOs", lambda rows: _forged_seen(rows, keyed=keyed)),
                 what="a second of control after the forged HELLOs")
        code, summary, text = run.interrupt()
    s = _assert_clean(code, summary, text)
    assert s["interrupted"] and s["board_sessions"] == 1 and s["board_refused"] == 0, text
    rows = _rows(log)
    first = next(float(r["host_time_s"]) for r in rows if r["kind"] == "cmd" and r["state"] in ENGAGED)
    after = [r["state"] for r in rows if r["kind"] == "cmd" and float(r["host_time_s"]) > first + 0.2]
    # Control never let go: no re-handshake ("waiting"). A busy test machine can delay a board process's
    # datagrams past the 50 ms stale time now and then, so a few stale ticks are allowed, not more.
    assert after and set(after) <= ENGAGED | {"stale"}, set(after)
    assert after.count("stale") <= 0.05 * len(after), after.count("stale")
    if keyed:  # refused on the link's thread by their tags, counted apart, and logged as one row a second
        assert s["forged_frames"] == 3 and s["frames_per_s"] < 200, s
        assert any(r["kind"] == "event" and r["detail"].startswith("bad frame: forged") for r in rows)
    else:  # unkeyed, nothing can tell them from a reboot's: each was seen (probed), and only noted
        noted = [r["detail"] for r in rows if _noted_forgery(r)]
        assert len(noted) == 3, (noted, forged_in)


def _noted_forgery(row: dict[str, str]) -> bool:
    return row["kind"] == "event" and "0x0badf00" in row["detail"].lower()


def _forged_seen(rows: list[dict[str, str]], *, keyed: bool) -> float | None:
    """The host time of the log row by which the host has taken all three forged HELLOs: keyed, the rows counting
    the forged frames the link refused add up to 3; unkeyed, the third HELLO noted."""
    seen = 0
    for r in rows:
        if keyed and r["kind"] == "event" and r["detail"].startswith("bad frame: forged"):
            seen += bad_frames_in(r["detail"])
        elif not keyed:
            seen += _noted_forgery(r)
        if seen >= 3:
            return float(r["host_time_s"])
    return None


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP], ids=["ctrl-c", "kill", "hangup"])
@pytest.mark.parametrize("kind", WIRED)
def test_every_signal_ends_the_run_with_the_fins_neutral(kind: str, sig: signal.Signals, tmp_path: Path,
                                                         firmware_bin: Path) -> None:
    with board(kind, tmp_path, firmware_bin) as b:
        run = HostRun([*b.host], tmp_path, tmp_path / "signal.csv")
        run.controlling()
        if b.virtual:  # what it asserts of the pulses below: a fin moved before the signal
            _deflected(b.virtual)
        run.proc.send_signal(sig)
        code, summary, text = run.finish()
        pulses = b.virtual.pulses() if b.virtual else []
    s = _assert_clean(code, summary, text)
    assert s["interrupted"]
    if pulses:  # the firmware's own servo output: moved during the run, neutral at its end
        assert any(us != NEUTRAL for _, _, us in pulses)
        assert [us for _, fin, us in pulses if fin == 0][-1] == NEUTRAL
        assert [us for _, fin, us in pulses if fin == 1][-1] == NEUTRAL


def test_kill_9_of_the_host_leaves_the_firmware_to_centre_the_fins(tmp_path: Path, firmware_bin: Path) -> None:
    with board("virtual", tmp_path, firmware_bin) as b:
        vb = b.virtual
        assert vb is not None
        run = HostRun([*b.host], tmp_path, tmp_path / "kill9.csv")
        run.controlling()
        _deflected(vb)
        run.proc.kill()
        run.proc.wait(timeout=10)
        vb.wait_for_neutral_after_last_command()
        last = vb.last_command_s()
        neutral = [t for t, fin, us in vb.pulses() if us == NEUTRAL and t > last]
        missed_ms = vb.missed_ticks_between(last, neutral[0])
    assert len(neutral) >= 2
    # measured on the board's clock: its 300 ms (300 SysTicks), +2 ms for the 1 ms interrupt and the log's
    # resolution, and a millisecond for each tick a busy machine kept the virtual board from taking
    assert 0.298 <= neutral[0] - last <= 0.302 + missed_ms * 1e-3, (neutral[0] - last, missed_ms)


def test_a_radio_stuck_for_2_s_centres_the_fins_then_the_watchdog_resets_and_the_host_has_control_again(
        tmp_path: Path, firmware_bin: Path) -> None:
    """The loop held 2 s inside a send (ArduinoBLE's sendAclPkt, SpiDrv::waitForSlaveReady): the SysTick
    failsafe centres the fins 300 ms after the last command, the 1 s watchdog resets the board (the virtual
    board plays the SAMD21's WDT), and the host adopts the new board session and controls again."""
    log = tmp_path / "stuck.csv"
    with board("virtual", tmp_path, firmware_bin) as b:
        vb = b.virtual
        assert vb is not None
        run = HostRun([*b.host, *UPPER_BOUND], tmp_path, log)
        run.held(run.controlling(), what="a second of control")  # the old boot's clock runs on: the reboot test
        _deflected(vb)
        vb.control("stall 2000")
        vb.wait_for_neutral_after_last_command()
        last = vb.last_command_s()
        neutral = [t for t, fin, us in vb.pulses() if us == NEUTRAL and t > last]
        missed_ms = vb.missed_ticks_between(last, neutral[0])
        # control again: valid commands counted by the new boot, more than a second after the stall began
        vb.wait_for(lambda: any(t > last + 1.0 for t in vb.commands()[-1:]) and len(vb.commands()) > 2,
                    "commands applied after the watchdog reset")
        back = run.controlling(session=2)
        run.held(back, what="a second of control after the watchdog reset")
        code, summary, text = run.interrupt()
    s = _assert_clean(code, summary, text)
    assert s["interrupted"]
    assert 0.298 <= neutral[0] - last <= 0.302 + missed_ms * 1e-3, (neutral[0] - last, missed_ms)
    assert s["board_sessions"] == 2, text
    rows = _rows(log)
    reasons = [r["detail"] for r in rows if r["kind"] == "event" and r["detail"].startswith("board session")]
    assert len(reasons) == 2 and "reset cause watchdog" in reasons[1], reasons
    resumed = _resume_times(rows)
    assert len(resumed) == 1 and resumed[0] <= RESUME_S, resumed
    late = [r["state"] for r in rows if r["kind"] == "cmd" and float(r["host_time_s"]) >= back]
    assert late and set(late) <= ENGAGED | {"stale"}


def _wait_until_caught(pid: int, signum: int, timeout_s: float = 30.0) -> None:
    """Until process `pid` catches `signum` (Linux: the SigCgt mask in /proc/PID/status)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        status = Path(f"/proc/{pid}/status").read_text()
        caught = int(next(ln.split()[1] for ln in status.splitlines() if ln.startswith("SigCgt:")), 16)
        if caught >> (signum - 1) & 1:
            return
        time.sleep(0.0005)
    raise AssertionError(f"process {pid} never caught signal {signum}")


def test_a_ctrl_c_in_the_first_moments_has_no_traceback_and_moves_nothing(tmp_path: Path,
                                                                         firmware_bin: Path) -> None:
    with board("virtual", tmp_path, firmware_bin) as b:
        vb = b.virtual
        assert vb is not None
        proc = subprocess.Popen([sys.executable, "-m", "hpsctl", "run", *b.host, "--no-log", "--no-dashboard"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
        # Not waiting for readiness is what this test is about, but the signal has to come after the
        # interpreter's own start-up (a SIGINT inside site.py is Python's, before any hpsctl code runs): the
        # moment hpsctl's first handler is installed, its SIGHUP is caught, while the CLI is still importing.
        _wait_until_caught(proc.pid, signal.SIGHUP)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
        pulses = vb.pulses()
    assert "Traceback" not in err, err
    assert proc.returncode in (0, 130), err
    assert {us for _, _, us in pulses} == {NEUTRAL}


# -- the simulated board, in-process, on the simulated clock ------------------------------------

def _sim(overrides: tuple[str, ...] = (), seed: int = 0) -> tuple[SimBoard, SimLink, SimClock]:
    cfg = load_config(overrides=list(overrides))
    b = SimBoard(cfg, make_scenario("prop-torque", cfg), seed)
    clock = SimClock()
    link = SimLink(b, clock)
    link.open()
    return b, link, clock


def _loop(link: SimLink, clock: SimClock, overrides: tuple[str, ...] = ()) -> tuple[ControlLoop, ListLog]:
    station = Station(load_config(overrides=list(overrides)), entropy=os.urandom(8))
    log = ListLog()
    return ControlLoop(station=station, link=link, clock=clock, metrics=RunMetrics(0.01, 2, 45), log=log,
                       truth=link), log


@pytest.mark.parametrize("same_nonce", [False, True], ids=["new-nonce", "same-nonce"])
def test_sim_reboot_is_a_new_board_session_with_control_back_in_half_a_second(same_nonce: bool) -> None:
    b, link, clock = _sim()
    loop, log = _loop(link, clock)
    rebooted: list[float] = []

    def reboot_at(t: float) -> None:
        if t >= 5.0 and not rebooted:
            rebooted.append(t)
            b.reboot(same_nonce=same_nonce)

    clock.on_advance(reboot_at)
    loop.run(10.0, threading.Event())
    assert loop.error is None and b.boots == 2
    station = loop.station
    assert station.session.sessions == 2 and station.health.board_sessions == 2
    hellos = [r.host_time_s for r in log.rows if r.kind == "hello" and str(r.state).startswith("new board")]
    assert len(hellos) == 2 and hellos[1] >= rebooted[0]
    back = next(r.t_s for r in log.commands() if r.state in ENGAGED and r.t_s > hellos[1])
    assert back - hellos[1] <= RESUME_S
    ports = [r.port_deg for r in log.commands()]
    assert all(math.isfinite(x) for x in ports)
    assert loop.close_result is not None and loop.close_result.acknowledged
    causes = [str(r.detail) for r in log.rows if r.kind == "event" and str(r.detail).startswith("board session")]
    assert "reset cause power-on," in causes[0] and "reset cause watchdog," in causes[1], causes  # not an enum repr


@pytest.mark.parametrize("transport", [p.Transport.UDP, p.Transport.USB], ids=["udp", "usb"])
def test_a_reboot_counts_no_sample_the_board_never_sent_as_lost(transport: p.Transport) -> None:
    """Issue 24: after a UDP reboot lost_samples counted 5 of the 6 sample periods the board spent restarting
    and waiting for an OPEN; the new boot numbers its samples afresh and sends none of those."""
    cfg = load_config()
    b = SimBoard(cfg, make_scenario("prop-torque", cfg), 0, transport=transport)
    clock = SimClock()
    link = SimLink(b, clock)
    link.open()
    loop, _ = _loop(link, clock)
    rebooted: list[float] = []

    def reboot_at(t: float) -> None:
        if t >= 5.0 and not rebooted:
            rebooted.append(t)
            b.reboot()

    clock.on_advance(reboot_at)
    loop.run(10.0, threading.Event())
    health = loop.station.health
    assert loop.error is None and health.board_sessions == 2
    assert health.samples > 900 and health.lost_samples == 0 and health.sequence.duplicates == 0


def test_reset_causes_in_words() -> None:
    assert p.reset_cause_text(0x21) == "power-on and watchdog"
    assert p.reset_cause_text(0) == "none given"
    assert p.reset_cause_text(0x88) == "unknown bits 0x88"


def test_sim_host_restart_with_a_key_continues_the_counter() -> None:
    key = (f"link.key_hex='{KEY}'",)
    b, link, clock = _sim(key)
    first, _ = _loop(link, clock, key)
    first.run(2.0, threading.Event())
    second, log = _loop(link, clock, key)
    start = clock.now()
    second.run(2.0, threading.Event())
    assert first.error is None and second.error is None
    assert second.station.session.board_refused == 0
    engaged = next(r.host_time_s for r in log.rows if r.kind == "cmd" and r.state in ENGAGED)
    assert engaged - start <= RESTART_S
    assert b.core.rejected == 0 and second.close_result is not None and second.close_result.acknowledged


def test_sim_wrong_key_and_missing_key_are_refused_before_any_command() -> None:
    """Counted, not believed at once (a forged HELLO could say the same): the run ends 5 s on, naming it."""
    b, link, clock = _sim((f"link.key_hex='{KEY}'",))
    wrong, _ = _loop(link, clock, (f"link.key_hex='{OTHER_KEY}'",))
    wrong.run(8.0, threading.Event())
    assert isinstance(wrong.error, HpsctlError) and "does not verify" in str(wrong.error)
    assert clock.now() < 6.0  # it ended when the 5 s were up, not at the duration's end
    missing, _ = _loop(link, clock)
    missing.run(8.0, threading.Event())
    assert isinstance(missing.error, HpsctlError) and "requires a link key" in str(missing.error)
    assert b.core.applied_counter == 0  # no command ever reached the fins


@pytest.mark.parametrize("keyed", [False, True], ids=["no-key", "key"])
def test_sim_forged_hellos_change_nothing(keyed: bool) -> None:
    overrides = (f"link.key_hex='{KEY}'",) if keyed else ()
    b, link, clock = _sim(overrides)
    loop, log = _loop(link, clock, overrides)
    forged = [False]

    def forge(t: float) -> None:
        if t >= 3.0 and not forged[0]:
            forged[0] = True
            for nonce, whoami in ((0x0BADF00D, 0x69), (0x0BADF00E, 0x00), (0x0BADF00F, 0x69)):
                h = b.hello()
                fake = dataclasses.replace(h, session_nonce=nonce, whoami=whoami, challenge=0, tag=None,
                                           flags=int(p.HelloFlag.OVERRIDE_INPUT))
                b.inject(p.encode_hello(fake))

    clock.on_advance(forge)
    loop.run(6.0, threading.Event())
    assert loop.error is None and loop.station.session.sessions == 1
    after = {r.state for r in log.rows if r.kind == "cmd" and r.host_time_s > 3.0}
    assert after <= ENGAGED
    if keyed:
        assert loop.station.health.unauthenticated == 3


def test_a_second_host_is_told_the_board_is_busy_and_the_first_keeps_control(tmp_path: Path,
                                                                            firmware_bin: Path) -> None:
    with board("udp", tmp_path, firmware_bin) as b:
        # The first runs until the second has given up: a fixed duration let a busy machine, whose second
        # interpreter took 7 s to start, end the first before the second had heard it was busy.
        first = HostRun([*b.host], tmp_path, tmp_path / "first.csv")
        first.controlling()
        second = HostRun([*b.host, "--duration", "20"], tmp_path, tmp_path / "second.csv")
        code2, _, text2 = second.finish()
        first.proc.send_signal(signal.SIGINT)
        code1, summary1, text1 = first.finish()
    assert code2 == 1 and "another host holds the board's session" in text2.strip().splitlines()[-1], text2
    s = _assert_clean(code1, summary1, text1)
    assert s["interrupted"]  # it ran until told to stop: it never lost the session to the second
    # The board counts every host's refused frames: the first host sees the second one's OPENs refused.
    assert s["board_sessions"] == 1 and s["board_refused"] > 0
    late = [r["state"] for r in _rows(tmp_path / "first.csv") if r["kind"] == "cmd" and float(r["host_time_s"]) > 2]
    assert late and set(late) <= ENGAGED | {"stale"} and late.count("stale") <= 0.05 * len(late)  # never lost them


class _DescheduledOnce(SimClock):
    """A busy machine: one sleep, from `late_at_s` on, returns `late_s` late."""

    def __init__(self, *, late_at_s: float, late_s: float) -> None:
        super().__init__()
        self.late_at_s: float | None = late_at_s
        self.late_s = late_s

    def sleep_until(self, t: float) -> None:
        if self.late_at_s is not None and t >= self.late_at_s:
            t, self.late_at_s = t + self.late_s, None
        super().sleep_until(t)


def test_the_closes_repeated_while_the_ack_travels_are_not_counted_as_refused() -> None:
    # The loop sends CLOSE every tick until the board's STATUS acknowledges it (a lost CLOSE must not leave
    # the fins deflected). On a 30 ms round trip the board gets three, ends its session on the first and
    # refuses the other two (no session); a host descheduled just then reads all three answers at once.
    # The user was told "refused by the board: 2" for a clean stop (seen in CI).
    cfg = load_config()
    b = SimBoard(cfg, make_scenario("calm", cfg), 0)
    clock = _DescheduledOnce(late_at_s=2.015, late_s=0.03)
    link = SimLink(b, clock, latency_s=0.015)
    link.open()
    loop, _ = _loop(link, clock)
    loop.run(2.0, threading.Event())
    assert loop.error is None and loop.close_result is not None and loop.close_result.acknowledged
    assert b.core.rejected == 2 and b.core.refusal == p.Refusal.NO_SESSION  # the situation, as the board saw it
    assert loop.station.session.board_refused == 0
