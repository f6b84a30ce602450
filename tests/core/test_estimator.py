"""Roll estimation against simulated truth, with the sensor off the roll axis; at serial-monitor rates on a
capture synthesised here from first principles (not with hpsctl.sim); on the thesis's own capture."""

from __future__ import annotations

import math
import random
from collections.abc import Iterable, Iterator
from dataclasses import replace
from pathlib import Path

import pytest

from hpsctl.core import protocol as p
from hpsctl.core.config import MountingConfig, SensorSimConfig
from hpsctl.core.estimator import EstimatorSettings, RollEstimator
from hpsctl.core.imu import DEG, Calibration, Scaler, SensorSettings, rotation_rpy_deg
from hpsctl.core.station import Station
from hpsctl.log.reader import open_rows
from hpsctl.runtime.config_file import load_config
from hpsctl.runtime.replay import replay
from hpsctl.runtime.simulate import simulate, simulate_run
from hpsctl.sim.sensor import ImuSensor
from tests.conftest import ListLog, adopt

Motion = tuple[float, float, float, float]  # t (s), roll (rad), rate (rad/s), roll acceleration (rad/s^2)

ODR = 104.0


def oscillation(amplitude_deg: float, freq_hz: float, seconds: float) -> Iterator[Motion]:
    w = 2 * math.pi * freq_hz
    a = amplitude_deg * DEG
    for k in range(int(seconds * ODR)):
        t = k / ODR
        yield t, a * math.sin(w * t), a * w * math.cos(w * t), -a * w * w * math.sin(w * t)


def estimate_rmse(lever_arm: tuple[float, float, float], compensate: bool,
                  sensor: SensorSimConfig | None = None, calibration: Calibration | None = None,
                  motion: Iterable[Motion] | None = None, skip_s: float = 3.0) -> float:
    sensor = sensor or SensorSimConfig()
    mounting = MountingConfig(lever_arm_m=lever_arm)
    model = ImuSensor(sensor, mounting, random.Random(1))
    scaler = Scaler(SensorSettings("LSM6DS3", sensor.accel_fs_g, sensor.gyro_fs_dps, sensor.odr_hz),
                    rotation_rpy_deg(*mounting.board_to_vehicle_rpy_deg), calibration)
    est = RollEstimator(EstimatorSettings(lever_arm_m=lever_arm, lever_arm_compensation=compensate))
    sq, n = 0.0, 0
    for t, phi, rate, accel in motion or oscillation(10.0, 0.8, 30.0):
        c = model.read(phi, 0.0, (rate, 0.0, 0.0), (accel, 0.0, 0.0))
        est.update(t, scaler.gyro(*c[:3]), scaler.accel(*c[3:]))
        if t >= skip_s:
            sq += (est.roll_rad - phi) ** 2
            n += 1
    return math.sqrt(sq / n) / DEG


def test_accurate_while_oscillating_off_axis() -> None:
    arm = (0.4, 0.0, -0.3)
    with_comp = estimate_rmse(arm, True)
    without = estimate_rmse(arm, False)
    assert with_comp < 0.4
    assert without > 2 * with_comp  # the tangential/centripetal terms are real and removed


def test_on_axis_sensor_needs_no_compensation() -> None:
    assert estimate_rmse((0.0, 0.0, 0.0), False) < 0.3


def test_calibration_removes_the_gyro_bias_error_of_a_start_in_motion() -> None:
    """Rolling from the first sample (no still window to learn it from), an uncalibrated 3 deg/s bias
    costs a quarter of a degree over the first seconds while it is learnt, which calibration removes; a
    still start learns it itself."""
    biased = SensorSimConfig(gyro_bias_dps=(3.0, 0.0, 0.0), gyro_noise_dps=0.0)
    cal = Calibration(gyro_bias_rad_s=(3.0 * DEG, 0.0, 0.0))
    moving = list(oscillation(10.0, 0.8, 6.0))
    assert estimate_rmse((0, 0, 0), True, biased, cal, iter(moving), skip_s=0.5) < 0.1
    assert estimate_rmse((0, 0, 0), True, biased, None, iter(moving), skip_s=0.5) > 0.2
    still = [(k / ODR, 15 * DEG, 0.0, 0.0) for k in range(int(4 * ODR))]
    assert estimate_rmse((0, 0, 0), True, biased, None, iter(still), skip_s=2.0) < 0.05


def test_a_hull_released_at_the_first_sample_is_not_taken_for_a_still_one() -> None:
    """Mutation: a still run trusted from its first sample (no STILL_MIN_S).

    Released from 30 deg as the stream starts, the hull's first rates stay within the still run's 4 deg/s
    for a dozen samples; trusted as still, the accelerometer's lever-arm error there became 1.1 deg/s of
    bias and 0.4 deg of tracking error for seconds."""
    s = simulate(load_config(overrides=["sim.initial_roll_deg=30"]), "initial-roll", 10.0, open_loop=True,
                 score_truth=False)
    assert s["estimate_startup_error_deg"] < 0.2 and s["estimate_tracking_error_deg"] < 0.25


def _bias_after(seconds: float, motion: Iterable[Motion], bias_dps: float = 1.5) -> float:
    """The roll-rate bias the estimator holds after `seconds` of `motion` (deg/s), the gyro reading bias_dps."""
    model = ImuSensor(SensorSimConfig(gyro_bias_dps=(bias_dps, 0.0, 0.0)), MountingConfig(), random.Random(4))
    scaler = Scaler(SensorSettings("LSM6DS3", 2, 245, ODR), rotation_rpy_deg(180.0, 0.0, 0.0), None)
    est = RollEstimator(EstimatorSettings())
    for t, phi, rate, accel in motion:
        if t > seconds:
            break
        c = model.read(phi, 0.0, (rate, 0.0, 0.0), (accel, 0.0, 0.0))
        est.update(t, scaler.gyro(*c[:3]), scaler.accel(*c[3:]))
    return est.bias_rad_s / DEG


def test_the_bias_is_learnt_in_seconds_and_at_once_from_a_still_start() -> None:
    """Mutations: the still start-up window's noise-only accelerometer; the bias's start-up uncertainty.

    The old loop's slow root took 19 s (63 %); a still board gives the bias in 2 s, a rolling one in 10 s."""
    still = ((k / ODR, -5 * DEG, 0.0, 0.0) for k in range(int(3 * ODR)))
    assert _bias_after(2.0, still) == pytest.approx(1.5, abs=0.1)
    assert _bias_after(10.0, oscillation(10.0, 0.5, 12.0)) == pytest.approx(1.5, abs=0.15)


def test_residual_gyro_bias_is_tracked_out() -> None:
    biased = SensorSimConfig(gyro_bias_dps=(1.0, 0.0, 0.0))
    still = [(k / ODR, -5 * DEG, 0.0, 0.0) for k in range(int(150 * ODR))]
    assert estimate_rmse((0, 0, 0), True, biased, None, iter(still), skip_s=120.0) < 0.1


def test_board_timestamps_drive_it_not_host_arrival() -> None:
    """The same samples in bursts at odd host times give the same estimates."""
    cfg = load_config()
    model = ImuSensor(cfg.sim.sensor, cfg.mounting, random.Random(2))
    samples = []
    for k, (t, phi, rate, accel) in enumerate(oscillation(8.0, 0.5, 5.0)):
        c = model.read(phi, 0.0, (rate, 0, 0), (accel, 0, 0))
        samples.append(p.ImuSample(k & 0xFF, round(t * 1e6) & 0xFFFFFFFF, *c))

    def run(burst: int, host_dt: float) -> list[float]:
        st = Station(cfg)
        adopt(st)
        out = []
        for i in range(0, len(samples), burst):
            out += [e.roll_deg for e in st.on_samples(tuple(samples[i:i + burst]), i * host_dt)]
        return out

    steady = run(1, 0.0096)
    assert len(steady) == len(samples)
    assert run(7, 0.5) == steady


def test_board_time_wrap_does_not_disturb_the_estimate() -> None:
    cfg = load_config()
    wrapped = replace(cfg, sim=replace(cfg.sim, board_time_start_us=2**32 - 2_000_000))
    from tests.conftest import sim_run

    plain, _, _ = sim_run("calm", 6.0, seed=3, config=cfg)
    across, _, _ = sim_run("calm", 6.0, seed=3, config=wrapped)
    assert across["samples"] == plain["samples"]
    assert across["estimate_rmse_deg"] == plain["estimate_rmse_deg"]


# -- at a serial monitor's rates: a capture synthesised here, from first principles -----------------------
G = 9.80665
THESIS_SCALE = 8.75 / (250e3 / 32768)  # the thesis sketch's gyro scale read 12.8 % low: its lines print /1.1469
ARM_M = (0.3, 0.05, -0.2)  # the board 0.2 m above the roll axis, 0.3 m forward, 5 cm to starboard


def thesis_capture(path: Path, rate_hz: float, seconds: float = 60.0, *, seed: int = 1) -> list[float]:
    """Serial-monitor lines ('HH:MM:SS.mmm -> ax, ay, az, gx, gy, gz', g and deg/s, two decimals) of a board
    at ARM_M rolling 3 + 10 sin(2 pi 0.5 t) deg, pitched 4 deg, gyro biased 1.5 deg/s on roll; the true roll
    (deg) of each line.

    Rigid-body kinematics, written for this test: with pitch and yaw constant the body rates are (p, 0, 0),
    p = roll's derivative; the sensor accelerates w' x r + w x (w x r) about the fixed axis; the specific
    force is that minus gravity in body axes (x forward, y starboard, z down), g (sin th, -sin phi cos th,
    -cos phi cos th) with the sign flipped. The board lies component side up (board y, z = vehicle -y, -z).
    Noise: gyro 0.1 deg/s, accel 2 mg; stamps are the sample instants plus 4 ms and up to 4 ms of USB jitter.
    """
    rng = random.Random(seed)
    w = 2 * math.pi * 0.5
    amp, mean, theta = 10.0 * DEG, 3.0 * DEG, 4.0 * DEG
    _, ry, rz = ARM_M  # rx: the roll axis's own direction feels nothing of a roll
    lines, truth = [], []
    t0 = 22 * 3600 + 41 * 60 + 47.155
    for k in range(int(seconds * rate_hz)):
        t = k / rate_hz
        phi = mean + amp * math.sin(w * t)
        p, pd = amp * w * math.cos(w * t), -amp * w * w * math.sin(w * t)
        # w' x r + w x (w x r) with w = (p, 0, 0), w' = (pd, 0, 0)
        acc = (0.0, -pd * rz - p * p * ry, pd * ry - p * p * rz)
        f = (acc[0] + G * math.sin(theta), acc[1] - G * math.sin(phi) * math.cos(theta),
             acc[2] - G * math.cos(phi) * math.cos(theta))
        board_f, board_w = (f[0], -f[1], -f[2]), (p, 0.0, 0.0)  # (p, -q, -r), and q = r = 0
        accel_g = [v / G + rng.gauss(0.0, 0.002) for v in board_f]
        bias_dps = (1.5, 0.0, 0.0)
        gyro = [(v / DEG + b + rng.gauss(0.0, 0.1)) / THESIS_SCALE for v, b in zip(board_w, bias_dps, strict=True)]
        ts = (t0 + t + 0.004 + rng.uniform(0.0, 0.004)) % 86400
        values = ", ".join(f"{v:.2f}" for v in accel_g + gyro)
        lines.append(f"{int(ts // 3600):02d}:{int(ts % 3600 // 60):02d}:{ts % 60:06.3f} -> {values}")
        truth.append(phi / DEG)
    path.write_text("\n".join(lines) + "\n")
    return truth


def replayed_roll_deg(path: Path, overrides: Iterable[str] = ()) -> list[float]:
    """Each sample's roll estimate as `hpsctl replay` makes it (in process)."""
    _, rows = open_rows(path)
    result = replay(rows, load_config(overrides=list(overrides)), has_commands=False, keep_rows=True)
    return [r.roll_deg for r in result.rows if r.kind == "imu" and r.roll_deg is not None]


def capture_rmse(tmp_path: Path, rate_hz: float, windows_s: Iterable[tuple[float, float]] = ((40.0, 60.0),),
                 seconds: float = 60.0) -> list[float]:
    """Roll RMSE (deg) of the replayed estimate over each window of a synthesised capture."""
    path = tmp_path / f"capture_{rate_hz:g}hz.txt"
    truth = thesis_capture(path, rate_hz, seconds)
    est = replayed_roll_deg(path, [f"mounting.lever_arm_m={list(ARM_M)}"])
    assert len(est) == len(truth)
    out = []
    for start_s, end_s in windows_s:
        sq = [(e - x) ** 2 for k, (e, x) in enumerate(zip(est, truth, strict=True)) if start_s <= k / rate_hz < end_s]
        out.append(math.sqrt(sum(sq) / len(sq)))
    return out


@pytest.mark.parametrize(("rate_hz", "limit_deg"), [(10.0, 0.2), (5.0, 0.3), (2.0, 0.45)])
def test_a_thesis_format_capture_at_a_serial_monitor_s_rates(tmp_path: Path, rate_hz: float,
                                                              limit_deg: float) -> None:
    """Mutations: the newest rate alone integrated (no trapezoid), the quadratic's correction dropped, the
    integration's error left out of the angle's uncertainty, a 0.1 s max-dt clamp.

    Issue 26 measured, over 40-60 s after the bias settled: 10 Hz 1.01, 5 Hz 3.62, 2 Hz 5.86 deg, and asks
    for 0.2, 0.3 and 0.6; 2 Hz is held to 0.45 here (0.28-0.30 over seeds 1-3), which the integration term
    left out of the angle's variance breaks (0.55-0.57)."""
    assert capture_rmse(tmp_path, rate_hz)[0] <= limit_deg


def test_a_thesis_format_capture_at_50_hz_from_its_first_line(tmp_path: Path) -> None:
    """Rolling from the first line with a 1.5 deg/s bias: 0-10 s and, settled, 20-30 s (issue 26: 1.19 deg
    over 0-10 s, 0.26 over 40-60 s)."""
    first, settled = capture_rmse(tmp_path, 50.0, ((0.0, 10.0), (20.0, 30.0)), seconds=30.0)
    assert first <= 0.3 and settled <= 0.1


FIXTURES = Path(__file__).parents[1] / "fixtures"


def test_the_thesis_s_own_capture_of_a_board_standing_still() -> None:
    """Fig. 4.3's twenty lines (tests/fixtures/README.md), replayed as they are: a board that never moved,
    its gyro reading -1.5, -4, -2 deg/s of bias, 39 deg nose up. Every estimate after the first stays within
    1 deg of the accelerometer's roll (issue 26: -56.0 at 6 s, -60.6 at 7 s, -59.3 after 19 s)."""
    lines = (FIXTURES / "thesis_fig4_3.txt").read_text().splitlines()
    assert len(lines) == 20
    accel = [[float(v) for v in line.split("->")[1].split(",")[:3]] for line in lines]
    # board y, z are vehicle -y, -z: roll = atan2(-f_y, -f_z) in the vehicle frame
    still_roll = sum(math.atan2(a[1], a[2]) for a in accel) / len(accel) / DEG
    assert still_roll == pytest.approx(-54.3, abs=0.2)
    est = replayed_roll_deg(FIXTURES / "thesis_fig4_3.txt")
    assert len(est) == 20
    assert max(abs(e - still_roll) for e in est[1:]) < 1.0, est


def test_a_pause_in_a_capture_is_counted_and_the_roll_after_it_is_gravity_s(tmp_path: Path) -> None:
    """Mutation: no gap rule. A 10 Hz capture whose monitor paused 3 s: the replay's summary counts the gap
    (`estimator_gaps`), and the estimate after it restarts from gravity instead of guessing the 3 s of roll
    from the two samples around it; within 0.5 s it tracks again."""
    path = tmp_path / "paused.txt"
    truth = thesis_capture(path, 10.0, 30.0)
    lines = path.read_text().splitlines()
    kept = [k for k in range(len(lines)) if not 200 <= k < 230]  # 20-23 s: nothing
    path.write_text("\n".join(lines[k] for k in kept) + "\n")
    _, rows = open_rows(path)
    result = replay(rows, load_config(overrides=[f"mounting.lever_arm_m={list(ARM_M)}"]), has_commands=False,
                    keep_rows=True)
    assert result.summary["estimator_gaps"] == 1
    est = [r.roll_deg for r in result.rows if r.kind == "imu" and r.roll_deg is not None]
    assert len(est) == len(kept)
    after = [(e, truth[k]) for e, k in zip(est, kept, strict=True) if 235 <= k < 300]
    assert max(abs(e - x) for e, x in after) < 0.5


@pytest.mark.parametrize("channel", range(6))
def test_a_still_run_ends_at_a_change_on_any_one_axis(channel: int) -> None:
    """Mutation: an axis's rate or force left out of the still check (written out axis by axis for speed).

    A board still for 0.2 s, then one sample moved on one channel only (a rate by 5 deg/s, past STILL_RAD_S's 4;
    a force by 0.05 g, past STILL_G's 0.03): the still run (the estimator's `_still`) ends there, and not before."""
    est = RollEstimator(EstimatorSettings())
    g = 9.80665
    for k in range(20):
        est.update(k / 104, (0.0, 0.0, 0.0), (0.0, 0.0, -g))
    assert est._still
    w, f = [0.0, 0.0, 0.0], [0.0, 0.0, -g]
    if channel < 3:
        w[channel] = 5.0 * DEG
    else:
        f[channel - 3] += 0.05 * g
    est.update(20 / 104, (w[0], w[1], w[2]), (f[0], f[1], f[2]))
    assert not est._still


# -- in a turn: the hull's own acceleration along its path -------------------------------------------------------


def _turn_error_deg(*overrides: str) -> tuple[float, float, float]:
    """The course's 180 deg turn at 0.5 m/s (the helm from 20 s), open loop on the simulator (the fins neutral, so
    the turn's roll moment leans the hull, where the cascade, with no band, would hold it level): (the largest and
    the mean |estimate - true roll| from 22 s to 30 s, the true roll's rise from before the turn)."""
    log = ListLog()
    simulate_run(load_config(overrides=list(overrides)), "course", 30.0, 0, open_loop=True, log=log)
    rows = [(r.host_time_s, r.roll_deg, r.true_roll_deg) for r in log.rows
            if r.kind == "imu" and r.roll_deg is not None and r.true_roll_deg is not None]
    turning = [abs(e - t) for s, e, t in rows if 22.0 <= s < 30.0]
    before = [t for s, _, t in rows if 10.0 <= s < 20.0]
    during = [t for s, _, t in rows if 22.0 <= s < 30.0]
    return max(turning), sum(turning) / len(turning), sum(during) / len(during) - sum(before) / len(before)


def test_in_a_turn_the_estimate_follows_the_true_roll() -> None:
    """Mutation: the path's u r term left out of the estimator (`turn_compensation` off, or main before it): the
    accelerometer reads the turn's 0.063 m/s^2 across the hull as 0.36 deg of roll (closed loop, the integrator
    then holds the estimate at the setpoint and the true roll sits past it): open loop, from 22 s to 30 s on seed
    0, the error is at most 0.38 deg, 0.33 on average without the term; with it, 0.018 and 0.009 deg (the
    simulated gyro's noise), the hull leaning 0.37 deg more than before the turn.
    Two cores' CPU: about 2 s."""
    worst, mean, rise = _turn_error_deg()
    assert rise > 0.2  # the turn leans the hull: the figure is taken where the term matters
    assert worst < 0.1 and mean < 0.04, (worst, mean)


def test_the_turn_term_takes_the_yaw_rate_less_a_still_start_s_bias() -> None:
    """Mutations: the still run's yaw rate not taken as bias; the term's sign or axis wrong; the bias learnt again
    after a gap. A board that sat still at start-up with a 1 deg/s yaw bias, then a steady turn of 0.1 rad/s at
    0.5 m/s, level, with a 1 s gap in it (the turn after it is as steady as a still board): the roll is 0."""
    est = RollEstimator(EstimatorSettings())
    est.speed_m_s = 0.5
    bias = 1.0 * DEG
    t = 0.0
    for _ in range(int(2.0 * ODR)):  # still: only the bias
        est.update(t, (0.0, 0.0, bias), (0.0, 0.0, -9.80665))
        t += 1 / ODR
    for k in range(int(20.0 * ODR)):  # turning to starboard: the path's acceleration to starboard, u r
        est.update(t, (0.0, 0.0, 0.1 + bias), (0.0, 0.5 * 0.1, -9.80665))
        t += 1.0 if k == int(5.0 * ODR) else 1 / ODR
    assert est.gaps == 1
    # without the bias: 0.05 deg; without the term 0.31; learnt again after the gap: 0.29
    assert abs(est.roll_rad / DEG) < 0.005, est.roll_rad / DEG


def test_a_log_recorded_before_the_turn_term_replays_without_it() -> None:
    from hpsctl.core.config import to_dict, upgrade_recorded

    recorded = to_dict(load_config())
    del recorded["estimator"]["turn_compensation"]
    notes = upgrade_recorded(recorded)
    assert recorded["estimator"]["turn_compensation"] is False and any("turn_compensation" in n for n in notes)
    now = to_dict(load_config())
    assert upgrade_recorded(now) == [] and now["estimator"]["turn_compensation"] is True  # a log of today's
