"""The coast-down test (core/coast.py): C_D A from a simulated glide, held to the plant it was not fitted with."""

from __future__ import annotations

import io
import random
from dataclasses import replace
from pathlib import Path

import pytest

from hpsctl.core.coast import fit_coast
from hpsctl.core.errors import HpsctlError
from hpsctl.core.surge import drag_area_m2, surge_mass_kg
from hpsctl.runtime.config_file import load_config
from hpsctl.sim.board import SimBoard
from hpsctl.sim.scenarios import make_scenario
from tests.conftest import hpsctl_here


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


@pytest.mark.parametrize(("cd", "area", "floodwater_kg"), [(0.12, 0.25, 200.0), (0.3, 0.4, 290.0)])
def test_identify_test_coast_recovers_the_drag_area_from_a_run_log(tmp_path: Path, cd: float, area: float,
                                                                   floodwater_kg: float) -> None:
    """hpsctl run's glide (the coast scenario, fins neutral), its speed as the simulated speed log records it
    (a 0.01 m/s step), fitted by identify --test coast on the log's recorded vehicle: C_D A within 5 %, and
    the config it writes holds C_D on the recorded frontal area."""
    from rich.console import Console

    from hpsctl.commands.identify import execute

    log = tmp_path / "glide.csv"
    r = hpsctl_here("run", "--fast", "--scenario", "coast", "--open-loop", "--duration", "30", "--log", str(log),
                    "--set", f"vehicle.drag_coefficient={cd}", "--set", f"vehicle.frontal_area_m2={area}",
                    "--set", f"vehicle.floodwater_kg={floodwater_kg}")
    assert r.returncode == 0, r.stderr
    quiet = Console(file=io.StringIO())
    summary = execute([log], test="coast", config_path=None, out=tmp_path / "m.toml", plot=None, weight_kg=None,
                      shift_m=None, find_gm=False, err=quiet, show=None)
    got = summary["estimates"]["drag_area_m2"]
    assert got["value"] == pytest.approx(cd * area, rel=0.05)
    assert summary["config"]["vehicle"]["drag_coefficient"] == pytest.approx(cd, rel=0.05)
    assert summary["samples"] >= 10
    assert "drag_coefficient" in (tmp_path / "m.toml").read_text()


def test_identify_test_coast_on_a_log_without_a_glide_says_what_it_needs(tmp_path: Path) -> None:
    from rich.console import Console

    from hpsctl.commands.identify import execute

    log = tmp_path / "calm.csv"
    r = hpsctl_here("run", "--fast", "--scenario", "calm", "--open-loop", "--duration", "3", "--log", str(log))
    assert r.returncode == 0, r.stderr
    with pytest.raises(HpsctlError, match="--test coast needs a glide"):
        execute([log], test="coast", config_path=None, out=None, plot=None, weight_kg=None, shift_m=None,
                find_gm=False, err=Console(file=io.StringIO()), show=None)


def test_the_glide_starts_at_the_change_out_of_the_fastest_reading() -> None:
    """A glide from just above the pace the record began at reads 0.62, 0.63, 0.62, ...: its top has two equal
    half-ways, and the glide is the second on (found by the independent simulator's coast session)."""
    from hpsctl.commands.identify import glide

    speeds = [(0.0, 0.62), (1.0, 0.63), (3.0, 0.62), (6.0, 0.61), (10.0, 0.60), (15.0, 0.61)]
    t, v = glide(speeds)
    assert t == [3.0, 6.0, 10.0] and v == pytest.approx([0.625, 0.615, 0.605])
    assert glide([(0.0, 0.5), (1.0, 0.4)]) == ([1.0], [0.45])
    assert glide([(0.0, 0.5)]) == ([], [])
