"""The roll-rate PID of the inner loop, after PX4's RateControl."""

from __future__ import annotations

import math

from hpsctl.core.limits import clamp_abs

__all__ = ["Notch", "RatePid"]


def _lowpass_alpha(cutoff_hz: float, dt_s: float) -> float:
    """The smoothing factor of a first-order low-pass at `cutoff_hz` sampled every `dt_s`."""
    rc = 1.0 / (2.0 * math.pi * cutoff_hz)
    return dt_s / (rc + dt_s)


class Notch:
    """A second-order notch (RBJ's biquad, direct form I) on the measured rate: the cascade does not spend fin
    on the pedal ripple at twice the cadence, which it cannot cancel and need not (PX4 offers the same on the
    gyro, IMU_GYRO_NF0_FRQ)."""

    def __init__(self, b: tuple[float, float, float], a: tuple[float, float]) -> None:
        self.b, self.a = b, a
        self.reset(0.0)

    @classmethod
    def design(cls, centre_hz: float, width_hz: float, dt_s: float) -> Notch:
        """A second-order notch at `centre_hz`, `width_hz` wide, for samples `dt_s` apart (RBJ's biquad)."""
        w0 = 2.0 * math.pi * centre_hz * dt_s
        alpha = math.sin(w0) / (2.0 * centre_hz / width_hz)
        a0, c = 1.0 + alpha, -2.0 * math.cos(w0)
        return cls((1.0 / a0, c / a0, 1.0 / a0), (c / a0, (1.0 - alpha) / a0))

    def reset(self, value: float) -> None:
        """Settled at `value` (unity gain at DC)."""
        self._x1 = self._x2 = self._y1 = self._y2 = value

    def filter(self, x: float) -> float:
        """The next output for input `x`."""
        (b0, b1, b2), (a1, a2) = self.b, self.a
        y = b0 * x + b1 * self._x1 + b2 * self._x2 - a1 * self._y1 - a2 * self._y2
        self._x2, self._x1, self._y2, self._y1 = self._x1, x, self._y1, y
        return y


class RatePid:
    """Roll-rate error -> coupled fin deflection.

    u = kp*e + I + ff*setpoint - kd*D, with e = setpoint - rate and D the
    low-passed derivative of the *measured* rate (no kick on setpoint steps).

    With `rate_cutoff_hz` the measured rate is low-passed first (first
    order), as PX4 filters the gyro (IMU_GYRO_CUTOFF): gyro noise is white
    up to the Nyquist frequency, far above the loop's crossover, and would
    otherwise reach the fins through kp as jitter.

    Units: kp [deg fin per deg/s], ki [deg fin per deg of integrated rate
    error, i.e. per deg], kd [deg fin per deg/s^2], ff [deg fin per deg/s],
    i_limit_deg and output_limit_deg [deg fin], d_cutoff_hz and
    rate_cutoff_hz [Hz; 0: no rate filter], dt_s [s].

    The I and D terms use the nominal loop period `dt_s`, not the measured
    one, so a late tick does not spike the derivative. Anti-windup is an
    integrator clamp plus conditional integration: while the output sits on
    its limit, or the mixer has cut a fin at its limit (`set_saturation`: a
    pilot's pitch trim takes fin the controller's limit does not know of),
    the integrator only moves back toward the unsaturated side.

    Engaging (`reset`) is bumpless without storing a trim that is not one: the integrator takes the
    deflection the board holds, and the rest of the first output (kp and ff on the rate error then) goes
    into a handover offset that fades over `handover_s` (0: none, the integrator takes it all, as a log
    recorded before replays). Seeding the integrator with all of it stored kp times the rate at the engage:
    at start-up a gyro bias the estimator had not yet learnt (0.3 deg/s: 1.6 deg of fin on the default
    gains), held for good by the deadband's frozen integrator, which leaned a cruising hull to the band's
    edge (docs/bench.md).
    """

    def __init__(self, *, kp: float, ki: float, kd: float, ff: float, i_limit_deg: float,
                 d_cutoff_hz: float, dt_s: float, output_limit_deg: float, rate_cutoff_hz: float = 0.0,
                 notch: Notch | None = None, handover_s: float = 0.0) -> None:
        self.notch = notch
        self._handover_keep = math.exp(-dt_s / handover_s) if handover_s > 0.0 else None
        self.handover_deg = 0.0
        self.kp, self.ki, self.kd, self.ff = kp, ki, kd, ff
        self._base = (kp, ki, kd, ff)
        self._factor = 1.0
        self.integral_deg = 0.0
        self.i_limit_deg = i_limit_deg
        self.output_limit_deg = output_limit_deg
        self.dt_s = dt_s
        self._saturated_positive = self._saturated_negative = False
        self._d_alpha = _lowpass_alpha(d_cutoff_hz, dt_s)
        self._rate_alpha = _lowpass_alpha(rate_cutoff_hz, dt_s) if rate_cutoff_hz > 0.0 else 1.0
        self.reset()

    def scale_gains(self, factor: float, integral_factor: float | None = None) -> None:
        """Multiply kp, kd and ff by `factor` and ki by `integral_factor` (speed scheduling: core.control.schedule;
        None: `factor` too). The integrator holds the trim a steady torque needs, and a fin's moment goes with
        the same authority `factor` undoes: the trim is rescaled with it, or a hull that speeds up under a steady
        torque would be over-trimmed by the ratio (a sprint's 0.5 -> 1 m/s: four times the fin it needs)."""
        kp, ki, kd, ff = self._base
        old = self._factor
        self._factor = factor
        self.kp, self.kd, self.ff = kp * factor, kd * factor, ff * factor
        self.ki = ki * (factor if integral_factor is None else integral_factor)
        self.integral_deg = clamp_abs(self.integral_deg * factor / old, self.i_limit_deg)

    @property
    def filtered_rate_dps(self) -> float:
        """The measured rate as the PID last saw it: notched and low-passed (deg/s)."""
        return self._rate_filtered

    def set_saturation(self, positive: bool, negative: bool) -> None:
        """The mixer cut a fin at its limit in the direction a larger (`positive`) or a smaller (`negative`)
        output moves it: the integrator does not charge that way (PX4's RateControl::setSaturationStatus)."""
        self._saturated_positive, self._saturated_negative = positive, negative

    def reset(self, output_deg: float = 0.0, *, rate_dps: float = 0.0,
              setpoint_dps: float = 0.0) -> None:
        """Seed the state so that the next output continues from `output_deg`: the integrator holds it as the
        trim, the handover offset the rest, fading.

        Without integral action (ki = 0) the integrator stays at zero, or it
        would hold that output for ever: the handover offset carries it all.
        """
        self._rate_filtered = rate_dps
        self._prev_rate = rate_dps
        if self.notch is not None:
            self.notch.reset(rate_dps)
        self._d_filtered = 0.0
        rest = self.kp * (setpoint_dps - rate_dps) + self.ff * setpoint_dps
        if self._handover_keep is None:  # handover_s 0: all of it stored in the integrator, as before the offset
            self.handover_deg = 0.0
            self.integral_deg = 0.0 if self.ki == 0.0 else clamp_abs(output_deg - rest, self.i_limit_deg)
            return
        self.integral_deg = 0.0 if self.ki == 0.0 else clamp_abs(output_deg, self.i_limit_deg)
        self.handover_deg = output_deg - self.integral_deg - rest

    def update(self, setpoint_dps: float, rate_dps: float, *, integrate: bool = True) -> tuple[float, bool]:
        """(deflection_deg clamped to the output limit, saturated).

        With `integrate` false the integrator holds its value (the cascade
        does this inside the deadband).
        """
        if self.notch is not None:
            rate_dps = self.notch.filter(rate_dps)
        self._rate_filtered += self._rate_alpha * (rate_dps - self._rate_filtered)
        rate_dps = self._rate_filtered
        error = setpoint_dps - rate_dps
        accel = (rate_dps - self._prev_rate) / self.dt_s
        self._prev_rate = rate_dps
        self._d_filtered += self._d_alpha * (accel - self._d_filtered)

        raw = (self.kp * error + self.integral_deg + self.ff * setpoint_dps
               - self.kd * self._d_filtered + self.handover_deg)
        self.handover_deg *= self._handover_keep or 0.0
        lim = self.output_limit_deg
        saturated = raw >= lim or raw <= -lim
        up = raw >= lim or self._saturated_positive
        down = raw <= -lim or self._saturated_negative
        if integrate and not ((up and error > 0.0) or (down and error < 0.0)):
            self.integral_deg = clamp_abs(self.integral_deg + self.ki * error * self.dt_s, self.i_limit_deg)
        return (-lim if raw < -lim else lim if raw > lim else raw), saturated  # clamp_abs, written out: a tick
