"""The UDP link's screen in a process of its own: a flood's every datagram read and judged away from the loop's GIL.

On UDP anyone on the board's network can spoof its address, and a flood of forged frames is paid for one
datagram at a time: a read, a CRC, the cheap checks (about 10 us of Python each). In the loop's process that
work holds the GIL, and on a busy machine the OS preempts the thread that holds it: the tick that wakes
meanwhile waits until that thread is scheduled again, milliseconds later (docs/benchmarks.md, "UDP flood").
Here a child process holds a duplicate of the link's socket and reads every datagram from it; what passes its
screen (core/screen.py) crosses a Unix seqpacket pair to the link's reader thread and on to the loop, whose
station checks every frame again as before (the screen is a filter, never a reason to trust a frame). The
loop's board session (`ScreenView`) goes the other way when it changes; the child's drop counts come back
every REPORT_S and are added to the link's screen.

The child runs in a session of its own and ignores SIGINT (a Ctrl-C is the parent's to handle, and the CLOSE's
acknowledgement must still come through), and ends when its end of the pair closes: the parent closed it, or
died.
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from hpsctl.core.screen import FrameScreen, ScreenView

__all__ = ["RelayScreen", "ScreenProcess", "main", "serve"]

REPORT_S = 0.05  # how often the child sends its drop counts
BATCH = 64  # datagrams read before the pair is looked at again
MAX_DATAGRAM = 1500
MAX_MESSAGE = MAX_DATAGRAM + 1
FRAME, COUNTS, VIEW = b"F", b"C", b"V"  # the first byte of a message on the pair
STOP_WAIT_S = 1.0
READ_WAIT_S = 0.05  # at most, in the parent's read: the reader thread's other duties come round this often


def _view_message(view: ScreenView) -> bytes:
    return VIEW + json.dumps({"key": None if view.key is None else view.key.hex(), "nonce": view.nonce,
                              "t_us": view.t_us, "epoch": view.epoch, "challenge": view.challenge}).encode()


def _view_of(message: bytes) -> ScreenView:
    d = json.loads(message[1:])
    return ScreenView(key=None if d["key"] is None else bytes.fromhex(d["key"]), nonce=d["nonce"], t_us=d["t_us"],
                      epoch=d["epoch"], challenge=d["challenge"])


class RelayScreen(FrameScreen):
    """The link's own screen, whose board session also goes to the child's: `publish` is the loop's, as before."""

    def __init__(self) -> None:
        super().__init__()
        self.process: ScreenProcess | None = None

    def admit(self, raw: bytes, t_s: float, source: object = None) -> bool:
        """A frame from the child has passed its screen, which keeps the state (newest board times, rate limits):
        judged again here it would cost a second tag for every genuine frame. Without the child, as before."""
        if self.process is None:
            return super().admit(raw, t_s, source)
        self.passed += 1
        return True

    def publish(self, view: ScreenView) -> None:
        super().publish(view)
        process = self.process
        if process is not None:
            process.publish(view)

    def add_counts(self, counts: dict[str, list[object]]) -> None:
        """The child's drops since its last report: kind -> [count, the last one's detail]."""
        for kind, (n, detail) in counts.items():
            if kind in self.dropped and isinstance(n, int) and n > 0:
                self.dropped[kind] += n
                self.last_drop[kind] = str(detail)


class ScreenProcess:
    """The parent's handle on the child: start it on a socket, read what passed, publish the view, stop it."""

    def __init__(self, sock: socket.socket, screen: RelayScreen) -> None:
        self._sock = sock
        self._screen = screen
        self._pair: socket.socket | None = None
        self._proc: subprocess.Popen[bytes] | None = None
        self._pending: ScreenView | None = None  # a view the child has yet to take
        self.restarts = 0
        self.last_exit: int | None = None  # the exit status of the child that ended last
        self._start()

    def _start(self) -> None:
        mine, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        root = str(Path(__file__).resolve().parents[2])  # the hpsctl this process runs, whatever the child's cwd
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(x for x in (root, os.environ.get("PYTHONPATH")) if x))
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "hpsctl.links.screen_process", str(self._sock.fileno()), str(theirs.fileno())],
                pass_fds=(self._sock.fileno(), theirs.fileno()), stdin=subprocess.DEVNULL, env=env,
                start_new_session=True)  # out of the terminal's process group: a Ctrl-C is the parent's alone
        except BaseException:
            mine.close()
            raise
        finally:
            theirs.close()
        mine.setblocking(False)
        self._pair = mine
        self.publish(self._screen.view)  # the newest: the screen takes a view before it comes here

    def publish(self, view: ScreenView) -> None:
        """From the loop's thread; a view the child could not take now (its pair full, or it is being started
        again) is sent by the reader thread's next read."""
        self._pending = view
        self._flush()

    def _flush(self) -> None:
        view, pair = self._pending, self._pair
        if view is None or pair is None:
            return
        try:
            pair.send(_view_message(view))
        except OSError:
            return
        if self._pending is view:
            self._pending = None

    def read(self) -> list[bytes]:
        """The frames that passed the child's screen within about 50 ms; its counts go to the screen. A child that
        ended is started again on the same socket."""
        pair = self._pair
        if pair is None:
            return []
        self._flush()
        frames: list[bytes] = []
        if not select.select([pair], [], [], READ_WAIT_S)[0]:
            return frames
        try:
            while len(frames) < BATCH:
                message = pair.recv(MAX_MESSAGE)
                if not message:
                    self._restart()
                    break
                if message[:1] == FRAME:
                    frames.append(message[1:])
                elif message[:1] == COUNTS:
                    self._screen.add_counts(json.loads(message[1:]))
        except BlockingIOError:
            pass
        except OSError:
            self._restart()
        return frames

    def _restart(self) -> None:
        self._stop()
        self._start()
        self.restarts += 1  # once the new child is there

    def _stop(self) -> None:
        """Shut the pair: the child sends its last counts and ends; they are read up to its end."""
        pair, self._pair = self._pair, None
        if pair is not None:
            with contextlib.suppress(OSError):
                pair.shutdown(socket.SHUT_WR)
                pair.settimeout(STOP_WAIT_S)
                while message := pair.recv(MAX_MESSAGE):
                    if message[:1] == COUNTS:
                        self._screen.add_counts(json.loads(message[1:]))
            pair.close()
        proc, self._proc = self._proc, None
        if proc is not None:
            try:
                self.last_exit = proc.wait(timeout=STOP_WAIT_S)
            except subprocess.TimeoutExpired:
                proc.kill()
                self.last_exit = proc.wait()

    def close(self) -> None:
        self._stop()


def _counts_since(screen: FrameScreen, reported: dict[str, int]) -> dict[str, list[object]]:
    new = {k: [n - reported[k], screen.last_drop[k]] for k, n in screen.dropped.items() if n != reported[k]}
    reported.update(screen.dropped)
    return new


def _read_datagrams(udp: socket.socket, pair: socket.socket, screen: FrameScreen) -> None:
    t_s = time.monotonic()
    for _ in range(BATCH):
        try:
            raw = udp.recv(MAX_DATAGRAM)
        except OSError:  # nothing more now; or ICMP port-unreachable while the board is away
            return
        if screen.admit(raw, t_s):
            try:
                pair.send(FRAME + raw)
            except BlockingIOError:  # the parent is behind: as its inbox would, this frame goes
                screen.drop("inbox_full", "the link's reader was behind the screen process")


def _read_pair(pair: socket.socket, screen: FrameScreen) -> bool:
    """The loop's views, newest last; False once the parent has closed its end."""
    while True:
        try:
            message = pair.recv(MAX_MESSAGE)
        except BlockingIOError:
            return True
        except OSError:
            return False
        if not message:
            return False
        if message[:1] == VIEW:
            screen.publish(_view_of(message))


def _send(pair: socket.socket, message: bytes) -> bool:
    try:
        pair.send(message)
    except BlockingIOError:
        return False
    return True


def _report(pair: socket.socket, screen: FrameScreen, reported: dict[str, int]) -> None:
    counts = _counts_since(screen, reported)
    if counts and not _send(pair, COUNTS + json.dumps(counts).encode()):
        for kind, (n, _) in counts.items():
            reported[kind] -= int(str(n))  # not sent: in the next report


def serve(udp: socket.socket, pair: socket.socket) -> None:
    """The child: until the parent shuts its end of the pair (then a last report)."""
    udp.setblocking(False)
    pair.setblocking(False)
    screen = FrameScreen()
    reported = dict(screen.dropped)
    next_report = time.monotonic() + REPORT_S
    while True:
        ready, _, _ = select.select([udp, pair], [], [], REPORT_S)
        if pair in ready and not _read_pair(pair, screen):
            _read_datagrams(udp, pair, screen)  # what arrived before the close is counted too
            _report(pair, screen, reported)
            return
        if udp in ready:
            _read_datagrams(udp, pair, screen)
        now = time.monotonic()
        if now >= next_report:
            next_report = now + REPORT_S
            _report(pair, screen, reported)


def main(argv: list[str]) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    udp = socket.socket(fileno=int(argv[0]))
    pair = socket.socket(fileno=int(argv[1]))
    with contextlib.suppress(BrokenPipeError, ConnectionResetError):
        serve(udp, pair)


if __name__ == "__main__":
    main(sys.argv[1:])
