"""Clocks for the control loop: the wall clock, and a simulated one for --fast."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Protocol

__all__ = ["Clock", "SimClock", "WallClock"]


class Clock(Protocol):
    def now(self) -> float:
        """Seconds since the clock started."""

    def sleep_until(self, t: float) -> None:
        """Return at (not before) time t."""


class WallClock:
    """perf_counter time; sleeps to an absolute deadline, then spins the last stretch.

    time.sleep alone wakes 50-200 us late on Linux (timer slack) and asyncio
    rounds timeouts up to whole milliseconds; spinning the final `spin_s`
    lands within microseconds. The spin is kept short because a spinning
    thread holds the GIL: a link's reader thread that wakes meanwhile waits
    for the spin to end (yielding with sleep(0) instead made the loop itself
    late, queued behind the other threads).
    """

    def __init__(self, spin_s: float = 0.0004) -> None:
        self._t0 = time.perf_counter()
        self.spin_s = spin_s
        # The deadline the last sleep_until returned for, set by the one thread that sleeps on this clock (the
        # loop's): helper threads read it to keep off the GIL while the loop is due (DeadlineGuard).
        self.woke_for_s: float | None = None

    @classmethod
    def for_period(cls, period_s: float) -> WallClock:
        """Spin at most a fifth of the period, so a fast loop leaves the CPU some room."""
        return cls(spin_s=min(0.0004, period_s / 5))

    def now(self) -> float:
        return time.perf_counter() - self._t0

    def sleep_until(self, t: float) -> None:
        target = self._t0 + t
        coarse = target - self.spin_s - time.perf_counter()
        if coarse > 0:
            time.sleep(coarse)
        while time.perf_counter() < target:
            pass
        self.woke_for_s = t


class SimClock:
    """Simulated time that jumps to each deadline, advancing whatever listens to it."""

    def __init__(self) -> None:
        self._t = 0.0
        self._listeners: list[Callable[[float], None]] = []

    def on_advance(self, listener: Callable[[float], None]) -> None:
        self._listeners.append(listener)

    def now(self) -> float:
        return self._t

    def sleep_until(self, t: float) -> None:
        if t > self._t:
            self._t = t
        for listener in self._listeners:
            listener(self._t)
