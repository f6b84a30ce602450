"""The fixed-rate control loop: its own thread, absolute deadlines, no drift.

Each tick drains the link, feeds every frame to the station, runs the
controller once on the freshest estimate and sends the command. Deadlines
are k*period from the start, so lateness does not accumulate; after an
overrun the missed ticks are skipped, not caught up. The clock is injected:
on the simulated clock the same loop runs as fast as the CPU allows.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from typing import Protocol

from .clock import Clock
from .links.base import Link
from .log import CsvLog
from .metrics import RunMetrics
from .protocol import Hello, ImuSample
from .station import Received, Station, Tick, check_key, speed_event, speed_input


class Truth(Protocol):
    """What only a simulated board knows: the true roll."""

    def truth(self, sample: ImuSample) -> float | None: ...

    @property
    def true_roll_deg(self) -> float: ...


def _imu_row(t: float, r: Received, truth: Truth | None) -> list[tuple[object, ...]]:
    rows: list[tuple[object, ...]] = []
    for e in r.estimates:
        s = e.sample
        rows.append((t, "imu", s.t_us, s.seq, s.ax, s.ay, s.az, s.gx, s.gy, s.gz,
                     e.roll_deg, e.rate_dps, None, None, None, None, None,
                     truth.truth(s) if truth else None, None))
    return rows


class ControlLoop:
    def __init__(self, station: Station, link: Link, clock: Clock, metrics: RunMetrics,
                 log: CsvLog | None = None, truth: Truth | None = None,
                 raw_frames: Callable[[bytes, float], None] | None = None) -> None:
        self.station = station
        self.link = link
        self.clock = clock
        self.metrics = metrics
        self.log = log
        self.truth = truth
        self.raw_frames = raw_frames
        self.period_s = station.period_s
        self.last_tick: Tick | None = None
        self.finished = threading.Event()
        self.error: BaseException | None = None
        self._speed_request: float | None = None  # the latest input, set by request_speed
        self._speed_applied: float | None = None

    def request_speed(self, speed_m_s: float) -> float:
        """A pilot or telemetry speed input, from any thread; the next tick applies and logs it.

        The request is the latest value, never cleared by the loop, so a
        request made while a tick runs is applied at the next one, not lost.
        """
        v = speed_input(speed_m_s)
        self._speed_request = v  # one reference assignment: safe across threads
        return v

    @property
    def speed_m_s(self) -> float:
        """The speed the gains are scheduled for, counting a request not applied yet."""
        pending = self._speed_request
        return self.station.speed_m_s if pending is None else pending

    def _event(self, t: float, text: str) -> None:
        if self.log:
            self.log.write((t, "event") + (None,) * 16 + (text,))

    def run(self, duration_s: float | None, stop: threading.Event) -> None:
        try:
            self._run(duration_s, stop)
        except BaseException as e:  # reported by the caller, which owns the terminal
            self.error = e
        finally:
            self.finished.set()

    def _run(self, duration_s: float | None, stop: threading.Event) -> None:
        clock, station, link, log, metrics = self.clock, self.station, self.link, self.log, self.metrics
        truth = self.truth
        period = self.period_s
        start = clock.now()
        k = 0
        n_ticks = None if duration_s is None else max(1, round(duration_s / period))
        was_stale = True
        station.max_frame_bytes = link.max_frame_bytes
        while not stop.is_set() and (n_ticks is None or k < n_ticks):
            deadline = start + k * period
            clock.sleep_until(deadline)
            t = clock.now()
            lateness = t - deadline
            speed = self._speed_request
            if speed is not None and speed != self._speed_applied:
                self._speed_applied = speed
                station.set_speed_m_s(speed)
                self._event(t, speed_event(speed, station.gain_scale))
            for ev in link.take_events():
                if ev.kind == "up":
                    station.max_frame_bytes = link.max_frame_bytes  # a BLE reconnect may bring another MTU
                    if ev.outage_s is not None:
                        station.health.reconnects += 1
                        station.health.outages_s.append(ev.outage_s)
                self._event(t, ev.text)
            for arrived, raw in link.poll():
                r = station.receive(raw, t, arrived)
                if r.kind == "imu":
                    for e in r.estimates:
                        metrics.on_estimate(e.roll_deg, truth.truth(e.sample) if truth else None)
                    if log:
                        for row in _imu_row(t, r, truth):
                            log.write(row)
                elif log is not None:
                    if r.kind in ("hello", "status"):
                        log.write((t, r.kind) + (None,) * 16 + (raw.hex(),))
                    elif r.kind == "error" and r.error is not None:
                        self._event(t, f"bad frame: {r.error}")
                if r.kind == "hello" and isinstance(r.frame, Hello):
                    check_key(r.frame, station.key)
            station.health.resyncs = link.resyncs
            tick = station.tick(t)
            for frame in tick.frames:
                link.send(frame)
            compute = clock.now() - t
            true_roll = truth.true_roll_deg if truth else None
            metrics.on_tick(tick, lateness, compute, true_roll)
            stale = tick.state in ("stale", "waiting")
            if stale != was_stale:
                self._event(t, "data stale: fins neutral" if stale else "data fresh: control on")
                was_stale = stale
            if log:
                known = not math.isnan(tick.roll_deg)
                log.write((t, "cmd", None, tick.command_seq, None, None, None, None, None, None,
                           tick.roll_deg if known else None, tick.rate_dps if known else None,
                           tick.rate_setpoint_dps, tick.delta_deg,
                           tick.port_deg, tick.starboard_deg, tick.state, true_roll, None))
            self.last_tick = tick
            k += 1
            # A deadline whose whole period has already passed is skipped; a tick
            # that is merely late runs at once and its lateness is recorded.
            skip = int((clock.now() - (start + k * period)) // period)
            if skip > 0:
                metrics.skipped_ticks += skip
                k += skip
