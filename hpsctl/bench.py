"""`hpsctl bench control`: controllers side by side on the same simulated vehicle and seeds.

Every (scenario, controller) pair runs on the simulated clock with the same
seeds; the figures are averaged over the seeds and scored on the true roll.
Controllers:
- none: fins held neutral (the vehicle's own righting moment only);
- thesis: the thesis's single-loop PID, Kp=4 Ki=1 Kd=1 (deg fin per deg);
- px4-uuv-pd: a PD like PX4's uuv_att_control (UUV_ROLL_P 4.0, UUV_ROLL_D 1.5);
- cascade: the configured cascade;
- suggested: the cascade with `hpsctl analyze --suggest`'s gains for that
  scenario's link (with --suggested): on the degraded link they are
  designed for its delay.
"""

from __future__ import annotations

import statistics
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from .config import Config
from .errors import HpsctlError
from .simulate import simulate

CONTROLLERS = ("none", "thesis", "px4-uuv-pd", "cascade")
METRICS = ("roll_mean_deg", "roll_rms_deg", "roll_max_abs_deg", "return_time_s", "time_outside_deadband_s",
           "fin_effort_deg_s", "fin_travel_deg", "saturated_s")
DEGRADED_LATENCY_MS = 100.0
DEGRADED_LOSS = 0.10


@dataclass(frozen=True)
class BenchScenario:
    name: str
    sim_scenario: str
    duration_s: float
    degraded: bool = False


SCENARIOS = {s.name: s for s in (
    BenchScenario("prop-torque", "prop-torque", 60.0),
    BenchScenario("initial-roll", "initial-roll", 20.0),
    BenchScenario("noise", "calm", 30.0),
    BenchScenario("prop-torque-degraded", "prop-torque", 60.0, True),
    BenchScenario("initial-roll-degraded", "initial-roll", 20.0, True),
    BenchScenario("noise-degraded", "calm", 30.0, True),
)}


def controller_config(base: Config, name: str, suggested: Config | None = None) -> tuple[Config, bool]:
    """(config, open_loop) for a named controller."""
    c = base.control
    if name == "none":
        return base, True
    if name == "thesis":
        return replace(base, control=replace(c, controller="thesis",
                                             thesis=replace(c.thesis, kp=4.0, ki=1.0, kd=1.0))), False
    if name == "px4-uuv-pd":
        return replace(base, control=replace(c, controller="thesis",
                                             thesis=replace(c.thesis, kp=4.0, ki=0.0, kd=1.5))), False
    if name == "cascade":
        return replace(base, control=replace(c, controller="cascade")), False
    if name == "suggested" and suggested is not None:
        return suggested, False
    raise HpsctlError(f"unknown controller {name!r}")


def _degrade(cfg: Config) -> Config:
    return replace(cfg, sim=replace(cfg.sim, link_latency_ms=DEGRADED_LATENCY_MS, link_loss=DEGRADED_LOSS))


def _average(runs: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key in METRICS:
        values = [r[key] for r in runs]
        out[key] = None if any(v is None for v in values) else statistics.fmean(values)
    out["returned"] = sum(r["return_time_s"] is not None for r in runs)
    out["runs"] = len(runs)
    return out


def suggested_for(base: Config, degraded: bool) -> Config:
    from .analysis import suggest, suggested_config

    link = _degrade(base) if degraded else base
    return suggested_config(link, suggest(link))


def run_bench(base: Config, scenarios: list[str], seeds: int = 3, with_suggested: bool = False,
              progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    names = [*CONTROLLERS, *(["suggested"] if with_suggested else [])]
    results: dict[str, dict[str, Any]] = {}
    designs = {d: suggested_for(base, d) for d in (False, True)} if with_suggested else {}
    for sc_name in scenarios:
        sc = SCENARIOS[sc_name]
        results[sc_name] = {}
        for ctrl in names:
            cfg, open_loop = controller_config(base, ctrl, designs.get(sc.degraded))
            if sc.degraded:
                cfg = _degrade(cfg)
            if progress:
                progress(f"{sc_name}: {ctrl}")
            runs = [simulate(cfg, sc.sim_scenario, sc.duration_s, seed=k, open_loop=open_loop)
                    for k in range(seeds)]
            results[sc_name][ctrl] = _average(runs)
    return {"scenarios": results, "seeds": seeds}


def margins(base: Config, suggested: Config | None = None, degraded: bool = False) -> dict[str, Any]:
    """The worst gain and phase margin over each controller's loops, on the nominal or degraded link."""
    from .analysis import analyze

    out: dict[str, Any] = {}
    for ctrl in [c for c in CONTROLLERS if c != "none"] + (["suggested"] if suggested is not None else []):
        cfg, _ = controller_config(base, ctrl, suggested)
        a = analyze(_degrade(cfg) if degraded else cfg)
        loop = a["inner"] if a["inner"] is not None else a["outer"]
        worst_gm = min(x for x in (a["outer"]["gain_margin_db"], loop["gain_margin_db"]) if x is not None)
        worst_pm = min(x for x in (a["outer"]["phase_margin_deg"], loop["phase_margin_deg"]) if x is not None)
        out[ctrl] = {"gain_margin_db": worst_gm, "phase_margin_deg": worst_pm, "stable": a["stable"]}
    return out


def speed_sweep(base: Config, speeds: list[float], seeds: int = 1,
                progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """The cascade with fixed and with speed-scheduled gains across water speeds.

    The propeller's reaction torque grows with v^2 (a propeller at a fixed
    advance ratio), so the prop-torque step is scaled from its value at the
    reference speed.
    """
    ref = base.control.reference_speed_m_s
    out: dict[str, Any] = {}
    for v in speeds:
        row: dict[str, Any] = {}
        for label, scheduled in (("fixed", False), ("scheduled", True)):
            cfg = replace(base, control=replace(base.control, controller="cascade", speed_scheduling=scheduled),
                          sim=replace(base.sim, prop_torque_n_m=base.sim.prop_torque_n_m * (v / ref) ** 2))
            row[label] = {}
            for sc in ("prop-torque", "initial-roll"):
                if progress:
                    progress(f"{v:g} m/s {label}: {sc}")
                runs = [simulate(cfg, sc, SCENARIOS[sc].duration_s, seed=k, speed_m_s=v) for k in range(seeds)]
                row[label][sc] = _average(runs)
        out[f"{v:g}"] = row
    return out


TRADEOFF_CONTROLLERS = ("thesis", "cascade")


def lean_tradeoff(base: Config, allowances: list[float], seeds: int = 3,
                  progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Roll against fin on the propeller-torque step, for each lean allowance.

    Under a steady torque T the fins supply what the hull's righting moment
    (m g GM sin phi) does not, so a mean lean spares fin in proportion and
    roll RMS and fin effort trade against each other; sweeping
    control.lean_allowance_deg traces each controller's side of that trade.
    """
    sc = SCENARIOS["prop-torque"]
    out: dict[str, Any] = {}
    for ctrl in TRADEOFF_CONTROLLERS:
        rows = []
        for a in allowances:
            cfg, _ = controller_config(replace(base, control=replace(base.control, lean_allowance_deg=a)), ctrl)
            if progress:
                progress(f"{ctrl}: lean allowance {a:g} deg")
            runs = [simulate(cfg, sc.sim_scenario, sc.duration_s, seed=k) for k in range(seeds)]
            rows.append({"lean_allowance_deg": a, **_average(runs)})
        out[ctrl] = rows
    return out
