"""The simulator's C kernel (hpsctl/sim/_kernel.c) against the Python it stands in for: the same bits.

RollPlant and ImuSensor run the kernel where the install built it, and their own Python where it did not; both
must give the same simulation, so the kernel is held here to the Python step by step, and a whole run to the
same rows. test_plant.py holds the plant, whichever runs, to textbook RK4 and to physics."""

from __future__ import annotations

import math
import random
import shutil
import sys
import sysconfig
import types
from typing import Any

import pytest

from hpsctl.core.kernel import load_kernel
from hpsctl.runtime.config_file import load_config
from hpsctl.runtime.simulate import simulate_run
from hpsctl.sim import kernel
from hpsctl.sim.plant import RollPlant
from hpsctl.sim.sensor import ImuSensor

needs_kernel = pytest.mark.skipif(kernel.compiled is None, reason="the simulator's C kernel is not built here")


def _compiler() -> bool:
    cc = (sysconfig.get_config_var("CC") or "cc").split()[0]
    return shutil.which(cc) is not None and sys.platform != "win32"


@pytest.mark.skipif(not _compiler(), reason="no C compiler: the install runs the simulator's Python")
def test_an_install_with_a_c_compiler_runs_the_compiled_kernel() -> None:
    """The default install's speed (docs/benchmarks.md) is the kernel's: setup.py must have built it."""
    assert kernel.compiled is not None, "setup.py did not build hpsctl/sim/_kernel.c: pip install -e . again"
    assert kernel.compiled.API == kernel.API


def test_a_kernel_of_another_version_is_not_used(monkeypatch: pytest.MonkeyPatch) -> None:
    old = types.ModuleType("hpsctl.sim._kernel")
    old.API = kernel.API - 1  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "hpsctl.sim._kernel", old)
    monkeypatch.delattr("hpsctl.sim._kernel", raising=False)
    assert load_kernel("hpsctl.sim._kernel", kernel.API) is None


def _pure(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(kernel, "compiled", None)


@needs_kernel
@pytest.mark.parametrize(("rudders", "speed"), [(0, 0.5), (1, 0.3), (2, 2.0), (2, 0.0)])
def test_the_kernels_acceleration_is_the_pythons_bit_for_bit(rudders: int, speed: float,
                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = load_config(overrides=[f"fins.rudder_count={rudders}"])
    compiled = RollPlant(cfg.vehicle, cfg.fins)
    _pure(monkeypatch)
    accel = RollPlant(cfg.vehicle, cfg.fins)._accel
    rng = random.Random(rudders)
    for _ in range(5000):
        # fin angles and roll rates from level flight to deep stall and past broadside, both signs, exact zeros
        port, stbd = (rng.choice([0.0, -0.0, rng.uniform(-2.0, 2.0), rng.uniform(-0.35, 0.35)]) for _ in "ps")
        roll, rate, m = rng.uniform(-1, 1), rng.choice([0.0, -0.0, rng.uniform(-3, 3), rng.uniform(-30, 30)]), \
            rng.uniform(-20, 20)
        y1, y2 = (rng.choice([0.0, rng.uniform(-50, 50)]) for _ in "12")  # the lift's lag states, N m
        want = accel(roll, rate, m, port, stbd, speed, y1, y2)
        got = compiled._accel(roll, rate, m, port, stbd, speed, y1, y2)
        assert [x.hex() for x in got] == [x.hex() for x in want], (port, stbd, roll, rate)


@needs_kernel
def test_the_kernels_rk4_and_surge_steps_are_the_pythons_bit_for_bit(monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = load_config()
    compiled = RollPlant(cfg.vehicle, cfg.fins, 3.0)
    _pure(monkeypatch)
    pure = RollPlant(cfg.vehicle, cfg.fins, 3.0)
    assert compiled._advance is not None and pure._advance is None  # the one compiled, the other the Python
    rng = random.Random(5)
    for i in range(3000):
        dt, m = rng.uniform(1e-5, 0.012), rng.uniform(-40, 40)
        power = rng.choice([None, 0.0, -1.0, rng.uniform(0, 30), rng.uniform(0, 0.01)])
        port_t, stbd_t = rng.uniform(-0.8, 0.8), rng.uniform(-0.8, 0.8)
        speed = rng.choice([0.0, 1e-4, rng.uniform(0, 1.5)]) if i % 50 == 0 else None  # from rest, or gliding
        for plant in (compiled, pure):
            if speed is not None:
                plant.set_speed(speed)
            plant.step(dt, port_t, stbd_t, m, power)
        assert [x.hex() for x in (compiled.roll_rad, compiled.rate_rad_s, compiled.port_rad, compiled.starboard_rad,
                                  compiled.speed_m_s, *compiled.lift_lag_n_m)] == \
            [x.hex() for x in (pure.roll_rad, pure.rate_rad_s, pure.port_rad, pure.starboard_rad, pure.speed_m_s,
                               *pure.lift_lag_n_m)]


@needs_kernel
def test_the_kernels_surge_step_is_surge_step_bit_for_bit() -> None:
    """Over glides, sprints and steps long enough to take the midpoint below zero (clamped, as Surge.step)."""
    from hpsctl.core.surge import Surge

    cfg = load_config()
    advance = RollPlant(cfg.vehicle, cfg.fins)._advance
    assert advance is not None
    rng = random.Random(8)
    for _ in range(20000):
        dt = rng.choice([rng.uniform(1e-5, 0.012), rng.uniform(0.1, 100.0)])
        power = rng.choice([0.0, -0.0, -2.0, rng.uniform(0.0, 60.0), rng.uniform(0.0, 1e-3)])
        speed = rng.choice([0.0, rng.uniform(0.0, 1e-3), rng.uniform(0.0, 3.0), rng.uniform(3.0, 30.0)])
        surge = Surge(cfg.vehicle, speed)
        surge.step(dt, power)
        # a single roll substep (max_substep = dt): the surge does not read them, and 100 s in 2 ms substeps is
        # 50 000 RK4 steps a call (the test took 268 s of CPU)
        assert advance(dt, dt, 0.0, 0.0, 0.0, 0.0, power, speed, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)[6].hex() == \
            surge.speed_m_s.hex(), (dt, power, speed)


@needs_kernel
def test_the_kernel_says_a_diverging_vehicle_as_the_python_does(monkeypatch: pytest.MonkeyPatch) -> None:
    from hpsctl.core.errors import HpsctlError

    cfg = load_config()
    for pure in (False, True):
        if pure:
            _pure(monkeypatch)
        plant = RollPlant(cfg.vehicle, cfg.fins)
        with pytest.raises(HpsctlError, match="diverged"):
            plant.step(0.01, 0.0, 0.0, math.inf)


@needs_kernel
@pytest.mark.parametrize("kept_back", [False, True])
def test_the_kernels_imu_reading_is_the_pythons_bit_for_bit(kept_back: bool,
                                                            monkeypatch: pytest.MonkeyPatch) -> None:
    """Readings and the noise generator's state after them, with a mounting error and a lever arm, from a fresh
    generator and from one that keeps a normal back (gauss draws its normals in pairs)."""
    cfg = load_config(overrides=["mounting.lever_arm_m=[0.02, -0.05, 0.11]", "sim.sensor.gyro_bias_dps=[0.3, -1, 2]",
                                 "sim.sensor.accel_offset_mg=[5, -9, 14]", "sim.sensor.accel_scale=[1.01, 0.98, 1]"])
    rngs = random.Random(11), random.Random(11)
    if kept_back:
        for r in rngs:
            r.gauss(0.0, 1.0)
    compiled = ImuSensor(cfg.sim.sensor, cfg.mounting, rngs[0], (1.5, -2.0, 3.0))
    _pure(monkeypatch)
    pure = ImuSensor(cfg.sim.sensor, cfg.mounting, rngs[1], (1.5, -2.0, 3.0))
    motion = random.Random(3)
    for i in range(4000):
        roll, pitch = motion.uniform(-1.6, 1.6), motion.choice([0.0, motion.uniform(-0.5, 0.5)])
        scale = 1.0 if i % 10 else 60.0  # now and then past the int16 range: saturated counts
        w = tuple(motion.uniform(-2, 2) * scale for _ in "xyz")
        wdot = tuple(motion.uniform(-20, 20) * scale for _ in "xyz")
        centripetal = motion.choice([0.0, motion.uniform(-1, 1)])
        args: tuple[Any, ...] = (roll, pitch, w, wdot, centripetal)
        assert compiled.read(*args) == pure.read(*args), args
    assert compiled.rng_state() == pure.rng_state()


@needs_kernel
def test_a_run_on_the_kernel_is_a_run_on_the_python_row_for_row(monkeypatch: pytest.MonkeyPatch) -> None:
    """A whole closed loop, the board's noise, disturbance, surge, servos and all: the same log rows and summary
    (the detail column holds each run's random session challenge)."""
    cfg = load_config()
    runs = []
    for pure in (False, True):
        if pure:
            _pure(monkeypatch)
        rows: list[Any] = []
        log = types.SimpleNamespace(write=rows.append)
        run = simulate_run(cfg, "course", 6.0, seed=4, log=log)
        assert (run.board.plant._advance is None) == pure
        runs.append(([{k: v for k, v in r._asdict().items() if k != "detail"} for r in rows], run.summary))
    assert len(runs[0][0]) > 1000
    assert runs[0] == runs[1]


def _frames_of_pieces(sensor: ImuSensor, twin: ImuSensor, motion: random.Random, *, samples: int, seq: int,
                      t_us: int, step_us: int, key: bytes | None) -> tuple[bytes, list[Any]]:
    """One IMU frame built of `sensor.piece`s as the simulated board builds it, and its samples as `twin.read`
    gives them (a sensor like it, from the same generator state)."""
    from hpsctl.core import protocol as p

    pieces, want, prev = [], [], -1
    for k in range(samples):
        roll, pitch = motion.uniform(-1.6, 1.6), motion.choice([0.0, motion.uniform(-0.5, 0.5)])
        w: Any = tuple(motion.uniform(-2, 2) * (60.0 if k == 2 else 1.0) for _ in "xyz")  # one saturates
        wdot: Any = tuple(motion.uniform(-20, 20) for _ in "xyz")
        c = motion.choice([0.0, motion.uniform(-1, 1)])
        t = (t_us + k * step_us) & 0xFFFFFFFF
        alone = samples == 1 and key is None
        pieces.append(sensor.piece(roll, pitch, w, wdot, c, seq=(seq + k) & 0xFF, t_us=t, prev_t_us=prev,
                                   seal=alone))
        want.append(p.ImuSample((seq + k) & 0xFF, t, *twin.read(roll, pitch, w, wdot, c)))
        prev = t
    body = b"".join(pieces)
    if samples == 1 and key is None:
        return body, want
    return p.seal(body if key is None else body + p.auth_tag(key, 7, body, 3)), want


@pytest.mark.parametrize("pure", [False, True])
@pytest.mark.parametrize(("samples", "seq", "t_us", "key"), [
    (1, 0, 1000, None), (1, 255, 0xFFFFFFF0, b"k" * 16), (3, 254, 0xFFFFD000, None), (16, 0, 0, None),
    (16, 250, 0xFFFFFF00, b"k" * 16)])
def test_an_imu_frame_of_the_sensors_pieces_is_protocols_frame_of_its_readings(
        pure: bool, samples: int, seq: int, t_us: int, key: bytes | None, monkeypatch: pytest.MonkeyPatch) -> None:
    """The board sends frames of `ImuSensor.piece`s (the kernel's bytes, where built): byte for byte what
    protocol.encode_imu (held to tests/vectors/) makes of the same readings, seq and board time wrapping, a frame
    of sixteen, signed or not; and the station's decoder reads the readings back."""
    from hpsctl.core import protocol as p

    if pure:
        _pure(monkeypatch)
    elif kernel.compiled is None:
        pytest.skip("the simulator's C kernel is not built here")
    cfg = load_config(overrides=["mounting.lever_arm_m=[0.02, -0.05, 0.11]", "sim.sensor.gyro_bias_dps=[0.3, -1, 2]"])
    sensor, twin = (ImuSensor(cfg.sim.sensor, cfg.mounting, random.Random(samples + seq), (1.5, -2.0, 3.0))
                    for _ in "st")
    assert (sensor._compiled is None) == pure
    twin._compiled = None  # its own Python's read
    frame, want = _frames_of_pieces(sensor, twin, random.Random(seq), samples=samples, seq=seq, t_us=t_us,
                                    step_us=9615, key=key)
    assert frame == p.encode_imu(want, key=key, nonce=7, epoch=3)
    assert any(c in (32767, -32768) for s in want for c in s[2:]) == (samples > 2)
    decoded = p.decode(frame)
    assert list(decoded.samples) == want  # type: ignore[union-attr]


@needs_kernel
def test_the_kernels_imu_pieces_are_the_pythons_bit_for_bit(monkeypatch: pytest.MonkeyPatch) -> None:
    """Heads, sealed heads and later samples, and the noise generator's state after them; a step over 65.535 ms
    refused by both, as encode_imu refuses it."""
    cfg = load_config()
    compiled = ImuSensor(cfg.sim.sensor, cfg.mounting, random.Random(2))
    _pure(monkeypatch)
    pure = ImuSensor(cfg.sim.sensor, cfg.mounting, random.Random(2))
    motion = random.Random(9)
    for _ in range(3000):
        roll, rate = motion.uniform(-1.6, 1.6), motion.uniform(-3, 3)
        t = motion.getrandbits(32)
        prev = motion.choice([-1, (t - motion.randrange(0, 0x10000)) & 0xFFFFFFFF])
        kw: dict[str, Any] = {"seq": motion.randrange(256), "t_us": t, "prev_t_us": prev,
                              "seal": motion.random() < 0.5}
        args: tuple[Any, ...] = (roll, 0.0, (rate, 0.1, -0.2), (motion.uniform(-9, 9), 0.0, 0.0), 0.0)
        assert compiled.piece(*args, **kw) == pure.piece(*args, **kw), kw
    assert compiled.rng_state() == pure.rng_state()
    for sensor in (compiled, pure):
        with pytest.raises(ValueError, match=r"65\.536 ms"):
            sensor.piece(0.0, 0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, seq=1, t_us=0x10000, prev_t_us=0,
                         seal=False)


@needs_kernel
def test_the_kernels_plain_command_is_protocols_decode_of_an_unsigned_command() -> None:
    """Fields for exactly the frames protocol.decode reads as an unsigned COMMAND, None for every other: signed
    ones, other types, a bit flipped anywhere (CRC), a byte short or over, the AUTH flag without a tag; negative
    deflections, large counters."""
    from hpsctl.core import protocol as p

    plain = kernel.compiled.plain_command  # type: ignore[union-attr]
    rng = random.Random(4)
    frames = [p.encode_open(challenge=7), p.encode_command(3, 1, 2, key=b"k" * 16, nonce=9)]
    for _ in range(3000):
        flags = rng.choice([0, int(p.CommandFlag.NEUTRAL), int(p.CommandFlag.CLOSE), rng.randrange(0x80)])
        raw = p.encode_command(rng.choice([0, 1, rng.getrandbits(32)]), rng.randrange(-32768, 32768),
                               rng.randrange(-32768, 32768), flags)
        frames.append(raw)
        k = rng.randrange(len(raw))
        frames.append(raw[:k] + bytes([raw[k] ^ (1 << rng.randrange(8))]) + raw[k + 1:])
        frames.append(raw[:rng.randrange(len(raw))])
        frames.append(raw + bytes([rng.randrange(256)]))
        frames.append(p.seal(bytes([raw[0], raw[1] | 0x80]) + raw[2:-2]))  # AUTH without its tag: bad_length
    decoded = 0
    for raw in frames:
        try:
            frame = p.decode(raw)
        except p.FrameError:
            frame = None
        if isinstance(frame, p.Command) and frame.tag is None:
            assert plain(raw) == (frame.flags, frame.counter, frame.port_cdeg, frame.starboard_cdeg), raw.hex()
            decoded += 1
        else:
            assert plain(raw) is None, raw.hex()
    assert decoded == 3000  # the unchanged ones: the CRC catches every single flipped bit
