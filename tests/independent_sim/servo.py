"""A hobby servo driven by 50 Hz pulses: each pulse carries a target, which the servo takes once the pulse has
ended (its width is the target: 1.5 ms at neutral, 0.5 ms more per 90 deg) and its electronics have reacted
(a dead time), and moves to at its slew rate. The pulse train's phase is the board's, not the host's."""

from __future__ import annotations

import math
from dataclasses import dataclass

SLEW_END_TOLERANCE_S = 1e-9  # within a nanosecond of its end a slew is over (a 700 deg/s horn: 7e-7 deg)


@dataclass(slots=True)
class HobbyServo:
    rate_dps: float
    dead_s: float
    position_deg: float = 0.0
    target_deg: float = 0.0
    since_s: float = 0.0  # when the current slew began, from position_deg

    def pulse_width_s(self, target_deg: float) -> float:
        return 0.0015 + 0.0005 * max(-90.0, min(90.0, target_deg)) / 90.0

    def at(self, t_s: float) -> float:
        """Where the horn is at t_s (no later target taken)."""
        gap = self.target_deg - self.position_deg
        moved = self.rate_dps * (t_s - self.since_s)
        if moved >= abs(gap):
            return self.target_deg
        return self.position_deg + math.copysign(moved, gap)

    def slew_end_s(self) -> float:
        return self.since_s + abs(self.target_deg - self.position_deg) / self.rate_dps

    def speed_dps(self, t_s: float) -> float:
        """The horn's rate just after t_s: 0 from the slew's end on. Compared in time, as the board schedules
        that end (slew_end_s): 25 s into a log, t_s - since_s carries ~4e-15 s of rounding, which at 700 deg/s
        is more than a 1e-12 deg tolerance on the angle, and the slew then ran on past its target until the
        next event."""
        if t_s >= self.slew_end_s() - SLEW_END_TOLERANCE_S:
            return 0.0
        return math.copysign(self.rate_dps, self.target_deg - self.position_deg)

    def take(self, target_deg: float, t_s: float) -> None:
        """A new target from t_s on."""
        self.position_deg = self.at(t_s)
        self.target_deg = target_deg
        self.since_s = t_s
