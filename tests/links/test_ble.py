"""The BLE link on a real Bluetooth LE stack: hpsctl's BleLink through bleak's own front end, against the
board as a Bumble peripheral with the firmware's GATT table and rules (tests/ble_stack.py). Everything
from bleak's BleakScanner and BleakClient inward is the production code: the link's asyncio thread, its
bridging to the loop, reconnection, the station, the loop and the CLI's error paths.
"""

from __future__ import annotations

import asyncio
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import pytest

from hpsctl.core import protocol as p
from hpsctl.core.errors import HpsctlError
from hpsctl.core.metrics import RunMetrics
from hpsctl.core.station import Station
from hpsctl.links import ble
from hpsctl.platform.clock import WallClock
from hpsctl.runtime.config_file import load_config
from hpsctl.runtime.connect import check_packet_size
from hpsctl.runtime.loop import ControlLoop
from tests.ble_stack import Radio
from tests.conftest import ListLog, hpsctl

KEY = ("link.key_hex='000102030405060708090a0b0c0d0e0f'",)
OTHER_KEY = ("link.key_hex='0f0e0d0c0b0a09080706050403020100'",)


def wait_for(what: str, done: Callable[[], bool], timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not done():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.005)


@contextmanager
def linked(radio: Radio, *, retry_s: float = 1.0) -> Iterator[ble.BleLink]:
    link = ble.BleLink(backends=radio.backends, retry_s=retry_s)
    link.bind_clock(time.perf_counter)
    link.open()
    try:
        yield link
    finally:
        link.close()


class Run:
    """The control loop on its own thread over a link, as `hpsctl run` has it, recording what it received."""

    def __init__(self, link: ble.BleLink, overrides: tuple[str, ...] = ()) -> None:
        clock = WallClock()
        link.bind_clock(clock.now)
        self.station = Station(load_config(overrides=list(overrides)))
        self.log = ListLog()
        self.loop = ControlLoop(station=self.station, link=link, clock=clock,
                                metrics=RunMetrics(self.station.period_s, 2, 45), log=self.log)
        self.stop = threading.Event()
        self.frames: list[bytes] = []
        poll = link.poll

        def recording_poll() -> list[tuple[float, bytes]]:
            got = poll()
            self.frames.extend(f for _, f in got)
            return got

        link.poll = recording_poll  # type: ignore[method-assign]

    def start(self, duration_s: float = 60.0) -> threading.Thread:
        th = threading.Thread(target=self.loop.run, args=(duration_s, self.stop))
        th.start()
        return th

    def until(self, what: str, done: Callable[[], bool], timeout_s: float = 30.0) -> None:
        """Run the loop until `done()`, then stop it as Ctrl-C would (it CLOSEs the session)."""
        th = self.start()
        try:
            wait_for(what, done, timeout_s)
        finally:
            self.stop.set()
            th.join(timeout=30)
        assert self.loop.error is None, self.loop.error

    def commands(self) -> list[tuple[float, float]]:
        """(host time, port fin command) of every tick."""
        return [(r.t_s, r.port_deg) for r in self.log.commands()]

    def events(self) -> list[str]:
        return [r.text for r in self.log.events()]


def closed_neutral(radio: Radio, run: Run) -> None:
    """The stop CLOSEd the session: the board ended it with the fins neutral. (The acknowledgement may come
    after the loop's 300 ms wait on a starved test machine; the board's side is what matters.)"""
    assert run.loop.close_result is not None and run.loop.close_result.sent
    wait_for("the board to take the CLOSE", lambda: not radio.board.core.session, timeout_s=5.0)
    assert radio.board.core.port_cdeg == 0 and radio.board.core.starboard_cdeg == 0


def imu_frames(frames: list[bytes]) -> list[p.ImuFrame]:
    return [f for f in map(p.decode, (x for x in frames if x[0] == p.FrameType.IMU)) if isinstance(f, p.ImuFrame)]


def test_a_dropped_link_leaves_the_fins_neutral_and_control_comes_back_on_reconnect() -> None:
    radio = Radio(mtu=247)
    with linked(radio, retry_s=0.2) as link:
        run = Run(link)
        th = run.start()
        try:
            wait_for("the loop taking up the propeller torque",
                     lambda: any(abs(port) > 1.0 for _, port in run.commands()))
            wait_for("the board's fins deflected", lambda: radio.board.core.port_cdeg != 0)
            radio.call(lambda: radio.drop_connection(out_of_range_s=0.6))
            dropped = time.monotonic()
            # the board's side: the session ends with the link, and its failsafe centres the fins
            wait_for("the board's fins neutral", lambda: radio.board.core.port_cdeg == 0, timeout_s=2.0)
            assert not radio.board.core.session
            wait_for("a reconnect", lambda: radio.connection is not None)
            assert time.monotonic() - dropped >= 0.6
            back = time.monotonic()
            wait_for("the fins deflected again", lambda: radio.board.core.port_cdeg != 0, timeout_s=5.0)
            assert time.monotonic() - back < 1.0
        finally:
            run.stop.set()
            th.join(timeout=30)
        closed_neutral(radio, run)
    h = run.station.health
    assert run.loop.error is None
    assert h.reconnects == 1 and len(h.outages_s) == 1 and 0.6 <= h.outages_s[0] < 2.0
    assert radio.truncated == [] and radio.oversize_writes == 0 and link.write_errors == 0
    assert max(radio.sizes) == p.IMU_FIRST_BYTES + p.IMU_NEXT_BYTES  # two samples a notification at 104 Hz
    events = run.events()
    assert any("link lost" in e for e in events) and any("reconnected" in e for e in events)


def test_a_keyed_board_at_mtu_247_opens_its_session_and_applies_the_commands() -> None:
    radio = Radio(mtu=247, overrides=KEY)
    with linked(radio) as link:
        assert link.max_frame_bytes == 244 and "MTU 247" in link.description  # read again after the exchange
        check_packet_size(link, load_config(overrides=list(KEY)))
        run = Run(link, KEY)
        run.until("200 commands applied", lambda: radio.board.core.applied_counter >= 200)
        closed_neutral(radio, run)
    assert run.station.health.samples > 150  # the authenticated OPEN reached the board
    assert max(radio.sizes) == p.IMU_FIRST_BYTES + p.IMU_NEXT_BYTES + p.AUTH_TAG_BYTES  # signed, still batched
    # none refused, but for the CLOSEs repeated while the first one's acknowledgement travelled
    assert run.station.session.board_refused == 0 and link.write_errors == 0


def test_at_the_default_mtu_every_frame_fits_twenty_bytes_and_the_commands_are_applied() -> None:
    radio = Radio(mtu=23)
    with linked(radio) as link:
        assert link.max_frame_bytes == 20 and "MTU 23" in link.description
        run = Run(link)
        # until what is checked below has come: a HEALTH (once a second), over 100 IMU frames, commands applied
        run.until("a HEALTH, 100 samples and 100 commands applied",
                  lambda: p.HEALTH_BYTES in radio.sizes and run.station.health.samples > 100
                  and radio.board.core.applied_counter >= 100)
        closed_neutral(radio, run)
    # IMU and STATUS frames are 20 bytes, HEALTH 18: all fit the default notification
    assert set(radio.sizes) <= {20, p.HEALTH_BYTES} and p.HEALTH_BYTES in radio.sizes and radio.truncated == []
    imu = imu_frames(run.frames)
    assert len(imu) > 100 and {len(f.samples) for f in imu} == {1}
    assert run.station.session.board_refused == 0
    assert link.write_errors == 0 and radio.oversize_writes == 0


def test_a_keyed_link_that_stays_at_the_default_mtu_is_refused_with_one_line_and_sends_nothing_too_long() -> None:
    radio = Radio(mtu=23, overrides=KEY)
    with linked(radio) as link:
        with pytest.raises(HpsctlError) as e:
            check_packet_size(link, load_config(overrides=list(KEY)))
        assert "MTU 23" in str(e.value) and "need 28 (MTU 31)" in str(e.value) and "\n" not in str(e.value)
        check_packet_size(link, load_config())  # without a key, 20 bytes carry every frame
        # had it run: a signed OPEN is 28 bytes, more than one write carries; it is counted, never sent
        station = Station(load_config(overrides=list(KEY)))
        link.send(p.encode_open(1, 20, key=station.session.key, counter=1, nonce=radio.board.session_nonce))
        wait_for("the write refused", lambda: link.write_errors == 1, timeout_s=5.0)
        assert radio.writes == 0
        wait_for("the board holding back a signed frame", lambda: radio.board.unsent_frames > 0, timeout_s=5.0)
    assert radio.truncated == []


def test_full_batches_at_the_highest_odr() -> None:
    odr_hz = 416.0
    radio = Radio(mtu=247, odr_hz=odr_hz)
    with linked(radio) as link:
        run = Run(link)
        # 1000 samples: about 145 frames of 7 once the OPEN said 244 bytes, 95 % of which must be full (here one
        # was not, in 1000 samples as in 2000)
        run.until("1000 samples", lambda: run.station.health.samples >= 1000)
    full = int(p.BATCH_FLUSH_US * 1e-6 * odr_hz) + 1  # the 15 ms flush rule: 7 samples at 416 Hz
    sizes = [len(f.samples) for f in imu_frames(run.frames)]
    opened = sizes[sizes.index(full):]  # before the OPEN said 244 bytes, the board sent one sample a frame
    counts = Counter(opened)
    assert max(counts) == full and counts[full] >= 0.95 * len(opened), counts
    assert max(radio.sizes) == p.IMU_FIRST_BYTES + (full - 1) * p.IMU_NEXT_BYTES and radio.truncated == []
    assert run.station.health.lost_samples == 0  # every sample reached the station


def test_a_board_that_refuses_the_commands_moves_no_fin_and_the_run_says_why() -> None:
    radio = Radio(mtu=247, overrides=KEY)
    with linked(radio) as link:
        run = Run(link, OTHER_KEY)
        # a keyed board streams nothing before an authenticated OPEN; each HELLO it answered fails to verify
        run.until("three HELLOs refused", lambda: run.station.health.unauthenticated >= 3)
    core = radio.board.core
    assert core.applied_counter == 0 and core.port_cdeg == 0 and core.failsafe
    assert run.station.health.samples == 0
    cause = run.station.session.no_control_cause(time.perf_counter() + 60.0)
    assert cause is not None and "key" in cause and "\n" not in cause


def test_a_board_with_other_firmware_is_refused_and_not_left_connected() -> None:
    radio = Radio(firmware_table=False)
    link = ble.BleLink(backends=radio.backends)
    link.bind_clock(time.perf_counter)
    with pytest.raises(HpsctlError) as e:
        link.open()
    assert "does not offer the hps_link characteristics" in str(e.value) and "\n" not in str(e.value)
    # connected once, then let go: a board that stays connected stops advertising, and no scan finds it again
    assert radio.connects == 1 and radio.connection is None


def test_a_board_that_does_not_take_the_connection_times_out_with_its_own_message() -> None:
    radio = Radio(vanishes_when_found=True)
    link = ble.BleLink(backends=radio.backends, connect_timeout_s=0.5)
    link.bind_clock(time.perf_counter)
    started = time.monotonic()
    with pytest.raises(HpsctlError) as e:
        link.open()
    assert "was found but did not accept a connection within 0.5 s" in str(e.value)
    assert "adapter" not in str(e.value) and "\n" not in str(e.value)
    assert time.monotonic() - started < 5.0
    assert radio.connects == 0 and not radio.central.is_le_connecting  # the attempt was cancelled


def test_board_not_found_is_one_clear_error() -> None:
    radio = Radio(advertising=False)
    link = ble.BleLink(backends=radio.backends, scan_timeout_s=0.3)
    link.bind_clock(time.perf_counter)
    with pytest.raises(HpsctlError) as e:
        link.open()
    assert "no BLE board found" in str(e.value) and "hpsctl scan" in str(e.value)


def test_scan_lists_the_board() -> None:
    radio = Radio()
    found = asyncio.run(ble.discover(1.0, radio.backends))
    assert [f.advertisement.local_name for f in found] == [ble.DEVICE_NAME]
    (line,) = ble.scan_lines(found, 1.0)
    assert line.startswith(str(radio.peripheral.random_address).split("/")[0]) and ble.DEVICE_NAME in line
    assert "RSSI" in line
    quiet = Radio(advertising=False)
    assert ble.scan_lines(asyncio.run(ble.discover(0.5, quiet.backends)), 0.5) == [
        f"no BLE device advertising the hps_link service ({ble.SERVICE_UUID}) in 0.5 s"]


def test_scan_without_a_bluetooth_adapter_says_so() -> None:
    r = hpsctl("scan", "--timeout", "0.5")
    assert r.returncode == 1
    assert len(r.stderr.splitlines()) == 1 and "Bluetooth adapter" in r.stderr and "Traceback" not in r.stderr


def test_run_over_ble_without_an_adapter_is_one_line() -> None:
    r = hpsctl("run", "--link", "ble", "--no-log", timeout=60)
    assert r.returncode == 1 and "Bluetooth adapter" in r.stderr and len(r.stderr.splitlines()) == 1
