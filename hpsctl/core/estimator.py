"""Roll (and pitch) from accel + gyro: a two-state Kalman filter (angle, rate bias) on Euler angles.

Why this design:
- The gyro is integrated through the Euler kinematics, so roll stays right
  when the vehicle also pitches. The sampled rate is integrated with the
  quadratic through the last three samples (the trapezoid plus its
  second-difference correction): at 104 Hz that is the trapezoid, at a
  serial monitor's 2-10 Hz it removes most of the trapezoid's
  (w dt)^2/12 shortfall on a roll oscillation.
- The accelerometer's weight comes from a Kalman gain, not a fixed blend:
  the angle's uncertainty grows with the interval (gyro drift, the unknown
  bias, and the integration's own error, estimated from the size of its
  correction) and the accelerometer's with its departure from 1 g and with
  the lever-arm term's uncertainty. At 104 Hz, once settled, the gains are
  those of the complementary filter with `time_constant_s` and
  `bias_time_constant_s` (the steady state is mapped onto them exactly); at
  1-10 Hz, or at start-up while the bias is unknown, the accelerometer
  counts for more, as it should.
- A sensor that is not on the roll axis feels tangential (w' x r) and
  centripetal (w x (w x r)) acceleration while the vehicle oscillates; with
  the lever arm known these are subtracted before the gravity direction is
  taken.
- The hull's own acceleration along its path curving at speed u, w x (u, 0, 0) = (0, u r, -u q) in body
  axes (a turn's u r across the hull: 0.063 m/s^2 in the course's 180 deg turn at 0.5 m/s, which the
  accelerometer alone reads as 0.36 deg of roll), is subtracted too (`turn_compensation`): u is the speed
  the station schedules its gains on (`speed_m_s`), q and r the gyro's body rates after mounting and
  calibration, less their mean over the start-up's still run when the board sat still for one (a
  gyro's yaw bias of 1 deg/s would read 0.05 deg of roll at 0.5 m/s). Body r already carries the roll's
  projection: in a level turn at yaw rate psi' it is psi' cos(roll), and u r is the centripetal
  acceleration's component across the tilted hull.
- The roll- and pitch-rate biases are states of the filter, so an imperfect
  gyro calibration leaves no standing error; they start from the mean rate
  of the start-up window when the board sat still in it, else they are
  learnt at the Kalman rate (seconds), not the old loop's 19 s.
- A gap (an interval several times the usual one, and longer than any the
  gyro can be trusted over) is counted and restarts the attitude from
  gravity, keeping the biases: the rotation inside it is not guessed from
  its two end samples, nor silently cut to a fraction.

Time comes from board timestamps, never from host arrival time.
Vehicle frame: x forward, y starboard, z down; positive roll = starboard down.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from hpsctl.core import kernel
from hpsctl.core.imu import DEG, G0_M_S2, Scaler, Vec3
from hpsctl.core.protocol import ImuSample

__all__ = ["EstimatorSettings", "RollEstimator", "noise_densities"]

SEED_SAMPLES = 8  # control waits this many samples after a (re)start: rate, derivative and bias settle
_SEED_G = (0.5, 1.5)  # the first sample must look like gravity: not taken mid-shake
_INV_G = 1.0 / G0_M_S2
_TWO_PI = 2.0 * math.pi

# A gap: an interval this many times the usual one *and* at least GAP_MIN_S (a 1 Hz capture's
# 1 s intervals are its rate, not gaps; a 104 Hz stream's lost frame or two is integrated through).
GAP_FACTOR = 4.0
GAP_MIN_S = 0.2
HIGHER_ORDER_FROM_S = 0.05  # intervals longer than this (under 20 Hz) get the quadratic's terms; at 104 Hz
# they are below the gyro's noise, and the per-sample path stays the trapezoid's
# The filter's noise model. Only ratios set the settled 104 Hz gains (mapped onto time_constant_s and
# bias_time_constant_s); these absolute sizes set how fast the start-up goes and how the weights move
# with the sample interval.
ACCEL_ERROR_DENSITY_RAD2_S = (0.5 * DEG) ** 2  # the accelerometer's slow attitude error (waves, residual arm)
ACCEL_NOISE_RAD2 = (0.3 * DEG) ** 2  # one sample's own noise and print quantisation (a 0.01 g step: 0.6 deg)
BIAS_START_RAD_S = 2.0 * DEG  # the rate bias's uncertainty before any data: an uncalibrated LSM6DS3
# Still at start-up: every rate within STILL_RAD_S, every accel axis within STILL_G, of the run's mean. While
# the board sits still its accelerometer has no slow error, only noise: the biases are learnt in a second or two.
STILL_RAD_S = 4.0 * DEG
STILL_G = 0.03
STILL_INNOVATION2 = 3.0 ** 2  # ... and the accelerometer's attitude within 3 sigma of the prediction
STILL_MIN_S = 0.5  # a run counts once it has lasted this long: a hull released at the start is not still


@dataclass(frozen=True)
class EstimatorSettings:
    """The estimator's constants, from [estimator] and the mounting's lever arm."""
    time_constant_s: float = 1.0
    bias_time_constant_s: float = 20.0
    accel_gate_g: float = 0.15
    lever_arm_m: Vec3 = (0.0, 0.0, 0.0)
    lever_arm_compensation: bool = True
    rate_derivative_cutoff_hz: float = 8.0
    turn_compensation: bool = True


def noise_densities(time_constant_s: float, bias_time_constant_s: float) -> tuple[float, float]:
    """(angle, bias) process noise densities whose steady-state Kalman gains are the complementary
    filter's: error poles at s^2 + s/tau + 1/(tau tau_b), the old filter's, when tau_b > 2 tau.

    The continuous steady state of (angle, bias) with measurement density R gives
    K0 = sqrt(q_a/R + 2 sqrt(q_b/R)) and K1 = -sqrt(q_b/R); K1 = -1/(tau tau_b) and K0 = 1/tau
    fix q_b and q_a. A tau_b under 2 tau cannot be reached by a Kalman filter (damping 1/sqrt 2 at
    least): q_a is then held at a small positive value, and the bias loop is as fast as that allows.
    """
    r = ACCEL_ERROR_DENSITY_RAD2_S
    kb = 1.0 / (time_constant_s * bias_time_constant_s)
    q_angle = r * max(1.0 / time_constant_s ** 2 - 2.0 * kb, 0.01 / time_constant_s ** 2)
    return q_angle, r * kb * kb


def _at_the_axis(f: Vec3, w: Vec3, wdot: Vec3, arm: Vec3) -> Vec3:
    """The specific force `f` a sensor at `arm` from the roll axis reads, less its own acceleration about the axis
    (w' x r + w x (w x r)) at rate `w` and its derivative `wdot`."""
    fx, fy, fz = f
    p, q, r = w
    wd0, wd1, wd2 = wdot
    rx, ry, rz = arm
    ux, uy, uz = q * rz - r * ry, r * rx - p * rz, p * ry - q * rx  # omega x r
    return (fx - (wd1 * rz - wd2 * ry + q * uz - r * uy), fy - (wd2 * rx - wd0 * rz + r * ux - p * uz),
            fz - (wd0 * ry - wd1 * rx + p * uy - q * ux))


class _Filter(Protocol):
    """The filter's state and steps: _kernel.c's Estimator, or _PythonEstimator where it was not built."""
    speed_m_s: float

    @property
    def roll_rad(self) -> float: ...
    @property
    def pitch_rad(self) -> float: ...
    @property
    def rate_rad_s(self) -> float: ...
    @property
    def bias_rad_s(self) -> float: ...
    @property
    def pitch_bias_rad_s(self) -> float: ...
    @property
    def gaps(self) -> int: ...
    @property
    def longest_gap_s(self) -> float: ...
    @property
    def initialised(self) -> bool: ...
    @property
    def samples(self) -> int: ...
    @property
    def still(self) -> bool: ...
    def reset(self) -> None: ...
    def update(self, t_s: float, w: Vec3, f: Vec3) -> tuple[float, float, bool]: ...


class _Constants:
    """The filter's constants from its settings, computed once: the Python's and the kernel's alike."""

    def __init__(self, settings: EstimatorSettings) -> None:
        self.r = settings.lever_arm_m if settings.lever_arm_compensation else (0.0, 0.0, 0.0)
        self.compensate = any(self.r)
        self.gate_inv = 1.0 / settings.accel_gate_g
        self.q_angle, self.q_bias = noise_densities(settings.time_constant_s, settings.bias_time_constant_s)
        self.rc = 1.0 / (2.0 * math.pi * settings.rate_derivative_cutoff_hz)
        self.turn = settings.turn_compensation


def _filter(settings: EstimatorSettings) -> _Filter:
    """The compiled filter (core.kernel) where it was built, else the same filter in Python."""
    c = _Constants(settings)
    if kernel.compiled is None:
        return _PythonEstimator(c)
    f: _Filter = kernel.compiled.Estimator(
        lever_arm_m=c.r, compensate=c.compensate, turn=c.turn, accel_slow=ACCEL_ERROR_DENSITY_RAD2_S,
        gate_inv=c.gate_inv, q_angle=c.q_angle, q_bias=c.q_bias, rc=c.rc, accel_noise=ACCEL_NOISE_RAD2,
        bias_start2=BIAS_START_RAD_S ** 2, inv_g=_INV_G, two_pi=_TWO_PI, seed_g_lo=_SEED_G[0], seed_g_hi=_SEED_G[1],
        gap_factor=GAP_FACTOR, gap_min_s=GAP_MIN_S, higher_order_s=HIGHER_ORDER_FROM_S, still_rad_s=STILL_RAD_S,
        still_g=STILL_G, still_innovation2=STILL_INNOVATION2, still_min_s=STILL_MIN_S, seed_samples=SEED_SAMPLES)
    return f


class RollEstimator:
    """Kalman roll/pitch filter with rate-bias states and lever-arm compensation.

    The filter itself is `_kernel.c`'s where the install built it (core.kernel), else `_PythonEstimator`: the same
    arithmetic in the same order, the same bits. What the station reads a sample (roll, rate, seeded) is kept here
    as plain attributes, the rest read from the filter.
    """

    __slots__ = ("_k", "_scaler", "_update_sample", "rate_rad_s", "roll_rad", "seeded", "settings")

    def __init__(self, settings: EstimatorSettings) -> None:
        self.settings = settings
        self._k = _filter(settings)
        self.roll_rad, self.rate_rad_s, self.seeded = 0.0, 0.0, False
        self._scaler: Scaler | None = None
        # the kernel scales a sample's counts itself (the Scaler's arithmetic, the same bits): two calls and two
        # tuples a sample fewer
        self._update_sample: Callable[[float, ImuSample], tuple[float, float, bool]] = \
            self._scaled_update if isinstance(self._k, _PythonEstimator) else self._k.update_sample  # type: ignore[attr-defined]

    def reset(self) -> None:
        """Forget the state: the next sample seeds roll from the accelerometer."""
        self._k.reset()
        self.roll_rad, self.rate_rad_s, self.seeded = 0.0, 0.0, False

    def update(self, t_s: float, w: Vec3, f: Vec3) -> None:
        """One sample: board time (s, unwrapped), rate (rad/s), specific force (m/s^2)."""
        self.roll_rad, self.rate_rad_s, self.seeded = self._k.update(t_s, w, f)

    def scale_with(self, scaler: Scaler) -> None:
        """The board's scaling (its settings, the mounting, the calibration), for `update_sample`."""
        self._scaler = scaler
        if not isinstance(self._k, _PythonEstimator):
            self._k.set_scale(*scaler.maps)  # type: ignore[attr-defined]

    def update_sample(self, t_s: float, sample: ImuSample) -> None:
        """`update` with one sample's raw counts, scaled by `scale_with`'s Scaler: board time (s, unwrapped)."""
        self.roll_rad, self.rate_rad_s, self.seeded = self._update_sample(t_s, sample)

    def _scaled_update(self, t_s: float, sample: ImuSample) -> tuple[float, float, bool]:
        """update_sample in Python, where the kernel was not built."""
        scaler = self._scaler
        if scaler is None:
            raise RuntimeError("update_sample before scale_with")
        _, _, gx, gy, gz, ax, ay, az = sample
        return self._k.update(t_s, scaler.gyro(gx, gy, gz), scaler.accel(ax, ay, az))

    @property
    def speed_m_s(self) -> float:
        """The water speed (the station's, which schedules the gains): the turn's u."""
        return self._k.speed_m_s

    @speed_m_s.setter
    def speed_m_s(self, speed_m_s: float) -> None:
        """Set by the station at each speed input."""
        self._k.speed_m_s = speed_m_s

    @property
    def pitch_rad(self) -> float:
        """Pitch (rad)."""
        return self._k.pitch_rad

    @property
    def bias_rad_s(self) -> float:
        """The roll-rate bias the filter has learnt (rad/s)."""
        return self._k.bias_rad_s

    @property
    def pitch_bias_rad_s(self) -> float:
        """The pitch-rate bias the filter has learnt (rad/s)."""
        return self._k.pitch_bias_rad_s

    @property
    def gaps(self) -> int:
        """Intervals that restarted the attitude (see GAP_FACTOR)."""
        return self._k.gaps

    @property
    def longest_gap_s(self) -> float:
        """The longest of those intervals (s)."""
        return self._k.longest_gap_s

    @property
    def initialised(self) -> bool:
        """Whether a sample has seeded the attitude since the last (re)start."""
        return self._k.initialised

    @property
    def samples(self) -> int:
        """Samples taken since the last (re)start."""
        return self._k.samples

    @property
    def _still(self) -> bool:
        return self._k.still


class _PythonEstimator:
    """The filter in Python, where `_kernel.c` was not built: its every step is the kernel's, in the same order."""

    __slots__ = ("_accel_slow", "_compensate", "_de", "_dt_s", "_dw", "_e", "_gate_inv", "_h", "_p00",
                 "_p01", "_p11", "_q_angle", "_q_bias", "_r", "_rc", "_still_f", "_still_n", "_still_t0_s",
                 "_still_w", "_t_s", "_turn", "_turn_bias", "_turn_learns", "_w", "_wdot", "_window", "bias_rad_s",
                 "gaps", "initialised", "longest_gap_s", "pitch_bias_rad_s", "pitch_rad", "rate_rad_s", "roll_rad",
                 "samples", "seeded", "speed_m_s", "still")

    def __init__(self, c: _Constants) -> None:
        self._r = c.r
        self._compensate = c.compensate
        self._accel_slow = ACCEL_ERROR_DENSITY_RAD2_S
        # constants of the hot path, computed once
        self._gate_inv = c.gate_inv
        self._q_angle, self._q_bias = c.q_angle, c.q_bias
        self._rc = c.rc
        self._turn = c.turn
        self.speed_m_s = 0.0  # the water speed (the station's, which schedules the gains): the turn's u
        self.gaps = 0  # intervals that restarted the attitude (see GAP_FACTOR)
        self.longest_gap_s = 0.0
        self.reset()

    def reset(self) -> None:
        """Forget the state: the next sample seeds roll from the accelerometer."""
        self.roll_rad = 0.0
        self.pitch_rad = 0.0
        self.rate_rad_s = 0.0
        self.bias_rad_s = 0.0  # roll-rate bias
        self.pitch_bias_rad_s = 0.0
        self.initialised = False
        self.samples = 0
        self.seeded = False  # initialised, and settled enough for control to act on it (SEED_SAMPLES taken)
        self._t_s = 0.0
        self._dt_s = 0.0  # the usual interval (a running mean of the ones that were not gaps)
        self._p00, self._p01, self._p11 = ACCEL_NOISE_RAD2, 0.0, BIAS_START_RAD_S ** 2
        self._turn_bias = (0.0, 0.0)  # the pitch and yaw rates' mean over a still run (rad/s): kept across a gap
        # learnt at start-up only: a hull in a steady turn passes for a still one, and after a gap it may be turning
        self._turn_learns = True
        self._restart()

    def _restart(self) -> None:
        """Forget the sample history (at a reset or after a gap); the biases and their uncertainty stay."""
        self._w: Vec3 = (0.0, 0.0, 0.0)
        self._wdot: Vec3 = (0.0, 0.0, 0.0)
        self._dw: Vec3 = (0.0, 0.0, 0.0)  # the rate's last divided difference (rad/s^2)
        self._e: tuple[float, float] = (0.0, 0.0)  # the last sample's Euler rates, raw (bias not taken off)
        self._de: tuple[float, float] = (0.0, 0.0)  # their last divided difference
        self._h = 0.0  # the last interval; 0: no divided difference yet
        self._window: list[tuple[float, Vec3, Vec3, float]] = []  # start-up: board s, rad/s, m/s^2, roll rate
        self.still = True  # still since the start (checked until the first motion)
        self._still_t0_s = 0.0  # when the still run began
        self._still_n = 0
        self._still_w: Vec3 = (0.0, 0.0, 0.0)  # the still run's mean rate and specific force
        self._still_f: Vec3 = (0.0, 0.0, 0.0)

    def _less_path(self, f: Vec3, w: Vec3) -> Vec3:
        """`f` less the hull's own acceleration along its curving path, w x (u, 0, 0) (see `turn_compensation`)."""
        u = self.speed_m_s
        if not (u and self._turn):
            return f
        bq, br = self._turn_bias
        return f[0], f[1] - u * (w[2] - br), f[2] + u * (w[1] - bq)

    def _start(self, t_s: float, w: Vec3, f: Vec3) -> None:
        fx, fy, fz = self._less_path(f, w)
        g = math.sqrt(fx * fx + fy * fy + fz * fz) * _INV_G
        if not _SEED_G[0] <= g <= _SEED_G[1]:
            return  # seed from a sample that shows gravity, not a knock
        self.samples = 1
        self.seeded = SEED_SAMPLES <= 1
        phi, theta = math.atan2(-fy, -fz), math.atan2(fx, math.hypot(fy, fz))
        self.roll_rad, self.pitch_rad = phi, theta
        self._t_s, self._w, self.initialised = t_s, w, True
        self.rate_rad_s = w[0] - self.bias_rad_s
        self._e = self._euler(phi, theta, w)
        self._p00, self._p01 = ACCEL_NOISE_RAD2, 0.0
        self._window = [(t_s, w, f, self._e[0])]
        self.still = self._still_check(w, f)
        self._still_t0_s = t_s

    @staticmethod
    def _euler(phi: float, theta: float, w: Vec3) -> tuple[float, float]:
        p, q, r = w
        sphi, cphi = math.sin(phi), math.cos(phi)
        return p + math.tan(theta) * (q * sphi + r * cphi), q * cphi - r * sphi

    def update(self, t_s: float, w: Vec3, f: Vec3) -> tuple[float, float, bool]:
        """One sample (RollEstimator.update); the roll, rate and seeded after it, as the kernel's update gives."""
        self._step(t_s, w, f)
        return self.roll_rad, self.rate_rad_s, self.seeded

    def _step(self, t_s: float, w: Vec3, f: Vec3) -> None:
        if not self.initialised:
            self._start(t_s, w, f)
            return
        dt = t_s - self._t_s
        if dt <= 0.0:
            return
        usual = self._dt_s
        if dt > GAP_FACTOR * usual and dt > GAP_MIN_S and usual:
            self._gap(t_s, dt, w, f)
            return
        self._dt_s = usual + 0.1 * (dt - usual) if usual else dt
        self._t_s = t_s
        self.samples += 1
        self.seeded = self.samples >= SEED_SAMPLES  # an attribute, not a property: read twice a tick
        slow = dt > HIGHER_ORDER_FROM_S
        h = self._h if slow else 0.0  # 0: this interval is integrated (and differentiated) to first order

        p, q, r = w
        fx, fy, fz = f
        if self._compensate:
            pw = self._w
            d0, d1, d2 = (p - pw[0]) / dt, (q - pw[1]) / dt, (r - pw[2]) / dt
            if h:  # the quadratic's slope at this sample: the rate's newest value, half a sample sooner
                s = dt / (dt + h)
                dw = self._dw
                self._dw = (d0, d1, d2)
                d0 += s * (d0 - dw[0])
                d1 += s * (d1 - dw[1])
                d2 += s * (d2 - dw[2])
            elif slow:
                self._dw = (d0, d1, d2)
            a = dt / (dt + self._rc)
            wd0, wd1, wd2 = self._wdot
            wd0 += a * (d0 - wd0)
            wd1 += a * (d1 - wd1)
            wd2 += a * (d2 - wd2)
            self._wdot = wdot = (wd0, wd1, wd2)
            fx, fy, fz = _at_the_axis(f, w, wdot, self._r)
            self._w = w
        u = self.speed_m_s
        if u and self._turn:  # the path's own acceleration, w x (u, 0, 0) (written out: the per-sample path)
            bq, br = self._turn_bias
            fy -= u * (r - br)
            fz += u * (q - bq)

        # Propagate: the trapezoid on the Euler rates, and below 20 Hz the quadratic through the last three.
        phi, theta = self.roll_rad, self.pitch_rad
        sphi, cphi = math.sin(phi), math.cos(phi)  # _euler, written out
        ep, et = p + math.tan(theta) * (q * sphi + r * cphi), q * cphi - r * sphi
        ep0, et0 = self._e
        self._e = (ep, et)
        b, bt = self.bias_rad_s, self.pitch_bias_rad_s
        phi += (0.5 * (ep + ep0) - b) * dt
        theta += (0.5 * (et + et0) - bt) * dt
        p01, p11 = self._p01, self._p11
        p00 = self._p00 + dt * (dt * p11 - 2.0 * p01 + self._q_angle)
        if slow:
            dp, dtt = (ep - ep0) / dt, (et - et0) / dt
            if h:
                k3 = dt * dt * dt / (6.0 * (dt + h))
                de = self._de
                cp, ct = k3 * (dp - de[0]), k3 * (dtt - de[1])
                phi -= cp
                theta -= ct
                p00 += cp * cp + ct * ct  # the correction's size: what the trapezoid alone would have missed
            self._de = (dp, dtt)
        self._h = dt if slow else 0.0  # a fast interval leaves no divided differences behind
        p01 -= dt * p11
        p11 += self._q_bias * dt

        trust = 1.0 - abs(math.sqrt(fx * fx + fy * fy + fz * fz) * _INV_G - 1.0) * self._gate_inv
        if trust > 0.0:
            err = math.atan2(-fy, -fz) - phi
            err = (err + math.pi) % _TWO_PI - math.pi
            err_t = math.atan2(fx, math.hypot(fy, fz)) - theta
            # once the board has moved, the accelerometer always carries its slow error
            r_acc = (self._still_noise(t_s, dt, w, f, err * err + err_t * err_t, p00) if self.still
                     else ACCEL_NOISE_RAD2 + self._accel_slow / dt)
            s_inv = 1.0 / (p00 + r_acc / trust)
            k0, k1 = p00 * s_inv, p01 * s_inv
            phi += k0 * err
            theta += k0 * err_t
            self.bias_rad_s = b = b + k1 * err
            self.pitch_bias_rad_s = bt + k1 * err_t
            p11 -= k1 * p01
            p00 -= k0 * p00
            p01 -= k0 * p01
        self._p00, self._p01, self._p11 = p00, p01, p11
        self.roll_rad = (phi + math.pi) % _TWO_PI - math.pi
        self.pitch_rad = theta
        self.rate_rad_s = p - b
        if self.samples <= SEED_SAMPLES:
            self._collect(t_s, w, f, ep)

    def _still_noise(self, t_s: float, dt: float, w: Vec3, f: Vec3, innovation2: float, p00: float) -> float:
        """The accelerometer's attitude noise while the start-up's still run may go on: its noise alone while
        still, and long enough still to rule out a release; else its slow error too.

        Still only while the rates, the forces and the accelerometer's attitude all say so: a release shows
        first as an innovation the noise cannot explain, before the rate has grown.
        """
        r_acc = ACCEL_NOISE_RAD2
        if not (self._still_check(w, f) and innovation2 < STILL_INNOVATION2 * (p00 + r_acc)):
            self.still = False
            r_acc += self._accel_slow / dt
        elif t_s - self._still_t0_s < STILL_MIN_S:
            r_acc += self._accel_slow / dt  # still, but not for long enough to rule out a release
        elif self._turn_learns:
            self._turn_bias = self._still_w[1], self._still_w[2]  # a still board's pitch and yaw rates: bias
        return r_acc

    def _collect(self, t_s: float, w: Vec3, f: Vec3, ep: float) -> None:
        """One sample of the start-up window; the window's seed once it is full."""
        self._window.append((t_s, w, f, ep))
        if self.samples == SEED_SAMPLES:
            self._seed()

    def _gap(self, t_s: float, dt: float, w: Vec3, f: Vec3) -> None:
        """Count the gap and start again from this sample's gravity, keeping the biases."""
        self.gaps += 1
        self._turn_learns = False
        self.longest_gap_s = max(self.longest_gap_s, dt)
        self.initialised = False
        self._restart()
        self._p11 += self._q_bias * dt
        self._start(t_s, w, f)

    def _seed(self) -> None:
        """Restart roll and pitch from the whole start-up window, with the lever arm compensated.

        The first sample alone cannot be compensated (w' needs two), and a
        hull released from a lean is accelerating hardest just then, so a
        sensor off the roll axis reads tens of mg of w' x r: degrees of
        error that the accelerometer's slow blend would take seconds to
        remove. Here every sample of the window gets its w' from its
        neighbours, gives a compensated gravity direction, and is carried to
        the window's end by the gyro (its Euler roll rate less the bias now
        estimated); their mean is the seed.
        """
        win = self._window
        self._window = []
        n = len(win)
        rolls: list[float] = []
        pitches: list[float] = []
        carried = 0.0  # roll the gyro adds from this sample to the window's end
        b = self.bias_rad_s
        wdot: Vec3 = (0.0, 0.0, 0.0)
        for k in range(n - 1, -1, -1):
            t, (p, q, r), (fx, fy, fz), ep = win[k]
            if k < n - 1:
                carried += (0.5 * (ep + win[k + 1][3]) - b) * (win[k + 1][0] - t)
            lo, hi = win[max(0, k - 1)], win[min(n - 1, k + 1)]
            span = hi[0] - lo[0]
            if span <= 0.0:
                continue
            (p0, q0, r0), (p1, q1, r1) = lo[1], hi[1]
            wd0, wd1, wd2 = (p1 - p0) / span, (q1 - q0) / span, (r1 - r0) / span
            if k == n - 1:
                wdot = (wd0, wd1, wd2)
            if self._compensate:
                fx, fy, fz = _at_the_axis((fx, fy, fz), (p, q, r), (wd0, wd1, wd2), self._r)
            fx, fy, fz = self._less_path((fx, fy, fz), (p, q, r))
            if abs(math.sqrt(fx * fx + fy * fy + fz * fz) * _INV_G - 1.0) * self._gate_inv >= 1.0:
                continue  # not gravity: a knock
            rolls.append(math.atan2(-fy, -fz) + carried)
            pitches.append(math.atan2(fx, math.hypot(fy, fz)))
        if not rolls:
            return
        self.roll_rad = (sum(rolls) / len(rolls) + math.pi) % _TWO_PI - math.pi
        self.pitch_rad = sum(pitches) / len(pitches)
        if self._compensate:
            self._wdot = wdot

    def _still_check(self, w: Vec3, f: Vec3) -> bool:
        """Whether this sample keeps the start-up's still run going (and, if so, joins its means)."""
        n = self._still_n
        mw, mf = self._still_w, self._still_f
        w0, w1, w2 = w
        f0, f1, f2 = f
        # each axis's rate and force, in the order a loop over the axes takes them (written out: a generator a
        # sample was a tenth of a replay's estimator)
        if n and (abs(w0 - mw[0]) > STILL_RAD_S or abs(f0 - mf[0]) * _INV_G > STILL_G
                  or abs(w1 - mw[1]) > STILL_RAD_S or abs(f1 - mf[1]) * _INV_G > STILL_G
                  or abs(w2 - mw[2]) > STILL_RAD_S or abs(f2 - mf[2]) * _INV_G > STILL_G):
            return False
        n += 1
        self._still_n = n
        self._still_w = (mw[0] + (w0 - mw[0]) / n, mw[1] + (w1 - mw[1]) / n, mw[2] + (w2 - mw[2]) / n)
        self._still_f = (mf[0] + (f0 - mf[0]) / n, mf[1] + (f1 - mf[1]) / n, mf[2] + (f2 - mf[2]) / n)
        return True
