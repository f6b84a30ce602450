"""`hpsctl export LOG`: a log (or a serial-monitor capture) in the formats other tools read.

MCAP (Foxglove; the topics of hpsctl.log.topics), a pandas DataFrame
(`read_log`), Parquet, and a PlotJuggler CSV of the topics. The CSV log stays the source
of truth: an export never changes it, and a file it writes appears only
once it is whole (written beside it, then renamed).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from hpsctl.core.config import Config, build_config, upgrade_recorded
from hpsctl.core.errors import HpsctlError, install_command
from hpsctl.core.imu import Calibration, calibration_from_record
from hpsctl.log.mcap_writer import add_message, require_mcap, start_writer
from hpsctl.log.reader import LogInfo, detect, open_rows, pandas_or_hint, read_log
from hpsctl.log.rows import ReadRow
from hpsctl.log.topics import TOPICS, Message, TopicBuilder, start_ns_of
from hpsctl.platform.outputs import output, whole

__all__ = ["Exported", "export_mcap", "export_parquet", "export_plotjuggler", "export_tlog", "messages"]


@dataclass
class Exported:
    path: Path
    messages: dict[str, int] = field(default_factory=dict)
    note: str | None = None  # the asked-for path existed: `path` is the next free name
    notes: list[str] = field(default_factory=list)  # what the reader found: settings it upgraded, damaged rows


def _findings(info: LogInfo) -> list[str]:
    notes = list(info.notes)
    if info.bad_lines:
        shown = ", ".join(str(n) for n in info.bad_lines[:10]) + (" ..." if len(info.bad_lines) > 10 else "")
        notes.append(f"skipped {len(info.bad_lines)} unreadable row(s): line {shown}")
    return notes


def _output(out: Path, option: str, force: bool) -> tuple[Path, str | None]:
    t = output(out, option, force=force)
    return t.path, t.note


def _recorded(info: LogInfo) -> tuple[Config, Calibration | None]:
    """The config and calibration the log recorded, as replay reads them; defaults without."""
    recorded = info.meta.get("config")
    config = build_config()
    if isinstance(recorded, dict):
        info.notes.extend(upgrade_recorded(recorded))
        try:
            config = build_config(recorded, (), "recorded config")
        except HpsctlError as e:
            info.notes.append(f"the log's recorded config does not load ({e}): exporting with hpsctl's defaults")
    data = info.meta.get("calibration")
    return config, calibration_from_record(data, "the log's recorded calibration") if data else None


def messages(path: Path, *, rescale_gyro: bool = True) -> tuple[LogInfo, Iterator[Message]]:
    """Every topic message of a log, in log order."""
    info, rows = open_rows(path, rescale_gyro=rescale_gyro, parallel=False)
    first = next(rows, None)
    if first is None:
        raise HpsctlError(f"log {path} holds no rows to export" + (
            f" ({len(info.bad_lines)} unreadable)" if info.bad_lines else ""))
    config, calibration = _recorded(info)
    builder = TopicBuilder.for_config(config, calibration, start_ns_of(info.meta))

    def stream() -> Iterator[Message]:
        last: ReadRow = first
        yield from builder.rows(first)
        for row in rows:
            last = row
            yield from builder.rows(row)
        yield from builder.finish(last.t_s)

    return info, stream()


def export_mcap(path: Path, out: Path, *, rescale_gyro: bool = True, force: bool = False,
                progress: Callable[[float], None] | None = None) -> Exported:
    """The log's topics as an MCAP; `progress(share)` of the log read, now and then."""
    writer_cls = require_mcap()
    detect(path)  # a bad input is named before anything is written
    target, note = _output(out, "--mcap", force)
    info, stream = messages(path, rescale_gyro=rescale_gyro)
    result = Exported(target, {topic: 0 for topic in TOPICS}, note)
    try:
        with whole(target) as partial, open(partial, "wb") as f:
            writer, channels = start_writer(writer_cls, f, {"source": str(path), "format": info.format,
                                                            "meta": json.dumps(info.meta, sort_keys=True)})
            counts = result.messages
            for k, m in enumerate(stream):
                n = counts[m.topic]
                add_message(writer, channels[m.topic], m.time_ns, n, m.data)
                counts[m.topic] = n + 1
                if progress is not None and k & 4095 == 0:
                    progress(info.bytes_read / max(1, info.size_bytes))
            writer.finish()
    except OSError as e:
        raise HpsctlError(f"cannot write {target}: {e.strerror or e}; pass another --mcap path") from None
    result.notes = _findings(info)
    return result


def export_tlog(path: Path, out: Path, *, rescale_gyro: bool = True, force: bool = False) -> Exported:
    """The log as a MAVLink .tlog (hpsctl.log.mavlink): what `run --mavlink` would have sent."""
    from hpsctl.log.mavlink import write_tlog

    detect(path)
    target, note = _output(out, "--tlog", force)
    info, rows = open_rows(path, rescale_gyro=rescale_gyro, parallel=False)
    config, _ = _recorded(info)
    try:
        with whole(target) as partial, open(partial, "wb") as f:
            counts = write_tlog(rows, f, config=config, start_us=start_ns_of(info.meta) // 1000)
    except OSError as e:
        raise HpsctlError(f"cannot write {target}: {e.strerror or e}; pass another --tlog path") from None
    if not counts:
        raise HpsctlError(f"log {path} holds no rows a MAVLink message can show")
    return Exported(target, counts, note, _findings(info))


# -- pandas ----------------------------------------------------------------------------
def export_parquet(path: Path, out: Path, *, rescale_gyro: bool = True, force: bool = False) -> Exported:
    pandas_or_hint()
    try:
        import pyarrow  # noqa: F401 - pandas' Parquet engine
    except ImportError:
        raise HpsctlError(f"--parquet needs pyarrow: {install_command('parquet')}") from None
    detect(path)
    target, note = _output(out, "--parquet", force)
    df = read_log(path, rescale_gyro=rescale_gyro)
    try:
        with whole(target) as partial:
            df.to_parquet(partial, engine="pyarrow", index=False)
    except OSError as e:
        raise HpsctlError(f"cannot write {target}: {e.strerror or e}; pass another --parquet path") from None
    return Exported(target, {"rows": len(df)}, note, [f"skipped {len(df.attrs['bad_lines'])} unreadable row(s)"]
                    if df.attrs["bad_lines"] else [])



# -- PlotJuggler -------------------------------------------------------------------------
def export_plotjuggler(path: Path, out: Path, *, rescale_gyro: bool = True, force: bool = False) -> Exported:
    """The log's topics as one CSV, a series per column (hpsctl.log.plotjuggler)."""
    from hpsctl.log import plotjuggler

    detect(path)
    target, note = _output(out, "--plotjuggler", force)
    info, stream = messages(path, rescale_gyro=rescale_gyro)
    try:
        with whole(target) as partial, open(partial, "w", encoding="utf-8", newline="") as f:
            rows = plotjuggler.write(stream, f)
    except OSError as e:
        raise HpsctlError(f"cannot write {target}: {e.strerror or e}; pass another --plotjuggler path") from None
    return Exported(target, {"rows": rows}, note, _findings(info))
