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

import functools
import io
import itertools
import json
import math
import pickle
import random
import select
import signal
import subprocess
import sys
import threading
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import pytest
import tomli_w
from rich.console import Console

from hpsctl.commands.identify import execute as identify_logs
from hpsctl.commands.identify import model_with, still_water_law
from hpsctl.core import identify as idf
from hpsctl.core.config import Config, to_dict
from hpsctl.core.errors import HpsctlError
from hpsctl.core.excitation import Excitation, ExcitationKind, parse_excitation
from hpsctl.core.fin_lift import span_integral
from hpsctl.core.identify import Estimate, Motion, motion_from_rows
from hpsctl.core.metrics import RunMetrics
from hpsctl.core.station import Station
from hpsctl.links.sim import SimLink
from hpsctl.platform.clock import SimClock
from hpsctl.runtime.config_file import load_config
from hpsctl.runtime.loop import ControlLoop
from hpsctl.runtime.simulate import simulate_run
from hpsctl.sim.analysis import build_loops, fin_margins, loop_delay_s, suggested_config, suggested_gains
from hpsctl.sim.board import SimBoard
from hpsctl.sim.plant import fin_count, linear_model
from hpsctl.sim.scenarios import make_scenario
from tests.conftest import free_roll_unfitted, hpsctl_here, made_once

WEIGHT_KG, SHIFT_M = 5.0, 0.3
FIN_SPEC = "chirp:0.2-5Hz:8deg:60s"
# The simulated board's servo pulses fall on the host's ticks (both clocks start at 0) and take the command of
# the tick before: a command waits 10 ms for its pulse, where analysis.loop_delay_s assumes the 5 ms average
# of an unsynchronised board (tests/core/test_servo.py::test_mean_age_counts_the_trip...).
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
    return motion_from_rows(sink.rows, 1.0 / config.loop.rate_hz, config=config)  # as identify reads a log


# The draws: a Latin hypercube over +-50 % of the five unknowns. Each unknown's range is cut into DRAWS equal
# strata and each stratum is drawn once, so every unknown reaches within 8 % of both its ends (twenty uniform
# draws left an end's outer twelfth empty one time in five) with twelve vehicles' simulations instead of twenty.
DRAWS = 12
_STRATA = [random.Random(1000 + k).sample(range(DRAWS), DRAWS) for k in range(5)]


def draw_plant(seed: int) -> Config:
    rng = random.Random(1000 + seed)

    def f(x: float, k: int) -> float:
        return x * (0.5 + (_STRATA[k][seed] + rng.random()) / DRAWS)

    base = load_config()
    v = base.vehicle
    vehicle = replace(v, metacentric_height_m=f(v.metacentric_height_m, 0),
                      roll_inertia_kg_m2=f(v.roll_inertia_kg_m2, 1), roll_damping_n_m_s=f(v.roll_damping_n_m_s, 2),
                      roll_damping_quadratic_n_m_s2=f(v.roll_damping_quadratic_n_m_s2, 3))
    fins = replace(base.fins, lift_slope_per_rad=f(2.62, 4))
    return replace(base, vehicle=vehicle, fins=fins)


@dataclass
class Draw:
    seed: int
    found: dict[str, tuple[Estimate, float]]  # name -> (estimate, truth)
    gain_margin_db: float
    phase_margin_deg: float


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
                          metacentric_height_m=gm.value, gm_rel_se=model.identified.metacentric_height_rel_se,
                          quadratic_law=still_water_law(model))
    inertia = decay.estimates["roll_inertia_kg_m2"]
    model = model_with(model, decay)
    fin = idf.fit_fin(_motion(true, "calm", 65.0, seed, excitation=parse_excitation(FIN_SPEC)),
                      inertia_kg_m2=inertia.value, speed_m_s=v.speed_m_s, servo_rate_dps=fins.servo_rate_dps,
                      inertia_rel_se=model.identified.roll_inertia_rel_se,
                      # hpsctl's plant has no cross-flow normal force on the fins at speed (their drag acts along
                      # the flow: third order in the rate), so the hull's own, where the CLI gives the decay's total
                      quadratic_damping_n_m_s2=model.vehicle.roll_damping_quadratic_n_m_s2,
                      lift_lag=idf.lift_lag_at(model.fins, v.speed_m_s))
    model = model_with(model, fin)
    at_speed = linear_model(v, fins)
    # in still water the fins' drag follows the Keulegan-Carpenter number (fins.kc_drag_scale): B2 at the
    # releases' amplitude (the decay scenario's, about level), else the steady cross flow's constant one
    true_law = still_water_law(true)
    quad = (float(true_law.at(math.radians(abs(true.sim.initial_roll_deg)))) if true_law is not None else
            v.roll_damping_quadratic_n_m_s2 + (fin_count(fins) * 0.5 * v.water_density_kg_m3 * fins.chord_m
                                               * span_integral(fins, 3) * (fins.zero_lift_drag + fins.cross_flow_drag)))
    found = {
        "metacentric_height_m": (gm, v.metacentric_height_m),
        "roll_inertia_kg_m2": (inertia, at_speed.inertia_kg_m2),
        "quadratic_damping_n_m_s2": (decay.estimates["quadratic_damping_n_m_s2"], quad),
        "fin_effectiveness_n_m_per_rad": (fin.estimates["fin_effectiveness_n_m_per_rad"], at_speed.fin_gain_n_m),
        "roll_damping_n_m_s": (fin.estimates["roll_damping_n_m_s"], at_speed.damping_n_m_s),
        "loop_delay_s": (fin.estimates["loop_delay_s"], loop_delay_s(true) + SIM_SERVO_PHASE_S),
    }
    # gains suggested for the identified model (analyze --suggest's, without its analysis of them), on the true
    # plant, at the fin
    loops = build_loops(suggested_config(true, suggested_gains(model)))
    margins = fin_margins(loops.fin_rational, loops.delay_s)
    return Draw(seed, found, margins["gain_margin_db"] or math.inf, margins["phase_margin_deg"] or math.inf)


TOLERANCE = {"metacentric_height_m": 0.05, "roll_inertia_kg_m2": 0.05, "fin_effectiveness_n_m_per_rad": 0.05,
             "roll_damping_n_m_s": 0.05, "quadratic_damping_n_m_s2": 0.10, "loop_delay_s": 0.10}


def drawn(tmp_path_factory: pytest.TempPathFactory, seed: int) -> Draw:
    """`identify_draw(seed)`, made once in the suite's run whichever worker asks first (a draw is about 5 s of
    CPU): the draw's own test and the coverage test below read the same one."""
    def make(d: Path) -> None:
        (d / "draw.pickle").write_bytes(pickle.dumps(identify_draw(seed)))

    made: Draw = pickle.loads((made_once(tmp_path_factory, f"identify-draw-{seed}", make) / "draw.pickle").read_bytes())
    return made


def _draw_lines(d: Draw) -> tuple[list[str], list[str]]:
    """What a draw found, a line an estimate, and the lines of what is out of its tolerance or margins."""
    lines, bad = [], []
    for name, (est, truth) in d.found.items():
        err = est.value / truth - 1.0
        lines.append(f"draw {d.seed} {name}: {est.value:.4g} vs {truth:.4g} ({100 * err:+.1f} %), "
                     f"ci95 {est.ci95[0]:.4g}..{est.ci95[1]:.4g}")
        if abs(err) > TOLERANCE[name]:
            bad.append(lines[-1])
    if d.gain_margin_db < 6.0 or d.phase_margin_deg < 45.0:
        bad.append(f"draw {d.seed}: suggested gains give {d.gain_margin_db:.1f} dB / {d.phase_margin_deg:.0f} deg "
                   "on the true plant")
    return lines, bad


# One test a draw, not one a half of the hypercube: the twelve (about 5 s of CPU each) spread over the suite's
# workers, where two halves of six were each the whole tail of a worker.
@pytest.mark.parametrize("seed", range(DRAWS))
def test_identify_recovers_a_random_plant_and_its_gains_hold(seed: int,
                                                             tmp_path_factory: pytest.TempPathFactory) -> None:
    """Every estimate within its tolerance, and the gains suggested for the identified model hold their margins
    on the true plant."""
    lines, bad = _draw_lines(drawn(tmp_path_factory, seed))
    assert not bad, "\n".join([*bad, "", *lines])


def test_identify_s_intervals_contain_the_truth_in_5_of_each_6_draws(tmp_path_factory: pytest.TempPathFactory) -> None:
    """Each half of the hypercube (six draws): every interval must contain the truth in 5 of the 6, which is at
    least 10 of 12. The draws are the ones their own tests made in this run (made here if this test comes
    first: each is made once)."""
    half_n = DRAWS // 2
    short, lines = [], []
    for half in (0, 1):
        draws = [drawn(tmp_path_factory, seed) for seed in range(half_n * half, half_n * half + half_n)]
        covered = {name: sum(d.found[name][0].contains(d.found[name][1]) for d in draws) for name in TOLERANCE}
        short += [f"draws {half_n * half}-{half_n * half + half_n - 1} {name}: {n}/{half_n}"
                  for name, n in covered.items() if n < half_n - 1]
        lines += [line for d in draws for line in _draw_lines(d)[0]]
    assert not short, "\n".join([*short, "", *lines])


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


BAD_EXCITATIONS = [
    ("wiggle:1Hz", "unknown kind 'wiggle'"), ("chirp:3-1Hz", "the band must rise"),
    ("chirp:0.1-3Hz:-5deg", "the amplitude, deg must be a positive number"), ("chirp:fast", "'fast' is not a band"),
    ("doublet:1-2Hz", "a doublet has one frequency"), ("chirp:1Hz:seed=3", "a seed goes with prbs only"),
]


def _refused_in_one_line(r: subprocess.CompletedProcess[str], says: str) -> None:
    assert r.returncode != 0 and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and says in r.stderr, r.stderr


@pytest.mark.parametrize(("spec", "says"), BAD_EXCITATIONS)
def test_a_bad_excitation_spec_is_one_line(spec: str, says: str) -> None:
    """Each refusal through the command's own function (what run does with --excite is the point); the process's
    exit code and stderr, once, below."""
    with pytest.raises(HpsctlError, match=says):
        parse_excitation(spec)
    _refused_in_one_line(hpsctl_here("run", "--fast", "--duration", "1", "--no-log", "--excite", spec), says)


def test_a_bad_excitation_spec_ends_the_process_non_zero_in_one_line() -> None:
    spec, says = BAD_EXCITATIONS[0]
    _refused_in_one_line(subprocess.run([sys.executable, "-m", "hpsctl", "run", "--fast", "--duration", "1",
                                         "--no-log", "--excite", spec], capture_output=True, text=True, timeout=60),
                         says)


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
    """The command's own function in this process: its options, files and output are the point here (the
    process's start and signals are tests/commands/test_cli.py's, and the Ctrl-C test's above)."""
    return hpsctl_here(*args, cwd=cwd, columns=200)


# The pool session's vehicle is not the defaults: a heavier hull and a slower servo, which only the logs record.
POOL_VEHICLE = ["--set", "vehicle.mass_kg=220", "--set", "fins.servo_rate_dps=200"]


@pytest.fixture(scope="module")
def pool(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One pool session on the simulated board, made by hpsctl run as a team would (once in the suite's run)."""
    return made_once(tmp_path_factory, "pool", _pool_session)


def _pool_session(d: Path) -> None:
    runs = [("incline.csv", ["--scenario", "incline", "--open-loop", "--duration", "60",
                             "--set", "sim.incline_shift_at_s=25"]),
            *[(f"decay{k}.csv", ["--scenario", "decay", "--open-loop", "--duration", "20", "--seed", str(k)])
              for k in (1, 2, 3)],
            # closed loop through the thesis's band: with no band (the default since 2026-12-24) the controller's
            # correction of the sweep's roll biases the fit's damping 8 % low (87.4 against 95.3 N m s; the
            # open-loop log fits best, docs/identify.md)
            ("fin.csv", ["--scenario", "calm", "--duration", "65", "--excite", FIN_SPEC,
                         "--set", "control.deadband_deg=2", "--set", "control.deadband_release_deg=0.5"]),
            ("short.csv", ["--scenario", "calm", "--duration", "8", "--excite", "chirp:0.5-2Hz:3deg:5s"]),
            ("saturated.csv", ["--scenario", "calm", "--duration", "15", "--excite", "prbs:0.5-2Hz:30deg:12s",
                               "--open-loop"]),
            ("tiny.csv", ["--scenario", "calm", "--duration", "35", "--excite", "chirp:0.2-5Hz:0.3deg:30s",
                          "--open-loop"]),
            ("closed.csv", ["--scenario", "calm", "--duration", "15"])]
    with free_roll_unfitted():  # the open-loop runs' summaries are not read: their logs are the session
        for name, args in runs:
            r = _hpsctl("run", "--fast", "--no-dashboard", "--json", "--log", name, *args, *POOL_VEHICLE, cwd=d)
            assert r.returncode == 0, r.stderr


def _identify_json(pool: Path, *args: str) -> dict[str, Any]:
    r = _hpsctl("identify", *args, "--json", cwd=pool)
    assert r.returncode == 0, r.stderr
    out: dict[str, Any] = json.loads(r.stdout)
    return out


def _check_decay_output(pool: Path, dec: dict[str, Any], truth_inertia: float) -> None:
    assert dec["test"] == "decay"
    assert set(dec["estimates"]) >= {"natural_period_s", "damping_ratio", "roll_inertia_kg_m2"}
    for e in dec["estimates"].values():
        assert set(e) == {"value", "ci95", "unit"} and len(e["ci95"]) == 2
    assert dec["estimates"]["roll_inertia_kg_m2"]["value"] == pytest.approx(truth_inertia, rel=0.05)
    assert (pool / "decay.png").stat().st_size > 10_000
    m2 = (pool / "m2.toml").read_text()
    assert "identified from decay1.csv, decay2.csv, decay3.csv on" in m2 and "metacentric_height_m" in m2


def _check_full_config_chain(pool: Path, docs_results: tuple[dict[str, Any], ...]) -> None:
    """The same chain from the run's full config, in-process: the same numbers as the docs' commands."""
    full = pool / "full.toml"
    full.write_text(tomli_w.dumps(to_dict(load_config(overrides=POOL_VEHICLE[1::2]))))
    quiet = Console(file=io.StringIO())
    chain = [(["incline.csv"], "incline", full),
             (["decay1.csv", "decay2.csv", "decay3.csv"], "decay", pool / "f1.toml"),
             (["fin.csv"], "fin", pool / "f2.toml")]
    for k, ((names, test, config), docs) in enumerate(zip(chain, docs_results, strict=True), start=1):
        incline = test == "incline"
        got = identify_logs([pool / n for n in names], test=test, config_path=config, out=pool / f"f{k}.toml",
                            plot=None, weight_kg=5.0 if incline else None, shift_m=0.3 if incline else None,
                            find_gm=False, err=quiet, show=None)
        for name, e in docs["estimates"].items():
            assert got["estimates"][name]["value"] == pytest.approx(e["value"], rel=1e-9), (test, name)
            assert got["estimates"][name]["ci95"] == pytest.approx(e["ci95"], rel=1e-9), (test, name)


def test_pool_session_end_to_end(pool: Path) -> None:
    """incline -> decay -> fin as docs/identify.md writes them (no --config on the first), each --out feeding
    the next --config, then analyze --suggest on the model; the same chain over the run's full config gives
    the same numbers (the first step's --out once held only GM: the 220 kg hull was fitted as the default
    181 kg one, inertia and fin effectiveness 15 % low, and the 200 deg/s servo as 300)."""
    inc = _identify_json(pool, "incline.csv", "--test", "incline", "--weight-kg", "5", "--shift-m", "0.3",
                         "--out", "m1.toml")
    gm = inc["estimates"]["metacentric_height_m"]
    assert gm["value"] == pytest.approx(0.0366, rel=0.05) and gm["ci95"][0] < gm["value"] < gm["ci95"][1]
    dec = _identify_json(pool, "decay1.csv", "decay2.csv", "decay3.csv", "--test", "decay", "--config", "m1.toml",
                         "--out", "m2.toml", "--plot", "decay.png")
    plant = json.loads(_hpsctl("analyze", "--json", *POOL_VEHICLE, cwd=pool).stdout)["plant"]
    _check_decay_output(pool, dec, plant["roll_inertia_total_kg_m2"])
    fin = _identify_json(pool, "fin.csv", "--config", "m2.toml", "--out", "model.toml")
    assert fin["test"] == "fin"
    b = fin["estimates"]["fin_effectiveness_n_m_per_rad"]["value"]
    assert b == pytest.approx(plant["fin_gain_n_m_per_rad"], rel=0.05)
    assert fin["estimates"]["roll_damping_n_m_s"]["value"] == pytest.approx(plant["damping_n_m_s"], rel=0.05)
    s = _hpsctl("analyze", "--suggest", "--config", "model.toml", "--json", cwd=pool)
    assert s.returncode == 0, s.stderr
    suggested = json.loads(s.stdout)
    assert suggested["plant"]["roll_inertia_total_kg_m2"] == pytest.approx(
        dec["estimates"]["roll_inertia_kg_m2"]["value"], rel=1e-6)
    assert suggested["fin"]["gain_margin_db"] >= 6 and suggested["fin"]["phase_margin_deg"] >= 45
    _check_full_config_chain(pool, (inc, dec, fin))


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
    (["closed.csv"], "no release, weight shift or excitation found in this log; pass --test"),
    (["tiny.csv", "--test", "fin", "--out", "tiny.toml"], "the fit is degenerate"),
    (["decay1.csv", "decay2.csv", "decay3.csv", "--test", "decay", "--config", "small_gm.toml", "--out", "bad.toml"],
     "is below the fins' added inertia"),
])
def test_a_log_that_cannot_give_the_test_gets_one_line(pool: Path, args: list[str], says: str) -> None:
    """...and a fit that cannot be right is refused the same way, writing no --out: a chirp far too small for
    the noise (once: fin effectiveness +-9800 written), a GM that makes the total inertia less than the fins'
    added part (once written as vehicle.roll_inertia_kg_m2 = 0.001)."""
    (pool / "small_gm.toml").write_text("[vehicle]\nmass_kg = 220\nmetacentric_height_m = 0.02\n")
    r = _hpsctl("identify", *args, cwd=pool)
    assert r.returncode != 0 and "Traceback" not in r.stderr, r.stderr
    assert says in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (pool / "tiny.toml").exists() and not (pool / "bad.toml").exists()


# -- the release, the gyro, and what a fit must say: logs built for each --------------------------------------

HELD_INERTIA, HELD_STIFFNESS, HELD_QUAD = 12.0, 65.0, 30.0  # a hull like the Underdawg's, total inertia


def _shared(make: Any) -> Any:
    """A test's made-up motion, made once a process for each set of its arguments: several tests fit the same
    seeded releases (the by-hand releases' six hold the three alternating ones four other tests fit), each about a
    second of `solve_ivp`. Its arrays are read-only, so a test that changed one would fail, not another's data."""
    @functools.cache
    def once(**kw: Any) -> Motion:
        m: Motion = make(**kw)
        for a in m:
            if hasattr(a, "setflags"):
                a.setflags(write=False)
        return m

    @functools.wraps(make)
    def shared(**kw: Any) -> Motion:
        return once(**dict(sorted(kw.items())))
    return shared


@_shared
def held_release(*, heel_deg: float = 15.0, wobble_deg: float = 0.15, let_go_s: float = 0.15, bias_dps: float = 0.3,
                 release_s: float = 3.0, duration_s: float = 23.0, seed: int = 0, linear_n_m_s: float = 0.0,
                 quad_law: idf.QuadraticLaw | None = None, moment_rms_n_m: float = 0.0) -> Motion:
    """A decay as divers do it, outside hpsctl's simulator (which holds the hull exactly and lets go at once):
    the hands wobble the held hull (1.3 Hz) and their moment fades over `let_go_s`; the station's rate reads
    `bias_dps` high and its roll the standing error that bias leaves in a 1 s complementary filter. The
    station's view of it, on the grid motion_from_rows gives. `quad_law`: B2 at the swing's amplitude about level
    (the Keulegan-Carpenter drag) instead of HELD_QUAD. `moment_rms_n_m`: a slow random moment on the free hull
    (white noise through two lags at 0.4 Hz, as tests/independent_sim/ draws the divers' and walls')."""
    import numpy as np
    from scipy.integrate import solve_ivp
    from scipy.signal import lfilter

    rng = np.random.default_rng(seed)
    w = 2 * math.pi * 1.3
    amp = math.radians(wobble_deg)
    t = np.arange(0.0, duration_s, 1.0 / 104.0)
    held = t < release_s
    x0 = math.radians(heel_deg) + amp * math.sin(w * release_s)
    hand_n_m = HELD_STIFFNESS * math.sin(x0)

    wn = math.sqrt(HELD_STIFFNESS / HELD_INERTIA)
    grid_t = np.arange(release_s, duration_s + 0.02, 0.01)
    moment = np.zeros_like(grid_t)
    if moment_rms_n_m:  # a stream of its own: the sensor noise stays the seed's
        lag = math.exp(-2 * math.pi * 0.4 * 0.01)
        white = np.random.default_rng((seed, 1)).normal(0.0, 1.0, len(grid_t) + 2000)
        slow = lfilter([(1 - lag) ** 2], [1.0, -2 * lag, lag * lag], white)[2000:]
        moment = moment_rms_n_m * slow / float(np.std(slow))

    def f(s: float, y: Any) -> tuple[float, float]:
        hand = hand_n_m * max(0.0, 1.0 - (s - release_s) / let_go_s) if let_go_s > 0 else 0.0
        quad = HELD_QUAD if quad_law is None else float(quad_law.at(math.hypot(y[0], y[1] / wn)))
        # none to interpolate without a moment: the same sums (np.interp's call is about a fifth of a release's CPU)
        random_n_m = float(np.interp(s, grid_t, moment)) if moment_rms_n_m else 0.0
        return y[1], (hand + random_n_m - quad * y[1] * abs(y[1]) - linear_n_m_s * y[1]
                      - HELD_STIFFNESS * math.sin(y[0])) / HELD_INERTIA

    free = solve_ivp(f, (release_s, duration_s), (x0, amp * w * math.cos(w * release_s)), t_eval=t[~held],
                     rtol=1e-9, atol=1e-12, max_step=0.01)
    roll = np.concatenate([math.radians(heel_deg) + amp * np.sin(w * t[held]), free.y[0]])
    rate = np.concatenate([amp * w * np.cos(w * t[held]), free.y[1]])
    bias = math.radians(bias_dps)
    cmd_t = np.arange(0.0, duration_s, 0.01)
    return Motion(t, roll - bias * 1.0 + rng.normal(0, math.radians(0.02), len(t)),
                  rate + bias + rng.normal(0, math.radians(0.05), len(t)), cmd_t, np.zeros_like(cmd_t),
                  np.full_like(cmd_t, np.nan), np.zeros_like(cmd_t, dtype=bool), 0.005, 0.01)


def _held_fit(motions: list[Motion]) -> idf.Identified:
    return idf.fit_decay(motions, mass_kg=181.44, linear_damping_n_m_s=0.0,
                         metacentric_height_m=HELD_STIFFNESS / (181.44 * 9.80665))


def test_a_release_by_hand_is_found_where_it_happens_and_either_side_gives_the_same_inertia() -> None:
    """Hands that wobble 0.15 deg and let go over 0.15 s, from either side against a +0.3 deg/s gyro offset:
    the fit starts after the hands are clear from the state measured there, and takes the offset out (from
    rest with the release 0.1 s off, the inertia read 2.5 % high and the damping 1.6 % apart by side)."""
    found = {}
    for heel in (15.0, -15.0):
        fit = _held_fit([held_release(heel_deg=heel, seed=k) for k in range(3)])
        found[heel] = (fit.estimates["roll_inertia_kg_m2"].value, fit.estimates["quadratic_damping_n_m_s2"].value)
        assert not fit.warnings, fit.warnings
    for inertia, quad in found.values():
        assert inertia == pytest.approx(HELD_INERTIA, rel=0.005) and quad == pytest.approx(HELD_QUAD, rel=0.01)
    assert found[15.0][0] == pytest.approx(found[-15.0][0], rel=0.003)
    assert found[15.0][1] == pytest.approx(found[-15.0][1], rel=0.01)


def test_the_decay_fits_the_linear_damping_at_rest_beside_the_quadratic() -> None:
    """A hull whose linear damping at rest is 1.5 N m s/rad, three times the config's assumed 0.5: held at 0.5
    the quadratic damping absorbs the difference (it read 10 % high here; 6-31 % on the independent simulator's
    draws), fitted with the config's value as a prior of its own size it is found, and the quadratic with it.
    Mutation checked: the prior's sd at 1e-6 (held at 0.5 through it: +11 %) fails it; here +0.3 %, 1.49 found."""
    motions = [held_release(heel_deg=15.0 * (-1) ** k, seed=k, linear_n_m_s=1.5) for k in range(3)]
    gm = HELD_STIFFNESS / (181.44 * 9.80665)
    held = idf.fit_decay(motions, mass_kg=181.44, linear_damping_n_m_s=0.5, metacentric_height_m=gm)
    fitted = idf.fit_decay(motions, mass_kg=181.44, linear_damping_n_m_s=0.5, linear_damping_sd_n_m_s=0.5,
                           metacentric_height_m=gm)
    quad = fitted.estimates["quadratic_damping_n_m_s2"]
    assert held.estimates["quadratic_damping_n_m_s2"].value > HELD_QUAD * 1.05
    assert quad.contains(HELD_QUAD) and quad.value == pytest.approx(HELD_QUAD, rel=0.03), quad
    assert fitted.estimates["linear_damping_n_m_s"].contains(1.5), fitted.estimates["linear_damping_n_m_s"]
    assert fitted.estimates["roll_inertia_kg_m2"].value == pytest.approx(HELD_INERTIA, rel=0.01)


def test_an_uncalibrated_gyro_is_named_as_such_and_taken_out() -> None:
    fit = _held_fit([held_release(bias_dps=2.0, seed=k) for k in range(3)])
    assert fit.estimates["roll_inertia_kg_m2"].value == pytest.approx(HELD_INERTIA, rel=0.01)
    assert len(fit.warnings) == 3 and all("the gyro is not calibrated" in w and "+2.0 deg/s" in w
                                          for w in fit.warnings), fit.warnings


@_shared
def logged_release(*, heel_deg: float, seed: int, linear_n_m_s: float = 1.5,
                   accel_offset_mg: tuple[float, float, float] = (0.0, 20.0, -20.0), bias_dps: float = 0.3,
                   release_s: float = 3.0, duration_s: float = 23.0) -> Motion:
    """A decay as the board's counts, read as identify reads a log (hpsctl's own station, replayed, and the counts
    scaled as it scales them): a gyro whose offset is constant (`bias_dps`, not calibrated), an accelerometer with
    uncalibrated offsets, the board at the config's lever arm, the hull held still and let go at once. The
    station's roll carries errors that follow the swing (its filter's lag, the lever arm's residue, the offsets'
    share of the roll), and its bias estimate moves with them."""
    import numpy as np
    from scipy.integrate import solve_ivp

    from hpsctl.core import protocol as p
    from hpsctl.core.session import HelloVerdict
    from hpsctl.log.rows import HelloRow, ImuRow
    from hpsctl.runtime.replay import replay

    config = load_config()
    g = 9.80665
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration_s, 1.0 / 104.0)

    def f(_: float, y: Any) -> tuple[float, float]:
        return y[1], -(HELD_QUAD * y[1] * abs(y[1]) + linear_n_m_s * y[1] + HELD_STIFFNESS * math.sin(y[0])) / (
            HELD_INERTIA)

    free = solve_ivp(f, (release_s, duration_s), (math.radians(heel_deg), 0.0), dense_output=True, rtol=1e-10,
                     atol=1e-12)
    roll, rate = free.sol(np.maximum(t, release_s))
    accel = np.where(t < release_s, 0.0, [f(0.0, y)[1] for y in zip(roll, rate, strict=True)])
    _, ry, rz = config.mounting.lever_arm_m
    force = np.column_stack([np.zeros_like(t), -g * np.sin(roll) - accel * rz - rate ** 2 * ry,
                             -g * np.cos(roll) + accel * ry - rate ** 2 * rz])
    gyro = np.column_stack([rate + math.radians(bias_dps), np.zeros_like(t), np.zeros_like(t)])
    # the board's axes: the config's mounting (180 deg about x) turns y and z over
    gyro_counts = np.rint(np.degrees(gyro * [1, -1, -1] + rng.normal(0.0, math.radians(0.05), gyro.shape))
                          / 0.00875).astype(int)
    accel_counts = np.rint((force * [1, -1, -1] / g * 1000.0 + accel_offset_mg + rng.normal(0.0, 1.0, force.shape))
                           / 0.061).astype(int)
    hello = p.Hello(protocol_version=p.PROTOCOL_VERSION, firmware_version=(0, 2, 0), whoami=0x69, accel_fs_code=0,
                    gyro_fs_code=0, odr_code=4, board_uid=7, failsafe_ms=300, max_samples_per_frame=1, flags=0,
                    transport=int(p.Transport.USB), session_nonce=1)
    rows: list[Any] = [HelloRow(0.0, hello, HelloVerdict.NEW_BOARD_OPEN)]
    rows += [ImuRow(float(tk) + 0.002, p.ImuSample(k % 256, round(float(tk) * 1e6), *map(int, gyro_counts[k]),
                                                   *map(int, accel_counts[k])), None) for k, tk in enumerate(t)]
    result = replay(iter(rows), config, open_loop=True, has_commands=False, keep_rows=True, free_roll=False)
    return motion_from_rows(result.rows, 1.0 / config.loop.rate_hz, config=config)


def test_the_releases_rate_offset_is_the_gyros_own_read_against_the_accelerometer() -> None:
    """The gyro's offset is the board's constant where the station's estimate of it moves, and the station's roll
    errs with the swing: find_release takes the offset from the gyro's counts (before the station's bias estimate)
    against the accelerometer's roll (the lever arm's accelerations taken out on both sides of each sample, its
    offsets' share of the roll fitted beside). On releases logged so (an uncalibrated gyro and accelerometer), the
    offset within 3 mdps of the gyro's and the damping split right: B2 +0.6 %, the linear damping at rest -1.5 %.
    Mutation checked: the Motion without its gyro and accelerometer (the offset read off the station's rate and
    roll, as before) reads the offsets 0.27-0.33 deg/s wrong, B2 +9 % and the linear damping 0.95 for 1.5."""
    motions = [logged_release(heel_deg=15.0 * (-1) ** k, seed=k) for k in range(3)]
    offsets_dps = [math.degrees(idf.find_release(m).bias_rad_s) for m in motions]
    assert all(abs(b - 0.3) < 0.003 for b in offsets_dps), offsets_dps
    fit = idf.fit_decay(motions, mass_kg=181.44, linear_damping_n_m_s=0.5, linear_damping_sd_n_m_s=0.5,
                        metacentric_height_m=HELD_STIFFNESS / (181.44 * 9.80665))
    e = fit.estimates
    assert e["quadratic_damping_n_m_s2"].value == pytest.approx(HELD_QUAD, rel=0.015), e["quadratic_damping_n_m_s2"]
    assert e["linear_damping_n_m_s"].value == pytest.approx(1.5, rel=0.05), e["linear_damping_n_m_s"]
    assert e["roll_inertia_kg_m2"].value == pytest.approx(HELD_INERTIA, rel=0.005), e["roll_inertia_kg_m2"]


def test_a_sessions_releases_read_the_gyros_offset_together_unless_they_disagree() -> None:
    """The offset is the board's: the releases of one session read it together (each alone to about 1 mdps),
    unless their own disagree beyond that noise (a board that warmed, or was calibrated, between the logs), when
    each keeps its own. Mutation checked: sharing always (the 0.33 deg/s log read at the others' mean) or never
    fails it."""
    from hpsctl.core.identify.decay import _decay_releases

    motions = [logged_release(heel_deg=15.0 * (-1) ** k, seed=10 + k, duration_s=15.0) for k in range(3)]
    shared = [math.degrees(r.bias_rad_s) for r in _decay_releases(motions)]
    assert max(shared) == min(shared) and shared[0] == pytest.approx(0.3, abs=0.002), shared
    moved = _decay_releases([*motions, logged_release(heel_deg=15.0, seed=13, duration_s=15.0, bias_dps=0.33)])
    own = [math.degrees(r.bias_rad_s) for r in moved]
    assert own[3] == pytest.approx(0.33, abs=0.004) and all(abs(b - 0.3) < 0.006 for b in own[:3]), own


def test_the_offsets_doubt_widens_the_decays_intervals_by_the_releases_scatter(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """An offset read against an uncalibrated accelerometer's roll can be off by more than the gyro's noise says
    (the independent simulator's seed 13: 9-10 mdps, each release's noise 1.2): the releases' scatter beyond their
    noise (DerSimonian and Laird's between-release variance) joins each offset's doubt, and the decay's intervals
    carry it, each offset moved by its standard error and the releases fitted again. Where the offsets agree the
    intervals grow by 1-2 %; where one log's offset is 30 mdps off the others' (read apart), 4-5 times. Mutation
    checked: the offsets' covariance left out (ratio 1.0)."""
    import numpy as np

    from hpsctl.core.identify import decay

    kw: dict[str, Any] = dict(mass_kg=181.44, linear_damping_n_m_s=0.5, linear_damping_sd_n_m_s=0.5,
                              metacentric_height_m=HELD_STIFFNESS / (181.44 * 9.80665))
    agree = [logged_release(heel_deg=15.0 * (-1) ** k, seed=10 + k, duration_s=15.0) for k in range(3)]
    apart = [*agree, logged_release(heel_deg=15.0, seed=13, duration_s=15.0, bias_dps=0.33)]
    _, doubts = decay._releases_and_offset_doubts(apart)
    assert len(doubts) == 4 and all(math.degrees(d.sd_rad_s) > 0.01 for d in doubts), doubts  # noise: 1.5 mdps
    with_doubt = {len(ms): idf.fit_decay(ms, **kw).estimates for ms in (agree, apart)}
    monkeypatch.setattr(decay, "_offset_cov", lambda *a: np.zeros((len(a[4]), len(a[4]))))
    without = {len(ms): idf.fit_decay(ms, **kw).estimates for ms in (agree, apart)}
    for name in ("damping_ratio", "quadratic_damping_n_m_s2"):
        assert 1.0 < with_doubt[3][name].se / without[3][name].se < 1.1, (name, with_doubt[3][name], without[3][name])
        assert with_doubt[4][name].se / without[4][name].se > 3.0, (name, with_doubt[4][name], without[4][name])
    b2 = with_doubt[4]["quadratic_damping_n_m_s2"]
    assert b2.ci95[0] <= HELD_QUAD <= b2.ci95[1], b2


def test_a_damaged_hello_row_leaves_the_release_to_the_stations_rate_and_roll() -> None:
    """A log's HELLO row that is not hex, or not a HELLO, gives no scaling of the counts (the release's offset is then
    read off the station's rate and roll, as for rows without the config), not a traceback."""
    from hpsctl.core.identify.motion import _scaler

    assert _scaler("zz", Config(), None) is None
    assert _scaler("0102", Config(), None) is None
    assert _scaler(None, Config(), None) is None


def test_a_release_shorter_than_a_period_warns() -> None:
    period = 2 * math.pi * math.sqrt(HELD_INERTIA / HELD_STIFFNESS)
    fit = _held_fit([held_release(duration_s=3.0 + 0.8 * period, seed=0), held_release(seed=1)])
    assert [w for w in fit.warnings if "less than one period" in w] == [
        w for w in fit.warnings if w.startswith("release 1 has")], fit.warnings
    assert len(fit.warnings) == 1


def _rows_of(m: Motion, *, clip_counts: int | None) -> list[Any]:
    """A motion as the log's rows (8.75 mdps per count on the roll axis), the gyro clipped at `clip_counts`."""
    from hpsctl.log.rows import LogRow

    rows: list[Any] = []
    for k, t in enumerate(m.t_s):
        rate_dps = math.degrees(float(m.rate_rad_s[k]))
        counts = round(rate_dps / 0.00875)
        if clip_counts is not None:
            counts = max(-clip_counts, min(clip_counts, counts))
            rate_dps = counts * 0.00875
        rows.append(LogRow(float(t) + 0.002, "imu", round(float(t) * 1e6), k % 256, 0, 0, 16384, counts, 3, -2,
                           math.degrees(float(m.roll_rad[k])), rate_dps))
    for t in m.cmd_t_s:
        rows.append(LogRow(float(t), "cmd", port_deg=0.0, starboard_deg=0.0, state="open-loop"))
    rows.sort(key=lambda r: r.host_time_s)
    return rows


def test_clipped_gyro_counts_warn() -> None:
    """The gyro's counts held at +-1486 (13 deg/s), as a gyro set to too small a range does; not at full scale."""
    m = held_release(seed=0)
    clipped = motion_from_rows(_rows_of(m, clip_counts=1486), 0.01)
    assert clipped.gyro_clipped > 10
    warnings = idf.fit_decay([clipped], mass_kg=181.44, linear_damping_n_m_s=0.0, metacentric_height_m=0.0365).warnings
    assert len(warnings) == 1 and "the gyro clipped" in warnings[0] and "13.0 deg/s" in warnings[0], warnings
    assert motion_from_rows(_rows_of(m, clip_counts=None), 0.01).gyro_clipped == 0


def test_the_board_clock_is_placed_on_the_hosts() -> None:
    """A board crystal 0.5 % fast: the samples land where the host saw them, not 0.1 s off after 20 s, and the
    host's seconds per board second are found (the fin fit times the servo's pulses by them)."""
    m = held_release(seed=0)
    rows = [r._replace(board_time_us=round(r.board_time_us * 1.005)) if r.kind == "imu" else r
            for r in _rows_of(m, clip_counts=None)]
    placed = motion_from_rows(rows, 0.01)
    assert float(placed.t_s[1] - placed.t_s[0]) == pytest.approx(1 / 104, rel=2e-4)
    assert placed.host_per_board == pytest.approx(1 / 1.005, rel=2e-4)


def _fin_motion(true: Config, spec: str, seed: int = 0, *, plant: Config | None = None) -> Motion:
    """An open-loop fin test at speed; `plant`: the simulated vehicle, where it is not the station's config."""
    board_config = true if plant is None else plant
    sink = Rows()
    sc = make_scenario("calm", board_config)
    clock = SimClock()
    board = SimBoard(board_config, sc, seed)
    link = SimLink(board, clock, 0.0, 0.0, seed)
    link.open()
    station = Station(true, open_loop=True, excitation=parse_excitation(spec))
    metrics = RunMetrics(station.period_s, true.control.deadband_deg, station.mixer.delta_limit_deg, 0.0)
    loop = ControlLoop(station=station, link=link, clock=clock, metrics=metrics, log=sink, truth=link)
    loop.run(65.0, threading.Event())
    assert loop.error is None
    return motion_from_rows(sink.rows, 1.0 / true.loop.rate_hz)


def _fin_fit(m: Motion, true: Config, *, servo_rate_dps: float | None = None) -> idf.Identified:
    at = linear_model(true.vehicle, true.fins)
    return idf.fit_fin(m, inertia_kg_m2=at.inertia_kg_m2, speed_m_s=true.vehicle.speed_m_s,
                       servo_rate_dps=servo_rate_dps or true.fins.servo_rate_dps,
                       quadratic_damping_n_m_s2=true.vehicle.roll_damping_quadratic_n_m_s2,
                       lift_lag=idf.lift_lag_at(true.fins, true.vehicle.speed_m_s))


def test_the_fin_fit_warns_of_an_excitation_small_for_the_noise() -> None:
    """A 1 deg chirp: fitted, with its wide interval said (0.3 deg is refused: the pool test above)."""
    true = load_config()
    fit = _fin_fit(_fin_motion(true, "chirp:0.2-5Hz:1deg:60s"), true)
    assert len(fit.warnings) == 1 and "the excitation is small for the noise" in fit.warnings[0], fit.warnings
    assert not _fin_fit(_fin_motion(true, "chirp:0.2-5Hz:8deg:60s", seed=1), true).warnings


def test_the_fin_fit_warns_of_a_servo_slower_than_the_config() -> None:
    """A 60 deg/s servo fitted as the config's 300: the residual says so (fin effectiveness came out 22 % low)."""
    true = load_config(overrides=["fins.servo_rate_dps=60"])
    fit = _fin_fit(_fin_motion(true, FIN_SPEC), true, servo_rate_dps=300.0)
    assert len(fit.warnings) == 1 and "the servo looks slower than fins.servo_rate_dps = 300" in fit.warnings[0]
    assert "60 deg/s fits" in fit.warnings[0], fit.warnings


def test_the_fin_fit_warns_of_lift_saturating() -> None:
    """Fins that stall at 6 deg (the station's config says 22) under a 16 deg chirp: never at the command limit,
    so nothing else tells."""
    true = load_config()
    stalling = load_config(overrides=["fins.stall_deg=6", "fins.stall_margin_deg=0"])
    fit = _fin_fit(_fin_motion(true, "chirp:0.2-5Hz:16deg:60s", plant=stalling), true)
    assert len(fit.warnings) == 1 and "the fins' lift saturates during the excitation" in fit.warnings[0], fit.warnings


def test_an_inclining_test_with_an_uncalibrated_gyro_gives_the_same_gm_either_way() -> None:
    """An inclining log with a 2 deg/s roll-gyro offset left uncalibrated, either way: the same GM as each other
    and within 3 % of the truth, its interval holding it. Issue 26 found GM +15 to +19 % with such a bias and no
    warning, when the estimator learnt a bias over 20 s: the heel before the move held more of the bias's error
    than the heel after. The estimator now learns it from the hull's still start and at the Kalman rate
    (core/estimator.py): -1.2 and -1.6 % here, 0.4 % apart (-1.4 % with the default 0.3 deg/s), and -1.7 and
    -1.8 % on the independent simulator (seed 100). Mutation checked: without the still start-up the two are
    1.1 % apart, which fails it."""
    truth = load_config().vehicle.metacentric_height_m
    gm = []
    for bias_dps in (2.0, -2.0):
        cfg = load_config(overrides=[f"sim.sensor.gyro_bias_dps=[{bias_dps}, 0.0, 0.0]"])
        fit = idf.fit_incline(_motion(cfg, "incline", 60.0, 0), weight_kg=WEIGHT_KG, shift_m=SHIFT_M,
                              mass_kg=cfg.vehicle.mass_kg).estimates["metacentric_height_m"]
        assert fit.contains(truth) and abs(fit.value / truth - 1.0) < 0.03, (bias_dps, fit)
        gm.append(fit.value)
    assert abs(gm[0] / gm[1] - 1.0) < 0.007, gm


def test_a_linear_damping_at_rest_below_zero_is_held_at_zero() -> None:
    """Skin friction only takes energy out: where the swings and the prior put the hull's linear damping below
    zero (here a prior of -1 +- 0.01 on a hull with none), the fit takes the most likely hull with it at zero, the
    quadratic moved with it along their covariance, and says so; the interval stays the unconstrained one's.
    Mutation checked: without the floor the linear damping reads -0.65 and the quadratic 7 % high (here +0.1 %)."""
    motions = [held_release(heel_deg=15.0 * (-1) ** k, seed=k) for k in range(3)]
    fit = idf.fit_decay(motions, mass_kg=181.44, linear_damping_n_m_s=-1.0, linear_damping_sd_n_m_s=0.01,
                        metacentric_height_m=HELD_STIFFNESS / (181.44 * 9.80665))
    linear = fit.estimates["linear_damping_n_m_s"]
    assert linear.value == pytest.approx(0.0, abs=1e-9) and linear.ci95[0] < 0.0 < linear.ci95[1], linear
    assert fit.estimates["quadratic_damping_n_m_s2"].value == pytest.approx(HELD_QUAD, rel=0.02)
    assert any("held at 0" in n for n in fit.notes), fit.notes


def test_an_interval_counts_the_batches_that_carry_its_variance() -> None:
    """A decay's information is in its first swings: the t quantile of an interval takes the degrees of freedom of
    its variance from the batches' shares (Satterthwaite's), not their count. Ten equal batches give 10; one
    batch carrying nearly all of it gives about 1; a part known without sampling error (a prior's) adds to them.
    On the held releases the damping ratio's interval is wider than the batches' count made it (mutation checked:
    effective_dof returning the count fails it)."""
    import numpy as np
    from scipy.stats import t

    from hpsctl.core.identify.intervals import effective_dof

    h = np.array([1.0, 0.0])
    assert effective_dof(np.array([[1.0, 5.0]] * 10), h) == pytest.approx(10.0)
    assert effective_dof(np.array([[10.0, 0.0]] + [[0.1, 0.0]] * 9), h) == pytest.approx(1.0, abs=0.01)
    assert effective_dof(np.array([[1.0, 0.0]] * 4), h, known_var=4.0) == pytest.approx(16.0)
    fit = _held_fit([held_release(heel_deg=15.0 * (-1) ** k, seed=k) for k in range(3)])
    zeta = fit.estimates["damping_ratio"]
    batches = 3 * int(20.0 / 2.0)  # 2 s batches of each release's 20 s of free roll
    assert (zeta.ci95[1] - zeta.value) / zeta.se > t.ppf(0.975, batches - 5) * 1.02, zeta


def test_the_decay_intervals_count_what_the_fit_took_in_of_the_first_swings_error(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Held releases under a slow random moment (0.3 N m rms, white noise through two lags at 0.4 Hz): the moment's
    effect on the first swings, which carry most of the information, is what moves the estimates, and the fit takes
    in part of it, so those batches' residuals under-count it; the decay's intervals take each batch's share
    through its leverage (intervals.iv_influence, leverage_corrected). Here the damping ratio's standard error is
    1.2 times plain batch means' (the factor is the fit's shape, not the moment's size) and its interval holds the
    truth (the ratio at 15 deg: 0.278, read 0.258 +- 0.042). Mutation checked: fit_decay's regression without the
    correction fails it (1.00)."""
    from hpsctl.core.identify.intervals import iv_influence

    motions = [held_release(heel_deg=15.0 * (-1) ** k, seed=k, moment_rms_n_m=0.3, duration_s=18.0)
               for k in range(3)]
    fit = _held_fit(motions)
    monkeypatch.setattr("hpsctl.core.identify.decay.iv_influence", lambda *args, **_: iv_influence(*args))
    plain = _held_fit(motions)
    zeta, zeta_plain = fit.estimates["damping_ratio"], plain.estimates["damping_ratio"]
    amplitude = math.radians(15.0)  # held there, let go from it (about level: no list)
    truth = (8.0 / (3.0 * math.pi) * HELD_QUAD * math.sqrt(HELD_STIFFNESS / HELD_INERTIA) * amplitude
             / (2.0 * math.sqrt(HELD_STIFFNESS * HELD_INERTIA)))
    assert zeta.se > 1.1 * zeta_plain.se, (zeta, zeta_plain)
    assert zeta.contains(truth), (zeta, truth)
    assert fit.estimates["quadratic_damping_n_m_s2"].contains(HELD_QUAD), fit.estimates["quadratic_damping_n_m_s2"]


def test_the_decay_fits_the_still_water_drag_through_its_keulegan_carpenter_law() -> None:
    """A fin swinging in still water meets its own wake: its drag coefficient follows KC^(-1/3), several times the
    steady one and growing as the swing shrinks (fins.kc_drag_scale). Released from 15 deg into that drag at 1.3x
    the config's law, a p|p| model reads the quadratic damping 14 % high and the inertia 1.3 % low; the fit through
    the config's law finds its level (1.302), B2 at the releases' amplitude (-0.3 %) and the inertia (+0.05 %).
    Mutation checked: the law's shape taken as 1 in the regression (_DecaySetup.shape returning None) fails it."""
    from hpsctl.commands.identify import still_water_law
    from hpsctl.runtime.config_file import load_config

    underdawg = still_water_law(load_config(overrides=["fins.kc_drag_scale=8"]))
    assert underdawg is not None and still_water_law(load_config(overrides=["fins.kc_drag_scale=0"])) is None
    # the Underdawg's fins' law (B2 217 at 15 deg, 369 at 3) on this lighter hull: its shape at an eighth of its level
    law = idf.QuadraticLaw(underdawg.amplitude_rad, tuple(0.12 * b for b in underdawg.n_m_s2))
    true_law = idf.QuadraticLaw(law.amplitude_rad, tuple(1.3 * b for b in law.n_m_s2))
    motions = [held_release(heel_deg=15.0 * (-1) ** k, seed=k, quad_law=true_law) for k in range(3)]
    fit = idf.fit_decay(motions, mass_kg=181.44, linear_damping_n_m_s=0.0,
                        metacentric_height_m=HELD_STIFFNESS / (181.44 * 9.80665), quadratic_law=law)
    e = fit.estimates
    assert e["roll_inertia_kg_m2"].value == pytest.approx(HELD_INERTIA, rel=0.01), e["roll_inertia_kg_m2"]
    scale = e["still_water_drag_scale"]
    assert scale.value == pytest.approx(1.3, rel=0.02) and scale.contains(1.3), scale
    held = 0.985 * math.radians(15.0)  # the hands' stiffness holds the hull a little short of their heel
    assert e["quadratic_damping_n_m_s2"].value == pytest.approx(float(true_law.at(held)), rel=0.03)
    plain = _held_fit(motions)  # a constant B2: the drag's growth as the swing shrinks goes elsewhere
    assert plain.estimates["quadratic_damping_n_m_s2"].value > 1.1 * float(true_law.at(held))
    assert plain.estimates["roll_inertia_kg_m2"].value < 0.99 * HELD_INERTIA


def test_the_decay_writes_the_still_water_law_scaled_by_its_fitted_level() -> None:
    """--out holds the config's still-water law times the decay's level (the fins' Keulegan-Carpenter drag and the
    hull's quadratic damping alike), and for the fin test at speed the steady cross flow (the excess fades under
    way); a level outside 0.5-2 of the law's is said. Mutation checked: writing kc_drag_scale unscaled fails it."""
    from hpsctl.commands.identify import fins_cross_flow_n_m_s2, identified_values
    from hpsctl.runtime.config_file import load_config

    model = load_config(overrides=["fins.kc_drag_scale=8"])
    v = model.vehicle

    def decay(scale: float) -> idf.Identified:
        est = {"roll_inertia_kg_m2": Estimate(40.0, (39.0, 41.0), "kg m^2", 0.5),
               "quadratic_damping_n_m_s2": Estimate(250.0, (240.0, 260.0), "N m s^2/rad^2", 5.0),
               "still_water_drag_scale": Estimate(scale, (0.95 * scale, 1.05 * scale), "", 0.025 * scale)}
        return idf.Identified("decay", est, 0.1, "deg", 100, (), (), ())

    out, warnings = identified_values(decay(1.3), model)
    assert out["fins"]["kc_drag_scale"] == pytest.approx(1.3 * 8.0) and not warnings
    assert out["fins"]["kc_drag_max"] == pytest.approx(1.3 * model.fins.kc_drag_max)
    assert out["vehicle"]["roll_damping_quadratic_n_m_s2"] == pytest.approx(1.3 * v.roll_damping_quadratic_n_m_s2)
    assert out["identified"]["quadratic_damping_n_m_s2"] == pytest.approx(
        1.3 * v.roll_damping_quadratic_n_m_s2 + fins_cross_flow_n_m_s2(model))
    _, warnings = identified_values(decay(3.0), model)
    assert len(warnings) == 1 and "3.00 times what the config's law gives" in warnings[0], warnings
