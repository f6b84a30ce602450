"""A link whose reads happen on a reader thread, after pyserial's serial.threaded.

The transport subclass opens, reads and writes; this base owns the thread,
the inbox the loop polls, the up/lost state, reconnecting and outage timing.
A read or write error marks the link lost; the thread then tries to connect
again every `retry_s` until it succeeds or the link is closed.
"""

from __future__ import annotations

import contextlib
import threading
import time

from hpsctl.core.errors import HpsctlError
from hpsctl.links.base import LinkState, Mailbox


class LinkLost(Exception):
    """The transport is gone (unplugged, closed, unreachable)."""


class ThreadedLink(Mailbox):
    name = "threaded"
    description = ""

    def __init__(self, retry_s: float = 0.1, silence_lost_s: float | None = None) -> None:
        super().__init__()
        self.retry_s = retry_s
        self.silence_lost_s = silence_lost_s
        self._state = LinkState.CONNECTING
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_rx = time.monotonic()

    # -- transport hooks ---------------------------------------------------------
    def _connect(self, first: bool) -> str | None:
        """Connect; return a description, or None to try again later.

        On the first attempt, raise HpsctlError for what the user must fix.
        """
        raise NotImplementedError

    def _receive(self) -> list[bytes]:
        """Bare frames read within about 50 ms; raise LinkLost or OSError when gone."""
        raise NotImplementedError

    def _transmit(self, frame: bytes) -> None:
        raise NotImplementedError

    def _disconnect(self) -> None:
        raise NotImplementedError

    @property
    def resyncs(self) -> int:
        return 0

    @property
    def max_frame_bytes(self) -> int:
        return 0  # a stream, or a datagram of up to MAX_DATAGRAM

    # -- the Link interface ------------------------------------------------------
    @property
    def state(self) -> LinkState:
        return self._state

    def open(self) -> None:
        described = self._connect(first=True)
        if described is None:
            raise HpsctlError(f"{self.name} link: could not connect")
        self._up(described)
        self._thread = threading.Thread(target=self._run, name=f"{self.name}-reader", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        with self._lock:
            if self._state == LinkState.UP:
                self._disconnect()
            self._state = LinkState.LOST

    def send(self, frame: bytes) -> None:
        # Under the lock that losing and reconnecting take (as pyserial's ReaderThread.write does): the
        # reader thread cannot close the port between the state check and the write.
        with self._lock:
            # A lost stream drops the frame (the board's failsafe covers the gap); a
            # datagram link keeps sending, which is how the host re-opens a session.
            if self._state != LinkState.UP and self.silence_lost_s is None:
                return
            try:
                self._transmit(frame)
                return
            except (LinkLost, OSError) as e:
                why = f"write failed: {e}"
        self._lost(why)  # outside: _lost takes the lock

    # -- internals ---------------------------------------------------------------
    def _up(self, described: str) -> None:
        self._last_rx = time.monotonic()
        self._state = LinkState.UP
        self.description = described
        self._announce_up(described)

    def _lost(self, why: str, disconnect: bool = True) -> None:
        with self._lock:
            if self._state != LinkState.UP:
                return
            self._state = LinkState.LOST
            if disconnect:
                with contextlib.suppress(OSError):
                    self._disconnect()
        self._announce_lost(f"link lost: {self.description} ({why})", since=self._last_rx)

    def _run(self) -> None:
        while not self._stop.is_set():
            if self._state != LinkState.UP and self.silence_lost_s is None:
                try:
                    described = self._connect(first=False)
                except (OSError, LinkLost, HpsctlError):
                    described = None
                if described is None:
                    self._stop.wait(self.retry_s)
                    continue
                with self._lock:
                    self._up(described)
            try:
                frames = self._receive()
            except (LinkLost, OSError) as e:
                self._lost(f"read failed: {e}")
                continue
            now = time.monotonic()
            if frames:
                self._last_rx = now
                stamp = self._now()
                self._inbox.extend((stamp, f) for f in frames)
                if self._state != LinkState.UP:
                    with self._lock:
                        self._up(self.description)
            elif (self.silence_lost_s is not None and self._state == LinkState.UP
                  and now - self._last_rx > self.silence_lost_s):
                self._lost(f"nothing received for {self.silence_lost_s:g} s", disconnect=False)
