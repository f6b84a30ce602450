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
import math
import resource
import statistics
import sys
import threading
import time

from harness import BenchmarkFailed, check, start  # benchmarks/harness.py: run these as scripts
from rich.console import Console

from hpsctl.commands.dashboard import View, render
from hpsctl.core.metrics import RunMetrics
from hpsctl.core.station import Station, Tick
from hpsctl.links.sim import SimLink
from hpsctl.platform.clock import WallClock
from hpsctl.runtime.config_file import load_config
from hpsctl.runtime.loop import ControlLoop
from hpsctl.sim.board import SimBoard
from hpsctl.sim.scenarios import make_scenario


def draw(loop: ControlLoop, station: Station, clock: WallClock, stop: threading.Event, drawn: list[int]) -> None:
    """The dashboard's work: render the live panel ten times a second (View by keyword: its fields change)."""
    console = Console(file=io.StringIO(), width=100, force_terminal=True)
    while not stop.wait(0.1):
        snap = loop.snapshot
        console.print(render(View(tick=snap.tick, health=snap.health, link_name="sim", link_state="up",
                                  now_s=snap.t_s, lateness_p99_ms=snap.lateness_p99_ms, deadband_deg=2.0,
                                  fin_limit_deg=45.0, log_path=None, log_rows=0, failsafe=False, override=False,
                                  speed_m_s=0.5, gain_scale=1.0, speed_keys=False)))
        check("roll" in console.file.getvalue(), "the dashboard drew nothing")  # type: ignore[attr-defined]
        console.file = io.StringIO()
        drawn[0] += 1


class Recording(RunMetrics):
    """The run's metrics, and every tick's lateness kept: exact percentiles for a short benchmark."""

    def __init__(self, period_s: float, deadband_deg: float, delta_limit_deg: float) -> None:
        super().__init__(period_s, deadband_deg, delta_limit_deg)
        self.every_lateness_s: list[float] = []

    def on_tick(self, tick: Tick, lateness_s: float = 0.0, compute_s: float = 0.0,
                true_roll_deg: float | None = None) -> None:
        self.every_lateness_s.append(lateness_s)
        super().on_tick(tick, lateness_s, compute_s, true_roll_deg)


def nearest_rank(ordered: list[float], q: float) -> float:
    """The q-th percentile of sorted values, one of them (so never past the max)."""
    return ordered[max(0, math.ceil(q / 100 * len(ordered)) - 1)]


def run(rate_hz: float, seconds: float, spin: bool, dashboard: bool = False) -> dict[str, float]:
    cfg = load_config(overrides=[f"loop.rate_hz={rate_hz}"])
    clock = WallClock.for_period(1.0 / rate_hz) if spin else WallClock(spin_s=0.0)
    board = SimBoard(cfg, make_scenario("calm", cfg), 0)
    link = SimLink(board, clock)
    link.open()
    station = Station(cfg)
    metrics = Recording(station.period_s, 2.0, 45.0)
    loop = ControlLoop(station=station, link=link, clock=clock, metrics=metrics, truth=link)
    cpu0 = resource.getrusage(resource.RUSAGE_SELF)
    wall0 = time.monotonic()
    stop_drawing = threading.Event()
    drawn = [0]
    drawer = threading.Thread(target=draw, args=(loop, station, clock, stop_drawing, drawn), name="dashboard")
    if dashboard:
        drawer.start()
    loop.run(seconds, threading.Event())
    stop_drawing.set()
    if dashboard:
        drawer.join()
    wall = time.monotonic() - wall0
    cpu1 = resource.getrusage(resource.RUSAGE_SELF)
    link.close()
    if loop.error is not None:
        raise BenchmarkFailed(f"the control loop failed: {loop.error!r}") from loop.error
    check(not dashboard or drawn[0] >= max(1, int(seconds * 5)), f"the dashboard was drawn {drawn[0]} times")
    lat = sorted(x * 1e3 for x in metrics.every_lateness_s[10:])
    check(len(lat) >= 1 and len(lat) + metrics.skipped_ticks >= int(0.9 * (seconds * rate_hz - 10)),
          f"{len(lat)} ticks and {metrics.skipped_ticks} skipped in {seconds:g} s at {rate_hz:g} Hz")
    cpu = (cpu1.ru_utime - cpu0.ru_utime + cpu1.ru_stime - cpu0.ru_stime) / wall
    return {"p50": statistics.median(lat), "p99": nearest_rank(lat, 99), "max": lat[-1], "cpu": cpu,
            "skipped": metrics.skipped_ticks, "ticks": len(lat)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    args = ap.parse_args()
    start()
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
