"""The fin excitation at speed: b / I, c / I and K / I from the response to the fins as the servo moved them,
through the fins' lagging lift, and the loop's delay."""

from __future__ import annotations

import math
from typing import Any, NamedTuple

from hpsctl.core.config import FinConfig
from hpsctl.core.fin_lift import span_integral, wagner_lags
from hpsctl.core.identify.intervals import BATCH_S, effective_dof, iv_cov
from hpsctl.core.identify.motion import Motion, clip_warnings, hold, smooth, window_mean
from hpsctl.core.identify.results import DEGENERATE_REL_SE, Curve, Estimate, Identified, TestNeeds, estimate
from hpsctl.core.imu import DEG
from hpsctl.core.servo import SERVO_PERIOD_S, servo_mean, servo_track

__all__ = [
    "LiftLag",
    "fit_fin",
    "lift_lag_at",
]

SMALL_EXCITATION_REL_SE = 0.05  # a fin effectiveness this uncertain (standard error): the excitation is small
DEGENERATE_DELAY_S = 0.02  # a delay this uncertain (standard error): refused
LIFT_SATURATION_SHARE = 0.08  # the lift this far short of linear at the largest deflection: saturating
SERVO_SCAN_FACTORS = (0.6, 0.35, 0.2)  # of fins.servo_rate_dps, tried for a slower servo
SERVO_SLOWER_GAIN = 0.05  # one of them fitting this much better: the servo is slower than the config
MAX_DELAY_S = 0.25
SATURATED_FRACTION = 0.05
# What the fin test's model of the servo leaves out (its rate is the config's, the host's ticks jitter): over
# the test draws the delay read within 0.5 ms of the truth, which its interval carries beside the fit's own.
DELAY_MODEL_S = 0.0005
# The pulses' assignments scanned (_assignments): the delay's step, the mean age's that makes a new one, the
# phase's either side, and how much more residual than the estimate's leaves one unrefined
DELAY_PROFILE_STEP_S = 0.00005
DELAY_PROFILE_AGE_S = 0.00025
DELAY_PROFILE_PHASE_S = 0.0005
DELAY_PROFILE_FAR = 0.03
# the batches that test an assignment: a difference in the chirp's slow start is slow itself (5 s at 0.2 Hz)
DELAY_PLAUSIBLE_BATCH_S = 6.0
# The pedal ripple's line (twice a cadence of 30-150 rpm) and the share of the band's residual power in its
# five bins that tells it from the chirp's misfit
RIPPLE_BAND_HZ = (1.0, 5.0)
RIPPLE_LINE_SHARE = 0.15



class LiftLag(NamedTuple):
    """The fins' circulatory lift behind the flow at the test's speed (Wagner's function, core.fin_lift), and how
    much of it the roll rate makes: physics from the chord, the speed and the span, not something to fit.

    The moment is W(s) b (delta - rate_lift_s phi') with W(s) = 1 - sum a_i s / (s + w_i): a strip at radius r
    meets the flow at p r / v, so the lift the roll rate takes off (the fins' lift damping, all four fins at r^2)
    over the lift per radian of the elevators (two fins at r) is n S2 / (2 S1 v), whatever the lift slope."""

    lags: tuple[tuple[float, float], ...]  # (share a_i, rate w_i in 1/s) of the lagging terms; () quasi-steady
    rate_lift_s: float  # the lift damping over the fin effectiveness, rad of deflection per rad/s of roll rate

    def applied(self, u: Any, dt: float, settled: float | None = None) -> Any:
        """W(s) on a sampled signal (a first-order lag per term, bilinear: w dt is ~0.01), its lags settled at
        `settled` (default: the first sample) at the start."""
        if not self.lags:
            return u
        from scipy.signal import lfilter

        u0 = float(u[0]) if settled is None else settled
        out = (1.0 - sum(a for a, _ in self.lags)) * u
        for a, w in self.lags:
            h = 0.5 * w * dt
            num, den = [h / (1.0 + h), h / (1.0 + h)], [1.0, -(1.0 - h) / (1.0 + h)]
            # the filter's state for a steady input u0 (transposed direct form: y = u0 needs z = (b1 - a1) u0)
            out = out + a * lfilter(num, den, u, zi=[(num[1] - den[1]) * u0])[0]
        return out

    def polynomials(self) -> tuple[Any, Any]:
        """W(s) as N(s) / D(s): D the product of (s + w_i), N = D - sum a_i s prod_{j != i} (s + w_j)."""
        import numpy as np

        den = np.array([1.0])
        for _, w in self.lags:
            den = np.polymul(den, [1.0, w])
        num = den.copy()
        for i, (a, _) in enumerate(self.lags):
            term = np.array([a, 0.0])
            for j, (_, w) in enumerate(self.lags):
                if j != i:
                    term = np.polymul(term, [1.0, w])
            num = np.polysub(num, term)
        return num, den


def lift_lag_at(fins: FinConfig, speed_m_s: float) -> LiftLag:
    """The fins' lift lag at a speed (fins.wagner_*, the chord, the span); quasi-steady where the shares are 0."""
    lags = tuple((lag.share, lag.rate_per_m * speed_m_s) for lag in wagner_lags(fins) if lag.share > 0)
    fins_n = 2 + fins.rudder_count
    return LiftLag(lags, fins_n * span_integral(fins, 2) / (2.0 * span_integral(fins, 1) * speed_m_s))


def fit_fin(m: Motion, *, inertia_kg_m2: float, speed_m_s: float, servo_rate_dps: float,
            inertia_rel_se: float = 0.0, quadratic_damping_n_m_s2: float = 0.0,
            lift_lag: LiftLag | None = None) -> Identified:
    """b / I, c / I and K / I at speed from the response to the fins as the servo moved them; the delay and
    the servo's pulse phase by a scan, then instrumental variables from the excitation.

    `servo_rate_dps`: the servo's slew rate (fins.servo_rate_dps). The fit models the servo's pulses and its
    slew (hpsctl.core.servo), so the delay it reports is the loop's, not the slew's lag at a chirp's fast end.
    `quadratic_damping_n_m_s2`: the hull's own (vehicle.roll_damping_quadratic_n_m_s2, from the decay), which
    acts at speed too; the fins' part of the decay's is in their lift and drag at speed, which the fit finds.
    `inertia_rel_se`: the given inertia's relative standard error, carried into b's, c's and K's.
    `lift_lag`: the fins' lift lagging behind the flow (lift_lag_at; None: quasi-steady). The model is then
    I phi'' + c0 phi' + K phi = W(s) b (delta - k phi') with W and k known (LiftLag): the fit finds b, c0 and K,
    and reports the damping at speed with the lift settled, c = c0 + b k, as the quasi-steady model's c. Without a
    lag it is the quasi-steady fit exactly (the columns span the same space)."""
    import numpy as np
    from scipy.optimize import minimize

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
    p, x = smooth(rate, dt), smooth(roll, dt)
    # the hull's quadratic damping at speed, known from the decay: taken to the left-hand side, where a linear
    # damping would absorb it (2-4 % of the damping at speed, measured on the independent simulator)
    y = np.gradient(p, dt) + quadratic_damping_n_m_s2 / inertia_kg_m2 * window_mean(p * np.abs(p))
    p, x = window_mean(p), window_mean(x)
    lag = lift_lag if lift_lag is not None and lift_lag.lags else LiftLag((), 0.0)
    k_rate = lag.rate_lift_s
    # the lift the roll rate takes off, lagging as the rest: its lags run from the log's start, where they are
    # settled on the hull's mean rate, not from the window's edge
    wp = p
    if lag.lags:
        p_all = window_mean(smooth(m.rate_rad_s, dt))
        share = sum(a for a, _ in lag.lags)
        wp = (1.0 - share) * p + (lag.applied(p_all, dt) - (1.0 - share) * p_all)[sel]
    excite = np.nan_to_num(m.excite_rad)
    nuisance = [np.ones_like(t), tn, tn * tn]  # the gyro's remaining bias, integrated
    slew_rad_s = servo_rate_dps * DEG
    # the board times its pulses by its own crystal: on the log's clock they drift by its error (300 ppm is 18 ms
    # over a minute, most of a pulse period)
    pulse_period = SERVO_PERIOD_S * m.host_per_board

    def fin(values: Any, phase_s: float, delay_s: float, rate_rad_s: float) -> Any:
        track = servo_track(m.cmd_t_s, values, pulse_phase_s=phase_s, delay_s=delay_s, rate_rad_s=rate_rad_s,
                            span_s=(float(t[0]) - 2 * dt, float(t[-1]) + 2 * dt), period_s=pulse_period)
        return smooth(servo_mean(track, t, 2 * dt), dt)

    def fin_column(deflection: Any) -> Any:
        """b's column: the angle of attack's lift, lagging (the fins at rest before the excitation: settled)."""
        return lag.applied(deflection, dt) - k_rate * wp

    def held(tau: float) -> Any:
        return fin_column(smooth(hold(m.cmd_t_s, m.delta_rad, t - tau), dt))

    # The pilot's pedal strokes: a moment at one frequency through the whole test (twice the cadence), which the
    # phase and delay scans would otherwise fit with the chirp's instant at that frequency. Found as a line in
    # what a first fit leaves, and taken out beside the bias.
    ripple_hz = _ripple_line_hz(_rest_of(y, [-p, -x, *nuisance, held(0.02)]), dt)
    if ripple_hz is not None:
        nuisance += [np.sin(2 * math.pi * ripple_hz * t), np.cos(2 * math.pi * ripple_hz * t)]

    # The scans change only the fins' column: the others are projected out once, and each candidate costs
    # one more column's projection instead of a least-squares solve.
    q, _ = np.linalg.qr(np.column_stack([-p, -x, *nuisance]))
    y_rest = y - q @ (q.T @ y)

    def ssr(f: Any) -> float:
        f_rest = f - q @ (q.T @ f)
        return float(y_rest @ y_rest - (f_rest @ y_rest) ** 2 / (f_rest @ f_rest))

    def design(phase_s: float, delay_s: float) -> Any:
        return np.column_stack([-p, -x, fin_column(fin(m.delta_rad, phase_s, delay_s, slew_rad_s)), *nuisance])

    def iv(a: Any, e_held: Any) -> tuple[Any, Any]:
        """The instrumental-variable estimate: the instruments are the model's own response to the excitation
        alone, which the random moments on the hull do not touch."""
        theta = np.linalg.lstsq(a, y, rcond=None)[0]
        for _ in range(3):
            a1, w2, beta = (float(v) for v in theta[:3])
            total = max(a1 + k_rate * beta, 1e-6)  # the damping with the lift settled
            xe = _response(beta, total - k_rate * beta, max(w2, 1e-6), e_held, dt, lag)
            pe = smooth(np.gradient(xe, dt), dt)
            z = np.column_stack([-pe, -smooth(xe, dt), lag.applied(e_held, dt, 0.0) - k_rate * lag.applied(
                pe, dt, 0.0), *nuisance])
            theta = np.linalg.solve(z.T @ a, z.T @ y)
        return theta, z

    # The delay as if the servo were a pure delay, coarsely; then the servo's pulse phase and the delay before
    # it, near that (the pulses add half a pulse period and up to one of the host's periods on top). The delay
    # only picks which command a pulse takes, so it is a scan; the phase moves the fins continuously.
    grid = np.arange(0.0, MAX_DELAY_S, 0.005)
    coarse = float(grid[int(np.argmin([ssr(held(g)) for g in grid]))])
    phases = np.arange(0.0, pulse_period, 0.002)
    delays = np.arange(max(0.0, coarse - SERVO_PERIOD_S - 2 * m.period_s), coarse + 0.0051, 0.0025)
    _, phase, tau = min((ssr(fin(m.delta_rad, ph, de, slew_rad_s)), float(ph), float(de)) for ph in phases
                         for de in delays)
    # Least squares lets the random moments pull the phase and delay (and through them the damping, 3 % at
    # 5 deg); so they are found again with the other terms at the instrumental-variable estimate, where only
    # the fins' own column is left to fit, which the open-loop excitation alone sets.
    def fin_ssr(phase_s: float, delay_s: float, rest: Any, rate_rad_s: float = slew_rad_s) -> float:
        f = fin_column(fin(m.delta_rad, phase_s, delay_s, rate_rad_s))
        r = rest - (f @ rest) / (f @ f) * f
        return float(r @ r)

    for _ in range(2):
        a = design(phase, tau)
        theta, _ = iv(a, fin(excite, phase, tau, math.inf))
        rest = y - np.delete(a, 2, axis=1) @ np.delete(theta, 2)
        _, phase, tau = min((fin_ssr(ph, de, rest), float(ph), float(de))
                            for ph in phase + np.arange(-0.003, 0.0031, 0.001)
                            for de in tau + np.arange(-0.01, 0.0101, 0.0025) if de >= 0.0)
        # the phase moves the fins continuously; with the board's crystal off the host's the pulses also slide
        # past the ticks, and the delay then picks where each pulse's command changes: continuous too (and flat
        # where the pulses do not slide), so both are refined together
        phase, tau = (float(v) for v in minimize(
            lambda v, r=rest: fin_ssr(float(v[0]), max(0.0, float(v[1])), r), np.array([phase, tau]),
            method="Nelder-Mead", options={"xatol": 1e-4, "fatol": 0.0, "initial_simplex": np.array(
                [[phase, tau], [phase + 0.001, tau], [phase, tau + 0.00125]])}).x)
        tau = max(0.0, tau)

    def age_s(phase_s: float, delay_s: float) -> float:
        """The command's mean age at the fin, from its tick to the middle of its pulse's hold."""
        return float(servo_track(m.cmd_t_s, m.delta_rad, pulse_phase_s=phase_s, delay_s=delay_s,
                                 rate_rad_s=math.inf, span_s=(float(t[0]), float(t[-1])),
                                 period_s=pulse_period).mean_age_s())

    # the pulses' assignments scanned whole, where the refinement may have stopped on a plateau
    best = min(_assignments(lambda ph, de, r=rest: fin_ssr(ph, de, r), age_s, phase_s=phase, delay_s=tau,
                            tick_s=m.period_s), key=lambda r: r.ssr)
    if best.ssr < fin_ssr(phase, tau, rest):
        phase, tau = phase + best.shift_s, max(0.0, best.delay_s + best.shift_s)
    a = design(phase, tau)
    e_held = fin(excite, phase, tau, math.inf)
    d_held = fin(m.delta_rad, phase, tau, slew_rad_s)
    theta, z = iv(a, e_held)
    # the delay's column, linearised at the estimate (d/dtau of beta W delta(t - tau)), for its interval
    beta = float(theta[2])
    g = -beta * np.gradient(lag.applied(d_held, dt), dt)
    ga = np.column_stack([a, -g])
    gz = np.column_stack([z, -beta * np.gradient(lag.applied(e_held, dt, 0.0), dt)])
    resid = y - a @ theta
    cov, n_eff = iv_cov(gz, ga, resid, [slice(0, len(y))], max(1, round(BATCH_S / dt)))
    se = np.sqrt(np.diag(cov))
    a0, w2 = float(theta[0]), float(theta[1])
    a1 = a0 + k_rate * beta  # c / I with the lift settled, and its standard error through b's
    se_a1 = math.sqrt(max(float(cov[0, 0] + 2.0 * k_rate * cov[0, 2] + k_rate ** 2 * cov[2, 2]), 0.0))
    dof = n_eff - ga.shape[1]
    inertia = inertia_kg_m2
    b = beta * inertia
    c = a1 * inertia
    # a sample to the fin: the sample's age at the tick that used it (from the log), then the command's age
    # at the fin, from that tick through the pulse that took it to the middle of that pulse's hold
    held_s = age_s(phase, tau)
    delay = held_s + m.sample_age_s
    rest = y - np.delete(a, 2, axis=1) @ np.delete(theta, 2)
    # the delay's interval: the linearised one about each of the pulses' assignments that the residual cannot
    # tell from the estimate's (its continuous part is the phase's, the same about each)
    fitted = a[:, 2] * float(a[:, 2] @ rest) / float(a[:, 2] @ a[:, 2])
    ages = [held_s]
    for r in _assignments(lambda ph, de: fin_ssr(ph, de, rest), age_s, phase_s=phase, delay_s=tau,
                          tick_s=m.period_s):
        if r.curvature > 0.0 and abs(r.age_s - held_s) > DELAY_PROFILE_AGE_S:
            f = fin_column(fin(m.delta_rad, phase + r.shift_s, r.delay_s + r.shift_s, slew_rad_s))
            f = f * float(f @ rest) / float(f @ f)
            if _plausible(f - fitted, rest - f, max(1, round(DELAY_PLAUSIBLE_BATCH_S / dt))):
                ages.append(r.age_s)
    q95 = estimate(0.0, 1.0, "s", dof).ci95[1]
    half = q95 * math.hypot(float(se[-1]), DELAY_MODEL_S)
    delay_lo, delay_hi = min(ages) + m.sample_age_s - half, max(ages) + m.sample_age_s + half
    est = {
        "fin_effectiveness_n_m_per_rad": estimate(b, abs(b) * math.hypot(se[2] / abs(beta), inertia_rel_se),
                                                  "N m/rad", dof),
        "roll_damping_n_m_s": estimate(c, abs(c) * math.hypot(se_a1 / abs(a1), inertia_rel_se), "N m s/rad", dof),
        "loop_delay_s": Estimate(delay, (delay_lo, delay_hi), "s", (delay_hi - delay_lo) / (2.0 * q95)),
        "stiffness_n_m_per_rad": estimate(w2 * inertia, abs(w2 * inertia) * math.hypot(se[1] / abs(w2),
                                                                                       inertia_rel_se),
                                          "N m/rad", dof),
        "speed_m_s": Estimate(speed_m_s, (speed_m_s, speed_m_s), "m/s"),
    }
    rel_b, rel_c = float(se[2]) / abs(beta), se_a1 / abs(a1)
    if max(rel_b, rel_c) > DEGENERATE_REL_SE or float(se[-1]) > DEGENERATE_DELAY_S:
        raise TestNeeds(f"the fit is degenerate (fin effectiveness {b:.3g} +- {1.96 * abs(b) * rel_b:.2g} N m/rad, "
                        f"delay {delay * 1e3:.0f} +- {1.96e3 * float(se[-1]):.0f} ms): the excitation is too small "
                        "for the noise, or the roll did not follow the fins; excite at 8 deg for 60 s at speed")
    if not (b > 0 and c > 0):
        raise TestNeeds("the roll did not follow the fins (no positive fin effectiveness or damping found): a fin "
                        "test needs a run at speed with --excite, the fins in the water")
    # the deflection's lift saturating, through the same lag (not the whole angle of attack: its roll rate's part
    # peaks at the roll mode, where a cubic in it read 9 % on a linear plant, the random moments' misfit)
    warnings = [*clip_warnings(m), *_fin_warnings(rel_b, (a[:, 2], lag.applied(d_held ** 3, dt),
                                                           float(np.max(np.abs(d_held)))), rest, servo_rate_dps,
                                                   lambda rate: min(fin_ssr(ph, de, rest, rate * DEG)
                                                                    for ph in phase + np.array([-0.005, 0.0, 0.005])
                                                                    for de in tau + np.arange(-0.04, 0.001, 0.01)
                                                                    if de >= 0.0),
                                                   max(1, round(BATCH_S / dt)))]
    model_p = _rate_model(a0, w2, beta, d_held, t, lag)
    curve = Curve("roll rate", t - t0, np.degrees(rate), np.degrees(model_p), "deg/s")
    fit = float(np.sqrt(np.mean((rate - model_p) ** 2))) / DEG
    notes = (f"at {speed_m_s:g} m/s, with the inertia {inertia:.3g} kg m^2 (the config's, or the decay's)",
             f"delay: {m.sample_age_s * 1e3:.1f} ms from a sample to its tick, {held_s * 1e3:.1f} ms from a "
             f"command to the fins (the servo's 50 Hz pulses slewing at {servo_rate_dps:g} deg/s, modelled: "
             f"{tau * 1e3:.1f} ms to the board, "
             f"pulses at {phase * 1e3:.1f} ms on the log's clock)",
             f"the hull's quadratic damping {quadratic_damping_n_m_s2:g} N m s^2/rad^2 (the config's, from the "
             "decay) taken as known",
             _lag_note(lag),
             "no pedal ripple found in the response" if ripple_hz is None else
             f"a pedal ripple at {ripple_hz:.2f} Hz (twice the cadence) taken out beside the gyro's bias")
    return Identified("fin", est, fit, "deg/s", len(y), (curve,), notes, tuple(warnings))


class _Assignment(NamedTuple):
    """One way the servo's pulses take the commands (a delay at the estimate's phase), its phase fitted."""

    delay_s: float  # the delay that gives it at the estimate's phase
    shift_s: float  # the phase (and the delay with it) that fits it best, from the estimate's
    ssr: float  # the residual there
    curvature: float  # d2 ssr / d shift2 (0: not refined)
    age_s: float  # the command's mean age at the fin there


def _assignments(ssr_at: Any, age_at: Any, *, phase_s: float, delay_s: float, tick_s: float) -> list[_Assignment]:
    """Every way the pulses can take the commands within a tick of the estimate, each with its phase fitted.

    The phase moves the pulses and the fins with them continuously; the delay only picks which command each pulse
    takes (their assignment), and the residual is flat in it between the points where a pulse's command changes.
    With the board's crystal off the host's the pulses slide past the ticks, and the delay picks where a pulse
    first takes a newer command, a tick's more age on one side of that point: where that side is the chirp's slow
    start the response hardly tells the two apart (10 ms at 0.3 Hz is a degree of phase), and a local search
    stops on a plateau. So the delay is scanned finely over a tick either side, and each new assignment (the mean
    age moved by DELAY_PROFILE_AGE_S) refined in the phase with the delay moving with it (the assignment kept): a
    parabola through three points, the age moving 1:1 with the shift."""
    import numpy as np

    h = DELAY_PROFILE_PHASE_S
    reference = ssr_at(phase_s, delay_s)
    out, last = [], math.nan
    for de in delay_s + np.arange(-tick_s - 0.0005, tick_s + 0.0005, DELAY_PROFILE_STEP_S):
        de = float(de)
        age = age_at(phase_s, de)
        if de < 0.0 or abs(age - last) < DELAY_PROFILE_AGE_S:
            continue
        last = age
        s1 = ssr_at(phase_s, de)
        if s1 > reference * (1.0 + DELAY_PROFILE_FAR):
            out.append(_Assignment(de, 0.0, s1, 0.0, age))
            continue
        s0, s2 = ssr_at(phase_s - h, de - h), ssr_at(phase_s + h, de + h)
        curvature = (s0 + s2 - 2.0 * s1) / (h * h)
        slope = (s2 - s0) / (2.0 * h)
        if curvature <= 0.0:
            out.append(_Assignment(de, 0.0, min(s0, s1, s2), 0.0, age))
            continue
        shift = float(np.clip(-slope / curvature, -2.0 * h, 2.0 * h))
        out.append(_Assignment(de, shift, s1 + slope * shift + 0.5 * curvature * shift * shift, curvature,
                               age + shift))
    return out


def _plausible(d: Any, e: Any, block: int) -> bool:
    """Whether the residual `e` of a candidate fit could have left the difference `d` to another by chance: the
    score d'e against its variance from batch means (`block` samples long), at a t quantile of the degrees of
    freedom the batches give it (Satterthwaite's: a difference in the chirp's slow start is a few batches')."""
    import numpy as np

    n = max(1, len(d) // block)
    sums = np.array([float(d[k * block:(k + 1) * block] @ e[k * block:(k + 1) * block]) for k in range(n)])
    dof = effective_dof(sums[:, None], np.array([1.0]))
    return abs(float(np.sum(sums))) <= estimate(0.0, 1.0, "", dof).ci95[1] * math.sqrt(float(sums @ sums))


def _rest_of(y: Any, columns: list[Any]) -> Any:
    """What least squares on `columns` leaves of y."""
    import numpy as np

    a = np.column_stack(columns)
    return y - a @ np.linalg.lstsq(a, y, rcond=None)[0]


def _ripple_line_hz(rest: Any, dt: float) -> float | None:
    """The frequency of a steady sinusoid in `rest` within RIPPLE_BAND_HZ, or None if there is none: a line that
    carries RIPPLE_LINE_SHARE of the band's power in a few bins, where the chirp's misfit spreads over the band
    (a chirp spends a few tenths of a second in each bin, a pedal stroke the whole test). Its peak is placed
    between bins by the parabola through the log-power of the three around it."""
    import numpy as np

    n = len(rest)
    power = np.abs(np.fft.rfft(rest * np.hanning(n))) ** 2
    f = np.fft.rfftfreq(n, dt)
    band = np.flatnonzero((f >= RIPPLE_BAND_HZ[0]) & (f <= RIPPLE_BAND_HZ[1]))
    if len(band) < 10:
        return None
    k = int(band[np.argmax(power[band])])
    line = float(np.sum(power[k - 2:k + 3]))
    if line < RIPPLE_LINE_SHARE * float(np.sum(power[band])):
        return None
    a, b, c = np.log(power[k - 1:k + 2])
    shift = 0.5 * (a - c) / (a - 2 * b + c) if a - 2 * b + c < 0 else 0.0
    return float(f[k] + shift * (f[1] - f[0]))


def _fin_warnings(rel_b: float, lift: tuple[Any, Any, float], rest: Any, servo_rate_dps: float,
                  servo_ssr: Any, block: int) -> list[str]:
    """What the fin fit's residual says about the test: an excitation small for the noise, lift that falls
    short of linear at the largest deflections, a servo slower than the config says.

    `lift`: the fins' column (the angle of attack's lift, lagging as the fit models it), the deflection's cube
    through the same lag, and the largest deflection, rad."""
    import numpy as np

    at_config = servo_ssr(servo_rate_dps)
    best, rate = min((servo_ssr(servo_rate_dps * k), servo_rate_dps * k) for k in SERVO_SCAN_FACTORS)
    if best < at_config * (1.0 - SERVO_SLOWER_GAIN):
        # the misfit is the servo's: the intervals it widens are not the excitation's fault
        return [f"the servo looks slower than fins.servo_rate_dps = {servo_rate_dps:g} deg/s: {rate:.0f} deg/s fits "
                f"the response {100 * (1 - best / at_config):.0f} % better; set it from the servo under load and "
                "fit again"]
    if rel_b > SMALL_EXCITATION_REL_SE:
        # (and too noisy to tell a cubic term: a small excitation does not saturate the lift)
        return [f"the excitation is small for the noise: fin effectiveness +-{196 * rel_b:.0f} % (95 %); excite "
                "at 8 deg for 60 s"]
    # lift saturating: a cubic term beside the linear one, its share at the largest angle of attack
    f, f3, peak = lift
    x = np.column_stack([f, f3])
    lin, cub = np.linalg.lstsq(x, rest, rcond=None)[0]
    share = float(cub * peak ** 2 / lin) if lin else 0.0
    # and told from the noise (batch means, as the intervals)
    cov, _ = iv_cov(x, x, rest - x @ np.array([lin, cub]), [slice(0, len(rest))], block)
    share_se = abs(float(peak ** 2 / lin)) * math.sqrt(float(cov[1, 1])) if lin else math.inf
    if share < -LIFT_SATURATION_SHARE and share + 1.96 * share_se < 0.0:
        return [f"the fins' lift saturates during the excitation: at {np.degrees(peak):.0f} deg the "
                f"roll responded {-100 * share:.0f} % less than the linear fit says; lower the amplitude (8 deg)"]
    return []



def _lag_note(lag: LiftLag) -> str:
    if not lag.lags:
        return "the fins' lift quasi-steady (fins.wagner_a1 and wagner_a2 are 0)"
    rates = ", ".join(f"{100 * a:.1f} % at {w:.2f} 1/s" for a, w in lag.lags)
    return (f"the fins' lift lagging (fins.wagner_*, at the chord and speed: {rates}), the roll rate's lift "
            f"{lag.rate_lift_s:.3g} rad per rad/s (the span), both taken as known")


def _roll_transfer(beta: float, a0: float, w2: float, lag: LiftLag) -> tuple[Any, Any]:
    """phi(s) / delta(s) of phi'' + a0 phi' + w2 phi = W(s) beta (delta - k phi'), W = N / D (LiftLag)."""
    import numpy as np

    num_w, den_w = lag.polynomials()
    den = np.polyadd(np.polymul([1.0, a0, w2], den_w), beta * lag.rate_lift_s * np.polymul([1.0, 0.0], num_w))
    return beta * num_w, den


def _response(beta: float, a0: float, w2: float, u: Any, dt: float, lag: LiftLag) -> Any:
    """The roll of the model (_roll_transfer) from rest, u held over each sample (exact for that)."""
    from scipy.signal import cont2discrete, lfilter

    num, den, _ = cont2discrete(_roll_transfer(beta, a0, w2, lag), dt, method="zoh")
    return lfilter(num.ravel(), den, u)


def _rate_model(a0: float, w2: float, beta: float, d: Any, t: Any, lag: LiftLag) -> Any:
    """The model's roll rate driven by the held commands from rest, for the plot."""
    import numpy as np
    from scipy.signal import lsim

    num, den = _roll_transfer(beta, a0, w2, lag)
    _, out, _ = lsim((np.polymul(num, [1.0, 0.0]), den), d, t - t[0])
    return np.asarray(out)
