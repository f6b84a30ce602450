"""The simulated board behind an in-process byte link.

Frames cross as they would over USB serial, with optional one-way latency
and frame loss. A frame COBS-framed and read back by a `Packetizer` whose
stream is clean (every chunk here ends at its delimiter) is the frame itself,
so a non-empty frame is handed over as it is; an empty one is what the stream
would make of it, a resync (docs/benchmarks.md, "The log's rows formatted
apart and the link's frames handed over"). On the simulated clock the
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

from hpsctl.core.imu import DEG
from hpsctl.core.pilot import PilotInput
from hpsctl.core.protocol import ImuSample, Packetizer, cobs_frame
from hpsctl.core.station import speed_input
from hpsctl.core.track import Pose
from hpsctl.links.base import LinkEvent, LinkState, Opens
from hpsctl.platform.clock import Clock, SimClock
from hpsctl.platform.threads import NamedThread
from hpsctl.sim.board import SimBoard

__all__ = ["SimLink"]


class SimLink(Opens):
    name = "sim"

    def __init__(self, board: SimBoard, clock: Clock, latency_s: float = 0.0,
                 loss: float = 0.0, seed: int = 0) -> None:
        self.board = board
        # the loop reads the true roll and speed at every tick: from the board's plant and surge, a call each
        # (the board's properties went through two and three); the board keeps both for its life
        self._plant, self._surge = board.plant, board.plant.surge
        self.clock = clock
        self.latency_s = latency_s
        self.loss = loss
        self.description = f"simulated board ({board.scenario.name})"
        self._rng_up = random.Random(seed * 31 + 5)
        self._rng_down = random.Random(seed * 31 + 6)
        self._to_host: deque[tuple[float, bytes]] = deque()
        self._host_rx = Packetizer()
        self._stop = threading.Event()
        self._wake = threading.Event()  # a host frame for the board: it may be due before its next event
        self._runner: threading.Thread | None = None
        self._pilot_yaw = 0.0  # the yaw the rudder was last set from
        self._pilot_speed_m_s = speed_input(board.config.vehicle.speed_m_s)  # the speed input at rest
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
            self._runner = NamedThread(target=self._run, name="simboard", daemon=True)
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
        self._to_host.append((self.board.t_s + self.latency_s, frame))

    def bind_clock(self, now: Callable[[], float]) -> None:
        """The simulated link always runs on the clock it was made with."""

    def poll(self) -> list[tuple[float, bytes]]:
        now = self.clock.now() + 1e-9
        queue = self._to_host
        out: list[tuple[float, bytes]] = []
        while queue and queue[0][0] <= now:
            item = queue.popleft()
            if item[1]:
                out.append(item)
            else:
                self._host_rx.feed(cobs_frame(item[1]))  # counted as the stream's garbage
        return out

    def send(self, frame: bytes) -> None:
        if self.loss and self._rng_up.random() < self.loss:
            return
        at = self.clock.now() + self.latency_s
        if frame:  # an empty frame is no frame on the wire: the board's stream drops it as garbage
            self.board.deliver(frame, at)
        if self._runner is not None:
            self._wake.set()

    def set_pilot(self, pilot: PilotInput) -> None:
        """What the pilot does to the simulated hull itself, beside what the station makes of it: the throttle as
        the power that holds its speed (the hull gets there at its surge time constant; fin lift goes with the
        speed's square), and the yaw stick as the rudder of the horizontal-plane model, full stick at the fins'
        usable limit. Until either first moves, the scenario's script pedals and steers. Called on the loop's
        thread, after `Station.set_pilot`."""
        board = self.board
        if pilot.speed_m_s != self._pilot_speed_m_s:
            self._pilot_speed_m_s = pilot.speed_m_s
            board.set_water_speed_m_s(pilot.speed_m_s)
        if pilot.yaw != self._pilot_yaw:  # until the stick first moves, the scenario's script steers
            self._pilot_yaw = pilot.yaw
            board.set_rudder_deg(pilot.yaw * board.config.fins.command_limit_deg)

    def take_events(self) -> list[LinkEvent]:
        return []

    def truth(self, sample: ImuSample) -> float | None:
        """True roll (deg) when `sample` was taken, if the board still remembers it."""
        got = self.board.truth.get(sample.seq)
        return got[1] if got is not None and got[0] == sample.t_us else None

    @property
    def true_roll_deg(self) -> float:
        return self._plant.roll_rad / DEG  # SimBoard.true_roll_deg

    @property
    def true_speed_m_s(self) -> float:
        """The simulated hull's water speed now (its surge state: SimBoard.true_speed_m_s)."""
        return self._surge.speed_m_s

    @property
    def true_pose(self) -> Pose:
        return self.board.true_pose

    def set_rudder_deg(self, deg: float | None) -> None:
        """The pilot's yaw as the simulated hull's rudder (one float, read by the board's thread)."""
        self.board.set_rudder_deg(deg)
