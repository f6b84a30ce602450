"""`hpsctl simboard`: the simulated board as its own process, on a real pty or UDP socket.

It speaks protocol v1 exactly as the firmware does: COBS frames on the
pseudo-terminal (as on USB serial), bare datagrams over UDP with a session
opened by the host. The board runs on the wall clock.
"""

from __future__ import annotations

import contextlib
import errno
import os
import select
import socket
import termios
import tty

from . import protocol as p
from .clock import WallClock
from .config import Config
from .errors import HpsctlError
from .links import ports
from .sim.board import SimBoard
from .sim.scenarios import make_scenario

STEP_S = 0.001


def _board(cfg: Config, scenario: str, seed: int, transport: p.Transport) -> SimBoard:
    return SimBoard(cfg, make_scenario(scenario, cfg.sim), seed, transport)


def serve_pty(cfg: Config, scenario: str, seed: int, serial_number: str) -> None:
    master, slave = os.openpty()
    tty.setraw(slave, termios.TCSANOW)
    path = os.ttyname(slave)
    os.set_blocking(master, False)
    print(path, flush=True)
    record = ports.register_simulated(path, serial_number)
    board = _board(cfg, scenario, seed, p.Transport.USB)
    dropped = 0

    def write(frame: bytes, peer: object) -> None:
        nonlocal dropped
        try:
            os.write(master, p.cobs_frame(frame))
        except BlockingIOError:
            dropped += 1  # nobody is reading: USB CDC drops too
    board.attach(write)
    rx = p.Packetizer()
    clock = WallClock(spin_s=0.0)
    try:
        with contextlib.suppress(KeyboardInterrupt):  # Ctrl-C, or kill (hpsctl's main makes it one)
            while True:
                ready, _, _ = select.select([master], [], [], STEP_S)
                if ready:
                    try:
                        data = os.read(master, 4096)
                    except OSError as e:
                        if e.errno != errno.EIO:  # EIO: no host has the port open
                            raise
                        data = b""
                    arrived = clock.now()  # the board reads it now, not at its last step
                    for frame in rx.feed(data):
                        board.deliver(frame, arrived)
                board.advance_to(clock.now())
    finally:
        record.unlink(missing_ok=True)
        os.close(master)
        os.close(slave)


def parse_hostport(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise HpsctlError(f"--udp {text!r}: expected HOST:PORT, e.g. 127.0.0.1:5005")
    return host, int(port)


def serve_udp(cfg: Config, scenario: str, seed: int, address: str) -> None:
    host, port = parse_hostport(address)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((host, port))
    except OSError as e:
        raise HpsctlError(f"cannot listen on UDP {host}:{port}: {e.strerror or e}") from None
    sock.setblocking(False)
    print(f"udp {sock.getsockname()[0]}:{sock.getsockname()[1]}", flush=True)
    board = _board(cfg, scenario, seed, p.Transport.UDP)

    def send(frame: bytes, peer: object) -> None:
        if isinstance(peer, tuple):
            with contextlib.suppress(OSError):
                sock.sendto(frame, peer)
    board.attach(send)
    clock = WallClock(spin_s=0.0)
    try:
        with contextlib.suppress(KeyboardInterrupt):  # Ctrl-C, or kill (hpsctl's main makes it one)
            while True:
                ready, _, _ = select.select([sock], [], [], STEP_S)
                if ready:
                    while True:
                        try:
                            data, peer = sock.recvfrom(2048)
                        except (BlockingIOError, ConnectionRefusedError):
                            break
                        board.deliver(data, clock.now(), peer)
                board.advance_to(clock.now())
    finally:
        sock.close()

