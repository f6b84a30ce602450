"""The UDP link's screen process (links/screen_process.py), with real sockets and real processes: the board's frames
reach the loop, the bad ones are judged in the child and counted in the link's screen, a child that dies is
started again, a Ctrl-C leaves it running, and it ends with its parent."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from hpsctl.core import protocol as p
from hpsctl.core.screen import FrameScreen, ScreenView
from hpsctl.links.udp import UdpLink
from tests.conftest import STAY_UNTIL_KILLED, process_ended, wait_until

pytestmark = pytest.mark.skipif(os.name != "posix", reason="the screen process needs POSIX (pass_fds)")


@contextmanager
def _board_and_link() -> Iterator[tuple[socket.socket, tuple[str, int], UdpLink]]:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as board:
        board.bind(("127.0.0.1", 0))
        board.settimeout(10.0)
        link = UdpLink("127.0.0.1", board.getsockname()[1])
        try:
            link.open()
            link.send(p.encode_open(1))
            host = board.recvfrom(2048)[1]
            yield board, host, link
        finally:
            link.close()


def _imu(seq: int) -> bytes:
    return p.encode_imu([p.ImuSample(seq & 0xFF, 1000 + 600 * seq, 0, 0, 0, 0, 0, 16384)])


def _exchange(board: socket.socket, host: tuple[str, int], link: UdpLink, seqs: range) -> list[bytes]:
    """Each frame of `seqs` after a CRC-damaged one; what reached the loop."""
    got: list[bytes] = []

    def arrived() -> bool:
        got.extend(raw for _, raw in link.poll())
        return len(got) >= len(seqs)

    for seq in seqs:
        board.sendto(b"\x02 not a frame at all", host)
        board.sendto(_imu(seq), host)
    wait_until(arrived)
    return got


def _child_pid(link: UdpLink) -> int:
    process = link._process
    assert process is not None and process._proc is not None
    return process._proc.pid


def test_frames_are_judged_in_the_child_and_counted_in_the_links_screen(monkeypatch: pytest.MonkeyPatch) -> None:
    def not_here(*_: object) -> None:
        raise AssertionError("judged on the loop's process")

    monkeypatch.setattr(FrameScreen, "_judge", not_here)  # this process's screens only: the child imports its own
    with _board_and_link() as (board, host, link):
        got = _exchange(board, host, link, range(20))
        wait_until(lambda: link.screen.dropped["crc"] >= 20)  # the child's counts come every 50 ms
    assert got == [_imu(seq) for seq in range(20)]
    assert link.screen.dropped["crc"] == 20 and "CRC" in link.screen.last_drop["crc"]
    assert link.screen_restarts == 0


def test_the_loops_board_session_reaches_the_child() -> None:
    """Keyed: the child knows the adopted board session from the loop's view, so a frame tagged with another key is
    refused there (as forged) and the board's own pass."""
    key, nonce = bytes(range(16)), 0x1234ABCD

    def imu(seq: int, with_key: bytes) -> bytes:
        sample = p.ImuSample(seq, 2000 + 600 * seq, 0, 0, 0, 0, 0, 16384)
        return p.encode_imu([sample], key=with_key, nonce=nonce)

    with _board_and_link() as (board, host, link):
        link.screen.publish(ScreenView(key=key, nonce=nonce, t_us=1000, epoch=0, challenge=5))  # the loop's call
        got: list[bytes] = []
        for seq in range(5):
            board.sendto(imu(seq, bytes(16)), host)
            board.sendto(imu(seq, key), host)

        def arrived() -> bool:
            got.extend(raw for _, raw in link.poll())
            return len(got) >= 5 and link.screen.dropped["forged"] >= 5

        wait_until(arrived)
    assert got == [imu(seq, key) for seq in range(5)] and link.screen.dropped["forged"] == 5


def test_a_ctrl_c_leaves_the_child_running_and_a_child_that_dies_is_started_again() -> None:
    with _board_and_link() as (board, host, link):
        child = _child_pid(link)
        assert os.getpgid(child) != os.getpgid(0)  # a Ctrl-C at the terminal does not reach it
        assert _exchange(board, host, link, range(5)) == [_imu(seq) for seq in range(5)]
        os.kill(child, signal.SIGINT)  # nor does one sent to it alone end it
        assert _exchange(board, host, link, range(5, 10)) == [_imu(seq) for seq in range(5, 10)]
        assert link.screen_restarts == 0 and _child_pid(link) == child
        os.kill(child, signal.SIGKILL)
        said: list[str] = []

        def restarted() -> bool:
            said.extend(e.text for e in link.take_events() if "screen process" in e.text)
            return bool(said)

        wait_until(restarted)
        assert said == [f"UDP: the screen process ended (exit status {-signal.SIGKILL}) and was started again"]
        assert link.screen_restarts == 1 and _child_pid(link) != child
        assert _exchange(board, host, link, range(10, 15)) == [_imu(seq) for seq in range(10, 15)]


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads process states in /proc")
def test_the_child_ends_with_its_parent() -> None:
    code = ("import socket, sys, time\n"
            "from hpsctl.links.udp import UdpLink\n"
            "b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); b.bind(('127.0.0.1', 0))\n"
            "link = UdpLink('127.0.0.1', b.getsockname()[1]); link.open()\n"
            "print(link._process._proc.pid, flush=True)\n" + STAY_UNTIL_KILLED)
    parent = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert parent.stdout is not None
        child = int(parent.stdout.readline())
        assert not process_ended(child)
        parent.kill()  # kill -9: nothing of the parent's runs, its end of the pair closes with it
        parent.wait(timeout=10)
        wait_until(lambda: process_ended(child))
    finally:
        if parent.poll() is None:
            parent.kill()


def test_without_a_screen_process_the_reader_thread_screens_and_says_so(monkeypatch: pytest.MonkeyPatch) -> None:
    def unsupported(*_: object) -> None:
        raise OSError(93, "Protocol not supported")  # macOS has no seqpacket pairs

    monkeypatch.setattr(socket, "socketpair", unsupported)
    with _board_and_link() as (board, host, link):
        assert link._process is None
        assert _exchange(board, host, link, range(5)) == [_imu(seq) for seq in range(5)]
        assert link.screen.dropped["crc"] == 5  # counted on this process's reader thread, at once
        events = [e.text for e in link.take_events()]
    assert any("screened on the reader thread" in e and "Protocol not supported" in e for e in events), events
