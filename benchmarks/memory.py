"""Peak memory of `hpsctl run --fast` against simulated duration: flat, or growing per tick?

    python benchmarks/memory.py [--durations 60,3600,36000] [--no-log]

Each duration is its own `hpsctl run --fast --json` process at 100 Hz with
the log on (the default), in a temporary directory; its peak RSS comes from
the kernel (wait4's ru_maxrss), its wall and CPU time with it.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from harness import check, child, hpsctl, start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--durations", default="60,3600,36000", help="simulated seconds, comma-separated")
    ap.add_argument("--no-log", action="store_true", help="run without the CSV log")
    args = ap.parse_args()
    start()
    durations = [float(x) for x in args.durations.split(",")]
    base: float | None = None
    for seconds in durations:
        with tempfile.TemporaryDirectory() as d:
            log = ["--no-log"] if args.no_log else ["--log", str(Path(d) / "run.csv")]
            r = child(hpsctl("run", "--fast", "--duration", f"{seconds:g}", "--json", "--no-calibration",
                             "--no-dashboard", *log), cwd=Path(d), timeout_s=7200)
            check('"samples"' in r.stdout, f"no summary from the {seconds:g} s run")
        base = r.maxrss_mb if base is None else base
        print(f"run --fast {seconds:>8g} s simulated{' (no log)' if args.no_log else ''}: peak RSS "
              f"{r.maxrss_mb:.1f} MB ({r.maxrss_mb - base:+.1f} MB against the first), wall {r.wall_s:.1f} s, "
              f"CPU {r.cpu_s:.1f} s, {seconds / r.wall_s:.0f}x real time", flush=True)


if __name__ == "__main__":
    main()
