"""Run summary: how well roll was held, at what effort. Fed tick by tick."""

from __future__ import annotations

import math
from collections import deque
from typing import Any, ClassVar, Final

from hpsctl.core.config import ControlConfig
from hpsctl.core.health import percentile
from hpsctl.core.limits import clamp
from hpsctl.core.protocol import ImuSample
from hpsctl.core.station import ControlState, Estimate, Station, Tick
from hpsctl.core.track import Pose

__all__ = ["CommandRow", "Histogram", "ReplayFeed", "RunMetrics", "SampleRow", "scored_band_deg"]


def scored_band_deg(control: ControlConfig) -> float:
    """The band a run's figures (time outside it, the return into it) and its displays are judged by.

    The cascade's own band where it has one; with none (the default since 2026-12-24) the thesis's +-2 deg
    (control.thesis.dead_zone_deg), the tolerance its figures were always given against: a band of 0 would
    make every run "outside" and no return possible.
    """
    return control.deadband_deg if control.deadband_deg > 0.0 else control.thesis.dead_zone_deg

MOVING_DPS: Final = 2.0  # the estimate's tracking error counts while the roll rate is at least this
RECENT_TICKS = 1000  # the dashboard's lateness p99 is over this many ticks


class Histogram:
    """Percentiles of a run's durations (seconds) in fixed memory, however long the run.

    Bins are spaced by a factor of `RATIO` (1 %) from `FLOOR_S` (0.1 us) to
    `CEILING_S` (1000 s), about 2300 of them, and hold counts only; a
    percentile is the geometric middle of the bin that holds the nearest-rank
    value, clamped to the exact min and max seen. So it is within 0.5 % of
    the exact nearest-rank percentile (health.percentile over every value),
    or within 0.1 us of it below FLOOR_S (those count as 0). Count, min and
    max are exact.
    """

    # ClassVar: a compiled (mypyc) class makes plain class attributes instance defaults, which the class body
    # cannot read and a computed one is left unset by
    RATIO: ClassVar[float] = 1.01
    FLOOR_S: ClassVar[float] = 1e-7
    CEILING_S: ClassVar[float] = 1e3
    _LOG_RATIO: ClassVar[float] = math.log(RATIO)
    BINS: ClassVar[int] = math.ceil(math.log(CEILING_S / FLOOR_S) / _LOG_RATIO) + 1  # bin 0: below the floor

    def __init__(self) -> None:
        self.counts = [0] * (self.BINS + 1)  # the last: at or above the ceiling
        self.n = 0
        self.min = math.inf
        self.max = -math.inf

    def add(self, x: float) -> None:
        """Count one value (seconds) in its bin, and in the minimum and maximum."""
        self.n += 1
        if x < self.min:
            self.min = x
        if x > self.max:
            self.max = x
        if x < self.FLOOR_S:
            self.counts[0] += 1
        elif x >= self.CEILING_S:
            self.counts[-1] += 1
        else:
            self.counts[1 + int(math.log(x / self.FLOOR_S) / self._LOG_RATIO)] += 1

    def percentile(self, q: float) -> float | None:
        """Nearest-rank percentile, as health.percentile ranks it; None without data."""
        if not self.n:
            return None
        rank = max(0, min(self.n - 1, round(q / 100.0 * (self.n - 1))))
        k, seen = 0, self.counts[0]
        while seen <= rank:  # the bin that holds the value of that rank
            k += 1
            seen += self.counts[k]
        if k == 0:
            x = 0.0
        elif k == len(self.counts) - 1:
            x = self.max
        else:
            x = self.FLOOR_S * self.RATIO ** (k - 0.5)
        return clamp(x, self.min, self.max)


class RunMetrics:
    """Accumulates per-tick figures; `summary()` gives the keys `run --json` prints.

    Roll figures use the station's estimate (what a real run knows), or the
    true roll with `score_truth`; on the simulator the `true_*` and
    `estimate_rmse_deg` keys compare with truth.
    `return_time_s` is the time from the disturbance until roll last left
    the deadband; None if it is still outside at the end.
    """

    def __init__(self, period_s: float, deadband_deg: float, delta_limit_deg: float,
                 disturbance_at_s: float = 0.0, timing: bool = True, score_truth: bool = False,
                 free_roll: bool = False) -> None:
        self.timing = timing  # count per-tick lateness and compute (a replay has none)
        self.score_truth = score_truth  # roll figures from the true roll, when the simulator gives it
        # an open-loop run: keep the estimates, to fit the hull's free roll (hpsctl.core.free_roll) at the end
        self._free: tuple[list[float], list[float], list[float]] | None = ([], [], []) if free_roll else None
        self.period_s = period_s
        self.deadband_deg = deadband_deg
        self.delta_limit_deg = delta_limit_deg
        self.disturbance_at_s = disturbance_at_s
        self.ticks = 0
        self.samples = 0
        self._t0: float | None = None
        self._t_last = 0.0
        self._roll_sum = 0.0
        self._roll_sq = 0.0
        self._roll_n = 0
        self._roll_max = 0.0
        self._outside_s = 0.0
        self._effort = 0.0
        self._travel = 0.0
        self._last_delta: float | None = None
        self._saturated_s = 0.0
        self._last_outside_t: float | None = None
        self._inside_at_end = True
        self._err_sq = 0.0
        self._err_n = 0
        self._startup_err: float | None = None
        self._tracking_err = 0.0
        self._true_sq = 0.0
        self._true_n = 0
        self._true_max = 0.0
        self.lateness = Histogram()  # whole-run percentiles in fixed memory (a run may last days)
        self.compute = Histogram()
        self.recent_lateness_s: deque[float] = deque(maxlen=RECENT_TICKS)  # for the dashboard
        self.skipped_ticks = 0
        self._states: dict[ControlState, int] = {}

    def on_skipped(self, lateness_s: float) -> None:
        """A tick the loop skipped, `lateness_s` past its deadline when it gave it up: the lateness figures are
        over the scheduled ticks, so an overloaded loop cannot look punctual by skipping."""
        self.skipped_ticks += 1
        if self.timing:
            self.lateness.add(lateness_s)
            self.recent_lateness_s.append(lateness_s)

    def on_tick(self, tick: Tick, lateness_s: float = 0.0, compute_s: float = 0.0,
                true_roll_deg: float | None = None) -> None:
        """One tick's command, its lateness and compute time, and (simulator) the true roll."""
        dt = self.period_s
        t = tick.t_s
        self.ticks += 1
        if self._t0 is None:
            self._t0 = t
        self._t_last = t
        if self.timing:
            self.lateness.add(lateness_s)
            self.compute.add(compute_s)
            self.recent_lateness_s.append(lateness_s)
        states = self._states  # by member: an enum's .value is a Python-level property, read at the summary
        state = tick.state
        states[state] = states.get(state, 0) + 1
        if self._free is not None and tick.roll_deg == tick.roll_deg:
            self._free[0].append(t)
            self._free[1].append(tick.roll_deg)
            self._free[2].append(tick.rate_dps)
        roll = true_roll_deg if self.score_truth and true_roll_deg is not None else tick.roll_deg
        if roll == roll:  # not NaN
            self._roll_sum += roll
            self._roll_sq += roll * roll
            self._roll_n += 1
            a = abs(roll)
            if a > self._roll_max:
                self._roll_max = a
            outside = a > self.deadband_deg
            if outside:
                self._outside_s += dt
                if t >= self.disturbance_at_s:
                    self._last_outside_t = t
            self._inside_at_end = not outside
        d = tick.delta_deg
        if self._last_delta is not None:
            self._travel += abs(d - self._last_delta)
        self._last_delta = d
        d = abs(d)
        self._effort += d * dt
        if d >= self.delta_limit_deg - 1e-9:
            self._saturated_s += dt
        if true_roll_deg is not None:
            self._true_sq += true_roll_deg * true_roll_deg
            self._true_n += 1
            a = abs(true_roll_deg)
            if a > self._true_max:  # a test, not max(): a builtin's call every tick
                self._true_max = a

    def on_estimate(self, estimate: Estimate, true_deg: float | None) -> None:
        """One sample's estimate, against the true roll where the simulator gives it."""
        self.samples += 1
        if true_deg is not None:
            e = estimate.roll_deg - true_deg
            self._err_sq += e * e
            self._err_n += 1
            if estimate.seeded:
                a = abs(e)
                if self._startup_err is None:
                    self._startup_err = a
                elif abs(estimate.rate_dps) >= MOVING_DPS and a > self._tracking_err:
                    self._tracking_err = a

    @property
    def states(self) -> dict[str, int]:
        """Ticks in each control state, by the state's name."""
        return {state.value: n for state, n in self._states.items()}

    def recent_lateness_p99_ms(self) -> float | None:
        """Lateness p99 over the last RECENT_TICKS ticks (the dashboard's), None before the first."""
        p99 = percentile(self.recent_lateness_s, 99)
        return None if p99 is None else p99 * 1e3

    def summary(self) -> dict[str, Any]:
        """The run's figures, as the summary line and `--json` give them."""
        duration = 0.0 if self._t0 is None else self._t_last - self._t0 + self.period_s
        if not self._inside_at_end:
            ret: float | None = None
        elif self._last_outside_t is None:
            ret = 0.0
        else:
            ret = self._last_outside_t + self.period_s - self.disturbance_at_s
        p99 = self.lateness.percentile(99)
        out: dict[str, Any] = {
            "samples": self.samples,
            "ticks": self.ticks,
            "duration_s": round(duration, 6),
            "roll_mean_deg": self._roll_sum / self._roll_n if self._roll_n else None,  # the steady lean
            "roll_rms_deg": math.sqrt(self._roll_sq / self._roll_n) if self._roll_n else None,
            "roll_max_abs_deg": self._roll_max if self._roll_n else None,
            "time_outside_deadband_s": round(self._outside_s, 6),
            "return_time_s": None if ret is None else round(ret, 6),
            "fin_effort_deg_s": self._effort,
            "fin_travel_deg": self._travel,  # how far the fins were told to move in all: servo wear
            "saturated_s": round(self._saturated_s, 6),
            "loop_lateness_p99_ms": None if p99 is None else p99 * 1e3,
            "loop_compute_p50_ms": (self.compute.percentile(50) or 0.0) * 1e3,
            "skipped_ticks": self.skipped_ticks,
            "states": self.states,
        }
        if self._err_n:
            out["estimate_rmse_deg"] = math.sqrt(self._err_sq / self._err_n)
            out["estimate_startup_error_deg"] = self._startup_err
            out["estimate_tracking_error_deg"] = self._tracking_err
        if self._true_n:
            out["true_roll_rms_deg"] = math.sqrt(self._true_sq / self._true_n)
            out["true_roll_max_abs_deg"] = self._true_max
        if self._free is not None:
            # only an --open-loop run fits: the others start without it
            from hpsctl.core.free_roll import NoRelease, fit_free_roll

            try:
                out["free_roll"] = fit_free_roll(*self._free).as_dict()
            except NoRelease as e:
                out["free_roll"] = {"error": f"no free roll to fit: {e}"}
        return out


# A log's sample and command rows as its reader gives them (hpsctl.log.rows' ImuRow and CmdRow: NamedTuples, so
# tuples of these fields; the core cannot import the log layer).
SampleRow = tuple[float, ImuSample, float | None]
CommandRow = tuple[float, float, float, float | None, float | None, float | None, str, float | None, Pose | None,
                   float | None]


class ReplayFeed:
    """A log's samples and commands fed to a station and scored in its metrics, a row at a time: the per-row step
    of a replay (hpsctl.runtime.replay), here so that the compiled build compiles it (setup.py: a replay's loop
    called the station and the metrics from Python, 1000 instructions a row).

    `max_diff_deg`: the largest difference of a replayed fin command from the logged one, when `compared` (a log
    with command rows; a capture's ticks are made up and have none).
    """

    def __init__(self, station: Station, metrics: RunMetrics, *, compared: bool) -> None:
        self.station, self.metrics, self.compared = station, metrics, compared
        self.max_diff_deg = 0.0

    def sample(self, row: SampleRow) -> Estimate | None:
        """A sample row into the station; its estimate (scored against the row's true roll), or None."""
        t, sample, truth = row
        e = self.station.on_sample(sample, t)
        if e is not None:
            self.metrics.on_estimate(e, truth)
        return e

    def command(self, row: CommandRow) -> Tick:
        """A command row: the station's tick at its time, scored, and its fins against the logged ones."""
        t, port, stbd = row[0], row[1], row[2]
        truth = row[7]
        tick = self.station.tick(t)
        self.metrics.on_tick(tick, 0.0, 0.0, truth)
        if self.compared:
            diff = abs(tick.port_deg - port)
            diff2 = abs(tick.starboard_deg - stbd)
            if diff2 > diff:
                diff = diff2
            if diff > self.max_diff_deg:  # written so, not with max(): a NaN is never the largest
                self.max_diff_deg = diff
        return tick
