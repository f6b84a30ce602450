"""Replay speed: how many times faster than real time a 100 Hz log replays.

    python benchmarks/replay_speed.py [--minutes 60]

Makes a log of that length with `hpsctl run --fast` (the simulated board at
100 Hz: ~104 IMU rows and 100 command rows a second), then times
`hpsctl replay LOG --json` as a user runs it (a new process, so Python's
start-up is included), and checks the replay reproduced every command.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from machine import describe  # benchmarks/machine.py: run these as scripts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    print(describe())
    with tempfile.TemporaryDirectory() as d:
        log = Path(d) / "long.csv"
        seconds = args.minutes * 60
        subprocess.run([sys.executable, "-m", "hpsctl", "run", "--fast", "--scenario", "calm", "--duration",
                        str(seconds), "--log", str(log), "--no-calibration", "--no-dashboard"],
                       check=True, capture_output=True, cwd=d)
        print(f"log: {seconds / 60:g} min at 100 Hz, {log.stat().st_size / 1e6:.0f} MB")
        times = []
        for _ in range(args.runs):
            t0 = time.perf_counter()
            r = subprocess.run([sys.executable, "-m", "hpsctl", "replay", str(log), "--json"], check=True,
                               capture_output=True, text=True, cwd=d)
            times.append(time.perf_counter() - t0)
            summary = json.loads(r.stdout)
            assert summary["max_command_diff_deg"] == 0.0, summary["max_command_diff_deg"]
        best, worst = min(times), max(times)
        print(f"replay: best {best:.2f} s, worst {worst:.2f} s over {args.runs} runs: "
              f"{seconds / best:.0f}x to {seconds / worst:.0f}x real time; max_command_diff_deg 0")


if __name__ == "__main__":
    main()
