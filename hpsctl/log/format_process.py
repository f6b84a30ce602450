"""The CSV log's rows formatted in a process of its own: the text of a `--fast` run's rows made off the loop's GIL.

A row's text is mostly `float.__repr__` (the shortest text that reads back the same float: what keeps replay
exact), dense C that holds the GIL: in the loop's process the log writer's thread took a quarter of a `--fast`
run's instructions, and on two cores every thread of one process shares one GIL (docs/benchmarks.md, "The log's
rows formatted apart"). Here the writer thread hands a batch of rows to a child as one `marshal` message (the
rows as plain tuples: floats as their 8 bytes, ints, strings, None) and gets back the batch's CSV bytes, which
the child made with the same `csv.writer` the writer uses: the same bytes. The writer still writes them itself,
so every way the log keeps its rows (a full disk, a vanished file, the rows lost counted and said) is the
writer's, unchanged; this module only makes text.

A batch the child cannot take (a value `marshal` does not carry, such as an enum) is formatted in the writer's
own thread, and so is every batch once the child has failed (it could not start, it died, it answered
something that is not a batch's text): no row is lost or reordered, the run is only slower. The child runs in a
session of its own and ignores SIGINT (a Ctrl-C is the parent's to handle, and the last rows must still be
formatted), and ends when its input closes: the writer closed it, or died.
"""

from __future__ import annotations

import contextlib
import csv
import io
import marshal
import os
import select
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import IO, Any

__all__ = ["RowFormatter", "main", "serve"]

_LENGTH = 8  # a message's length, little-endian, before its bytes
STOP_WAIT_S = 1.0
ANSWER_WAIT_S = 10.0  # a batch sent and its text back: a child started on a machine with four CPU hogs takes seconds


def _read_exactly(stream: IO[bytes], n: int) -> bytes:
    data = stream.read(n)
    if data is None or len(data) != n:
        raise EOFError("the formatting process ended")
    return data


def _wait_for(fd: int, *, write: bool, deadline: float) -> None:
    left = deadline - time.monotonic()
    ready = select.select([], [fd], [], max(0.0, left))[1] if write else select.select([fd], [], [], max(0.0, left))[0]
    if not ready:
        raise TimeoutError("the formatting process did not answer")


def _exchange(to_child: int, from_child: int, message: bytes, deadline: float) -> bytes:
    """One message to the child and its answer, over non-blocking pipes: a child that stops (stopped, stuck, out of
    memory) costs the writer `ANSWER_WAIT_S`, never the run's end."""
    out = memoryview(len(message).to_bytes(_LENGTH, "little") + message)
    while out:
        try:
            out = out[os.write(to_child, out):]
        except BlockingIOError:
            _wait_for(to_child, write=True, deadline=deadline)
    answer = bytearray()
    need = _LENGTH
    while len(answer) < need:
        try:
            chunk = os.read(from_child, max(need - len(answer), 1 << 16))
        except BlockingIOError:
            _wait_for(from_child, write=False, deadline=deadline)
            continue
        if not chunk:
            raise EOFError("the formatting process ended")
        answer += chunk
        if need == _LENGTH and len(answer) >= _LENGTH:
            need = _LENGTH + int.from_bytes(answer[:_LENGTH], "little")
    if len(answer) != need:
        raise EOFError("the formatting process answered more than it was asked")
    return bytes(answer[_LENGTH:])


def _write_message(stream: IO[bytes], data: bytes) -> None:
    stream.write(len(data).to_bytes(_LENGTH, "little"))
    stream.write(data)
    stream.flush()


def _read_message(stream: IO[bytes]) -> bytes:
    return _read_exactly(stream, int.from_bytes(_read_exactly(stream, _LENGTH), "little"))


class RowFormatter:
    """The writer thread's handle on the child: a batch of rows in, its CSV bytes out, or None (format it here)."""

    def __init__(self) -> None:
        self._proc: subprocess.Popen[bytes] | None = None
        self.failed = False  # the child could not start, or ended: batches are formatted in the writer from then on
        self.batches = 0  # batches the child formatted

    @property
    def pid(self) -> int | None:
        return None if self._proc is None else self._proc.pid

    def _start(self) -> subprocess.Popen[bytes]:
        root = str(Path(__file__).resolve().parents[2])  # the hpsctl this process runs, whatever the child's cwd
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(x for x in (root, os.environ.get("PYTHONPATH")) if x))
        proc = subprocess.Popen([sys.executable, "-m", "hpsctl.log.format_process"], stdin=subprocess.PIPE,
                                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=env, bufsize=0,
                                close_fds=True, start_new_session=True)  # a Ctrl-C is the parent's alone
        self._proc = proc
        assert proc.stdin is not None and proc.stdout is not None
        os.set_blocking(proc.stdin.fileno(), False)
        os.set_blocking(proc.stdout.fileno(), False)
        return proc

    def format(self, rows: Sequence[tuple[Any, ...]]) -> bytes | None:
        """`rows`' CSV bytes, made by the child; None when the child cannot make them (the caller formats them)."""
        if self.failed:
            return None
        try:
            message = marshal.dumps(list(map(tuple, rows)))  # a NamedTuple is not marshalled: its plain tuple is
        except ValueError:  # a value marshal does not carry (an enum, a numpy float): this batch formatted here
            return None
        try:
            proc = self._proc or self._start()
            assert proc.stdin is not None and proc.stdout is not None
            data = _exchange(proc.stdin.fileno(), proc.stdout.fileno(), message, time.monotonic() + ANSWER_WAIT_S)
        except (OSError, EOFError, ValueError):  # TimeoutError is an OSError
            self.failed = True
            self.close()
            return None
        self.batches += 1
        return data

    def close(self) -> None:
        """End the child (its input closed: it ends at once) and wait for it."""
        proc, self._proc = self._proc, None
        if proc is None:
            return
        for stream in (proc.stdin, proc.stdout):
            if stream is not None:
                with contextlib.suppress(OSError):
                    stream.close()
        if self.failed:  # it may be stopped or stuck: it is not waited for
            proc.kill()
        try:
            proc.wait(timeout=STOP_WAIT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def serve(inp: IO[bytes], out: IO[bytes]) -> None:
    """The child: each message a marshalled list of rows, each answer their CSV bytes, until the input ends."""
    buf = io.StringIO()
    writer = csv.writer(buf)
    while True:
        try:
            rows = marshal.loads(_read_message(inp))
        except EOFError:
            return
        writer.writerows(rows)
        _write_message(out, buf.getvalue().encode("utf-8"))
        buf.seek(0)
        buf.truncate()


def main() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    with contextlib.suppress(BrokenPipeError):
        serve(sys.stdin.buffer, sys.stdout.buffer)


if __name__ == "__main__":
    main()
