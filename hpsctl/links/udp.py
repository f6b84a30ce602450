"""WiFi/UDP: one bare frame per datagram, a session with one board."""

from __future__ import annotations

import os
import socket
import time

from hpsctl.core.errors import HpsctlError
from hpsctl.core.protocol import CommandFlag, FrameType
from hpsctl.links.base import LinkEvent
from hpsctl.links.screen_process import RelayScreen, ScreenProcess
from hpsctl.links.threaded import ThreadedLink

__all__ = ["UdpLink"]

DEFAULT_PORT = 5005
MAX_DATAGRAM = 1500
RECV_BATCH = 64  # datagrams read before they are screened: a flood never piles up unscreened
# Where a child process can hold a duplicate of the socket, it reads and screens every datagram
# (links/screen_process.py): a flood's cost is then off this process's GIL.
SCREEN_PROCESS = os.name == "posix"


class UdpLink(ThreadedLink):
    """A UDP socket connected to the board's address.

    `connect()` makes the kernel drop datagrams from any other address, so
    telemetry is accepted only from the board (an address anyone on its
    network can spoof: where it can, the link reads and screens datagrams in
    a process of its own, links/screen_process.py). The session itself is opened
    by the station's OPEN frames, which it repeats while no data arrives:
    that is also how a rebooted board, or one that lost WiFi, is picked up
    again. Silence for `silence_lost_s` marks the link lost.
    """

    name = "udp"

    def __init__(self, host: str, port: int = DEFAULT_PORT, local_port: int = 0,
                 command_rate_hz: float = 25.0, silence_lost_s: float = 1.0,
                 screen_process: bool = SCREEN_PROCESS) -> None:
        super().__init__(silence_lost_s=silence_lost_s)
        self._relay = RelayScreen() if screen_process else None
        if self._relay is not None:
            self.screen = self._relay
        self.host, self.port, self.local_port = host, port, local_port
        # Each received datagram costs the board's NINA radio about 10 ms
        # (nina-fw parsePacket), so commands are thinned to this rate.
        self.min_command_interval_s = 1.0 / command_rate_hz
        self._last_command = -1e9
        self._sock: socket.socket | None = None
        self._process: ScreenProcess | None = None

    def _connect(self, first: bool) -> str | None:
        try:
            addr = socket.getaddrinfo(self.host, self.port, type=socket.SOCK_DGRAM)[0]
        except socket.gaierror as e:
            raise HpsctlError(f"cannot resolve board address {self.host!r}: {e.strerror}; "
                              "pass the board's IP with --host") from None
        family, _, _, _, sockaddr = addr
        where = f"{self.host}:{self.port}"
        sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            sock.bind(("", self.local_port) if family == socket.AF_INET else ("::", self.local_port))
            sock.connect(sockaddr)
        except OSError as e:
            sock.close()
            raise HpsctlError(f"cannot open UDP to {self.host}:{self.port}: {e.strerror or e}") from None
        sock.settimeout(0.05)
        self._sock = sock
        if self._relay is not None:
            try:
                self._process = self._relay.process = ScreenProcess(sock, self._relay)
            except OSError as e:  # no seqpacket pairs here (macOS), or no process to spare: screened as before
                self._relay = None
                self._events.append(LinkEvent("info", f"UDP: frames screened on the reader thread (no screen "
                                                      f"process: {e.strerror or e})"))
        return f"{where} (from local port {sock.getsockname()[1]})"

    @property
    def screen_restarts(self) -> int:
        """Times the screen process ended and was started again."""
        return 0 if self._process is None else self._process.restarts

    def _receive(self) -> list[bytes]:
        process = self._process
        if process is not None:
            restarts = process.restarts
            frames = process.read()
            if process.restarts != restarts:
                self._events.append(LinkEvent("info", f"UDP: the screen process ended (exit status "
                                                      f"{process.last_exit}) and was started again"))
            return frames
        sock = self._sock
        if sock is None:
            return []
        frames = []
        try:
            frames.append(sock.recv(MAX_DATAGRAM))
            sock.setblocking(False)
            try:
                while len(frames) < RECV_BATCH:
                    frames.append(sock.recv(MAX_DATAGRAM))
            finally:
                sock.settimeout(0.05)
        except OSError:
            pass  # timeout, or ICMP port-unreachable while the board is away: keep listening
        return frames

    def _transmit(self, frame: bytes) -> None:
        sock = self._sock
        if sock is None:
            return
        now = time.monotonic()
        if frame[0] == FrameType.COMMAND and not frame[1] & CommandFlag.CLOSE:  # a CLOSE is never held back
            if now - self._last_command < self.min_command_interval_s:
                return
            self._last_command = now
        try:
            sock.send(frame)
        except OSError:  # unreachable for now, or the buffer is full: UDP has no connection to lose
            self._write_errors += 1

    def _disconnect(self) -> None:
        process, self._process = self._process, None
        if process is not None:
            if self._relay is not None:
                self._relay.process = None
            process.close()
        sock, self._sock = self._sock, None
        if sock is not None:
            sock.close()
