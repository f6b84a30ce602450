"""`hpsctl calibrate`: pick the data source, run the wizard (or read a log), write the file."""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

from rich.console import Console

from .calibration import load_calibration, save_calibration
from .imu import Calibration, rotation_rpy_deg
from .links.sim import SimLink
from .run import RunOptions, prepare
from .wizard import HumanOperator, Operator, Sampler, SimOperator, gyro_bias_from_log, results_table, run_wizard


def _backup(out: Path, console: Console) -> None:
    if out.exists():
        backup = out.with_name(out.name + ".bak")
        shutil.copy2(out, backup)
        console.print(f"[dim]kept the previous calibration as {backup}[/]")


def from_log(log: Path, *, out: Path, still_s: float, console: Console) -> Calibration:
    bias, board, noise = gyro_bias_from_log(log, still_s)
    base = Calibration()
    if out.exists():
        old = load_calibration(out)
        if old.board_uid in (None, board["uid"]):
            base = old  # keep its accelerometer and level results
        else:
            console.print(f"[yellow]{out} is for board {old.board_uid:#010x}, the log for "
                          f"{board['uid']:#010x}: starting a new calibration[/]")
    cal = replace(base, gyro_bias_rad_s=bias, board_uid=board["uid"], source=str(out))
    _backup(out, console)
    save_calibration(out, cal, board, {"gyro_noise_dps": noise, "still_s": still_s,
                                       "gyro_source": f"log {log}", "poses": 0})
    console.print(results_table(cal, {"gyro_noise_dps": noise, "poses": 0}))
    console.print(f"wrote {out} (gyro bias from the stillest {still_s:g} s of {log})")
    return cal


def wizard(opts: RunOptions, *, out: Path, still_s: float, yes: bool, console: Console) -> Calibration:
    prep = prepare(opts)
    link = prep.link
    operator: Operator = SimOperator(link.board, console) if isinstance(link, SimLink) else HumanOperator(console, yes)
    link.open()
    try:
        sampler = Sampler(link, prep.clock, opts.config.link_key)
        result = run_wizard(sampler, operator, rotation_rpy_deg(*opts.config.mounting.board_to_vehicle_rpy_deg),
                            console, still_s)
    finally:
        link.close()
    cal = replace(result.calibration, source=str(out))
    _backup(out, console)
    save_calibration(out, cal, result.board, result.fit)
    console.print(results_table(cal, result.fit))
    restarted = f", {result.restarts} step(s) repeated" if result.restarts else ""
    console.print(f"wrote {out}{restarted}; hpsctl run and replay apply it from there")
    return cal


def calibration_for_run(path: Path | None, disabled: bool, console: Console) -> Calibration | None:
    """What `run` applies: --calibration, else calibration.toml if it exists; never with --no-calibration."""
    from .calibration import DEFAULT_PATH

    if disabled:
        return None
    if path is None:
        if not DEFAULT_PATH.exists():
            return None
        path = DEFAULT_PATH
    cal = load_calibration(path)
    board = f"board {cal.board_uid:#010x}" if cal.board_uid else "any board"
    console.print(f"[dim]calibration: {path} ({board})[/]")
    return cal

