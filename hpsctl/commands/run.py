"""`hpsctl run`: wire a link, the station, the loop, the log and the dashboard."""

from __future__ import annotations

import contextlib
import datetime as dt
import os
import platform
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hpsctl import __version__
from hpsctl.commands.dashboard import MiddlePath, View, render, status_line
from hpsctl.commands.keys import KeyReader
from hpsctl.commands.progress import Steps
from hpsctl.core.config import Config, key_fingerprint, loggable, to_dict
from hpsctl.core.errors import HpsctlError
from hpsctl.core.excitation import Excitation
from hpsctl.core.imu import Calibration
from hpsctl.core.metrics import RunMetrics, scored_band_deg
from hpsctl.core.session import LOSS_COUNTS, BoardLosses
from hpsctl.core.station import SPEED_STEP_M_S, Station
from hpsctl.links.base import Link
from hpsctl.links.registry import link_entry
from hpsctl.log.writer import CsvLog
from hpsctl.platform.deadline_guard import deadline_guard
from hpsctl.platform.outputs import check_writable
from hpsctl.platform.threads import NamedThread
from hpsctl.runtime.connect import Connection, LinkChoice, check_packet_size, connect
from hpsctl.runtime.loop import CloseResult, ControlLoop, RowSink, TuneRequests
from hpsctl.runtime.signals import CleanupStack, interrupts_noted

if TYPE_CHECKING:  # the dashboard, the summary table and --mcap import theirs when used: start-up is CPU too
    from rich.console import Console
    from rich.table import Table

    from hpsctl.log.foxglove_server import FoxgloveServer, ServeAddress
    from hpsctl.log.mavlink import MavlinkServer
    from hpsctl.log.mcap_writer import McapRecorder
    from hpsctl.platform.clock import Clock
    from hpsctl.runtime.gamepad import GamepadReader
    from hpsctl.runtime.gps_reader import GpsReader

__all__ = [
    "OutputWatch",
    "RunOptions",
    "Started",
    "board_losses_summary",
    "dashboard_view",
    "execute",
    "platform_text",
    "run_meta",
    "start_foxglove",
    "start_gamepad",
    "start_mavlink",
    "start_mcap",
    "started_utc",
    "summarize",
    "summary_table",
]

DASHBOARD_HZ = 10
SLOW_LINK_MS = 30.0


@dataclass(kw_only=True)
class RunOptions:
    config: Config
    config_source: str
    link: LinkChoice = field(default_factory=LinkChoice)
    duration_s: float | None = None
    log_path: Path | None = None
    open_loop: bool = False
    dashboard: bool = True
    json: bool = False
    calibration: Calibration | None = None
    announce_default_link: bool = False
    mcap_path: Path | None = None  # the topics, live, beside the CSV log
    gamepad: str | None = None  # pilot inputs from a gamepad: "" the first one, else an SDL device index or a name
    gps_port: str | None = None  # a serial GPS (NMEA), logged as events
    gps_baud: int = 9600
    foxglove: ServeAddress | None = None  # the topics, served live to Foxglove
    mavlink: str | None = None  # a pymavlink connection string: the run as a MAVLink vehicle
    mavlink_tune: bool = False  # a ground station may set the controller's gains (within range)
    excitation: Excitation | None = None  # run --excite: added to the fin command
    extra_meta: dict[str, Any] = field(default_factory=dict)


def platform_text() -> str:
    """platform.platform() on Linux without the processor, which it asks `uname -p` for in a subprocess (about
    10 ms of every run's start); that field is blank or the machine's name there, so the text is the same but
    for platform()'s escaping of characters no kernel release string holds."""
    if sys.platform != "linux":
        return platform.platform()
    u = platform.uname()  # its processor is computed only when asked for
    libc, version = platform.libc_ver()
    return "-".join(x for x in (u.system, u.release, u.machine, "with", libc + version) if x)


def started_utc(clock: Clock | None) -> str:
    """The UTC time at the run clock's zero, to the microsecond: every absolute stamp (MCAP, Foxglove, tlog) is
    this plus a row's host time, so it lines up with video and a GPS's UTC."""
    now = dt.datetime.now(dt.timezone.utc)
    since_zero_s = 0.0 if clock is None else clock.now()  # read back to back with `now`: microseconds apart
    return (now - dt.timedelta(seconds=since_zero_s)).isoformat(timespec="microseconds")


def run_meta(opts: RunOptions, clock: Clock | None = None) -> dict[str, Any]:
    return {
        "hpsctl": __version__,
        "python": platform.python_version(),
        "platform": platform_text(),
        "started_utc": started_utc(clock),
        "link": opts.link.kind,
        "scenario": opts.link.scenario if opts.link.kind == "sim" else None,
        "seed": opts.link.seed,
        "gps_port": opts.gps_port,
        "fast": opts.link.fast,
        "open_loop": opts.open_loop,
        "excitation": None if opts.excitation is None else opts.excitation.spec,
        "config_source": opts.config_source,
        "config": loggable(opts.config),
        "link_key_sha256": key_fingerprint(opts.config),
        "calibration": None if opts.calibration is None else {
            "source": opts.calibration.source,
            **{k: v for k, v in to_dict(opts.calibration).items() if k != "source"}},
        **opts.extra_meta,
    }


def dashboard_view(loop: ControlLoop, *, link: Link, log: CsvLog | None, speed_keys: bool,
                   gps: GpsReader | None = None) -> View:
    """What the dashboard draws now: the loop's latest snapshot, never the loop's own state, which its
    thread changes while the dashboard's thread reads."""
    snap, cfg = loop.snapshot, loop.station.config
    status = snap.status
    found = None if gps is None else gps.counts  # one snapshot, read once
    return View(tick=snap.tick, health=snap.health, link_name=link.name, link_state=link.state.value,
                now_s=snap.t_s, lateness_p99_ms=snap.lateness_p99_ms,
                deadband_deg=scored_band_deg(cfg.control), fin_limit_deg=cfg.fins.limit_deg,
                command_limit_deg=cfg.fins.command_limit_deg,
                log_path=str(log.path) if log else None, log_rows=log.rows if log else 0,
                log_rows_lost=log.rows_lost if log else 0, log_error=log.error if log else None,
                failsafe=bool(status and status.failsafe), override=bool(status and status.override),
                speed_m_s=loop.speed_m_s, gain_scale=snap.gain_scale, speed_keys=speed_keys,
                board_refused=snap.board_refused, board_crc_drops=snap.board_crc_drops, board_losses=snap.board_losses,
                refusal=status.refusal.name.lower() if status is not None else "",
                write_errors=link.write_errors,  # an int the link's own thread counts
                pilot=snap.pilot, pad=snap.pad,
                gps_fixes=None if found is None else found.fixes,
                gps_bad_lines=0 if found is None else found.bad_lines, skipped_ticks=snap.skipped_ticks,
                hello_refusal=snap.hello_refusal, hello_seen=snap.hello_seen)


def start_gamepad(want: str | None, err: Console, stack: contextlib.ExitStack) -> GamepadReader:
    """The gamepad's reader thread, started onto `stack`; says which pad it found (or that it waits for one)."""
    from hpsctl.runtime.gamepad import GamepadReader  # ctypes and SDL's loader: only with --gamepad

    pad = stack.enter_context(GamepadReader(want or None))
    found = pad.reading
    asked = f" matching {want!r}" if want else ""
    err.print(f"gamepad: {found.name}" if found.connected else
              f"gamepad: none{asked} connected yet: pilot inputs neutral until one is")
    return pad


def start_foxglove(opts: RunOptions, meta: dict[str, Any], station: Station, clock: Clock,
                   err: Console) -> FoxgloveServer:
    """The live server, bound (a port in use is one line), and where to connect to it."""
    from hpsctl.log.foxglove_server import FoxgloveServer
    from hpsctl.log.topics import start_ns_of

    assert opts.foxglove is not None
    fox = FoxgloveServer(opts.foxglove, config=opts.config, calibration=opts.calibration,
                         start_ns=start_ns_of(meta), guard=deadline_guard(clock, period_s=station.period_s),
                         gps=opts.gps_port is not None)
    err.print(f"foxglove: serving {fox.url} (Foxglove: Open connection, Foxglove WebSocket)")
    if not fox.address.loopback:
        err.print(f"[yellow]note:[/] anyone who can reach {fox.address.host} port {fox.address.port} can watch "
                  "this run: the Foxglove protocol has no authentication (hpsctl only publishes)")
    return fox


def start_mavlink(opts: RunOptions, station: Station, clock: Clock, tunes: TuneRequests,
                  err: Console) -> MavlinkServer:
    """The MAVLink stream, open; PARAM_SET reaches the loop (through `tunes`) only with --mavlink-tune."""
    from hpsctl.log.mavlink import SYSTEM_ID, MavlinkServer

    assert opts.mavlink is not None
    mav = MavlinkServer(opts.mavlink, config=opts.config, tune=tunes.put if opts.mavlink_tune else None,
                        guard=deadline_guard(clock, period_s=station.period_s))
    tuning = ("a ground station may set the gains of the controller in use, within their ranges"
              if opts.mavlink_tune else "parameters read-only")
    err.print(f"mavlink: {opts.mavlink} as a MAVLink 2 submarine, system {SYSTEM_ID}; {tuning}")
    return mav


EXIT_LOG_INCOMPLETE = 3  # the run ended as asked, but its log or MCAP lacks rows: the summary says how many


@dataclass
class Started:
    """What a run has started so far: its summary is made from this, however the run ends."""

    watch: OutputWatch
    wall_start: float = field(default_factory=time.monotonic)
    station: Station | None = None
    metrics: RunMetrics | None = None
    prep: Connection | None = None
    loop: ControlLoop | None = None
    loop_started: bool = False
    log: CsvLog | None = None
    mcap: McapRecorder | None = None
    fox: FoxgloveServer | None = None
    mav: MavlinkServer | None = None
    gps: GpsReader | None = None
    pad: GamepadReader | None = None
    interrupted: bool = False


class OutputWatch:
    """Says at once, in one line each, that the log or the MCAP stopped: their threads only set `warning`."""

    def __init__(self, err: Console) -> None:
        self.outputs: list[CsvLog | McapRecorder] = []
        self.err = err
        self.told: set[int] = set()

    def add(self, output: CsvLog | McapRecorder | None) -> None:
        if output is not None:
            self.outputs.append(output)

    def check(self, t_s: float) -> None:
        for output in self.outputs:
            warning = output.warning
            if warning is not None and id(output) not in self.told:
                self.told.add(id(output))
                self.err.print(f"[bold red]warning:[/] {warning} (at t={t_s:.1f} s)")


def execute(opts: RunOptions, err: Console, out: Console, *,
            report: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run until the duration ends or Ctrl-C; return the summary. However the run ends, a refusal too, `report`
    gets the summary so far (what --json prints beside the error)."""
    run = Started(OutputWatch(err))
    try:
        try:
            _run(opts, err, run)
        except OSError as e:  # a file, port or terminal that failed on the way: all is closed by now
            raise HpsctlError(f"the run stopped: {e}") from e
        # an --open-loop run fits the hull's free roll at the end: seconds after "fins neutral"
        with Steps(err, "fitting the free roll", None, shown=opts.open_loop and opts.excitation is None) as steps:
            summary = summarize(opts, run)
            steps.done("the summary's free roll fitted" if "free_roll" in summary else "summarized")
        _check_outcome(opts, run, summary)
    except BaseException:
        if report is not None:
            report.update(summarize(opts, run))
        raise
    if report is not None:
        report.update(summary)
    _tell(opts, run, summary, err, out)
    return summary


def _run(opts: RunOptions, err: Console, run: Started) -> None:
    """Start everything, run the loop to its end; whatever started is closed, in reverse order, however the run
    ends (an exception on the way too), and the loop's CLOSE goes out before the link closes."""
    with CleanupStack() as stack:
        loop = _start(opts, err, run, stack)
        run.wall_start = time.monotonic()
        stop = stack.enter_context(_running(loop, opts.duration_s))
        run.loop_started = True
        try:
            _watch(opts, err, run, loop)
        except KeyboardInterrupt:
            run.interrupted = True
            stop.set()
            loop.finished.wait(5.0)


def _start(opts: RunOptions, err: Console, run: Started, stack: contextlib.ExitStack) -> ControlLoop:
    """Each part, opened onto `stack` (which closes it) and into `run`: the ones a user can get wrong (a GPS port,
    a server's port in use) before the link opens, so nothing on the board moves on their account."""
    if opts.log_path:
        check_writable(opts.log_path, "--log")
    if opts.gps_port is not None:
        from hpsctl.runtime.gps_reader import GpsReader  # only with --gps

        run.gps = stack.enter_context(GpsReader(opts.gps_port, opts.gps_baud))
    prep = run.prep = connect(opts.link, opts.config)
    station, metrics = _station(opts, prep, err, run)
    meta = run_meta(opts, prep.clock)
    tunes = TuneRequests()
    if opts.gamepad is not None:
        run.pad = start_gamepad(opts.gamepad, err, stack)
    if opts.foxglove is not None:
        run.fox = stack.enter_context(start_foxglove(opts, meta, station, prep.clock, err))
    if opts.mavlink is not None:
        run.mav = stack.enter_context(start_mavlink(opts, station, prep.clock, tunes, err))
    link = stack.enter_context(prep.link)
    stack.callback(_ended, run, err)  # after the loop's CLOSE and the logs' close, before the link's
    check_packet_size(link, opts.config)
    if opts.log_path:
        run.log = stack.enter_context(CsvLog(opts.log_path, meta,
                                             guard=deadline_guard(prep.clock, period_s=station.period_s)))
    if opts.mcap_path is not None:
        run.mcap = stack.enter_context(start_mcap(opts, meta, station, prep.clock))
    run.watch.add(run.log)
    run.watch.add(run.mcap)
    err.print(f"[dim]link: {link.description}[/]")
    if opts.calibration is not None:
        from hpsctl.commands.calibrate import calibration_line

        err.print(calibration_line(opts.calibration))
    sinks: list[CsvLog | RowSink] = [sink for sink in (run.log, run.mcap, run.fox, run.mav) if sink is not None]
    if len(sinks) > 1:
        from hpsctl.log.mcap_writer import Tee

        sinks = [Tee(*sinks)]
    gps = run.gps
    run.loop = ControlLoop(station=station, link=link, clock=prep.clock, metrics=metrics,
                           log=sinks[0] if sinks else None, truth=prep.truth, pilot=run.pad,
                           vehicle=prep.vehicle, event_sources=() if gps is None else (gps,), tunes=tunes)
    if gps is not None:
        gps.start()
        err.print(f"gps: reading NMEA from {gps.port}")
    return run.loop


def _station(opts: RunOptions, prep: Connection, err: Console, run: Started) -> tuple[Station, RunMetrics]:
    """The station and its metrics, into `run`; says what excitation it adds."""
    cfg = opts.config
    station = Station(cfg, opts.calibration, open_loop=opts.open_loop, entropy=os.urandom(16),
                      excitation=opts.excitation)
    metrics = RunMetrics(station.period_s, scored_band_deg(cfg.control), station.mixer.delta_limit_deg,
                         prep.disturbance_at_s, free_roll=opts.open_loop and opts.excitation is None)
    run.station, run.metrics = station, metrics
    if station.excitation is not None:
        e = station.excitation
        clamp = "" if opts.excitation is None or e == opts.excitation else (
            f" (amplitude held to the fins' command limit, {e.amplitude_deg:g} deg)")
        err.print(f"excitation: {e.spec}{clamp}, {'alone' if opts.open_loop else 'added to the controller'}, "
                  "from the first tick with fresh data")
    # Human messages go to stderr, so they never spoil --json on stdout.
    if opts.announce_default_link:
        err.print("no --link given: using the simulated board (--link sim)")
    return station, metrics


def start_mcap(opts: RunOptions, meta: dict[str, Any], station: Station, clock: Clock) -> McapRecorder:
    """The MCAP beside the CSV log (--mcap), its header written."""
    from hpsctl.log.mcap_writer import McapRecorder
    from hpsctl.log.topics import start_ns_of

    assert opts.mcap_path is not None
    return McapRecorder(opts.mcap_path, config=opts.config, calibration=opts.calibration,
                        start_ns=start_ns_of(meta), meta=meta, guard=deadline_guard(clock, period_s=station.period_s))


@contextlib.contextmanager
def _running(loop: ControlLoop, duration_s: float | None) -> Iterator[threading.Event]:
    """The loop on its thread until the block ends, then stopped (its CLOSE sent, while the link is open); gives
    the event that stops it."""
    stop = threading.Event()
    thread = NamedThread(target=loop.run, args=(duration_s, stop), name="control-loop", daemon=True)
    # A thread that wants the GIL waits up to the switch interval (5 ms by
    # default) while another holds it; drawing the dashboard would then make
    # ticks 3.6 ms late at p99; at 0.1 ms, under 0.6 ms (benchmarks/loop_lateness.py).
    switch_interval = sys.getswitchinterval()
    sys.setswitchinterval(min(switch_interval, 0.0001))
    try:
        thread.start()
        yield stop
    finally:
        stop.set()
        thread.join(timeout=5.0)
        sys.setswitchinterval(switch_interval)


def _watch(opts: RunOptions, err: Console, run: Started, loop: ControlLoop) -> None:
    """The main thread while the loop runs: the dashboard (or a status line a second), the speed keys, and a
    stopped log said within 0.1 s."""
    assert run.prep is not None
    link, watch = run.prep.link, run.watch

    def view() -> View:
        watch.check(loop.snapshot.t_s)
        return dashboard_view(loop, link=link, log=run.log, speed_keys=keys.active, gps=run.gps)

    def on_key(ch: str) -> None:
        if ch in "+=":
            loop.request_speed(loop.speed_m_s + SPEED_STEP_M_S)
        elif ch in "-_":
            loop.request_speed(loop.speed_m_s - SPEED_STEP_M_S)

    keys = KeyReader(on_key)
    # the terminal is restored before anything else is printed; a Ctrl-C during a wait raised once it returns
    with keys, interrupts_noted() as interrupts:
        if opts.dashboard and err.is_terminal:
            from rich.live import Live

            with Live(render(view()), console=err, refresh_per_second=DASHBOARD_HZ, transient=False) as live:
                while not interrupts.wait(loop.finished, 1.0 / DASHBOARD_HZ):
                    live.update(render(view()))
                closed = loop.close_result  # the last frame: a normal end's neutral fins are no alarm
                live.update(render(replace(view(), ended=closed is not None and closed.acknowledged)))
        else:
            next_line = time.monotonic() + 1.0
            while not interrupts.wait(loop.finished, 0.05):
                watch.check(loop.snapshot.t_s)
                if time.monotonic() >= next_line:
                    print(status_line(view()), file=sys.stderr, flush=True)
                    next_line += 1.0


def _ended(run: Started, err: Console) -> None:
    """Once the loop has stopped and the logs are closed, however the run ended: a log that stopped in the last
    moments, where the fins were left, a gamepad that failed."""
    loop = run.loop
    run.watch.check(0.0 if loop is None else loop.snapshot.t_s)
    closed = None if loop is None else loop.close_result
    if closed is not None:
        err.print(closed.text)
    elif not run.loop_started:  # the board has had no command from this run: it holds its fins neutral
        err.print(CloseResult(sent=False, acknowledged=False, after_ms=None).text)
    else:
        err.print("[bold red]fins: the control loop did not stop in time to send CLOSE;[/] the board's failsafe "
                  "centres them once commands stop")
    pad = run.pad
    if pad is not None and pad.error:
        err.print(f"[bold red]warning:[/] {pad.error}; the pilot inputs went neutral then")


def _logged(log: CsvLog | None) -> str:
    """How much a run that never heard its board logged all the same (the OPENs and neutral commands it sent)."""
    if log is None:
        return ""
    size = log.path.stat().st_size if log.path.exists() else 0
    return f"; logged {log.rows} rows ({size / 1000:.0f} kB) of what it sent to {log.path}"


def _check_outcome(opts: RunOptions, run: Started, summary: dict[str, Any]) -> None:
    """A run that ended without doing its job is an error that says why (with its summary so far)."""
    loop, station, prep, log = run.loop, run.station, run.prep, run.log
    assert loop is not None and station is not None and prep is not None
    if loop.error is not None:
        if isinstance(loop.error, HpsctlError):
            raise loop.error
        raise HpsctlError(f"the control loop stopped: {loop.error!r}") from loop.error
    if station.hello is None:
        why = station.session.refusal_text()  # a board that answered, but not usably: say what was wrong
        if why is not None:
            raise HpsctlError(why)
        if opts.link.kind != "sim":
            raise HpsctlError(f"the board was never heard over {prep.link.description} in "
                              f"{time.monotonic() - run.wall_start:.0f} s{_logged(log)}: "
                              f"{link_entry(opts.link.kind).no_board_hint}")
    if summary["samples"] == 0 and not run.interrupted:
        kept = f"; the log {log.path} is kept" if log else ""
        raise HpsctlError(f"the run received no samples from the board in {summary['duration_s']:g} s over "
                          f"{prep.link.description}{kept}: is the board streaming, and the run long enough?")


def summarize(opts: RunOptions, run: Started) -> dict[str, Any]:
    """The summary: whole after a run, and after a refusal the counters so far (nothing before the link)."""
    station, metrics, prep, loop = run.station, run.metrics, run.prep, run.loop
    if station is None or metrics is None or prep is None:
        return {}
    cfg = opts.config
    summary = metrics.summary()
    summary.update(station.health.summary(prep.clock.now()))
    summary["estimator_gaps"] = station.estimator.gaps  # intervals that restarted the attitude from gravity
    summary["frames_per_s"] = round(station.health.frames / summary["duration_s"], 3) if summary["duration_s"] else 0.0
    closed = None if loop is None else loop.close_result
    log, mcap = run.log, run.mcap
    summary.update({
        "link": opts.link.kind,
        "scenario": opts.link.scenario if opts.link.kind == "sim" else None,
        "controller": "open-loop" if opts.open_loop else cfg.control.controller,
        "excitation": None if station.excitation is None else station.excitation.spec,
        "speed_m_s": station.speed_m_s,
        "true_speed_end_m_s": None if prep.vehicle is None else round(prep.vehicle.true_speed_m_s, 4),
        "interrupted": run.interrupted,
        "wall_time_s": round(time.monotonic() - run.wall_start, 3),
        **_log_summary(log, mcap),
        "calibration": opts.calibration.source if opts.calibration else None,
        "calibration_applied": station.calibration_applied,
        "board_refused": station.session.board_refused,
        "board_crc_drops": station.session.board_crc_drops,
        **board_losses_summary(station.session.losses),
        "link_write_errors": prep.link.write_errors,
        "fins_neutral_acknowledged": closed.acknowledged if closed is not None else False,
        "neutral_ack_ms": None if closed is None else closed.after_ms,
    })
    summary["exit_code"] = 0 if summary["log_complete"] else EXIT_LOG_INCOMPLETE
    summary["error"] = None
    summary.update(_outputs_summary(opts, run))
    return summary


def _log_summary(log: CsvLog | None, mcap: McapRecorder | None) -> dict[str, Any]:
    return {"log": str(log.path) if log else None, "log_rows": log.rows if log else 0,
            "log_rows_lost": log.rows_lost if log else 0, "log_error": None if log is None else log.error,
            "log_complete": (log is None or log.error is None) and (mcap is None or mcap.error is None)}


def _outputs_summary(opts: RunOptions, run: Started) -> dict[str, Any]:
    """The figures of the MCAP, Foxglove, MAVLink and GPS, for those the run had."""
    summary: dict[str, Any] = {}
    mcap, fox, gps = run.mcap, run.fox, run.gps
    if mcap is not None:
        summary.update(mcap=str(mcap.path), mcap_error=mcap.error, mcap_messages=mcap.messages, mcap_rows=mcap.rows,
                       mcap_rows_lost=mcap.rows_lost)
    if fox is not None:
        summary.update(foxglove=fox.url, foxglove_published=fox.published, foxglove_dropped_rows=fox.dropped_rows,
                       foxglove_error=fox.error)
    mav = run.mav
    if mav is not None:
        summary.update(mavlink=opts.mavlink, mavlink_sent=mav.sent, mavlink_dropped_rows=mav.dropped_rows,
                       mavlink_bad_messages=mav.bad_messages, mavlink_param_sets=mav.param_sets,
                       mavlink_param_refused=mav.param_refused, mavlink_error=mav.error)
    if gps is not None:
        summary.update(gps.summary())
    return summary


def _tell(opts: RunOptions, run: Started, summary: dict[str, Any], err: Console, out: Console) -> None:
    """What a finished run says beside its summary: notes, warnings, the files it wrote."""
    gps = run.gps
    assert run.station is not None
    if gps is not None:
        c = gps.counts
        bad = f", {c.bad_lines} bad line(s) skipped (last: {c.last_bad})" if c.bad_lines else ""
        err.print(f"gps: {c.fixes} fixes from {gps.port}{bad}")
    rtt = summary.get("rtt_p50_ms")
    if rtt is not None and rtt > SLOW_LINK_MS and opts.link.kind != "sim":
        err.print(f"[yellow]note:[/] commands took {rtt:.0f} ms round trip (p50). The default gains assume about "
                  f"20 ms of loop delay; gains for this link: hpsctl analyze --suggest "
                  f"--set sim.link_latency_ms={rtt / 2:.0f}")
    _tell_outputs(opts, run, err)
    if not opts.json:
        out.print(summary_table(summary))


def _tell_outputs(opts: RunOptions, run: Started, err: Console) -> None:
    """What the log, the MCAP, Foxglove and MAVLink did, a line each."""
    log, mcap, fox = run.log, run.mcap, run.fox
    for name, output in (("log", log), ("MCAP", mcap)):
        if output is not None and output.error:
            err.print(f"[bold red]{name} incomplete:[/] {output.path} holds {output.rows} rows, {output.rows_lost} "
                      f"lost ({output.error}); exit code {EXIT_LOG_INCOMPLETE}")
    if log and not log.error:
        err.print(f"wrote {log.path} ({log.rows} rows)")
    if mcap is not None and not mcap.error:
        err.print(f"wrote {mcap.path} ({mcap.messages} messages)")
    if fox is not None:
        behind = " (the publisher fell behind the loop)" if fox.dropped_rows else ""
        err.print(f"[bold red]warning:[/] {fox.error}" if fox.error else
                  f"foxglove: published {fox.published} messages to subscribers on {fox.url}; "
                  f"{fox.dropped_rows} rows dropped{behind}")
        if fox.unclosed:
            err.print(f"[yellow]note:[/] {fox.unclosed}")
    mav = run.mav
    if mav is not None:
        err.print(f"[bold red]warning:[/] {mav.error}" if mav.error else
                  f"mavlink: sent {mav.sent} messages to {opts.mavlink}; {mav.param_sets} gain change(s) asked, "
                  f"{mav.param_refused} refused; {mav.bad_messages} malformed message(s) ignored")


def board_losses_summary(lost: BoardLosses) -> dict[str, int | None]:
    """The board's own losses for the summary and --json: None where its firmware sent no HEALTH."""
    reported = lost.reports > 0
    out: dict[str, int | None] = {"board_health_reports": lost.reports}
    for name in (*LOSS_COUNTS, "pass_max_ms"):
        out["board_" + name] = getattr(lost, name) if reported else None
    return out


def summary_table(s: dict[str, Any]) -> Table:
    rows = [
        ("samples", s["samples"], ""), ("duration", s["duration_s"], "s"),
        ("mean roll", s["roll_mean_deg"], "deg"), ("roll rms", s["roll_rms_deg"], "deg"),
        ("max |roll|", s["roll_max_abs_deg"], "deg"),
        ("time outside deadband", s["time_outside_deadband_s"], "s"),
        ("return inside deadband", s["return_time_s"], "s"),
        ("fin effort", s["fin_effort_deg_s"], "deg s"), ("fin travel", s["fin_travel_deg"], "deg"),
        ("saturated", s["saturated_s"], "s"),
        ("speed at the end", s["speed_m_s"], "m/s"),
        ("loop lateness p99", s["loop_lateness_p99_ms"], "ms"),
        ("frames/s", s["frames_per_s"], ""), ("lost samples", s["lost_samples"], ""),
        ("loss", s["loss_pct"], "%"), ("crc errors", s["crc_errors"], ""),
        ("resyncs", s["resyncs"], ""), ("duplicates / reordered", f"{s['duplicates']} / {s['reordered']}", ""),
        ("command rtt p50 / p99", "-" if s["rtt_p50_ms"] is None
         else f"{s['rtt_p50_ms']:.2f} / {s['rtt_p99_ms']:.2f}", "ms"),
        ("reconnects", s["reconnects"], ""),
        ("board sessions (boots seen)", s["board_sessions"], ""),
        ("refused by the board", s["board_refused"], "frames"),
        ("dropped by the board, bad CRC", s["board_crc_drops"], "frames"),
        ("lost by the board (its HEALTH)", "not reported by this firmware" if s["board_health_reports"] == 0 else
         f"{s['board_queue_drops']} BLE queue / {s['board_stream_resyncs']} USB garbage / {s['board_tx_unsent']} "
         f"unsent / {s['board_tx_failed']} send failures", "frames"),
        ("board's longest loop pass", s["board_pass_max_ms"], "ms"),
        ("not sent by the link", s["link_write_errors"], "frames"),
        ("unauthenticated, ignored", s["unauthenticated_frames"], "frames"),
        ("forged / dropped before the loop", f"{s['forged_frames']} / {s['dropped_frames']}", "frames"),
        ("skipped ticks", s["skipped_ticks"], ""),
        ("fins neutral at the end", "acknowledged" if s["fins_neutral_acknowledged"] else "not acknowledged", ""),
    ]
    if s["outages_s"]:
        rows.append(("outages", ", ".join(f"{x:.2f}" for x in s["outages_s"]), "s"))
    if "estimate_rmse_deg" in s:
        rows.append(("estimate rmse (vs truth)", s["estimate_rmse_deg"], "deg"))
        rows.append(("estimate error at start-up (vs truth)", s["estimate_startup_error_deg"], "deg"))
        rows.append(("estimate error while rolling, max (vs truth)", s["estimate_tracking_error_deg"], "deg"))
    fr = s.get("free_roll")
    if fr is not None and "error" in fr:
        rows.append(("free roll", fr["error"], ""))
    elif fr is not None:
        rows.append(("free roll: natural period (compare hpsctl analyze)", fr["natural_period_s"], "s"))
        rows.append(("free roll: damping ratio", fr["damping_ratio"], ""))
    from rich.table import Table

    table = Table(title="hpsctl run summary" + (" (interrupted)" if s.get("interrupted") else ""))
    table.add_column("metric")
    table.add_column("value", justify="right")
    table.add_column("unit")
    for name, value, unit in rows:
        text = "-" if value is None else f"{value:.3f}" if isinstance(value, float) else str(value)
        table.add_row(name, text, unit)
    lost = f", {s['log_rows_lost']} lost ({s['log_error']})" if s.get("log_error") else ""
    table.add_row("log", MiddlePath(s["log"]) if s["log"] else "off",  # the file's name kept on a narrow terminal
                  f"{s['log_rows']} rows{lost}" if s.get("log") else "")
    if s.get("foxglove"):
        table.add_row("foxglove: published / dropped", f"{s['foxglove_published']} / {s['foxglove_dropped_rows']}",
                      "messages / rows")
    return table



