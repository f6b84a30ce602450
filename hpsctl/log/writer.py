"""The CSV run log: lossless, written from its own thread in batches, on disk within 0.1 s.

The loop thread only appends each row (a `LogRow`, a NamedTuple) to a deque, about 0.1 us;
the writer thread wakes every DRAIN_EVERY_S, or as soon as BATCH_ROWS rows
are waiting (the simulated clock makes rows thousands of times faster than
real time), formats the rows and hands them to the operating system. A drain
of APART_ROWS or more (a `--fast` run's), once the log holds APART_AFTER_ROWS,
is formatted by a child process
(log/format_process.py: off the loop's GIL, the same bytes), and written here
like any other; a child that cannot format it leaves it to this thread. So a
row is in the kernel's page cache, safe from a kill -9 of hpsctl, at most
DRAIN_EVERY_S plus one batch's formatting after it was written, and the
writer wakes 20 times a second instead of once per row.

Layout (docs/log-format.md): two `#` comment lines (a format tag, then the
config, versions and run settings as JSON, which replay needs), one header
row, then one row per event. `kind` says what a row is: `imu` (one received
sample, raw counts and board time, with the estimate after it), `cmd` (one
command sent), `hello` / `status` (the board's frame, hex in `detail`), and
`event` (link and loop events, text in `detail`). Columns that do not apply
to a kind are empty. Only frames the station accepted are logged as rows
(a forged or unverifiable one is an event), so replay needs no key.

A write that fails (a full disk, an I/O error) or a file that vanishes (its
directory removed) stops the log there: the file is cut back to its last
whole row, `rows` counts the rows it holds, `rows_lost` those it could not
keep, `error` says why, and the loop goes on controlling. The header is
written whole, or the run does not start.
"""

from __future__ import annotations

import collections
import contextlib
import csv
import errno
import io
import json
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hpsctl.core.errors import HpsctlError
from hpsctl.log.format_process import RowFormatter
from hpsctl.log.rows import COLUMNS, LogRow
from hpsctl.platform.deadline_guard import DeadlineGuard, guarded
from hpsctl.platform.outputs import check_writable, is_stream
from hpsctl.platform.threads import NamedThread

__all__ = ["FORMAT_PREFIX", "FORMAT_TAG", "META_PREFIX", "CsvLog", "LogFile", "create", "reason"]

FORMAT_TAG = "# hpsctl log v2"  # v2: protocol v2 HELLOs with the station's verdict; v1 logs still replay
FORMAT_PREFIX = "# hpsctl log v"
META_PREFIX = "# meta: "
DRAIN_EVERY_S = 0.05  # half the 0.1 s a kill -9 may cost: the rest is margin for a late wake-up and formatting
BATCH_ROWS = 2048  # this many waiting rows wake the writer before its time
GUARDED_ROWS = 16  # rows formatted at a time between the loop's deadlines: about 0.1 ms
APART_ROWS = 128  # a drain this long (a --fast run's: hundreds; a real-time one's: about 10) is formatted apart
# ... once the log holds this many rows (40 simulated s): a short run is done before a child would have started (a
# new interpreter: 0.05 s of CPU idle, seconds on a machine with four CPU hogs, which the run's end would wait for)
APART_AFTER_ROWS = 8192
MAX_WAITING_ROWS = 200_000  # a writer this far behind (a disk that stalls) holds back the loop, not the memory


class LogFile:
    """A new file whose every write reaches the operating system whole, or fails saying how far it got.

    Unbuffered, so `size` is what the OS took: a log that fails part-way knows where its last whole row ends.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.size = 0
        self._stream = is_stream(path)
        new = 0 if self._stream else os.O_CREAT | os.O_EXCL  # a device or FIFO is written as it is
        self._fd = os.open(path, os.O_WRONLY | new | getattr(os, "O_CLOEXEC", 0), 0o666)

    def _write_some(self, data: memoryview) -> int:
        return os.write(self._fd, data)

    def write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            n = self._write_some(view)  # a short write on a nearly full disk: the next one raises ENOSPC
            if n <= 0:
                raise OSError(errno.EIO, "the write made no progress")
            self.size += n
            view = view[n:]

    def tell(self) -> int:
        return self.size

    def flush(self) -> None:
        """Nothing is buffered here (the MCAP writer calls it)."""

    def cut_to(self, size: int) -> None:
        """Drop everything after `size` bytes (a row or chunk cut short by a failed write)."""
        os.ftruncate(self._fd, size)
        os.lseek(self._fd, size, os.SEEK_SET)
        self.size = size

    def sync(self) -> None:
        if not self._stream:  # a pipe or terminal has no disk to reach
            os.fsync(self._fd)

    def vanished(self) -> bool:
        """The file was deleted, or its directory removed, since it was opened: what is written is lost."""
        return os.fstat(self._fd).st_nlink == 0

    def close(self) -> None:
        os.close(self._fd)


def reason(e: OSError) -> str:
    return e.strerror or str(e) or type(e).__name__


def create(path: Path, header: bytes, option: str, opener: Callable[[Path], LogFile]) -> LogFile:
    """A new file at `path` holding `header`, on disk; or one line saying why not (and no file left)."""
    check_writable(path, option)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        f = opener(path)
    except OSError as e:
        raise HpsctlError(f"cannot create {path}: {reason(e)}; pass a writable path to {option}") from None
    try:
        f.write(header)
        f.sync()
    except OSError as e:
        f.close()
        path.unlink(missing_ok=True)
        raise HpsctlError(f"cannot write the header of {path} ({reason(e)}, {f.size} of {len(header)} bytes): "
                          f"nothing was started; free some space or pass another path to {option}") from None
    return f


class CsvLog(contextlib.AbstractContextManager["CsvLog"]):
    def __init__(self, path: Path, meta: dict[str, Any], option: str = "--log", *,
                 opener: Callable[[Path], LogFile] = LogFile, guard: DeadlineGuard | None = None) -> None:
        """`option`: the command-line option the path came from, for the error that names it; `opener`: how
        the file is made (a test's file that fills up); `guard`: the loop's deadlines, kept clear of while
        formatting (csv's writerows holds the GIL for a whole batch)."""
        self._guard = guard
        self.path = path
        self.rows = 0  # rows in the file (written by the writer thread only)
        self.rows_lost = 0  # rows queued after the log failed: not in the file
        self.error: str | None = None  # why the log stopped, once it has
        self.failed_at: float | None = None  # time.monotonic() of the failure
        head = io.StringIO()
        head.write(f"{FORMAT_TAG}\n{META_PREFIX}{json.dumps(meta, sort_keys=True)}\n")
        csv.writer(head).writerow(COLUMNS)
        self._file = create(path, head.getvalue().encode("utf-8"), option, opener)
        self._rows: collections.deque[LogRow] = collections.deque()  # append and popleft are thread-safe
        self._wake = threading.Event()
        self._drained = threading.Event()
        self._closing = False
        self._formatter = RowFormatter()  # its process started at the first drain formatted apart
        self._thread = NamedThread(target=self._run, name="csv-log", daemon=True)
        self._thread.start()

    @property
    def warning(self) -> str | None:
        """The one line a user reads when the log stopped; None while it is whole."""
        if self.error is None:
            return None
        return (f"the log {self.path} stopped after {self.rows} rows: {self.error}; control goes on, "
                "the rows from then on are not kept")

    def write(self, row: LogRow) -> None:
        """Queue one row (the loop thread never touches the file)."""
        rows = self._rows
        rows.append(row)
        if len(rows) >= BATCH_ROWS:
            self._wake.set()
            if len(rows) >= MAX_WAITING_ROWS:
                self._drained.clear()
                self._drained.wait(1.0)

    def _run(self) -> None:
        buf = io.StringIO()
        writer = csv.writer(buf)
        rows, wake, popleft = self._rows, self._wake, self._rows.popleft
        while True:
            wake.wait(DRAIN_EVERY_S)
            wake.clear()
            closing = self._closing  # read before draining: every row written before close() is taken
            n = len(rows)
            while n:
                batch = [popleft() for _ in range(min(n, BATCH_ROWS))]
                n -= len(batch)
                if self.error is not None:
                    self.rows_lost += len(batch)
                    continue
                apart = len(batch) >= APART_ROWS and self.rows >= APART_AFTER_ROWS
                data = self._formatter.format(batch) if apart else None
                if data is None:
                    for k in range(0, len(batch), GUARDED_ROWS):
                        with guarded(self._guard):
                            writer.writerows(batch[k:k + GUARDED_ROWS])
                    data = buf.getvalue().encode("utf-8")
                    buf.seek(0)
                    buf.truncate()
                self._put(batch, data)
            if self.error is None:
                self._check_still_there()
            self._drained.set()
            if closing:
                return

    def _put(self, batch: list[LogRow], data: bytes) -> None:
        f = self._file
        start = f.size
        try:
            f.write(data)
        except OSError as e:
            kept = _whole_rows(batch, f.size - start)
            self._fail(reason(e), cut_to=start + kept[1], kept=kept[0], lost=len(batch) - kept[0])
            return
        self.rows += len(batch)

    def _check_still_there(self) -> None:
        try:
            gone = self._file.vanished()
        except OSError as e:
            self._fail(reason(e))
            return
        if gone:
            self._fail("the file was deleted (or its directory removed) while the run wrote it")

    def _fail(self, why: str, *, cut_to: int | None = None, kept: int = 0, lost: int = 0) -> None:
        if cut_to is not None:
            with contextlib.suppress(OSError):  # a device that fails this too: replay skips the cut last row
                self._file.cut_to(cut_to)  # the file ends with a whole row: it replays as it is
        self.rows += kept
        self.rows_lost += lost
        self.failed_at = time.monotonic()
        self.error = why

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._closing = True
        self._wake.set()
        self._thread.join()
        self._formatter.close()
        if self.error is None:
            try:
                self._file.sync()
            except OSError as e:
                self._fail(reason(e))
        self._file.close()


def _whole_rows(batch: list[LogRow], written: int) -> tuple[int, int]:
    """How many of `batch`'s rows, and how many bytes, fit whole in the first `written` bytes of its text."""
    buf = io.StringIO()
    writer = csv.writer(buf)
    size = 0
    for k, row in enumerate(batch):
        writer.writerow(row)
        n = len(buf.getvalue().encode("utf-8"))
        buf.seek(0)
        buf.truncate()
        if size + n > written:
            return k, size
        size += n
    return len(batch), size
