"""A fin's lift slope: what turns a deflection into lift, for the controller's model and the simulator alike."""

from __future__ import annotations

import math

from hpsctl.core.config import FinConfig

__all__ = ["helmbold_lift_slope", "lift_slope_per_rad"]


def helmbold_lift_slope(aspect_ratio: float) -> float:
    """dC_L/d(alpha) per rad for a low-aspect-ratio wing (Helmbold's equation)."""
    return 2.0 * math.pi * aspect_ratio / (2.0 + math.sqrt(aspect_ratio ** 2 + 4.0))


def lift_slope_per_rad(fins: FinConfig) -> float:
    """The configured slope, or (0 configured) Helmbold's estimate from the fin's span and chord."""
    return fins.lift_slope_per_rad or helmbold_lift_slope(fins.span_m / fins.chord_m)
