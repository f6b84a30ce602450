"""The CSV run log: lossless, written from its own thread, flushed every 100 ms.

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

import csv
import io
import json
import os
import queue
import threading
import time
from pathlib import Path
from typing import Any

from .errors import HpsctlError
from .outputs import check_writable

FORMAT_TAG = "# hpsctl log v2"  # v2: protocol v2 HELLOs with the station's verdict; v1 logs still replay
FORMAT_PREFIX = "# hpsctl log v"
META_PREFIX = "# meta: "
COLUMNS = ("host_time_s", "kind", "board_time_us", "seq",
           "ax_raw", "ay_raw", "az_raw", "gx_raw", "gy_raw", "gz_raw",
           "roll_deg", "roll_rate_dps", "rate_setpoint_dps", "delta_deg",
           "port_deg", "starboard_deg", "state", "true_roll_deg", "detail")
FLUSH_EVERY_S = 0.1

Row = tuple[Any, ...]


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
        self._queue: queue.SimpleQueue[Row | None] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name="csv-log", daemon=True)
        self._thread.start()

    def write(self, row: Row) -> None:
        """Queue one row (the loop thread never touches the file)."""
        self._queue.put(row)

    def _run(self) -> None:
        buf = io.StringIO()
        writer = csv.writer(buf)
        last_flush = time.monotonic()
        done = False
        while not done:
            try:
                item = self._queue.get(timeout=FLUSH_EVERY_S)
            except queue.Empty:
                item = ()
            batch = []
            while True:
                if item is None:
                    done = True
                    break
                if item:
                    batch.append(item)
                try:
                    item = self._queue.get_nowait()
                except queue.Empty:
                    break
            if batch:
                writer.writerows(batch)
                self.rows += len(batch)
            now = time.monotonic()
            if buf.tell() and (done or now - last_flush >= FLUSH_EVERY_S):
                self._flush(buf)
                buf.seek(0)
                buf.truncate()
                last_flush = now

    def _flush(self, buf: io.StringIO) -> None:
        if self.error:
            return
        try:
            self._file.write(buf.getvalue())
            self._file.flush()
        except OSError as e:
            self.error = f"log {self.path}: {e.strerror or e} after {self.rows} rows"

    def close(self) -> None:
        self._queue.put(None)
        self._thread.join()
        try:
            self._file.flush()
            os.fsync(self._file.fileno())
        except OSError as e:
            self.error = self.error or f"log {self.path}: {e.strerror or e}"
        self._file.close()
