"""`hpsctl analyze` and `hpsctl bench control`: the linear analysis agrees with the simulator."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import pytest

from hpsctl.analysis import analyze, suggest, suggested_config
from hpsctl.config import load_config
from hpsctl.simulate import simulate, simulate_run
from tests.conftest import ListLog, hpsctl


def test_analyze_json_has_the_margins_and_the_step() -> None:
    r = hpsctl("analyze", "--json")
    assert r.returncode == 0, r.stderr
    a = json.loads(r.stdout)
    for loop in ("inner", "outer"):
        assert {"gain_margin_db", "phase_margin_deg", "crossover_hz"} <= set(a[loop])
        assert a[loop]["gain_margin_db"] >= 6.0 and a[loop]["phase_margin_deg"] >= 45.0
    assert {"rise_time_s", "overshoot_pct", "settling_time_s"} <= set(a["step"])
    assert a["stable"] and a["bandwidth_hz"] > 0 and a["prop_torque"]["peak_roll_deg"] > 0


def _ringing(config_overrides: list[str]) -> tuple[float, int, float]:
    """(predicted worst phase margin, roll zero crossings after the release, max |roll| in the last 5 s)."""
    cfg = load_config(overrides=[*config_overrides, "sim.disturbance_rms_n_m=0"])
    a = analyze(cfg)
    pm = min(a["inner"]["phase_margin_deg"], a["outer"]["phase_margin_deg"])
    log = ListLog()
    simulate_run(cfg, "initial-roll", 15.0, log=log)
    cmds = [r for r in log.rows if r[1] == "cmd"]
    roll = [r[17] for r in cmds if r[0] > 1.0]  # the true roll
    crossings = sum(1 for a_, b_ in itertools.pairwise(roll) if a_ * b_ < 0)
    return pm, crossings, max(abs(r[17]) for r in cmds if r[0] > 10.0)


def test_margins_agree_with_the_simulator() -> None:
    """A wide-margin design settles; shrinking the margin with delay makes it ring, then diverge."""
    wide = _ringing([])
    low = _ringing(["sim.link_latency_ms=45"])
    gone = _ringing(["sim.link_latency_ms=60"])
    assert wide[0] > 60 and wide[1] <= 2 and wide[2] < 1.0  # at most one overshoot through level; settled
    assert 0 < low[0] < 30 and low[1] >= 2 * wide[1]  # it swings through level again and again
    assert gone[0] < 0 and gone[1] >= 10 and gone[2] > 3.0  # an oscillation that never settles


def test_thesis_pid_is_one_loop() -> None:
    a = analyze(load_config(overrides=["control.controller=thesis"]))
    assert a["inner"] is None and a["outer"]["phase_margin_deg"] > 0


def test_speed_scheduling_keeps_the_margins_across_speeds() -> None:
    base = load_config()
    slow, fast = analyze(base, 0.3), analyze(base, 2.0)
    assert math.isclose(fast["gain_scale"], (0.5 / 2.0) ** 2)
    for a in (slow, fast):
        assert a["stable"] and a["inner"]["phase_margin_deg"] > 45
    fixed = analyze(load_config(overrides=["control.speed_scheduling=false"]), 2.0)
    assert fixed["inner"]["phase_margin_deg"] < 30  # 16 x the fin authority


def test_suggest_meets_its_margins_and_works_on_the_simulator() -> None:
    cfg = load_config()
    result = suggest(cfg)
    for loop in ("inner", "outer"):
        assert result[loop]["gain_margin_db"] >= 10 and result[loop]["phase_margin_deg"] >= 70
    s = simulate(suggested_config(cfg, result), "initial-roll", 20.0)
    assert s["return_time_s"] is not None and s["return_time_s"] < 3.0
    slow_link = suggest(load_config(overrides=["sim.link_latency_ms=100"]))
    assert slow_link["suggested"]["control.inner.kp"] < result["suggested"]["control.inner.kp"]
    r = hpsctl("analyze", "--suggest")
    assert r.returncode == 0 and "--set control.inner.kp=" in r.stdout


def test_analyze_plot(tmp_path: Path) -> None:
    png = tmp_path / "bode.png"
    r = hpsctl("analyze", "--plot", str(png))
    assert r.returncode == 0, r.stderr
    assert png.read_bytes()[:4] == b"\x89PNG" and png.stat().st_size > 20_000


def test_bench_control_compares_the_controllers() -> None:
    r = hpsctl("bench", "control", "--scenario", "prop-torque", "--scenario", "initial-roll", "--seeds", "2",
               "--json", timeout=300)
    assert r.returncode == 0, r.stderr
    b = json.loads(r.stdout)
    keys = {"roll_rms_deg", "roll_max_abs_deg", "return_time_s", "time_outside_deadband_s", "fin_effort_deg_s",
            "saturated_s"}
    for sc in ("prop-torque", "initial-roll"):
        assert set(b["scenarios"][sc]) >= {"none", "thesis", "px4-uuv-pd", "cascade"}
        for m in b["scenarios"][sc].values():
            assert keys <= set(m)
    pt = b["scenarios"]["prop-torque"]
    assert pt["none"]["return_time_s"] is None  # the torque holds the bare hull rolled
    cascade, thesis = pt["cascade"], pt["thesis"]
    assert cascade["return_time_s"] < 3.0 and cascade["roll_rms_deg"] < thesis["roll_rms_deg"]
    assert cascade["roll_max_abs_deg"] < thesis["roll_max_abs_deg"]
    ir = b["scenarios"]["initial-roll"]
    assert ir["cascade"]["roll_rms_deg"] < ir["thesis"]["roll_rms_deg"]
    assert ir["cascade"]["fin_effort_deg_s"] < ir["thesis"]["fin_effort_deg_s"]
    m = b["margins"]["cascade"]
    assert m["gain_margin_db"] >= 6 and m["phase_margin_deg"] >= 45


def test_bench_speed_sweep_shows_scheduling_holds_where_fixed_gains_fail() -> None:
    r = hpsctl("bench", "control", "--scenario", "noise", "--seeds", "1", "--speeds", "0.5,2", "--json",
               timeout=300)
    assert r.returncode == 0, r.stderr
    sweep = json.loads(r.stdout)["speeds"]
    fast = sweep["2"]
    assert fast["fixed"]["initial-roll"]["return_time_s"] is None
    assert fast["fixed"]["initial-roll"]["saturated_s"] > 5.0
    assert fast["scheduled"]["initial-roll"]["return_time_s"] < 3.0
    assert fast["scheduled"]["initial-roll"]["saturated_s"] == 0.0
    # the propeller torque grows with v^2 as well: 16 times the 0.5 m/s one
    assert fast["scheduled"]["prop-torque"]["return_time_s"] < 3.0
    assert fast["scheduled"]["prop-torque"]["roll_rms_deg"] < 3.0


def test_bench_tradeoff_fin_effort_follows_the_mean_lean_whatever_the_controller(tmp_path: Path) -> None:
    """Under a steady torque the fins carry what the hull's righting moment does not.

    So fin effort is set by the mean lean: the thesis PID's points lie on the
    line through the cascade's, and more allowance costs less fin for both.
    """
    png = tmp_path / "tradeoff.png"
    r = hpsctl("bench", "control", "--scenario", "noise", "--seeds", "1", "--tradeoff", "0,1,1.5",
               "--plot", str(png), "--json", timeout=300)
    assert r.returncode == 0, r.stderr
    tradeoff = json.loads(r.stdout)["tradeoff"]
    assert set(tradeoff) == {"thesis", "cascade"}
    for rows in tradeoff.values():
        assert [row["lean_allowance_deg"] for row in rows] == [0, 1, 1.5]
        efforts = [row["fin_effort_deg_s"] for row in rows]
        leans = [row["roll_mean_deg"] for row in rows]
        assert efforts == sorted(efforts, reverse=True) and leans == sorted(leans)
    (a, b) = (tradeoff["cascade"][0], tradeoff["cascade"][-1])
    slope = (b["fin_effort_deg_s"] - a["fin_effort_deg_s"]) / (b["roll_mean_deg"] - a["roll_mean_deg"])
    for row in tradeoff["thesis"]:
        on_line = a["fin_effort_deg_s"] + slope * (row["roll_mean_deg"] - a["roll_mean_deg"])
        assert row["fin_effort_deg_s"] == pytest.approx(on_line, rel=0.01)
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_bad_bench_and_analyze_flags_are_one_line() -> None:
    for args, needle in ((["bench", "control", "--speeds", "fast"], "--speeds"),
                         (["bench", "control", "--scenario", "storm"], "storm"),
                         (["bench", "control", "--tradeoff", "0,3"], "--tradeoff"),
                         (["bench", "control", "--plot", "x.png"], "--tradeoff"),
                         (["bench", "control", "--tradeoff", "0", "--plot", "/nonexistent/x.png"], "--plot"),
                         (["analyze", "--bandwidth-hz", "1"], "--suggest"),
                         (["analyze", "--speed", "0"], "--speed")):
        r = hpsctl(*args)
        assert r.returncode != 0 and len(r.stderr.strip().splitlines()) == 1 and needle in r.stderr, (args, r.stderr)
