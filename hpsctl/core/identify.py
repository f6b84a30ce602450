"""The vehicle's roll model from pool tests: a decay, an inclining test, a fin excitation. Pure fits.

Each test fits its part of

    I phi'' + c phi' + c2 phi'|phi'| + K sin(phi) = b delta(t - tau) + M

to the roll and roll rate the station estimated from a log (hpsctl.replay
turns a log into them), with K = m g GM:

- *decay* (held at 10-15 deg in still water and released, fins neutral):
  K / I and c2 / I from the free response. Still, the fins have no lift, so
  the damping is their cross-flow drag (quadratic); the hull's linear
  damping is too small beside it to be told apart (docs/identify.md shows
  the measurements), so c is taken from the config. With GM known that
  gives I, with I known GM.
- *incline* (a weight w moved a distance d across, in still water): the
  steady heel before and after, GM = w d / (m (tan phi1 - tan phi0)).
- *fin* (a run --excite log at speed): b / I and c / I (the damping at
  speed, the fins' lift included), and the delay, from the response to the
  fins as the servo moved them (its 50 Hz pulses and its slew, hpsctl.core.servo); with I known, b and c.

The fits are equation-error regressions (phi'' from the smoothed rate) solved
with instrumental variables: the random moments on the hull (divers, walls)
also move the roll, so the measured roll and rate are correlated with the
equation's error and plain least squares is biased (by 2-10 % here); the
instruments are the model's own noise-free response (to the release, or to
the excitation), which is not. Confidence intervals come from the
instrumental-variable covariance with a Newey-West estimate of the
residual's autocorrelation (the random moment is slow, so neighbouring
residuals are not independent), widened by the t quantile of the
effective number of independent stretches.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

from hpsctl.core.imu import DEG, G0_M_S2
from hpsctl.core.servo import SERVO_PERIOD_S, servo_mean, servo_track

MIN_RELEASE_DEG = 5.0
MIN_FREE_PERIODS = 3.0  # of free roll after a release
DECAY_SPAN_S = 25.0
SMOOTH_S = 0.1  # the smoothing window before phi'' is taken: ~5 Hz, above the fin excitation's band
MAX_DELAY_S = 0.25
SATURATED_FRACTION = 0.05
INCLINE_SETTLE_S = 8.0  # excluded after the shift: the hull swings and settles
INCLINE_MIN_STEADY_S = 5.0
# What the fin test's model of the servo leaves out (its rate is the config's, the host's ticks jitter): over
# the test draws the delay read within 0.5 ms of the truth, which its interval carries beside the fit's own.
DELAY_MODEL_S = 0.0005
BATCH_S = 2.0  # incline: batch means this long, for the standard error of a slowly wandering heel


class TestNeeds(ValueError):
    """The log cannot give this test's numbers; the message says what the test needs."""


@dataclass(frozen=True)
class Estimate:
    value: float
    ci95: tuple[float, float]
    unit: str

    def as_dict(self) -> dict[str, Any]:
        return {"value": self.value, "ci95": [self.ci95[0], self.ci95[1]], "unit": self.unit}

    def contains(self, x: float) -> bool:
        return self.ci95[0] <= x <= self.ci95[1]


def estimate(value: float, se: float, unit: str, dof: float = math.inf) -> Estimate:
    q = _t95(dof)
    return Estimate(value, (value - q * se, value + q * se), unit)


def _t95(dof: float) -> float:
    from scipy.stats import t

    return float(t.ppf(0.975, max(dof, 2.0))) if math.isfinite(dof) else 1.959964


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


class Curve(NamedTuple):
    """Model against data, for the plot."""

    label: str
    t_s: Any
    data: Any
    model: Any
    unit: str


@dataclass(frozen=True)
class Identified:
    test: str
    estimates: dict[str, Estimate]
    residual_rms: float
    residual_unit: str
    samples: int
    curves: tuple[Curve, ...] = ()
    notes: tuple[str, ...] = field(default_factory=tuple)

    def as_dict(self) -> dict[str, Any]:
        return {"test": self.test, "estimates": {k: e.as_dict() for k, e in self.estimates.items()},
                "residual_rms": self.residual_rms, "residual_unit": self.residual_unit, "samples": self.samples,
                "notes": list(self.notes)}


# -- signals -----------------------------------------------------------------------------------

def motion_from_rows(rows: Sequence[Any], period_s: float, limit_deg: float = math.inf) -> Motion:
    """Rows as the loop writes them (hpsctl.log.rows.LogRow: what run logs and replay --out writes) -> Motion.

    `limit_deg`: the coupled deflection's limit; a command there is saturated, as a saturated state is."""
    import numpy as np

    host, board, roll, rate = [], [], [], []
    ct, delta, excite, sat = [], [], [], []
    for r in rows:
        if r.kind == "imu" and r.roll_deg is not None:
            host.append(r.host_time_s)
            board.append(r.board_time_us)
            roll.append(r.roll_deg)
            rate.append(r.roll_rate_dps)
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
    lag = host_s - board_s
    placed = board_s + float(np.min(lag))
    order = np.argsort(placed, kind="stable")
    placed, roll_d, rate_d = placed[order], np.asarray(roll)[order], np.asarray(rate)[order]
    keep = np.concatenate([[True], np.diff(placed) > 0])
    placed, roll_d, rate_d = placed[keep], roll_d[keep], rate_d[keep]
    dt = float(placed[-1] - placed[0]) / (len(placed) - 1)  # the samples' own spacing: the grid falls on them
    grid = np.arange(placed[0], placed[-1], dt)
    return Motion(grid, np.radians(np.interp(grid, placed, roll_d)), np.radians(np.interp(grid, placed, rate_d)),
                  np.asarray(ct, dtype=float), np.radians(np.asarray(delta, dtype=float)),
                  np.radians(np.asarray(excite, dtype=float)), np.asarray(sat, dtype=bool),
                  float(np.mean(host_s - (board_s + float(np.min(lag))))), period_s)


def _smooth(x: Any, dt: float) -> Any:
    from scipy.signal import savgol_filter

    window = max(5, round(SMOOTH_S / dt) | 1)
    return savgol_filter(x, window, 2) if len(x) > window else x


def _derivative(x: Any, dt: float) -> Any:
    """d/dt of the smoothed signal: the same smoothing on both sides of the equation keeps it exact.
    (savgol's own derivative fits a line where its smoothing fits a parabola: 9 % apart at 3 Hz.)"""
    import numpy as np

    return np.gradient(_smooth(x, dt), dt)


def _window_mean(x: Any) -> Any:
    """The mean over [t - dt, t + dt] of a smooth signal sampled every dt (Simpson's rule)."""
    import numpy as np

    out = np.convolve(x, np.array([1.0, 4.0, 1.0]) / 6.0, mode="same")
    out[0], out[-1] = x[0], x[-1]
    return out


def _hold(t_cmd: Any, values: Any, t: Any) -> Any:
    """The commands as the fins held them: each from its tick until the next."""
    import numpy as np

    k = np.clip(np.searchsorted(t_cmd, t, side="right") - 1, 0, len(values) - 1)
    return values[k]


def _iv_cov(z: Any, a: Any, e: Any, segments: Sequence[slice]) -> tuple[Any, float]:
    """The instrumental-variable estimate's covariance, Newey-West over the residual's correlation;
    and the effective number of independent residuals (for the t quantile)."""
    import numpy as np

    za_inv = np.linalg.inv(z.T @ a)
    lags = _correlation_lags(e)
    u = z * e[:, None]
    s = np.zeros((z.shape[1], z.shape[1]))
    for seg in segments:
        us = u[seg]
        s += us.T @ us
        for lag in range(1, min(lags, len(us) - 1) + 1):
            g = us[lag:].T @ us[:-lag]
            s += (1.0 - lag / (lags + 1.0)) * (g + g.T)
    return za_inv @ s @ za_inv.T, len(e) / max(1.0, float(lags))


def _correlation_lags(e: Any) -> int:
    """Three times the lag at which the residual's autocorrelation first falls below 0.1."""
    import numpy as np

    x = e - np.mean(e)
    n = len(x)
    spec = np.fft.rfft(x, 2 * n)
    acf = np.fft.irfft(spec * np.conj(spec))[:n]
    acf = acf / acf[0] if acf[0] > 0 else acf
    below = np.nonzero(acf < 0.1)[0]
    first = int(below[0]) if len(below) else n // 10
    return int(min(max(3 * first, 10), n // 5))


# -- the roll decay ------------------------------------------------------------------------------

class Release(NamedTuple):
    t_s: Any
    roll_rad: Any
    rate_rad_s: Any
    released_at_s: float
    held_rad: float


def find_release(m: Motion) -> Release:
    import numpy as np

    t, roll, rate = m.t_s, m.roll_rad, m.rate_rad_s
    lean = np.abs(roll)
    k0 = int(np.argmax(lean[: max(1, len(lean) * 3 // 4)]))
    if lean[k0] < MIN_RELEASE_DEG * DEG:
        raise TestNeeds(f"the largest heel was {lean[k0] / DEG:.1f} deg: a decay test needs the hull held at "
                        "10-15 deg and released (at least 5)")
    moving = np.nonzero((np.arange(len(t)) >= k0) & (np.abs(rate) > max(2.0 * DEG, 0.2 * np.max(np.abs(rate)))))[0]
    if not len(moving):
        raise TestNeeds("the hull was heeled but never released: a decay test needs it let go")
    k_move = int(moving[0])
    before = (t > t[k_move] - 1.0) & (t < t[k_move] - 0.3)
    if before.sum() < 5 or np.any(np.abs(rate[before]) > 2.0 * DEG):
        raise TestNeeds("the hull was not held still before it moved: a decay test needs the hull held at 10-15 "
                        "deg, still for a moment, then released")
    held = float(np.mean(roll[before]))
    if abs(held) < MIN_RELEASE_DEG * DEG:
        raise TestNeeds(f"the hull moved from {held / DEG:.1f} deg: a decay test needs the hull held at 10-15 deg "
                        "and released (at least 5)")
    # back from where it got going to where it left the held angle
    k_rel = k_move
    while k_rel > 0 and abs(roll[k_rel - 1] - held) > 0.05 * DEG and abs(rate[k_rel - 1]) > 0.3 * DEG:
        k_rel -= 1
    sel = (t >= t[k_rel]) & (t <= t[k_rel] + DECAY_SPAN_S)
    return Release(t[sel], roll[sel], rate[sel], float(t[k_rel]), held)


def _free_response(a2: float, w2: float, a1: float, bias: float, r: Release) -> tuple[Any, Any]:
    import numpy as np
    from scipy.integrate import solve_ivp

    def f(_: float, y: Any) -> tuple[float, float]:
        return y[1], -a1 * y[1] - a2 * y[1] * abs(y[1]) - w2 * math.sin(y[0]) + bias

    out = solve_ivp(f, (r.released_at_s, float(r.t_s[-1])), (r.held_rad, 0.0), t_eval=r.t_s, rtol=1e-6,
                    atol=1e-9, method="LSODA")
    if not out.success or out.y.shape[1] != len(r.t_s):
        return np.zeros_like(r.t_s), np.zeros_like(r.t_s)
    return out.y[0], out.y[1]


def fit_decay(motions: Sequence[Motion], *, mass_kg: float, linear_damping_n_m_s: float,
              metacentric_height_m: float | None = None, inertia_kg_m2: float | None = None,
              gm_rel_se: float = 0.0) -> Identified:
    """The free roll after one release per motion, fitted jointly. Give GM (then I is found) or I (then GM).

    `gm_rel_se`: the relative standard error of the given GM (from an inclining test), carried into I's."""
    import numpy as np

    if (metacentric_height_m is None) == (inertia_kg_m2 is None):
        raise ValueError("give the metacentric height or the inertia")
    releases = []
    for m in motions:
        moved = m.cmd_t_s >= 0
        if np.any(np.abs(m.delta_rad[moved]) > 0.05 * DEG) or np.any(np.isfinite(m.excite_rad)):
            raise TestNeeds("the fins moved during this log: a decay test needs them neutral (run --open-loop, "
                            "without --excite)")
        r = find_release(m)
        releases.append(r)
    stiffness = None if metacentric_height_m is None else mass_kg * G0_M_S2 * metacentric_height_m
    # with K known, c / I = (c / K) w2: the damping enters the regressor of w2; with I known, a1 is fixed
    blocks = [(r, float(r.t_s[1] - r.t_s[0]), float(r.t_s[-1] - r.released_at_s)) for r in releases]
    # the first guess, from plain least squares, seeds the instruments
    rows_a, rows_y = [], []
    for j, (r, dt, _) in enumerate(blocks):
        a, y = _decay_design(r, dt, stiffness, linear_damping_n_m_s, inertia_kg_m2, len(releases), j)
        rows_a.append(a)
        rows_y.append(y)
    big_a, big_y = np.vstack(rows_a), np.concatenate(rows_y)
    theta = np.linalg.lstsq(big_a, big_y, rcond=None)[0]
    for _ in range(4):
        zs = []
        for j, (r, _, _) in enumerate(blocks):
            a2, w2 = theta[0], theta[1]
            a1 = (linear_damping_n_m_s * w2 / stiffness if stiffness is not None
                  else linear_damping_n_m_s / float(inertia_kg_m2 or 1.0))
            xs, ps = _free_response(a2, w2, a1, theta[2 + j], r)
            zs.append(_decay_columns(xs, ps, stiffness, linear_damping_n_m_s, len(releases), j))
        big_z = np.vstack(zs)
        theta = np.linalg.solve(big_z.T @ big_a, big_z.T @ big_y)
    resid = big_y - big_a @ theta
    bounds = np.cumsum([0] + [len(a) for a in rows_a])
    segments = [slice(int(bounds[i]), int(bounds[i + 1])) for i in range(len(rows_a))]
    cov, n_eff = _iv_cov(big_z, big_a, resid, segments)
    a2, w2 = float(theta[0]), float(theta[1])
    if not (w2 > 0 and a2 > 0):
        raise TestNeeds("the free roll does not fit a restoring hull (no oscillation found): a decay test needs "
                        "the hull released in still water with the fins neutral")
    se_a2, se_w2 = math.sqrt(cov[0, 0]), math.sqrt(cov[1, 1])
    rho = cov[0, 1] / (se_a2 * se_w2)
    dof = n_eff - len(theta)
    est: dict[str, Estimate] = {}
    wn = math.sqrt(w2)
    period = 2 * math.pi / wn
    est["natural_period_s"] = estimate(period, 0.5 * period * se_w2 / w2, "s", dof)
    if stiffness is not None:
        inertia = stiffness / w2
        rel_i = math.hypot(se_w2 / w2, gm_rel_se)
        est["roll_inertia_kg_m2"] = estimate(inertia, inertia * rel_i, "kg m^2", dof)
        c2 = a2 * inertia
        rel_c2 = math.sqrt((se_a2 / a2) ** 2 + rel_i ** 2 - 2 * rho * (se_a2 / a2) * (se_w2 / w2))
    else:
        inertia = float(inertia_kg_m2)  # type: ignore[arg-type]
        stiffness = w2 * inertia
        gm = stiffness / (mass_kg * G0_M_S2)
        est["metacentric_height_m"] = estimate(gm, gm * se_w2 / w2, "m", dof)
        est["roll_inertia_kg_m2"] = Estimate(inertia, (inertia, inertia), "kg m^2")
        c2 = a2 * inertia
        rel_c2 = se_a2 / a2
    est["quadratic_damping_n_m_s2"] = estimate(c2, c2 * rel_c2, "N m s^2/rad^2", dof)
    amp = float(np.mean([abs(r.held_rad) for r in releases]))
    # the linear damping that takes out as much energy per cycle at the release's amplitude
    zeta = (linear_damping_n_m_s + 8.0 / (3.0 * math.pi) * wn * amp * c2) / (2.0 * math.sqrt(stiffness * inertia))
    est["damping_ratio"] = estimate(zeta, zeta * rel_c2, "", dof)
    curves = []
    for j, (r, _, _) in enumerate(blocks):
        a1 = linear_damping_n_m_s / inertia
        xs, _ = _free_response(a2, w2, a1, float(theta[2 + j]), r)
        curves.append(Curve(f"release {j + 1}", r.t_s - r.released_at_s, np.degrees(r.roll_rad), np.degrees(xs),
                            "deg"))
    fit_rms = float(np.sqrt(np.mean(np.concatenate([(c.data - c.model) ** 2 for c in curves]))))
    notes = (f"linear damping at rest taken as {linear_damping_n_m_s:g} N m s/rad (the config's "
             "vehicle.roll_damping_n_m_s): still, the quadratic damping hides it",
             f"{len(releases)} release(s) from {amp / DEG:.1f} deg on average")
    return Identified("decay", est, fit_rms, "deg", len(big_y), tuple(curves), notes)


def _decay_columns(x: Any, p: Any, stiffness: float | None, c: float, n: int, j: int) -> Any:
    import numpy as np

    restoring = -(np.sin(x) + (c / stiffness) * p) if stiffness is not None else -np.sin(x)
    biases = np.zeros((len(x), n))
    biases[:, j] = 1.0
    return np.column_stack([-p * np.abs(p), restoring, biases])


def _decay_design(r: Release, dt: float, stiffness: float | None, c: float, inertia: float | None, n: int,
                  j: int) -> tuple[Any, Any]:
    x, p = _smooth(r.roll_rad, dt), _smooth(r.rate_rad_s, dt)
    accel = _derivative(r.rate_rad_s, dt)
    y = accel if stiffness is not None else accel + (c / float(inertia or 1.0)) * p
    return _decay_columns(x, p, stiffness, c, n, j), y


# -- the inclining test ----------------------------------------------------------------------------

def fit_incline(m: Motion, *, weight_kg: float, shift_m: float, mass_kg: float) -> Identified:
    """GM = w d / (m (tan phi1 - tan phi0)) from the steady heel before and after the weight moved."""
    import numpy as np

    if np.any(np.abs(m.delta_rad) > 0.05 * DEG) or np.any(np.isfinite(m.excite_rad)):
        raise TestNeeds("the fins moved during this log: an inclining test needs them neutral (run --open-loop)")
    t, roll = m.t_s, m.roll_rad
    dt = float(t[1] - t[0])
    smooth = _running_mean(roll, max(1, int(2.0 / dt)))
    lo, hi = int(INCLINE_MIN_STEADY_S / dt), len(t) - int((INCLINE_SETTLE_S + INCLINE_MIN_STEADY_S) / dt)
    if hi <= lo:
        raise TestNeeds(f"the log is {t[-1] - t[0]:.0f} s long: an inclining test needs at least "
                        f"{2 * INCLINE_MIN_STEADY_S + INCLINE_SETTLE_S:.0f} s (steady, the weight moved, steady "
                        "again)")
    # the shift: where the mean before and the mean after differ most (a single change point)
    c = np.concatenate([[0.0], np.cumsum(smooth)])
    k = np.arange(lo, hi)
    n = len(smooth)
    before = c[k] / k
    after = (c[n] - c[k]) / (n - k)
    score = k * (n - k) * (after - before) ** 2
    split = int(k[int(np.argmax(score))])
    settle = int(INCLINE_SETTLE_S / dt)
    pre = roll[max(0, split - int(1.0 / dt) - int(30.0 / dt)): max(1, split - int(1.0 / dt))]
    post = roll[split + settle: split + settle + int(30.0 / dt)]
    if len(pre) * dt < INCLINE_MIN_STEADY_S or len(post) * dt < INCLINE_MIN_STEADY_S:
        raise TestNeeds(f"an inclining test needs {INCLINE_MIN_STEADY_S:g} s steady before the weight moves and "
                        f"{INCLINE_MIN_STEADY_S:g} s after it settles ({INCLINE_SETTLE_S:g} s)")
    (m0, se0), (m1, se1) = _batch_mean(pre, dt), _batch_mean(post, dt)
    dtan = math.tan(m1) - math.tan(m0)
    noise = math.hypot(se0, se1)
    if abs(m1 - m0) < 5 * noise or abs(m1 - m0) < 0.3 * DEG:
        raise TestNeeds(f"the heel changed by {abs(m1 - m0) / DEG:.2f} deg (noise {noise / DEG:.2f}): an "
                        "inclining test needs a weight moved across far enough to heel the hull 2-4 deg")
    moment = weight_kg * shift_m
    if dtan * moment <= 0:
        raise TestNeeds("the hull heeled the other way from the weight: --shift-m is positive for a move to "
                        "starboard")
    gm = moment / (mass_kg * dtan)
    se_dtan = math.hypot(se0 / math.cos(m0) ** 2, se1 / math.cos(m1) ** 2)
    n_batches = (len(pre) + len(post)) * dt / BATCH_S
    est = {"metacentric_height_m": estimate(gm, gm * se_dtan / abs(dtan), "m", n_batches - 2),
           "heel_change_deg": estimate((m1 - m0) / DEG, noise / DEG, "deg", n_batches - 2)}
    model = np.where(np.arange(len(t)) < split, m0, m1)
    resid = float(np.sqrt(np.mean(np.concatenate([pre - m0, post - m1]) ** 2))) / DEG
    curve = Curve("heel", t - t[0], np.degrees(roll), np.degrees(model), "deg")
    notes = (f"weight {weight_kg:g} kg moved {shift_m:+g} m at {t[split] - t[0]:.1f} s; displacement "
             f"{mass_kg:g} kg",)
    return Identified("incline", est, resid, "deg", len(pre) + len(post), (curve,), notes)


def _running_mean(x: Any, n: int) -> Any:
    import numpy as np

    return np.convolve(x, np.ones(n) / n, mode="same")


def _batch_mean(x: Any, dt: float) -> tuple[float, float]:
    import numpy as np

    size = max(1, int(BATCH_S / dt))
    n = len(x) // size
    if n < 2:
        return float(np.mean(x)), float(np.std(x))
    means = x[: n * size].reshape(n, size).mean(axis=1)
    return float(np.mean(x)), float(np.std(means, ddof=1) / math.sqrt(n))


# -- the fin excitation ------------------------------------------------------------------------------

def fit_fin(m: Motion, *, inertia_kg_m2: float, speed_m_s: float, servo_rate_dps: float,
            inertia_rel_se: float = 0.0) -> Identified:
    """b / I, c / I and K / I at speed from the response to the fins as the servo moved them; the delay and
    the servo's pulse phase by a scan, then instrumental variables from the excitation.

    `servo_rate_dps`: the servo's slew rate (fins.servo_rate_dps). The fit models the servo's pulses and its
    slew (hpsctl.core.servo), so the delay it reports is the loop's, not the slew's lag at a chirp's fast end."""
    import numpy as np
    from scipy.optimize import minimize_scalar

    excited = np.isfinite(m.excite_rad) & (np.abs(np.nan_to_num(m.excite_rad)) > 1e-6)
    if not np.any(excited):
        raise TestNeeds("this log has no excitation: a fin test needs a run at speed with --excite "
                        "(e.g. chirp:0.2-5Hz:8deg:60s)")
    t0, t1 = float(m.cmd_t_s[excited][0]), float(m.cmd_t_s[excited][-1]) + 2.0
    if t1 - t0 < 10.0:
        raise TestNeeds(f"the excitation lasted {t1 - t0 - 2:.0f} s: a fin test needs at least 10 s (30-60 "
                        "recommended)")
    during = (m.cmd_t_s >= t0) & (m.cmd_t_s <= t1)
    sat = float(np.mean(m.saturated[during]))
    if sat > SATURATED_FRACTION:
        raise TestNeeds(f"the fins were at their limit for {100 * sat:.0f} % of the excitation: a fin test "
                        "needs them in their linear range; lower the amplitude")
    sel = (m.t_s >= t0) & (m.t_s <= t1)
    t = m.t_s[sel]
    dt = float(t[1] - t[0])
    rate = m.rate_rad_s[sel]
    roll = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * dt)])  # the gyro's: no accel error
    tn = (t - t.mean()) / max(t[-1] - t[0], 1e-9)
    # A central difference is exactly the mean of the derivative over [t - dt, t + dt]: so every other term of
    # the equation is that same mean (Simpson's weights on the samples, in closed form for the fins), where
    # taking the terms at t reads a 5 Hz acceleration 1.5 % low against them.
    p, x = _smooth(rate, dt), _smooth(roll, dt)
    y = np.gradient(p, dt)
    p, x = _window_mean(p), _window_mean(x)
    excite = np.nan_to_num(m.excite_rad)
    nuisance = [np.ones_like(t), tn, tn * tn]  # the gyro's remaining bias, integrated
    slew_rad_s = servo_rate_dps * DEG

    def fin(values: Any, phase_s: float, delay_s: float, rate_rad_s: float) -> Any:
        track = servo_track(m.cmd_t_s, values, pulse_phase_s=phase_s, delay_s=delay_s, rate_rad_s=rate_rad_s,
                            span_s=(float(t[0]) - 2 * dt, float(t[-1]) + 2 * dt))
        return _smooth(servo_mean(track, t, 2 * dt), dt)

    # The scans change only the fins' column: the others are projected out once, and each candidate costs
    # one more column's projection instead of a least-squares solve.
    q, _ = np.linalg.qr(np.column_stack([-p, -x, *nuisance]))
    y_rest = y - q @ (q.T @ y)

    def ssr(f: Any) -> float:
        f_rest = f - q @ (q.T @ f)
        return float(y_rest @ y_rest - (f_rest @ y_rest) ** 2 / (f_rest @ f_rest))

    def held(tau: float) -> Any:
        return _smooth(_hold(m.cmd_t_s, m.delta_rad, t - tau), dt)

    def design(phase_s: float, delay_s: float) -> Any:
        return np.column_stack([-p, -x, fin(m.delta_rad, phase_s, delay_s, slew_rad_s), *nuisance])

    def iv(a: Any, e_held: Any) -> tuple[Any, Any]:
        """The instrumental-variable estimate: the instruments are the model's own response to the excitation
        alone, which the random moments on the hull do not touch."""
        theta = np.linalg.lstsq(a, y, rcond=None)[0]
        for _ in range(3):
            a1, w2, beta = (float(v) for v in theta[:3])
            xe = _response(beta, max(a1, 1e-6), max(w2, 1e-6), e_held, dt)
            pe = np.gradient(xe, dt)
            z = np.column_stack([-_smooth(pe, dt), -_smooth(xe, dt), e_held, *nuisance])
            theta = np.linalg.solve(z.T @ a, z.T @ y)
        return theta, z

    # The delay as if the servo were a pure delay, coarsely; then the servo's pulse phase and the delay before
    # it, near that (the pulses add half a pulse period and up to one of the host's periods on top). The delay
    # only picks which command a pulse takes, so it is a scan; the phase moves the fins continuously.
    grid = np.arange(0.0, MAX_DELAY_S, 0.005)
    coarse = float(grid[int(np.argmin([ssr(held(g)) for g in grid]))])
    phases = np.arange(0.0, SERVO_PERIOD_S, 0.002)
    delays = np.arange(max(0.0, coarse - SERVO_PERIOD_S - 2 * m.period_s), coarse + 0.0051, 0.0025)
    _, phase, tau = min((ssr(fin(m.delta_rad, ph, de, slew_rad_s)), float(ph), float(de)) for ph in phases
                         for de in delays)
    # Least squares lets the random moments pull the phase and delay (and through them the damping, 3 % at
    # 5 deg); so they are found again with the other terms at the instrumental-variable estimate, where only
    # the fins' own column is left to fit, which the open-loop excitation alone sets.
    def fin_ssr(phase_s: float, delay_s: float, rest: Any) -> float:
        f = fin(m.delta_rad, phase_s, delay_s, slew_rad_s)
        r = rest - (f @ rest) / (f @ f) * f
        return float(r @ r)

    for _ in range(2):
        a = design(phase, tau)
        theta, _ = iv(a, fin(excite, phase, tau, math.inf))
        rest = y - np.delete(a, 2, axis=1) @ np.delete(theta, 2)
        _, phase, tau = min((fin_ssr(ph, de, rest), float(ph), float(de))
                            for ph in phase + np.arange(-0.003, 0.0031, 0.001)
                            for de in tau + np.arange(-0.01, 0.0101, 0.0025) if de >= 0.0)
        phase = float(minimize_scalar(fin_ssr, bounds=(phase - 0.001, phase + 0.001), args=(tau, rest),
                                      method="bounded", options={"xatol": 1e-4}).x)
    a = design(phase, tau)
    e_held = fin(excite, phase, tau, math.inf)
    d_held = a[:, 2]
    theta, z = iv(a, e_held)
    # the delay's column, linearised at the estimate (d/dtau of beta delta(t - tau)), for its interval
    beta = float(theta[2])
    g = -beta * np.gradient(d_held, dt)
    ga = np.column_stack([a, -g])
    gz = np.column_stack([z, -beta * np.gradient(e_held, dt)])
    resid = y - a @ theta
    cov, n_eff = _iv_cov(gz, ga, resid, [slice(0, len(y))])
    se = np.sqrt(np.diag(cov))
    a1, w2 = float(theta[0]), float(theta[1])
    dof = n_eff - ga.shape[1]
    inertia = inertia_kg_m2
    b = beta * inertia
    c = a1 * inertia
    # a sample to the fin: the sample's age at the tick that used it (from the log), then the command's age
    # at the fin, from that tick through the pulse that took it to the middle of that pulse's hold
    held_s = servo_track(m.cmd_t_s, m.delta_rad, pulse_phase_s=phase, delay_s=tau, rate_rad_s=math.inf,
                         span_s=(float(t[0]), float(t[-1]))).mean_age_s()
    delay = held_s + m.sample_age_s
    est = {
        "fin_effectiveness_n_m_per_rad": estimate(b, abs(b) * math.hypot(se[2] / abs(beta), inertia_rel_se),
                                                  "N m/rad", dof),
        "roll_damping_n_m_s": estimate(c, abs(c) * math.hypot(se[0] / abs(a1), inertia_rel_se), "N m s/rad", dof),
        "loop_delay_s": estimate(delay, math.hypot(float(se[-1]), DELAY_MODEL_S), "s", dof),
        "stiffness_n_m_per_rad": estimate(w2 * inertia, abs(w2 * inertia) * math.hypot(se[1] / abs(w2),
                                                                                       inertia_rel_se),
                                          "N m/rad", dof),
        "speed_m_s": Estimate(speed_m_s, (speed_m_s, speed_m_s), "m/s"),
    }
    if not (b > 0 and c > 0):
        raise TestNeeds("the roll did not follow the fins (no positive fin effectiveness or damping found): a fin "
                        "test needs a run at speed with --excite, the fins in the water")
    model_p = _rate_model(a1, w2, beta, d_held, t)
    curve = Curve("roll rate", t - t0, np.degrees(rate), np.degrees(model_p), "deg/s")
    fit = float(np.sqrt(np.mean((rate - model_p) ** 2))) / DEG
    notes = (f"at {speed_m_s:g} m/s, with the inertia {inertia:.3g} kg m^2 (the config's, or the decay's)",
             f"delay: {m.sample_age_s * 1e3:.1f} ms from a sample to its tick, {held_s * 1e3:.1f} ms from a "
             f"command to the fins (the servo's 50 Hz pulses slewing at {servo_rate_dps:g} deg/s, modelled: "
             f"{tau * 1e3:.1f} ms to the board, "
             f"pulses at {phase * 1e3:.1f} ms on the log's clock)")
    return Identified("fin", est, fit, "deg/s", len(y), (curve,), notes)


def _response(beta: float, a1: float, w2: float, u: Any, dt: float) -> Any:
    """The roll of phi'' + a1 phi' + w2 phi = beta u from rest, u held over each sample (exact for that)."""
    from scipy.signal import cont2discrete, lfilter

    num, den, _ = cont2discrete(([beta], [1.0, a1, w2]), dt, method="zoh")
    return lfilter(num.ravel(), den, u)


def _rate_model(a1: float, w2: float, beta: float, d: Any, t: Any) -> Any:
    """The model's roll rate driven by the held commands from rest, for the plot."""
    import numpy as np
    from scipy.signal import lsim

    _, out, _ = lsim(([beta, 0.0], [1.0, a1, w2]), d, t - t[0])
    return np.asarray(out)
