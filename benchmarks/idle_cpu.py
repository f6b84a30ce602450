"""CPU used by a real-time `hpsctl run --link sim` at 100 Hz: the loop, the simulated board's thread, the log.

    python benchmarks/idle_cpu.py [--seconds 20] [--runs 3]

Each run is `hpsctl run --link sim --duration S --no-dashboard` on the wall
clock (the loop sleeps to each deadline; the simulated board advances in its
own thread), with the log on and with it off. Reported: the process's CPU
time (user + system) over its wall time, start-up included, min / median /
max over the runs; and the same with the start-up (a 0.5 s run's CPU)
taken out.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from harness import child, hpsctl, spread, start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    start()
    with tempfile.TemporaryDirectory() as d:
        for log in (False, True):
            opts = ["--log", str(Path(d) / "run.csv")] if log else ["--no-log"]
            pct, steady = [], []
            for k in range(args.runs):
                if log:
                    opts = ["--log", str(Path(d) / f"run{k}.csv")]
                base = child(hpsctl("run", "--link", "sim", "--duration", "0.5", "--no-dashboard", "--no-log"),
                             cwd=Path(d))
                r = child(hpsctl("run", "--link", "sim", "--duration", f"{args.seconds:g}", "--no-dashboard", *opts),
                          cwd=Path(d))
                pct.append(100 * r.cpu_s / r.wall_s)
                steady.append(100 * (r.cpu_s - base.cpu_s) / (r.wall_s - base.wall_s))
            what = "log on" if log else "no log"
            print(f"run --link sim {args.seconds:g} s at 100 Hz, {what}: CPU {spread(pct, '.1f', ' %')} of one core; "
                  f"start-up taken out: {spread(steady, '.1f', ' %')}")


if __name__ == "__main__":
    main()
