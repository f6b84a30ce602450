"""What every roll controller offers the loop."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol


@dataclass(slots=True)
class ControlOutput:
    delta_deg: float  # coupled fin deflection, already inside the mixer's delta limit
    rate_setpoint_dps: float
    engaged: bool  # outside the deadband (acting on the roll error)
    saturated: bool


class Controller(Protocol):
    def update(self, roll_deg: float, rate_dps: float) -> ControlOutput: ...

    def set_gain_scale(self, factor: float) -> None:
        """Speed scheduling: multiply the gains that act through fin authority."""

    def reset(self, delta_deg: float, roll_deg: float, rate_dps: float) -> None:
        """Re-engage: the integrator takes the applied deflection `delta_deg` as its trim.

        The proportional and derivative terms act from the next update, so a
        standing roll is corrected at once; a controller without integral
        action (ki = 0) keeps no trim.
        """
