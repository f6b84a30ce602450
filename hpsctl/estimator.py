"""Roll (and pitch) from accel + gyro: a complementary filter on Euler angles.

Why this design:
- The gyro is integrated through the Euler kinematics, so roll stays right
  when the vehicle also pitches.
- The accelerometer pulls the angles toward gravity with time constant
  `time_constant_s`, gated down when |f| is far from 1 g.
- A sensor that is not on the roll axis feels tangential (w' x r) and
  centripetal (w x (w x r)) acceleration while the vehicle oscillates; with
  the lever arm known these are subtracted before the gravity direction is
  taken, instead of hoping the filter averages them away.
- A slow integral term tracks the residual roll-axis gyro bias (Mahony's Ki),
  so an imperfect gyro calibration does not leave a standing roll error.

Time comes from board timestamps, never from host arrival time.
Vehicle frame: x forward, y starboard, z down; positive roll = starboard down.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .imu import G0_M_S2, Vec3

_MAX_DT_S = 0.1


@dataclass(frozen=True)
class EstimatorSettings:
    time_constant_s: float = 1.0
    bias_time_constant_s: float = 20.0
    accel_gate_g: float = 0.15
    lever_arm_m: Vec3 = (0.0, 0.0, 0.0)
    lever_arm_compensation: bool = True
    rate_derivative_cutoff_hz: float = 8.0


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class RollEstimator:
    """Complementary roll/pitch filter with lever-arm compensation."""

    def __init__(self, settings: EstimatorSettings) -> None:
        self.settings = settings
        self._r = settings.lever_arm_m if settings.lever_arm_compensation else (0.0, 0.0, 0.0)
        self._compensate = any(self._r)
        self.reset()

    def reset(self) -> None:
        self.roll_rad = 0.0
        self.pitch_rad = 0.0
        self.rate_rad_s = 0.0
        self.bias_rad_s = 0.0
        self.initialised = False
        self._t_s = 0.0
        self._w: Vec3 = (0.0, 0.0, 0.0)
        self._wdot: Vec3 = (0.0, 0.0, 0.0)

    def _gravity_angles(self, f: Vec3) -> tuple[float, float]:
        fx, fy, fz = f
        return math.atan2(-fy, -fz), math.atan2(fx, math.hypot(fy, fz))

    def update(self, t_s: float, w: Vec3, f: Vec3) -> None:
        """One sample: board time (s, unwrapped), rate (rad/s), specific force (m/s^2)."""
        s = self.settings
        if not self.initialised:
            self.roll_rad, self.pitch_rad = self._gravity_angles(f)
            self._t_s, self._w, self.initialised = t_s, w, True
            self.rate_rad_s = w[0]
            return
        dt = t_s - self._t_s
        if dt <= 0.0:
            return
        self._t_s = t_s
        if dt > _MAX_DT_S:
            dt = _MAX_DT_S

        p, q, r = w
        if self._compensate:
            a = dt / (dt + 1.0 / (2.0 * math.pi * s.rate_derivative_cutoff_hz))
            pw = self._w
            wd = self._wdot
            wd = (wd[0] + a * ((p - pw[0]) / dt - wd[0]),
                  wd[1] + a * ((q - pw[1]) / dt - wd[1]),
                  wd[2] + a * ((r - pw[2]) / dt - wd[2]))
            self._wdot = wd
            rx, ry, rz = self._r
            # omega x r, then the sensor's own acceleration: w' x r + w x (w x r)
            ux, uy, uz = q * rz - r * ry, r * rx - p * rz, p * ry - q * rx
            f = (f[0] - (wd[1] * rz - wd[2] * ry + q * uz - r * uy),
                 f[1] - (wd[2] * rx - wd[0] * rz + r * ux - p * uz),
                 f[2] - (wd[0] * ry - wd[1] * rx + p * uy - q * ux))
        self._w = w

        p -= self.bias_rad_s
        phi, theta = self.roll_rad, self.pitch_rad
        sphi, cphi = math.sin(phi), math.cos(phi)
        phi += (p + math.tan(theta) * (q * sphi + r * cphi)) * dt
        theta += (q * cphi - r * sphi) * dt

        norm_g = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]) / G0_M_S2
        trust = 1.0 - abs(norm_g - 1.0) / s.accel_gate_g
        if trust > 0.0:
            k = trust * dt / (s.time_constant_s + dt)
            phi_acc, theta_acc = self._gravity_angles(f)
            err = _wrap_pi(phi_acc - phi)
            phi += k * err
            theta += k * (theta_acc - theta)
            # A gyro bias b leaves a standing error e = -b*tau: integrate it out.
            self.bias_rad_s -= trust * err * dt / (s.time_constant_s * s.bias_time_constant_s)
        self.roll_rad = _wrap_pi(phi)
        self.pitch_rad = theta
        self.rate_rad_s = p
