"""The independent simulator's fin physics on its own, against published values: Theodorsen's function and
Wagner's, the finite-state model of them, the aspect-ratio correction, the Keulegan-Carpenter drag of a plate,
and the hull's time-domain response against the closed forms truth.py states."""

from __future__ import annotations

import cmath
import dataclasses
import itertools
import math

import pytest

from tests.independent_sim.plate_drag import PLATE_DATA, STEADY_PLATE_CD, plate_drag_coefficient
from tests.independent_sim.pool import Hull, lift_lag
from tests.independent_sim.rk4 import integrate, integrate_vector
from tests.independent_sim.truth import (
    FIN_CHORD_M,
    World,
    draw,
    lift_aspect_ratio,
    noncirculatory_pitch_inertia_kg_m2,
    noncirculatory_rate_moment_n_m_s,
    three_quarter_chord_lead_s,
)
from tests.independent_sim.unsteady_lift import LiftLag, theodorsen, theodorsen_3d, wagner_exact

# Theodorsen's C(k) = F + iG as tabulated (Theodorsen 1935, NACA Report 496; Bisplinghoff, Ashley & Halfman 1955,
# table 5-1; Fung, *An Introduction to the Theory of Aeroelasticity*, 1955, table 6.1)
PUBLISHED_C = {0.05: (0.909, -0.130), 0.1: (0.832, -0.172), 0.2: (0.728, -0.189), 0.3: (0.665, -0.180),
               0.5: (0.598, -0.151), 1.0: (0.539, -0.100), 2.0: (0.513, -0.058)}
TWO_D = LiftLag.build(math.inf)


@pytest.mark.parametrize("k", sorted(PUBLISHED_C))
def test_theodorsen_function_against_the_published_table(k: float) -> None:
    f, g = PUBLISHED_C[k]
    exact = theodorsen(k)
    assert exact.real == pytest.approx(f, abs=0.0015) and exact.imag == pytest.approx(g, abs=0.0015)
    model = TWO_D.transfer(k)
    assert abs(model - complex(f, g)) < 0.012, f"Peters (8 states) at k = {k}: {model:.4f}"


def test_the_finite_state_model_follows_theodorsen_from_zero_to_high_frequency() -> None:
    """|C| and phase at the roll mode (k ~ 0.4) and the crossover (k ~ 2) within 1 % and 1 deg; the limits
    C(0) = 1 and C(inf) = 1/2 exactly."""
    assert TWO_D.transfer(0.0) == pytest.approx(1.0, abs=1e-6)
    assert TWO_D.transfer(1e4).real == pytest.approx(0.5, abs=2e-3)
    for k in (0.01, 0.03, 0.1, 0.42, 0.7, 1.0, 2.2, 3.0, 5.0):
        model, exact = TWO_D.transfer(k), theodorsen(k)
        assert abs(model) == pytest.approx(abs(exact), rel=0.01), k
        assert math.degrees(cmath.phase(model) - cmath.phase(exact)) == pytest.approx(0.0, abs=1.0), k
    # the figures at the roll mode: 0.64 of the lift, 15 deg behind
    assert abs(theodorsen(0.42)) == pytest.approx(0.64, abs=0.01)
    assert math.degrees(cmath.phase(theodorsen(0.42))) == pytest.approx(-14.7, abs=0.5)


def test_wagners_function_from_a_half_to_one() -> None:
    """The step response: 1/2 at once (the s = 0 limit), 1 long after; against the inverse transform of
    Theodorsen's function and Garrick's (s + 2) / (s + 4) (NACA Report 629, 1938)."""
    assert TWO_D.indicial(0.0) == pytest.approx(0.5, abs=1e-3)
    assert TWO_D.indicial(1e4) == pytest.approx(1.0, abs=1e-4)
    for s in (1.0, 5.0, 20.0):
        assert TWO_D.indicial(s) == pytest.approx(wagner_exact(s), abs=0.005), s
        assert TWO_D.indicial(s) == pytest.approx((s + 2.0) / (s + 4.0), abs=0.025), s
    values = [TWO_D.indicial(0.5 * i) for i in range(200)]
    assert all(b >= a - 1e-9 for a, b in itertools.pairwise(values)), "Wagner's function rises"


def test_the_aspect_ratio_softens_the_lag_as_the_lifting_line_says() -> None:
    ar = lift_aspect_ratio()
    lag = lift_lag()
    assert ar == pytest.approx(4.05, abs=0.01)
    assert lag.indicial(0.0) == pytest.approx((1 + 2 / ar) / (2 + 2 / ar), abs=1e-3)
    for k in (0.1, 0.42, 1.0, 2.2):
        assert abs(lag.transfer(k) - theodorsen_3d(k, ar)) < 0.012, k
        assert abs(lag.transfer(k)) > abs(theodorsen(k)), "a finite fin lags less than a 2-D one"
    assert abs(LiftLag.build(0.01).transfer(1.0) - 1.0) < 0.01, "slender-wing limit: no lag"


@pytest.mark.parametrize(("kc", "cd"), PLATE_DATA)
def test_plate_drag_against_keulegan_and_carpenters_plates(kc: float, cd: float) -> None:
    assert plate_drag_coefficient(kc) == pytest.approx(cd, rel=0.25)


def test_plate_drag_is_several_times_the_steady_one_near_kc_3() -> None:
    assert 5.0 <= plate_drag_coefficient(3.0) <= 10.0
    assert plate_drag_coefficient(1e4) == STEADY_PLATE_CD
    assert plate_drag_coefficient(1.0) > plate_drag_coefficient(2.0) > plate_drag_coefficient(4.0)


def _swing_energy_lost(hull: Hull, amplitude_rad: float) -> tuple[float, float]:
    """Release from rest at amplitude_rad, one period of free roll; (energy lost, the period)."""
    period = 2.0 * math.pi / hull.omega_n

    def f(t: float, x: float, v: float) -> tuple[float, float]:
        return v, hull.accel(t, x, v, 0.0)

    x, v = integrate(f, 0.0, period, amplitude_rad, 0.0, 0.002)
    energy = hull.stiffness * (1.0 - math.cos(amplitude_rad))
    return energy - (hull.stiffness * (1.0 - math.cos(x)) + 0.5 * hull.inertia * v * v), period


@pytest.mark.parametrize("world", [World.QUASI_STEADY, World.UNSTEADY])  # the unsteady worlds share still water
def test_a_still_water_swing_loses_the_energy_the_truths_quadratic_damping_says(world: World) -> None:
    """8/3 B2 omega^2 A^3 a cycle, B2 the truth's at the amplitude (light damping, so the amplitude barely changes
    within the swing): the time-domain drag and the truth's definition agree; the Keulegan-Carpenter world damps
    the same hull several times more."""
    truth = dataclasses.replace(draw(100, clean=True, world=world), damping_rest_n_m_s=0.0,
                                quadratic_damping_n_m_s2=0.3, fin_drag_scale=0.002)
    hull = Hull(truth, speed_m_s=0.0, moment_grid=[0.0] * 10000)
    amplitude = math.radians(12.0)
    lost, _ = _swing_energy_lost(hull, amplitude)
    expected = 8.0 / 3.0 * truth.still_water_quadratic_damping(amplitude) * hull.omega_n ** 2 * amplitude ** 3
    assert lost == pytest.approx(expected, rel=0.02)
    nominal = draw(100, clean=True, world=world)
    if world is not World.QUASI_STEADY:
        qs = draw(100, clean=True)
        ratio = nominal.still_water_quadratic_damping(amplitude) / qs.still_water_quadratic_damping(amplitude)
        assert 3.0 < ratio < 15.0


def _fin_response(hull: Hull, omega: float, amplitude_deg: float = 2.0) -> complex:
    """The hull's roll per radian of a coupled deflection delta0 cos(w t), from the time domain: the last two
    periods' Fourier coefficient after the transient has died."""
    period = 2 * math.pi / omega
    t_end = 8.0 + 2 * period  # the slowest transient (the hull's own mode at speed) is gone by 8 s
    h = min(0.01, period / 60)
    n_lag = len(hull.flow.lag.mu) if hull.flow else 0

    def f(t: float, y: list[complex]) -> list[complex]:
        d, rate = amplitude_deg * math.cos(omega * t), -amplitude_deg * omega * math.sin(omega * t)
        if hull.flow is None:
            return [y[1], hull.accel(t, y[0].real, y[1].real, d)]
        dphi, dq, dz = hull.unsteady_derivatives(t, y[0].real, y[1].real, y[2:], d, rate)
        return [dphi, dq, *dz]

    y: list[complex] = [0j] * (2 + n_lag)
    t, acc, steps = 0.0, 0j, 0
    window = t_end - 2 * period
    while t < t_end - 1e-12:
        y = integrate_vector(f, t, t + h, y, h)
        t += h
        if t > window:
            acc += y[0].real * cmath.exp(-1j * omega * t)
            steps += 1
    return 2.0 * acc / steps / math.radians(amplitude_deg)


@pytest.mark.parametrize(("hz", "world"), [(0.3, World.UNSTEADY), (1.0, World.UNSTEADY), (2.5, World.UNSTEADY),
                                           (1.0, World.UNSTEADY_MIDCHORD), (1.0, World.LAG_ONLY)])
def test_the_hulls_response_to_the_fins_is_the_closed_form(hz: float, world: World) -> None:
    """phi / delta = [E C3D(k) (1 + i w t34) + i w J_U - w^2 J_d] / (K - I w^2 + i w (b0 + B_lift C3D(k))):
    the time-domain model (its states, the q of the pitching impulse) is the theory it was written from."""
    truth = dataclasses.replace(draw(100, clean=True, world=world), quadratic_damping_n_m_s2=0.0)
    hull = Hull(truth, speed_m_s=truth.speed_m_s, moment_grid=[0.0] * 10000)
    a = world.fin_pivot_a
    w = 2 * math.pi * hz
    u = truth.speed_m_s
    c3d = lift_lag().transfer(w * 0.5 * FIN_CHORD_M / u)
    e, b_lift = truth.fin_effectiveness_n_m_per_rad, truth.damping_at_speed_n_m_s - truth.damping_rest_n_m_s
    pitching = world is not World.LAG_ONLY
    lead = three_quarter_chord_lead_s(u, a) if pitching else 0.0
    j_u = noncirculatory_rate_moment_n_m_s(u) if pitching else 0.0
    j_d = noncirculatory_pitch_inertia_kg_m2(a) if pitching else 0.0
    num = e * c3d * (1 + 1j * w * lead) + 1j * w * j_u - w * w * j_d
    den = truth.stiffness_n_m_per_rad - truth.inertia_kg_m2 * w * w + 1j * w * (truth.damping_rest_n_m_s + b_lift * c3d)
    measured = _fin_response(hull, w)
    assert abs(measured - num / den) < 0.01 * abs(num / den), f"{measured:.4f} against {num / den:.4f}"


def test_a_held_deflection_gives_the_quasi_steady_effectiveness() -> None:
    """The truth's fin effectiveness is the k -> 0 limit: a deflection held long enough leans the hull by
    E delta / K in the unsteady world as in the quasi-steady one."""
    for world in (World.QUASI_STEADY, World.UNSTEADY):
        truth = dataclasses.replace(draw(100, clean=True, world=world), quadratic_damping_n_m_s2=0.0)
        hull = Hull(truth, speed_m_s=truth.speed_m_s, moment_grid=[0.0] * 10000)
        n_lag = len(hull.flow.lag.mu) if hull.flow else 0

        def f(t: float, y: list[complex], hull: Hull = hull) -> list[complex]:
            if hull.flow is None:
                return [y[1], hull.accel(t, y[0].real, y[1].real, 2.0)]
            dphi, dq, dz = hull.unsteady_derivatives(t, y[0].real, y[1].real, y[2:], 2.0, 0.0)
            return [dphi, dq, *dz]

        y = integrate_vector(f, 0.0, 40.0, [0j] * (2 + n_lag), 0.02)
        lean = truth.fin_effectiveness_n_m_per_rad * math.radians(2.0) / truth.stiffness_n_m_per_rad
        assert math.sin(y[0].real) == pytest.approx(lean, rel=2e-3), world


def test_a_slew_ends_at_its_target_late_in_a_log() -> None:
    """The servo stops at its target whenever in the log the slew ends: 20-70 s in, t - since carries rounding
    that at 700 deg/s exceeded an angle tolerance, and the board's hull then felt the fin ramp on past its target
    until the next event (up to a sample period: the fin test's delay read 0.9 ms short on seed 101)."""
    from tests.independent_sim.servo import HobbyServo

    ran_on = []
    for k in range(2000):
        servo = HobbyServo(678.2, 0.0, position_deg=7.91)
        t0 = 20.0 + 0.02 * k + 0.0076769 + 1e-7 * (k % 7)
        servo.take(7.91 + 0.07 * (1 + k % 5), t0)
        end = servo.slew_end_s()
        if servo.speed_dps(end) != 0.0 or servo.at(end) != pytest.approx(servo.target_deg, abs=1e-9):
            ran_on.append(k)
    assert not ran_on, f"{len(ran_on)} of 2000 slews still moving at their end"
