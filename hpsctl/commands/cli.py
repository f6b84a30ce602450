"""The `hpsctl` command line.

No `from __future__ import annotations` here: typer reads every command's annotations at each start, and
as strings each would be compiled and evaluated again (about 10 ms of every command's start-up).
"""

import dataclasses
import json
import math
import os
import sys
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Optional

import typer
from rich.console import Console

from hpsctl import __version__
from hpsctl.commands import coerce
from hpsctl.core.config import PilotConfig, refuse_unused
from hpsctl.core.errors import HpsctlError
from hpsctl.runtime.config_file import load_config
from hpsctl.runtime.outputs import plot_output, target
from hpsctl.runtime.signals import interrupt_on_termination, pressed_during_cleanup
from hpsctl.sim.scenarios import DESCRIPTIONS

if TYPE_CHECKING:
    from hpsctl.log.foxglove_server import ServeAddress

coerce.install()  # before any command is parsed: see hpsctl/commands/coerce.py

app = typer.Typer(
    name="hpsctl",
    help="Ground station for an autonomous submarine roll controller.",
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)

err_console = Console(stderr=True, highlight=False, soft_wrap=True)  # a path is never broken in two
# Piped (not a terminal), output must be whole: no table cut to 80 columns, no command line broken in two.
out_console = Console(highlight=False, width=None if sys.stdout.isatty() else 10_000)


class LinkKind(str, Enum):
    sim = "sim"
    serial = "serial"
    udp = "udp"
    ble = "ble"


class ControllerKind(str, Enum):
    cascade = "cascade"
    thesis = "thesis"


Scenario = Enum("Scenario", {name: name for name in DESCRIPTIONS}, type=str)  # type: ignore[misc]

# Options several commands share, declared once (a command's own help, where it differs, stays its own).
LinkOption = Annotated[Optional[LinkKind], typer.Option("--link", help="Board link; default: the simulated board.")]
PortOption = Annotated[Optional[str], typer.Option("--port", help="Serial port (default: find the board by USB id).")]
HostOption = Annotated[Optional[str], typer.Option("--host", help="The board's address, for --link udp.")]
UdpPortOption = Annotated[int, typer.Option("--udp-port", min=1, max=65535, help="The board's UDP port.")]
BleNameOption = Annotated[Optional[str], typer.Option("--name", help="BLE device name to connect to.")]
BleAddressOption = Annotated[Optional[str], typer.Option("--address", help="BLE device address to connect to.")]
HciOption = Annotated[Optional[str], typer.Option(
    "--hci", metavar="SPEC", help="BLE through Bumble as the Bluetooth host instead of the OS's stack: usb:0 (a USB "
                                  "dongle), serial:PORT,BAUD, tcp-client:HOST:PORT (needs the ble-hci extra).")]
SetOption = Annotated[Optional[list[str]], typer.Option("--set", help="Override a config value: KEY=VALUE.")]
ForceOption = Annotated[bool, typer.Option(
    "--force", help="Replace an existing output file (default: write beside it as NAME.1.EXT, NAME.2.EXT...).")]
# A signed 32-bit seed: what the C and numpy simulators of the tests and tools that read a log's seed take.
SEED_MAX = 2**31 - 1
SeedOption = Annotated[int, typer.Option("--seed", min=0, max=SEED_MAX, help="Simulator seed.")]

# The config keys a command has no use for, with why: a --set of one is refused rather than ignored.
HOST_ONLY = {"control.": "the ground station's", "estimator.": "the ground station's", "loop.": "the ground station's",
             "link.udp_command_rate_hz": "the ground station's", "sim.link_latency_ms": "the in-process link's",
             "sim.link_loss": "the in-process link's", "pilot.": "the ground station's",
             "track.": "replay --track's"}
SIMBOARD_UNUSED = HOST_ONLY
CONTROL_ONLY = {"control.": "calibration sends no commands", "loop.": "calibration runs no control loop",
                "pilot.": "calibration takes no pilot inputs"}
SIM_ONLY = {"sim.": "the simulated board's: this calibration talks to a real one"}
REPLAY_UNUSED = {"sim.": "a replay re-runs the recorded motion: nothing is simulated",
                 "link.": "a replay talks to no board",
                 **{f"vehicle.{k}": "the vehicle is not simulated in a replay" for k in (
                     "mass_kg", "metacentric_height_m", "roll_inertia_kg_m2", "roll_damping_n_m_s",
                     "roll_damping_quadratic_n_m_s2", "water_density_kg_m3", "yaw_inertia_kg_m2")},
                 **{f"fins.{k}": "the vehicle is not simulated in a replay" for k in (
                     "chord_m", "span_m", "moment_arm_m", "lift_slope_per_rad", "stall_deg", "servo_rate_dps",
                     "rudder_arm_m")},
                 # the log holds the pilot's inputs as mapped; only what the station does with an override is open
                 **{f"pilot.{f.name}": "the log holds the pilot's inputs as the run mapped them"
                    for f in dataclasses.fields(PilotConfig) if f.name != "override"}}
ANALYZE_UNUSED = {"estimator.": "the linear model has no estimator", "mounting.": "the linear model has no sensor",
                  "link.": "the linear model has no link", "sim.sensor.": "the linear model has no sensor",
                  "loop.stale_after_periods": "the linear model has no link",
                  "pilot.": "the linear model has no pilot"}


def _version(value: bool) -> None:
    if value:
        print(f"hpsctl {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                          help="Print the version and exit.")] = False,
) -> None:
    pass


@app.command()
def run(
    link: LinkOption = None,
    config: Annotated[Optional[Path], typer.Option(help="TOML config (see configs/).")] = None,
    scenario: Annotated[Scenario, typer.Option(help="Simulator scenario.")] = "prop-torque",  # type: ignore[assignment]
    duration: Annotated[Optional[float], typer.Option(
        min=0.01, max=1e7, help="Seconds to run (default: until Ctrl-C).")] = None,
    rate: Annotated[Optional[float], typer.Option(
        min=1, max=2000, help="Control loop rate in Hz (default: config).")] = None,
    log: Annotated[Optional[Path], typer.Option(help="CSV log path (default: logs/hpsctl-DATE-TIME.csv).")] = None,
    no_log: Annotated[bool, typer.Option("--no-log", help="Do not write a log.")] = False,
    mcap: Annotated[Optional[Path], typer.Option(help="Also record the topics to this MCAP file (Foxglove).")] = None,
    foxglove: Annotated[Optional[str], typer.Option(
        metavar="[HOST:]PORT", help="Serve the topics live to Foxglove (host: 127.0.0.1 unless given).")] = None,
    fast: Annotated[bool, typer.Option(help="Simulated clock: run as fast as the CPU allows (sim only).")] = False,
    seed: SeedOption = 0,
    open_loop: Annotated[bool, typer.Option(help="Estimate and log, but keep the fins neutral.")] = False,
    controller: Annotated[Optional[ControllerKind], typer.Option(help="Override control.controller.")] = None,
    set_: SetOption = None,
    no_dashboard: Annotated[bool, typer.Option(help="One status line per second instead of the dashboard.")] = False,
    json_: Annotated[bool, typer.Option("--json", help="Print one JSON summary to stdout at the end.")] = False,
    port: PortOption = None,
    host: HostOption = None,
    udp_port: UdpPortOption = 5005,
    name: BleNameOption = None,
    address: BleAddressOption = None,
    hci: HciOption = None,
    calibration: Annotated[Optional[Path], typer.Option(
        help="Calibration TOML (default: calibration.toml here, if it exists).")] = None,
    no_calibration: Annotated[bool, typer.Option("--no-calibration", help="Apply no calibration.")] = False,
    gamepad: Annotated[Optional[str], typer.Option(
        metavar="[INDEX|NAME]",
        help="Pilot inputs from a gamepad ([pilot] config): the first one, SDL's device INDEX, or a NAME.")] = None,
    gps: Annotated[Optional[str], typer.Option(help="A serial GPS (NMEA) to log, for surface tests.")] = None,
    gps_baud: Annotated[int, typer.Option(min=1200, max=921600, help="The GPS's baud rate.")] = 9600,
    excite: Annotated[Optional[str], typer.Option(
        help="Add a fin excitation for hpsctl identify: doublet, chirp or prbs, e.g. chirp:0.2-5Hz:8deg:60s "
             "(alone with --open-loop).")] = None,
    mavlink: Annotated[Optional[str], typer.Option(
        metavar="URL", help="Also stream the run as a MAVLink 2 submarine to QGroundControl or MAVProxy: a pymavlink "
                            "connection string, e.g. udpout:127.0.0.1:14550 (needs the mavlink extra).")] = None,
    mavlink_tune: Annotated[bool, typer.Option(
        "--mavlink-tune", help="Let the MAVLink ground station set the controller's gains (PARAM_SET, within each "
                               "gain's range; applied at the next tick and logged).")] = False,
) -> None:
    """Run the closed loop: estimate roll, control the fins, log everything."""
    with JsonReport(json_) as report:  # refused runs too: the error, its exit code and the counters so far
        from hpsctl.commands.calibrate import calibration_for_run
        from hpsctl.commands.run import RunOptions, execute
        from hpsctl.core.excitation import parse_excitation
        from hpsctl.runtime.connect import LinkChoice, link_kind

        excitation = None if excite is None else parse_excitation(excite)
        overrides = list(set_ or [])
        if rate is not None:
            overrides.append(f"loop.rate_hz={rate}")
        if controller is not None:
            overrides.append(f"control.controller='{controller.value}'")
        cfg = load_config(config, overrides)
        if gamepad is not None:
            from hpsctl.runtime.gamepad import load_sdl

            load_sdl()  # before anything moves: without the library, one line saying what to install
        kind = link.value if link else "sim"
        if kind != "sim":
            refuse_unused(overrides, {"sim.": "the simulated board's: this run talks to a real one"}, "run")
        choice = LinkChoice(kind=link_kind(kind), port=port, host=host, udp_port=udp_port, ble_name=name,
                            ble_address=address, ble_hci=hci, scenario=scenario.value, seed=seed, fast=fast)
        choice.check()
        if fast and gps is not None:
            raise HpsctlError("--gps reads a real GPS in real time, and --fast runs on the simulated clock: "
                              "drop --fast")
        if fast and duration is None:
            raise HpsctlError("--fast needs --duration: the simulated clock would otherwise never stop")
        cal = calibration_for_run(calibration, no_calibration, err_console)
        if no_log and log is not None:
            raise HpsctlError("give --log PATH or --no-log, not both")
        log_target = None if no_log else (target(log, "--log") if log is not None else
                                          target(Path("logs"), "--log", directory=True))
        if log_target is not None and log_target.note:
            err_console.print(log_target.note)
        log_path = None if log_target is None else log_target.path
        mcap_path = None if mcap is None else _mcap_target(mcap, log_path)
        serve = None if foxglove is None else _foxglove_address(foxglove)
        if mavlink_tune and mavlink is None:
            raise HpsctlError("--mavlink-tune lets a MAVLink ground station set gains: give --mavlink URL too")
        if mavlink is not None:
            from hpsctl.log.mavlink import require_mavlink

            require_mavlink()  # before anything moves: without pymavlink, one line saying what to install
        opts = RunOptions(config=cfg, config_source=str(config) if config else "defaults", link=choice,
                          duration_s=duration, log_path=log_path, open_loop=open_loop, dashboard=not no_dashboard,
                          json=json_, calibration=cal, announce_default_link=link is None, mcap_path=mcap_path,
                          gamepad=gamepad, gps_port=gps, gps_baud=gps_baud, foxglove=serve,
                          excitation=excitation, mavlink=mavlink, mavlink_tune=mavlink_tune)
        execute(opts, err_console, out_console, report=report.data)
    if report.data.get("exit_code"):
        raise typer.Exit(report.data["exit_code"])  # the log is incomplete: the summary says how


def _mcap_target(mcap: Path, log_path: Path | None) -> Path:
    from hpsctl.log.mcap_writer import require_mcap

    if log_path is None:
        raise HpsctlError("--mcap records beside the CSV log, which stays the source of truth: drop --no-log")
    require_mcap()
    if mcap.is_dir() or str(mcap).endswith(os.sep):  # a folder: the log's name, as an MCAP
        mcap = mcap / log_path.with_suffix(".mcap").name
    if mcap.resolve() == log_path.resolve():
        raise HpsctlError(f"--mcap {mcap} is the CSV log's path: give the MCAP its own, "
                          f"e.g. {mcap.with_suffix('.mcap')}")
    t = target(mcap, "--mcap")
    if t.note:
        err_console.print(t.note)
    return t.path


def _foxglove_address(text: str) -> "ServeAddress":
    from hpsctl.log.foxglove_server import parse_address, require_foxglove

    address = parse_address(text)
    require_foxglove()
    return address


@app.command()
def calibrate(
    link: LinkOption = None,
    port: PortOption = None,
    host: HostOption = None,
    udp_port: UdpPortOption = 5005,
    name: BleNameOption = None,
    address: BleAddressOption = None,
    hci: HciOption = None,
    config: Annotated[Optional[Path], typer.Option(help="TOML config (mounting, and the simulator).")] = None,
    set_: SetOption = None,
    out: Annotated[Path, typer.Option(help="Where to write the calibration.")] = Path("calibration.toml"),
    from_log: Annotated[Optional[Path], typer.Option(
        help="Take the gyro bias from a still stretch of this log.")] = None,
    yes: Annotated[bool, typer.Option("--yes", help="Do not wait for Enter (the simulator poses itself).")] = False,
    still_s: Annotated[float, typer.Option(min=1.0, max=120.0, help="Seconds to hold still for the gyro.")] = 5.0,
    seed: SeedOption = 0,
    force: Annotated[bool, typer.Option(
        "--force", help="Replace an existing --out (default: keep it as NAME.bak, NAME.1.bak...).")] = False,
) -> None:
    """Calibrate the IMU: gyro bias, six-pose accelerometer fit, level reference."""
    from hpsctl.commands.calibrate import from_log as calibrate_from_log
    from hpsctl.commands.calibrate import wizard
    from hpsctl.runtime.connect import LinkChoice, link_kind

    if from_log is not None:
        calibrate_from_log(from_log, out=out, still_s=still_s, console=out_console, force=force)
        return
    cfg = load_config(config, list(set_ or []))
    kind = link.value if link else "sim"
    refuse_unused(list(set_ or []), {**CONTROL_ONLY, **({} if kind == "sim" else SIM_ONLY)}, "calibrate")
    if link is None:
        err_console.print("no --link given: calibrating the simulated board (--link sim)")
    choice = LinkChoice(kind=link_kind(kind), port=port, host=host, udp_port=udp_port, ble_name=name,
                        ble_address=address, ble_hci=hci, scenario="calm", seed=seed, fast=kind == "sim" and yes)
    choice.check()
    wizard(choice, cfg, out=out, still_s=still_s, yes=yes, console=out_console, force=force)


@app.command()
def replay(
    log: Annotated[Path, typer.Argument(help="An hpsctl CSV log, or an Arduino serial-monitor capture.")],
    config: Annotated[Optional[Path], typer.Option(help="Replay with this config instead of the recorded one.")] = None,
    set_: Annotated[Optional[list[str]], typer.Option("--set", help="What-if: override KEY=VALUE.")] = None,
    calibration: Annotated[Optional[Path], typer.Option(help="Use this calibration, not the recorded one.")] = None,
    out: Annotated[Optional[Path], typer.Option(help="Write the replayed rows to this CSV.")] = None,
    plot: Annotated[Optional[Path], typer.Option(help="Draw roll, rate, fins and link events to this PNG.")] = None,
    track: Annotated[Optional[Path], typer.Option(
        help="Draw the dead-reckoned track (and the true one, or GPS) to this PNG.")] = None,
    json_: Annotated[bool, typer.Option("--json", help="Print one JSON summary to stdout.")] = False,
    no_gyro_rescale: Annotated[bool, typer.Option(
        "--no-gyro-rescale", help="Serial-monitor captures: take gyro rates as captured.")] = False,
    force: ForceOption = False,
) -> None:
    """Re-run estimation and control from a log; what-if with other settings; plot."""
    from hpsctl.commands.replay import execute as replay_log

    with JsonReport(json_) as report:
        refuse_unused(list(set_ or []), REPLAY_UNUSED, "replay")
        report.data.update(replay_log(log, config_path=config, overrides=list(set_ or []),
                                      calibration_path=calibration, out=out, plot=plot,
                                      rescale_gyro=not no_gyro_rescale, err=err_console,
                                      show=None if json_ else out_console, track=track, force=force))


@app.command()
def export(
    log: Annotated[Path, typer.Argument(help="An hpsctl CSV log, or an Arduino serial-monitor capture.")],
    mcap: Annotated[Optional[Path], typer.Option(help="Write the topics to this MCAP file (Foxglove).")] = None,
    parquet: Annotated[Optional[Path], typer.Option(help="Write the rows to this Parquet file.")] = None,
    plotjuggler: Annotated[Optional[Path], typer.Option(help="Write a CSV PlotJuggler opens as it is.")] = None,
    tlog: Annotated[Optional[Path], typer.Option(
        help="Write the MAVLink messages of run --mavlink to this .tlog (MAVProxy, QGroundControl).")] = None,
    no_gyro_rescale: Annotated[bool, typer.Option(
        "--no-gyro-rescale", help="Serial-monitor captures: take gyro rates as captured.")] = False,
    force: ForceOption = False,
) -> None:
    """Convert a log for Foxglove (MCAP), pandas (Parquet), PlotJuggler or MAVLink tools (.tlog)."""
    from hpsctl.commands.export import execute as export_log

    export_log(log, mcap=mcap, parquet=parquet, plotjuggler=plotjuggler, rescale_gyro=not no_gyro_rescale,
               err=err_console, tlog=tlog, force=force)


@app.command("analyze")
def analyze_command(
    config: Annotated[Optional[Path], typer.Option(help="TOML config (vehicle and controller).")] = None,
    set_: SetOption = None,
    speed: Annotated[Optional[float], typer.Option(min=0.05, max=10.0, help="Water speed in m/s.")] = None,
    plot: Annotated[Optional[Path], typer.Option(help="Bode plots and step responses to this PNG.")] = None,
    json_: Annotated[bool, typer.Option("--json", help="Print one JSON object to stdout.")] = False,
    suggest: Annotated[bool, typer.Option("--suggest", help="Propose cascade gains for the model.")] = False,
    bandwidth_hz: Annotated[Optional[float], typer.Option(
        min=0.05, max=20.0, help="With --suggest: the rate loop's bandwidth (SIMC tau_c = 1/(2 pi f)).")] = None,
    force: ForceOption = False,
) -> None:
    """Margins, crossovers, bandwidth and step responses of the roll loops (python-control)."""
    from hpsctl.commands.analyze import run_analyze

    if bandwidth_hz is not None and not suggest:
        raise HpsctlError("--bandwidth-hz goes with --suggest")
    refuse_unused(list(set_ or []), ANALYZE_UNUSED, "analyze")
    if plot is not None:
        plot = _plot_target(plot, force)
    cfg = load_config(config, list(set_ or []))
    result = run_analyze(cfg, speed, plot, suggest, bandwidth_hz, None if json_ else out_console)
    if json_:
        _print_json(result)


class IdentifyTest(str, Enum):
    decay = "decay"
    incline = "incline"
    fin = "fin"
    coast = "coast"


@app.command("identify")
def identify_command(
    logs: Annotated[list[Path], typer.Argument(help="hpsctl run logs of one pool test (several decays: one each).")],
    test: Annotated[Optional[IdentifyTest], typer.Option(help="Which test the logs are (default: guessed).")] = None,
    config: Annotated[Optional[Path], typer.Option(
        help="The vehicle as known so far (mass, GM, inertia, fins); default: the log's recorded config.")] = None,
    out: Annotated[Optional[Path], typer.Option(help="Write the identified model as a config to this TOML.")] = None,
    plot: Annotated[Optional[Path], typer.Option(help="Draw the model against the data to this PNG.")] = None,
    json_: Annotated[bool, typer.Option("--json", help="Print one JSON object to stdout.")] = False,
    weight_kg: Annotated[Optional[float], typer.Option(
        min=0.001, max=500.0, help="--test incline: the weight moved across (kg).")] = None,
    shift_m: Annotated[Optional[float], typer.Option(
        min=-5.0, max=5.0, help="--test incline: how far it moved (m, positive to starboard).")] = None,
    find_gm: Annotated[bool, typer.Option(
        "--find-gm", help="--test decay: GM from the config's inertia (default: the inertia from its GM).")] = False,
    force: ForceOption = False,
) -> None:
    """The roll model from pool tests (roll decay, inclining, fin excitation), for analyze --suggest; the hull's
    drag from a glide (coast)."""
    from hpsctl.commands.identify import execute as identify_logs

    if (weight_kg is not None or shift_m is not None) and test is not IdentifyTest.incline:
        raise HpsctlError("--weight-kg and --shift-m go with --test incline")
    if find_gm and test is not IdentifyTest.decay:
        raise HpsctlError("--find-gm goes with --test decay")
    summary = identify_logs(logs, test=None if test is None else test.value, config_path=config, out=out, plot=plot,
                            weight_kg=weight_kg, shift_m=shift_m, find_gm=find_gm, err=err_console,
                            show=None if json_ else out_console, force=force)
    if json_:
        _print_json(summary)


def _plot_target(plot: Path, force: bool) -> Path:
    t = plot_output(plot, force=force)
    if t.note:
        err_console.print(t.note)
    return t.path


def _finite(x: object) -> object:
    """NaN and infinities (an unstable loop's margins, a run with no samples) become null: valid JSON."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    return x


def _print_json(obj: object) -> None:
    print(json.dumps(_finite(obj), sort_keys=True, allow_nan=False))


def _error_text(e: BaseException) -> str:
    if isinstance(e, (KeyboardInterrupt, *_ABORTS)):
        return "interrupted"
    if isinstance(e, _USAGE_ERRORS):
        message = e.format_message() if hasattr(e, "format_message") else str(e)
        return message.replace(": Value error, ", ": ")  # pydantic's prefix for a choice's ValueError
    return str(e) or type(e).__name__


def _exit_code(e: BaseException) -> int:
    """The exit code main() gives for `e`: 1 an error, 2 a usage error, 130 an interruption."""
    if isinstance(e, (KeyboardInterrupt, *_ABORTS)):
        return 130
    if isinstance(e, _USAGE_ERRORS):
        return int(getattr(e, "exit_code", 2))
    return 1


class JsonReport:
    """--json: one object on stdout however the command ends: its summary, or the error that ended it with its
    exit code and the counters so far (`data`, which the command fills as it goes)."""

    printed = False  # one was printed: main() adds none for an error the command already reported

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.data: dict[str, Any] = {}

    def __enter__(self) -> "JsonReport":
        return self

    def __exit__(self, kind: object, e: BaseException | None, tb: object) -> None:
        if not self.enabled:
            return
        if e is None:
            code = 130 if pressed_during_cleanup() else int(self.data.get("exit_code", 0))
            _print_json({**self.data, "error": None, "exit_code": code})
        else:
            _print_json({**self.data, "error": _error_text(e), "exit_code": _exit_code(e)})
        JsonReport.printed = True


def _numbers(option: str, text: str, example: str, lo: float, hi: float, each: str) -> list[float]:
    """A comma-separated list of numbers, each from lo to hi, or one clear error."""
    try:
        values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        values = []
    if not values:
        raise HpsctlError(f"{option} {text!r}: expected numbers separated by commas, e.g. {example}")
    if not all(lo <= v <= hi for v in values):
        raise HpsctlError(f"{option} {text!r}: each {each}")
    return values


bench_app = typer.Typer(help="Benchmarks on the simulated vehicle.", no_args_is_help=True)
app.add_typer(bench_app, name="bench")


@bench_app.command("control")
def bench_control(
    config: Annotated[Optional[Path], typer.Option(help="TOML config (vehicle and the cascade).")] = None,
    set_: SetOption = None,
    scenario: Annotated[Optional[list[str]], typer.Option(help="Bench scenario (repeatable; default: all).")] = None,
    seeds: Annotated[int, typer.Option(min=1, max=50, help="Seeds per scenario, averaged.")] = 3,
    suggested: Annotated[bool, typer.Option("--suggested", help="Also run analyze --suggest's gains.")] = False,
    speeds: Annotated[str, typer.Option(help="Comma-separated water speeds (m/s) to bench at.")] = "0.3,0.5,1,2",
    scheduling: Annotated[bool, typer.Option(
        "--scheduling", help="Also run the cascade with fixed and with speed-scheduled gains at each speed.")] = False,
    tradeoff: Annotated[Optional[str], typer.Option(
        help="Comma-separated lean allowances (deg) for the roll-against-fin sweep under the list's steady "
             "heel, e.g. 0,0.5,1,1.5.")] = None,
    duration: Annotated[Optional[float], typer.Option(
        min=5.0, max=600.0, help="Seconds each run lasts (default: each scenario's own, 20-60 s).")] = None,
    plot: Annotated[Optional[Path], typer.Option(help="Draw the --tradeoff sweep to this PNG.")] = None,
    json_: Annotated[bool, typer.Option("--json", help="Print one JSON object to stdout.")] = False,
    force: ForceOption = False,
) -> None:
    """The uncontrolled vehicle, the thesis's PID and PX4's PD as published, and the cascade, side by side."""
    from hpsctl.commands.analyze import run_bench_control

    refuse_unused(list(set_ or []), {"link.": "the link's: bench runs the simulated board in-process",
                                     "pilot.": "bench runs without a gamepad"}, "bench")
    cfg = load_config(config, list(set_ or []))
    speed_list = tuple(_numbers("--speeds", speeds, "0.3,0.5,1,2", 0.05, 10.0, "speed must be 0.05 to 10 m/s"))
    most = cfg.control.deadband_deg - cfg.control.deadband_release_deg
    allowances = _numbers("--tradeoff", tradeoff, "0,0.5,1,1.5", 0.0, most,
                          f"lean allowance must be 0 to {most:g} deg "
                          "(control.deadband_deg less control.deadband_release_deg)") if tradeoff else None
    if plot is not None and not allowances:
        raise HpsctlError("--plot draws the lean trade-off: give --tradeoff too, e.g. --tradeoff 0,0.5,1,1.5")
    if plot is not None:
        plot = _plot_target(plot, force)
    result = run_bench_control(cfg, scenario, seeds=seeds, with_suggested=suggested, speeds=speed_list,
                               scheduling=scheduling, err=err_console, show=None if json_ else out_console,
                               tradeoff=allowances, plot=plot, duration_s=duration)
    if json_:
        _print_json(result)


@app.command()
def simboard(
    serial_pty: Annotated[bool, typer.Option("--serial-pty", help="Serve on a new pseudo-terminal.")] = False,
    udp: Annotated[Optional[str], typer.Option(help="Serve on UDP HOST:PORT (port 0: any free one).")] = None,
    config: Annotated[Optional[Path], typer.Option(help="TOML config (vehicle, sensor, link key).")] = None,
    scenario: Annotated[Scenario, typer.Option(help="Simulator scenario.")] = "prop-torque",  # type: ignore[assignment]
    seed: SeedOption = 0,
    serial_number: Annotated[str, typer.Option(help="USB serial number the board reports.")] = "SIM0001",
    set_: SetOption = None,
    control: Annotated[bool, typer.Option(
        "--control", help="Read control lines on stdin: reboot, reboot-same, forge-hello NONCE WHOAMI.")] = False,
    device_link: Annotated[Optional[str], typer.Option(
        help="With --serial-pty: also name the pty PATH (a symlink), and register it under that name.")] = None,
) -> None:
    """A simulated board in its own process, speaking protocol v2 as the firmware does.

    With --serial-pty the first line of stdout is the pseudo-terminal's path;
    with --udp it is 'udp HOST:PORT'. Runs until Ctrl-C or SIGTERM.
    """
    from hpsctl.commands.simboard import serve_pty, serve_udp

    if serial_pty == (udp is not None):
        raise HpsctlError("choose one of --serial-pty or --udp HOST:PORT")
    if device_link is not None and not serial_pty:
        raise HpsctlError("--device-link goes with --serial-pty")
    refuse_unused(list(set_ or []), SIMBOARD_UNUSED, "simboard")
    cfg = load_config(config, list(set_ or []))
    if serial_pty:
        serve_pty(cfg, scenario.value, seed, serial_number, controlled=control, device_link=device_link)
    else:
        assert udp is not None
        serve_udp(cfg, scenario.value, seed, udp, controlled=control)


@app.command("ports")
def ports_command() -> None:
    """List serial ports with their USB ids, marking likely boards."""
    from rich.table import Table

    from hpsctl.links import ports

    found = ports.scan()
    if not found:
        print("no serial ports found")
        return
    table = Table(title="serial ports")
    for col in ("port", "VID:PID", "serial number", "description", "board?"):
        table.add_column(col)
    for p in found:
        table.add_row(p.device, p.ids, p.serial_number or "-", p.description, p.note)
    out_console.print(table)


@app.command()
def scan(
    timeout: Annotated[float, typer.Option(min=0.5, max=120, help="Seconds to scan.")] = 5.0,
    hci: HciOption = None,
) -> None:
    """List BLE devices that advertise the hps_link service."""
    import asyncio

    from hpsctl.links import ble

    backends = ble.BleBackends()
    if hci is not None:
        from hpsctl.runtime.connect import ble_backends

        backends = ble_backends(hci)

    async def discover() -> list[ble.Found]:
        try:
            return await ble.discover(timeout, backends)
        finally:
            if backends.close is not None:
                await backends.close()

    found = asyncio.run(discover())
    for line in ble.scan_lines(found, timeout):
        print(line)


# typer < 0.25 raises click's own exceptions, and has imported click by now; newer ones vendor click, and
# importing an installed click that nothing uses would cost every command ~7 ms of start-up.
_click: Any = sys.modules.get("click")
if _click is not None:  # pragma: no cover - depends on the installed typer
    _USAGE_ERRORS: tuple[type[Exception], ...] = (typer.TyperException, _click.ClickException)
    _ABORTS: tuple[type[BaseException], ...] = (typer.Abort, _click.exceptions.Abort)
else:
    _USAGE_ERRORS = (typer.TyperException,)
    _ABORTS = (typer.Abort,)


_UsageError: type[Exception] = typer.BadParameter.__mro__[1]  # click's UsageError, vendored or not


def _leaf_command(command: Any, args: list[str]) -> tuple[Any, list[str]]:
    """The (sub)command `args` name, and the arguments it is given."""
    while hasattr(command, "commands"):
        names = [i for i, a in enumerate(args) if not a.startswith("-")]
        if not names or args[names[0]] not in command.commands:
            return None, []
        command, args = command.commands[args[names[0]]], args[names[0] + 1:]
    return command, args


def check_options(command: Any, args: list[str]) -> None:
    """What click lets through: a single-value option given twice (click keeps the last), and a number option
    given NaN or an infinity (typer's range check then says "less than or equal to ...")."""
    leaf, rest = _leaf_command(command, args)
    if leaf is None:
        return
    options = {name: p for p in leaf.params if getattr(p, "opts", None) and p.param_type_name == "option"
               for name in (*p.opts, *p.secondary_opts)}
    seen: dict[str, str] = {}
    i = 0
    while i < len(rest) and rest[i] != "--":
        name, eq, value = rest[i].partition("=")
        p = options.get(name)
        i += 1
        if p is None or p.is_flag or p.count:
            continue
        if not eq and i < len(rest):
            value, i = rest[i], i + 1
        if p.multiple or p.nargs != 1:
            continue
        if p.name in seen:
            raise _UsageError(f"{name} given twice ({seen[p.name]}, then {value}): give it once")
        seen[p.name] = value
        if getattr(p, "type_descriptor", None) is not None and p.type_descriptor.validation_annotation is float:
            try:
                finite = math.isfinite(float(value))
            except ValueError:
                continue  # not a number: typer says so
            if not finite:
                raise _UsageError(f"{name} {value}: give a finite number")


OPTIONAL_VALUE = ("--gamepad",)  # options whose value may be left out ("": the first gamepad)


def _optional_values(args: list[str]) -> list[str]:
    """`--gamepad` alone (last, or before another option) as `--gamepad ""`: typer has no option whose value
    may be left out."""
    out: list[str] = []
    for i, arg in enumerate(args):
        out.append(arg)
        if arg in OPTIONAL_VALUE and (i + 1 == len(args) or args[i + 1].startswith("-")):
            out.append("")
    return out


def main(argv: list[str] | None = None) -> None:
    """Entry point: every failure the user can fix is one line and a non-zero exit."""
    args = _optional_values(sys.argv[1:] if argv is None else argv)
    try:
        with interrupt_on_termination():  # `kill` and a closed terminal end a command as Ctrl-C does
            command = typer.main.get_command(app)
            check_options(command, args)
            code = command.main(args=args, prog_name="hpsctl", standalone_mode=False)
    except HpsctlError as e:
        print(f"hpsctl: error: {e}", file=sys.stderr)
        sys.exit(1)
    except _USAGE_ERRORS as e:
        if "--json" in args[:args.index("--") if "--" in args else None] and not JsonReport.printed:
            _print_json({"error": _error_text(e), "exit_code": _exit_code(e)})  # refused while parsing its options
        ctx = getattr(e, "ctx", None)
        if type(e).__name__ == "NoArgsIsHelpError" and ctx is not None:
            print(ctx.get_help(), file=sys.stderr)
            sys.exit(2)
        hint = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
        print(f"hpsctl: error: {_error_text(e)}{hint}", file=sys.stderr)
        sys.exit(getattr(e, "exit_code", 2))
    except _ABORTS:
        print("hpsctl: aborted", file=sys.stderr)
        sys.exit(130)
    except KeyboardInterrupt:
        print("hpsctl: interrupted", file=sys.stderr)
        sys.exit(130)
    if pressed_during_cleanup():  # Ctrl-C again while the run was closing: it finished, but say it was cut
        sys.exit(130)
    sys.exit(code if isinstance(code, int) else 0)
