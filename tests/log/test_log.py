"""The CSV log writer: header, meta, flushing while running, no overwrite."""

from __future__ import annotations

import csv
import errno
import itertools
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from hpsctl.core.errors import HpsctlError
from hpsctl.log.reader import open_rows
from hpsctl.log.rows import COLUMNS, LogRow, event_row
from hpsctl.log.writer import FORMAT_TAG, META_PREFIX, CsvLog
from hpsctl.platform.outputs import free_path
from tests.conftest import FullAfter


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
        assert rows[0] == list(COLUMNS) and rows[1][0] == "0.5" and rows[1][COLUMNS.index("detail")] == "hello"
        assert len(rows[1]) == len(COLUMNS)  # every row has every column, the ones after detail too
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


def _wait(condition: Callable[[], bool], timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.005)


def test_a_log_whose_disk_fills_keeps_whole_rows_and_counts_the_rest(tmp_path: Path) -> None:
    """Issue 24: rows were counted as written after ENOSPC, and close() raised it as a traceback."""
    path = tmp_path / "run.csv"
    log = CsvLog(path, {"seed": 3}, opener=lambda p: FullAfter(p, 20_000))
    header_bytes = path.stat().st_size
    for k in range(3000):
        log.write(event_row(k * 0.01, f"row {k}"))
        if k == 100:
            _wait(lambda: log.rows > 0)  # some rows on disk before the disk fills
    _wait(lambda: log.error is not None)
    assert log.failed_at is not None and log.error == os.strerror(errno.ENOSPC)
    log.close()  # no exception
    rows = _rows(path)[1:]
    assert 0 < log.rows == len(rows) < 3000 and log.rows + log.rows_lost == 3000
    assert [r[COLUMNS.index("detail")] for r in rows] == [f"row {k}" for k in range(log.rows)]
    assert path.read_bytes().endswith(b"\r\n") and header_bytes < path.stat().st_size <= 20_000
    assert log.warning is not None and f"after {log.rows} rows" in log.warning and "control goes on" in log.warning
    info, read = open_rows(path, parallel=False)
    assert sum(1 for _ in read) == log.rows and info.bad_lines == []  # it replays as it is


def test_a_header_that_does_not_fit_refuses_the_log_and_leaves_no_file(tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    with pytest.raises(HpsctlError) as info:
        CsvLog(path, {"config": {"x": "y" * 500}}, opener=lambda p: FullAfter(p, 300))
    msg = str(info.value)
    assert "header" in msg and "No space left on device" in msg and "300 of" in msg and "--log" in msg
    assert not path.exists()


def test_a_log_whose_directory_vanishes_says_so_and_counts_what_it_loses(tmp_path: Path) -> None:
    path = tmp_path / "day" / "run.csv"
    log = CsvLog(path, {})
    log.write(event_row(0.0, "first"))
    _wait(lambda: log.rows == 1)
    shutil.rmtree(tmp_path / "day")
    _wait(lambda: log.error is not None)
    for k in range(10):
        log.write(event_row(1.0 + k, "after"))
    log.close()
    assert log.error is not None and "deleted" in log.error
    assert log.rows == 1 and log.rows_lost == 10


@contextmanager
def small_filesystem(where: Path, size: str = "200k") -> Iterator[Path]:
    """A real filesystem that fills: a tmpfs of `size` (mounting needs root, as here and in CI)."""
    where.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)], capture_output=True,
                       text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a {size} tmpfs here (needs root): {r.stderr.strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], check=False)


def _fill_leaving(where: Path, free_bytes: int) -> None:
    st = os.statvfs(where)
    (where / "filler").write_bytes(b"x" * max(0, st.f_bavail * st.f_frsize - free_bytes))


@pytest.mark.parametrize("fast", [False, True], ids=["real-time", "fast"])
def test_a_run_logging_into_a_200_kb_filesystem_keeps_controlling_and_says_so(tmp_path: Path, fast: bool) -> None:
    """Issue 24: a disk that filled mid-run was said nowhere until an OSError traceback at exit (exit 1, no JSON),
    or with --fast a warning at the end and exit 0. Now: one line within a second, control on, the JSON summary
    with the rows written and lost, exit 3."""
    with small_filesystem(tmp_path / "small") as disk:
        _fill_leaving(disk, 60_000)  # a few seconds of rows at the real-time loop's 30 kB/s
        log, mcap = disk / "run.csv", disk / "run.mcap"
        # In real time the run is stopped (Ctrl-C) at its first status line after the warning, LOG_STOPPED on it:
        # by then it has controlled on for up to a second with no log, which the samples' rate below checks. Its
        # 60 s is only a bound. A --fast run's 30 s take about a second: it runs them.
        args = ["--fast", "--duration", "30", "--mcap", str(mcap)] if fast else ["--duration", "60"]
        proc = subprocess.Popen([sys.executable, "-m", "hpsctl", "run", *args, "--log", str(log), "--json",
                                 "--no-dashboard", "--no-calibration"], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, cwd=tmp_path)
        full_at: list[float] = []

        def watch_the_disk() -> None:  # when the disk has no page left, the next write of rows fails
            while proc.poll() is None and not full_at:
                if os.statvfs(disk).f_bavail == 0:
                    full_at.append(time.monotonic())
                time.sleep(0.002)

        watcher = threading.Thread(target=watch_the_disk, daemon=True)
        watcher.start()
        assert proc.stderr is not None and proc.stdout is not None
        warned_at = None
        stopped = False
        lines = []
        for line in proc.stderr:
            lines.append(line)
            if warned_at is None and line.startswith("warning: the log"):
                warned_at = time.monotonic()
            said = warned_at is not None and line.startswith("t=") and "LOG_STOPPED" in line
            if said and not fast and not stopped:
                stopped = True  # once: a second Ctrl-C during the run's cleanup would be another thing to test
                proc.send_signal(signal.SIGINT)
        out = proc.stdout.read()
        code = proc.wait(timeout=60)
        watcher.join()
        text = "".join(lines)
        held = log.stat().st_size
    assert code == 3 and "Traceback" not in text, text
    summary = json.loads(out)
    assert summary["exit_code"] == 3 and summary["error"] is None and summary["log_complete"] is False
    assert summary["log_error"] == os.strerror(errno.ENOSPC)
    assert summary["log_rows"] > 0 and summary["log_rows_lost"] > 0 and held > 0
    assert full_at and warned_at is not None, text
    assert warned_at - full_at[0] < 1.0, (warned_at - full_at[0], text)
    assert [ln for ln in lines if ln.startswith("warning: the log")] == [next(
        ln for ln in lines if ln.startswith("warning: the log"))]  # said once, not every second
    assert f"{summary['log_rows']} rows" in text
    # the status line (once a wall-clock second) flags it; a --fast run may end before its next one
    assert "LOG_STOPPED" in text or fast, text
    # control went on to the end, and the board acknowledged neutral fins
    assert summary["samples"] >= 0.9 * summary["duration_s"] * 104 and summary["fins_neutral_acknowledged"]
    if fast:
        assert summary["duration_s"] == pytest.approx(30.0, abs=0.05) and not summary["interrupted"]
    else:
        assert summary["interrupted"] and summary["duration_s"] < 60
    if fast:
        assert summary["mcap_error"] == os.strerror(errno.ENOSPC) and summary["mcap_rows_lost"] > 0
    print(f"\nfast={fast}: warned {warned_at - full_at[0]:.3f} s after the disk filled; rows written "
          f"{summary['log_rows']}, lost {summary['log_rows_lost']}; samples {summary['samples']}")


def test_a_run_whose_log_header_does_not_fit_does_not_start(tmp_path: Path) -> None:
    with small_filesystem(tmp_path / "small") as disk:
        _fill_leaving(disk, 1000)
        r = subprocess.run([sys.executable, "-m", "hpsctl", "run", "--fast", "--duration", "1", "--log",
                            str(disk / "run.csv"), "--json"], capture_output=True, text=True, cwd=tmp_path, timeout=60)
        left = sorted(p.name for p in disk.iterdir())
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("hpsctl: error")]
    assert r.returncode == 1 and "Traceback" not in r.stderr and len(errors) == 1, r.stderr
    assert "cannot write the header" in errors[0] and "nothing was started" in errors[0]
    summary = json.loads(r.stdout)
    assert summary["exit_code"] == 1 and "cannot write the header" in summary["error"] and summary["ticks"] == 0
    assert left == ["filler"]  # no partial log left behind


ROWS = 150  # 1.5 s of the loop's rows


def test_while_rows_are_written_new_ones_reach_the_disk_every_tenth_of_a_second(tmp_path: Path) -> None:
    """Mutation: the log flushed every 0.25 s instead of every 0.1 s.

    What a kill -9 (or a flat battery) loses is what is not on disk yet. Rows are written at the
    loop's 100 Hz for 1.5 s and the file is watched from outside the writer: new rows must show up
    in it at least every 0.1 s or so. The median gap is what is checked: a busy machine that
    starves a thread for a while only makes some gaps longer, never shorter, so it cannot hide a
    writer that waits a quarter of a second, and it cannot fail a writer that does not (about 15
    gaps at 0.1 s, 6 at 0.25 s: the median tells them apart).
    """
    path = tmp_path / "run.csv"
    log = CsvLog(path, {})
    grew: list[float] = []  # when the watcher saw new complete rows
    rows_seen = 0
    writing = threading.Event()
    done = threading.Event()

    def watch() -> None:
        nonlocal rows_seen
        with open(path, encoding="utf-8") as f:
            buffered = ""
            while not done.is_set():
                buffered += f.read()
                *lines, buffered = buffered.split("\n")
                new = sum(1 for line in lines if line[:1].isdigit())
                if new and writing.is_set():
                    grew.append(time.monotonic())
                rows_seen += new
                done.wait(0.002)  # the next look at the file, or the end of the writing

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    writing.set()
    start = time.monotonic()
    for k in range(ROWS):
        while time.monotonic() < start + k * 0.01:
            time.sleep(0.001)  # not a wait for an event: the rows come at the loop's 100 Hz, the test's stimulus
        log.write(event_row(round(k * 0.01, 2), "row"))
    writing.clear()
    log.close()
    done.set()
    watcher.join(timeout=10.0)
    assert len(list(csv.reader(path.read_text(encoding="utf-8").splitlines()[2:]))) == ROWS + 1  # header + rows
    gaps = sorted(b - a for a, b in itertools.pairwise(grew))
    assert len(gaps) >= 5, grew
    assert gaps[len(gaps) // 2] < 0.175, gaps
