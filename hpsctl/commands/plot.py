"""`replay --plot`: roll, rate and fins over time, with the limits and link events."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hpsctl.core.errors import ANALYSIS_EXTRA, HpsctlError
from hpsctl.runtime.replay import Trace

EVENT_COLOURS = {"lost": "tab:red", "reconnected": "tab:green", "stale": "tab:orange", "bad frame": "tab:purple"}


def pyplot() -> Any:
    """matplotlib.pyplot on the file-only backend, or a clear error if matplotlib is missing."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise HpsctlError(f"matplotlib is not installed (--plot needs it): {ANALYSIS_EXTRA}") from None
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


def plot_trace(trace: Trace, path: Path, deadband_deg: float, fin_limit_deg: float, title: str) -> None:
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
    ax_fin.axhline(fin_limit_deg, color="tab:red", lw=0.8, ls=":", label=f"fin limit +-{fin_limit_deg:g} deg")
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
