"""Replay speed: how many times faster than real time a 100 Hz log replays.

    python benchmarks/replay_speed.py [--minutes 60] [--runs 3] [--against DIR] [--log LOG]

Makes a log of that length with `hpsctl run --fast` (the simulated board at
100 Hz: ~104 IMU rows and 100 command rows a second), then times
`hpsctl replay LOG --json` as a user runs it (a new process, so Python's
start-up is included), and checks the replay reproduced every command.
Reported: the log's duration over the replay's wall time (min / median /
max over the runs), and its CPU time (user + system, the parsing process
included), split into the replaying process's own and the parsing one's (the rest): the wall time follows the
larger of the two.

With `--against DIR` (a folder that holds another hpsctl package, e.g. an
export of main: `git archive main hpsctl | tar -x -C DIR`) each run of this
hpsctl is followed by one of that one, under the same load, and both are
reported, with the ratio of their median CPU times (before over after).
The load average is printed before and after: on a shared machine compare
CPU, not wall. Exits non-zero if a replay fails or differs from the log.
`--log LOG` replays that log (of `--minutes`' length) instead of making one: an hour's takes minutes to make.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

# benchmarks/harness.py: run these as scripts
from harness import check, child, compare, hpsctl, load, spread, start, versions

# `python -m hpsctl` that tells its own CPU on stderr at exit; the parsing process, forked, ends by os._exit and
# tells nothing: its CPU is the rest of the child's (wait4 counts the processes a child waited for)
TOLD = "replaying process cpu_s "
_TELLING = ("import atexit, resource, runpy, sys\n"
            "def tell():\n"
            "    u = resource.getrusage(resource.RUSAGE_SELF)\n"
            f"    sys.stderr.write('\\n{TOLD}' + repr(u.ru_utime + u.ru_stime) + '\\n')\n"
            "atexit.register(tell)\n"
            "sys.argv = ['hpsctl', *sys.argv[1:]]\n"
            "runpy.run_module('hpsctl', run_name='__main__')\n")


def own_cpu_s(stderr: str) -> float:
    """The replaying process's CPU, as `_TELLING` told it."""
    lines = [line for line in stderr.splitlines() if line.startswith(TOLD)]
    check(len(lines) == 1, f"the replay told its CPU {len(lines)} times")
    return float(lines[0][len(TOLD):])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--against", help="a folder holding another hpsctl package, alternated run by run on the same log")
    ap.add_argument("--log", help="an existing log of that length to replay (not made anew)")
    args = ap.parse_args()
    start()
    runs = versions(args.against)
    with tempfile.TemporaryDirectory() as d:
        log = Path(args.log).resolve() if args.log else Path(d) / "long.csv"
        seconds = args.minutes * 60
        if not args.log:
            child(hpsctl("run", "--fast", "--scenario", "calm", "--duration", f"{seconds:g}", "--log", str(log),
                         "--no-calibration", "--no-dashboard"), cwd=Path(d), timeout_s=7200)
        print(f"log: {seconds / 60:g} min at 100 Hz, {log.stat().st_size / 1e6:.0f} MB; {load()}", flush=True)
        ratios: dict[str, list[float]] = {label: [] for label, _ in runs}
        walls: dict[str, list[float]] = {label: [] for label, _ in runs}
        cpus: dict[str, list[float]] = {label: [] for label, _ in runs}
        own: dict[str, list[float]] = {label: [] for label, _ in runs}
        for _ in range(args.runs):
            for label, env in runs:
                r = child([sys.executable, "-c", _TELLING, "replay", str(log), "--json"], cwd=Path(d), env=env)
                summary = json.loads(r.stdout)
                check(summary["max_command_diff_deg"] == 0.0,
                      f"max_command_diff_deg {summary['max_command_diff_deg']}")
                check(abs(summary["duration_s"] - seconds) < 1.0, f"replayed {summary['duration_s']} s of {seconds:g}")
                ratios[label].append(seconds / r.wall_s)
                walls[label].append(r.wall_s)
                cpus[label].append(r.cpu_s)
                own[label].append(own_cpu_s(r.stderr))
        for label, _ in runs:
            what = f"replay of {seconds / 60:g} min{' (' + label + ')' if label else ''}"
            print(f"{what}: {spread(ratios[label], '.0f', 'x')} real time (wall), {spread(walls[label], '.2f', ' s')}; "
                  "max_command_diff_deg 0")
            print(f"{what}: CPU {spread(cpus[label], '.2f', ' s')} (both processes); "
                  f"{seconds / max(cpus[label]):.0f}x to {seconds / min(cpus[label]):.0f}x real time on CPU")
            print(f"{what}: CPU of the replaying process {spread(own[label], '.2f', ' s')}, of the parsing one "
                  f"{spread([c - o for c, o in zip(cpus[label], own[label], strict=True)], '.2f', ' s')}")
        compare(f"replay of {seconds / 60:g} min", cpus, runs)
        print(f"{load()} at the end", flush=True)

if __name__ == "__main__":
    main()
