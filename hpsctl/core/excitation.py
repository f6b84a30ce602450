"""Fin excitation for identification: a doublet train, a chirp or a PRBS, as a pure function of time.

`hpsctl run --excite chirp:0.2-5Hz:8deg:60s` adds one of these to the
controller's coupled fin command (or sends it alone with --open-loop), so
that `hpsctl identify --test fin` can fit the fins' effectiveness, the roll
damping at speed and the loop delay from the response. The value depends on
the time since the excitation started and on the spec alone (a PRBS on its
seed too), so a replay of the log computes the very same commands.

Spec: the kind, then any of a band (`2Hz` or `0.1-3Hz`), an amplitude
(`8deg`), a duration (`60s`) and, for prbs, `seed=N`, separated by colons.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass
from enum import Enum

from hpsctl.core.errors import HpsctlError

__all__ = ["Excitation", "ExcitationKind", "ExcitationSignal", "parse_excitation"]

KINDS_TEXT = "doublet, chirp or prbs"
EXAMPLE = "chirp:0.2-5Hz:8deg:60s"
MAX_BAND_HZ = 20.0
MAX_DURATION_S = 3600.0


class ExcitationKind(str, Enum):
    """The shape of a `run --excite` signal."""
    DOUBLET = "doublet"  # +A for half a period, -A for the next half, then rest for two periods; repeated
    CHIRP = "chirp"  # a sine sweeping the band, its frequency rising exponentially (equal time per octave)
    PRBS = "prbs"  # a random binary sequence of +-A, one bit every 1 / (2 f_hi), seeded


DEFAULT_BAND_HZ = {ExcitationKind.DOUBLET: (1.0, 1.0), ExcitationKind.CHIRP: (0.2, 5.0),
                   ExcitationKind.PRBS: (0.1, 3.0)}


@dataclass(frozen=True)
class Excitation:
    """A `run --excite` spec: its kind, amplitude, band, length and seed, as the log records it."""
    kind: ExcitationKind
    amplitude_deg: float
    f_lo_hz: float
    f_hi_hz: float
    duration_s: float
    seed: int = 0

    @property
    def spec(self) -> str:
        """The spec that parses back into this excitation (the log records it)."""
        band = f"{self.f_lo_hz:g}Hz" if self.f_lo_hz == self.f_hi_hz else f"{self.f_lo_hz:g}-{self.f_hi_hz:g}Hz"
        seed = f":seed={self.seed}" if self.kind is ExcitationKind.PRBS else ""
        return f"{self.kind.value}:{band}:{self.amplitude_deg:g}deg:{self.duration_s:g}s{seed}"

    def clamped(self, limit_deg: float) -> Excitation:
        """Held to the fins' command limit: more would drive them into the stall."""
        if self.amplitude_deg <= limit_deg:
            return self
        return Excitation(self.kind, limit_deg, self.f_lo_hz, self.f_hi_hz, self.duration_s, self.seed)

    def signal(self) -> ExcitationSignal:
        """The signal this spec describes, to be sampled at times since it started."""
        return ExcitationSignal(self)


class ExcitationSignal:
    """The excitation's value (deg of coupled deflection) at a time since it started; 0 outside it."""

    def __init__(self, excitation: Excitation) -> None:
        self.excitation = excitation
        e = excitation
        self._bit_s = 0.5 / e.f_hi_hz
        n_bits = math.ceil(e.duration_s / self._bit_s) + 1
        rng = random.Random(e.seed)
        self._bits = [1.0 if rng.getrandbits(1) else -1.0 for _ in range(n_bits)]

    def value_deg(self, t_s: float) -> float:
        """The coupled deflection (deg) at `t_s` since the excitation started; 0 outside its duration."""
        e = self.excitation
        if not 0.0 <= t_s < e.duration_s:
            return 0.0
        a = e.amplitude_deg
        if e.kind is ExcitationKind.CHIRP:
            f0, f1 = e.f_lo_hz, e.f_hi_hz
            if f1 == f0:
                phase = 2 * math.pi * f0 * t_s
            else:
                k = math.log(f1 / f0) / e.duration_s
                phase = 2 * math.pi * f0 * (math.exp(k * t_s) - 1.0) / k
            return a * math.sin(phase)
        if e.kind is ExcitationKind.PRBS:
            return a * self._bits[int(t_s / self._bit_s)]
        period = 1.0 / e.f_lo_hz
        into = t_s % (3.0 * period)  # the doublet, then two periods of rest for the free response
        return a if into < 0.5 * period else -a if into < period else 0.0


def _bad(spec: str, what: str) -> HpsctlError:
    return HpsctlError(f"--excite {spec!r}: {what} (e.g. --excite {EXAMPLE}; kinds: {KINDS_TEXT})")


def _number(text: str, spec: str, what: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise _bad(spec, f"{text!r} is not a number ({what})") from None
    if not math.isfinite(x) or x <= 0:
        raise _bad(spec, f"the {what} must be a positive number")
    return x


def parse_excitation(spec: str) -> Excitation:
    """`kind[:band][:amplitude][:duration][:seed=N]`, or one line saying what is wrong and how to write it."""
    parts = [x.strip() for x in spec.strip().split(":")]
    try:
        kind = ExcitationKind(parts[0].lower())
    except ValueError:
        raise _bad(spec, f"unknown kind {parts[0]!r}") from None
    lo, hi = DEFAULT_BAND_HZ[kind]
    amplitude, duration, seed = 5.0, 60.0, 0
    for part in parts[1:]:
        low = part.lower()
        if low.startswith("seed="):
            if kind is not ExcitationKind.PRBS:
                raise _bad(spec, "a seed goes with prbs only")
            try:
                seed = int(low[5:])
            except ValueError:
                raise _bad(spec, f"{part!r}: the seed must be a whole number") from None
        elif low.endswith("hz"):
            band = low[:-2].split("-")
            if len(band) > 2:
                raise _bad(spec, f"{part!r}: a band is one frequency or two, like 0.1-3Hz")
            lo, hi = (_number(b, spec, "band, Hz") for b in (band[0], band[-1]))
            if lo > hi or hi > MAX_BAND_HZ:
                raise _bad(spec, f"{part!r}: the band must rise, up to {MAX_BAND_HZ:g} Hz")
        elif low.endswith("deg"):
            amplitude = _number(low[:-3], spec, "amplitude, deg")
        elif low.endswith("s"):
            duration = _number(low[:-1], spec, "duration, s")
            if duration > MAX_DURATION_S:
                raise _bad(spec, f"{part!r}: at most {MAX_DURATION_S:g} s")
        else:
            raise _bad(spec, f"{part!r} is not a band (Hz), an amplitude (deg), a duration (s) or seed=N")
    if kind is ExcitationKind.DOUBLET and lo != hi:
        raise _bad(spec, "a doublet has one frequency (its pulse pair lasts one period), like 1Hz")
    return Excitation(kind, amplitude, lo, hi, duration, seed)
