"""The coast-down test: the hull's drag from a glide with the pilot still.

With no thrust, m_eff v' = -k v^2 (k = 1/2 rho C_D A), so 1/v grows in a straight line:

    1/v(t) = 1/v0 + (k / m_eff) t

A glide alone fixes the ratio k / m_eff (its slope), never the two apart: a heavier hull with more drag
glides the same. The surge mass is therefore an input (vehicle, pilot and floodwater: core.surge); C_D A
follows from the slope, and its uncertainty from the fit's and the mass's. Two glides with a known mass
added between them (a neutrally buoyant weight, carried) would give both; see docs/identify.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

__all__ = ["CoastFit", "fit_coast"]


class CoastFit(NamedTuple):
    """A glide's fit: C_D A with its standard error, the deceleration slope, the first speed, the samples used."""
    drag_area_m2: float  # C_D A
    drag_area_se_m2: float  # its standard error from the fit alone
    deceleration_per_m: float  # k / m_eff, 1/m: the slope of 1/v against t
    speed0_m_s: float
    samples: int


def fit_coast(t_s: Sequence[float], speed_m_s: Sequence[float], *, surge_mass_kg: float,
              water_density_kg_m3: float) -> CoastFit:
    """C_D A from a glide's speeds (least squares of 1/v on t), given the surge mass."""
    pairs = [(t, 1.0 / v) for t, v in zip(t_s, speed_m_s, strict=True) if v > 0.05]
    n = len(pairs)
    if n < 3:
        raise ValueError(f"a coast fit needs at least 3 speeds above 0.05 m/s; the glide has {n}")
    mt = math.fsum(t for t, _ in pairs) / n
    my = math.fsum(y for _, y in pairs) / n
    sxx = math.fsum((t - mt) ** 2 for t, _ in pairs)
    if sxx <= 0.0:
        raise ValueError("a coast fit needs speeds at more than one time")
    slope = math.fsum((t - mt) * (y - my) for t, y in pairs) / sxx
    intercept = my - slope * mt
    resid = math.fsum((y - intercept - slope * t) ** 2 for t, y in pairs)
    se_slope = math.sqrt(resid / max(n - 2, 1) / sxx)
    to_area = 2.0 * surge_mass_kg / water_density_kg_m3
    return CoastFit(drag_area_m2=slope * to_area, drag_area_se_m2=se_slope * to_area, deceleration_per_m=slope,
                    speed0_m_s=1.0 / intercept if intercept > 0 else math.inf, samples=n)
