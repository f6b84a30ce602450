"""The firmware's rules for host frames, as the simulated board runs them.

This is the Python twin of `firmware/hps_link/hps_core.cpp`; both follow
docs/protocol.md section "Board rules", and the virtual-board tests hold
the C++ one to the same behaviour.

- A COMMAND is applied only if its CRC is good, it is well-formed, its
  values are within +-90 deg, its sequence is newer than the last applied
  one (serial-number arithmetic on u16), and (with a link key) its tag is
  valid and its counter is fresh. The board clamps to its own fin limit.
- Fins are neutral from boot until the first valid command, and again when
  no valid command arrived for `failsafe_us`; failsafe also forgets the last
  sequence so that a restarted host is accepted.
- While the pilot-override input is active, commands are ignored.
"""

from __future__ import annotations

from dataclasses import dataclass

from .. import protocol as p


def seq_newer(seq: int, last: int) -> bool:
    """RFC 1982 serial-number comparison on u16."""
    d = (seq - last) & 0xFFFF
    return 0 < d < 0x8000


@dataclass
class Applied:
    """The outcome of one host frame."""

    reply_hello: bool = False
    open_session: bool = False
    applied: bool = False
    reason: str = ""
    max_frame_bytes: int = 0  # from OPEN: how large a packet the host takes


class FirmwareCore:
    def __init__(self, fin_limit_cdeg: int, failsafe_us: int, key: bytes | None,
                 session_nonce: int) -> None:
        self.fin_limit_cdeg = fin_limit_cdeg
        self.failsafe_us = failsafe_us
        self.key = key
        self.session_nonce = session_nonce
        self.port_cdeg = 0
        self.starboard_cdeg = 0
        self.last_seq: int | None = None  # the window; forgotten in failsafe
        self.applied_seq = 0  # what STATUS echoes
        self.last_valid_us: int | None = None
        self.commanded = False
        self.override = False
        self.session = False
        self.auth_counter = 0
        self.crc_errors = 0
        self.rejected = 0

    @property
    def failsafe(self) -> bool:
        return self.last_valid_us is None

    def _fresh_auth(self, frame: p.Command | p.Open, raw: bytes) -> bool:
        if self.key is None:
            return True
        if frame.auth is None or not p.verify_auth(frame, raw, self.key, self.session_nonce):
            return False
        if frame.auth.counter <= self.auth_counter:
            return False
        self.auth_counter = frame.auth.counter
        return True

    def on_frame(self, raw: bytes, now_us: int) -> Applied:
        try:
            frame = p.decode(raw)
        except p.FrameError as e:
            if e.kind == "crc":
                self.crc_errors += 1
            else:
                self.rejected += 1
            return Applied(reason=e.kind)
        if isinstance(frame, p.Open):
            if self.key is not None and frame.auth is None:
                return Applied(reply_hello=True, reason="hello only")  # the host needs the nonce first
            if not self._fresh_auth(frame, raw):
                self.rejected += 1
                return Applied(reason="auth")
            self.session = True
            return Applied(reply_hello=True, open_session=True, reason="opened",
                           max_frame_bytes=frame.max_frame_bytes)
        if not isinstance(frame, p.Command):
            self.rejected += 1
            return Applied(reason="not a host frame")
        if not self._fresh_auth(frame, raw):
            self.rejected += 1
            return Applied(reason="auth")
        if abs(frame.port_cdeg) > p.CDEG_LIMIT or abs(frame.starboard_cdeg) > p.CDEG_LIMIT:
            self.rejected += 1
            return Applied(reason="range")
        if self.last_seq is not None and not seq_newer(frame.seq, self.last_seq):
            self.rejected += 1
            return Applied(reason="stale")
        if self.override:
            return Applied(reason="override")
        lim = self.fin_limit_cdeg
        if frame.flags & p.CommandFlag.NEUTRAL:
            port, stbd = 0, 0
        else:
            port = max(-lim, min(lim, frame.port_cdeg))
            stbd = max(-lim, min(lim, frame.starboard_cdeg))
        self.port_cdeg, self.starboard_cdeg = port, stbd
        self.last_seq = self.applied_seq = frame.seq
        self.last_valid_us = now_us
        self.commanded = True
        return Applied(applied=True)

    def set_override(self, active: bool) -> None:
        self.override = active
        if active:
            self.port_cdeg = self.starboard_cdeg = 0

    def poll(self, now_us: int) -> None:
        """Enter failsafe when commands stopped arriving."""
        if self.last_valid_us is not None and now_us - self.last_valid_us > self.failsafe_us:
            self.last_valid_us = None
            self.last_seq = None
            self.port_cdeg = self.starboard_cdeg = 0

    def status(self, now_us: int, t_us: int) -> p.Status:
        flags = 0
        if self.failsafe:
            flags |= p.StatusFlag.FAILSAFE
        if self.override:
            flags |= p.StatusFlag.OVERRIDE
        if self.session:
            flags |= p.StatusFlag.SESSION
        if self.commanded:
            flags |= p.StatusFlag.COMMANDED
        age = p.COMMAND_AGE_MAX_US if self.last_valid_us is None else now_us - self.last_valid_us
        return p.Status(flags, t_us, self.applied_seq, self.port_cdeg, self.starboard_cdeg,
                        self.crc_errors, self.rejected, age)
