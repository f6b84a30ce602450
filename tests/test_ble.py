"""The BLE link, everything from the notification bytes inward being the real code.

TEST DOUBLE: these machines have no Bluetooth controller, so `FakeBleak`
stands in for the bleak API (BleakScanner, BleakClient) and nothing else.
Behind it a real SimBoard produces the firmware's frames, batched as the
negotiated MTU allows, and applies the commands written to it. The link's
asyncio thread, its bridging to the loop thread, reconnection, the station,
the loop and the CLI's error path are the production code.
"""

from __future__ import annotations

import asyncio
import threading
import time
from dataclasses import replace
from types import SimpleNamespace
from typing import Any

from hpsctl import protocol as p
from hpsctl.clock import WallClock
from hpsctl.config import load_config
from hpsctl.errors import HpsctlError
from hpsctl.links import ble
from hpsctl.loop import ControlLoop
from hpsctl.metrics import RunMetrics
from hpsctl.sim.board import SimBoard
from hpsctl.sim.scenarios import make_scenario
from hpsctl.station import Station
from tests.conftest import ListLog, hpsctl


class FakeBleakError(Exception):
    pass


class FakeBoardRadio:
    """The far side of the fake radio: a simulated board advancing on the wall clock."""

    def __init__(self, mtu: int, overrides: tuple[str, ...] = ()) -> None:
        cfg = load_config(overrides=list(overrides))
        cfg = replace(cfg, sim=replace(cfg.sim, samples_per_frame=2))  # the firmware's cap
        self.board = SimBoard(cfg, make_scenario("prop-torque", cfg), 0, p.Transport.BLE)
        self.mtu = mtu
        self.clock = WallClock(spin_s=0.0)
        self.notify: Any = None
        self.loop: asyncio.AbstractEventLoop | None = None
        self.advertising = True
        self.sizes: list[int] = []
        self.truncated: list[int] = []
        self.info = self.board.hello_frame()  # the info characteristic: the HELLO answering the last OPEN
        self.board.attach(self._send)
        self._stop = threading.Event()
        threading.Thread(target=self._run, daemon=True).start()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.board.advance_to(self.clock.now())
            time.sleep(0.001)

    def _send(self, frame: bytes, peer: object) -> None:
        if frame[0] == p.FrameType.HELLO:
            self.info = frame  # HELLO lives in the info characteristic on BLE
            return
        if len(frame) > self.mtu - 3:  # ArduinoBLE would cut it short; the board must not send it
            self.truncated.append(len(frame))
        if self.notify is not None and self.loop is not None:
            self.sizes.append(len(frame))
            self.loop.call_soon_threadsafe(self.notify, "telemetry", bytearray(frame))

    def stop(self) -> None:
        self._stop.set()


def fake_bleak(radio: FakeBoardRadio) -> Any:
    device = SimpleNamespace(name=ble.DEVICE_NAME, address="AA:BB:CC:DD:EE:FF")
    adv = SimpleNamespace(service_uuids=[ble.SERVICE_UUID], local_name=ble.DEVICE_NAME, rssi=-60)

    class Scanner:
        @staticmethod
        async def find_device_by_filter(match: Any, timeout: float = 10.0) -> Any:
            await asyncio.sleep(0.05)
            return device if radio.advertising and match(device, adv) else None

        @staticmethod
        async def find_device_by_address(address: str, timeout: float = 10.0) -> Any:
            return device if radio.advertising and address == device.address else None

    class Client:
        def __init__(self, dev: Any, disconnected_callback: Any = None) -> None:
            self.on_disconnect = disconnected_callback
            self.address = dev.address
            self.mtu_size = radio.mtu
            radio.client = self

        async def connect(self) -> None:
            radio.loop = asyncio.get_running_loop()

        async def start_notify(self, uuid: str, callback: Any) -> None:
            assert uuid == ble.TELEMETRY_UUID
            radio.notify = callback

        async def read_gatt_char(self, uuid: str) -> bytearray:
            assert uuid == ble.INFO_UUID
            return bytearray(radio.info)

        async def write_gatt_char(self, uuid: str, data: bytes, response: bool | None = None) -> None:
            assert uuid == ble.COMMAND_UUID and response is False
            radio.board.deliver(bytes(data), radio.clock.now())

        async def disconnect(self) -> None:
            radio.notify = None

    return SimpleNamespace(BleakScanner=Scanner, BleakClient=Client, exc=SimpleNamespace(BleakError=FakeBleakError))


def test_closed_loop_over_ble_with_batched_notifications_and_a_reconnect() -> None:
    radio = FakeBoardRadio(mtu=247)
    link = ble.BleLink(bleak=fake_bleak(radio), retry_s=0.2)
    cfg = load_config()
    clock = WallClock()
    link.bind_clock(clock.now)
    link.open()
    station = Station(cfg)
    log = ListLog()
    loop = ControlLoop(station=station, link=link, clock=clock, metrics=RunMetrics(station.period_s, 2, 45), log=log)
    stop = threading.Event()
    th = threading.Thread(target=loop.run, args=(6.0, stop))
    th.start()
    try:
        deadline = time.monotonic() + 20.0
        while not any(r[1] == "cmd" and abs(r[14]) > 1.0 for r in list(log.rows)):  # holding the torque
            assert time.monotonic() < deadline, "the loop never took up the propeller torque"
            time.sleep(0.01)
        radio.advertising = False  # out of range
        radio.notify = None
        radio.loop.call_soon_threadsafe(radio.client.on_disconnect, radio.client)  # type: ignore[union-attr]
        time.sleep(0.6)
        radio.advertising = True
        th.join(timeout=20)
    finally:
        stop.set()
        link.close()
        radio.stop()
    assert loop.error is None
    h = station.health
    assert h.samples > 400
    assert max(radio.sizes) == p.IMU_FIRST_BYTES + p.IMU_NEXT_BYTES  # two samples per notification
    assert radio.truncated == []
    held = [abs(r[14]) for r in log.rows if r[1] == "cmd" and r[0] > 5.0]
    assert held and min(held) > 1.0  # holding the torque through the reconnect
    assert loop.close_result is not None and loop.close_result.acknowledged  # and left the fins neutral
    assert radio.board.core.port_cdeg == 0
    assert h.reconnects == 1 and len(h.outages_s) == 1 and 0.5 < h.outages_s[0] < 2.0
    events = [r[-1] for r in log.rows if r[1] == "event"]
    assert any("link lost" in e for e in events) and any("reconnected" in e for e in events)


def test_a_board_with_a_link_key_opens_its_session_over_ble_and_takes_commands() -> None:
    key = ("link.key_hex='000102030405060708090a0b0c0d0e0f'",)
    radio = FakeBoardRadio(mtu=247, overrides=key)
    link = ble.BleLink(bleak=fake_bleak(radio))
    cfg = load_config(overrides=list(key))
    clock = WallClock()
    link.bind_clock(clock.now)
    link.open()
    station = Station(cfg)
    log = ListLog()
    loop = ControlLoop(station=station, link=link, clock=clock, metrics=RunMetrics(station.period_s, 2, 45), log=log)
    try:
        loop.run(3.0, threading.Event())
    finally:
        link.close()
        radio.stop()
    assert loop.error is None
    assert station.health.samples > 150  # the authenticated OPEN reached the board
    assert max(radio.sizes) > p.IMU_FIRST_BYTES + p.AUTH_TAG_BYTES  # ... and it still carried the MTU
    assert radio.board.core.applied_counter > 100 and radio.board.core.rejected == 0  # every command applied
    assert loop.close_result is not None and loop.close_result.acknowledged


def test_default_mtu_means_one_twenty_byte_sample_per_notification() -> None:
    radio = FakeBoardRadio(mtu=23)
    link = ble.BleLink(bleak=fake_bleak(radio))
    link.bind_clock(time.perf_counter)
    link.open()
    frames: list[bytes] = []
    try:
        deadline = time.monotonic() + 10.0
        while sum(f[0] == p.FrameType.IMU for f in frames) <= 30:
            assert time.monotonic() < deadline, "the board's notifications stopped"
            frames += [f for _, f in link.poll()]
            time.sleep(0.01)
    finally:
        link.close()
        radio.stop()
    assert set(radio.sizes) <= {20}  # IMU and STATUS frames both fit 20 bytes
    assert radio.truncated == []
    imu = [p.decode(f) for f in frames if f[0] == p.FrameType.IMU]
    assert len(imu) > 30 and all(len(x.samples) == 1 for x in imu)  # type: ignore[union-attr]


def test_a_keyed_link_that_stays_at_the_default_mtu_is_refused_with_one_line() -> None:
    from hpsctl.run import check_packet_size

    key = ("link.key_hex='000102030405060708090a0b0c0d0e0f'",)
    radio = FakeBoardRadio(mtu=23, overrides=key)
    link = ble.BleLink(bleak=fake_bleak(radio))
    link.bind_clock(time.perf_counter)
    link.open()
    try:
        try:
            check_packet_size(link, load_config(overrides=list(key)))
            raise AssertionError("should refuse")
        except HpsctlError as e:
            assert "MTU 23" in str(e) and "need 28 (MTU 31)" in str(e) and "\n" not in str(e)
        check_packet_size(link, load_config())  # without a key, 20 bytes carry every frame
        deadline = time.monotonic() + 10.0
        while radio.board.unsent_frames == 0:  # a signed frame is 28 bytes: the board holds it back
            assert time.monotonic() < deadline, "the board never produced a frame"
            time.sleep(0.01)
        assert radio.truncated == []
    finally:
        link.close()
        radio.stop()


def test_board_not_found_is_one_clear_error() -> None:
    radio = FakeBoardRadio(mtu=23)
    radio.advertising = False
    link = ble.BleLink(bleak=fake_bleak(radio), scan_timeout_s=0.2)
    try:
        link.open()
        raise AssertionError("should not connect")
    except HpsctlError as e:
        assert "no BLE board found" in str(e) and "hpsctl scan" in str(e)
    finally:
        radio.stop()


def test_scan_without_a_bluetooth_adapter_says_so() -> None:
    r = hpsctl("scan", "--timeout", "0.5")
    assert r.returncode == 1
    assert len(r.stderr.splitlines()) == 1 and "Bluetooth adapter" in r.stderr and "Traceback" not in r.stderr


def test_run_over_ble_without_an_adapter_is_one_line() -> None:
    r = hpsctl("run", "--link", "ble", "--no-log", timeout=60)
    assert r.returncode == 1 and "Bluetooth adapter" in r.stderr and len(r.stderr.splitlines()) == 1
