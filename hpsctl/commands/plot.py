"""`replay --plot`: roll, rate and fins over time, with the limits and link events; `replay --track`: the path."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from hpsctl.core.errors import ANALYSIS_EXTRA, HpsctlError
from hpsctl.core.gps import GpsFix
from hpsctl.core.track import Track
from hpsctl.runtime.replay import Trace

__all__ = ["plot_trace", "plot_track", "pyplot", "save_figure"]

EVENT_COLOURS = {"lost": "tab:red", "reconnected": "tab:green", "stale": "tab:orange", "bad frame": "tab:purple"}


def pyplot() -> Any:
    """matplotlib.pyplot on the file-only backend, or a clear error if matplotlib is missing."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise HpsctlError(f"matplotlib is not installed (--plot and --track need it): {ANALYSIS_EXTRA}") from None
    return plt


def save_figure(fig: Any, path: Path) -> None:
    """Write `fig` to `path` and free it; an unwritable path is one clear error."""
    import matplotlib.pyplot as plt

    try:
        fig.savefig(path, dpi=110)
    except OSError as e:
        raise HpsctlError(f"cannot write the plot {path}: {e.strerror or e}") from None
    finally:
        plt.close(fig)


def plot_trace(trace: Trace, path: Path, deadband_deg: float, fin_limit_deg: float, title: str, *,
               structural_limit_deg: float | None = None) -> None:
    """`fin_limit_deg`: where the commands stop (fins.command_limit_deg), drawn; the structural limit, where
    it is another, in its label only (at 45 deg it would squash the fins' traces to a fifth of the axis)."""
    plt = pyplot()
    if not trace.t_s:
        raise HpsctlError("nothing to plot: the log has no control ticks")
    fig, (ax_roll, ax_rate, ax_fin) = plt.subplots(3, 1, sharex=True, figsize=(11, 8.5))
    t = trace.t_s
    ax_roll.axhspan(-deadband_deg, deadband_deg, color="0.9", label=f"deadband +-{deadband_deg:g} deg")
    ax_roll.plot(t, trace.roll_deg, lw=1.0, label="roll estimate")
    if any(x == x for x in trace.true_roll_deg):
        ax_roll.plot(t, trace.true_roll_deg, lw=0.8, ls="--", color="k", label="true roll (simulator)")
    ax_roll.set_ylabel("roll (deg)\n+ = starboard down")
    ax_rate.plot(t, trace.rate_dps, lw=0.8, label="roll rate")
    ax_rate.plot(t, trace.rate_setpoint_dps, lw=1.0, label="rate setpoint")
    ax_rate.set_ylabel("deg/s")
    structural = ("" if structural_limit_deg is None or structural_limit_deg == fin_limit_deg
                  else f" (structural +-{structural_limit_deg:g})")
    ax_fin.axhline(fin_limit_deg, color="tab:red", lw=0.8, ls=":",
                   label=f"command limit +-{fin_limit_deg:g} deg{structural}")
    ax_fin.axhline(-fin_limit_deg, color="tab:red", lw=0.8, ls=":")
    ax_fin.plot(t, trace.port_deg, lw=1.0, label="port (replayed)")
    ax_fin.plot(t, trace.starboard_deg, lw=1.0, label="starboard (replayed)")
    if any(x == x for x in trace.logged_port_deg):
        ax_fin.plot(t, trace.logged_port_deg, lw=0.8, ls="--", color="0.4", label="port (logged)")
    ax_fin.set_ylabel("fin (deg)")
    ax_fin.set_xlabel("time (s)")
    shown: set[str] = set()
    for when, text in trace.events:
        key = next((k for k in EVENT_COLOURS if k in text), None)
        if key is None:
            continue
        for ax in (ax_roll, ax_rate, ax_fin):
            ax.axvline(when, color=EVENT_COLOURS[key], lw=0.8, alpha=0.7,
                       label=key if ax is ax_roll and key not in shown else None)
        shown.add(key)
    for ax in (ax_roll, ax_rate, ax_fin):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    ax_roll.set_title(title)
    fig.tight_layout()
    save_figure(fig, path)


def _every(n: int, most: int = 4000) -> int:
    """A stride that keeps at most `most` points: an hour's track is 370 000 samples."""
    return max(1, n // most)


def plot_track(track: Track, path: Path, deadband_deg: float, title: str) -> None:
    """The path in plan view coloured by roll, and over time, with the deadband excursions, the truth (simulator)
    and the GPS fixes (latitude against longitude), and the drift the estimate should be read against."""
    plt = pyplot()
    if len(track.t_s) < 2:
        raise HpsctlError("nothing to track: the log has fewer than two IMU samples the station accepted")
    gps = track.gps
    fig = plt.figure(figsize=(13, 8.5))
    grid = fig.add_gridspec(2, 3 if gps else 2, width_ratios=[1.4, 1, 1] if gps else [1.4, 1])
    ax_plan = fig.add_subplot(grid[:, 0])
    ax_xy = fig.add_subplot(grid[0, 1])
    ax_roll = fig.add_subplot(grid[1, 1], sharex=ax_xy)
    _plan_view(plt, ax_plan, track, deadband_deg)
    _track_over_time(ax_xy, ax_roll, track, deadband_deg)
    if gps:
        _gps_fixes(fig.add_subplot(grid[:, 2]), gps)
    for ax in (ax_plan, ax_xy, ax_roll):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    gyro = "calibrated gyro" if track.calibrated else "uncalibrated gyro: run hpsctl calibrate"
    fig.suptitle(f"{title}: {track.distance_m:.1f} m; no magnetometer, expected drift up to "
                 f"{track.drift_bound_m:.1f} m ({gyro})")
    fig.tight_layout()
    save_figure(fig, path)


def _plan_view(plt: Any, ax: Any, track: Track, deadband_deg: float) -> None:
    """x along the start's direction (up), y to starboard (right), coloured by roll; the drift circle at the end."""
    from matplotlib.collections import LineCollection

    k = _every(len(track.t_s))
    t, x, y, roll = track.t_s[::k], track.x_m[::k], track.y_m[::k], track.roll_deg[::k]
    segments = [((y[i], x[i]), (y[i + 1], x[i + 1])) for i in range(len(t) - 1)]
    limit = max(deadband_deg, max((abs(r) for r in roll if r == r), default=1.0))
    lines = LineCollection(segments, cmap="coolwarm", norm=plt.Normalize(-limit, limit), lw=3.5)
    lines.set_array([0.5 * (roll[i] + roll[i + 1]) for i in range(len(t) - 1)])
    ax.add_collection(lines)
    ax.figure.colorbar(lines, ax=ax, shrink=0.6, label="roll (deg), + = starboard down")
    out = [i for i, r in enumerate(track.roll_deg) if abs(r) > deadband_deg]
    if out:
        ax.plot([track.y_m[i] for i in out], [track.x_m[i] for i in out], ".", color="k", ms=3,
                label=f"|roll| > {deadband_deg:g} deg ({len(out)} samples)")
    ax.plot([y[0]], [x[0]], "o", color="tab:green", label="start")
    bound = track.drift_bound_m
    ax.add_patch(plt.Circle((track.y_m[-1], track.x_m[-1]), bound, fill=False, ls=":", color="tab:red",
                            label=f"expected drift: within {bound:.1f} m"))
    if track.true_x_m:
        kt = _every(len(track.true_t_s))
        ax.plot(track.true_y_m[::kt], track.true_x_m[::kt], "--", color="k", lw=0.7, label="true path (simulator)")
        err = track.end_error_m
        ax.plot([track.true_y_m[-1], track.y_m[-1]], [track.true_x_m[-1], track.x_m[-1]], "-", color="tab:red",
                lw=1.5, label=f"end error {err:.2f} m" if err is not None else None)
    # the path sets the view: a wide drift circle (an uncalibrated gyro) is cut, not the path shrunk to a dot
    xs, ys = x + track.true_x_m, y + track.true_y_m
    half = 0.65 * max(1.0, max(xs) - min(xs), max(ys) - min(ys))
    mid_x, mid_y = 0.5 * (max(xs) + min(xs)), 0.5 * (max(ys) + min(ys))
    ax.set_xlim(mid_y - half, mid_y + half)
    ax.set_ylim(mid_x - half, mid_x + half)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("to starboard of the start line (m)")
    ax.set_ylabel("along the start direction (m)")
    ax.set_title("plan view: gyro heading, speed input")


def _track_over_time(ax_xy: Any, ax_roll: Any, track: Track, deadband_deg: float) -> None:
    """The path's two coordinates, and roll with heading, against time; the deadband excursions shaded."""
    k = _every(len(track.t_s))
    t, x, y, roll = track.t_s[::k], track.x_m[::k], track.y_m[::k], track.roll_deg[::k]
    ax_xy.plot(t, x, label="along (estimate)")
    ax_xy.plot(t, y, label="across (estimate)")
    if track.true_x_m:
        kt = _every(len(track.true_t_s))
        ax_xy.plot(track.true_t_s[::kt], track.true_x_m[::kt], "--", color="k", lw=0.8, label="true (simulator)")
        ax_xy.plot(track.true_t_s[::kt], track.true_y_m[::kt], "--", color="k", lw=0.8)
    ax_xy.set_ylabel("position (m)")
    ax_xy.set_title("path over time")
    ax_roll.axhspan(-deadband_deg, deadband_deg, color="0.9", label=f"deadband +-{deadband_deg:g} deg")
    ax_roll.plot(t, roll, lw=0.8, label="roll estimate")
    ax_head = ax_roll.twinx()
    ax_head.plot(t, track.heading_deg[::k], color="tab:purple", lw=1.0, label="heading")
    ax_head.set_ylabel("heading (deg), + = to starboard", color="tab:purple")
    ax_roll.set_ylabel("roll (deg)")
    ax_roll.set_xlabel("time (s)")
    for ax in (ax_xy, ax_roll):
        for i0, i1 in _spans(track.t_s, track.roll_deg, deadband_deg):
            ax.axvspan(track.t_s[i0], track.t_s[i1], color="tab:red", alpha=0.15, lw=0)


def _gps_fixes(ax: Any, gps: list[GpsFix]) -> None:
    """Latitude against longitude, at the fixes' own aspect."""
    from matplotlib.ticker import MaxNLocator

    ax.plot([f.lon_deg for f in gps], [f.lat_deg for f in gps], ".-", color="tab:blue", ms=4,
            label=f"GPS ({len(gps)} fixes)")
    ax.plot([gps[0].lon_deg], [gps[0].lat_deg], "o", color="tab:green", label="first fix")
    ax.set_xlabel("longitude (deg)")
    ax.set_ylabel("latitude (deg)")
    ax.ticklabel_format(useOffset=False, style="plain")
    ax.xaxis.set_major_locator(MaxNLocator(3))
    ax.yaxis.set_major_locator(MaxNLocator(5))
    ax.set_aspect(1.0 / max(0.01, math.cos(math.radians(gps[0].lat_deg))), adjustable="datalim")
    ax.set_title("GPS: latitude against longitude")
    ax.legend(loc="best", fontsize=8)
    ax.grid(True, alpha=0.3)


def _spans(t: list[float], roll: list[float], deadband_deg: float) -> list[tuple[int, int]]:
    """Index ranges where |roll| is outside the deadband."""
    spans: list[tuple[int, int]] = []
    start = None
    for i, r in enumerate(roll):
        outside = abs(r) > deadband_deg
        if outside and start is None:
            start = i
        elif not outside and start is not None:
            spans.append((start, i))
            start = None
    if start is not None:
        spans.append((start, len(t) - 1))
    return spans
