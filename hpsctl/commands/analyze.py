"""`hpsctl analyze` and `hpsctl bench control`: tables, JSON and plots around analysis.py and bench.py."""

from __future__ import annotations

import math
from concurrent.futures import Executor
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from hpsctl.commands.bench import (
    AT_LEAN_FIGURES,
    SCENARIOS,
    baselines,
    bench_controllers,
    fin_effort_line,
    lean_tradeoff,
    robustness,
    run_bench,
    speed_sweep,
)
from hpsctl.commands.plot import pyplot, save_figure
from hpsctl.commands.progress import Steps
from hpsctl.commands.tables import show_table
from hpsctl.core.config import Config
from hpsctl.core.errors import HpsctlError
from hpsctl.core.metrics import scored_band_deg
from hpsctl.sim.analysis import analyze, build_loops, controller_model, python_control, suggest, suggested_config
from hpsctl.sim.scenarios import propeller_torque_n_m

__all__ = [
    "analysis_table",
    "at_lean_table",
    "bench_table",
    "plot_analysis",
    "plot_tradeoff",
    "run_analyze",
    "run_bench_control",
    "speed_table",
    "tradeoff_table",
]


def _f(x: Any, fmt: str = ".2f") -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def analysis_table(a: dict[str, Any]) -> Table:
    pl = a["plant"]
    t = Table(title=f"{a['controller']} at {a['speed_m_s']:g} m/s (gain scale {a['gain_scale']:.3g}, "
                    f"loop delay {a['loop_delay_ms']:.0f} ms)")
    t.add_column("loop")
    t.add_column("gain margin", justify="right")
    t.add_column("phase margin", justify="right")
    t.add_column("crossover", justify="right")
    t.add_column("delay margin", justify="right")
    f = a["fin"]
    t.add_row("at the fin (binding)", f"{_f(f['gain_margin_db'], '.1f')} dB", f"{_f(f['phase_margin_deg'], '.0f')} deg",
              f"{_f(f['crossover_hz'], '.2f')} Hz", f"{_f(f['delay_margin_ms'], '.0f')} ms")
    for name in ("inner", "outer"):
        m = a[name]
        if m is None or a["inner"] is None:
            continue  # a single loop is the loop at the fin
        label = "inner (rate)" if name == "inner" else "outer (roll)"
        t.add_row(label, f"{_f(m['gain_margin_db'], '.1f')} dB", f"{_f(m['phase_margin_deg'], '.0f')} deg",
                  f"{_f(m['crossover_hz'], '.2f')} Hz", "")
    s, pt = a.get("step"), a.get("prop_torque")
    lines = [f"plant: inertia {pl['roll_inertia_total_kg_m2']:.1f} kg m^2 ({pl['roll_inertia_added_kg_m2']:.1f} of it "
             f"the fins' added), period {pl['natural_period_s']:.2f} s, damping ratio {pl['damping_ratio']:.2f} "
             f"({pl['fin_damping_n_m_s']:.0f} of {pl['damping_n_m_s']:.0f} N m s/rad from the fins)"]
    b = a["binding"]
    if b["figure"] is not None:
        what = "gain margin" if b["figure"] == "gain_margin_db" else "phase margin"
        lines.append(f"binding: the {what} at the fin, {b['of_target']:.2f} of its target (6 dB / 45 deg); the "
                     f"loop takes {_f(f['delay_margin_ms'], '.0f')} ms more latency before it goes unstable")
    sr = a["servo_rate_limit"]
    lines.append(f"with the servo's {sr['rate_dps']:g} deg/s rate limit, fins swinging +-{sr['swing_deg']:g} deg: "
                 f"{_f(sr['fin_gain_margin_db'], '.1f')} dB / {_f(sr['fin_phase_margin_deg'], '.0f')} deg / "
                 f"{_f(sr['delay_margin_ms'], '.0f')} ms at the fin (it follows up to "
                 f"+-{_f(sr['largest_swing_followed_at_crossover_deg'], '.0f')} deg at the crossover)")
    lines.append(f"closed-loop bandwidth {_f(a['bandwidth_hz'])} Hz")
    if s:
        lines.append(f"roll step: rise {_f(s['rise_time_s'])} s, overshoot {_f(s['overshoot_pct'], '.1f')} %, "
                     f"2 % settling {_f(s['settling_time_s'])} s")
    if pt:
        lines.append(f"{pt['torque_n_m']:.1f} N m propeller torque step: peak {_f(pt['peak_roll_deg'])} deg, "
                     f"settles in {_f(pt['settling_time_s'])} s (linear: deadband, stall and servo rate left out)")
    if not a["stable"]:
        lines.append("[bold red]the closed loop is unstable[/]")
    t.caption = "\n".join(lines)
    return t


def plot_analysis(config: Config, speed: float | None, path: Path) -> None:
    plt = pyplot()
    ct = python_control()
    import numpy as np

    loops = build_loops(config, speed)
    w = np.logspace(-2, 2.5, 600) * 2 * np.pi
    fig, axes = plt.subplots(2, 2, figsize=(12, 8))
    at_fin = np.asarray(loops.fin_rational(1j * w)).ravel() * np.exp(-1j * w * loops.delay_s)
    curves = [(at_fin, "at the fin (binding)")]
    if loops.inner is not None:
        curves += [(ct.frequency_response(loops.inner, w).complex.ravel(), "inner (rate)"),
                   (ct.frequency_response(loops.outer, w).complex.ravel(), "outer (roll)")]
    for resp, label in curves:
        mag = 20 * np.log10(np.abs(resp))
        phase = np.degrees(np.unwrap(np.angle(resp)))
        axes[0][0].semilogx(w / (2 * np.pi), mag, label=label)
        axes[1][0].semilogx(w / (2 * np.pi), phase, label=label)
    axes[0][0].axhline(0, color="k", lw=0.6)
    axes[1][0].axhline(-180, color="k", lw=0.6)
    axes[0][0].set_ylabel("loop gain (dB)")
    axes[1][0].set_ylabel("phase (deg)")
    axes[1][0].set_xlabel("frequency (Hz)")
    axes[0][0].set_title("Bode: loop gains broken at the fin")
    t = np.linspace(0, 10, 2001)
    step = ct.step_response(loops.closed, T=t)
    axes[0][1].plot(t, np.ravel(step.outputs))
    axes[0][1].set_title("roll setpoint step (1 deg)")
    axes[0][1].set_ylabel("roll (deg)")
    q = propeller_torque_n_m(config.sim)
    torque = ct.step_response(loops.torque * q, T=t)
    axes[1][1].plot(t, np.degrees(np.ravel(torque.outputs)))
    band = scored_band_deg(config.control)
    axes[1][1].axhspan(-band, band, color="0.9")
    axes[1][1].set_title(f"{q:.1f} N m propeller torque step (linear, no deadband)")
    axes[1][1].set_ylabel("roll (deg)")
    axes[1][1].set_xlabel("time (s)")
    for ax in axes.ravel():
        ax.grid(True, alpha=0.3)
    axes[0][0].legend()
    fig.tight_layout()
    save_figure(fig, path)


# Each step's share of analyze's time (CPU seconds on an idle machine, about): python-control's import, the
# analysis (its servo rate-limit table the first time), --suggest's search, a plot with matplotlib's import.
LOAD_WEIGHT, ANALYZE_WEIGHT, SUGGEST_WEIGHT, PLOT_WEIGHT = 3.0, 4.5, 6.0, 2.0


def _load_python_control(steps: Steps) -> None:
    python_control()
    steps.done("python-control loaded", LOAD_WEIGHT)


def run_analyze(config: Config, speed: float | None, plot: Path | None, do_suggest: bool,
                bandwidth_hz: float | None, show: Console | None, err: Console) -> dict[str, Any]:
    controller_model(config.control.controller)  # before any work: a controller without a model is one line
    total = LOAD_WEIGHT + (SUGGEST_WEIGHT if do_suggest else ANALYZE_WEIGHT) + (PLOT_WEIGHT if plot else 0.0)
    with Steps(err, "analyze", total) as steps:
        _load_python_control(steps)
        if do_suggest:
            result = suggest(config, bandwidth_hz)
            steps.done(f"gains suggested (tau_c {result['design']['tau_c_s']:.3f} s)", SUGGEST_WEIGHT)
        else:
            result = analyze(config, speed)
            steps.done("margins and step responses", ANALYZE_WEIGHT)
        if show is not None:  # before the plot: a plot that cannot be drawn costs no results
            show_table(show, analysis_table(result))
            if do_suggest:
                sets = " ".join(f"--set {k}={v:g}" for k, v in result["suggested"].items())
                show.print(f"suggested ({result['design']['method']}, tau_c {result['design']['tau_c_s']:.3f} s):")
                show.print(f"  {sets}", soft_wrap=True)  # one line, to paste whole
        if plot is not None:
            plot_analysis(suggested_config(config, result) if do_suggest else config, None if do_suggest else speed,
                          plot)
            steps.done(f"plot drawn: {plot}", PLOT_WEIGHT)
    if plot is not None:
        err.print(f"wrote {plot}")
        result["plot"] = str(plot)
    return result


def _return(m: dict[str, Any]) -> str:
    """Seed-averaged return time, or how many of the runs came back when some did not."""
    back = m["return_time_s"]
    return _f(back) + " s" if back is not None else f"no ({m['returned']}/{m['runs']})"


def bench_table(result: dict[str, Any], name: str, speed: str, robust: dict[str, Any]) -> Table:
    label = SCENARIOS[name].label
    t = Table(title=f"{name} at {speed} m/s ({result['seeds']} seed(s), true roll; figures about each "
                    "controller's own lean)" + (f"\n{label}" if label else ""))
    for col in ("controller", "lean", "peak", "return", "ISE", "int delta^2", "fin travel", "roll rms",
                "fin effort", "at the fin: GM / PM / delay"):
        t.add_column(col, justify="left" if col == "controller" else "right")
    for ctrl, m in result["scenarios"][name]["speeds"][speed].items():
        g = robust.get(ctrl, {}).get(speed)
        margins = "-" if g is None else (f"{_f(g['fin_gain_margin_db'], '.0f')} dB / "
                                         f"{_f(g['fin_phase_margin_deg'], '.0f')} deg / "
                                         f"{_f(g['delay_margin_ms'], '.0f')} ms")
        ml = m["matched_lean"]
        back = ml["return_time_s"]
        t.add_row(ctrl, f"{_f(ml['lean_deg'])} deg", f"{_f(ml['peak_deg'])} deg",
                  _f(back) + " s" if back is not None else f"no ({ml['returned']}/{m['runs']})",
                  f"{_f(ml['ise_deg2_s'], '.1f')}", f"{_f(ml['fin_sq_deg2_s'], '.0f')}",
                  f"{_f(ml['fin_travel_deg'], '.0f')} deg", f"{_f(m['roll_rms_deg'])} deg",
                  f"{_f(m['fin_effort_deg_s'], '.0f')} deg s", margins)
        for b, a in m.get("at_lean", {}).items():
            al = a["matched_lean"]
            t.add_row(f"{ctrl} at {b}'s lean", f"{_f(al['lean_deg'])} deg (at {_f(al['target_lean_deg'])})",
                      f"{_f(al['peak_deg'])} deg", _return_at(al, a["runs"]), f"{_f(al['ise_deg2_s'], '.1f')}",
                      f"{_f(al['fin_sq_deg2_s'], '.0f')}", f"{_f(al['fin_travel_deg'], '.0f')} deg",
                      f"{_f(a['roll_rms_deg'])} deg", f"{_f(a['fin_effort_deg_s'], '.0f')} deg s", "-")
    return t


def _return_at(ml: dict[str, Any], runs: int) -> str:
    back = ml["return_time_s"]
    return _f(back) + " s" if back is not None else f"no ({ml['returned']}/{runs})"


_FIGURE = {"peak_deg": ("peak", " deg", ".2f"), "return_time_s": ("return", " s", ".2f"),
           "ise_deg2_s": ("ISE", "", ".1f")}


def at_lean_table(result: dict[str, Any]) -> Table:
    """Each scenario's peak, return and ISE: the cascade at each baseline's lean against that baseline."""
    count = result["at_lean"]
    t = Table(title=f"at matched lean: the cascade at each baseline's lean, against it ({count['lost']} of "
                    f"{count['figures']} figures lost)")
    t.add_column("scenario")
    for f in AT_LEAN_FIGURES:
        t.add_column(_FIGURE[f][0], justify="right")
    for name, row in result["scenarios"].items():
        for v, by_ctrl in row["speeds"].items():
            verdict = by_ctrl["cascade"]["at_lean_verdict"]
            cells = []
            for f in AT_LEAN_FIGURES:
                _, unit, fmt = _FIGURE[f]
                vs = "; ".join(f"{_f(a['cascade'], fmt)} vs {b} {_f(a['baseline'], fmt)}{unit}"
                               for b, a in verdict[f]["against"].items())
                cells.append(f"{verdict[f]['verdict']}: {vs}")
            t.add_row(f"{name} at {v} m/s", *cells)
    t.caption = ("the cascade's roll setpoint is the baseline's lean on the same seed, its figures about that lean: "
                 "both hold the same lean, so the same steady fin")
    return t


def speed_table(sweep: dict[str, Any]) -> Table:
    t = Table(title="speed scheduling: one gain set across speeds (cascade, the power that holds each speed)")
    for col in ("speed", "gains", "cruise return", "rms", "saturated", "initial-roll return", "rms",
                "saturated"):
        t.add_column(col, justify="right")
    for v, row in sweep.items():
        for label in ("fixed", "scheduled"):
            p, r = row[label]["cruise"], row[label]["initial-roll"]
            t.add_row(f"{v} m/s", label,
                      _f(p["return_time_s"]) + " s" if p["return_time_s"] is not None else "no",
                      f"{_f(p['roll_rms_deg'])}", f"{_f(p['saturated_s'])} s",
                      _f(r["return_time_s"]) + " s" if r["return_time_s"] is not None else "no",
                      f"{_f(r['roll_rms_deg'])}", f"{_f(r['saturated_s'])} s")
    return t


def tradeoff_table(tradeoff: dict[str, Any]) -> Table:
    t = Table(title="lean against fin: the list's steady heel, control.lean_allowance_deg swept")
    for col in ("controller", "lean allowance", "mean roll", "roll rms", "max |roll|", "return", "fin effort"):
        t.add_column(col, justify="right")
    for ctrl, rows in tradeoff.items():
        for r in rows:
            t.add_row(ctrl, f"{r['lean_allowance_deg']:g} deg", f"{_f(r['roll_mean_deg'])} deg",
                      f"{_f(r['roll_rms_deg'])} deg", f"{_f(r['roll_max_abs_deg'])} deg", _return(r),
                      f"{_f(r['fin_effort_deg_s'], '.0f')} deg s")
    t.caption = ("a steady torque is carried by the fins or by the hull's righting moment: "
                 "less lean costs more fin, whatever the controller")
    return t


def plot_tradeoff(tradeoff: dict[str, Any], path: Path) -> None:
    plt = pyplot()
    fig, (ax_rms, ax_lean) = plt.subplots(1, 2, figsize=(12, 5))
    for k, (ctrl, rows) in enumerate(tradeoff.items()):
        effort = [r["fin_effort_deg_s"] for r in rows]
        rms = [r["roll_rms_deg"] for r in rows]
        line, = ax_rms.plot(effort, rms, marker="o", label=ctrl)
        for r, x, y in zip(rows, effort, rms, strict=True) if len(rows) > 1 else ():
            ax_rms.annotate(f"{r['lean_allowance_deg']:g}", (x, y), textcoords="offset points",
                            xytext=(6, 4) if k % 2 == 0 else (-4, -12), fontsize=8, color=line.get_color())
        ax_lean.plot([r["roll_mean_deg"] for r in rows], effort, marker="o", ls="none", color=line.get_color(),
                     label=ctrl)
    intercept, slope = fin_effort_line(tradeoff)
    leans = [r["roll_mean_deg"] for rows in tradeoff.values() for r in rows]
    span = [min(leans), max(leans)]
    ax_lean.plot(span, [intercept + slope * x for x in span], color="0.6", lw=0.8, zorder=0,
                 label=f"{intercept:.0f} {slope:+.0f} x lean (the cascade's sweep)")
    ax_rms.set_xlabel("fin effort, integral of |delta| (deg s)")
    ax_rms.set_ylabel("roll RMS (deg)")
    ax_rms.set_title("roll against fin (labels: lean allowance, deg)")
    ax_lean.set_xlabel("mean roll (deg)")
    ax_lean.set_ylabel("fin effort (deg s)")
    ax_lean.set_title("the fin a steady torque needs depends on the lean alone")
    for ax in (ax_rms, ax_lean):
        ax.grid(True, alpha=0.3)
        ax.legend()
    fig.suptitle("the list's steady heel, control.lean_allowance_deg swept")
    fig.tight_layout()
    save_figure(fig, path)


def run_bench_control(config: Config, scenarios: list[str] | None, *, seeds: int, with_suggested: bool,
                      speeds: tuple[float, ...], scheduling: bool, err: Console, show: Console | None,
                      tradeoff: list[float] | None = None, plot: Path | None = None,
                      duration_s: float | None = None, executor: Executor | None = None,
                      at_baseline_lean: bool = False) -> dict[str, Any]:
    """The bench and the studies asked for, their runs on `executor` (None: one after another here)."""
    names = _bench_scenarios(scenarios)
    from hpsctl.commands.bench import suggested_for

    nominal = suggested_for(config, False) if with_suggested else None
    degraded = suggested_for(config, True) if with_suggested else None
    any_degraded = any(SCENARIOS[n].degraded for n in names)
    total = _bench_weight(len(names), speeds=len(speeds), seeds=seeds, with_suggested=with_suggested,
                          degraded=any_degraded, scheduling=scheduling, tradeoff=tradeoff,
                          at_baseline_lean=at_baseline_lean)
    with Steps(err, "bench", total) as steps:
        result = run_bench(config, names, speeds=speeds, seeds=seeds, with_suggested=with_suggested,
                           progress=lambda part: steps.done(part, seeds), duration_s=duration_s,
                           executor=executor, at_baseline_lean=at_baseline_lean)
        _load_python_control(steps)
        result["robustness"] = robustness(config, speeds, nominal, executor=executor,
                                          progress=lambda part: steps(f"margins of {part}"))
        if any_degraded:
            result["robustness_degraded"] = robustness(config, speeds, degraded, degraded=True, executor=executor,
                                                       progress=lambda part: steps(f"margins of {part} (degraded)"))
        if scheduling:
            result["scheduling"] = speed_sweep(config, list(speeds), 1, lambda part: steps.done(f"speed sweep {part}"),
                                               duration_s, executor=executor)
        if tradeoff:
            result["tradeoff"] = lean_tradeoff(config, tradeoff, seeds,
                                               lambda part: steps.done(f"lean trade-off {part}", seeds), duration_s,
                                               executor=executor)
    result["controllers"] = [*bench_controllers(), *(["suggested"] if with_suggested else [])]
    if nominal is not None and degraded is not None:
        result["suggested_gains"] = {"nominal": _gains(nominal), "degraded": _gains(degraded)}
    if show is not None:
        _show_bench(show, result, names, scheduling=scheduling, tradeoff=bool(tradeoff))
        if at_baseline_lean:
            show_table(show, at_lean_table(result))
    if tradeoff and plot is not None:  # after the tables: a plot that cannot be written costs no results
        plot_tradeoff(result["tradeoff"], plot)
        result["plot"] = str(plot)
        err.print(f"wrote {plot}")
    return result


def _bench_scenarios(scenarios: list[str] | None) -> list[str]:
    """The scenarios asked for (all but the degraded ones by default), each one the bench knows."""
    names = scenarios or [n for n in SCENARIOS if not SCENARIOS[n].degraded]
    unknown = [s for s in names if s not in SCENARIOS]
    if unknown:
        raise HpsctlError(f"unknown bench scenario {unknown[0]!r}: choose from {', '.join(SCENARIOS)}")
    return names


def _bench_weight(scenarios: int, *, speeds: int, seeds: int, with_suggested: bool, degraded: bool,
                  scheduling: bool, tradeoff: list[float] | None, at_baseline_lean: bool = False) -> float:
    """The bench's progress total: a part's weight is its simulations (seeds of them), a margin's about one
    simulation's CPU."""
    controllers = len(bench_controllers()) + with_suggested + at_baseline_lean * len(baselines())
    margins = (len(bench_controllers()) + with_suggested - 1) * speeds * (1 + degraded)
    return (scenarios * speeds * controllers * seeds + margins + 4 * speeds * scheduling
            + ((len(tradeoff) + 2) * seeds if tradeoff else 0) + LOAD_WEIGHT)


def _gains(c: Config) -> dict[str, float]:
    """The cascade's gains a suggestion sets, by config key."""
    return {"control.inner.kp": c.control.inner.kp, "control.inner.ki": c.control.inner.ki,
            "control.inner.kd": c.control.inner.kd, "control.outer.kp_per_s": c.control.outer.kp_per_s}


def _show_bench(show: Console, result: dict[str, Any], names: list[str], *, scheduling: bool,
                tradeoff: bool) -> None:
    """The bench's tables: one a scenario and speed, then the studies'."""
    for name in names:
        robust = result["robustness_degraded"] if SCENARIOS[name].degraded else result["robustness"]
        for v in result["speeds"]:
            show.print(bench_table(result, name, v, robust))
    if scheduling:
        show.print(speed_table(result["scheduling"]))
    if tradeoff:
        show_table(show, tradeoff_table(result["tradeoff"]))
