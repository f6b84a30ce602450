"""1-DOF roll dynamics of a cross-form-finned submarine.

    I phi'' = M_fins(delta, phi', v, lag) - c phi' - c2 phi'|phi'| - m g GM sin(phi) + M_ext

I is the rigid body's inertia (with the pilot) plus the fins' added
inertia. Each of the four fins spans from `root_radius_m` to its tip and is
integrated strip by strip over its span (core/fin_lift.py: three
Gauss-Legendre strips). When the hull rolls at p, a strip at radius r moves
sideways at p r, so the water meets it at an inflow angle
gamma = atan(p r / v), at a local speed sqrt(v^2 + (p r)^2), and its angle of
attack is its deflection less gamma. Its lift (across the local flow) and
drag (along it) both have a component in the roll direction:

    dM_qs = 1/2 rho c dr (v^2 + (p r)^2) r (C_L(alpha) cos(gamma) - C_D(alpha) sin(gamma))

The lift's part is circulatory and lags (Wagner's function in R. T. Jones's
two terms, core/fin_lift.py): the moment the hull feels is
(1 - A1 - A2) L_qs + A1 y1 + A2 y2 - D_qs, where the two lag states follow
y_i' = b_i 2 U / c (L_qs - y_i) at the flow speed U the span's middle meets,
integrated by the same RK4 as the roll. The drag and the added mass do not lag.

The elevators take the coupled command; the rudders (the pilot's, held for
roll) only damp. Fin roll damping, its growth with speed, stall under fast
roll and the cross-flow drag of a slow hull all come out of that one
model; c and c2 are the bare hull's. The water speed v is a state (core/surge.py): the
pilot's power drives it against the hull's drag, and every step reads it. Signs follow hpsctl.core.control: positive
roll is starboard-down, and a positive port deflection makes a positive
moment.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from hpsctl.core.config import FinConfig, VehicleConfig
from hpsctl.core.errors import HpsctlError
from hpsctl.core.fin_lift import WagnerLag, lift_slope_per_rad, span_integral, span_strips, wagner_lags
from hpsctl.core.imu import DEG, G0_M_S2
from hpsctl.core.surge import Surge, drag_area_m2, surge_mass_kg
from hpsctl.sim import kernel

__all__ = [
    "MAX_STEP_S",
    "FinSection",
    "LinearRollModel",
    "RollPlant",
    "added_inertia_kg_m2",
    "fin_added_mass_kg",
    "fin_count",
    "linear_model",
]

MAX_STEP_S = 0.002
_RK4_LIMIT = 2.5  # |lambda| * step: RK4 is stable to 2.78 on the real axis; keep a margin
_FAST_RATE_RAD_S = 10.0  # the roll rate at which the quadratic damping's stiffness is judged
_THIRD = 1.0 / 3.0  # KC^(1/3) as pow(KC, 1/3): Python's float ** calls the C library's pow, as the kernel does

Accel = Callable[[float, float, float, float, float, float, float, float], tuple[float, float, float]]


def fin_added_mass_kg(fins: FinConfig, water_density_kg_m3: float) -> float:
    """One fin's added mass moving normal to its plane.

    Strip theory for a flat plate (pi/4 rho c^2 per unit span) times the
    thesis's own 3-D factor k = 1 / sqrt(1 + 1/AR) (its eq. 3.85). The
    thesis's Table 3.5 (5.06 kg) used b^3 where its eq. 3.83 needs b, a
    factor b^2 = 0.25 low.
    """
    aspect = fins.span_m / fins.chord_m
    k = 1.0 / math.sqrt(1.0 + 1.0 / aspect)
    return k * 0.25 * math.pi * water_density_kg_m3 * fins.chord_m ** 2 * fins.span_m


def fin_count(fins: FinConfig) -> int:
    return 2 + fins.rudder_count


def added_inertia_kg_m2(vehicle: VehicleConfig, fins: FinConfig) -> float:
    """The water the fins carry as the hull rolls: each strip's added mass at its radius, r^2 over the span."""
    per_m = fin_added_mass_kg(fins, vehicle.water_density_kg_m3) / fins.span_m
    return fin_count(fins) * per_m * span_integral(fins, 2)


@dataclass(frozen=True)
class LinearRollModel:
    """The plant linearised about level at one speed: I phi'' + c phi' + K phi = W(s) (b delta - c_L phi') + M,
    where W(s) = 1 - sum a_i s / (s + w_i) is the circulatory lift's lag (Wagner's, in R. T. Jones's terms) and
    c_L the part of the damping that is lift (c - c_L, the hull's and the fins' drag, does not lag)."""

    speed_m_s: float
    inertia_kg_m2: float  # rigid body with the pilot, plus the fins' added inertia
    added_inertia_kg_m2: float
    damping_n_m_s: float  # hull plus fins, quasi-steady (the lift settled)
    fin_damping_n_m_s: float
    stiffness_n_m: float  # per rad: m g GM
    fin_gain_n_m: float  # per rad of coupled deflection, quasi-steady
    lift_damping_n_m_s: float = 0.0  # the fins' damping that is circulatory lift: it lags with the gain
    lift_lags: tuple[tuple[float, float], ...] = ()  # (share a_i, rate w_i in 1/s) of W(s)

    @property
    def natural_rad_s(self) -> float:
        return math.sqrt(self.stiffness_n_m / self.inertia_kg_m2)

    @property
    def natural_period_s(self) -> float:
        """2 pi / omega_n: the undamped period (the damped one is longer, and absent past critical)."""
        return 2 * math.pi / self.natural_rad_s

    @property
    def damping_ratio(self) -> float:
        """The quasi-steady damping ratio (the lift settled): the lag lowers the damping felt at the roll mode."""
        return self.damping_n_m_s / (2.0 * math.sqrt(self.stiffness_n_m * self.inertia_kg_m2))

    def lift_lag(self, s: complex) -> complex:
        """W(s): the circulatory lift over its quasi-steady value, at a complex frequency s."""
        return 1.0 - sum(a * s / (s + w) for a, w in self.lift_lags)


def linear_model(vehicle: VehicleConfig, fins: FinConfig, speed_m_s: float | None = None) -> LinearRollModel:
    """d M_fin / d p at level is -1/2 rho v c (dC_L/dalpha + C_D0) times r^2 over the span, per fin: roll damping
    grows with v; the control moment is 1/2 rho v^2 c dC_L/dalpha times r over the span, per elevator."""
    v = vehicle.speed_m_s if speed_m_s is None else speed_m_s
    half_rho_c = 0.5 * vehicle.water_density_kg_m3 * fins.chord_m
    slope = lift_slope_per_rad(fins)
    per_fin = fin_count(fins) * half_rho_c * v * span_integral(fins, 2)
    fin_damping = per_fin * (slope + fins.zero_lift_drag)
    added = added_inertia_kg_m2(vehicle, fins)
    return LinearRollModel(
        speed_m_s=v, inertia_kg_m2=vehicle.roll_inertia_kg_m2 + added, added_inertia_kg_m2=added,
        damping_n_m_s=vehicle.roll_damping_n_m_s + fin_damping, fin_damping_n_m_s=fin_damping,
        stiffness_n_m=vehicle.mass_kg * G0_M_S2 * vehicle.metacentric_height_m,
        fin_gain_n_m=2.0 * half_rho_c * v * v * span_integral(fins, 1) * slope,
        lift_damping_n_m_s=per_fin * slope,
        lift_lags=tuple((lag.share, lag.rate_per_m * v) for lag in wagner_lags(fins) if lag.share > 0))


class FinSection:
    """Lift and drag coefficients of one fin over the whole angle range.

    C_L is linear to the stall, falls linearly to `post_stall_floor` of its
    peak over the next `post_stall_drop_deg`, then follows a flat plate's
    shape (sin 2 alpha) from there: zero broadside at 90 deg, reversed past
    it. C_D = C_D0 + cross_flow_drag sin^2 alpha: at small angles
    that is close to the induced drag C_L^2 / (pi e AR) at these aspect
    ratios, and at 90 deg it is the flat plate's.
    """

    def __init__(self, fins: FinConfig) -> None:
        self.slope = lift_slope_per_rad(fins)
        self.stall_rad = fins.stall_deg * DEG
        self.peak = self.slope * self.stall_rad
        self.floor = fins.post_stall_floor
        self.drop_rad = fins.post_stall_drop_deg * DEG
        self.cd0 = fins.zero_lift_drag
        self.cd90 = fins.cross_flow_drag
        # still water (Keulegan-Carpenter): C_D = kc_scale KC^(-1/3), at most kc_max; kc_max 0: off
        self.kc_scale = fins.kc_drag_scale
        self.kc_max = fins.kc_drag_max if fins.kc_drag_scale > 0.0 else 0.0
        self.chord_m = fins.chord_m

    def oscillating_drag(self, radius_m: float, amplitude_rad: float, wn2: float, speed_m_s: float) -> float:
        """The broadside C_D of a strip at `radius_m` on a hull swinging `amplitude_rad` at omega_n^2 = `wn2`.

        In still water a plate oscillating normal to itself moves through the wake it shed a half-cycle before,
        and its drag coefficient at a Keulegan-Carpenter number KC = 2 pi A / c near 3 is 5-10, not the steady
        flow's 1.2 (Keulegan and Carpenter 1958): kc_scale KC^(-1/3) (Graham 1980), at most kc_max and at least
        cross_flow_drag. With the hull moving forward the wake is left behind: the excess is weighted by
        U^2 / (U^2 + v^2), U = omega_n A the strip's peak speed across the flow (assumed: the current-to-oscillation
        ratio that takes Sarpkaya's in-line coefficients back to the steady ones)."""
        kc = 2.0 * math.pi * radius_m / self.chord_m * amplitude_rad
        root = kc ** _THIRD
        c_kc = self.kc_max if self.kc_scale >= self.kc_max * root else self.kc_scale / root
        across = wn2 * (radius_m * amplitude_rad) * (radius_m * amplitude_rad)
        if c_kc > self.cd90 and across > 0.0:
            return self.cd90 + across / (across + speed_m_s * speed_m_s) * (c_kc - self.cd90)
        return self.cd90

    def lift(self, alpha_rad: float) -> float:
        a = alpha_rad if alpha_rad >= 0.0 else -alpha_rad
        s = self.stall_rad
        if a <= s:
            cl = self.slope * a
        elif a <= s + self.drop_rad:
            cl = self.peak * (1.0 - (1.0 - self.floor) * (a - s) / self.drop_rad)
        else:  # a flat plate's shape from the floor on: sin(2 alpha), zero broadside, reversed past it
            end = s + self.drop_rad
            cl = self.peak * self.floor * math.sin(2.0 * a) / math.sin(2.0 * end)
        return cl if alpha_rad >= 0.0 else -cl

    def drag(self, alpha_rad: float, cross_flow: float | None = None) -> float:
        """C_D0 + C_D90 sin^2 alpha, with `cross_flow` for C_D90 if given (oscillating_drag's)."""
        s = math.sin(alpha_rad)
        return self.cd0 + (self.cd90 if cross_flow is None else cross_flow) * s * s


class RollPlant:
    """The roll dynamics, at a water speed that is a state of its own (core.surge): the board advances it with the
    pilot's power, and the fins' lift, damping and authority read it at every step. The circulatory lift's two lag
    states (`lift_lag_n_m`) are states too, integrated with the roll."""

    def __init__(self, vehicle: VehicleConfig, fins: FinConfig, roll_deg: float = 0.0,
                 speed_m_s: float | None = None) -> None:
        self.rigid_inertia = vehicle.roll_inertia_kg_m2
        self.inertia = vehicle.roll_inertia_kg_m2 + added_inertia_kg_m2(vehicle, fins)
        self.damping = vehicle.roll_damping_n_m_s
        self.damping_quad = vehicle.roll_damping_quadratic_n_m_s2
        self.restoring_n_m = vehicle.mass_kg * G0_M_S2 * vehicle.metacentric_height_m
        self.section = FinSection(fins)
        half_rho_c = 0.5 * vehicle.water_density_kg_m3 * fins.chord_m
        # each strip's radius and 1/2 rho c dr: the quadrature's points and weights
        self.strips = tuple((s.radius_m, half_rho_c * s.width_m) for s in span_strips(fins))
        # each strip's Keulegan-Carpenter number per rad of roll amplitude: 2 pi r / c
        self._kc_per_rad = tuple(2.0 * math.pi * r / fins.chord_m for r, _ in self.strips)
        self.lags: tuple[WagnerLag, WagnerLag] = wagner_lags(fins)
        self.rudders = fins.rudder_count
        self.servo_rate_rad_s = fins.servo_rate_dps * DEG
        self._vehicle, self._fins = vehicle, fins
        self._cross_flow_n_m_s2 = (fin_count(fins) * half_rho_c * max(self.section.cd90, self.section.kc_max)
                                   * span_integral(fins, 3))
        self.surge = Surge(vehicle, vehicle.speed_m_s if speed_m_s is None else speed_m_s)
        self._checked_speed_m_s = -1.0
        self._accel: Accel
        self._advance: Callable[..., tuple[float, float, float, float, float, float, float]] | None = None
        self.compiled: Any = None  # the kernel's RollKernel, which the board's kernel steps too (sim/board.py)
        if kernel.compiled is None:
            self._accel = self._accel_function()
        else:  # the same arithmetic in C (hpsctl/sim/kernel.py)
            sec, rho = self.section, vehicle.water_density_kg_m3
            disk_m2 = 0.25 * math.pi * vehicle.propeller_diameter_m ** 2  # core.surge.static_thrust_n's factors
            (r0, w0), (r1, w1), (r2, w2) = self.strips
            compiled = kernel.compiled.RollKernel(
                r0=r0, w0=w0, r1=r1, w1=w1, r2=r2, w2=w2, rudders=self.rudders, slope=sec.slope,
                stall=sec.stall_rad, peak=sec.peak, floor=sec.floor, drop=sec.drop_rad, cd0=sec.cd0, cd90=sec.cd90,
                kc_scale=sec.kc_scale, kc_max=sec.kc_max, kc0=self._kc_per_rad[0], kc1=self._kc_per_rad[1],
                kc2=self._kc_per_rad[2], wn2=self.restoring_n_m / self.inertia,
                steady_share=self._steady_share(), share1=self.lags[0].share, rate1=self.lags[0].rate_per_m,
                share2=self.lags[1].share, rate2=self.lags[1].rate_per_m,
                damping=self.damping, damping_quad=self.damping_quad, restoring=self.restoring_n_m,
                inertia=self.inertia, efficiency=vehicle.propeller_efficiency,
                static_factor=(2.0 * rho * disk_m2) ** (1.0 / 3.0), drag_factor=0.5 * rho * drag_area_m2(vehicle),
                surge_mass=surge_mass_kg(vehicle))
            self._accel, self._advance = compiled.accel, compiled.advance
            self.compiled = compiled
        self.set_speed(self.surge.speed_m_s)
        self.roll_rad = roll_deg * DEG
        self.rate_rad_s = 0.0
        self.port_rad = 0.0
        self.starboard_rad = 0.0
        # the lagging circulatory lift moments y1, y2 (N m): settled at the quasi-steady lift of a hull at rest
        self.lift_lag_n_m = (0.0, 0.0)

    def _steady_share(self) -> float:
        return 1.0 - self.lags[0].share - self.lags[1].share

    @property
    def speed_m_s(self) -> float:
        return self.surge.speed_m_s

    def set_speed(self, speed_m_s: float) -> None:
        """Put the hull at a water speed (the surge state)."""
        self.surge.speed_m_s = speed_m_s
        self._check_speed()

    def _check_speed(self) -> None:
        """Fin damping grows with speed: the integrator's limit is checked again only past the fastest speed
        checked so far (with 10 % headroom), not at every step."""
        if self.surge.speed_m_s > self._checked_speed_m_s:
            self._checked_speed_m_s = 1.1 * self.surge.speed_m_s
            self._check_stiffness(self._checked_speed_m_s)

    def linear(self) -> LinearRollModel:
        return linear_model(self._vehicle, self._fins, self.speed_m_s)

    def _check_stiffness(self, speed_m_s: float) -> None:
        """Refuse a vehicle the integrator cannot follow, rather than diverge into a math error mid-run."""
        m = linear_model(self._vehicle, self._fins, speed_m_s)
        i, c, k = m.inertia_kg_m2, m.damping_n_m_s, m.stiffness_n_m
        disc = c * c - 4 * i * k
        fastest = (c + math.sqrt(disc)) / (2 * i) if disc > 0 else math.sqrt(k / i)
        fastest = max(fastest, 2 * (self.damping_quad + self._cross_flow_n_m_s2) * _FAST_RATE_RAD_S / i,
                      *(w for _, w in m.lift_lags))
        if fastest * MAX_STEP_S > _RK4_LIMIT:
            raise HpsctlError(
                f"the simulated vehicle is too stiff for its {MAX_STEP_S * 1e3:g} ms integration step: "
                f"vehicle.roll_inertia_kg_m2 = {self.rigid_inertia:g} (with the fins' added inertia {i:g}), "
                f"a damping of {c:g} N m s/rad (vehicle.roll_damping_n_m_s = {self.damping:g} plus the fins' at "
                f"{speed_m_s:g} m/s), roll_damping_quadratic_n_m_s2 = {self.damping_quad:g} and a "
                f"restoring {k:g} N m/rad make a {fastest:.0f} 1/s mode (at most {_RK4_LIMIT / MAX_STEP_S:.0f}): "
                "raise the inertia or lower the damping")

    def fin_moment_n_m(self, port_rad: float, starboard_rad: float, rate_rad_s: float, roll_rad: float = 0.0) -> float:
        """The fins' quasi-steady moment (the lift settled), strip by strip: FinSection's lift and drag, the
        cross-flow drag at the amplitude of the swing (roll, rate) about level (oscillating_drag)."""
        v, sec = self.speed_m_s, self.section
        wn2 = self.restoring_n_m / self.inertia
        amplitude = math.sqrt(roll_rad * roll_rad + rate_rad_s * rate_rad_s / wn2)
        total = 0.0
        for r, half_rho_c_dr in self.strips:
            cd90 = sec.oscillating_drag(r, amplitude, wn2, v) if sec.kc_max > 0.0 else None
            sideways = rate_rad_s * r  # how fast the strip moves across the flow, m/s
            gamma = math.atan2(sideways, v)
            # each fin's angle of attack, in the roll sense (positive: lift that rolls the hull positive)
            a_port, a_stbd = port_rad - gamma, -starboard_rad - gamma
            lift = sec.lift(a_port) + sec.lift(a_stbd) + self.rudders * sec.lift(-gamma)
            drag = sec.drag(a_port, cd90) + sec.drag(a_stbd, cd90) + self.rudders * sec.drag(-gamma, cd90)
            total += half_rho_c_dr * (v * v + sideways * sideways) * r * (lift * math.cos(gamma)
                                                                          - drag * math.sin(gamma))
        return total

    def step(self, dt: float, port_target_rad: float, starboard_target_rad: float,
             m_ext: float, power_w: float | None = None) -> None:
        """Advance by dt (any length; split into RK4 steps of at most 2 ms) at the speed at its start; then the
        surge by dt on the pilot's `power_w` (None: the speed held, as a towed hull's)."""
        surge = self.surge
        advance = self._advance
        if advance is None:
            self._roll_step(dt, port_target_rad, starboard_target_rad, m_ext)
            if power_w is not None:
                surge.step(dt, power_w)
        else:  # _roll_step's and Surge.step's arithmetic in one compiled call: a step's Python was half its cost
            y1, y2 = self.lift_lag_n_m
            port, stbd, roll, rate, y1, y2, speed = advance(
                dt, MAX_STEP_S, self.servo_rate_rad_s, port_target_rad, starboard_target_rad, m_ext,
                math.nan if power_w is None else power_w, surge.speed_m_s, self.port_rad, self.starboard_rad,
                self.roll_rad, self.rate_rad_s, y1, y2)
            self.port_rad, self.starboard_rad, self.roll_rad, self.rate_rad_s = port, stbd, roll, rate
            self.lift_lag_n_m = (y1, y2)
            self._check_finite()
            surge.speed_m_s = speed
        if surge.speed_m_s > self._checked_speed_m_s:  # _check_speed's test, at every step
            self._check_speed()

    def _roll_step(self, dt: float, port_target_rad: float, starboard_target_rad: float, m_ext: float) -> None:
        n = max(1, math.ceil(dt / MAX_STEP_S - 1e-9))
        h = dt / n
        try:
            self.port_rad, self.starboard_rad, self.roll_rad, self.rate_rad_s, y1, y2 = self._rk4_substeps(
                n, h, self.servo_rate_rad_s * h, port_target_rad, starboard_target_rad, m_ext, self.surge.speed_m_s,
                self.port_rad, self.starboard_rad, self.roll_rad, self.rate_rad_s, *self.lift_lag_n_m)
            self.lift_lag_n_m = (y1, y2)
        except ValueError:  # Python's sin of an infinite roll; the kernel's is a NaN, caught below
            self.roll_rad = math.nan
        self._check_finite()

    def _check_finite(self) -> None:
        if not (math.isfinite(self.roll_rad) and math.isfinite(self.rate_rad_s)):
            raise HpsctlError("the simulated vehicle diverged (its roll is no longer a number): check the vehicle.* "
                              "and sim.* values")

    def _rk4_substeps(self, n: int, h: float, max_move: float, port_target_rad: float, starboard_target_rad: float,
                      m_ext: float, speed: float, port: float, stbd: float, x: float, v: float, y1: float,
                      y2: float) -> tuple[float, float, float, float, float, float]:
        """n RK4 substeps of h over (roll, rate, y1, y2), the servos slewing at most max_move a substep: (port,
        stbd, roll, rate, y1, y2) after them. The compiled kernel's step does the same operations in the same
        order."""
        accel = self._accel
        # `0.5 * h * k` is `(0.5 * h) * k` and `h / 6.0 * s` is `(h / 6.0) * s`, so the products are taken once:
        # the same operations, the same bits.
        half_h, sixth_h, low = 0.5 * h, h / 6.0, -max_move
        half_move = 0.5 * max_move
        for _ in range(n):
            # The servos slew at their rate through the step, and RK4 takes the fins where they are at each
            # stage's time: moving them the whole step's way at its start put the fins ~1 ms ahead of a servo,
            # which hpsctl identify read as 1 ms less delay. limits.clamp_abs, written out (docs/benchmarks.md,
            # what stays inlined).
            d = port_target_rad - port
            port_mid = port + (-half_move if d < -half_move else half_move if d > half_move else d)
            port_end = port + (low if d < low else max_move if d > max_move else d)
            d = starboard_target_rad - stbd
            stbd_mid = stbd + (-half_move if d < -half_move else half_move if d > half_move else d)
            stbd_end = stbd + (low if d < low else max_move if d > max_move else d)
            k1v, k1a, k1b = accel(x, v, m_ext, port, stbd, speed, y1, y2)
            k2x = v + half_h * k1v
            k2v, k2a, k2b = accel(x + half_h * v, k2x, m_ext, port_mid, stbd_mid, speed, y1 + half_h * k1a,
                                  y2 + half_h * k1b)
            k3x = v + half_h * k2v
            k3v, k3a, k3b = accel(x + half_h * k2x, k3x, m_ext, port_mid, stbd_mid, speed, y1 + half_h * k2a,
                                  y2 + half_h * k2b)
            k4x = v + h * k3v
            k4v, k4a, k4b = accel(x + h * k3x, k4x, m_ext, port_end, stbd_end, speed, y1 + h * k3a, y2 + h * k3b)
            x, v = x + sixth_h * (v + 2 * k2x + 2 * k3x + k4x), v + sixth_h * (k1v + 2 * k2v + 2 * k3v + k4v)
            y1 = y1 + sixth_h * (k1a + 2 * k2a + 2 * k3a + k4a)
            y2 = y2 + sixth_h * (k1b + 2 * k2b + 2 * k3b + k4b)
            port, stbd = port_end, stbd_end
        return port, stbd, x, v, y1, y2

    def _accel_function(self) -> Accel:
        """The state's derivative as one function of locals: (roll acceleration, y1', y2') with the fins at (port,
        stbd) at a water speed and the lift's lag states (y1, y2). RK4 calls it four times a step; the compiled
        kernel's accel is the same operations in the same order (tests/sim/test_kernel.py), and tests/sim/test_plant.py
        holds it to fin_moment_n_m's plain physics."""
        rudders, strips = self.rudders, self.strips
        mid_r = strips[1][0]  # the span's middle: the flow speed the lag's time scale reads
        sec = self.section
        # up to the stall C_L = slope |alpha| with alpha's sign, inlined (docs/benchmarks.md, what stays inlined); past
        # it, FinSection.lift itself
        slope, linear_to, lift_of, cd0, cd90_steady = sec.slope, sec.stall_rad, sec.lift, sec.cd0, sec.cd90
        kc_scale, kc_max = sec.kc_scale, sec.kc_max
        wn2 = self.restoring_n_m / self.inertia
        kc_strips = tuple((r, w, k) for (r, w), k in zip(strips, self._kc_per_rad, strict=True))
        steady = self._steady_share()
        (share1, rate1), (share2, rate2) = self.lags
        damping, damping_quad, restoring, inertia = self.damping, self.damping_quad, self.restoring_n_m, self.inertia
        atan2, sin, cos, sqrt = math.atan2, math.sin, math.cos, math.sqrt

        def cl(a: float) -> float:
            if a >= 0.0:
                return slope * a if a <= linear_to else lift_of(a)
            return -(slope * -a) if -a <= linear_to else lift_of(a)

        def accel(roll: float, rate: float, m_ext: float, port: float, stbd: float, speed: float, y1: float,
                  y2: float) -> tuple[float, float, float]:
            lift_m = 0.0
            drag_m = 0.0
            # the swing's amplitude about level, from its energy: sqrt(roll^2 + (rate / omega_n)^2)
            amplitude = sqrt(roll * roll + rate * rate / wn2)
            for r, half_rho_c_dr, kc_per_rad in kc_strips:
                # FinSection.oscillating_drag, inlined (the same operations: the compiled kernel's too)
                cd90 = cd90_steady
                if kc_max > 0.0:
                    root = (kc_per_rad * amplitude) ** _THIRD
                    c_kc = kc_max if kc_scale >= kc_max * root else kc_scale / root
                    across = wn2 * (r * amplitude) * (r * amplitude)
                    if c_kc > cd90_steady and across > 0.0:
                        cd90 = cd90_steady + across / (across + speed * speed) * (c_kc - cd90_steady)
                sideways = rate * r
                gamma = atan2(sideways, speed)
                q_r = half_rho_c_dr * (speed * speed + sideways * sideways) * r
                cos_g, sin_g = cos(gamma), sin(gamma)
                a_port, a_stbd = port - gamma, -stbd - gamma
                lift = cl(a_port) + cl(a_stbd)
                sp, ss = sin(a_port), sin(a_stbd)
                drag = (cd0 + cd90 * sp * sp) + (cd0 + cd90 * ss * ss)
                if rudders:  # held at zero: their angle of attack is -gamma
                    lift += rudders * cl(-gamma)
                    # sin(-gamma) squared is sin_g squared: the C library's sin is odd to the bit
                    drag += rudders * (cd0 + cd90 * sin_g * sin_g)
                lift_m += q_r * lift * cos_g
                drag_m += q_r * drag * sin_g
            side = rate * mid_r
            flow = sqrt(speed * speed + side * side)
            m_fins = (steady * lift_m + share1 * y1 + share2 * y2) - drag_m
            roll_accel = (m_fins + m_ext - damping * rate - damping_quad * rate * abs(rate)
                          - restoring * sin(roll)) / inertia
            return roll_accel, rate1 * flow * (lift_m - y1), rate2 * flow * (lift_m - y2)

        return accel

    def hold(self, roll_rad: float) -> None:
        """Held still from outside (divers): the fins still move, the hull does not."""
        self.roll_rad = roll_rad
        self.rate_rad_s = 0.0

    def current_accel(self, m_ext: float) -> float:
        """The roll acceleration now, by the integrator's own function (the same bits: tests/sim/test_plant.py)."""
        return self._accel(self.roll_rad, self.rate_rad_s, m_ext, self.port_rad, self.starboard_rad,
                           self.surge.speed_m_s, *self.lift_lag_n_m)[0]
