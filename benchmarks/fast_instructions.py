"""Instructions a `run --fast` executes in its threads, by callgrind: a measure the machine's load does not move.

    python benchmarks/fast_instructions.py [--seconds 5] [--against DIR] [--runs 1] [--no-valgrind]

Runs `hpsctl run --fast --duration S --log F --no-calibration --no-dashboard --json --seed 3` under
`valgrind --tool=callgrind --toggle-collect=thread_run` (every thread but the main one: the loop with the
simulated board on it, the log writer; no imports) and prints the instructions (Ir) and the heaviest C
functions by inclusive count (the CSV writer, float formatting, the kernel). Two things paced by wall time
are paced by the run's own ticks instead: valgrind runs about 50x slower than the real thing, and would do
them 50x as often, and differently from run to run. The loop's snapshot for the dashboard (every 0.1 s of
wall time: every 4 to 15 simulated s at 40x to 150x) comes every simulated second, and the log writer's
drain (every 50 ms) only at its 2048 rows and at the end; the log's text is made by its child process from the
first drain (as it is in a run past its first 40 simulated s: `writer.APART_AFTER_ROWS`), whose instructions are
not counted here (it runs on the other core: docs/benchmarks.md, "The log's rows formatted apart and the link's
frames handed over"). With `--against DIR` (another hpsctl package)
each run of this one is followed by one of that one. `--no-valgrind` runs the same thing without valgrind
(a minute of valgrind's start-up saved; the suite's smoke run) and prints its CPU time instead.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

from harness import check, child, start

DRIVER = """
import itertools, sys, types
from hpsctl.runtime import loop
from hpsctl.log import writer
assert hasattr(loop, "time") and hasattr(writer, "DRAIN_EVERY_S"), "what this driver paces has moved"
ticks = itertools.count()
loop.time = types.SimpleNamespace(monotonic=lambda: next(ticks) * 0.001)  # a snapshot every 100 ticks
writer.DRAIN_EVERY_S = 1e9  # the writer drains at BATCH_ROWS and at the end
writer.APART_AFTER_ROWS = 0  # the child formats from the first drain, as past 40 s (unused by a writer without one)
sys.argv = ["hpsctl", *sys.argv[1:]]
from hpsctl.commands.entry import main
main()
"""

HEAVY = ("csv_writerows", "float_repr", "RollKernel_advance", "PyObject_Str")


def _run_argv(python: str, seconds: float, d: str) -> list[str]:
    return [python, "-c", DRIVER, "run", "--fast", "--duration", f"{seconds:g}", "--log", str(Path(d) / "f.csv"),
            "--no-calibration", "--no-dashboard", "--json", "--seed", "3"]


def callgrind(python: str, seconds: float, env: dict[str, str]) -> tuple[int, dict[str, int]]:
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "callgrind.out"
        argv = ["valgrind", "--tool=callgrind", "--toggle-collect=thread_run", f"--callgrind-out-file={out}",
                *_run_argv(python, seconds, d)]
        r = subprocess.run(argv, capture_output=True, text=True, cwd=d, env=env, check=False)
        check(r.returncode == 0, f"the run failed: {r.stderr[-2000:]}")
        total = int(re.search(r"^totals: (\d+)", out.read_text(), re.M).group(1))  # type: ignore[union-attr]
        ann = subprocess.run(["callgrind_annotate", "--inclusive=yes", str(out)], capture_output=True, text=True,
                             check=True).stdout
    heavy = {}
    for name in HEAVY:
        m = re.search(r"^\s*([\d,]+) .*:" + name + r" ", ann, re.M)
        heavy[name] = int(m.group(1).replace(",", "")) if m else 0
    return total, heavy


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--against", help="a folder holding another hpsctl package, alternated run by run")
    ap.add_argument("--no-valgrind", action="store_true", help="run the driver alone: its CPU, no count")
    args = ap.parse_args()
    start()
    runs: list[tuple[str, dict[str, str]]] = [("this", {k: v for k, v in os.environ.items() if k != "PYTHONPATH"})]
    if args.against:
        runs.append((f"against {args.against}", {**os.environ, "PYTHONPATH": args.against}))
    for _ in range(args.runs):
        for label, env in runs:
            if args.no_valgrind:
                with tempfile.TemporaryDirectory() as d:
                    r = child(_run_argv(sys.executable, args.seconds, d), cwd=Path(d), env=env)
                check(json.loads(r.stdout)["duration_s"] > 0, "the run did not run")
                print(f"{label}: the run without valgrind: {r.cpu_s:.2f} s CPU", flush=True)
                continue
            total, heavy = callgrind(sys.executable, args.seconds, env)
            parts = ", ".join(f"{k} {v / 1e6:.1f} M" for k, v in heavy.items())
            print(f"{label}: {total / 1e6:.1f} M instructions per {args.seconds:g} simulated s "
                  f"({total / args.seconds / 100 / 1e3:.0f} k a tick at 100 Hz); inclusive: {parts}", flush=True)


if __name__ == "__main__":
    main()
