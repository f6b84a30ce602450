"""The links hpsctl can reach a board over, by the name --link gives each: its module and class, imported only
when a link of that kind is made (as python-can's interfaces are), the options that go with it, and what to
check when no board answers over it. `--link`'s choices and runtime.connect read it."""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from hpsctl.core.errors import HpsctlError

__all__ = ["LINKS", "LINK_NAMES", "LinkEntry", "link_entry"]


@dataclass(frozen=True, kw_only=True)
class LinkEntry:
    name: str
    module: str
    cls: str
    options: tuple[str, ...]  # the command-line options that go with this link alone
    no_board_hint: str = ""  # a real board's: what to check when nothing answers

    def load(self) -> type:
        """The link's class, its module imported now (pyserial, bleak: only for a link that needs them)."""
        cls: type = getattr(importlib.import_module(self.module), self.cls)
        return cls


LINKS = {e.name: e for e in (
    LinkEntry(name="sim", module="hpsctl.links.sim", cls="SimLink", options=("--scenario", "--seed", "--fast")),
    LinkEntry(name="serial", module="hpsctl.links.serial", cls="SerialLink", options=("--port",),
              no_board_hint="is hps_link flashed and running? (a board that prints text runs another sketch; "
                            "close any serial monitor)"),
    LinkEntry(name="udp", module="hpsctl.links.udp", cls="UdpLink", options=("--host", "--udp-port"),
              no_board_hint="is the board powered, on the same network, and built with HPS_RADIO_WIFI_UDP? "
                            "(it prints its address on USB serial)"),
    LinkEntry(name="ble", module="hpsctl.links.ble", cls="BleLink", options=("--name", "--address", "--hci"),
              no_board_hint="is the board running hps_link built with HPS_RADIO_BLE?"),
)}
LINK_NAMES = tuple(LINKS)


def link_entry(name: str) -> LinkEntry:
    """The entry of `name`; one line naming the choices for a name no entry has."""
    entry = LINKS.get(name)
    if entry is None:
        raise HpsctlError(f"unknown link {name!r}: use {', '.join(LINK_NAMES[:-1])} or {LINK_NAMES[-1]}")
    return entry
