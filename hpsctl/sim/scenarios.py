"""Named test situations for the simulated vehicle."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..config import SimConfig
from ..errors import HpsctlError


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    initial_roll_deg: float = 0.0
    prop_torque_n_m: float = 0.0
    prop_torque_at_s: float = math.inf
    disturbance_rms_n_m: float = 0.0

    @property
    def disturbance_at_s(self) -> float:
        """When the event that the controller must recover from happens."""
        if math.isfinite(self.prop_torque_at_s) and self.prop_torque_n_m:
            return self.prop_torque_at_s
        return 0.0

    def external_moment_n_m(self, t_s: float) -> float:
        return self.prop_torque_n_m if t_s >= self.prop_torque_at_s else 0.0


DESCRIPTIONS = {
    "calm": "level start, small random moments and sensor noise only",
    "prop-torque": "the pilot starts pedalling: a propeller reaction-torque step",
    "initial-roll": "released from a rolled attitude",
}


def make_scenario(name: str, sim: SimConfig) -> Scenario:
    rms = sim.disturbance_rms_n_m
    if name == "calm":
        return Scenario(name, DESCRIPTIONS[name], disturbance_rms_n_m=rms)
    if name == "prop-torque":
        return Scenario(name, DESCRIPTIONS[name], prop_torque_n_m=sim.prop_torque_n_m,
                        prop_torque_at_s=sim.prop_torque_at_s, disturbance_rms_n_m=rms)
    if name == "initial-roll":
        return Scenario(name, DESCRIPTIONS[name], initial_roll_deg=sim.initial_roll_deg,
                        disturbance_rms_n_m=rms)
    raise HpsctlError(f"unknown scenario '{name}': choose one of {', '.join(DESCRIPTIONS)}")
