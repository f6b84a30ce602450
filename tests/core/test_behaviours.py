"""Behaviours the rest of the suite relied on without pinning them.

Each of these survived the whole suite as a hand-made mutation of the code
(the mutation is named in each test's docstring); each test states the
behaviour the mutation breaks, in the terms a user or the next module sees.
"""

from __future__ import annotations

import math

import pytest

from hpsctl.commands.dashboard import BAR_RANGE_DEG, horizon_bar
from hpsctl.core import protocol as p
from hpsctl.core.control.pid import RatePid
from hpsctl.core.estimator import EstimatorSettings, RollEstimator
from hpsctl.core.imu import G0_M_S2
from hpsctl.core.metrics import RunMetrics
from hpsctl.core.station import ControlState, Station, Tick
from hpsctl.runtime.config_file import load_config
from hpsctl.runtime.simulate import simulate_run
from tests.conftest import adopt

DEG = math.pi / 180.0
LEVEL_F = (0.0, 0.0, -G0_M_S2)  # specific force, vehicle frame (z down), sitting level


def _estimator_after_level_start(seconds: float = 1.0, rate_hz: float = 100.0) -> tuple[RollEstimator, float]:
    est = RollEstimator(EstimatorSettings())
    n = round(seconds * rate_hz)
    for k in range(n):
        est.update(k / rate_hz, (0.0, 0.0, 0.0), LEVEL_F)
    return est, (n - 1) / rate_hz


# -- the estimator ---------------------------------------------------------------------------------------

def test_a_sideways_shove_does_not_tilt_the_roll_estimate() -> None:
    """Mutation: the accel gate off (trust 1 whatever |f| reads).

    The vehicle stays level while something shoves it sideways at 0.8 g for 2 s: the accelerometer's
    'down' leans 39 deg, but |f| is 1.28 g, far from gravity, so the estimate must not follow it.
    """
    est, t = _estimator_after_level_start()
    shoved = (0.0, 0.8 * G0_M_S2, -G0_M_S2)
    for k in range(1, 201):
        est.update(t + k * 0.01, (0.0, 0.0, 0.0), shoved)
    assert abs(est.roll_rad / DEG) < 1.0


def test_yawing_while_pitched_up_leaves_roll_at_zero() -> None:
    """Mutation: the pitch coupling (tan theta) dropped from the Euler kinematics.

    Nose up 30 deg and turning at 20 deg/s, wings level: the body rates are p = -w sin(theta),
    r = w cos(theta), and roll stays exactly zero; integrating p alone would lean it 10 deg/s, or, with
    the accelerometer holding roll, teach the bias state a 10 deg/s bias.
    """
    theta, w = 30.0 * DEG, 20.0 * DEG
    est = RollEstimator(EstimatorSettings())
    rates = (-w * math.sin(theta), 0.0, w * math.cos(theta))
    f = (G0_M_S2 * math.sin(theta), 0.0, -G0_M_S2 * math.cos(theta))
    for k in range(300):
        est.update(k * 0.01, rates, f)
    assert abs(est.pitch_rad / DEG - 30.0) < 0.5
    assert abs(est.roll_rad / DEG) < 0.5
    # nor is the coupling's 10 deg/s taken for a gyro bias (which would lean it once the turn ends)
    assert abs(est.bias_rad_s / DEG) < 0.2


def test_a_gap_is_counted_and_restarts_the_attitude_from_gravity() -> None:
    """Mutation: no gap rule (the rotation across a gap guessed from its two end samples).

    The link drops out for 3 s; the first sample after it reads 1 rad/s of roll rate and a level
    accelerometer. Integrating the gyro across the gap would swing the estimate 86 deg on a guess; the old
    0.1 s max-dt clamp kept 6 deg of it and said nothing (and cut every interval of a 1-10 Hz capture, see
    the next test). A gap is counted, the attitude restarts from gravity, the bias learnt is kept, and
    control waits for the start-up window's samples again.
    """
    est, t = _estimator_after_level_start()
    bias = est.bias_rad_s
    est.update(t + 3.0, (1.0, 0.0, 0.0), LEVEL_F)
    assert est.gaps == 1 and est.longest_gap_s == pytest.approx(3.0)
    assert est.roll_rad == 0.0 and est.bias_rad_s == bias and not est.seeded


def test_at_two_samples_a_second_each_interval_s_rotation_counts_in_full() -> None:
    """Mutation: the old 0.1 s max-dt clamp (it kept a fifth of each 0.5 s interval's rotation).

    A board turning steadily at 0.2 rad/s, sampled at 2 Hz, its accelerometer gated out (1.5 g): the
    estimate advances 0.1 rad a sample, all of it, and 0.5 s intervals at 2 Hz are not gaps.
    """
    est = RollEstimator(EstimatorSettings())
    est.update(0.0, (0.2, 0.0, 0.0), LEVEL_F)
    for k in range(1, 6):
        est.update(k * 0.5, (0.2, 0.0, 0.0), (0.0, 0.0, -1.5 * G0_M_S2))
    assert est.gaps == 0 and est.roll_rad == pytest.approx(0.5)


# -- the rate PID -----------------------------------------------------------------------------------------

def test_feed_forward_deflects_the_fins_toward_the_rate_asked_for() -> None:
    """Mutation: the feed-forward sign flipped.

    With only feed-forward, a rate setpoint the hull already turns at needs no correction, and the
    fins hold ff x setpoint toward it (positive fin rolls starboard down, as positive rate does); a
    re-engage seeded at that output continues from it.
    """
    pid = RatePid(kp=0.0, ki=0.0, kd=0.0, ff=0.2, i_limit_deg=30.0, d_cutoff_hz=10.0, dt_s=0.01, output_limit_deg=45.0)
    assert pid.update(10.0, 10.0)[0] == pytest.approx(2.0)
    assert pid.update(-10.0, -10.0)[0] == pytest.approx(-2.0)
    pid = RatePid(kp=1.0, ki=2.0, kd=0.0, ff=0.2, i_limit_deg=30.0, d_cutoff_hz=10.0, dt_s=0.01, output_limit_deg=45.0)
    pid.reset(output_deg=5.0, rate_dps=8.0, setpoint_dps=8.0)
    assert pid.update(8.0, 8.0)[0] == pytest.approx(5.0, abs=0.2)


# -- the station ------------------------------------------------------------------------------------------

def _sample(k: int, period_us: int, az: int = 16393) -> p.ImuSample:
    return p.ImuSample(k & 0xFF, 1_000_000 + k * period_us, 0, 0, 0, 0, 0, az)


def test_loss_across_a_long_gap_is_counted_at_the_board_s_own_sample_rate() -> None:
    """Mutation: the sample period fixed at 104 Hz regardless of the ODR in HELLO.

    A board at 416 Hz goes quiet for 2 s (longer than the u8 sequence can count): the station must
    count the 831 samples it missed at 416 Hz, not 207 at 104 Hz.
    """
    st = Station(load_config())
    adopt(st, odr_code=6)  # 416 Hz
    period_us = 2404  # 1e6 / 416, as the board's timestamps step
    for k in range(50):
        st.on_samples((_sample(k, period_us),), k * period_us * 1e-6)
    assert st.health.lost_samples == 0
    k = 49 + 832
    st.on_samples((_sample(k, period_us),), k * period_us * 1e-6)
    assert st.health.lost_samples == pytest.approx(831, abs=1)


def _status(t_us: int, port_deg: float, starboard_deg: float, *, override: bool) -> bytes:
    flags = p.StatusFlag.SESSION | p.StatusFlag.COMMANDED | (p.StatusFlag.OVERRIDE if override else 0)
    return p.encode_status(p.Status(flags=int(flags), t_us=t_us, last_command=0, port_cdeg=round(port_deg * 100),
                                    starboard_cdeg=round(starboard_deg * 100), crc_errors=0,
                                    commands_rejected=0, command_age_us=0))


def test_after_the_pilot_lets_go_control_resumes_from_the_fins_the_pilot_left() -> None:
    """Mutation: re-engage from 0 instead of the fins the board reports.

    The pilot overrides, leaves the fins at +8/-8 deg and lets go with the hull level: the first
    command holds them there (no jump to neutral), and control goes on from there.
    """
    st = Station(load_config())
    adopt(st)
    period_us, t = 9615, 0.0
    ticks: list[Tick] = []
    for k in range(120):  # ~1.2 s level: seeded and engaged
        t = k * period_us * 1e-6
        st.on_samples((_sample(k, period_us),), t)
        if k == 60:
            st.receive(_status(1_000_000 + k * period_us, 8.0, -8.0, override=True), t)
        if k == 90:
            st.receive(_status(1_000_000 + k * period_us, 8.0, -8.0, override=False), t)
        ticks.append(st.tick(t))
    assert ticks[59].state is not ControlState.OVERRIDE and ticks[75].state is ControlState.OVERRIDE
    resumed = ticks[90]
    assert resumed.state not in (ControlState.OVERRIDE, ControlState.STALE, ControlState.WAITING)
    assert resumed.port_deg == pytest.approx(8.0, abs=0.5) and resumed.starboard_deg == pytest.approx(-8.0, abs=0.5)


def test_round_trip_is_the_link_s_own_delay_not_counting_the_board_s_hold() -> None:
    """Mutation: the RTT adds the board's hold time (command_age) instead of subtracting it.

    15 ms each way on the simulated link: every command's round trip is 30 ms, however long the
    board held the command before its STATUS reported it.
    """
    cfg = load_config(overrides=["sim.link_latency_ms=15"])
    s = simulate_run(cfg, "calm", 3.0).summary
    assert s["rtt_p50_ms"] == pytest.approx(30.0, abs=0.5) and s["rtt_p99_ms"] == pytest.approx(30.0, abs=0.5)


# -- the run's summary ------------------------------------------------------------------------------------

def _tick(t_s: float, roll_deg: float) -> Tick:
    return Tick(t_s=t_s, state=ControlState.ACTIVE, roll_deg=roll_deg, rate_dps=0.0, rate_setpoint_dps=0.0,
                delta_deg=0.0, port_deg=0.0, starboard_deg=0.0, command_seq=None, frames=())


def test_return_time_runs_from_the_disturbance_to_the_first_tick_back_inside() -> None:
    """Mutation: the return time off by one period.

    At 100 Hz, a disturbance at 1 s holds roll at 5 deg (outside the 2 deg deadband) until the tick at
    1.49 s; from 1.50 s it is inside: roll returned 0.50 s after the disturbance.
    """
    m = RunMetrics(period_s=0.01, deadband_deg=2.0, delta_limit_deg=45.0, disturbance_at_s=1.0)
    for k in range(300):
        t = k * 0.01
        m.on_tick(_tick(t, 5.0 if 100 <= k < 150 else 0.0))
    assert m.summary()["return_time_s"] == pytest.approx(0.5, abs=1e-9)


# -- the dashboard ----------------------------------------------------------------------------------------

def test_the_horizon_shows_starboard_down_on_the_starboard_side() -> None:
    """Mutation: the dashboard horizon mirrored.

    Positive roll is starboard down: the vehicle's marker sits right of centre, toward the label
    'starboard down', and a port-down roll sits left, toward 'port down'.
    """
    for roll, side in ((12.0, "starboard down"), (-12.0, "port down")):
        text = horizon_bar(roll, 2.0).plain
        bar = text[text.index(f"{BAR_RANGE_DEG:g} ") + 3:text.rindex(f" {BAR_RANGE_DEG:g}")]
        marker, centre = bar.index("O"), len(bar) // 2
        label = text.index(side)
        assert (marker > centre) == (label > text.index("O")) and marker != centre
        assert abs(marker - centre) == round(abs(roll) / BAR_RANGE_DEG * centre)
