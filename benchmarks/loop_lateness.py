"""Real-clock loop lateness: the control loop against the simulated board on wall time.

    python benchmarks/loop_lateness.py [--seconds S]

Runs the full loop (link poll, station, command) at 100 Hz and at 1 kHz, each
twice in this one run: with the wall clock's final spin (the default) and
with sleep alone, so that the difference is a ratio measured side by side.
Lateness is tick start minus its absolute deadline.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import statistics
import threading
import time

from hpsctl.clock import WallClock
from hpsctl.config import load_config
from hpsctl.links.sim import SimLink
from hpsctl.loop import ControlLoop
from hpsctl.metrics import RunMetrics
from hpsctl.sim.board import SimBoard
from hpsctl.sim.scenarios import make_scenario
from hpsctl.station import Station


def run(rate_hz: float, seconds: float, spin: bool) -> dict[str, float]:
    cfg = load_config(overrides=[f"loop.rate_hz={rate_hz}"])
    clock = WallClock.for_period(1.0 / rate_hz) if spin else WallClock(spin_s=0.0)
    board = SimBoard(cfg, make_scenario("calm", cfg.sim), 0)
    link = SimLink(board, clock)
    link.open()
    station = Station(cfg)
    metrics = RunMetrics(station.period_s, 2.0, 45.0)
    loop = ControlLoop(station, link, clock, metrics, None, link)
    cpu0 = resource.getrusage(resource.RUSAGE_SELF)
    wall0 = time.monotonic()
    loop.run(seconds, threading.Event())
    wall = time.monotonic() - wall0
    cpu1 = resource.getrusage(resource.RUSAGE_SELF)
    link.close()
    lat = sorted(x * 1e3 for x in metrics.lateness_s[10:])
    q = statistics.quantiles(lat, n=100)
    cpu = (cpu1.ru_utime - cpu0.ru_utime + cpu1.ru_stime - cpu0.ru_stime) / wall
    return {"p50": statistics.median(lat), "p99": q[98], "max": lat[-1], "cpu": cpu,
            "skipped": metrics.skipped_ticks, "ticks": len(lat)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    args = ap.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} CPUs, {platform.python_implementation()} "
          f"{platform.python_version()}, {platform.system()} {platform.release()}")
    print("(the simulated board's own thread runs beside the loop, as in `hpsctl run`)")
    for rate in (100.0, 1000.0):
        results = {}
        for name, spin in (("sleep+spin", True), ("sleep only", False)):
            r = results[name] = run(rate, args.seconds, spin)
            print(f"{rate:6.0f} Hz {name:10s}: lateness p50 {r['p50']:.3f} ms, p99 {r['p99']:.3f} ms, "
                  f"max {r['max']:.3f} ms, skipped {r['skipped']}, CPU {100 * r['cpu']:.0f} % "
                  f"({r['ticks']} ticks)")
        a, b = results["sleep+spin"], results["sleep only"]
        print(f"{rate:6.0f} Hz ratio sleep-only/spin: p50 {b['p50'] / max(a['p50'], 1e-6):.1f}x, "
              f"p99 {b['p99'] / max(a['p99'], 1e-6):.1f}x")


if __name__ == "__main__":
    main()
