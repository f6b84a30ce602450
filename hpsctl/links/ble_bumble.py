"""BLE with Bumble as the host stack: `--link ble --hci SPEC`, no BlueZ, CoreBluetooth or WinRT needed.

A team with a USB Bluetooth dongle (`usb:0`), a serial HCI board (`serial:/dev/ttyACM0,1000000`) or a
virtual controller reached over TCP (`tcp-client:HOST:PORT`, what the tests use) runs Google's Bumble as
the Bluetooth host, inside hpsctl, on the BLE link's own asyncio loop; SPEC is Bumble's transport name
(bumble.transport.open_transport). hpsctl's BleLink is unchanged: it drives bleak's front end
(BleakScanner, BleakClient), and the `backend=` classes here drive a Bumble central. bleak has no Bumble
backend of its own (hbldh/bleak#1681 was closed unmerged), so these are written against bleak 3.1's
BaseBleakClient and BaseBleakScanner. Like CoreBluetooth and BlueZ, the central asks for a larger MTU a
little after connect() returns, so the link reads the MTU again (BleLink does).
"""

from __future__ import annotations

import asyncio
from typing import Any, Protocol

from bleak.assigned_numbers import CharacteristicPropertyName
from bleak.backends.characteristic import BleakGATTCharacteristic
from bleak.backends.client import BaseBleakClient, NotifyCallback
from bleak.backends.descriptor import BleakGATTDescriptor
from bleak.backends.device import BLEDevice
from bleak.backends.scanner import AdvertisementData, BaseBleakScanner
from bleak.backends.service import BleakGATTService, BleakGATTServiceCollection
from bleak.exc import BleakError
from bumble import core as bumble_core
from bumble.core import AdvertisingData
from bumble.device import Connection, Device, Peer
from bumble.gatt import Characteristic
from bumble.hci import Address

from hpsctl.core.errors import HpsctlError, install_command
from hpsctl.links import ble
from hpsctl.links.ble import BleBackends

__all__ = ["BumbleClient", "BumbleScanner", "HciRadio", "Radio", "hci_backends", "require_bumble"]

INSTALL = install_command("ble-hci")
DEFAULT_MTU = 23
REQUESTED_MTU = 247  # what the central asks for: the Nano 33 IoT's NINA accepts it (ArduinoBLE's ATT_MAX_MTU)
HOST_ADDRESS = "F0:F1:F2:F3:F4:F5"  # a random static address for hpsctl's own host
_PROPERTY_NAMES: dict[Characteristic.Properties, CharacteristicPropertyName] = {
    Characteristic.READ: "read", Characteristic.WRITE_WITHOUT_RESPONSE: "write-without-response",
    Characteristic.WRITE: "write", Characteristic.NOTIFY: "notify", Characteristic.INDICATE: "indicate"}


class Radio(Protocol):
    """A powered-on Bumble central and what it asks of a connection."""

    central: Device
    mtu: int  # asked for after connecting; DEFAULT_MTU: no exchange
    exchange_delay_s: float

    async def start(self) -> None: ...


class HciRadio:
    """A Bumble host on one HCI transport, opened on the loop of its first use (the BLE link's thread)."""

    def __init__(self, spec: str, *, mtu: int = REQUESTED_MTU) -> None:
        self.spec = spec
        self.mtu = mtu
        self.exchange_delay_s = 0.0
        self._transport: Any = None
        self.central: Device

    async def start(self) -> None:
        if self._transport is not None:
            return
        from bumble.transport import open_transport

        try:
            self._transport = await open_transport(self.spec)
        except (OSError, ValueError, RuntimeError, bumble_core.BaseBumbleError) as e:
            raise HpsctlError(f"--hci {self.spec}: cannot open that HCI transport ({e}); e.g. --hci usb:0 for a "
                              "USB dongle, or tcp-client:HOST:PORT for a virtual controller") from None
        self.central = Device.with_hci("hpsctl", Address(HOST_ADDRESS), self._transport.source,
                                       self._transport.sink)
        await self.central.power_on()

    async def close(self) -> None:
        transport, self._transport = self._transport, None
        if transport is not None:
            await transport.close()


def require_bumble() -> None:
    try:
        import bumble  # noqa: F401
    except ImportError:
        raise HpsctlError(f"--hci runs Bumble as the Bluetooth host: {INSTALL}") from None


def hci_backends(spec: str) -> BleBackends:
    """bleak backends on a Bumble host over `spec`, and the close that ends its transport."""
    radio = HciRadio(spec)
    return BleBackends(client=type("HciClient", (BumbleClient,), {"radio": radio}),
                       scanner=type("HciScanner", (BumbleScanner,), {"radio": radio}), close=radio.close)


class BumbleScanner(BaseBleakScanner):
    radio: Radio

    def __init__(self, detection_callback: Any, service_uuids: list[str] | None, scanning_mode: str = "active",
                 **kwargs: Any) -> None:
        super().__init__(detection_callback, service_uuids)
        self._listening = False

    async def start(self) -> None:
        radio = self.radio
        await radio.start()
        self.seen_devices = {}
        self._listening = True
        radio.central.on(Device.EVENT_ADVERTISEMENT, self._on_advertisement)
        await radio.central.start_scanning(filter_duplicates=False)

    async def stop(self) -> None:
        self._listening = False
        self.radio.central.remove_listener(Device.EVENT_ADVERTISEMENT, self._on_advertisement)
        await self.radio.central.stop_scanning()

    def _on_advertisement(self, advertisement: Any) -> None:
        if not self._listening:
            return
        data = advertisement.data
        uuids = [str(u).lower() for u in
                 data.get(AdvertisingData.COMPLETE_LIST_OF_128_BIT_SERVICE_CLASS_UUIDS) or []]
        name = data.get(AdvertisingData.COMPLETE_LOCAL_NAME)
        adv = AdvertisementData(local_name=name, manufacturer_data={}, service_data={}, service_uuids=uuids,
                                tx_power=None, rssi=advertisement.rssi, platform_data=(advertisement,))
        if not self.is_allowed_uuid(uuids):
            return
        address = str(advertisement.address).split("/")[0]
        device = self.create_or_update_device(address, address, name, advertisement.address, adv)
        self.call_detection_callbacks(device, adv)
        self.found(advertisement)

    def found(self, advertisement: Any) -> None:
        """A board advertising hps_link was heard (a test's radio may then go out of range)."""


class BumbleClient(BaseBleakClient):
    radio: Radio

    def __init__(self, address_or_ble_device: BLEDevice | str, **kwargs: Any) -> None:
        super().__init__(address_or_ble_device, disconnected_callback=kwargs.pop("disconnected_callback", None),
                         timeout=kwargs.pop("timeout", 10.0))
        self._target = (address_or_ble_device.details if isinstance(address_or_ble_device, BLEDevice)
                        else Address(address_or_ble_device))
        self._connection: Connection | None = None
        self._exchange: asyncio.Task[None] | None = None

    @property
    def name(self) -> str:
        return ble.DEVICE_NAME

    @property
    def mtu_size(self) -> int:
        return DEFAULT_MTU if self._connection is None else self._connection.att_mtu

    @property
    def is_connected(self) -> bool:
        return self._connection is not None

    def _write_size(self) -> int:
        return self.mtu_size - 3

    async def connect(self, pair: bool, **kwargs: Any) -> None:
        radio = self.radio
        await radio.start()
        try:
            connection = await radio.central.connect(self._target, timeout=self._timeout)
        except bumble_core.TimeoutError:
            raise TimeoutError(f"no connection to {self.address} in {self._timeout:g} s") from None
        self._connection = connection
        connection.on(Connection.EVENT_DISCONNECTION, self._on_disconnection)
        peer = Peer(connection)
        services = BleakGATTServiceCollection()
        for service in await peer.discover_services():
            bs = BleakGATTService(service, service.handle, str(service.uuid).lower())
            services.add_service(bs)
            for char in await service.discover_characteristics():
                props = [_PROPERTY_NAMES[f] for f in _PROPERTY_NAMES if char.properties & f]
                services.add_characteristic(BleakGATTCharacteristic(char, char.handle, str(char.uuid).lower(), props,
                                                                    self._write_size, bs))
        self.services = services
        if radio.mtu > DEFAULT_MTU:  # the exchange ends after connect() returns, as on CoreBluetooth
            self._exchange = asyncio.get_running_loop().create_task(self._exchange_mtu(peer))

    async def _exchange_mtu(self, peer: Peer) -> None:
        await asyncio.sleep(self.radio.exchange_delay_s)
        if self._connection is not None:
            await peer.request_mtu(self.radio.mtu)

    def _on_disconnection(self, reason: int) -> None:
        self._connection = None
        if self._disconnected_callback is not None:
            self._disconnected_callback()

    async def disconnect(self) -> None:
        connection = self._connection
        if connection is not None:
            await connection.disconnect()

    async def pair(self, *args: Any, **kwargs: Any) -> None:
        raise NotImplementedError("hps_link needs no pairing: its frames carry their own authentication")

    async def unpair(self) -> None:
        raise NotImplementedError("hps_link needs no pairing")

    def _char(self, characteristic: BleakGATTCharacteristic) -> Any:
        if self._connection is None:
            raise BleakError("Not connected")
        return characteristic.obj

    async def read_gatt_char(self, characteristic: BleakGATTCharacteristic, **kwargs: Any) -> bytearray:
        return bytearray(await self._char(characteristic).read_value())

    async def write_gatt_char(self, characteristic: BleakGATTCharacteristic, data: Any, response: bool) -> None:
        char = self._char(characteristic)
        if not response and len(data) > self._write_size():
            raise BleakError(f"write of {len(data)} bytes > max_write_without_response_size {self._write_size()}")
        await char.write_value(bytes(data), with_response=response)

    async def start_notify(self, characteristic: BleakGATTCharacteristic, callback: NotifyCallback,
                           **kwargs: Any) -> None:
        await self._char(characteristic).subscribe(lambda value: callback(bytearray(value)))

    async def stop_notify(self, characteristic: BleakGATTCharacteristic) -> None:
        await self._char(characteristic).unsubscribe()

    async def read_gatt_descriptor(self, descriptor: BleakGATTDescriptor, **kwargs: Any) -> bytearray:
        raise NotImplementedError("hps_link's characteristics are read and written, not their descriptors")

    async def write_gatt_descriptor(self, descriptor: BleakGATTDescriptor, data: Any) -> None:
        raise NotImplementedError("hps_link's characteristics are read and written, not their descriptors")
