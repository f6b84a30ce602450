"""ReplayFeed, a replay's per-row step: a sample row into the station and the metrics, a command row a tick scored
and held against the logged fins (the larger fin's difference, a NaN never the largest), none without commands."""

from __future__ import annotations

import math

from hpsctl.core.metrics import CommandRow, ReplayFeed, RunMetrics
from hpsctl.core.protocol import ImuSample
from hpsctl.core.station import ControlState, Station
from hpsctl.runtime.config_file import load_config
from tests.conftest import adopt


def _feed(*, compared: bool) -> ReplayFeed:
    station = Station(load_config(), sends=False)
    return ReplayFeed(station, RunMetrics(station.period_s, 2.0, 30.0, timing=False), compared=compared)


def _command(t_s: float, port_deg: float, starboard_deg: float, truth: float | None = None) -> CommandRow:
    return (t_s, port_deg, starboard_deg, None, None, None, "", truth, None, None)


def test_a_command_row_is_a_tick_scored_and_held_against_the_logged_fins() -> None:
    feed = _feed(compared=True)
    tick = feed.command(_command(0.0, 1.5, -2.5, truth=3.0))  # no board session: the station's fins are 0
    assert tick.state is ControlState.WAITING and tick.port_deg == tick.starboard_deg == 0.0
    assert feed.max_diff_deg == 2.5  # the starboard fin's, the larger
    feed.command(_command(0.01, math.nan, 0.5))
    feed.command(_command(0.02, -2.0, 0.5))
    assert feed.max_diff_deg == 2.5  # a NaN is never the largest; a smaller difference leaves it
    summary = feed.metrics.summary()
    assert summary["ticks"] == 3 and summary["true_roll_max_abs_deg"] == 3.0


def test_without_commands_to_compare_no_difference_is_kept() -> None:
    feed = _feed(compared=False)
    feed.command(_command(0.0, 4.0, -4.0))
    assert feed.max_diff_deg == 0.0 and feed.metrics.ticks == 1


def test_a_sample_row_goes_to_the_station_and_its_estimate_to_the_metrics() -> None:
    feed = _feed(compared=True)
    assert feed.sample((0.0, ImuSample(1, 1000, 0, 0, 0, 0, 0, 16384), 1.0)) is None  # before any HELLO
    assert feed.station.samples_before_hello == 1 and feed.metrics.samples == 0
    adopt(feed.station)
    e = feed.sample((0.01, ImuSample(2, 11_000, 0, 0, 0, 0, 0, 16384), 1.0))
    assert e is not None and e.sample.seq == 2
    assert feed.metrics.samples == 1 and feed.metrics.summary()["estimate_rmse_deg"] == abs(e.roll_deg - 1.0)
