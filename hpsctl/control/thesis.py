"""The thesis's single-loop roll PID (Kp=4, Ki=1, Kd=1, deg fin per deg), as a baseline."""

from __future__ import annotations

from .controller import ControlOutput
from .deadband import Deadband
from .reference import RollReference


class ThesisPid:
    """delta = kp*e + ki*integral(e) - kd*rate, e = reference - roll (deadbanded).

    Units: kp [deg/deg], ki [deg/(deg s)], kd [deg/(deg/s)]. The derivative is
    taken as the measured roll rate (no kick when the reference moves), so it needs no
    numerical differentiation. It shares the cascade's deadband, integrator
    clamp, conditional integration and bumpless re-engage (the reference
    ramp), so that comparisons are like for like.
    """

    def __init__(self, kp: float, ki: float, kd: float, i_limit_deg: float, dt_s: float,
                 output_limit_deg: float, deadband: Deadband,
                 roll_setpoint_deg: float = 0.0, reengage_ramp_dps: float = 30.0) -> None:
        self.kp, self.ki, self.kd = kp, ki, kd
        self.i_limit_deg = i_limit_deg
        self.dt_s = dt_s
        self.output_limit_deg = output_limit_deg
        self.deadband = deadband
        self.reference = RollReference(roll_setpoint_deg, reengage_ramp_dps, dt_s)
        self.integral_deg = 0.0

    def set_gain_scale(self, factor: float) -> None:
        """The thesis PID has fixed gains: it is the baseline as published."""

    def reset(self, delta_deg: float, roll_deg: float, rate_dps: float) -> None:
        self.deadband.reset()
        self.reference.start_at(roll_deg)  # zero roll error: the first output is delta_deg
        lim = self.i_limit_deg
        self.integral_deg = max(-lim, min(lim, delta_deg + self.kd * rate_dps)) if self.ki != 0.0 else 0.0

    def update(self, roll_deg: float, rate_dps: float) -> ControlOutput:
        error = self.deadband(self.reference.advance() - roll_deg)
        raw = self.kp * error + self.integral_deg - self.kd * rate_dps
        lim = self.output_limit_deg
        saturated = raw >= lim or raw <= -lim
        if not ((raw >= lim and error > 0.0) or (raw <= -lim and error < 0.0)):
            i_lim = self.i_limit_deg
            self.integral_deg = max(-i_lim, min(i_lim, self.integral_deg
                                                + self.ki * error * self.dt_s))
        delta = -lim if raw < -lim else lim if raw > lim else raw
        return ControlOutput(delta, 0.0, self.deadband.active, saturated)
