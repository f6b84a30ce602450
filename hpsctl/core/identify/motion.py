"""A log's rows as the roll motion the fits read: the station's estimate on a uniform grid with the board's time
placed on the host's clock, and the signal operations every fit shares (smoothing, derivatives, held commands)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, NamedTuple

from hpsctl.core.errors import HpsctlError
from hpsctl.core.identify.results import TestNeeds

if TYPE_CHECKING:
    from hpsctl.core.config import Config
    from hpsctl.core.imu import Calibration, Scaler

__all__ = [
    "Motion",
    "clip_warnings",
    "derivative",
    "hold",
    "motion_from_rows",
    "smooth",
    "window_mean",
]

CLIPPED_RUN = 3  # samples in a row at a gyro axis's extreme count: clipped
SMOOTH_S = 0.1  # the smoothing window before phi'' is taken: ~5 Hz, above the fin excitation's band



class Motion(NamedTuple):
    """The station's roll estimate on a uniform grid (board time placed on the host's clock), with the
    commands the station sent, and what placing the samples found."""

    t_s: Any  # numpy arrays from here on
    roll_rad: Any
    rate_rad_s: Any
    cmd_t_s: Any
    delta_rad: Any
    excite_rad: Any  # nan where the run had no excitation
    saturated: Any  # bool per command
    sample_age_s: float  # mean time from a sample to the tick that used it
    period_s: float  # the control loop's
    gyro_clipped: int = 0  # samples at a gyro axis's extreme count (clipped)
    clipped_rate_dps: float = math.nan  # the largest roll rate the station saw at those
    host_per_board: float = 1.0  # the host's seconds per board second (the board's crystal against the host's)
    # The sensors themselves, scaled and calibrated as the station takes them (None where the rows were read without
    # the config): the gyro's roll rate before the station's bias estimate is taken off (its offset is the board's
    # own, constant, where the estimate moves), and the accelerometer's roll with the lever arm's accelerations taken
    # out (from the gyro's rate and its derivative on both sides of each sample: no filter's lag)
    gyro_rate_rad_s: Any = None
    accel_roll_rad: Any = None


def motion_from_rows(rows: Sequence[Any], period_s: float, limit_deg: float = math.inf, *,
                     config: Config | None = None, calibration: Calibration | None = None) -> Motion:
    """Rows as the loop writes them (hpsctl.log.rows.LogRow: what run logs and replay --out writes) -> Motion.

    `limit_deg`: the coupled deflection's limit; a command there is saturated, as a saturated state is.
    `config` (the station's) and `calibration` (the run's): the gyro and accelerometer counts are scaled as the
    station scaled them (the HELLO's ranges, the mounting, the calibration where it is the board's) into the
    Motion's gyro_rate_rad_s and accel_roll_rad."""
    import numpy as np

    host, board, roll, rate, gyro, accel = [], [], [], [], [], []
    scaler = None
    ct, delta, excite, sat = [], [], [], []
    for r in rows:
        if r.kind == "imu" and r.roll_deg is not None:
            host.append(r.host_time_s)
            board.append(r.board_time_us)
            roll.append(r.roll_deg)
            rate.append(r.roll_rate_dps)
            gyro.append((r.gx_raw or 0, r.gy_raw or 0, r.gz_raw or 0))
            accel.append((r.ax_raw or 0, r.ay_raw or 0, r.az_raw or 0))
        elif r.kind == "hello" and config is not None:
            scaler = _scaler(r.detail, config, calibration) or scaler
        elif r.kind == "cmd":
            ct.append(r.host_time_s)
            delta.append(0.5 * (r.port_deg - r.starboard_deg))
            excite.append(math.nan if r.excite_deg is None else float(r.excite_deg))
            sat.append(r.state == "saturated" or abs(delta[-1]) >= limit_deg - 1e-6)
    if len(host) < 50:
        raise TestNeeds(f"the log has {len(host)} roll estimates: too short for any test")
    board_us = np.asarray(board, dtype=np.int64)
    steps = np.diff(board_us)
    steps[steps < -(1 << 31)] += 1 << 32  # micros() wrapped
    if np.any(steps < -1_000_000) or np.any(steps > 5_000_000):
        raise TestNeeds("the board restarted or stopped streaming during the log: each test needs one "
                        "unbroken board session")
    board_s = np.concatenate([[0.0], np.cumsum(steps)]) * 1e-6
    host_s = np.asarray(host, dtype=float)
    placed, host_per_board = _on_host_clock(board_s, host_s)
    order = np.argsort(placed, kind="stable")
    rate_d = np.asarray(rate)
    clipped = _clipped(np.asarray(gyro, dtype=np.int64))
    clipped_dps = float(np.max(np.abs(rate_d[clipped]))) if np.any(clipped) else math.nan
    age = float(np.mean(host_s - placed))
    placed, roll_d, rate_d = placed[order], np.asarray(roll)[order], rate_d[order]
    keep = np.concatenate([[True], np.diff(placed) > 0])
    placed, roll_d, rate_d = placed[keep], roll_d[keep], rate_d[keep]
    dt = float(placed[-1] - placed[0]) / (len(placed) - 1)  # the samples' own spacing: the grid falls on them
    grid = np.arange(placed[0], placed[-1], dt)
    sensed = (None, None) if scaler is None or config is None else _sensed(
        grid, placed, np.asarray(gyro)[order][keep], np.asarray(accel)[order][keep], scaler,
        config.mounting.lever_arm_m)
    return Motion(grid, np.radians(np.interp(grid, placed, roll_d)), np.radians(np.interp(grid, placed, rate_d)),
                  np.asarray(ct, dtype=float), np.radians(np.asarray(delta, dtype=float)),
                  np.radians(np.asarray(excite, dtype=float)), np.asarray(sat, dtype=bool), age, period_s,
                  int(np.sum(clipped)), clipped_dps, host_per_board, *sensed)


def _scaler(hello_hex: str | None, config: Config, calibration: Calibration | None) -> Scaler | None:
    """The counts' scaling a logged HELLO gave the station: its sensor's ranges, the config's mounting, and the
    calibration where it was made on this board (the station refuses another board's)."""
    from hpsctl.core import protocol as p
    from hpsctl.core.imu import Scaler, SensorSettings, rotation_rpy_deg

    try:
        hello = p.decode(bytes.fromhex(hello_hex or ""))
        if not isinstance(hello, p.Hello):
            return None
        settings = SensorSettings.from_codes(hello.whoami, hello.accel_fs_code, hello.gyro_fs_code, hello.odr_code)
    except (ValueError, HpsctlError):  # a damaged row (FrameError is a ValueError): the station's rate and roll then
        return None
    mine = calibration is not None and calibration.board_uid in (None, hello.board_uid)
    return Scaler(settings, rotation_rpy_deg(*config.mounting.board_to_vehicle_rpy_deg), calibration if mine else None)


def _sensed(grid: Any, placed: Any, gyro_counts: Any, accel_counts: Any, scaler: Scaler,
            arm: tuple[float, float, float]) -> tuple[Any, Any]:
    """The gyro's roll rate and the accelerometer's roll at the lever arm's foot, on the grid."""
    import numpy as np

    dt = float(grid[1] - grid[0])
    w = np.array([np.interp(grid, placed, axis) for axis in np.array([scaler.gyro(*c) for c in gyro_counts]).T])
    f = np.array([np.interp(grid, placed, axis) for axis in np.array([scaler.accel(*c) for c in accel_counts]).T])
    wdot = np.array([derivative(axis, dt) for axis in w])
    r = np.asarray(arm, dtype=float)[:, None]
    at_axis = f - np.cross(wdot, r, axis=0) - np.cross(w, np.cross(w, r, axis=0), axis=0)
    return w[0], np.arctan2(-at_axis[1], -at_axis[2])


def _on_host_clock(board_s: Any, host_s: Any) -> tuple[Any, float]:
    """Board times placed on the host's clock, and the host's seconds per board second: the host receives each
    sample some time after the board took it, never before, so the least lag over a stretch is the clocks'
    offset there; a board's crystal runs a little fast or slow (its ODR with it), which a line through those
    least lags takes out."""
    import numpy as np

    lag = host_s - board_s
    chunks = np.array_split(np.arange(len(lag)), max(1, min(20, len(lag) // 500)))
    if len(chunks) < 4:
        return board_s + float(np.min(lag)), 1.0
    at = [int(c[np.argmin(lag[c])]) for c in chunks]
    slope, offset = np.polyfit(board_s[at], lag[at], 1)
    line = offset + slope * board_s
    return board_s + line + float(np.min(lag - line)), 1.0 + float(slope)


def _clipped(gyro_counts: Any) -> Any:
    """Samples where a gyro axis sat at its extreme count for three samples or more in a row: a rate beyond
    the range the gyro was set to (a real extreme is touched once, noise moves it a count or more)."""
    import numpy as np

    out = np.zeros(len(gyro_counts), dtype=bool)
    for axis in gyro_counts.T:
        middle = int(np.median(axis))
        for extreme in (int(axis.max()), int(axis.min())):
            at = axis == extreme
            if extreme == middle or at.sum() < CLIPPED_RUN:
                continue
            run = np.convolve(at.astype(int), np.ones(CLIPPED_RUN, dtype=int), mode="valid") == CLIPPED_RUN
            if np.any(run):
                out |= at
    return out


def smooth(x: Any, dt: float) -> Any:
    """A Savitzky-Golay smoothing over SMOOTH_S (quadratic): the noise above the tests' band taken off before
    phi'' is."""
    from scipy.signal import savgol_filter

    window = max(5, round(SMOOTH_S / dt) | 1)
    return savgol_filter(x, window, 2) if len(x) > window else x


def derivative(x: Any, dt: float) -> Any:
    """d/dt of the smoothed signal: the same smoothing on both sides of the equation keeps it exact.
    (savgol's own derivative fits a line where its smoothing fits a parabola: 9 % apart at 3 Hz.)"""
    import numpy as np

    return np.gradient(smooth(x, dt), dt)


def window_mean(x: Any) -> Any:
    """The mean over [t - dt, t + dt] of a smooth signal sampled every dt (Simpson's rule)."""
    import numpy as np

    out = np.convolve(x, np.array([1.0, 4.0, 1.0]) / 6.0, mode="same")
    out[0], out[-1] = x[0], x[-1]
    return out


def hold(t_cmd: Any, values: Any, t: Any) -> Any:
    """The commands as the fins held them: each from its tick until the next."""
    import numpy as np

    k = np.clip(np.searchsorted(t_cmd, t, side="right") - 1, 0, len(values) - 1)
    return values[k]



def clip_warnings(m: Motion) -> tuple[str, ...]:
    """The warning that the gyro clipped during the test, if it did."""
    if not m.gyro_clipped:
        return ()
    return (f"the gyro clipped: {m.gyro_clipped} samples at its extreme count (the roll rate flat at "
            f"{m.clipped_rate_dps:.1f} deg/s); raise sim.sensor.gyro_fs_dps or the board's range, or move less",)
