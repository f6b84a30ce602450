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


def _vector_fields(cls: type, prefix: str = "") -> list[tuple[str, dict[str, object]]]:
    import dataclasses
    import typing

    hints = typing.get_type_hints(cls)
    out: list[tuple[str, dict[str, object]]] = []
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            out += _vector_fields(typing.cast(type, tp), f"{prefix}{f.name}.")
        elif typing.get_origin(tp) is tuple:
            out.append((f"{prefix}{f.name}", dict(f.metadata)))
    return out


def test_every_vector_field_is_bounded_and_says_its_unit() -> None:
    """Issue 24: three-number fields took any value (a lever arm in mm, a mounting angle of 1e300)."""
    fields = _vector_fields(Config)
    assert {"mounting.lever_arm_m", "mounting.board_to_vehicle_rpy_deg", "sim.sensor.gyro_bias_dps",
            "sim.sensor.accel_offset_mg", "sim.mounting_error_rpy_deg"} <= {name for name, _ in fields}
    for name, meta in fields:
        lo, hi = meta["lo"], meta["hi"]
        assert isinstance(lo, float) and isinstance(hi, float), name
        mid = (lo + hi) / 2
        with pytest.raises(HpsctlError) as info:
            load_config(overrides=[f"{name}=[{mid}, {hi * 10 + 1}, {mid}]"])
        msg = str(info.value)
        assert name in msg and "item 2" in msg and f"to {hi:g}" in msg, msg
        if meta["unit"]:
            assert msg.endswith(f" {meta['unit']}") or f" {meta['unit']} (" in msg, msg


def test_a_lever_arm_in_millimetres_is_refused_with_the_unit() -> None:
    with pytest.raises(HpsctlError) as info:
        load_config(overrides=["mounting.lever_arm_m=[400, 0, -120]"])
    msg = str(info.value)
    assert "mounting.lever_arm_m" in msg and "-5 to 5 m" in msg and "400 mm is 0.4" in msg
    with pytest.raises(HpsctlError, match="-360 to 360 deg"):
        load_config(overrides=["mounting.board_to_vehicle_rpy_deg=[1e300, 0, 0]"])
    with pytest.raises(HpsctlError, match="item 3 is nan: expected a finite number"):
        load_config(overrides=["sim.sensor.gyro_bias_dps=[0, 0, nan]"])


def test_an_integer_past_a_doubles_range_is_refused_in_one_line() -> None:
    """float(10**400) raises OverflowError: it was a traceback from `--set`, a config file or a log's meta."""
    with pytest.raises(HpsctlError, match=r"item 3 is 1000.*: expected a number from -100 to 100 deg/s"):
        load_config(overrides=["sim.sensor.gyro_bias_dps=[0, 0, 1" + "0" * 400 + "]"])
    with pytest.raises(HpsctlError, match=r"vehicle.mass_kg.*expected a number from 0.1 to 5000 kg"):
        load_config(overrides=["vehicle.mass_kg=1" + "0" * 400])


@pytest.mark.parametrize("text", ["a = " + "[" * 5000 + "]" * 5000 + "\n",
                                  "a = " + "{b = " * 3000 + "1" + "}" * 3000 + "\n",
                                  "[" + ".".join(["a"] * 5000) + "]\nx = 1\n"])
def test_a_config_nested_thousands_deep_is_one_line(tmp_path: Path, text: str) -> None:
    """Issue 24: a 5000-deep TOML array was a RecursionError traceback."""
    assert "too deeply" in _error(tmp_path, text)


def test_a_set_value_nested_thousands_deep_is_one_line() -> None:
    with pytest.raises(HpsctlError, match="too deeply"):
        load_config(overrides=["a=" + "[" * 5000 + "]" * 5000])
    with pytest.raises(HpsctlError, match=r"\[\[\[\[\[\[\[\.\.\.\]\]\]\]\]\]"):  # the error's echo is cut short
        load_config(overrides=["mounting.lever_arm_m=" + "[" * 50 + "]" * 50])


def test_the_px4_sections_old_name_is_read_as_the_new_and_said_once(tmp_path: Path,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    # One name for PX4's PD (issue 28 item 7): [control.px4_uuv_pd], as controller px4-uuv-pd; [control.px4] and
    # --set control.px4.KEY still work, each use one line on stderr naming the new name.
    new = load_config(overrides=["control.px4_uuv_pd.roll_p=3.5"])
    assert new.control.px4_uuv_pd.roll_p == 3.5 and not capsys.readouterr().err
    line = "hpsctl: deprecated: 'control.px4' is now 'control.px4_uuv_pd' (the old name is still read, for now)\n"
    assert load_config(overrides=["control.px4.roll_p=3.5"]) == new
    assert capsys.readouterr().err == line
    old = tmp_path / "old.toml"
    old.write_text("[control.px4]\nroll_p = 3.5\n")
    assert load_config(old) == new
    assert capsys.readouterr().err == line
    assert load_config(old, ["control.px4_uuv_pd.roll_d=2.0"]).control.px4_uuv_pd.roll_d == 2.0  # both apply
    capsys.readouterr()
    with pytest.raises(HpsctlError, match=r"'control.px4' is the old name of 'control.px4_uuv_pd': give one of"):
        load_config(old, ["control.px4_uuv_pd.roll_p=4"])
    capsys.readouterr()
    # A log's recorded config from before the rename replays as it ran, silently: the log cannot be changed.
    recorded = to_dict(new)
    recorded["control"]["px4"] = recorded["control"].pop("px4_uuv_pd")
    assert load_config(data=recorded) == new and not capsys.readouterr().err
