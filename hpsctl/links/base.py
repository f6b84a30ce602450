"""The one link interface: every transport, and the simulator, implement it."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum
from typing import Protocol


class LinkState(str, Enum):
    CONNECTING = "connecting"
    UP = "up"
    LOST = "lost"


@dataclass(frozen=True)
class LinkEvent:
    """Something the log and the dashboard should hear about.

    kind: "lost" (the board went away), "up" (connected; `outage_s` is set
    when this ends an outage), or "info".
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
