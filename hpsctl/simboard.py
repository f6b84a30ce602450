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
from collections.abc import Callable

from . import protocol as p
from .clock import WallClock
from .config import Config
from .errors import HpsctlError
from .links import ports
from .sim.board import SimBoard
from .sim.scenarios import make_scenario

STEP_S = 0.001


def _serve(source: int | socket.socket, receive: Callable[[WallClock], None], board: SimBoard) -> None:
    """Step the board every STEP_S, and `receive` whenever `source` has input, until Ctrl-C or kill."""
    clock = WallClock(spin_s=0.0)
    with contextlib.suppress(KeyboardInterrupt):  # hpsctl's main turns kill into one
        while True:
            if select.select([source], [], [], STEP_S)[0]:
                receive(clock)
            board.advance_to(clock.now())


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

    def receive(clock: WallClock) -> None:
        try:
            data = os.read(master, 4096)
        except OSError as e:
            if e.errno != errno.EIO:  # EIO: no host has the port open
                raise
            data = b""
        arrived = clock.now()  # the board reads it now, not at its last step
        for frame in rx.feed(data):
            board.deliver(frame, arrived)

    try:
        _serve(master, receive, board)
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

    def receive(clock: WallClock) -> None:
        while True:
            try:
                data, peer = sock.recvfrom(2048)
            except (BlockingIOError, ConnectionRefusedError):
                return
            board.deliver(data, clock.now(), peer)

    try:
        _serve(sock, receive, board)
    finally:
        sock.close()

