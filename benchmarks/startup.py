"""Start-up cost of `hpsctl run`: CPU time of a one-second --fast run, and where the imports go.

    python benchmarks/startup.py [--runs 10]

1. `hpsctl run --fast --duration 1 --json` (log on, in a temporary
   directory) as a new process, its CPU time (user + system), min / median /
   max over the runs.
2. The same command under `python -X importtime`: the total import time, the
   heaviest top-level packages (cumulative), and whether numpy, matplotlib,
   python-control, scipy, pydantic or the calibration wizard were imported.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from harness import child, hpsctl, spread, start

WATCHED = ("numpy", "matplotlib", "control", "scipy", "pydantic", "hpsctl.commands.wizard",
           "hpsctl.runtime.calibration", "typer", "rich", "serial", "bleak")


def import_profile(cwd: Path) -> tuple[float, list[tuple[int, str, float]]]:
    """(total ms of all imports, [(nesting level, module, cumulative ms)] in import order)."""
    r = child([sys.executable, "-X", "importtime", "-m", "hpsctl", "run", "--fast", "--duration", "1", "--json"],
              cwd=cwd)
    rows: list[tuple[int, str, float]] = []
    total = 0.0
    for line in r.stderr.splitlines():
        parts = line[len("import time:"):].split("|") if line.startswith("import time:") else []
        if len(parts) != 3 or not parts[0].strip().isdigit():
            continue  # another line, or the header
        self_us, cum_us, name = parts
        total += float(self_us)
        level = (len(name) - len(name.lstrip()) - 1) // 2
        rows.append((level, name.strip(), float(cum_us) / 1e3))
    return total / 1e3, rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10)
    args = ap.parse_args()
    start()
    cpus, walls = [], []
    with tempfile.TemporaryDirectory() as d:
        for _ in range(args.runs):
            r = child(hpsctl("run", "--fast", "--duration", "1", "--json"), cwd=Path(d))
            cpus.append(r.cpu_s)
            walls.append(r.wall_s)
        print(f"run --fast --duration 1 --json: CPU {spread(cpus, '.3f', ' s')}; wall {spread(walls, '.3f', ' s')}")
        total, rows = import_profile(Path(d))
    print(f"-X importtime: {total:.0f} ms of imports in all; the heaviest at the first two levels (cumulative):")
    for level, name, ms in sorted((r for r in rows if r[0] <= 1), key=lambda r: -r[2])[:12]:
        print(f"  {ms:7.1f} ms  {'  ' * level}{name}")
    first = {name: ms for _, name, ms in reversed(rows)}
    print("imported: " + ", ".join(f"{w} ({first[w]:.0f} ms)" if w in first else f"{w} no" for w in WATCHED))


if __name__ == "__main__":
    main()
