"""The reader's chunks (hpsctl.log.reader: a chunk of lines split and converted column by column, let through
RowOrder at once) give exactly what reading every line one by one gives: the same typed rows, bad lines, reasons
and progress, whether the damage is in a chunk or not."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from hpsctl.log import reader
from hpsctl.log.reader import CHUNK_LINES, open_rows
from tests.conftest import hpsctl_here, took_at_once


@pytest.fixture(scope="module")
def run_log(tmp_path_factory: pytest.TempPathFactory) -> list[str]:
    d = tmp_path_factory.mktemp("bulk")
    log = d / "run.csv"
    r = hpsctl_here("run", "--fast", "--duration", "11", "--log", str(log), "--no-calibration", cwd=d)
    assert r.returncode == 0, r.stderr
    lines = log.read_text().splitlines(keepends=True)
    assert sum(not line.startswith("#") for line in lines) > 2 * CHUNK_LINES + 100  # three chunks
    return lines


def _data_line(lines: list[str], kind: str, after: int) -> int:
    """The index of the first `kind` row at or after `after` lines into the file."""
    return next(i for i in range(after, len(lines)) if lines[i].split(",")[1] == kind)


def _copy(kind: str) -> Callable[[list[str]], None]:
    def damage(lines: list[str]) -> None:
        i = _data_line(lines, kind, CHUNK_LINES + 100)
        lines.insert(i, lines[i])
    return damage


def _swap(lines: list[str]) -> None:  # a tick's command after the next tick's sample
    i = _data_line(lines, "cmd", CHUNK_LINES + 100)
    lines[i], lines[i + 1] = lines[i + 1], lines[i]


def _moved_ahead(lines: list[str]) -> None:
    i = _data_line(lines, "cmd", CHUNK_LINES + 100)
    lines.insert(i - 6, lines.pop(i))


def _cell(text: str, column: int) -> Callable[[list[str]], None]:
    def damage(lines: list[str]) -> None:
        i = _data_line(lines, "imu", CHUNK_LINES + 100)
        cells = lines[i].split(",")
        cells[column] = text
        lines[i] = ",".join(cells)
    return damage


def _cut_field(lines: list[str]) -> None:
    i = _data_line(lines, "cmd", CHUNK_LINES + 100)
    lines[i] = lines[i].replace(",", "", 1)


DAMAGE: dict[str, Callable[[list[str]], None]] = {
    "none": lambda lines: None, "a copied command": _copy("cmd"), "a copied sample": _copy("imu"),
    "two rows swapped": _swap, "a command moved up": _moved_ahead, "a count out of range": _cell("256", 3),
    "nan as the time": _cell("nan", 0), "a field lost": _cut_field,
}


def _read(path: Path) -> tuple[Any, ...]:
    info, rows = open_rows(path, parallel=False)
    got = list(rows)
    return ([(type(row), row) for row in got], [type(getattr(row, "sample", None)) for row in got],
            [type(getattr(row, "true_pose", None)) for row in got], info.bad_lines, info.bad_reasons,
            info.misplaced_samples, info.bytes_read)


@pytest.mark.parametrize("name", list(DAMAGE))
def test_chunks_read_as_every_line_one_by_one(name: str, run_log: list[str], tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(reader, "_compiled", None)  # the Python's chunks (test_reader_kernel: the C parser's)
    lines = list(run_log)
    DAMAGE[name](lines)
    path = tmp_path / "log.csv"
    path.write_text("".join(lines))
    at_once = took_at_once(monkeypatch, "push_run")  # each chunk RowOrder was offered at once: let through?
    bulk = _read(path)
    # the HELLO's chunk is read line by line, the last (undamaged) at once, the second at once if undamaged
    assert at_once[-1] and (at_once == [True, True]) == (name == "none"), at_once
    monkeypatch.setattr(reader._Bulk, "rows", lambda self, chunk: None)
    one_by_one = _read(path)
    assert bulk == one_by_one
    assert bool(one_by_one[3]) == (name != "none")  # each damage is a bad line
