from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import pytest

from hpsctl.clock import SimClock
from hpsctl.config import Config, load_config
from hpsctl.links.sim import SimLink
from hpsctl.loop import ControlLoop
from hpsctl.metrics import RunMetrics
from hpsctl.sim.board import SimBoard
from hpsctl.sim.scenarios import make_scenario
from hpsctl.station import Station

ROOT = Path(__file__).resolve().parents[1]
VECTORS = ROOT / "tests" / "vectors" / "protocol_v1.json"


@pytest.fixture(scope="session")
def vectors() -> dict[str, Any]:
    return json.loads(VECTORS.read_text())


def hpsctl(*args: str, cwd: Path | None = None, timeout: float = 60.0,
           input: str | None = None) -> subprocess.CompletedProcess[str]:
    """Run the real CLI in a subprocess."""
    env = dict(os.environ, COLUMNS="120")
    return subprocess.run([sys.executable, "-m", "hpsctl", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout, input=input)


class ListLog:
    """Collects the rows the loop would write, for in-process tests."""

    def __init__(self) -> None:
        self.rows: list[tuple[Any, ...]] = []
        self.path = None

    def write(self, row: tuple[Any, ...]) -> None:
        self.rows.append(row)


def sim_run(scenario: str = "prop-torque", duration_s: float = 30.0, seed: int = 0,
            config: Config | None = None, open_loop: bool = False, overrides: tuple[str, ...] = (),
            log: ListLog | None = None) -> tuple[dict[str, Any], Station, SimBoard]:
    """A whole closed loop on the simulated clock, in-process."""
    cfg = config or load_config(overrides=overrides)
    sc = make_scenario(scenario, cfg.sim)
    clock = SimClock()
    board = SimBoard(cfg, sc, seed)
    link = SimLink(board, clock, cfg.sim.link_latency_ms * 1e-3, cfg.sim.link_loss, seed)
    link.open()
    station = Station(cfg, open_loop=open_loop)
    metrics = RunMetrics(station.period_s, cfg.control.deadband_deg, station.mixer.delta_limit_deg,
                         sc.disturbance_at_s)
    loop = ControlLoop(station, link, clock, metrics, log, link)  # type: ignore[arg-type]
    loop.run(duration_s, threading.Event())
    if loop.error:
        raise loop.error
    summary = metrics.summary()
    summary.update(station.health.summary(clock.now()))
    return summary, station, board
