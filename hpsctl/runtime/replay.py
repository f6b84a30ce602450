"""Replay: the station fed from a log instead of a link.

Every sample, HELLO and STATUS goes to the same `Station` methods the live
loop calls, at the tick time it was processed, and every logged command row
is a `Station.tick`. With the config recorded in the log the replayed fin
commands are the logged ones, bit for bit; with other settings (a what-if)
they show what that controller would have commanded *on the same recorded
motion*: the vehicle's response to the new commands is not simulated.
"""

from __future__ import annotations

import gc
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

from hpsctl.core import protocol as p
from hpsctl.core.config import Config
from hpsctl.core.errors import HpsctlError
from hpsctl.core.excitation import Excitation
from hpsctl.core.gps import GpsFix, gps_from_event
from hpsctl.core.imu import DEG, Calibration
from hpsctl.core.metrics import ReplayFeed, RunMetrics, scored_band_deg
from hpsctl.core.pilot import pilot_from_event
from hpsctl.core.station import ControlState, Estimate, Station, Tick, speed_from_event
from hpsctl.core.track import DeadReckoner, Track, TrackBound
from hpsctl.core.tuning import tune_from_event
from hpsctl.log.rows import (
    CmdRow,
    EventRow,
    HelloRow,
    ImuRow,
    LogRow,
    ReadRow,
    StatusRow,
    bad_frames_in,
    command_row,
    event_row,
    hello_row,
    sample_row,
    status_row,
)

__all__ = ["ReplayResult", "Trace", "replay", "what_if"]

COMPARED = ("roll_mean_deg", "roll_rms_deg", "roll_max_abs_deg", "time_outside_deadband_s", "fin_effort_deg_s",
            "fin_travel_deg", "saturated_s")


@dataclass
class Trace:
    """What a plot needs, sampled at the ticks."""

    t_s: list[float] = field(default_factory=list)
    roll_deg: list[float] = field(default_factory=list)
    true_roll_deg: list[float] = field(default_factory=list)
    rate_dps: list[float] = field(default_factory=list)
    rate_setpoint_dps: list[float] = field(default_factory=list)
    port_deg: list[float] = field(default_factory=list)
    starboard_deg: list[float] = field(default_factory=list)
    logged_port_deg: list[float] = field(default_factory=list)
    events: list[tuple[float, str]] = field(default_factory=list)


@dataclass
class ReplayResult:
    summary: dict[str, Any]
    logged: dict[str, Any] | None
    trace: Trace
    rows: list[LogRow]  # kept on request: the rows a live run would have written
    track: Track | None = None


def _logged_tick(row: CmdRow) -> Tick:
    t, port, stbd, roll, rate, sp, state = row[:7]
    return Tick(t_s=t, state=ControlState(state) if state else ControlState.WAITING,
                roll_deg=math.nan if roll is None else roll, rate_dps=math.nan if rate is None else rate,
                rate_setpoint_dps=sp or 0.0, delta_deg=0.5 * (port - stbd), port_deg=port, starboard_deg=stbd,
                command_seq=None, frames=())


def _ticks_for(rows: Iterator[ReadRow], period_s: float) -> Iterator[ReadRow]:
    """For captures without command rows: a tick at each period, after the samples up to it."""
    t_next = 0.0
    for row in rows:
        while type(row) is ImuRow and row.t_s > t_next + 1e-9:
            yield CmdRow(t_next, 0.0, 0.0)
            t_next += period_s
        yield row
    yield CmdRow(t_next, 0.0, 0.0)


def replay(rows: Iterator[ReadRow], config: Config, *, calibration: Calibration | None = None,
           open_loop: bool = False, keyed: bool = False, has_commands: bool = True, disturbance_at_s: float = 0.0,
           keep_rows: bool = False, keep_trace: bool = False, compare: bool = False, track: bool = False,
           progress: Callable[[], None] | None = None, excitation: Excitation | None = None,
           free_roll: bool = True) -> ReplayResult:
    """Feed log rows (see hpsctl.log.reader) to a station; `compare` also scores the logged commands, `track`
    dead-reckons the path (hpsctl.core.track).

    `keyed`: the run had a link key (its log holds none), so its sessions opened in two steps;
    `excitation`: the run's --excite, recomputed from the tick times as the live station did;
    `free_roll`: an open-loop, unexcited log's summary fits the hull's free roll (seconds of CPU on a long log),
    as the live run's did.
    """
    station = Station(config, calibration, open_loop=open_loop, keyed=keyed, excitation=excitation, sends=False)
    r = _Replay(station, config, disturbance_at_s=disturbance_at_s, has_commands=has_commands, compare=compare,
                keep_rows=keep_rows, keep_trace=keep_trace, track=track, excited=excitation is not None,
                free_roll=free_roll)
    handlers: dict[type, Callable[[Any], None]] = {HelloRow: r.hello, StatusRow: r.status, EventRow: r.event}
    # the rows of nearly every tick, tested first; with nothing to keep or compare, straight to the compiled feed
    imu: Callable[[ImuRow], object] = r.imu if r.extras else r.feed.sample
    command: Callable[[CmdRow], object] = r.command if r.extras else r.feed.command
    stream = rows if has_commands else _ticks_for(rows, station.period_s)
    collecting = gc.isenabled()
    # The rows (untracked, but counted) and the records each makes (in no cycle) would start collections that find
    # nothing: 2 % of a compiled replay's instructions.
    gc.disable()
    try:
        for n, row in enumerate(stream, 1):
            if progress is not None and n & 4095 == 0:
                progress()
            if type(row) is ImuRow:
                imu(row)
            elif type(row) is CmdRow:
                command(row)
            else:
                handlers[type(row)](row)
    finally:
        if collecting:
            gc.enable()
    return r.result()


class _Replay:
    """One replay's state: the station, the metrics of the replayed (and the logged) commands, what is kept."""

    def __init__(self, station: Station, config: Config, *, disturbance_at_s: float, has_commands: bool,
                 compare: bool, keep_rows: bool, keep_trace: bool, track: bool, excited: bool,
                 free_roll: bool) -> None:
        self.station, self.config = station, config
        deadband, limit = scored_band_deg(config.control), station.mixer.delta_limit_deg
        self.metrics = RunMetrics(station.period_s, deadband, limit, disturbance_at_s, timing=False,
                                  free_roll=free_roll and station.open_loop and not excited)
        self.logged = (RunMetrics(station.period_s, deadband, limit, disturbance_at_s, timing=False)
                       if has_commands and compare else None)
        self.has_commands, self.keep_rows, self.keep_trace, self.track = has_commands, keep_rows, keep_trace, track
        self.feed = ReplayFeed(station, self.metrics, compared=has_commands)
        self.extras = keep_rows or keep_trace or track or self.logged is not None  # more a row than the feed's
        self.trace = Trace()
        self.out: list[LogRow] = []
        self.crc_events = 0
        self.tunes_skipped = 0
        self.reckoner: DeadReckoner | None = None
        self.fixes: list[GpsFix] = []

    def imu(self, row: ImuRow) -> None:
        e = self.feed.sample(row)
        if e is None:
            return
        t, truth = row.t_s, row.true_roll_deg
        if self.track:
            self._reckon(t, e)
        if self.keep_rows:
            self.out.append(sample_row(t, e.sample, roll_deg=e.roll_deg, rate_dps=e.rate_dps, true_roll_deg=truth))

    def _reckon(self, t: float, e: Estimate) -> None:
        station, config = self.station, self.config
        reckoner = self.reckoner
        if reckoner is None:  # after the HELLO: whether the calibration applies is known
            reckoner = self.reckoner = DeadReckoner(
                TrackBound.for_config(config.track, calibrated=station.calibration_applied),
                config.mounting.lever_arm_m, calibrated=station.calibration_applied)
        reckoner.update(t_us=e.sample.t_us, host_t_s=t, rate_rad_s=station.vehicle_rate_rad_s(e.sample),
                        roll_rad=e.roll_deg * DEG, speed_m_s=station.speed_m_s)

    def command(self, row: CmdRow) -> None:
        tick = self.feed.command(row)
        t, truth = row.t_s, row.true_roll_deg
        if self.reckoner is not None and row.true_pose is not None:
            self.reckoner.on_truth(t, row.true_pose)
        if self.logged is not None:
            self.logged.on_tick(_logged_tick(row), 0.0, 0.0, truth)
        if self.keep_rows:
            self.out.append(command_row(t, tick, truth, row.true_pose))
        if self.keep_trace:
            tr = self.trace
            tr.t_s.append(t)
            tr.roll_deg.append(tick.roll_deg)
            tr.true_roll_deg.append(math.nan if truth is None else truth)
            tr.rate_dps.append(tick.rate_dps)
            tr.rate_setpoint_dps.append(tick.rate_setpoint_dps)
            tr.port_deg.append(tick.port_deg)
            tr.starboard_deg.append(tick.starboard_deg)
            tr.logged_port_deg.append(row.port_deg if self.has_commands else math.nan)

    def hello(self, row: HelloRow) -> None:
        self.station.apply_hello(row.hello, row.verdict, row.t_s)
        if self.keep_rows:
            self.out.append(hello_row(row.t_s, p.encode(row.hello), row.verdict))

    def status(self, row: StatusRow) -> None:
        self.station.on_status(row.status, row.t_s)
        if self.keep_rows:
            self.out.append(status_row(row.t_s, p.encode(row.status)))

    def event(self, row: EventRow) -> None:
        """An event row: kept, and the inputs it records applied at the tick the run applied them."""
        text, station = row.text, self.station
        if self.keep_rows:
            self.out.append(event_row(row.t_s, text))
        if text.startswith("bad frame: crc"):
            self.crc_events += bad_frames_in(text)
        speed = speed_from_event(text)
        if speed is not None:  # a speed input during the run: schedule the gains as it did
            station.set_speed_m_s(speed)
        tuned = tune_from_event(text)
        if tuned is not None:  # a ground station's gain change
            try:
                station.tune(*tuned)
            except HpsctlError:  # a what-if with another controller: that gain is not its own
                self.tunes_skipped += 1
        pilot = pilot_from_event(text)
        if pilot is not None:  # the gamepad's
            station.set_pilot(pilot)
        elif self.track:
            fix = gps_from_event(text)
            if fix is not None:
                self.fixes.append(fix)
        if self.keep_trace:
            self.trace.events.append((row.t_s, text))

    def result(self) -> ReplayResult:
        station = self.station
        summary = self.metrics.summary()
        health = station.health.summary(station.health.last_frame_s or 0.0)
        summary.update({"lost_samples": health["lost_samples"], "loss_pct": health["loss_pct"],
                        "duplicates": health["duplicates"], "reordered": health["reordered"],
                        "crc_errors": self.crc_events, "estimator_gaps": station.estimator.gaps})
        summary["max_command_diff_deg"] = self.feed.max_diff_deg if self.has_commands else None
        summary["tunes_not_applied"] = self.tunes_skipped
        summary["loop_lateness_p99_ms"] = None  # a replay has no wall clock to be late on
        summary["loop_compute_p50_ms"] = None
        logged_summary = self.logged.summary() if self.logged is not None else None
        reckoner = self.reckoner
        tracked = reckoner.track if reckoner is not None else Track(calibrated=station.calibration_applied)
        tracked.gps = self.fixes
        return ReplayResult(summary, logged_summary, self.trace, self.out, tracked if self.track else None)


def what_if(logged: dict[str, Any], replayed: dict[str, Any]) -> dict[str, dict[str, float | None]]:
    """Logged against replayed, for the metrics a what-if changes."""
    out: dict[str, dict[str, float | None]] = {}
    for key in COMPARED:
        a, b = logged.get(key), replayed.get(key)
        out[key] = {"logged": a, "replayed": b, "change": None if a is None or b is None else b - a}
    return out
