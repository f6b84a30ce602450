"""`hpsctl export LOG --plotjuggler OUT.csv`: the log's topics as one CSV PlotJuggler's loader reads as it is.

The raw log is sparse and mixed: `seq` holds the IMU's 8-bit counter on `imu` rows and the command's 32-bit one
on `cmd` rows, IMU values are raw counts, STATUS and HELLO rows are hex. This CSV is made from the MCAP topics
instead (hpsctl.log.topics, the same messages `export --mcap` writes): one row per message, one column per
field, named `/topic/field/subfield` (the IMU in rad/s and m/s², STATUS decoded into `/link`), so every
column is one series of one quantity. PlotJuggler's CSV loader (plotjuggler_plugins/DataLoadCSV/csv_parser.cpp)
takes the first line as the header, skips empty cells, so a column has points only at its own messages, and
keeps a text column (`/roll/state`, `/events/message`) as a string series. Its MCAP loader flattens a JSON
message into `topic/field/subfield` series (nlohmann_parsers.cpp), the same names: docs/plotjuggler-layout.xml
serves either file. The time column, `time_s`, is each message's log time in seconds since 1970 (UTC), as
in the MCAP.
"""

from __future__ import annotations

import csv
from collections.abc import Iterable, Iterator
from typing import Any, TextIO

from hpsctl.log.topics import TOPICS, Message

__all__ = ["columns", "write"]

TIME_COLUMN = "time_s"
# Constant per run (frame names, the event source) or carried by the time column: not series.
NOT_SERIES = {"timestamp", "frame_id", "parent_frame_id", "child_frame_id", "name", "file", "line"}
TEXT_SERIES = {"/roll/state", "/fins/state", "/events/message"}


def _leaves(prefix: str, schema: dict[str, Any]) -> Iterator[str]:
    for key, sub in schema.get("properties", {}).items():
        if key in NOT_SERIES:
            continue
        name = f"{prefix}/{key}"
        kind = sub.get("type")
        if kind == "object":
            yield from _leaves(name, sub)
        elif kind == "array":
            yield from (f"{name}[{i}]" for i in range(sub.get("maxItems", 0)))
        elif kind in ("number", "integer", "boolean") or "oneOf" in sub or name in TEXT_SERIES:
            yield name


def columns() -> list[str]:
    """The CSV's header: the time, then every topic's fields in the schemas' order."""
    return [TIME_COLUMN, *(name for topic, schema in TOPICS.items() for name in _leaves(topic, schema))]


def _values(prefix: str, data: dict[str, Any], out: dict[str, str]) -> None:
    for key, value in data.items():
        if key in NOT_SERIES:
            continue
        name = f"{prefix}/{key}"
        if isinstance(value, dict):
            _values(name, value, out)
        elif isinstance(value, list):
            out.update((f"{name}[{i}]", repr(float(v))) for i, v in enumerate(value) if isinstance(v, (int, float)))
        elif isinstance(value, bool):
            out[name] = "1" if value else "0"
        elif isinstance(value, (int, float)):
            out[name] = repr(value)
        elif isinstance(value, str) and name in TEXT_SERIES:
            out[name] = value


def write(messages: Iterable[Message], f: TextIO) -> int:
    """Write the header and one row per message; the number of rows."""
    header = columns()
    index = {name: k for k, name in enumerate(header)}
    writer = csv.writer(f, lineterminator="\n")
    writer.writerow(header)
    rows = 0
    for m in messages:
        values: dict[str, str] = {}
        _values(m.topic, m.data, values)
        if not values:  # a drawing (/hull_shape): nothing to plot
            continue
        cells = [""] * len(header)
        cells[0] = f"{m.time_ns // 1_000_000_000}.{m.time_ns % 1_000_000_000:09d}"
        for name, text in values.items():
            k = index.get(name)
            if k is not None:
                cells[k] = text
        writer.writerow(cells)
        rows += 1
    return rows
