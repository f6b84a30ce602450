"""Finding the board among the serial ports, by USB vendor and product id.

Real ports come from pyserial's `serial.tools.list_ports`. A simulated board
started with `hpsctl simboard --serial-pty` registers its pseudo-terminal
here with the Nano 33 IoT's ids, so that finding, choosing and reconnecting
work the same way with and without hardware.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

from serial.tools import list_ports

__all__ = ["Port", "boards", "register_simulated", "registry_dir", "scan"]

ARDUINO_VID = 0x2341
NANO_33_IOT_PID = 0x8057
NANO_33_IOT_BOOTLOADER_PID = 0x0057


@dataclass(frozen=True)
class Port:
    device: str
    vid: int | None
    pid: int | None
    serial_number: str | None
    description: str
    simulated: bool = False

    @property
    def is_board(self) -> bool:
        return self.vid == ARDUINO_VID and self.pid == NANO_33_IOT_PID

    @property
    def ids(self) -> str:
        return "-" if self.vid is None or self.pid is None else f"{self.vid:04x}:{self.pid:04x}"

    @property
    def note(self) -> str:
        if self.is_board:
            return "Nano 33 IoT" + (" (simulated)" if self.simulated else "")
        if self.vid == ARDUINO_VID and self.pid == NANO_33_IOT_BOOTLOADER_PID:
            return "Nano 33 IoT in its bootloader (double-tap reset, or flash hps_link)"
        if self.vid == ARDUINO_VID:
            return "another Arduino board"
        return ""


def registry_dir() -> Path:
    """Where simulated boards register their ports ($HPSCTL_PORTS_DIR overrides)."""
    env = os.environ.get("HPSCTL_PORTS_DIR")
    if env:
        return Path(env)
    uid = os.getuid() if hasattr(os, "getuid") else 0
    return Path(tempfile.gettempdir()) / f"hpsctl-ports-{uid}"


def register_simulated(device: str, serial_number: str) -> Path:
    d = registry_dir()
    d.mkdir(parents=True, exist_ok=True)
    record = d / f"{os.getpid()}.json"
    record.write_text(json.dumps({"device": device, "serial_number": serial_number, "pid": os.getpid()}))
    return record


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _simulated() -> list[Port]:
    out: list[Port] = []
    d = registry_dir()
    if not d.is_dir():
        return out
    for record in sorted(d.glob("*.json")):
        try:
            data = json.loads(record.read_text())
            device, pid = str(data["device"]), int(data["pid"])
        except (OSError, ValueError, KeyError, TypeError):
            continue
        if _alive(pid) and os.path.exists(device):
            out.append(Port(device, ARDUINO_VID, NANO_33_IOT_PID, str(data.get("serial_number") or ""),
                            "hpsctl simboard (pseudo-terminal)", simulated=True))
    return out


def scan() -> list[Port]:
    """Every serial port, real and simulated."""
    real = [Port(p.device, p.vid, p.pid, p.serial_number, p.description or "")
            for p in list_ports.comports()]
    return real + _simulated()


def boards(ports: list[Port], serial_number: str | None = None) -> list[Port]:
    """The ports that are a Nano 33 IoT (and, if given, this one)."""
    return [p for p in ports if p.is_board and (serial_number is None or p.serial_number == serial_number)]
