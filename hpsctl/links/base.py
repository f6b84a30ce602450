"""The one link interface: every transport, and the simulator, implement it."""

from __future__ import annotations

from enum import Enum
from typing import Protocol


class LinkState(str, Enum):
    CONNECTING = "connecting"
    UP = "up"
    LOST = "lost"


class Link(Protocol):
    """Moves bare protocol frames; stream links COBS-frame them on the wire.

    `poll` never blocks: it returns the frames that arrived since the last
    call, in arrival order. `send` never blocks the loop either: a link that
    is down drops the frame (the board's failsafe covers the gap).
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
    def state(self) -> LinkState: ...

    def open(self) -> None: ...

    def close(self) -> None: ...

    def poll(self) -> list[bytes]: ...

    def send(self, frame: bytes) -> None: ...

    def take_events(self) -> list[str]:
        """Link events (lost, reconnected ...) since the last call, for the log."""
        ...
