"""Per-tick compute of the station: decode -> scale -> estimate -> control -> encode.

    python benchmarks/tick_compute.py [--ticks N]

One tick here is what the loop does at 100 Hz with a one-sample IMU frame:
`Station.receive` on the bare frame, then `Station.tick`, which runs the
cascade and encodes the COMMAND. Frames come from the simulated board ahead
of time so that only the station is timed. Prints median, p90 and p99 in us.
"""

from __future__ import annotations

import argparse
import statistics
import time

from machine import describe  # benchmarks/machine.py: run these as scripts

from hpsctl import protocol as p
from hpsctl.config import load_config
from hpsctl.sim.board import SimBoard
from hpsctl.sim.scenarios import make_scenario
from hpsctl.station import Station


def frames(n: int) -> list[bytes]:
    cfg = load_config()
    board = SimBoard(cfg, make_scenario("initial-roll", cfg), 1)
    out: list[bytes] = []
    board.attach(lambda f, peer: out.append(f) if f[0] == p.FrameType.IMU else None)
    board.advance_to(n / cfg.sim.sensor.odr_hz + 0.001)
    return out[:n]


def measure(ticks: int, controller: str = "cascade") -> list[float]:
    cfg = load_config(overrides=[f"control.controller={controller}"])
    station = Station(cfg)
    board = SimBoard(cfg, make_scenario("initial-roll", cfg), 1)
    station.receive(p.encode_hello(board.hello(challenge=station.session.challenge)), 0.0)  # the session opens
    data = frames(ticks)
    period = station.period_s
    clock = time.perf_counter_ns
    out = []
    for k, raw in enumerate(data):
        t = k * period
        t0 = clock()
        station.receive(raw, t)
        station.tick(t)
        out.append((clock() - t0) / 1e3)
    return out[100:]  # leave out the warm-up


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=60_000)
    args = ap.parse_args()
    print(describe())
    for controller in ("cascade", "thesis"):
        us = sorted(measure(args.ticks, controller))
        q = statistics.quantiles(us, n=100)
        print(f"{controller:8s} per tick: median {statistics.median(us):.2f} us, p90 {q[89]:.2f} us, "
              f"p99 {q[98]:.2f} us over {len(us)} ticks")


if __name__ == "__main__":
    main()
