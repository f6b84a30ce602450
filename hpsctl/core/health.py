"""Link health, the same for every link: rates, loss, errors, round trips, outages."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

from hpsctl.core import kernel
from hpsctl.core.screen import FORGED_KINDS

__all__ = ["HealthSnapshot", "LinkHealth", "SampleSequence", "percentile"]

_WINDOW = 256
_HALF = 128
_SEEN, _MISSING = 1, 2  # window marks; a fresh bytearray's 0 means not yet known


class SampleSequence:
    """Classifies IMU sample counters (u8) as new, duplicate or late.

    Gaps count as lost; a late arrival of a sample counted lost moves it
    from `lost` to `reordered`. Gaps longer than half the counter range are
    measured with the board timestamps instead, which do not alias.

    `classify` and `reset` are _kernel.c's Sequence where the install built it (core.kernel), else
    `_PythonSequence`'s: the same answers and counts (tests/core/test_station_kernel.py). Every sample is
    classified: the kernel's bound method is called with no Python frame between.
    """

    __slots__ = ("_impl", "classify", "reset")

    def __init__(self) -> None:
        impl = _PythonSequence() if kernel.compiled is None else kernel.compiled.Sequence()
        self._impl = impl
        self.classify: Callable[[int, int, float], str] = impl.classify
        self.reset: Callable[[], None] = impl.reset

    @property
    def lost(self) -> int:
        """Samples missing from the counters (a late one moves to `reordered`)."""
        return self._impl.lost

    @property
    def duplicates(self) -> int:
        """Samples seen twice."""
        return self._impl.duplicates

    @property
    def reordered(self) -> int:
        """Samples that came after a later one."""
        return self._impl.reordered


class _PythonSequence:
    """SampleSequence in Python, where `_kernel.c` was not built."""

    def __init__(self) -> None:
        self.lost = 0
        self.duplicates = 0
        self.reordered = 0
        self.reset()

    def reset(self) -> None:
        """Forget the window (board rebooted): the next sample starts afresh."""
        self._newest: int | None = None
        self._newest_t = 0
        self._seen = bytearray(_WINDOW)

    def classify(self, seq: int, t_us: int, period_us: float) -> str:
        """'new', 'duplicate' or 'late'; only 'new' samples feed the estimator."""
        newest = self._newest
        if newest is None:
            self._accept(seq, t_us)
            return "new"
        dt = (t_us - self._newest_t) & 0xFFFFFFFF
        if dt < 0x80000000 and dt > period_us * (_HALF - 1):
            self.lost += max(0, round(dt / period_us) - 1)
            self._seen = bytearray(_WINDOW)
            self._accept(seq, t_us)
            return "new"
        d = (seq - newest) & 0xFF
        if d == 0:
            self.duplicates += 1
            return "duplicate"
        if d < _HALF:
            seen = self._seen
            for k in range(1, d):
                seen[(newest + k) & 0xFF] = _MISSING
            self.lost += d - 1
            self._accept(seq, t_us)
            return "new"
        mark = self._seen[seq]
        if mark == _SEEN:
            self.duplicates += 1
            return "duplicate"
        if mark == _MISSING:
            self.lost -= 1
        self._seen[seq] = _SEEN
        self.reordered += 1
        return "late"

    def _accept(self, seq: int, t_us: int) -> None:
        self._newest = seq
        self._newest_t = t_us
        self._seen[seq] = _SEEN


def percentile(values: list[float] | deque[float], q: float) -> float | None:
    """Nearest-rank percentile, or None without data."""
    if not values:
        return None
    ordered = sorted(values)
    k = max(0, min(len(ordered) - 1, round(q / 100.0 * (len(ordered) - 1))))
    return ordered[k]


@dataclass(frozen=True, slots=True, kw_only=True)
class HealthSnapshot:
    """LinkHealth at one moment, for another thread to read: LinkHealth itself belongs to the loop's thread."""

    t_s: float
    frames_per_s: float
    loss_pct: float
    lost_samples: int
    crc_errors: int
    unauthenticated: int
    rtt_p50_ms: float | None
    rtt_p99_ms: float | None
    last_frame_s: float | None
    reconnects: int
    outages_s: tuple[float, ...]
    duplicates: int
    reordered: int
    forged: int = 0
    dropped: int = 0


@dataclass
class LinkHealth:
    """Counters the loop's thread updates; other threads read its `snapshot`s, never this."""

    frames: int = 0
    samples: int = 0
    crc_errors: int = 0
    malformed: int = 0
    unauthenticated: int = 0  # board frames whose tag did not verify (or was missing): ignored
    bad_hellos: int = 0  # HELLOs that cannot be this board's (another version, an unknown IMU): ignored
    implausible_time: int = 0  # samples whose board time went far back or ran ahead of the host's
    board_sessions: int = 0  # boots of the board seen in this run
    resyncs: int = 0
    reconnects: int = 0
    outages_s: list[float] = field(default_factory=list)
    last_frame_s: float | None = None
    sequence: SampleSequence = field(default_factory=SampleSequence)
    rtt_ms: deque[float] = field(default_factory=lambda: deque(maxlen=2000))
    # Frames the link's screen dropped before the loop (core.screen.DROP_KINDS), as the loop last copied them:
    # never in `frames`, so a flood does not show as traffic.
    screened: dict[str, int] = field(default_factory=dict)
    _recent: deque[float] = field(default_factory=deque)

    def on_frame(self, t_s: float) -> None:
        """A board frame arrived at `t_s`: counted, and kept for the last second's rate."""
        self.frames += 1
        self.last_frame_s = t_s
        recent = self._recent
        recent.append(t_s)
        while recent[0] < t_s - 1.0:
            recent.popleft()

    def frames_per_s(self, now_s: float) -> float:
        """Board frames in the second before `now_s`."""
        recent = self._recent
        while recent and recent[0] < now_s - 1.0:
            recent.popleft()
        return float(len(recent))

    def snapshot(self, now_s: float) -> HealthSnapshot:
        """The link's health at `now_s`, frozen, for another thread (the dashboard) to read."""
        return HealthSnapshot(t_s=now_s, frames_per_s=self.frames_per_s(now_s), loss_pct=self.loss_pct,
                              lost_samples=self.sequence.lost,
                              crc_errors=self.crc_errors + self.screened.get("crc", 0),
                              unauthenticated=self.unauthenticated, rtt_p50_ms=percentile(self.rtt_ms, 50),
                              rtt_p99_ms=percentile(self.rtt_ms, 99), last_frame_s=self.last_frame_s,
                              reconnects=self.reconnects, outages_s=tuple(self.outages_s),
                              duplicates=self.sequence.duplicates, reordered=self.sequence.reordered,
                              forged=self.forged, dropped=self.dropped)

    @property
    def forged(self) -> int:
        """Frames that claimed to be the board's and were refused before the loop: a tag that does not verify,
        or board time too old to check it for (a replay, or a forgery)."""
        return sum(self.screened.get(k, 0) for k in FORGED_KINDS)

    @property
    def dropped(self) -> int:
        """Frames dropped before the loop for their number, not their content: rate limits, a full inbox."""
        return sum(self.screened.get(k, 0) for k in ("rate_limited", "inbox_full"))

    @property
    def lost_samples(self) -> int:
        """IMU samples the sequence numbers say never arrived."""
        return self.sequence.lost

    @property
    def loss_pct(self) -> float:
        """100 * lost / (received + lost); late samples were received, though not used."""
        lost = self.sequence.lost
        total = self.samples + self.sequence.reordered + lost
        return 100.0 * lost / total if total else 0.0

    def summary(self, now_s: float) -> dict[str, float | int | list[float] | dict[str, int] | None]:
        """The link's figures for the run's summary and `--json`."""
        return {
            "frames": self.frames,
            "frames_per_s": self.frames_per_s(now_s),
            "lost_samples": self.sequence.lost,
            "loss_pct": round(self.loss_pct, 3),
            "crc_errors": self.crc_errors + self.screened.get("crc", 0),
            "malformed_frames": self.malformed + self.screened.get("malformed", 0),
            "forged_frames": self.forged,
            "dropped_frames": self.dropped,
            "dropped_by_kind": {k: n for k, n in self.screened.items() if n and k not in ("crc", "malformed")},
            "unauthenticated_frames": self.unauthenticated,
            "implausible_time_samples": self.implausible_time,
            "bad_hellos": self.bad_hellos,
            "board_sessions": self.board_sessions,
            "resyncs": self.resyncs,
            "duplicates": self.sequence.duplicates,
            "reordered": self.sequence.reordered,
            "rtt_p50_ms": percentile(self.rtt_ms, 50),
            "rtt_p99_ms": percentile(self.rtt_ms, 99),
            "since_last_frame_s": None if self.last_frame_s is None else now_s - self.last_frame_s,
            "reconnects": self.reconnects,
            "outages_s": [round(x, 3) for x in self.outages_s],
        }
