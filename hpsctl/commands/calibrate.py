"""`hpsctl calibrate`: pick the data source, run the wizard (or read a log), write the file.

`hpsctl run` imports this module for `calibration_for_run`, so the wizard and
the fits (numpy) are imported inside the functions that use them: a run
without a calibration file loads neither.
"""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from rich.console import Console

from hpsctl.core.imu import Calibration, rotation_rpy_deg

if TYPE_CHECKING:
    from hpsctl.core.config import Config
    from hpsctl.runtime.connect import LinkChoice

__all__ = ["calibration_for_run", "calibration_line", "from_log", "wizard"]

DEFAULT_CALIBRATION = Path("calibration.toml")  # hpsctl.runtime.calibration.DEFAULT_PATH, without importing numpy


def _backup(out: Path, console: Console, force: bool) -> None:
    """`run` reads the calibration by its name, so the new one takes it and the old one is kept beside it
    under the next free backup name (hpsctl.platform.outputs); --force keeps none."""
    from hpsctl.platform.outputs import backup_path, is_stream

    if out.exists() and not is_stream(out):
        if force:
            console.print(f"{out} exists: replacing it (--force)")
            return
        backup = backup_path(out)
        shutil.copy2(out, backup)
        console.print(f"kept the previous calibration as {backup}")


def _check_out(out: Path) -> bool:
    """--out checked (and its missing folders made) before the work, as every output; whether it is a file
    that already holds a calibration."""
    from hpsctl.platform.outputs import is_stream, output

    output(out, "--out", force=True)  # the name is kept: the old file is backed up instead
    return out.exists() and not is_stream(out)


def from_log(log: Path, *, out: Path, still_s: float, console: Console, force: bool = False) -> Calibration:
    from hpsctl.commands.wizard import gyro_bias_from_log, results_table
    from hpsctl.runtime.calibration import load_calibration, save_calibration

    existing = _check_out(out)
    bias, board, noise = gyro_bias_from_log(log, still_s)
    base = Calibration()
    if existing:
        old = load_calibration(out)
        if old.board_uid in (None, board["uid"]):
            base = old  # keep its accelerometer and level results
        else:
            console.print(f"[yellow]{out} is for board {old.board_uid:#010x}, the log for "
                          f"{board['uid']:#010x}: starting a new calibration[/]")
    cal = replace(base, gyro_bias_rad_s=bias, board_uid=board["uid"], source=str(out))
    _backup(out, console, force)
    save_calibration(out, cal, board, {"gyro_noise_dps": noise, "still_s": still_s,
                                       "gyro_source": f"log {log}", "poses": 0})
    console.print(results_table(cal, {"gyro_noise_dps": noise, "poses": 0}))
    console.print(f"wrote {out} (gyro bias from the stillest {still_s:g} s of {log})")
    return cal


def wizard(choice: LinkChoice, config: Config, *, out: Path, still_s: float, yes: bool,
           console: Console, force: bool = False) -> Calibration:
    from hpsctl.commands.wizard import HumanOperator, Operator, Sampler, SimOperator, results_table, run_wizard
    from hpsctl.links.sim import SimLink
    from hpsctl.runtime.calibration import save_calibration
    from hpsctl.runtime.connect import check_packet_size, connect
    from hpsctl.runtime.signals import CleanupStack

    _check_out(out)
    connection = connect(choice, config)
    link = connection.link
    operator: Operator = SimOperator(link.board, console) if isinstance(link, SimLink) else HumanOperator(console, yes)
    with CleanupStack() as stack:  # the link closed however the wizard ends, a second Ctrl-C too
        stack.enter_context(link)
        check_packet_size(link, config)
        sampler = Sampler(link, connection.clock, config.link_key)
        result = run_wizard(sampler, operator, rotation_rpy_deg(*config.mounting.board_to_vehicle_rpy_deg),
                            console, still_s)
    cal = replace(result.calibration, source=str(out))
    _backup(out, console, force)
    save_calibration(out, cal, result.board, result.fit)
    console.print(results_table(cal, result.fit))
    restarted = f", {result.restarts} step(s) repeated" if result.restarts else ""
    console.print(f"wrote {out}{restarted}; hpsctl run and replay apply it from there")
    return cal


def calibration_for_run(path: Path | None, *, disabled: bool) -> Calibration | None:
    """What `run` applies: --calibration, else calibration.toml if it exists; never with --no-calibration."""
    if disabled:
        return None
    if path is None:
        if not DEFAULT_CALIBRATION.exists():
            return None
        path = DEFAULT_CALIBRATION
    from hpsctl.runtime.calibration import load_calibration

    return load_calibration(path)  # said once the run has its link (`calibration_line`), not before another error


def calibration_line(cal: Calibration) -> str:
    """The run's line naming the calibration it applies and the board it was made on."""
    board = f"board {cal.board_uid:#010x}" if cal.board_uid else "any board"
    return f"[dim]calibration: {cal.source} ({board})[/]"

