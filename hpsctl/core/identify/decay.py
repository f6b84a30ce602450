"""The roll decay: held at a heel in still water and released, fins neutral; K / I and c2 / I from the free
response (see the package's docstring)."""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from typing import Any, NamedTuple

from hpsctl.core.identify.intervals import BATCH_S, effective_dof, iv_influence, with_prior
from hpsctl.core.identify.motion import Motion, clip_warnings, derivative, smooth
from hpsctl.core.identify.results import DEGENERATE_REL_SE, Curve, Estimate, Identified, TestNeeds, estimate
from hpsctl.core.imu import DEG, G0_M_S2

__all__ = [
    "QuadraticLaw",
    "Release",
    "find_release",
    "fit_decay",
]

MIN_RELEASE_DEG = 5.0
DECAY_SPAN_S = 25.0
MOVE_DPS = 3.0  # the hull is moving once its rate (less its median) passes this or a quarter of its peak
HANDS_CLEAR_S = 0.3  # after the hull got going the hands are off it: they let go over ~0.15 s
HOLD_S, HOLD_GAP_S = 1.2, 0.3  # the hold: from HOLD_S to HOLD_GAP_S before the hull got going
HOLD_RATE_DPS, HOLD_SPREAD_DEG = 2.0, 2.0  # still: the rate varies less than this (rms), the roll spans less
RELEASE_BAND_DEG = 0.1  # the release is where the roll leaves the hold's band (this, or 3x the hands' wobble)
UNCALIBRATED_DPS = 1.0  # a roll rate this far off zero with the hull held still: the gyro is not calibrated
SHARED_OFFSET_LEVEL = 0.99  # the releases' gyro offsets are read together unless they disagree past this quantile



class QuadraticLaw(NamedTuple):
    """A still-water quadratic damping that depends on how far the hull swings: B2(A), N m s^2/rad^2, tabulated on
    amplitudes (rad, rising). A fin swinging in still water meets the wake it shed half a swing before, so its drag
    coefficient follows the Keulegan-Carpenter number (2 pi r A / c at radius r) as KC^(-1/3) (Graham 1980): the
    shape is known from the fins' size and the drag law, its level is what the decay measures."""

    amplitude_rad: tuple[float, ...]
    n_m_s2: tuple[float, ...]

    def at(self, amplitude_rad: Any) -> Any:
        """B2 at these amplitudes (held at the table's ends beyond them)."""
        import numpy as np

        return np.interp(amplitude_rad, self.amplitude_rad, self.n_m_s2)

    def at_one(self, amplitude_rad: float) -> float:
        """B2 at one amplitude, as `at` gives it, without numpy's per-call cost (the free response's integrator
        asks for it at every step)."""
        xs, ys = self.amplitude_rad, self.n_m_s2
        if amplitude_rad <= xs[0]:
            return ys[0]
        if amplitude_rad >= xs[-1]:
            return ys[-1]
        k = bisect.bisect_right(xs, amplitude_rad)
        return ys[k - 1] + (ys[k] - ys[k - 1]) * (amplitude_rad - xs[k - 1]) / (xs[k] - xs[k - 1])


class _Shape(NamedTuple):
    """The quadratic damping's factor B2(A) / B2(reference) for one release, A the swing's amplitude about its rest
    as an oscillation at omega_n has it."""

    law: QuadraticLaw
    at_reference: float
    rest_rad: float
    omega_n: float

    def many(self, x: Any, p: Any) -> Any:
        import numpy as np

        return self.law.at(np.hypot(x - self.rest_rad, p / self.omega_n)) / self.at_reference

    def one(self, x: float, p: float) -> float:
        return self.law.at_one(math.hypot(x - self.rest_rad, p / self.omega_n)) / self.at_reference


class Release(NamedTuple):
    """One release's free roll, from the moment the hands were clear: the gyro's rate with its offset taken out,
    and the roll integrated from it (placed on the station's roll over the window)."""

    t_s: Any
    roll_rad: Any
    rate_rad_s: Any
    released_at_s: float  # where the hull left the held angle
    start_s: float  # the fit's start: HANDS_CLEAR_S after the hull got going
    held_rad: float
    bias_rad_s: float  # the roll rate's offset at the release, taken out: the calibrated gyro's (the station's rate's
    # where the motion has no gyro)
    free_s: float  # free roll logged after the release
    bias_se_rad_s: float = math.nan  # the gyro's offset's standard error, as its noise sets it (nan: no gyro)


def find_release(m: Motion, gyro_offset_rad_s: float | None = None) -> Release:
    """The release: where the hull, held still at a heel, got going, and the hold before it.

    Hands wobble (a tenth of a degree or two) and take a moment to let go: the hold is judged by how much the
    rate varies (not by its mean, which an uncalibrated gyro offsets), the release is placed where the roll
    leaves the hold's band, and the fit starts once the hands are clear, from the state measured there.
    `gyro_offset_rad_s`: the gyro's offset where it is known (the session's releases read together), else
    read from this one."""
    import numpy as np

    t, roll, rate = m.t_s, m.roll_rad, m.rate_rad_s
    centred = rate - float(np.median(rate))  # a gyro's offset moves every sample alike
    lean = np.abs(roll)
    # the heel before the first fast motion: the first swing past a listing hull's rest can lean further
    fast = np.nonzero(np.abs(centred) > max(MOVE_DPS * DEG, 0.25 * float(np.max(np.abs(centred)))))[0]
    k0 = int(np.argmax(lean[: max(1, int(fast[0]) if len(fast) else len(lean) * 3 // 4)]))
    if lean[k0] < MIN_RELEASE_DEG * DEG:
        raise TestNeeds(f"the largest heel was {lean[k0] / DEG:.1f} deg: a decay test needs the hull held at "
                        "10-15 deg and released (at least 5)")
    after = np.abs(centred[k0:])
    moving = np.nonzero(after > max(MOVE_DPS * DEG, 0.25 * float(np.max(after))))[0]
    if not len(moving):
        raise TestNeeds("the hull was heeled but never released: a decay test needs it let go")
    k_move = k0 + int(moving[0])
    hold = (t >= t[k_move] - HOLD_S) & (t <= t[k_move] - HOLD_GAP_S)
    if hold.sum() < 5:
        raise TestNeeds(f"the log starts {t[k_move] - t[0]:.1f} s before the hull moved: a decay test needs the "
                        "hull held still for a second or two, logged, before the release")
    th, xh, ph = t[hold], roll[hold], rate[hold]
    slope, x_mid = np.polyfit(th - th.mean(), xh, 1)
    wobble_rad = float(np.std(xh - (x_mid + slope * (th - th.mean()))))
    if float(np.std(ph)) > HOLD_RATE_DPS * DEG or float(np.ptp(xh)) > HOLD_SPREAD_DEG * DEG:
        raise TestNeeds("the hull was not held still before it moved (it swung by "
                        f"{float(np.ptp(xh)) / DEG:.1f} deg): a decay test needs the hull held at 10-15 deg, still "
                        "for a moment, then released")
    held = float(x_mid)
    if abs(held) < MIN_RELEASE_DEG * DEG:
        raise TestNeeds(f"the hull moved from {held / DEG:.1f} deg: a decay test needs the hull held at 10-15 deg "
                        "and released (at least 5)")
    # back from where it got going to where it left the hold's band
    band = max(RELEASE_BAND_DEG * DEG, 3.0 * wobble_rad)
    k_rel = k_move
    while k_rel > 0 and t[k_rel - 1] > th[-1] and abs(roll[k_rel - 1] - held) > band:
        k_rel -= 1
    released_at = float(t[k_rel])
    window = (t >= th[0]) & (t <= released_at + DECAY_SPAN_S)
    tw, xw = t[window], roll[window]
    # The rate's offset: d/dt (the rate's integral less the roll) over the window.
    dt = float(t[1] - t[0])
    tau = tw - released_at
    bias_se = math.nan
    if m.gyro_rate_rad_s is None or m.accel_roll_rad is None:
        # the station's rate against its roll: a slow parabola (its bias estimate still settling)
        pw = rate[window]
        drift = np.polyder(np.polyfit(tau, _turned(pw, dt) - xw, 2))
    else:
        # The gyro's own offset (before the station's bias estimate, which moves as its filter learns through the
        # swing) is the board's constant: a line, read against the accelerometer's roll, whose errors do not
        # follow the swing as the filtered roll's do (its lag, the lever arm's residue) but for a scale (an
        # accelerometer's offset across the roll axis, its scale errors: a share of the roll, fitted beside).
        pw, seen = m.gyro_rate_rad_s[window], m.accel_roll_rad[window]
        columns = np.column_stack([tau, np.ones_like(tau), seen])
        drift = np.linalg.lstsq(columns, _turned(pw, dt) - seen, rcond=None)[0][:1]
        # its noise: the integral of the gyro's white noise walks, and a line's slope through a walk of D t
        # over T has the variance 6 D / (5 T), D the noise's variance per sample times the sample's length
        noise_var = 0.5 * float(np.var(np.diff(m.gyro_rate_rad_s[hold])))
        bias_se = math.sqrt(1.2 * noise_var * dt / float(tau[-1] - tau[0]))
        if gyro_offset_rad_s is not None:
            drift = np.array([gyro_offset_rad_s])
    bias = np.polyval(drift, tau)
    p = pw - bias
    x = _turned(p, dt)
    x += float(np.mean(xw - x))  # the gyro's roll, placed on the station's (its lever-arm errors average out)
    start = float(t[k_move]) + HANDS_CLEAR_S
    sel = tw >= start
    return Release(tw[sel], x[sel], p[sel], released_at, float(tw[sel][0]), held, float(drift[-1]),
                   float(t[-1]) - released_at, bias_se)


def _turned(rate: Any, dt: float) -> Any:
    """The rate's integral from its first sample (the trapezoid)."""
    import numpy as np

    return np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * dt)])


def _free_response(a2: float, w2: float, a1: float, bias: float, r: Release,
                   shape: _Shape | None = None) -> tuple[Any, Any]:
    """The model's roll from the state measured where the fit starts (the smoothed roll and rate there); `shape`:
    the quadratic damping's factor at (roll, rate), 1 without a law."""
    import numpy as np
    from scipy.integrate import solve_ivp

    def f(_: float, y: Any) -> tuple[float, float]:
        quad = a2 if shape is None else a2 * shape.one(float(y[0]), float(y[1]))
        return y[1], -a1 * y[1] - quad * y[1] * abs(y[1]) - w2 * math.sin(y[0]) + bias

    dt = float(r.t_s[1] - r.t_s[0])
    x0, p0 = float(smooth(r.roll_rad, dt)[0]), float(smooth(r.rate_rad_s, dt)[0])
    out = solve_ivp(f, (float(r.t_s[0]), float(r.t_s[-1])), (x0, p0), t_eval=r.t_s, rtol=1e-6, atol=1e-9,
                    method="LSODA")
    if not out.success or out.y.shape[1] != len(r.t_s):
        return np.zeros_like(r.t_s), np.zeros_like(r.t_s)
    return out.y[0], out.y[1]


class _DecaySetup(NamedTuple):
    """What the decay's regression holds fixed: K (given GM) or I, and the linear damping, held or fitted."""

    stiffness: float | None
    inertia: float | None
    c_held: float
    free_linear: bool
    n: int
    law: QuadraticLaw | None = None
    reference_rad: float = 0.0  # a2 is the quadratic damping over I at this amplitude (with a law)

    @property
    def first_bias(self) -> int:
        """theta: a2, w2, (a1 when fitted), then each release's constant moment."""
        return 3 if self.free_linear else 2

    def a1(self, theta: Any) -> float:
        """c / I at theta: fitted, or from the held c (with K known, c / I = (c / K) w2)."""
        if self.free_linear:
            return max(0.0, float(theta[2]))
        if self.stiffness is not None:
            return self.c_held * float(theta[1]) / self.stiffness
        return self.c_held / float(self.inertia or 1.0)

    def shape(self, theta: Any, j: int) -> _Shape | None:
        """The law's factor for release j at theta: its rest from its constant moment over K / I, omega_n from
        K / I; None without a law."""
        law = self.law
        if law is None:
            return None
        w2 = max(float(theta[1]), 1e-9)
        rest = math.asin(max(-1.0, min(1.0, float(theta[self.first_bias + j]) / w2)))
        return _Shape(law, law.at_one(self.reference_rad), rest, math.sqrt(w2))


def fit_decay(motions: Sequence[Motion], *, mass_kg: float, linear_damping_n_m_s: float,
              linear_damping_sd_n_m_s: float | None = None, metacentric_height_m: float | None = None,
              inertia_kg_m2: float | None = None, gm_rel_se: float = 0.0,
              quadratic_law: QuadraticLaw | None = None) -> Identified:
    """The free roll after one release per motion, fitted jointly. Give GM (then I is found) or I (then GM).

    `linear_damping_n_m_s`: the hull's linear damping at rest, taken as known; with `linear_damping_sd_n_m_s` it
    is fitted beside the quadratic instead, with that as what was known before (a prior of that standard
    deviation, combined with the fit's own estimate): the decay's amplitude falling from 15 to 3 deg tells the two
    apart (the quadratic's share of each swing's loss shrinks with the amplitude, the linear one's does not) where
    the random moments are small, and the prior holds the linear term where they are not.
    `gm_rel_se`: the relative standard error of the given GM (from an inclining test), carried into I's.
    `quadratic_law`: the still-water quadratic damping's dependence on the amplitude (the fins' Keulegan-Carpenter
    drag), whose level is fitted: the estimate is then B2 at the releases' amplitude, and `still_water_drag_scale`
    the level over the law's."""
    if (metacentric_height_m is None) == (inertia_kg_m2 is None):
        raise ValueError("give the metacentric height or the inertia")
    import numpy as np

    releases, doubts = _releases_and_offset_doubts(motions)
    setup = _DecaySetup(None if metacentric_height_m is None else mass_kg * G0_M_S2 * metacentric_height_m,
                        inertia_kg_m2, linear_damping_n_m_s, linear_damping_sd_n_m_s is not None, len(releases),
                        quadratic_law, float(np.mean([abs(r.held_rad) for r in releases])))
    theta, cov, influence = _decay_regression(releases, setup)
    cov = cov + _offset_cov(motions, releases, doubts, setup, theta)
    floored = False
    if setup.free_linear and float(theta[1]) > 0:
        prior_free = cov
        theta, cov = with_prior(theta, cov, 2, linear_damping_n_m_s, float(linear_damping_sd_n_m_s or 0.0),
                                 float(theta[1]) / setup.stiffness if setup.stiffness is not None
                                 else 1.0 / (inertia_kg_m2 or 1.0))
        # the update moves each batch's share as it moves the estimate: theta - gain (theta_2 - prior)
        gain = (prior_free[:, 2] - cov[:, 2]) / prior_free[2, 2]
        influence = influence - np.outer(influence[:, 2], gain)
        if float(theta[2]) < 0.0:
            # skin friction takes energy out: the most likely hull with c >= 0 is the one at c = 0, the rest moved
            # with it along their covariance; the interval stays the unconstrained one's (a little wider)
            theta = theta - cov[:, 2] / cov[2, 2] * float(theta[2])
            floored = True
    a2, w2 = float(theta[0]), float(theta[1])
    if not (w2 > 0 and a2 > 0):
        raise TestNeeds("the free roll does not fit a restoring hull (no oscillation found): a decay test needs "
                        "the hull released in still water with the fins neutral")
    se_w2 = math.sqrt(cov[1, 1])
    if se_w2 / w2 > DEGENERATE_REL_SE:
        raise TestNeeds(f"the fit is degenerate (the stiffness over the inertia is {w2:.3g} +- {1.96 * se_w2:.2g} "
                        "1/s^2): a decay test needs the hull released from 10-15 deg and logged for 20 s")
    spread = _Spread(cov, influence, len(influence) - len(theta))
    est, inertia, c = _decay_estimates(theta, spread, setup, mass_kg=mass_kg, gm_rel_se=gm_rel_se)
    # each release's amplitude from the hull's rest, not from level: a listing hull swings about its list, which
    # the release's constant moment (its bias term, over K / I) gives
    amp = float(np.mean([abs(r.held_rad - math.asin(max(-1.0, min(1.0, float(theta[setup.first_bias + j]) / w2))))
                         for j, r in enumerate(releases)]))
    factor = 1.0 if quadratic_law is None else float(quadratic_law.at(amp) / quadratic_law.at(setup.reference_rad))
    if quadratic_law is not None:  # B2 at the releases' amplitude (from their rest), and the law's level
        b2 = est["quadratic_damping_n_m_s2"]
        est["quadratic_damping_n_m_s2"] = Estimate(b2.value * factor, (b2.ci95[0] * factor, b2.ci95[1] * factor),
                                                   b2.unit, b2.se * factor)
        law_b2, at_amp = float(quadratic_law.at(amp)), est["quadratic_damping_n_m_s2"]
        est["still_water_drag_scale"] = Estimate(at_amp.value / law_b2,
                                                 (at_amp.ci95[0] / law_b2, at_amp.ci95[1] / law_b2), "",
                                                 at_amp.se / law_b2)
    est["damping_ratio"] = _damping_ratio(theta, spread, setup, amp, inertia=inertia, c=c, factor=factor)
    curves = []
    for j, r in enumerate(releases):
        xs, _ = _free_response(a2, w2, max(0.0, c) / inertia, float(theta[setup.first_bias + j]), r,
                               setup.shape(theta, j))
        curves.append(Curve(f"release {j + 1}", r.t_s - r.released_at_s, np.degrees(r.roll_rad), np.degrees(xs),
                            "deg"))
    fit_rms = float(np.sqrt(np.mean(np.concatenate([(c.data - c.model) ** 2 for c in curves]))))
    linear_note = (f"linear damping at rest fitted: {c:.3g} N m s/rad (the hull's skin friction; the fin test "
                   "gives the damping at speed)" + (": the swings put it below 0, so it is held at 0, the rest moved "
                                                   "with it" if floored else "") if setup.free_linear else
                   f"linear damping at rest taken as {c:g} N m s/rad (the config's vehicle.roll_damping_n_m_s)")
    notes = (linear_note,
             f"{setup.n} release(s) from {amp / DEG:.1f} deg on average; each fitted from {HANDS_CLEAR_S:g} s after "
             "the hull got going (hands clear), from the roll and rate measured there")
    samples = sum(len(r.t_s) for r in releases)
    return Identified("decay", est, fit_rms, "deg", samples, tuple(curves), notes,
                      _decay_warnings(motions, releases, 2 * math.pi / math.sqrt(w2)))


def _decay_release(m: Motion) -> Release:
    """One decay log's release, once its fins are known to have stayed neutral."""
    import numpy as np

    moved = m.cmd_t_s >= 0
    if np.any(np.abs(m.delta_rad[moved]) > 0.05 * DEG) or np.any(np.isfinite(m.excite_rad)):
        raise TestNeeds("the fins moved during this log: a decay test needs them neutral (run --open-loop, "
                        "without --excite)")
    return find_release(m)


def _decay_releases(motions: Sequence[Motion]) -> list[Release]:
    """Each log's release, the gyro's offset read from them together where their own agree within their noise:
    it is the board's constant, and each release alone reads it to about a millidegree per second, which the
    quadratic damping feels (a tenth of a percent per mdps). Where they disagree (a board that warmed, or was
    calibrated, between logs), each keeps its own."""
    return _releases_and_offset_doubts(motions)[0]


class _OffsetDoubt(NamedTuple):
    """A gyro offset that the releases `members` were read with, and its standard error."""

    members: tuple[int, ...]
    offset_rad_s: float
    sd_rad_s: float


def _releases_and_offset_doubts(motions: Sequence[Motion]) -> tuple[list[Release], list[_OffsetDoubt]]:
    """The releases (`_decay_releases`) and the doubt of the offsets they were read with. The releases' scatter
    beyond their noise (DerSimonian and Laird's between-release variance) is part of each one's doubt: the
    noise alone does not say how far an offset read against an uncalibrated accelerometer's roll can be off."""
    import numpy as np
    from scipy.stats import chi2

    releases = [_decay_release(m) for m in motions]
    se = np.array([r.bias_se_rad_s for r in releases])
    if not np.all(se > 0):  # nan (no gyro) is not > 0
        return releases, []
    k = len(releases)
    offsets, weights = np.array([r.bias_rad_s for r in releases]), 1.0 / se ** 2
    shared = float(np.sum(weights * offsets) / np.sum(weights))
    q = float(np.sum(weights * (offsets - shared) ** 2))
    spread = float(np.sum(weights) - np.sum(weights ** 2) / np.sum(weights))
    between = max(0.0, (q - (k - 1)) / spread) if k > 1 else 0.0
    doubt = se ** 2 + between
    if k < 2 or q > chi2.ppf(SHARED_OFFSET_LEVEL, k - 1):
        return releases, [_OffsetDoubt((j,), float(offsets[j]), math.sqrt(float(doubt[j]))) for j in range(k)]
    return ([find_release(m, shared) for m in motions],
            [_OffsetDoubt(tuple(range(k)), shared, math.sqrt(1.0 / float(np.sum(1.0 / doubt))))])


def _offset_cov(motions: Sequence[Motion], releases: Sequence[Release], doubts: Sequence[_OffsetDoubt],
                setup: _DecaySetup, theta: Any) -> Any:
    """theta's covariance from the offsets' doubt: each offset moved by its standard error, the releases read
    again with it and fitted again (the offset enters every sample's integrated roll, so its effect on the
    damping is not linear in the batches and the batches' spread does not see it)."""
    import numpy as np

    cov = np.zeros((len(theta), len(theta)))
    for d in doubts:
        moved = list(releases)
        for j in d.members:
            moved[j] = find_release(motions[j], d.offset_rad_s + d.sd_rad_s)
        step = _decay_regression(moved, setup)[0] - theta
        cov += np.outer(step, step)
    return cov


def _decay_regression(releases: Sequence[Release], setup: _DecaySetup) -> tuple[Any, Any, Any]:
    """theta (a2 = c2 / I, w2 = K / I, a1 = c / I if fitted, each release's constant moment over I), its
    covariance and each batch's share of its error (iv_influence): least squares seeds the instruments, the free
    response from each release's measured state. With a quadratic law its columns depend on theta (the swing's
    amplitude about each release's rest), so they are built again at each step."""
    import numpy as np

    def design(theta: Any | None) -> tuple[Any, Any, list[int]]:
        rows_a, rows_y = [], []
        for j, r in enumerate(releases):
            a, y = _decay_design(r, float(r.t_s[1] - r.t_s[0]), setup, j,
                                 None if theta is None else setup.shape(theta, j))
            rows_a.append(a)
            rows_y.append(y)
        return np.vstack(rows_a), np.concatenate(rows_y), [len(a) for a in rows_a]

    big_a, big_y, lengths = design(None)
    theta = np.linalg.lstsq(big_a, big_y, rcond=None)[0]  # the first guess seeds the instruments
    if setup.law is not None:
        big_a, big_y, _ = design(theta)
        theta = np.linalg.lstsq(big_a, big_y, rcond=None)[0]
    for _ in range(4):
        zs = []
        for j, r in enumerate(releases):
            shape = setup.shape(theta, j)
            xs, ps = _free_response(theta[0], theta[1], setup.a1(theta), theta[setup.first_bias + j], r, shape)
            zs.append(_decay_columns(xs, ps, setup, j, None if shape is None else shape.many(xs, ps)))
        big_z = np.vstack(zs)
        if setup.law is not None:
            big_a, big_y, _ = design(theta)
        theta = np.linalg.solve(big_z.T @ big_a, big_z.T @ big_y)
    resid = big_y - big_a @ theta
    bounds = np.cumsum([0, *lengths])
    segments = [slice(int(bounds[i]), int(bounds[i + 1])) for i in range(setup.n)]
    block = max(1, round(BATCH_S / float(releases[0].t_s[1] - releases[0].t_s[0])))
    influence = iv_influence(big_z, big_a, resid, segments, block, leverage_corrected=True)
    return theta, influence.T @ influence, influence


class _Spread(NamedTuple):
    """theta's covariance, each batch's share of its error and the batches' degrees of freedom."""

    cov: Any
    influence: Any
    batch_dof: float

    def dof(self, h: Any, known_var: float = 0.0) -> float:
        """The degrees of freedom of h'theta's variance (`known_var`: a part without sampling error, in the same
        units, such as GM's): the batches' count, or fewer where a few batches carry most of it. The linear damping's
        prior is known too: what the covariance holds beyond the batches' shares."""
        import numpy as np

        prior = float(h @ self.cov @ h) - float(np.sum((self.influence @ h) ** 2))
        return min(self.batch_dof, effective_dof(self.influence, h, known_var + max(0.0, prior)))


def _decay_estimates(theta: Any, spread: _Spread, setup: _DecaySetup, *, mass_kg: float,
                     gm_rel_se: float) -> tuple[dict[str, Estimate], float, float]:
    """Period, inertia (or GM), quadratic and (fitted) linear damping; and the inertia and c they rest on."""
    import numpy as np

    cov = spread.cov
    a2, w2 = float(theta[0]), float(theta[1])
    se_a2, se_w2 = math.sqrt(cov[0, 0]), math.sqrt(cov[1, 1])
    est: dict[str, Estimate] = {}
    period = 2 * math.pi / math.sqrt(w2)
    on_w2, on_a2 = np.zeros(len(theta)), np.zeros(len(theta))
    on_w2[1], on_a2[0] = 1.0 / w2, 1.0 / a2  # relative: d log w2, d log a2
    est["natural_period_s"] = estimate(period, 0.5 * period * se_w2 / w2, "s", spread.dof(on_w2))
    if setup.stiffness is not None:
        inertia = setup.stiffness / w2
        rel_i = math.hypot(se_w2 / w2, gm_rel_se)
        est["roll_inertia_kg_m2"] = estimate(inertia, inertia * rel_i, "kg m^2", spread.dof(on_w2, gm_rel_se ** 2))
        rho = cov[0, 1] / (se_a2 * se_w2)
        rel_c2 = math.sqrt(max(0.0, (se_a2 / a2) ** 2 + rel_i ** 2 - 2 * rho * (se_a2 / a2) * (se_w2 / w2)))
        dof_c2 = spread.dof(on_a2 - on_w2, gm_rel_se ** 2)
    else:
        inertia = float(setup.inertia)  # type: ignore[arg-type]
        gm = w2 * inertia / (mass_kg * G0_M_S2)
        est["metacentric_height_m"] = estimate(gm, gm * se_w2 / w2, "m", spread.dof(on_w2))
        est["roll_inertia_kg_m2"] = Estimate(inertia, (inertia, inertia), "kg m^2")
        rel_c2 = se_a2 / a2
        rel_i = 0.0
        dof_c2 = spread.dof(on_a2)
    c2 = a2 * inertia
    est["quadratic_damping_n_m_s2"] = estimate(c2, c2 * rel_c2, "N m s^2/rad^2", dof_c2)
    c = setup.c_held
    if setup.free_linear:
        a1 = float(theta[2])
        c = a1 * inertia
        on_a1 = np.zeros(len(theta))
        on_a1[2] = 1.0
        est["linear_damping_n_m_s"] = estimate(c, math.hypot(inertia * math.sqrt(cov[2, 2]), c * rel_i), "N m s/rad",
                                               spread.dof(on_a1))
    return est, inertia, c


def _damping_ratio(theta: Any, spread: _Spread, setup: _DecaySetup, amp: float, *, inertia: float,
                   c: float, factor: float = 1.0) -> Estimate:
    """The linear damping that takes out as much energy per cycle at the releases' amplitude, over the critical:
    zeta = c / (2 I wn) + 4 / (3 pi) amp c2 / I, in a1 = c / I and a2 = c2 / I whatever GM is (`factor`: the
    quadratic damping at amp over a2's, with a law)."""
    import numpy as np

    cov = spread.cov
    a2, w2 = float(theta[0]), float(theta[1])
    wn = math.sqrt(w2)
    quad_part = 4.0 / (3.0 * math.pi) * amp * factor
    grad = np.zeros(len(theta))
    if setup.free_linear:
        a1 = float(theta[2])
        zeta = a1 / (2.0 * wn) + quad_part * a2
        grad[0], grad[1], grad[2] = quad_part, -a1 / (4.0 * wn ** 3), 1.0 / (2.0 * wn)
        return estimate(zeta, math.sqrt(max(0.0, float(grad @ cov @ grad))), "", spread.dof(grad))
    stiffness = w2 * inertia
    zeta = (c + 8.0 / (3.0 * math.pi) * wn * amp * factor * a2 * inertia) / (2.0 * math.sqrt(stiffness * inertia))
    grad[0] = quad_part
    return estimate(zeta, quad_part * math.sqrt(cov[0, 0]), "", spread.dof(grad))



def _decay_warnings(motions: Sequence[Motion], releases: Sequence[Release], period_s: float) -> tuple[str, ...]:
    warnings = [w for m in motions for w in clip_warnings(m)]
    for j, r in enumerate(releases):
        which = f"release {j + 1}" if len(releases) > 1 else "the release"
        if r.free_s < period_s:
            warnings.append(f"{which} has {r.free_s:.1f} s of free roll, less than one period ({period_s:.1f} s): "
                            "log 20 s after each release")
        if abs(r.bias_rad_s) > UNCALIBRATED_DPS * DEG:
            warnings.append(f"{which}: the roll rate read {r.bias_rad_s / DEG:+.1f} deg/s with the hull held still: "
                            "the gyro is not calibrated (run hpsctl calibrate on the board); the fit took the offset "
                            "out")
    return tuple(warnings)


def _decay_columns(x: Any, p: Any, setup: _DecaySetup, j: int, quad_factor: Any = None) -> Any:
    """The regression's columns at (roll, rate); `quad_factor`: the quadratic law's B2(A) / B2(reference) there."""
    import numpy as np

    biases = np.zeros((len(x), setup.n))
    biases[:, j] = 1.0
    quad = -p * np.abs(p) * (1.0 if quad_factor is None else quad_factor)
    if setup.free_linear:
        return np.column_stack([quad, -np.sin(x), -p, biases])
    stiffness, c = setup.stiffness, setup.c_held
    restoring = -(np.sin(x) + (c / stiffness) * p) if stiffness is not None else -np.sin(x)
    return np.column_stack([quad, restoring, biases])


def _decay_design(r: Release, dt: float, setup: _DecaySetup, j: int, shape: _Shape | None) -> tuple[Any, Any]:
    x, p = smooth(r.roll_rad, dt), smooth(r.rate_rad_s, dt)
    accel = derivative(r.rate_rad_s, dt)
    known_linear = setup.stiffness is None and not setup.free_linear
    y = accel + (setup.c_held / float(setup.inertia or 1.0)) * p if known_linear else accel
    return _decay_columns(x, p, setup, j, None if shape is None else shape.many(x, p)), y
