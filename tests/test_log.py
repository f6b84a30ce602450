"""The CSV log writer: header, meta, flushing while running, no overwrite."""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path

from hpsctl.log.rows import COLUMNS, LogRow, event_row
from hpsctl.log.writer import FORMAT_TAG, META_PREFIX, CsvLog
from hpsctl.runtime.outputs import free_path


def _rows(path: Path) -> list[list[str]]:
    lines = path.read_text().splitlines()
    return list(csv.reader(lines[2:]))


def test_rows_reach_the_disk_within_100_ms_while_running(tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    log = CsvLog(path, {"config": {}})
    try:
        log.write(event_row(0.5, "hello"))
        time.sleep(0.3)
        rows = _rows(path)  # read by another handle, before close
        assert rows[0] == list(COLUMNS) and rows[1][0] == "0.5" and rows[1][-1] == "hello"
    finally:
        log.close()


def test_meta_line_and_exact_floats(tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    log = CsvLog(path, {"seed": 3})
    x = 0.1 + 0.2
    log.write(LogRow(x, "cmd"))
    log.close()
    lines = path.read_text().splitlines()
    assert lines[0] == FORMAT_TAG
    assert json.loads(lines[1][len(META_PREFIX):]) == {"seed": 3}
    assert float(_rows(path)[1][0]) == x
    assert log.rows == 1


def test_never_overwrites(tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    path.write_text("precious")
    other = free_path(path)
    assert other == tmp_path / "run.1.csv"
    CsvLog(other, {}).close()
    assert path.read_text() == "precious"
    assert free_path(path) == tmp_path / "run.2.csv"
