"""`hpsctl analyze`: the roll loops linearised, with python-control.

The plant is the simulator's, linearised about level at one speed
(sim/plant.py's `linear_model`):

    I phi'' + c phi' + K phi = W(s) (b delta - c_L phi') + M,   K = m g GM

where I includes the fins' added inertia and c their roll damping, which
grows with v, b = rho v^2 c dCL/dalpha times r over the span (strip
theory), and W(s) the circulatory lift's lag (Wagner's function in R. T.
Jones's two terms, core/fin_lift.py): it lags the fins' control moment and
the lift part of their damping, c_L, as the simulator's lag states do
(stall, the fins' cross-flow drag, the hull's quadratic
damping and the servo's rate limit drop out near level). Everything
between a sample and the fin acting is lumped into one delay,
`loop_delay_s`: a loop period (the sample's age plus the command's hold),
half a servo refresh (the servos take a new pulse every 20 ms) and the
link's latency both ways. Deadbands are left out: this is the loop once it
acts.

Margins are given three ways. The binding ones are at the fin, the plant
input: the loop broken where the command enters the vehicle, every
controller path closed through it (L_fin = C(s) G(s) e^-sT), a single-input
loop whatever the controller's structure; the delay margin is the extra
latency that loop takes before it goes unstable (the smallest phase margin
over each gain crossover, divided by its frequency, with the exact delay).
For the cascade, its inner loop (rate) and outer loop (roll, inner closed)
are also given: each alone overstates the robustness, since the other
loop's phase loss is hidden inside it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from hpsctl.core.config import Config, VehicleConfig
from hpsctl.core.control.schedule import gain_scales
from hpsctl.core.errors import ANALYSIS_EXTRA, HpsctlError
from hpsctl.core.fin_lift import lift_damping_arm_m, wagner_lags
from hpsctl.core.metrics import scored_band_deg
from hpsctl.core.servo import SERVO_PERIOD_S
from hpsctl.core.surge import cruise_power_w, drag_area_m2, surge_mass_kg, surge_time_constant_s
from hpsctl.sim.plant import LinearRollModel, linear_model
from hpsctl.sim.scenarios import propeller_torque_n_m

__all__ = [
    "Loops",
    "analyze",
    "binding_margin",
    "build_loops",
    "controller_model",
    "fin_margins",
    "lift_lag_inverse_tf",
    "lift_lag_tf",
    "linear_free_roll",
    "loop_delay_s",
    "plant_summary",
    "python_control",
    "rate_limit_describing_function",
    "roll_model",
    "servo_rate_effect",
    "suggest",
    "suggested_config",
    "suggested_gains",
    "surge_summary",
]

PADE_ORDER = 4
GAIN_MARGIN_TARGET_DB = 6.0
PHASE_MARGIN_TARGET_DEG = 45.0


def python_control() -> Any:
    """The python-control module, or one line saying how to install it: run does not need it."""
    try:
        import control
    except ImportError:
        raise HpsctlError(f"python-control is not installed (analyze and suggested gains need it): "
                          f"{ANALYSIS_EXTRA}") from None
    return control


def loop_delay_s(config: Config) -> float:
    return 1.0 / config.loop.rate_hz + SERVO_PERIOD_S / 2 + 2 * config.sim.link_latency_ms * 1e-3


def roll_model(config: Config, speed_m_s: float | None = None) -> LinearRollModel:
    return linear_model(config.vehicle, config.fins, speed_m_s)


def _margins(ct: Any, loop: Any) -> dict[str, float | None]:
    gm, pm, wcg, wcp = ct.margin(loop)

    def finite(x: float) -> bool:
        return x is not None and math.isfinite(x) and x > 0

    return {
        "gain_margin_db": 20 * math.log10(gm) if finite(gm) else None,
        "phase_margin_deg": float(pm) if pm is not None and math.isfinite(pm) else None,
        "crossover_hz": float(wcp) / (2 * math.pi) if finite(wcp) else None,
        "phase_crossover_hz": float(wcg) / (2 * math.pi) if finite(wcg) else None,
    }


def fin_margins(rational: Any, delay_s: float) -> dict[str, float | None]:
    """Gain, phase and delay margin of L(s) = rational(s) e^-s delay, from its exact frequency response.

    The gain margin is the one nearest 0 dB over the phase crossovers (-180
    deg, every branch of the unwrapped phase; negative where the loop gain
    is above 1 there), the phase margin the smallest over
    the gain crossovers, and the delay margin the smallest of each gain
    crossover's phase margin over its frequency.
    """
    import numpy as np

    w = np.logspace(-3, 4, 40000)
    resp = np.asarray(rational(1j * w)).ravel() * np.exp(-1j * w * delay_s)
    mag = np.abs(resp)
    phase = np.unwrap(np.angle(resp))
    # gain crossovers: |L| passes 1
    gm_db: float | None = None
    pm_deg: float | None = None
    dm_s: float | None = None
    wc_hz: float | None = None
    log_mag = np.log(mag)
    for k in np.nonzero(np.sign(log_mag[:-1]) != np.sign(log_mag[1:]))[0]:
        f = log_mag[k] / (log_mag[k] - log_mag[k + 1])
        wc = w[k] + f * (w[k + 1] - w[k])
        ph = phase[k] + f * (phase[k + 1] - phase[k])
        pm_rad = (ph + 2 * math.pi) % (2 * math.pi) - math.pi  # 180 deg + the phase, within +-180 deg
        pm = math.degrees(pm_rad)
        dm = pm_rad / wc if pm_rad > 0 else 0.0
        if pm_deg is None or pm < pm_deg:
            pm_deg, wc_hz = pm, wc / (2 * math.pi)
        if dm_s is None or dm < dm_s:
            dm_s = dm
    # phase crossovers: the phase passes -180 deg (or -540, ...)
    shifted = (phase + math.pi) / (2 * math.pi)
    branch = np.floor(shifted)
    for k in np.nonzero(branch[:-1] != branch[1:])[0]:
        if abs(int(branch[k]) - int(branch[k + 1])) != 1:
            continue
        edge = max(branch[k], branch[k + 1])
        f = (edge - shifted[k]) / (shifted[k + 1] - shifted[k])
        m = mag[k] + f * (mag[k + 1] - mag[k])
        if edge % 2 == 0 and m > 0:  # an odd multiple of -180 deg
            g = -20 * math.log10(m)
            if gm_db is None or abs(g) < abs(gm_db):  # the crossover nearest 0 dB; negative: unstable there
                gm_db = g
    return {"gain_margin_db": gm_db, "phase_margin_deg": pm_deg, "crossover_hz": wc_hz,
            "delay_margin_ms": None if dm_s is None else dm_s * 1e3}


def rate_limit_describing_function(rho: Any) -> Any:
    """What a rate limit does to a sinusoid: the fundamental of the output over the input's (complex).

    It depends on rho = R / (A omega) alone (R the rate limit, A the swing,
    omega the frequency): 1 where rho >= 1 (the servo keeps up), less and
    lagging below (the output turns into a triangle). Computed once on a grid
    by running a rate limiter over a sinusoid, then interpolated.
    """
    import numpy as np

    grid, table = _rate_limit_table()
    r = np.clip(np.asarray(rho, dtype=float), grid[0], 1.0)
    return np.interp(r, grid, table.real) + 1j * np.interp(r, grid, table.imag)


_RATE_TABLE: tuple[Any, Any] | None = None


def _rate_limit_table() -> tuple[Any, Any]:
    global _RATE_TABLE
    if _RATE_TABLE is None:
        import numpy as np

        steps = 4000  # per period
        t = np.arange(3 * steps) / steps * 2 * np.pi  # three periods of omega t, the last one used
        x = np.sin(t)
        grid = np.linspace(0.02, 1.0, 200)
        table = np.empty(len(grid), dtype=complex)
        basis = np.exp(-1j * t[2 * steps:])
        x1 = np.mean(x[2 * steps:] * basis)
        step = grid * 2 * np.pi / steps  # the most the output moves per step, for a unit swing
        y = np.empty((len(grid), len(x)))
        level = np.zeros(len(grid))
        for i, target in enumerate(x):  # every swing at once: one pass over time, not one a grid point (4 s)
            level += np.clip(target - level, -step, step)
            y[:, i] = level
        for k in range(len(grid)):
            table[k] = np.mean(y[k, 2 * steps:] * basis) / x1
        _RATE_TABLE = (grid, table)
    return _RATE_TABLE


def servo_rate_effect(loops: Loops, rate_dps: float, swing_deg: float) -> dict[str, float | None]:
    """The loop at the fin with the servo's rate limit, for fins swinging `swing_deg` (the describing function).

    Small swings are followed and the margins are the linear ones; a swing
    as large as the command limit, near the crossover, may not be, and the
    limit's lag then eats into the phase and delay margins.
    """
    import numpy as np

    def with_limit(s: Any) -> Any:
        w = np.abs(np.imag(s))
        rho = rate_dps / (swing_deg * np.maximum(w, 1e-9))  # the swing's top rate, deg * rad/s = deg/s
        return loops.fin_rational(s) * rate_limit_describing_function(rho)

    linear = fin_margins(loops.fin_rational, loops.delay_s)
    limited = fin_margins(with_limit, loops.delay_s)
    wc = linear["crossover_hz"]
    return {"rate_dps": rate_dps, "swing_deg": swing_deg,
            "largest_swing_followed_at_crossover_deg": None if not wc else rate_dps / (2 * math.pi * wc),
            "fin_gain_margin_db": limited["gain_margin_db"], "fin_phase_margin_deg": limited["phase_margin_deg"],
            "delay_margin_ms": limited["delay_margin_ms"]}


@dataclass
class Loops:
    model: LinearRollModel
    delay_s: float
    inner: Any | None  # the cascade's rate loop, Pade delay
    outer: Any  # the cascade's roll loop with the inner closed; a single-loop controller's loop
    fin: Any  # the controller's transfer from roll to fin (negative feedback), for the loop at the fin
    fin_rational: Any  # C(s) G(s) without the delay
    closed: Any  # roll setpoint -> roll
    torque: Any  # propeller torque (N m) -> roll (rad)
    gain_scale: float
    open_torque: Any = None  # torque (N m) -> roll (rad) with the fins neutral: the free roll


@dataclass(frozen=True)
class _Plant:
    """What every controller's linear model closes its loop around: the roll model at a speed, and the delay."""

    ct: Any  # python-control
    s: Any
    model: LinearRollModel
    delay_s: float
    torque: Any  # propeller torque (N m) -> roll (rad)
    fin: Any  # fin deflection -> roll
    delay: Any  # Pade
    fin_moment: Any  # fin deflection -> the fins' moment (N m per rad): the gain b, lagged by W(s)
    # lift_lag_inverse_tf's pair where it is already known for the configs closed around this plant (suggest's
    # designs, which differ in their gains only); None: from each config
    lift_lag_inverse: tuple[Any, Any] | None = None


def controller_model(controller: str) -> Callable[[Config, _Plant, float | None], Loops]:
    """The controller's linear model; HpsctlError (one line) for a controller that has none."""
    model = LINEAR_MODELS.get(controller)
    if model is None:
        raise HpsctlError(f"no linear model of controller {controller!r} to analyze: the models "
                          f"are {', '.join(LINEAR_MODELS)} (add one to hpsctl.sim.analysis.LINEAR_MODELS)")
    return model


def build_loops(config: Config, speed_m_s: float | None = None) -> Loops:
    """The loops of the configured controller (its model in LINEAR_MODELS) around the roll model at a speed."""
    model = controller_model(config.control.controller)  # an unknown one is said before python-control is loaded
    p = _plant(config, speed_m_s)
    return replace(model(config, p, speed_m_s), open_torque=p.torque)


def _closed_around(config: Config, p: _Plant, speed_m_s: float | None) -> Loops:
    """build_loops on a plant already built for this config's vehicle, fins, loop and link at this speed."""
    return replace(controller_model(config.control.controller)(config, p, speed_m_s), open_torque=p.torque)


def _plant(config: Config, speed_m_s: float | None) -> _Plant:
    """The roll model at a speed as transfer functions, with the loop's delay: what the gains do not change."""
    ct = python_control()
    m = roll_model(config, speed_m_s)
    delay_s = loop_delay_s(config)
    s = ct.tf("s")
    lag = lift_lag_tf(ct, m)
    # the fins' lift damping lags as their control moment does; the drag's and the hull's do not
    plant_m = ct.minreal(1 / (m.inertia_kg_m2 * s**2 + (m.damping_n_m_s - m.lift_damping_n_m_s) * s
                              + lag * m.lift_damping_n_m_s * s + m.stiffness_n_m), verbose=False)  # torque -> roll
    num, den = ct.pade(delay_s, PADE_ORDER)
    fin_moment = lag * m.fin_gain_n_m
    return _Plant(ct, s, m, delay_s, plant_m, ct.minreal(fin_moment * plant_m, verbose=False), ct.tf(num, den),
                  fin_moment)


def lift_lag_tf(ct: Any, m: LinearRollModel) -> Any:
    """W(s) = 1 - sum a_i s / (s + w_i): the circulatory lift over its quasi-steady value (1 without a lag)."""
    s = ct.tf("s")
    lag = 1 + 0 * s
    for a, w in m.lift_lags:
        lag = lag - a * s / (s + w)
    return ct.minreal(lag, verbose=False)


def lift_lag_inverse_tf(config: Config, p: _Plant, speed_m_s: float | None) -> tuple[Any, Any]:
    """(d -> u, measured rate -> u negated) of core.control.lift_lag's inverse: u = (d - F (1 - W) (k / v) p) /
    (1 - F (1 - W)), F its low-pass (1 at bandwidth 0), W the lift's lag at the speed the cascade schedules on
    (its reference speed without scheduling); (1, 0) when it is off."""
    c = config.control
    lag_model = p.model
    if not c.inner.lift_lag_inverse or not lag_model.lift_lags:
        return 1, 0
    speed = (config.vehicle.speed_m_s if speed_m_s is None else speed_m_s) if c.speed_scheduling \
        else c.reference_speed_m_s
    ct, s = p.ct, p.s
    building = 1 - lift_lag_tf(ct, replace(lag_model, lift_lags=tuple(
        (lag.share, lag.rate_per_m * speed) for lag in wagner_lags(config.fins) if lag.share > 0)))
    bw = c.inner.lift_lag_bandwidth_hz
    if bw > 0:
        building = building * (2 * math.pi * bw) / (s + 2 * math.pi * bw)
    comp = ct.minreal(1 / (1 - building), verbose=False)
    return comp, ct.minreal(comp * building * (lift_damping_arm_m(config.fins) / speed), verbose=False)


def _single_loop(p: _Plant, feedback: Any, setpoint: Any) -> Loops:
    """A controller that closes one loop on roll: `feedback` from the measured roll, `setpoint` from the
    reference."""
    ct = p.ct
    loop = ct.minreal(feedback * p.fin * p.delay, verbose=False)
    closed = ct.minreal(setpoint * p.fin * p.delay / (1 + loop), verbose=False)
    torque = ct.minreal(ct.feedback(p.torque, feedback * p.fin_moment * p.delay), verbose=False)
    return Loops(p.model, p.delay_s, None, loop, feedback, ct.minreal(feedback * p.fin, verbose=False), closed,
                 torque, 1.0)


def _thesis_loops(config: Config, p: _Plant, speed_m_s: float | None) -> Loops:
    t, s = config.control.thesis, p.s
    n = 100.0  # Simulink's derivative filter (control/thesis.py)
    feedback = t.kp + t.ki / s + t.kd * n * s / (s + n)
    return _single_loop(p, feedback, feedback)  # the thesis differentiates the error


def _px4_loops(config: Config, p: _Plant, speed_m_s: float | None) -> Loops:
    x, s = config.control.px4_uuv_pd, p.s
    scale = x.full_deflection_deg / (180.0 / math.pi)  # deg fin per deg roll, per unit of PX4's gain
    return _single_loop(p, scale * (x.roll_p + x.roll_d * s), scale * x.roll_p + 0 * s)  # D acts on the rate


def _cascade_loops(config: Config, p: _Plant, speed_m_s: float | None) -> Loops:
    ct, s, c = p.ct, p.s, config.control
    scales = gain_scales(c, config.vehicle.speed_m_s if speed_m_s is None else speed_m_s)
    scale = scales.proportional
    i = c.inner
    tf_d = 1.0 / (2 * math.pi * i.d_cutoff_hz)
    c_pi = scale * i.kp + scales.integral * i.ki / s
    c_d = scale * i.kd * s / (tf_d * s + 1)
    rate_filter = 1 / (s / (2 * math.pi * i.rate_cutoff_hz) + 1) if i.rate_cutoff_hz > 0 else 1
    if i.notch_hz > 0:  # the pedal-ripple notch (core.control.pid.Notch), as the continuous notch it samples
        w0 = 2 * math.pi * i.notch_hz
        rate_filter = rate_filter * (s * s + w0 * w0) / (s * s + w0 * (i.notch_width_hz / i.notch_hz) * s + w0 * w0)
    rate_plant = p.fin * s
    comp, comp_rate = p.lift_lag_inverse or lift_lag_inverse_tf(config, p, speed_m_s)
    on_rate = ((c_pi + c_d) * comp + comp_rate) * rate_filter  # measured rate -> fin, negated
    inner = on_rate * rate_plant * p.delay
    # setpoint enters through P and I only: the derivative acts on the measurement
    t_in = ct.minreal(c_pi * comp * rate_plant * p.delay / (1 + inner), verbose=False)
    outer = ct.minreal(c.outer.kp_per_s * t_in / s, verbose=False)
    closed = ct.minreal(ct.feedback(outer, 1), verbose=False)
    controller = c_pi * comp * c.outer.kp_per_s + on_rate * s
    torque = ct.minreal(ct.feedback(p.torque, controller * p.fin_moment * p.delay), verbose=False)
    return Loops(p.model, p.delay_s, inner, outer, controller, ct.minreal(controller * p.fin, verbose=False), closed,
                 torque, scale)


# Each controller's linear model, by its name in core.control.registry (tests/commands/test_registry.py: keys agree).
LINEAR_MODELS: dict[str, Callable[[Config, _Plant, float | None], Loops]] = {
    "cascade": _cascade_loops, "thesis": _thesis_loops, "px4-uuv-pd": _px4_loops}


def binding_margin(fin: dict[str, float | None]) -> dict[str, Any]:
    """Which of the margins at the fin is nearest its usual target (6 dB, 45 deg)."""
    gm, pm = fin["gain_margin_db"], fin["phase_margin_deg"]
    ratios = {}
    if gm is not None:
        ratios["gain_margin_db"] = gm / GAIN_MARGIN_TARGET_DB
    if pm is not None:
        ratios["phase_margin_deg"] = pm / PHASE_MARGIN_TARGET_DEG
    if not ratios:
        return {"figure": None, "value": None, "of_target": None}
    key = min(ratios, key=lambda k: ratios[k])
    return {"figure": key, "value": fin[key], "of_target": ratios[key]}


def plant_summary(model: LinearRollModel, torque_to_roll: Any = None) -> dict[str, Any]:
    """The plant's figures; with its torque -> roll transfer (the lift's lag in it), the free roll a pool would
    fit from a release too."""
    out: dict[str, Any] = {
        "speed_m_s": model.speed_m_s, "roll_inertia_total_kg_m2": model.inertia_kg_m2,
        "roll_inertia_added_kg_m2": model.added_inertia_kg_m2, "natural_period_s": model.natural_period_s,
        "damping_ratio": model.damping_ratio, "damping_n_m_s": model.damping_n_m_s,
        "fin_damping_n_m_s": model.fin_damping_n_m_s, "stiffness_n_m_per_rad": model.stiffness_n_m,
        "fin_gain_n_m_per_rad": model.fin_gain_n_m}
    if torque_to_roll is not None:
        out["free_roll"] = linear_free_roll(model, torque_to_roll)
    return out


FREE_ROLL_HEEL_DEG = 15.0


# linear_free_roll's fits by what they depend on (the stiffness, torque_to_roll's coefficients): a fit is about
# 2 s of CPU (five least-squares starts), and bench's robustness table analyzes three controllers on one plant at
# each speed (the free roll is the plant's alone, without the controller), in one process or a pool worker.
_FREE_ROLLS: dict[tuple[Any, ...], dict[str, float | None]] = {}
_FREE_ROLLS_KEPT = 64


def linear_free_roll(model: LinearRollModel, torque_to_roll: Any) -> dict[str, float | None]:
    """The linear model held at 15 deg and let go, fins neutral, fitted as a pool's release is (core.free_roll):
    with the lift's lag the roll is no longer second order, so its period and damping ratio are what the fit of a
    second-order response gives, as they are for the vehicle's. Fitted once a process for the same plant."""
    import numpy as np

    ct = python_control()
    num, den = ct.tfdata(torque_to_roll)
    key = (model.stiffness_n_m, *(tuple(float(c) for c in np.ravel(part)) for row in (num, den) for part in row[0]))
    fit = _FREE_ROLLS.get(key)
    if fit is None:
        fit = _fit_linear_free_roll(model, torque_to_roll)
        if len(_FREE_ROLLS) >= _FREE_ROLLS_KEPT:  # a long sweep's: start again (one step, safe beside a thread's)
            _FREE_ROLLS.clear()
        _FREE_ROLLS[key] = fit
    return dict(fit)


def _fit_linear_free_roll(model: LinearRollModel, torque_to_roll: Any) -> dict[str, float | None]:
    import numpy as np

    from hpsctl.core.free_roll import fit_free_roll

    ct = python_control()
    t = np.linspace(0.0, 30.0, 3001)
    held = model.stiffness_n_m * math.radians(FREE_ROLL_HEEL_DEG)  # the moment that held it; let go at t = 0
    roll = FREE_ROLL_HEEL_DEG - held * np.degrees(np.asarray(ct.step_response(torque_to_roll, T=t).outputs))
    rate = -held * np.degrees(np.asarray(ct.impulse_response(torque_to_roll, T=t).outputs))
    before = np.linspace(-1.0, -0.01, 100)
    fit = fit_free_roll(np.concatenate([before, t]).tolist(),
                        np.concatenate([np.full(100, FREE_ROLL_HEEL_DEG), roll]).tolist(),
                        np.concatenate([np.zeros(100), rate]).tolist())
    return {"natural_period_s": fit.natural_period_s, "damping_ratio": fit.damping_ratio,
            "damped_period_s": (fit.natural_period_s / math.sqrt(1.0 - fit.damping_ratio ** 2)
                                if fit.damping_ratio < 1.0 else None)}


def surge_summary(vehicle: VehicleConfig, speed_m_s: float) -> dict[str, float | None]:
    """The surge plant at a speed: the power that holds it, the thrust's time constant there, the mass."""
    return {"cruise_power_w": cruise_power_w(vehicle, speed_m_s),
            "surge_time_constant_s": surge_time_constant_s(vehicle, speed_m_s) if speed_m_s > 0 else None,
            "surge_mass_kg": surge_mass_kg(vehicle), "drag_area_m2": drag_area_m2(vehicle)}


def analyze(config: Config, speed_m_s: float | None = None) -> dict[str, Any]:
    import warnings

    import numpy as np

    # python-control divides by zero on loops whose margins are infinite; the results handle that
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        return _analyze(config, speed_m_s)


def _analyze(config: Config, speed_m_s: float | None) -> dict[str, Any]:
    ct = python_control()
    loops = build_loops(config, speed_m_s)
    fin = fin_margins(loops.fin_rational, loops.delay_s)
    out: dict[str, Any] = {
        "controller": config.control.controller,
        "speed_m_s": loops.model.speed_m_s,
        "gain_scale": loops.gain_scale,
        "plant": {**plant_summary(loops.model, loops.open_torque), **surge_summary(config.vehicle,
                                                                                     loops.model.speed_m_s)},
        "loop_delay_ms": loops.delay_s * 1e3,
        "fin": fin,
        "binding": binding_margin(fin),
        "inner": None if loops.inner is None else _margins(ct, loops.inner),
        "outer": _margins(ct, loops.outer),
        "servo_rate_limit": servo_rate_effect(loops, config.fins.servo_rate_dps,
                                              config.fins.command_limit_deg - abs(config.fins.pitch_trim_deg)),
    }
    stable = all(p.real < 0 for p in ct.poles(loops.closed))
    out["stable"] = bool(stable)
    bw = ct.bandwidth(loops.closed)
    out["bandwidth_hz"] = float(bw) / (2 * math.pi) if bw is not None and math.isfinite(bw) else None
    if stable:
        info = ct.step_info(loops.closed, SettlingTimeThreshold=0.02)
        out["step"] = {"rise_time_s": float(info["RiseTime"]), "overshoot_pct": float(info["Overshoot"]),
                       "settling_time_s": float(info["SettlingTime"])}
        torque = propeller_torque_n_m(config.sim)
        t = _horizon(loops)
        resp = ct.step_response(loops.torque * torque, T=t)
        roll_deg = [math.degrees(float(x)) for x in resp.outputs]
        peak = max(roll_deg, key=abs)
        band = scored_band_deg(config.control)
        outside = [k for k, r in enumerate(roll_deg) if abs(r) > band]
        settle = [k for k, r in enumerate(roll_deg) if abs(r) > 0.02 * abs(peak)]
        out["prop_torque"] = {"torque_n_m": torque, "peak_roll_deg": peak,
                              "steady_roll_deg": math.degrees(float(ct.dcgain(loops.torque * torque))),
                              "return_time_s": _after(t, outside),
                              "settling_time_s": _after(t, settle)}
    else:
        out["step"] = None
        out["prop_torque"] = None
    return out


def _after(t: Any, indices: list[int]) -> float | None:
    """The time after the last of `indices`; None if that is the end (it never got there)."""
    if not indices:
        return 0.0
    if indices[-1] + 1 >= len(t):
        return None
    return float(t[indices[-1] + 1])


def _horizon(loops: Loops) -> Any:
    import numpy as np

    return np.linspace(0.0, 30.0, 6001)


# -- tuning help -------------------------------------------------------------------------

SIMC_STEP = 1.15  # tau_c search factor
SIMC_MIN_TAU_C = 0.01
SIMC_MAX_TAU_C = 3.0


def suggest(config: Config, bandwidth_hz: float | None = None, min_gain_margin_db: float = 10.0,
            min_phase_margin_deg: float = 70.0) -> dict[str, Any]:
    """Cascade gains from SIMC (Skogestad 2003) on the linear model.

    Above the roll mode the rate plant b s / (I s^2 + c s + K) looks like an
    integrator k' = b / I with the loop delay theta, for which SIMC gives a
    PI with kp = 1 / (k' (tau_c + theta)) and ki = kp / (4 (tau_c + theta)).
    The closed inner loop then looks to the roll angle like an integrator
    delayed by tau_c + theta, for which SIMC's P controller with its own
    tau_c equal to that delay is kp_outer = 1 / (2 (tau_c + theta)).

    tau_c is 1 / (2 pi bandwidth_hz) when a bandwidth is asked for; else the
    smallest (fastest) tau_c whose loops keep GM >= 10 dB and PM >= 70 deg
    on the linear model. The margins are wider than the usual 6 dB / 45 deg
    because the model leaves out what bites first on the vehicle: the
    servo's rate limit, stall and the deadband. Gains are for the reference
    speed; speed scheduling scales them from there.
    """
    import warnings

    import numpy as np

    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        chosen, gains = _suggest(config, bandwidth_hz, min_gain_margin_db, min_phase_margin_deg)
        return {**_analyze(chosen, None), **gains}


def suggested_gains(config: Config, bandwidth_hz: float | None = None, min_gain_margin_db: float = 10.0,
                    min_phase_margin_deg: float = 70.0) -> dict[str, Any]:
    """suggest's "suggested" gains and "design", without its analysis of the chosen design (more than half of
    suggest's CPU): for a caller that only applies the gains (suggested_config takes either)."""
    import warnings

    import numpy as np

    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        return _suggest(config, bandwidth_hz, min_gain_margin_db, min_phase_margin_deg)[1]


def _suggest(config: Config, bandwidth_hz: float | None, min_gain_margin_db: float,
             min_phase_margin_deg: float) -> tuple[Config, dict[str, Any]]:
    ct = python_control()
    ref = replace(config, vehicle=replace(config.vehicle, speed_m_s=config.control.reference_speed_m_s),
                  control=replace(config.control, controller="cascade"))
    m = roll_model(ref)
    k_int = m.fin_gain_n_m / m.inertia_kg_m2
    delay_s = loop_delay_s(ref)
    cutoff = ref.control.inner.rate_cutoff_hz
    # SIMC's half rule, simplified: a small lag (the rate filter's) adds to the delay
    theta = delay_s + (1.0 / (2 * math.pi * cutoff) if cutoff > 0 else 0.0)

    def lift_seen(jw: complex) -> complex:
        """The lift's lag as the rate PID sees it: W, or W / (1 - F (1 - W)) through the lag's inverse."""
        w = m.lift_lag(jw)
        inner = ref.control.inner
        if not inner.lift_lag_inverse:
            return w
        wb = 2 * math.pi * inner.lift_lag_bandwidth_hz
        f = wb / (jw + wb) if wb > 0 else 1.0
        return w / (1 - f * (1 - w))

    def design(tau_c: float) -> Config:
        # the lift's lag takes the fins' gain down near the crossover, about 1 / (tau_c + theta)
        kp = 1.0 / (k_int * abs(lift_seen(1j / (tau_c + theta))) * (tau_c + theta))
        ki = kp / (4.0 * (tau_c + theta))
        inner = replace(ref.control.inner, kp=round(kp, 4), ki=round(ki, 4), kd=0.0)
        outer = replace(ref.control.outer, kp_per_s=round(1.0 / (2.0 * (tau_c + theta)), 4))
        return replace(ref, control=replace(ref.control, inner=inner, outer=outer))

    # the gains are all that changes from one design to the next: the plant and the lift lag's inverse are built
    # once (half of a design's loops)
    plant = _plant(ref, None)
    plant = replace(plant, lift_lag_inverse=lift_lag_inverse_tf(ref, plant, None))

    def ok(cfg: Config) -> bool:
        loops = _closed_around(cfg, plant, None)
        checks = [(_margins(ct, loop), min_gain_margin_db, min_phase_margin_deg) for loop in (loops.inner, loops.outer)]
        # and at the fin, where the two loops' phase losses add up: the usual 6 dB / 45 deg
        checks.append((fin_margins(loops.fin_rational, loops.delay_s), GAIN_MARGIN_TARGET_DB, PHASE_MARGIN_TARGET_DEG))
        for mg, min_gm, min_pm in checks:
            gm, pm = mg["gain_margin_db"], mg["phase_margin_deg"]
            # no gain crossover (pm None): the loop gain stays below 1, as a heavily fin-damped rate loop's can
            if (gm is not None and gm < min_gm) or (pm is not None and pm < min_pm):
                return False
        return all(p.real < 0 for p in ct.poles(loops.closed))

    if bandwidth_hz is not None:
        tau_c = 1.0 / (2 * math.pi * bandwidth_hz)
        chosen = design(tau_c)
    else:
        # from tight (tau_c = the delay, SIMC's "tight control") toward slower, until the margins hold
        tau_c = max(theta, SIMC_MIN_TAU_C)
        while not ok(chosen := design(tau_c)):
            tau_c *= SIMC_STEP
            if tau_c > SIMC_MAX_TAU_C:
                raise HpsctlError("no cascade design meets the margins at this loop delay: shorten the delay "
                                  "(a faster loop or link) or ask for a bandwidth with --bandwidth-hz")
    i, o = chosen.control.inner, chosen.control.outer
    return chosen, {"suggested": {"control.inner.kp": i.kp, "control.inner.ki": i.ki, "control.inner.kd": i.kd,
                                  "control.outer.kp_per_s": o.kp_per_s},
                    "design": {"method": "SIMC on the linear roll model", "tau_c_s": tau_c, "delay_s": theta,
                               "integrator_gain_per_s2": k_int}}


def suggested_config(config: Config, result: dict[str, Any]) -> Config:
    s = result["suggested"]
    inner = replace(config.control.inner, kp=s["control.inner.kp"], ki=s["control.inner.ki"],
                    kd=s["control.inner.kd"])
    outer = replace(config.control.outer, kp_per_s=s["control.outer.kp_per_s"])
    return replace(config, control=replace(config.control, controller="cascade", inner=inner, outer=outer))
