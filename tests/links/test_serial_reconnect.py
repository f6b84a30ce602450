"""A serial link across a replug, on real pseudo-terminals: what the old board's stream left unfinished is not
the new board's."""

from __future__ import annotations

import fcntl
import os
import pty
import struct
import termios
from pathlib import Path

from hpsctl.core import protocol as p
from hpsctl.links.serial import SerialLink
from tests.conftest import wait_until
from tests.vectors.generate import hello


def _unread(fd: int) -> int:
    """Bytes waiting in a pty's input queue (FIONREAD on its slave end)."""
    return int(struct.unpack("i", fcntl.ioctl(fd, termios.FIONREAD, b"\0\0\0\0"))[0])


def test_a_frame_the_unplugged_board_cut_off_does_not_spoil_the_next_boards_first(tmp_path: Path) -> None:
    """The reader took the head of a frame, and the board was gone before its tail (a pty's hangup drops what
    was unread, as a pulled cable does). The board that then appears under the name starts its stream afresh:
    its first frame, the HELLO that answers the host's first OPEN, arrives whole. The head kept from the old
    stream used to join it, and the frame was lost (test_link_faults' random kills: one run in thirty stayed
    in its first board session)."""
    device = tmp_path / "ttyACM0"
    old_master, old_slave = pty.openpty()
    os.symlink(os.ttyname(old_slave), device)
    frame = p.encode_hello(hello(challenge=7))
    wire = p.cobs_frame(frame)
    link = SerialLink(str(device), retry_s=0.01)
    link.open()
    new_master = new_slave = -1
    try:
        os.write(old_master, wire[:5])
        wait_until(lambda: _unread(old_slave) == 0, what="the reader taking the frame's head")
        os.close(old_slave)
        os.close(old_master)  # the board is gone: the link sees the hangup
        wait_until(lambda: any(e.kind == "lost" for e in link.take_events()), what="the link losing the board")
        new_master, new_slave = pty.openpty()
        replaced = tmp_path / "next"
        os.symlink(os.ttyname(new_slave), replaced)
        os.replace(replaced, device)
        wait_until(lambda: link.reconnects == 1, what="the link opening the new board's port")
        os.write(new_master, wire)
        arrived: list[bytes] = []

        def first_frame() -> bool:
            arrived.extend(f for _, f in link.poll())
            return bool(arrived)

        wait_until(first_frame, what="the new board's first frame")
    finally:
        link.close()
        for fd in (new_master, new_slave):
            if fd >= 0:
                os.close(fd)
    assert arrived == [frame]
    assert link.resyncs == 0  # the cut frame's head went with its stream, not as garbage in the new one
