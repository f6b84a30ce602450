"""The station's C kernel (hpsctl/core/_kernel.c) against the Python it stands in for: the same bits.

RollEstimator runs the kernel's filter where the install built it, and its own Python (`_PythonEstimator`) where it
did not; both must give the same estimates, so the kernel is held here to the Python sample by sample through every
branch of the filter (the seed, knocks, the still run, gaps, slow intervals, the lever arm, the turn), and a whole
closed-loop run and its replay to the same rows."""

from __future__ import annotations

import math
import os
import random
import shutil
import signal
import sys
import sysconfig
import types
from importlib.machinery import EXTENSION_SUFFIXES
from pathlib import Path
from typing import Any

import pytest

from hpsctl.core import kernel
from hpsctl.core.board_clock import BoardClock
from hpsctl.core.estimator import EstimatorSettings, RollEstimator
from hpsctl.core.health import SampleSequence
from hpsctl.core.imu import Calibration, Scaler, SensorSettings, Vec3, rotation_rpy_deg
from hpsctl.core.protocol import ImuSample
from hpsctl.runtime import compiled as compiled_check
from hpsctl.runtime.compiled import stale_compiled, unbuilt_kernels
from hpsctl.runtime.config_file import load_config
from hpsctl.runtime.simulate import simulate_run

needs_kernel = pytest.mark.skipif(kernel.compiled is None, reason="the station's C kernel is not built here")
G = 9.80665


def _compiler() -> bool:
    cc = (sysconfig.get_config_var("CC") or "cc").split()[0]
    return shutil.which(cc) is not None and sys.platform != "win32"


@pytest.mark.skipif(not _compiler(), reason="no C compiler: the install runs the station's Python")
def test_an_install_with_a_c_compiler_runs_the_compiled_estimator() -> None:
    """The default install's replay speed (docs/benchmarks.md) is the kernel's: setup.py must have built it."""
    assert kernel.compiled is not None, "setup.py did not build hpsctl/core/_kernel.c: pip install -e . again"
    assert kernel.compiled.API == kernel.API
    assert type(RollEstimator(EstimatorSettings())._k).__name__ == "Estimator"


def test_a_kernel_of_another_version_is_not_used(monkeypatch: pytest.MonkeyPatch) -> None:
    old = types.ModuleType("hpsctl.core._kernel")
    old.API = kernel.API - 1  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "hpsctl.core._kernel", old)
    monkeypatch.delattr("hpsctl.core._kernel", raising=False)
    assert kernel.load_kernel("hpsctl.core._kernel", kernel.API) is None


def test_an_edited_kernel_source_is_named_at_start(tmp_path: Path) -> None:
    """`hpsctl` warns at start of a .c edited after its build (hpsctl.commands.entry): core/ is among the folders
    it looks in, and so is log/, which mypyc does not compile (the reader's kernel)."""
    sources = []
    for folder, name in (("core", "_kernel"), ("log", "_reader")):
        (tmp_path / folder).mkdir()
        for path, at_s in ((tmp_path / folder / f"{name}.c", 1010.0),
                           (tmp_path / folder / f"{name}{EXTENSION_SUFFIXES[0]}", 1000.0)):
            path.write_bytes(b"")
            os.utime(path, (at_s, at_s))
        sources.append(str(tmp_path / folder / f"{name}.c"))
    assert stale_compiled(str(tmp_path)) == sources


def test_a_kernel_source_without_its_build_is_named(tmp_path: Path) -> None:
    """A checkout installed where no compiler worked runs the Python: `hpsctl` says so at start. Not said for a
    built kernel, nor for an install without the sources (a wheel)."""
    for folder, name in (("core", "_kernel"), ("sim", "_kernel"), ("log", "_reader"), ("runtime", "_kernel")):
        (tmp_path / folder).mkdir()
        (tmp_path / folder / f"{name}.c").write_text("")
    (tmp_path / "sim" / f"_kernel{EXTENSION_SUFFIXES[0]}").write_bytes(b"")
    assert unbuilt_kernels(str(tmp_path)) == [str(tmp_path / "core" / "_kernel.c"), str(tmp_path / "log" / "_reader.c")]
    (tmp_path / "log" / f"_reader{EXTENSION_SUFFIXES[0]}").write_bytes(b"")
    (tmp_path / "core" / "_kernel.c").unlink()
    assert unbuilt_kernels(str(tmp_path)) == []
    assert unbuilt_kernels() == ([] if kernel.compiled is not None else [os.path.join(compiled_check.PACKAGE, "core",
                                                                                      "_kernel.c")])


def test_hpsctl_says_at_start_which_kernel_is_not_built(monkeypatch: pytest.MonkeyPatch,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    from hpsctl.commands import cli, entry

    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    monkeypatch.setattr(compiled_check, "unbuilt_kernels", lambda: ["/pkg/core/_kernel.c"])
    monkeypatch.setattr(compiled_check, "stale_compiled", lambda: ["/pkg/core/_kernel.c"])
    monkeypatch.setattr(cli, "main", lambda: None)
    try:
        entry.main()
    finally:
        for s, handler in saved.items():
            signal.signal(s, handler)
    err = capsys.readouterr().err.splitlines()
    assert err == ["hpsctl: warning: /pkg/core/_kernel.c was edited after it was compiled, and the compiled module "
                   "runs instead: rebuild (.venv/bin/pip install -e . in a checkout, HPSCTL_COMPILE=1 .venv/bin/pip "
                   "install . for the mypyc build) or delete hpsctl's .so files",
                   "hpsctl: note: /pkg/core/_kernel.c is not compiled, so its Python runs (the same numbers, slower): "
                   "install a C compiler and Python's headers, then .venv/bin/pip install -e . again"]


def _pure(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(kernel, "compiled", None)


def _state(est: RollEstimator) -> list[Any]:
    """Everything the filter tells, floats by their bits."""
    values = [est.roll_rad, est.rate_rad_s, est.seeded, est.pitch_rad, est.bias_rad_s, est.pitch_bias_rad_s,
              est.gaps, est.longest_gap_s, est.initialised, est.samples, est._still, est.speed_m_s]
    return [v.hex() if isinstance(v, float) else v for v in values]


def _stream(rng: random.Random, n: int) -> list[tuple[float, Vec3, Vec3, float | None]]:
    """Samples that take the filter through each of its branches: (t_s, w, f, a new speed or None)."""
    out: list[tuple[float, Vec3, Vec3, float | None]] = []
    t, roll, still = 0.0, rng.uniform(-0.5, 0.5), rng.random() < 0.7
    spin = rng.choice([0.0, 0.0, 5.0, -5.0])  # a hull rolling over and over: the roll wraps at +-180 deg
    for k in range(n):
        dt = rng.choice([1 / 104] * 30 + [1 / 104 * rng.uniform(0.5, 1.5), 0.1, 0.3, 0.5, 0.0, -0.01, 1.5, 5.0])
        if k > 60 or not still:
            still = False
        t += dt
        rate = 0.0 if still else spin + rng.choice([rng.uniform(-0.5, 0.5), rng.uniform(-3, 3), 0.0])
        roll += rate * max(dt, 0.0)
        w = (rate, 0.0 if still else rng.uniform(-0.3, 0.3), 0.0 if still else rng.uniform(-0.3, 0.3))
        knock = rng.choice([1.0] * 20 + [0.2, 3.0, 1.1])
        noise = 0.0 if still else 0.2
        f = (knock * rng.gauss(0.0, noise), -G * math.sin(roll) * knock + rng.gauss(0.0, noise),
             -G * math.cos(roll) * knock + rng.gauss(0.0, noise))
        speed = rng.choice([0.0, 0.5, 1.3]) if rng.random() < 0.02 else None
        out.append((t, w, f, speed))
    return out


SETTINGS = [
    EstimatorSettings(),
    EstimatorSettings(lever_arm_m=(0.02, -0.05, 0.11)),
    EstimatorSettings(lever_arm_m=(0.4, 0.0, -0.3), lever_arm_compensation=False, turn_compensation=False),
    EstimatorSettings(time_constant_s=0.3, bias_time_constant_s=0.5, accel_gate_g=0.4, lever_arm_m=(0.0, 0.1, 0.0),
                      rate_derivative_cutoff_hz=2.0),
]


@needs_kernel
@pytest.mark.parametrize("which", range(len(SETTINGS)))
def test_the_kernels_estimates_are_the_pythons_bit_for_bit(which: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """Sample by sample, every figure the filter tells, after each of 3000 samples of ten streams: at 104 Hz and
    at 2-10 Hz (the quadratic's terms), with gaps, duplicates and backwards steps, knocks that are not gravity, a
    still start and none, the water speed changing (the turn's term), a hull rolling over both ways (the roll's
    wrap at +-180 deg), resets."""
    settings = SETTINGS[which]
    compiled = RollEstimator(settings)
    _pure(monkeypatch)
    pure = RollEstimator(settings)
    assert type(compiled._k).__name__ == "Estimator" and type(pure._k).__name__ == "_PythonEstimator"
    rng = random.Random(which)
    for run in range(10):
        for est in (compiled, pure):
            est.reset()
        for t, w, f, speed in _stream(rng, 300):
            for est in (compiled, pure):
                if speed is not None:
                    est.speed_m_s = speed
                est.update(t, w, f)
            assert _state(compiled) == _state(pure), (run, t)
    assert compiled.gaps > 5 and compiled.samples > 0
    for est in (compiled, pure):  # a reset forgets all but the speed and the gaps' counts, as a new estimator's
        fresh = RollEstimator(settings)
        fresh.speed_m_s = est.speed_m_s
        est.reset()
        assert _state(est)[:6] + _state(est)[8:] == _state(fresh)[:6] + _state(fresh)[8:]


SCALERS = [
    Scaler(SensorSettings("LSM6DS3TR-C", 4, 245, 104.0), rotation_rpy_deg(0.0, 0.0, 0.0)),
    Scaler(SensorSettings("LSM6DSOX", 16, 2000, 208.0), rotation_rpy_deg(180.0, 0.0, 90.0),
           Calibration(gyro_bias_rad_s=(0.003, -0.011, 0.0007), accel_offset_m_s2=(0.21, -0.05, 0.33),
                       accel_scale=(1.013, 0.991, 1.004), level_roll_deg=1.7, level_pitch_deg=-0.6)),
    Scaler(SensorSettings("LSM6DS3", 2, 125, 52.0), rotation_rpy_deg(3.0, -7.0, 11.0),
           Calibration(accel_scale=(0.97, 1.02, 1.0), level_roll_deg=-12.0)),
]


@needs_kernel
@pytest.mark.parametrize("which", range(len(SCALERS)))
def test_the_kernel_scales_a_samples_counts_as_the_scaler_does(which: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """update_sample: the counts scaled in C (the Scaler's maps) give the Python's bits (Scaler.gyro, accel, then
    the filter), counts from rest to both ends of the int16 range, and a new Scaler between samples."""
    compiled = RollEstimator(EstimatorSettings(lever_arm_m=(0.02, -0.05, 0.11)))
    _pure(monkeypatch)
    pure = RollEstimator(EstimatorSettings(lever_arm_m=(0.02, -0.05, 0.11)))
    rng = random.Random(which)
    scaler = SCALERS[which]
    for est in (compiled, pure):
        est.scale_with(scaler)
    for k in range(3000):
        if k % 1000 == 999:
            scaler = SCALERS[(which + k) % len(SCALERS)]
            for est in (compiled, pure):
                est.scale_with(scaler)
        lsb = scaler.settings.accel_m_s2_per_lsb
        if rng.random() < 0.05:
            counts = [rng.choice((-32768, 32767, 0, -1, 1)) for _ in range(6)]
        else:
            counts = [round(rng.gauss(0.0, 300.0)) for _ in range(3)] + [round(rng.gauss(0.0, 0.3 / lsb)),
                                                                          round(rng.gauss(0.0, 0.3 / lsb)),
                                                                          round(-G / lsb)]
        sample = ImuSample(k, k * 9615, *counts)
        for est in (compiled, pure):
            est.update_sample(k / 104.0, sample)
        assert _state(compiled) == _state(pure), k
    assert compiled.seeded


@needs_kernel
def test_the_kernel_raises_where_the_python_does(monkeypatch: pytest.MonkeyPatch) -> None:
    """math's special cases kept: a rate that turns the pitch infinite is math.tan's ValueError in both, and
    a sample of NaNs is taken as the Python takes it."""
    for pure in (False, True):
        if pure:
            _pure(monkeypatch)
        est = RollEstimator(EstimatorSettings())
        est.update(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, -G))
        est.update(0.01, (math.nan, 0.0, 0.0), (math.nan, math.nan, math.nan))
        assert math.isnan(est.roll_rad) and math.isnan(est.rate_rad_s)
        est = RollEstimator(EstimatorSettings())
        est.update(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, -G))
        for t in (0.01, 0.02):  # a pitch rate past any gyro's, the accelerometer knocked (no correction)
            est.update(t, (0.0, 1e308, 0.0), (0.0, 0.0, -3.0 * G))
        assert est.pitch_rad == math.inf
        with pytest.raises(ValueError, match="math domain error"):  # math.tan(inf)
            est.update(0.03, (0.0, 0.0, 0.0), (0.0, 0.0, -G))


def _run(monkeypatch: pytest.MonkeyPatch, pure: bool) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    if pure:
        _pure(monkeypatch)
    rows: list[Any] = []
    log = types.SimpleNamespace(write=rows.append)
    cfg = load_config(overrides=["mounting.lever_arm_m=[0.02, -0.05, 0.11]"])
    run = simulate_run(cfg, "course", 6.0, seed=4, log=log)
    assert (type(run.station.estimator._k).__name__ == "_PythonEstimator") == pure
    return [{k: v for k, v in r._asdict().items() if k != "detail"} for r in rows], run.summary


@needs_kernel
def test_a_run_on_the_kernel_is_a_run_on_the_python_row_for_row(monkeypatch: pytest.MonkeyPatch) -> None:
    """A whole closed loop on the simulator, the lever arm compensated: the same log rows (each estimate and
    command) and summary whichever filter the station ran (the detail column holds each run's random challenge)."""
    compiled = _run(monkeypatch, False)
    pure = _run(monkeypatch, True)
    assert len(compiled[0]) > 1000
    assert compiled == pure


def _time_line(rng: random.Random, n: int) -> list[tuple[int, int, float, float]]:
    """(seq, board time, host time, period) of samples as links deliver them: in order, lost, duplicated,
    reordered, after a long gap, across the u32 wrap, from a board that restarted, ahead of the host's clock."""
    out: list[tuple[int, int, float, float]] = []
    seq, t_us, host = rng.randrange(256), rng.choice((0, 2**32 - 50_000, rng.randrange(2**32))), rng.uniform(0, 9)
    period = rng.choice((9615.0, 1e6 / 208.0, 1e6 / 52.0))
    for _ in range(n):
        pick = rng.random()
        if pick < 0.8:
            step = 1
        elif pick < 0.9:
            step = rng.randint(2, 140)  # lost, some past half the counter range
        elif pick < 0.95:
            step = rng.randint(-20, 0)  # duplicated or late
        else:
            step = rng.choice((400, 30_000, -5_000))  # a long gap, far ahead, a reboot's time far back
        seq = (seq + step) % 256
        t_us = (t_us + round(step * period)) % 2**32
        host += 0.0 if pick > 0.97 else max(step, 0) * period * 1e-6 * rng.uniform(0.5, 1.5)
        out.append((seq, t_us, host, period))
    return out


@needs_kernel
@pytest.mark.parametrize("seed", range(4))
def test_the_kernels_clock_and_sequence_are_the_pythons(seed: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """BoardClock.place and SampleSequence.classify in C give the Python's answers sample by sample, and the same
    counts, through losses, duplicates, reordering, long gaps, the board time's wrap, reboots and resets; odd
    host times (NaN, a clock going back) too."""
    compiled = (BoardClock(), SampleSequence())
    _pure(monkeypatch)
    pure = (BoardClock(), SampleSequence())
    assert type(compiled[1]._impl).__name__ == "Sequence" and type(pure[1]._impl).__name__ == "_PythonSequence"
    rng = random.Random(seed)
    for k, (seq, t_us, host, period) in enumerate(_time_line(rng, 6000)):
        if k % 1500 == 1499:
            for clock, sequence in (compiled, pure):
                clock.reset()
                sequence.reset()
        host = math.nan if k % 977 == 0 else host
        got = [(clock.place(t_us, host), sequence.classify(seq, t_us, period)) for clock, sequence in (compiled,
                                                                                                     pure)]
        assert got[0] == got[1], k
        counts = [(s.lost, s.duplicates, s.reordered) for _, s in (compiled, pure)]
        assert counts[0] == counts[1], k
    assert compiled[1].lost > 0 and compiled[1].duplicates > 0 and compiled[1].reordered > 0


@needs_kernel
def test_the_kernels_sequence_raises_where_the_python_does(monkeypatch: pytest.MonkeyPatch) -> None:
    """A counter out of a byte's range is the bytearray's IndexError in both (after the same counts), a
    negative one Python's index from the end."""
    for pure in (False, True):
        if pure:
            _pure(monkeypatch)
        s = SampleSequence()
        assert s.classify(-1, 0, 9615.0) == "new"  # seen[-1], seen[255]
        assert s.classify(255, 9615, 9615.0) == "duplicate"
        with pytest.raises(IndexError):
            s.classify(300, 2 * 9615, 9615.0)
        assert (s.lost, s.duplicates) == (44, 1)


@needs_kernel
def test_the_kernels_clock_and_sequence_are_the_pythons_on_their_edges(monkeypatch: pytest.MonkeyPatch) -> None:
    """The boundaries exactly: a step just as far ahead as the host's clock allows, one just a second back, a gap
    of a half sample (rounded to even, as Python's round)."""
    answers = []
    for pure in (False, True):
        if pure:
            _pure(monkeypatch)
        clock, sequence = BoardClock(), SampleSequence()
        got: list[Any] = [clock.place(2_000_000, 0.0), clock.place(2_500_000, 0.0), clock.place(3_000_001, 0.0),
               clock.place(1_500_000, 0.0), clock.place(1_499_999, 0.0)]
        got += [sequence.classify(0, 0, 10_000.0), sequence.classify(1, 2_005_000, 10_000.0),
                sequence.classify(2, 2_005_000 + 2_015_000, 10_000.0), sequence.lost]
        answers.append(got)
    assert answers[0] == answers[1]
    assert [step for step, _ in answers[0][:5]] == ["forward", "forward", "ahead", "behind", "backwards"]
    assert answers[0][-1] == 199 + 201  # 200.5 -> 200, 201.5 -> 202
