"""The whole path on the simulated board: counts -> bytes -> link -> estimate -> PID -> fins."""

from __future__ import annotations

import math
import threading
from dataclasses import replace

import pytest

from hpsctl.core import protocol as p
from hpsctl.core.metrics import RunMetrics
from hpsctl.core.station import Station
from hpsctl.links.sim import SimLink
from hpsctl.platform.clock import SimClock
from hpsctl.runtime.config_file import load_config
from hpsctl.runtime.loop import ControlLoop
from hpsctl.runtime.simulate import simulate
from hpsctl.sim.board import SimBoard
from hpsctl.sim.scenarios import make_scenario
from tests.conftest import ListLog, adopt, opened, sim_run


def _quiet_board(seed: int = 0) -> SimBoard:
    cfg = load_config(overrides=["sim.disturbance_rms_n_m=0"])
    return SimBoard(cfg, make_scenario("calm", cfg), seed)


def test_positive_delta_rolls_the_vehicle_starboard_down() -> None:
    """The documented sign convention, proven on the plant through real COMMAND bytes."""
    for delta_cdeg, sign in ((1000, 1), (-1000, -1)):
        board = opened(_quiet_board())
        for k in range(100):  # 2 s of commands at 50 Hz
            board.deliver(p.encode_command(k + 1, delta_cdeg, -delta_cdeg))
            board.advance_to((k + 1) * 0.02)
        assert sign * board.true_roll_deg > 1.0


def test_prop_torque_is_rejected_and_held_inside_the_deadband() -> None:
    log = ListLog()
    s, _, _ = sim_run("sprint", 40.0, log=log)
    assert s["return_time_s"] is not None and s["return_time_s"] < 3.0
    after = [r for r in log.commands() if r.t_s > 2.0 + s["return_time_s"]]
    truth = [r.true_roll_deg for r in after if r.true_roll_deg is not None]
    assert after and len(truth) == len(after) and max(map(abs, truth)) < 2.0  # truth, not only the estimate
    # The pedalling ripple's peaks (12 N m) ask for more than the usable lift (19 deg) for a moment, each stroke
    # at first; never for long.
    assert s["saturated_s"] < 1.0


def test_a_lean_allowance_lets_the_hull_carry_part_of_a_steady_torque() -> None:
    """Leaning a degree, the righting moment (1.1 N m/deg) takes part of the list's 6.8 N m (a steady torque
    at a steady speed: the sprint's changes as the hull speeds up), and the fins do less: by as much as the
    extra lean carries (fin effort is fixed by the mean lean).

    Without the allowance the hull rests inside the band where the deadband let go; with it, between the
    allowance less and plus the release, the band's edge being allowance + release. The allowance acts through a
    band: the thesis's, pinned (the cascade has none by default)."""
    band = ["control.deadband_deg=2", "control.deadband_release_deg=0.5"]
    level = simulate(load_config(overrides=band), "list", 40.0)
    lean = simulate(load_config(overrides=[*band, "control.lean_allowance_deg=1.5"]), "list", 40.0)
    assert abs(level["roll_mean_deg"]) < 1.0 and 0.8 < lean["roll_mean_deg"] < 2.0
    extra = lean["roll_mean_deg"] - level["roll_mean_deg"]
    assert extra > 0.4
    assert lean["fin_effort_deg_s"] / level["fin_effort_deg_s"] == pytest.approx(1.0 - 1.1 * extra / 6.8, abs=0.05)
    assert lean["time_outside_deadband_s"] < 1.0
    assert lean["roll_max_abs_deg"] < 2.6


def test_the_rate_filter_cuts_fin_jitter_without_costing_roll() -> None:
    filtered = simulate(load_config(), "calm", 30.0)
    raw = simulate(load_config(overrides=["control.inner.rate_cutoff_hz=0"]), "calm", 30.0)
    # with no band (the default) the loop acts on the roll error too: 760 deg of travel in 30 s against 1095 without
    # the filter (with the thesis's band, which only damps the rate in calm water, under 0.65 of it)
    assert filtered["fin_travel_deg"] < 0.72 * raw["fin_travel_deg"]
    assert filtered["roll_rms_deg"] == pytest.approx(raw["roll_rms_deg"], rel=0.05)


def test_without_control_the_torque_holds_the_vehicle_rolled() -> None:
    s, _, _ = sim_run("sprint", 40.0, open_loop=True)
    assert s["return_time_s"] is None
    assert 5.0 < s["true_roll_rms_deg"] < 10.0
    assert s["fin_effort_deg_s"] == 0.0


def test_release_from_15_degrees_returns() -> None:
    s, _, _ = sim_run("initial-roll", 20.0)
    assert s["roll_max_abs_deg"] > 14.0
    assert s["return_time_s"] is not None and s["return_time_s"] < 3.0


def test_thesis_baseline_is_one_flag_away_and_stable() -> None:
    s, station, _ = sim_run("initial-roll", 20.0, overrides=("control.controller=thesis",))
    assert type(station.controller).__name__ == "ThesisPid"
    assert s["return_time_s"] is not None


def test_same_seed_same_run_other_seed_other_run() -> None:
    a, _, _ = sim_run("calm", 10.0, seed=5)
    b, _, _ = sim_run("calm", 10.0, seed=5)
    c, _, _ = sim_run("calm", 10.0, seed=6)
    assert a == b
    assert a["roll_rms_deg"] != c["roll_rms_deg"]


def test_stable_with_latency_and_loss() -> None:
    """A radio-like link (20 ms each way, 10 % loss) with the default gains."""
    cfg = load_config(overrides=["sim.link_latency_ms=20", "sim.link_loss=0.1"])
    s, _, _ = sim_run("sprint", 40.0, config=cfg)
    assert s["return_time_s"] is not None and s["return_time_s"] < 3.0
    assert 7.0 < s["loss_pct"] < 13.0


def test_a_slow_link_needs_gains_designed_for_its_delay() -> None:
    """100 ms each way: the default gains oscillate; analyze --suggest's gains for that delay hold."""
    from hpsctl.sim.analysis import suggested_config, suggested_gains

    slow = load_config(overrides=["sim.link_latency_ms=100", "sim.link_loss=0.1"])
    s, _, _ = sim_run("initial-roll", 20.0, config=slow)
    assert s["return_time_s"] is None or s["saturated_s"] > 1.0
    s, _, _ = sim_run("initial-roll", 20.0, config=suggested_config(slow, suggested_gains(slow)))
    assert s["return_time_s"] is not None and s["saturated_s"] == 0.0


def test_board_failsafe_returns_fins_to_neutral() -> None:
    board = opened(_quiet_board())
    board.deliver(p.encode_command(1, 2000, -2000))
    board.advance_to(0.25)
    assert board.core.port_cdeg == 2000 and board.plant.port_rad == pytest.approx(20 * math.pi / 180)
    board.advance_to(0.25 + 0.3 + 0.05)  # failsafe 300 ms, then the next servo pulse
    assert board.core.failsafe and board.core.port_cdeg == 0
    board.advance_to(1.0)
    assert abs(board.plant.port_rad) < 1e-9


def test_override_is_honoured_and_reengage_is_bumpless() -> None:
    log = ListLog()
    cfg = load_config()
    board = SimBoard(cfg, make_scenario("sprint", cfg), 0)
    clock = SimClock()
    link = SimLink(board, clock)
    link.open()
    station = Station(cfg)
    loop = ControlLoop(station=station, link=link, clock=clock, metrics=RunMetrics(0.01, 2, 45), log=log,
                       truth=link, vehicle=link)
    fins_in_override: list[int] = []

    def pilot(t: float) -> None:
        board.set_override(10.0 <= t < 12.0)
        if 10.5 <= t < 12.0:
            fins_in_override.append(board.core.port_cdeg)

    clock.on_advance(pilot)
    loop.run(16.0, threading.Event())
    cmds = log.commands()
    before = [r for r in cmds if 9.0 < r.t_s < 10.0]
    held = [r.delta_deg for r in before]  # holding the sprint's torque (at ~0.85 m/s), the pedal ripple swinging it
    assert held and min(abs(d) for d in held) > 1.0 and abs(sum(held) / len(held)) > 2.5
    assert {r.state for r in cmds if 10.5 < r.t_s < 11.9} == {"override"}
    assert fins_in_override and set(fins_in_override) == {0}
    resumed = [r for r in cmds if r.t_s > 12.0 and r.state != "override"]
    # the board held the fins neutral, so control resumes from neutral, not from its old -13 deg
    assert abs(resumed[0].delta_deg) < 2.0
    # and soon holds the torque again: on the mean (the fins' lagging lift and the pedal ripple swing them about it)
    after = [r.delta_deg for r in cmds if r.t_s > 15.0]
    assert abs(sum(after) / len(after)) > 2.0


def test_station_commands_neutral_when_data_goes_stale() -> None:
    cfg = load_config()
    st = Station(cfg)
    adopt(st)
    for k in range(8):
        st.on_samples((p.ImuSample(k, k * 9615, 0, 0, 0, 0, 2000, 16000),), k * 0.001)
    tick = st.tick(0.01)
    assert tick.state != "stale"
    late = st.tick(0.01 + 6 * st.period_s)
    assert late.state == "stale" and (late.port_deg, late.starboard_deg) == (0.0, 0.0)
    cmd = p.decode(late.frames[-1])
    assert isinstance(cmd, p.Command) and cmd.flags & p.CommandFlag.NEUTRAL


@pytest.mark.parametrize("key_hex", ["", "5a" * 32])
def test_unwrap_across_board_time_wrap_in_closed_loop(key_hex: str) -> None:
    """Keyed, every telemetry tag covers its epoch: the simulated board's frames after the wrap must verify too."""
    cfg = load_config()
    cfg = replace(cfg, sim=replace(cfg.sim, board_time_start_us=2**32 - 3_000_000),
                  link=replace(cfg.link, key_hex=key_hex))
    s, _, _ = sim_run("sprint", 20.0, config=cfg)
    assert s["return_time_s"] is not None and s["lost_samples"] == 0 and s["unauthenticated_frames"] == 0
