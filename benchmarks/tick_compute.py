"""Per-tick compute of the station: decode -> scale -> estimate -> control -> encode.

    python benchmarks/tick_compute.py [--ticks N]

One tick here is what the loop does at 100 Hz with a one-sample IMU frame:
`Station.receive` on the bare frame, then `Station.tick`, which runs the
cascade and encodes the COMMAND. Frames come from the simulated board ahead
of time so that only the station is timed. Prints median, p90 and p99 in us (wall clock, per tick),
and the CPU time of the whole loop per tick.
"""

from __future__ import annotations

import argparse
import statistics
import time

from harness import check, start  # benchmarks/harness.py: run these as scripts

from hpsctl.core import protocol as p
from hpsctl.core.station import ENGAGED, Kind, Station
from hpsctl.runtime.config_file import load_config
from hpsctl.sim.board import SimBoard
from hpsctl.sim.scenarios import make_scenario


def frames(n: int) -> list[bytes]:
    cfg = load_config()
    board = SimBoard(cfg, make_scenario("initial-roll", cfg), 1)
    out: list[bytes] = []
    board.attach(lambda f, peer: out.append(f) if f[0] == p.FrameType.IMU else None)
    board.advance_to(n / cfg.sim.sensor.odr_hz + 0.001)
    return out[:n]


def measure(ticks: int, controller: str = "cascade") -> tuple[list[float], float]:
    """(wall us of each tick after the warm-up, CPU us per tick over the whole loop: the shared machine's
    other work is not in it, this loop's own bookkeeping is)"""
    cfg = load_config(overrides=[f"control.controller={controller}"])
    station = Station(cfg)
    board = SimBoard(cfg, make_scenario("initial-roll", cfg), 1)
    # the board's answer to the station's OPEN: the session opens (a HELLO without OPENED would be ignored,
    # and every tick below would time a station that waits, with no estimate and no control)
    opened = station.receive(p.encode_hello(board.hello(challenge=station.session.challenge, opened=True)), 0.0)
    check(opened.kind is Kind.HELLO, f"the station did not adopt the board's HELLO: {opened.kind}")
    data = frames(ticks)
    check(len(data) == ticks, f"the board made {len(data)} of {ticks} frames")
    period = station.period_s
    clock = time.perf_counter_ns
    out = []
    engaged = 0
    cpu0 = time.thread_time()
    for k, raw in enumerate(data):
        t = k * period
        t0 = clock()
        got = station.receive(raw, t)
        tick = station.tick(t)
        out.append((clock() - t0) / 1e3)
        check(len(got.estimates) == 1 and len(tick.frames) == 1, f"tick {k}: no estimate or no command")
        engaged += tick.state in ENGAGED
    cpu_us = (time.thread_time() - cpu0) / len(data) * 1e6
    check(engaged >= 0.9 * len(data), f"the controller ran on {engaged} of {len(data)} ticks")
    return out[min(100, len(out) // 10):], cpu_us  # leave out the warm-up


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=60_000)
    args = ap.parse_args()
    start()
    for controller in ("cascade", "thesis"):
        wall_us, cpu_us = measure(args.ticks, controller)
        us = sorted(wall_us)
        check(len(us) >= 2, f"{len(us)} ticks measured: give more --ticks")
        q = statistics.quantiles(us, n=100)
        print(f"{controller:8s} per tick: median {statistics.median(us):.2f} us, p90 {q[89]:.2f} us, "
              f"p99 {q[98]:.2f} us over {len(us)} ticks; CPU {cpu_us:.2f} us per tick over the loop")


if __name__ == "__main__":
    main()
