"""Which board to talk to, and over what: the link and clock that `run` and `calibrate` both start from."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

from hpsctl.core.config import Config
from hpsctl.core.errors import HpsctlError
from hpsctl.core.protocol import KEYED_MIN_PACKET
from hpsctl.links.base import Link, OwnedLink
from hpsctl.links.sim import SimLink
from hpsctl.runtime.clock import Clock, SimClock, WallClock
from hpsctl.runtime.loop import SimulatedVehicle, Truth
from hpsctl.sim.board import SimBoard
from hpsctl.sim.scenarios import make_scenario

if TYPE_CHECKING:
    from hpsctl.links.ble import BleBackends  # bleak's import: only for a BLE link

LinkKind = Literal["sim", "serial", "udp", "ble"]
LINK_KINDS: tuple[LinkKind, ...] = ("sim", "serial", "udp", "ble")


def link_kind(name: str) -> LinkKind:
    for kind in LINK_KINDS:
        if kind == name:
            return kind
    raise HpsctlError(f"unknown link {name!r}: use sim, serial, udp or ble")


@dataclass(frozen=True, kw_only=True)
class LinkChoice:
    """A real board over serial, UDP or BLE, or the simulated one (its scenario and seed, on the wall clock or,
    `fast`, the simulated one); built from the command line and checked as a whole by `check`."""

    kind: LinkKind = "sim"
    port: str | None = None  # serial; None: find the board by its USB id
    host: str | None = None  # udp: the board's address
    udp_port: int = 5005
    ble_name: str | None = None
    ble_address: str | None = None
    ble_hci: str | None = None  # Bumble's HCI transport (--hci); None: the OS's Bluetooth stack
    scenario: str = "prop-torque"
    seed: int = 0
    fast: bool = False

    def check(self) -> None:
        """One line for an option that goes with another link than the chosen one."""
        link_kind(self.kind)
        if self.port is not None and self.kind != "serial":
            raise HpsctlError("--port goes with --link serial")
        if (self.host is not None) != (self.kind == "udp"):
            raise HpsctlError("--link udp needs --host (the board's IP address); --host goes with --link udp")
        if (self.ble_name is not None or self.ble_address is not None) and self.kind != "ble":
            raise HpsctlError("--name and --address go with --link ble")
        if self.ble_hci is not None and self.kind != "ble":
            raise HpsctlError("--hci goes with --link ble")
        if self.ble_name is not None and self.ble_address is not None:
            raise HpsctlError("give --name or --address, not both")
        if self.fast and self.kind != "sim":
            raise HpsctlError("--fast runs on the simulated clock and works only with --link sim")


@dataclass(frozen=True)
class Connection:
    link: OwnedLink
    clock: Clock
    truth: Truth | None  # the simulated vehicle's true roll; None for a real board
    disturbance_at_s: float  # when the scenario's disturbance starts (0 for a real board)
    vehicle: SimulatedVehicle | None = None  # the simulated hull, which the pilot's throttle drives


def connect(choice: LinkChoice, config: Config) -> Connection:
    """The link (not opened yet) and the clock for `choice`."""
    choice.check()
    if choice.kind == "sim":
        scenario = make_scenario(choice.scenario, config)
        clock: Clock = SimClock() if choice.fast else WallClock.for_period(1.0 / config.loop.rate_hz)
        board = SimBoard(config, scenario, choice.seed)
        sim = SimLink(board, clock, config.sim.link_latency_ms * 1e-3, config.sim.link_loss, choice.seed)
        return Connection(sim, clock, sim, scenario.disturbance_at_s, vehicle=sim)
    clock = WallClock.for_period(1.0 / config.loop.rate_hz)
    link: OwnedLink
    if choice.kind == "serial":
        from hpsctl.links.serial import SerialLink

        link = SerialLink(choice.port)
    elif choice.kind == "udp":
        from hpsctl.links.udp import UdpLink

        assert choice.host is not None  # check() saw to it
        link = UdpLink(choice.host, choice.udp_port, command_rate_hz=config.link.udp_command_rate_hz)
    else:
        from hpsctl.links.ble import BleBackends, BleLink

        backends = ble_backends(choice.ble_hci) if choice.ble_hci is not None else BleBackends()
        link = BleLink(name=choice.ble_name, address=choice.ble_address, backends=backends)
    link.bind_clock(clock.now)
    return Connection(link, clock, None, 0.0)


def ble_backends(spec: str) -> BleBackends:
    """bleak's backends on Bumble as the host stack, over the HCI transport `spec` (--hci)."""
    from hpsctl.links.ble_bumble import require_bumble

    require_bumble()
    from hpsctl.links.ble_bumble import hci_backends

    return hci_backends(spec)


def check_packet_size(link: Link, config: Config) -> None:
    """A keyed board's frames carry an 8-byte tag: a link whose packets cannot hold them is refused now,
    not discovered as silence once the loop runs (or, in the wizard, as a board that never answers)."""
    size = link.max_frame_bytes
    if config.link_key is not None and 0 < size < KEYED_MIN_PACKET:
        raise HpsctlError(f"{link.description}: this link carries {size}-byte packets (BLE MTU {size + 3}), and "
                          f"a keyed board's frames need {KEYED_MIN_PACKET} (MTU {KEYED_MIN_PACKET + 3}); "
                          "this platform did not raise the MTU: use --link serial or udp, or run without a key")
