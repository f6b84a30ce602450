"""The CSV run log: lossless, written from its own thread in batches, on disk within 0.1 s.

The loop thread only appends each row (a `LogRow`, a NamedTuple) to a deque, about 0.1 us;
the writer thread wakes every DRAIN_EVERY_S, or as soon as BATCH_ROWS rows
are waiting (the simulated clock makes rows thousands of times faster than
real time), formats the rows and hands them to the operating system. So a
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
"""

from __future__ import annotations

import collections
import csv
import io
import json
import os
import threading
from pathlib import Path
from typing import Any

from hpsctl.core.errors import HpsctlError
from hpsctl.log.rows import COLUMNS, LogRow
from hpsctl.runtime.outputs import check_writable

FORMAT_TAG = "# hpsctl log v2"  # v2: protocol v2 HELLOs with the station's verdict; v1 logs still replay
FORMAT_PREFIX = "# hpsctl log v"
META_PREFIX = "# meta: "
DRAIN_EVERY_S = 0.05  # half the 0.1 s a kill -9 may cost: the rest is margin for a late wake-up and formatting
BATCH_ROWS = 2048  # this many waiting rows wake the writer before its time
MAX_WAITING_ROWS = 200_000  # a writer this far behind (a disk that stalls) holds back the loop, not the memory

class CsvLog:
    def __init__(self, path: Path, meta: dict[str, Any], option: str = "--log") -> None:
        """`option`: the command-line option the path came from, for the error that names it."""
        self.path = path
        self.rows = 0
        self.error: str | None = None
        check_writable(path, option)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(path, "x", newline="", encoding="utf-8")  # noqa: SIM115
        except OSError as e:
            raise HpsctlError(f"cannot create {path}: {e.strerror or e}; pass a writable path to {option}") from None
        self._file.write(f"{FORMAT_TAG}\n{META_PREFIX}{json.dumps(meta, sort_keys=True)}\n")
        csv.writer(self._file).writerow(COLUMNS)
        self._file.flush()
        self._rows: collections.deque[LogRow] = collections.deque()  # append and popleft are thread-safe
        self._wake = threading.Event()
        self._drained = threading.Event()
        self._closing = False
        self._thread = threading.Thread(target=self._run, name="csv-log", daemon=True)
        self._thread.start()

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
                writer.writerows(batch)
                self._flush(buf)
                buf.seek(0)
                buf.truncate()
                self.rows += len(batch)
            self._drained.set()
            if closing:
                return

    def _flush(self, buf: io.StringIO) -> None:
        if self.error:
            return
        try:
            self._file.write(buf.getvalue())
            self._file.flush()
        except OSError as e:
            self.error = f"log {self.path}: {e.strerror or e} after {self.rows} rows"

    def close(self) -> None:
        self._closing = True
        self._wake.set()
        self._thread.join()
        try:
            self._file.flush()
            os.fsync(self._file.fileno())
        except OSError as e:
            self.error = self.error or f"log {self.path}: {e.strerror or e}"
        self._file.close()
