"""Links against real `hpsctl simboard` processes, pseudo-terminals and sockets: one host per serial port, a
reader thread that survives the board vanishing under it at any moment, and writes the OS refuses, counted."""

from __future__ import annotations

import json
import os
import pty
import random
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO

import pytest
import serial

from hpsctl.commands.dashboard import View, status_line
from hpsctl.core import protocol as p
from hpsctl.core.errors import HpsctlError
from hpsctl.core.metrics import RunMetrics
from hpsctl.core.station import Station
from hpsctl.links.base import LinkState
from hpsctl.links.serial import SerialLink
from hpsctl.links.udp import UdpLink
from hpsctl.platform.clock import WallClock
from hpsctl.runtime.config_file import load_config
from hpsctl.runtime.loop import ControlLoop
from tests.conftest import wait_until
from tests.simboards import BoardForker, ForkedBoard, SimBoardProcess, ports_env
from tests.vectors.generate import hello

KILLS = 30


class _StatusLines:
    """A run's stderr as it comes, each line with when it came (a thread of this test reads them)."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.lines: list[tuple[float, str]] = []
        assert proc.stderr is not None
        self.thread = threading.Thread(target=self._read, args=(proc.stderr,), daemon=True)
        self.thread.start()

    def _read(self, stream: IO[str]) -> None:
        for line in stream:
            self.lines.append((time.monotonic(), line))

    def wait_for_status_after(self, t: float) -> None:
        """Until the run prints a status line (once a second) after monotonic time `t`."""
        wait_until(lambda: any(at > t and line.startswith("t=") for at, line in self.lines), timeout_s=30.0,
                   what=f"a status line: {self.text()}")

    def text(self) -> str:
        return "".join(line for _, line in self.lines)


def test_a_second_hpsctl_on_a_held_port_is_told_who_holds_it_and_the_first_is_undisturbed(tmp_path: Path) -> None:
    env = ports_env(tmp_path)
    board = SimBoardProcess(["--serial-pty"], env)
    # The first runs until the second has given up and a status line more, then is stopped as a user would
    # (Ctrl-C): a fixed duration (10 s) was a guess at how slowly a busy machine starts the second's interpreter.
    first = subprocess.Popen([sys.executable, "-m", "hpsctl", "run", "--link", "serial", "--port", board.pty,
                              "--json", "--no-dashboard", "--no-log"], cwd=tmp_path, env=env,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    err = _StatusLines(first)
    try:
        err.wait_for_status_after(0.0)  # it has the board
        second = subprocess.run([sys.executable, "-m", "hpsctl", "run", "--link", "serial", "--port", board.pty,
                                 "--duration", "1", "--no-dashboard", "--no-log"], cwd=tmp_path, env=env,
                                capture_output=True, text=True, timeout=30)
        assert first.poll() is None, err.text()  # still running when the second gave up
        err.wait_for_status_after(time.monotonic())  # and it runs on after the second's try
        first.send_signal(signal.SIGINT)
        first.wait(timeout=30)
        err.thread.join(timeout=10)
        assert first.stdout is not None
        out = first.stdout.read()
    finally:
        if first.poll() is None:
            first.kill()
        board.stop()
    assert second.returncode == 1, second.stderr
    lines = second.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in second.stderr
    assert board.pty in lines[0] and f"pid {first.pid} " in lines[0], lines[0]
    assert first.returncode == 0, err.text()
    s = json.loads(out)
    assert s["interrupted"], s  # it ran until told to stop
    assert s["board_refused"] == 0 and s["outages_s"] == [] and s["reconnects"] == 0 and s["lost_samples"] == 0
    assert s["fins_neutral_acknowledged"]


class _Run:
    """One in-process run over a SerialLink, as `hpsctl run` wires it (the loop on its own thread)."""

    def __init__(self, port: str) -> None:
        clock = WallClock()
        self.link = SerialLink(port)
        self.link.bind_clock(clock.now)
        self.station = Station(load_config(), entropy=os.urandom(16))
        self.loop = ControlLoop(station=self.station, link=self.link, clock=clock,
                                metrics=RunMetrics(self.station.period_s, 2, 45))
        self.stop = threading.Event()
        self.link.open()
        self.thread = threading.Thread(target=self.loop.run, args=(30.0, self.stop))
        self.thread.start()

    def wait(self, what: str, done: Callable[[], bool], timeout_s: float = 10.0,
             state: Callable[[], str] = lambda: "") -> None:
        deadline = time.monotonic() + timeout_s
        while not done():
            assert self.loop.error is None, repr(self.loop.error)
            assert time.monotonic() < deadline, f"never: {what} {state()}"
            time.sleep(0.005)

    def acked(self) -> int:
        return self.station.session.acked_counter

    def end(self) -> None:
        self.stop.set()
        self.thread.join(timeout=10.0)
        self.link.close()


def _kill_and_replace(run: _Run, board: ForkedBoard, spare: ForkedBoard, device: Path, samples: int) -> None:
    """Kill `board` once the run has control and `samples` more of its samples have come, put `spare` under
    `device`'s name, and wait until the run has control of the new board."""
    run.wait("the board applies a command", lambda: run.acked() > 0)
    health = run.station.health  # read, never written, here: the loop's thread counts its samples
    at = health.samples + samples
    run.wait(f"{samples} samples more", lambda: health.samples >= at)  # a random phase of reads and writes
    board.kill()
    run.wait("the link notices the board is gone", lambda: run.link.state != LinkState.UP)
    before = run.acked()
    tmp = device.with_name("next")
    os.symlink(spare.pty, tmp)
    os.replace(tmp, device)  # the board is back, under the same name
    run.wait("reconnected", lambda: run.link.reconnects == 1)
    session = run.station.session
    # Seen twice in a full suite (2026-12-24; 2026-12-25 with three workers) stuck in board session 1: the head of a
    # frame the kill cut off spoiled the new board's first answer (SerialLink keeps no bytes across a reconnect
    # now, test_serial_reconnect), and every simboard process drew boot 1's nonce (each is a new boot now,
    # test_reconnect_session). A board session counted after the new board's is still the new board (no other is
    # under the name).
    run.wait("commands applied again", lambda: session.board is not None and session.board.number >= 2
             and run.acked() > before, timeout_s=20.0,
             state=lambda: f"board session {session.board and session.board.number}, acknowledged {run.acked()} "
                           f"(before the kill {before}), reconnects {run.link.reconnects}, link {run.link.state}")


def test_the_reader_thread_survives_the_board_killed_at_random_moments(tmp_path: Path) -> None:
    """Each run: the board is killed at a random moment (seeded) while the loop sends every tick, a new board
    process appears under the same name (as udev gives a replugged board), and the run must reconnect, get
    its commands applied again and end with the board's acknowledgement. Each board is its own process, forked
    from one that imported hpsctl once, so a cycle costs well under a second."""
    forker = BoardForker(ports_env(tmp_path))
    rng = random.Random(24)
    device = tmp_path / "ttyACM0"
    board = spare = forker.spawn(tmp_path / "board-0")
    os.symlink(board.pty, device)
    dead = 0
    run: _Run | None = None
    try:
        for k in range(KILLS):
            run = _Run(str(device))
            spare = forker.spawn(tmp_path / f"board-{k + 1}")
            # the moment: anywhere in one period of the board's STATUS (200 ms: 0 to 20 of its ~10 ms samples), the
            # slowest of what goes on between them (the loop's 10 ms ticks, its reader's 50 ms reads)
            _kill_and_replace(run, board, spare, device, rng.randrange(21))
            board = spare
            reader = run.link._thread
            dead += reader is None or not reader.is_alive()
            run.end()
            assert run.link.failure is None and run.loop.error is None, (k, run.link.failure, run.loop.error)
            assert run.loop.close_result is not None and run.loop.close_result.acknowledged, k
            run = None
    finally:
        if run is not None:  # a cycle failed: its loop's thread would run on for its 30 s
            run.end()
        board.kill()
        spare.kill()  # a failed cycle's new board, which served on (one did, for an hour) when only `board` went
        forker.stop()
    assert dead == 0


class _VanishingSerial(serial.Serial):  # type: ignore[misc]
    """pyserial's own Serial, whose port is closed under one read (as a failed write on the loop's thread did
    before the reader closed it itself): its read then raises TypeError, not SerialException."""

    closed_under_read = 0

    def read(self, size: int = 1) -> bytes:
        if _VanishingSerial.closed_under_read == 0:
            _VanishingSerial.closed_under_read += 1
            self.close()
        return bytes(super().read(size))


def test_any_error_from_a_read_is_a_loss_and_a_reconnect(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    board = SimBoardProcess(["--serial-pty"], ports_env(tmp_path))
    monkeypatch.setattr(serial, "Serial", _VanishingSerial)
    link = SerialLink(board.pty)
    try:
        link.open()
        deadline = time.monotonic() + 10
        while link.reconnects < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        events = link.take_events()
    finally:
        link.close()
        board.stop()
    assert _VanishingSerial.closed_under_read == 1
    assert link.reconnects == 1 and link.failure is None
    assert any(e.kind == "lost" and "read failed" in e.text for e in events), events


def test_a_reader_thread_that_dies_ends_the_run_with_one_line(tmp_path: Path) -> None:
    board = SimBoardProcess(["--serial-pty"], ports_env(tmp_path))

    class Broken(SerialLink):
        def _serve(self) -> None:
            raise RuntimeError("a bug in the reader")

    clock = WallClock()
    link = Broken(board.pty)
    link.bind_clock(clock.now)
    station = Station(load_config())
    loop = ControlLoop(station=station, link=link, clock=clock, metrics=RunMetrics(station.period_s, 2, 45))
    try:
        link.open()
        loop.run(5.0, threading.Event())
    finally:
        link.close()
        board.stop()
    assert isinstance(loop.error, HpsctlError)
    assert "reader thread stopped" in str(loop.error) and "a bug in the reader" in str(loop.error)
    assert loop.finished.is_set()


def test_frames_the_os_would_not_take_are_link_write_errors() -> None:
    """Nobody reads the pty: its buffer fills, and pyserial's write (write_timeout=0) refuses the rest. Those
    frames are counted, and the link stays up (a full buffer is not a lost board). pyserial's own write would
    spin on EAGAIN with the loop's thread inside it: the sends run on a thread of their own here, and must end."""
    master, slave = pty.openpty()
    link = SerialLink(os.ttyname(slave))
    frame = p.encode_command(1, 0, 0)

    def flood() -> None:
        for _ in range(20_000):
            link.send(frame)
            if link.write_errors:
                return

    sender = threading.Thread(target=flood, daemon=True)
    try:
        link.open()
        sender.start()
        sender.join(timeout=20.0)
        assert not sender.is_alive(), "a send never returned"
        assert link.write_errors > 0 and link.state == LinkState.UP
    finally:
        if not sender.is_alive():  # else it holds the link's lock for good
            link.close()
        os.close(master)
        os.close(slave)


def test_datagrams_the_os_refuses_are_link_write_errors() -> None:
    """A datagram the OS will not send (larger than UDP carries: EMSGSIZE) is counted; UDP has no connection to
    lose, so the link stays up and the next frame goes."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as board:
        board.bind(("127.0.0.1", 0))
        board.settimeout(5.0)
        link = UdpLink("127.0.0.1", board.getsockname()[1])
        try:
            link.open()
            link.send(bytes([p.FrameType.OPEN]) + bytes(70_000))
            link.send(p.encode_open(1))
            got = board.recv(2048)
        finally:
            link.close()
    assert link.write_errors == 1 and got == p.encode_open(1)


def test_garbage_from_the_board_address_does_not_keep_a_udp_link_up() -> None:
    """A dead board's address keeps sending noise (another program, a loop in the network): only a valid board
    frame is the board, so the link is never up on noise (a UDP link is up at the board's first valid frame),
    and one that was up goes lost after its silence time, as with no datagrams at all."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as board:
        board.bind(("127.0.0.1", 0))
        link = UdpLink("127.0.0.1", board.getsockname()[1], silence_lost_s=0.3)
        try:
            link.open()
            assert {link.state} == {LinkState.CONNECTING}  # a socket is open: nobody has answered
            link.send(p.encode_open(1))
            host = board.recvfrom(2048)[1]
            states = set()
            deadline = time.monotonic() + 5.0
            while link.screen.dropped["crc"] < 30 and time.monotonic() < deadline:  # until the noise was screened
                board.sendto(b"\x02 noise, not a frame", host)
                states.add(link.state)
                time.sleep(0.01)
            assert states == {LinkState.CONNECTING} and link.screen.dropped["crc"] >= 30, states
            assert not link.poll()  # nor does the noise reach the loop
            board.sendto(p.encode_status(p.Status(flags=0, t_us=0, last_command=0, port_cdeg=0, starboard_cdeg=0,
                                                  crc_errors=0, commands_rejected=0, command_age_us=0)),
                         host)  # a board frame: up
            deadline = time.monotonic() + 5.0
            while link.state != LinkState.UP and time.monotonic() < deadline:
                time.sleep(0.01)
            went = [link.state]
            while went[-1] == LinkState.UP and time.monotonic() < deadline:  # noise again: lost, when silent
                board.sendto(b"\x02 noise, not a frame", host)
                time.sleep(0.01)
                went.append(link.state)
        finally:
            link.close()
    assert went[0] == LinkState.UP and went[-1] == LinkState.LOST, went


def test_the_status_line_says_why_the_hellos_are_refused() -> None:
    station = Station(load_config(overrides=["link.key_hex='000102030405060708090a0b0c0d0e0f'"]), entropy=b"x")
    forged = hello(challenge=station.session.challenge, flags=int(p.HelloFlag.AUTH_REQUIRED))
    station.receive(p.encode_hello(forged, key=bytes(16)), 0.5)  # signed with another key
    loop = ControlLoop(station=station, link=UdpLink("127.0.0.1"), clock=WallClock(),
                       metrics=RunMetrics(station.period_s, 2, 45))
    snap = loop._snapshot(1.0)
    view = View(tick=None, health=snap.health, link_name="udp", link_state="up", now_s=1.0, lateness_p99_ms=None,
                deadband_deg=2, fin_limit_deg=45, log_path=None, log_rows=0, failsafe=False, override=False,
                speed_m_s=0.5, gain_scale=1.0, speed_keys=False, hello_refusal=snap.hello_refusal,
                hello_seen=snap.hello_seen)
    line = status_line(view)
    assert "no HELLO yet" not in line and "HELLOs refused" in line and "does not verify" in line, line
