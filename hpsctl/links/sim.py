"""The simulated board behind an in-process byte link.

Frames cross as COBS bytes in both directions, exactly as over USB serial,
with optional one-way latency and frame loss. On the simulated clock the
board advances with the clock (deterministic for a seed); on the wall clock
a thread advances it in real time, sleeping until the board's next event (a
sample, a servo pulse, a STATUS: `SimBoard.next_event_s`) or until the host
sends it a frame, whichever comes first.
"""

from __future__ import annotations

import random
import threading
from collections import deque
from collections.abc import Callable

from hpsctl.core.protocol import ImuSample, Packetizer, cobs_frame
from hpsctl.links.base import LinkEvent, LinkState
from hpsctl.runtime.clock import Clock, SimClock
from hpsctl.sim.board import SimBoard


class SimLink:
    name = "sim"

    def __init__(self, board: SimBoard, clock: Clock, latency_s: float = 0.0,
                 loss: float = 0.0, seed: int = 0) -> None:
        self.board = board
        self.clock = clock
        self.latency_s = latency_s
        self.loss = loss
        self.description = f"simulated board ({board.scenario.name})"
        self._rng_up = random.Random(seed * 31 + 5)
        self._rng_down = random.Random(seed * 31 + 6)
        self._to_host: deque[tuple[float, bytes]] = deque()
        self._host_rx = Packetizer()
        self._board_rx = Packetizer()
        self._stop = threading.Event()
        self._wake = threading.Event()  # a host frame for the board: it may be due before its next event
        self._runner: threading.Thread | None = None
        self._state = LinkState.CONNECTING
        board.attach(self._from_board)

    @property
    def resyncs(self) -> int:
        return self._host_rx.resyncs

    @property
    def reconnects(self) -> int:
        return 0

    @property
    def write_errors(self) -> int:
        return 0

    @property
    def max_frame_bytes(self) -> int:
        return 0

    @property
    def state(self) -> LinkState:
        return self._state

    def open(self) -> None:
        if isinstance(self.clock, SimClock):
            self.clock.on_advance(self.board.advance_to)
        else:
            self._runner = threading.Thread(target=self._run, name="simboard", daemon=True)
            self._runner.start()
        self._state = LinkState.UP

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._runner is not None:
            self._runner.join(timeout=1.0)
        self._state = LinkState.LOST

    def _run(self) -> None:
        board, now, wake, stop = self.board, self.clock.now, self._wake, self._stop
        while not stop.is_set():
            wake.clear()  # before advancing: a frame delivered from here on wakes the wait below
            board.advance_to(now())
            wait = board.next_event_s() - now()
            if wait > 0:
                wake.wait(wait)

    def _from_board(self, frame: bytes, peer: object) -> None:
        if self.loss and self._rng_down.random() < self.loss:
            return
        self._to_host.append((self.board.t_s + self.latency_s, cobs_frame(frame)))

    def bind_clock(self, now: Callable[[], float]) -> None:
        """The simulated link always runs on the clock it was made with."""

    def poll(self) -> list[tuple[float, bytes]]:
        now = self.clock.now() + 1e-9
        queue = self._to_host
        out: list[tuple[float, bytes]] = []
        while queue and queue[0][0] <= now:
            at, chunk = queue.popleft()
            out.extend((at, f) for f in self._host_rx.feed(chunk))
        return out

    def send(self, frame: bytes) -> None:
        if self.loss and self._rng_up.random() < self.loss:
            return
        at = self.clock.now() + self.latency_s
        for f in self._board_rx.feed(cobs_frame(frame)):
            self.board.deliver(f, at)
        if self._runner is not None:
            self._wake.set()

    def take_events(self) -> list[LinkEvent]:
        return []

    def truth(self, sample: ImuSample) -> float | None:
        """True roll (deg) when `sample` was taken, if the board still remembers it."""
        got = self.board.truth.get(sample.seq)
        return got[1] if got is not None and got[0] == sample.t_us else None

    @property
    def true_roll_deg(self) -> float:
        return self.board.true_roll_deg
