"""Reading run logs back: hpsctl's own CSV, and the thesis sketch's serial-monitor captures.

A log is turned into typed rows (hpsctl.log.rows) in file order. Damaged rows (a crash's
truncated last line, a corrupted or short row) are skipped and counted with
their line numbers; a file that cannot be a log at all raises HpsctlError
with one line saying why.

The serial-monitor format is what the thesis's Arduino sketch printed, as
the Arduino IDE captured it with timestamps on:

    22:41:47.155 -> 0.64, -0.64, 0.46, -1.34, -4.09, -2.20

accel in g (scaled by 2/32768) and gyro in deg/s (scaled by 250/32768, or
the Arduino_LSM6DS3 library's 2000/32768 on its own range). The LSM6DS3's
gyro sensitivity is 8.75 mdps/LSB at +-245 dps, so those rates read 12.8 %
low: `GYRO_RESCALE` corrects them unless told not to.
"""

from __future__ import annotations

import csv
import gc
import io
import itertools
import json
import math
import operator
import re
import struct
import sys
from collections.abc import Generator, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from operator import itemgetter
from pathlib import Path
from typing import Any, BinaryIO, NamedTuple, TextIO

from hpsctl.core import protocol as p
from hpsctl.core.errors import HpsctlError, install_command
from hpsctl.core.gps import EVENT_PREFIX as GPS_EVENT_PREFIX
from hpsctl.core.gps import gps_from_event
from hpsctl.core.imu import ACCEL_MG_PER_LSB, GYRO_MDPS_PER_LSB, SensorSettings, odr_code
from hpsctl.core.kernel import load_kernel
from hpsctl.core.limits import clamp
from hpsctl.core.protocol import ImuSample
from hpsctl.core.session import HelloVerdict
from hpsctl.core.track import Pose
from hpsctl.log.rows import (
    COLUMNS,
    CmdRow,
    EventRow,
    HelloRow,
    ImuRow,
    LogRow,
    ReadRow,
    StatusRow,
    sample_row,
)
from hpsctl.log.writer import FORMAT_PREFIX, FORMAT_TAG, META_PREFIX

__all__ = [
    "DTYPES",
    "GPS_COLUMNS",
    "LogInfo",
    "RowOrder",
    "detect",
    "hpsctl_rows",
    "missing_columns",
    "open_rows",
    "pandas_or_hint",
    "read_log",
    "serial_monitor_rows",
]

GYRO_RESCALE = 8.75 / (250.0 * 1000.0 / 32768.0)  # 1.1469: datasheet over the thesis's scale
NOT_UTF8 = "\ufffd"  # what a byte that is not UTF-8 reads as
I16 = (-32768, 32767)
_new_tuple = tuple.__new__  # a NamedTuple built in C, not through its Python-level __new__ (rows, samples)
_MONITOR = re.compile(r"^\s*(\d{1,2}):(\d{2}):(\d{2})\.(\d{3})\s*->\s*(.*)$")
READER_API = 1  # _reader.c's API: a build of another one is not used
# the C parser of a log's chunks (hpsctl/log/_reader.c) where the install built it, else None: the Python reads
_compiled = load_kernel("hpsctl.log._reader", READER_API)
if _compiled is not None:
    _compiled.setup(ImuRow, ImuSample, CmdRow, Pose)  # the rows it makes
REQUIRED = ("host_time_s", "kind", "board_time_us", "seq", "ax_raw", "ay_raw", "az_raw", "gx_raw", "gy_raw",
            "gz_raw", "port_deg", "starboard_deg")


@dataclass
class LogInfo:
    path: Path
    format: str  # "hpsctl" or "serial-monitor"
    meta: dict[str, Any] = field(default_factory=dict)
    bad_lines: list[int] = field(default_factory=list)
    bad_reasons: dict[int, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    size_bytes: int = 0
    bytes_read: int = 0
    avg_row_bytes: int = 80  # for progress: text-mode files cannot tell() while iterated
    misplaced_samples: int = 0  # sample rows found later in the file than their time: replay's gap is not loss

    def bad(self, line: int, why: str) -> None:
        self.bad_lines.append(line)
        self.bad_reasons[line] = why


def _open_text(path: Path) -> tuple[Any, str]:
    try:
        # Replacement, not an exception: a damaged byte makes its row bad, not the whole log unreadable.
        f = open(path, encoding="utf-8", errors="replace", newline="")  # noqa: SIM115 - the caller closes it
    except FileNotFoundError:
        raise HpsctlError(f"log {path} not found") from None
    except IsADirectoryError:
        raise HpsctlError(f"{path} is a directory, not a log") from None
    except OSError as e:
        raise HpsctlError(f"cannot read log {path}: {e.strerror or e}") from None
    head = f.read(4096)
    if _binary(head):
        f.close()
        raise HpsctlError(f"{path} is not a text file, so not a log: hpsctl reads its own CSV logs and "
                          "Arduino serial-monitor captures")
    f.seek(0)
    return f, head


def _binary(head: str) -> bool:
    """Mostly bytes no text holds: a binary file. One noisy line in a capture (a few dozen bytes) is not."""
    odd = head.count(NOT_UTF8) + head.count("\x00")
    return odd > max(16, len(head) // 10)


def _hpsctl_lines(lines: list[str]) -> bool:
    """An hpsctl log, even with its first line cut short (a copy that lost its start)."""
    if lines and ",kind," in lines[0] and ",".join(COLUMNS).endswith(lines[0]):  # the header row, cut
        return True
    return any(ln.startswith((FORMAT_PREFIX, META_PREFIX, "host_time_s,")) for ln in lines[:3])


def detect(path: Path) -> LogInfo:
    f, head = _open_text(path)
    f.close()
    info = LogInfo(path, "", size_bytes=path.stat().st_size)
    if not head.strip():
        raise HpsctlError(f"log {path} is empty: nothing to replay")
    lines = head.splitlines()
    if _hpsctl_lines(lines):
        info.format = "hpsctl"
        data = [ln for ln in lines[:-1] if not ln.startswith(("#", "host_time_s"))]
        if data:
            info.avg_row_bytes = max(1, sum(len(ln) + 1 for ln in data) // len(data))
        return info
    if any(_MONITOR.match(ln) for ln in lines[:30]):
        info.format = "serial-monitor"
        return info
    raise HpsctlError(f"{path} is neither an hpsctl log (first line '{FORMAT_TAG}') nor an Arduino "
                      "serial-monitor capture (lines like '22:41:47.155 -> 0.64, -0.64, 0.46, ...')")


def missing_columns(header: list[str]) -> list[str]:
    return [c for c in REQUIRED if c not in header]


def _ends_with_newline(path: Path) -> bool:
    with open(path, "rb") as f:
        f.seek(0, 2)
        if f.tell() == 0:
            return True
        f.seek(-1, 2)
        return f.read(1) == b"\n"


def _finite(text: str) -> float:
    x = float(text)
    if not math.isfinite(x):
        raise ValueError(f"{text[:20]!r} is not a finite number")
    return x


def _int(text: str, lo: int, hi: int) -> int:
    if len(text) > 12:
        raise ValueError(f"{text[:12]!r}... has too many digits")
    x = int(text)
    if not lo <= x <= hi:
        raise ValueError(f"{x} is outside {lo}..{hi}")
    return x


_V1_HELLO = struct.Struct("<BB3BBBBBIHBBI")  # protocol v1 (hps_link 0.1): 23 bytes, no counter or challenge


def _hello_row(raw: bytes, verdict_text: str, previous: p.Hello | None) -> tuple[p.Hello, HelloVerdict]:
    """A logged HELLO and what the live station made of it; v1 logs recorded every HELLO without a verdict."""
    if len(raw) == _V1_HELLO.size + 2 and raw[:1] == b"\x01" and raw[1:2] == b"\x01":
        if p.crc16(raw[:-2]) != struct.unpack_from("<H", raw, len(raw) - 2)[0]:
            raise p.FrameError("crc", "v1 HELLO")
        (_, ver, fw0, fw1, fw2, who, afs, gfs, odr, uid, failsafe, batch, flags,
         nonce) = _V1_HELLO.unpack_from(raw)
        hello = p.Hello(protocol_version=ver, firmware_version=(fw0, fw1, fw2), whoami=who, accel_fs_code=afs,
                        gyro_fs_code=gfs, odr_code=odr, board_uid=uid, failsafe_ms=failsafe,
                        max_samples_per_frame=batch, flags=flags & 0x0F, transport=(flags >> 4) & 0x03,
                        session_nonce=nonce)
        SensorSettings.from_codes(who, afs, gfs, odr)
        new = previous is None or previous.session_nonce != nonce
        return hello, HelloVerdict.NEW_BOARD_OPEN if new else HelloVerdict.SAME
    frame = p.decode(raw)
    if not isinstance(frame, p.Hello):
        raise ValueError(f"a hello row holds a {type(frame).__name__} frame")
    SensorSettings.from_codes(frame.whoami, frame.accel_fs_code, frame.gyro_fs_code, frame.odr_code)
    return frame, HelloVerdict(verdict_text)


def _parse_hpsctl_rows(info: LogInfo) -> Generator[ReadRow, None, None]:
    """The log's rows in file order, as `_pieces` gives them, a parsed chunk's made where they are taken. A
    generator (its caller closes it to close the file), delegating to a chain of lists: no frame resumed a row."""
    kernel = _compiled
    pieces = _pieces(info)
    if kernel is None:
        yield from itertools.chain.from_iterable(pieces)
        return
    rows = kernel.rows
    yield from itertools.chain.from_iterable(rows(p.chunk, 0, p.stop) if isinstance(p, _Run) else p for p in pieces)


class _Run(NamedTuple):
    """A chunk the C parser read and RowOrder let through: its rows but the last (the row RowOrder holds)."""

    chunk: tuple[Any, ...]
    stop: int


Piece = Sequence[ReadRow] | _Run


def _pieces(info: LogInfo) -> Iterator[Piece]:
    """The log's rows in file order, in pieces: typed rows, or runs of a chunk the C parser read (where it was
    built: else the text reading's)."""
    if _compiled is None:
        yield from _text_pieces(info)
        return
    complete = _ends_with_newline(info.path)
    _open_text(info.path)[0].close()  # the text reading's checks: a file that is there, and text
    with open(info.path, "rb") as raw:
        try:
            header, line_no = _read_header(_byte_lines(raw), info)
        except _LoneCR:  # lines split where the text reading would not: it reads the log
            info.meta, info.bytes_read = {}, 0
            info.bad_lines.clear()
            info.bad_reasons.clear()
            yield from _text_pieces(info)
            return
        reading = _Reading(info, header)
        line_no = yield from reading.raw(raw, line_no)
    yield reading.order.finish(cut_last=None if complete else line_no)


def _text_pieces(info: LogInfo) -> Iterator[Piece]:
    """The log read as text, a chunk of lines at a time."""
    complete = _ends_with_newline(info.path)
    f, _ = _open_text(info.path)
    with f:
        header, line_no = _read_header(f, info)
        reading = _Reading(info, header)
        line_no = yield from reading.text(f, line_no)
    yield reading.order.finish(cut_last=None if complete else line_no)


class _LoneCR(Exception):
    """A carriage return that does not end a line: the text reading splits a line there, a byte reading not."""


def _byte_lines(raw: BinaryIO) -> Iterator[str]:
    """The file's lines as the text reading gives them, while none holds a carriage return but its line end's."""
    for line in iter(raw.readline, b""):
        if line.count(b"\r") != line.count(b"\r\n"):
            raise _LoneCR
        yield line.decode("utf-8", "replace")


def _text_at(path: Path, offset: int) -> TextIO:
    """The file as the text reading opens it, from `offset` (the start of a line)."""
    raw = open(path, "rb")  # noqa: SIM115 - the wrapper closes it
    raw.seek(offset)
    return io.TextIOWrapper(raw, encoding="utf-8", errors="replace", newline="")


BLOCK_BYTES = 1 << 20  # read at a time by the C parser's reading


class _Reading:
    """One log's reading past its header: the chunks, checked against each other by RowOrder."""

    def __init__(self, info: LogInfo, header: list[str]) -> None:
        self.info = info
        self.columns = _Columns(header)
        self.order = RowOrder(info)
        self.bulk = _Bulk(self.columns, len(header))

    def text(self, f: Iterator[str], line_no: int) -> Generator[Piece, None, int]:
        """The rest of a text file's lines after `line_no`, a chunk at a time; the last line's number."""
        while lines := list(itertools.islice(f, CHUNK_LINES)):
            yield self.lines(lines, line_no)
            line_no += len(lines)
        return line_no

    def lines(self, lines: list[str], line_no: int) -> Sequence[ReadRow]:
        """A chunk's lines (after `line_no`) read at once, or one by one when they hold anything odd."""
        info, order = self.info, self.order
        rows = self.bulk.rows(lines)
        through = None if rows is None else order.push_run(rows, line_no + len(lines), lines[-1])
        if through is None:  # a chunk with an odd line (or a HELLO): line by line, naming each bad one
            return list(_careful_lines(lines, line_no, self.columns, order, info))
        if len(lines) == CHUNK_LINES:
            info.bytes_read += CHUNK_LINES * info.avg_row_bytes
        return through

    def raw(self, raw: BinaryIO, line_no: int) -> Generator[Piece, None, int]:
        """The rest of a binary file after `line_no`, a chunk at a time through the C parser; the last line's
        number. A chunk it leaves to the Python is read as `lines` reads it."""
        assert _compiled is not None
        kernel, layout = _compiled, self.columns.layout()
        base = raw.tell()
        if layout is None:  # more columns than the C parser takes
            with _text_at(self.info.path, base) as f:
                return (yield from self.text(f, line_no))
        buf, pos = raw.read(BLOCK_BYTES), 0
        eof = not buf
        while True:
            end = kernel.chunk_end(buf, pos, CHUNK_LINES)
            if end < 0 and not eof:
                more = raw.read(max(BLOCK_BYTES, len(buf) - pos))  # doubling: a line of megabytes is read in O(n)
                base, buf, pos, eof = base + pos, buf[pos:] + more, 0, not more
                continue
            if end < 0:
                end = len(buf)
            if end == pos:
                return line_no
            got = kernel.parse(buf, pos, end, layout)
            if got == kernel.LONE_CR:
                with _text_at(self.info.path, base + pos) as f:
                    return (yield from self.text(f, line_no))
            chunk = None if type(got) is int else self._others_read(got)
            if chunk is not None:
                n = chunk[0]
                last_text = buf[buf.rfind(b"\n", pos, end - 1) + 1:end].decode("ascii")
                held = self.order.push_parsed(chunk, line_no + n, last_text)
                if held is not None:
                    if n == CHUNK_LINES:
                        self.info.bytes_read += CHUNK_LINES * self.info.avg_row_bytes
                    yield (held,)
                    yield _Run(chunk, n - 1)
                    line_no += n
                    pos = end
                    continue
            # newline="": split where the text reading splits (this chunk has no lone carriage return)
            lines = list(io.StringIO(buf[pos:end].decode("utf-8", "replace"), newline=""))
            yield self.lines(lines, line_no)
            line_no += len(lines)
            pos = end

    def _others_read(self, got: tuple[Any, ...]) -> tuple[Any, ...] | None:
        """The parsed chunk with its status and event lines read by the careful reading; None if one is odd."""
        read = self.columns.read
        try:
            others = [read(line.split(",")) for line in got[6]]
        except (ValueError, p.FrameError, struct.error, HpsctlError):
            return None
        return None if None in others else (*got[:6], others)


def _careful_lines(lines: list[str], line_no: int, columns: _Columns, order: RowOrder,
                   info: LogInfo) -> Iterator[ReadRow]:
    """A chunk's lines one by one (the lines after `line_no`): every bad one named with its line and reason."""
    n_cols = len(columns.header)
    split_csv = csv.reader
    for k, text in enumerate(lines, 1):
        line = line_no + k
        if NOT_UTF8 in text:
            info.bad(line, "bytes that are not UTF-8")
            continue
        # Sample and command rows never hold quotes: str.split is twice as fast as csv here.
        row = text.rstrip("\r\n").split(",") if '"' not in text else next(split_csv([text]))
        if len(row) != n_cols:
            info.bad(line, f"{len(row)} fields instead of {n_cols}")
            continue
        try:
            rec = columns.read(row)
        except (ValueError, p.FrameError, struct.error, HpsctlError) as e:
            info.bad(line, f"unreadable value ({e})")
            continue
        if rec is None:
            info.bad(line, f"unknown row kind {row[columns.k_i]!r}")
            continue
        yield from order.push(rec, line, text)
        if k == CHUNK_LINES:
            info.bytes_read += CHUNK_LINES * info.avg_row_bytes


def _read_header(f: Iterator[str], info: LogInfo) -> tuple[list[str], int]:
    """The meta lines (into `info.meta`) and the header row, checked; the header and the line it was on."""
    line_no = 0
    header: list[str] | None = None
    for raw_line in f:
        line_no += 1
        info.bytes_read += len(raw_line)
        if raw_line.startswith("#"):
            if raw_line.startswith(META_PREFIX):
                try:
                    meta = json.loads(raw_line[len(META_PREFIX):])
                except (json.JSONDecodeError, RecursionError):  # RecursionError: nested thousands deep
                    meta = None
                if isinstance(meta, dict):
                    info.meta = meta
                else:
                    info.bad(line_no, "unreadable meta line (not a JSON object)")
            continue
        header = next(csv.reader([raw_line]))
        if "kind" not in header and line_no < 3:  # the file's first line, cut short: a bad line, not the header
            info.bad(line_no, "not a log line (the file's start cut off?)")
            header = None
            continue
        if header != list(COLUMNS) and ",".join(COLUMNS).endswith(raw_line.rstrip("\r\n")) and \
                missing_columns(header):  # the header row itself, cut at its start
            info.bad(line_no, "the header row is cut short: read as this version's columns")
            header = list(COLUMNS)
        break
    if header is None:
        raise HpsctlError(f"log {info.path} has no header row: it ends inside its comments")
    missing = missing_columns(header)
    if missing:
        raise HpsctlError(f"log {info.path} lacks the column(s) {', '.join(missing)}: "
                          "it was not written by hpsctl run, or its header is damaged")
    return header, line_no


MAX_C_COLUMNS = 64  # _reader.c's MAX_COLUMNS


class _Columns:
    """Where this log's header puts each column, and a row of it read as its typed row (the careful path)."""

    def __init__(self, header: list[str]) -> None:
        self.header = header
        ix = {name: header.index(name) for name in header}
        self.t_i, self.k_i, self.bt_i, self.seq_i = ix["host_time_s"], ix["kind"], ix["board_time_us"], ix["seq"]
        self.gyro_i = (ix["gx_raw"], ix["gy_raw"], ix["gz_raw"])
        self.accel_i = (ix["ax_raw"], ix["ay_raw"], ix["az_raw"])
        self.port_i, self.stbd_i = ix["port_deg"], ix["starboard_deg"]
        self.roll_i = ix.get("roll_deg", -1)
        self.rate_i = ix.get("roll_rate_dps", -1)
        self.sp_i = ix.get("rate_setpoint_dps", -1)
        self.state_i = ix.get("state", -1)
        self.truth_i = ix.get("true_roll_deg", -1)
        pose_columns = ("true_x_m", "true_y_m", "true_heading_deg")  # all three, or none (a damaged header: none)
        self.pose_i = tuple(ix[c] for c in pose_columns) if all(c in ix for c in pose_columns) else None
        self.detail_i = ix.get("detail", COLUMNS.index("detail"))
        self.excite_i = ix.get("excite_deg", -1)  # logs before run --excite have none
        self.previous: p.Hello | None = None
        self._imu_cells = itemgetter(self.seq_i, self.bt_i, *self.gyro_i, *self.accel_i)
        optional = (self.roll_i, self.rate_i, self.sp_i, self.excite_i)
        # a log with every command column: its numbers taken in one pass (older logs: the careful path only)
        self._cmd_cells = (itemgetter(self.port_i, self.stbd_i, *optional)
                           if min(*optional, self.state_i) >= 0 else None)

    def layout(self) -> tuple[int, ...] | None:
        """Where the columns `read` reads are, for the C parser (-1: not in this log); None for a log with more
        columns than it takes."""
        if len(self.header) > MAX_C_COLUMNS:
            return None
        return (len(self.header), self.t_i, self.k_i, self.bt_i, self.seq_i, *self.gyro_i, *self.accel_i, self.port_i,
                self.stbd_i, self.roll_i, self.rate_i, self.sp_i, self.state_i, self.truth_i, self.excite_i,
                *(self.pose_i or (-1, -1, -1)))

    def read(self, row: list[str]) -> ReadRow | None:
        """The row's typed row; None for a kind hpsctl does not write. ValueError and the like for a bad value."""
        kind = row[self.k_i]
        t = _finite(row[self.t_i])
        truth_text = row[self.truth_i] if self.truth_i >= 0 else ""
        truth = _finite(truth_text) if truth_text else None
        if kind == "imu":
            return self._imu(row, t, truth)
        if kind == "cmd":
            return self._cmd(row, t, truth)
        if kind == "hello":
            hello, verdict = _hello_row(bytes.fromhex(row[self.detail_i]), self._state(row), self.previous)
            self.previous = hello
            return HelloRow(t, hello, verdict)
        if kind == "status":
            status = p.decode(bytes.fromhex(row[self.detail_i]))
            if not isinstance(status, p.Status):
                raise ValueError(f"a status row holds a {type(status).__name__} frame")
            return StatusRow(t, status)
        if kind == "event":
            return EventRow(t, row[self.detail_i])
        return None

    def _imu(self, row: list[str], t: float, truth: float | None) -> ImuRow:
        """A sample row: its eight counts converted in one pass and checked at once (about 40 % of a row's reading
        the careful way); any cell that fails is read again cell by cell, which names the first bad one."""
        cells = self._imu_cells(row)
        if max(map(len, cells)) <= 12:
            try:
                values = tuple(map(int, cells))
            except ValueError:
                values = ()
            counts = values[2:]
            if values and 0 <= values[0] <= 0xFF and 0 <= values[1] <= 0xFFFFFFFF and I16[0] <= min(counts) \
                    and max(counts) <= I16[1]:
                imu_row: ImuRow = _new_tuple(ImuRow, (t, _new_tuple(ImuSample, values), truth))
                return imu_row
        (gx, gy, gz), (ax, ay, az) = self.gyro_i, self.accel_i
        return ImuRow(t, ImuSample(_int(row[self.seq_i], 0, 0xFF), _int(row[self.bt_i], 0, 0xFFFFFFFF),
                                   _int(row[gx], *I16), _int(row[gy], *I16), _int(row[gz], *I16),
                                   _int(row[ax], *I16), _int(row[ay], *I16), _int(row[az], *I16)), truth)

    def _state(self, row: list[str]) -> str:
        return row[self.state_i] if self.state_i >= 0 else ""

    def _cmd(self, row: list[str], t: float, truth: float | None) -> CmdRow:
        fast = self._cmd_at_once(row, t, truth) if self._cmd_cells is not None else None
        if fast is not None:
            return fast
        pose = None
        pose_i = self.pose_i
        if pose_i is not None and row[pose_i[0]]:
            pose = Pose(_finite(row[pose_i[0]]), _finite(row[pose_i[1]]), _finite(row[pose_i[2]]))
        return CmdRow(t, _finite(row[self.port_i]), _finite(row[self.stbd_i]), _optional(row, self.roll_i),
                      _optional(row, self.rate_i), _optional(row, self.sp_i), self._state(row), truth, pose,
                      _optional(row, self.excite_i))

    def _cmd_at_once(self, row: list[str], t: float, truth: float | None) -> CmdRow | None:
        """A command row's numbers converted in one pass and checked at once (their sum is finite only if each
        is); None when a cell is odd, and the careful reading in `_cmd` names it."""
        assert self._cmd_cells is not None
        try:
            port_text, stbd_text, *optional = self._cmd_cells(row)
            port, stbd = float(port_text), float(stbd_text)
            roll, rate, sp, excite = [float(text) if text else None for text in optional]
            total = port + stbd + (roll or 0.0) + (rate or 0.0) + (sp or 0.0) + (excite or 0.0)
            pose = None
            pose_i = self.pose_i
            if pose_i is not None and row[pose_i[0]]:
                x, y, heading = float(row[pose_i[0]]), float(row[pose_i[1]]), float(row[pose_i[2]])
                pose = _new_tuple(Pose, (x, y, heading))
                total += x + y + heading
        except ValueError:
            return None
        if not math.isfinite(total):  # also a sum of finite numbers that overflows: `_cmd` takes those
            return None
        cmd_row: CmdRow = _new_tuple(CmdRow, (t, port, stbd, roll, rate, sp, row[self.state_i], truth, pose, excite))
        return cmd_row


def _optional(row: list[str], i: int) -> float | None:
    """The number in column `i`; None for an empty cell or a column this log does not have (-1)."""
    text = row[i] if i >= 0 else ""
    return _finite(text) if text else None


CHUNK_LINES = 1024  # lines split by the C CSV parser and converted column by column at once


def _floats(texts: list[str]) -> list[float | None]:
    """A column's numbers, None for an empty cell (ValueError for any other cell that is not one)."""
    if "" not in texts:
        return list(map(float, texts))
    return [float(text) if text else None for text in texts]


def _finite_all(*columns: list[Any]) -> bool:
    """Whether every number in these columns is finite (their sum is only if each is; an overflowing sum of
    finite ones sends the chunk down the careful path, which takes them)."""
    total = 0.0
    for column in columns:
        total += sum(x for x in column if x is not None) if None in column else sum(column)
    return math.isfinite(total)


class _Bulk:
    """A chunk of a log's lines read at once: split, each column converted in one C-level pass and checked as a
    whole. Any line the careful path would call bad (or a HELLO, whose verdict depends on
    the one before) makes the chunk None, and the careful path reads it and names the line."""

    def __init__(self, columns: _Columns, n_cols: int) -> None:
        self.columns, self.n_cols = columns, n_cols
        c = columns
        self._t, self._kind = itemgetter(c.t_i), itemgetter(c.k_i)
        self._truth = itemgetter(c.truth_i) if c.truth_i >= 0 else None
        self._counts = c._imu_cells  # seq, board time, gyro, accel
        # a command row's number cells: every command column, or the careful path (older logs)
        ok = min(c.roll_i, c.rate_i, c.sp_i, c.excite_i, c.state_i) >= 0 and c.pose_i is not None
        self._cmd = (tuple(itemgetter(i) for i in (c.port_i, c.stbd_i, c.roll_i, c.rate_i, c.sp_i, c.excite_i,
                                                    *(c.pose_i or ())))
                     if ok else None)
        self._state = itemgetter(c.state_i) if ok else None

    def rows(self, lines: list[str]) -> list[ReadRow] | None:
        """The chunk's typed rows in file order, or None for a chunk the careful path must read."""
        if NOT_UTF8 in "".join(lines):
            return None
        split_csv = csv.reader
        collecting = gc.isenabled()
        # A chunk's cells are thousands of containers alive at once: the cyclic collector would walk them again and
        # again (twice the reader's collecting, 7 % of its instructions), and none can be in a cycle.
        gc.disable()
        try:
            # Sample and command rows never hold quotes: str.split is twice as fast as the csv module on them.
            rows = [text.rstrip("\r\n").split(",") if '"' not in text else next(split_csv([text])) for text in lines]
            if any(len(row) != self.n_cols for row in rows):
                return None
            return self._typed(rows)
        except (ValueError, csv.Error, p.FrameError, struct.error, HpsctlError):
            return None
        finally:
            if collecting:
                gc.enable()

    def _typed(self, rows: list[list[str]]) -> list[ReadRow] | None:
        kinds = list(map(self._kind, rows))
        if "hello" in kinds:
            return None
        ts = list(map(float, map(self._t, rows)))
        truths: list[float | None] = _floats(list(map(self._truth, rows))) if self._truth else [None] * len(rows)
        if not _finite_all(ts, truths):
            return None
        is_imu = [kind == "imu" for kind in kinds]
        is_cmd = [kind == "cmd" for kind in kinds]
        imu = self._imu(list(itertools.compress(rows, is_imu)), list(itertools.compress(ts, is_imu)),
                        list(itertools.compress(truths, is_imu)))
        cmd = self._cmds(list(itertools.compress(rows, is_cmd)), list(itertools.compress(ts, is_cmd)),
                         list(itertools.compress(truths, is_cmd)))
        if imu is None or cmd is None:
            return None
        imu_it, cmd_it, read = iter(imu), iter(cmd), self.columns.read
        out = [next(imu_it) if k == "imu" else next(cmd_it) if k == "cmd" else read(row)
               for k, row in zip(kinds, rows, strict=True)]
        return None if None in out else out  # type: ignore[return-value]

    def _imu(self, rows: list[list[str]], ts: list[float], truths: list[float | None]) -> list[ImuRow] | None:
        if not rows:
            return []
        cells = list(map(self._counts, rows))
        if max(map(len, itertools.chain.from_iterable(cells))) > 12:
            return None
        values = list(map(tuple, map(map, itertools.repeat(int), cells)))
        seq, t_us, *counts = zip(*values, strict=True)
        if min(seq) < 0 or max(seq) > 0xFF or min(t_us) < 0 or max(t_us) > 0xFFFFFFFF or \
                min(map(min, counts)) < I16[0] or max(map(max, counts)) > I16[1]:
            return None
        samples = map(_new_tuple, itertools.repeat(ImuSample), values)
        return list(map(_new_tuple, itertools.repeat(ImuRow), zip(ts, samples, truths, strict=True)))

    def _cmds(self, rows: list[list[str]], ts: list[float], truths: list[float | None]) -> list[CmdRow] | None:
        if not rows:
            return []
        if self._cmd is None or self._state is None:
            return None
        port_c, stbd_c, *optional_c, x_c, y_c, heading_c = (list(map(g, rows)) for g in self._cmd)
        ports, stbds = list(map(float, port_c)), list(map(float, stbd_c))
        roll, rate, sp, excite = map(_floats, optional_c)
        if "" not in x_c:  # every row's pose (the simulator's)
            xs, ys, headings = list(map(float, x_c)), list(map(float, y_c)), list(map(float, heading_c))
            if not _finite_all(xs, ys, headings):
                return None
            poses: Iterable[Pose | None] = map(_new_tuple, itertools.repeat(Pose), zip(xs, ys, headings, strict=True))
        elif any(x_c):
            return None  # some rows with a pose, some without: row by row
        else:
            poses = [None] * len(rows)
        if not _finite_all(ports, stbds, roll, rate, sp, excite):
            return None
        states = map(self._state, rows)
        return list(map(_new_tuple, itertools.repeat(CmdRow),
                        zip(ts, ports, stbds, roll, rate, sp, states, truths, poses, excite, strict=True)))


ASIDE_ROWS = 16  # rows out of place held to be replayed at their time; more than this are dropped


class RowOrder:
    """A log's rows in time order, each once, as the live loop wrote them: anything else is a bad row, so damage
    never becomes link loss or a command difference in replay.

    One row is held back until the next shows whether it is the one out of place: a row whose time is ahead
    of the rows that follow it (moved up the file) is set aside and replayed at its own time; a row whose time
    is before the row above it (moved down), a copy of a HELLO, a second command at one tick and a sample whose
    board time does not move forward are dropped. Each is listed with its line. The held row is also the last
    line, which a crash may have cut short.
    """

    def __init__(self, info: LogInfo) -> None:
        self.info = info
        self.held: ReadRow | None = None
        self.held_line = 0
        self.held_text = ""
        self.last_t = -math.inf  # the last row let through
        self.last_cmd_t = -math.inf
        self.last_t_us: int | None = None  # the last sample's board time, this board session
        self.aside: list[tuple[ReadRow, int]] = []  # (row, line), in time order

    def push(self, row: ReadRow, line: int, text: str) -> tuple[ReadRow, ...]:
        """The rows `row` lets through, in order (a tuple, not a generator: three of those a row were a tenth of
        reading a log)."""
        held = self.held
        if held is None:
            if row.t_s < self.last_t:
                self._back(row, line, self.last_t)
            else:
                self._hold(row, line, text)
            return ()
        if text == self.held_text and type(row) is HelloRow:  # each adopted HELLO answers its own challenge
            self.info.bad(line, f"a copy of line {self.held_line}")
            return ()
        if row.t_s < held.t_s:
            if row.t_s >= self.last_t:  # the held row is the one out of place: it jumped ahead of its neighbours
                self._set_aside(held, self.held_line)
                self._hold(row, line, text)
            else:
                self._back(row, line, held.t_s)
            return ()
        out = self._let_through(held, self.held_line)
        self._hold(row, line, text)
        return out

    def push_run(self, rows: list[ReadRow], last_line: int, last_text: str) -> list[ReadRow] | None:
        """A chunk's rows pushed at once, ending at `last_line`: the rows let through, when every row is in time
        order, each once, as the live loop wrote them (what `push` would let through one by one); None when `push`
        must judge them one by one."""
        held = self.held
        if held is None or self.aside or not rows:
            return None
        through = [held, *rows[:-1]]
        if HelloRow in set(map(type, through)):
            return None  # a new board session restarts the board time: `push` judges it
        times = [row.t_s for row in through]
        times.append(rows[-1].t_s)
        if not all(map(operator.le, times, times[1:])):
            return None
        cmd_t = [row.t_s for row in through if type(row) is CmdRow]
        board_us = [row.sample.t_us for row in through if type(row) is ImuRow]
        if cmd_t and not (cmd_t[0] > self.last_cmd_t and all(map(operator.lt, cmd_t, cmd_t[1:]))):
            return None
        if board_us:
            previous = board_us[:-1] if self.last_t_us is None else [self.last_t_us, *board_us[:-1]]
            ahead = list(map(operator.and_, map(operator.sub, board_us[-len(previous):] if previous else [],
                                                 previous), itertools.repeat(0xFFFFFFFF)))
            if ahead and (min(ahead) == 0 or max(ahead) >= 0x80000000):
                return None
            self.last_t_us = board_us[-1]
        if cmd_t:
            self.last_cmd_t = cmd_t[-1]
        if times[-2] > self.last_t:
            self.last_t = times[-2]
        self._hold(rows[-1], last_line, last_text)
        return through

    def push_parsed(self, chunk: tuple[Any, ...], last_line: int, last_text: str) -> ReadRow | None:
        """`push_run` for a chunk the C parser read (the same tests, made by _reader.c's in_order): the held row,
        which goes through first, followed by the chunk's rows but its last, which is held; None when `push` must
        judge them one by one."""
        held = self.held
        kind = type(held)
        if held is None or self.aside or kind is HelloRow:
            return None
        t_us = held.sample.t_us if kind is ImuRow else -1  # type: ignore[union-attr]
        assert _compiled is not None
        after = _compiled.in_order(chunk, held.t_s, 0 if kind is ImuRow else 1 if kind is CmdRow else 2, t_us,
                                   self.last_t, self.last_cmd_t, -1 if self.last_t_us is None else self.last_t_us)
        if after is None:
            return None
        self.last_t, self.last_cmd_t, last_t_us = after
        self.last_t_us = None if last_t_us < 0 else last_t_us
        n = chunk[0]
        self._hold(_compiled.rows(chunk, n - 1, n)[0], last_line, last_text)
        return held

    def finish(self, *, cut_last: int | None) -> list[ReadRow]:
        """The rows still held; `cut_last`: the file's last line when it does not end with a newline."""
        out: list[ReadRow] = []
        if self.held is not None:
            if self.held_line != cut_last:
                out.extend(self._let_through(self.held, self.held_line))
            else:  # the last line, cut off mid-row (a crash): its numbers may be cut too
                self.info.bad(self.held_line, "truncated last line")
        out.extend(row for row, line in self.aside if self._accept(row, line))
        return out

    def _hold(self, row: ReadRow, line: int, text: str) -> None:
        self.held, self.held_line, self.held_text = row, line, text

    def _back(self, row: ReadRow, line: int, after_s: float) -> None:
        self.info.bad(line, f"out of time order: t={row.t_s:.6g} s comes after t={after_s:.6g} s")
        if type(row) is ImuRow:
            self.info.misplaced_samples += 1

    def _set_aside(self, row: ReadRow, line: int) -> None:
        if len(self.aside) >= ASIDE_ROWS:
            self.info.bad(line, f"out of time order: t={row.t_s:.6g} s is ahead of the rows after it")
            return
        self.info.bad(line, f"out of time order: t={row.t_s:.6g} s is ahead of the rows after it (replayed at "
                            "that time)")
        self.aside.append((row, line))
        self.aside.sort(key=lambda entry: entry[0].t_s)

    def _let_through(self, row: ReadRow, line: int) -> tuple[ReadRow, ...]:
        aside = self.aside
        if not aside:
            return (row,) if self._accept(row, line) else ()
        out = []
        while aside and _before(aside[0][0], row):
            early, early_line = aside.pop(0)
            if self._accept(early, early_line):
                out.append(early)
        if self._accept(row, line):
            out.append(row)
        return tuple(out)

    def _accept(self, row: ReadRow, line: int) -> bool:
        """Whether `row` goes through (a copy, a board time going back, a second command at a tick: not)."""
        kind = type(row)
        if kind is ImuRow:
            t_us = row.sample.t_us  # type: ignore[union-attr]
            last = self.last_t_us
            if last is not None:
                ahead = (t_us - last) & 0xFFFFFFFF
                if ahead == 0 or ahead >= 0x80000000:
                    self.info.bad(line, "a copy of a sample already read" if ahead == 0 else
                                  "out of order: its board time is before the previous sample's")
                    return False
            self.last_t_us = t_us
        elif kind is CmdRow:
            if row.t_s <= self.last_cmd_t:
                self.info.bad(line, f"a second command row at the tick t={row.t_s:.6g} s")
                return False
            self.last_cmd_t = row.t_s
        elif kind is HelloRow and row.verdict.new_board:  # type: ignore[union-attr]
            self.last_t_us = None  # a new boot's board time starts again
        if row.t_s > self.last_t:
            self.last_t = row.t_s
        return True


def _before(aside: ReadRow, row: ReadRow) -> bool:
    """Whether a row set aside goes before `row`: the live loop writes a tick's samples, then its command."""
    if aside.t_s != row.t_s:
        return aside.t_s < row.t_s
    if type(aside) is CmdRow:
        return False
    if type(aside) is ImuRow and type(row) is ImuRow:
        return ((row.sample.t_us - aside.sample.t_us) & 0xFFFFFFFF) < 0x80000000
    return type(row) is CmdRow


_BATCH = 4096
# Between the reader process and replay, a batch of rows travels as columns: a NamedTuple pickles and unpickles
# through a Python-level call per object, and even plain tuples a row (the wire before) cost replay's process a
# Python call a row to rebuild. Columns of numbers pickle as flat lists; replay's process rebuilds the typed rows
# with tuple.__new__ mapped over them in C, and one list comprehension puts them back in file order.
_WIRE_TYPES: tuple[type[ReadRow], ...] = (ImuRow, CmdRow, HelloRow, StatusRow, EventRow)
_WIRE_CODE = {cls: code for code, cls in enumerate(_WIRE_TYPES)}
_IMU_CODE, _CMD_CODE = 0, 1
_first, _second, _third = itemgetter(0), itemgetter(1), itemgetter(2)


def _to_wire(rows: list[ReadRow]) -> tuple[bytes, list[Any], list[Any], list[Any]]:
    """A batch as (each row's type code, the samples' columns, the commands' columns, the other rows)."""
    codes = bytes(map(_WIRE_CODE.__getitem__, map(type, rows)))
    imu = list(itertools.compress(rows, (code == _IMU_CODE for code in codes)))
    cmd = list(itertools.compress(rows, (code == _CMD_CODE for code in codes)))
    other = [tuple(row) for row in rows if type(row) is not ImuRow and type(row) is not CmdRow]
    samples = [list(map(_first, imu)), list(itertools.chain.from_iterable(map(_second, imu))),
               list(map(_third, imu))]
    commands = [list(column) for column in zip(*cmd, strict=True)] if cmd else []
    if commands:  # a Pose as a plain tuple
        commands[8] = [pose if pose is None else tuple(pose) for pose in commands[8]]
    return codes, samples, commands, other


def _from_wire(codes: bytes, samples: list[Any], commands: list[Any], other: list[Any]) -> list[ReadRow]:
    """The batch `_to_wire` sent, as typed rows in file order."""
    new, repeat = _new_tuple, itertools.repeat
    t_s, counts, truths = samples
    imu = map(new, repeat(ImuRow), zip(t_s, map(new, repeat(ImuSample), zip(*[iter(counts)] * 8, strict=True)), truths,
                                         strict=True))
    if commands:
        commands[8] = [pose if pose is None else new(Pose, pose) for pose in commands[8]]
    cmd = map(new, repeat(CmdRow), zip(*commands, strict=True))
    rest = iter([new(_WIRE_TYPES[code], row) for code, row in
                 zip((code for code in codes if code > _CMD_CODE), other, strict=True)])
    return [next(imu) if code == _IMU_CODE else next(cmd) if code == _CMD_CODE else next(rest) for code in codes]


class _Batch:
    """Rows on their way to the replaying process, in file order: typed rows as `_to_wire` columns, and the
    C parser's chunks as they are (a few flat bytes objects: replay's process makes their rows)."""

    def __init__(self) -> None:
        self.parts: list[tuple[Any, ...]] = []
        self.typed: list[ReadRow] = []
        self.rows = 0

    def add(self, piece: Piece) -> None:
        if isinstance(piece, _Run):
            self._typed_out()
            self.parts.append(("chunk", piece.chunk, piece.stop))
            self.rows += piece.stop
        else:
            self.typed.extend(piece)
            self.rows += len(piece)

    def _typed_out(self) -> None:
        if self.typed:
            self.parts.append(("rows", _to_wire(self.typed)))
            self.typed = []

    def wire(self) -> list[tuple[Any, ...]]:
        self._typed_out()
        parts, self.parts, self.rows = self.parts, [], 0
        return parts


def _from_parts(parts: list[tuple[Any, ...]]) -> Iterator[list[ReadRow]]:
    """A batch `_Batch.wire` sent, as lists of typed rows in file order."""
    for part in parts:
        if part[0] == "chunk":
            assert _compiled is not None  # a forked process: the parent loaded what the child did
            yield _compiled.rows(part[1], 0, part[2])
        else:
            yield _from_wire(*part[1])


def _worker(path: str, conn: Any, parents_end: Any) -> None:
    """Parse in a child process and stream batches of rows, then the file's findings; ended at once when the
    replaying process stops reading (its end of the pipe closed here too, a send finds no reader)."""
    parents_end.close()
    info = detect(Path(path))
    try:
        batch = _Batch()
        sent_meta = False
        for piece in _pieces(info):
            if not sent_meta:
                conn.send(("meta", info.meta))
                sent_meta = True
            batch.add(piece)
            if batch.rows >= _BATCH:
                conn.send(("rows", batch.wire(), info.bytes_read))
        if not sent_meta:
            conn.send(("meta", info.meta))
        conn.send(("rows", batch.wire(), info.bytes_read))
        conn.send(("end", info.bad_lines, info.bad_reasons, info.misplaced_samples))
    except HpsctlError as e:
        conn.send(("error", str(e)))
    except BrokenPipeError:
        pass  # the replay ended first (an error of its own, or Ctrl-C): nobody wants the rest
    finally:
        conn.close()


def _parallel_rows(info: LogInfo) -> Generator[ReadRow, None, None]:
    """The rows `_worker` parses in a second process, taken a list at a time. A generator: closing it ends the
    process (replay's cleanup closes it: a process left to the interpreter's exit is killed mid-send)."""
    lists = _parallel_lists(info)
    try:
        yield from itertools.chain.from_iterable(lists)
    finally:
        lists.close()


def _parallel_lists(info: LogInfo) -> Generator[list[ReadRow], None, None]:
    import multiprocessing

    ctx = multiprocessing.get_context("fork")
    recv, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_worker, args=(str(info.path), send, recv), daemon=True)
    proc.start()
    send.close()
    try:
        while True:
            try:
                msg = recv.recv()
            except EOFError:
                raise HpsctlError(f"reading {info.path} failed: the reader process ended early") from None
            tag = msg[0]
            if tag == "rows":
                info.bytes_read = msg[2]
                yield from _from_parts(msg[1])
            elif tag == "meta":
                info.meta = msg[1]
            elif tag == "end":
                for line, why in zip(msg[1], (msg[2][k] for k in msg[1]), strict=True):
                    info.bad(line, why)
                info.misplaced_samples = msg[3]
                return
            else:
                raise HpsctlError(msg[1])
    finally:
        recv.close()
        proc.join(timeout=5)
        if proc.is_alive():
            proc.kill()


PARALLEL_FROM_BYTES = 4_000_000  # below this a second process costs more than it saves


def hpsctl_rows(info: LogInfo, *, parallel: bool = True) -> Iterator[ReadRow]:
    """Rows of an hpsctl log; a large one is parsed in a second process while replay runs."""
    if parallel and sys.platform == "linux" and info.size_bytes >= PARALLEL_FROM_BYTES:
        return _parallel_rows(info)
    return _parse_hpsctl_rows(info)


def serial_monitor_rows(info: LogInfo, *, rescale_gyro: bool = True) -> Iterator[ReadRow]:
    """The thesis sketch's capture, as raw counts at +-2 g / +-245 dps, led by a made-up HELLO."""
    accel_lsb_g = ACCEL_MG_PER_LSB[2] * 1e-3
    gyro_lsb_dps = GYRO_MDPS_PER_LSB[245] * 1e-3
    scale = GYRO_RESCALE if rescale_gyro else 1.0
    f, _ = _open_text(info.path)
    times: list[float] = []
    rows: list[tuple[int, float, list[float]]] = []
    with f:
        for line_no, line in enumerate(f, start=1):
            info.bytes_read += len(line)
            if NOT_UTF8 in line:
                info.bad(line_no, "bytes that are not UTF-8")
                continue
            m = _MONITOR.match(line)
            if not m:
                if line.strip():
                    info.bad(line_no, "not a 'HH:MM:SS.mmm -> values' line")
                continue
            hh, mm, ss, ms, rest = m.groups()
            if int(hh) > 23 or int(mm) > 59 or int(ss) > 59:
                info.bad(line_no, f"{hh}:{mm}:{ss} is not a time of day")
                continue
            try:
                values = [_finite(v) for v in rest.split(",")]
            except ValueError as e:
                info.bad(line_no, f"unreadable number ({e})")
                continue
            if len(values) != 6:
                info.bad(line_no, f"{len(values)} values instead of 6 (ax, ay, az in g, gx, gy, gz in deg/s)")
                continue
            rows.append((line_no, int(hh) * 3600 + int(mm) * 60 + int(ss) + int(ms) / 1000.0, values))
    rows = _monotonic(rows, info)
    times = [t for _, t, _ in rows]
    if not rows:
        raise HpsctlError(f"log {info.path} has no readable sample lines")
    t0 = rows[0][1]
    span = rows[-1][1] - t0
    if span > max(60.0, 10 * len(rows) * 0.1):  # ten times what the rows hold at a slow 10 Hz
        raise HpsctlError(f"log {info.path}: its timestamps span {span:.0f} s for {len(rows)} samples, so its "
                          "clock jumps: it cannot be replayed in time order")
    gaps = sorted(b - a for a, b in itertools.pairwise(times) if b > a)
    period = gaps[len(gaps) // 2] if gaps else 0.01
    rate = 1.0 / period
    odr = min((52.0, 104.0, 208.0, 416.0), key=lambda x: abs(x - rate))
    info.notes.append(f"serial-monitor capture: {len(rows)} samples at about {rate:.0f} Hz")
    info.notes.append(
        f"gyro rates multiplied by {GYRO_RESCALE:.4f}: the thesis sketch scaled them by 250/32768, "
        "the datasheet says 8.75 mdps/LSB (--no-gyro-rescale for captures from a corrected sketch)"
        if rescale_gyro else "gyro rates used as captured (--no-gyro-rescale)")
    info.meta.setdefault("serial_monitor", {"samples": len(rows), "rate_hz": rate,
                                            "gyro_rescale": scale})
    yield HelloRow(0.0, p.Hello(protocol_version=p.PROTOCOL_VERSION, firmware_version=(0, 0, 0), whoami=0x69,
                                 accel_fs_code=0, gyro_fs_code=0, odr_code=odr_code(odr), board_uid=0,
                                 failsafe_ms=0, max_samples_per_frame=1, flags=0, transport=0, session_nonce=0),
                   HelloVerdict.NEW_BOARD_OPEN)

    def count(x: float, lsb: float) -> int:
        return round(clamp(x / lsb, -32768, 32767))

    for k, (_, t, v) in enumerate(rows):
        yield ImuRow(t - t0, ImuSample(k & 0xFF, round((t - t0) * 1e6) & 0xFFFFFFFF,
                                       count(v[3] * scale, gyro_lsb_dps), count(v[4] * scale, gyro_lsb_dps),
                                       count(v[5] * scale, gyro_lsb_dps),
                                       count(v[0], accel_lsb_g), count(v[1], accel_lsb_g), count(v[2], accel_lsb_g)))


MIDNIGHT_S = 86400.0
JUMP_S = 10.0  # a capture's clock may pause this long; a longer jump needs the next line to agree


def _monotonic(rows: list[tuple[int, float, list[float]]], info: LogInfo) -> list[tuple[int, float, list[float]]]:
    """Time of day -> a clock that only runs forward: past midnight once, and rows whose time goes back,
    or jumps ahead alone, become bad rows (a capture's clock is the serial monitor's, not the board's)."""
    out: list[tuple[int, float, list[float]]] = []
    day = 0.0
    for k, (line_no, tod, values) in enumerate(rows):
        t = tod + day
        if out:
            last = out[-1][1]
            if t < last and last - day > MIDNIGHT_S - 600 and tod < 600:  # a real midnight: 23:5x to 00:0x
                day += MIDNIGHT_S
                t += MIDNIGHT_S
            if t < last:
                info.bad(line_no, "its time goes back")
                continue
            if t - last > JUMP_S:
                following = rows[k + 1][1] + day if k + 1 < len(rows) else None
                if following is None or not 0 <= following - t <= JUMP_S:
                    info.bad(line_no, f"its time jumps {t - last:.0f} s ahead")
                    continue
        out.append((line_no, t, values))
    return out


def open_rows(path: Path, *, rescale_gyro: bool = True, parallel: bool = True) -> tuple[LogInfo, Iterator[ReadRow]]:
    """The log's rows, for replay."""
    info = detect(path)
    if info.format == "hpsctl":
        return info, hpsctl_rows(info, parallel=parallel)
    return info, serial_monitor_rows(info, rescale_gyro=rescale_gyro)


# -- the log as a pandas DataFrame ---------------------------------------------------------
INT_COLUMNS = ("board_time_us", "seq", "ax_raw", "ay_raw", "az_raw", "gx_raw", "gy_raw", "gz_raw")
TEXT_COLUMNS = ("kind", "state", "detail")
FLOAT_COLUMNS = tuple(c for c in COLUMNS if c not in INT_COLUMNS + TEXT_COLUMNS)
DTYPES = {**{c: "Int64" for c in INT_COLUMNS}, **{c: "string" for c in TEXT_COLUMNS},
          **{c: "float64" for c in FLOAT_COLUMNS}}


def pandas_or_hint() -> Any:
    """pandas, which is optional, or one line saying how to install it."""
    try:
        import pandas
    except ImportError:
        raise HpsctlError(f"read_log and --parquet need pandas: {install_command('export')}") from None
    return pandas


def _capture_rows(rows: Iterator[ReadRow]) -> Iterator[LogRow]:
    """A serial-monitor capture's rows in the log's columns (raw counts at +-2 g / +-245 dps)."""
    for row in rows:
        if type(row) is ImuRow:
            yield sample_row(row.t_s, row.sample)


def read_log(path: str | Path, *, rescale_gyro: bool = True) -> Any:
    """The log as a pandas DataFrame: one row per log row, the log's columns and units, with
    nullable integer columns (`Int64`) and text as `string`; the meta block is `df.attrs`.

    A serial-monitor capture gives its samples as `imu` rows, in raw counts as replay reads them.
    An undamaged hpsctl log is parsed once, by pandas' C parser, and checked column by column as replay's
    reader checks it row by row; a log that fails any check is read again row by row, which finds and names
    its damaged lines (`df.attrs["bad_lines"]`) and keeps every row it can.
    """
    pd = pandas_or_hint()
    path = Path(path)
    info = detect(path)
    if info.format == "hpsctl":
        df = _whole_log(pd, info)
        if df is None:
            df = _damaged_log(pd, info)
    else:
        rows = serial_monitor_rows(info, rescale_gyro=rescale_gyro)
        df = pd.DataFrame(list(_capture_rows(rows)), columns=list(COLUMNS)).astype(DTYPES)
    _with_gps(pd, df)
    df.attrs.update(info.meta)
    df.attrs["format"] = info.format
    df.attrs["bad_lines"] = list(info.bad_lines)
    return df


GPS_COLUMNS = {"gps_lat_deg": "float64", "gps_lon_deg": "float64", "gps_fix_quality": "Int64"}


def _with_gps(pd: Any, df: Any) -> None:
    """`run --gps`'s fixes as columns (after the log's own), filled on their event rows: a map needs numbers."""
    for name, dtype in GPS_COLUMNS.items():
        df[name] = pd.Series(pd.NA if dtype == "Int64" else float("nan"), index=df.index, dtype=dtype)
    events = df["detail"].where(df["kind"] == "event")
    is_fix = events.str.startswith(GPS_EVENT_PREFIX, na=False)
    for index, text in events[is_fix].items():
        fix = gps_from_event(str(text))
        if fix is not None:
            df.loc[index, list(GPS_COLUMNS)] = (fix.lat_deg, fix.lon_deg, fix.quality)


def _head(path: Path) -> tuple[int, dict[str, Any]] | None:
    """(comment lines, the meta) of a log whose comments all read; None for one that replay's reader would fault."""
    comments = 0
    meta: dict[str, Any] = {}
    with open(path, encoding="utf-8", errors="replace") as f:
        for line in f:
            if not line.startswith("#"):
                return comments, meta
            comments += 1
            if line.startswith(META_PREFIX):
                try:
                    found = json.loads(line[len(META_PREFIX):])
                except json.JSONDecodeError:
                    return None
                if not isinstance(found, dict):
                    return None
                meta = found
    return None


def _whole_log(pd: Any, info: LogInfo) -> Any:
    """The log through pandas' C parser, when every row passes replay's reader's checks; else None.

    Parsed as pandas parses any CSV (numbers as float64: a typed parse costs twice the time), checked on those
    arrays, then given the log's dtypes; a damaged byte fails the strict UTF-8 decode, a damaged number turns
    its column to text, and either sends the log down the careful path."""
    head = _head(info.path)
    if head is None or not _ends_with_newline(info.path):
        return None
    comments, meta = head
    try:
        raw = pd.read_csv(info.path, skiprows=comments, keep_default_na=False, na_values=[""], engine="c",
                          encoding="utf-8", encoding_errors="strict")
        if list(raw.columns) != list(COLUMNS) or not _rows_pass(raw):
            return None
        df = pd.DataFrame({c: raw[c].astype(DTYPES[c]) for c in COLUMNS})
    except (UnicodeDecodeError, ValueError, TypeError, OverflowError, pd.errors.ParserError):
        return None
    info.meta = meta
    return df


def _rows_pass(df: Any) -> bool:
    """Column by column, what `_parse_hpsctl_rows` checks row by row (on numpy arrays: a masked DataFrame would
    copy every column)."""
    import numpy as np

    numeric = [c for c in COLUMNS if c not in TEXT_COLUMNS]
    if any(df[c].dtype.kind not in "fi" for c in numeric):  # a value that is not a number made it text
        return False
    kind = df["kind"]
    imu, cmd, hello, status, event = ((kind == k).to_numpy(bool) for k in ("imu", "cmd", "hello", "status", "event"))
    frames = hello | status
    if not (imu | cmd | frames | event).all():
        return False
    col = {c: df[c].to_numpy(dtype="float64") for c in numeric}
    if any(np.isinf(col[c]).any() for c in FLOAT_COLUMNS) or np.isnan(col["host_time_s"]).any():
        return False
    for column, lo, hi in (*((c, -32768, 32767) for c in ("ax_raw", "ay_raw", "az_raw", "gx_raw", "gy_raw", "gz_raw")),
                           ("seq", 0, 0xFF), ("board_time_us", 0, 0xFFFFFFFF)):
        values = col[column][imu]
        if not ((values >= lo) & (values <= hi)).all():  # NaN, a missing count, fails both
            return False
    pose = np.isnan(np.column_stack([col[c][cmd] for c in ("true_x_m", "true_y_m", "true_heading_deg")]))
    if np.isnan(col["port_deg"][cmd]).any() or np.isnan(col["starboard_deg"][cmd]).any() or (
            pose.any(axis=1) & ~pose.all(axis=1)).any():
        return False
    return _frames_pass(*(df[c][frames].to_numpy(dtype=object, na_value="") for c in ("kind", "state", "detail")))


def _frames_pass(kinds: Any, states: Any, details: Any) -> bool:
    """HELLO and STATUS rows decode as replay's reader decodes them (a few rows a second: row by row)."""
    previous: p.Hello | None = None
    decode, status_type = p.decode, p.Status
    try:
        for kind, state, detail in zip(kinds, states, details, strict=True):
            raw = bytes.fromhex(detail)
            if kind == "hello":
                previous, _ = _hello_row(raw, state, previous)
            elif type(decode(raw)) is not status_type:
                return False
    except (ValueError, p.FrameError, struct.error, HpsctlError):
        return False
    return True


def _damaged_log(pd: Any, info: LogInfo) -> Any:
    """A log with damaged rows: read row by row as replay reads it, to find and name them, then every row pandas
    can split, with a damaged value as a missing one."""
    with open(info.path, encoding="utf-8", errors="replace") as f:
        comments = 0
        for line in f:
            if not line.startswith("#"):
                break
            comments += 1
    for _ in hpsctl_rows(info, parallel=False):  # reads the meta block and finds damaged rows as replay does
        pass
    # Everything as text first, so a damaged value becomes a missing one instead of failing the whole file.
    raw = pd.read_csv(info.path, skiprows=comments, dtype=str, keep_default_na=False, on_bad_lines="skip",
                      encoding_errors="replace")
    return pd.DataFrame({c: _column(pd, raw[c] if c in raw else pd.Series([""] * len(raw)), c) for c in COLUMNS})


def _column(pd: Any, text: Any, name: str) -> Any:
    if name in TEXT_COLUMNS:
        return text.where(text != "", None).astype("string")
    numbers = pd.to_numeric(text.where(text != "", None), errors="coerce")
    if name in INT_COLUMNS:
        return numbers.round().astype("Int64")
    return numbers.astype("float64")
