"""The host's side of a protocol session: docs/protocol.md, "Session lifecycle". Pure.

`HostSession` decides which board frames to trust and which host frames to
send. It is the gate between a link and the station: `admit` takes a board frame's
raw bytes, decodes and authenticates them (one call into `protocol`), judges
them, and hands back an `Admitted` record: the frame only when it is trusted,
with the verdict. It adopts a HELLO only when it answers the host's current
challenge (and, with a link key, verifies), tells a board reboot from a replay
or a forgery, keeps the host's counter above the board's `last_counter`, reads
the board's refusals and acknowledgements from STATUS, and ends a session with
CLOSE. Time is an input: nothing here reads a clock or does I/O.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from enum import Enum
from typing import Final, NamedTuple

from hpsctl.core import protocol as p
from hpsctl.core.board_clock import AHEAD_RATIO, BACKWARDS_S, BoardClock, Step
from hpsctl.core.errors import HpsctlError
from hpsctl.core.imu import SensorSettings

__all__ = [
    "LOSS_COUNTS",
    "UNAUTHENTIC",
    "Admitted",
    "BoardLosses",
    "BoardSession",
    "Epochs",
    "Fault",
    "HelloVerdict",
    "HostSession",
    "Kind",
    "Phase",
    "StatusOutcome",
    "hello_problem",
]

# Final, the names a tick reads: the compiled build keeps them in C variables, not in the module's dict
OPEN_RETRY_S: Final = 0.5
KEEPALIVE_S: Final = 1.0  # a host sending no commands (calibration) re-opens this often: UDP sessions idle out in 2 s
NO_CONTROL_S = 5.0  # no command applied this long after the first HELLO: the run ends, naming why
UNANSWERED_OPENS: Final = 3  # authenticated OPENs without an answer before the host asks with a plain one again
COUNTER_CEILING = 1 << 31  # a last_counter above this is no honest board's (248 days of commands at 100 Hz)
# Unkeyed, after the first adopted HELLO of a run, the host's counter may follow a HELLO's last_counter forward by at
# most this, plus COUNTER_STEP_PER_S for each second since the last adopted HELLO: no host commands faster, and a
# forged HELLO can then push the counter (and so the board's) towards the ceiling only at that pace: 25 days.
COUNTER_STEP = 4096
COUNTER_STEP_PER_S = 1000.0
_SENT_MASK: Final = 4095  # commands remembered for round trips and acknowledgements
_CLOSE_BIT: Final = int(p.CommandFlag.CLOSE)  # a plain int: IntFlag & costs a new enum member per tick
_COMMANDED_BIT: Final = int(p.StatusFlag.COMMANDED)  # plain ints too: a STATUS's flags are tested at each one
_SESSION_BIT: Final = int(p.StatusFlag.SESSION)
_FORWARD: Final = Step.FORWARD  # a module name, as _OPEN below: a STATUS's and a HEALTH's clock step is tested
# What makes a board unusable for this host, most telling first (no_control_cause and refusal_text).
_PROBLEMS = ("busy", "wrong_key", "downgrade", "needs_key", "board_key_error", "version", "bad_imu", "bad_counter",
             "unauthenticated", "unexpected_tag", "unverified_key_error")
UNAUTHENTIC = ("wrong_key", "downgrade", "unauthenticated", "needs_key", "unexpected_tag", "unverified_key_error")


class Phase(str, Enum):
    """Where the host's side of the board session is."""
    WAITING = "waiting"  # for a HELLO that answers the challenge
    OPENING = "opening"  # keyed: the authenticated OPEN is out
    OPEN = "open"


_OPEN: Final = Phase.OPEN  # a module name: CPython 3.11 looks an enum member up through a descriptor, ~0.1 us a tick


class HelloVerdict(str, Enum):
    """What a HELLO did. The log keeps the adopted ones with their verdict, and replay applies it."""

    NEW_BOARD_OPEN = "new board session, open"
    NEW_BOARD_OPENING = "new board session, opening"
    OPENING = "opening"  # keyed: the (next) authenticated OPEN goes out
    OPEN = "session open"
    SAME = "same board"
    BUSY = "busy"  # the board answered that another host holds its session
    PROBE = "probe"  # another nonce, not answering the challenge: ask again
    IGNORED = "ignored"  # unasked, with nothing new
    FAILED = "failed"  # unverifiable or unusable: counted in `problems`

    @property
    def adopts(self) -> bool:
        """The HELLO is adopted as the board's current state."""
        return self in _ADOPTING

    @property
    def new_board(self) -> bool:
        """The HELLO starts a new board session (a new board, or the same one rebooted)."""
        return self in (HelloVerdict.NEW_BOARD_OPEN, HelloVerdict.NEW_BOARD_OPENING)


_ADOPTING = frozenset({HelloVerdict.NEW_BOARD_OPEN, HelloVerdict.NEW_BOARD_OPENING, HelloVerdict.OPENING,
                       HelloVerdict.OPEN, HelloVerdict.SAME})


class Kind(str, Enum):
    """What a received frame was, and what became of it."""

    HELLO = "hello"  # adopted: the log keeps it, with its verdict
    HELLO_IGNORED = "hello ignored"
    IMU = "imu"
    STATUS = "status"
    HEALTH = "health"  # what the board lost rose (or its IMU restarted): the log says so
    IGNORED = "ignored"  # authentic but out of date, or not a board frame
    REFUSED = "refused"  # unauthenticated board frame
    ERROR = "error"  # failed to decode


class Fault(str, Enum):
    """Why a board frame was not used, as the link health counts it."""
    CRC = "crc"
    MALFORMED = "malformed"  # not a frame this host reads from a board (or another protocol version)
    UNAUTHENTICATED = "unauthenticated"
    BAD_HELLO = "bad hello"  # a HELLO that verifies (or needs not) but cannot start a session


class Admitted(NamedTuple):
    """What the gate (`HostSession.admit`) made of one board frame. `frame` is there only for a frame the
    session trusts (and for an ignored one, harmless to show); a refused one's is not handed on. A NamedTuple,
    made by keyword: one a frame, and a frozen dataclass's __init__ (a setattr a field) cost 4.5 us of it."""
    kind: Kind
    frame: p.Frame | None = None
    error: p.FrameError | None = None
    verdict: HelloVerdict | None = None  # HELLO and HELLO_IGNORED
    fault: Fault | None = None  # what the link health counts against the frame
    rtt_ms: float | None = None  # STATUS: the command round trip it completes
    rose: dict[str, int] | None = None  # HEALTH: the board's loss counts that rose, by how much
    samples_before_hello: int = 0  # IMU samples that came before any board session (unjudged, unused)


_IMU, _STATUS, _HEALTH = Kind.IMU, Kind.STATUS, Kind.HEALTH


class StatusOutcome(NamedTuple):
    """What a STATUS did: accepted or not, and the command round trip it completes."""
    accepted: bool
    rtt_ms: float | None = None  # the command round trip this STATUS completes


@dataclass(frozen=True, slots=True, kw_only=True)
class BoardSession:
    """One boot of the board, as adopted from its HELLO."""

    number: int  # 1 for the first board session of a run
    hello: p.Hello
    settings: SensorSettings
    started_s: float


@dataclass(slots=True)
class BoardLosses:
    """What the board itself lost in this run, from its HEALTH frames (docs/protocol.md, HEALTH): the sums of the
    differences between consecutive HEALTH frames of each board session, and the longest loop pass reported."""

    reports: int = 0  # HEALTH frames accepted: 0 means the firmware does not send them (it predates them)
    queue_drops: int = 0
    stream_resyncs: int = 0
    tx_unsent: int = 0
    tx_failed: int = 0
    imu_restarts: int = 0
    pass_max_ms: int = 0

    def add(self, last: p.Health, now: p.Health) -> dict[str, int]:
        """`now`'s counts above `last`'s (each wraps at 2^16), added; the ones that rose, by how much."""
        rose: dict[str, int] = {}
        for name in LOSS_COUNTS:
            d = (getattr(now, name) - getattr(last, name)) & 0xFFFF
            if d:
                setattr(self, name, getattr(self, name) + d)
                rose[name] = d
        return rose


LOSS_COUNTS = ("queue_drops", "stream_resyncs", "tx_unsent", "tx_failed", "imu_restarts")
_NO_LOSSES = p.Health(t_us=0)  # a board's counts at its boot


class Epochs:
    """Which wrap of board time a frame's t_us falls in, for its tag: counted from the last known
    (t_us, epoch), from a HELLO or a verified frame."""

    def __init__(self, t_us: int, epoch: int) -> None:
        self.t_us, self.epoch = t_us, epoch

    def of(self, t_us: int) -> int:
        """The wrap count of board time `t_us` near the newest one seen (either side of a wrap)."""
        return p.epoch_near(t_us, self.t_us, self.epoch)

    def seen(self, t_us: int) -> None:
        """`t_us` arrived: it becomes the newest board time if it is."""
        self.advance(t_us, self.of(t_us))

    def advance(self, t_us: int, epoch: int) -> None:
        """`t_us` of wrap `epoch` arrived: it becomes the newest board time if it is."""
        if epoch > self.epoch or (epoch == self.epoch and t_us > self.t_us):
            self.t_us, self.epoch = t_us, epoch


def hello_problem(hello: p.Hello, key: bytes | None, authentic: bool) -> tuple[str, str] | None:
    """Why a HELLO cannot start a session with this host: (kind, one line with the fix), or None. `authentic`: its
    tag verifies with `key` (protocol.decode_verified)."""
    flags = hello.flags
    if flags & p.HelloFlag.KEY_ERROR:
        # Judged by its tag like any other: with a key, an unsigned one is anybody's (a board whose key is
        # malformed cannot sign), so it is counted and ignored, and named only if nothing else explains a run.
        if key is not None and not authentic:
            return ("unverified_key_error", "a HELLO that does not verify says the board's HPS_LINK_KEY_HEX is "
                                            "malformed (it may be forged): if the board is yours, set the key to 32-64 "
                                            "hex digits in firmware/hps_link/config.h and flash it again")
        return ("board_key_error", "the board's HPS_LINK_KEY_HEX is malformed, so it refuses every command: set it "
                                   "to 32-64 hex digits in firmware/hps_link/config.h and flash it again")
    if key is None:
        if flags & p.HelloFlag.AUTH_REQUIRED:
            return ("needs_key", "the board requires a link key (it was built with HPS_LINK_KEY_HEX): set [link] "
                                 "key_hex in your config to the same value")
    else:
        if not flags & p.HelloFlag.AUTH_REQUIRED or hello.tag is None:
            return ("downgrade", "the board has no link key but [link] key_hex is set: refusing to run "
                                 "unauthenticated; build the firmware with the same HPS_LINK_KEY_HEX, or remove "
                                 "key_hex from your config")
        if not authentic:
            return ("wrong_key", "the board's HELLO does not verify with [link] key_hex: the board was built "
                                 "with another key (HPS_LINK_KEY_HEX in its config.h)")
    try:
        SensorSettings.from_codes(hello.whoami, hello.accel_fs_code, hello.gyro_fs_code, hello.odr_code)
    except HpsctlError as e:
        return ("bad_imu", str(e))
    if hello.last_counter >= COUNTER_CEILING:
        return ("bad_counter", f"the board reports a command counter of {hello.last_counter}, more than any run "
                               "reaches: a forged HELLO, or power-cycle the board")
    return None


class HostSession:
    """Handshake, counters, trust and acknowledgements for one run against one board."""

    def __init__(self, *, key: bytes | None, entropy: bytes, keyed: bool | None = None,
                 max_frame_bytes: int = 0) -> None:
        """`keyed` without `key`: replaying a keyed run, whose log holds no key."""
        self.key = key
        self.keyed = key is not None if keyed is None else keyed
        self._entropy = entropy
        self._draws = 0
        self.challenge = self._draw()
        self.max_frame_bytes = max_frame_bytes
        self.phase = Phase.WAITING
        self.board: BoardSession | None = None
        self.sessions = 0
        self.ever_open = False  # in this board session: commands may go out
        self.opened_s = -math.inf  # when the phase last became OPEN
        self.counter = 0  # the last one used
        self.acked_counter = 0  # the highest counter the board acknowledged in this board session
        # acked_counter when the first OPEN with this challenge went out: a HELLO answering it was made
        # later, so a board that did not reboot has at least this last_counter. Later acks prove nothing:
        # on BLE the HELLO is read after the STATUS notifications that followed it.
        self._acked_when_asked: int | None = None
        self._asked_s: float | None = None  # and when it went out
        # The last adopted HELLO of this board session: its board time since boot (epoch and t_us) and when it was
        # adopted. A HELLO that answers a later OPEN was made later, so its board time is at least this plus the
        # host time since at 1/AHEAD_RATIO of the host's pace, in the same boot; far less, and the clock restarted.
        self._hello_clock: tuple[int, float] | None = None
        self.commands_sent = 0  # in the whole run
        self._open_due_s = -math.inf
        self._last_open_s = -math.inf
        self._last_sent_s = -math.inf  # any host frame
        self._probe_for_time = False
        self._probing = False  # the next OPEN asks plainly, whatever the phase
        self._unanswered = 0  # authenticated OPENs since the last answer
        self._adopted_s: float | None = None  # when a HELLO's last_counter was last taken up
        self._epochs: Epochs | None = None
        self._status_clock = BoardClock()
        self.problems: dict[str, int] = {}  # kind -> count, for frames refused here
        self.problem_text: dict[str, str] = {}
        self.last_problem = ""
        self.first_hello_s: float | None = None
        self.last_applied_s: float | None = None  # host time of the last acknowledged command
        self.status: p.Status | None = None
        self.status_s = -math.inf
        self.board_refused = 0  # host frames the board refused in this run (from STATUS)
        self._rejected_seen: int | None = None
        self.board_crc_drops = 0  # host frames the board dropped for a bad CRC in this run (from STATUS)
        self._crc_seen: int | None = None
        self.losses = BoardLosses()  # what the board lost on its own, from HEALTH
        self.health: p.Health | None = None  # the newest of this board session
        self._health_clock = BoardClock()
        self.busy_seen = False
        self._sent_counter = [-1] * (_SENT_MASK + 1)
        self._sent_t = [0.0] * (_SENT_MASK + 1)
        self._sent_close = [False] * (_SENT_MASK + 1)
        self._rtt_seen: int | None = None
        self.close_sent_s: float | None = None
        self.close_acked_s: float | None = None

    # -- challenges and counters ------------------------------------------------------------
    def _draw(self) -> int:
        """The next challenge: unpredictable without the entropy, reproducible with it."""
        while True:
            self._draws += 1
            digest = hashlib.sha256(self._entropy + self._draws.to_bytes(8, "little")).digest()
            value = int.from_bytes(digest[:4], "little")
            if value:  # 0 means "none" on the wire
                return value

    def _next_counter(self) -> int:
        if self.counter >= p.COUNTER_MAX:
            raise HpsctlError("the command counter reached 2^32 - 1 in this boot of the board: power-cycle it")
        self.counter += 1
        return self.counter

    def problem(self, kind: str, text: str) -> None:
        """A frame this host could not use, and why: counted, and the run's likely cause if nothing works."""
        self.problems[kind] = self.problems.get(kind, 0) + 1
        self.problem_text[kind] = text
        self.last_problem = kind

    # -- board frames ---------------------------------------------------------------------------
    def admit(self, raw: bytes, t_s: float, arrived_s: float | None = None) -> Admitted:
        """The gate: one board frame's raw bytes at tick time `t_s`, decoded, authenticated and judged, and acted
        on as far as the session goes (a HELLO adopted, a STATUS's acknowledgement, a HEALTH's losses).
        `arrived_s`, when the link knows it, only times round trips."""
        board, epochs = self.board, self._epochs
        try:
            v = p.decode_verified(raw, self.key, 0 if board is None else board.hello.session_nonce,
                                  None if epochs is None else (epochs.t_us, epochs.epoch))
        except p.FrameError as e:
            return self._undecodable(e)
        frame = v.frame
        if isinstance(frame, p.Hello):
            return self._admit_hello(frame, v.authentic, t_s)
        if isinstance(frame, p.ImuFrame):
            if board is None:  # nothing to check it against yet
                return Admitted(kind=Kind.IGNORED, samples_before_hello=len(frame.samples))
            # unkeyed and untagged (nearly every frame of an unkeyed link): nothing to refuse, _refused not called
            if (self.key is not None or frame.tag is not None) and self._refused(frame.tag, v, frame.samples[0].t_us):
                return Admitted(kind=Kind.REFUSED, fault=Fault.UNAUTHENTICATED)
            return Admitted(_IMU, frame)  # positional: a sample's frame each, and keywords cost a NamedTuple more
        if not isinstance(frame, (p.Status, p.Health)):  # a host frame coming back: a loop in the wiring, an echo
            return Admitted(kind=Kind.IGNORED, frame=frame, fault=Fault.MALFORMED)
        if board is None:
            return Admitted(kind=Kind.IGNORED)
        if self._refused(frame.tag, v, frame.t_us):
            return Admitted(kind=Kind.REFUSED, fault=Fault.UNAUTHENTICATED)
        if isinstance(frame, p.Status):
            outcome = self.on_status(frame, t_s, arrived_s)
            if not outcome.accepted:
                return Admitted(kind=Kind.IGNORED, frame=frame)
            return Admitted(kind=_STATUS, frame=frame, rtt_ms=outcome.rtt_ms)
        rose = self.on_health(frame, t_s)
        if rose is None:
            return Admitted(kind=Kind.IGNORED, frame=frame)
        return Admitted(kind=_HEALTH, frame=frame, rose=rose)

    def _undecodable(self, e: p.FrameError) -> Admitted:
        """A frame that did not decode, counted by why; another protocol version is the session's problem."""
        if e.kind == "crc":
            return Admitted(kind=Kind.ERROR, error=e, fault=Fault.CRC)
        if e.kind == "version":
            self.problem("version", f"the board speaks another protocol version ({e}): flash the firmware in "
                                    "firmware/hps_link from this hpsctl's release")
        return Admitted(kind=Kind.ERROR, error=e, fault=Fault.MALFORMED)

    def _refused(self, tag: bytes | None, v: p.Verified, t_us: int) -> bool:
        """A telemetry frame of the current board session that is not authentic: counted as a problem."""
        if self.key is None:
            if tag is None:
                return False
            self.problem("unexpected_tag", "a board frame carried a tag the host has no key for")
            return True
        if not v.authentic or v.epoch is None:
            self.problem("unauthenticated", "board frames that do not verify with [link] key_hex were ignored "
                                            "(a forgery, a recording, or another boot of the board)")
            return True
        epochs = self._epochs
        assert epochs is not None
        epochs.advance(t_us, v.epoch)
        return False

    def _admit_hello(self, hello: p.Hello, authentic: bool, t_s: float) -> Admitted:
        """A HELLO judged, and adopted when its verdict says so; a failed one is counted against the link."""
        verdict = self._judge_hello(hello, authentic, t_s)
        if verdict.adopts:
            self.apply_hello(hello, verdict, t_s)
            return Admitted(kind=Kind.HELLO, frame=hello, verdict=verdict)
        fault = None
        if verdict == HelloVerdict.FAILED:
            fault = Fault.UNAUTHENTICATED if self.last_problem in UNAUTHENTIC else Fault.BAD_HELLO
        return Admitted(kind=Kind.HELLO_IGNORED, frame=hello, verdict=verdict, fault=fault)

    def _judge_hello(self, hello: p.Hello, authentic: bool, t_s: float) -> HelloVerdict:
        """Judge one HELLO (`authentic`: its tag verifies with the key); `apply_hello` acts on an adopting verdict.

        A HELLO that shows a problem (a wrong key, a downgrade, an unknown IMU...) is counted and
        ignored, before a board session as after: it may be a forgery. If nothing better comes, the
        run ends naming it (no_control_cause).
        """
        if self.first_hello_s is None:
            self.first_hello_s = t_s
        refused = self._refused_hello(hello, authentic, t_s)
        if refused is not None:
            return refused
        rebooted = self._take_answer(hello, t_s)
        if hello.flags & p.HelloFlag.BUSY:
            self.busy_seen = True
            self.problem("busy", "another host holds the board's session (a second hpsctl, on another link or "
                                 "laptop?): stop it, or wait for it to end")
            self.counter = max(self.counter, hello.last_counter)  # to take over once the other host leaves
            if self.phase != Phase.OPEN:
                self.phase = Phase.WAITING
            return HelloVerdict.BUSY
        opened = bool(hello.flags & p.HelloFlag.OPENED)  # the board says this host holds its session
        if rebooted:
            if opened:
                return HelloVerdict.NEW_BOARD_OPEN
            return HelloVerdict.NEW_BOARD_OPENING if self.keyed else HelloVerdict.IGNORED
        if self.phase == Phase.OPEN:
            return HelloVerdict.SAME
        if opened:
            return HelloVerdict.OPEN
        return HelloVerdict.OPENING if self.keyed else HelloVerdict.IGNORED

    def _refused_hello(self, hello: p.Hello, authentic: bool, t_s: float) -> HelloVerdict | None:
        """The verdict on a HELLO that is not a fresh answer to this host's challenge; None for one that is."""
        found = hello_problem(hello, self.key, authentic)
        if found is not None:
            self.problem(*found)
            return HelloVerdict.FAILED
        board = self.board
        if hello.challenge != self.challenge:
            if board is not None and hello.session_nonce != board.hello.session_nonce:
                self._probe(t_s)  # a reboot answers this at once
                return HelloVerdict.PROBE
            return HelloVerdict.IGNORED
        if self.key is None and self._adopted_s is not None:
            allowed = self.counter + COUNTER_STEP + int(COUNTER_STEP_PER_S * max(0.0, t_s - self._adopted_s))
            if hello.last_counter > allowed:
                ahead = hello.last_counter - self.counter
                self.problem("bad_counter", f"an unkeyed HELLO put the board's command counter at "
                                            f"{hello.last_counter}, {ahead} above this host's: more than any host "
                                            "sends since the last HELLO (a forged HELLO; a key stops these)")
                return HelloVerdict.FAILED
        return None

    def _take_answer(self, hello: p.Hello, t_s: float) -> bool:
        """A fresh answer tells the truth about the board's boot: a new challenge drawn; True if it rebooted."""
        board = self.board
        asked = self.acked_counter if self._acked_when_asked is None else self._acked_when_asked
        clock_restarted = self._clock_restarted(hello)
        self.challenge = self._draw()
        self._acked_when_asked = self._asked_s = None
        self._unanswered = 0
        rebooted = (board is None or hello.session_nonce != board.hello.session_nonce
                    or hello.last_counter < asked or clock_restarted
                    or (self._probe_for_time and self.acked_counter == 0))
        self._probe_for_time = False
        self._adopted_s = t_s  # the counter follows this one (busy ones too)
        return rebooted

    def _clock_restarted(self, hello: p.Hello) -> bool:
        """A fresh answer's board time is more than BACKWARDS_S short of the least this board session's clock had
        reached when the first OPEN with this challenge went out: the board booted again. Its last_counter may not
        show it: the first of those OPENs opens a rebooted unkeyed board's session and the tick's COMMANDs are
        applied, so when that OPEN's answer is lost, the answer to the next one counts above what was asked."""
        ref, asked_s = self._hello_clock, self._asked_s
        if ref is None or asked_s is None:
            return False
        board_us, adopted_s = ref
        least_us = board_us + max(0.0, asked_s - adopted_s) * 1e6 / AHEAD_RATIO
        return (hello.epoch << 32 | hello.t_us) < least_us - BACKWARDS_S * 1e6

    def apply_hello(self, hello: p.Hello, verdict: HelloVerdict, t_s: float) -> None:
        """Adopt `hello` as `verdict` says (live: from `admit`; replay: from the log)."""
        board = self.board
        before = self.counter
        if verdict.new_board or board is None:
            self.sessions += 1
            settings = SensorSettings.from_codes(hello.whoami, hello.accel_fs_code, hello.gyro_fs_code,
                                                 hello.odr_code)
            self.board = BoardSession(number=self.sessions, hello=hello, settings=settings, started_s=t_s)
            self.acked_counter = 0
            self.ever_open = False
            self.status, self._rejected_seen, self._crc_seen = None, None, None
            self._status_clock.reset()
            # A board that rebooted in this run counts from its boot, within the run; the first board session's
            # first HEALTH is the baseline instead (its counts may be from before the run).
            self.health = None if self.sessions == 1 else _NO_LOSSES
            self._health_clock.reset()
            self._sent_counter = [-1] * (_SENT_MASK + 1)
            self._rtt_seen = None
            self._epochs = Epochs(hello.t_us, hello.epoch)
        else:
            self.board = BoardSession(number=board.number, hello=hello, settings=board.settings,
                                      started_s=board.started_s)
            if self._epochs is None:
                self._epochs = Epochs(hello.t_us, hello.epoch)
            else:
                self._epochs.seen(hello.t_us)
        self._hello_clock = (hello.epoch << 32 | hello.t_us, t_s)
        # Never down: commands of the old board session may still be on their way, and a rebooted board
        # that took one would count the lower numbers that follow as replays.
        self.counter = max(self.counter, hello.last_counter)
        if verdict in (HelloVerdict.NEW_BOARD_OPENING, HelloVerdict.OPENING):
            if verdict.new_board or self.phase != Phase.OPENING or self.counter > before:
                self._open_due_s = t_s  # the (next) authenticated OPEN goes out at once
            self.phase = Phase.OPENING
        elif verdict in (HelloVerdict.NEW_BOARD_OPEN, HelloVerdict.OPEN):
            self.phase = Phase.OPEN
            self.ever_open = True
            self.opened_s = t_s
            self._open_due_s = math.inf
            self._last_sent_s = max(self._last_sent_s, t_s)  # the keep-alive counts from here

    def _probe(self, t_s: float) -> None:
        """Ask plainly, soon: at once, or 0.5 s after the last OPEN."""
        self._probing = True
        self._open_due_s = min(self._open_due_s, max(t_s, self._last_open_s + OPEN_RETRY_S))

    def on_status(self, status: p.Status, t_s: float, arrived_s: float | None = None) -> StatusOutcome:
        """An authentic STATUS: is it newer than the last one (and no further ahead than the host's own
        clock allows), and which round trip does it complete?"""
        step, _ = self._status_clock.place(status.t_us, t_s)
        if step is not _FORWARD:
            return StatusOutcome(accepted=False)  # not newer than the last one: a replay, or reordered
        self.status, self.status_s = status, t_s
        seen = self._rejected_seen
        if seen is not None and self.close_acked_s is None:
            # Once one of our CLOSEs ended the session, all the host sends is more CLOSEs (one a tick
            # until the ack arrives), and the board refuses them for want of a session: not news.
            self.board_refused += (status.commands_rejected - seen) & 0xFFFF
        self._rejected_seen = status.commands_rejected
        if self._crc_seen is not None:
            self.board_crc_drops += (status.crc_errors - self._crc_seen) & 0xFFFF
        self._crc_seen = status.crc_errors
        slot = status.last_command & _SENT_MASK
        counter = self._sent_counter[slot]
        if counter < 0 or counter & 0xFFFF != status.last_command:
            return StatusOutcome(accepted=True)
        if status.flags & _COMMANDED_BIT and counter > self.acked_counter:
            self.acked_counter = counter
            self.last_applied_s = t_s
        if (self._sent_close[slot] and self.close_acked_s is None and status.port_cdeg == 0
                and status.starboard_cdeg == 0 and status.failsafe and not status.flags & _SESSION_BIT):
            self.close_acked_s = t_s  # the board ended the session on one of our CLOSEs, fins neutral
        if counter == self._rtt_seen or status.command_age_us >= p.COMMAND_AGE_MAX_US:
            return StatusOutcome(accepted=True)
        self._rtt_seen = counter
        rx = t_s if arrived_s is None else arrived_s
        rtt_ms = round(((rx - self._sent_t[slot]) - status.command_age_us * 1e-6) * 1e3, 6) + 0.0
        return StatusOutcome(accepted=True, rtt_ms=rtt_ms)

    def on_health(self, health: p.Health, t_s: float) -> dict[str, int] | None:
        """An authentic HEALTH: None when it is no newer than the last one (a replay, or reordered; ignored),
        else the counts that rose since the last one (losses, IMU restarts), by how much."""
        step, _ = self._health_clock.place(health.t_us, t_s)
        if step is not _FORWARD:
            return None
        last, self.health = self.health, health
        losses = self.losses
        losses.reports += 1
        losses.pass_max_ms = max(losses.pass_max_ms, health.pass_max_ms)
        return {} if last is None else losses.add(last, health)

    def board_time_suspect(self, t_s: float) -> None:
        """Board time went back, or ran implausibly ahead: ask the board who it is."""
        self._probe_for_time = True
        self._probe(t_s)

    def data_stale(self, t_s: float) -> None:
        """No valid sample for the stale time: open again, from a fresh challenge."""
        self._reopen(t_s)

    def link_restored(self, t_s: float) -> None:
        """The link is back after an outage. The board ended the session when it went (USB: DTR dropped;
        BLE: the central disconnected; UDP: 2 s idle), and streams again before anyone opens one, so
        fresh data would not show it: open again, from a fresh challenge, at once (the OPENs sent while
        it was down went nowhere)."""
        self._reopen(t_s)
        self._open_due_s = t_s

    def _reopen(self, t_s: float) -> None:
        if self.phase == Phase.OPEN:
            self.phase = Phase.WAITING
            self._probe(t_s)

    # -- host frames ----------------------------------------------------------------------------
    def open_frame(self, t_s: float) -> bytes | None:
        """The OPEN due at `t_s`, if one is: plain (the challenge) or, keyed, authenticated.

        In OPEN, a host that has sent nothing for KEEPALIVE_S re-opens, so that
        the board keeps its session.
        """
        keepalive = self.phase == _OPEN and t_s - self._last_sent_s >= KEEPALIVE_S
        if t_s < self._open_due_s and not keepalive:
            return None
        if self.phase == Phase.OPENING and not self._probing:
            self._unanswered += 1
            if self._unanswered > UNANSWERED_OPENS:  # nobody answers the board's old nonce: ask who is there
                self.phase = Phase.WAITING
                self._unanswered = 0
        self._last_open_s = self._last_sent_s = t_s
        if self._acked_when_asked is None:
            self._acked_when_asked, self._asked_s = self.acked_counter, t_s
        self._open_due_s = math.inf if self.phase == Phase.OPEN else t_s + OPEN_RETRY_S
        board = self.board
        authenticated = ((self.phase == Phase.OPENING or keepalive) and not self._probing
                         and board is not None and self.key is not None)
        self._probing = False
        if authenticated:
            assert board is not None and self.key is not None
            return p.encode_open(self.challenge, self.max_frame_bytes, key=self.key, counter=self._next_counter(),
                                 nonce=board.hello.session_nonce, health=True)
        return p.encode_open(self.challenge, self.max_frame_bytes, health=True)

    @property
    def may_command(self) -> bool:
        """Commands go out once the board session has been open (NEUTRAL while stale)."""
        return self.board is not None and self.ever_open

    def command_counter(self, flags: int, t_s: float) -> int:
        """The next COMMAND's counter, the command remembered for its acknowledgement but not framed: what a
        replay, which sends nothing, needs of it."""
        counter = self._next_counter()
        self._last_sent_s = t_s
        self.commands_sent += 1
        slot = counter & _SENT_MASK
        self._sent_counter[slot] = counter
        self._sent_t[slot] = t_s
        self._sent_close[slot] = bool(flags & _CLOSE_BIT)
        return counter

    def command_frame(self, port_cdeg: int, starboard_cdeg: int, flags: int, t_s: float) -> tuple[int, bytes]:
        """(counter, frame) of the next COMMAND, remembered for its acknowledgement."""
        board = self.board
        assert board is not None
        counter = self.command_counter(flags, t_s)
        if self.key is None:
            return counter, p.encode_command(counter, port_cdeg, starboard_cdeg, flags)
        return counter, p.encode_command(counter, port_cdeg, starboard_cdeg, flags, key=self.key,
                                         nonce=board.hello.session_nonce)

    def close_frame(self, t_s: float) -> bytes | None:
        """A CLOSE, when this board session has been open; None when it never was (no command to undo)."""
        if not self.may_command:
            return None
        if self.close_sent_s is None:
            self.close_sent_s = t_s
        return self.command_frame(0, 0, p.CommandFlag.CLOSE | p.CommandFlag.NEUTRAL, t_s)[1]

    # -- what the shell shows and decides ---------------------------------------------------------
    def refusal_text(self) -> str | None:
        """The most telling problem this host met, as one line with the fix, if any."""
        for kind in _PROBLEMS:
            if kind in self.problems:
                return self.problem_text[kind]
        return None

    def no_control_cause(self, t_s: float) -> str | None:
        """Why the board has applied no command for NO_CONTROL_S since the first HELLO, if it has not."""
        since = self.last_applied_s if self.last_applied_s is not None else self.first_hello_s
        if since is None or t_s - since < NO_CONTROL_S:
            return None
        status = self.status
        if status is not None and status.override and t_s - self.status_s <= 1.0:
            return None  # the pilot holds the override: not a fault
        if self.last_applied_s is not None:
            return None  # control was there and is only interrupted: the dashboard shows why
        text = self.refusal_text()
        if text is not None:
            return text
        refusal = status.refusal if status is not None else p.Refusal.NONE
        if refusal == p.Refusal.AUTH:
            return ("the board refuses the commands' tags: its key (HPS_LINK_KEY_HEX) differs from [link] "
                    "key_hex, or it rebooted and this host missed the new nonce")
        if refusal == p.Refusal.NO_SESSION:
            return ("the board says this host holds no session: another host opened it, the board rebooted, or "
                    "the link changed")
        if refusal == p.Refusal.STALE:
            return "the board refuses the commands as replays (their counter is too low)"
        if refusal == p.Refusal.VERSION:
            return f"the board refuses this hpsctl's protocol version {p.PROTOCOL_VERSION}: flash matching firmware"
        if self.board is None:
            return "the board never answered this host's OPEN (its HELLO did not echo the challenge)"
        if self.phase == Phase.OPENING:
            return "the board never opened a session for this host's authenticated OPEN"
        if status is None:
            return "the board sends no STATUS, so no command was ever acknowledged"
        return "the board applied none of this host's commands"

    @property
    def close_acknowledged(self) -> bool:
        """The board's STATUS acknowledged the CLOSE: fins neutral, session ended."""
        return self.close_acked_s is not None
