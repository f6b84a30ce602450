"""`hpsctl bench control --json` on every core against one: wall time, CPU time, and the same JSON.

    python benchmarks/study_speed.py [--workers N] [--runs 1] [-- BENCH OPTIONS...]

Each run is a new `hpsctl bench control --json` process with `--workers N` (default: all cores), then one
with `--workers 1`. CPU time is the whole process tree's: this script makes itself the subreaper of what it
starts (Linux's PR_SET_CHILD_SUBREAPER), so the pool's fork server, which outlives the command by a moment and
is never waited for by it, and the workers it forked are reaped here and counted in RUSAGE_CHILDREN. Reported:
wall, CPU, wall over CPU (1: one core busy; 1/N: N cores busy), and that both JSONs are the same byte for byte.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import resource
import sys
import time

from harness import check, hpsctl, spread, start

PR_SET_CHILD_SUBREAPER = 36


def _children_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def tree(argv: list[str]) -> tuple[float, float, bytes]:
    """(wall s, CPU s of the command and every process under it, stdout) of one run to its end."""
    read, write = os.pipe()
    cpu0, t0 = _children_cpu_s(), time.perf_counter()
    pid = os.fork()
    if pid == 0:
        os.dup2(write, 1)
        devnull = os.open(os.devnull, os.O_RDWR)
        os.dup2(devnull, 0)
        os.dup2(devnull, 2)
        os.execv(argv[0], argv)
    os.close(write)
    out = b""
    while chunk := os.read(read, 1 << 16):
        out += chunk
    os.close(read)
    _, status = os.waitpid(pid, 0)
    wall = time.perf_counter() - t0
    check(os.waitstatus_to_exitcode(status) == 0, f"{' '.join(argv)} failed")
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline:  # the orphans (fork server, resource tracker) end once they see it gone
        try:
            if os.waitpid(-1, os.WNOHANG)[0] == 0:
                time.sleep(0.01)
        except ChildProcessError:
            break
    return wall, _children_cpu_s() - cpu0, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("bench", nargs="*", help="bench control's own options, after --")
    args = ap.parse_args()
    check(sys.platform == "linux", "counts the pool's processes as a subreaper: Linux only")
    start()
    check(ctypes.CDLL(None).prctl(PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0) == 0, "prctl(PR_SET_CHILD_SUBREAPER)")
    pool = [] if args.workers is None else ["--workers", str(args.workers)]
    figures: dict[str, tuple[list[float], list[float]]] = {"pool": ([], []), "one": ([], [])}
    for _ in range(args.runs):
        outputs = []
        for label, workers in (("pool", pool), ("one", ["--workers", "1"])):
            wall, cpu, out = tree(hpsctl("bench", "control", "--json", *args.bench, *workers))
            figures[label][0].append(wall)
            figures[label][1].append(cpu)
            outputs.append(out)
        check(outputs[0] == outputs[1], "--workers 1 gave another JSON")
    for label, (walls, cpus) in figures.items():
        name = "--workers 1" if label == "one" else " ".join(pool) or "all cores"
        ratios = [w / c for w, c in zip(walls, cpus, strict=True)]
        print(f"bench control {' '.join(args.bench)} ({name}): wall {spread(walls, '.1f', ' s')}; "
              f"CPU {spread(cpus, '.1f', ' s')}; wall/CPU {spread(ratios, '.2f')}")
    print(f"JSON: the same byte for byte in {args.runs} of {args.runs}")


if __name__ == "__main__":
    main()
