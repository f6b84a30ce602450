from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from hpsctl.config import Config, load_config
from hpsctl.sim.board import SimBoard
from hpsctl.simulate import simulate_run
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
    """A whole closed loop on the simulated clock, in-process, scored on the estimate."""
    cfg = config or load_config(overrides=overrides)
    return tuple(simulate_run(cfg, scenario, duration_s, seed, open_loop, log=log))  # type: ignore[return-value]
