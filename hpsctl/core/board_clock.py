"""Board time (wrapping u32 microseconds) -> one monotonic board-session time line.

Board time must move as the host's does. A sample more than `BACKWARDS_S`
behind the newest is not a reordered datagram: the board restarted (or
someone replays old frames). A sample further ahead than the host's own
clock allows (`AHEAD_RATIO` x the host time since the newest sample, plus
`AHEAD_SLACK_S`) is implausible: a frame recorded about half a wrap (35.8
min) earlier looks like that. Both are refused here, and the session asks
the board who it is (docs/protocol.md, "Session lifecycle").
"""

from __future__ import annotations

from collections.abc import Callable
from enum import Enum

from hpsctl.core import kernel

__all__ = ["BoardClock", "Step"]

BACKWARDS_S = 1.0
AHEAD_RATIO = 1.05
AHEAD_SLACK_S = 0.5
_HALF = 0x80000000


class Step(str, Enum):
    """Where a sample's board time falls against the newest one so far."""
    FORWARD = "forward"  # newer than every sample so far
    BEHIND = "behind"  # a little older than the newest: reordered or duplicated
    BACKWARDS = "backwards"  # far older: the board restarted, or a replay
    AHEAD = "ahead"  # further ahead than the host's clock allows


# As module names: CPython 3.11 looks an enum member up through a Python-level descriptor (about 0.1 us),
# and every sample is placed.
_FORWARD, _BEHIND, _BACKWARDS, _AHEAD = Step.FORWARD, Step.BEHIND, Step.BACKWARDS, Step.AHEAD


class BoardClock:
    """The board's 32-bit microsecond clock unwrapped into one time line, each sample placed on it.

    `place` and `reset` are _kernel.c's Clock where the install built it (core.kernel), else `_PythonClock`'s: the
    same integer arithmetic and comparisons, the same answers (tests/core/test_station_kernel.py). Every sample is
    placed: the kernel's bound method is called with no Python frame between.
    """

    __slots__ = ("place", "reset")

    def __init__(self) -> None:
        impl = _PythonClock() if kernel.compiled is None else kernel.compiled.Clock(
            forward=_FORWARD, behind=_BEHIND, backwards=_BACKWARDS, ahead=_AHEAD, ahead_ratio=AHEAD_RATIO,
            ahead_slack_s=AHEAD_SLACK_S, backwards_s=BACKWARDS_S)
        self.place: Callable[[int, float], tuple[Step, int]] = impl.place
        self.reset: Callable[[], None] = impl.reset


class _PythonClock:
    """BoardClock in Python, where `_kernel.c` was not built."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget every sample: the next one starts the time line (a new board session)."""
        self._raw: int | None = None
        self._newest_us = 0
        self._newest_host_s = 0.0

    def place(self, raw_us: int, host_s: float) -> tuple[Step, int]:
        """Where board time `raw_us` (received at host time `host_s`) falls: (step, us since the first sample).

        Only FORWARD moves the clock on; BEHIND still gives the sample's time.
        """
        last = self._raw
        if last is None:
            self._raw, self._newest_host_s = raw_us, host_s
            return _FORWARD, 0
        d = ((raw_us - last + _HALF) & 0xFFFFFFFF) - _HALF  # signed: -2^31 .. 2^31 - 1
        if d > 0:
            allowed_s = AHEAD_RATIO * max(0.0, host_s - self._newest_host_s) + AHEAD_SLACK_S
            if d * 1e-6 > allowed_s:
                return _AHEAD, self._newest_us + d
            self._raw = raw_us
            self._newest_us += d
            self._newest_host_s = host_s
            return _FORWARD, self._newest_us
        if -d > BACKWARDS_S * 1e6:
            return _BACKWARDS, self._newest_us + d
        return _BEHIND, self._newest_us + d
