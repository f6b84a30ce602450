"""1-DOF roll dynamics of a fin-steered submarine.

    I*phi'' + c*phi' + c2*phi'|phi'| + m*g*GM*sin(phi) = M_fins + M_ext

M_fins comes from the lift of the two coupled elevators,
L = 0.5*rho*v^2*S*C_L(delta), with a low-aspect-ratio lift slope, a stall
beyond `stall_deg`, and servos that move at most `servo_rate_dps`.
Signs follow hpsctl.control: positive roll is starboard-down, and a positive
port deflection (trailing edge down) makes a positive moment.
"""

from __future__ import annotations

import math

from ..config import FinConfig, VehicleConfig
from ..errors import HpsctlError
from ..imu import DEG, G0_M_S2

_MAX_STEP_S = 0.002
_RK4_LIMIT = 2.5  # |lambda| * step: RK4 is stable to 2.78 on the real axis; keep a margin
_FAST_RATE_RAD_S = 10.0  # the roll rate at which the quadratic damping's stiffness is judged

def helmbold_lift_slope(aspect_ratio: float) -> float:
    """dC_L/d(alpha) per rad for a low-aspect-ratio wing (Helmbold's equation)."""
    return 2.0 * math.pi * aspect_ratio / (2.0 + math.sqrt(aspect_ratio ** 2 + 4.0))


class RollPlant:
    def __init__(self, vehicle: VehicleConfig, fins: FinConfig, roll_deg: float = 0.0) -> None:
        self.inertia = vehicle.roll_inertia_kg_m2
        self.damping = vehicle.roll_damping_n_m_s
        self.damping_quad = vehicle.roll_damping_quadratic_n_m_s2
        self.restoring_n_m = vehicle.mass_kg * G0_M_S2 * vehicle.metacentric_height_m
        area = fins.chord_m * fins.span_m
        slope = fins.lift_slope_per_rad or helmbold_lift_slope(fins.span_m / fins.chord_m)
        self.lift_slope_per_rad = slope
        self.stall_rad = fins.stall_deg * DEG
        self.servo_rate_rad_s = fins.servo_rate_dps * DEG
        self._rho_s_arm = vehicle.water_density_kg_m3 * area * fins.moment_arm_m
        self._check_stiffness()
        self.set_speed(vehicle.speed_m_s)
        self.roll_rad = roll_deg * DEG
        self.rate_rad_s = 0.0
        self.port_rad = 0.0
        self.starboard_rad = 0.0

    def _check_stiffness(self) -> None:
        """Refuse a vehicle the integrator cannot follow, rather than diverge into a math error mid-run."""
        i, c, k = self.inertia, self.damping, self.restoring_n_m
        disc = c * c - 4 * i * k
        fastest = (c + math.sqrt(disc)) / (2 * i) if disc > 0 else math.sqrt(k / i)
        fastest = max(fastest, 2 * self.damping_quad * _FAST_RATE_RAD_S / i)
        if fastest * _MAX_STEP_S > _RK4_LIMIT:
            raise HpsctlError(
                f"the simulated vehicle is too stiff for its {_MAX_STEP_S * 1e3:g} ms integration step: "
                f"vehicle.roll_inertia_kg_m2 = {i:g} with vehicle.roll_damping_n_m_s = {c:g}, "
                f"roll_damping_quadratic_n_m_s2 = {self.damping_quad:g} and a restoring {k:g} N m/rad make a "
                f"{fastest:.0f} 1/s mode (at most {_RK4_LIMIT / _MAX_STEP_S:.0f}): raise the inertia or lower the "
                "damping")

    def set_speed(self, speed_m_s: float) -> None:
        self.speed_m_s = speed_m_s
        self._k_fin = 0.5 * self._rho_s_arm * speed_m_s ** 2

    def lift_coefficient(self, delta_rad: float) -> float:
        """Linear to stall, then falling to 70 % of the peak at twice the stall angle."""
        a, s = abs(delta_rad), self.stall_rad
        if a <= s:
            cl = self.lift_slope_per_rad * a
        else:
            peak = self.lift_slope_per_rad * s
            cl = peak * (1.0 - 0.3 * min(1.0, (a - s) / s))
        return math.copysign(cl, delta_rad)

    def fin_moment_n_m(self, port_rad: float, starboard_rad: float) -> float:
        return self._k_fin * (self.lift_coefficient(port_rad) - self.lift_coefficient(starboard_rad))

    def roll_accel(self, roll: float, rate: float, m_fins: float, m_ext: float) -> float:
        return (m_fins + m_ext - self.damping * rate - self.damping_quad * rate * abs(rate)
                - self.restoring_n_m * math.sin(roll)) / self.inertia

    def step(self, dt: float, port_target_rad: float, starboard_target_rad: float,
             m_ext: float) -> None:
        """Advance by dt (any length; split into RK4 steps of at most 2 ms)."""
        n = max(1, math.ceil(dt / _MAX_STEP_S - 1e-9))
        h = dt / n
        max_move = self.servo_rate_rad_s * h
        for _ in range(n):
            self.port_rad += max(-max_move, min(max_move, port_target_rad - self.port_rad))
            self.starboard_rad += max(-max_move, min(max_move,
                                                     starboard_target_rad - self.starboard_rad))
            m_fins = self.fin_moment_n_m(self.port_rad, self.starboard_rad)
            x, v = self.roll_rad, self.rate_rad_s
            k1x, k1v = v, self.roll_accel(x, v, m_fins, m_ext)
            k2x = v + 0.5 * h * k1v
            k2v = self.roll_accel(x + 0.5 * h * k1x, k2x, m_fins, m_ext)
            k3x = v + 0.5 * h * k2v
            k3v = self.roll_accel(x + 0.5 * h * k2x, k3x, m_fins, m_ext)
            k4x = v + h * k3v
            k4v = self.roll_accel(x + h * k3x, k4x, m_fins, m_ext)
            self.roll_rad = x + h / 6.0 * (k1x + 2 * k2x + 2 * k3x + k4x)
            self.rate_rad_s = v + h / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
        if not (math.isfinite(self.roll_rad) and math.isfinite(self.rate_rad_s)):
            raise HpsctlError("the simulated vehicle diverged (its roll is no longer a number): check the vehicle.* "
                              "and sim.* values")

    def current_accel(self, m_ext: float) -> float:
        m_fins = self.fin_moment_n_m(self.port_rad, self.starboard_rad)
        return self.roll_accel(self.roll_rad, self.rate_rad_s, m_fins, m_ext)
