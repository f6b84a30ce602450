"""The fin as a hobby servo moves it: a new target at each 50 Hz pulse, reached at the servo's slew rate.

The board writes the latest command it holds to the servo at each pulse
(firmware/, `Servo.writeMicroseconds`), and the servo turns toward it no
faster than its rate (`fins.servo_rate_dps`). The pulse hold is part of the
loop's delay (half a pulse period on average, as `hpsctl analyze` models it);
the slew is not a delay but a lag that grows with how fast the command moves,
so a fit that takes the servo for a pure delay reads a chirp's fast end as
extra delay. `hpsctl identify` models both (hpsctl.core.identify.fit_fin).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

__all__ = ["SERVO_PERIOD_S", "ServoTrack", "servo_angle", "servo_area", "servo_mean", "servo_track"]

SERVO_PERIOD_S = 0.020  # the servo pulse's period: 50 Hz, the standard for hobby servos


class ServoTrack(NamedTuple):
    """Where the fin starts at each pulse and where that pulse sends it (numpy arrays, radians)."""

    pulse_t_s: Any
    start_rad: Any
    target_rad: Any
    sent_t_s: Any  # when the command each pulse took was sent (-inf before the first)
    rate_rad_s: float
    period_s: float = SERVO_PERIOD_S  # the pulses' period on the clock of the times given (the board's 20 ms)

    def mean_age_s(self) -> float:
        """How old, on average over time, the command the fin holds is: from its sending to each instant of
        its pulse's hold. The delay a linear model of the loop carries for the trip to the fin (slew aside)."""
        import numpy as np

        age = self.pulse_t_s + 0.5 * self.period_s - self.sent_t_s
        return float(np.mean(age[np.isfinite(age)]))


def servo_track(cmd_t_s: Any, cmd_rad: Any, *, pulse_phase_s: float, delay_s: float, rate_rad_s: float,
                span_s: tuple[float, float], period_s: float = SERVO_PERIOD_S) -> ServoTrack:
    """The servo's pulses over `span_s`, at `pulse_phase_s` + k `period_s`; each pulse takes the latest
    command sent at least `delay_s` before it (commands hold from their send time until the next one).

    `period_s`: the pulses' period on the clock of `cmd_t_s`: the board times them by its own crystal, so on
    the host's clock it is SERVO_PERIOD_S times the host's seconds per board second (Motion.host_per_board)."""
    import numpy as np

    first = np.floor((span_s[0] - pulse_phase_s) / period_s) - 1
    last = np.ceil((span_s[1] - pulse_phase_s) / period_s)
    pulses = pulse_phase_s + period_s * np.arange(first, last + 1)
    k = np.searchsorted(cmd_t_s, pulses - delay_s, side="right") - 1
    target = np.where(k >= 0, cmd_rad[np.clip(k, 0, len(cmd_rad) - 1)], 0.0)
    sent = np.where(k >= 0, cmd_t_s[np.clip(k, 0, len(cmd_t_s) - 1)], -np.inf)
    reach = rate_rad_s * period_s
    start = np.empty_like(target)
    start[0] = target[0]
    start[1:] = target[:-1]
    if np.any(np.abs(np.diff(target)) > reach):  # a step the servo cannot finish within one pulse
        x = float(target[0])
        for i in range(1, len(target)):
            start[i] = x = x + max(-reach, min(reach, float(target[i - 1]) - x))
    return ServoTrack(pulses, start, target, sent, rate_rad_s, period_s)


def servo_angle(track: ServoTrack, t_s: Any) -> Any:
    """The fin's angle at times `t_s` (within the track's span)."""
    import numpy as np

    i = np.clip(np.searchsorted(track.pulse_t_s, t_s, side="right") - 1, 0, len(track.pulse_t_s) - 1)
    if math.isinf(track.rate_rad_s):
        return track.target_rad[i]
    start = track.start_rad[i]
    reach = track.rate_rad_s * np.maximum(t_s - track.pulse_t_s[i], 0.0)
    return start + np.clip(track.target_rad[i] - start, -reach, reach)


def servo_area(track: ServoTrack, t_s: Any) -> Any:
    """The integral of the fin's angle from the track's first pulse to each time in `t_s`, in closed form:
    in each pulse's hold the fin ramps at the servo's rate until it reaches its target, then stays."""
    import numpy as np

    pulses, start, target, period = track.pulse_t_s, track.start_rad, track.target_rad, track.period_s
    if math.isfinite(track.rate_rad_s):
        step = target - start
        ramp = np.minimum(np.abs(step) / track.rate_rad_s, period)
        slope = np.sign(step) * track.rate_rad_s
        end = start + slope * ramp
    else:  # at the target from the pulse on
        ramp, slope, end = np.zeros_like(target), np.zeros_like(target), target

    def within(i: Any, u: Any) -> Any:
        r = np.minimum(u, ramp[i])
        return start[i] * r + 0.5 * slope[i] * r * r + end[i] * (u - r)

    whole = within(np.arange(len(pulses)), np.full(len(pulses), period))
    before = np.concatenate([[0.0], np.cumsum(whole)])
    i = np.clip(np.searchsorted(pulses, t_s, side="right") - 1, 0, len(pulses) - 1)
    return before[i] + within(i, np.clip(t_s - pulses[i], 0.0, period))


def servo_mean(track: ServoTrack, t_s: Any, width_s: float) -> Any:
    """The fin's mean angle over [t - width/2, t + width/2] for each t in `t_s`: what a rate sampled every
    `width_s` integrates, where point samples of a stepping fin would alias."""
    return (servo_area(track, t_s + 0.5 * width_s) - servo_area(track, t_s - 0.5 * width_s)) / width_s
