"""Config loading: the shipped files, and one clear line for every bad value."""

from __future__ import annotations

from pathlib import Path

import pytest

from hpsctl.core.config import Config, to_dict
from hpsctl.core.errors import HpsctlError
from hpsctl.runtime.config_file import load_config
from tests.conftest import ROOT


def test_underdawg_file_states_the_defaults() -> None:
    assert load_config(ROOT / "configs" / "underdawg.toml") == load_config() == Config()


def test_every_shipped_config_loads() -> None:
    files = sorted((ROOT / "configs").glob("*.toml"))
    assert len(files) >= 2
    for f in files:
        load_config(f)


def test_recorded_config_round_trips() -> None:
    cfg = load_config(overrides=["control.inner.kp=0.7", "mounting.lever_arm_m=[0.1, 0.0, -0.2]"])
    assert load_config(data=to_dict(cfg)) == cfg


def _error(tmp_path: Path, text: str) -> str:
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(HpsctlError) as info:
        load_config(f)
    msg = str(info.value)
    assert "\n" not in msg and str(f) in msg
    return msg


def test_unknown_key_names_the_file_and_key(tmp_path: Path) -> None:
    msg = _error(tmp_path, "[control.inner]\nkpp = 1.0\n")
    assert "control.inner.kpp" in msg and "kp" in msg


def test_out_of_range_value_says_what_is_allowed(tmp_path: Path) -> None:
    msg = _error(tmp_path, "[fins]\nlimit_deg = 400\n")
    assert "fins.limit_deg = 400" in msg and "1 to 90" in msg


def test_wrong_type(tmp_path: Path) -> None:
    assert "expected" in _error(tmp_path, '[loop]\nrate_hz = "fast"\n')
    assert "true or false" in _error(tmp_path, "[estimator]\nlever_arm_compensation = 1\n")
    assert "3 numbers" in _error(tmp_path, "[mounting]\nlever_arm_m = [1, 2]\n")
    assert "table" in _error(tmp_path, "control = 3\n")


def test_choices(tmp_path: Path) -> None:
    assert "cascade, thesis" in _error(tmp_path, '[control]\ncontroller = "bang-bang"\n')
    assert "2, 4, 8, 16" in _error(tmp_path, "[sim.sensor]\naccel_fs_g = 3\n")


def test_cross_field_checks(tmp_path: Path) -> None:
    assert "deadband_release_deg" in _error(
        tmp_path, "[control]\ndeadband_deg = 1.0\ndeadband_release_deg = 1.5\n")
    assert "lean_allowance_deg" in _error(tmp_path, "[control]\nlean_allowance_deg = 1.8\n")
    assert "key_hex" in _error(tmp_path, '[link]\nkey_hex = "abc"\n')


def test_not_toml_and_missing_file(tmp_path: Path) -> None:
    assert "not valid TOML" in _error(tmp_path, "[control\n")
    with pytest.raises(HpsctlError, match="not found"):
        load_config(tmp_path / "nope.toml")


def test_set_overrides() -> None:
    cfg = load_config(overrides=["control.inner.kp=0.2", "control.controller=thesis"])
    assert cfg.control.inner.kp == 0.2 and cfg.control.controller == "thesis"
    with pytest.raises(HpsctlError, match="KEY=VALUE"):
        load_config(overrides=["control.inner.kp"])
    with pytest.raises(HpsctlError, match=r"unknown key 'control\.inner\.kq'"):
        load_config(overrides=["control.inner.kq=1"])
