"""The firmware's rules for host frames, as the simulated board runs them.

This is the Python twin of `firmware/hps_link/hps_core.cpp`; both follow
docs/protocol.md ("Board rules" and "Session lifecycle"), and both pass the
`board_rules` vectors.

Each host frame comes from an `origin` (the transport, and on UDP the
address and port). The board acts on a COMMAND only from the origin that
holds the session, only with a counter above the last accepted one, and,
with a link key, only with a valid tag. Fins are neutral from boot, in
failsafe (no valid command for `failsafe_us`), under pilot override, and
after a CLOSE.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from hpsctl.core import protocol as p
from hpsctl.core.limits import clamp_abs
from hpsctl.sim import kernel

__all__ = ["FirmwareCore", "Outcome", "Reply"]


class Reply(Enum):
    NONE = "none"
    HELLO = "hello"
    STATUS = "status"


@dataclass(frozen=True, slots=True, kw_only=True)
class Outcome:
    """What became of one host frame. `name` is the vectors' outcome string."""

    name: str
    reply: Reply = Reply.NONE
    busy: bool = False  # a HELLO reply carries the busy flag
    opened: bool = False
    max_frame_bytes: int = 0  # from OPEN: how large a packet the host takes
    closed: bool = False

    @property
    def applied(self) -> bool:
        return self.name == "applied"


# The outcomes that carry nothing of the frame, made once (they are frozen): building a frozen dataclass costs
# ~2 us, and the board answers ~100 commands a second.
_APPLIED = Outcome(name="applied")
_OVERRIDE = Outcome(name="override")
_CLOSED = Outcome(name="closed", reply=Reply.STATUS, closed=True)
_CLOSE_BIT, _NEUTRAL_BIT = int(p.CommandFlag.CLOSE), int(p.CommandFlag.NEUTRAL)  # plain ints: IntFlag & is slow
_REFUSAL = {"crc": p.Refusal.CRC, "truncated": p.Refusal.MALFORMED, "oversize": p.Refusal.MALFORMED,
            "bad_length": p.Refusal.MALFORMED, "unknown_type": p.Refusal.MALFORMED,
            "not a host frame": p.Refusal.MALFORMED, "version": p.Refusal.VERSION, "auth": p.Refusal.AUTH,
            "stale": p.Refusal.STALE, "range": p.Refusal.RANGE, "no_session": p.Refusal.NO_SESSION}


class FirmwareCore:
    def __init__(self, *, fin_limit_cdeg: int, failsafe_us: int, key: bytes | None, session_nonce: int,
                 key_error: bool = False) -> None:
        self.fin_limit_cdeg = fin_limit_cdeg
        self.failsafe_us = failsafe_us
        self.key = key
        self.key_error = key_error  # a malformed key: refuse every command, never fail open
        self.session_nonce = session_nonce
        self.port_cdeg = 0
        self.starboard_cdeg = 0
        self.last_counter = 0  # never forgotten within a boot
        self.applied_counter = 0  # what STATUS echoes
        self.last_valid_us: int | None = None  # None: failsafe
        self.commanded = False
        self.override = False
        self.session = False
        self.session_origin: object = None  # who holds the session: the transport, and on UDP the address
        self.session_frame_us = 0  # the holder's last valid frame
        self.challenge = 0  # of the last OPEN answered
        self.crc_errors = 0
        self.rejected = 0
        self.refusal = p.Refusal.NONE
        self._plain_command = None if kernel.compiled is None else kernel.compiled.plain_command

    @property
    def keyed(self) -> bool:
        return self.key is not None or self.key_error

    @property
    def failsafe(self) -> bool:
        return self.last_valid_us is None

    def _active(self, now_us: int) -> bool:
        return self.session and now_us - self.session_frame_us <= self.failsafe_us

    def _refuse(self, name: str, reply: Reply = Reply.NONE, busy: bool = False) -> Outcome:
        code = _REFUSAL[name]
        if code == p.Refusal.CRC:
            self.crc_errors += 1
        else:
            self.rejected += 1
        self.refusal = code
        return Outcome(name=name, reply=reply, busy=busy)

    def _authentic(self, raw: bytes, tag: bytes | None) -> bool:
        if self.key_error:
            return False
        if self.key is None:
            return True
        return tag is not None and p.verify(raw, self.key, self.session_nonce)

    def on_frame(self, raw: bytes, now_us: int, origin: object = 0) -> Outcome:
        # An unsigned COMMAND whose length, type and CRC are right, read by the compiled kernel: the board's
        # ~100 a second skip protocol.decode's frozen Command. Any other bytes go to protocol.decode.
        plain = None if self._plain_command is None else self._plain_command(raw)
        if plain is not None:
            flags, counter, port, stbd = plain
            return self._on_command(raw, now_us, origin, flags=flags, counter=counter, port_cdeg=port,
                                    starboard_cdeg=stbd, tag=None)
        try:
            frame = p.decode(raw)
        except p.FrameError as e:
            if e.kind == "version" and raw[:1] != bytes([p.FrameType.OPEN]):
                return self._refuse("not a host frame")  # a HELLO of another version: the board has no use for it
            return self._refuse(e.kind)
        if isinstance(frame, p.Open):
            return self._on_open(frame, raw, now_us, origin)
        if not isinstance(frame, p.Command):
            return self._refuse("not a host frame")
        return self._on_command(raw, now_us, origin, flags=frame.flags, counter=frame.counter,
                                port_cdeg=frame.port_cdeg, starboard_cdeg=frame.starboard_cdeg, tag=frame.tag)

    def _on_command(self, raw: bytes, now_us: int, origin: object, *, flags: int, counter: int, port_cdeg: int,
                    starboard_cdeg: int, tag: bytes | None) -> Outcome:
        close = bool(flags & _CLOSE_BIT)
        refused = self._refused_command(raw, origin, counter=counter, tag=tag, close=close)
        if refused is not None:
            return refused
        self.last_counter = counter
        self.session_frame_us = now_us
        if abs(port_cdeg) > p.CDEG_LIMIT or abs(starboard_cdeg) > p.CDEG_LIMIT:
            return self._refuse("range")
        if close:  # before the override: the fins go neutral either way, and the host must hear so
            self.applied_counter = counter
            self.commanded = True
            self.port_cdeg = self.starboard_cdeg = 0
            self.last_valid_us = None
            self.session, self.session_origin = False, None
            return _CLOSED
        if self.override:
            return _OVERRIDE
        self.applied_counter = counter
        self.commanded = True
        if flags & _NEUTRAL_BIT:
            self.port_cdeg = self.starboard_cdeg = 0
        else:
            lim = self.fin_limit_cdeg
            self.port_cdeg = round(clamp_abs(port_cdeg, lim))
            self.starboard_cdeg = round(clamp_abs(starboard_cdeg, lim))
        self.last_valid_us = now_us
        return _APPLIED

    def _refused_command(self, raw: bytes, origin: object, *, counter: int, tag: bytes | None,
                         close: bool) -> Outcome | None:
        """The refusal of a COMMAND that is not this session's next authentic one; None for one that is."""
        # The cheap checks before the tag (docs/protocol.md, "Board rules" 8 to 13): they change nothing and
        # answer nothing, so the firmware spends no HMAC on a forged frame that fails one.
        if self.key_error or (self.key is not None and tag is None):
            return self._refuse("auth")
        if origin != self.session_origin or not self.session:
            if close and not self._authentic(raw, tag):
                return self._refuse("auth")  # a forged CLOSE gets no STATUS
            return self._refuse("no_session", Reply.STATUS if close else Reply.NONE)
        if counter <= self.last_counter:
            return self._refuse("stale")
        if not self._authentic(raw, tag):
            return self._refuse("auth")
        return None

    def _on_open(self, frame: p.Open, raw: bytes, now_us: int, origin: object) -> Outcome:
        # Every OPEN of this version is answered with a HELLO, refused ones too: the host learns the
        # nonce and last_counter it got wrong (a reboot while it opened, another host's counters).
        self.challenge = frame.challenge
        if self.keyed and frame.tag is None:
            return Outcome(name="hello only", reply=Reply.HELLO)
        if not self._authentic(raw, frame.tag):
            return self._refuse("auth", Reply.HELLO)
        if self._active(now_us) and origin != self.session_origin:
            return self._refuse("no_session", Reply.HELLO, busy=True)
        if self.keyed:
            if frame.counter <= self.last_counter:
                return self._refuse("stale", Reply.HELLO)
            self.last_counter = frame.counter
        self.session, self.session_origin = True, origin
        self.session_frame_us = now_us
        return Outcome(name="opened", reply=Reply.HELLO, opened=True, max_frame_bytes=frame.max_frame_bytes)

    def set_override(self, active: bool) -> None:
        self.override = active
        if active:
            self.port_cdeg = self.starboard_cdeg = 0

    def poll(self, now_us: int, *, session_timeout_us: int = 0) -> bool:
        """Enter failsafe when commands stopped arriving (the firmware's 1 kHz interrupt does this), and
        end a session whose holder sent nothing valid for `session_timeout_us` (UDP; 0: never).
        True when that ended the session."""
        if self.last_valid_us is not None and now_us - self.last_valid_us > self.failsafe_us:
            self.last_valid_us = None
            self.port_cdeg = self.starboard_cdeg = 0
        if session_timeout_us and self.session and now_us - self.session_frame_us > session_timeout_us:
            self.end_session()
            return True
        return False

    def end_session(self) -> None:
        """The holder went away: USB DTR dropped, BLE disconnected, or 2 s of UDP silence."""
        self.session, self.session_origin = False, None

    def status(self, now_us: int, t_us: int) -> p.Status:
        flags = int(self.refusal) << 5
        if self.failsafe:
            flags |= p.StatusFlag.FAILSAFE
        if self.override:
            flags |= p.StatusFlag.OVERRIDE
        if self.session:
            flags |= p.StatusFlag.SESSION
        if self.commanded:
            flags |= p.StatusFlag.COMMANDED
        age = p.COMMAND_AGE_MAX_US if self.last_valid_us is None else now_us - self.last_valid_us
        return p.Status(flags=flags, t_us=t_us, last_command=self.applied_counter & 0xFFFF,
                        port_cdeg=self.port_cdeg, starboard_cdeg=self.starboard_cdeg,
                        crc_errors=self.crc_errors, commands_rejected=self.rejected, command_age_us=age)
