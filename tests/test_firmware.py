"""The firmware's own code: its host unit tests, the M0+ build check, and the
virtual board (hps::Board, the sketch's main loop, on a pseudo-terminal) driven
by hpsctl and by hand-made frames."""

from __future__ import annotations

import fcntl
import json
import re
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
import serial

from hpsctl import protocol as p
from tests.conftest import ROOT

FIRMWARE = ROOT / "firmware"
NEUTRAL = 1500


def _make(target: str) -> subprocess.CompletedProcess[str]:
    """make in firmware/, one at a time: the test workers share firmware/build."""
    (FIRMWARE / "build").mkdir(exist_ok=True)
    with open(FIRMWARE / "build" / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        return subprocess.run(["make", "-s", "-C", str(FIRMWARE), target], capture_output=True, text=True,
                              timeout=300)


@pytest.fixture(scope="session")
def virtual_board_bin() -> Path:
    r = _make("virtual-board")
    assert r.returncode == 0, r.stdout + r.stderr
    return FIRMWARE / "build" / "virtual_board"


def test_firmware_core_host_tests_pass() -> None:
    r = _make("test")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "0 failed" in r.stdout


@pytest.mark.skipif(shutil.which("arm-none-eabi-g++") is None,
                    reason="arm-none-eabi-g++ missing: apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi "
                           "libstdc++-arm-none-eabi-newlib (.ci/run does)")
def test_core_builds_for_the_cortex_m0plus_and_fits() -> None:
    r = _make("target-check")
    assert r.returncode == 0, r.stdout + r.stderr
    sizes = re.search(r"flash (\d+) bytes of 262144, RAM (\d+) bytes of 32768", r.stdout)
    assert sizes, r.stdout
    flash, ram = int(sizes.group(1)), int(sizes.group(2))
    assert 0 < flash < 64 * 1024 and 0 < ram < 8 * 1024


class VirtualBoard:
    def __init__(self, binary: Path, tmp: Path, *args: str) -> None:
        self.servo_log = tmp / "servo.log"
        self.override = tmp / "override"
        self.proc = subprocess.Popen([str(binary), "--servo-log", str(self.servo_log), "--override-file",
                                      str(self.override), *args], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        assert self.proc.stdout is not None
        self.pty = self.proc.stdout.readline().strip()
        assert self.pty.startswith("/dev/"), self.proc.stderr.read() if self.proc.stderr else ""

    def pulses(self) -> list[tuple[float, int, int]]:
        """(board time s, fin, pulse us) for every servo write so far."""
        out = []
        for line in self.servo_log.read_text().splitlines():
            t, fin, us = line.split()
            out.append((int(t) * 1e-6, int(fin), int(us)))
        return out

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()


@contextmanager
def virtual_board(binary: Path, tmp: Path, *args: str) -> Iterator[VirtualBoard]:
    vb = VirtualBoard(binary, tmp, *args)
    try:
        yield vb
    finally:
        vb.stop()


def _hpsctl_run(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hpsctl", "run", *args], capture_output=True, text=True,
                          timeout=60, cwd=cwd)


def _pulse(cdeg: int, direction: int = 1) -> int:
    offset = cdeg * direction * 111
    return NEUTRAL + (offset + 500) // 1000 if offset >= 0 else NEUTRAL + (offset - 500) // 1000


def test_hpsctl_gets_hello_and_imu_from_the_firmware_and_moves_its_servos(virtual_board_bin: Path,
                                                                          tmp_path: Path) -> None:
    log = tmp_path / "run.csv"
    with virtual_board(virtual_board_bin, tmp_path, "--roll-deg", "6") as vb:
        r = _hpsctl_run("--link", "serial", "--port", vb.pty, "--duration", "3", "--json", "--no-dashboard",
                        "--log", str(log), cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        stopped = time.monotonic()
        time.sleep(0.6)
        pulses = vb.pulses()
    s = json.loads(r.stdout)
    assert s["samples"] > 250 and s["lost_samples"] == 0 and s["crc_errors"] == 0
    hellos = [p.decode(bytes.fromhex(line.split(",")[-1])) for line in log.read_text().splitlines()
              if ",hello," in line]
    assert hellos and all(isinstance(h, p.Hello) and h.whoami == 0x69 and h.odr_code == 4 for h in hellos)
    assert abs(s["roll_max_abs_deg"] - 6.0) < 0.2  # the scripted attitude, scaled by hpsctl
    port = [us for _, fin, us in pulses if fin == 0]
    stbd = [us for _, fin, us in pulses if fin == 1]
    assert min(port) < NEUTRAL - 100 and min(stbd) < NEUTRAL - 100  # rolled right: port down, stbd up
    assert port[-1] == NEUTRAL and stbd[-1] == NEUTRAL  # and neutral again once hpsctl stopped
    assert time.monotonic() - stopped >= 0.5


def _send(port: serial.Serial, frame: bytes) -> None:
    port.write(p.cobs_frame(frame))
    port.flush()


def _read_hello(port: serial.Serial, timeout_s: float = 3.0) -> p.Hello:
    rx = p.Packetizer()
    deadline = time.monotonic() + timeout_s
    _send(port, p.encode_open())
    while time.monotonic() < deadline:
        for raw in rx.feed(port.read(port.in_waiting or 1)):
            frame = p.decode(raw)
            if isinstance(frame, p.Hello):
                return frame
    raise AssertionError("no HELLO from the virtual board")


def test_fins_return_to_neutral_within_the_failsafe_time(virtual_board_bin: Path, tmp_path: Path) -> None:
    with virtual_board(virtual_board_bin, tmp_path) as vb, serial.Serial(vb.pty, 115200, timeout=0.05) as port:
        for seq in range(1, 40):
            _send(port, p.encode_command(seq, 1000, -1000))
            time.sleep(0.02)
        _send(port, p.encode_command(40, 1234, -1234))  # a last command we can find in the servo log
        time.sleep(0.8)
        pulses = vb.pulses()
    last = max(t for t, fin, us in pulses if fin == 0 and us == _pulse(1234))
    neutral = min(t for t, fin, us in pulses if fin == 0 and us == NEUTRAL and t > last)
    assert 0.300 <= neutral - last <= 0.320, neutral - last


def test_bad_frames_never_move_a_servo(virtual_board_bin: Path, tmp_path: Path) -> None:
    with virtual_board(virtual_board_bin, tmp_path) as vb, serial.Serial(vb.pty, 115200, timeout=0.05) as port:
        good = p.encode_command(100, 500, -500)
        bad_crc = bytearray(p.encode_command(101, 2000, -2000))
        bad_crc[-1] ^= 0xFF
        truncated = p.encode_command(102, 2100, -2100)[:-3]
        for frame in (good, bytes(bad_crc), p.encode_command(100, 2200, -2200),  # stale: same seq
                      p.encode_command(99, 2300, -2300),  # stale: older
                      p.encode_command(103, 9500, -9500),  # out of range
                      p._seal(p.encode_command(104, 2400, -2400)[:7])):  # no flags byte: short
            _send(port, frame)
            time.sleep(0.03)
        port.write(b"\x13\x37garbage\xff" + p.cobs_frame(truncated) + b"\x00\x01\x02\x03\x00")
        time.sleep(0.05)
        pulses = vb.pulses()
    moved = {us for t, fin, us in pulses if fin == 0}
    assert moved == {NEUTRAL, _pulse(500)}  # boot neutral, the good command, failsafe neutral


def test_override_is_honoured(virtual_board_bin: Path, tmp_path: Path) -> None:
    log = tmp_path / "run.csv"
    with virtual_board(virtual_board_bin, tmp_path, "--roll-deg", "6") as vb:
        proc = subprocess.Popen([sys.executable, "-m", "hpsctl", "run", "--link", "serial", "--port", vb.pty,
                                 "--duration", "5", "--json", "--no-dashboard", "--log", str(log)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
        time.sleep(2.0)
        vb.override.touch()
        switched = vb.pulses()[-1][0] if vb.pulses() else 0.0
        time.sleep(1.5)
        during = [x for x in vb.pulses() if x[0] > switched + 0.05]
        vb.override.unlink()
        out, err = proc.communicate(timeout=30)
        after = vb.pulses()
    assert proc.returncode == 0, err
    states = json.loads(out)["states"]
    assert states.get("override", 0) > 50  # hpsctl saw it in STATUS and stopped commanding
    assert all(us == NEUTRAL for _, _, us in during[-4:])  # the board held the fins neutral
    assert min(us for t, fin, us in after if fin == 0 and t > switched + 1.5) < NEUTRAL - 100  # resumed


def test_with_a_key_unauthenticated_commands_never_move_a_servo(virtual_board_bin: Path, tmp_path: Path) -> None:
    key = bytes(range(16))
    with virtual_board(virtual_board_bin, tmp_path, "--key", key.hex()) as vb, \
            serial.Serial(vb.pty, 115200, timeout=0.05) as port:
        hello = _read_hello(port)
        assert hello.flags & p.HelloFlag.AUTH_REQUIRED
        _send(port, p.encode_command(1, 700, -700))  # no tag
        _send(port, p.encode_command(2, 800, -800, key=bytes(16), counter=1, nonce=hello.session_nonce))  # forged
        good = p.encode_command(3, 900, -900, key=key, counter=5, nonce=hello.session_nonce)
        _send(port, good)
        time.sleep(0.05)
        _send(port, good)  # replayed
        _send(port, p.encode_command(4, 1100, -1100, key=key, counter=5, nonce=hello.session_nonce))  # old counter
        time.sleep(0.05)
        pulses = vb.pulses()
    moved = {us for t, fin, us in pulses if fin == 0}
    assert moved == {NEUTRAL, _pulse(900)}


def test_an_unknown_imu_is_refused_clearly(virtual_board_bin: Path, tmp_path: Path) -> None:
    with virtual_board(virtual_board_bin, tmp_path, "--whoami", "0x6A") as vb:
        r = _hpsctl_run("--link", "serial", "--port", vb.pty, "--duration", "3", "--no-log", cwd=tmp_path)
        time.sleep(0.2)
    assert r.returncode == 1
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("hpsctl: error")]
    assert len(lines) == 1 and "0x6a" in lines[0] and "Traceback" not in r.stderr


def test_virtual_board_time_wraps_cleanly(virtual_board_bin: Path, tmp_path: Path) -> None:
    with virtual_board(virtual_board_bin, tmp_path, "--micros-start", str(2**32 - 1_500_000)) as vb:
        r = _hpsctl_run("--link", "serial", "--port", vb.pty, "--duration", "3", "--json", "--no-log",
                        cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["samples"] > 250 and s["lost_samples"] == 0 and s["states"].get("stale", 0) <= 1


