"""`hpsctl analyze` and `hpsctl bench control`: the linear analysis agrees with the simulator."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hpsctl.runtime.config_file import load_config
from hpsctl.runtime.simulate import simulate, simulate_run
from hpsctl.sim.analysis import analyze, suggest, suggested_config, suggested_gains
from tests.conftest import ROOT, ListLog, hpsctl_here


def test_analyze_json_has_the_plant_the_margins_at_the_fin_and_the_step() -> None:
    r = hpsctl_here("analyze", "--json")
    assert r.returncode == 0, r.stderr
    a = json.loads(r.stdout)
    for loop in ("inner", "outer"):
        assert {"gain_margin_db", "phase_margin_deg", "crossover_hz"} <= set(a[loop])
        assert a[loop]["gain_margin_db"] >= 6.0 and a[loop]["phase_margin_deg"] >= 45.0
    fin = a["fin"]
    assert fin["gain_margin_db"] >= 6.0 and fin["phase_margin_deg"] >= 45.0 and fin["delay_margin_ms"] > 50
    # broken at the fin the cascade has less phase margin than either of its loops alone shows
    assert fin["phase_margin_deg"] < min(a["inner"]["phase_margin_deg"], a["outer"]["phase_margin_deg"])
    assert a["binding"]["figure"] in ("gain_margin_db", "phase_margin_deg")
    assert {"rise_time_s", "overshoot_pct", "settling_time_s"} <= set(a["step"])
    assert a["stable"] and a["bandwidth_hz"] > 0 and a["prop_torque"]["peak_roll_deg"] > 0


def _settled(latency_ms: float) -> tuple[dict[str, Any], float]:
    """(analyze's result, the fins' peak-to-peak swing over the last 5 s of a 20 s release) at this latency."""
    cfg = load_config(overrides=[f"sim.link_latency_ms={latency_ms}", "sim.disturbance_rms_n_m=0"])
    log = ListLog()
    simulate_run(cfg, "initial-roll", 20.0, log=log)
    fins = [r.delta_deg for r in log.commands() if r.t_s > 15.0]
    return analyze(cfg), max(fins) - min(fins)


def test_margins_agree_with_the_simulator() -> None:
    """Where analyze says stable, the simulator settles; where the delay margin is used up, it limit-cycles.

    A sustained limit cycle (the fins still swinging 10 deg or more after 15 s) counts as a failure: ringing
    is not settling. The delay margin at the fin is the extra round trip the loop takes: 164 ms without
    latency (the fins' lift lagging, the gains designed through its inverse), so ~82 ms of one-way latency;
    at 90 ms it is gone.
    """
    for latency in (0, 20, 40):
        a, swing = _settled(latency)
        # what is left of the delay margin once the link's round trip is in the loop
        assert a["stable"] and a["fin"]["delay_margin_ms"] == pytest.approx(164.3 - 2 * latency, abs=2.0), latency
        assert swing < 5.0, (latency, swing)  # the sensor noise's jitter, no limit cycle
    a, swing = _settled(90)
    assert not a["stable"] and a["fin"]["delay_margin_ms"] == 0.0
    assert swing > 20.0  # a limit cycle, as predicted


def test_the_servo_rate_limit_by_its_describing_function() -> None:
    from hpsctl.sim.analysis import rate_limit_describing_function

    n = rate_limit_describing_function(np.array([1.0, 2.0, 0.1]))
    assert n[0] == pytest.approx(1.0) and n[1] == pytest.approx(1.0)  # the servo keeps up
    # far behind, the output is a triangle wave: its fundamental is 4 rho / pi of the input's, lagging
    assert abs(n[2]) == pytest.approx(4 * 0.1 / math.pi, rel=0.03) and np.angle(n[2]) < -1.0
    fast = analyze(load_config())
    limited, linear = fast["servo_rate_limit"], fast["fin"]
    assert limited["fin_phase_margin_deg"] == pytest.approx(linear["phase_margin_deg"], abs=0.5)
    assert linear["gain_margin_db"] - 3 < limited["fin_gain_margin_db"] < linear["gain_margin_db"]
    slow = analyze(load_config(overrides=["fins.servo_rate_dps=30"]))["servo_rate_limit"]
    # 30 deg/s follows no more than +-5.7 deg at the 0.83 Hz crossover: the margin is gone
    assert slow["fin_phase_margin_deg"] < 5 and slow["largest_swing_followed_at_crossover_deg"] < 6


def test_thesis_pid_is_one_loop() -> None:
    a = analyze(load_config(overrides=["control.controller=thesis"]))
    assert a["inner"] is None and a["outer"]["phase_margin_deg"] > 0


def test_speed_scheduling_keeps_the_margins_across_speeds() -> None:
    base = load_config()
    slow, fast = analyze(base, 0.3), analyze(base, 2.0)
    assert math.isclose(fast["gain_scale"], (0.5 / 2.0) ** 2)
    for a in (slow, fast):
        assert a["stable"] and a["fin"]["phase_margin_deg"] > 45 and a["fin"]["gain_margin_db"] > 6
    fixed = analyze(load_config(overrides=["control.speed_scheduling=false"]), 2.0)
    # 16 x the fin authority: on the edge (0.7 dB, 6 deg, a 2 ms delay margin), and the simulator limit-cycles on the
    # fins' limits (test_bench_scheduling_holds_across_speeds_where_fixed_gains_fail)
    assert fixed["fin"]["gain_margin_db"] < 2.0 and fixed["fin"]["phase_margin_deg"] < 10.0
    assert fixed["fin"]["delay_margin_ms"] < 5.0


def test_suggest_meets_its_margins_and_works_on_the_simulator() -> None:
    cfg = load_config()
    result = suggest(cfg)
    for loop in ("inner", "outer"):
        assert result[loop]["gain_margin_db"] >= 10 and result[loop]["phase_margin_deg"] >= 70
    # the gains alone (what identify's tests and bench apply) are the same design, without its analysis
    assert suggested_gains(cfg) == {"suggested": result["suggested"], "design": result["design"]}
    s = simulate(suggested_config(cfg, result), "initial-roll", 20.0)
    assert s["return_time_s"] is not None and s["return_time_s"] < 3.0
    slow_link = suggested_gains(load_config(overrides=["sim.link_latency_ms=100"]))
    assert slow_link["suggested"]["control.inner.kp"] < result["suggested"]["control.inner.kp"]
    r = hpsctl_here("analyze", "--suggest")
    assert r.returncode == 0 and "--set control.inner.kp=" in r.stdout


def test_analyze_plot(tmp_path: Path) -> None:
    png = tmp_path / "bode.png"
    r = hpsctl_here("analyze", "--plot", str(png))
    assert r.returncode == 0, r.stderr
    assert png.read_bytes()[:4] == b"\x89PNG" and png.stat().st_size > 20_000


BENCH_S = 12.0  # the bench's runs cut short: the events come at 0-2 s, and 12 s hold the lean that follows


def test_bench_control_compares_the_published_baselines_at_matched_lean() -> None:
    """The sprint (8 N m stepped on at 0.5 m/s, the hull speeding up) and the release without the bumpless ramp,
    at 0.5 m/s, figures about each controller's own lean (docs/bench.md has the whole bench, 3 seeds)."""
    from hpsctl.commands.bench import SCENARIOS, robustness, run_bench

    b = run_bench(load_config(), ["sprint", "initial-roll-no-ramp"], speeds=(0.5,), seeds=1, duration_s=BENCH_S)
    lean_keys = {"lean_deg", "peak_deg", "return_time_s", "ise_deg2_s", "fin_sq_deg2_s", "fin_travel_deg"}
    for sc in ("sprint", "initial-roll-no-ramp"):
        row = b["scenarios"][sc]["speeds"]["0.5"]
        assert set(row) == {"none", "thesis", "px4-uuv-pd", "cascade"}
        for m in row.values():
            assert {"roll_rms_deg", "roll_max_abs_deg", "return_time_s", "fin_effort_deg_s"} <= set(m)
            assert lean_keys <= set(m["matched_lean"])
    assert SCENARIOS["initial-roll-no-ramp"].reengage_ramp_dps == 1000.0 and SCENARIOS["initial-roll"].label
    sp = {c: m["matched_lean"] for c, m in b["scenarios"]["sprint"]["speeds"]["0.5"].items()}
    assert sp["none"]["lean_deg"] > 5.0  # 8 N m holds the bare hull rolled
    assert sp["px4-uuv-pd"]["lean_deg"] > 0.5  # no integrator: a proportional lean
    assert abs(sp["cascade"]["lean_deg"]) < 0.5  # the integrator's trim: the lift lag's inverse leaves no tail
    # the sprint: the cascade wins peak, return and ISE against both (its band judged on the roll 0.6 s ahead, the
    # trim learned against lift that has arrived: core/control/lift_lag.py; docs/bench.md)
    for figure in ("peak_deg", "return_time_s", "ise_deg2_s"):
        assert sp["cascade"][figure] < min(sp["thesis"][figure], sp["px4-uuv-pd"][figure]), figure
    # the release without the ramp: back within 1 deg of its lean before either, by the outer gain grown with the
    # error (1.31 s against PX4's 1.38 s here; 1.85 s with a linear outer loop), less overshoot than PX4's (the
    # thesis's is 0.28 deg here, 0.42 over 3 seeds of 20 s against the cascade's 0.32), its ISE within 5 % of PX4's
    # (128.2 against 128.1 over 3 seeds, docs/bench.md)
    ir = {c: m["matched_lean"] for c, m in b["scenarios"]["initial-roll-no-ramp"]["speeds"]["0.5"].items()}
    assert ir["cascade"]["return_time_s"] < min(ir["thesis"]["return_time_s"], ir["px4-uuv-pd"]["return_time_s"])
    assert ir["cascade"]["peak_deg"] < ir["px4-uuv-pd"]["peak_deg"]
    assert ir["cascade"]["ise_deg2_s"] == pytest.approx(ir["px4-uuv-pd"]["ise_deg2_s"], rel=0.05)
    robust = robustness(load_config(), (0.5,))
    for ctrl in ("thesis", "px4-uuv-pd", "cascade"):
        assert {"fin_gain_margin_db", "fin_phase_margin_deg", "delay_margin_ms"} <= set(robust[ctrl]["0.5"])
    cascade_margins = robust["cascade"]["0.5"]
    assert cascade_margins["fin_gain_margin_db"] >= 6 and cascade_margins["fin_phase_margin_deg"] >= 45


def test_bench_at_baseline_lean_runs_the_cascade_at_each_baselines_lean_and_scores_it_there() -> None:
    """`--at-baseline-lean`: the sprint's cascade again at the thesis's and at PX4's lean, seed by seed, its figures
    about that lean (docs/bench.md "At matched lean: --at-baseline-lean"): both then hold the same lean, so the same
    steady fin."""
    import io

    from rich.console import Console

    from hpsctl.commands.analyze import run_bench_control

    shown = io.StringIO()
    b = run_bench_control(load_config(), ["sprint"], seeds=1, with_suggested=False, speeds=(0.5,), scheduling=False,
                          err=Console(file=io.StringIO()), show=Console(file=shown, width=400),
                          duration_s=BENCH_S, at_baseline_lean=True)
    row = b["scenarios"]["sprint"]["speeds"]["0.5"]
    at = row["cascade"]["at_lean"]
    assert set(at) == {"thesis", "px4-uuv-pd"}
    for base in at:
        own, matched = row[base]["matched_lean"], at[base]["matched_lean"]
        assert matched["target_lean_deg"] == own["lean_deg"]
        # the lean reached: its integrator holds the baseline's (each over 0.5 deg here, toward the torque) where the
        # cascade alone ends level (the test above)
        assert matched["lean_deg"] == pytest.approx(own["lean_deg"], abs=0.2), base
    assert min(abs(row[base]["matched_lean"]["lean_deg"]) for base in at) > 0.5
    verdict = row["cascade"]["at_lean_verdict"]
    assert set(verdict) == {"peak_deg", "return_time_s", "ise_deg2_s"}
    for figure in ("peak_deg", "ise_deg2_s"):  # the sprint's, at both leans (the return too over 40 s: docs/bench.md)
        assert verdict[figure]["verdict"] == "won", (figure, verdict[figure])
        assert verdict[figure]["against"]["px4-uuv-pd"]["cascade"] == at["px4-uuv-pd"]["matched_lean"][figure]
    lost = [f for f, v in verdict.items() if v["verdict"] == "lost"]
    assert b["at_lean"] == {"figures": 3, "lost": len(lost), "lost_figures": [f"sprint at 0.5 m/s: {f}" for f in lost]}
    assert "cascade at px4-uuv-pd's lean" in shown.getvalue()
    assert f"{len(lost)} of 3 figures lost" in shown.getvalue()


def test_matched_lean_figures_about_another_runs_lean_keep_the_runs_own_lean() -> None:
    """A run held at 1 deg for 10 s, scored about 0.4 deg (a baseline's lean): ISE 0.6^2 x 10, back at once (0.6
    within 1 deg of it); about -0.4 never back (1.4 off); about its own lean, nothing; its lean 1 deg either way."""
    from hpsctl.commands.bench import _Trace, matched_lean

    trace = _Trace()
    for k in range(1000):
        trace.write((k * 0.01, "cmd", *[None] * 11, 2.0, None, None, None, 1.0))
    about = matched_lean(trace, 0.0, 0.01, torque_step=False, about_deg=0.4)
    own = matched_lean(trace, 0.0, 0.01, torque_step=False)
    assert about["lean_deg"] == own["lean_deg"] == pytest.approx(1.0)
    assert about["ise_deg2_s"] == pytest.approx(0.36 * 10.0) and own["ise_deg2_s"] == pytest.approx(0.0)
    assert about["return_time_s"] == 0.0
    assert matched_lean(trace, 0.0, 0.01, torque_step=False, about_deg=-0.4)["return_time_s"] is None  # 1.4 off


def test_the_bench_turn_is_scored_from_the_helm_and_a_release_is_not_a_torque_step() -> None:
    from hpsctl.sim.scenarios import COURSE_TURN_AT_S, make_scenario

    cfg = load_config()
    turn, release, sprint = (make_scenario(n, cfg) for n in ("course", "initial-roll", "sprint"))
    assert turn.disturbance_at_s == COURSE_TURN_AT_S and turn.torque_step
    assert release.disturbance_at_s == 0.0 and not release.torque_step
    assert sprint.disturbance_at_s == cfg.sim.prop_torque_at_s and sprint.torque_step


def test_bench_scheduling_holds_across_speeds_where_fixed_gains_fail() -> None:
    """At 2 m/s the fins have 16 x their authority at 0.5 m/s, and the pilot pedals the 400 W that hold the speed
    (64 N m on a direct drive): fixed gains limit-cycle on the fins' limits, scheduled ones hold."""
    from hpsctl.commands.bench import speed_sweep

    fast = speed_sweep(load_config(), [2.0], 1, duration_s=BENCH_S)["2"]
    # fixed: 4.6 s and 3.6 s of 12 on the limits, back within 1 deg only at 11.7 s and 8.5 s (docs/bench.md)
    assert fast["fixed"]["initial-roll"]["saturated_s"] > 2.5 and fast["fixed"]["cruise"]["saturated_s"] > 2.5
    back = fast["fixed"]["initial-roll"]["return_time_s"]
    assert back is None or back > 6.0  # never back inside the band in 12 s, or only at the end
    assert fast["scheduled"]["initial-roll"]["return_time_s"] < 3.0
    assert fast["scheduled"]["initial-roll"]["saturated_s"] < 0.3
    assert fast["scheduled"]["cruise"]["saturated_s"] < 0.3  # 0.04 s as the 64 N m comes on (measured)
    assert fast["scheduled"]["cruise"]["return_time_s"] is not None


def test_bench_tradeoff_fin_effort_follows_the_mean_lean_whatever_the_controller(tmp_path: Path) -> None:
    """Under a steady torque (the list's 6.8 N m at a steady speed) the fins carry what the hull's righting
    moment does not.

    So fin effort is set by the mean lean: the baselines' points lie on the line through the cascade's
    sweep, and more allowance costs less fin. The allowance acts through a band: the thesis's, pinned (the
    cascade has none by default).
    """
    from hpsctl.commands.analyze import plot_tradeoff
    from hpsctl.commands.bench import fin_effort_line, lean_tradeoff

    band = load_config(overrides=["control.deadband_deg=2", "control.deadband_release_deg=0.5"])
    tradeoff = lean_tradeoff(band, [0, 0.75, 1.5], 1, duration_s=BENCH_S)
    assert set(tradeoff) == {"thesis", "px4-uuv-pd", "cascade"}
    rows = tradeoff["cascade"]
    assert [row["lean_allowance_deg"] for row in rows] == [0, 0.75, 1.5]
    efforts = [row["fin_effort_deg_s"] for row in rows]
    assert efforts == sorted(efforts, reverse=True)
    intercept, slope = fin_effort_line(tradeoff)
    assert slope < 0
    for ctrl in ("thesis", "px4-uuv-pd"):
        row = tradeoff[ctrl][0]
        assert row["fin_effort_deg_s"] == pytest.approx(intercept + slope * row["roll_mean_deg"], rel=0.05), ctrl
    png = tmp_path / "tradeoff.png"
    plot_tradeoff(tradeoff, png)
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_bad_bench_and_analyze_flags_are_one_line() -> None:
    band = ["--set", "control.deadband_deg=2", "--set", "control.deadband_release_deg=0.5"]  # the thesis's
    for args, needle in ((["bench", "control", "--speeds", "fast"], "--speeds"),
                         (["bench", "control", "--scenario", "storm"], "storm"),
                         (["bench", "control", "--duration", "1"], "--duration"),
                         (["bench", "control", "--tradeoff", "0,3", *band], "0 to 1.5 deg"),
                         # the allowance acts through a band, and the default has none: the line says how to give one
                         (["bench", "control", "--tradeoff", "0"], "--set control.deadband_deg=2"),
                         (["bench", "control", "--plot", "x.png"], "--tradeoff"),
                         # a file where the plot's folder would be (a missing folder is made: README, "Files")
                         (["bench", "control", "--tradeoff", "0", "--plot", str(ROOT / "README.md" / "x.png"), *band],
                          "--plot"),
                         (["analyze", "--bandwidth-hz", "1"], "--suggest"),
                         (["analyze", "--speed", "0"], "--speed")):
        r = hpsctl_here(*args)
        assert r.returncode != 0 and len(r.stderr.strip().splitlines()) == 1 and needle in r.stderr, (args, r.stderr)
