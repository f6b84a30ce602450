"""Helper threads (log writer, live servers) kept off the GIL while the control loop is due to tick.

Measured at 1 kHz at real-time priority (docs/benchmarks.md, "Loop lateness and live servers"):
a publisher that only avoided the last spin-plus-switch-interval before each deadline still made the loop's
p99 lateness 0.1-0.2 ms worse, because it also took the GIL from a loop that woke late and ran pieces of work
longer than the room left before the next deadline.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager

from hpsctl.platform.clock import Clock, WallClock

__all__ = ["DeadlineGuard", "deadline_guard", "guarded"]


class DeadlineGuard:
    """Keeps a helper thread (a publisher) off the GIL while the control loop is due to start a tick.

    The loop wakes `spin_s` before each deadline and spins up to it. A thread
    that wants the GIL meanwhile takes it for up to a switch interval (0.1 ms
    in a run), and the tick starts that much late; a loop already late would
    wait behind the helper's work. So before each piece of work the helper
    calls `clear()`: it returns when the loop has started the tick now due and
    the next deadline is further off than the spin, a switch interval and the
    longest recent piece of work (GIL waits included, decaying). The deadlines
    are the loop's own: the deadline its clock last woke for, which the loop's
    thread publishes on the WallClock (`woke_for_s`).
    """

    SWITCH_S = 0.0001  # the GIL switch interval hpsctl run sets
    POLL_S = 0.00005  # while the loop is due but not yet running: off the GIL, looking again this often
    DECAY = 0.98  # per piece of work: a slow one is remembered for about fifty pieces

    def __init__(self, clock: WallClock, *, period_s: float) -> None:
        self._clock = clock
        self.period_s = period_s
        self.window_s = clock.spin_s + self.SWITCH_S
        self.cost_s = 0.0

    def wait_clear(self) -> None:
        """Return once a piece of work can start and end before the loop's next deadline needs the GIL."""
        clock, p = self._clock, self.period_s
        while (woke := clock.woke_for_s) is not None:
            now = clock.now()
            due = woke + p
            if now >= due:
                if now - due > p:  # the loop is not ticking (it ended, or is stuck): nothing to keep clear of
                    return
                time.sleep(self.POLL_S)  # due and not yet started: the loop may be waiting for the GIL
            elif due - now < self.window_s + self.cost_s:
                time.sleep(due - now)
            else:
                return

    @contextmanager
    def clear(self) -> Iterator[None]:
        """Wait until clear (see `wait_clear`), then time the work done inside."""
        self.wait_clear()
        began = self._clock.now()
        yield
        took = self._clock.now() - began
        self.cost_s = min(max(took, self.cost_s * self.DECAY), self.period_s / 2)


def deadline_guard(clock: Clock, *, period_s: float) -> DeadlineGuard | None:
    """A guard for one helper thread of a loop on `clock`; none on the simulated clock, which has no deadlines."""
    return DeadlineGuard(clock, period_s=period_s) if isinstance(clock, WallClock) else None


@contextmanager
def guarded(guard: DeadlineGuard | None) -> Iterator[None]:
    """`guard.clear()`, or nothing without a guard."""
    if guard is None:
        yield
    else:
        with guard.clear():
            yield
