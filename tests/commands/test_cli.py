"""The real `hpsctl` command in subprocesses: the issue's acceptance runs and every kind of bad input (the first
of each kind in a real process, its exit code and stderr; the rest of that kind through the command's own
function, what the process runs once it has loaded)."""

from __future__ import annotations

import csv
import json
import re
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hpsctl.core import protocol
from hpsctl.log.rows import COLUMNS
from tests.conftest import hpsctl, hpsctl_here, hpsctl_on_a_terminal


def _one_line_error(r: subprocess.CompletedProcess[str], *needles: str) -> None:
    assert r.returncode != 0
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr
    for n in needles:
        assert n in lines[0], lines[0]


def _rows(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(path.read_text().splitlines()[2:]))


def _cmd_rows(path: Path) -> list[dict[str, str]]:
    return [r for r in _rows(path) if r["kind"] == "cmd"]


def test_prop_torque_returns_inside_the_deadband_and_holds(tmp_path: Path) -> None:
    log = tmp_path / "run.csv"
    r = hpsctl("run", "--link", "sim", "--fast", "--scenario", "sprint", "--duration", "60",
               "--json", "--log", str(log))
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    for key in ("samples", "duration_s", "roll_mean_deg", "roll_rms_deg", "roll_max_abs_deg",
                "time_outside_deadband_s", "fin_effort_deg_s", "fin_travel_deg", "saturated_s", "speed_m_s",
                "loop_lateness_p99_ms", "lost_samples", "crc_errors", "estimate_rmse_deg", "true_speed_end_m_s"):
        assert key in s, key
    assert s["duration_s"] == 60.0 and s["samples"] > 6000
    assert s["true_speed_end_m_s"] > 0.6  # 50 W: the sprint drives the hull from 0.5 m/s to ~1 m/s
    assert s["return_time_s"] is not None and s["return_time_s"] < 3.0
    settled = [float(x["roll_deg"]) for x in _cmd_rows(log)
               if float(x["host_time_s"]) > 2.0 + s["return_time_s"]]
    assert len(settled) > 5000 and max(abs(x) for x in settled) <= 2.0


@pytest.mark.usefixtures("free_roll_not_read")
def test_open_loop_does_not_return(tmp_path: Path) -> None:
    """The open-loop acceptance run through the command's own function: the closed-loop one above is the real
    process (its start, exit code and JSON on stdout); this one's point is what the summary says, and not its free
    roll's fit (seconds of least squares, tests/sim/test_plant.py's), nor a second interpreter's start."""
    r = hpsctl_here("run", "--link", "sim", "--fast", "--scenario", "sprint", "--duration", "60",
                    "--json", "--open-loop", "--no-log")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["return_time_s"] is None and s["time_outside_deadband_s"] > 50
    assert s["fin_effort_deg_s"] == 0.0


def test_log_has_the_required_columns_and_every_sample(tmp_path: Path) -> None:
    log = tmp_path / "run.csv"
    r = hpsctl("run", "--fast", "--duration", "5", "--log", str(log), "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    lines = log.read_text().splitlines()
    assert lines[0] == "# hpsctl log v2" and lines[1].startswith("# meta: ")
    meta = json.loads(lines[1][len("# meta: "):])
    assert meta["config"]["control"]["controller"] == "cascade" and meta["seed"] == 0
    rows = list(csv.DictReader(lines[2:]))
    needed = {"host_time_s", "board_time_us", "seq", "ax_raw", "ay_raw", "az_raw", "gx_raw", "gy_raw",
              "gz_raw", "roll_deg", "roll_rate_dps", "port_deg", "starboard_deg", "true_roll_deg"}
    assert needed <= set(rows[0])
    imu = [x for x in rows if x["kind"] == "imu"]
    assert len(imu) == s["samples"] and all(x["ax_raw"] and x["board_time_us"] for x in imu)
    cmds = [x for x in rows if x["kind"] == "cmd"]
    assert len(cmds) == 500
    assert all(float(c["port_deg"]) == -float(c["starboard_deg"]) for c in cmds)
    assert s["log_rows"] == len(rows)


def test_no_link_means_the_simulator_and_says_so() -> None:
    r = hpsctl("run", "--fast", "--duration", "1", "--no-log")
    assert r.returncode == 0, r.stderr
    assert "using the simulated board" in r.stderr
    assert "hpsctl run summary" in r.stdout


def test_bad_flag_values_are_one_line() -> None:
    _one_line_error(hpsctl("run", "--rate", "0"), "--rate")
    link = hpsctl_here("run", "--link", "carrier-pigeon")
    _one_line_error(link, "--link", "'carrier-pigeon' is not one of 'sim', 'serial', 'udp', 'ble'")
    assert "Value error" not in link.stderr  # pydantic's own prefix says nothing to a user
    _one_line_error(hpsctl_here("run", "--scenario", "storm"), "--scenario")
    _one_line_error(hpsctl_here("run", "--duration", "abc"), "--duration")
    _one_line_error(hpsctl_here("run", "--bogus"), "--bogus")
    _one_line_error(hpsctl_here("run", "--fast"), "--fast needs --duration")
    _one_line_error(hpsctl_here("run", "--set", "control.inner.kp"), "KEY=VALUE")


def test_bad_config_is_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[control.inner]\nkp = -1\n")
    _one_line_error(hpsctl("run", "--config", str(bad), "--fast", "--duration", "1"),
                    str(bad), "control.inner.kp", "-1")
    bad.write_text("[vehicle]\nmas_kg = 1\n")
    _one_line_error(hpsctl_here("run", "--config", str(bad)), "vehicle.mas_kg")
    _one_line_error(hpsctl_here("run", "--config", str(tmp_path / "missing.toml")), "not found")


def test_log_that_cannot_be_created_is_one_line(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    _one_line_error(hpsctl("run", "--fast", "--duration", "1", "--log", str(blocker / "x.csv")),
                    "cannot create", "--log")


def test_existing_log_is_not_overwritten(tmp_path: Path) -> None:
    log = tmp_path / "run.csv"
    log.write_text("precious")
    r = hpsctl("run", "--fast", "--duration", "1", "--log", str(log))
    assert r.returncode == 0 and log.read_text() == "precious"
    assert (tmp_path / "run.1.csv").exists() and "run.1.csv" in r.stderr


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP], ids=["ctrl-c", "kill", "hangup"])
def test_ctrl_c_kill_or_a_closed_terminal_end_cleanly_with_a_summary(tmp_path: Path, sig: signal.Signals) -> None:
    """The simulated board (in hpsctl's process): the signal ends the session with an acknowledged CLOSE."""
    log = tmp_path / "run.csv"
    p = subprocess.Popen([sys.executable, "-m", "hpsctl", "run", "--no-dashboard", "--log", str(log), "--json"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    assert p.stderr is not None
    early = ""
    while not re.search(r"state=(deadband|active|saturated)", early):  # the status line: under control
        assert select.select([p.stderr], [], [], 60)[0], early
        line = p.stderr.readline()
        assert line, early
        early += line
    p.send_signal(sig)
    out, err = p.communicate(timeout=20)
    err = early + err
    assert p.returncode == 0, err
    summary = json.loads(out)
    assert summary["interrupted"] is True and "Traceback" not in err
    assert summary["fins_neutral_acknowledged"] and "fins neutral: acknowledged by the board" in err
    text = log.read_text()
    assert text.endswith("\n")  # the log was closed properly: every row whole
    assert len(_cmd_rows(log)) == summary["ticks"]
    detail = COLUMNS.index("detail")
    statuses = [protocol.decode(bytes.fromhex(r.split(",")[detail])) for r in text.splitlines() if ",status," in r]
    last = statuses[-1]  # the board's acknowledgement of the CLOSE: fins neutral, session ended
    assert isinstance(last, protocol.Status) and (last.port_cdeg, last.starboard_cdeg) == (0, 0)
    assert last.failsafe and not last.flags & protocol.StatusFlag.SESSION


def test_killed_run_loses_at_most_a_flush_interval(tmp_path: Path) -> None:
    log = tmp_path / "run.csv"
    p = subprocess.Popen([sys.executable, "-m", "hpsctl", "run", "--no-dashboard", "--log", str(log)],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=tmp_path)
    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and not (log.exists() and len(_cmd_rows(log)) > 0):
            time.sleep(0.02)
        first = float(_cmd_rows(log)[0]["host_time_s"])
        t_first = time.monotonic()
        time.sleep(1.5)
        elapsed = time.monotonic() - t_first
        p.kill()
        p.wait(timeout=10)
    finally:
        if p.poll() is None:
            p.kill()
    last = float(_cmd_rows(log)[-1]["host_time_s"])
    # the first row was seen up to one flush late, the kill can cost one flush more
    assert last >= first + elapsed - 0.3


def test_dashboard_on_a_terminal(tmp_path: Path) -> None:
    code, text = hpsctl_on_a_terminal("run", "--duration", "1.5", "--no-log", cwd=tmp_path, timeout=20)
    assert code == 0
    for needle in ("hpsctl", "roll", "starboard fin", "frames/s", "loop lateness p99", "port down"):
        assert needle in text, needle
    last = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", text.rsplit("hpsctl  t=", 1)[1])  # the last frame drawn
    assert "ENDED: fins neutral" in last and "BOARD FAILSAFE" not in last, last  # a normal end is no alarm
    assert "+-19 deg (structural 45)" in last and "+-45 deg" not in last, last  # where the commands stop


def test_speed_keys_schedule_the_gains_and_replay_follows_them(tmp_path: Path) -> None:
    """+ and - on the terminal are the pilot's speed input: logged, shown, and replayed exactly. The simulated
    hull's speed log also sets the input each time the hull's speed moves a 0.01 m/s step; in the calm
    scenario the hull holds 0.5 m/s, so only the keys move it here."""
    log = tmp_path / "speed.csv"
    code, text = hpsctl_on_a_terminal("run", "--scenario", "calm", "--duration", "4", "--log", str(log),
                                      cwd=tmp_path, timeout=30,
                                      keys=[(0.3, b"+"), (0.8, b"+"), (1.5, b"-")], ready=b"(+/- keys)")
    assert code == 0, text
    assert "(+/- keys)" in text and "0.70 m/s" in text
    events = [r["detail"] for r in _rows(log) if r["kind"] == "event" and r["detail"].startswith("speed")]
    assert [e.split(":")[0] for e in events] == ["speed 0.600 m/s", "speed 0.700 m/s", "speed 0.600 m/s"]
    assert events[0].endswith("inner gains x0.6944")  # (0.5 / 0.6)^2
    r = hpsctl("replay", str(log), "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["max_command_diff_deg"] == 0.0
    # without the speed events, the replayed gains are the config's: the commands differ
    kept = [line for line in log.read_text().splitlines(keepends=True) if ",event," not in line or
            ",speed " not in line]
    bare = tmp_path / "bare.csv"
    bare.write_text("".join(kept))
    r = hpsctl("replay", str(bare), "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["max_command_diff_deg"] > 0.0


def test_key_reader_takes_single_keys_and_restores_the_terminal() -> None:
    import os
    import pty
    import queue
    import termios

    from hpsctl.commands.keys import KeyReader

    master, slave = pty.openpty()
    got: queue.Queue[str] = queue.Queue()
    with os.fdopen(slave, "r") as tty_in:
        before = termios.tcgetattr(slave)
        with KeyReader(got.put, tty_in) as keys:
            assert keys.active
            assert not termios.tcgetattr(slave)[3] & termios.ICANON  # one key at a time, no Enter
            os.write(master, b"+-")
            assert [got.get(timeout=2), got.get(timeout=2)] == ["+", "-"]
        assert termios.tcgetattr(slave) == before
    os.close(master)
    r, w = os.pipe()
    with os.fdopen(r, "r") as pipe_in, KeyReader(got.put, pipe_in) as keys:
        assert not keys.active  # no terminal: nothing to read keys from
    os.close(w)


def test_version_and_help() -> None:
    r = hpsctl("--version")
    assert r.returncode == 0 and r.stdout.startswith("hpsctl ")
    r = hpsctl("run", "--help")
    assert r.returncode == 0 and "--scenario" in r.stdout


def test_json_output_is_strict_json_even_for_non_finite_figures() -> None:
    from hpsctl.commands.cli import _finite

    assert _finite({"gm": float("inf"), "steps": [float("nan"), 1.5], "n": 3}) == {"gm": None, "steps": [None, 1.5],
                                                                                    "n": 3}


def _main(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    """hpsctl in this process, for what is decided before any work: exit code, stdout, stderr."""
    from hpsctl.commands.cli import JsonReport, main

    JsonReport.printed = False
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        main(list(args))
    out, err = capsys.readouterr()
    return int(e.value.code or 0), out, err


@pytest.mark.parametrize(("args", "says"), [
    (["run", "--duration", "5", "--duration", "10"], "--duration given twice (5, then 10): give it once"),
    (["run", "--link", "sim", "--link=udp"], "--link given twice (sim, then udp): give it once"),
    (["bench", "control", "--seeds", "1", "--seeds", "2"], "--seeds given twice (1, then 2)"),
    (["run", "--duration", "nan"], "'--duration': nan is not a finite number"),
    (["analyze", "--speed", "-inf"], "'--speed': -inf is not in the range 0.05<=x<=10.0"),
    (["run", "--seed", "2147483648"], "'--seed': 2147483648 is not in the range 0<=x<=2147483647"),
])
def test_a_repeated_or_non_finite_option_is_one_line_naming_it(args: list[str], says: str,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = _main(capsys, *args)
    assert code == 2 and not out
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("hpsctl: error: ") and says in lines[0], err


def test_a_repeatable_option_may_repeat(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = _main(capsys, "run", "--fast", "--duration", "0.2", "--no-log", "--no-calibration",
                           "--set", "control.deadband_deg=2", "--set", "control.deadband_deg=3", "--json")
    assert code == 0 and json.loads(out)["exit_code"] == 0, err
    assert "given twice" not in err
    code, _, err = _main(capsys, "run", "--seed", str(2**31 - 1), "--fast", "--duration", "0.1", "--no-log",
                         "--no-calibration")
    assert code == 0, err


def test_a_prompt_without_an_answer_ends_its_line_before_the_error(monkeypatch: pytest.MonkeyPatch,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    import io

    from rich.console import Console

    from hpsctl.commands.wizard import HumanOperator
    from hpsctl.core.errors import HpsctlError

    monkeypatch.setattr(sys, "stdin", io.StringIO(""))  # no terminal, nothing to read: input() meets EOF
    operator = HumanOperator(Console(file=io.StringIO()))
    with pytest.raises(HpsctlError, match="needs a terminal"):
        operator.place("level", "set it level")
    prompt = capsys.readouterr().out
    assert "press Enter" in prompt and prompt.endswith("\n"), repr(prompt)
