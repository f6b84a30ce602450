"""The line every benchmark prints first: the machine its numbers come from, and how fast it is this hour.

This VM's CPU time per instruction has moved 2.2-3x within hours with the code unchanged (docs/benchmarks.md,
"The two regressions bisected"): the line ends with its pace, the CPU time a fixed pure-Python workload takes
now (best of three; lower is faster), so that figures taken hours apart can be set against each other.
"""

from __future__ import annotations

import datetime as dt
import os
import platform
import time

PACE_ROUNDS = 3
PACE_STEPS = 200_000


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _memory_gb() -> str:
    try:
        pages, size = os.sysconf("SC_PHYS_PAGES"), os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return "? GB RAM"
    return f"{pages * size / 2**30:.0f} GB RAM"


class _Pendulum:
    __slots__ = ("angle", "rate")

    def __init__(self) -> None:
        self.angle, self.rate = 0.3, 0.0

    def step(self, dt_s: float) -> float:
        self.rate -= 9.81 * self.angle * dt_s + 0.05 * self.rate * abs(self.rate) * dt_s
        self.angle += self.rate * dt_s
        return self.angle


def pace_ms() -> float:
    """CPU milliseconds of PACE_STEPS method calls of float arithmetic, as a station's or a plant's Python is."""
    best = float("inf")
    for _ in range(PACE_ROUNDS):
        p = _Pendulum()
        start = time.process_time()
        for _ in range(PACE_STEPS):
            p.step(0.001)
        best = min(best, time.process_time() - start)
    return best * 1e3


def describe() -> str:
    return (f"machine: {_cpu_model()}, {os.cpu_count()} CPUs, {_memory_gb()}, "
            f"{platform.python_implementation()} {platform.python_version()}, "
            f"{platform.system()} {platform.release()}, {dt.date.today().isoformat()}, "
            f"pace {pace_ms():.0f} ms (machine.py's workload: lower is faster)")


if __name__ == "__main__":
    print(describe())
