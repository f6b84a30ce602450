"""Coupled elevator mixer: port = +delta + trim, starboard = -delta + trim."""

from __future__ import annotations

__all__ = ["FinMixer"]

CUT_TOLERANCE_DEG = 1e-9  # (limit - trim) + trim may round above the limit


class FinMixer:
    """The coupled deflection and the pilot's pitch trim to port and starboard fins, each inside the limit."""

    def __init__(self, limit_deg: float, pitch_trim_deg: float = 0.0) -> None:
        if abs(pitch_trim_deg) >= limit_deg:
            raise ValueError("pitch trim must be smaller than the fin limit")
        self.limit_deg = limit_deg
        self.pitch_trim_deg = pitch_trim_deg

    @property
    def delta_limit_deg(self) -> float:
        """Largest |delta| that keeps both fins inside their limit."""
        return self.limit_deg - abs(self.pitch_trim_deg)

    def mix(self, delta_deg: float) -> tuple[float, float]:
        """(port_deg, starboard_deg), each clamped to +-limit."""
        lim, trim = self.limit_deg, self.pitch_trim_deg
        port, stbd = delta_deg + trim, trim - delta_deg  # each clamped as clamp_abs does, written out: every tick
        port = -lim if port < -lim else lim if port > lim else port
        return port, -lim if stbd < -lim else lim if stbd > lim else stbd

    def saturation(self, delta_deg: float) -> tuple[bool, bool]:
        """(positive, negative): `mix` cuts a fin at its limit that a larger, or a smaller, delta would move further
        (port goes with delta, starboard against it). A fin exactly at its limit is not cut: a controller held
        to `delta_limit_deg` with the configured trim never saturates the mix, within rounding."""
        lim = self.limit_deg + CUT_TOLERANCE_DEG
        port = delta_deg + self.pitch_trim_deg
        stbd = self.pitch_trim_deg - delta_deg
        return port > lim or stbd < -lim, port < -lim or stbd > lim

    @staticmethod
    def delta_of(port_deg: float, starboard_deg: float) -> float:
        """The coupled deflection a pair of fin angles represents."""
        return 0.5 * (port_deg - starboard_deg)
