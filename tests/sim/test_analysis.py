"""hpsctl.sim.analysis's shortcuts: the same loops as building each afresh (analyze's own figures are
tests/commands/test_analysis.py's)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from hpsctl.core.config import Config
from hpsctl.runtime.config_file import load_config
from hpsctl.sim import analysis
from hpsctl.sim.analysis import build_loops, suggested_gains


def test_suggests_search_closes_each_design_around_one_plant_as_a_fresh_build_would(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """suggest builds the plant and the lift lag's inverse once and closes each design's loops around them: the
    first and the chosen design's loops are those a fresh build gives, to the bit. At a speed away from the
    reference speed, which the designs are made at (mutation checked: the plant built from the config as given,
    at its own speed, fails it)."""
    pytest.importorskip("control")
    closed_around = analysis._closed_around
    seen: list[tuple[Config, Any]] = []

    def spy(config: Config, plant: Any, speed_m_s: float | None) -> analysis.Loops:
        seen.append((config, plant))
        return closed_around(config, plant, speed_m_s)

    monkeypatch.setattr(analysis, "_closed_around", spy)
    suggested_gains(load_config(overrides=["vehicle.speed_m_s=1.0"]))
    assert len(seen) > 1 and all(plant is seen[0][1] for _, plant in seen)
    for config, plant in (seen[0], seen[-1]):
        once, fresh = closed_around(config, plant, None), build_loops(config)
        for name in ("inner", "outer", "fin_rational", "closed", "torque"):
            a, b = getattr(once, name), getattr(fresh, name)
            assert np.array_equal(a.num[0][0], b.num[0][0]) and np.array_equal(a.den[0][0], b.den[0][0]), name
