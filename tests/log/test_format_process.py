"""The log's rows formatted in a process of its own (log/format_process.py): the same bytes, and no row lost
however the child fares."""

from __future__ import annotations

import contextlib
import csv
import io
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from hpsctl.core import protocol as p
from hpsctl.log import format_process
from hpsctl.log import writer as log_module
from hpsctl.log.format_process import RowFormatter
from hpsctl.log.rows import LogRow, event_row
from hpsctl.log.writer import CsvLog
from tests.conftest import STAY_UNTIL_KILLED, FullAfter, process_ended, wait_until

ODD_ROWS = [
    LogRow(0.1 + 0.2, "imu", 2**32 - 1, 255, -32768, 32767, 0, 1, -1, 2, 1e-300, -0.0, float("inf"),
           float("-inf"), float("nan"), 123456789.123456789, "active", 5e-324, None, None, 1.0, -2.5, 359.99),
    event_row(2.0, 'a "quoted", comma\nand a new line, \r, é, ∞'),
    event_row(3.0, ""),
    LogRow(4.0, "hello", state="new", detail="01ff" * 40),
]


def _csv(rows: list[LogRow]) -> bytes:
    buf = io.StringIO()
    csv.writer(buf).writerows(rows)
    return buf.getvalue().encode("utf-8")


def _rows(n: int) -> list[LogRow]:
    return [LogRow(k * 0.01 + 1 / 3, "cmd", None, k, roll_deg=k / 7, state="active") if k % 3 else
            event_row(k * 0.01, f"row {k}") for k in range(n)]


def test_the_child_makes_the_bytes_the_writer_would() -> None:
    """Mutation: the child's float text (repr) or its line ends changed."""
    f = RowFormatter()
    try:
        assert f.format(ODD_ROWS) == _csv(ODD_ROWS)
        assert f.format(ODD_ROWS[1:2]) == _csv(ODD_ROWS[1:2])  # the child's buffer emptied between batches
        assert f.batches == 2 and not f.failed and f.pid is not None
        pid = f.pid
    finally:
        f.close()
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)  # ended and reaped: not even a zombie left


def test_a_fast_drain_is_formatted_apart_into_the_same_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Mutation: the writer formatting every drain itself (the child never used)."""
    rows = _rows(log_module.APART_AFTER_ROWS + 3 * log_module.BATCH_ROWS + 17)
    apart = CsvLog(tmp_path / "apart.csv", {})
    for row in rows:
        apart.write(row)
    apart.close()
    monkeypatch.setattr(log_module, "APART_ROWS", 10**9)
    here = CsvLog(tmp_path / "here.csv", {})
    for row in rows:
        here.write(row)
    here.close()
    assert apart._formatter.batches >= 1 and here._formatter.batches == 0 and here._formatter.pid is None
    assert (tmp_path / "apart.csv").read_bytes() == (tmp_path / "here.csv").read_bytes()
    assert apart.rows == here.rows == len(rows) and apart.rows_lost == 0


@pytest.fixture
def apart_at_once(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(log_module, "APART_AFTER_ROWS", 0)


def test_a_short_log_starts_no_child(tmp_path: Path) -> None:
    """A short run's rows are formatted in the writer: a child would cost its start (seconds on a busy machine).
    Mutation: the child started at the first long drain."""
    log = CsvLog(tmp_path / "run.csv", {})
    for row in _rows(log_module.APART_AFTER_ROWS - 1):
        log.write(row)
    log.close()
    assert log.rows == log_module.APART_AFTER_ROWS - 1 and log._formatter.pid is None
    assert log._formatter.batches == 0 and not log._formatter.failed


def _half_written(path: Path) -> tuple[CsvLog, list[LogRow], int]:
    """A log with the first half of its rows written, the child running and having formatted some."""
    rows = _rows(4 * log_module.BATCH_ROWS)
    log = CsvLog(path, {})
    half = len(rows) // 2
    for row in rows[:half]:
        log.write(row)
    wait_until(lambda: log._formatter.batches > 0, what="a batch formatted by the child")
    return log, rows, half


@pytest.mark.usefixtures("apart_at_once")
def test_a_child_killed_mid_run_loses_no_row(tmp_path: Path) -> None:
    """Mutation: a batch the child did not answer dropped, or written as what the child sent."""
    path = tmp_path / "run.csv"
    log, rows, half = _half_written(path)
    proc = log._formatter._proc
    assert proc is not None
    proc.kill()
    proc.wait()
    for row in rows[half:]:
        log.write(row)
    log.close()
    assert log._formatter.failed and log.error is None
    assert log.rows == len(rows) and log.rows_lost == 0
    assert path.read_bytes().split(b"\r\n", 1)[1] == _csv(rows)


def test_a_child_ignores_a_ctrl_c_the_parent_handles() -> None:
    """Mutation: the child without its SIGINT ignored (the run's last rows formatted in the loop's process)."""
    f = RowFormatter()
    try:
        assert f.format(ODD_ROWS) == _csv(ODD_ROWS)
        assert f.pid is not None
        os.kill(f.pid, signal.SIGINT)  # sent before the next batch: a child it killed would not answer that one
        assert f.format(ODD_ROWS) == _csv(ODD_ROWS) and not f.failed and f.batches == 2
    finally:
        f.close()


@pytest.mark.usefixtures("apart_at_once")
def test_a_value_marshal_does_not_carry_is_formatted_in_the_writer(tmp_path: Path) -> None:
    """An enum (an int subclass) in a row: that batch is formatted in the writer's thread, the next ones apart.
    Mutation: the marshal error not caught (the writer thread dies, the rows are lost)."""
    f = RowFormatter()
    odd = [LogRow(1.0, "cmd", seq=p.FrameType.HELLO), *ODD_ROWS]
    try:
        assert f.format(odd) is None and not f.failed
        assert f.format(ODD_ROWS) == _csv(ODD_ROWS)
    finally:
        f.close()
    path = tmp_path / "run.csv"
    log = CsvLog(path, {})
    rows = odd * (log_module.APART_ROWS // len(odd) + 1)
    for row in rows:
        log.write(row)
    log.close()
    assert log.rows == len(rows) and path.read_bytes().split(b"\r\n", 1)[1] == _csv(rows)


@pytest.mark.usefixtures("apart_at_once")
def test_a_full_disk_through_the_child_keeps_whole_rows(tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    log = CsvLog(path, {}, opener=lambda q: FullAfter(q, 50_000))
    rows = _rows(3 * log_module.BATCH_ROWS)
    for row in rows:
        log.write(row)
    log.close()
    assert log._formatter.batches >= 1 and log.error is not None
    assert log.rows > 0 and log.rows + log.rows_lost == len(rows)
    body = path.read_bytes().split(b"\r\n", 1)[1]
    assert body == _csv(rows[:log.rows])


def test_a_writer_killed_leaves_no_child_behind(tmp_path: Path) -> None:
    """The child ends when its input closes: a parent killed -9 closes it."""
    code = ("import sys, time\nfrom pathlib import Path\nfrom hpsctl.log import writer\n"
            "from hpsctl.log.writer import CsvLog\nfrom hpsctl.log.rows import event_row\nwriter.APART_AFTER_ROWS = 0\n"
            f"log = CsvLog(Path({str(tmp_path / 'run.csv')!r}), {{}})\n"
            "for k in range(5000):\n    log.write(event_row(k * 0.01, 'x'))\n"
            "deadline = time.monotonic() + 60\n"
            "while log._formatter.pid is None and time.monotonic() < deadline:  # the writer starts it at a drain\n"
            "    time.sleep(0.005)\n"
            "print(log._formatter.pid, flush=True)\n" + STAY_UNTIL_KILLED)
    parent = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert parent.stdout is not None
        child = int(parent.stdout.readline())
        assert not process_ended(child)
        parent.kill()
        parent.wait(timeout=10)
        wait_until(lambda: process_ended(child), what="the child to end")
    finally:
        if parent.poll() is None:
            parent.kill()


def test_a_child_that_stops_answering_costs_a_wait_not_the_run_s_end(tmp_path: Path,
                                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    """A stopped child (SIGSTOP: a debugger, a machine out of memory): the writer waits ANSWER_WAIT_S, kills it and
    formats the rows itself. Mutation: the answer waited for without a deadline (close() never returns)."""
    monkeypatch.setattr(format_process, "ANSWER_WAIT_S", 0.5)
    monkeypatch.setattr(log_module, "APART_AFTER_ROWS", 0)
    path = tmp_path / "run.csv"
    log, rows, half = _half_written(path)
    child = log._formatter.pid
    assert child is not None
    os.kill(child, signal.SIGSTOP)
    try:
        for row in rows[half:]:
            log.write(row)
        closing = threading.Thread(target=log.close, daemon=True)
        closing.start()
        closing.join(timeout=60.0)
        assert not closing.is_alive(), "close() waited on a stopped child"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.kill(child, signal.SIGKILL)
    assert log._formatter.failed and process_ended(child)
    assert log.rows == len(rows) and log.rows_lost == 0 and path.read_bytes().split(b"\r\n", 1)[1] == _csv(rows)
