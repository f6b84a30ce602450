"""The dashboard tells the truth and fits its terminal (issue 29 items 9, 10): the command limit where the fins
stop, no alarm on a normal end, 80 x 24 whole, fewer rows without losing the alerts, paths cut in the middle;
the run summary's log path and the replay plot's limit lines likewise. Drawn here, in this process, by rich
onto a recording console of the terminal's size."""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Any

import pytest
from rich.console import Console

from hpsctl.commands import plot
from hpsctl.commands.dashboard import View, middle, render
from hpsctl.commands.run import summary_table
from hpsctl.core.config import Config
from hpsctl.core.health import LinkHealth
from hpsctl.core.station import ControlState, Tick

LOG = "logs/hpsctl-20261224-050632.csv"
CFG = Config()


def _tick(state: ControlState = ControlState.SATURATED) -> Tick:
    return Tick(t_s=3.0, state=state, roll_deg=12.5, rate_dps=-3.0, rate_setpoint_dps=-20.0, delta_deg=19.0,
                port_deg=-19.0, starboard_deg=19.0, command_seq=7, frames=())


def _view(**changes: Any) -> View:
    base: dict[str, Any] = dict(tick=_tick(), health=LinkHealth().snapshot(3.0), link_name="sim", link_state="up",
                                now_s=3.0, lateness_p99_ms=0.4, deadband_deg=CFG.control.deadband_deg,
                                fin_limit_deg=CFG.fins.limit_deg, command_limit_deg=CFG.fins.command_limit_deg,
                                log_path=LOG, log_rows=1234, failsafe=False, override=False, speed_m_s=0.5,
                                gain_scale=1.0, speed_keys=True)
    base.update(changes)
    return View(**base)


def _drawn(view: View, columns: int, rows: int) -> list[str]:
    console = Console(record=True, width=columns, height=rows, file=io.StringIO(), force_terminal=True)
    console.print(render(view))
    return console.export_text().splitlines()


def test_the_fin_limit_shown_is_where_the_commands_stop_with_the_structural_one_beside_it() -> None:
    assert (CFG.fins.command_limit_deg, CFG.fins.limit_deg) == (19.0, 45.0)  # the defaults the issue saw
    for columns in (80, 120):
        text = "\n".join(_drawn(_view(), columns, 40))
        assert "fin limit  +-19 deg (" in text and "45" in text.partition("fin limit")[2].splitlines()[0], text
        assert "+-45 deg" not in text


@pytest.mark.parametrize("columns", [78, 80, 120])
def test_an_80_by_24_terminal_holds_the_whole_panel_unwrapped(columns: int) -> None:
    lines = _drawn(_view(failsafe=True), columns, 24)
    assert len(lines) <= 24 and all(len(line) <= columns for line in lines), "\n".join(lines)
    text = "\n".join(lines)
    for label in ("roll", "roll rate", "port fin", "roll band", "speed", "lateness p99", "frames/s", "crc errors",
                  "board lost", "last frame", "duplicates", "refused", "state", "rate setpoint", "starboard fin",
                  "fin limit", "inner gains", "link", "loss", "rtt p50/p99", "longest pass", "reconnects",
                  "reordered", "unauthenticated", "port down", "BOARD FAILSAFE", "SATURATED"):
        assert label in text, (label, text)
    # one row a line: no value wrapped onto a line of its own (a wrapped cell leaves a line with no label)
    body = [line for line in lines[1:-1] if line.strip("│ ")]
    assert len(body) == len(lines) - 2, text
    assert f"log {LOG} (1234 rows)" in text


@pytest.mark.parametrize("rows", [12, 16, 8])
def test_fewer_rows_drop_the_least_important_and_never_the_alerts(rows: int) -> None:
    lines = _drawn(_view(failsafe=True, override=True), 80, rows)
    text = "\n".join(lines)
    assert len(lines) <= rows, text
    assert "BOARD FAILSAFE" in text and "PILOT OVERRIDE" in text and "SATURATED" in text, text
    assert lines[-1].startswith("╰"), text  # the panel whole, its bottom border drawn
    assert "roll" in text and "port fin" in text, text  # the first rows kept
    if rows >= 12:
        assert "link" in text and "port down" in text, text
    assert ("duplicates" in text) is False, text  # the last of them goes first


@pytest.mark.parametrize(("columns", "rows"), [(60, 24), (40, 12), (77, 24)])
def test_narrower_than_80_columns_one_figure_a_line_and_nothing_wrapped(columns: int, rows: int) -> None:
    lines = _drawn(_view(failsafe=True), columns, rows)
    text = "\n".join(lines)
    assert len(lines) <= rows and all(len(line) <= columns for line in lines), text
    assert lines[-1].startswith("╰") and "BOARD FAILSAFE" in text and "050632.csv" in text, text
    assert ("port" in lines[1] and "stbd" in lines[1]) or "starboard down" in lines[1], text  # the horizon, one line
    (roll,) = [line for line in lines if " roll  +12.50 deg" in line]
    assert "state" not in roll and any(line.strip("│ ").startswith("state  saturated") for line in lines), text


def test_a_normal_end_shows_no_board_failsafe_alarm() -> None:
    tick = _tick(ControlState.DEADBAND)
    during = "\n".join(_drawn(_view(tick=tick, failsafe=True), 80, 24))
    assert "BOARD FAILSAFE" in during
    end = "\n".join(_drawn(_view(tick=tick, failsafe=True, ended=True), 80, 24))
    assert "BOARD FAILSAFE" not in end and "ENDED: fins neutral" in end, end


def test_paths_are_cut_in_the_middle_keeping_the_files_name() -> None:
    assert middle(LOG, 100) == LOG
    cut = middle(LOG, 21)
    assert len(cut) == 21 and cut.startswith("logs/") and cut.endswith("050632.csv") and "…" in cut
    long = "a/very/long/folder/name/for/the/logs/of/the/pool/day/" + Path(LOG).name
    text = "\n".join(_drawn(_view(log_path=long), 80, 24))
    assert "hpsctl-20261224-050632.csv (1234 rows)" in text and "a/very/" in text, text
    summary: dict[str, Any] = {k: 0 for k in (
                              "samples", "duration_s", "roll_mean_deg", "roll_rms_deg", "roll_max_abs_deg",
                              "time_outside_deadband_s", "return_time_s", "fin_effort_deg_s", "fin_travel_deg",
                              "saturated_s", "speed_m_s", "loop_lateness_p99_ms", "frames_per_s", "lost_samples",
                              "loss_pct", "crc_errors", "resyncs", "duplicates", "reordered", "reconnects",
                              "board_sessions", "board_refused", "board_crc_drops", "board_health_reports",
                              "board_pass_max_ms", "link_write_errors", "unauthenticated_frames", "forged_frames",
                              "dropped_frames", "skipped_ticks", "log_rows")}
    summary.update(rtt_p50_ms=None, fins_neutral_acknowledged=True, outages_s=[], log=long)
    console = Console(record=True, width=80, file=io.StringIO())
    console.print(summary_table(summary))
    (row,) = [line for line in console.export_text().splitlines() if line.startswith("│ log ")]
    assert "a/very/" in row and "050632.csv" in row and "…" in row, row


def test_the_replay_plots_limit_lines_are_the_command_limit(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from hpsctl.runtime.replay import Trace

    drawn: list[Any] = []
    monkeypatch.setattr(plot, "save_figure", lambda fig, path: drawn.append(fig))
    t = [0.01 * k for k in range(50)]
    trace = Trace(t_s=t, roll_deg=[0.0] * 50, true_roll_deg=[math.nan] * 50, rate_dps=[0.0] * 50,
                  rate_setpoint_dps=[0.0] * 50, port_deg=[-19.0] * 50, starboard_deg=[19.0] * 50,
                  logged_port_deg=[math.nan] * 50)
    plot.plot_trace(trace, tmp_path / "x.png", CFG.control.deadband_deg, CFG.fins.command_limit_deg, "t",
                    structural_limit_deg=CFG.fins.limit_deg)
    (fig,) = drawn
    ax_fin = fig.axes[2]
    levels = sorted({round(float(line.get_ydata()[0]), 6) for line in ax_fin.get_lines()
                     if len(set(line.get_ydata())) == 1 and line.get_linestyle() == ":"})
    assert levels == [-19.0, 19.0], levels
    labels = [line.get_label() for line in ax_fin.get_lines()]
    assert "command limit +-19 deg (structural +-45)" in labels, labels
