"""USB serial: pyserial, COBS framing, a reader thread, reconnect by VID/PID."""

from __future__ import annotations

import errno
import os

import serial

from hpsctl.core.errors import HpsctlError
from hpsctl.core.protocol import Packetizer, cobs_frame
from hpsctl.links import ports
from hpsctl.links.threaded import LinkLost, ThreadedLink

__all__ = ["SerialLink", "holders"]

# USB CDC ignores the baud rate, but 1200 baud with DTR low resets a SAMD board
# into its bootloader (ArduinoCore-samd CDC.cpp): never ask for that one.
BAUD = 115200
FORBIDDEN_BAUD = 1200


def holders(device: str) -> list[str]:
    """The other processes that have `device` open, as "pid N (command)", where /proc shows them (Linux; others
    and processes of other users give nothing)."""
    try:
        target = os.path.realpath(device)
        pids = [d for d in os.listdir("/proc") if d.isdigit() and int(d) != os.getpid()]
    except OSError:
        return []
    found = []
    for pid in pids:
        try:
            fds = os.listdir(f"/proc/{pid}/fd")
            if not any(os.readlink(f"/proc/{pid}/fd/{fd}") == target for fd in fds):
                continue
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                argv = f.read().split(b"\0")
        except OSError:  # gone meanwhile, or not ours to read
            continue
        command = " ".join(a.decode(errors="replace") for a in argv if a)
        found.append(f"pid {pid} ({command[:80]})")
    return found


def _busy(device: str) -> HpsctlError:
    who = holders(device)
    held = f" by {', '.join(who)}" if who else ""
    return HpsctlError(f"serial port {device} is held{held}: another hpsctl or a serial monitor has it open "
                       "(only one program may talk to the board); stop it, or pick the other board with --port")


def _explain(device: str, e: BaseException) -> HpsctlError:
    err = getattr(e, "errno", None)
    text = str(e)
    if "Access is denied" in text:  # Windows: a COM port another program has open (every open is exclusive)
        return _busy(device)
    if err == errno.EACCES or "Permission denied" in text:
        return HpsctlError(f"permission denied on {device}: add yourself to the serial group "
                           "(Linux: sudo usermod -aG dialout $USER, then log out and in)")
    if err == errno.ENOENT or "No such file" in text or not os.path.exists(device):
        return HpsctlError(f"serial port {device} does not exist: check the cable, "
                           "or list ports with 'hpsctl ports'")
    if err in (errno.EBUSY, errno.EAGAIN) or "busy" in text.lower() or "lock" in text.lower():
        return _busy(device)
    return HpsctlError(f"cannot open serial port {device}: {text}")


class SerialLink(ThreadedLink):
    name = "serial"

    def __init__(self, port: str | None = None, retry_s: float = 0.1) -> None:
        super().__init__(retry_s=retry_s)
        self.port_arg = port
        self._identity: ports.Port | None = None
        self._ser: serial.Serial | None = None
        self._rx = Packetizer()

    @property
    def resyncs(self) -> int:
        return self._rx.resyncs

    def _choose(self, first: bool) -> ports.Port | None:
        found = ports.scan()
        if self._identity is not None:
            # the same board, wherever it reappears
            again = ports.boards(found, self._identity.serial_number or None) or ports.boards(found)
            return again[0] if len(again) == 1 else None
        if self.port_arg is not None:
            return next((p for p in found if p.device == self.port_arg),
                        ports.Port(self.port_arg, None, None, None, ""))
        candidates = ports.boards(found)
        if len(candidates) == 1:
            return candidates[0]
        if not first:
            return None
        if not candidates:
            raise HpsctlError("no Nano 33 IoT found (USB 2341:8057): plug it in, or pass --port "
                              "(see 'hpsctl ports')")
        listing = ", ".join(f"{p.device} (serial {p.serial_number or '?'})" for p in candidates)
        raise HpsctlError(f"several boards found: {listing}; pick one with --port")

    def _connect(self, first: bool) -> str | None:
        port = self._choose(first)
        if port is None:
            return None
        if not first and self._identity is None and not os.path.exists(port.device):
            return None
        assert BAUD != FORBIDDEN_BAUD
        try:
            # write_timeout=0: a write never blocks the control loop; a full
            # buffer drops that frame instead. exclusive: one host per board (README, "Serial port").
            ser = serial.Serial(port.device, baudrate=BAUD, timeout=0.05, write_timeout=0, exclusive=True)
        except (serial.SerialException, OSError) as e:
            if first:
                raise _explain(port.device, e) from None
            return None
        self._ser = ser
        self._rx.restart()
        if port.vid is not None:
            self._identity = port
        how = "" if self.port_arg else " (found by USB id 2341:8057)"
        return f"{port.device}{how}"

    def _receive(self) -> list[bytes]:
        ser = self._ser
        if ser is None:
            raise LinkLost("port closed")
        try:
            data = ser.read(max(1, ser.in_waiting))
        except serial.SerialException as e:
            raise LinkLost(str(e)) from None
        return self._rx.feed(data) if data else []

    def _transmit(self, frame: bytes) -> None:
        ser = self._ser
        if ser is None:
            raise LinkLost("port closed")
        data = cobs_frame(frame)
        fd = getattr(ser, "fd", None)
        if fd is None:  # Windows: overlapped writes, which write_timeout=0 makes non-blocking
            try:
                ser.write(data)
            except serial.SerialTimeoutException:
                self._write_errors += 1
            except serial.SerialException as e:
                raise LinkLost(str(e)) from None
            return
        # Not ser.write: on POSIX it swallows EAGAIN and tries again, forever, when the OS's buffer is full (a
        # board that stops reading), with the loop's thread inside it (pyserial 3.5 serialposix.Serial.write).
        try:
            sent = os.write(fd, data)
        except BlockingIOError:
            sent = 0
        except OSError as e:
            raise LinkLost(f"write failed: {e.strerror or e}") from None
        if sent != len(data):  # dropped, or cut short (the board's decoder throws the part away at the next 0x00)
            self._write_errors += 1

    def _disconnect(self) -> None:
        ser, self._ser = self._ser, None
        if ser is not None:
            ser.close()
