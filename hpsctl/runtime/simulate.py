"""A whole closed loop on the simulated clock, in-process: for bench, analyze checks and tests."""

from __future__ import annotations

import threading
from dataclasses import replace
from typing import Any, NamedTuple

from hpsctl.core.config import Config
from hpsctl.core.excitation import Excitation
from hpsctl.core.metrics import RunMetrics, scored_band_deg
from hpsctl.core.station import Station
from hpsctl.links.sim import SimLink
from hpsctl.platform.clock import SimClock
from hpsctl.runtime.loop import ControlLoop
from hpsctl.sim.board import SimBoard
from hpsctl.sim.scenarios import make_scenario

__all__ = ["SimRun", "simulate", "simulate_run"]


class SimRun(NamedTuple):
    summary: dict[str, Any]
    station: Station
    board: SimBoard


def simulate_run(config: Config, scenario: str, duration_s: float, seed: int = 0,
                 open_loop: bool = False, score_truth: bool = False, log: Any = None,
                 excitation: Excitation | None = None) -> SimRun:
    """Run `scenario` for `duration_s`; the summary plus the station and board, to inspect.

    `log`, if given, takes each row the loop would write (anything with `write(row)`); `excitation` is
    run --excite's.
    """
    sc = make_scenario(scenario, config)
    clock = SimClock()
    board = SimBoard(config, sc, seed)
    link = SimLink(board, clock, config.sim.link_latency_ms * 1e-3, config.sim.link_loss, seed)
    link.open()
    station = Station(config, open_loop=open_loop, excitation=excitation)
    metrics = RunMetrics(station.period_s, scored_band_deg(config.control), station.mixer.delta_limit_deg,
                         sc.disturbance_at_s, score_truth=score_truth)
    loop = ControlLoop(station=station, link=link, clock=clock, metrics=metrics, log=log, truth=link, vehicle=link)
    loop.run(duration_s, threading.Event())
    if loop.error is not None:
        raise loop.error
    out = metrics.summary()
    out.update(station.health.summary(clock.now()))
    out["estimator_gaps"] = station.estimator.gaps
    out["true_speed_end_m_s"] = board.true_speed_m_s
    return SimRun(out, station, board)


def simulate(config: Config, scenario: str, duration_s: float, seed: int = 0, open_loop: bool = False,
             speed_m_s: float | None = None, score_truth: bool = True) -> dict[str, Any]:
    """Run `scenario` for `duration_s` and return the run summary.

    With `score_truth` the roll figures are the vehicle's true roll, not the
    estimate: comparing controllers, the estimator's own error is noise.
    `speed_m_s` sets the water speed (the plant's and the station's).
    """
    if speed_m_s is not None:
        config = replace(config, vehicle=replace(config.vehicle, speed_m_s=speed_m_s))
    return simulate_run(config, scenario, duration_s, seed, open_loop, score_truth).summary
