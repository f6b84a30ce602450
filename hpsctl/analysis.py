"""`hpsctl analyze`: the roll loops linearised, with python-control.

The plant is the simulator's, linearised about level at one speed:

    I phi'' + c phi' + K phi = b delta + M,   K = m g GM,   b = 2 * 0.5 rho v^2 S arm dCL/dalpha

(quadratic damping, stall and the servo's rate limit drop out near level).
Everything between a sample and the fin acting is lumped into one delay,
`loop_delay_s`: a loop period (the sample's age plus the command's hold),
half a servo refresh (the servos take a new pulse every 20 ms) and the link's
latency both ways. The deadband is left out: this is the loop once it acts.

Loops are broken at the fin: the inner loop L_in = C(s) F(s) G_rate(s) e^-sT
with C the rate PID (derivative filtered) and F the low-pass on the measured
rate, the outer loop L_out = Ka T_in(s) / s.
The thesis PID is one loop, L = (Kp + Ki/s + Kd s) P(s) e^-sT.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

from .config import Config
from .errors import HpsctlError
from .imu import G0_M_S2
from .sim.plant import helmbold_lift_slope

SERVO_PERIOD_S = 0.020
PADE_ORDER = 4


def _control() -> Any:
    try:
        import control
    except ImportError:  # pragma: no cover - a dependency
        raise HpsctlError("analyze needs python-control: pip install control") from None
    return control


@dataclass(frozen=True)
class RollModel:
    inertia: float  # kg m^2
    damping: float  # N m s/rad
    stiffness: float  # N m/rad
    fin_gain: float  # N m per rad of coupled deflection
    delay_s: float
    speed_m_s: float

    @property
    def natural_hz(self) -> float:
        return math.sqrt(self.stiffness / self.inertia) / (2 * math.pi)


def roll_model(config: Config, speed_m_s: float | None = None) -> RollModel:
    v = config.vehicle.speed_m_s if speed_m_s is None else speed_m_s
    f = config.fins
    slope = f.lift_slope_per_rad or helmbold_lift_slope(f.span_m / f.chord_m)
    b = 2.0 * 0.5 * config.vehicle.water_density_kg_m3 * v * v * f.chord_m * f.span_m * f.moment_arm_m * slope
    k = config.vehicle.mass_kg * G0_M_S2 * config.vehicle.metacentric_height_m
    delay = 1.0 / config.loop.rate_hz + SERVO_PERIOD_S / 2 + 2 * config.sim.link_latency_ms * 1e-3
    return RollModel(config.vehicle.roll_inertia_kg_m2, config.vehicle.roll_damping_n_m_s, k, b, delay, v)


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


@dataclass
class Loops:
    model: RollModel
    inner: Any | None  # loop gains
    outer: Any
    closed: Any  # roll setpoint -> roll
    torque: Any  # propeller torque (N m) -> roll (rad)
    gain_scale: float


def build_loops(config: Config, speed_m_s: float | None = None) -> Loops:
    ct = _control()
    m = roll_model(config, speed_m_s)
    s = ct.tf("s")
    plant_m = 1 / (m.inertia * s**2 + m.damping * s + m.stiffness)  # torque -> roll
    plant = m.fin_gain * plant_m  # fin deflection -> roll
    num, den = ct.pade(m.delay_s, PADE_ORDER)
    delay = ct.tf(num, den)
    c = config.control
    if c.controller == "thesis":
        t = c.thesis
        pid = t.kp + t.ki / s + t.kd * s
        loop = pid * plant * delay
        # the derivative acts on the measured rate: the setpoint enters through P and I
        closed = ct.minreal((t.kp + t.ki / s) * plant * delay / (1 + loop), verbose=False)
        torque = ct.minreal(ct.feedback(plant_m, pid * m.fin_gain * delay), verbose=False)
        return Loops(m, None, loop, closed, torque, 1.0)
    from .station import Station

    scale = Station(config).gain_scale if speed_m_s is None else Station(
        replace(config, vehicle=replace(config.vehicle, speed_m_s=speed_m_s))).gain_scale
    i = c.inner
    tf_d = 1.0 / (2 * math.pi * i.d_cutoff_hz)
    c_pi = scale * (i.kp + i.ki / s)
    c_d = scale * i.kd * s / (tf_d * s + 1)
    rate_filter = 1 / (s / (2 * math.pi * i.rate_cutoff_hz) + 1) if i.rate_cutoff_hz > 0 else 1
    rate_plant = plant * s
    inner = (c_pi + c_d) * rate_filter * rate_plant * delay
    # setpoint enters through P and I only: the derivative acts on the measurement
    t_in = ct.minreal(c_pi * rate_plant * delay / (1 + inner), verbose=False)
    outer = ct.minreal(c.outer.kp_per_s * t_in / s, verbose=False)
    closed = ct.minreal(ct.feedback(outer, 1), verbose=False)
    controller = c_pi * c.outer.kp_per_s + (c_pi + c_d) * rate_filter * s
    torque = ct.minreal(ct.feedback(plant_m, controller * m.fin_gain * delay), verbose=False)
    return Loops(m, inner, outer, closed, torque, scale)


def analyze(config: Config, speed_m_s: float | None = None) -> dict[str, Any]:
    import warnings

    import numpy as np

    # python-control divides by zero on loops whose margins are infinite; the results handle that
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        return _analyze(config, speed_m_s)


def _analyze(config: Config, speed_m_s: float | None) -> dict[str, Any]:
    ct = _control()
    loops = build_loops(config, speed_m_s)
    out: dict[str, Any] = {
        "controller": config.control.controller,
        "speed_m_s": loops.model.speed_m_s,
        "gain_scale": loops.gain_scale,
        "model": {"inertia_kg_m2": loops.model.inertia, "damping_n_m_s": loops.model.damping,
                  "stiffness_n_m_per_rad": loops.model.stiffness, "fin_gain_n_m_per_rad": loops.model.fin_gain,
                  "natural_hz": loops.model.natural_hz, "loop_delay_ms": loops.model.delay_s * 1e3},
        "inner": None if loops.inner is None else _margins(ct, loops.inner),
        "outer": _margins(ct, loops.outer),
    }
    stable = all(p.real < 0 for p in ct.poles(loops.closed))
    out["stable"] = bool(stable)
    bw = ct.bandwidth(loops.closed)
    out["bandwidth_hz"] = float(bw) / (2 * math.pi) if bw is not None and math.isfinite(bw) else None
    if stable:
        info = ct.step_info(loops.closed, SettlingTimeThreshold=0.02)
        out["step"] = {"rise_time_s": float(info["RiseTime"]), "overshoot_pct": float(info["Overshoot"]),
                       "settling_time_s": float(info["SettlingTime"])}
        torque = config.sim.prop_torque_n_m
        t = _horizon(loops)
        resp = ct.step_response(loops.torque * torque, T=t)
        roll_deg = [math.degrees(float(x)) for x in resp.outputs]
        peak = max(roll_deg, key=abs)
        band = config.control.deadband_deg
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
        return _suggest(config, bandwidth_hz, min_gain_margin_db, min_phase_margin_deg)


def _suggest(config: Config, bandwidth_hz: float | None, min_gain_margin_db: float,
             min_phase_margin_deg: float) -> dict[str, Any]:
    ct = _control()
    ref = replace(config, vehicle=replace(config.vehicle, speed_m_s=config.control.reference_speed_m_s),
                  control=replace(config.control, controller="cascade"))
    m = roll_model(ref)
    k_int = m.fin_gain / m.inertia
    cutoff = ref.control.inner.rate_cutoff_hz
    # SIMC's half rule, simplified: a small lag (the rate filter's) adds to the delay
    theta = m.delay_s + (1.0 / (2 * math.pi * cutoff) if cutoff > 0 else 0.0)

    def design(tau_c: float) -> Config:
        kp = 1.0 / (k_int * (tau_c + theta))
        ki = kp / (4.0 * (tau_c + theta))
        inner = replace(ref.control.inner, kp=round(kp, 4), ki=round(ki, 4), kd=0.0)
        outer = replace(ref.control.outer, kp_per_s=round(1.0 / (2.0 * (tau_c + theta)), 4))
        return replace(ref, control=replace(ref.control, inner=inner, outer=outer))

    def ok(cfg: Config) -> bool:
        loops = build_loops(cfg)
        for loop in (loops.inner, loops.outer):
            mg = _margins(ct, loop)
            gm, pm = mg["gain_margin_db"], mg["phase_margin_deg"]
            if (gm is not None and gm < min_gain_margin_db) or pm is None or pm < min_phase_margin_deg:
                return False
        return True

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
    result = _analyze(chosen, None)
    i, o = chosen.control.inner, chosen.control.outer
    result["suggested"] = {"control.inner.kp": i.kp, "control.inner.ki": i.ki, "control.inner.kd": i.kd,
                           "control.outer.kp_per_s": o.kp_per_s}
    result["design"] = {"method": "SIMC on the linear roll model", "tau_c_s": tau_c, "delay_s": theta,
                        "integrator_gain_per_s2": k_int}
    return result


def suggested_config(config: Config, result: dict[str, Any]) -> Config:
    s = result["suggested"]
    inner = replace(config.control.inner, kp=s["control.inner.kp"], ki=s["control.inner.ki"],
                    kd=s["control.inner.kd"])
    outer = replace(config.control.outer, kp_per_s=s["control.outer.kp_per_s"])
    return replace(config, control=replace(config.control, controller="cascade", inner=inner, outer=outer))
