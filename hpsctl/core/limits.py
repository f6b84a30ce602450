"""Keeping a value inside its limits: one way, everywhere (fins, gains, speeds, counts)."""

from __future__ import annotations

__all__ = ["clamp", "clamp_abs"]


def clamp(x: float, lo: float, hi: float) -> float:
    """`x` limited to [lo, hi] (lo <= hi); a NaN stays NaN, for the caller's own check to catch."""
    return lo if x < lo else hi if x > hi else x


def clamp_abs(x: float, limit: float) -> float:
    """`x` limited to [-limit, +limit] (limit >= 0)."""
    return -limit if x < -limit else limit if x > limit else x
