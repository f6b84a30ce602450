"""Stream decode throughput against pymavlink, and command round trips over real links.

    pip install pymavlink   # benchmark-only
    python benchmarks/link_throughput.py [--mb 4] [--seconds 8]

1. Decode: a byte stream of one-sample IMU frames (COBS + 0x00, as on USB)
   through `Packetizer.feed` and `protocol.decode`, against pymavlink's
   `MAVLink.parse_buffer` on a MAVLink 2 RAW_IMU stream of the same byte
   size, in the same run, both fed 4 KiB chunks. Reported as frames/s and as
   the ratio.
2. Round trip: `hpsctl simboard` as its own process on a pseudo-terminal and
   on loopback UDP, the real SerialLink/UdpLink and the control loop at
   100 Hz; COMMAND -> board -> STATUS echo, less the board's own hold time.
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable

from machine import describe  # benchmarks/machine.py: run these as scripts

from hpsctl import protocol as p
from hpsctl.clock import WallClock
from hpsctl.config import load_config
from hpsctl.health import percentile
from hpsctl.links.base import Link
from hpsctl.loop import ControlLoop
from hpsctl.metrics import RunMetrics
from hpsctl.station import Station


def our_stream(size: int) -> tuple[bytes, int]:
    chunks, n, total = [], 0, 0
    while total < size:
        s = p.ImuSample(n & 0xFF, (n * 9615) & 0xFFFFFFFF, n % 300, -n % 200, 7, 100, -16384, 900)
        enc = p.cobs_frame(p.encode_imu([s]))
        chunks.append(enc)
        total += len(enc)
        n += 1
    return b"".join(chunks), n


def mavlink_stream(size: int) -> tuple[bytes, int]:
    from pymavlink.dialects.v20 import common as mavlink

    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    chunks, n, total = [], 0, 0
    while total < size:
        msg = mavlink.MAVLink_raw_imu_message(n * 9615, n % 300, -n % 200, 7, 100, -16384, 900, 1, 2, 3, 0, 25)
        enc = msg.pack(mav)
        chunks.append(enc)
        total += len(enc)
        n += 1
    return b"".join(chunks), n


def timed(fn: Callable[[], int]) -> tuple[float, int]:
    t0 = time.perf_counter()
    count = fn()
    return time.perf_counter() - t0, count


def decode_ours(data: bytes) -> int:
    rx = p.Packetizer()
    n = 0
    decode = p.decode
    for i in range(0, len(data), 4096):
        for frame in rx.feed(data[i:i + 4096]):
            decode(frame)
            n += 1
    return n


def decode_mavlink(data: bytes) -> int:
    from pymavlink.dialects.v20 import common as mavlink

    mav = mavlink.MAVLink(None)
    mav.robust_parsing = True
    n = 0
    for i in range(0, len(data), 4096):
        msgs = mav.parse_buffer(data[i:i + 4096])
        n += len(msgs) if msgs else 0
    return n


def round_trip(link: Link, seconds: float) -> tuple[float | None, float | None, int]:
    cfg = load_config()
    clock = WallClock.for_period(0.01)
    link.bind_clock(clock.now)
    link.open()
    station = Station(cfg)
    loop = ControlLoop(station=station, link=link, clock=clock, metrics=RunMetrics(0.01, 2, 45))
    loop.run(seconds, threading.Event())
    link.close()
    rtt = list(station.health.rtt_ms)
    return percentile(rtt, 50), percentile(rtt, 99), len(rtt)


def simboard(*args: str) -> tuple[subprocess.Popen[str], str]:
    proc = subprocess.Popen([sys.executable, "-m", "hpsctl", "simboard", *args], stdout=subprocess.PIPE, text=True,
                            env=dict(os.environ, HPSCTL_PORTS_DIR="/tmp/hpsctl-bench-ports"))
    assert proc.stdout is not None
    return proc, proc.stdout.readline().strip()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mb", type=float, default=4.0)
    ap.add_argument("--seconds", type=float, default=8.0)
    args = ap.parse_args()
    print(describe())
    size = int(args.mb * 1e6)
    ours, n_ours = our_stream(size)
    theirs, n_theirs = mavlink_stream(size)
    t_ours, got_ours = timed(lambda: decode_ours(ours))
    t_theirs, got_theirs = timed(lambda: decode_mavlink(theirs))
    assert got_ours == n_ours and got_theirs == n_theirs, (got_ours, n_ours, got_theirs, n_theirs)
    fo, fm = got_ours / t_ours, got_theirs / t_theirs
    print(f"decode, {len(ours) / 1e6:.1f} MB each: hpsctl {fo:,.0f} frames/s ({len(ours) / t_ours / 1e6:.1f} MB/s, "
          f"{len(ours) / n_ours:.0f} B/frame); pymavlink {fm:,.0f} msgs/s ({len(theirs) / t_theirs / 1e6:.1f} MB/s, "
          f"{len(theirs) / n_theirs:.0f} B/msg)")
    print(f"decode ratio hpsctl/pymavlink: {fo / fm:.1f}x messages/s, "
          f"{(len(ours) / t_ours) / (len(theirs) / t_theirs):.1f}x bytes/s")

    from hpsctl.links.serial import SerialLink
    from hpsctl.links.udp import UdpLink

    proc, pty = simboard("--serial-pty")
    try:
        p50, p99, n = round_trip(SerialLink(pty), args.seconds)
    finally:
        proc.terminate()
        proc.wait()
    print(f"round trip over a pty: p50 {p50:.3f} ms, p99 {p99:.3f} ms ({n} STATUS echoes)")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc, _ = simboard("--udp", f"127.0.0.1:{port}")
    try:
        p50, p99, n = round_trip(UdpLink("127.0.0.1", port), args.seconds)
    finally:
        proc.terminate()
        proc.wait()
    print(f"round trip over loopback UDP: p50 {p50:.3f} ms, p99 {p99:.3f} ms ({n} STATUS echoes)")


if __name__ == "__main__":
    main()
