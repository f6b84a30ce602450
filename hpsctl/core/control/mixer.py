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
        return self.mix_cut(delta_deg)[:2]

    def saturation(self, delta_deg: float) -> tuple[bool, bool]:
        """(positive, negative): `mix` cuts a fin at its limit that a larger, or a smaller, delta would move further
        (port goes with delta, starboard against it). A fin exactly at its limit is not cut: a controller held
        to `delta_limit_deg` with the configured trim never saturates the mix, within rounding."""
        return self.mix_cut(delta_deg)[2:]

    def mix_cut(self, delta_deg: float) -> tuple[float, float, bool, bool]:
        """`mix` and `saturation` in one call, as the station's tick takes them: (port, starboard, positive,
        negative)."""
        lim, trim = self.limit_deg, self.pitch_trim_deg
        port, stbd = delta_deg + trim, trim - delta_deg
        cut = lim + CUT_TOLERANCE_DEG
        positive, negative = port > cut or stbd < -cut, port < -cut or stbd > cut
        # each clamped as clamp_abs does, written out: every tick
        return (-lim if port < -lim else lim if port > lim else port, -lim if stbd < -lim else lim if stbd > lim
                else stbd, positive, negative)

    @staticmethod
    def delta_of(port_deg: float, starboard_deg: float) -> float:
        """The coupled deflection a pair of fin angles represents."""
        return 0.5 * (port_deg - starboard_deg)
