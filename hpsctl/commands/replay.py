"""`hpsctl replay LOG`: read a log, replay it through the station, report, plot."""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Callable, Generator, Iterator
from concurrent.futures import Executor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from hpsctl.commands.progress import Steps
from hpsctl.commands.tables import show_table
from hpsctl.core.config import Config, loggable, upgrade_recorded
from hpsctl.core.errors import HpsctlError
from hpsctl.core.excitation import Excitation, parse_excitation
from hpsctl.core.imu import Calibration, calibration_from_record
from hpsctl.core.metrics import scored_band_deg
from hpsctl.core.track import Track
from hpsctl.log.reader import LogInfo, open_rows
from hpsctl.log.rows import ReadRow
from hpsctl.log.writer import CsvLog
from hpsctl.platform.outputs import Target, output, plot_output, target
from hpsctl.runtime.config_file import load_config
from hpsctl.runtime.replay import ReplayResult, replay, what_if
from hpsctl.runtime.signals import CleanupStack
from hpsctl.runtime.study import Call, run_calls
from hpsctl.sim.scenario_names import DESCRIPTIONS
from hpsctl.sim.scenarios import make_scenario

__all__ = [
    "SUMMARY_ROWS",
    "SWEPT",
    "Sweep",
    "execute",
    "parse_sweep",
    "recorded_calibration",
    "recorded_excitation",
    "replay_config",
    "summary_table",
    "sweep",
    "sweep_table",
    "track_line",
    "what_if_figures",
]

PROGRESS_FROM_BYTES = 2_000_000  # about 5 s of work: below that a bar only flickers
PLOT_BYTES = 1_500_000  # a plot takes about as long as replaying this much of a log (the bar's time left)


def recorded_calibration(meta: dict[str, Any]) -> Calibration | None:
    """The calibration the log recorded, if any."""
    data = meta.get("calibration")
    if not data:
        return None
    return calibration_from_record(data, "the log's recorded calibration")


def recorded_excitation(meta: dict[str, Any]) -> Excitation | None:
    """The run's --excite, from the spec its log records."""
    spec = meta.get("excitation")
    if spec is None:
        return None
    if not isinstance(spec, str):
        raise HpsctlError("the log's recorded excitation is not a spec like 'chirp:0.2-5Hz:8deg:60s'")
    return parse_excitation(spec)


def execute(path: Path, *, config_path: Path | None, overrides: list[str], calibration_path: Path | None,
            out: Path | None, plot: Path | None, rescale_gyro: bool, err: Console,
            show: Console | None, track: Path | None = None, force: bool = False) -> dict[str, Any]:
    out_target, plot, track = _targets(out, plot, track, force, err)
    with CleanupStack() as stack:  # the log's reader (and its parsing process) closed however the replay ends
        info, records = open_rows(path, rescale_gyro=rescale_gyro)
        if isinstance(records, Generator):
            stack.callback(records.close)
        first = next(records, None)
        if first is None:
            raise HpsctlError(f"log {path} holds no rows to replay" + (
                f" ({len(info.bad_lines)} unreadable)" if info.bad_lines else ""))
        what_if_run = config_path is not None or bool(overrides)
        config, calibration, disturbance = _setup(info, config_path, overrides, calibration_path, err)
        drawings = (plot is not None) + (track is not None)
        size = max(1, info.size_bytes)
        steps = stack.enter_context(Steps(err, "replay", size + drawings * PLOT_BYTES,
                                          shown=bool(drawings) or info.size_bytes >= PROGRESS_FROM_BYTES))
        result = replay(itertools.chain([first], records), config, calibration=calibration,
                        open_loop=bool(info.meta.get("open_loop")),
                        keyed=info.meta.get("link_key_sha256") is not None, has_commands=info.format == "hpsctl",
                        disturbance_at_s=disturbance, keep_rows=out_target is not None, keep_trace=plot is not None,
                        compare=what_if_run, track=track is not None,
                        progress=lambda: steps.at(info.bytes_read), excitation=recorded_excitation(info.meta))
        steps.done(f"replayed {result.summary.get('samples', 0)} samples", size - steps.completed)  # the rest read
        summary = _summary(result, info.format, info.bad_lines, info.bad_reasons, what_if_run, calibration)
        _not_lost(summary, info.misplaced_samples)
        if info.bad_lines:
            shown = ", ".join(str(n) for n in info.bad_lines[:10]) + (" ..." if len(info.bad_lines) > 10 else "")
            err.print(f"[yellow]skipped {len(info.bad_lines)} unreadable row(s): line {shown}[/]")
        _write_outputs(result, summary, out=out_target, plot=plot, track=track, config=config, err=err,
                       meta={**info.meta, "replay_of": str(path), "format": info.format, "what_if": what_if_run,
                             "config": loggable(config)},
                       title=f"replay of {path.name}" + (" (what-if)" if what_if_run else ""), name=path.name,
                       steps=steps)
    if show is not None:
        show_table(show, summary_table(summary, config))
    return summary


def _write_outputs(result: ReplayResult, summary: dict[str, Any], *, out: Target | None, plot: Path | None,
                   track: Path | None, config: Config, err: Console, meta: dict[str, Any], title: str,
                   name: str, steps: Steps) -> None:
    """--out, --plot and --track, each said and named in the summary."""
    if out is not None:
        _write_out(out, result, meta, summary, err)
    if plot is not None:
        from hpsctl.commands.plot import plot_trace

        plot_trace(result.trace, plot, scored_band_deg(config.control), config.fins.command_limit_deg, title,
                   structural_limit_deg=config.fins.limit_deg)
        summary["plot"] = str(plot)
        steps.done(f"plot drawn: {plot}", PLOT_BYTES)
        err.print(f"wrote {plot}")
    if track is not None and result.track is not None:
        _write_track(result.track, track, config, f"track of {name}", summary, err)
        steps.done(f"track drawn: {track}", PLOT_BYTES)


def _setup(info: LogInfo, config_path: Path | None, overrides: list[str], calibration_path: Path | None,
           err: Console) -> tuple[Config, Calibration | None, float]:
    """The config, the calibration and the disturbance's start the replay runs with; says the log's notes."""
    config = _config(info.meta, info.notes, config_path, overrides)
    calibration = _calibration(info, calibration_path)
    for note in info.notes:
        err.print(f"[dim]{note}[/]")
    return config, calibration, _disturbance_at_s(info, config)


def _config(meta: dict[str, Any], notes: list[str], config_path: Path | None, overrides: list[str]) -> Config:
    """What the replay runs with: --config, else the log's recorded config (upgraded, its notes added), else the
    defaults; with --set on top."""
    recorded = meta.get("config")
    if config_path is not None:
        return load_config(config_path, overrides)
    if recorded is None:
        notes.append("no config recorded in the log: using hpsctl's defaults (or --config)")
        return load_config(overrides=overrides)
    if not isinstance(recorded, dict):
        raise HpsctlError("the log's recorded config is not a table of settings: pass --config")
    notes.extend(upgrade_recorded(recorded))
    try:
        config = load_config(data=recorded)
    except HpsctlError as e:
        raise HpsctlError(f"the log's recorded config does not load ({e}): pass --config") from None
    if overrides:  # the recorded config is sound, so what fails now is a --set
        config = load_config(data=recorded, overrides=overrides, data_source="--set")
    return config


def _write_out(out: Target, result: ReplayResult, meta: dict[str, Any], summary: dict[str, Any],
               err: Console) -> None:
    """--out: a log in its own right: the source's settings, the config it was replayed with, every row."""
    if out.replaces:
        out.path.unlink()  # --force: the log file is created new
    with CsvLog(out.path, meta, option="--out") as log:
        for row in result.rows:
            log.write(row)
    if log.error:
        raise HpsctlError(f"cannot write {out.path}: {log.error} after {log.rows} of {len(result.rows)} rows; "
                          "pass another --out path")
    summary["out"] = str(out.path)
    err.print(f"wrote {out.path} ({log.rows} rows)")


def _write_track(tr: Track, png: Path, config: Config, title: str, summary: dict[str, Any], err: Console) -> None:
    """--track: the dead-reckoned path's figures into the summary, its picture to `png`."""
    from hpsctl.commands.plot import plot_track

    summary["track"] = tr.summary()
    plot_track(tr, png, scored_band_deg(config.control), title)
    summary["track"]["png"] = str(png)
    err.print(track_line(tr))
    err.print(f"wrote {png}")


def _targets(out: Path | None, plot: Path | None, track: Path | None, force: bool,
             err: Console) -> tuple[Target | None, Path | None, Path | None]:
    """Where --out, --plot and --track write, each checked (and its note said) before the replay's work."""
    if plot is not None or track is not None:
        from hpsctl.commands.plot import pyplot

        pyplot()  # without matplotlib, its one line before any of the replay's work (and its progress)
    out_target = None if out is None else _out_target(out, force)
    plot = None if plot is None else _said(plot_output(plot, force=force), err)
    track = None if track is None else _said(plot_output(track, "--track", force=force), err)
    if out_target is not None:
        _said(out_target, err)
    return out_target, plot, track


def _opened(path: Path, rescale_gyro: bool) -> tuple[LogInfo, Iterator[ReadRow]]:
    """The log's rows, its first already read: the header (its recorded config, calibration...) is in `info`."""
    info, records = open_rows(path, rescale_gyro=rescale_gyro)
    first = next(records, None)
    if first is None:
        raise HpsctlError(f"log {path} holds no rows to replay" + (
            f" ({len(info.bad_lines)} unreadable)" if info.bad_lines else ""))
    return info, itertools.chain([first], records)


def replay_config(info: LogInfo, config_path: Path | None, overrides: list[str]) -> Config:
    """The config a replay runs (`_config`), for the header `info` read; what it assumed goes into its notes."""
    return _config(info.meta, info.notes, config_path, overrides)


def _calibration(info: LogInfo, calibration_path: Path | None) -> Calibration | None:
    if calibration_path:
        from hpsctl.runtime.calibration import load_calibration  # numpy, about 0.1 s of CPU: only when asked

        return load_calibration(calibration_path)
    return recorded_calibration(info.meta)


def _disturbance_at_s(info: LogInfo, config: Config) -> float:
    scenario = info.meta.get("scenario")
    return make_scenario(scenario, config).disturbance_at_s if scenario in DESCRIPTIONS else 0.0


def _out_target(out: Path, force: bool) -> Target:
    """A folder gets a timestamped log inside, as `run --log`; a file follows the one rule."""
    return target(out, "--out") if out.is_dir() or str(out).endswith(os.sep) else output(out, "--out", force=force)


def _said(t: Target, err: Console) -> Path:
    if t.note:
        err.print(t.note)
    return t.path


def track_line(tr: Track) -> str:
    """The track's numbers in one line, with the drift it should be read against."""
    end = "" if tr.end_error_m is None else f", {tr.end_error_m:.2f} m from the true end"
    gyro = "calibrated gyro" if tr.calibrated else "UNCALIBRATED gyro (run hpsctl calibrate)"
    return (f"track: {tr.distance_m:.1f} m dead-reckoned{end}; no magnetometer, so it may drift up to "
            f"{tr.drift_bound_m:.1f} m by the end ({gyro}; docs/track.md)")


def _summary(result: ReplayResult, fmt: str, bad_lines: list[int], reasons: dict[int, str], what_if_run: bool,
             calibration: Calibration | None) -> dict[str, Any]:
    s = dict(result.summary)
    s["format"] = fmt
    s["bad_rows"] = len(bad_lines)
    s["bad_lines"] = bad_lines[:100]
    s["bad_row_reasons"] = {str(k): reasons[k] for k in bad_lines[:20]}
    s["calibration"] = None if calibration is None else calibration.source or "recorded in the log"
    if result.logged is not None:
        s["what_if"] = what_if(result.logged, result.summary) if what_if_run else None
    return s


def _not_lost(s: dict[str, Any], misplaced: int) -> None:
    """A sample row found further down the file than its time left a gap where it belonged: a bad row, already
    listed, not a sample the link lost."""
    if misplaced and s.get("lost_samples"):
        lost = max(0, s["lost_samples"] - misplaced)
        received = s["samples"] + s.get("reordered", 0)
        s["lost_samples"] = lost
        s["loss_pct"] = round(100.0 * lost / (received + lost), 3) if received + lost else 0.0


# replay's figures as run's summary names them: (key, label, unit)
SUMMARY_ROWS = (
    ("samples", "samples", ""), ("duration_s", "duration", "s"), ("roll_mean_deg", "mean roll", "deg"),
    ("roll_rms_deg", "roll rms", "deg"), ("roll_max_abs_deg", "max |roll|", "deg"),
    ("time_outside_deadband_s", "time outside deadband", "s"), ("fin_effort_deg_s", "fin effort", "deg s"),
    ("fin_travel_deg", "fin travel", "deg"), ("saturated_s", "saturated", "s"),
    ("lost_samples", "lost samples", ""), ("max_command_diff_deg", "largest command difference from the log", "deg"),
    ("bad_rows", "unreadable rows", ""),
)


def summary_table(s: dict[str, Any], config: Config) -> Table:
    t = Table(title=f"replay ({s['format']})")
    t.add_column("metric")
    t.add_column("replayed", justify="right")
    changes = s.get("what_if")
    if changes:
        t.add_column("logged", justify="right")
        t.add_column("change", justify="right")
    t.add_column("unit")

    def fmt(x: Any, sign: str = "") -> str:
        return "-" if x is None else f"{x:{sign}.3f}" if isinstance(x, float) else str(x)

    for key, label, unit in SUMMARY_ROWS:
        row = [label, fmt(s.get(key))]
        if changes:
            c = changes.get(key)
            row += [fmt(c["logged"]), fmt(c["change"], "+")] if c else ["", ""]
        t.add_row(*row, unit)
    if changes:
        t.caption = ("what-if: the same recorded motion with other settings; the vehicle's response "
                     "to the new commands is not simulated")
    return t



# -- replay --sweep: one what-if a value ------------------------------------------------------

SWEEP_MOST_VALUES = 1000
SWEPT = ("roll_rms_deg", "roll_max_abs_deg", "time_outside_deadband_s", "fin_effort_deg_s", "fin_travel_deg",
         "saturated_s", "max_command_diff_deg")
SWEEP_EXAMPLE = "control.inner.kp=0.5:2:0.25"


@dataclass(frozen=True)
class Sweep:
    """replay --sweep KEY=FROM:TO:STEP: the values FROM, FROM + STEP, ... up to TO (included)."""

    key: str
    values: tuple[float, ...]

    def override(self, value: float) -> str:
        return f"{self.key}={value!r}"


def parse_sweep(text: str) -> Sweep:
    key, eq, spec = text.partition("=")
    parts = spec.split(":")
    if not eq or not key.strip() or len(parts) != 3:
        raise HpsctlError(f"--sweep {text!r}: give KEY=FROM:TO:STEP, e.g. {SWEEP_EXAMPLE}")
    try:
        lo, hi, step = (float(x) for x in parts)
    except ValueError:
        raise HpsctlError(f"--sweep {text!r}: FROM, TO and STEP are numbers, e.g. {SWEEP_EXAMPLE}") from None
    if not all(math.isfinite(x) for x in (lo, hi, step)) or step <= 0 or hi < lo:
        raise HpsctlError(f"--sweep {text!r}: STEP must be above 0 and TO at least FROM, e.g. {SWEEP_EXAMPLE}")
    count = math.floor((hi - lo) / step + 1e-9) + 1
    if count > SWEEP_MOST_VALUES:
        raise HpsctlError(f"--sweep {text!r} is {count} values: at most {SWEEP_MOST_VALUES}; take a larger STEP")
    # rounded: 0.1 + 2 * 0.1 is 0.30000000000000004, and the value is shown and set as the user would type it
    return Sweep(key.strip(), tuple(round(lo + k * step, 12) for k in range(count)))


def what_if_figures(path: Path, config_path: Path | None, overrides: tuple[str, ...],
                    calibration_path: Path | None, rescale_gyro: bool) -> dict[str, Any]:
    """One what-if replay of the log, reduced to the figures a sweep compares (and the logged ones)."""
    info, stream = _opened(path, rescale_gyro)
    config = replay_config(info, config_path, list(overrides))
    result = replay(stream, config, calibration=_calibration(info, calibration_path),
                    open_loop=bool(info.meta.get("open_loop")), keyed=info.meta.get("link_key_sha256") is not None,
                    has_commands=info.format == "hpsctl", disturbance_at_s=_disturbance_at_s(info, config),
                    compare=True, excitation=recorded_excitation(info.meta))
    logged = result.logged or {}
    return {"replayed": {k: result.summary.get(k) for k in SWEPT},
            "logged": {k: logged.get(k) for k in SWEPT if k in logged} or None,
            "samples": result.summary.get("samples"), "bad_rows": len(info.bad_lines)}


def sweep(path: Path, spec: Sweep, *, config_path: Path | None, overrides: list[str],
          calibration_path: Path | None, rescale_gyro: bool, err: Console, show: Console | None,
          executor: Executor | None = None, progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """The log replayed once a value of `spec.key` (with the other --set overrides), each on `executor`."""
    if any(o.partition("=")[0].strip() == spec.key for o in overrides):
        raise HpsctlError(f"--sweep sets {spec.key}: drop its --set")
    info, _ = _opened(path, rescale_gyro)  # the header: every value's config is checked here first
    for value in spec.values:
        replay_config(info, config_path, [*overrides, spec.override(value)])
    for note in dict.fromkeys(info.notes):
        err.print(f"[dim]{note}[/]")
    where = path.resolve()  # a worker's folder is not this one (on a cluster, the log must be on a shared disk)
    calibration = None if calibration_path is None else calibration_path.resolve()
    calls = [Call(what_if_figures, (where, config_path and config_path.resolve(),
                                    (*overrides, spec.override(v)), calibration, rescale_gyro)) for v in spec.values]
    rows = run_calls(executor, calls, progress, lambda k: f"{spec.key}={spec.values[k]:g}")
    summary = {"format": info.format, "samples": rows[0]["samples"], "bad_rows": rows[0]["bad_rows"],
               "logged": rows[0]["logged"],
               "sweep": {"key": spec.key, "rows": [{"value": v, **r["replayed"]} for v, r in
                                                   zip(spec.values, rows, strict=True)]}}
    if show is not None:
        show_table(show, sweep_table(summary))
    return summary


def sweep_table(s: dict[str, Any]) -> Table:
    key = s["sweep"]["key"]
    t = Table(title=f"replay --sweep {key} ({s['format']}, {s['samples']} samples)")
    t.add_column(key, justify="right")
    for name in SWEPT:
        t.add_column(name, justify="right")

    def fmt(x: Any) -> str:
        return "-" if x is None else f"{x:.4g}" if isinstance(x, float) else str(x)

    if s["logged"]:
        t.add_row("logged", *(fmt(s["logged"].get(k)) for k in SWEPT))
    for row in s["sweep"]["rows"]:
        t.add_row(f"{row['value']:g}", *(fmt(row[k]) for k in SWEPT))
    t.caption = ("each row: the same recorded motion with that value; the vehicle's response to the new commands "
                 "is not simulated")
    return t
