"""BLE: bleak on its own asyncio thread, bridged to the loop without blocking it.

The firmware offers one GATT service (UUIDs below, also in docs/protocol.md):
a telemetry characteristic that notifies IMU and STATUS frames (one bare
frame per notification), a command characteristic written without response,
and a readable info characteristic holding the HELLO frame. HELLO is 23
bytes, more than a notification carries at the default MTU, so an OPEN from
the station is answered here by reading the info characteristic.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
from concurrent.futures import Future
from typing import Any

from ..errors import HpsctlError
from ..protocol import MAX_FRAME_BYTES, FrameError, FrameType, Hello, Open, decode
from .base import LinkState, Mailbox

SERVICE_UUID = "7b1e0001-8a8c-4c2d-9d3f-5d1a3c6e2b10"
TELEMETRY_UUID = "7b1e0002-8a8c-4c2d-9d3f-5d1a3c6e2b10"
COMMAND_UUID = "7b1e0003-8a8c-4c2d-9d3f-5d1a3c6e2b10"
INFO_UUID = "7b1e0004-8a8c-4c2d-9d3f-5d1a3c6e2b10"
DEVICE_NAME = "hps_link"
INFO_READS = 5  # reads of the info characteristic per OPEN, INFO_RETRY_S apart, until it answers
INFO_RETRY_S = 0.02

NO_ADAPTER = ("no usable Bluetooth adapter ({why}): BLE needs a Bluetooth adapter and, on Linux, "
              "BlueZ running; otherwise use --link serial or --link udp")


def _bleak() -> Any:
    import bleak

    return bleak


def bluetooth_error(e: BaseException) -> HpsctlError:
    """One line for 'no adapter / no BlueZ / no permission'."""
    why = str(e) or type(e).__name__
    if isinstance(e, FileNotFoundError):
        why = "the system D-Bus is not running"
    return HpsctlError(NO_ADAPTER.format(why=why))


def _advertises_service(device: Any, adv: Any) -> bool:
    uuids = [u.lower() for u in (getattr(adv, "service_uuids", None) or [])]
    return SERVICE_UUID in uuids


async def discover(bleak: Any, timeout_s: float) -> list[tuple[Any, Any]]:
    """(device, advertisement) pairs that advertise the firmware's service."""
    found = await bleak.BleakScanner.discover(timeout=timeout_s, return_adv=True)
    return [(d, a) for d, a in found.values() if _advertises_service(d, a)]


class BleLink(Mailbox):
    name = "ble"

    def __init__(self, name: str | None = None, address: str | None = None,
                 bleak: Any = None, scan_timeout_s: float = 10.0, retry_s: float = 1.0) -> None:
        self.device_name = name
        self.address = address
        self._bleak = bleak
        self.scan_timeout_s = scan_timeout_s
        super().__init__()
        self.retry_s = retry_s
        self.description = "BLE"
        self.mtu = 23
        self._state = LinkState.CONNECTING
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._client: Any = None
        self._closing = False
        self.write_errors = 0

    @property
    def resyncs(self) -> int:
        return 0

    @property
    def max_frame_bytes(self) -> int:
        return min(self.mtu - 3, MAX_FRAME_BYTES)

    @property
    def state(self) -> LinkState:
        return self._state

    # -- thread plumbing -----------------------------------------------------------
    def _submit(self, coro: Any) -> Future[Any]:
        assert self._loop is not None
        return asyncio.run_coroutine_threadsafe(coro, self._loop)

    def open(self) -> None:
        if self._bleak is None:
            try:
                self._bleak = _bleak()
            except ImportError as e:  # pragma: no cover - bleak is a dependency
                raise HpsctlError(f"BLE needs the bleak package: pip install bleak ({e})") from None
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, name="ble", daemon=True)
        self._thread.start()
        try:
            self._submit(self._connect()).result(timeout=self.scan_timeout_s + 30.0)
        except HpsctlError:
            self.close()
            raise
        except Exception as e:
            self.close()
            if isinstance(e, (OSError, self._bleak.exc.BleakError)):
                raise bluetooth_error(e) from None
            raise HpsctlError(f"BLE connection failed: {e}") from None

    def close(self) -> None:
        self._closing = True
        if self._loop is None:
            return
        if self._client is not None:
            with contextlib.suppress(Exception):  # best effort on the way out
                self._submit(self._client.disconnect()).result(timeout=5.0)
        self._loop.call_soon_threadsafe(self._loop.stop)
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._state = LinkState.LOST

    # -- on the BLE thread -----------------------------------------------------------
    async def _find(self) -> Any:
        scanner = self._bleak.BleakScanner
        if self.address:
            device = await scanner.find_device_by_address(self.address, timeout=self.scan_timeout_s)
        else:
            def match(d: Any, adv: Any) -> bool:
                return _advertises_service(d, adv) and (self.device_name is None
                                                        or (d.name or adv.local_name) == self.device_name)

            device = await scanner.find_device_by_filter(match, timeout=self.scan_timeout_s)
        if device is None:
            what = self.address or self.device_name or f"service {SERVICE_UUID}"
            raise HpsctlError(f"no BLE board found advertising {what} within {self.scan_timeout_s:g} s: "
                              "is it powered and built with the BLE transport? (try 'hpsctl scan')")
        return device

    async def _connect(self) -> None:
        device = await self._find()
        client = self._bleak.BleakClient(device, disconnected_callback=self._on_disconnect)
        await client.connect()
        acquire = getattr(getattr(client, "_backend", None), "_acquire_mtu", None)
        if acquire is not None:  # BlueZ reports 23 until asked (bleak's mtu_size example)
            with contextlib.suppress(Exception):  # an older BlueZ: stay at the default MTU
                await acquire()
        self.mtu = client.mtu_size
        await client.start_notify(TELEMETRY_UUID, self._on_notify)
        self._client = client
        self.description = f"{getattr(device, 'name', None) or DEVICE_NAME} {client.address} (MTU {self.mtu})"
        self._announce_up(self.description)
        self._state = LinkState.UP

    async def _read_info(self, challenge: int) -> None:
        """The HELLO that answers an OPEN: the info characteristic, read until it echoes the OPEN's challenge
        (the board may not have handled the write yet when the first read arrives)."""
        info = b""
        for _ in range(INFO_READS):
            client = self._client
            if client is None:
                return
            info = bytes(await client.read_gatt_char(INFO_UUID))
            try:
                hello = decode(info)
            except FrameError:
                break
            if isinstance(hello, Hello) and hello.challenge == challenge:
                break
            await asyncio.sleep(INFO_RETRY_S)
        if info:
            self._inbox.append((self._now(), info))

    def _on_notify(self, characteristic: Any, data: bytearray) -> None:
        self._inbox.append((self._now(), bytes(data)))

    def _on_disconnect(self, client: Any) -> None:
        if self._closing or self._state == LinkState.LOST:
            return
        self._state = LinkState.LOST
        self._client = None
        self._announce_lost(f"link lost: {self.description} (disconnected)")
        assert self._loop is not None
        self._loop.create_task(self._reconnect())

    async def _reconnect(self) -> None:
        while not self._closing and self._state != LinkState.UP:
            try:
                await self._connect()
            except Exception:  # keep trying until the board is back
                await asyncio.sleep(self.retry_s)

    async def _write(self, frame: bytes) -> None:
        client = self._client
        if client is None:
            return
        try:
            await client.write_gatt_char(COMMAND_UUID, frame, response=False)
        except Exception:  # a failed write is a dropped command
            self.write_errors += 1

    # -- the Link interface, from the loop thread -----------------------------------------
    def send(self, frame: bytes) -> None:
        if self._state != LinkState.UP:
            return
        self._submit(self._write(frame))  # queued, never awaited by the loop
        if frame[0] == FrameType.OPEN:
            try:
                opened = decode(frame)
            except FrameError:
                return
            if isinstance(opened, Open):
                self._submit(self._read_info(opened.challenge))  # HELLO does not fit a default notification
