"""What every roll controller offers the loop."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from hpsctl.core.control.schedule import GainScale

__all__ = ["ControlOutput", "Controller"]


@dataclass(slots=True)
class ControlOutput:
    """What a controller commands at a tick, and whether it acted and was cut."""
    delta_deg: float  # coupled fin deflection, already inside the mixer's delta limit
    rate_setpoint_dps: float
    engaged: bool  # outside the deadband (acting on the roll error)
    saturated: bool

    # The dataclass's own signature, written out: mypyc compiles this __init__, the generated one runs as Python
    # (2000 instructions of the compiled build's tick); the registry's controllers make theirs positionally.
    def __init__(self, delta_deg: float, rate_setpoint_dps: float, engaged: bool, saturated: bool) -> None:
        self.delta_deg, self.rate_setpoint_dps, self.engaged, self.saturated = (delta_deg, rate_setpoint_dps, engaged,
                                                                                saturated)


class Controller(Protocol):
    """What the station asks of every controller (the cascade, the baselines)."""

    def update(self, roll_deg: float, rate_dps: float) -> ControlOutput:
        """One tick: the command for this roll estimate and rate."""

    def set_gain_scale(self, scale: GainScale) -> None:
        """Speed scheduling: multiply the gains that act through fin authority (core.control.schedule)."""

    def set_saturation(self, positive: bool, negative: bool) -> None:
        """What the mixer did with the last output: a fin cut at its limit in the direction a larger (`positive`)
        or a smaller (`negative`) delta moves it. An integrator stops charging in that direction, as PX4's rate
        controller does with its allocator's saturation status (RateControl::setSaturationStatus)."""

    def set_roll_setpoint(self, roll_deg: float) -> None:
        """A new roll setpoint (the pilot's offset): the cascade's reference ramps to it."""

    def reset(self, delta_deg: float, roll_deg: float, rate_dps: float) -> None:
        """Re-engage bumplessly: the next update at this roll and rate outputs `delta_deg`.

        The roll reference restarts at `roll_deg` and ramps to the setpoint
        (control.reengage_ramp_dps), so the integrator is not charged against
        a large roll error. Without integral action (ki = 0) there is nothing
        to seed, and the first output is the derivative term alone.
        """
