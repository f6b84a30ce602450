"""Surge: how fast the pilot's power drives the hull through the water.

    m_eff v' = T(P, v) - 1/2 rho C_D A v |v|,      T = min(eta P / v, T_0(P))

m_eff is everything that moves with the hull along its axis: the vehicle,
the pilot, the floodwater inside the free-flooding hull and the water the
hull carries ahead of it (its surge added mass). eta P / v is the thrust of
a propeller turning the pilot's shaft power P into thrust power at
efficiency eta; it grows without bound as v -> 0, where a real propeller's
thrust is its static (bollard) thrust: actuator-disk momentum theory gives
T_0 = (eta P)^(2/3) (2 rho A_disk)^(1/3). Drag power grows as v^3, so holding
a speed takes P = 1/2 rho C_D A v^3 / eta: a few watts at 0.5 m/s.

The fins' own drag is in C_D A (neutral fins); what a deflected fin adds is
second order at the deflections the roll loop uses, and is left out.
"""

from __future__ import annotations

import math

from hpsctl.core.config import VehicleConfig

__all__ = [
    "Surge",
    "coast_speed_m_s",
    "cruise_power_w",
    "drag_area_m2",
    "drag_n",
    "static_thrust_n",
    "steady_speed_m_s",
    "surge_accel_m_s2",
    "surge_mass_kg",
    "surge_time_constant_s",
    "thrust_n",
]


def surge_mass_kg(vehicle: VehicleConfig) -> float:
    """The mass the thrust accelerates: vehicle, pilot, floodwater and the surge added mass."""
    return vehicle.mass_kg + vehicle.pilot_mass_kg + vehicle.floodwater_kg + vehicle.surge_added_mass_kg


def drag_area_m2(vehicle: VehicleConfig) -> float:
    """C_D A: the hull's drag coefficient on its frontal area."""
    return vehicle.drag_coefficient * vehicle.frontal_area_m2


def drag_n(vehicle: VehicleConfig, speed_m_s: float) -> float:
    """The hull's drag at `speed_m_s`, N (quadratic, against the motion)."""
    return 0.5 * vehicle.water_density_kg_m3 * drag_area_m2(vehicle) * speed_m_s * abs(speed_m_s)


def static_thrust_n(vehicle: VehicleConfig, power_w: float) -> float:
    """The thrust at zero speed (momentum theory for the propeller's disk, at the propulsive efficiency)."""
    disk_m2 = 0.25 * math.pi * vehicle.propeller_diameter_m ** 2
    useful = vehicle.propeller_efficiency * max(power_w, 0.0)
    return float(useful ** (2.0 / 3.0) * (2.0 * vehicle.water_density_kg_m3 * disk_m2) ** (1.0 / 3.0))


def thrust_n(vehicle: VehicleConfig, power_w: float, speed_m_s: float) -> float:
    """The propeller's thrust from shaft power at speed, N: eta P / v, bounded by the static thrust."""
    if power_w <= 0.0:
        return 0.0
    bound = static_thrust_n(vehicle, power_w)
    if speed_m_s <= 0.0:
        return bound
    return min(vehicle.propeller_efficiency * power_w / speed_m_s, bound)


def surge_accel_m_s2(vehicle: VehicleConfig, power_w: float, speed_m_s: float) -> float:
    """Thrust minus drag over the surge mass (floodwater and added mass included), m/s^2."""
    return (thrust_n(vehicle, power_w, speed_m_s) - drag_n(vehicle, speed_m_s)) / surge_mass_kg(vehicle)


def cruise_power_w(vehicle: VehicleConfig, speed_m_s: float | None = None) -> float:
    """The shaft power that holds `speed_m_s` (default vehicle.speed_m_s): drag times speed over eta, or, where
    that is below the static-thrust bound's reach, the power whose static thrust equals the drag."""
    v = vehicle.speed_m_s if speed_m_s is None else speed_m_s
    if v <= 0.0:
        return 0.0
    drag = drag_n(vehicle, v)
    by_speed = drag * v / vehicle.propeller_efficiency
    disk_m2 = 0.25 * math.pi * vehicle.propeller_diameter_m ** 2
    by_disk = drag ** 1.5 / math.sqrt(2.0 * vehicle.water_density_kg_m3 * disk_m2) / vehicle.propeller_efficiency
    return max(by_speed, by_disk)


def steady_speed_m_s(vehicle: VehicleConfig, power_w: float) -> float:
    """The speed a steady power settles at (thrust eta P / v against drag: v^3 = 2 eta P / (rho C_D A))."""
    if power_w <= 0.0:
        return 0.0
    v = float((2.0 * vehicle.propeller_efficiency * power_w
               / (vehicle.water_density_kg_m3 * drag_area_m2(vehicle))) ** (1.0 / 3.0))
    bound = static_thrust_n(vehicle, power_w)
    if drag_n(vehicle, v) > bound:  # still on the static bound there: drag meets the bollard thrust
        v = math.sqrt(2.0 * bound / (vehicle.water_density_kg_m3 * drag_area_m2(vehicle)))
    return v


def surge_time_constant_s(vehicle: VehicleConfig, speed_m_s: float | None = None) -> float:
    """m_eff over d(drag - thrust)/dv at a cruise: how fast the hull settles back to a steady speed.

    With the power held, thrust eta P / v falls as v rises, so its slope adds to the drag's:
    rho C_D A v + eta P / v^2 = 3/2 rho C_D A v at the cruise's own power."""
    v = vehicle.speed_m_s if speed_m_s is None else speed_m_s
    p = cruise_power_w(vehicle, v)
    slope = vehicle.water_density_kg_m3 * drag_area_m2(vehicle) * v
    if vehicle.propeller_efficiency * p / v < static_thrust_n(vehicle, p):
        slope += vehicle.propeller_efficiency * p / (v * v)
    return surge_mass_kg(vehicle) / slope


def coast_speed_m_s(vehicle: VehicleConfig, speed0_m_s: float, t_s: float) -> float:
    """A glide with the pilot still: m v' = -k v^2 has v = v0 / (1 + k v0 t / m), k = 1/2 rho C_D A."""
    k = 0.5 * vehicle.water_density_kg_m3 * drag_area_m2(vehicle)
    return speed0_m_s / (1.0 + k * speed0_m_s * t_s / surge_mass_kg(vehicle))


class Surge:
    """The hull's speed as a state, advanced one board step at a time with the power held over the step."""

    def __init__(self, vehicle: VehicleConfig, speed_m_s: float) -> None:
        self.vehicle = vehicle
        self.speed_m_s = speed_m_s

    def step(self, dt: float, power_w: float) -> None:
        """Midpoint rule: the surge time constant is seconds and a step milliseconds, so one stage pair is
        exact to far below the speed's own noise; never below zero (drag stops a glide, it does not reverse it)."""
        v = self.speed_m_s
        mid = max(0.0, v + 0.5 * dt * surge_accel_m_s2(self.vehicle, power_w, v))
        self.speed_m_s = max(0.0, v + dt * surge_accel_m_s2(self.vehicle, power_w, mid))
