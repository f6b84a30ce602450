"""hpsctl identify and run --excite: the pool tests on the simulator, identified, and gains for what was found.

The accuracy tests draw the vehicle's unknowns at random within +-50 % of the defaults (rigid inertia, GM,
the hull's linear and quadratic damping, the fins' lift slope; the geometry, which a tape measures, stays),
simulate each pool test in-process with sensor noise and the random moments on (simulate_run, the same
loop and station as hpsctl run --fast), and fit what the station estimated, in the order a team works:
inclining test (GM), three decays (inertia given GM, quadratic damping), fin excitation at speed (fin
effectiveness, damping at speed, delay). The end-to-end test does the same with the real commands on one
draw, and replays an --excite log with the real hpsctl replay.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import random
import select
import signal
import subprocess
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import pytest

from hpsctl.commands.identify import model_with
from hpsctl.core import identify as idf
from hpsctl.core.config import Config
from hpsctl.core.errors import HpsctlError
from hpsctl.core.excitation import Excitation, ExcitationKind, parse_excitation
from hpsctl.core.identify import Estimate, Motion, motion_from_rows
from hpsctl.runtime.config_file import load_config
from hpsctl.runtime.simulate import simulate_run
from hpsctl.sim.analysis import build_loops, fin_margins, loop_delay_s, suggest, suggested_config
from hpsctl.sim.plant import fin_count, linear_model

WEIGHT_KG, SHIFT_M = 5.0, 0.3
FIN_SPEC = "chirp:0.2-5Hz:8deg:60s"
# The simulated board's servo pulses fall on the host's ticks (both clocks start at 0) and take the command of
# the tick before: a command waits 10 ms for its pulse, where analysis.loop_delay_s assumes the 5 ms average
# of an unsynchronised board (tests/test_servo.py::test_mean_age_counts_the_trip...).
SIM_SERVO_PHASE_S = 0.005


class Rows:
    def __init__(self) -> None:
        self.rows: list[tuple[Any, ...]] = []

    def write(self, row: tuple[Any, ...]) -> None:
        self.rows.append(row)


def _motion(config: Config, scenario: str, duration_s: float, seed: int, *, open_loop: bool = True,
            excitation: Excitation | None = None) -> Motion:
    sink = Rows()
    simulate_run(config, scenario, duration_s, seed, open_loop=open_loop, log=sink, excitation=excitation)
    return motion_from_rows(sink.rows, 1.0 / config.loop.rate_hz)


def draw_plant(seed: int) -> Config:
    rng = random.Random(1000 + seed)

    def f(x: float) -> float:
        return x * rng.uniform(0.5, 1.5)

    base = load_config()
    v = base.vehicle
    vehicle = replace(v, metacentric_height_m=f(v.metacentric_height_m), roll_inertia_kg_m2=f(v.roll_inertia_kg_m2),
                      roll_damping_n_m_s=f(v.roll_damping_n_m_s),
                      roll_damping_quadratic_n_m_s2=f(v.roll_damping_quadratic_n_m_s2))
    fins = replace(base.fins, lift_slope_per_rad=f(2.62))
    return replace(base, vehicle=vehicle, fins=fins)


@dataclass
class Draw:
    seed: int
    found: dict[str, tuple[Estimate, float]]  # name -> (estimate, truth)
    gain_margin_db: float
    phase_margin_deg: float


def _rel_se(e: Estimate) -> float:
    return (e.ci95[1] - e.value) / 1.96 / e.value


def identify_draw(seed: int) -> Draw:
    true = draw_plant(seed)
    v, fins = true.vehicle, true.fins
    model = load_config()  # what the team knows before the pool: the defaults, with the true mass and geometry
    incline = idf.fit_incline(_motion(true, "incline", 60.0, seed), weight_kg=WEIGHT_KG, shift_m=SHIFT_M,
                              mass_kg=v.mass_kg)
    gm = incline.estimates["metacentric_height_m"]
    model = model_with(model, incline)
    decay = idf.fit_decay([_motion(true, "decay", 20.0, 10 * seed + k) for k in range(3)], mass_kg=v.mass_kg,
                          linear_damping_n_m_s=model.vehicle.roll_damping_n_m_s,
                          metacentric_height_m=gm.value, gm_rel_se=_rel_se(gm))
    inertia = decay.estimates["roll_inertia_kg_m2"]
    model = model_with(model, decay)
    fin = idf.fit_fin(_motion(true, "calm", 65.0, seed, excitation=parse_excitation(FIN_SPEC)),
                      inertia_kg_m2=inertia.value, speed_m_s=v.speed_m_s, servo_rate_dps=fins.servo_rate_dps,
                      inertia_rel_se=_rel_se(inertia))
    model = model_with(model, fin)
    at_speed = linear_model(v, fins)
    quad = v.roll_damping_quadratic_n_m_s2 + (fin_count(fins) * 0.5 * v.water_density_kg_m3 * fins.chord_m
                                              * fins.span_m * fins.moment_arm_m ** 3
                                              * (fins.zero_lift_drag + fins.cross_flow_drag))
    found = {
        "metacentric_height_m": (gm, v.metacentric_height_m),
        "roll_inertia_kg_m2": (inertia, at_speed.inertia_kg_m2),
        "quadratic_damping_n_m_s2": (decay.estimates["quadratic_damping_n_m_s2"], quad),
        "fin_effectiveness_n_m_per_rad": (fin.estimates["fin_effectiveness_n_m_per_rad"], at_speed.fin_gain_n_m),
        "roll_damping_n_m_s": (fin.estimates["roll_damping_n_m_s"], at_speed.damping_n_m_s),
        "loop_delay_s": (fin.estimates["loop_delay_s"], loop_delay_s(true) + SIM_SERVO_PHASE_S),
    }
    # gains suggested for the identified model, on the true plant, at the fin
    loops = build_loops(suggested_config(true, suggest(model)))
    margins = fin_margins(loops.fin_rational, loops.delay_s)
    return Draw(seed, found, margins["gain_margin_db"] or math.inf, margins["phase_margin_deg"] or math.inf)


TOLERANCE = {"metacentric_height_m": 0.05, "roll_inertia_kg_m2": 0.05, "fin_effectiveness_n_m_per_rad": 0.05,
             "roll_damping_n_m_s": 0.05, "quadratic_damping_n_m_s2": 0.10, "loop_delay_s": 0.10}


@pytest.mark.parametrize("half", [0, 1])
def test_identify_recovers_random_plants_and_their_gains_hold(half: int) -> None:
    """Ten draws each (twenty in all); every interval must contain the truth in 9 of each 10 draws, which is
    at least 18 of 20."""
    draws = [identify_draw(seed) for seed in range(10 * half, 10 * half + 10)]
    lines, bad = [], []
    covered = dict.fromkeys(TOLERANCE, 0)
    for d in draws:
        for name, (est, truth) in d.found.items():
            err = est.value / truth - 1.0
            covered[name] += est.contains(truth)
            lines.append(f"draw {d.seed} {name}: {est.value:.4g} vs {truth:.4g} ({100 * err:+.1f} %), "
                         f"ci95 {est.ci95[0]:.4g}..{est.ci95[1]:.4g}")
            if abs(err) > TOLERANCE[name]:
                bad.append(lines[-1])
        if d.gain_margin_db < 6.0 or d.phase_margin_deg < 45.0:
            bad.append(f"draw {d.seed}: suggested gains give {d.gain_margin_db:.1f} dB / {d.phase_margin_deg:.0f} deg "
                       "on the true plant")
    short = [f"{name}: {n}/10" for name, n in covered.items() if n < 9]
    assert not bad and not short, "\n".join(bad + short + ["", *lines])


# -- the excitation ---------------------------------------------------------------------------------

def test_excitation_is_a_pure_function_of_time_and_its_spec() -> None:
    e = parse_excitation("prbs:0.2-2Hz:4deg:10s:seed=7")
    assert e == Excitation(ExcitationKind.PRBS, 4.0, 0.2, 2.0, 10.0, 7)
    assert parse_excitation(e.spec) == e
    times = [k * 0.01 for k in range(1200)]
    a, b = e.signal(), parse_excitation(e.spec).signal()
    assert [a.value_deg(t) for t in times] == [b.value_deg(t) for t in times]
    other = parse_excitation("prbs:0.2-2Hz:4deg:10s:seed=8").signal()
    assert [a.value_deg(t) for t in times] != [other.value_deg(t) for t in times]
    assert {abs(a.value_deg(t)) for t in times if t < 10.0} == {4.0}
    assert a.value_deg(10.0) == 0.0 and a.value_deg(-0.01) == 0.0
    chirp = parse_excitation("chirp:0.5-4Hz:2deg:20s").signal()
    values = [chirp.value_deg(k * 0.001) for k in range(20000)]
    assert max(values) == pytest.approx(2.0, abs=1e-3) and min(values) == pytest.approx(-2.0, abs=1e-3)
    # the sweep's frequency at its end: zero crossings over the last half second
    tail = values[-500:]
    crossings = sum(1 for x, y in itertools.pairwise(tail) if x < 0 <= y)
    assert crossings == pytest.approx(4.0 * 0.5, abs=1)
    doublet = parse_excitation("doublet:1Hz:3deg:6s").signal()
    assert [doublet.value_deg(t) for t in (0.1, 0.6, 1.5, 3.1, 3.6)] == [3.0, -3.0, 0.0, 3.0, -3.0]


def test_excitation_amplitude_is_held_to_the_command_limit() -> None:
    e = parse_excitation("chirp:1Hz:40deg:5s")
    run = simulate_run(load_config(), "calm", 6.0, 0, open_loop=True, excitation=e)
    limit = run.station.mixer.delta_limit_deg
    assert run.station.excitation is not None and run.station.excitation.amplitude_deg == limit
    assert run.summary["fin_travel_deg"] > 0


@pytest.mark.parametrize(("spec", "says"), [
    ("wiggle:1Hz", "unknown kind 'wiggle'"), ("chirp:3-1Hz", "the band must rise"),
    ("chirp:0.1-3Hz:-5deg", "the amplitude, deg must be a positive number"), ("chirp:fast", "'fast' is not a band"),
    ("doublet:1-2Hz", "a doublet has one frequency"), ("chirp:1Hz:seed=3", "a seed goes with prbs only"),
])
def test_a_bad_excitation_spec_is_one_line(spec: str, says: str) -> None:
    with pytest.raises(HpsctlError, match=says):
        parse_excitation(spec)
    r = subprocess.run([sys.executable, "-m", "hpsctl", "run", "--fast", "--duration", "1", "--no-log", "--excite",
                        spec], capture_output=True, text=True, timeout=60)
    assert r.returncode != 0 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and says in r.stderr


def test_ctrl_c_during_an_excitation_leaves_the_fins_neutral(tmp_path: Path) -> None:
    """A real-time run (wall clock, the simulated board) interrupted while the chirp moves the fins."""
    p = subprocess.Popen([sys.executable, "-m", "hpsctl", "run", "--no-dashboard", "--scenario", "calm", "--excite",
                          "chirp:0.5-2Hz:5deg:60s", "--log", "x.csv"], cwd=tmp_path, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    assert p.stderr is not None
    early = ""
    while "t=" not in early:  # the first status line: the loop runs and the excitation has begun
        assert select.select([p.stderr], [], [], 60)[0], early
        line = p.stderr.readline()
        assert line, early
        early += line
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=20)
    assert p.returncode == 0 and "Traceback" not in err, early + err
    assert "fins neutral: acknowledged by the board" in early + err
    lines = [line for line in (tmp_path / "x.csv").read_text().splitlines() if not line.startswith("#")]
    column = lines[0].split(",").index("excite_deg")
    moved = [line for line in lines if ",cmd," in line and line.split(",")[column] not in ("", "0.0")]
    assert moved, "the excitation never reached the fins"


# -- end to end: the real commands ---------------------------------------------------------------------

def _hpsctl(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hpsctl", *args], capture_output=True, text=True, timeout=300,
                          cwd=cwd, env={**os.environ, "COLUMNS": "200"})


@pytest.fixture(scope="module")
def pool(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One pool session on the simulated board, made by hpsctl run as a team would."""
    d = tmp_path_factory.mktemp("pool")
    runs = [("incline.csv", ["--scenario", "incline", "--open-loop", "--duration", "60",
                             "--set", "sim.incline_shift_at_s=25"]),
            *[(f"decay{k}.csv", ["--scenario", "decay", "--open-loop", "--duration", "20", "--seed", str(k)])
              for k in (1, 2, 3)],
            ("fin.csv", ["--scenario", "calm", "--duration", "65", "--excite", FIN_SPEC]),
            ("short.csv", ["--scenario", "calm", "--duration", "8", "--excite", "chirp:0.5-2Hz:3deg:5s"]),
            ("saturated.csv", ["--scenario", "calm", "--duration", "15", "--excite", "prbs:0.5-2Hz:30deg:12s",
                               "--open-loop"])]
    for name, args in runs:
        r = _hpsctl("run", "--fast", "--no-dashboard", "--json", "--log", name, *args, cwd=d)
        assert r.returncode == 0, r.stderr
    return d


def test_pool_session_end_to_end(pool: Path) -> None:
    """incline -> decay -> fin, each --out feeding the next --config, then analyze --suggest on the model."""
    r = _hpsctl("identify", "incline.csv", "--test", "incline", "--weight-kg", "5", "--shift-m", "0.3",
                "--out", "m1.toml", "--json", cwd=pool)
    assert r.returncode == 0, r.stderr
    inc = json.loads(r.stdout)
    gm = inc["estimates"]["metacentric_height_m"]
    assert gm["value"] == pytest.approx(0.0366, rel=0.05) and gm["ci95"][0] < gm["value"] < gm["ci95"][1]
    r = _hpsctl("identify", "decay1.csv", "decay2.csv", "decay3.csv", "--test", "decay", "--config", "m1.toml",
                "--out", "m2.toml", "--plot", "decay.png", "--json", cwd=pool)
    assert r.returncode == 0, r.stderr
    dec = json.loads(r.stdout)
    assert dec["test"] == "decay"
    assert set(dec["estimates"]) >= {"natural_period_s", "damping_ratio", "roll_inertia_kg_m2"}
    for e in dec["estimates"].values():
        assert set(e) == {"value", "ci95", "unit"} and len(e["ci95"]) == 2
    a = _hpsctl("analyze", "--json", cwd=pool)
    truth_inertia = json.loads(a.stdout)["plant"]["roll_inertia_total_kg_m2"]
    assert dec["estimates"]["roll_inertia_kg_m2"]["value"] == pytest.approx(truth_inertia, rel=0.05)
    assert (pool / "decay.png").stat().st_size > 10_000
    m2 = (pool / "m2.toml").read_text()
    assert "identified from decay1.csv, decay2.csv, decay3.csv on" in m2 and "metacentric_height_m" in m2
    r = _hpsctl("identify", "fin.csv", "--config", "m2.toml", "--out", "model.toml", "--json", cwd=pool)
    assert r.returncode == 0, r.stderr
    fin = json.loads(r.stdout)
    assert fin["test"] == "fin"
    b = fin["estimates"]["fin_effectiveness_n_m_per_rad"]["value"]
    assert b == pytest.approx(json.loads(a.stdout)["plant"]["fin_gain_n_m_per_rad"], rel=0.05)
    s = _hpsctl("analyze", "--suggest", "--config", "model.toml", "--json", cwd=pool)
    assert s.returncode == 0, s.stderr
    suggested = json.loads(s.stdout)
    assert suggested["plant"]["roll_inertia_total_kg_m2"] == pytest.approx(
        dec["estimates"]["roll_inertia_kg_m2"]["value"], rel=1e-6)
    assert suggested["fin"]["gain_margin_db"] >= 6 and suggested["fin"]["phase_margin_deg"] >= 45


def test_a_replayed_excite_log_reproduces_its_commands(pool: Path) -> None:
    r = _hpsctl("replay", "fin.csv", "--json", cwd=pool)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["max_command_diff_deg"] == 0.0
    # the excitation is in the log, per tick, and made the fins move
    lines = [line for line in (pool / "fin.csv").read_text().splitlines() if not line.startswith("#")]
    column = lines[0].split(",").index("excite_deg")
    cells = [line.split(",")[column] for line in lines if ",cmd," in line]
    excite = [float(x) for x in cells if x]
    amplitude = parse_excitation(FIN_SPEC).amplitude_deg
    assert len(excite) > 3000 and max(excite) == pytest.approx(amplitude, abs=0.01)
    assert min(excite) == pytest.approx(-amplitude, abs=0.01)


@pytest.mark.parametrize(("args", "says"), [
    (["decay1.csv", "--test", "fin"], "this log has no excitation: a fin test needs a run at speed with --excite"),
    (["fin.csv", "--test", "decay"], "this log has an excitation (run --excite): it is a fin test"),
    (["short.csv", "--test", "fin"], "a fin test needs at least 10 s"),
    (["saturated.csv", "--test", "fin"], "the fins were at their limit"),
    (["incline.csv", "--test", "decay"], "a decay test needs the hull held at 10-15"),
    (["decay1.csv", "--test", "incline", "--weight-kg", "5", "--shift-m", "0.3"], "inclining test"),
    (["incline.csv", "--test", "incline"], "--test incline needs --weight-kg"),
])
def test_a_log_that_cannot_give_the_test_gets_one_line(pool: Path, args: list[str], says: str) -> None:
    r = _hpsctl("identify", *args, cwd=pool)
    assert r.returncode != 0 and "Traceback" not in r.stderr, r.stderr
    assert says in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
