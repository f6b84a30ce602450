"""The simulated vehicle's physics, and what the pool can confirm of it: free roll, stall, the list, the estimator."""

from __future__ import annotations

import json
import math

import pytest

from hpsctl.core.fin_lift import helmbold_lift_slope
from hpsctl.runtime.config_file import load_config
from hpsctl.runtime.simulate import simulate
from hpsctl.sim.plant import FinSection, RollPlant, linear_model
from hpsctl.sim.scenarios import list_moment_n_m, propeller_torque_n_m
from tests.conftest import hpsctl_here


def test_fin_roll_damping_comes_from_each_fins_angle_of_attack() -> None:
    """A hull rolling at p meets its fins at p r / v: their lift opposes the roll, more the faster the water."""
    for v in (0.3, 0.5, 2.0):
        cfg = load_config(overrides=[f"vehicle.speed_m_s={v}"])
        plant = RollPlant(cfg.vehicle, cfg.fins)
        p = 1e-4
        slope = (plant.fin_moment_n_m(0.0, 0.0, p) - plant.fin_moment_n_m(0.0, 0.0, -p)) / (2 * p)
        lin = linear_model(cfg.vehicle, cfg.fins)
        assert -slope == pytest.approx(lin.fin_damping_n_m_s, rel=1e-4)
        # four fins, 1/2 rho v c (dCL/dalpha + CD0) times r^2 over the span, 0.27 to 0.77 m, each: strip theory
        f = cfg.fins
        slope_per_rad = helmbold_lift_slope(f.span_m / f.chord_m)  # 2.62 at aspect ratio 2.02
        expected = 4 * 0.5 * 1000 * v * f.chord_m * (0.77 ** 3 - 0.27 ** 3) / 3 * (slope_per_rad + 0.01)
        assert lin.fin_damping_n_m_s == pytest.approx(expected, rel=1e-3)
        # the elevators' control moment: r over the span (a lift arm of 0.52 m, not the damping's 0.54)
        gain = (plant.fin_moment_n_m(1e-4, -1e-4, 0.0) - plant.fin_moment_n_m(-1e-4, 1e-4, 0.0)) / 2e-4
        assert gain == pytest.approx(lin.fin_gain_n_m, rel=1e-4)
        assert lin.fin_gain_n_m == pytest.approx(2 * 0.5 * 1000 * v * v * f.chord_m * (0.77 ** 2 - 0.27 ** 2) / 2
                                                 * slope_per_rad, rel=1e-3)
    at = linear_model(cfg.vehicle, cfg.fins, 0.5)
    assert at.fin_damping_n_m_s == pytest.approx(94.8, abs=0.1)  # the lumped 0.45 m arm gave 65.9
    assert at.added_inertia_kg_m2 == pytest.approx(22.83, abs=0.01)  # and 15.88
    # a slow hull rolling fast: the fins are broadside to the flow, and the moment grows as p^2 (cross-flow) at a
    # steady drag coefficient; in still water that coefficient goes as KC^(-1/3) (Keulegan-Carpenter), and KC with
    # the swing's amplitude, here p / omega_n: p^(5/3)
    for kc_scale, growth in ((0.0, 4.0), (8.0, 4.0 * 2.0 ** (-1.0 / 3.0))):
        slow = load_config(overrides=["vehicle.speed_m_s=0.05", f"fins.kc_drag_scale={kc_scale}"])
        plant = RollPlant(slow.vehicle, slow.fins)
        m1, m2 = plant.fin_moment_n_m(0.0, 0.0, 2.0), plant.fin_moment_n_m(0.0, 0.0, 4.0)
        assert m1 < 0 and m2 / m1 == pytest.approx(growth, rel=0.03), kc_scale


def test_still_water_drag_follows_the_keulegan_carpenter_number() -> None:
    """A plate swinging normal to itself in still water: C_D = 8 KC^(-1/3) (5.5 at KC 3, inside the 5-10 measured
    for plates), at most fins.kc_drag_max, never below the steady cross-flow drag; under way the wake is left
    behind and the excess fades; on by default (8, Graham's; identify's decay fits its level), and kc_drag_scale 0
    is the steady coefficient at any amplitude."""
    assert load_config().fins.kc_drag_scale == 8.0
    cfg = load_config(overrides=["fins.kc_drag_scale=8"])
    sec = FinSection(cfg.fins)
    plant = RollPlant(cfg.vehicle, cfg.fins)
    wn2 = plant.restoring_n_m / plant.inertia
    r = 0.5
    at_kc = [kc * cfg.fins.chord_m / (2 * math.pi * r) for kc in (3.0, 1e-3, 500.0)]  # the amplitudes, rad
    assert sec.oscillating_drag(r, at_kc[0], wn2, 0.0) == pytest.approx(8.0 / 3.0 ** (1 / 3), rel=1e-9)
    assert 5.0 < sec.oscillating_drag(r, at_kc[0], wn2, 0.0) < 10.0
    assert sec.oscillating_drag(r, at_kc[1], wn2, 0.0) == cfg.fins.kc_drag_max
    assert sec.oscillating_drag(r, at_kc[2], wn2, 0.0) == cfg.fins.cross_flow_drag
    assert sec.oscillating_drag(r, 0.0, wn2, 0.0) == cfg.fins.cross_flow_drag  # at rest: nothing swings
    under_way = sec.oscillating_drag(r, at_kc[0], wn2, 0.5)
    assert cfg.fins.cross_flow_drag < under_way < cfg.fins.cross_flow_drag + 0.15 * (5.55 - 1.2)  # 11 % at 0.5 m/s
    off = FinSection(load_config(overrides=["fins.kc_drag_scale=0"]).fins)
    assert off.kc_max == 0.0
    # the plant's moment at a 15 deg release's peak rate in still water: several times the steady drag's
    rate = math.radians(15.0) * math.sqrt(wn2)
    moments = []
    for kc_scale in (8.0, 0.0):
        still = load_config(overrides=[f"fins.kc_drag_scale={kc_scale}"])
        plant = RollPlant(still.vehicle, still.fins, speed_m_s=0.0)
        moments.append(plant.fin_moment_n_m(0.0, 0.0, rate))
    assert moments[0] / moments[1] > 3.0


def test_lift_stalls_and_falls_to_its_floor() -> None:
    cfg = load_config(overrides=["fins.stall_deg=15", "fins.post_stall_floor=0.4", "fins.post_stall_drop_deg=10"])
    sec = FinSection(cfg.fins)
    peak = sec.lift(math.radians(15))
    assert sec.lift(math.radians(10)) == pytest.approx(sec.slope * math.radians(10))
    assert sec.lift(math.radians(25)) == pytest.approx(0.4 * peak)  # the floor
    assert sec.lift(math.radians(20)) < peak and sec.lift(-math.radians(25)) == -sec.lift(math.radians(25))
    assert sec.lift(math.radians(90)) == pytest.approx(0.0, abs=1e-9)  # broadside: all drag
    assert sec.lift(math.radians(120)) < 0  # the flow from behind
    assert sec.drag(math.radians(90)) == pytest.approx(1.2 + 0.01)


def test_the_propeller_torque_is_power_over_shaft_speed() -> None:
    sim = load_config().sim
    assert propeller_torque_n_m(sim) == pytest.approx(50.0 / (2 * math.pi))  # 50 W at 60 rpm: 8.0 N m
    geared = load_config(overrides=["sim.prop_rpm_per_cadence=2", "sim.pilot_power_w=300"]).sim
    assert propeller_torque_n_m(geared) == pytest.approx(300.0 / (2 * math.pi * 2))
    cfg = load_config()
    assert list_moment_n_m(cfg.vehicle, cfg.sim) == pytest.approx(181.44 * 9.80665 * 0.0038)  # 6.8 N m


@pytest.mark.parametrize("speed", [0.3, 0.5, 2.0])
def test_free_roll_from_an_open_loop_run_agrees_with_analyze(speed: float) -> None:
    """Held at 15 deg for a second and let go, fins neutral, in calm water: the fit of the estimated roll
    gives analyze's linearised free roll (its lift lagging: plant.free_roll) within 2 % on the period and 10 % on
    the damping ratio, under- (0.3, 0.5 m/s) and overdamped (2 m/s) alike.

    The pilot pedals the power that holds the speed, and its reaction P / omega leans the hull: at 2 m/s that
    is ~400 W, 64 N m on a direct drive, a lean far off the linear model (period 2.5 s, zeta 7.4 fitted). The
    test gears the propeller up (200 rpm cadence, 20:1: 0.96 N m), where the free roll is the hull's own. The
    still-water drag's growth at a small Keulegan-Carpenter number (fins.kc_drag_scale) is a nonlinear damping the
    linear model leaves out: off here (at 0.3 m/s it takes the fitted zeta from 0.42 to 0.48)."""
    run = hpsctl_here("run", "--fast", "--open-loop", "--scenario", "initial-roll", "--duration", "20", "--no-log",
                      "--json", "--set", f"vehicle.speed_m_s={speed}", "--set", "sim.release_at_s=1",
                      "--set", "fins.kc_drag_scale=0",
                      "--set", "sim.disturbance_rms_n_m=0", "--set", "sim.prop_rpm_per_cadence=20",
                      "--set", "sim.cadence_rpm=200")
    assert run.returncode == 0, run.stderr
    fit = json.loads(run.stdout)["free_roll"]
    an = hpsctl_here("analyze", "--json", "--speed", str(speed))
    assert an.returncode == 0, an.stderr
    plant = json.loads(an.stdout)["plant"]
    assert plant["speed_m_s"] == speed
    # the linear model's own release, its lift lagging as the simulator's, fitted as the run's is
    # overdamped (zeta ~6 at 2 m/s) a second-order fit of the lagging lift's fourth-order roll pins the period
    # less well: 2.3 % apart there (2.94 s run, 2.87 s linear), 0.3 % without the lag
    assert fit["natural_period_s"] == pytest.approx(plant["free_roll"]["natural_period_s"],
                                                    rel=0.02 if speed < 1 else 0.035)
    assert fit["damping_ratio"] == pytest.approx(plant["free_roll"]["damping_ratio"], rel=0.10)
    assert abs(fit["released_at_s"] - 1.0) < 0.05 and fit["release_deg"] == pytest.approx(15.0, abs=0.5)


def test_a_run_without_a_release_says_there_is_nothing_to_fit() -> None:
    run = hpsctl_here("run", "--fast", "--open-loop", "--scenario", "calm", "--duration", "3", "--no-log", "--json")
    assert run.returncode == 0, run.stderr
    assert "no free roll to fit" in json.loads(run.stdout)["free_roll"]["error"]


def test_past_the_stall_no_controller_pins_the_fins() -> None:
    """Stall at 15 deg with 40 % of the lift left past it: every controller stops at the usable lift (12 deg),
    so none drives a fin into the stall, where more deflection gives less lift, and holds it at 45 deg.
    (Commanded up to the structural 45 deg, the thesis's PID and the cascade sat there for most of the run.)"""
    from hpsctl.commands.bench import SCENARIOS, run_one

    for ctrl in ("cascade", "thesis", "px4-uuv-pd"):
        cfg = load_config(overrides=[f"control.controller={ctrl}", "fins.stall_deg=15", "fins.post_stall_floor=0.4"])
        summary, lean = run_one(cfg, SCENARIOS["sprint"], 0, False)
        assert summary["structural_limit_s"] <= 1.0, ctrl
        assert summary["roll_max_abs_deg"] < 8.0 and lean["return_time_s"] is not None, ctrl


def test_the_list_scenario_heels_the_bare_hull_and_the_controller_holds_it() -> None:
    bare = simulate(load_config(), "list", 20.0, open_loop=True)
    assert bare["roll_mean_deg"] == pytest.approx(math.degrees(6.77 / 65.12), abs=0.5)  # m g dy / (m g GM)
    held = simulate(load_config(), "list", 20.0)
    assert abs(held["roll_mean_deg"]) < 1.0


@pytest.mark.parametrize("overrides", [
    ["sim.initial_roll_deg=30"],
    ["mounting.lever_arm_m=[0.4, 0.0, -0.25]"],
    ["vehicle.roll_inertia_kg_m2=1.0"],  # a light hull: only the fins' added inertia left
    ["sim.initial_roll_deg=30", "mounting.lever_arm_m=[0.4, 0.0, -0.25]", "vehicle.roll_inertia_kg_m2=1.0"],
], ids=["30-deg", "arm-0.25m", "light-hull", "all-three"])
def test_the_estimator_starts_right_and_tracks_a_release(overrides: list[str]) -> None:
    """Seeded from its whole start-up window with the lever arm compensated, the estimate starts within
    0.2 deg of the truth and stays within 0.5 deg while the hull rolls, open loop and closed."""
    for open_loop in (True, False):
        s = simulate(load_config(overrides=overrides), "initial-roll", 10.0, open_loop=open_loop, score_truth=False)
        assert s["estimate_startup_error_deg"] < 0.2, (overrides, open_loop, s["estimate_startup_error_deg"])
        assert s["estimate_tracking_error_deg"] < 0.5, (overrides, open_loop, s["estimate_tracking_error_deg"])


def test_the_integrators_derivative_is_the_strips_plain_physics() -> None:
    """RollPlant.step's inlined derivative, with the lift's lag settled (y1 = y2 = the quasi-steady lift), is
    fin_moment_n_m's strip-by-strip lift and drag (FinSection's) less the hull's damping and the righting moment."""
    import random

    for rudders, speed in ((0, 0.5), (1, 0.3), (2, 2.0)):
        cfg = load_config(overrides=[f"fins.rudder_count={rudders}", f"vehicle.speed_m_s={speed}"])
        plant = RollPlant(cfg.vehicle, cfg.fins)
        accel = plant._accel_function()
        rng = random.Random(rudders)
        for _ in range(3000):
            # fin angles and roll rates from level flight to deep stall, both signs, and exact zeros
            port, stbd = (rng.choice([0.0, -0.0, rng.uniform(-1.2, 1.2), rng.uniform(-0.35, 0.35)]) for _ in "ps")
            roll, rate, m = rng.uniform(-1, 1), rng.choice([0.0, rng.uniform(-3, 3)]), rng.uniform(-20, 20)
            lift = accel(roll, rate, m, port, stbd, speed, 0.0, 0.0)[1] / (plant.lags[0].rate_per_m * math.hypot(
                speed, rate * plant.strips[1][0]))  # y1' at y1 = 0: the rate times the quasi-steady lift
            got = accel(roll, rate, m, port, stbd, speed, lift, lift)[0]
            want = (plant.fin_moment_n_m(port, stbd, rate, roll) + m - plant.damping * rate
                    - plant.damping_quad * rate * abs(rate) - plant.restoring_n_m * math.sin(roll)) / plant.inertia
            assert got == pytest.approx(want, rel=1e-9, abs=1e-12), (port, stbd, roll, rate, m)


def test_the_lift_builds_up_as_wagners_function() -> None:
    """A fin stepped to 5 deg on a hull held level: the moment is half the quasi-steady at once (the lift that does
    not lag), then follows R. T. Jones's phi(s) = 1 - 0.165 e^-0.0455 s - 0.335 e^-0.3 s, s = 2 v t / c the
    semichords travelled; with wagner_a1 = wagner_a2 = 0 it is the quasi-steady moment from the start."""
    cfg = load_config()
    v, c = cfg.vehicle.speed_m_s, cfg.fins.chord_m
    for quasi_steady in (False, True):
        over = ["fins.wagner_a1=0", "fins.wagner_a2=0"] if quasi_steady else []
        plant = RollPlant(load_config(overrides=over).vehicle, load_config(overrides=over).fins)
        delta = math.radians(5.0)
        plant.port_rad, plant.starboard_rad = delta, -delta
        full = plant.fin_moment_n_m(delta, -delta, 0.0)
        t = 0.0
        for t_end in (0.0, 0.5, 2.0, 10.0, 40.0):
            while t < t_end - 1e-9:  # held after each 2 ms step: the roll rate it gains in one moves the lift 0.2 %
                plant.step(0.002, delta, -delta, 0.0)
                plant.hold(0.0)
                t += 0.002
            moment = plant.current_accel(0.0) * plant.inertia
            s = 2 * v * t / c
            want = 1.0 if quasi_steady else 1 - 0.165 * math.exp(-0.0455 * s) - 0.335 * math.exp(-0.3 * s)
            assert moment / full == pytest.approx(want, abs=2e-3), (quasi_steady, t)


def test_the_sensors_six_normals_are_six_gauss_calls_bit_for_bit() -> None:
    """ImuSensor.read draws its noise through six_normals (for speed): the same numbers as random.gauss, and the
    generator left in the same state, from a fresh one and from one with a normal kept back."""
    import random

    from hpsctl.sim.sensor import six_normals

    for seed in range(20):
        ours, theirs = random.Random(seed), random.Random(seed)
        if seed % 2:  # an odd number drawn before: gauss keeps the pair's second normal for the next call
            ours.gauss(0.0, 1.0), theirs.gauss(0.0, 1.0)
        for _ in range(2000):
            want = tuple(theirs.gauss(0.0, 1.0) for _ in range(6))
            got = six_normals(ours)
            assert [x.hex() for x in got] == [x.hex() for x in want], seed
        assert ours.getstate() == theirs.getstate()


def test_the_plants_step_is_textbook_rk4_with_the_slew_limit_bit_for_bit() -> None:
    """RollPlant.step takes its products once and writes the slew clamp out (for speed): the same bits as RK4
    written plainly over (roll, rate, y1, y2) with limits.clamp_abs, the fins slewing through each substep."""
    import random

    from hpsctl.core.limits import clamp_abs

    cfg = load_config()
    plant, ref = RollPlant(cfg.vehicle, cfg.fins, 3.0), RollPlant(cfg.vehicle, cfg.fins, 3.0)
    deriv = ref._accel
    rng = random.Random(5)
    for _ in range(3000):
        dt, m = rng.uniform(1e-5, 0.012), rng.uniform(-9, 9)
        port_t, stbd_t = rng.uniform(-0.8, 0.8), rng.uniform(-0.8, 0.8)
        plant.step(dt, port_t, stbd_t, m)
        n = max(1, math.ceil(dt / 0.002 - 1e-9))
        h = dt / n
        for _ in range(n):
            port0, stbd0 = ref.port_rad, ref.starboard_rad  # the servos slew from here through the substep
            x, v, (y1, y2) = ref.roll_rad, ref.rate_rad_s, ref.lift_lag_n_m

            def derivative(state: tuple[float, ...], fins: tuple[float, float],
                           m: float = m) -> tuple[float, ...]:
                x, v, y1, y2 = state
                a, d1, d2 = deriv(x, v, m, *fins, ref.speed_m_s, y1, y2)
                return v, a, d1, d2

            start = (x, v, y1, y2)
            k1 = derivative(start, (port0, stbd0))
            mid = (port0 + clamp_abs(port_t - port0, ref.servo_rate_rad_s * 0.5 * h),
                   stbd0 + clamp_abs(stbd_t - stbd0, ref.servo_rate_rad_s * 0.5 * h))
            end = (port0 + clamp_abs(port_t - port0, ref.servo_rate_rad_s * h),
                   stbd0 + clamp_abs(stbd_t - stbd0, ref.servo_rate_rad_s * h))
            k2 = derivative(tuple(s + 0.5 * h * k for s, k in zip(start, k1, strict=True)), mid)
            k3 = derivative(tuple(s + 0.5 * h * k for s, k in zip(start, k2, strict=True)), mid)
            k4 = derivative(tuple(s + h * k for s, k in zip(start, k3, strict=True)), end)
            ref.roll_rad, ref.rate_rad_s, y1, y2 = (
                s + h / 6.0 * (a + 2 * b + 2 * c + d) for s, a, b, c, d in zip(start, k1, k2, k3, k4, strict=True))
            ref.lift_lag_n_m = (y1, y2)
            ref.port_rad, ref.starboard_rad = end
        got = (plant.roll_rad, plant.rate_rad_s, plant.port_rad, plant.starboard_rad, plant.lift_lag_n_m)
        assert got == (ref.roll_rad, ref.rate_rad_s, ref.port_rad, ref.starboard_rad, ref.lift_lag_n_m)
