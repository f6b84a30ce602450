"""GPS fixes from NMEA 0183 text, and how the log records them. Pure (the serial port is gps_reader's).

Sentences are parsed by pynmea2 (the `gps` extra) with their checksums
required. A GGA with a fix quality of 1 or more, or an RMC with status A,
gives a fix; the two sentences of one epoch (same UTC time) give one.
Sentences of other types are ignored; a line that is not a well-formed
sentence, or whose checksum is wrong, is counted as bad and skipped.

A fix is logged as an `event` row at the tick it arrived, so replay, which
acts only on the events it knows, still reproduces every command:

    gps fix 47.6532870 -122.3016340 q 1 sats 8 hdop 0.9 utc 18:30:01.000 GGA
"""

from __future__ import annotations

import datetime as dt
import math
import re
from dataclasses import dataclass
from typing import Any, NamedTuple

from hpsctl.core.errors import HpsctlError, install_command

__all__ = [
    "EVENT_PREFIX",
    "GPS_EXTRA",
    "GpsFix",
    "NmeaCounts",
    "NmeaParser",
    "gps_event",
    "gps_from_event",
    "local_m",
    "path_length_m",
    "pynmea2_or_hint",
]

GPS_EXTRA = f"{install_command('gps')} in hpsctl's checkout (pynmea2)"
EVENT_PREFIX = "gps fix "
_EVENT = re.compile(r"^gps fix (-?\d+\.\d+) (-?\d+\.\d+) q (\d+) sats (\d+|-) hdop (\d+\.\d+|-) utc (\S+) (\w+)$")


class GpsFix(NamedTuple):
    """One position from a GGA or RMC sentence, with the receiver's quality, satellites, HDOP and UTC."""
    lat_deg: float
    lon_deg: float
    quality: int  # GGA's fix quality (1 GPS, 2 DGPS, ...); RMC gives none: 1
    sats: int | None
    hdop: float | None
    utc: str  # hh:mm:ss.sss, as the receiver gave it
    sentence: str  # GGA or RMC


def gps_event(fix: GpsFix) -> str:
    """The fix as the log's event text (`gps_from_event` reads it back)."""
    sats = "-" if fix.sats is None else str(fix.sats)
    hdop = "-" if fix.hdop is None else f"{fix.hdop:.1f}"
    return (f"{EVENT_PREFIX}{fix.lat_deg:.7f} {fix.lon_deg:.7f} q {fix.quality} sats {sats} hdop {hdop} "
            f"utc {fix.utc} {fix.sentence}")


def gps_from_event(text: str) -> GpsFix | None:
    """A logged fix back; None for any other event."""
    if not text.startswith(EVENT_PREFIX):
        return None
    m = _EVENT.match(text)
    if m is None:
        return None
    lat, lon, q, sats, hdop, utc, sentence = m.groups()
    return GpsFix(float(lat), float(lon), int(q), None if sats == "-" else int(sats),
                  None if hdop == "-" else float(hdop), utc, sentence)


def pynmea2_or_hint() -> Any:
    """pynmea2, or one line saying which extra to install."""
    try:
        import pynmea2
    except ImportError:
        raise HpsctlError(f"--gps needs pynmea2, which is not installed: {GPS_EXTRA}") from None
    return pynmea2


@dataclass
class NmeaCounts:
    """What a GPS stream held so far: sentences, fixes, sentences without a fix, bad lines, other types."""
    sentences: int = 0  # well-formed, checksum right
    fixes: int = 0
    no_fix: int = 0  # well-formed, but the receiver has no position yet
    bad: int = 0  # not a sentence, or a wrong checksum: skipped
    ignored: int = 0  # other sentence types (GSV, GSA, VTG, ...)


def _number(value: Any) -> float | None:
    try:
        x = float(value)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


class NmeaParser:
    """NMEA lines in, fixes out; counts what it could not use."""

    def __init__(self) -> None:
        self._nmea = pynmea2_or_hint()
        self.counts = NmeaCounts()
        self.last_bad = ""  # the last bad line's reason, for the summary
        self._last_utc: str | None = None

    def feed(self, line: str) -> GpsFix | None:
        """One line from the receiver: its fix, or None (counted in `counts` either way)."""
        text = line.strip()
        if not text:
            return None
        nmea, counts = self._nmea, self.counts
        try:
            msg = nmea.parse(text, check=True)
        except nmea.SentenceTypeError:
            counts.ignored += 1
            return None
        except (nmea.ParseError, ValueError) as e:  # ChecksumError is a ParseError
            counts.bad += 1
            self.last_bad = f"{text[:40]!r}: {e.args[0][0] if e.args and isinstance(e.args[0], tuple) else e}"
            return None
        counts.sentences += 1
        kind = getattr(msg, "sentence_type", "")
        if kind not in ("GGA", "RMC"):
            counts.ignored += 1
            return None
        try:
            fix = self._fix(msg, kind)
        except (ValueError, TypeError, AttributeError) as e:  # well-formed, but a field is not what it says
            counts.bad += 1
            self.last_bad = f"{text[:40]!r}: {e}"
            return None
        if fix is None:
            counts.no_fix += 1
            return None
        if fix.utc == self._last_utc:  # the other sentence of the same epoch
            return None
        self._last_utc = fix.utc
        counts.fixes += 1
        return fix

    @staticmethod
    def _fix(msg: Any, kind: str) -> GpsFix | None:
        if kind == "GGA":
            quality = msg.gps_qual
            if not isinstance(quality, int) or quality < 1:
                return None
            sats = _number(msg.num_sats)
            hdop = _number(msg.horizontal_dil)
            sats_n: int | None = int(sats) if sats is not None else None
        else:
            if msg.status != "A":
                return None
            quality, sats_n, hdop = 1, None, None
        stamp = msg.timestamp
        if not isinstance(stamp, dt.time):
            raise ValueError(f"time {stamp!r} is not hhmmss")
        lat, lon = round(float(msg.latitude), 7), round(float(msg.longitude), 7)  # 1 cm: what the log keeps
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0) or not (msg.lat_dir and msg.lon_dir):
            raise ValueError(f"position {msg.lat} {msg.lat_dir} {msg.lon} {msg.lon_dir} is not one")
        return GpsFix(lat, lon, quality, sats_n, hdop, stamp.strftime("%H:%M:%S.%f")[:-3], kind)


EARTH_RADIUS_M = 6_371_000.0  # mean; over a pool the sphere is exact enough


def local_m(fixes: list[GpsFix]) -> tuple[list[float], list[float]]:
    """(north, east) of each fix from the first, in metres (an equirectangular projection)."""
    if not fixes:
        return [], []
    lat0, lon0 = math.radians(fixes[0].lat_deg), math.radians(fixes[0].lon_deg)
    c = math.cos(lat0)
    north = [EARTH_RADIUS_M * (math.radians(f.lat_deg) - lat0) for f in fixes]
    east = [EARTH_RADIUS_M * c * (math.radians(f.lon_deg) - lon0) for f in fixes]
    return north, east


def path_length_m(fixes: list[GpsFix]) -> float:
    """The length of the path through `fixes`, in metres on the local plane of the first."""
    north, east = local_m(fixes)
    return sum(math.hypot(north[i + 1] - north[i], east[i + 1] - east[i]) for i in range(len(fixes) - 1))
