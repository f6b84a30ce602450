"""The pool tests' fits (core/identify/) on motions built in closed form, without a simulated run: what a
fit must take out or carry, each on a log made to hold it."""

from __future__ import annotations

import math
from typing import Any

import pytest

from hpsctl.core import identify as idf
from hpsctl.core.excitation import parse_excitation
from hpsctl.core.identify import Motion
from hpsctl.core.identify.incline import ACCEL_UNCALIBRATED_TAN_REL_SE
from hpsctl.core.servo import SERVO_PERIOD_S, servo_angle, servo_track

INERTIA, FIN_GAIN, DAMPING, STIFFNESS = 25.0, 42.0, 95.0, 65.0  # kg m^2, N m/rad, N m s/rad, N m/rad
SERVO_DPS = 300.0
PULSE_PHASE_S, TO_BOARD_S, SAMPLE_AGE_S = 0.0137, 0.006, 0.005


def _fin_motion(*, ripple_n_m: float, ripple_hz: float = 2.1, seed: int = 0, host_per_board: float = 1.0,
                to_board_s: float = TO_BOARD_S, moment_rms_n_m: float = 0.0) -> tuple[Motion, float]:
    """An open-loop chirp:0.2-5Hz:8deg:60s at 100 Hz through hpsctl's servo model onto a linear hull, with a
    pedal ripple of `ripple_n_m` at `ripple_hz` on it and a slow random moment (`moment_rms_n_m`, white noise
    through 0.5 s), the gyro sampled at 104 Hz, the servo's pulses timed by a board whose second is
    `host_per_board` of the host's, each taking the command `to_board_s` old; and the loop delay's truth."""
    import numpy as np
    from scipy.signal import lsim

    rng = np.random.default_rng(seed)
    sweep = parse_excitation("chirp:0.2-5Hz:8deg:60s").signal()
    cmd_t = np.arange(0.0, 64.0, 0.01)
    excite = np.array([math.radians(sweep.value_deg(t - 2.0)) if 2.0 <= t < 62.0 else math.nan for t in cmd_t])
    delta = np.nan_to_num(excite)
    fine = np.arange(-1.0, 64.5, 5e-4)
    period = SERVO_PERIOD_S * host_per_board
    track = servo_track(cmd_t, delta, pulse_phase_s=PULSE_PHASE_S, delay_s=to_board_s,
                        rate_rad_s=math.radians(SERVO_DPS), span_s=(float(fine[0]), float(fine[-1])), period_s=period)
    moment = FIN_GAIN * servo_angle(track, fine) + ripple_n_m * np.sin(2 * math.pi * ripple_hz * fine + 0.4)
    if moment_rms_n_m:
        from scipy.signal import lfilter

        step = float(fine[1] - fine[0])
        slow = lfilter([step / 0.5], [1.0, step / 0.5 - 1.0], rng.normal(0.0, 1.0, len(fine)))
        moment = moment + moment_rms_n_m * slow / float(np.std(slow))
    _, rate, _ = lsim(([1.0, 0.0], [INERTIA, DAMPING, STIFFNESS]), moment, fine - fine[0])
    t = np.arange(0.003, 63.5, 1 / 104)
    rate_t = np.interp(t, fine, rate) + rng.normal(0.0, math.radians(0.05), len(t))
    roll = np.concatenate([[0.0], np.cumsum(0.5 * (rate_t[1:] + rate_t[:-1]) * np.diff(t))])
    held = servo_track(cmd_t, delta, pulse_phase_s=PULSE_PHASE_S, delay_s=to_board_s, rate_rad_s=math.inf,
                       span_s=(2.0, 62.0), period_s=period)
    m = Motion(t, roll, rate_t, cmd_t, delta, excite, np.zeros(len(cmd_t), dtype=bool), SAMPLE_AGE_S, 0.01,
               host_per_board=host_per_board)
    return m, held.mean_age_s() + SAMPLE_AGE_S


def _fit(m: Motion) -> Any:
    return idf.fit_fin(m, inertia_kg_m2=INERTIA, speed_m_s=0.5, servo_rate_dps=SERVO_DPS)


def test_the_fin_fit_takes_a_pedal_ripple_out() -> None:
    """A pedal ripple at 2.1 Hz as large as the 8 deg chirp's moment: found in what a first fit leaves and taken
    out beside the bias, so the delay and the fins' effectiveness read as without it. (Without the ripple's
    columns the delay read 10 % long here; on hpsctl's own simulator's draws the ripple took it 2.4 % short on
    average.)"""
    m, delay = _fin_motion(ripple_n_m=4.0)
    fit = _fit(m)
    assert any("pedal ripple at 2.10 Hz" in n for n in fit.notes), fit.notes
    assert fit.estimates["loop_delay_s"].value == pytest.approx(delay, rel=0.01)
    assert fit.estimates["fin_effectiveness_n_m_per_rad"].value == pytest.approx(FIN_GAIN, rel=0.005)
    assert fit.estimates["roll_damping_n_m_s"].value == pytest.approx(DAMPING, rel=0.005)


def test_the_servos_pulses_are_timed_by_the_boards_crystal() -> None:
    """A board 300 ppm fast: its 50 Hz pulses drift 18 ms against the host's clock over the minute, most of a
    pulse period. The fit times them by the board's clock (Motion.host_per_board, from placing its samples):
    the delay as with a true crystal. (Timed by the host's, it read 1.2 % short here; with the phase and the
    delay to the board refined one after the other, 3.3 % short.) No ripple is on this hull, and none is found."""
    m, delay = _fin_motion(ripple_n_m=0.0, host_per_board=1.0 - 3e-4)
    fit = _fit(m)
    assert fit.estimates["loop_delay_s"].value == pytest.approx(delay, rel=0.005)
    assert any("no pedal ripple found" in n for n in fit.notes), fit.notes


def test_a_pulse_that_takes_a_newer_command_midway_is_placed_and_its_doubt_carried() -> None:
    """A board 50 ppm fast: its pulses slide 3 ms past the 100 Hz ticks over the minute, and from about 30 s on
    each takes a command one tick newer (the mean age 4 ms more than at the start's). Without random moments the
    fit places that point (the delay within 1 %); under a slow random moment the chirp's slow start hardly tells
    where it is, and the interval spans the assignments the residual cannot tell apart (the linearised one alone,
    +-1.4 ms about 24.1 ms, missed the truth here)."""
    m, delay = _fin_motion(ripple_n_m=0.0, host_per_board=1.0 - 5e-5, to_board_s=0.0022)
    assert _fit(m).estimates["loop_delay_s"].value == pytest.approx(delay, rel=0.01)
    m, delay = _fin_motion(ripple_n_m=0.0, host_per_board=1.0 - 5e-5, to_board_s=0.0022, moment_rms_n_m=1.0,
                           seed=1)
    assert _fit(m).estimates["loop_delay_s"].contains(delay)


def _incline_motion(seed: int = 0) -> Motion:
    """A hull heeled 5 deg by a weight moved at 25 s of 60, its heel noisy by 0.05 deg."""
    import numpy as np

    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 60.0, 1 / 104)
    heel = np.radians(5.0) / (1.0 + np.exp(-(t - 26.0) / 0.3))
    cmd_t = np.arange(0.0, 60.0, 0.01)
    return Motion(t, heel + rng.normal(0.0, math.radians(0.05), len(t)), np.gradient(heel, t), cmd_t,
                  np.zeros(len(cmd_t)), np.full(len(cmd_t), math.nan), np.zeros(len(cmd_t), dtype=bool), 0.005,
                  0.01)


def test_gm_carries_the_accelerometers_calibration_error() -> None:
    """The heel is atan(f_y / f_z): an uncalibrated accelerometer's z offset and scale ratio read the heel change
    off by a share no stretch of the log can show (issue 26: an independent draw's 29 mg offset read GM 2.2 %
    low within an interval of +-0.3 %). GM's interval carries it: at least +-1.96 x ACCEL_UNCALIBRATED_TAN_REL_SE
    beside a heel this quiet, where the heel's noise alone gives a fraction of that."""
    m = _incline_motion()
    kw = {"weight_kg": 5.0, "shift_m": 0.3, "mass_kg": 181.44}
    alone = idf.fit_incline(m, **kw).estimates["metacentric_height_m"]
    carried = idf.fit_incline(m, accel_tan_rel_se=ACCEL_UNCALIBRATED_TAN_REL_SE,
                              **kw).estimates["metacentric_height_m"]
    assert carried.value == alone.value

    def half(e: Any) -> float:
        return float(0.5 * (e.ci95[1] - e.ci95[0]) / e.value)

    assert half(carried) > 1.96 * ACCEL_UNCALIBRATED_TAN_REL_SE > 2 * half(alone)


def test_the_batches_shares_carry_what_the_fit_took_in_of_the_few_that_hold_the_information() -> None:
    """A decay's information is in its first swings, and the random moment on the hull (slow: white noise through
    two lags at 0.4 Hz, as tests/independent_sim/ draws it) drives its error there; the fit takes in part of those
    batches' error, so their residuals' batch means under-count it. Over 300 draws of a decaying swing (a 2.5 s
    period, 6 s time constant, 16 s at 50 Hz, 2 s batches) the leverage-corrected shares' variance is the
    estimate's own (1.03 of it; within 20 % asked); plain batch means gave 0.68 of it. Mutation checked:
    iv_influence ignoring leverage_corrected fails it (0.68)."""
    import numpy as np
    from scipy.signal import lfilter

    from hpsctl.core.identify.intervals import iv_influence

    rng = np.random.default_rng(7)
    dt = 0.02
    t = np.arange(0.0, 16.0, dt)
    a = np.column_stack([np.exp(-t / 6.0) * np.sin(2 * math.pi * t / 2.5), np.ones_like(t)])
    lag = math.exp(-2 * math.pi * 0.4 * dt)
    errors: list[float] = []
    corrected: list[float] = []
    plain: list[float] = []
    for _ in range(300):
        slow = lfilter([(1 - lag) ** 2], [1.0, -2 * lag, lag * lag], rng.normal(0.0, 1.0, len(t) + 500))[500:]
        e = slow / float(np.std(slow)) + 0.3 * rng.normal(0.0, 1.0, len(t))
        theta = np.linalg.solve(a.T @ a, a.T @ e)  # the truth is 0
        resid = e - a @ theta
        errors.append(theta[0])
        for out, flag in ((corrected, True), (plain, False)):
            shares = iv_influence(a, a, resid, [slice(0, len(t))], 100, leverage_corrected=flag)
            out.append(float(np.sum(shares[:, 0] ** 2)))
    actual = float(np.mean(np.square(errors)))
    assert 0.8 < float(np.mean(corrected)) / actual < 1.2, float(np.mean(corrected)) / actual
    assert float(np.mean(plain)) / actual < 0.75  # what the correction is for
