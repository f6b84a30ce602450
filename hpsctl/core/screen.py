"""Board frames judged on the link's reader thread (UDP: in its screen process), before they reach the loop:
docs/protocol.md, "Floods". Pure.

A flood of forged frames must cost the loop nothing it needs. Each arriving frame is checked here in the
order of cost: length and CRC, then the cheap session and counter checks (its board time against the newest
verified of its board session), then, with a key, its tag; what fails is dropped and counted by kind, and
never reaches the loop. Frames nothing here can verify (without a key; or before any board session is known)
pass only within a per-source, per-type rate that no honest board comes near. The station checks what passes
again: this is a filter in front of it, never a reason to trust a frame.

One thread calls `admit`; the loop's thread replaces `view` whole (`publish`) when the board session or the
challenge changes. `dropped` has every kind from the start, so another thread may copy it at any time.
"""

from __future__ import annotations

import hashlib
import hmac
import struct
from dataclasses import dataclass

from hpsctl.core import protocol as p
from hpsctl.core.session import Epochs

__all__ = ["FORGED_KINDS", "FrameScreen", "ScreenView", "TokenBucket"]

DROP_KINDS = ("crc", "malformed", "forged", "stale", "rate_limited", "inbox_full")
FORGED_KINDS = ("forged", "stale")  # frames that claim to be the board's and are refused
LATE_WINDOW_US = 500_000  # a frame this much older than the newest is a replay (or forged), not UDP reordering
AHEAD_SLACK_US = 500_000  # and one further ahead than 1.05 x the host time since the newest, plus this, is suspect
# Frames per second from one source, of a type nothing here can verify, and the burst allowed above that: a
# board sends at most one IMU frame a sample (1.66 kHz at the highest ODR), STATUS at 50 Hz, a HELLO per OPEN.
RATES = {int(p.FrameType.IMU): (4000.0, 400), int(p.FrameType.STATUS): (500.0, 50), int(p.FrameType.HELLO): (20.0, 10),
         int(p.FrameType.HEALTH): (20.0, 10),
         0x100: (50.0, 20), 0x200: (50.0, 20)}
MAX_SOURCES = 64  # buckets kept; more sources than this and they start afresh (a spoofed-address flood)
_IMU, _STATUS, _HELLO = int(p.FrameType.IMU), int(p.FrameType.STATUS), int(p.FrameType.HELLO)
_HEALTH = int(p.FrameType.HEALTH)
_T_US = struct.Struct("<I")
_CRC = struct.Struct("<H")
_EPOCH = struct.Struct("<H")
_LATE = 0x100  # authentic telemetry no newer than its type's newest: UDP reordering, or a replay
_AHEAD = 0x200  # telemetry further ahead than the host's clock allows: verified only this often
_HELLO_FIELDS = struct.Struct("<BB3BBBBBIHBBIBIIIH")  # as protocol.decode reads a HELLO
_KEYED_STATUS = p.STATUS_BYTES + p.AUTH_TAG_BYTES
_KEYED_HEALTH = p.HEALTH_BYTES + p.AUTH_TAG_BYTES
_WHAT = {_IMU: "IMU frame", _STATUS: "STATUS frame", _HEALTH: "HEALTH frame"}
_FORGED_HELLO = ("forged", "a HELLO whose tag does not verify")


@dataclass(frozen=True, slots=True)
class ScreenView:
    """What the screen needs of the loop's session: the key, the adopted board session, the challenge."""

    key: bytes | None = None
    nonce: int | None = None  # the adopted board session's, None before the first
    t_us: int = 0  # a (board time, epoch) of that session, to count epochs from
    epoch: int = 0
    challenge: int = 0


class TokenBucket:
    """A rate limit: `rate_per_s` tokens a second, at most `burst` saved up."""

    def __init__(self, rate_per_s: float, burst: int) -> None:
        self.rate, self.burst = rate_per_s, float(burst)
        self.tokens = float(burst)
        self.t_s: float | None = None
        self.why = ("rate_limited", "")  # what a drop by this bucket is counted as, made once

    def take(self, t_s: float) -> bool:
        """Take one token at `t_s`; False when none is left (the frame is dropped)."""
        if self.t_s is not None:
            self.tokens = min(self.burst, self.tokens + (t_s - self.t_s) * self.rate)
        self.t_s = t_s
        if self.tokens < 1.0:
            return False
        self.tokens -= 1.0
        return True


class _Newest:
    """The newest verified board time of one telemetry type in one board session, and when (host time) it came."""

    def __init__(self, t_us: int, epoch: int, t_s: float) -> None:
        self.epochs = Epochs(t_us, epoch)
        self.t_s = t_s

    def seen(self, t_us: int, t_s: float) -> None:
        self.epochs.seen(t_us)
        self.t_s = t_s


class _Boot:
    """One board session as the screen knows it."""

    def __init__(self, t_us: int, epoch: int, t_s: float) -> None:
        self.newest = {_IMU: _Newest(t_us, epoch, t_s), _STATUS: _Newest(t_us, epoch, t_s),
                       _HEALTH: _Newest(t_us, epoch, t_s)}


class _Tagger:
    """HMAC-SHA256 with the key's inner and outer hashes made once: a tag costs two copies and two small hashes,
    about half of hmac.digest's cost (which sets the key up again on every call)."""

    def __init__(self, key: bytes) -> None:
        self.key = key
        block = (hashlib.sha256(key).digest() if len(key) > 64 else key).ljust(64, b"\0")
        self._inner = hashlib.sha256(bytes(b ^ 0x36 for b in block))
        self._outer = hashlib.sha256(bytes(b ^ 0x5C for b in block))

    def verify(self, raw: bytes, nonce: int, epoch: int | None = None) -> bool:
        """As protocol.verify: the tag before the CRC, of nonce [|| epoch] || the frame up to the tag."""
        at = len(raw) - 2 - p.AUTH_TAG_BYTES
        if at < 1:
            return False
        inner = self._inner.copy()
        inner.update(_T_US.pack(nonce) + (b"" if epoch is None else _EPOCH.pack(epoch & 0xFFFF)) + raw[:at])
        outer = self._outer.copy()
        outer.update(inner.digest())
        return hmac.compare_digest(outer.digest()[:p.AUTH_TAG_BYTES], raw[at:at + p.AUTH_TAG_BYTES])


class FrameScreen:
    """Board frames judged before the loop sees them: CRC, the session's and counters' cheap checks, the tag, rates.

    Run on a link's reader thread or in the UDP link's screen process; `view` is the loop's side of what it
    needs to know (the adopted board session), and `dropped` counts what it kept from the loop, by kind.
    """

    def __init__(self) -> None:
        self.view = ScreenView()
        self.dropped = dict.fromkeys(DROP_KINDS, 0)
        self.last_drop = dict.fromkeys(DROP_KINDS, "")
        self.passed = 0
        self._boots: dict[int, _Boot] = {}  # the adopted board session's and the candidate's, by nonce
        self._candidate: int | None = None  # the nonce of a verified HELLO answering the challenge
        self._buckets: dict[tuple[object, int], TokenBucket] = {}
        self._tagger: _Tagger | None = None

    def _tagger_for(self, key: bytes) -> _Tagger:
        tagger = self._tagger
        if tagger is None or tagger.key != key:
            tagger = self._tagger = _Tagger(key)
        return tagger

    def publish(self, view: ScreenView) -> None:
        """From the loop's thread: one reference assignment."""
        self.view = view

    def admit(self, raw: bytes, t_s: float, source: object = None) -> bool:
        """True: hand `raw` to the loop. False: dropped, and counted in `dropped`."""
        why = self._judge(raw, t_s, source)
        if why is None:
            self.passed += 1
            return True
        kind, detail = why
        self.dropped[kind] += 1
        self.last_drop[kind] = detail
        return False

    def drop(self, kind: str, detail: str) -> None:
        """A drop the caller made (the inbox was full), counted with the screen's own."""
        self.dropped[kind] += 1
        self.last_drop[kind] = detail

    def _judge(self, raw: bytes, t_s: float, source: object) -> tuple[str, str] | None:
        n = len(raw)
        if n < 3 or n > p.MAX_FRAME_BYTES:
            return "malformed", f"a frame of {n} bytes"
        if p.crc16(raw[:-2]) != _CRC.unpack_from(raw, n - 2)[0]:
            return "crc", f"a {n}-byte frame whose CRC does not match"
        kind = raw[0]
        view = self.view
        if kind == _HELLO:
            return self._hello(raw, view, t_s, source)
        if kind in (_IMU, _STATUS):
            if n < 20:
                return "malformed", f"a board frame of {n} bytes"
            return self._telemetry(raw, kind, view, t_s, source)
        if kind == _HEALTH:
            if n not in (p.HEALTH_BYTES, _KEYED_HEALTH):
                return "malformed", f"a HEALTH frame of {n} bytes"
            return self._telemetry(raw, kind, view, t_s, source)
        return "malformed", f"frame type {kind:#04x} is not the board's"

    def _limited(self, source: object, kind: int, t_s: float, what: str) -> tuple[str, str] | None:
        buckets = self._buckets
        bucket = buckets.get((source, kind))
        if bucket is None:
            if len(buckets) >= MAX_SOURCES:
                buckets.clear()
            rate, burst = RATES[kind & 0xF00 or kind]
            bucket = buckets[(source, kind)] = TokenBucket(rate, burst)
            bucket.why = ("rate_limited", f"{what} beyond {rate:g}/s from {source or 'the link'}")
        return None if bucket.take(t_s) else bucket.why

    def _hello(self, raw: bytes, view: ScreenView, t_s: float, source: object) -> tuple[str, str] | None:
        if len(raw) not in (p.HELLO_BYTES, p.HELLO_BYTES + p.AUTH_TAG_BYTES) or raw[1] != p.PROTOCOL_VERSION:
            return None  # the station says what is wrong with it (another version), rarely enough
        fields = _HELLO_FIELDS.unpack_from(raw)
        nonce, challenge, t_us, epoch = fields[13], fields[16], fields[17], fields[18]
        if challenge == view.challenge and challenge != 0:
            # The answer to this host's OPEN (one per OPEN; a blind forger cannot make one): the station judges it,
            # a wrong tag included, so that a wrong key or a downgrade is named.
            if view.key is None or self._tagger_for(view.key).verify(raw, nonce):
                self._expect(nonce, t_us, epoch, t_s)
            return None
        # An unasked HELLO (a reboot's, a replay, a forgery): the cheap check first.
        limited = self._limited(source, _HELLO, t_s, "unasked HELLOs")
        if limited is not None:
            return limited
        if view.key is not None and not self._tagger_for(view.key).verify(raw, nonce):
            return _FORGED_HELLO
        return None

    def _expect(self, nonce: int, t_us: int, epoch: int, t_s: float) -> None:
        """A HELLO answering the challenge: its board session's frames may follow before the loop adopts it."""
        if nonce not in self._boots:
            self._boots[nonce] = _Boot(t_us, epoch, t_s)
        self._candidate = nonce

    def _nonces(self, view: ScreenView, t_s: float) -> list[int]:
        adopted = view.nonce
        if adopted is not None and adopted not in self._boots:
            self._boots[adopted] = _Boot(view.t_us, view.epoch, t_s)
        keep = [x for x in (adopted, self._candidate) if x is not None]
        if len(self._boots) > len(keep):  # forget the sessions that are neither
            self._boots = {x: self._boots[x] for x in keep}
        return list(dict.fromkeys(keep))

    def _telemetry(self, raw: bytes, kind: int, view: ScreenView, t_s: float,
                   source: object) -> tuple[str, str] | None:
        what = _WHAT[kind]
        key = view.key
        nonces = self._nonces(view, t_s) if key is not None else []
        if not nonces:  # nothing to verify against: unkeyed, or no board session yet
            return self._limited(source, kind, t_s, what + "s")
        assert key is not None
        n = len(raw)
        if kind == _IMU:
            tagged = (n - p.IMU_FIRST_BYTES - p.AUTH_TAG_BYTES) % 14 == 0
        else:
            tagged = n == (_KEYED_STATUS if kind == _STATUS else _KEYED_HEALTH)
        if not tagged:
            return "forged", f"an untagged {what} on a keyed link"
        t_us = _T_US.unpack_from(raw, 2)[0]
        tagger = self._tagger_for(key)
        plausible = False
        for nonce in nonces:
            newest = self._boots[nonce].newest[kind]
            epochs = newest.epochs
            epoch = epochs.of(t_us)
            d_us = (epoch - epochs.epoch) * (1 << 32) + t_us - epochs.t_us
            if d_us < -LATE_WINDOW_US:
                continue  # far older than this session's newest: a replay if it is this session's
            # Further ahead than the host's clock allows (a blind forgery, nearly always): verified only at a low
            # rate, so a board whose time the screen had wrong is still taken up within a second.
            if (d_us > 1.05e6 * (t_s - newest.t_s) + AHEAD_SLACK_US
                    and self._limited(source, kind | _AHEAD, t_s, what + "s ahead of the board's time") is not None):
                continue
            plausible = True
            if tagger.verify(raw, nonce, epoch):
                if d_us <= 0:  # authentic, and no newer than the newest: reordered, or replayed within the window
                    return self._limited(source, kind | _LATE, t_s, "old " + what + "s")
                newest.seen(t_us, t_s)
                return None
        if not plausible:
            return "stale", what + " whose board time cannot be this board's newest (a replay or a forgery)"
        return "forged", what + " whose tag does not verify"
