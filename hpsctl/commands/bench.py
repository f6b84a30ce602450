"""`hpsctl bench control`: controllers side by side on the same simulated vehicle, speeds and seeds.

Every (scenario, speed, controller) runs on the simulated clock with the
same seeds; the figures are averaged over the seeds and scored on the true
roll. Controllers, the baselines as published:
- none: fins held neutral (the vehicle's own righting moment and fin damping);
- thesis: the thesis's PID, Kp 4 Ki 1 Kd 1 on the error past a +-2 deg dead
  zone, its output held to +-45 deg (control/thesis.py);
- px4-uuv-pd: PX4's uuv_att_control roll PD, UUV_ROLL_P 4.0 and UUV_ROLL_D 1.5
  on radians with +-1 = 45 deg (control/px4.py);
- cascade: the configured cascade (by default `analyze --suggest`'s design);
- suggested: with --suggest, `analyze --suggest`'s gains for this config
  and, on the degraded link, for its delay.
Every controller's command stops at the fins' usable lift (fins.command_limit_deg).

Under a steady torque the fins carry what the hull's righting moment does
not, so fin effort is set by the mean lean and comparing "roll RMS at no
more fin" compares leans. The headline figures are therefore taken about
each controller's own steady lean (`matched_lean`): its peak deviation after
the event, the time until it stays within 1 deg of that lean, the
transient ISE, the integral of delta^2 (drag grows with lift^2) and the fin
travel (servo wear); `lean_deg` says what the lean was.

Taken about its own lean, a controller that ends leaning toward the torque
(PX4's PD has no integrator) is credited about 2 x lean x the integral of
roll in its ISE, for the lean it keeps. `at_baseline_lean` takes the
comparison literally: the cascade runs again at each baseline's lean (its
roll setpoint the baseline's lean on the same seed; its integrator holds
any lean it is asked to) and is scored about that lean, so both spend the
same steady fin. The baselines stay as published: they have no setpoint
the pilot would set, and PX4's PD could reach another lean only through a
trim of the torque it does not know.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass, replace
from typing import Any

from hpsctl.core.config import Config
from hpsctl.core.control.registry import controller_entry, controllers
from hpsctl.runtime.simulate import simulate_run
from hpsctl.runtime.study import Call, Part, run_calls, run_parts

__all__ = [
    "SCENARIOS",
    "BenchScenario",
    "at_lean_verdict",
    "at_speed",
    "baselines",
    "bench_controllers",
    "bench_scenario",
    "controller_config",
    "fin_effort_line",
    "lean_tradeoff",
    "margins_at",
    "matched_lean",
    "robustness",
    "run_bench",
    "run_one",
    "speed_sweep",
    "suggested_for",
]


def bench_controllers() -> tuple[str, ...]:
    """Open loop ("none"), the published baselines, then the others: from core.control.registry, when asked."""
    entries = controllers()
    return ("none", *baselines(), *(e.name for e in entries if not e.baseline))


def baselines() -> tuple[str, ...]:
    """The published baselines (the thesis's PID, PX4's PD): what the cascade is judged against."""
    return tuple(e.name for e in controllers() if e.baseline)


METRICS = ("roll_mean_deg", "roll_rms_deg", "roll_max_abs_deg", "return_time_s", "time_outside_deadband_s",
           "fin_effort_deg_s", "fin_travel_deg", "saturated_s", "structural_limit_s")
MATCHED = ("lean_deg", "peak_deg", "return_time_s", "ise_deg2_s", "fin_sq_deg2_s", "fin_travel_deg")
SPEEDS = (0.3, 0.5, 1.0, 2.0)
DEGRADED_LATENCY_MS = 100.0
DEGRADED_LOSS = 0.10
STEADY_FRACTION = 0.25  # the lean is the mean roll over the run's last quarter
RETURN_BAND_DEG = 1.0  # back: within this of its own lean (the sensor noise and divers' moments stay inside)


@dataclass(frozen=True)
class BenchScenario:
    name: str
    sim_scenario: str
    duration_s: float
    degraded: bool = False
    reengage_ramp_dps: float | None = None  # the release without the bumpless ramp; None: control.reengage_ramp_dps
    label: str = ""


NO_RAMP_DPS = 1000.0  # control.reengage_ramp_dps's most: a 15 deg release is met within two ticks

SCENARIOS = {s.name: s for s in (
    BenchScenario("push-off", "push-off", 40.0, label="from rest, 50 W: 8 N m before the fins have speed"),
    BenchScenario("cruise", "cruise", 40.0, label="the pilot starts on the ~6 W that holds the speed: ~1 N m"),
    BenchScenario("sprint", "sprint", 40.0, label="a cruise, then 50 W: 8 N m, and the hull speeds up to ~1 m/s"),
    BenchScenario("turn", "course", 60.0, label="a 180 deg turn from 20 s to 45 s: the turn's roll moment"),
    BenchScenario("initial-roll", "initial-roll", 20.0,
                  label="released at 15 deg, engaged through the 30 deg/s bumpless ramp (as after a failsafe)"),
    BenchScenario("initial-roll-no-ramp", "initial-roll", 20.0, reengage_ramp_dps=NO_RAMP_DPS,
                  label="released at 15 deg, engaged without the ramp: the controller's own response"),
    BenchScenario("noise", "calm", 30.0, label="cruising: the divers' moments, the ripple, sensor noise"),
    BenchScenario("list", "list", 30.0, label="a steady 6.8 N m heel at a steady speed"),
    BenchScenario("sprint-degraded", "sprint", 40.0, True),
    BenchScenario("initial-roll-degraded", "initial-roll", 20.0, True),
    BenchScenario("noise-degraded", "calm", 30.0, True),
)}


def controller_config(base: Config, name: str, suggested: Config | None = None) -> tuple[Config, bool]:
    """(config, open_loop) for a named controller; the baselines with their published gains."""
    c = base.control
    if name == "none":
        return base, True
    if name == "suggested" and suggested is not None:
        return suggested, False
    entry = controller_entry(name)
    if entry.published is not None:
        return entry.published(base), False
    return replace(base, control=replace(c, controller=name)), False


def _degrade(cfg: Config) -> Config:
    return replace(cfg, sim=replace(cfg.sim, link_latency_ms=DEGRADED_LATENCY_MS, link_loss=DEGRADED_LOSS))


def at_speed(cfg: Config, speed_m_s: float) -> Config:
    return replace(cfg, vehicle=replace(cfg.vehicle, speed_m_s=speed_m_s))


class _Trace:
    """The rows a simulated run would log, kept as the columns the figures need."""

    def __init__(self) -> None:
        self.t: list[float] = []
        self.roll: list[float] = []
        self.delta: list[float] = []

    def write(self, row: tuple[Any, ...]) -> None:
        if row[1] == "cmd" and row[17] is not None:
            self.t.append(row[0])
            self.roll.append(row[17])  # the true roll
            self.delta.append(row[13] or 0.0)


def matched_lean(trace: _Trace, event_at_s: float, period_s: float, *, torque_step: bool,
                 about_deg: float | None = None) -> dict[str, float | None]:
    """Figures about the run's own steady lean (or about `about_deg`, another run's), from the event on.

    peak_deg: after a torque step, the largest roll the step caused (from
    level, where the hull was); after a release, the overshoot, the largest
    deviation from the lean once the roll has first reached it.
    return_time_s: until the roll stays within RETURN_BAND_DEG of its lean.
    ise_deg2_s: the integral of (roll - lean)^2 from the event.
    lean_deg is the run's own lean either way.
    """
    n = len(trace.t)
    if n == 0:
        return dict.fromkeys(MATCHED)
    steady = trace.roll[int(n * (1 - STEADY_FRACTION)):]
    own = statistics.fmean(steady) if steady else 0.0
    lean = own if about_deg is None else about_deg
    peak = ise = fin_sq = travel = 0.0
    last_outside: float | None = None
    inside_at_end = True
    prev: float | None = None
    side = 0.0  # the sign of the deviation at the event (0: not yet seen)
    crossed = False  # the roll has reached its lean: from then on a deviation is an overshoot
    for t, roll, delta in zip(trace.t, trace.roll, trace.delta, strict=True):
        if prev is not None:
            travel += abs(delta - prev)
        prev = delta
        fin_sq += delta * delta * period_s
        if t < event_at_s:
            continue
        dev = roll - lean
        ise += dev * dev * period_s
        if side == 0.0:
            side = 1.0 if dev >= 0.0 else -1.0
        crossed = crossed or dev * side <= 0.0
        if torque_step:
            peak = max(peak, abs(roll))
        elif crossed:
            peak = max(peak, abs(dev))
        inside_at_end = abs(dev) <= RETURN_BAND_DEG
        if not inside_at_end:
            last_outside = t
    back = None if not inside_at_end else 0.0 if last_outside is None else last_outside + period_s - event_at_s
    return {"lean_deg": own, "peak_deg": peak, "return_time_s": back, "ise_deg2_s": ise,
            "fin_sq_deg2_s": fin_sq, "fin_travel_deg": travel}


def _mean(values: list[Any]) -> float | None:
    return None if any(v is None for v in values) else statistics.fmean(values)


def _average(runs: list[dict[str, Any]], lean_runs: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {key: _mean([r.get(key) for r in runs]) for key in METRICS}
    out["returned"] = sum(r["return_time_s"] is not None for r in runs)
    out["runs"] = len(runs)
    out["matched_lean"] = {key: _mean([r[key] for r in lean_runs]) for key in MATCHED}
    out["matched_lean"]["returned"] = sum(r["return_time_s"] is not None for r in lean_runs)
    return out


def run_one(cfg: Config, scenario: BenchScenario, seed: int, open_loop: bool,
            at_lean_deg: float | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """(run summary, matched-lean figures) for one seed; with `at_lean_deg`, the controller's roll setpoint is that
    lean and the figures are taken about it."""
    if scenario.reengage_ramp_dps is not None:
        cfg = replace(cfg, control=replace(cfg.control, reengage_ramp_dps=scenario.reengage_ramp_dps))
    if at_lean_deg is not None:
        cfg = replace(cfg, control=replace(cfg.control, roll_setpoint_deg=at_lean_deg))
    trace = _Trace()
    run = simulate_run(cfg, scenario.sim_scenario, scenario.duration_s, seed, open_loop, score_truth=True, log=trace)
    summary = dict(run.summary)
    limit = cfg.fins.limit_deg - 1e-6  # the structural limit: a fin past the stall, pinned
    summary["structural_limit_s"] = sum(run.station.period_s for d in trace.delta if abs(d) >= limit)
    sc = run.board.scenario
    return summary, matched_lean(trace, sc.disturbance_at_s, run.station.period_s,
                                 torque_step=sc.torque_step, about_deg=at_lean_deg)


def _seeds(cfg: Config, scenario: BenchScenario, seeds: int, open_loop: bool) -> list[Call]:
    return [Call(run_one, (cfg, scenario, k, open_loop), cost=scenario.duration_s) for k in range(seeds)]


def _averaged(pairs: list[tuple[dict[str, Any], dict[str, Any]]]) -> dict[str, Any]:
    return _average([p[0] for p in pairs], [p[1] for p in pairs])


def suggested_for(base: Config, degraded: bool) -> Config:
    from hpsctl.sim.analysis import suggest, suggested_config

    link = _degrade(base) if degraded else base
    return suggested_config(link, suggest(link))


def bench_scenario(name: str, duration_s: float | None = None) -> BenchScenario:
    """A bench scenario, for `duration_s` instead of its own length if given (a quick look, or a test)."""
    sc = SCENARIOS[name]
    return sc if duration_s is None else replace(sc, duration_s=duration_s)


def run_bench(base: Config, scenarios: list[str], *, speeds: tuple[float, ...] = SPEEDS, seeds: int = 3,
              with_suggested: bool = False, progress: Callable[[str], None] | None = None,
              duration_s: float | None = None, executor: Executor | None = None,
              at_baseline_lean: bool = False) -> dict[str, Any]:
    """Every (scenario, speed, controller)'s seeds as independent runs on `executor` (None: in this process);
    `progress` names each (scenario, speed, controller) as its last seed finishes.

    `at_baseline_lean`: then the cascade at each baseline's lean, seed by seed (the cascade's `at_lean` and
    `at_lean_verdict`; the whole bench's count in `at_lean`)."""
    names = [*bench_controllers(), *(["suggested"] if with_suggested else [])]
    designs = {d: suggested_for(base, d) for d in (False, True)} if with_suggested else {}
    keys, parts = [], []
    for sc_name in scenarios:
        sc = bench_scenario(sc_name, duration_s)
        for v in speeds:
            for ctrl in names:
                cfg, open_loop = controller_config(base, ctrl, designs.get(sc.degraded))
                cfg = at_speed(_degrade(cfg) if sc.degraded else cfg, v)
                keys.append((sc_name, f"{v:g}", ctrl))
                parts.append(Part(f"{sc_name} at {v:g} m/s: {ctrl}", _seeds(cfg, sc, seeds, open_loop)))
    results: dict[str, Any] = {name: {"speeds": {f"{v:g}": {} for v in speeds}} for name in scenarios}
    leans: dict[tuple[str, str, str], list[float | None]] = {}
    for (sc_name, v_key, ctrl), pairs in zip(keys, run_parts(executor, parts, progress), strict=True):
        results[sc_name]["speeds"][v_key][ctrl] = _averaged(pairs)
        leans[sc_name, v_key, ctrl] = [p[1]["lean_deg"] for p in pairs]
    out = {"scenarios": results, "seeds": seeds, "speeds": [f"{v:g}" for v in speeds]}
    if at_baseline_lean:
        out["at_lean"] = _cascade_at_baseline_leans(base, results, leans, duration_s=duration_s, executor=executor,
                                                    progress=progress)
    return out


def _cascade_at_baseline_leans(base: Config, results: dict[str, Any], leans: dict[tuple[str, str, str], list[Any]],
                               *, duration_s: float | None, executor: Executor | None,
                               progress: Callable[[str], None] | None) -> dict[str, Any]:
    """The cascade again on each seed, its roll setpoint the baseline's lean on that seed, scored about it; into
    `results` (each cascade row's `at_lean` and `at_lean_verdict`), and the bench's count of figures lost."""
    cascade, _ = controller_config(base, "cascade")
    keys, parts = [], []
    for sc_name, row in results.items():
        sc = bench_scenario(sc_name, duration_s)
        for v_key in row["speeds"]:
            cfg = at_speed(_degrade(cascade) if sc.degraded else cascade, float(v_key))
            for b in baselines():
                targets = leans[sc_name, v_key, b]
                calls = [Call(run_one, (cfg, sc, k, False, lean), cost=sc.duration_s)
                         for k, lean in enumerate(targets) if lean is not None]
                keys.append((sc_name, v_key, b, targets))
                parts.append(Part(f"{sc_name} at {v_key} m/s: cascade at {b}'s lean", calls))
    for (sc_name, v_key, b, targets), pairs in zip(keys, run_parts(executor, parts, progress), strict=True):
        m = results[sc_name]["speeds"][v_key]["cascade"]
        at = m.setdefault("at_lean", {})[b] = _averaged(pairs)
        at["matched_lean"]["target_lean_deg"] = _mean(targets)
    lost: list[str] = []
    for sc_name, row in results.items():
        for v_key, by_ctrl in row["speeds"].items():
            verdict = by_ctrl["cascade"]["at_lean_verdict"] = at_lean_verdict(by_ctrl)
            lost += [f"{sc_name} at {v_key} m/s: {f}" for f, v in verdict.items() if v["verdict"] == "lost"]
    figures = sum(len(row["speeds"]) for row in results.values()) * len(AT_LEAN_FIGURES)
    return {"figures": figures, "lost": len(lost), "lost_figures": lost}


AT_LEAN_FIGURES = ("peak_deg", "return_time_s", "ise_deg2_s")


def _worse(cascade: float | None, baseline: float | None) -> str:
    """won / tie / lost, a figure that never came (no return) the worst."""
    c = math.inf if cascade is None else cascade
    b = math.inf if baseline is None else baseline
    return "tie" if c == b or abs(c - b) <= 1e-9 else "won" if c < b else "lost"


def at_lean_verdict(by_ctrl: dict[str, Any]) -> dict[str, Any]:
    """Per figure (peak, return, ISE), the cascade at each baseline's lean against that baseline: lost where it
    loses to either, won where it beats both, a tie otherwise."""
    at = by_ctrl["cascade"]["at_lean"]
    out: dict[str, Any] = {}
    for f in AT_LEAN_FIGURES:
        against = {b: {"cascade": at[b]["matched_lean"][f], "baseline": by_ctrl[b]["matched_lean"][f],
                       "verdict": _worse(at[b]["matched_lean"][f], by_ctrl[b]["matched_lean"][f])} for b in at}
        verdicts = {a["verdict"] for a in against.values()}
        overall = "lost" if "lost" in verdicts else "won" if verdicts == {"won"} else "tie"
        out[f] = {"verdict": overall, "against": against}
    return out


def margins_at(cfg: Config, speed_m_s: float) -> dict[str, Any]:
    """One controller's margins at the fin and its delay margin, at one speed."""
    from hpsctl.sim.analysis import analyze

    a = analyze(cfg, speed_m_s)
    fin = a["fin"]
    return {"fin_gain_margin_db": fin["gain_margin_db"], "fin_phase_margin_deg": fin["phase_margin_deg"],
            "delay_margin_ms": fin["delay_margin_ms"], "stable": a["stable"]}


def robustness(base: Config, speeds: tuple[float, ...] = SPEEDS, suggested: Config | None = None,
               degraded: bool = False, executor: Executor | None = None,
               progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Each controller's margins at the fin (the plant input) and its delay margin, per speed."""
    keys, calls = [], []
    for ctrl in [c for c in bench_controllers() if c != "none"] + (["suggested"] if suggested is not None else []):
        cfg, _ = controller_config(base, ctrl, suggested)
        cfg = _degrade(cfg) if degraded else cfg
        for v in speeds:
            keys.append((ctrl, f"{v:g}"))
            calls.append(Call(margins_at, (cfg, v)))
    out: dict[str, Any] = {ctrl: {} for ctrl, _ in keys}
    label = [f"{ctrl} at {v_key} m/s" for ctrl, v_key in keys]
    for (ctrl, v_key), margins in zip(keys, run_calls(executor, calls, progress, label.__getitem__), strict=True):
        out[ctrl][v_key] = margins
    return out


SWEEP_SCENARIOS = ("cruise", "initial-roll")


def speed_sweep(base: Config, speeds: list[float], seeds: int = 1, progress: Callable[[str], None] | None = None,
                duration_s: float | None = None, executor: Executor | None = None) -> dict[str, Any]:
    """The cascade with fixed and with speed-scheduled gains across water speeds.

    At each speed the pilot pedals the power that holds it, so the propeller's torque P / omega grows with
    v^3 (1 N m at 0.5 m/s, 64 N m at 2 m/s on a direct drive), as the fins' authority grows with v^2 and
    their damping with v.
    """
    keys, parts = [], []
    for v in speeds:
        for label, scheduled in (("fixed", False), ("scheduled", True)):
            cfg = at_speed(replace(base, control=replace(base.control, controller="cascade",
                                                          speed_scheduling=scheduled)), v)
            for sc in SWEEP_SCENARIOS:
                keys.append((f"{v:g}", label, sc))
                parts.append(Part(f"{v:g} m/s {label}: {sc}", _seeds(cfg, bench_scenario(sc, duration_s), seeds,
                                                                       False)))
    out: dict[str, Any] = {f"{v:g}": {"fixed": {}, "scheduled": {}} for v in speeds}
    for (v_key, label, sc), pairs in zip(keys, run_parts(executor, parts, progress), strict=True):
        out[v_key][label][sc] = _averaged(pairs)
    return out


TRADEOFF_SCENARIO = "list"  # a steady torque at a steady speed (the sprint's torque is met at a rising speed)


def lean_tradeoff(base: Config, allowances: list[float], seeds: int = 3, progress: Callable[[str], None] | None = None,
                  duration_s: float | None = None, executor: Executor | None = None) -> dict[str, Any]:
    """Roll against fin under the list's steady torque: the cascade for each lean allowance, the baselines once.

    Under a steady torque T the fins supply what the hull's righting moment
    (m g GM sin phi) does not, so a mean lean spares fin in proportion: each
    controller's point lies on the same line of fin effort against mean
    lean, whatever its design.
    """
    sc = bench_scenario(TRADEOFF_SCENARIO, duration_s)
    keys, parts = [], []
    for ctrl in ("cascade", "thesis", "px4-uuv-pd"):
        for a in allowances if ctrl == "cascade" else [base.control.lean_allowance_deg]:
            cfg, _ = controller_config(replace(base, control=replace(base.control, lean_allowance_deg=a)), ctrl)
            keys.append((ctrl, a))
            parts.append(Part(f"{ctrl}: lean allowance {a:g} deg", _seeds(cfg, sc, seeds, False)))
    out: dict[str, Any] = {ctrl: [] for ctrl, _ in keys}
    for (ctrl, a), pairs in zip(keys, run_parts(executor, parts, progress), strict=True):
        out[ctrl].append({"lean_allowance_deg": a, **_averaged(pairs)})
    return out


def fin_effort_line(tradeoff: dict[str, Any]) -> tuple[float, float]:
    """(intercept, slope) of fin effort against mean roll through the cascade's sweep (least squares)."""
    rows = tradeoff["cascade"]
    xs = [r["roll_mean_deg"] for r in rows]
    ys = [r["fin_effort_deg_s"] for r in rows]
    if len(rows) < 2 or max(xs) - min(xs) < 1e-9:
        return (ys[0] if ys else math.nan), 0.0
    fit = statistics.linear_regression(xs, ys)
    return fit.intercept, fit.slope
