"""Named test situations for the simulated vehicle, and the moments they put on it."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from hpsctl.core.config import Config, SimConfig, VehicleConfig
from hpsctl.core.errors import HpsctlError
from hpsctl.core.imu import G0_M_S2
from hpsctl.core.surge import cruise_power_w
from hpsctl.sim.scenario_names import DESCRIPTIONS

__all__ = [
    "COURSE_TURN_AT_S",
    "COURSE_TURN_S",
    "Scenario",
    "ScriptReader",
    "course_rudder_deg",
    "list_moment_n_m",
    "make_scenario",
    "propeller_torque_n_m",
    "shaft_rad_s",
]


def shaft_rad_s(sim: SimConfig) -> float:
    return sim.cadence_rpm * sim.prop_rpm_per_cadence * 2 * math.pi / 60.0


def propeller_torque_n_m(sim: SimConfig, power_w: float | None = None) -> float:
    """The mean reaction torque of the propeller on the hull: Q = P / omega of the shaft.

    At 50 W (sim.pilot_power_w, the sprint) and 60 rpm (direct drive) that is 8.0 N m; the ~6 W a
    cruise at 0.5 m/s takes make 1.0 N m. The pilot's power and cadence set it, not the water speed.
    """
    q = (sim.pilot_power_w if power_w is None else power_w) / shaft_rad_s(sim)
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
    initial_speed_m_s: float = 0.0  # the water speed at the start (the surge plant takes it from there)
    power_w_from_s: tuple[tuple[float, float], ...] = ()  # (from t_s, shaft power W): the pilot's script
    torque_per_w: float = 0.0  # the propeller's reaction torque per watt of shaft power (1 / omega, signed)
    ripple: float = 0.0  # fraction of the mean, at twice the cadence
    cadence_hz: float = 1.0
    list_moment_n_m: float = 0.0  # at level; it falls with cos(roll)
    list_step_n_m: float = 0.0  # added to the list moment from list_step_at_s on (a weight moved across)
    list_step_at_s: float = math.inf
    disturbance_rms_n_m: float = 0.0
    rudder_deg_from_s: tuple[tuple[float, float], ...] = ()  # (from t_s, rudder_deg): the helm's script

    def rudder_deg(self, t_s: float) -> float:
        """The rudder the script holds at t_s (positive: nose to starboard)."""
        return _scripted(self.rudder_deg_from_s, t_s)

    def power_w(self, t_s: float) -> float:
        """The pilot's shaft power the script holds at t_s."""
        return _scripted(self.power_w_from_s, t_s)

    @property
    def disturbance_at_s(self) -> float:
        """When the event that the controller must recover from happens: the first change of power after the
        start (the pilot starts pedalling or sprints) or of the helm (a turn), else the start."""
        changes = [s for s, _ in (*self.power_w_from_s, *self.rudder_deg_from_s) if s > 0.0]
        return min(changes, default=0.0)

    @property
    def torque_step(self) -> bool:
        """The event is a torque step (the propeller's, a turn's or a list), not a release."""
        return self.disturbance_at_s > 0.0 or self.list_moment_n_m != 0.0

    def propeller_moment_n_m(self, t_s: float, power_w: float) -> float:
        """The propeller's reaction at `power_w`: P / omega, with two pedal strokes a turn (the torque peaks
        twice per crank revolution)."""
        if power_w <= 0.0 or not self.torque_per_w:
            return 0.0
        phase = 2.0 * math.pi * 2.0 * self.cadence_hz * t_s
        return self.torque_per_w * power_w * (1.0 + self.ripple * math.sin(phase))

    def external_moment_n_m(self, t_s: float, roll_rad: float = 0.0) -> float:
        """The list's and the inclining weight's moment (the propeller's is `propeller_moment_n_m`)."""
        heel = self.list_moment_n_m + (self.list_step_n_m if t_s >= self.list_step_at_s else 0.0)
        return heel * math.cos(roll_rad) if heel else 0.0


def _scripted(script: tuple[tuple[float, float], ...], t_s: float) -> float:
    value = 0.0
    for start_s, v in script:
        if t_s < start_s:
            break
        value = v
    return value


class ScriptReader:
    """A script's value at t_s as the scenario gives it, looked up again only when t_s leaves the span between
    two of the script's times: within one, every `t_s < start_s` of the lookup comes out the same, and so does
    its value. The simulated board reads its scripts at every step."""

    __slots__ = ("_from_s", "_script", "_times", "_until_s", "_value")

    def __init__(self, script: tuple[tuple[float, float], ...]) -> None:
        self._script = script
        self._times = sorted({start_s for start_s, _ in script})
        self._from_s, self._until_s, self._value = math.inf, -math.inf, 0.0  # an empty span: looked up at first

    def at(self, t_s: float) -> float:
        if self._from_s <= t_s < self._until_s:
            return self._value
        self._value = value = _scripted(self._script, t_s)
        self._from_s = max((s for s in self._times if s <= t_s), default=-math.inf)
        self._until_s = min((s for s in self._times if s > t_s), default=math.inf)
        return value


COURSE_TURN_AT_S = 20.0
COURSE_TURN_S = 25.0
DECAY_RELEASE_S = 2.0  # the decay scenario's release when sim.release_at_s is 0: the estimator settles first
INCLINE_SHIFT_S = 15.0  # the inclining scenario's weight moves then, when sim.incline_shift_at_s is 0


def course_rudder_deg(config: Config) -> float:
    """The rudder that turns the hull through 180 deg in COURSE_TURN_S (sim.horizontal: the turn rate settles
    at K delta = v delta / l, and a first-order lag turns as much as the steady rate for as long)."""
    return math.degrees(math.pi * config.fins.rudder_arm_m / (config.vehicle.speed_m_s * COURSE_TURN_S))


def _powers(name: str, config: Config) -> tuple[float, tuple[tuple[float, float], ...]]:
    """(initial speed, the pilot's power script) of a scenario."""
    v, sim = config.vehicle.speed_m_s, config.sim
    cruise = cruise_power_w(config.vehicle)
    if name in ("decay", "incline"):
        return 0.0, ()
    if name == "coast":
        return v, ()
    if name in ("cruise", "prop-torque"):
        return v, ((sim.prop_torque_at_s, cruise),)
    if name == "sprint":
        return v, ((0.0, cruise), (sim.prop_torque_at_s, sim.pilot_power_w))
    if name == "push-off":
        return 0.0, ((sim.prop_torque_at_s, sim.pilot_power_w),)
    return v, ((0.0, cruise),)


def make_scenario(name: str, config: Config) -> Scenario:
    if name not in DESCRIPTIONS:
        raise HpsctlError(f"unknown scenario '{name}': choose one of {', '.join(DESCRIPTIONS)}")
    sim = config.sim
    speed, powers = _powers(name, config)
    base = Scenario(name, DESCRIPTIONS[name], initial_speed_m_s=speed, power_w_from_s=powers,
                    disturbance_rms_n_m=sim.disturbance_rms_n_m, torque_per_w=propeller_torque_n_m(sim, 1.0),
                    ripple=sim.cadence_ripple, cadence_hz=sim.cadence_rpm / 60.0)
    if name in ("initial-roll", "decay"):
        release = sim.release_at_s or (DECAY_RELEASE_S if name == "decay" else 0.0)
        return replace(base, initial_roll_deg=sim.initial_roll_deg, release_at_s=release)
    if name == "list":
        return replace(base, list_moment_n_m=list_moment_n_m(config.vehicle, sim))
    if name == "course":
        return replace(base, rudder_deg_from_s=((COURSE_TURN_AT_S, course_rudder_deg(config)),
                                                (COURSE_TURN_AT_S + COURSE_TURN_S, 0.0)))
    if name == "incline":
        return replace(base, list_step_n_m=sim.incline_weight_kg * G0_M_S2 * sim.incline_shift_m,
                       list_step_at_s=sim.incline_shift_at_s or INCLINE_SHIFT_S)
    return base
