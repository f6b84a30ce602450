"""The fins' lift lags their deflection: the deflection that makes the lift a controller asks for.

A fin's circulatory lift follows its angle of attack through Wagner's function, R. T. Jones's two terms
(core.fin_lift): W(s) = 1 - sum a_i s / (s + w_i), w_i = b_i 2 v / c. At 0.5 m/s its slow term (16.5 % of the
lift) builds over 5.4 s. A loop with integral action that has taken out a torque step, or a fast roll, keeps
gaining lift for seconds after its fins stopped moving: its integrator learned a trim against lift still
building, and the hull drifts past level once the deadband lets go (docs/control.md).

The angle of attack is the deflection less the inflow a roll rate makes (p r / v at each strip), and it is that
whole quasi-steady lift q = delta - (k / v) p that lags, k = lift_damping_arm_m (1.12 m: all four fins damp, two
steer). `LiftLagInverse` keeps the lag's states as the plant's would be for the deflections it sent and the rate
it measured, and adds the lift still building, sum a_i (q - y_i) = (1 - W) q, to the controller's deflection d:

    u = d + F(s) (1 - W(s)) q,   q = u - (k / v) p,   y_i' = w_i (q - y_i)

With F = 1 that is W^-1 exactly, W q = d - (k / v) p: the quasi-steady fins. But W^-1 doubles the gain at high
frequency (1 / (1 - sum a_i)), and the pedal ripple at 2 Hz would take twice the fin; F = w_b / (s + w_b), a
first-order low-pass at `bandwidth_hz`, keeps the correction to the lift's slow building. |F (1 - W)| < 1, so
the correction's own loop is stable at any bandwidth (the small-gain theorem). The states follow the deflection
actually sent (after the limit), so a cut command does not wind them up; a cut is reported, and the rate PID's
integrator does not charge that way.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from operator import add, mul

from hpsctl.core.fin_lift import WagnerLag

__all__ = ["LiftLagInverse"]


class LiftLagInverse:
    """delta = the controller's deflection plus the lift still building, at a water speed (deg, deg/s).

    `lags` are Wagner's terms (share, rate per m/s of flow); `damping_arm_m` the fins' lift damping over their
    control moment, times the speed; `limit_deg` the largest deflection sent; `bandwidth_hz` F's corner (0: the
    exact inverse).
    """

    def __init__(self, lags: Sequence[WagnerLag], *, speed_m_s: float, dt_s: float, limit_deg: float,
                 damping_arm_m: float, bandwidth_hz: float = 0.0) -> None:
        self.lags = tuple(lag for lag in lags if lag.share > 0.0)
        self._shares = tuple(lag.share for lag in self.lags)
        self.steady_share = 1.0 - sum(lag.share for lag in self.lags)
        self.damping_arm_m = damping_arm_m
        self.dt_s = dt_s
        self.limit_deg = limit_deg
        # F's exact zero-order-hold step: 0 is no filter (the algebraic inverse)
        self._band = 0.0 if bandwidth_hz <= 0.0 else 1.0 - math.exp(-2.0 * math.pi * bandwidth_hz * dt_s)
        self.speed_m_s = speed_m_s
        self._keep: tuple[float, ...] = ()
        self.states_deg = [0.0] * len(self.lags)
        self.building_deg = 0.0
        self.cut = (False, False)
        self.set_speed(speed_m_s)

    def set_speed(self, speed_m_s: float) -> None:
        """The lag's rates at a new water speed (w_i grows with v). The states are lift in degrees of deflection
        at the old speed; the plant's lag holds moments, and a degree's moment grows with v^2: rescaled with it."""
        v = max(speed_m_s, 1e-3)
        ratio = (self.speed_m_s / v) ** 2
        self.states_deg = [y * ratio for y in self.states_deg]
        self.building_deg *= ratio
        self.speed_m_s = v
        # the exact zero-order-hold update of y' = w (q - y) over one tick: y += (1 - e^(-w dt)) (q - y)
        self._keep = tuple(1.0 - math.exp(-lag.rate_per_m * v * self.dt_s) for lag in self.lags)

    def reset(self, delta_deg: float, rate_dps: float = 0.0) -> None:
        """Settled at `delta_deg` and this roll rate: the lift has caught up with the fins the board holds, so the
        next command for `delta_deg` is `delta_deg` (a bumpless re-engage)."""
        settled = delta_deg - self.damping_arm_m / self.speed_m_s * rate_dps
        self.states_deg = [settled] * len(self.lags)
        self.building_deg = 0.0
        self.cut = (False, False)

    def command(self, wanted_deg: float, rate_dps: float) -> float:
        """The deflection to send for the controller's `wanted_deg` at the measured roll rate; a tick on."""
        inflow = self.damping_arm_m / self.speed_m_s * rate_dps
        states, shares, band = self.states_deg, self._shares, self._band
        if band == 0.0:  # W^-1: s0 q + sum a_i y_i = d - inflow, solved for q
            raw = (wanted_deg - inflow - sum(map(mul, shares, states))) / self.steady_share + inflow
        else:
            raw = wanted_deg + self.building_deg
        limit = self.limit_deg
        sent = -limit if raw < -limit else limit if raw > limit else raw  # clamp_abs, written out
        self.cut = (raw > sent, raw < sent)
        q = sent - inflow
        gaps = [q - y for y in states]
        # C-level sums and products, a tick: three generators a tick were a fifth of the cascade's cost
        self.building_deg += band * (sum(map(mul, shares, gaps)) - self.building_deg)
        self.states_deg = list(map(add, states, map(mul, self._keep, gaps)))
        return sent
