"""The inclining test: a weight moved across in still water; GM from the steady heel before and after."""

from __future__ import annotations

import math
from typing import Any, NamedTuple

from hpsctl.core.identify.intervals import BATCH_S, batch_mean, iv_cov
from hpsctl.core.identify.motion import Motion, clip_warnings
from hpsctl.core.identify.results import Curve, Identified, TestNeeds, estimate
from hpsctl.core.imu import DEG

__all__ = [
    "ACCEL_CALIBRATED_TAN_REL_SE",
    "ACCEL_UNCALIBRATED_TAN_REL_SE",
    "Shift",
    "find_shift",
    "fit_incline",
]

INCLINE_SETTLE_S = 8.0  # excluded after the shift: the hull swings and settles
INCLINE_MIN_STEADY_S = 5.0
# What the accelerometer's own errors leave in tan(phi1) - tan(phi0), relative (one standard deviation): the heel
# is atan(f_y / f_z), so a z offset o_z reads the change o_z / g off and a y-to-z scale ratio s reads it s - 1
# off, the same on both sides of the move, which no stretch of the log can show. Uncalibrated: the LSM6DS3's
# zero-g offset (+-40 mg typical, datasheet DocID026899 table 3), taken as 20 mg, and each axis's sensitivity
# within 1 % (assumed); calibrated (hpsctl calibrate's six faces): 3 mg and 0.3 % (assumed).
ACCEL_UNCALIBRATED_TAN_REL_SE = math.hypot(0.020, 0.01 * math.sqrt(2.0))
ACCEL_CALIBRATED_TAN_REL_SE = math.hypot(0.003, 0.003 * math.sqrt(2.0))



class Shift(NamedTuple):
    """A weight moved across: the steady heel before and after it (with their standard errors)."""

    split: int  # the sample where it moved
    pre: Any
    post: Any
    heel0_rad: float
    se0_rad: float
    heel1_rad: float
    se1_rad: float


def find_shift(m: Motion) -> Shift:
    """The weight's move: where the mean heel before and the mean heel after differ most (one change point)."""
    import numpy as np

    t, roll = m.t_s, m.roll_rad
    dt = float(t[1] - t[0])
    smooth = _running_mean(roll, max(1, int(2.0 / dt)))
    lo, hi = int(INCLINE_MIN_STEADY_S / dt), len(t) - int((INCLINE_SETTLE_S + INCLINE_MIN_STEADY_S) / dt)
    if hi <= lo:
        raise TestNeeds(f"the log is {t[-1] - t[0]:.0f} s long: an inclining test needs at least "
                        f"{2 * INCLINE_MIN_STEADY_S + INCLINE_SETTLE_S:.0f} s (steady, the weight moved, steady "
                        "again)")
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
    (m0, se0), (m1, se1) = _settled_mean(pre, dt), _settled_mean(post, dt)
    noise = math.hypot(se0, se1)
    if abs(m1 - m0) < 5 * noise or abs(m1 - m0) < 0.3 * DEG:
        raise TestNeeds(f"the heel changed by {abs(m1 - m0) / DEG:.2f} deg (noise {noise / DEG:.2f}): an "
                        "inclining test needs a weight moved across far enough to heel the hull 2-4 deg")
    return Shift(split, pre, post, m0, se0, m1, se1)


def fit_incline(m: Motion, *, weight_kg: float, shift_m: float, mass_kg: float,
                accel_tan_rel_se: float = 0.0) -> Identified:
    """GM = w d / (m (tan phi1 - tan phi0)) from the steady heel before and after the weight moved.

    `accel_tan_rel_se`: the accelerometer's calibration error in the heel change, relative (one standard
    deviation: ACCEL_UNCALIBRATED_TAN_REL_SE or ACCEL_CALIBRATED_TAN_REL_SE), carried into GM's interval beside
    the heel's noise."""
    import numpy as np

    if np.any(np.abs(m.delta_rad) > 0.05 * DEG) or np.any(np.isfinite(m.excite_rad)):
        raise TestNeeds("the fins moved during this log: an inclining test needs them neutral (run --open-loop)")
    s = find_shift(m)
    t, roll = m.t_s, m.roll_rad
    dt = float(t[1] - t[0])
    m0, se0, m1, se1 = s.heel0_rad, s.se0_rad, s.heel1_rad, s.se1_rad
    dtan = math.tan(m1) - math.tan(m0)
    noise = math.hypot(se0, se1)
    moment = weight_kg * shift_m
    if dtan * moment <= 0:
        raise TestNeeds("the hull heeled the other way from the weight: --shift-m is positive for a move to "
                        "starboard")
    gm = moment / (mass_kg * dtan)
    se_dtan = math.hypot(se0 / math.cos(m0) ** 2, se1 / math.cos(m1) ** 2)
    n_batches = (len(s.pre) + len(s.post)) * dt / BATCH_S
    est = {"metacentric_height_m": estimate(gm, gm * math.hypot(se_dtan / abs(dtan), accel_tan_rel_se), "m",
                                            n_batches - 2),
           "heel_change_deg": estimate((m1 - m0) / DEG, noise / DEG, "deg", n_batches - 2)}
    model = np.where(np.arange(len(t)) < s.split, m0, m1)
    resid = float(np.sqrt(np.mean(np.concatenate([s.pre - m0, s.post - m1]) ** 2))) / DEG
    curve = Curve("heel", t - t[0], np.degrees(roll), np.degrees(model), "deg")
    notes = (f"weight {weight_kg:g} kg moved {shift_m:+g} m at {t[s.split] - t[0]:.1f} s; displacement "
             f"{mass_kg:g} kg",
             f"the accelerometer's calibration error in the heel change taken as +-{100 * accel_tan_rel_se:.1f} % "
             "(one standard deviation)")
    return Identified("incline", est, resid, "deg", len(s.pre) + len(s.post), (curve,), notes, clip_warnings(m))


def _running_mean(x: Any, n: int) -> Any:
    import numpy as np

    return np.convolve(x, np.ones(n) / n, mode="same")


def _settled_mean(x: Any, dt: float) -> tuple[float, float]:
    """The heel a still stretch settles to, with its standard error: its mean beside a decaying swing.

    A lightly damped hull is still swinging when the settling time is up (a 5.4 s period at a damping ratio of
    0.056 keeps 60 % of its swing after INCLINE_SETTLE_S): a window's plain mean takes its partial cycles, which
    read GM 2.9 % high on a clean independent draw with an interval of +-18 %. So the stretch is fitted as
    mean + e^(-s t) (A cos w t + B sin w t), w and s by a scan and a refinement, the rest by least squares; its
    standard error from batch means, as the other intervals."""
    import numpy as np
    from scipy.optimize import minimize

    t = np.arange(len(x)) * dt
    span = float(t[-1]) if len(t) > 1 else 0.0
    if span < 4.0:
        return batch_mean(x, dt)

    def design(w: float, s: float) -> Any:
        e = np.exp(-max(s, 0.0) * t)
        return np.column_stack([np.ones_like(t), e * np.cos(w * t), e * np.sin(w * t)])

    def ssr(v: Any) -> float:
        a = design(float(v[0]), float(v[1]))
        r = x - a @ np.linalg.lstsq(a, x, rcond=None)[0]
        return float(r @ r)

    # periods from 1 s to two thirds of the stretch: a slower swing is not told from a drift
    periods = np.geomspace(1.0, max(1.0, span / 1.5), 60)
    start = min(((2 * math.pi / p, s) for p in periods for s in (0.0, 0.03, 0.1, 0.3)), key=ssr)
    w, s_ = minimize(ssr, np.array(start), method="Nelder-Mead", options={"xatol": 1e-4, "fatol": 1e-12}).x
    a = design(float(w), float(s_))
    theta = np.linalg.lstsq(a, x, rcond=None)[0]
    cov, _ = iv_cov(a, a, x - a @ theta, [slice(0, len(x))], max(1, int(BATCH_S / dt)))
    # The random moments keep driving the hull near its own period, which the fitted swing absorbs within the
    # stretch: batch means of what is left held the truth 15 times in 20 on the independent simulator. The plain
    # mean's batch means, taken over the swing itself, carry that: the wider of the two is the interval.
    return float(theta[0]), max(math.sqrt(max(float(cov[0, 0]), 0.0)), batch_mean(x, dt)[1])
