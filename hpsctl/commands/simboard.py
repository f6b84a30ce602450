"""`hpsctl simboard`: the simulated board as its own process, on a real pty or UDP socket.

It speaks protocol v2 exactly as the firmware does: COBS frames on the
pseudo-terminal (as on USB serial), bare datagrams over UDP with a session
opened by the host. The board runs on the wall clock.

With `--control-stdin`, lines on stdin act on the board, each answered with
`ok LINE` on stdout once done: `reboot` (a new nonce, board time from 0),
`reboot-same` (the same nonce), `forge-hello NONCE WHOAMI` (an unsigned
HELLO the firmware did not make). This is how the tests play a power cycle
or an attacker, and how a user can watch hpsctl ride through one.

Each process is the board powered on again: its boot counter is kept in a
file beside the port records (`Flash`), as the firmware keeps it in flash,
so a new process of the same board (the same seed) draws the next boot's
nonce, not the first boot's again.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import select
import socket
import sys
import termios
import tty
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from hpsctl.core import protocol as p
from hpsctl.core.config import Config
from hpsctl.core.errors import HpsctlError
from hpsctl.core.limits import clamp
from hpsctl.links import ports
from hpsctl.platform.clock import WallClock
from hpsctl.sim.board import SimBoard
from hpsctl.sim.scenarios import make_scenario

__all__ = ["Flash", "control", "serve_pty", "serve_udp"]

MAX_WAIT_S = 1.0  # the longest it sleeps with nothing to do (a board with no timer due: never, in practice)


class Flash:
    """A simulated board's boot counter between its processes, as the firmware keeps it in flash
    (firmware/hps_link/hps_nonce.cpp): one file a board, a seed being a board (its uid and its noise), in the
    port registry's folder ($HPSCTL_PORTS_DIR), so that each test's boards count apart. Without it every
    process would boot with count 1 and draw the same nonce, as a real board does only after an upload of
    the same build without its crypto chip (docs/protocol.md, "Authentication")."""

    def __init__(self, seed: int) -> None:
        self.path = ports.registry_dir() / f"simboard-{seed}.boots"

    def power_on(self) -> int:
        """The count the last process left (its boots so far), taken: this process boots the next one."""
        return self._update(lambda count: count + 1) - 1

    def keep(self, boot_count: int) -> None:
        """The count after a reboot in this process, for the next process."""
        self._update(lambda count: max(count, boot_count))

    def _update(self, change: Callable[[int], int]) -> int:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with open(self.path, "a+") as f:
                fcntl.flock(f, fcntl.LOCK_EX)  # two processes of one board starting at once count apart
                f.seek(0)
                text = f.read().strip()
                count = change(int(text) if text.isdigit() else 0)
                f.seek(0)
                f.truncate()
                f.write(f"{count}\n")
        except OSError as e:
            raise HpsctlError(f"cannot keep the simulated board's boot count in {self.path} ({e.strerror or e}): "
                              "set HPSCTL_PORTS_DIR to a folder you can write") from None
        return count


def control(board: SimBoard, line: str) -> str:
    """Act on one control line; returns what to answer."""
    words = line.split()
    if words == ["reboot"]:
        board.reboot()
    elif words == ["reboot-same"]:
        board.reboot(same_nonce=True)
    elif len(words) == 3 and words[0] == "forge-hello":
        forged = replace(board.hello(), session_nonce=int(words[1], 0) & 0xFFFFFFFF, whoami=int(words[2], 0) & 0xFF,
                         flags=int(p.HelloFlag.OVERRIDE_INPUT), challenge=0)
        board.inject(p.encode_hello(forged))
    else:
        return f"unknown control line {line!r}: reboot, reboot-same, forge-hello NONCE WHOAMI"
    return f"ok {line}"


def _serve(source: int | socket.socket, receive: Callable[[WallClock], None], board: SimBoard, *,
           flash: Flash, controlled: bool = False) -> None:
    """Step the board at its next event (sample, servo pulse, STATUS, ...) and `receive` whenever `source` has
    input, until Ctrl-C or kill: it sleeps in select() in between, instead of waking every millisecond."""
    clock = WallClock(spin_s=0.0)
    sources: list[int | socket.socket] = [source, sys.stdin.fileno()] if controlled else [source]
    with contextlib.suppress(KeyboardInterrupt):  # hpsctl's main turns kill into one
        while True:
            wait = clamp(board.next_event_s() - clock.now(), 0.0, MAX_WAIT_S)
            ready = select.select(sources, [], [], wait)[0]
            board.advance_to(clock.now())
            if source in ready:
                receive(clock)
            if controlled and sys.stdin.fileno() in ready:
                line = sys.stdin.readline()
                if not line:
                    sources = [source]  # stdin closed: no more control
                    continue
                answer = control(board, line.strip())
                flash.keep(board.boot_count)  # a reboot counted a boot: in flash before the line is answered
                print(answer, flush=True)
            board.advance_to(clock.now())


def _board(cfg: Config, scenario: str, seed: int, transport: p.Transport) -> tuple[SimBoard, Flash]:
    """The board of `seed` powered on: the next boot of its flash's count."""
    flash = Flash(seed)
    return SimBoard(cfg, make_scenario(scenario, cfg), seed, transport, boot_count=flash.power_on()), flash


def serve_pty(cfg: Config, scenario: str, seed: int, serial_number: str, *, controlled: bool = False,
              device_link: str | None = None) -> None:
    master, slave = os.openpty()
    tty.setraw(slave, termios.TCSANOW)
    path = os.ttyname(slave)
    link = None
    if device_link is not None:  # a name of its own, as udev gives /dev/ttyACM0: the kernel's pty numbers get reused
        link = Path(device_link)
        try:
            link.unlink(missing_ok=True)
            link.symlink_to(path)
        except OSError as e:
            raise HpsctlError(f"--device-link {device_link}: cannot create it ({e.strerror or e})") from None
        path = str(link)
    os.set_blocking(master, False)
    print(path, flush=True)
    record = ports.register_simulated(path, serial_number)
    board, flash = _board(cfg, scenario, seed, p.Transport.USB)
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
        _serve(master, receive, board, flash=flash, controlled=controlled)
    finally:
        record.unlink(missing_ok=True)
        if link is not None:
            link.unlink(missing_ok=True)
        os.close(master)
        os.close(slave)


def serve_udp(cfg: Config, scenario: str, seed: int, host: str, port: int, *, controlled: bool = False) -> None:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((host, port))
    except OSError as e:
        raise HpsctlError(f"cannot listen on UDP {host}:{port}: {e.strerror or e}") from None
    sock.setblocking(False)
    print(f"udp {sock.getsockname()[0]}:{sock.getsockname()[1]}", flush=True)
    board, flash = _board(cfg, scenario, seed, p.Transport.UDP)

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
        _serve(sock, receive, board, flash=flash, controlled=controlled)
    finally:
        sock.close()

