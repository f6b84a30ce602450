"""`identify` held to a simulator it was not written with (issue 26, item 1: tests/independent_sim/).

Twenty pool sessions drawn with every unknown over 1/3x to 3x of its nominal and the nuisances (divers' hands
that wobble and let go slowly, gyro bias with and without a calibration, lever arm, mounting, ODR and board-clock
errors, the pilot's torque and pedal ripple, random moments), and four clean ones, each run through the chain
docs/identify.md gives, as it is written there (step 1 without --config, each later step on the one before's
--out), through the CLI's own function. Each estimate's 95 % interval must contain the truth in at least 18 of
20 sessions, and on the clean ones every estimate must be within 3 % of the truth.

The logs are written once and cached under the temporary directory (tests/independent_sim/cache.py); the table
of what identify achieves is written beside them (coverage-WORLD.md) and shown in each failing assertion.

HPSCTL_INDEPENDENT_WORLD picks the simulator's world (tests/independent_sim/truth.py, World): quasi-steady (the
default), unsteady (Theodorsen's lift with its added-mass moments, Keulegan-Carpenter drag in still water) or
unsteady-midchord (the same with the fins' stock at mid-chord), or lag-only (a diagnostic: the lag of the lift
alone, without the pitching fin's rate terms).
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import pytest
from rich.console import Console

from hpsctl.commands import identify as identify_command
from hpsctl.commands import replay as replay_command
from hpsctl.core.errors import HpsctlError
from tests.independent_sim import Session, draw
from tests.independent_sim.cache import cache_root, sessions
from tests.independent_sim.session import write_coast
from tests.independent_sim.truth import World

# Writing the 24 sessions takes minutes and fitting them about 5 CPU-minutes: more than the whole suite may
# spend (README, "Run the whole test suite"), so it runs on request, alone:
# HPSCTL_SLOW_TESTS=1 .venv/bin/python -m pytest tests/commands/test_identify_independent.py (the draws' own checks
# run always)
slow = pytest.mark.skipif(not os.environ.get("HPSCTL_SLOW_TESTS"), reason=(
    "identify on the independent simulator: 24 pool sessions, minutes of CPU; run it with "
    "HPSCTL_SLOW_TESTS=1 python -m pytest tests/commands/test_identify_independent.py"))

WORLD = World(os.environ.get("HPSCTL_INDEPENDENT_WORLD", World.QUASI_STEADY.value))
NUISANCE_SEEDS = tuple(range(20))
CLEAN_SEEDS = tuple(range(100, 104))
NEEDED_COVERED = 18  # of 20
CLEAN_BIAS = 0.03
ESTIMATES = ("metacentric_height_m", "roll_inertia_kg_m2", "quadratic_damping_n_m_s2", "natural_period_s",
             "damping_ratio", "fin_effectiveness_n_m_per_rad", "roll_damping_n_m_s", "loop_delay_s",
             "stiffness_n_m_per_rad")
# What identify does not meet yet, as measured on `ident` (2026-12-24 09:14, the decay's linear damping at rest
# fitted with a prior three times the config's value): no session refused; covered GM 19/20, inertia 19/20,
# quadratic damping 18/20 (seeds 1, 11), period 19/20, fin effectiveness, damping at speed and stiffness 20/20;
# damping ratio 17/20 (5, 11, 14), delay 17/20 (1, 2, 18). Clean within 2.5 % but the delay (-4.0 %, seed 101).
# Seed 11 (a 1.9 s period) misses GM, inertia, period, quadratic damping and damping ratio at once with intervals
# of 0.2-0.6 %: GM and the inertia still hold 18 of 20 with it. docs/identify.md has the table and what was
# measured of the rest.
# On `fit` (2026-12-24, fifth session: the draws re-drawn with the team fins at 0.27-0.77 m) covered GM 18/20,
# inertia 18/20, quadratic damping 17/20, period 19/20, damping ratio 14/20, fin effectiveness 20/20, damping at
# speed 19/20, delay 18/20, stiffness 20/20; clean within 1.1 % but the quadratic damping (+3.1 %) and the delay
# (-4.1 %, seed 101, inside its +-4.4 % interval). docs/identify.md has the tables.
# On `decay` (2026-12-24, sixth session: the decay's interval takes its t quantile from the batches that carry its
# variance, and a linear damping at rest the swings put below 0 is held at 0): covered GM 18, inertia 18, quadratic
# damping 19 (before 17), period 19, damping ratio 16 (before 14: seeds 1, 2, 11, 12 miss by +5.7, +9.8, +11.1,
# -7.1 % with intervals of 3-8 %); clean within 1.1 % but the quadratic damping (+3.1 %, seed 101, as before: the
# clean draws read the linear damping at rest 5-15 % low and the quadratic 0.4-3.1 % high, not traced). The same
# on the logs written with Keulegan-Carpenter drag on by hpsctl's defaults (the team's config here says off), fin
# estimates unchanged. Unsteady world's still water, the decay fitted through the config's law: GM 17, inertia 18
# (11), B2 20 (12), period 19 (7), damping ratio 15 (6), clean within 1.1 % (measured on the cached logs with the
# team's config given the law, before the default changed).
# The worlds, measured 2026-12-24 (fifth session) with `fins`'s identify (covered of 20; clean errors):
# quasi-steady: GM 18, inertia 18, B2 17 (clean up to +6.0 %), period 19, damping ratio 15, fin effectiveness 20
# (+3.8 %), damping at speed 19 (+3.9 %), delay 18, stiffness 19: seed 101 carries the clean maxima.
# unsteady: every fin test refused as degenerate (above ~0.9 Hz the quarter-chord fins' moment is the water their
# pitching throws, not their lift); still water: GM 17, inertia 12 (clean -1.3 to -4.6 %), B2 12 (-2.7 to -7.4 %),
# period 7, damping ratio 6 (+5.7 to +10.0 %); seed 18's decay refused (inertia below the fins' added part).
# lag-only: fin effectiveness 0 (clean down to -39 %), damping at speed 0 (down to -76 %), delay 15, stiffness 14.
# unsteady-midchord: still water as unsteady; every fin test refused (degenerate, "did not follow the fins", or a
# lift slope past 2 pi): the pitch-rate terms alone (3/4-chord downwash, apparent camber) lead the lift by 56-81 deg
# from 0.5 to 2 Hz.
# On `fin` (2026-12-24, sixth session): the independent servo's slew ran on past its target until the next event
# (a float tolerance in servo.py, fixed: the hull felt the fins early, which the fit read as 0.9 ms less delay);
# GM's interval carries the accelerometer's calibration error; the fin fit takes the pedal ripple out and times
# the servo's pulses by the board's crystal. Covered GM 20/20 (seeds 11 and 13 had missed with intervals of
# 0.2-0.3 %: an uncalibrated 29 mg z offset, a calibration's 0.5 % scale error), inertia 20/20, quadratic damping
# 18/20, period 19/20, damping ratio 14/20, fin effectiveness 20/20, damping at speed 19/20, delay 15/20 (seeds 0,
# 2, 4, 5, 10: confident offsets of -23 to +16 %), stiffness 19/20; clean within 0.8 % but the quadratic damping
# (+3.1 %, seed 101). The delay with the slew fixed alone: 17/20, clean -0.6 to +0.8 %.
# On `delay` (2026-12-24, seventh session): the five delay misses were the board's crystal (each came back inside
# its interval with the clock error at 0, not with the speed ripple, cadence ripple or ODR error off): its pulses
# slide past the ticks, and where a pulse first takes a newer command sits in the chirp's slow start, which hardly
# tells it; the fit scans the pulses' assignments whole and the interval spans those the residual cannot tell
# apart (batches of 6 s). Delay 20/20 (worst -23.0 %, seed 10, inside its interval 39 % wide), clean -0.6..+0.8 %;
# the rest unchanged.
# On `damping` (2026-12-24, seventh session): the clean draws' split traced to find_release's rate offset (read off
# the station's roll, whose own errors follow the swing: on six noise draws of each clean seed the linear damping
# read -11 to -1 %, the quadratic +0.1 to +1.3 %). Each release's constant moment fitted with a drift (a line in
# time) took them to -2 to +2 % and -0.3 to +0.4 % and the cached table to GM 20, inertia 20, B2 19, period 20,
# damping ratio 16 (seeds 2, 6, 12, 13), clean within 0.8 % but B2 +2.5 % (seed 101, its noise), but it narrowed
# hpsctl's own held releases' intervals below their error: not kept (docs/identify.md). Main's table holds.
# On `ratio` (2026-12-24, eighth session): the decay's batches taken through their leverage on the estimate (CR2,
# core/identify/intervals.py iv_influence): covered GM 20, inertia 20, quadratic damping 20 (before 19), period 19,
# damping ratio 18 (before 16; seeds 2 and 12 miss, +9.8 % in +-5.9 % and -7.1 % in +-3.7 %), fin effectiveness 20,
# damping at speed 19, delay 20, stiffness 19; clean as before (within 0.8 % but the quadratic damping's +3.1 %, seed
# 101). Seeds 11 and 12's damping ratio (uncalibrated) is a bias of the accelerometer's offsets, there with the
# random moments off and gone with the offsets alone off (docs/identify.md): seed 11 is now inside by its width.
# On `offset` (2026-12-24, eighth session): find_release reads the gyro's offset from its own counts (before the
# station's bias estimate) against the accelerometer's roll, the session's releases together where they agree within
# their noise: covered GM 20, inertia 20, B2 20, period 20, damping ratio 17, fin effectiveness 20, damping at speed
# 19, delay 20, stiffness 19; clean within 3 % (B2 -0.6, +2.7, -0.1, -0.4 %; seed 101's +2.7 % is its noise draw's:
# +2.67 % with the exact offset). docs/identify.md has the table.
# Both merged, each gyro offset's doubt (its noise and the releases' scatter beyond it) carried into the decay's
# intervals (the lead, eighth session): GM 20, inertia 20, B2 20, period 20, damping ratio 18 (seeds 2 and 12
# miss), fin effectiveness 20, damping at speed 19, delay 20, stiffness 19; clean within 3 % (B2 +2.7 %, seed 101).
NOT_YET_COVERED: frozenset[str] = frozenset()
NOT_YET_UNBIASED: frozenset[str] = frozenset()
# In the quasi-steady world the independent simulator's fins lift without lag (tests/independent_sim/pool.py:
# E(v) delta) and their still-water drag has one coefficient, where hpsctl's defaults give them Wagner's lag
# (fins.wagner_*) and a Keulegan-Carpenter drag (fins.kc_drag_*), which identify takes as known physics: so there its
# team's config says what its fins are, and those logs are cached apart. In the unsteady worlds the team keeps
# hpsctl's lagging fins and their still-water law (the independent plate drag's level differs: Graham's 9.0 and a
# scatter of 0.6-1.2 against hpsctl's 8, its floor 1.98 against 1.2).
QUASI_STEADY_WORLD = WORLD is World.QUASI_STEADY


@contextmanager
def world() -> Iterator[Path]:
    """The sessions' cache, with the team config the independent world's fins call for (QUASI_STEADY_WORLD)."""
    from tests.independent_sim import cache, session

    if not QUASI_STEADY_WORLD:
        yield cache_root()
        return
    team = session.team_config

    def quasi_steady_team(truth: object) -> dict[str, object]:
        config = team(truth)  # type: ignore[arg-type]
        # its fins lift without lag, and their still-water drag has one coefficient (no Keulegan-Carpenter law)
        config["fins"] = {**config["fins"], "wagner_a1": 0.0, "wagner_a2": 0.0,  # type: ignore[dict-item]
                          "kc_drag_scale": 0.0}
        return config

    root = cache_root().with_name(cache_root().name + "-quasi-steady")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(session, "team_config", quasi_steady_team)
        mp.setattr(cache, "cache_root", lambda: root)
        yield root


@dataclass(frozen=True, slots=True)
class Estimate:
    value: float
    lo: float
    hi: float


@dataclass(frozen=True, slots=True)
class ChainResult:
    seed: int
    clean: bool
    expected: dict[str, float]
    estimates: dict[str, Estimate]
    errors: tuple[str, ...]  # a step's one-line refusal, and the steps it left without their --config


def _step(logs: list[Path], *, test: str, config: Path | None, out: Path, weight_kg: float | None = None,
          shift_m: float | None = None) -> dict[str, Estimate]:
    summary = identify_command.execute(logs, test=test, config_path=config, out=out, plot=None, weight_kg=weight_kg,
                                       shift_m=shift_m, find_gm=False, err=Console(stderr=True, quiet=True),
                                       show=None)
    return {k: Estimate(e["value"], *e["ci95"]) for k, e in summary["estimates"].items()}


def docs_chain(session: Session, work: Path) -> ChainResult:
    """docs/identify.md's three identify commands, as written, on one session's logs."""
    work.mkdir(parents=True, exist_ok=True)
    for old in work.glob("*.toml"):
        old.unlink()
    estimates: dict[str, Estimate] = {}
    errors: list[str] = []
    step1, step2, model = work / "step1.toml", work / "step2.toml", work / "model.toml"
    steps: tuple[tuple[str, Callable[[], dict[str, Estimate]]], ...] = (
        ("incline", lambda: _step([session.incline], test="incline", config=None, out=step1,
                                  weight_kg=session.weight_kg, shift_m=session.shift_m)),
        ("decay", lambda: _step(list(session.decays), test="decay", config=step1, out=step2)),
        ("fin", lambda: _step([session.fin], test="fin", config=step2, out=model)),
    )
    for name, run in steps:
        if errors:
            errors.append(f"{name}: not run (no --config from the step before)")
            continue
        try:
            estimates.update(run())
        except HpsctlError as e:
            errors.append(f"{name}: {e}")
    return ChainResult(session.truth.seed, session.truth.clean, session.expected, estimates, tuple(errors))


def _chain_in(args: tuple[Session, Path]) -> ChainResult:
    return docs_chain(*args)


def relative_error(r: ChainResult, name: str) -> float:
    e = r.estimates.get(name)
    return math.inf if e is None else e.value / r.expected[name] - 1.0


def covered(r: ChainResult, name: str) -> bool:
    e = r.estimates.get(name)
    return e is not None and e.lo <= r.expected[name] <= e.hi


def coverage_table(results: list[ChainResult]) -> str:
    noisy = [r for r in results if not r.clean]
    clean = [r for r in results if r.clean]
    lines = [f"World: {WORLD.value}", "",
             "| estimate | intervals containing the truth | worst error (nuisances) | worst error (clean) | "
             "clean, each |", "|---|---|---|---|---|"]
    for name in ESTIMATES:
        n_cov = sum(covered(r, name) for r in noisy)
        worst = max((relative_error(r, name) for r in noisy), key=abs)
        worst_clean = max((relative_error(r, name) for r in clean), key=abs)
        each = " ".join(f"{relative_error(r, name):+.1%}" for r in clean)
        lines.append(f"| {name} | {n_cov}/{len(noisy)} | {worst:+.1%} | {worst_clean:+.1%} | {each} |")
    failed = [f"seed {r.seed}{' (clean)' if r.clean else ''}: {'; '.join(r.errors)}" for r in results if r.errors]
    return "\n".join([*lines, *(["", *failed] if failed else [])])


@pytest.fixture(scope="module")
def results(tmp_path_factory: pytest.TempPathFactory) -> list[ChainResult]:
    workers = min(2, os.cpu_count() or 1)
    with world() as root:
        all_sessions = sessions([(s, False) for s in NUISANCE_SEEDS] + [(s, True) for s in CLEAN_SEEDS],
                                workers=workers, world=WORLD)
    work = tmp_path_factory.mktemp("identify-independent")
    jobs = [(s, work / s.directory.name) for s in all_sessions]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        out = list(pool.map(_chain_in, jobs))
    (root / f"coverage-{WORLD.value}.md").write_text(coverage_table(out) + "\n", encoding="utf-8")
    return out


def _marked(names: frozenset[str], reason: str) -> list[object]:
    return [pytest.param(n, marks=pytest.mark.xfail(strict=False, reason=reason)) if n in names else n
            for n in ESTIMATES]


@slow
@pytest.mark.parametrize("name", _marked(NOT_YET_COVERED, "issue 26: identify's interval misses the independent "
                                                          "simulator's truth too often (items 2-6)"))
def test_each_interval_contains_the_truth_in_18_of_20(results: list[ChainResult], name: str) -> None:
    noisy = [r for r in results if not r.clean]
    n = sum(covered(r, name) for r in noisy)
    assert n >= NEEDED_COVERED * len(noisy) / 20, f"{name}: {n}/{len(noisy)} covered\n{coverage_table(results)}"


@slow
@pytest.mark.parametrize("name", _marked(NOT_YET_UNBIASED, "issue 26: identify is biased on clean independent "
                                                           "sessions (items 2-4)"))
def test_clean_sessions_are_identified_within_3_percent(results: list[ChainResult], name: str) -> None:
    clean = [r for r in results if r.clean]
    worst = max((relative_error(r, name) for r in clean), key=abs)
    assert abs(worst) <= CLEAN_BIAS, f"{name}: worst {worst:+.1%}\n{coverage_table(results)}"


def test_the_draws_span_a_third_to_three_times_every_unknown() -> None:
    """The twenty draws reach into both ends of the range of each unknown (1/3x to 3x, or to what physics allows:
    tests/independent_sim/truth.py), not only the middle."""
    from tests.independent_sim.truth import CEILING, NOMINAL

    truths = [draw(s) for s in NUISANCE_SEEDS]
    delay = [t.link_up_s + t.link_down_s + t.servo_dead_s for t in truths]
    for name, nominal in NOMINAL.items():
        values = delay if name == "transport_delay_s" else [getattr(t, name) for t in truths]
        ratios = [v / nominal for v in values]
        ceiling = CEILING.get(name, 3.0)
        assert min(ratios) >= 1 / 3 - 1e-9 and max(ratios) <= ceiling + 1e-9, name
        assert min(ratios) < 3 ** -0.5 and max(ratios) > ceiling ** 0.5, f"{name}: {min(ratios):.2f}-{max(ratios):.2f}"
    assert {t.calibration is None for t in truths} == {True, False}  # calibrated and uncalibrated boards


def test_every_draw_is_a_vehicle_that_can_exist() -> None:
    """Against the team's fins as hpsctl's config describes them (its own added-inertia and lift formulas, not
    the draw's): a total inertia above the water the fins carry, a lift slope below the thin aerofoil's 2 pi, a
    damping at speed above the elevators' own lift damping. (The draws once gave totals down to 9.6 kg m^2,
    below the fins' 15.9, which identify rightly refused: six of the twenty-four sessions.)"""
    from hpsctl.core.config import Config
    from hpsctl.core.fin_lift import span_integral
    from hpsctl.sim.plant import added_inertia_kg_m2

    cfg = Config()
    f = cfg.fins
    for truth in [draw(s) for s in NUISANCE_SEEDS] + [draw(s, clean=True) for s in CLEAN_SEEDS]:
        assert truth.inertia_kg_m2 > added_inertia_kg_m2(cfg.vehicle, f), truth.seed
        q_s_r = 0.5 * cfg.vehicle.water_density_kg_m3 * truth.speed_m_s ** 2 * f.chord_m * span_integral(f, 1)
        slope = truth.fin_effectiveness_n_m_per_rad / (2.0 * q_s_r)
        assert slope < 2.0 * math.pi, truth.seed
        elevators = 2 * 0.5 * cfg.vehicle.water_density_kg_m3 * truth.speed_m_s * f.chord_m * span_integral(f, 2) * (
            slope)
        assert truth.damping_at_speed_n_m_s > elevators, truth.seed


@slow
def test_replay_accepts_the_logs_with_their_commands() -> None:
    """hpsctl replay takes the independent board's logs as a real run's, and the fin test's excitation comes
    back command for command (the station that wrote them is hpsctl's own)."""
    (session,) = sessions([(CLEAN_SEEDS[0], True)], world=WORLD)
    err = Console(stderr=True, quiet=True)
    for log in (session.decays[0], session.fin):
        summary = replay_command.execute(log, config_path=None, overrides=[], calibration_path=None, out=None,
                                         plot=None, rescale_gyro=False, err=err, show=None)
        assert summary["max_command_diff_deg"] == 0.0, log.name
    assert max(abs(x) for x in _excitation_deg(session.fin)) > 7.0, "the fin log holds the 8 deg chirp"


@slow
def test_a_glide_gives_the_drag_area(tmp_path: Path) -> None:
    """docs/identify.md's coast-down on the independent hull (its glide v0 / (1 + v0 t / L), read by a speed log
    of the loop's 0.01 m/s steps): identify --test coast on the team's config (the surge mass it states) brackets
    the drawn C_D A, within 1 %, and replay takes the log with its commands."""
    err = Console(stderr=True, quiet=True)
    for seed, clean in ((0, False), (13, False), (CLEAN_SEEDS[0], True)):
        truth = draw(seed, world=WORLD)
        log, cfg = write_coast(tmp_path / f"seed{seed}", truth, clean=clean)
        summary = identify_command.execute([log], test="coast", config_path=cfg, out=None, plot=None, weight_kg=None,
                                           shift_m=None, find_gm=False, err=err, show=None)
        e = summary["estimates"]["drag_area_m2"]
        assert e["ci95"][0] <= truth.drag_area_m2 <= e["ci95"][1], (seed, e, truth.drag_area_m2)
        assert e["value"] == pytest.approx(truth.drag_area_m2, rel=0.01), seed
    replayed = replay_command.execute(log, config_path=None, overrides=[], calibration_path=None, out=None,
                                      plot=None, rescale_gyro=False, err=err, show=None)
    assert replayed["max_command_diff_deg"] == 0.0


@slow
def test_a_glide_from_just_above_the_configured_pace(tmp_path: Path) -> None:
    truth = draw(7, world=WORLD)  # glides from 0.63 m/s; the team's config says 0.62
    log, cfg = write_coast(tmp_path, truth, clean=False)
    summary = identify_command.execute([log], test="coast", config_path=cfg, out=None, plot=None, weight_kg=None,
                                       shift_m=None, find_gm=False, err=Console(stderr=True, quiet=True), show=None)
    assert summary["estimates"]["drag_area_m2"]["value"] == pytest.approx(truth.drag_area_m2, rel=0.01)


def _excitation_deg(path: Path) -> list[float]:
    with path.open(encoding="utf-8", newline="") as f:
        rows = list(csv.reader(line for line in f if not line.startswith("#")))
    kind, excite = rows[0].index("kind"), rows[0].index("excite_deg")
    return [float(r[excite]) for r in rows[1:] if r[kind] == "cmd" and r[excite]]
