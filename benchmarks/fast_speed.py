"""How many times faster than real time `hpsctl run --fast` runs, with the log on.

    python benchmarks/fast_speed.py [--seconds 600] [--runs 3]

Each run is a new `hpsctl run --fast --duration S --json` process (start-up
included) at 100 Hz writing its CSV log in a temporary directory. Reported:
simulated seconds over wall seconds, and the process's CPU time, min /
median / max over the runs.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from harness import check, child, hpsctl, spread, start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=600.0)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--no-log", action="store_true")
    args = ap.parse_args()
    start()
    ratios, cpus = [], []
    for _ in range(args.runs):
        with tempfile.TemporaryDirectory() as d:
            log = ["--no-log"] if args.no_log else ["--log", str(Path(d) / "run.csv")]
            r = child(hpsctl("run", "--fast", "--duration", f"{args.seconds:g}", "--json", "--no-calibration",
                             "--no-dashboard", *log), cwd=Path(d))
            summary = json.loads(r.stdout)
            check(abs(summary["duration_s"] - args.seconds) < 0.02, f"ran {summary['duration_s']} s")
            check(args.no_log or summary["log_rows"] > summary["ticks"], "the log has fewer rows than ticks")
        ratios.append(args.seconds / r.wall_s)
        cpus.append(r.cpu_s)
    what = "no log" if args.no_log else "log on"
    print(f"run --fast {args.seconds:g} s, {what}: {spread(ratios, '.0f', 'x')} real time (wall)")
    print(f"run --fast {args.seconds:g} s, {what}: CPU {spread(cpus, '.2f', ' s')}; "
          f"{args.seconds / max(cpus):.0f}x to {args.seconds / min(cpus):.0f}x real time on CPU")


if __name__ == "__main__":
    main()
