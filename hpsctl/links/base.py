"""The one link interface: every transport, and the simulator, implement it."""

from __future__ import annotations

import abc
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum
from typing import Protocol, TypeVar

from hpsctl.core.screen import FrameScreen

__all__ = ["INBOX_MAX", "Link", "LinkEvent", "LinkState", "Mailbox", "Opens", "OwnedLink"]

INBOX_MAX = 512  # frames waiting for the loop; a fuller inbox drops its oldest (a flood, or a loop held up)


class LinkState(str, Enum):
    CONNECTING = "connecting"
    UP = "up"
    LOST = "lost"


@dataclass(frozen=True)
class LinkEvent:
    """Something the log and the dashboard should hear about.

    kind: "lost" (the board went away), "up" (connected; `outage_s` is set
    when this ends an outage), "failed" (the link's I/O thread died: the run
    ends on it), or "info".
    """

    kind: str
    text: str
    outage_s: float | None = None


class Link(Protocol):
    """Moves bare protocol frames; stream links COBS-frame them on the wire.

    `poll` never blocks: it returns (arrival time, frame) for the frames that
    arrived since the last call, in arrival order, the time on the loop's
    clock (`bind_clock`). `send` never blocks the loop either: a link that is
    down drops the frame (the board's failsafe covers the gap).
    """

    name: str
    description: str

    @property
    def resyncs(self) -> int:
        """Times the stream decoder threw bytes away to find the next frame."""
        ...

    @property
    def reconnects(self) -> int: ...

    @property
    def write_errors(self) -> int:
        """Frames the link could not send: refused by the OS's stack, or too long for the packet."""
        ...

    @property
    def max_frame_bytes(self) -> int:
        """The largest frame one packet from the board may carry (BLE: MTU - 3); 0: no limit."""
        ...

    @property
    def state(self) -> LinkState: ...

    def open(self) -> None: ...

    def close(self) -> None: ...


    def bind_clock(self, now: Callable[[], float]) -> None:
        """The loop's clock, for stamping arrivals; call before open()."""
        ...

    def poll(self) -> list[tuple[float, bytes]]: ...

    def send(self, frame: bytes) -> None: ...

    def take_events(self) -> list[LinkEvent]:
        """Link events since the last call."""
        ...


class OwnedLink(Link, Protocol):
    """A link as its opener holds it: in a `with` block (`Opens`), closed however the block ends."""

    def __enter__(self) -> OwnedLink: ...

    def __exit__(self, *exc: object) -> None: ...


_Opened = TypeVar("_Opened", bound="Opens")


class Opens(abc.ABC):
    """A link in a `with` block, as pyserial's Serial and python-can's Bus are: opened on entry (and closed
    again if opening fails part way, which may have started a thread), closed on exit."""

    @abc.abstractmethod
    def open(self) -> None: ...

    @abc.abstractmethod
    def close(self) -> None: ...

    def __enter__(self: _Opened) -> _Opened:
        try:
            self.open()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Mailbox:
    """The loop-facing half of a link whose I/O runs on another thread.

    That thread screens each arrival (`screen`: CRC, session and counter
    checks, tag, rate limits) and appends what passes, and events, to deques
    (appends and pops are thread-safe); the loop drains them with `poll` and
    `take_events`. The inbox is bounded: when it is full the oldest frame
    goes, counted as `inbox_full`.
    `_announce_up` and `_announce_lost` keep the connect/outage bookkeeping
    the same for every such link.
    """

    def __init__(self) -> None:
        self._inbox: deque[tuple[float, bytes]] = deque(maxlen=INBOX_MAX)
        self.screen = FrameScreen()
        # Clear while the loop computes a tick (the loop's to set and clear): a reader thread waits for it before
        # it reads, so that a flood's every datagram does not take the GIL from the tick (each read releases
        # the GIL and takes it back, preempting the loop's thread after the switch interval).
        self.loop_idle = threading.Event()
        self.loop_idle.set()
        self._events: deque[LinkEvent] = deque()
        self._now: Callable[[], float] = time.perf_counter
        self._lost_at: float | None = None
        self._reconnects = 0
        self._write_errors = 0  # counted on the one thread that writes (the I/O thread, or the loop's)

    @property
    def reconnects(self) -> int:
        return self._reconnects

    @property
    def write_errors(self) -> int:
        return self._write_errors

    def bind_clock(self, now: Callable[[], float]) -> None:
        self._now = now

    def poll(self) -> list[tuple[float, bytes]]:
        inbox = self._inbox
        out = []
        while inbox:
            out.append(inbox.popleft())
        return out

    def _arrive(self, stamp: float, frames: list[bytes], t_s: float, source: object = None) -> int:
        """Screen `frames` (arrived at `stamp` on the loop's clock, `t_s` on time.monotonic) into the inbox; how
        many passed."""
        screen, inbox = self.screen, self._inbox
        passed = 0
        for frame in frames:
            if not screen.admit(frame, t_s, source):
                continue
            if len(inbox) == INBOX_MAX:
                screen.drop("inbox_full", f"the loop had {INBOX_MAX} frames waiting: the oldest went")
            inbox.append((stamp, frame))
            passed += 1
        return passed

    def take_events(self) -> list[LinkEvent]:
        out = []
        while self._events:
            out.append(self._events.popleft())
        return out

    def _announce_up(self, described: str) -> None:
        if self._lost_at is None:
            self._events.append(LinkEvent("up", f"connected: {described}"))
            return
        outage = time.monotonic() - self._lost_at
        self._reconnects += 1
        self._events.append(LinkEvent("up", f"reconnected: {described} after {outage:.2f} s", outage))
        self._lost_at = None

    def _announce_lost(self, text: str, since: float | None = None) -> None:
        """`since`: when the board was last heard from (time.monotonic), if earlier than now: the outage
        counts from there, not from when its silence was noticed."""
        self._lost_at = time.monotonic() if since is None else since
        self._events.append(LinkEvent("lost", text))
