"""Start-up cost of `hpsctl`: CPU time of its help and of a one-second --fast run, and where the imports go.

    python benchmarks/startup.py [--runs 10] [--against DIR]

1. `hpsctl --help`, `hpsctl run --help` and `hpsctl run --fast --duration 1
   --json` (log on, in a temporary directory), each as a new process, its CPU
   time (user + system), min / median / max over the runs.
2. The same command under `python -X importtime`: the total import time, the
   heaviest top-level packages (cumulative), and whether numpy, matplotlib,
   python-control, scipy, pydantic or the calibration wizard were imported.

With `--against DIR` (a folder that holds another hpsctl package, e.g. an
export of main: `git archive main hpsctl | tar -x -C DIR`) each run of this
hpsctl is followed by one of that one, under the same load, and both are
reported.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from harness import child, hpsctl, spread, start, versions

COMMANDS = ("--help", "run --help", "run --fast --duration 1 --json")
WATCHED = ("numpy", "matplotlib", "control", "scipy", "pydantic", "hpsctl.commands.wizard",
           "hpsctl.runtime.calibration", "typer", "click", "rich", "serial", "bleak")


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
    ap.add_argument("--against", help="a folder holding another hpsctl package, alternated run by run")
    args = ap.parse_args()
    start()
    runs = versions(args.against)
    cpus: dict[tuple[str, str], list[float]] = {(c, label): [] for c in COMMANDS for label, _ in runs}
    walls: dict[tuple[str, str], list[float]] = {key: [] for key in cpus}
    with tempfile.TemporaryDirectory() as d:
        for _ in range(args.runs):
            for command in COMMANDS:
                for label, env in runs:
                    r = child(hpsctl(*command.split()), cwd=Path(d), env=env)
                    cpus[command, label].append(r.cpu_s)
                    walls[command, label].append(r.wall_s)
        for (command, label), cpu in cpus.items():
            print(f"{command}{' (' + label + ')' if label else ''}: "
                  f"CPU {spread(cpu, '.3f', ' s')}; wall {spread(walls[command, label], '.3f', ' s')}")
        total, rows = import_profile(Path(d))
    print(f"-X importtime: {total:.0f} ms of imports in all; the heaviest at the first two levels (cumulative):")
    for level, name, ms in sorted((r for r in rows if r[0] <= 1), key=lambda r: -r[2])[:12]:
        print(f"  {ms:7.1f} ms  {'  ' * level}{name}")
    first = {name: ms for _, name, ms in reversed(rows)}
    print("imported: " + ", ".join(f"{w} ({first[w]:.0f} ms)" if w in first else f"{w} no" for w in WATCHED))


if __name__ == "__main__":
    main()
