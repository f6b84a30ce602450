"""`hpsctl run --mcap PATH`: the run's topics recorded live to MCAP, beside the CSV log.

The CSV log stays the source of truth: this file is a view of it for
Foxglove. The loop hands each row to both (a queue put, nothing more);
this recorder's own thread turns rows into messages (hpsctl.log.topics, the
same code as `hpsctl export --mcap`) and writes them. A run that is killed
leaves an MCAP without its summary; `hpsctl export LOG --mcap OUT` makes a
whole one again from the CSV.
"""

from __future__ import annotations

import json
import os
import queue
import threading
import time
from pathlib import Path
from typing import Any

from hpsctl.core.config import Config
from hpsctl.core.errors import HpsctlError
from hpsctl.core.imu import Calibration
from hpsctl.log.rows import LogRow, read_back
from hpsctl.log.topics import TOPICS, TopicBuilder

INSTALL = "pip install -e '.[export]'"
DRAIN_EVERY_S = 0.1


def require_mcap() -> Any:
    try:
        from mcap.writer import Writer
    except ImportError:
        raise HpsctlError(f"--mcap needs the mcap library: {INSTALL}") from None
    return Writer


def start_writer(writer_cls: Any, f: Any, metadata: dict[str, str]) -> tuple[Any, dict[str, int]]:
    """An MCAP writer on `f` with every topic's schema and channel registered: (writer, channel ids)."""
    writer = writer_cls(f)
    writer.start(profile="", library="hpsctl")
    channels = {}
    for topic, schema in TOPICS.items():
        sid = writer.register_schema(name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode())
        channels[topic] = writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)
    writer.add_metadata("hpsctl", metadata)
    return writer, channels


def add_message(writer: Any, channel: int, time_ns: int, sequence: int, data: dict[str, Any]) -> None:
    writer.add_message(channel, log_time=time_ns, publish_time=time_ns, sequence=sequence,
                       data=json.dumps(data, separators=(",", ":")).encode())


class McapRecorder:
    def __init__(self, path: Path, *, config: Config, calibration: Calibration | None, start_ns: int,
                 meta: dict[str, Any]) -> None:
        writer_cls = require_mcap()
        self.path = path
        self.messages = 0
        self.skipped_rows = 0
        self.error: str | None = None
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(path, "xb")  # noqa: SIM115 - closed in close()
        except OSError as e:
            raise HpsctlError(f"cannot create {path}: {e.strerror or e}; pass a writable path to --mcap") from None
        self._writer, self._channels = start_writer(writer_cls, self._file, {"format": "hpsctl run",
                                                                             "meta": json.dumps(meta, sort_keys=True)})
        self._builder = TopicBuilder.for_config(config, calibration, start_ns)
        self._last_t = 0.0
        self._queue: queue.SimpleQueue[LogRow | None] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name="mcap-log", daemon=True)
        self._thread.start()

    def write(self, row: LogRow) -> None:
        """Queue one CSV-log row (the loop thread does no more)."""
        self._queue.put(row)

    def _run(self) -> None:
        # Woken on a cadence, not by each row: a thread that wakes as the loop writes competes for the GIL
        # just when the loop thread wants it.
        while True:
            time.sleep(DRAIN_EVERY_S)
            while True:
                try:
                    row = self._queue.get_nowait()
                except queue.Empty:
                    break
                if row is None:
                    return
                if self.error is None:
                    self._record(row)

    def _record(self, row: LogRow) -> None:
        try:
            read = read_back(row)
            if read is None:
                return
            self._last_t = read.t_s
            for m in self._builder.rows(read):
                self._add(m.topic, m.time_ns, m.data)
        except OSError as e:
            self.error = f"{self.path}: {e.strerror or e} after {self.messages} messages"
        except (ValueError, HpsctlError):  # a row the CSV keeps but no topic can show: the MCAP goes on
            self.skipped_rows += 1

    def _add(self, topic: str, time_ns: int, data: dict[str, Any]) -> None:
        add_message(self._writer, self._channels[topic], time_ns, self.messages, data)
        self.messages += 1

    def close(self) -> None:
        self._queue.put(None)
        self._thread.join()
        try:
            for m in self._builder.finish(self._last_t):
                self._add(m.topic, m.time_ns, m.data)
            self._writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
        except OSError as e:
            self.error = self.error or f"{self.path}: {e.strerror or e}"
        self._file.close()


class Tee:
    """The loop's log: every row to the CSV log and to the MCAP recorder."""

    def __init__(self, *sinks: Any) -> None:
        self.sinks = sinks

    def write(self, row: LogRow) -> None:
        for sink in self.sinks:
            sink.write(row)
