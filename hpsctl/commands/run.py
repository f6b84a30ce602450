"""`hpsctl run`: wire a link, the station, the loop, the log and the dashboard."""

from __future__ import annotations

import datetime as dt
import os
import platform
import sys
import threading
import time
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
from hpsctl.core.metrics import RunMetrics
from hpsctl.core.session import LOSS_COUNTS, BoardLosses
from hpsctl.core.station import SPEED_STEP_M_S, Station
from hpsctl.links.base import Link
from hpsctl.log.writer import CsvLog
from hpsctl.runtime.connect import Connection, LinkChoice, check_packet_size, connect
from hpsctl.runtime.deadline_guard import deadline_guard
from hpsctl.runtime.loop import ControlLoop, RowSink, TuneRequests
from hpsctl.runtime.outputs import check_writable
from hpsctl.runtime.signals import uninterrupted

if TYPE_CHECKING:  # the dashboard, the summary table and --mcap import theirs when used: start-up is CPU too
    from rich.console import Console
    from rich.table import Table

    from hpsctl.log.foxglove_server import FoxgloveServer, ServeAddress
    from hpsctl.log.mavlink import MavlinkServer
    from hpsctl.log.mcap_writer import McapRecorder
    from hpsctl.runtime.clock import Clock
    from hpsctl.runtime.gamepad import GamepadReader
    from hpsctl.runtime.gps_reader import GpsReader

DASHBOARD_HZ = 10
SLOW_LINK_MS = 30.0
NO_BOARD_HINTS = {
    "serial": "is hps_link flashed and running? (a board that prints text runs another sketch; "
              "close any serial monitor)",
    "udp": "is the board powered, on the same network, and built with HPS_RADIO_WIFI_UDP? "
           "(it prints its address on USB serial)",
    "ble": "is the board running hps_link built with HPS_RADIO_BLE?",
}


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
                deadband_deg=cfg.control.deadband_deg, fin_limit_deg=cfg.fins.limit_deg,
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


def start_gamepad(want: str | None, err: Console) -> GamepadReader:
    """The gamepad's reader thread, started; says which pad it found (or that it waits for one)."""
    from hpsctl.runtime.gamepad import GamepadReader  # ctypes and SDL's loader: only with --gamepad

    pad = GamepadReader(want or None).start()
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

    wall_start: float = field(default_factory=time.monotonic)
    station: Station | None = None
    metrics: RunMetrics | None = None
    prep: Connection | None = None
    loop: ControlLoop | None = None
    log: CsvLog | None = None
    mcap: McapRecorder | None = None
    fox: FoxgloveServer | None = None
    mav: MavlinkServer | None = None
    gps: GpsReader | None = None
    interrupted: bool = False


class OutputWatch:
    """Says at once, in one line each, that the log or the MCAP stopped: their threads only set `warning`."""

    def __init__(self, outputs: tuple[CsvLog | McapRecorder | None, ...], err: Console) -> None:
        self.outputs = [o for o in outputs if o is not None]
        self.err = err
        self.told: set[int] = set()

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
    run = Started()
    try:
        _run(opts, err, run)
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
    """Start everything, run the loop to its end, and close everything; `run` holds each part as it starts."""
    if opts.log_path:
        check_writable(opts.log_path, "--log")
    gps = None
    if opts.gps_port is not None:
        from hpsctl.runtime.gps_reader import GpsReader  # only with --gps

        gps = GpsReader(opts.gps_port, opts.gps_baud)  # a port that cannot open ends the run before it starts
    try:
        prep = connect(opts.link, opts.config)
    except BaseException:
        if gps is not None:
            gps.close()
        raise
    cfg = opts.config
    station = Station(cfg, opts.calibration, open_loop=opts.open_loop, entropy=os.urandom(16),
                      excitation=opts.excitation)
    metrics = RunMetrics(station.period_s, cfg.control.deadband_deg, station.mixer.delta_limit_deg,
                         prep.disturbance_at_s, free_roll=opts.open_loop and opts.excitation is None)
    run.prep, run.station, run.metrics = prep, station, metrics
    if station.excitation is not None:
        e = station.excitation
        clamp = "" if opts.excitation is None or e == opts.excitation else (
            f" (amplitude held to the fins' command limit, {e.amplitude_deg:g} deg)")
        err.print(f"excitation: {e.spec}{clamp}, {'alone' if opts.open_loop else 'added to the controller'}, "
                  "from the first tick with fresh data")
    # Human messages go to stderr, so they never spoil --json on stdout.
    if opts.announce_default_link:
        err.print("no --link given: using the simulated board (--link sim)")
    meta = run_meta(opts, prep.clock)
    fox: FoxgloveServer | None = None
    mav: MavlinkServer | None = None
    pad: GamepadReader | None = None
    tunes = TuneRequests()
    try:
        pad = start_gamepad(opts.gamepad, err) if opts.gamepad is not None else None
        if opts.foxglove is not None:  # bound before the link opens: a port in use ends the run before anything moves
            fox = start_foxglove(opts, meta, station, prep.clock, err)
        if opts.mavlink is not None:
            mav = start_mavlink(opts, station, prep.clock, tunes, err)
        prep.link.open()
    except BaseException:
        for resource in (fox, mav, pad, gps):
            if resource is not None:
                resource.close()
        raise
    log: CsvLog | None = None
    mcap: McapRecorder | None = None
    try:
        check_packet_size(prep.link, cfg)
        period_s = station.period_s
        log = (CsvLog(opts.log_path, meta, guard=deadline_guard(prep.clock, period_s=period_s))
               if opts.log_path else None)
        if opts.mcap_path is not None:
            from hpsctl.log.mcap_writer import McapRecorder
            from hpsctl.log.topics import start_ns_of

            mcap = McapRecorder(opts.mcap_path, config=cfg, calibration=opts.calibration, start_ns=start_ns_of(meta),
                                meta=meta, guard=deadline_guard(prep.clock, period_s=period_s))
    except HpsctlError:
        prep.link.close()
        for opened in (log, fox, mav, pad, gps):
            if opened is not None:
                opened.close()
        raise
    run.log, run.mcap, run.fox, run.mav, run.gps = log, mcap, fox, mav, gps
    err.print(f"[dim]link: {prep.link.description}[/]")
    sinks: list[CsvLog | RowSink] = [sink for sink in (log, mcap, fox, mav) if sink is not None]
    if len(sinks) > 1:
        from hpsctl.log.mcap_writer import Tee

        sinks = [Tee(*sinks)]
    loop = ControlLoop(station=station, link=prep.link, clock=prep.clock, metrics=metrics,
                       log=sinks[0] if sinks else None, truth=prep.truth, pilot=pad,
                       vehicle=prep.vehicle, event_sources=() if gps is None else (gps,), tunes=tunes)
    run.loop = loop
    if gps is not None:
        gps.start()
        err.print(f"gps: reading NMEA from {gps.port}")
    stop = threading.Event()
    thread = threading.Thread(target=loop.run, args=(opts.duration_s, stop), name="control-loop",
                              daemon=True)
    run.wall_start = time.monotonic()
    # A thread that wants the GIL waits up to the switch interval (5 ms by
    # default) while another holds it; drawing the dashboard would then make
    # ticks 3.6 ms late at p99; at 0.1 ms, under 0.6 ms (benchmarks/loop_lateness.py).
    switch_interval = sys.getswitchinterval()
    sys.setswitchinterval(min(switch_interval, 0.0001))
    thread.start()
    watch = OutputWatch((log, mcap), err)

    def view() -> View:
        watch.check(loop.snapshot.t_s)  # the main thread's every wake-up: a stopped log is said within 0.1 s
        return dashboard_view(loop, link=prep.link, log=log, speed_keys=keys.active, gps=gps)

    def on_key(ch: str) -> None:
        if ch in "+=":
            loop.request_speed(loop.speed_m_s + SPEED_STEP_M_S)
        elif ch in "-_":
            loop.request_speed(loop.speed_m_s - SPEED_STEP_M_S)

    keys = KeyReader(on_key)

    try:
        with keys:  # the terminal is restored before anything else is printed
            if opts.dashboard and err.is_terminal:
                from rich.live import Live

                with Live(render(view()), console=err, refresh_per_second=DASHBOARD_HZ,
                          transient=False) as live:
                    while not loop.finished.wait(1.0 / DASHBOARD_HZ):
                        live.update(render(view()))
                    closed = loop.close_result  # the last frame: a normal end's neutral fins are no alarm
                    live.update(render(replace(view(), ended=closed is not None and closed.acknowledged)))
            else:
                next_line = time.monotonic() + 1.0
                while not loop.finished.wait(0.05):
                    watch.check(loop.snapshot.t_s)
                    if time.monotonic() >= next_line:
                        print(status_line(view()), file=sys.stderr, flush=True)
                        next_line += 1.0
    except KeyboardInterrupt:
        run.interrupted = True
        stop.set()
        loop.finished.wait(5.0)
    finally:
        with uninterrupted():  # a second Ctrl-C must not cut the log short
            stop.set()
            thread.join(timeout=5.0)
            sys.setswitchinterval(switch_interval)
            prep.link.close()
            if pad is not None:
                pad.close()
            if gps is not None:
                gps.close()
            if log:
                log.close()
            if mcap:
                mcap.close()
            if fox:
                fox.close()
            if mav:
                mav.close()
    watch.check(loop.snapshot.t_s)  # one that stopped in the last moments, or at close
    closed = loop.close_result
    if closed is not None:
        err.print(closed.text)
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
                              f"{NO_BOARD_HINTS[opts.link.kind]}")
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
    log, mcap, fox, gps = run.log, run.mcap, run.fox, run.gps
    summary.update({
        "link": opts.link.kind,
        "scenario": opts.link.scenario if opts.link.kind == "sim" else None,
        "controller": "open-loop" if opts.open_loop else cfg.control.controller,
        "excitation": None if station.excitation is None else station.excitation.spec,
        "speed_m_s": station.speed_m_s,
        "true_speed_end_m_s": None if prep.vehicle is None else round(prep.vehicle.true_speed_m_s, 4),
        "interrupted": run.interrupted,
        "wall_time_s": round(time.monotonic() - run.wall_start, 3),
        "log": str(log.path) if log else None,
        "log_rows": log.rows if log else 0,
        "log_rows_lost": log.rows_lost if log else 0,
        "log_error": None if log is None else log.error,
        "log_complete": (log is None or log.error is None) and (mcap is None or mcap.error is None),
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
    station, log, mcap, fox, gps = run.station, run.log, run.mcap, run.fox, run.gps
    assert station is not None
    if gps is not None:
        c = gps.counts
        bad = f", {c.bad_lines} bad line(s) skipped (last: {c.last_bad})" if c.bad_lines else ""
        err.print(f"gps: {c.fixes} fixes from {gps.port}{bad}")
    rtt = summary.get("rtt_p50_ms")
    if rtt is not None and rtt > SLOW_LINK_MS and opts.link.kind != "sim":
        err.print(f"[yellow]note:[/] commands took {rtt:.0f} ms round trip (p50). The default gains assume about "
                  f"20 ms of loop delay; gains for this link: hpsctl analyze --suggest "
                  f"--set sim.link_latency_ms={rtt / 2:.0f}")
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
    if not opts.json:
        out.print(summary_table(summary))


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



