"""The calibration wizard on the simulated board, the fits, --from-log, and how run applies the file."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console

from hpsctl.commands.wizard import Sampler, SimOperator, run_wizard
from hpsctl.core.errors import HpsctlError
from hpsctl.core.imu import DEG, G0_M_S2, rotation_rpy_deg
from hpsctl.links.sim import SimLink
from hpsctl.platform.clock import SimClock
from hpsctl.runtime import calibration as cal
from hpsctl.runtime.calibration import load_calibration
from hpsctl.runtime.config_file import load_config
from hpsctl.sim.board import SimBoard
from hpsctl.sim.scenarios import make_scenario
from tests.conftest import hpsctl_here

INJECTED = ["--set", "sim.sensor.gyro_bias_dps=[1.5, -0.7, 0.4]",
            "--set", "sim.sensor.accel_offset_mg=[20, -15, 30]",
            "--set", "sim.sensor.accel_scale=[1.02, 0.99, 1.01]",
            "--set", "sim.mounting_error_rpy_deg=[2.0, -1.0, 0.0]"]


def _check_recovered(path: Path) -> None:
    c = load_calibration(path)
    assert np.allclose([b / DEG for b in c.gyro_bias_rad_s], [1.5, -0.7, 0.4], atol=0.05)
    assert np.allclose([o / G0_M_S2 * 1000 for o in c.accel_offset_m_s2], [20, -15, 30], atol=5.0)
    assert np.allclose(c.accel_scale, [1.02, 0.99, 1.01], rtol=0.005)
    assert abs(c.level_roll_deg - 2.0) < 0.2 and abs(c.level_pitch_deg + 1.0) < 0.2


def test_wizard_recovers_injected_errors(tmp_path: Path) -> None:
    out = tmp_path / "cal.toml"
    r = hpsctl_here("calibrate", "--yes", "--out", str(out), *INJECTED, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    _check_recovered(out)
    text = out.read_text()
    assert "uid = " in text and 'chip = "LSM6DS3"' in text and "residual_mg" in text
    assert float(text.split("residual_mg = ")[1].split()[0]) < 3.0
    # stdout is a pipe here: each step's heading is one short line, not a rule as wide as the pipe's console
    steps = [line for line in r.stdout.splitlines() if "1/3 gyro bias" in line or "2/3 accelerometer" in line]
    assert len(steps) == 2 and all(len(line) < 80 for line in steps), steps


def test_wizard_restarts_the_gyro_step_when_the_board_moves(tmp_path: Path) -> None:
    out = tmp_path / "cal.toml"
    r = hpsctl_here("calibrate", "--yes", "--out", str(out), *INJECTED, "--set", "sim.calibration_bump_at_s=1.0",
                    cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "the board moved" in r.stdout and "restarting this step" in r.stdout
    _check_recovered(out)


def test_previous_calibration_is_kept(tmp_path: Path) -> None:
    out = tmp_path / "cal.toml"
    out.write_text("old")
    r = hpsctl_here("calibrate", "--yes", "--out", str(out), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "cal.toml.bak").read_text() == "old"


def _wizard(operator_cls: type[SimOperator]) -> None:
    cfg = load_config()
    clock = SimClock()
    board = SimBoard(cfg, make_scenario("calm", cfg), 0)
    link = SimLink(board, clock)
    link.open()
    run_wizard(Sampler(link, clock), operator_cls(board, Console(quiet=True)),
               rotation_rpy_deg(*cfg.mounting.board_to_vehicle_rpy_deg), Console(quiet=True))


def test_a_pose_that_is_not_the_one_asked_for_is_refused() -> None:
    class Lazy(SimOperator):
        """Never turns the board: every pose is 'level'."""

        def place(self, pose: str, text: str) -> None:
            self.board.set_pose(0.0, 0.0)

    with pytest.raises(HpsctlError, match="pose 'left' failed"):
        _wizard(Lazy)


def test_fit_and_checks() -> None:
    mounting = rotation_rpy_deg(180, 0, 0)
    offset, scale = np.array([0.2, -0.1, 0.3]), np.array([1.01, 0.98, 1.02])
    means = np.array([np.array(cal.expected_board_direction(p, mounting)) * G0_M_S2 * scale + offset
                      for p in cal.POSES])
    fit = cal.fit_ellipsoid(means)
    assert np.allclose(fit.offset_m_s2, offset, atol=1e-9) and np.allclose(fit.scale, scale, atol=1e-12)
    assert cal.check_pose("left", means[1], mounting) is None
    assert cal.check_pose("right", means[1], mounting) is not None
    same = {"level": means[0], "left": means[0] + 0.01}
    assert "really differ" in (cal.check_distinct(same) or "")
    still = cal.stillness(np.zeros((100, 3)), np.tile([0, 0, G0_M_S2], (100, 1)))
    moving = cal.stillness(np.random.default_rng(0).normal(0, 0.05, (100, 3)), np.tile([0, 0, G0_M_S2], (100, 1)))
    assert still.still and not moving.still


def test_gyro_bias_from_a_log(tmp_path: Path) -> None:
    log = tmp_path / "still.csv"
    r = hpsctl_here("run", "--fast", "--duration", "20", "--scenario", "calm", "--open-loop", "--log", str(log),
                    "--set", "sim.disturbance_rms_n_m=0", "--set", "sim.sensor.gyro_bias_dps=[0.8, -0.3, 0.2]",
                    "--no-calibration", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = tmp_path / "cal.toml"
    r = hpsctl_here("calibrate", "--from-log", str(log), "--out", str(out), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    c = load_calibration(out)
    assert np.allclose([b / DEG for b in c.gyro_bias_rad_s], [0.8, -0.3, 0.2], atol=0.05)
    assert c.accel_scale == (1.0, 1.0, 1.0)  # nothing else is invented


@pytest.mark.usefixtures("free_roll_not_read")
def test_from_a_log_without_a_still_stretch_says_so(tmp_path: Path) -> None:
    log = tmp_path / "moving.csv"
    hpsctl_here("run", "--fast", "--duration", "8", "--scenario", "initial-roll", "--open-loop", "--log", str(log),
                "--no-calibration", cwd=tmp_path)
    r = hpsctl_here("calibrate", "--from-log", str(log), "--out", str(tmp_path / "c.toml"), "--still-s", "6",
                    cwd=tmp_path)
    assert r.returncode == 1 and "no still stretch" in r.stderr and len(r.stderr.splitlines()) == 1


def test_run_applies_the_calibration_and_says_which(tmp_path: Path) -> None:
    r = hpsctl_here("calibrate", "--yes", *INJECTED, cwd=tmp_path)  # writes ./calibration.toml
    assert r.returncode == 0, r.stderr
    args = ["run", "--fast", "--duration", "20", "--json", "--no-log", *INJECTED]
    with_cal = hpsctl_here(*args, cwd=tmp_path)
    assert with_cal.returncode == 0, with_cal.stderr
    said = with_cal.stderr.splitlines()
    (line,) = [n for n, text in enumerate(said) if "calibration: calibration.toml" in text]
    assert any("link: " in text for text in said[:line]), said  # once the run has its link
    # A run refused for something else says that alone, not which calibration it would have applied first.
    refused = hpsctl_here(*args, "--mavlink-tune", cwd=tmp_path)
    assert refused.returncode == 1 and len(refused.stderr.splitlines()) == 1, refused.stderr
    assert "--mavlink-tune" in refused.stderr and "calibration" not in refused.stderr
    a = json.loads(with_cal.stdout)
    assert a["calibration"] == "calibration.toml" and a["calibration_applied"]
    b = json.loads(hpsctl_here(*args, "--no-calibration", cwd=tmp_path).stdout)
    assert a["estimate_rmse_deg"] < 0.1 < b["estimate_rmse_deg"]



def test_a_calibration_for_another_board_ends_the_run_at_its_hello_before_any_fin_moves(tmp_path: Path) -> None:
    r = hpsctl_here("calibrate", "--yes", *INJECTED, cwd=tmp_path)  # writes ./calibration.toml, for board seed 0
    assert r.returncode == 0, r.stderr
    log = tmp_path / "other.csv"
    other = hpsctl_here("run", "--fast", "--duration", "20", "--json", "--log", str(log), "--seed", "7", *INJECTED,
                   cwd=tmp_path)  # another simulated board
    assert other.returncode == 1, other.stderr
    s = json.loads(other.stdout)
    assert "was made on board" in s["error"] and "--no-calibration" in s["error"] and not s["calibration_applied"]
    assert "calibration.toml was made on board" in other.stderr and "fins neutral: acknowledged" in other.stderr
    rows = list(csv.DictReader(line for line in log.read_text().splitlines() if not line.startswith("#")))
    hello_s = next(float(row["host_time_s"]) for row in rows if row["kind"] == "hello")
    refused = next(row for row in rows if row["kind"] == "event" and "calibration refused" in row["detail"])
    assert float(refused["host_time_s"]) - hello_s < 1.0  # said when it is known
    fins = [(float(row["port_deg"]), float(row["starboard_deg"])) for row in rows if row["kind"] == "cmd"]
    assert fins and all(f == (0.0, 0.0) for f in fins)  # no fin moved on the wrong offsets, or on none


def test_bad_calibration_file_is_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[gyro]\nbias_dps = [1, 2]\n")
    r = hpsctl_here("run", "--fast", "--duration", "1", "--calibration", str(bad), cwd=tmp_path)
    assert r.returncode == 1 and "bias_dps" in r.stderr and len(r.stderr.splitlines()) == 1
    r = hpsctl_here("run", "--fast", "--duration", "1", "--calibration", str(tmp_path / "none.toml"), cwd=tmp_path)
    assert r.returncode == 1 and "not found" in r.stderr


def test_a_calibration_from_a_log_whose_name_has_a_quote_is_applied_by_run(tmp_path: Path) -> None:
    log = tmp_path / 'pool "A" still.csv'
    r = hpsctl_here("run", "--fast", "--duration", "12", "--scenario", "calm", "--open-loop", "--log", str(log),
                    "--set", "sim.disturbance_rms_n_m=0", "--no-calibration", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    r = hpsctl_here("calibrate", "--from-log", str(log), "--out", "c.toml", "--still-s", "6", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    r = hpsctl_here("run", "--fast", "--duration", "2", "--json", "--no-log", "--calibration", "c.toml", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["calibration_applied"] is True


_MEASURED = "[gyro]\nbias_dps = [0.1, 0, 0]\n[accel]\noffset_mg = [0, 0, 0]\nscale = [1, 1, 1]\n"


@pytest.mark.parametrize(("text", "named"), [
    (_MEASURED + '[level]\nroll_deg = "x"\n', "level.roll_deg"),
    ("level = 3\n" + _MEASURED, "level"),
    ('[board]\nuid = "0x3ceb3ffd"\n' + _MEASURED, "board.uid"),
    ("[board]\nuid = -1\n" + _MEASURED, "board.uid"),
    ("[board]\nuid = 4294967296\n" + _MEASURED, "board.uid"),
    ("[board]\nuid = 1.5\n" + _MEASURED, "board.uid"),
    ("[accel]\noffset_mg = [0, 0, 0]\nscale = [1, 1, 1]\n", "gyro.bias_dps"),
])
def test_a_wrong_value_in_the_calibration_file_is_one_line_naming_it(tmp_path: Path, text: str, named: str) -> None:
    (tmp_path / "calibration.toml").write_text(text)
    r = hpsctl_here("run", "--fast", "--duration", "1", "--no-log", cwd=tmp_path)
    assert r.returncode == 1, r.stderr
    assert len(r.stderr.splitlines()) == 1 and named in r.stderr and "hpsctl calibrate" in r.stderr, r.stderr
