"""The `hpsctl` command line, on click.

Each option names its value in words (SECONDS, TOML, KEY=VALUE; a choice lists its choices, [a|b]), says
"Repeatable." if it is, its default, and the extra it needs (`needs`); an argument has its help under
"Arguments:" (`_Argument`, `_Command`): click before 8.5 has no help for an argument, and 8.5 heads them
"Positional arguments".
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
from collections.abc import Callable, Collection, Mapping
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import click
from rich.console import Console

from hpsctl import __version__
from hpsctl.core.controller_names import CONTROLLER_NAMES
from hpsctl.core.errors import HpsctlError, install_command
from hpsctl.links.registry import LINK_NAMES
from hpsctl.platform.outputs import plot_output, target
from hpsctl.runtime.signals import interrupt_on_termination, pressed_during_cleanup
from hpsctl.sim.scenario_names import BENCH_SCENARIO_NAMES, DESCRIPTIONS

if TYPE_CHECKING:
    import contextlib
    from concurrent.futures import Executor

    from hpsctl.log.foxglove_server import ServeAddress

__all__ = [
    "JsonReport",
    "analyze_command",
    "app",
    "bench_app",
    "bench_control",
    "calibrate",
    "check_options",
    "export",
    "identify_command",
    "load_config",
    "main",
    "needs",
    "ports_command",
    "refuse_unused",
    "replay",
    "run",
    "scan",
    "simboard",
]

err_console = Console(stderr=True, highlight=False, soft_wrap=True)  # a path is never broken in two
# Piped (not a terminal), output must be whole: no table cut to 80 columns, no command line broken in two.
out_console = Console(highlight=False, width=None if sys.stdout.isatty() else 10_000)

SCENARIOS = tuple(DESCRIPTIONS)
IDENTIFY_TESTS = ("decay", "incline", "fin", "coast")
BENCH_SCENARIOS = BENCH_SCENARIO_NAMES
# Defaults that are the config's, said in the help without loading the config (tests/commands/test_cli_options.py
# checks them against it): the config is no part of a start.
RATE_DEFAULT = "100 (the config's loop.rate_hz)"
SPEED_DEFAULT = "0.5 (the config's vehicle.speed_m_s)"
CONTROLLER_DEFAULT = "cascade (the config's control.controller)"
OPTIONAL_VALUE = ("--gamepad",)  # options whose value may be left out (click's flag_value): check_options
# A signed 32-bit seed: what the C and numpy simulators of the tests and tools that read a log's seed take.
SEED_MAX = 2**31 - 1


class _Number(click.FloatRange):
    """A float within its range; NaN, which compares false with both ends, is refused too."""

    name = "number"  # click says "'abc' is not a valid number."

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        number = super().convert(value, param, ctx)
        if not math.isfinite(number):
            self.fail(f"{value} is not a finite number", param, ctx)
        return number


class _Integer(click.IntRange):
    name = "integer"  # click says "'1.5' is not a valid integer."


class _Option(click.Option):
    """A default said in words (show_default="until Ctrl-C") as it is, without click's parentheses."""

    def get_help_extra(self, ctx: click.Context) -> Any:
        extra = super().get_help_extra(ctx)
        if isinstance(self.show_default, str):
            extra["default"] = self.show_default
        return extra


class _Argument(click.Argument):
    """An argument with a help line, shown under "Arguments:" (`_Command.format_options`)."""

    def __init__(self, decls: list[str], *, help: str, **attrs: Any) -> None:
        super().__init__(decls, **attrs)
        self.help = help

    def get_help_record(self, ctx: click.Context) -> tuple[str, str]:
        name = self.make_metavar(ctx)
        text = self.help or ""
        return name, f"{text}  [required]" if self.required else text

    def get_error_hint(self, ctx: click.Context | None) -> str:
        return f"'{self.name}'"  # "Missing argument 'log'.", not its usage metavar


class _Command(click.Command):
    def format_help(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        # click < 8.5's own order; 8.5 would add a "Positional arguments" section of its own
        self.format_usage(ctx, formatter)
        self.format_help_text(ctx, formatter)
        self.format_options(ctx, formatter)
        self.format_epilog(ctx, formatter)

    def format_options(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        sections: dict[str, list[tuple[str, str]]] = {"Arguments": [], "Options": []}
        for param in self.get_params(ctx):
            record = param.get_help_record(ctx)
            if record is not None:
                sections["Arguments" if isinstance(param, click.Argument) else "Options"].append(record)
        for title, records in sections.items():
            if records:
                with formatter.section(title):
                    formatter.write_dl(records)

    renamed: Mapping[str, _Renamed] = MappingProxyType({})  # old spelling -> the new, for this command (`_rename`)

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        args = _modern_args(self.renamed, args)
        check_options(self, args, ctx)
        return super().parse_args(ctx, args)


@dataclasses.dataclass(frozen=True)
class _Renamed:
    """An option's old spelling, still accepted: `new` is what it is now (said in the deprecation line), and
    `split`, for an old option whose value is now two options', gives their arguments from its value."""
    new: str
    split: Callable[[str], list[str]] | None = None


def _modern_args(renamed: Mapping[str, _Renamed], args: list[str]) -> list[str]:
    """`args` with each old spelling in `renamed` written the new way, one line on stderr for each."""
    out: list[str] = []
    i = 0
    while i < len(args) and args[i] != "--":
        name, eq, value = args[i].partition("=")
        old = renamed.get(name)
        i += 1
        if old is None:
            out.append(args[i - 1])
            continue
        if old.split is None:
            out.append(old.new + (eq + value if eq else ""))
        else:
            if not eq and i < len(args):
                value, i = args[i], i + 1
            out += old.split(value)  # a value it cannot split is its one line, without this one
        sys.stderr.write(f"hpsctl: deprecated: {name} is now {old.new} (the old spelling still works, for now)\n")
    return out + args[i:]


def _rename(command: click.Command, renamed: Mapping[str, _Renamed]) -> None:
    assert isinstance(command, _Command)
    command.renamed = renamed


class _Group(click.Group):
    command_class = _Command
    group_class = type  # click's word for "a subgroup is of this group's class"

    def list_commands(self, ctx: click.Context) -> list[str]:
        return list(self.commands)  # in the order they are declared, not alphabetical


Decorator = Callable[[Callable[..., Any]], Callable[..., Any]]
PATH = click.Path(path_type=Path)


def _path(*decls: str, help: str, metavar: str = "FILE", default: Path | None = None,
          show_default: bool | str = True) -> Decorator:
    return click.option(*decls, cls=_Option, type=PATH, metavar=metavar, default=default, help=help,
                        show_default=show_default)


def _text(*decls: str, help: str, metavar: str, default: str | None = None,
          show_default: bool | str = True) -> Decorator:
    return click.option(*decls, cls=_Option, metavar=metavar, default=default, help=help, show_default=show_default)


def _texts(*decls: str, help: str, metavar: str) -> Decorator:
    """A repeatable option: a tuple of every value given, in order."""
    return click.option(*decls, cls=_Option, multiple=True, metavar=metavar, help=f"{help} {REPEATABLE}")


class _Choice(click.Choice[str]):
    """A choice among names read when the option is parsed: a registry's (core.controller_names) sees a
    controller registered after the command line was built."""

    def __init__(self, names: Collection[str]) -> None:
        self._names = names
        super().__init__(tuple(names))

    @property
    def choices(self) -> tuple[str, ...]:
        return tuple(self._names)

    @choices.setter
    def choices(self, value: Collection[str]) -> None:
        """click's own __init__ sets them: they are `names`'s."""


def _choice(decl: str, choices: Collection[str], *, help: str, default: str | None = None,
            show_default: bool | str = True, multiple: bool = False) -> Decorator:
    """click's own metavar for a choice, [a|b|c]: the choices listed where the option is."""
    return click.option(decl, cls=_Option, type=_Choice(choices), default=() if multiple else default,
                        help=f"{help} {REPEATABLE}" if multiple else help, show_default=show_default,
                        multiple=multiple)


def _float(decl: str, lo: float, hi: float, *, help: str, metavar: str, default: float | None = None,
           show_default: bool | str = True) -> Decorator:
    return click.option(decl, cls=_Option, type=_Number(lo, hi), metavar=metavar, default=default, help=help,
                        show_default=show_default)


def _int(decl: str, lo: int, hi: int, *, help: str, metavar: str, default: int) -> Decorator:
    return click.option(decl, cls=_Option, type=_Integer(lo, hi), metavar=metavar, default=default, help=help)


def _flag(*decls: str, help: str, default: bool = False) -> Decorator:
    """`--x` alone, or `--x/--no-x`."""
    return click.option(*decls, cls=_Option, is_flag=True, default=default, help=help)


REPEATABLE = "Repeatable."


def needs(extra: str) -> str:
    """What an option's help says of the extra it needs: the same words as the error without it."""
    return f"[needs the {extra} extra: {install_command(extra)}]"


# Options several commands share, declared once (a command's own help, where it differs, stays its own).
link_option = _choice("--link", LINK_NAMES, help="Board link.", show_default="sim, the simulated board")
port_option = _text("--port", metavar="DEVICE", help="Serial port.", show_default="the board found by its USB id")
host_option = _text("--host", metavar="ADDRESS", help="The board's address, for --link udp.")
udp_port_option = _int("--udp-port", 1, 65535, metavar="PORT", default=5005, help="The board's UDP port.")
ble_name_option = _text("--name", metavar="NAME", help="BLE device name to connect to.")
ble_address_option = _text("--address", metavar="ADDRESS", help="BLE device address to connect to.")
hci_option = _text("--hci", metavar="SPEC", help=(
    "BLE through Bumble as the Bluetooth host instead of the OS's stack: usb:0 (a USB dongle), serial:PORT,BAUD, "
    f"tcp-client:HOST:PORT {needs('ble-hci')}."))
set_option = _texts("--set", "set_", metavar="KEY=VALUE", help="Override a config value.")
force_option = _flag("--force", help="Replace an existing output file (default: write beside it as NAME.1.EXT, "
                                    "NAME.2.EXT...).")
seed_option = _int("--seed", 0, SEED_MAX, metavar="N", default=0, help="Simulator seed.")


def _together(*decorators: Decorator) -> Decorator:
    """Options declared as one, in this order."""
    def apply(f: Callable[..., Any]) -> Callable[..., Any]:
        for decorator in reversed(decorators):
            f = decorator(f)
        return f
    return apply


board_options = _together(port_option, host_option, udp_port_option, ble_name_option, ble_address_option,
                          hci_option)  # where the board is, for each --link
# where a study's independent simulations run (hpsctl.runtime.study)
study_options = _together(
    click.option("--workers", cls=_Option, type=_Integer(1, 1024), metavar="N", default=None,
                 help="Processes for the simulations (1: one after another in this one).",
                 show_default="all cores"),
    _text("--dask", metavar="tcp://HOST:PORT", help="Run the simulations on this Dask scheduler's workers "
                                                  f"instead {needs('dask')}."))


def _study_executor(workers: int | None, dask: str | None) -> contextlib.AbstractContextManager[Executor]:
    if workers is not None and dask is not None:
        raise HpsctlError("--workers is this machine's processes and --dask a cluster's: give one of them")
    from hpsctl.runtime.study import study_executor

    return study_executor(workers=workers, dask=dask)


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
                     "chord_m", "span_m", "root_radius_m", "lift_slope_per_rad", "stall_deg", "servo_rate_dps",
                     "rudder_arm_m")}}


def _replay_unused() -> dict[str, str]:
    """REPLAY_UNUSED and the pilot's mapping: the log holds the pilot's inputs as mapped; only what the station
    does with an override is open (built when replay runs: the config's import is no part of a start)."""
    from hpsctl.core.config import PilotConfig

    return {**REPLAY_UNUSED, **{f"pilot.{f.name}": "the log holds the pilot's inputs as the run mapped them"
                                for f in dataclasses.fields(PilotConfig) if f.name != "override"}}
ANALYZE_UNUSED = {"estimator.": "the linear model has no estimator", "mounting.": "the linear model has no sensor",
                  "link.": "the linear model has no link", "sim.sensor.": "the linear model has no sensor",
                  "loop.stale_after_periods": "the linear model has no link",
                  "pilot.": "the linear model has no pilot"}



def _version(ctx: click.Context, param: click.Parameter, value: bool) -> None:
    if value:
        print(f"hpsctl {__version__}")
        ctx.exit()


@click.group(cls=_Group, context_settings={"show_default": True, "help_option_names": ["-h", "--help"]})
@click.option("--version", is_flag=True, expose_value=False, is_eager=True, callback=_version,
              help="Print the version and exit.")
def app() -> None:
    """Ground station for an autonomous submarine roll controller."""


@app.command()
@link_option
@_path("--config", metavar="TOML", help="Config file (see configs/).")
@_choice("--scenario", SCENARIOS, default="prop-torque", help="Simulator scenario.")
@_float("--duration", 0.01, 1e7, metavar="SECONDS", help="How long to run.", show_default="until Ctrl-C")
@_float("--rate", 1, 2000, metavar="HZ", help="Control loop rate.", show_default=RATE_DEFAULT)
@_path("--log", metavar="CSV", help="Where to write the log.", show_default="logs/hpsctl-DATE-TIME.csv")
@_flag("--no-log", help="Do not write a log.")
@_path("--mcap", metavar="MCAP", help=f"Also record the topics to this MCAP file (Foxglove) {needs('export')}.")
@_text("--foxglove", metavar="[HOST:]PORT",
       help=f"Serve the topics live to Foxglove (host: 127.0.0.1 unless given) {needs('foxglove')}.")
@_flag("--fast/--no-fast", help="Simulated clock: run as fast as the CPU allows (sim only).")
@seed_option
@_flag("--open-loop/--no-open-loop", help="Estimate and log, but keep the fins neutral.")
@_choice("--controller", CONTROLLER_NAMES, help="Override control.controller.", show_default=CONTROLLER_DEFAULT)
@set_option
@_flag("--dashboard/--no-dashboard", default=True,
       help="The live dashboard on a terminal; --no-dashboard: one status line per second instead.")
@_flag("--json", "json_", help="Print one JSON summary to stdout at the end.")
@board_options
@_path("--calibration", metavar="TOML", help="Calibration to apply.",
       show_default="calibration.toml here, if it exists")
@_flag("--no-calibration", help="Apply no calibration.")
@click.option("--gamepad", cls=_Option, is_flag=False, flag_value="", metavar="[INDEX|NAME]",
              help="Pilot inputs from a gamepad ([pilot] config): the first one, SDL's device INDEX, or a NAME "
                   f"{needs('gamepad')}.")
@_text("--gps", metavar="DEVICE", help=f"A serial GPS (NMEA) to log, for surface tests {needs('gps')}.")
@_int("--gps-baud", 1200, 921600, metavar="BAUD", default=9600, help="The GPS's baud rate.")
@_text("--excite", metavar="SPEC", help="Add a fin excitation for hpsctl identify: doublet, chirp or prbs, e.g. "
                        "chirp:0.2-5Hz:8deg:60s (alone with --open-loop).")
@_text("--mavlink", metavar="URL", help=(
    "Also stream the run as a MAVLink 2 submarine to QGroundControl or MAVProxy: a pymavlink connection string, "
    f"e.g. udpout:127.0.0.1:14550 {needs('mavlink')}."))
@_flag("--mavlink-tune", help="Let the MAVLink ground station set the controller's gains (PARAM_SET, within each "
                              "gain's range; applied at the next tick and logged).")
def run(*, link: str | None, config: Path | None, scenario: str, duration: float | None, rate: float | None,
        log: Path | None, no_log: bool, mcap: Path | None, foxglove: str | None, fast: bool, seed: int,
        open_loop: bool, controller: str | None, set_: tuple[str, ...], dashboard: bool, json_: bool,
        port: str | None, host: str | None, udp_port: int, name: str | None, address: str | None,
        hci: str | None, calibration: Path | None, no_calibration: bool, gamepad: str | None, gps: str | None,
        gps_baud: int, excite: str | None, mavlink: str | None, mavlink_tune: bool) -> None:
    """Run the closed loop: estimate roll, control the fins, log everything."""
    with JsonReport(json_) as report:  # refused runs too: the error, its exit code and the counters so far
        from hpsctl.commands.calibrate import calibration_for_run
        from hpsctl.commands.run import RunOptions, execute
        from hpsctl.core.excitation import parse_excitation
        from hpsctl.runtime.connect import LinkChoice, link_kind

        excitation = None if excite is None else parse_excitation(excite)
        overrides = _run_overrides(set_, rate=rate, controller=controller)
        cfg = load_config(config, overrides)
        if gamepad is not None:
            from hpsctl.runtime.gamepad import load_sdl

            load_sdl()  # before anything moves: without the library, one line saying what to install
        kind = link or "sim"
        if kind != "sim":
            refuse_unused(overrides, {"sim.": "the simulated board's: this run talks to a real one"}, "run")
        choice = LinkChoice(kind=link_kind(kind), port=port, host=host, udp_port=udp_port, ble_name=name,
                            ble_address=address, ble_hci=hci, scenario=scenario, seed=seed, fast=fast)
        choice.check()
        _check_run_clock(fast=fast, gps=gps, duration=duration)
        cal = calibration_for_run(calibration, disabled=no_calibration)
        log_path = _run_log_path(log, no_log=no_log)
        mcap_path = None if mcap is None else _mcap_target(mcap, log_path)
        serve = None if foxglove is None else _foxglove_address(foxglove)
        _check_mavlink(mavlink, tune=mavlink_tune)
        opts = RunOptions(config=cfg, config_source=str(config) if config else "defaults", link=choice,
                          duration_s=duration, log_path=log_path, open_loop=open_loop, dashboard=dashboard,
                          json=json_, calibration=cal, announce_default_link=link is None, mcap_path=mcap_path,
                          gamepad=gamepad, gps_port=gps, gps_baud=gps_baud, foxglove=serve,
                          excitation=excitation, mavlink=mavlink, mavlink_tune=mavlink_tune)
        execute(opts, err_console, out_console, report=report.data)
    if report.data.get("exit_code"):
        raise click.exceptions.Exit(report.data["exit_code"])  # the log is incomplete: the summary says how


def _run_overrides(set_: tuple[str, ...], *, rate: float | None, controller: str | None) -> list[str]:
    """run's --set, with --rate and --controller as the config keys they stand for."""
    overrides = list(set_)
    if rate is not None:
        overrides.append(f"loop.rate_hz={rate}")
    if controller is not None:
        overrides.append(f"control.controller='{controller}'")
    return overrides


def _check_run_clock(*, fast: bool, gps: str | None, duration: float | None) -> None:
    """--fast's simulated clock: it needs an end, and no real-time input."""
    if fast and gps is not None:
        raise HpsctlError("--gps reads a real GPS in real time, and --fast runs on the simulated clock: "
                          "drop --fast")
    if fast and duration is None:
        raise HpsctlError("--fast needs --duration: the simulated clock would otherwise never stop")


def _run_log_path(log: Path | None, *, no_log: bool) -> Path | None:
    """Where run's CSV log goes (a new name beside an existing one, said), or None for --no-log."""
    if no_log and log is not None:
        raise HpsctlError("give --log PATH or --no-log, not both")
    if no_log:
        return None
    log_target = target(log, "--log") if log is not None else target(Path("logs"), "--log", directory=True)
    if log_target.note:
        err_console.print(log_target.note)
    return log_target.path


def _check_mavlink(mavlink: str | None, *, tune: bool) -> None:
    """--mavlink-tune needs --mavlink, and --mavlink its library, before anything moves."""
    if tune and mavlink is None:
        raise HpsctlError("--mavlink-tune lets a MAVLink ground station set gains: give --mavlink URL too")
    if mavlink is not None:
        from hpsctl.log.mavlink import require_mavlink

        require_mavlink()  # without pymavlink, one line saying what to install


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


def _foxglove_address(text: str) -> ServeAddress:
    from hpsctl.log.foxglove_server import parse_address, require_foxglove

    address = parse_address(text)
    require_foxglove()
    return address


@app.command()
@link_option
@board_options
@_path("--config", metavar="TOML", help="Config file (mounting, and the simulator).")
@set_option
@_path("--out", metavar="TOML", default=Path("calibration.toml"), help="Where to write the calibration.")
@_path("--from-log", metavar="CSV", help="Take the gyro bias from a still stretch of this log.")
@_flag("--yes", help="Do not wait for Enter (the simulator poses itself).")
@_float("--still-s", 1.0, 120.0, metavar="SECONDS", default=5.0, help="Seconds to hold still for the gyro.")
@seed_option
@_flag("--force", help="Replace an existing --out (default: keep it as NAME.bak, NAME.1.bak...).")
def calibrate(*, link: str | None, port: str | None, host: str | None, udp_port: int, name: str | None,
              address: str | None, hci: str | None, config: Path | None, set_: tuple[str, ...], out: Path,
              from_log: Path | None, yes: bool, still_s: float, seed: int, force: bool) -> None:
    """Calibrate the IMU: gyro bias, six-pose accelerometer fit, level reference."""
    from hpsctl.commands.calibrate import from_log as calibrate_from_log
    from hpsctl.commands.calibrate import wizard
    from hpsctl.runtime.connect import LinkChoice, link_kind

    if from_log is not None:
        calibrate_from_log(from_log, out=out, still_s=still_s, console=out_console, force=force)
        return
    cfg = load_config(config, list(set_))
    kind = link or "sim"
    refuse_unused(list(set_), {**CONTROL_ONLY, **({} if kind == "sim" else SIM_ONLY)}, "calibrate")
    if link is None:
        err_console.print("no --link given: calibrating the simulated board (--link sim)")
    choice = LinkChoice(kind=link_kind(kind), port=port, host=host, udp_port=udp_port, ble_name=name,
                        ble_address=address, ble_hci=hci, scenario="calm", seed=seed, fast=kind == "sim" and yes)
    choice.check()
    wizard(choice, cfg, out=out, still_s=still_s, yes=yes, console=out_console, force=force)


def _log_argument(help: str, *, many: bool = False) -> Decorator:
    if many:
        return click.argument("logs", cls=_Argument, type=PATH, nargs=-1, required=True, metavar="LOG...",
                              help=help)
    return click.argument("log", cls=_Argument, type=PATH, metavar="LOG", help=help)


@app.command()
@_log_argument("An hpsctl CSV log, or an Arduino serial-monitor capture.")
@_path("--config", metavar="TOML", help="Replay with this config instead of the recorded one.")
@_texts("--set", "set_", metavar="KEY=VALUE", help="What-if: override a config value.")
@_path("--calibration", metavar="TOML", help="Use this calibration, not the recorded one.")
@_path("--out", metavar="CSV", help="Write the replayed rows to this CSV.")
@_path("--plot", metavar="PNG", help=f"Draw roll, rate, fins and link events to this PNG {needs('analysis')}.")
@_path("--track", metavar="PNG",
       help=f"Draw the dead-reckoned track (and the true one, or GPS) to this PNG {needs('analysis')}.")
@_flag("--json", "json_", help="Print one JSON summary to stdout.")
@_flag("--no-gyro-rescale", help="Serial-monitor captures: take gyro rates as captured.")
@_text("--sweep", metavar="KEY=FROM:TO:STEP", help="What-if once a value of KEY, one row each, e.g. "
                                                   "control.inner.kp=0.5:2:0.25.")
@study_options
@force_option
def replay(*, log: Path, config: Path | None, set_: tuple[str, ...], calibration: Path | None, out: Path | None,
           plot: Path | None, track: Path | None, json_: bool, no_gyro_rescale: bool, sweep: str | None,
           workers: int | None, dask: str | None, force: bool) -> None:
    """Re-run estimation and control from a log; what-if with other settings; plot."""
    from hpsctl.commands.replay import execute as replay_log

    with JsonReport(json_) as report:
        if sweep is not None:
            report.data.update(_sweep(log, sweep, config=config, set_=set_, calibration=calibration,
                                      rescale_gyro=not no_gyro_rescale, json_=json_, workers=workers, dask=dask,
                                      single=(out, plot, track)))
            return
        if workers is not None or dask is not None:
            raise HpsctlError("--workers and --dask place --sweep's replays: a single replay runs here")
        refuse_unused(list(set_), _replay_unused(), "replay")
        report.data.update(replay_log(log, config_path=config, overrides=list(set_),
                                      calibration_path=calibration, out=out, plot=plot,
                                      rescale_gyro=not no_gyro_rescale, err=err_console,
                                      show=None if json_ else out_console, track=track, force=force))


def _sweep(log: Path, text: str, *, config: Path | None, set_: tuple[str, ...], calibration: Path | None,
           rescale_gyro: bool, json_: bool, workers: int | None, dask: str | None,
           single: tuple[Path | None, ...]) -> dict[str, Any]:
    from hpsctl.commands.replay import parse_sweep, sweep

    spec = parse_sweep(text)
    refuse_unused([*set_, spec.override(spec.values[0])], _replay_unused(), "replay")
    if any(p is not None for p in single):
        raise HpsctlError("--sweep replays the log once a value: --out, --plot and --track take a single replay; "
                          "drop them or --sweep")
    with _study_executor(workers, dask) as executor, err_console.status("sweeping") as status:
        return sweep(log, spec, config_path=config, overrides=list(set_), calibration_path=calibration,
                     rescale_gyro=rescale_gyro, err=err_console, show=None if json_ else out_console,
                     executor=executor, progress=lambda text: status.update(f"sweeping: {text} replayed"))


@app.command()
@_log_argument("An hpsctl CSV log, or an Arduino serial-monitor capture.")
@_path("--mcap", metavar="MCAP", help=f"Write the topics to this MCAP file (Foxglove) {needs('export')}.")
@_path("--parquet", metavar="PARQUET", help=f"Write the rows to this Parquet file {needs('parquet')}.")
@_path("--plotjuggler", metavar="CSV", help="Write a CSV PlotJuggler opens as it is.")
@_path("--tlog", metavar="TLOG", help="Write the MAVLink messages of run --mavlink to this .tlog (MAVProxy, "
                                      f"QGroundControl) {needs('mavlink')}.")
@_flag("--no-gyro-rescale", help="Serial-monitor captures: take gyro rates as captured.")
@_flag("--json", "json_", help="Print one JSON object to stdout: each file written (its format's key) and its "
                               "counts.")
@force_option
def export(*, log: Path, mcap: Path | None, parquet: Path | None, plotjuggler: Path | None, tlog: Path | None,
           no_gyro_rescale: bool, json_: bool, force: bool) -> None:
    """Convert a log for Foxglove (MCAP), pandas (Parquet), PlotJuggler or MAVLink tools (.tlog)."""
    from hpsctl.commands.export import execute as export_log
    from hpsctl.commands.export import summary as export_summary

    written = export_log(log, mcap=mcap, parquet=parquet, plotjuggler=plotjuggler, rescale_gyro=not no_gyro_rescale,
                         err=err_console, tlog=tlog, force=force)
    if json_:
        _print_json(export_summary(log, written))


@app.command("analyze")
@_path("--config", metavar="TOML", help="Config file (vehicle and controller).")
@set_option
@_float("--speed", 0.05, 10.0, metavar="M/S", help="Water speed.", show_default=SPEED_DEFAULT)
@_path("--plot", metavar="PNG", help=f"Bode plots and step responses to this PNG {needs('analysis')}.")
@_flag("--json", "json_", help="Print one JSON object to stdout.")
@_flag("--suggest", help="Propose cascade gains for the model.")
@_float("--bandwidth-hz", 0.05, 20.0, metavar="HZ",
        help="With --suggest: the rate loop's bandwidth (SIMC tau_c = 1/(2 pi f)).",
        show_default="the fastest whose margins hold (10 dB, 45 deg; 6 dB, 45 deg at the fin)")
@force_option
def analyze_command(*, config: Path | None, set_: tuple[str, ...], speed: float | None, plot: Path | None,
                    json_: bool, suggest: bool, bandwidth_hz: float | None, force: bool) -> None:
    """Margins, crossovers, bandwidth and step responses of the roll loops (python-control).

    [needs the analysis extra: .venv/bin/pip install -e '.[analysis]']
    """
    from hpsctl.commands.analyze import run_analyze

    if bandwidth_hz is not None and not suggest:
        raise HpsctlError("--bandwidth-hz goes with --suggest")
    refuse_unused(list(set_), ANALYZE_UNUSED, "analyze")
    if plot is not None:
        plot = _plot_target(plot, force)
    cfg = load_config(config, list(set_))
    result = run_analyze(cfg, speed, plot, suggest, bandwidth_hz, None if json_ else out_console, err_console)
    if json_:
        _print_json(result)


@app.command("identify")
@_log_argument("hpsctl run logs of one pool test (several decays: one each).", many=True)
@_choice("--test", IDENTIFY_TESTS, help="Which test the logs are.", show_default="found in the logs")
@_path("--config", metavar="TOML", help="The vehicle as known so far (mass, GM, inertia, fins).",
       show_default="the log's recorded config")
@_path("--out", metavar="TOML", help="Write the identified model as a config to this TOML.")
@_path("--plot", metavar="PNG", help=f"Draw the model against the data to this PNG {needs('analysis')}.")
@_flag("--json", "json_", help="Print one JSON object to stdout.")
@_float("--weight-kg", 0.001, 500.0, metavar="KG", help="--test incline: the weight moved across (kg).")
@_float("--shift-m", -5.0, 5.0, metavar="M", help="--test incline: how far it moved (m, positive to starboard).")
@_flag("--find-gm", help="--test decay: GM from the config's inertia (default: the inertia from its GM).")
@force_option
def identify_command(*, logs: tuple[Path, ...], test: str | None, config: Path | None, out: Path | None,
                     plot: Path | None, json_: bool, weight_kg: float | None, shift_m: float | None, find_gm: bool,
                     force: bool) -> None:
    """The roll model from pool tests (roll decay, inclining, fin excitation), for analyze --suggest; the hull's
    drag from a glide (coast)."""
    from hpsctl.commands.identify import execute as identify_logs

    if (weight_kg is not None or shift_m is not None) and test != "incline":
        raise HpsctlError("--weight-kg and --shift-m go with --test incline")
    if find_gm and test != "decay":
        raise HpsctlError("--find-gm goes with --test decay")
    summary = identify_logs(list(logs), test=test, config_path=config, out=out, plot=plot, weight_kg=weight_kg,
                            shift_m=shift_m, find_gm=find_gm, err=err_console, show=None if json_ else out_console,
                            force=force)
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
    if isinstance(e, (KeyboardInterrupt, click.Abort)):
        return "interrupted"
    if isinstance(e, click.ClickException):
        return e.format_message()
    return str(e) or type(e).__name__


def _exit_code(e: BaseException) -> int:
    """The exit code main() gives for `e`: 1 an error, 2 a usage error, 130 an interruption."""
    if isinstance(e, (KeyboardInterrupt, click.Abort)):
        return 130
    if isinstance(e, click.ClickException):
        return e.exit_code
    return 1


class JsonReport:
    """--json: one object on stdout however the command ends: its summary, or the error that ended it with its
    exit code and the counters so far (`data`, which the command fills as it goes)."""

    printed = False  # one was printed: main() adds none for an error the command already reported

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.data: dict[str, Any] = {}

    def __enter__(self) -> JsonReport:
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


@app.command()
@_flag("--serial-pty", help="Serve on a new pseudo-terminal.")
@click.option("--udp-port", cls=_Option, type=_Integer(0, 65535), metavar="PORT",
              help="Serve on UDP at this port (0: any free one, printed).")
@_text("--host", metavar="ADDRESS", default="127.0.0.1", help="The address to serve --udp-port on.")
@_path("--config", metavar="TOML", help="Config file (vehicle, sensor, link key).")
@_choice("--scenario", SCENARIOS, default="prop-torque", help="Simulator scenario.")
@seed_option
@_text("--serial-number", metavar="SERIAL", default="SIM0001", help="USB serial number the board reports.")
@set_option
@_flag("--control-stdin", help="Read control lines on stdin: reboot, reboot-same, forge-hello NONCE WHOAMI.")
@_text("--device-link", metavar="PATH",
       help="With --serial-pty: also name the pty PATH (a symlink), and register it under that name.")
def simboard(*, serial_pty: bool, udp_port: int | None, host: str, config: Path | None, scenario: str, seed: int,
             serial_number: str, set_: tuple[str, ...], control_stdin: bool, device_link: str | None) -> None:
    """A simulated board in its own process, speaking protocol v2 as the firmware does.

    With --serial-pty the first line of stdout is the pseudo-terminal's path;
    with --udp-port it is 'udp HOST:PORT'. Runs until Ctrl-C or SIGTERM.
    """
    from hpsctl.commands.simboard import serve_pty, serve_udp

    if serial_pty == (udp_port is not None):
        raise HpsctlError("choose one of --serial-pty or --udp-port PORT")
    if device_link is not None and not serial_pty:
        raise HpsctlError("--device-link goes with --serial-pty")
    refuse_unused(list(set_), SIMBOARD_UNUSED, "simboard")
    cfg = load_config(config, list(set_))
    if serial_pty:
        serve_pty(cfg, scenario, seed, serial_number, controlled=control_stdin, device_link=device_link)
    else:
        assert udp_port is not None
        serve_udp(cfg, scenario, seed, host, udp_port, controlled=control_stdin)


def _split_hostport(text: str) -> list[str]:
    """simboard's old --udp HOST:PORT as --host HOST --udp-port PORT."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) < 65536:
        raise HpsctlError(f"--udp {text!r}: expected HOST:PORT, e.g. 127.0.0.1:5005 (port 0: any free one, printed)")
    return ["--host", host, "--udp-port", port]


# --host and --udp-port: the board's address and UDP port, in run and calibrate (where to find it) as in simboard
# (where it serves); --control-stdin: simboard's control lines, not run's --controller.
_rename(simboard, {"--udp": _Renamed("--host HOST --udp-port PORT", _split_hostport),
                   "--control": _Renamed("--control-stdin")})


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
@_float("--timeout", 0.5, 120, metavar="SECONDS", default=5.0, help="Seconds to scan.")
@hci_option
def scan(*, timeout: float, hci: str | None) -> None:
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


@app.group("bench")
def bench_app() -> None:
    """Benchmarks on the simulated vehicle."""


@bench_app.command("control")
@_path("--config", metavar="TOML", help="Config file (vehicle and the cascade).")
@set_option
@_choice("--scenario", BENCH_SCENARIOS, multiple=True, help="Bench scenario.",
         show_default="all but the -degraded ones")
@_int("--seeds", 1, 50, metavar="N", default=3, help="Seeds per scenario, averaged.")
@_flag("--suggest", help="Also run the gains analyze --suggest proposes.")
@_text("--speeds", metavar="M/S,...", default="0.3,0.5,1,2", help="Comma-separated water speeds (m/s) to bench at.")
@_flag("--scheduling", help="Also run the cascade with fixed and with speed-scheduled gains at each speed.")
@_flag("--at-baseline-lean", help="Also run the cascade at each baseline's lean (its roll setpoint the baseline's "
                                  "lean on the same seed), scored about that lean: the figures at matched lean.")
@_text("--tradeoff", metavar="DEG,...", help="Comma-separated lean allowances (deg) for the roll-against-fin sweep "
                                             "under the list's steady heel, e.g. 0,0.5,1,1.5.")
@_float("--duration", 5.0, 600.0, metavar="SECONDS", help="How long each run lasts.",
        show_default="each scenario's own, 20-60 s")
@_path("--plot", metavar="PNG", help=f"Draw the --tradeoff sweep to this PNG {needs('analysis')}.")
@_flag("--json", "json_", help="Print one JSON object to stdout.")
@study_options
@force_option
def bench_control(*, config: Path | None, set_: tuple[str, ...], scenario: tuple[str, ...], seeds: int,
                  suggest: bool, speeds: str, scheduling: bool, at_baseline_lean: bool, tradeoff: str | None,
                  duration: float | None, plot: Path | None, json_: bool, workers: int | None, dask: str | None,
                  force: bool) -> None:
    """The uncontrolled vehicle, the thesis's PID and PX4's PD as published, and the cascade, side by side.

    [needs the analysis extra: .venv/bin/pip install -e '.[analysis]']
    """
    from hpsctl.commands.analyze import run_bench_control

    refuse_unused(list(set_), {"link.": "the link's: bench runs the simulated board in-process",
                               "pilot.": "bench runs without a gamepad"}, "bench")
    cfg = load_config(config, list(set_))
    speed_list = tuple(_numbers("--speeds", speeds, "0.3,0.5,1,2", 0.05, 10.0, "speed must be 0.05 to 10 m/s"))
    most = cfg.control.deadband_deg - cfg.control.deadband_release_deg
    if tradeoff and most <= 0.0:
        raise HpsctlError("--tradeoff sweeps control.lean_allowance_deg, which acts through the cascade's band, "
                          "and it has none (control.deadband_deg 0, the default): give one, e.g. "
                          "--set control.deadband_deg=2 --set control.deadband_release_deg=0.5")
    allowances = _numbers("--tradeoff", tradeoff, "0,0.5,1,1.5", 0.0, most,
                          f"lean allowance must be 0 to {most:g} deg "
                          "(control.deadband_deg less control.deadband_release_deg)") if tradeoff else None
    if plot is not None and not allowances:
        raise HpsctlError("--plot draws the lean trade-off: give --tradeoff too, e.g. --tradeoff 0,0.5,1,1.5")
    if plot is not None:
        plot = _plot_target(plot, force)
    with _study_executor(workers, dask) as executor:
        result = run_bench_control(cfg, list(scenario) or None, seeds=seeds, with_suggested=suggest,
                                   speeds=speed_list, scheduling=scheduling, err=err_console,
                                   show=None if json_ else out_console, tradeoff=allowances, plot=plot,
                                   duration_s=duration, executor=executor, at_baseline_lean=at_baseline_lean)
    if json_:
        _print_json(result)


_rename(bench_control, {"--suggested": _Renamed("--suggest")})  # analyze --suggest's word


def check_options(command: click.Command, args: list[str], ctx: click.Context | None = None) -> None:
    """What click lets through: a single-value option given twice (click keeps the last). `args` are the
    command's own, as `_Command.parse_args` is given them."""
    options = {name: p for p in command.params if isinstance(p, click.Option)
               for name in (*p.opts, *p.secondary_opts)}
    seen: dict[str, str] = {}
    i = 0
    while i < len(args) and args[i] != "--":
        name, eq, value = args[i].partition("=")
        p = options.get(name)
        i += 1
        if p is None or p.is_flag or p.count:
            continue
        left_out = not eq and _value_left_out(name, args, i)
        if not eq and i < len(args) and not left_out:
            value, i = args[i], i + 1
        if p.multiple or p.nargs != 1:
            continue
        key, shown = p.name or name, "without a value" if left_out else value
        if key in seen:
            raise click.UsageError(f"{name} given twice ({seen[key]}, then {shown}): give it once", ctx)
        seen[key] = shown


def _value_left_out(name: str, args: list[str], i: int) -> bool:
    """click's rule for an option whose value may be left out: the next argument (`args[i]`) is not its value
    when there is none, or when it looks like an option."""
    return name in OPTIONAL_VALUE and (i == len(args) or (args[i][:1] == "-" and len(args[i]) > 1))


def main(argv: list[str] | None = None) -> None:
    """Entry point: every failure the user can fix is one line and a non-zero exit."""
    args = sys.argv[1:] if argv is None else list(argv)
    try:
        with interrupt_on_termination():  # `kill` and a closed terminal end a command as Ctrl-C does
            code = app.main(args=args, prog_name="hpsctl", standalone_mode=False)
    except HpsctlError as e:
        print(f"hpsctl: error: {e}", file=sys.stderr)
        sys.exit(1)
    except OSError as e:  # a file, port or terminal that failed on the way: what was open is closed by now
        print(f"hpsctl: error: {e}", file=sys.stderr)
        sys.exit(1)
    except click.ClickException as e:
        if "--json" in args[:args.index("--") if "--" in args else None] and not JsonReport.printed:
            _print_json({"error": _error_text(e), "exit_code": _exit_code(e)})  # refused while parsing its options
        ctx = getattr(e, "ctx", None)
        if isinstance(e, click.exceptions.NoArgsIsHelpError) and ctx is not None:
            print(ctx.get_help(), file=sys.stderr)
            sys.exit(2)
        hint = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
        print(f"hpsctl: error: {_error_text(e)}{hint}", file=sys.stderr)
        sys.exit(e.exit_code)
    except click.Abort as e:  # click's word for Ctrl-C (and for an end of input nothing caught)
        print("hpsctl: interrupted" if isinstance(e.__context__, KeyboardInterrupt) else "hpsctl: aborted",
              file=sys.stderr)
        sys.exit(130)
    except KeyboardInterrupt:
        print("hpsctl: interrupted", file=sys.stderr)
        sys.exit(130)
    if pressed_during_cleanup():  # Ctrl-C again while the run was closing: it finished, but say it was cut
        sys.exit(130)
    sys.exit(code if isinstance(code, int) else 0)


# The config module and its file reader, imported when a command runs, not at each start: its dataclasses
# take ~60 ms to build, a fifth of `hpsctl --help` (docs/benchmarks.md, "Start-up").
def refuse_unused(overrides: list[str], unused: dict[str, str], command: str) -> None:
    from hpsctl.core.config import refuse_unused as refuse

    refuse(overrides, unused, command)


def load_config(*args: Any, **kwargs: Any) -> Any:
    from hpsctl.runtime.config_file import load_config as load

    return load(*args, **kwargs)
