"""Roll estimation against simulated truth, with the sensor off the roll axis."""

from __future__ import annotations

import math
import random
from collections.abc import Iterable, Iterator
from dataclasses import replace

from hpsctl.core import protocol as p
from hpsctl.core.config import MountingConfig, SensorSimConfig
from hpsctl.core.estimator import EstimatorSettings, RollEstimator
from hpsctl.core.imu import DEG, Calibration, Scaler, SensorSettings, rotation_rpy_deg
from hpsctl.core.station import Station
from hpsctl.runtime.config_file import load_config
from hpsctl.sim.sensor import ImuSensor
from tests.conftest import adopt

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


def test_calibration_removes_gyro_bias_error() -> None:
    biased = SensorSimConfig(gyro_bias_dps=(3.0, 0.0, 0.0), gyro_noise_dps=0.0)
    still = [(k / ODR, 15 * DEG, 0.0, 0.0) for k in range(int(4 * ODR))]
    cal = Calibration(gyro_bias_rad_s=(3.0 * DEG, 0.0, 0.0))
    assert estimate_rmse((0, 0, 0), True, biased, cal, iter(still), skip_s=2.0) < 0.05
    assert estimate_rmse((0, 0, 0), True, biased, None, iter(still), skip_s=2.0) > 0.5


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
