"""Named test situations for the simulated vehicle, and the moments they put on it."""

from __future__ import annotations

import math
from dataclasses import dataclass

from hpsctl.core.config import Config, SimConfig, VehicleConfig
from hpsctl.core.errors import HpsctlError
from hpsctl.core.imu import G0_M_S2


def propeller_torque_n_m(sim: SimConfig) -> float:
    """The mean reaction torque of the propeller on the hull: Q = P / omega of the shaft.

    At 50 W and 60 rpm (direct drive) that is 8.0 N m. It does not depend
    on the water speed: the pilot's power and cadence set it.
    """
    shaft_rad_s = sim.cadence_rpm * sim.prop_rpm_per_cadence * 2 * math.pi / 60.0
    q = sim.pilot_power_w / shaft_rad_s
    return q if sim.prop_turns_starboard_down else -q


def list_moment_n_m(vehicle: VehicleConfig, sim: SimConfig) -> float:
    """The steady heel of a centre of gravity `list_cg_offset_m` to starboard of the centre of buoyancy (level)."""
    return vehicle.mass_kg * G0_M_S2 * sim.list_cg_offset_m


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    initial_roll_deg: float = 0.0
    release_at_s: float = 0.0  # held at initial_roll_deg until then
    prop_torque_n_m: float = 0.0  # the mean
    prop_torque_at_s: float = math.inf
    ripple: float = 0.0  # fraction of the mean, at twice the cadence
    cadence_hz: float = 1.0
    list_moment_n_m: float = 0.0  # at level; it falls with cos(roll)
    list_step_n_m: float = 0.0  # added to the list moment from list_step_at_s on (a weight moved across)
    list_step_at_s: float = math.inf
    disturbance_rms_n_m: float = 0.0
    speed_m_s: float | None = None  # the water speed the hull moves at; None: vehicle.speed_m_s
    rudder_deg_from_s: tuple[tuple[float, float], ...] = ()  # (from t_s, rudder_deg): the helm's script

    def rudder_deg(self, t_s: float) -> float:
        """The rudder the script holds at t_s (positive: nose to starboard)."""
        deg = 0.0
        for start_s, value in self.rudder_deg_from_s:
            if t_s < start_s:
                break
            deg = value
        return deg

    @property
    def disturbance_at_s(self) -> float:
        """When the event that the controller must recover from happens."""
        if math.isfinite(self.prop_torque_at_s) and self.prop_torque_n_m:
            return self.prop_torque_at_s
        return 0.0

    def external_moment_n_m(self, t_s: float, roll_rad: float = 0.0) -> float:
        heel = self.list_moment_n_m + (self.list_step_n_m if t_s >= self.list_step_at_s else 0.0)
        m = heel * math.cos(roll_rad) if heel else 0.0
        if t_s >= self.prop_torque_at_s:
            # two pedal strokes a turn: the torque peaks twice per crank revolution
            phase = 2.0 * math.pi * 2.0 * self.cadence_hz * (t_s - self.prop_torque_at_s)
            m += self.prop_torque_n_m * (1.0 + self.ripple * math.sin(phase))
        return m


DESCRIPTIONS = {
    "calm": "level start, small random moments and sensor noise only",
    "prop-torque": "the pilot starts pedalling: the propeller's reaction torque, with its ripple",
    "initial-roll": "released from a rolled attitude",
    "list": "a centre of gravity off the centreline (the thesis's, before ballast): a steady heel",
    "course": "a 25 m pool's course, pedalling: 20 s straight, a 180 deg turn to starboard in 25 s, back",
    "decay": "roll decay test: held at initial_roll_deg in still water, released (fins neutral)",
    "incline": "inclining test: in still water, a known weight moved across the hull (a steady heel)",
}
COURSE_TURN_AT_S = 20.0
COURSE_TURN_S = 25.0
DECAY_RELEASE_S = 2.0  # the decay scenario's release when sim.release_at_s is 0: the estimator settles first
INCLINE_SHIFT_S = 15.0  # the inclining scenario's weight moves then, when sim.incline_shift_at_s is 0


def course_rudder_deg(config: Config) -> float:
    """The rudder that turns the hull through 180 deg in COURSE_TURN_S (sim.horizontal: the turn rate settles
    at K delta = v delta / l, and a first-order lag turns as much as the steady rate for as long)."""
    return math.degrees(math.pi * config.fins.rudder_arm_m / (config.vehicle.speed_m_s * COURSE_TURN_S))


def make_scenario(name: str, config: Config) -> Scenario:
    sim = config.sim
    rms = sim.disturbance_rms_n_m
    if name == "calm":
        return Scenario(name, DESCRIPTIONS[name], disturbance_rms_n_m=rms)
    if name == "prop-torque":
        return Scenario(name, DESCRIPTIONS[name], prop_torque_n_m=propeller_torque_n_m(sim),
                        prop_torque_at_s=sim.prop_torque_at_s, ripple=sim.cadence_ripple,
                        cadence_hz=sim.cadence_rpm / 60.0, disturbance_rms_n_m=rms)
    if name == "initial-roll":
        return Scenario(name, DESCRIPTIONS[name], initial_roll_deg=sim.initial_roll_deg,
                        release_at_s=sim.release_at_s, disturbance_rms_n_m=rms)
    if name == "list":
        return Scenario(name, DESCRIPTIONS[name], list_moment_n_m=list_moment_n_m(config.vehicle, sim),
                        disturbance_rms_n_m=rms)
    if name == "course":
        return Scenario(name, DESCRIPTIONS[name], prop_torque_n_m=propeller_torque_n_m(sim),
                        prop_torque_at_s=sim.prop_torque_at_s, ripple=sim.cadence_ripple,
                        cadence_hz=sim.cadence_rpm / 60.0, disturbance_rms_n_m=rms,
                        rudder_deg_from_s=((COURSE_TURN_AT_S, course_rudder_deg(config)),
                                           (COURSE_TURN_AT_S + COURSE_TURN_S, 0.0)))
    if name == "decay":
        return Scenario(name, DESCRIPTIONS[name], initial_roll_deg=sim.initial_roll_deg,
                        release_at_s=sim.release_at_s or DECAY_RELEASE_S, disturbance_rms_n_m=rms, speed_m_s=0.0)
    if name == "incline":
        return Scenario(name, DESCRIPTIONS[name], list_moment_n_m=0.0,
                        list_step_n_m=sim.incline_weight_kg * G0_M_S2 * sim.incline_shift_m,
                        list_step_at_s=sim.incline_shift_at_s or INCLINE_SHIFT_S, disturbance_rms_n_m=rms,
                        speed_m_s=0.0)
    raise HpsctlError(f"unknown scenario '{name}': choose one of {', '.join(DESCRIPTIONS)}")
