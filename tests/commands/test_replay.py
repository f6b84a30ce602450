"""Replay: bit-exact against the live loop, what-if, plots, serial-monitor captures, damaged logs."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any

import pytest

from tests.commands.test_progress import bar_drawn
from tests.conftest import hpsctl_here, hpsctl_on_a_terminal


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("replay")
    log = d / "run.csv"
    r = hpsctl_here("run", "--fast", "--duration", "30", "--log", str(log), "--no-calibration",
                    "--set", "sim.link_loss=0.05", "--set", "sim.link_latency_ms=40", cwd=d)
    assert r.returncode == 0, r.stderr
    return log


def _replay(*args: str, cwd: Path) -> dict[str, Any]:
    r = hpsctl_here("replay", *args, "--json", cwd=cwd)
    assert r.returncode == 0, r.stderr
    summary: dict[str, Any] = json.loads(r.stdout)
    return summary


def test_replay_reproduces_the_logged_commands(sim_log: Path, tmp_path: Path) -> None:
    s = _replay(str(sim_log), cwd=tmp_path)
    assert s["max_command_diff_deg"] is not None and s["max_command_diff_deg"] <= 1e-6
    assert s["samples"] > 2500 and s["lost_samples"] > 0  # the lossy link's gaps are replayed too
    for key in ("roll_rms_deg", "roll_max_abs_deg", "time_outside_deadband_s", "fin_effort_deg_s", "saturated_s",
                "duration_s", "crc_errors", "estimate_rmse_deg"):
        assert key in s, key


def test_replay_of_a_wall_clock_run_is_exact_too(tmp_path: Path) -> None:
    log = tmp_path / "wall.csv"
    r = hpsctl_here("run", "--duration", "2", "--no-dashboard", "--log", str(log), "--no-calibration", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert _replay(str(log), cwd=tmp_path)["max_command_diff_deg"] == 0.0


def test_what_if_reports_the_change(sim_log: Path, tmp_path: Path) -> None:
    s = _replay(str(sim_log), "--set", "control.inner.kp=3.0", cwd=tmp_path)
    w = s["what_if"]
    assert isinstance(w, dict) and set(w) >= {"roll_rms_deg", "roll_max_abs_deg", "time_outside_deadband_s",
                                              "fin_effort_deg_s", "saturated_s"}
    assert w["fin_effort_deg_s"]["change"] != 0.0
    assert s["max_command_diff_deg"] > 0.01
    table = hpsctl_here("replay", str(sim_log), "--set", "control.inner.kp=3.0", cwd=tmp_path)
    assert "what-if" in table.stdout and "not simulated" in table.stdout


def test_a_bad_what_if_setting_is_blamed_on_the_set_not_the_log(sim_log: Path, tmp_path: Path) -> None:
    for bad, needle in (("nonsense.key=1", "unknown key 'nonsense'"), ("control.inner.kp=-3", "control.inner.kp")):
        r = hpsctl_here("replay", str(sim_log), "--set", bad, cwd=tmp_path)
        assert r.returncode == 1 and len(r.stderr.splitlines()) == 1
        assert r.stderr.startswith("hpsctl: error: --set:") and needle in r.stderr and "recorded" not in r.stderr


def test_out_and_plot(sim_log: Path, tmp_path: Path) -> None:
    out, png = tmp_path / "replayed.csv", tmp_path / "replay.png"
    s = _replay(str(sim_log), "--out", str(out), "--plot", str(png), cwd=tmp_path)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    rows = list(csv.DictReader(out.read_text().splitlines()[2:]))
    assert sum(r["kind"] == "imu" for r in rows) == s["samples"]
    logged = [r for r in csv.DictReader(sim_log.read_text().splitlines()[2:]) if r["kind"] == "cmd"]
    replayed = [r for r in rows if r["kind"] == "cmd"]
    assert [r["port_deg"] for r in replayed] == [r["port_deg"] for r in logged]
    # replay frames no COMMAND (it sends none), but counts each one as the live run sent it
    assert [r["seq"] for r in replayed] == [r["seq"] for r in logged] and replayed[-1]["seq"]


def _monitor_capture(path: Path, amplitude_deg: float = 10.0, hz: float = 0.5) -> None:
    """What the thesis sketch printed: g and deg/s, the rates scaled the thesis's way (12.8 % low)."""
    lines, t0 = [], 23 * 3600 + 59 * 60 + 50.0  # crosses midnight too
    w = 2 * math.pi * hz
    for k in range(2000):
        t = k * 0.0096
        roll = math.radians(amplitude_deg) * math.sin(w * t)
        rate_dps = amplitude_deg * w * math.cos(w * t) / 1.1469
        ts = (t0 + t) % 86400
        lines.append(f"{int(ts // 3600):02d}:{int(ts % 3600 // 60):02d}:{ts % 60:06.3f} -> "
                     f"0.00, {math.sin(roll):.4f}, {math.cos(roll):.4f}, {rate_dps:.2f}, 0.00, 0.00")
    lines.insert(500, "22:41:47.155 -> 0.64, -0.64")  # a damaged line
    path.write_text("\n".join(lines) + "\n")


def test_serial_monitor_capture_with_the_gyro_rescaled(tmp_path: Path) -> None:
    cap = tmp_path / "thesis.txt"
    _monitor_capture(cap)
    amplitude = 10.0 * 2 * math.pi * 0.5  # deg/s
    # the board sits component side up: board y is vehicle -y, so the capture's +roll reads as -roll
    for flag, expected in ((), amplitude), (("--no-gyro-rescale",), amplitude / 1.1469):
        out = tmp_path / f"out{len(flag)}.csv"
        r = hpsctl_here("replay", str(cap), "--out", str(out), "--json", *flag, cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        s = json.loads(r.stdout)
        assert s["format"] == "serial-monitor" and s["bad_rows"] == 1 and s["bad_lines"] == [501]
        assert ("1.1469" in r.stderr) == (not flag)
        rates = [abs(float(x["roll_rate_dps"])) for x in csv.DictReader(out.read_text().splitlines()[2:])
                 if x["kind"] == "imu"]
        assert max(rates) == pytest.approx(expected, rel=0.03)


def _one_line(r: object, *needles: str) -> None:
    assert r.returncode == 1  # type: ignore[attr-defined]
    lines = r.stderr.strip().splitlines()  # type: ignore[attr-defined]
    assert len(lines) == 1 and "Traceback" not in lines[0], lines
    for n in needles:
        assert n in lines[0], lines[0]


def test_files_that_cannot_be_logs(tmp_path: Path) -> None:
    (tmp_path / "empty.csv").write_text("")
    _one_line(hpsctl_here("replay", str(tmp_path / "empty.csv"), cwd=tmp_path), "empty")
    (tmp_path / "blob.csv").write_bytes(bytes(range(256)) * 4)
    _one_line(hpsctl_here("replay", str(tmp_path / "blob.csv"), cwd=tmp_path), "not a text file")
    (tmp_path / "other.csv").write_text("a,b,c\n1,2,3\n")
    _one_line(hpsctl_here("replay", str(tmp_path / "other.csv"), cwd=tmp_path), "neither an hpsctl log")
    _one_line(hpsctl_here("replay", str(tmp_path / "missing.csv"), cwd=tmp_path), "not found")
    _one_line(hpsctl_here("replay", str(tmp_path), cwd=tmp_path), "directory")


def test_damaged_logs_skip_and_count_the_bad_rows(sim_log: Path, tmp_path: Path) -> None:
    lines = sim_log.read_text().splitlines(keepends=True)
    damaged = tmp_path / "damaged.csv"
    lines[40] = "0.4,imu,garbage\r\n"  # a corrupted row (line 41)
    imu = next(k for k in range(60, len(lines)) if ",imu," in lines[k])
    lines[imu] = lines[imu].replace(",imu,", ",imu,x")  # an unreadable value
    text = "".join(lines)
    damaged.write_text(text[: len(text) - 25])  # a crash mid-row: too few fields
    s = _replay(str(damaged), cwd=tmp_path)
    assert s["bad_rows"] == 3 and s["bad_lines"][:2] == [41, imu + 1], (s["bad_lines"], s["bad_row_reasons"])
    cut = tmp_path / "cut.csv"
    cut.write_text(text[: len(text) - 1])  # a crash before the newline: the fields are all there
    s = _replay(str(cut), cwd=tmp_path)
    assert s["bad_rows"] == 3 and "truncated last line" in json.dumps(s["bad_row_reasons"])
    head = sim_log.read_text().splitlines()
    (tmp_path / "headonly.csv").write_text("\n".join(head[:3]) + "\n")
    head[2] = head[2].replace("gx_raw", "gx")
    (tmp_path / "nocol.csv").write_text("\n".join(head[:50]) + "\n")
    _one_line(hpsctl_here("replay", str(tmp_path / "nocol.csv"), cwd=tmp_path), "lacks the column", "gx_raw")
    _one_line(hpsctl_here("replay", str(tmp_path / "headonly.csv"), cwd=tmp_path), "no rows")


def test_a_long_log_shows_progress_on_a_terminal(tmp_path: Path) -> None:
    log = tmp_path / "long.csv"
    assert hpsctl_here("run", "--fast", "--duration", "150", "--log", str(log), "--no-calibration",
                       cwd=tmp_path).returncode == 0
    assert log.stat().st_size > 2_000_000
    code, text = hpsctl_on_a_terminal("replay", str(log), cwd=tmp_path, columns=100)
    assert code == 0 and bar_drawn(text, "replay"), text


def _replay_here(path: Path) -> dict[str, Any]:
    """Replay in-process, as `hpsctl replay PATH --json` does."""
    from rich.console import Console

    from hpsctl.commands.replay import execute

    summary: dict[str, Any] = execute(path, config_path=None, overrides=[], calibration_path=None, out=None,
                                      plot=None, rescale_gyro=True, err=Console(file=io.StringIO()), show=None)
    return summary


def _moved(lines: list[str], kind: str, from_s: float, to_s: float) -> tuple[list[str], int]:
    """The log with the first `kind` row at or after `from_s` moved to where `to_s` is: (lines, its line number)."""
    out = list(lines)
    i = next(k for k in range(3, len(out)) if out[k].split(",")[1] == kind and float(out[k].split(",")[0]) >= from_s)
    row = out.pop(i)
    j = next(k for k in range(3, len(out)) if float(out[k].split(",")[0]) >= to_s)
    out.insert(j, row)
    return out, j + 1


@pytest.mark.parametrize("kind", ["imu", "cmd"])
@pytest.mark.parametrize("direction", ["earlier", "later"])
def test_a_row_out_of_time_order_is_a_bad_row_not_link_loss(sim_log: Path, tmp_path: Path, kind: str,
                                                            direction: str) -> None:
    """Issue 24: one IMU row from 49.06 s put at 42.34 s made replay drop the next 698 samples as lost_samples
    with bad_rows 0; a command row out of place gave max_command_diff_deg 16.8 with no warning."""
    lines = sim_log.read_text().splitlines(keepends=True)
    base = _replay_here(sim_log)
    assert base["bad_rows"] == 0 and base["max_command_diff_deg"] == 0.0
    src, dst = (23.06, 16.34) if direction == "earlier" else (16.34, 23.06)  # ~7 s (6.72 s, as in the issue)
    damaged, line = _moved(lines, kind, src, dst)
    path = tmp_path / "moved.csv"
    path.write_text("".join(damaged))
    s = _replay_here(path)
    reason = s["bad_row_reasons"].get(str(line), "")
    assert s["bad_rows"] == 1 and "out of time order" in reason, (line, s["bad_row_reasons"])
    assert s["lost_samples"] == base["lost_samples"]  # no loss the link did not have
    if direction == "earlier":  # set aside and replayed at its own time: the commands are the logged ones
        assert s["max_command_diff_deg"] == 0.0 and "replayed at that time" in reason


def test_copies_of_rows_are_bad_rows(sim_log: Path, tmp_path: Path) -> None:
    lines = sim_log.read_text().splitlines(keepends=True)
    base = _replay_here(sim_log)
    out = list(lines)
    cmd = next(k for k in range(100, len(out)) if ",cmd," in out[k])
    imu = next(k for k in range(cmd + 1, len(out)) if ",imu," in out[k])
    hello = next(k for k in range(3, len(out)) if ",hello," in out[k])
    out.insert(imu + 1, out[imu])  # lines imu + 2 ...
    out.insert(cmd + 1, out[cmd])
    out.insert(hello + 1, out[hello])
    path = tmp_path / "copies.csv"
    path.write_text("".join(out))
    s = _replay_here(path)
    reasons = " / ".join(s["bad_row_reasons"].values())
    assert s["bad_rows"] == 3, s["bad_row_reasons"]
    assert "a second command row" in reasons and "a copy of a sample" in reasons and "a copy of line" in reasons
    assert s["lost_samples"] == base["lost_samples"] and s["duplicates"] == 0 and s["samples"] == base["samples"]
    assert s["max_command_diff_deg"] == 0.0


def test_a_log_whose_first_line_is_cut_replays_with_one_bad_line(sim_log: Path, tmp_path: Path) -> None:
    """Issue 24: a cut first line refused the whole log."""
    text = sim_log.read_text()
    base = _replay_here(sim_log)
    for cut in (5, len(text.split("\n", 1)[0]) + 1 + len(text.split("\n")[1]) + 1 + 5):  # the tag; the header
        path = tmp_path / f"cut{cut}.csv"
        path.write_text(text[cut:])
        s = _replay_here(path)
        assert s["bad_rows"] == 1 and s["bad_lines"] == [1], s["bad_row_reasons"]
        assert s["samples"] == base["samples"]


def test_one_noisy_line_in_a_capture_is_a_skipped_line(tmp_path: Path) -> None:
    """Issue 24: 18 bytes of line noise in a capture's first 4 kB refused it as 'not a text file'."""
    cap = tmp_path / "thesis.txt"
    _monitor_capture(cap)
    lines = cap.read_bytes().split(b"\n")
    lines.insert(10, bytes(range(0xE0, 0xF2)))  # 18 bytes that are not UTF-8
    cap.write_bytes(b"\n".join(lines))
    s = _replay_here(cap)
    assert 11 in s["bad_lines"] and s["samples"] > 1900


def test_a_meta_line_nested_thousands_deep_is_a_bad_line(sim_log: Path, tmp_path: Path) -> None:
    lines = sim_log.read_text().split("\n")
    lines[1] = "# meta: " + "[" * 5000 + "]" * 5000  # was a RecursionError traceback
    path = tmp_path / "deep.csv"
    path.write_text("\n".join(lines))
    s = _replay_here(path)
    assert s["bad_lines"] == [2] and "meta" in s["bad_row_reasons"]["2"]


def test_identify_replays_without_the_summarys_free_roll_fit_which_replay_keeps(tmp_path: Path,
                                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    # identify fits the replayed rows itself; the summary's free-roll fit (a third of a decay log's identify
    # CPU) would be thrown away. `hpsctl replay` of the same log still fits it, as the live run did.
    from hpsctl.core import free_roll

    log = tmp_path / "decay.csv"
    # the pool's decay test (a release in still water: under way the span-integrated fins damp the roll past an
    # oscillation, and identify refuses that)
    r = hpsctl_here("run", "--fast", "--open-loop", "--scenario", "decay", "--duration", "20", "--log", str(log),
                    "--no-dashboard", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    fits: list[str] = []
    real = free_roll.fit_free_roll

    def counted(*args: Any) -> free_roll.FreeRoll:
        fits.append("fit")
        return real(*args)

    monkeypatch.setattr(free_roll, "fit_free_roll", counted)
    r = hpsctl_here("identify", str(log), "--test", "decay", "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert fits == []
    assert _replay(str(log), cwd=tmp_path)["free_roll"]["natural_period_s"] > 0 and fits == ["fit"]


def test_a_log_recorded_before_the_estimator_s_turn_term_replays_exactly(tmp_path: Path) -> None:
    """Mutation: no migration of estimator.turn_compensation (an old log replayed with today's default, on). A
    turn run without the term, its recorded config without the key as an older hpsctl wrote it, replays with
    diff 0 and says so; with the term on its estimate and so its commands differ (the turn is where it acts)."""
    from rich.console import Console

    from hpsctl.commands.replay import execute
    from hpsctl.core.config import loggable
    from hpsctl.log.writer import CsvLog
    from hpsctl.runtime.config_file import load_config
    from hpsctl.runtime.simulate import simulate_run

    config = load_config(overrides=["estimator.turn_compensation=false"])
    recorded = loggable(config)
    del recorded["estimator"]["turn_compensation"]
    log = tmp_path / "turn.csv"
    with CsvLog(log, {"link": "sim", "scenario": "course", "seed": 0, "config": recorded}) as rows:
        simulate_run(config, "course", 22.0, 0, log=rows)

    def replayed(*overrides: str) -> tuple[dict[str, Any], str]:
        err = io.StringIO()
        summary = execute(log, config_path=None, overrides=list(overrides), calibration_path=None, out=None,
                          plot=None, rescale_gyro=True, err=Console(file=err, width=200), show=None)
        return summary, err.getvalue()

    summary, said = replayed()
    assert summary["max_command_diff_deg"] == 0.0 and "predates estimator.turn_compensation" in said, said
    on = replayed("estimator.turn_compensation=true")[0]["max_command_diff_deg"]
    assert on > 0.01, on
