"""The thesis's roll PID as published, a baseline (thesis section 4.4, figures 4.13-4.14).

    e = deadzone(reference - roll, +-2 deg)         its "actuator constraint"
    delta = clamp(kp e + ki integral(e) + kd de/dt, +-45 deg)    its "output constraint"

with Kp = 4, Ki = 1, Kd = 1 (deg fin per deg, per deg s, per deg/s).
Nothing is added: no anti-windup, no reference ramp, no gain scheduling.
Two details the thesis leaves to its Simulink blocks take those blocks'
defaults: the dead zone passes the error less the band (Simulink's Dead
Zone), and the derivative is filtered with N = 100 1/s (Simulink's PID).
"""

from __future__ import annotations

from hpsctl.core.control.controller import ControlOutput
from hpsctl.core.control.schedule import GainScale
from hpsctl.core.limits import clamp_abs

__all__ = ["ThesisPid", "dead_zone"]

SIMULINK_DERIVATIVE_N_PER_S = 100.0


def dead_zone(x: float, band: float) -> float:
    """`x` less the band, 0 inside it (the thesis's actuator constraint)."""
    return x - band if x > band else x + band if x < -band else 0.0


class ThesisPid:
    """The thesis's PID on the roll error through its dead zone, with its output limit (section 4.4)."""

    def __init__(self, kp: float, ki: float, kd: float, *, dt_s: float, dead_zone_deg: float,
                 output_limit_deg: float, roll_setpoint_deg: float = 0.0) -> None:
        self.kp, self.ki, self.kd = kp, ki, kd
        self.dt_s = dt_s
        self.dead_zone_deg = dead_zone_deg
        self.output_limit_deg = output_limit_deg
        self.setpoint_deg = roll_setpoint_deg
        n_dt = SIMULINK_DERIVATIVE_N_PER_S * dt_s
        self._d_alpha = n_dt / (1.0 + n_dt)  # backward Euler of N s / (s + N)
        self.integral_deg = 0.0
        self._prev_error = 0.0
        self._d_filtered = 0.0

    def set_gain_scale(self, scale: GainScale) -> None:
        """Fixed gains: it is the baseline as published."""

    def set_saturation(self, positive: bool, negative: bool) -> None:
        """Not heard: the baseline as published, whose integrator has no anti-windup."""

    def set_roll_setpoint(self, roll_deg: float) -> None:
        """As published: a step in the reference."""
        self.setpoint_deg = roll_deg

    def reset(self, delta_deg: float, roll_deg: float, rate_dps: float) -> None:
        """Start (or re-engage) holding the fins where they are: the integrator takes the deflection the
        board holds (0 at the start of a run, as the thesis's model starts), and the derivative starts
        from the present error, so it does not kick."""
        self.integral_deg = delta_deg if self.ki != 0.0 else 0.0
        self._prev_error = dead_zone(self.setpoint_deg - roll_deg, self.dead_zone_deg)
        self._d_filtered = 0.0

    def update(self, roll_deg: float, rate_dps: float) -> ControlOutput:
        """One tick: the PID's deflection inside the output limit."""
        error = dead_zone(self.setpoint_deg - roll_deg, self.dead_zone_deg)
        self.integral_deg += self.ki * error * self.dt_s
        slope = (error - self._prev_error) / self.dt_s
        self._prev_error = error
        self._d_filtered += self._d_alpha * (slope - self._d_filtered)
        raw = self.kp * error + self.integral_deg + self.kd * self._d_filtered
        lim = self.output_limit_deg
        delta = clamp_abs(raw, lim)
        return ControlOutput(delta, 0.0, error != 0.0, raw != delta)
