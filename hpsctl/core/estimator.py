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

from hpsctl.core.imu import G0_M_S2, Vec3

_MAX_DT_S = 0.1
SEED_SAMPLES = 8  # control waits this many samples after a (re)start: rate, derivative and bias settle
_SEED_G = (0.5, 1.5)  # the first sample must look like gravity: not taken mid-shake
_INV_G = 1.0 / G0_M_S2
_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class EstimatorSettings:
    time_constant_s: float = 1.0
    bias_time_constant_s: float = 20.0
    accel_gate_g: float = 0.15
    lever_arm_m: Vec3 = (0.0, 0.0, 0.0)
    lever_arm_compensation: bool = True
    rate_derivative_cutoff_hz: float = 8.0


class RollEstimator:
    """Complementary roll/pitch filter with lever-arm compensation."""

    def __init__(self, settings: EstimatorSettings) -> None:
        self.settings = settings
        self._r = settings.lever_arm_m if settings.lever_arm_compensation else (0.0, 0.0, 0.0)
        self._compensate = any(self._r)
        # constants of the hot path, computed once
        self._tau = settings.time_constant_s
        self._gate_inv = 1.0 / settings.accel_gate_g
        self._bias_gain = 1.0 / (settings.time_constant_s * settings.bias_time_constant_s)
        self._rc = 1.0 / (2.0 * math.pi * settings.rate_derivative_cutoff_hz)
        self.reset()

    def reset(self) -> None:
        self.roll_rad = 0.0
        self.pitch_rad = 0.0
        self.rate_rad_s = 0.0
        self.bias_rad_s = 0.0
        self.initialised = False
        self.samples = 0
        self.seeded = False  # initialised, and settled enough for control to act on it (SEED_SAMPLES taken)
        self._t_s = 0.0
        self._w: Vec3 = (0.0, 0.0, 0.0)
        self._wdot: Vec3 = (0.0, 0.0, 0.0)
        self._window: list[tuple[float, Vec3, Vec3]] = []  # the start-up samples (board s, rad/s, m/s^2)

    def update(self, t_s: float, w: Vec3, f: Vec3) -> None:
        """One sample: board time (s, unwrapped), rate (rad/s), specific force (m/s^2)."""
        if not self.initialised:
            fx, fy, fz = f
            g = math.sqrt(fx * fx + fy * fy + fz * fz) * _INV_G
            if not _SEED_G[0] <= g <= _SEED_G[1]:
                return  # seed from a sample that shows gravity, not a knock
            self.samples = 1
            self.seeded = SEED_SAMPLES <= 1
            self.roll_rad, self.pitch_rad = math.atan2(-fy, -fz), math.atan2(fx, math.hypot(fy, fz))
            self._t_s, self._w, self.initialised = t_s, w, True
            self.rate_rad_s = w[0]
            self._window = [(t_s, w, f)]
            return
        dt = t_s - self._t_s
        if dt <= 0.0:
            return
        self._t_s = t_s
        self.samples += 1
        self.seeded = self.samples >= SEED_SAMPLES  # an attribute, not a property: read twice a tick
        if dt > _MAX_DT_S:
            dt = _MAX_DT_S

        p, q, r = w
        fx, fy, fz = f
        if self._compensate:
            a = dt / (dt + self._rc)
            pw = self._w
            wd0, wd1, wd2 = self._wdot
            wd0 += a * ((p - pw[0]) / dt - wd0)
            wd1 += a * ((q - pw[1]) / dt - wd1)
            wd2 += a * ((r - pw[2]) / dt - wd2)
            self._wdot = (wd0, wd1, wd2)
            rx, ry, rz = self._r
            # omega x r, then the sensor's own acceleration: w' x r + w x (w x r)
            ux, uy, uz = q * rz - r * ry, r * rx - p * rz, p * ry - q * rx
            fx -= wd1 * rz - wd2 * ry + q * uz - r * uy
            fy -= wd2 * rx - wd0 * rz + r * ux - p * uz
            fz -= wd0 * ry - wd1 * rx + p * uy - q * ux
        self._w = w

        p -= self.bias_rad_s
        phi, theta = self.roll_rad, self.pitch_rad
        sphi, cphi = math.sin(phi), math.cos(phi)
        phi += (p + math.tan(theta) * (q * sphi + r * cphi)) * dt
        theta += (q * cphi - r * sphi) * dt

        norm_g = math.sqrt(fx * fx + fy * fy + fz * fz) * _INV_G
        trust = 1.0 - abs(norm_g - 1.0) * self._gate_inv
        if trust > 0.0:
            k = trust * dt / (self._tau + dt)
            err = math.atan2(-fy, -fz) - phi
            err = (err + math.pi) % _TWO_PI - math.pi
            phi += k * err
            theta += k * (math.atan2(fx, math.hypot(fy, fz)) - theta)
            # A gyro bias b leaves a standing error e = -b*tau: integrate it out.
            self.bias_rad_s -= trust * err * dt * self._bias_gain
        self.roll_rad = (phi + math.pi) % _TWO_PI - math.pi
        self.pitch_rad = theta
        self.rate_rad_s = p
        if self.samples <= SEED_SAMPLES:
            self._window.append((t_s, w, f))
            if self.samples == SEED_SAMPLES:
                self._seed()

    def _seed(self) -> None:
        """Restart roll and pitch from the whole start-up window, with the lever arm compensated.

        The first sample alone cannot be compensated (w' needs two), and a
        hull released from a lean is accelerating hardest just then, so a
        sensor off the roll axis reads tens of mg of w' x r: degrees of
        error that the accelerometer's slow blend would take seconds to
        remove. Here every sample of the window gets its w' from its
        neighbours, gives a compensated gravity direction, and is carried to
        the window's end by the gyro; their mean is the seed.
        """
        win = self._window
        n = len(win)
        rx, ry, rz = self._r
        rolls: list[float] = []
        pitches: list[float] = []
        carried = 0.0  # roll the gyro adds from this sample to the window's end
        wdot: Vec3 = (0.0, 0.0, 0.0)
        for k in range(n - 1, -1, -1):
            t, (p, q, r), (fx, fy, fz) = win[k]
            if k < n - 1:
                carried += 0.5 * (p + win[k + 1][1][0]) * (win[k + 1][0] - t)
            lo, hi = win[max(0, k - 1)], win[min(n - 1, k + 1)]
            span = hi[0] - lo[0]
            if span <= 0.0:
                continue
            (p0, q0, r0), (p1, q1, r1) = lo[1], hi[1]
            wd0, wd1, wd2 = (p1 - p0) / span, (q1 - q0) / span, (r1 - r0) / span
            if k == n - 1:
                wdot = (wd0, wd1, wd2)
            if self._compensate:
                ux, uy, uz = q * rz - r * ry, r * rx - p * rz, p * ry - q * rx
                fx -= wd1 * rz - wd2 * ry + q * uz - r * uy
                fy -= wd2 * rx - wd0 * rz + r * ux - p * uz
                fz -= wd0 * ry - wd1 * rx + p * uy - q * ux
            if abs(math.sqrt(fx * fx + fy * fy + fz * fz) * _INV_G - 1.0) * self._gate_inv >= 1.0:
                continue  # not gravity: a knock
            rolls.append(math.atan2(-fy, -fz) + carried)
            pitches.append(math.atan2(fx, math.hypot(fy, fz)))
        self._window = []
        if not rolls:
            return
        self.roll_rad = (sum(rolls) / len(rolls) + math.pi) % _TWO_PI - math.pi
        self.pitch_rad = sum(pitches) / len(pitches)
        self._wdot = wdot
