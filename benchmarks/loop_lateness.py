"""Real-clock loop lateness: the control loop against the simulated board on wall time.

    python benchmarks/loop_lateness.py [--seconds S]

Runs the full loop (link poll, station, command) at 100 Hz and at 1 kHz, each
twice in this one run: with the wall clock's final spin (the default) and
with sleep alone, so that the difference is a ratio measured side by side.
Then at 100 Hz with the dashboard drawn at 10 Hz from another thread, as
`hpsctl run` does, at Python's default GIL switch interval (5 ms) and at the
0.1 ms that `run` sets. Lateness is tick start minus its absolute deadline.
"""

from __future__ import annotations

import argparse
import io
import resource
import statistics
import sys
import threading
import time

from machine import describe  # benchmarks/machine.py: run these as scripts
from rich.console import Console

from hpsctl.clock import WallClock
from hpsctl.config import load_config
from hpsctl.dashboard import View, render
from hpsctl.links.sim import SimLink
from hpsctl.loop import ControlLoop
from hpsctl.metrics import RunMetrics
from hpsctl.sim.board import SimBoard
from hpsctl.sim.scenarios import make_scenario
from hpsctl.station import Station


def draw(loop: ControlLoop, station: Station, clock: WallClock, stop: threading.Event) -> None:
    """The dashboard's work: render the live panel ten times a second."""
    console = Console(file=io.StringIO(), width=100, force_terminal=True)
    while not stop.wait(0.1):
        snap = loop.snapshot
        console.print(render(View(tick=snap.tick, health=snap.health, link_name="sim", link_state="up",
                                  now_s=snap.t_s, lateness_p99_ms=snap.lateness_p99_ms, deadband_deg=2.0,
                                  fin_limit_deg=45.0, log_path=None, log_rows=0, failsafe=False, override=False,
                                  speed_m_s=0.5, gain_scale=1.0, speed_keys=False)))
        console.file = io.StringIO()


def run(rate_hz: float, seconds: float, spin: bool, dashboard: bool = False) -> dict[str, float]:
    cfg = load_config(overrides=[f"loop.rate_hz={rate_hz}"])
    clock = WallClock.for_period(1.0 / rate_hz) if spin else WallClock(spin_s=0.0)
    board = SimBoard(cfg, make_scenario("calm", cfg), 0)
    link = SimLink(board, clock)
    link.open()
    station = Station(cfg)
    metrics = RunMetrics(station.period_s, 2.0, 45.0)
    loop = ControlLoop(station=station, link=link, clock=clock, metrics=metrics, truth=link)
    cpu0 = resource.getrusage(resource.RUSAGE_SELF)
    wall0 = time.monotonic()
    stop_drawing = threading.Event()
    if dashboard:
        threading.Thread(target=draw, args=(loop, station, clock, stop_drawing), daemon=True).start()
    loop.run(seconds, threading.Event())
    stop_drawing.set()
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
    print(describe())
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
    default = sys.getswitchinterval()
    with_dash = {}
    for name, interval in (("dashboard, 5 ms switch", default), ("dashboard, 0.1 ms switch", 0.0001)):
        sys.setswitchinterval(interval)
        r = with_dash[name] = run(100.0, args.seconds, True, dashboard=True)
        print(f"   100 Hz {name}: lateness p50 {r['p50']:.3f} ms, p99 {r['p99']:.3f} ms, max {r['max']:.3f} ms, "
              f"skipped {r['skipped']}, CPU {100 * r['cpu']:.0f} %")
    sys.setswitchinterval(default)
    a, b = with_dash["dashboard, 0.1 ms switch"], with_dash["dashboard, 5 ms switch"]
    print(f"   100 Hz ratio 5 ms/0.1 ms switch with the dashboard: p99 {b['p99'] / max(a['p99'], 1e-6):.1f}x")


if __name__ == "__main__":
    main()
