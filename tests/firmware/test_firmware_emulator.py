"""The firmware's portable core as Cortex-M0+ code, executed in Unicorn (make -C firmware emulate,
firmware/test/emulate.py): the shared vectors' board rules step for step as the host build decides
them, and the M0+'s time and stack budgets."""

from __future__ import annotations

import importlib.util
import json
import shutil
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

from tests.simboards import FIRMWARE, firmware_build_held, make_firmware

pytestmark = pytest.mark.skipif(
    shutil.which("arm-none-eabi-g++") is None,
    reason="arm-none-eabi-g++ missing: apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi "
           "libstdc++-arm-none-eabi-newlib (.ci/run does)")

VECTORS = FIRMWARE.parent / "tests" / "vectors" / "protocol_v2.json"
EMU = FIRMWARE / "build" / "emu"


@pytest.fixture(scope="module")
def report() -> dict[str, Any]:
    r = make_firmware("emulate", f"PYTHON={sys.executable}")
    assert r.returncode == 0, r.stdout + r.stderr
    lines = r.stdout.strip().splitlines()
    return dict(json.loads(lines[-1]))


@pytest.fixture(scope="module")
def built(report: dict[str, Any], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The image, symbols, hooks and host trace that `make emulate` ran on, copied while no other worker's make
    rewrites them, for the tests that start an emulator of their own."""
    mine = tmp_path_factory.mktemp("emu")
    with firmware_build_held():
        for name in ("emu.bin", "emu.sym", "emu_hooks.so", "board_rules.host"):
            shutil.copy2(EMU / name, mine / name)
    return mine


def _emulate_module() -> ModuleType:
    spec = importlib.util.spec_from_file_location("emulate", FIRMWARE / "test" / "emulate.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _emulator(module: ModuleType, built: Path) -> Any:
    symbols = {}
    for line in (built / "emu.sym").read_text().splitlines():
        parts = line.split()
        if len(parts) == 3:
            symbols[parts[2]] = int(parts[0], 16)
    costs = module.host_costs(FIRMWARE / "test" / "host_clock.h")
    return module.Emulator((built / "emu.bin").read_bytes(), symbols, costs, built / "emu_hooks.so")


def _steps() -> int:
    return sum(len(case["steps"]) for case in json.loads(VECTORS.read_text())["board_rules"])


def test_every_board_rule_step_on_the_m0plus_is_the_host_builds(report: dict[str, Any]) -> None:
    assert report["vectors_failed"] == 0 and report["vectors_passed"] == _steps() >= 72, report


def test_a_step_that_differs_from_the_host_build_is_reported(built: Path) -> None:
    module = _emulate_module()
    emu = _emulator(module, built)
    host = (built / "board_rules.host").read_text().splitlines()
    host[3] = host[3].replace("outcome=stale", "outcome=applied")  # the host build deciding otherwise
    passed, failures = module.run_board_rules(emu, json.loads(VECTORS.read_text()), host)
    assert passed == _steps() - 1 and len(failures) == 1 and "the host build's step was" in failures[0], failures


def test_an_unaligned_access_is_counted_as_the_fault_the_m0plus_takes(report: dict[str, Any],
                                                                       built: Path) -> None:
    assert report["unaligned_faults"] == 0
    emu = _emulator(_emulate_module(), built)
    ram = emu.sym["g_emu"]
    emu.call("emu_read_word", ram)
    assert emu.unaligned == 0
    emu.call("emu_read_word", ram + 2)  # Unicorn reads it; the M0+ would HardFault
    assert emu.unaligned == 1 and emu.counters.unaligned_at[0] == ram + 2


def test_the_main_loop_fits_the_m0plus_stack(report: dict[str, Any]) -> None:
    # 1.5 KB measured; the sketch's own frames (loop, setup's statics) and the SysTick hook's come on top
    assert 0 < report["stack_bytes_max"] <= 3072, report
    assert report["passes"] > 1000 and report["imu_samples_lost"] == 0, report


def test_an_hmac_takes_under_half_a_millisecond_on_the_m0plus(report: dict[str, Any]) -> None:
    # the key's pads absorbed at boot: a COMMAND's tag is two SHA-256 compressions, not four
    assert 0 < report["hmac_us"] <= 500, report
    assert report["pass_us_max"] < 9615, report  # a pass shorter than an IMU sample period


def test_a_forged_flood_costs_no_imu_sample_and_not_the_host_its_control(report: dict[str, Any]) -> None:
    # 8 forged COMMANDs waiting at every pass, each from the holder's origin with a fresh counter, so each
    # needs its tag checked: the per-pass budget holds the pass to 4 ms
    assert report["forged_frames"] > 500 and report["forged_flood_pass_us_max"] <= 4000, report
    assert report["imu_samples_lost_in_flood"] == 0 and report["imu_seq_gaps_sent"] == 0, report
    assert report["host_in_control_in_flood"], report


def test_a_pass_held_past_a_sample_period_loses_samples_in_the_emulated_imu(built: Path) -> None:
    # the check above can fail: a loop held up 30 ms misses three or four sample periods, and the IMU kept
    # only the newest
    module = _emulate_module()
    emu = _emulator(module, built)
    doc = json.loads(VECTORS.read_text())
    session = module.Session(emu, bytes.fromhex(doc["auth"]["key_hex"]), doc["auth"]["session_nonce"])
    session.run(60_000, stall_us=30_000)
    assert emu.imu_lost in (2, 3) and max(session.passes_us) >= 30_000
