"""`hpsctl identify LOG...`: the vehicle's roll model from pool-test logs, as a config `analyze --suggest` takes.

Each log is replayed through the station (hpsctl.runtime.replay) with the
config, calibration and excitation it recorded, which gives the roll and rate
the station estimated and the commands it sent; the fits are
hpsctl.core.identify's. The identified values are mapped back onto the
config's own parameters (the rigid inertia beside the fins' added inertia,
the hull's damping beside the fins'), so the linear model `analyze` builds
from the written config has the identified inertia, damping, stiffness, fin
effectiveness and delay.
"""

from __future__ import annotations

import datetime as dt
import itertools
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from hpsctl.commands.progress import Steps
from hpsctl.commands.replay import recorded_calibration, recorded_excitation
from hpsctl.commands.tables import show_table
from hpsctl.core.coast import fit_coast
from hpsctl.core.config import Config, to_dict, upgrade_recorded
from hpsctl.core.errors import HpsctlError
from hpsctl.core.fin_lift import span_integral, span_strips
from hpsctl.core.identify import (
    Curve,
    Identified,
    Motion,
    QuadraticLaw,
    TestNeeds,
    estimate,
    find_release,
    find_shift,
    fit_decay,
    fit_fin,
    fit_incline,
    lift_lag_at,
    motion_from_rows,
)
from hpsctl.core.identify.incline import ACCEL_CALIBRATED_TAN_REL_SE, ACCEL_UNCALIBRATED_TAN_REL_SE
from hpsctl.core.servo import SERVO_PERIOD_S
from hpsctl.core.station import speed_from_event
from hpsctl.core.surge import surge_mass_kg
from hpsctl.log.reader import open_rows
from hpsctl.log.rows import EventRow
from hpsctl.platform.outputs import check_writable, output, plot_output
from hpsctl.runtime.config_file import load_config
from hpsctl.runtime.replay import replay
from hpsctl.sim.analysis import roll_model
from hpsctl.sim.plant import FinSection, added_inertia_kg_m2, fin_count

__all__ = [
    "apply_values",
    "coast",
    "disagreements",
    "execute",
    "fins_cross_flow_n_m_s2",
    "glide",
    "guess_test",
    "identified_values",
    "identify",
    "log_motion",
    "log_speeds",
    "model_with",
    "plot_result",
    "result_table",
    "still_water_law",
    "write_model",
]

TESTS = ("decay", "incline", "fin", "coast")
# The hull's linear damping at rest, before the decay: the config's value (an assumption: skin friction) known
# to within a factor of a few, one standard deviation LINEAR_DAMPING_PRIOR_FACTOR times it (and at least the
# floor: a config that says 0 is not taken as knowing it is 0). At one times it, the quadratic damping's interval
# held the truth in 16 of the independent simulator's 20 draws (hulls of 1/3x-3x): the prior was tighter than
# what is known, and the quadratic's interval did not carry the linear term's uncertainty (docs/identify.md).
LINEAR_DAMPING_PRIOR_FACTOR = 3.0
LINEAR_DAMPING_SD_FLOOR_N_M_S = 0.3
MAX_LIFT_SLOPE_PER_RAD = 10.0  # fins.lift_slope_per_rad's own bound: thin-aerofoil theory gives 2 pi
NEEDS = {
    "decay": "a decay log (run --open-loop: the hull held at 10-15 deg in still water, then released)",
    "incline": "an inclining log (run --open-loop in still water, a weight moved across halfway through)",
    "fin": "a run at speed with --excite",
    "coast": "a glide with the pilot still (run --open-loop, fins neutral), its speed in the log (a speed log or "
             "the pilot's speed input)",
}


def log_motion(path: Path) -> tuple[Motion, Config, dict[str, Any]]:
    """The station's estimate over a log, replayed with what the log recorded."""
    info, rows = open_rows(path)
    first = next(rows, None)
    if first is None:
        raise HpsctlError(f"log {path} holds no rows")
    if info.format != "hpsctl":
        raise HpsctlError(f"{path} is a serial-monitor capture: identify needs an hpsctl run log (its commands "
                          "and timing)")
    recorded = info.meta.get("config")
    if not isinstance(recorded, dict):
        raise HpsctlError(f"log {path} records no config: identify needs a log written by hpsctl run")
    upgrade_recorded(recorded)
    config = load_config(data=recorded, data_source=f"{path}'s recorded config")
    calibration = recorded_calibration(info.meta)
    result = replay(itertools.chain([first], rows), config, calibration=calibration,
                    open_loop=bool(info.meta.get("open_loop")), keyed=info.meta.get("link_key_sha256") is not None,
                    keep_rows=True, excitation=recorded_excitation(info.meta),
                    free_roll=False)  # identify fits the rows itself; the summary's fit would be thrown away
    try:
        motion = motion_from_rows(result.rows, 1.0 / config.loop.rate_hz,
                                  config.fins.command_limit_deg - abs(config.fins.pitch_trim_deg), config=config,
                                  calibration=calibration)
    except TestNeeds as e:
        raise HpsctlError(f"{path}: {e}") from None
    return motion, config, info.meta


def guess_test(meta: dict[str, Any], motion: Motion) -> str:
    if meta.get("excitation"):
        return "fin"
    for test, find in (("decay", find_release), ("incline", find_shift)):
        try:
            find(motion)
        except TestNeeds:
            continue
        return test
    raise HpsctlError("no release, weight shift or excitation found in this log; pass --test (decay, incline, "
                      "fin or coast) to be told what the test needs")


# What the next step needs from the vehicle and that a log records: a --config that says otherwise is named.
RECORDED_KEYS = (("vehicle", "mass_kg"), ("fins", "servo_rate_dps"), ("fins", "chord_m"), ("fins", "span_m"),
                 ("fins", "root_radius_m"), ("mounting", "board_to_vehicle_rpy_deg"), ("mounting", "lever_arm_m"))


def disagreements(model: Config, log_config: Config, where: Path) -> list[str]:
    out = []
    for section, key in RECORDED_KEYS:
        ours, logged = getattr(getattr(model, section), key), getattr(getattr(log_config, section), key)
        if ours != logged:
            out.append(f"{section}.{key} is {ours} in {where} and {logged} in the log's recorded config: the fit "
                       f"takes {where}'s")
    return out


def identify(logs: list[Path], *, test: str | None, config_path: Path | None, weight_kg: float | None,
             shift_m: float | None, find_gm: bool, err: Console) -> tuple[Identified, Config]:
    """The fit, and the model it starts from: --config's, else the first log's recorded config (the vehicle as
    the run knew it: its mass, fins, servo, mounting)."""
    if not logs:
        raise HpsctlError("give at least one log")
    if test == "coast":
        return coast(logs, config_path)
    motions, metas = [], []
    log_config: Config | None = None
    for path in logs:
        m, cfg, meta = log_motion(path)
        motions.append(m)
        metas.append(meta)
        log_config = log_config or cfg
    assert log_config is not None
    model = load_config(config_path) if config_path is not None else log_config
    if test is None:
        kinds = {guess_test(meta, m) for meta, m in zip(metas, motions, strict=True)}
        if len(kinds) > 1:
            raise HpsctlError(f"these logs are of different tests ({', '.join(sorted(kinds))}): give --test and "
                              "the logs of that test")
        test = kinds.pop()
        err.print(f"[dim]--test {test} (guessed from the log{'s' if len(logs) > 1 else ''})[/]")
    if test != "fin" and any(meta.get("excitation") for meta in metas):
        raise HpsctlError(f"--test {test} needs {NEEDS[test]}; this log has an excitation (run --excite): it is "
                          "a fin test (--test fin)")
    try:
        result = _fit(test, motions, model, log_config, weight_kg=weight_kg, shift_m=shift_m, find_gm=find_gm,
                      calibrated=all(recorded_calibration(meta) is not None for meta in metas))
    except TestNeeds as e:
        raise HpsctlError(f"--test {test}: {e}") from None
    if config_path is not None:
        result = replace(result, warnings=(*disagreements(model, log_config, config_path), *result.warnings))
    return result, model


def log_speeds(path: Path) -> tuple[list[tuple[float, float]], Config]:
    """The speed inputs a run log recorded, as (t_s, m/s) from the speed it started on, and its config."""
    info, rows = open_rows(path)
    first = next(rows, None)  # the header is read with the first row
    if first is None:
        raise HpsctlError(f"log {path} holds no rows")
    recorded = info.meta.get("config") if info.format == "hpsctl" else None
    if not isinstance(recorded, dict):
        raise HpsctlError(f"log {path} records no config: identify needs a log written by hpsctl run")
    upgrade_recorded(recorded)
    config = load_config(data=recorded, data_source=f"{path}'s recorded config")
    speeds = [(0.0, config.vehicle.speed_m_s)]
    for row in itertools.chain([first], rows):
        if isinstance(row, EventRow):
            v = speed_from_event(row.text)
            if v is not None:
                speeds.append((row.t_s, v))
    return speeds, config


def glide(speeds: list[tuple[float, float]]) -> tuple[list[float], list[float]]:
    """The glide in a speed record: from its fastest on, while the speed falls.

    A speed log that reports each step of its resolution changes its reading where the speed crosses the
    half-way between two readings: at each change the speed was the mean of the two (the readings themselves
    lag by half a step). It starts at the change out of the fastest reading: a glide from just above the pace
    the record began at (0.62, 0.63, 0.62, ...) has two equal half-ways at its top, and the first is the climb's."""
    t = [b[0] for b in speeds[1:]]
    v = [0.5 * (a[1] + b[1]) for a, b in itertools.pairwise(speeds)]
    if not v:
        return [], []
    start = min(max(range(len(speeds)), key=lambda i: speeds[i][1]), len(v) - 1)
    end = start + 1
    while end < len(v) and v[end] < v[end - 1]:
        end += 1
    return t[start:end], v[start:end]


def coast(logs: list[Path], config_path: Path | None) -> tuple[Identified, Config]:
    """C_D A from one glide (core.coast), given the surge mass of --config's vehicle (else the log's)."""
    if len(logs) != 1:
        raise HpsctlError("--test coast takes one log (one glide)")
    speeds, log_config = log_speeds(logs[0])
    model = load_config(config_path) if config_path is not None else log_config
    t, v = glide(speeds)
    mass = surge_mass_kg(model.vehicle)
    try:
        fit = fit_coast(t, v, surge_mass_kg=mass, water_density_kg_m3=model.vehicle.water_density_kg_m3)
    except ValueError as e:
        raise HpsctlError(f"--test coast needs {NEEDS['coast']}: {e}") from None
    if fit.drag_area_m2 <= 0.0:
        raise HpsctlError(f"--test coast needs {NEEDS['coast']}: the speed in {logs[0]} does not fall as a glide's")
    modelled = [1.0 / (1.0 / fit.speed0_m_s + fit.deceleration_per_m * x) for x in t]
    resid = (math.fsum((a - b) ** 2 for a, b in zip(v, modelled, strict=True)) / len(v)) ** 0.5
    notes = (f"given the surge mass {mass:.0f} kg (vehicle, pilot, floodwater and added mass: core.surge): a glide "
             "fixes drag over mass, so C_D A scales with it",)
    estimates = {"drag_area_m2": estimate(fit.drag_area_m2, fit.drag_area_se_m2, "m^2", fit.samples - 2),
                 "speed0_m_s": estimate(fit.speed0_m_s, 0.0, "m/s")}
    result = Identified("coast", estimates, resid, "m/s", fit.samples, (Curve("speed", t, v, modelled, "m/s"),), notes)
    return result, model


def _fit(test: str, motions: list[Motion], model: Config, log_config: Config, *, weight_kg: float | None,
         shift_m: float | None, find_gm: bool, calibrated: bool) -> Identified:
    v, known = model.vehicle, model.identified
    if test == "incline":
        if weight_kg is None or shift_m is None:
            raise HpsctlError("--test incline needs --weight-kg (the weight moved) and --shift-m (how far, "
                              "positive to starboard)")
        if len(motions) != 1:
            raise HpsctlError("--test incline takes one log (the weight moved once in it)")
        return fit_incline(motions[0], weight_kg=weight_kg, shift_m=shift_m, mass_kg=v.mass_kg,
                           accel_tan_rel_se=ACCEL_CALIBRATED_TAN_REL_SE if calibrated else
                           ACCEL_UNCALIBRATED_TAN_REL_SE)
    if test == "decay":
        law = still_water_law(model)
        if find_gm:
            return fit_decay(motions, mass_kg=v.mass_kg, linear_damping_n_m_s=v.roll_damping_n_m_s,
                             inertia_kg_m2=roll_model(model).inertia_kg_m2, quadratic_law=law)
        # the hull's linear damping at rest is fitted, the config's (assumed) known to a factor of a few: held
        # at it, a hull with twice that read the quadratic damping 5-30 % high (docs/identify.md)
        return fit_decay(motions, mass_kg=v.mass_kg, linear_damping_n_m_s=v.roll_damping_n_m_s,
                         linear_damping_sd_n_m_s=max(LINEAR_DAMPING_PRIOR_FACTOR * v.roll_damping_n_m_s,
                                                     LINEAR_DAMPING_SD_FLOOR_N_M_S),
                         metacentric_height_m=v.metacentric_height_m, gm_rel_se=known.metacentric_height_rel_se,
                         quadratic_law=law)
    if len(motions) != 1:
        raise HpsctlError("--test fin takes one log (one excitation at one speed)")
    speed = log_config.vehicle.speed_m_s
    # the fins' cross flow acts at speed as in still water (a fin's normal force has a cross-flow term,
    # C_Dc sin(alpha)|sin(alpha)|, which at alpha = p r / v is the same moment): the decay's whole quadratic damping
    quadratic = known.quadratic_damping_n_m_s2 or v.roll_damping_quadratic_n_m_s2 + fins_cross_flow_n_m_s2(model)
    return fit_fin(motions[0], inertia_kg_m2=roll_model(model, speed).inertia_kg_m2, speed_m_s=speed,
                   servo_rate_dps=model.fins.servo_rate_dps, inertia_rel_se=known.roll_inertia_rel_se,
                   quadratic_damping_n_m_s2=quadratic, lift_lag=lift_lag_at(model.fins, speed))


# the amplitudes (rad) the still-water law is tabulated on: 0.1 to 60 deg, closer where KC^(-1/3) bends
STILL_WATER_AMPLITUDES_RAD = tuple(math.radians(0.1) * (600.0 ** (k / 79)) for k in range(80))


def still_water_law(model: Config) -> QuadraticLaw | None:
    """The still-water quadratic damping's dependence on the swing's amplitude, as hpsctl's plant has it: the
    hull's own, plus each fin strip's broadside drag at its Keulegan-Carpenter number (FinSection.oscillating_drag,
    C_D = kc_drag_scale KC^(-1/3), at most kc_drag_max, at least cross_flow_drag), r^3 over the span. None with the
    law off (fins.kc_drag_scale 0): a constant B2."""
    v, f = model.vehicle, model.fins
    if f.kc_drag_scale <= 0.0:
        return None
    section = FinSection(f)
    half_rho_c = 0.5 * v.water_density_kg_m3 * f.chord_m
    strips = span_strips(f)
    b2 = tuple(v.roll_damping_quadratic_n_m_s2 + fin_count(f) * sum(
        half_rho_c * s.width_m * s.radius_m ** 3 * (section.cd0 + section.oscillating_drag(s.radius_m, a, 1.0, 0.0))
        for s in strips) for a in STILL_WATER_AMPLITUDES_RAD)
    return QuadraticLaw(STILL_WATER_AMPLITUDES_RAD, b2)


def fins_cross_flow_n_m_s2(model: Config) -> float:
    """The fins' share of the still-water quadratic damping: their broadside drag at their moment arm."""
    v, f = model.vehicle, model.fins
    return (fin_count(f) * 0.5 * v.water_density_kg_m3 * f.chord_m * span_integral(f, 3)
            * (f.zero_lift_drag + f.cross_flow_drag))


STILL_WATER_SCALE_WARN = (0.5, 2.0)  # the decay's level of the still-water law this far off the config's: said


def _still_water_values(scale: float, model: Config, out: dict[str, dict[str, float]], warnings: list[str]) -> None:
    """The decay fitted the level of the config's still-water law (still_water_law): the law scaled by it, the
    hull's quadratic damping and the fins' Keulegan-Carpenter drag alike. Under way the fins' excess drag fades (the
    wake is left behind), so what the fin test takes as the quadratic damping at speed is the hull's and the fins'
    steady cross flow."""
    v, f = model.vehicle, model.fins
    hull = scale * v.roll_damping_quadratic_n_m_s2
    out["vehicle"]["roll_damping_quadratic_n_m_s2"] = hull
    out.setdefault("fins", {}).update(kc_drag_scale=scale * f.kc_drag_scale, kc_drag_max=scale * f.kc_drag_max)
    out.setdefault("identified", {})["quadratic_damping_n_m_s2"] = hull + fins_cross_flow_n_m_s2(model)
    lo, hi = STILL_WATER_SCALE_WARN
    if not lo <= scale <= hi:
        warnings.append(f"the still-water damping is {scale:.2f} times what the config's law gives "
                        f"(fins.kc_drag_scale {f.kc_drag_scale:g}, the fins' size, "
                        f"vehicle.roll_damping_quadratic_n_m_s2 {v.roll_damping_quadratic_n_m_s2:g}): check the "
                        "fins' size in --config; the law is written scaled by it")


def identified_values(result: Identified, model: Config) -> tuple[dict[str, dict[str, float]], list[str]]:
    """The config keys the result sets, as the simulator's model reads them, and what had to be said about them.

    A value the config cannot hold (a total inertia below the fins' added part, a lift slope past any fin's)
    is refused: the model would be another vehicle's. A part that comes out below zero only because the
    config's assumed share for the fins is too large is written as 0, with a warning."""
    e = {k: x.value for k, x in result.estimates.items()}
    v, f = model.vehicle, model.fins
    out: dict[str, dict[str, float]] = {}
    warnings: list[str] = []
    if "metacentric_height_m" in e:
        out.setdefault("vehicle", {})["metacentric_height_m"] = e["metacentric_height_m"]
        out.setdefault("identified", {})["metacentric_height_rel_se"] = _rel_se(result, "metacentric_height_m")
    if result.test == "decay":
        veh = out.setdefault("vehicle", {})
        if "metacentric_height_m" not in e:
            added = added_inertia_kg_m2(v, f)
            rigid = e["roll_inertia_kg_m2"] - added
            if rigid < 0.001:
                raise HpsctlError(f"the decay's total roll inertia {e['roll_inertia_kg_m2']:.3g} kg m^2 is below the "
                                  f"fins' added inertia {added:.3g} (from [fins] chord, span and root radius): check "
                                  "vehicle.metacentric_height_m and the fins' size in --config; nothing written")
            veh["roll_inertia_kg_m2"] = rigid
            out.setdefault("identified", {})["roll_inertia_rel_se"] = _rel_se(result, "roll_inertia_kg_m2")
        fins_quad = fins_cross_flow_n_m_s2(model)
        if "still_water_drag_scale" in e:
            _still_water_values(e["still_water_drag_scale"], model, out, warnings)
            return out, warnings
        out.setdefault("identified", {})["quadratic_damping_n_m_s2"] = e["quadratic_damping_n_m_s2"]
        hull_quad = e["quadratic_damping_n_m_s2"] - fins_quad
        if hull_quad < 0:
            warnings.append(f"the decay's quadratic damping {e['quadratic_damping_n_m_s2']:.3g} N m s^2/rad^2 is below "
                            f"the fins' cross-flow part {fins_quad:.3g} (fins.cross_flow_drag, assumed): the hull's "
                            "is written as 0")
        veh["roll_damping_quadratic_n_m_s2"] = max(0.0, hull_quad)
    if result.test == "fin":
        _fin_values(result, model, out, warnings)
    if result.test == "coast":  # the config holds C_D on the frontal area: the area is taken as known
        out["vehicle"] = {"drag_coefficient": e["drag_area_m2"] / v.frontal_area_m2}
    return out, warnings


def _fin_values(result: Identified, model: Config, out: dict[str, dict[str, float]], warnings: list[str]) -> None:
    e = {k: x.value for k, x in result.estimates.items()}
    v, f = model.vehicle, model.fins
    speed = e["speed_m_s"]
    q_s_r = 0.5 * v.water_density_kg_m3 * speed * speed * f.chord_m * span_integral(f, 1)
    slope = e["fin_effectiveness_n_m_per_rad"] / (2.0 * q_s_r)
    if slope > MAX_LIFT_SLOPE_PER_RAD:
        raise HpsctlError(f"the fin effectiveness {e['fin_effectiveness_n_m_per_rad']:.3g} N m/rad means a lift slope "
                          f"of {slope:.3g} /rad at {speed:g} m/s, past any fin's (2 pi): check vehicle.speed_m_s and "
                          "the fins' chord, span and root radius; nothing written")
    fin_damping = (fin_count(f) * 0.5 * v.water_density_kg_m3 * speed * f.chord_m * span_integral(f, 2)
                   * (slope + f.zero_lift_drag))
    out["fins"] = {"lift_slope_per_rad": slope}
    hull = e["roll_damping_n_m_s"] - fin_damping
    if hull < 0:
        warnings.append(f"the damping at speed {e['roll_damping_n_m_s']:.3g} N m s/rad is below the fins' own "
                        f"{fin_damping:.3g} (their lift and drag at {speed:g} m/s): the hull's is written as 0")
    out.setdefault("vehicle", {})["roll_damping_n_m_s"] = max(0.0, hull)
    overhead = 1.0 / model.loop.rate_hz + SERVO_PERIOD_S / 2
    latency = (e["loop_delay_s"] - overhead) / 2
    if result.estimates["loop_delay_s"].ci95[1] < overhead:
        warnings.append(f"the loop delay {e['loop_delay_s'] * 1e3:.1f} ms is below a loop period and half a servo "
                        f"pulse ({overhead * 1e3:.1f} ms): sim.link_latency_ms is written as 0")
    out["sim"] = {"link_latency_ms": round(max(0.0, latency) * 1e3, 2)}


def _rel_se(result: Identified, name: str) -> float:
    est = result.estimates[name]
    return abs(est.se / est.value) if est.value else 0.0


def apply_values(model: Config, values: dict[str, dict[str, float]]) -> Config:
    data = to_dict(model)
    for section, keys in values.items():
        data[section].update(keys)
    return load_config(data=data, data_source="the identified model")


def write_model(path: Path, *, result: Identified, model: Config, values: dict[str, dict[str, float]],
                logs: list[Path], base: Path | None) -> None:
    """The whole model: the --config's (else the log's recorded config) with the identified values set, each
    marked, so that the next step's --config carries what this one knew (mass, fins, servo, mounting, the
    intervals so far)."""
    import tomli_w

    check_writable(path, "--out")
    data = to_dict(apply_values(model, values))
    today = dt.date.today().isoformat()
    names = ", ".join(p.name for p in logs)
    lines = [f"# identified from {names} on {today} by hpsctl identify --test {result.test}"
             + (f" (over {base})" if base else " (over the log's recorded config)"),
             "# estimates, with their 95 % intervals:"]
    for name, est in result.estimates.items():
        lines.append(f"#   {name} = {est.value:.5g} {est.unit} [{est.ci95[0]:.5g}, {est.ci95[1]:.5g}]")
    for section, keys in values.items():
        for key, value in keys.items():
            lines.append(f"#   {section}.{key} = {value:.6g}: identified from {names} on {today}")
    lines.append("# then: hpsctl analyze --suggest --config THIS_FILE")
    try:
        path.write_text("\n".join(lines) + "\n" + tomli_w.dumps(data), encoding="utf-8")
    except OSError as e:
        raise HpsctlError(f"cannot write {path}: {e.strerror or e}; pass a writable path to --out") from None


def result_table(result: Identified) -> Table:
    t = Table(title=f"hpsctl identify --test {result.test}")
    for col in ("estimate", "value", "95 % interval", "unit"):
        t.add_column(col, justify="left" if col == "estimate" else "right")
    for name, e in result.estimates.items():
        t.add_row(name, f"{e.value:.4g}", f"{e.ci95[0]:.4g} .. {e.ci95[1]:.4g}", e.unit)
    t.caption = "\n".join([f"fit residual {result.residual_rms:.3g} {result.residual_unit} rms over "
                           f"{result.samples} samples", *result.notes])
    return t


def plot_result(result: Identified, path: Path) -> None:
    from hpsctl.commands.plot import pyplot, save_figure

    plt = pyplot()
    fig, axes = plt.subplots(len(result.curves), 1, figsize=(11, 3.2 * len(result.curves)), squeeze=False)
    for ax, c in zip(axes[:, 0], result.curves, strict=True):
        ax.plot(c.t_s, c.data, lw=0.8, label="data (the station's estimate)")
        ax.plot(c.t_s, c.model, lw=1.2, label="model")
        ax.set_ylabel(f"{c.label} ({c.unit})")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right")
    axes[-1, 0].set_xlabel("time (s)")
    fig.suptitle(f"identify --test {result.test}: model against data")
    fig.tight_layout()
    save_figure(fig, path)


# Shares of identify's time, for the progress bar's time left: reading the logs and the fit, a plot.
FIT_WEIGHT, PLOT_WEIGHT = 3.0, 2.0


def execute(logs: list[Path], *, test: str | None, config_path: Path | None, out: Path | None, plot: Path | None,
            weight_kg: float | None, shift_m: float | None, find_gm: bool, err: Console,
            show: Console | None, force: bool = False) -> dict[str, Any]:
    if plot is not None:
        plot_target = plot_output(plot, force=force)
        plot = plot_target.path
    if out is not None:
        out_target = output(out, "--out", force=force)
        out = out_target.path
    with Steps(err, "identify", FIT_WEIGHT + (PLOT_WEIGHT if plot is not None else 0.0)) as steps:
        result, model = identify(logs, test=test, config_path=config_path, weight_kg=weight_kg, shift_m=shift_m,
                                 find_gm=find_gm, err=err)
        values, warnings = identified_values(result, model)
        apply_values(model, values)  # the written model must load: a value out of a config range fails here
        # said once the fit is known good: a refused fit is its error line alone
        steps.done(f"{len(logs)} log{'s' if len(logs) > 1 else ''} read, the model fitted", FIT_WEIGHT)
        result = replace(result, warnings=(*result.warnings, *warnings))
        for w in result.warnings:
            err.print(f"[yellow]warning:[/] {w}", soft_wrap=True)
        summary = result.as_dict()
        summary["config"] = values
        if out is not None:
            write_model(out, result=result, model=model, values=values, logs=logs, base=config_path)
            summary["out"] = str(out)
            if out_target.note:
                err.print(out_target.note)
            err.print(f"wrote {out}: next, hpsctl analyze --suggest --config {out}")
        if plot is not None:
            plot_result(result, plot)
            summary["plot"] = str(plot)
            if plot_target.note:
                err.print(plot_target.note)
            steps.done(f"wrote {plot}", PLOT_WEIGHT, echo=False)
            err.print(f"wrote {plot}")
    if show is not None:
        show_table(show, result_table(result))
    return summary


def model_with(model: Config, result: Identified) -> Config:
    """`model` with what `result` identified: what --out writes, as a Config."""
    return apply_values(model, identified_values(result, model)[0])

