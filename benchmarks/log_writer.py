"""The CSV log writer: how often its thread wakes, what a row costs the loop, and what kill -9 loses.

    python benchmarks/log_writer.py [--seconds 10] [--kills 10]

1. Wake-ups: a `CsvLog` fed the rows of a 100 Hz run on the wall clock (104
   imu rows, 100 cmd rows and 5 status rows a second, each written when it
   falls due), for S seconds. The writer thread's context switches come from
   /proc (voluntary + involuntary: each is a wake-up), per second. Also the
   CPU time of `write()` in the feeding thread, per row.
2. kill -9: a child process feeds a CsvLog the same way, each row stamped
   with CLOCK_MONOTONIC; it is killed with SIGKILL at a random moment 1-2 s
   in, and the loss is the kill's time less the newest complete row's stamp
   in the file, min / median / max over the kills.
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from harness import check, spread, start

from hpsctl.log.rows import LogRow
from hpsctl.log.writer import CsvLog

IMU_HZ, CMD_HZ, STATUS_HZ = 104.0, 100.0, 5.0


def imu_row(t: float, k: int) -> LogRow:
    return LogRow(t, "imu", k * 9615, k & 0xFF, 12, -34, 16384, 5, -7, 3, 0.123456789, -1.5, true_roll_deg=0.1234)


def cmd_row(t: float, k: int) -> LogRow:
    return LogRow(t, "cmd", None, k, None, None, None, None, None, None, 0.123456789, -1.5, 0.5, 1.25, 1.25, -1.25,
                  "active", 0.1234)


def status_row(t: float, k: int) -> LogRow:
    return LogRow(t, "status", detail="0b" * 24)


def feed(log: CsvLog, seconds: float, stamp: bool = False) -> tuple[int, float]:
    """Write a 100 Hz run's rows as they fall due; (rows, CPU s spent in write)."""
    streams = [(IMU_HZ, imu_row), (CMD_HZ, cmd_row), (STATUS_HZ, status_row)]
    due = [0.0] * len(streams)
    counts = [0] * len(streams)
    t0 = time.monotonic()
    rows, cpu = 0, 0.0
    while True:
        now = time.monotonic() - t0
        if now >= seconds:
            return rows, cpu
        for i, (hz, make) in enumerate(streams):
            while due[i] <= now:
                row = make(time.monotonic() if stamp else due[i], counts[i])
                c0 = time.thread_time()
                log.write(row)
                cpu += time.thread_time() - c0
                counts[i] += 1
                rows += 1
                due[i] += 1.0 / hz
        time.sleep(max(0.0, min(due) - (time.monotonic() - t0)))


def switches(tid: int) -> int:
    n = 0
    with open(f"/proc/self/task/{tid}/status", encoding="ascii") as f:
        for line in f:
            if line.startswith(("voluntary_ctxt_switches", "nonvoluntary_ctxt_switches")):
                n += int(line.split()[1])
    return n


def wakeups(seconds: float, d: Path) -> None:
    check(sys.platform == "linux", "counting the writer's wake-ups needs Linux's /proc/self/task")
    log = CsvLog(d / "wake.csv", {"benchmark": "log_writer"})
    tid = log._thread.native_id
    check(tid is not None, "the writer thread has no native id")
    assert tid is not None
    time.sleep(0.2)  # let it settle in its wait
    before = switches(tid)
    rows, cpu = feed(log, seconds)
    after = switches(tid)
    log.close()
    check(log.error is None and log.rows == rows, f"the log lost rows: {log.rows} of {rows}, {log.error}")
    print(f"writer thread: {(after - before) / seconds:.1f} wake-ups/s for {rows / seconds:.0f} rows/s "
          f"over {seconds:g} s; write() {1e6 * cpu / rows:.1f} us CPU per row in the feeding thread", flush=True)


def killed_child(path: str) -> None:
    log = CsvLog(Path(path), {"benchmark": "log_writer kill -9"})
    print("ready", flush=True)
    feed(log, 3600.0, stamp=True)


def last_stamp(path: Path) -> float:
    lines = path.read_text().splitlines(keepends=True)
    rows = [ln for ln in lines[3:] if ln.endswith("\n")]
    check(len(rows) > 0, f"{path}: no complete row after the kill")
    return float(rows[-1].split(",", 1)[0])


def kills(n: int, d: Path) -> None:
    losses = []
    for k in range(n):
        path = d / f"kill{k}.csv"
        proc = subprocess.Popen([sys.executable, __file__, "--child", str(path)], stdout=subprocess.PIPE, text=True)
        assert proc.stdout is not None
        check(proc.stdout.readline().strip() == "ready", "the child did not start")
        time.sleep(random.uniform(1.0, 2.0))
        os.kill(proc.pid, signal.SIGKILL)
        killed = time.monotonic()
        proc.wait()
        losses.append(killed - last_stamp(path))
    print(f"kill -9: rows lost for the last {spread(losses, '.3f', ' s')} before the kill", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--kills", type=int, default=10)
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        killed_child(args.child)
        return
    start()
    with tempfile.TemporaryDirectory() as d:
        wakeups(args.seconds, Path(d))
        kills(args.kills, Path(d))


if __name__ == "__main__":
    main()
