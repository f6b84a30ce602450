"""The firmware's own code: its host unit tests, the M0+ build check, the fuzz target, and the
virtual board (hps::Board, the sketch's main loop, on a pseudo-terminal) driven by hpsctl and
by hand-made frames. The session lifecycle across every transport is tests/runtime/test_lifecycle.py."""

from __future__ import annotations

import csv
import re
import shutil
import subprocess
import time
from pathlib import Path

import pytest
import serial

from hpsctl.core import protocol as p
from hpsctl.log.rows import COLUMNS
from tests.simboards import NEUTRAL, LiveRun, build_virtual_board, live_run, make_firmware, virtual_board

_make = make_firmware
ODR_HZ = 104  # the virtual board's IMU rate (its HELLO's odr_code 4)


@pytest.fixture(scope="session")
def virtual_board_bin() -> Path:
    return build_virtual_board()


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


_RADIO_CONFIG = """#include "{example}"
#undef HPS_RADIO
#define HPS_RADIO {radio}
#undef HPS_LINK_KEY_HEX
#define HPS_LINK_KEY_HEX "{key}"
#undef HPS_WIFI_PASSWORD
#define HPS_WIFI_PASSWORD "{password}"
#include "{config_map}"
HPS_CHECK_CONFIG();
"""


@pytest.mark.parametrize(("radio", "key", "password", "refused"), [
    ("HPS_RADIO_NONE", "", "change-me-now", None),
    ("HPS_RADIO_WIFI_UDP", "", "pool-side-secret", "needs HPS_LINK_KEY_HEX"),
    ("HPS_RADIO_BLE", "", "change-me-now", "needs HPS_LINK_KEY_HEX"),
    ("HPS_RADIO_WIFI_UDP", "00112233445566778899aabbccddeeff", "change-me-now", "config.example.h's"),
    ("HPS_RADIO_WIFI_UDP", "00112233445566778899aabbccddeeff", "pool-side-secret", None),
    ("HPS_RADIO_BLE", "00112233445566778899aabbccddeeff", "change-me-now", None),
])
def test_a_radio_build_without_a_key_or_with_the_example_password_does_not_compile(
        radio: str, key: str, password: str, refused: str | None, tmp_path: Path) -> None:
    """The sketch's compile-time check (hps_config.h, HPS_CHECK_CONFIG), compiled here as the sketch
    compiles it after config.h; the message names config.h."""
    src = tmp_path / "config_check.cpp"
    root = Path(__file__).resolve().parents[2] / "firmware" / "hps_link"
    src.write_text(_RADIO_CONFIG.format(example=root / "config.example.h", config_map=root / "hps_config.h",
                                        radio=radio, key=key, password=password))
    r = subprocess.run(["g++", "-std=c++11", "-fsyntax-only", str(src)], capture_output=True, text=True, timeout=60)
    if refused is None:
        assert r.returncode == 0, r.stderr
    else:
        assert r.returncode != 0 and refused in r.stderr and "config.h:" in r.stderr, r.stderr


def test_the_sketch_stops_the_fins_on_a_fault_and_arms_the_watchdog_before_anything_can_block() -> None:
    """What only the sketch's glue can do, checked in its source (its link against the real core, done by
    hand, shows these handlers replacing the core's Dummy_Handler): a HardFault or NMI resets at once; setup()
    writes the trimmed neutral and attaches the servos first, then arms the watchdog, before the crypto chip,
    the IMU and the radios, which can block; it sets the brown-out level; loop() gets the 1 s watchdog last."""
    root = Path(__file__).resolve().parents[2] / "firmware" / "hps_link"
    glue = (root / "hps_arduino.h").read_text()
    for handler in ("HardFault_Handler", "NMI_Handler"):
        assert re.search(rf'extern "C" void {handler}\(void\) {{ NVIC_SystemReset\(\); }}', glue), handler
    setup = (root / "hps_link.ino").read_text().split("void setup() {", 1)[1].split("\nvoid loop()", 1)[0]
    order = ["hal.servo_write_us(0", "hal.servo_write_us(1", "hal.servos_attach()", "wdt_begin(kWdtSetupPeriod)",
             "bod33_begin()", "imu_bus.recover()", "choose_nonce(", "b.begin()", "wdt_begin(kWdtLoopPeriod)"]
    at = [setup.find(step) for step in order]
    assert all(a >= 0 for a in at) and at == sorted(at), dict(zip(order, at, strict=True))
    radio = min(i for i in (setup.find("wifi.start()"), setup.find("BLE.begin()")) if i >= 0)
    assert at[order.index("wdt_begin(kWdtSetupPeriod)")] < radio < at[-1]
    level = int(re.search(r"kBod33Level = (\d+);", glue).group(1))  # type: ignore[union-attr]
    # SAMD21 BOD33: LEVEL 39 trips at 2.78 V (low threshold), 34 mV a step
    assert 2.8 <= 2.78 + (level - 39) * 0.034 <= 3.0


def _pulse(cdeg: int, direction: int = 1) -> int:
    offset = cdeg * direction * 111
    return NEUTRAL + (offset + 500) // 1000 if offset >= 0 else NEUTRAL + (offset - 500) // 1000


def test_hpsctl_gets_hello_and_imu_from_the_firmware_and_moves_its_servos(virtual_board_bin: Path,
                                                                          tmp_path: Path) -> None:
    log = tmp_path / "run.csv"
    with virtual_board(virtual_board_bin, tmp_path, "--roll-deg", "6") as vb, \
            live_run(["--link", "serial", "--port", vb.pty, "--duration", "60"], cwd=tmp_path, log=log) as run:
        # stopped (Ctrl-C) once both fins have moved and 1.5 s of the run are on disk
        run.wait_for(lambda: all(any(us < NEUTRAL - 100 for _, f, us in vb.pulses() if f == fin) for fin in (0, 1))
                     and run.log_time_s() >= 1.5, "both fins moved")
        code, s, err = run.interrupt()
        assert code == 0 and s is not None, err
        pulses = vb.pulses()
        sent_gaps = vb.sent_gaps()
    # A sample the IMU overwrote while the virtual board's process was descheduled (a busy machine) is a
    # seq gap in what the board sent, and the host counts it lost, as on the board. Nothing may be lost on
    # the link: the host's count is at most the gaps the board sent (those before its first sample it misses).
    # The samples came at the board's rate (at least 250 in 3 s, as this test asked of a 3 s run).
    assert s["samples"] > 0.8 * ODR_HZ * s["duration_s"] and s["lost_samples"] <= sent_gaps and s["crc_errors"] == 0
    detail = COLUMNS.index("detail")  # a hello row's state holds a comma: read it as CSV
    hellos = [p.decode(bytes.fromhex(row[detail])) for row in csv.reader(log.read_text().splitlines())
              if row[1:2] == ["hello"]]
    assert hellos and all(isinstance(h, p.Hello) and h.whoami == 0x69 and h.odr_code == 4 for h in hellos)
    assert abs(s["roll_max_abs_deg"] - 6.0) < 0.2  # the scripted attitude, scaled by hpsctl
    port = [us for _, fin, us in pulses if fin == 0]
    stbd = [us for _, fin, us in pulses if fin == 1]
    assert min(port) < NEUTRAL - 100 and min(stbd) < NEUTRAL - 100  # rolled right: port down, stbd up
    # and hpsctl's CLOSE, acknowledged, left them neutral before it exited
    assert port[-1] == NEUTRAL and stbd[-1] == NEUTRAL
    assert s["fins_neutral_acknowledged"] and "fins neutral: acknowledged by the board" in err


def _send(port: serial.Serial, frame: bytes) -> None:
    port.write(p.cobs_frame(frame))
    port.flush()


def _read_hello(port: serial.Serial, challenge: int = 1, timeout_s: float = 3.0) -> p.Hello:
    rx = p.Packetizer()
    deadline = time.monotonic() + timeout_s
    _send(port, p.encode_open(challenge))
    while time.monotonic() < deadline:
        for raw in rx.feed(port.read(port.in_waiting or 1)):
            frame = p.decode(raw)
            if isinstance(frame, p.Hello) and frame.challenge == challenge:
                return frame
    raise AssertionError("no HELLO from the virtual board")


def test_fins_return_to_neutral_within_the_failsafe_time(virtual_board_bin: Path, tmp_path: Path) -> None:
    with virtual_board(virtual_board_bin, tmp_path) as vb, serial.Serial(vb.pty, 115200, timeout=0.05) as port:
        _read_hello(port)
        for counter in range(1, 40):
            _send(port, p.encode_command(counter, 1000 + counter, -1000))
            time.sleep(0.02)
        vb.wait_for_neutral_after_last_command()
        pulses = vb.pulses()
    last = vb.last_command_s()
    neutral = min(t for t, fin, us in pulses if fin == 0 and us == NEUTRAL and t > last)
    # the firmware's 300 ms, timed by its own clock; the 2 ms is its 1 ms interrupt and log granularity
    assert 0.298 <= neutral - last <= 0.302, neutral - last


def test_bad_frames_never_move_a_servo(virtual_board_bin: Path, tmp_path: Path) -> None:
    with virtual_board(virtual_board_bin, tmp_path) as vb, serial.Serial(vb.pty, 115200, timeout=0.05) as port:
        _send(port, p.encode_command(1, 2500, -2500))  # before any OPEN: no session
        _read_hello(port)
        good = p.encode_command(100, 500, -500)
        bad_crc = bytearray(p.encode_command(101, 2000, -2000))
        bad_crc[-1] ^= 0xFF
        truncated = p.encode_command(102, 2100, -2100)[:-3]
        imu17 = p.seal(p.encode_imu([p.ImuSample(k, k, 0, 0, 0, 0, 0, 0) for k in range(16)])[:-2] + bytes(14))
        for frame in (good, bytes(bad_crc), p.encode_command(100, 2200, -2200),  # stale: same counter
                      p.encode_command(99, 2300, -2300),  # stale: older
                      p.encode_command(103, 9500, -9500),  # out of range
                      imu17,  # the 244-byte frame that overflowed protocol v1's decoder
                      p.seal(p.encode_command(104, 2400, -2400)[:9])):  # short
            _send(port, frame)
            time.sleep(0.03)
        port.write(b"\x13\x37garbage\xff" + p.cobs_frame(truncated) + b"\x00\x01\x02\x03\x00")
        time.sleep(0.05)
        vb.wait_for_neutral_after_last_command()
        pulses = vb.pulses()
    moved = {us for t, fin, us in pulses if fin == 0}
    assert moved == {NEUTRAL, _pulse(500)}  # boot neutral, the good command, failsafe neutral


def test_override_is_honoured(virtual_board_bin: Path, tmp_path: Path) -> None:
    log = tmp_path / "run.csv"
    with virtual_board(virtual_board_bin, tmp_path, "--roll-deg", "6") as vb, \
            live_run(["--link", "serial", "--port", vb.pty, "--duration", "60"], cwd=tmp_path, log=log) as run:
        vb.wait_for(lambda: any(us < NEUTRAL - 100 for _, fin, us in vb.pulses() if fin == 0), "the fins moved")
        touched = len(run.lines)
        vb.override.touch()
        switched = vb.pulses()[-1][0]
        # two of hpsctl's once-a-second status lines under override: at least 1 s of it
        run.wait_for_line(" OVERRIDE", after=run.wait_for_line(" OVERRIDE", after=touched) + 1)
        during = [x for x in vb.pulses() if x[0] > switched + 0.05]
        vb.override.unlink()
        # stopped (Ctrl-C) once the board has moved the fins again, a second after the override began or later
        vb.wait_for(lambda: any(us < NEUTRAL - 100 for t, fin, us in vb.pulses() if fin == 0 and t > switched + 1.0),
                    "the fins moved again")
        code, summary, err = run.interrupt()
        after = vb.pulses()
    assert code == 0 and summary is not None, err
    states = summary["states"]
    assert states.get("override", 0) > 50  # hpsctl saw it in STATUS and stopped commanding
    assert all(us == NEUTRAL for _, _, us in during[-4:])  # the board held the fins neutral
    assert min(us for t, fin, us in after if fin == 0 and t > switched + 1.0) < NEUTRAL - 100  # resumed


def test_with_a_key_unauthenticated_commands_never_move_a_servo(virtual_board_bin: Path, tmp_path: Path) -> None:
    key = bytes(range(16))
    with virtual_board(virtual_board_bin, tmp_path, "--key", key.hex()) as vb, \
            serial.Serial(vb.pty, 115200, timeout=0.05) as port:
        hello = _read_hello(port)
        assert hello.flags & p.HelloFlag.AUTH_REQUIRED and hello.tag is not None
        assert p.verify(p.encode(hello), key, hello.session_nonce)  # the board signs its HELLO
        nonce = hello.session_nonce
        _send(port, p.encode_open(2, key=key, counter=1, nonce=nonce))
        _send(port, p.encode_command(2, 700, -700))  # no tag
        _send(port, p.encode_command(3, 800, -800, key=bytes(16), nonce=nonce))  # forged
        good = p.encode_command(5, 900, -900, key=key, nonce=nonce)
        _send(port, good)
        time.sleep(0.05)
        _send(port, good)  # replayed
        _send(port, p.encode_command(4, 1100, -1100, key=key, nonce=nonce))  # old counter
        time.sleep(0.05)
        vb.wait_for_neutral_after_last_command()
        pulses = vb.pulses()
    moved = {us for t, fin, us in pulses if fin == 0}
    assert moved == {NEUTRAL, _pulse(900)}


def test_a_malformed_key_refuses_every_command_and_says_so(virtual_board_bin: Path, tmp_path: Path) -> None:
    with virtual_board(virtual_board_bin, tmp_path, "--key", "00112233") as vb, \
            live_run(["--link", "serial", "--port", vb.pty, "--duration", "30", "--no-log",
                      "--set", "link.key_hex='00112233445566778899aabbccddeeff'"], cwd=tmp_path) as run:
        code, text = _refused_then_stopped(run)
        pulses = vb.pulses()
    assert code == 1
    last = text.strip().splitlines()[-1]
    assert "HPS_LINK_KEY_HEX is malformed" in last and "Traceback" not in text
    assert {us for _, _, us in pulses} == {NEUTRAL}  # never failed open


def _refused_then_stopped(run: LiveRun) -> tuple[int, str]:
    """Once the status line says the board's HELLOs are refused (from the run's first second on), the run stopped
    as a user would (Ctrl-C): (exit code, stderr). The one line it ends with is what the tests check."""
    run.wait_for_line("HELLOs refused")
    code, _, text = run.interrupt()
    return code, text


def test_an_unknown_imu_is_refused_clearly(virtual_board_bin: Path, tmp_path: Path) -> None:
    with virtual_board(virtual_board_bin, tmp_path, "--whoami", "0x42") as vb, \
            live_run(["--link", "serial", "--port", vb.pty, "--duration", "30", "--no-log"], cwd=tmp_path) as run:
        code, text = _refused_then_stopped(run)
    assert code == 1
    lines = [ln for ln in text.splitlines() if ln.startswith("hpsctl: error")]
    assert len(lines) == 1 and "0x42" in lines[0] and "Traceback" not in text


def test_an_lsm6ds3tr_c_is_accepted(virtual_board_bin: Path, tmp_path: Path) -> None:
    with virtual_board(virtual_board_bin, tmp_path, "--whoami", "0x6A") as vb, \
            live_run(["--link", "serial", "--port", vb.pty, "--duration", "60", "--no-log"], cwd=tmp_path) as run:
        run.wait_for_line("state=")  # a status line with hpsctl in control: then stopped (Ctrl-C)
        code, s, err = run.interrupt()
    assert code == 0 and s is not None, err
    assert s["samples"] > 0.8 * ODR_HZ * s["duration_s"]  # at the board's rate (150 in 2 s, as asked before)


def test_virtual_board_time_wraps_cleanly(virtual_board_bin: Path, tmp_path: Path) -> None:
    log = tmp_path / "wrap.csv"
    with virtual_board(virtual_board_bin, tmp_path, "--micros-start", str(2**32 - 1_500_000)) as vb, \
            live_run(["--link", "serial", "--port", vb.pty, "--duration", "60"], cwd=tmp_path, log=log) as run:
        # stopped (Ctrl-C) once 1.2 s of samples after the wrap (board time back under 2**31) are on disk
        run.wait_for(lambda: sum(r["kind"] == "imu" and int(r["board_time_us"]) < 2**31 for r in run.rows()) > 125,
                     "samples after the wrap")
        code, s, err = run.interrupt()
        sent_gaps = vb.sent_gaps()
    assert code == 0 and s is not None, err
    # as above: none lost on the link; and the samples came at the board's rate (at least 250 in 3 s, as before)
    assert s["samples"] > 0.8 * ODR_HZ * s["duration_s"] and s["lost_samples"] <= sent_gaps
    assert s["implausible_time_samples"] == 0 and s["board_sessions"] == 1  # the wrap is no reboot
    lines = log.read_text().splitlines()
    states = [line.split(",")[16] for line in lines if ",cmd," in line]
    engaged = states[next(i for i, x in enumerate(states) if x in ("deadband", "active", "saturated")):]
    # Through the wrap at 1.5 s control never let go. A sample refused after the wrap would leave the
    # estimate stale from there to the end (half the run); a busy test machine can hold the board's
    # process or the host for a few periods now and then, which shows as short stale runs only.
    longest_stale = max((len(run) for run in "".join("s" if x == "stale" else "." for x in engaged).split(".")),
                        default=0)
    assert longest_stale < 25 and engaged[-1] != "stale", (longest_stale, engaged[-5:])
    wrapped = [int(line.split(",")[2]) for line in lines if ",imu," in line and int(line.split(",")[2]) < 2**31]
    assert len(wrapped) > 100  # samples after the wrap, each accepted and logged


def test_the_failsafe_runs_while_the_firmwares_loop_is_stuck_in_a_send(virtual_board_bin: Path,
                                                                      tmp_path: Path) -> None:
    """ArduinoBLE can block inside a send when the link drops: the fins must still go neutral on time."""
    with virtual_board(virtual_board_bin, tmp_path) as vb, serial.Serial(vb.pty, 115200, timeout=0.05) as port:
        _read_hello(port)
        for counter in range(1, 20):
            _send(port, p.encode_command(counter, 2000, -2000))
            time.sleep(0.02)
        vb.control("stall 900")  # the loop's next USB write blocks for 0.9 s (from 1 s on, the watchdog resets it)
        for counter in range(20, 60):  # the host keeps sending; the stuck loop reads none of it
            _send(port, p.encode_command(counter, 2000, -2000))
            time.sleep(0.02)
        vb.wait_for_neutral_after_last_command()
        pulses = vb.pulses()
    last = vb.last_command_s()
    neutral = [t for t, fin, us in pulses if us == NEUTRAL and t > last]
    assert len(neutral) >= 2
    # 300 SysTicks, +-2 ms for the 1 ms interrupt and the log's resolution, and a millisecond for each tick a
    # busy machine kept the virtual board's interrupt thread from taking (a board takes a late one once)
    missed_ms = vb.missed_ticks_between(last, neutral[0])
    assert 0.298 <= neutral[0] - last <= 0.302 + missed_ms * 1e-3, (neutral[:2], last, missed_ms)
    stuck_until = last + 0.8  # the loop sat in the send at least this long after its last command
    assert not [t for t, fin, us in pulses if us != NEUTRAL and last < t < stuck_until]  # and nothing moved them


def test_the_firmwares_health_reaches_the_run_summary(virtual_board_bin: Path, tmp_path: Path) -> None:
    """The firmware's own HEALTH over a pty, end to end: hpsctl asks for it in OPEN, the board measures its loop
    (here one pass held 300 ms in a USB write, as a radio library can hold it), and the summary says so."""
    with virtual_board(virtual_board_bin, tmp_path) as vb, \
            live_run(["--link", "serial", "--port", vb.pty, "--duration", "60", "--no-log"], cwd=tmp_path) as run:
        vb.wait_for(lambda: len(vb.commands()) > 20, "hpsctl in control")
        held_at = vb.clock_s()
        vb.control("stall 300")
        # The board sends HEALTH once a second of its own clock (the one its servo log shows), each with the
        # longest pass since the one before: two have gone out within 2 s of the first command, and one that holds
        # the held pass within 1 s of its end (0.3 s after it began). Half a second more for hpsctl to read it,
        # and the run is stopped (Ctrl-C).
        opened = vb.commands()[0]
        vb.wait_for(lambda: vb.clock_s() > max(opened + 2.0, held_at + 0.3 + 1.0) + 0.5,
                    "two HEALTH, one after the held pass")
        code, s, err = run.interrupt()
    assert code == 0 and s is not None, err
    assert s["board_health_reports"] >= 2, s  # once a second, from the first OPEN on
    assert 300 <= s["board_pass_max_ms"] < 1000, s["board_pass_max_ms"]  # the held pass (4 ms steps); no watchdog
    assert s["board_queue_drops"] == s["board_stream_resyncs"] == s["board_tx_unsent"] == 0, s


def test_fuzzing_the_firmware_core_finds_nothing() -> None:
    r = _make("fuzz", "FUZZ_RUNS=20000")  # .ci/run runs the full 10^6 as make -C firmware fuzz
    assert r.returncode == 0, r.stdout + r.stderr
    assert "20000 inputs" in r.stdout and "ERROR" not in r.stdout + r.stderr
