"""The fixed-rate control loop: its own thread, absolute deadlines, no drift.

Each tick drains the link, feeds every frame to the station, runs the
controller once on the freshest estimate and sends the command. Deadlines
are k*period from the start, so lateness does not accumulate; after an
overrun the missed ticks are skipped, not caught up. The clock is injected:
on the simulated clock the same loop runs as fast as the CPU allows.

However the loop ends (its duration, a stop request, an error), it then
closes the session: CLOSE every tick until the board's STATUS acknowledges
neutral fins, for at most CLOSE_WAIT_S.
"""

from __future__ import annotations

import copy
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from hpsctl.core import protocol as p
from hpsctl.core.errors import HpsctlError
from hpsctl.core.health import HealthSnapshot
from hpsctl.core.metrics import RunMetrics
from hpsctl.core.pilot import PadReading, PilotInput, pilot_event
from hpsctl.core.pilot import start as pilot_start
from hpsctl.core.pilot import step as pilot_step
from hpsctl.core.protocol import ImuSample
from hpsctl.core.screen import FrameScreen, ScreenView
from hpsctl.core.session import BoardLosses
from hpsctl.core.station import SPEED_RANGE_M_S, ControlState, Kind, Station, Tick, speed_event, speed_input
from hpsctl.core.track import Pose
from hpsctl.core.tuning import PARAMS, tune_refused_event
from hpsctl.links.base import Link
from hpsctl.log.rows import LogRow, bad_frames_event, command_row, event_row, hello_row, sample_row, status_row
from hpsctl.log.writer import CsvLog
from hpsctl.platform.clock import Clock

__all__ = [
    "CloseResult",
    "ControlLoop",
    "EventSource",
    "LoopSnapshot",
    "PilotSource",
    "RowSink",
    "SimulatedVehicle",
    "Truth",
    "TuneRequests",
]

CLOSE_WAIT_S = 0.3
# The dashboard redraws at 10 Hz of wall time; a snapshot costs two sorts of up to 2000 values, so it is
# timed on the wall clock: on the simulated clock (--fast) 0.1 s passes every few hundred microseconds.
PUBLISH_EVERY_S = 0.1
BAD_FRAMES_EVERY_S = 1.0  # bad and dropped frames are logged as one row per kind per this much loop time
SPEED_LOG_STEP_M_S = 0.01  # the simulated speed log's resolution: 2 % of the thesis's 0.5 m/s


class Truth(Protocol):
    """What only a simulated board knows: the true roll, and where the vehicle is."""

    def truth(self, sample: ImuSample) -> float | None: ...

    @property
    def true_roll_deg(self) -> float: ...

    @property
    def true_pose(self) -> Pose: ...


@dataclass(frozen=True, slots=True, kw_only=True)
class LoopSnapshot:
    """What other threads (the dashboard) may know of a running loop: the loop's thread replaces it whole,
    and nothing in it is shared with the loop, whose own state those threads never read."""

    t_s: float
    tick: Tick | None
    health: HealthSnapshot
    status: p.Status | None
    board_refused: int
    board_crc_drops: int
    board_losses: BoardLosses  # a copy: the loop's own goes on changing
    speed_m_s: float
    gain_scale: float
    lateness_p99_ms: float | None
    skipped_ticks: int = 0
    hello_refusal: str | None = None  # the session's refusal_text while no board session is open
    hello_seen: bool = False
    pilot: PilotInput | None = None  # with a gamepad
    pad: PadReading | None = None


class PilotSource(Protocol):
    """The gamepad reader: its latest reading, replaced whole by its own thread."""

    @property
    def reading(self) -> PadReading: ...


class SimulatedVehicle(Protocol):
    """The simulator's hull, which the pilot drives beside the station (SimLink.set_pilot)."""

    def set_pilot(self, pilot: PilotInput) -> None: ...

    @property
    def true_speed_m_s(self) -> float: ...


class RowSink(Protocol):
    def write(self, row: LogRow) -> None: ...


class EventSource(Protocol):
    """Something beside the board whose findings the log keeps at the tick they arrive (a GPS)."""

    def take_events(self) -> list[str]: ...


@dataclass(frozen=True, slots=True, kw_only=True)
class CloseResult:
    """How the session ended, for the summary: were the fins left neutral, and who says so."""

    sent: bool  # a CLOSE went out (False: this boot of the board was never commanded by this run)
    acknowledged: bool
    after_ms: float | None  # from the first CLOSE to the acknowledging STATUS
    commanded_before: bool = False  # commands went to an earlier boot of the board in this run

    @property
    def text(self) -> str:
        if not self.sent and self.commanded_before:
            return ("fins neutral: the board restarted and this run never commanded its new boot, which starts "
                    "with neutral fins")
        if not self.sent:
            return "fins neutral: no command was ever sent"
        if self.acknowledged:
            return f"fins neutral: acknowledged by the board in {self.after_ms:.0f} ms"
        return (f"fins: the board did not acknowledge neutral within {CLOSE_WAIT_S * 1e3:.0f} ms; its failsafe "
                "centres them once commands stop")


class TuneRequests:
    """Gain changes asked for on another thread (a MAVLink ground station's PARAM_SET); only the loop takes them,
    at the start of a tick, so each is applied, logged and replayed at one tick."""

    def __init__(self) -> None:
        self._queue: deque[tuple[str, float]] = deque()  # append and popleft are atomic: no lock

    def put(self, key: str, value: float) -> None:
        self._queue.append((key, value))

    def __bool__(self) -> bool:
        return bool(self._queue)

    def take(self) -> list[tuple[str, float]]:
        out = []
        while True:
            try:
                out.append(self._queue.popleft())
            except IndexError:
                return out


_IMU = Kind.IMU  # a module name: CPython 3.11 looks an enum member up through a descriptor, ~0.1 us a frame
_STALE, _WAITING = ControlState.STALE, ControlState.WAITING  # likewise, every tick


class ControlLoop:
    def __init__(self, *, station: Station, link: Link, clock: Clock, metrics: RunMetrics,
                 log: CsvLog | RowSink | None = None, truth: Truth | None = None,
                 check_control: bool = True, raw_frames: Callable[[bytes, float], None] | None = None,
                 pilot: PilotSource | None = None, vehicle: SimulatedVehicle | None = None,
                 event_sources: tuple[EventSource, ...] = (), tunes: TuneRequests | None = None,
                 refuse_foreign_calibration: bool = True) -> None:
        """`check_control`: end the run, naming why, when the board applies no command for 5 s; `tunes`: gain
        changes from another thread (a MAVLink ground station's), applied at the next tick;
        `refuse_foreign_calibration`: end the run at the HELLO of a board the calibration was not made on, before
        any command that is not neutral."""
        self.refuse_foreign_calibration = refuse_foreign_calibration
        self.station = station
        self.link = link
        self.clock = clock
        self.metrics = metrics
        self.log = log
        self.truth = truth
        self.check_control = check_control
        self.raw_frames = raw_frames
        self.pilot = pilot
        self.vehicle = vehicle
        self._pilot = pilot_start(station.pilot.speed_m_s)
        self._pad: PadReading | None = None
        self._pad_name = ""
        self.event_sources = event_sources
        self.period_s = station.period_s
        self.last_tick: Tick | None = None
        self.finished = threading.Event()
        self.error: BaseException | None = None
        self.close_result: CloseResult | None = None
        self._speed_request: float | None = None  # the latest input, set by request_speed
        self._speed_applied: float | None = None
        self.tunes = tunes
        self._speed_logged = speed_input(station.config.vehicle.speed_m_s)  # what the station starts on
        self._speed_steps: int | None = None  # the simulated hull's speed log's last reading, in its steps
        self._refused_logged = 0
        self._was_stale = True  # the last tick's: stale or waiting (an event when that changes)
        self._resyncs: int | None = None  # the link's resyncs the station last took
        screen = getattr(link, "screen", None)  # a link that screens frames on its own thread (links.base.Mailbox)
        self._screen = screen if isinstance(screen, FrameScreen) else None
        self._screen_for: tuple[int | None, int] | None = None
        self._screen_logged = dict.fromkeys(self._screen.dropped, 0) if self._screen else {}
        self._bad: dict[str, tuple[int, str]] = {}  # kind -> (count, last text) since the last row
        self._bad_logged_s = -math.inf
        self.snapshot = self._snapshot(clock.now())
        self._published_s = -math.inf

    def request_speed(self, speed_m_s: float) -> float:
        """A pilot or telemetry speed input, from any thread; the next tick applies and logs it.

        The request is the latest value, never cleared by the loop, so a
        request made while a tick runs is applied at the next one, not lost.
        """
        v = speed_input(speed_m_s)
        self._speed_request = v  # one reference assignment: safe across threads
        return v

    def _apply_tunes(self, t: float, tunes: TuneRequests) -> None:
        for key, value in tunes.take():
            try:
                self._event(t, self.station.tune(key, value))
            except HpsctlError as e:
                param = next((p.param_id for p in PARAMS if p.key == key), key)
                self._event(t, tune_refused_event(param, str(e)))

    def _read_speed_log(self, true_speed_m_s: float) -> None:
        """The simulated hull's speed log (a paddle wheel, or the pilot calling the pace): its water speed to
        SPEED_LOG_STEP_M_S becomes the speed input each time it moves a step, so the gains are scheduled on
        the speed the plant has and the log records it (replay applies it at the same tick)."""
        steps = round(true_speed_m_s / SPEED_LOG_STEP_M_S)  # read once a tick, moving a step in seconds:
        if steps == self._speed_steps:  # formatted (speed_input, ~3 us) only when the reading moves a step
            return
        self._speed_steps = steps
        v = speed_input(steps * SPEED_LOG_STEP_M_S)
        if v != self._speed_logged:
            self._speed_logged = v
            self._speed_request = v

    @property
    def speed_m_s(self) -> float:
        """The speed the gains are scheduled for, counting a request not applied yet."""
        pending = self._speed_request
        return self.snapshot.speed_m_s if pending is None else pending

    def _snapshot(self, t: float) -> LoopSnapshot:
        station = self.station
        return LoopSnapshot(t_s=t, tick=self.last_tick, health=station.health.snapshot(t), status=station.status,
                            board_refused=station.session.board_refused,
                            board_crc_drops=station.session.board_crc_drops,
                            board_losses=copy.copy(station.session.losses), speed_m_s=station.speed_m_s,
                            gain_scale=station.gain_scale, lateness_p99_ms=self.metrics.recent_lateness_p99_ms(),
                            skipped_ticks=self.metrics.skipped_ticks,
                            hello_refusal=None if station.session.may_command else station.session.refusal_text(),
                            hello_seen=station.session.first_hello_s is not None,
                            pilot=station.pilot if self.pilot is not None else None, pad=self._pad)

    def _publish(self, t: float, *, force: bool = False) -> None:
        wall = time.monotonic()
        if force or wall - self._published_s >= PUBLISH_EVERY_S:
            self._published_s = wall
            self.snapshot = self._snapshot(t)  # one reference assignment: readers see the old or the new one

    def _event(self, t: float, text: str) -> None:
        if self.log:
            self.log.write(event_row(t, text))

    def _pilot_tick(self, t: float, source: PilotSource) -> None:
        """The gamepad's latest reading into pilot inputs; each new input is logged, and replay applies it at
        this same tick."""
        pad = source.reading
        if pad is self._pad:
            return
        self._pad = pad
        if pad.connected != self._pilot.connected:
            if pad.connected:
                self._pad_name = pad.name
            self._event(t, f"gamepad connected: {pad.name}" if pad.connected
                        else f"gamepad disconnected ({self._pad_name}): pilot inputs neutral")
        station = self.station
        self._pilot = pilot_step(self._pilot, pad, station.config.pilot, speed_range_m_s=SPEED_RANGE_M_S)
        pilot = self._pilot.input
        if pilot != station.pilot:
            station.set_pilot(pilot)
            if self.vehicle is not None:
                self.vehicle.set_pilot(station.pilot)  # as the station took it: numbers in range
            self._event(t, pilot_event(pilot))

    def run(self, duration_s: float | None, stop: threading.Event) -> None:
        try:
            self._run(duration_s, stop)
        except BaseException as e:  # reported by the caller, which owns the terminal
            self.error = e
        finally:
            idle = getattr(self.link, "loop_idle", None)
            if isinstance(idle, threading.Event):
                idle.set()  # a tick that raised: the reader must read the CLOSE's acknowledgement
            try:
                self._close()
            except BaseException as e:  # a link that died on the way out: the board's failsafe remains
                if self.error is None:
                    self.error = e
            try:
                t = self.clock.now()
                self._log_bad_frames(t, force=True)
                self._publish(t, force=True)
            finally:
                self.finished.set()

    def _drain(self, t: float) -> None:
        station, log, metrics, truth = self.station, self.log, self.metrics, self.truth
        for ev in self.link.take_events():
            if ev.kind == "failed":  # the link's reader thread died: no more frames will come
                self._event(t, ev.text)
                raise HpsctlError(ev.text)
            if ev.kind == "up":
                station.set_max_frame_bytes(self.link.max_frame_bytes)  # a BLE reconnect may bring another MTU
                station.on_link_up(ev.outage_s, t)
            self._event(t, ev.text)
        for arrived, raw in self.link.poll():
            r = station.receive(raw, t, arrived)
            kind = r.kind
            if kind is _IMU:
                for e in r.estimates:
                    true_deg = truth.truth(e.sample) if truth else None  # looked up once, for both
                    metrics.on_estimate(e, true_deg)
                    if log:
                        log.write(sample_row(t, e.sample, roll_deg=e.roll_deg, rate_dps=e.rate_dps,
                                             true_roll_deg=true_deg))
            elif log is None:
                continue
            elif kind is Kind.STATUS:
                log.write(status_row(t, raw))
            elif kind is Kind.HELLO:
                assert r.verdict is not None and isinstance(r.frame, p.Hello)
                log.write(hello_row(t, raw, r.verdict))
                if r.verdict.new_board:
                    h = r.frame
                    source = "random" if h.flags & p.HelloFlag.NONCE_RANDOM else "boot counter"
                    self._event(t, f"board session {station.session.sessions}: nonce {h.session_nonce:#010x} "
                                   f"({source}), reset cause {p.reset_cause_text(h.reset_cause)}, "
                                   f"counter from {h.last_counter}")
            elif kind is Kind.ERROR and r.error is not None:
                n, _ = self._bad.get(r.error.kind, (0, ""))
                self._bad[r.error.kind] = (n + 1, str(r.error))
            elif r.note:
                self._event(t, r.note)

    def _refuse_calibration(self, t: float) -> None:
        """Another board's offsets would be worse than none, and no offsets is not what was asked for."""
        station = self.station
        cal, hello = station.calibration, station.hello
        assert cal is not None and hello is not None and station.foreign_calibration_uid is not None
        made_on = station.foreign_calibration_uid
        text = (f"{cal.source or 'the calibration'} was made on board {made_on:#010x}, not on this one "
                f"({hello.board_uid:#010x}): run hpsctl calibrate for this board, or pass --no-calibration to run "
                "it uncalibrated")
        self._event(t, f"calibration refused: {text}")
        raise HpsctlError(text)

    def _publish_screen(self) -> None:
        """The session as the link's screen needs it, when its board session or challenge changed."""
        if self._screen is None:  # every tick: a link without a screen costs one test
            return
        session = self.station.session
        board = session.board
        nonce = None if board is None else board.hello.session_nonce
        if (nonce, session.challenge) == self._screen_for:
            return
        self._screen_for = (nonce, session.challenge)
        hello = None if board is None else board.hello
        self._screen.publish(ScreenView(key=session.key, nonce=nonce, t_us=0 if hello is None else hello.t_us,
                                        epoch=0 if hello is None else hello.epoch, challenge=session.challenge))

    def _log_bad_frames(self, t: float, *, force: bool = False) -> None:
        """One row per kind of bad or dropped frame per BAD_FRAMES_EVERY_S, with its count: a flood of them
        must not grow the log by a row a frame."""
        if not force and t - self._bad_logged_s < BAD_FRAMES_EVERY_S:
            return
        self._bad_logged_s = t
        for kind, (n, last) in self._bad.items():
            self._event(t, bad_frames_event(kind, n, last))
        self._bad.clear()
        screen = self._screen
        if screen is None:
            return
        counts = dict(screen.dropped)  # every kind is there from the start: the copy cannot race a new key
        for kind, n in counts.items():
            new = n - self._screen_logged[kind]
            if new:
                self._event(t, bad_frames_event(kind, new, screen.last_drop[kind], screened=True))
        self._screen_logged = counts
        self.station.health.screened = counts

    def _run(self, duration_s: float | None, stop: threading.Event) -> None:
        clock, station, link, metrics = self.clock, self.station, self.link, self.metrics
        period = self.period_s
        start = clock.now()
        k = 0
        n_ticks = None if duration_s is None else max(1, round(duration_s / period))
        self._was_stale = True
        station.set_max_frame_bytes(link.max_frame_bytes)
        self._publish_screen()
        idle = getattr(link, "loop_idle", None)  # links.base.Mailbox's
        if not isinstance(idle, threading.Event):
            idle = None
        while not stop.is_set() and (n_ticks is None or k < n_ticks):
            deadline = start + k * period
            clock.sleep_until(deadline)
            if idle is not None:
                idle.clear()  # the link's reader holds off until this tick is done
            t = clock.now()
            self._before_tick(t)
            tick = station.tick(t)
            for frame in tick.frames:
                link.send(frame)
            if self._screen is not None:  # these two tests here, not in their calls: every tick of a run
                self._publish_screen()
            if t - self._bad_logged_s >= BAD_FRAMES_EVERY_S:
                self._log_bad_frames(t)
            self._after_tick(t, tick, lateness_s=t - deadline, compute_s=clock.now() - t)
            if idle is not None:
                idle.set()
            k += 1
            # A deadline whose whole period has already passed is skipped; a tick
            # that is merely late runs at once and its lateness is recorded.
            now = clock.now()
            skip = int((now - (start + k * period)) // period)
            if skip > 0 and n_ticks is not None:
                skip = min(skip, n_ticks - k)  # the run's own ticks only: none past its end is skipped
            if skip > 0:
                for j in range(skip):  # each skipped tick counts in the lateness, as late as it now is
                    metrics.on_skipped(now - (start + (k + j) * period))
                k += skip

    def _before_tick(self, t: float) -> None:
        """What reaches the station between ticks, in order: speed, tunes, the pilot, the link's frames, events."""
        station = self.station
        if self.vehicle is not None:
            self._read_speed_log(self.vehicle.true_speed_m_s)
        speed = self._speed_request
        if speed is not None and speed != self._speed_applied:
            self._speed_applied = speed
            station.set_speed_m_s(speed)
            self._event(t, speed_event(speed, station.gain_scale))
        tunes = self.tunes
        if tunes is not None and tunes._queue:  # the deque itself: TuneRequests.__bool__ is a call every tick
            self._apply_tunes(t, tunes)
        if self.pilot is not None:
            self._pilot_tick(t, self.pilot)
        self._drain(t)
        if station.foreign_calibration_uid is not None and self.refuse_foreign_calibration:
            self._refuse_calibration(t)
        for source in self.event_sources:
            for text in source.take_events():
                self._event(t, text)
        resyncs = self.link.resyncs
        if resyncs != self._resyncs:  # station.set_link_resyncs's call only when the count moves
            self._resyncs = resyncs
            station.set_link_resyncs(resyncs)

    def _after_tick(self, t: float, tick: Tick, *, lateness_s: float, compute_s: float) -> None:
        """The tick measured, its events and row logged, its snapshot published; a run that cannot control ended."""
        truth, session = self.truth, self.station.session
        true_roll = truth.true_roll_deg if truth else None
        self.metrics.on_tick(tick, lateness_s, compute_s, true_roll)
        if tick.fault:
            self._event(t, tick.fault)
        state = tick.state
        stale = state is _STALE or state is _WAITING
        if stale != self._was_stale:
            self._event(t, "data stale: fins neutral" if stale else "data fresh: control on")
            self._was_stale = stale
        refused = session.board_refused
        if refused != self._refused_logged and session.status is not None:
            self._refused_logged = refused
            self._event(t, f"the board refused {refused} host frames so far (last: "
                           f"{session.status.refusal.name.lower()})")
        if self.log:
            self.log.write(command_row(t, tick, true_roll, truth.true_pose if truth else None))
        self.last_tick = tick
        if time.monotonic() - self._published_s >= PUBLISH_EVERY_S:  # _publish's test, without its call a tick
            self._publish(t, force=True)
        if self.check_control and session.last_applied_s is None:  # once a command is applied there is no cause
            cause = session.no_control_cause(t)
            if cause is not None:
                raise HpsctlError(f"no command was applied by the board in {t - (session.first_hello_s or 0):.0f} "
                                  f"s: {cause}")

    def _close(self) -> None:
        """CLOSE every period until the board acknowledges neutral fins, for at most CLOSE_WAIT_S."""
        clock, station, link, session = self.clock, self.station, self.link, self.station.session
        start = clock.now()
        try:
            first = station.close_frame(start)
        except HpsctlError:  # no counter left: the board's failsafe is all there is
            first = None
        if first is None:
            self.close_result = CloseResult(sent=False, acknowledged=False, after_ms=None,
                                            commanded_before=session.commands_sent > 0)
            return
        link.send(first)
        k = 1
        while not session.close_acknowledged:
            deadline = start + k * self.period_s
            if deadline - start > CLOSE_WAIT_S + 1e-9:
                break
            clock.sleep_until(deadline)
            t = clock.now()
            self._drain(t)
            if session.close_acknowledged:
                break
            frame = station.close_frame(t)
            if frame is not None:
                link.send(frame)
            k += 1
        acked = session.close_acked_s
        sent = session.close_sent_s
        after = None if acked is None or sent is None else round((acked - sent) * 1e3, 3)
        self.close_result = CloseResult(sent=True, acknowledged=acked is not None, after_ms=after)
        self._event(clock.now(), self.close_result.text)
