"""Gain scheduling on water speed: fin authority grows with v^2, so the inner-loop gains are scaled by
(v_ref / v)^2, clamped, as ArduPilot's fixed-wing roll controller does with airspeed."""

from __future__ import annotations

from hpsctl.core.config import ControlConfig
from hpsctl.core.limits import clamp


def gain_scale(control: ControlConfig, speed_m_s: float) -> float:
    """The inner-loop gain multiplier at `speed_m_s` (m/s); 1 without speed scheduling."""
    if not control.speed_scheduling:
        return 1.0
    scale = (control.reference_speed_m_s / max(speed_m_s, 1e-3)) ** 2
    return clamp(scale, control.schedule_min, control.schedule_max)
