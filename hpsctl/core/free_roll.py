"""The free-roll period and damping ratio of a vehicle, fitted from its roll after a release.

Held at a lean (by divers, or by the simulator) and let go with the fins
neutral, a hull's roll follows phi'' + 2 zeta wn phi' + wn^2 (phi - mean) = 0
from rest. Fitting that response, and the release time (and the gyro's
remaining bias) with it, to the
recorded roll and roll rate gives the two numbers `hpsctl analyze`
predicts (natural_period_s = 2 pi / wn, damping_ratio = zeta), so a pool
test confirms or corrects the model. Under- and overdamped responses fit
alike (the characteristic equation's two roots, complex or real). Past
critical damping the roll alone shows one slow decay (c / K); the fast root
(c / I), and with it the period, shows in how quickly the rate builds up
after the release, so the rate is fitted too.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

__all__ = ["FreeRoll", "NoRelease", "fit_free_roll"]

MIN_RELEASE_DEG = 3.0  # below this the release is lost in the noise
FIT_SPAN_S = 30.0
MIN_SAMPLES = 50


@dataclass(frozen=True)
class FreeRoll:
    """A release's fit: natural period, damping ratio, the heel it was let go from and when, and the fit's residual."""
    natural_period_s: float
    damping_ratio: float
    release_deg: float
    released_at_s: float
    residual_rms_deg: float
    samples: int

    def as_dict(self) -> dict[str, float | int]:
        """The fit as `--json` and the log's event give it."""
        return {"natural_period_s": self.natural_period_s, "damping_ratio": self.damping_ratio,
                "release_deg": self.release_deg, "released_at_s": self.released_at_s,
                "residual_rms_deg": self.residual_rms_deg, "samples": self.samples}


class NoRelease(ValueError):
    """The roll never left level far enough to fit a free response."""


def fit_free_roll(t_s: Sequence[float], roll_deg: Sequence[float], rate_dps: Sequence[float]) -> FreeRoll:
    """Fit from the first sample to 30 s after the release."""
    import numpy as np
    from scipy.optimize import least_squares

    t = np.asarray(t_s, dtype=float)
    x = np.asarray(roll_deg, dtype=float)
    rate = np.asarray(rate_dps, dtype=float)
    keep = np.isfinite(t) & np.isfinite(x) & np.isfinite(rate)
    t, x, rate = t[keep], x[keep], rate[keep]
    if len(t) < MIN_SAMPLES:
        raise NoRelease(f"{len(t)} samples: too few to fit")
    first = x[: max(1, len(x) // 2)]
    k0 = int(np.argmax(np.abs(first)))
    release = float(x[k0])
    if abs(release) < MIN_RELEASE_DEG:
        raise NoRelease(f"the largest lean was {abs(release):.1f} deg (at least {MIN_RELEASE_DEG:g} to fit)")
    # where the rate first gets going: a first guess at the release
    moving = np.nonzero(np.abs(rate) > 0.25 * np.max(np.abs(rate)))[0]
    guess_release = float(t[max(0, int(moving[0]) - 1)]) if len(moving) else float(t[k0])
    sel = t <= guess_release + FIT_SPAN_S
    t, x, rate = t[sel], x[sel], rate[sel]
    span = float(t[-1] - t[0])

    def response(params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        wn, zeta, x0, t_release, mean, rate_bias = params
        if abs(zeta - 1.0) < 1e-6:  # the two roots merge at critical damping: step off it
            zeta = 1.0 + 1e-6
        root = wn * np.sqrt(complex(zeta * zeta - 1.0))
        l1, l2 = -zeta * wn + root, -zeta * wn - root
        tau = np.maximum(t - t_release, 0.0)
        # from rest: c1 + c2 = 1, l1 c1 + l2 c2 = 0
        c1, c2 = -l2 / (l1 - l2), l1 / (l1 - l2)
        e1, e2 = c1 * np.exp(l1 * tau), c2 * np.exp(l2 * tau)
        a = x0 - mean
        return mean + a * np.real(e1 + e2), a * np.real(l1 * e1 + l2 * e2) * (t > t_release) + rate_bias

    # the rate weighted so that its swing counts as much as the roll's
    rate_weight = float(np.ptp(x)) / max(float(np.ptp(rate)), 1e-6)

    def residual(params: np.ndarray) -> np.ndarray:
        roll_fit, rate_fit = response(params)
        return np.concatenate([roll_fit - x, (rate_fit - rate) * rate_weight])

    guess_wn, guess_zeta = _regression_guess(t, x, rate, guess_release)
    best = None
    lo = [1e-3, 0.0, -180.0, float(t[0]) - span, -90.0, -100.0]
    hi = [1e3, 50.0, 180.0, float(t[-1]), 90.0, 100.0]
    for wn0, zeta0 in ((guess_wn, guess_zeta), (guess_wn, 0.3), (guess_wn, 3.0), (2.0 * guess_wn, guess_zeta),
                       (0.5 * guess_wn, guess_zeta)):
        still = rate[: max(1, int(np.searchsorted(t, guess_release)))]  # before the release: the gyro's bias
        start = [wn0, min(max(zeta0, 0.01), 49.0), release, min(max(guess_release, lo[3] + 1e-6), hi[3] - 1e-6),
                 float(x[-1]), float(np.median(still))]
        r = least_squares(residual, start, bounds=(lo, hi), x_scale="jac")
        if best is None or r.cost < best.cost:
            best = r
    assert best is not None
    wn, zeta, x0, t_release, _, _ = (float(v) for v in best.x)
    resid = float(np.sqrt(np.mean((response(best.x)[0] - x) ** 2)))
    return FreeRoll(2 * math.pi / wn, zeta, x0, t_release, resid, len(t))


def _regression_guess(t: Any, x: Any, rate: Any, released_at_s: float) -> tuple[float, float]:
    """wn and zeta from phi'' = -2 zeta wn phi' - wn^2 phi + c, by linear least squares after the release.

    phi'' is the smoothed derivative of the measured rate: noisy, but the
    regression averages over thousands of samples, and it only seeds the fit.
    """
    import numpy as np
    from scipy.signal import savgol_filter

    sel = t > released_at_s
    if sel.sum() < MIN_SAMPLES:
        return 2.0, 0.7
    tt, xx, rr = t[sel], np.radians(x[sel]), np.radians(rate[sel])
    dt = float(np.median(np.diff(tt)))
    window = max(5, int(0.1 / max(dt, 1e-4)) | 1)
    accel = savgol_filter(rr, window, 2, deriv=1, delta=dt) if len(rr) > window else np.gradient(rr, tt)
    design = np.column_stack([-rr, -xx, np.ones_like(xx)])
    (b, a, _), *_ = np.linalg.lstsq(design, accel, rcond=None)
    if not (a > 0 and b > 0):
        return 2.0, 0.7
    wn = math.sqrt(a)
    return wn, b / (2 * wn)
