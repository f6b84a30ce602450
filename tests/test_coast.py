"""The coast-down test (core/coast.py): C_D A from a simulated glide, held to the plant it was not fitted with."""

from __future__ import annotations

import random
from dataclasses import replace

import pytest

from hpsctl.core.coast import fit_coast
from hpsctl.core.surge import drag_area_m2, surge_mass_kg
from hpsctl.runtime.config_file import load_config
from hpsctl.sim.board import SimBoard
from hpsctl.sim.scenarios import make_scenario


def _glide(cd: float, area: float, seed: int, noise_m_s: float = 0.005) -> tuple[list[float], list[float], float]:
    """A simulated glide (the board's surge state, every 0.5 s for 30 s) read by a speed log with noise."""
    cfg = load_config()
    cfg = replace(cfg, vehicle=replace(cfg.vehicle, drag_coefficient=cd, frontal_area_m2=area))
    board = SimBoard(cfg, make_scenario("coast", cfg), seed)
    rng = random.Random(seed)
    t, v = [], []
    for k in range(1, 61):
        board.advance_to(0.5 * k)
        t.append(0.5 * k)
        v.append(board.true_speed_m_s + rng.gauss(0.0, noise_m_s))
    return t, v, drag_area_m2(cfg.vehicle)


@pytest.mark.parametrize(("cd", "area", "seed"), [(0.2, 0.3, 0), (0.12, 0.25, 1), (0.3, 0.4, 2), (0.25, 0.3, 3)])
def test_a_glide_gives_the_drag_area_within_5_percent(cd: float, area: float, seed: int) -> None:
    t, v, true_area = _glide(cd, area, seed)
    v0 = load_config().vehicle
    fit = fit_coast(t, v, surge_mass_kg=surge_mass_kg(v0), water_density_kg_m3=v0.water_density_kg_m3)
    assert fit.drag_area_m2 == pytest.approx(true_area, rel=0.05)
    assert abs(fit.drag_area_m2 - true_area) < 4 * fit.drag_area_se_m2 + 1e-4
    assert fit.speed0_m_s == pytest.approx(0.5, rel=0.03)


def test_the_glide_fixes_drag_over_mass_so_a_wrong_mass_gives_a_wrong_drag_area() -> None:
    t, v, true_area = _glide(0.2, 0.3, 4)
    v0 = load_config().vehicle
    fit = fit_coast(t, v, surge_mass_kg=1.5 * surge_mass_kg(v0), water_density_kg_m3=v0.water_density_kg_m3)
    assert fit.drag_area_m2 == pytest.approx(1.5 * true_area, rel=0.05)


def test_a_glide_too_short_or_stopped_is_refused_in_one_line() -> None:
    with pytest.raises(ValueError, match="at least 3 speeds"):
        fit_coast([0.0, 1.0], [0.5, 0.49], surge_mass_kg=571.0, water_density_kg_m3=1000.0)
