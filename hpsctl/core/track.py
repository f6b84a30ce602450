"""The dead-reckoned track: where the vehicle went, from what a board logs. Pure.

With no magnetometer and no speed log, a board gives two things: the gyro,
whose rate about the vertical is the turn rate, and the speed the pilot
says (the scheduling speed input). Heading is the integral of the vehicle-
frame gyro, scaled and bias-corrected as the station does (the mounting and
the calibration), taken about the vertical with the estimated roll:

    psi' = q sin(phi) + r cos(phi)        (pitch small: the hull is trimmed level)

and the position the integral of the speed along that heading. The start is
the origin, its direction heading 0: nothing on board knows north.

Its error grows without bound, and `TrackBound` says how fast (docs/track.md):
a residual gyro bias b, angle random walk N (the gyro's noise density) and a
scale error s make the heading wrong by at most

    e_psi(t) = b t + 3 N sqrt(t) + s * (angle turned so far)

and a speed wrong by a fraction eps, the position by at most

    e(T) = integral of v(t) (min(2, e_psi(t)) + eps) dt

(two points on a circle of radius v dt are at most v dt |d psi| apart, and at
most 2 v dt). At a steady speed and without turning that is
v (b T^2 / 2 + 2 N T^(3/2)) + eps v T.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple

from hpsctl.core.config import TrackConfig
from hpsctl.core.imu import DEG, Vec3

if TYPE_CHECKING:  # the NMEA module is the GPS's: a run without --gps (and the log's rows) need not load it
    from hpsctl.core.gps import GpsFix

__all__ = ["DeadReckoner", "Pose", "Track", "TrackBound", "board_offset_m"]

_GAP_S = 0.2  # a board-time step longer than this (a reboot, lost samples) is timed by the host instead


class Pose(NamedTuple):
    """The simulator's truth in the horizontal plane: the board's position and the hull's heading."""

    x_m: float
    y_m: float
    heading_deg: float


def board_offset_m(x_m: float, y_m: float, heading_rad: float, roll_rad: float,
                   lever_arm_m: Vec3) -> tuple[float, float]:
    """The board's position, for a hull at (x, y): its lever arm turned by the heading, its height above the
    roll axis swinging sideways as the hull rolls."""
    lx, ly, lz = lever_arm_m
    side = ly * math.cos(roll_rad) - lz * math.sin(roll_rad)
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    return x_m + lx * c - side * s, y_m + lx * s + side * c


@dataclass(frozen=True, kw_only=True)
class TrackBound:
    """What the drift bound is made of (docs/track.md)."""

    gyro_bias_rad_s: float
    noise_density_rad_rt_s: float
    scale_error: float
    speed_error: float

    @classmethod
    def for_config(cls, track: TrackConfig, *, calibrated: bool) -> TrackBound:
        """The drift bound's error terms from the config, for a calibrated gyro or not."""
        bias = track.gyro_bias_residual_dps if calibrated else track.uncalibrated_gyro_bias_dps
        return cls(gyro_bias_rad_s=bias * DEG, noise_density_rad_rt_s=track.gyro_noise_density_dps_rt_hz * DEG,
                   scale_error=track.gyro_scale_error, speed_error=track.speed_uncertainty)

    def heading_error_rad(self, elapsed_s: float, turned_rad: float) -> float:
        """The heading error expected after `elapsed_s` with `turned_rad` turned (bias, 3 sigma noise, scale)."""
        return (self.gyro_bias_rad_s * elapsed_s + 3.0 * self.noise_density_rad_rt_s * math.sqrt(elapsed_s)
                + self.scale_error * turned_rad)


@dataclass
class Track:
    """The estimate at each sample, the truth at each tick (simulator logs) and the GPS fixes, if any."""

    calibrated: bool
    t_s: list[float] = field(default_factory=list)
    x_m: list[float] = field(default_factory=list)
    y_m: list[float] = field(default_factory=list)
    heading_deg: list[float] = field(default_factory=list)
    roll_deg: list[float] = field(default_factory=list)
    true_t_s: list[float] = field(default_factory=list)
    true_x_m: list[float] = field(default_factory=list)
    true_y_m: list[float] = field(default_factory=list)
    gps: list[GpsFix] = field(default_factory=list)
    distance_m: float = 0.0
    drift_bound_m: float = 0.0

    @property
    def end_error_m(self) -> float | None:
        """How far the estimate ends from the truth; None without a truth (a real board)."""
        if not self.x_m or not self.true_x_m:
            return None
        return math.hypot(self.x_m[-1] - self.true_x_m[-1], self.y_m[-1] - self.true_y_m[-1])

    def summary(self) -> dict[str, float | int | None]:
        """The track's figures for `--json`: distance, end error (simulator), drift bound, GPS path length."""
        end = self.end_error_m
        out: dict[str, float | int | None] = {"distance_m": round(self.distance_m, 3),
                                              "end_error_m": None if end is None else round(end, 3),
                                              "drift_bound_m": round(self.drift_bound_m, 3)}
        if self.gps:
            from hpsctl.core.gps import path_length_m

            out["gps_fixes"] = len(self.gps)
            out["gps_distance_m"] = round(path_length_m(self.gps), 3)
        return out


class DeadReckoner:
    """Heading from the gyro, position from the speed input, sample by sample, and the bound on both."""

    def __init__(self, bound: TrackBound, lever_arm_m: Vec3, *, calibrated: bool) -> None:
        self.bound = bound
        self.lever_arm_m = lever_arm_m
        self.track = Track(calibrated=calibrated)
        self.x_m = 0.0  # the hull; the track records the board, as the truth does
        self.y_m = 0.0
        self.heading_rad = 0.0
        self._elapsed_s = 0.0
        self._turned_rad = 0.0
        self._last: tuple[int, float] | None = None  # (board t_us, host t_s) of the previous sample

    def update(self, *, t_us: int, host_t_s: float, rate_rad_s: Vec3, roll_rad: float, speed_m_s: float) -> None:
        """One sample: its board time (us, as sent: it wraps), the host tick, the vehicle-frame rate (scaled and
        calibrated), the estimated roll and the speed input then."""
        _, q, r = rate_rad_s
        turn = q * math.sin(roll_rad) + r * math.cos(roll_rad)
        last = self._last
        self._last = (t_us, host_t_s)
        if last is not None:
            dt = ((t_us - last[0]) & 0xFFFFFFFF) * 1e-6
            if dt > _GAP_S:
                dt = max(0.0, host_t_s - last[1])
            heading = self.heading_rad + turn * dt
            mid = 0.5 * (self.heading_rad + heading)
            step = speed_m_s * dt
            self.x_m += step * math.cos(mid)
            self.y_m += step * math.sin(mid)
            self.heading_rad = heading
            self._elapsed_s += dt
            self._turned_rad += abs(turn) * dt
            b = self.bound
            e_psi = b.heading_error_rad(self._elapsed_s, self._turned_rad)
            self.track.distance_m += step
            self.track.drift_bound_m += step * (min(2.0, e_psi) + b.speed_error)
        x, y = board_offset_m(self.x_m, self.y_m, self.heading_rad, roll_rad, self.lever_arm_m)
        tr = self.track
        tr.t_s.append(host_t_s)
        tr.x_m.append(x)
        tr.y_m.append(y)
        tr.heading_deg.append(self.heading_rad / DEG)
        tr.roll_deg.append(roll_rad / DEG)

    def on_truth(self, t_s: float, pose: Pose) -> None:
        """The simulator's true pose at a tick, kept beside the estimate."""
        tr = self.track
        tr.true_t_s.append(t_s)
        tr.true_x_m.append(pose.x_m)
        tr.true_y_m.append(pose.y_m)
