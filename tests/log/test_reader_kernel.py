"""The log reader's C parser (hpsctl/log/_reader.c) against the Python reading it stands in for: the same rows.

Where the install built it, hpsctl.log.reader reads a log's bytes a chunk at a time through it and hands any
chunk with anything odd in it back to the Python, line by line; where it was not built, the Python reads the
text. Both must give the same typed rows, bad lines, reasons, misplaced samples, progress and meta, on a clean log
and on damaged copies of it, in process and through the reading process; and its numbers must be float()'s,
bit for bit."""

from __future__ import annotations

import math
import multiprocessing
import random
import shutil
import struct
import sys
import sysconfig
import time
import types
from collections.abc import Callable, Generator
from pathlib import Path
from typing import Any

import pytest

from hpsctl.core import kernel
from hpsctl.log import reader
from hpsctl.log.reader import CHUNK_LINES, open_rows
from hpsctl.log.rows import COLUMNS
from tests.conftest import hpsctl_here, took_at_once

needs_parser = pytest.mark.skipif(reader._compiled is None, reason="the log reader's C parser is not built here")


def _compiler() -> bool:
    cc = (sysconfig.get_config_var("CC") or "cc").split()[0]
    return shutil.which(cc) is not None and sys.platform != "win32"


@pytest.mark.skipif(not _compiler(), reason="no C compiler: the install reads logs with the Python")
def test_an_install_with_a_c_compiler_reads_logs_with_the_c_parser() -> None:
    assert reader._compiled is not None, "setup.py did not build hpsctl/log/_reader.c: pip install -e . again"
    assert reader._compiled.API == reader.READER_API


def test_a_parser_of_another_version_is_not_used(monkeypatch: pytest.MonkeyPatch) -> None:
    old = types.ModuleType("hpsctl.log._reader")
    old.API = reader.READER_API - 1  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "hpsctl.log._reader", old)
    monkeypatch.delattr("hpsctl.log._reader", raising=False)
    assert kernel.load_kernel("hpsctl.log._reader", reader.READER_API) is None


@needs_parser
def test_a_layout_past_its_own_column_count_is_refused() -> None:
    """An index at or past the layout's count would read a cell no line filled (split_line fills only that many):
    refused, whatever the header made of it. Not reachable from a log, whose header makes the layout."""
    assert reader._compiled is not None
    layout = reader._Columns(list(COLUMNS)).layout()
    assert layout is not None
    line = b",".join([b"1.0", b"event"] + [b""] * (len(COLUMNS) - 2)) + b"\n"
    reader._compiled.parse(line, 0, len(line), layout)  # the header's own layout is taken
    for count in (max(layout[1:]), 0, reader.MAX_C_COLUMNS + 1):
        bad = (count, *layout[1:])
        with pytest.raises(ValueError, match="a column index out of range"):
            reader._compiled.parse(line, 0, len(line), bad)


@pytest.fixture(scope="module")
def run_log(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    d = tmp_path_factory.mktemp("reader-kernel")
    log = d / "run.csv"
    r = hpsctl_here("run", "--fast", "--duration", "11", "--log", str(log), "--no-calibration", cwd=d)
    assert r.returncode == 0, r.stderr
    data = log.read_bytes()
    assert data.count(b"\n") > 2 * CHUNK_LINES + 100  # three chunks
    return data


def _at(lines: list[bytes], kind: bytes, after: int = CHUNK_LINES + 100) -> int:
    """The index of the first `kind` row at or after `after` lines into the file (in the second chunk)."""
    return next(i for i in range(after, len(lines)) if lines[i].split(b",")[1:2] == [kind])


def _cell(kind: bytes, column: int, text: bytes) -> Callable[[list[bytes]], None]:
    def damage(lines: list[bytes]) -> None:
        i = _at(lines, kind)
        cells = lines[i].split(b",")
        cells[column] = text
        lines[i] = b",".join(cells)
    return damage


def _copy(kind: bytes) -> Callable[[list[bytes]], None]:
    def damage(lines: list[bytes]) -> None:
        i = _at(lines, kind)
        lines.insert(i, lines[i])
    return damage


def _swap(lines: list[bytes]) -> None:
    i = _at(lines, b"cmd")
    lines[i], lines[i + 1] = lines[i + 1], lines[i]


def _moved_up(lines: list[bytes]) -> None:
    i = _at(lines, b"cmd")
    lines.insert(i - 6, lines.pop(i))


def _moved_down(lines: list[bytes]) -> None:
    i = _at(lines, b"imu")
    lines.insert(i + 40, lines.pop(i))


def _field_lost(lines: list[bytes]) -> None:
    i = _at(lines, b"cmd")
    lines[i] = lines[i].replace(b",", b"", 1)


def _replace(old: bytes, new: bytes, kind: bytes = b"imu", after: int = CHUNK_LINES + 100
             ) -> Callable[[list[bytes]], None]:
    def damage(lines: list[bytes]) -> None:
        i = _at(lines, kind, after)
        lines[i] = lines[i].replace(old, new, 1)
    return damage


def _insert(line: bytes, after: int = CHUNK_LINES + 100) -> Callable[[list[bytes]], None]:
    def damage(lines: list[bytes]) -> None:
        lines.insert(_at(lines, b"imu", after), line)
    return damage


def _event_with_a_comma(lines: list[bytes]) -> None:  # csv's quoting, at its neighbour's time
    i = _at(lines, b"imu")
    t = lines[i].split(b",")[0]
    lines.insert(i, t + b',event,,,,,,,,,,,,,,,,,,"a, b",,,\r')


def _at_chunk_edge(lines: list[bytes]) -> None:  # a copied sample as the first line of the third chunk
    header = next(i for i, line in enumerate(lines) if line.startswith(b"host_time_s"))
    i = header + 1 + 2 * CHUNK_LINES
    i = next(k for k in range(i - 3, len(lines)) if lines[k].split(b",")[1:2] == [b"imu"])
    lines.insert(i + 1, lines[i])


def _moved_to_a_chunk_edge(lines: list[bytes]) -> None:  # a sample moved down to the third chunk's first line
    header = next(i for i, line in enumerate(lines) if line.startswith(b"host_time_s"))
    edge = header + 1 + 2 * CHUNK_LINES
    i = next(k for k in range(edge - 40, edge) if lines[k].split(b",")[1:2] == [b"imu"])
    lines.insert(edge, lines.pop(i))  # the chunks' lines stay where they were: the second one lacks a sample


def _board_clock_wraps(lines: list[bytes]) -> None:  # the board's microseconds pass 2**32 in the second chunk
    wrap_at = int(lines[_at(lines, b"imu")].split(b",")[2])
    for i, line in enumerate(lines):
        cells = line.split(b",")
        if cells[1:2] == [b"imu"]:
            cells[2] = b"%d" % ((int(cells[2]) - wrap_at) % 2**32)
            lines[i] = b",".join(cells)


def _cut(lines: list[bytes]) -> None:  # the last line cut mid-row, without its newline
    lines[-2] = lines[-2][: len(lines[-2]) // 2]
    del lines[-1]


def _no_last_newline(lines: list[bytes]) -> None:
    del lines[-1]


def _lf_only(lines: list[bytes]) -> None:
    lines[:] = [line.removesuffix(b"\r") for line in lines]


def _columns(n: int) -> Callable[[list[bytes]], None]:
    """Columns hpsctl does not write added to the header and to every row (empty), to `n` in all: the C parser
    takes up to MAX_C_COLUMNS, the Python more (a header of exactly 64 was a ValueError traceback)."""
    def damage(lines: list[bytes]) -> None:
        header = next(i for i, line in enumerate(lines) if line.startswith(b"host_time_s"))
        extra = n - (lines[header].count(b",") + 1)
        names = b"".join(b",x%d" % k for k in range(extra))
        for i in range(header, len(lines)):
            body = lines[i].removesuffix(b"\r")
            if body:
                lines[i] = body + (names if i == header else b"," * extra) + lines[i][len(body):]
    return damage


DAMAGE: dict[str, Callable[[list[bytes]], None]] = {
    "none": lambda lines: None,
    "a copied command": _copy(b"cmd"), "a copied sample": _copy(b"imu"), "a copied status": _copy(b"status"),
    "two rows swapped": _swap, "a command moved up": _moved_up, "a sample moved down": _moved_down,
    "a copy at a chunk's edge": _at_chunk_edge, "a sample moved down to a chunk's edge": _moved_to_a_chunk_edge,
    "the board's clock wrapping": _board_clock_wraps,
    "a command without its roll": _cell(b"cmd", 10, b""), "a command without its truth": _cell(b"cmd", 17, b""),
    "a quoted state": _cell(b"cmd", 16, b'"active"'), "a quoted event": _replace(b",data fresh: control on,",
                                                                                 b',"data fresh: control on",',
                                                                                 b"event", after=0),
    "thirteen digits": _cell(b"imu", 4, b"0000000000001"),
    # more than two chunks of lines to the text reading, in the C parser's third chunk: its progress is the text's
    "a run of lone carriage returns": _insert(b"\r" * 2200, after=2 * CHUNK_LINES + 100),
    "a field lost": _field_lost, "a count out of range": _cell(b"imu", 4, b"32768"),
    "a sequence number out of range": _cell(b"imu", 3, b"256"), "a negative board time": _cell(b"imu", 2, b"-1"),
    "fourteen digits": _cell(b"imu", 4, b"00000000000001"), "twelve digits": _cell(b"imu", 4, b"000000000001"),
    "a count as 1.5": _cell(b"imu", 5, b"1.5"), "a count with a plus": _cell(b"imu", 5, b"+5"),
    "a count -0": _cell(b"imu", 5, b"-0"),
    "nan as the time": _cell(b"imu", 0, b"nan"), "inf as a fin": _cell(b"cmd", 14, b"inf"),
    "1e400 as the truth": _cell(b"imu", 17, b"1e400"), "x as the rate": _cell(b"cmd", 11, b"x"),
    "1_0 as a fin": _cell(b"cmd", 15, b"1_0"), "a space in a number": _cell(b"cmd", 15, b" 1.5"),
    "1e-400 as the truth": _cell(b"cmd", 17, b"1e-400"), "an empty fin": _cell(b"cmd", 14, b""),
    "a pose without its y": _cell(b"cmd", 21, b""), "a pose without its x": _cell(b"cmd", 20, b""),
    "a ninth-column value on a sample": _cell(b"imu", 12, b"x"),
    "a quote": _replace(b",imu,", b',"imu",'), "bytes that are not UTF-8": _replace(b",imu,", b",im\xff\xfe,"),
    "a replacement character": _replace(b",imu,", b",imu\xef\xbf\xbd,"), "a NUL byte": _replace(b",imu,", b",i\x00u,"),
    "a lone carriage return": _replace(b",imu,", b",imu\r,", after=2 * CHUNK_LINES + 100),  # chunk 2 parsed
    "a blank line": _insert(b"\r"),
    "an unknown kind": _replace(b",imu,", b",imx,"), "a HELLO later on": _replace(b",status,", b",hello,", b"status"),
    "an event with a comma": _event_with_a_comma,
    "a bad status frame": _cell(b"status", 19, b"00ff"),
    "the last line cut": _cut, "no newline at the end": _no_last_newline, "lines ending in LF alone": _lf_only,
    "63 columns": _columns(reader.MAX_C_COLUMNS - 1), "64 columns": _columns(reader.MAX_C_COLUMNS),
    "65 columns": _columns(reader.MAX_C_COLUMNS + 1),
}


# the damage that leaves every line readable (float() and int() take those cells; a status's copy is no fault)
CLEAN = ("none", "lines ending in LF alone", "twelve digits", "a count -0", "1_0 as a fin", "a space in a number",
         "1e-400 as the truth", "a pose without its x", "a ninth-column value on a sample", "a count with a plus",
         "an event with a comma", "a copied status", "a quote", "the board's clock wrapping",
         "a command without its roll", "a command without its truth", "a quoted state", "a quoted event",
         "63 columns", "64 columns", "65 columns")


def _read(path: Path, *, parallel: bool = False) -> tuple[Any, ...]:
    info, rows = open_rows(path, parallel=parallel)
    if parallel:
        rows = reader._parallel_rows(info)
    got = list(rows)
    return ([(type(row), row) for row in got], [type(getattr(row, "sample", None)) for row in got],
            [type(getattr(row, "true_pose", None)) for row in got],
            [tuple(map(type, row)) for row in got],  # None where the Python gives None, floats where floats
            info.bad_lines, info.bad_reasons, info.misplaced_samples, info.bytes_read, info.meta)


def _damaged(run_log: bytes, name: str, tmp_path: Path) -> Path:
    lines = run_log.split(b"\n")
    DAMAGE[name](lines)
    path = tmp_path / "log.csv"
    path.write_bytes(b"\n".join(lines))
    return path


@needs_parser
@pytest.mark.parametrize("name", list(DAMAGE))
def test_the_c_parser_reads_as_the_python(name: str, run_log: bytes, tmp_path: Path,
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    path = _damaged(run_log, name, tmp_path)
    parsed = took_at_once(monkeypatch, "push_parsed")  # each chunk the C parser read: let through at once?
    compiled = _read(path)
    # more columns than the C parser takes: the Python reads every chunk
    assert any(parsed) == (name != "65 columns"), parsed or "the C parser read no chunk"
    monkeypatch.setattr(reader, "_compiled", None)
    python = _read(path)
    assert compiled == python
    assert bool(python[4]) == (name not in CLEAN), python[4:6]
    if name in CLEAN:  # every chunk it read let through at once (the first, with the HELLO, is the Python's)
        assert all(parsed), parsed


@needs_parser
@pytest.mark.parametrize("name", ["none", "a copied sample", "bytes that are not UTF-8", "the last line cut"])
def test_the_reading_process_sends_what_it_parsed(name: str, run_log: bytes, tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """Its chunks cross the pipe as bytes, their rows made in the replaying process: the same rows."""
    path = _damaged(run_log, name, tmp_path)
    parallel = _read(path, parallel=True)
    assert parallel == _read(path)
    monkeypatch.setattr(reader, "_compiled", None)
    assert parallel == _read(path)


def _chunk_floats(texts: list[str]) -> list[float]:
    """Each text as a command row's port fin, parsed by the C parser."""
    assert reader._compiled is not None
    header = COLUMNS
    columns = reader._Columns(list(header))
    layout = columns.layout()
    lines = []
    for k, text in enumerate(texts):
        cells = [""] * len(header)
        cells[header.index("host_time_s")], cells[header.index("kind")] = str(k), "cmd"
        cells[header.index("port_deg")], cells[header.index("starboard_deg")] = text, "0.0"
        lines.append(",".join(cells) + "\r\n")
    data = "".join(lines).encode()
    chunk = reader._compiled.parse(data, 0, len(data), layout)
    assert type(chunk) is tuple, texts
    return [row.port_deg for row in reader._compiled.rows(chunk, 0, len(texts))]


@needs_parser
def test_its_numbers_are_floats_bits(run_log: bytes) -> None:
    """float()'s double, bit for bit: every number cell of a log, and the reprs of random doubles of every
    exponent (17 digits, subnormals, the largest), and decimal texts a repr would not give."""
    rng = random.Random(20261225)
    texts = [cell.decode() for line in run_log.split(b"\n") if b",cmd," in line or b",imu," in line
             for cell in line.rstrip(b"\r").split(b",")[10:] if cell and not cell[:1].isalpha()]  # not the states
    doubles = [struct.unpack("<d", struct.pack("<Q", rng.getrandbits(64)))[0] for _ in range(4000)]
    texts += [repr(x) for x in doubles if math.isfinite(x)]
    texts += [repr(rng.uniform(-1, 1)) for _ in range(2000)] + ["5e-324", "2.2250738585072014e-308",
              "1.7976931348623157e308", "-0.0", "0.1", "9007199254740993", "1e23", "8.98846567431158e307",
              "2.4703282292062328e-324", "0.500000000000000166533453693773481063544750213", "1.", ".5"]
    # about the fast path's edges: mantissas up to 2**54 (exact up to 2**53), powers of ten past the exact 1e22
    for _ in range(4000):
        digits, exponent = str(rng.randrange(2**54 >> rng.randrange(54))), rng.randint(-26, 26)
        point = rng.randrange(len(digits) + 1)
        sign = "-" if rng.random() < 0.3 else ""
        texts.append(f"{sign}{digits[:point] or '0'}.{digits[point:] or '0'}" if rng.random() < 0.5 else
                     f"{sign}{digits}e{exponent}")
    texts += ["9007199254740992", "9007199254740992e22", "9007199254740993e-22", "1e22", "1e-22", "1e-23",
              "0.0000000000000000000001", "4503599627370497.5", "-0e5", "0e-400", "1e0300", "7e-0022"]
    for start in range(0, len(texts), CHUNK_LINES):
        part = texts[start:start + CHUNK_LINES]
        got = _chunk_floats(part)
        assert [struct.pack("<d", x) for x in got] == [struct.pack("<d", float(t)) for t in part]


@needs_parser
def test_it_leaves_to_the_python_what_float_takes_otherwise() -> None:
    """Cells that float() reads, or refuses, in ways a repr never needs: the chunk is the Python's."""
    assert reader._compiled is not None
    for text in ["nan", "inf", "1e400", "-1e400", "1_0", " 1", "+1", "0x10", "1e", "e5", "-", "", "1.5.5",
                 "9" * 60]:
        header = COLUMNS
        cells = [""] * len(header)
        cells[0], cells[1], cells[14], cells[15] = "1.0", "cmd", text, "0.0"
        data = (",".join(cells) + "\r\n").encode()
        assert reader._compiled.parse(data, 0, len(data), reader._Columns(list(header)).layout()) == \
            reader._compiled.ODD, text


def test_a_replay_that_stops_early_ends_the_reading_process(run_log: bytes, tmp_path: Path,
                                                           monkeypatch: pytest.MonkeyPatch,
                                                           capfd: pytest.CaptureFixture[str]) -> None:
    """Closing the rows (replay's cleanup, after an error of its own) ends the reading process at once, without a
    traceback: it was left blocked on a full pipe, then killed mid-send by the interpreter's exit."""
    monkeypatch.setattr(reader, "PARALLEL_FROM_BYTES", 0)
    path = tmp_path / "log.csv"
    path.write_bytes(run_log * 2)  # more than a pipe holds: the process blocks in a send
    _, rows = open_rows(path)
    assert isinstance(rows, Generator)
    next(rows)
    started = time.monotonic()
    rows.close()
    assert time.monotonic() - started < 2.0
    assert multiprocessing.active_children() == []
    assert "Traceback" not in capfd.readouterr().err


@needs_parser
def test_a_chunks_bytes_are_the_same_whatever_the_memory_held_before(run_log: bytes) -> None:
    """A chunk crosses to the replaying process as bytes: its records' padding and the fields their `has` bits
    leave unset are zeros, not what the allocator's memory held (the same log gives the same bytes in every run,
    and no uninitialised memory goes down the pipe)."""
    assert reader._compiled is not None
    lines = [line for line in run_log.split(b"\n") if line and not line.startswith(b"#")]
    layout = reader._Columns(lines[0].decode().rstrip("\r").split(",")).layout()
    body = b"\n".join(lines[CHUNK_LINES:2 * CHUNK_LINES]) + b"\n"  # the second chunk: samples and commands
    chunks = []
    for litter in (0xAA, 0x55):
        blocks = [bytes([litter]) * CHUNK_LINES * n for n in (16, 48, 96)]
        del blocks  # freed, and of the sizes the parser's arrays take: it may well be given them
        chunks.append(reader._compiled.parse(body, 0, len(body), layout))
    assert type(chunks[0]) is tuple and chunks[0] == chunks[1]
