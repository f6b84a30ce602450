"""Controller behaviour: deadband, saturation, anti-windup, bumpless re-engage, sign."""

from __future__ import annotations

import itertools
import math
from typing import Any

import pytest

from hpsctl.core.control import CascadeController, Deadband, FinMixer, Px4UuvPd, RatePid, ThesisPid
from hpsctl.core.station import build_controller
from hpsctl.runtime.config_file import load_config

DT = 0.01


def pid(**kw: float) -> RatePid:
    args: dict[str, Any] = dict(kp=1.0, ki=2.0, kd=0.0, ff=0.0, i_limit_deg=30.0, d_cutoff_hz=10.0, dt_s=DT,
                                output_limit_deg=45.0)
    args.update(kw)
    return RatePid(**args)


def cascade(**kw: float) -> CascadeController:
    return CascadeController(2.0, 30.0, pid(**kw), Deadband(2.0, 0.5))


def test_deadband_ignores_small_errors_and_finishes_corrections() -> None:
    db = Deadband(2.0, 0.5)
    assert db(1.9) == 0.0 and not db.active
    assert db(2.1) == 2.1 and db.active
    assert db(1.0) == 1.0  # still correcting inside the band
    assert db(0.4) == 0.0 and not db.active
    assert db(-1.5) == 0.0


def test_lean_allowance_aims_a_correction_at_the_allowance_not_at_level() -> None:
    db = Deadband(2.0, 0.5, settle_ticks=2, allowance_deg=1.0)
    assert db(1.9) == 0.0 and not db.active
    assert db(2.5) == pytest.approx(1.5) and db.active  # only the part beyond the allowance
    assert db(-2.5) == pytest.approx(-1.5)
    assert db(1.2) == pytest.approx(0.2)  # within allowance + release: settling, 1 tick
    assert db(1.8) == pytest.approx(0.8)  # out again: the settling starts over
    assert db(0.8) == 0.0 and db.active  # inside the allowance: nothing to correct, but not yet settled
    assert db(1.4) == pytest.approx(0.4) and db.active
    assert db(1.4) == 0.0 and not db.active  # settled for more than 2 ticks
    with pytest.raises(ValueError, match="allowance"):
        Deadband(2.0, 0.5, allowance_deg=1.6)


def test_a_predicted_roll_outside_the_band_engages_it_and_holds_it_until_both_are_back() -> None:
    db = Deadband(2.0, 0.5)
    assert db(1.5, 1.9) == 0.0 and not db.active  # both inside
    assert db(1.5, 2.4) == 1.5 and db.active  # rising through the band: act on the error itself
    assert db(0.3, 0.9) == 0.3 and db.active  # the error is back, its prediction not yet
    assert db(0.3, 0.4) == 0.0 and not db.active


def test_inside_gain_lets_a_fraction_of_the_error_through_the_band_without_engaging_it() -> None:
    db = Deadband(2.0, 0.5, inside_gain=0.3)
    assert db(1.5) == pytest.approx(0.45) and not db.active  # a spring inside the band
    assert db(2.5) == 2.5 and db.active  # outside: the whole error
    c = CascadeController(2.0, 30.0, pid(), Deadband(2.0, 0.5, inside_gain=0.3))
    for _ in range(100):
        out = c.update(roll_deg=1.5, rate_dps=0.0)
    assert out.rate_setpoint_dps == pytest.approx(-0.9) and c.inner.integral_deg == 0.0  # the integrator held


def test_the_outer_gain_grows_with_the_error_to_its_large_error_gain() -> None:
    c = CascadeController(2.0, 100.0, pid(), Deadband(0.0, 0.0), large_error_gain=1.5, large_error_deg=2.0)
    assert c.update(roll_deg=0.01, rate_dps=0.0).rate_setpoint_dps == pytest.approx(-0.02, rel=0.01)  # near level
    assert c.update(roll_deg=1.0, rate_dps=0.0).rate_setpoint_dps == pytest.approx(-2.5)  # halfway: 1.25 times
    assert c.update(roll_deg=-8.0, rate_dps=0.0).rate_setpoint_dps == pytest.approx(24.0)  # 1.5 times beyond 2 deg


def test_the_cascade_with_a_lead_acts_on_a_rising_roll_inside_the_band_and_not_on_one_at_rest() -> None:
    """deadband_lead_s: a roll of 1.5 deg rising at 3 deg/s is 2.4 deg in 0.3 s; at rest it is left alone."""
    lead = CascadeController(2.0, 30.0, pid(), Deadband(2.0, 0.5), deadband_lead_s=0.3)
    assert lead.update(roll_deg=1.5, rate_dps=0.0).engaged is False
    out = lead.update(roll_deg=1.5, rate_dps=3.0)
    assert out.engaged and out.rate_setpoint_dps == pytest.approx(-3.0)  # outer kp 2/s on the 1.5 deg error
    plain = cascade()
    assert not plain.update(roll_deg=1.5, rate_dps=3.0).engaged


def test_cascade_does_not_chase_errors_inside_the_deadband() -> None:
    c = cascade()
    for _ in range(200):
        out = c.update(roll_deg=1.5, rate_dps=0.0)
    assert out.rate_setpoint_dps == 0.0 and out.delta_deg == 0.0 and not out.engaged


def test_cascade_answers_positive_roll_with_negative_delta() -> None:
    out = cascade().update(roll_deg=10.0, rate_dps=0.0)
    assert out.rate_setpoint_dps < 0 and out.delta_deg < 0


def test_rate_setpoint_is_clamped() -> None:
    out = cascade().update(roll_deg=-80.0, rate_dps=0.0)
    assert out.rate_setpoint_dps == 30.0


def test_output_saturates_at_the_limit() -> None:
    p = pid(kp=10.0)
    delta, saturated = p.update(setpoint_dps=20.0, rate_dps=0.0)
    assert delta == 45.0 and saturated


def test_no_windup_while_saturated() -> None:
    p = pid(kp=3.0, ki=5.0, i_limit_deg=90.0)
    for _ in range(500):  # 5 s against a wall
        delta, saturated = p.update(setpoint_dps=20.0, rate_dps=0.0)
    assert saturated and p.integral_deg < 1.0
    # and it comes off the limit as soon as the error reverses
    delta, saturated = p.update(setpoint_dps=0.0, rate_dps=5.0)
    assert not saturated and delta == pytest.approx(-15.0, abs=1.0)


def test_integrator_is_clamped() -> None:
    p = pid(kp=0.0, ki=10.0, i_limit_deg=5.0)
    for _ in range(1000):
        p.update(setpoint_dps=1.0, rate_dps=0.0)
    assert p.integral_deg == 5.0


def test_rate_filter_keeps_gyro_noise_off_the_fins_and_passes_a_steady_rate() -> None:
    import random

    rng = random.Random(1)
    noise = [rng.gauss(0.0, 0.05) for _ in range(5000)]  # the simulated gyro's noise, deg/s

    def jitter(**kw: float) -> float:
        p = pid(kp=1.8, ki=0.0, kd=0.02, **kw)
        out = [p.update(0.0, r)[0] for r in noise]
        return sum(abs(b - a) for a, b in itertools.pairwise(out))

    assert jitter(rate_cutoff_hz=20.0) < 0.5 * jitter()
    p = pid(kp=2.0, ki=0.0, rate_cutoff_hz=20.0)
    first = p.update(0.0, 10.0)[0]
    assert -20.0 < first < -1.0  # a step is smoothed, not passed at once
    for _ in range(100):  # 1 s: many filter time constants
        delta, _ = p.update(0.0, 10.0)
    assert delta == pytest.approx(-20.0, rel=1e-3)  # unity gain at DC
    p = pid(kp=2.0, ki=1.0, rate_cutoff_hz=20.0)
    p.reset(output_deg=3.0, rate_dps=10.0)  # bumpless re-engage: the filter starts at the rate
    assert p.update(0.0, 10.0)[0] == pytest.approx(3.0, abs=0.01)


def test_derivative_acts_on_measurement_not_setpoint() -> None:
    p = pid(kp=0.0, ki=0.0, kd=0.5)
    p.update(0.0, 0.0)
    d_sp, _ = p.update(setpoint_dps=100.0, rate_dps=0.0)
    assert d_sp == 0.0  # no kick on a setpoint step
    d_meas, _ = p.update(setpoint_dps=100.0, rate_dps=10.0)
    assert d_meas < 0.0


def thesis(ki: float = 1.0) -> ThesisPid:
    return ThesisPid(4.0, ki, 1.0, dt_s=DT, dead_zone_deg=2.0, output_limit_deg=45.0)


def test_bumpless_reengage_continues_from_the_applied_fins() -> None:
    for roll in (0.3, 4.0, 15.0):  # inside and outside the deadband
        c = cascade()
        c.reset(delta_deg=-12.0, roll_deg=roll, rate_dps=0.5)
        out = c.update(roll_deg=roll, rate_dps=0.5)
        assert out.delta_deg == pytest.approx(-12.0, abs=1e-9)
    # The published PID has no reference ramp: it holds the fins where they are and acts on the error from
    # there, without a derivative kick.
    t = thesis()
    t.reset(delta_deg=7.0, roll_deg=1.0, rate_dps=-1.0)
    assert t.update(roll_deg=1.0, rate_dps=-1.0).delta_deg == pytest.approx(7.0)  # inside its dead zone
    t.reset(delta_deg=7.0, roll_deg=5.0, rate_dps=0.0)
    assert t.update(roll_deg=5.0, rate_dps=0.0).delta_deg == pytest.approx(7.0 + 4 * -3.0 - 3.0 * DT)


def test_engaging_on_a_biased_gyro_stores_no_trim_the_handover_fades_instead() -> None:
    # At start-up the estimator has not yet learnt the gyro's bias: the hull at rest reads 0.3 deg/s. The first
    # output is still the fins the board holds (bumpless), but kp times that rate must not become a trim that the
    # deadband's frozen integrator then holds for good (it leaned a cruising hull 1.9 deg).
    c = CascadeController(2.0, 30.0, pid(kp=5.0, handover_s=0.3), Deadband(2.0, 0.5))
    c.reset(delta_deg=0.0, roll_deg=0.1, rate_dps=0.3)
    assert c.update(roll_deg=0.1, rate_dps=0.3).delta_deg == pytest.approx(0.0, abs=1e-9)
    outs = [c.update(roll_deg=0.1, rate_dps=0.0).delta_deg for _ in range(200)]  # the bias learnt: at rest
    assert c.inner.integral_deg == 0.0 and abs(outs[-1]) < 0.01 and abs(outs[10]) > 0.5  # faded, not at once


def test_the_configured_cascade_has_the_handover_the_grown_gain_and_the_spring_of_its_config() -> None:
    cfg = load_config(None, ["control.deadband_inside_gain=0.25"])
    c = build_controller(cfg)
    assert isinstance(c, CascadeController) and c.deadband.inside_gain == 0.25
    assert c.large_error_gain == cfg.control.outer.large_error_gain == 1.5
    c.reset(delta_deg=0.0, roll_deg=0.0, rate_dps=0.3)
    assert c.inner.integral_deg == 0.0 and c.inner.handover_deg == pytest.approx(0.3 * c.inner.kp)


def test_reengage_far_from_level_ramps_in_and_does_not_charge_the_integrator_against_the_error() -> None:
    # Seeding I so that the first output cancels a 15 deg error would store
    # +kp*error in it, and the fins would push the wrong way once P let go.
    # The reference starts at the roll instead and ramps to level at 30 deg/s.
    c = cascade()
    c.reset(delta_deg=0.0, roll_deg=15.0, rate_dps=0.0)
    outs = [c.update(roll_deg=15.0, rate_dps=0.0).delta_deg for _ in range(60)]
    assert outs[0] == 0.0 and all(d <= 0.0 for d in outs) and outs[-1] < -20.0
    assert c.inner.integral_deg <= 0.0
    assert c.reference.deg == 0.0  # level after 0.5 s


def test_a_controller_without_integral_action_keeps_no_trim() -> None:
    pd = thesis(ki=0.0)
    pd.reset(delta_deg=9.0, roll_deg=5.0, rate_dps=0.0)
    assert pd.integral_deg == 0.0
    p = pid(ki=0.0)
    p.reset(9.0)
    assert p.integral_deg == 0.0


def test_thesis_pid_is_the_published_one() -> None:
    """Kp 4, Ki 1, Kd 1 on the dead-zoned error (+-2 deg), the derivative Simulink-filtered, clamped to 45 deg."""
    cfg = load_config(overrides=["control.controller=thesis", "fins.stall_deg=60", "fins.post_stall_drop_deg=20"])
    c = build_controller(cfg)
    assert isinstance(c, ThesisPid) and (c.kp, c.ki, c.kd) == (4.0, 1.0, 1.0) and c.output_limit_deg == 45.0
    c.reset(0.0, roll_deg=5.0, rate_dps=0.0)
    assert c.update(roll_deg=5.0, rate_dps=2.0).delta_deg == pytest.approx(4 * -3.0 - 3.0 * DT)  # rate unused
    # the derivative of the error, through N = 100/s: half the step's slope at a 10 ms period
    second = c.update(roll_deg=5.1, rate_dps=0.0).delta_deg
    assert second == pytest.approx(4 * -3.1 - 6.1 * DT + 1.0 * 0.5 * (-0.1 / DT))
    assert c.update(roll_deg=30.0, rate_dps=0.0).delta_deg == -45.0  # its output constraint
    assert c.integral_deg < -0.3  # and no anti-windup, as published: it still integrates


def test_px4_pd_is_the_published_one_in_degrees() -> None:
    """UUV_ROLL_P 4 and UUV_ROLL_D 1.5 on radians, +-1 = 45 deg: 3.14 deg/deg and 1.18 deg/(deg/s)."""
    cfg = load_config(overrides=["control.controller=px4-uuv-pd"])
    c = build_controller(cfg)
    assert isinstance(c, Px4UuvPd)
    assert c.update(roll_deg=1.0, rate_dps=0.0).delta_deg == pytest.approx(-4.0 * math.sin(math.radians(1)) * 45)
    assert c.update(roll_deg=0.0, rate_dps=1.0).delta_deg == pytest.approx(-1.5 * math.radians(1) * 45)
    assert c.update(roll_deg=0.2, rate_dps=0.0).engaged  # no deadband
    # saturates at +-1, and then at the fins' usable lift
    assert c.update(roll_deg=30.0, rate_dps=0.0).delta_deg == -cfg.fins.command_limit_deg


def test_every_controller_stops_at_the_usable_lift_not_the_structural_limit() -> None:
    for name in ("cascade", "thesis", "px4-uuv-pd"):
        cfg = load_config(overrides=[f"control.controller={name}", "fins.stall_deg=15"])
        assert cfg.fins.command_limit_deg == 12.0  # 3 deg below the stall
        c = build_controller(cfg)
        c.reset(0.0, 40.0, 0.0)
        worst = min(c.update(roll_deg=40.0, rate_dps=0.0).delta_deg for _ in range(200))
        assert worst == -12.0, name


def test_mixer_couples_fins_equal_and_opposite() -> None:
    m = FinMixer(45.0)
    assert m.mix(10.0) == (10.0, -10.0)
    assert m.mix(60.0) == (45.0, -45.0)
    t = FinMixer(45.0, pitch_trim_deg=5.0)
    assert t.mix(10.0) == (15.0, -5.0)
    assert t.delta_limit_deg == 40.0
    assert FinMixer.delta_of(15.0, -5.0) == 10.0


def test_the_clamps_of_the_mixer_and_the_rate_pid_are_limits_clamp_abs() -> None:
    """FinMixer.mix and RatePid.update clamp as limits.clamp_abs does (the one way, issue 28 item 6), NaN,
    infinities and signed zeros included, and the PID integrates only away from its own saturation."""
    import random

    from hpsctl.core.limits import clamp_abs

    rng = random.Random(3)
    odd = [math.nan, math.inf, -math.inf, 0.0, -0.0, 45.0, -45.0, 44.999, 45.001]
    mixer = FinMixer(45.0, 2.5)
    for d in odd + [rng.uniform(-120, 120) for _ in range(2000)]:
        got, want = mixer.mix(d), (clamp_abs(d + 2.5, 45.0), clamp_abs(2.5 - d, 45.0))
        assert repr(got) == repr(want), d
    ours, ref = pid(kp=0.5, ki=200.0, i_limit_deg=20.0), pid(kp=0.5, ki=200.0, i_limit_deg=20.0)
    clamped = 0
    for k in range(5000):
        big = 60.0 if k % 4 == 0 else 8.0  # mostly small errors: the integrator runs into its own limit
        sp, rate, integrate = rng.uniform(-big, big), rng.choice([rng.uniform(-big, big), 0.0]), rng.random() < 0.8
        got = ours.update(sp, rate, integrate=integrate)
        # the update written plainly, with clamp_abs (the reference's own state, stepped by hand)
        ref._rate_filtered += ref._rate_alpha * (rate - ref._rate_filtered)
        r = ref._rate_filtered
        error, accel = sp - r, (r - ref._prev_rate) / ref.dt_s
        ref._prev_rate = r
        ref._d_filtered += ref._d_alpha * (accel - ref._d_filtered)
        raw = ref.kp * error + ref.integral_deg + ref.ff * sp - ref.kd * ref._d_filtered
        lim = ref.output_limit_deg
        if integrate and not ((raw >= lim and error > 0.0) or (raw <= -lim and error < 0.0)):
            ref.integral_deg = clamp_abs(ref.integral_deg + ref.ki * error * ref.dt_s, ref.i_limit_deg)
        assert got == (clamp_abs(raw, lim), raw >= lim or raw <= -lim)
        assert ours.integral_deg == ref.integral_deg
        clamped += abs(ref.integral_deg) == ref.i_limit_deg
    assert clamped > 100, clamped


def test_a_log_recorded_before_the_deadband_lead_replays_with_the_plain_band_it_ran_with() -> None:
    from hpsctl.core.config import to_dict, upgrade_recorded
    from hpsctl.runtime.config_file import load_config

    recorded = to_dict(load_config())
    del recorded["control"]["deadband_lead_s"]
    notes = upgrade_recorded(recorded)
    assert recorded["control"]["deadband_lead_s"] == 0.0 and any("deadband_lead_s" in n for n in notes)
    now = to_dict(load_config())
    assert upgrade_recorded(now) == [] and now["control"]["deadband_lead_s"] == 0.6  # a log of today's: as run


def test_a_log_recorded_before_the_handover_and_the_growing_gain_replays_as_it_ran() -> None:
    from hpsctl.core.config import to_dict, upgrade_recorded

    recorded = to_dict(load_config())
    del recorded["control"]["inner"]["handover_s"], recorded["control"]["outer"]["large_error_gain"]
    assert len(upgrade_recorded(recorded)) == 2
    assert recorded["control"]["inner"]["handover_s"] == 0.0 and recorded["control"]["outer"]["large_error_gain"] == 1
    old = pid(kp=5.0)  # handover_s 0: the whole first command in the integrator
    old.reset(0.0, rate_dps=0.3)
    assert old.integral_deg == pytest.approx(1.5) and old.handover_deg == 0.0
