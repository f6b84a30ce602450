"""Wire protocol v1: frames <-> bytes.

`docs/protocol.md` is the authority; this module and the firmware's
`hps_protocol.cpp` implement it and share `tests/vectors/protocol_v1.json`.

A frame is ``type:u8 | payload | crc:u16le`` where the CRC is
CRC-16/CCITT-FALSE over every byte before it. Byte streams carry frames
COBS-encoded and ended by 0x00; datagrams and BLE notifications carry one
bare frame each.
"""

from __future__ import annotations

import binascii
import hashlib
import hmac
import struct
from dataclasses import dataclass
from enum import IntEnum
from typing import Union

from cobs import cobs

PROTOCOL_VERSION = 1
MAX_FRAME_BYTES = 244  # an ATT_MTU of 247 minus the 3-byte notification header
MAX_SAMPLES_PER_FRAME = 16
AUTH_TAG_BYTES = 8
CDEG_LIMIT = 9000  # commands beyond +-90.00 deg are malformed, not merely large

IMU_FIRST_BYTES = 20  # type, seq, t_us, 12 raw bytes, crc
IMU_NEXT_BYTES = 14  # dt_us, 12 raw bytes


class FrameType(IntEnum):
    HELLO = 0x01
    IMU = 0x02
    STATUS = 0x03
    COMMAND = 0x10
    OPEN = 0x11


class HelloFlag(IntEnum):
    AUTH_REQUIRED = 0x01
    OVERRIDE_INPUT = 0x02


class Transport(IntEnum):
    USB = 0
    UDP = 1
    BLE = 2


class StatusFlag(IntEnum):
    FAILSAFE = 0x01
    OVERRIDE = 0x02
    IMU_FAULT = 0x04
    SESSION = 0x08
    COMMANDED = 0x10


class CommandFlag(IntEnum):
    NEUTRAL = 0x01  # host asks for neutral fins (e.g. its data went stale)
    AUTH = 0x80  # counter and tag follow the payload


class FrameError(ValueError):
    """A frame that fails validation. `kind` is one of KINDS."""

    KINDS = ("truncated", "oversize", "crc", "unknown_type", "bad_length", "bad_value")

    def __init__(self, kind: str, detail: str) -> None:
        assert kind in self.KINDS
        super().__init__(f"{kind}: {detail}")
        self.kind = kind


@dataclass(frozen=True, slots=True)
class Hello:
    protocol_version: int
    firmware_version: tuple[int, int, int]
    whoami: int
    accel_fs_code: int
    gyro_fs_code: int
    odr_code: int
    board_uid: int
    failsafe_ms: int
    max_samples_per_frame: int
    flags: int
    transport: int
    session_nonce: int


# Records built once per sample are slotted but not frozen: a frozen dataclass
# costs about three times as much to construct, on the loop's hot path.
# Treat them as immutable all the same.
@dataclass(slots=True)
class ImuSample:
    """One raw LSM6DS3 reading: board counts, board time in wrapping u32 us."""

    seq: int
    t_us: int
    gx: int
    gy: int
    gz: int
    ax: int
    ay: int
    az: int


@dataclass(slots=True)
class ImuFrame:
    samples: tuple[ImuSample, ...]


@dataclass(frozen=True, slots=True)
class Status:
    flags: int
    t_us: int
    last_command_seq: int
    port_cdeg: int
    starboard_cdeg: int
    crc_errors: int
    commands_rejected: int
    command_age_us: int  # since last_command_seq was applied; 10 us steps, saturates


    @property
    def failsafe(self) -> bool:
        return bool(self.flags & StatusFlag.FAILSAFE)

    @property
    def override(self) -> bool:
        return bool(self.flags & StatusFlag.OVERRIDE)


@dataclass(frozen=True, slots=True)
class Auth:
    counter: int
    tag: bytes


@dataclass(frozen=True, slots=True)
class Command:
    seq: int
    port_cdeg: int
    starboard_cdeg: int
    flags: int = 0
    auth: Auth | None = None


@dataclass(frozen=True, slots=True)
class Open:
    flags: int = 0
    max_frame_bytes: int = 0  # the largest frame the host takes in one packet; 0 = the medium's default
    auth: Auth | None = None


Frame = Union[Hello, ImuFrame, Status, Command, Open]

_HELLO = struct.Struct("<8BIHBBI")
_HELLO_BYTES = 1 + _HELLO.size + 2
_IMU_HEAD = struct.Struct("<BBI6h")
_IMU_NEXT = struct.Struct("<H6h")
_STATUS = struct.Struct("<BBIHHhhHH")
COMMAND_AGE_MAX_US = 0xFFFF * 10
_STATUS_BYTES = _STATUS.size + 2
_COMMAND = struct.Struct("<BHhhB")
_COMMAND_BYTES = _COMMAND.size + 2
_OPEN = struct.Struct("<BBB")
_OPEN_BYTES = _OPEN.size + 2
_AUTH = struct.Struct("<I")
_AUTH_BYTES = _AUTH.size + AUTH_TAG_BYTES
_CRC = struct.Struct("<H")


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection); check 0x29B1."""
    return binascii.crc_hqx(data, 0xFFFF)


def _seal(body: bytes) -> bytes:
    return body + _CRC.pack(crc16(body))


def auth_tag(key: bytes, session_nonce: int, signed: bytes) -> bytes:
    """HMAC-SHA256(key, nonce_le32 || signed)[:8]: `signed` is the frame up to the tag."""
    mac = hmac.new(key, struct.pack("<I", session_nonce) + signed, hashlib.sha256)
    return mac.digest()[:AUTH_TAG_BYTES]


def encode_hello(h: Hello) -> bytes:
    body = bytes([FrameType.HELLO]) + _HELLO.pack(
        h.protocol_version,
        *h.firmware_version,
        h.whoami,
        h.accel_fs_code,
        h.gyro_fs_code,
        h.odr_code,
        h.board_uid,
        h.failsafe_ms,
        h.max_samples_per_frame,
        (h.flags & 0x0F) | ((h.transport & 0x03) << 4),
        h.session_nonce,
    )
    return _seal(body)


def encode_imu(samples: tuple[ImuSample, ...] | list[ImuSample]) -> bytes:
    """Batch consecutive samples; each later sample is stored as a u16 time step."""
    if not 1 <= len(samples) <= MAX_SAMPLES_PER_FRAME:
        raise ValueError(f"an IMU frame holds 1..{MAX_SAMPLES_PER_FRAME} samples")
    first = samples[0]
    parts = [_IMU_HEAD.pack(FrameType.IMU, first.seq & 0xFF, first.t_us & 0xFFFFFFFF,
                            first.gx, first.gy, first.gz, first.ax, first.ay, first.az)]
    prev = first
    for s in samples[1:]:
        dt = (s.t_us - prev.t_us) & 0xFFFFFFFF
        if dt > 0xFFFF or s.seq != (prev.seq + 1) & 0xFF:
            raise ValueError("batched samples must be consecutive and < 65.536 ms apart")
        parts.append(_IMU_NEXT.pack(dt, s.gx, s.gy, s.gz, s.ax, s.ay, s.az))
        prev = s
    return _seal(b"".join(parts))


def encode_status(s: Status) -> bytes:
    age = min(s.command_age_us, COMMAND_AGE_MAX_US) // 10
    return _seal(_STATUS.pack(FrameType.STATUS, s.flags, s.t_us & 0xFFFFFFFF,
                              s.last_command_seq & 0xFFFF, age, s.port_cdeg, s.starboard_cdeg,
                              s.crc_errors & 0xFFFF, s.commands_rejected & 0xFFFF))


def _with_auth(body: bytes, key: bytes | None, counter: int, nonce: int) -> bytes:
    if key is None:
        return _seal(body)
    signed = body + _AUTH.pack(counter & 0xFFFFFFFF)
    return _seal(signed + auth_tag(key, nonce, signed))


_AUTH_BIT = int(CommandFlag.AUTH)  # plain ints: IntEnum arithmetic is slow on the hot path
_COMMAND_TYPE = int(FrameType.COMMAND)


def encode_command(seq: int, port_cdeg: int, starboard_cdeg: int, flags: int = 0, *,
                   key: bytes | None = None, counter: int = 0, nonce: int = 0) -> bytes:
    """A COMMAND; with `key` it carries `counter` and an HMAC tag bound to `nonce`."""
    if key is None:
        body = _COMMAND.pack(_COMMAND_TYPE, seq & 0xFFFF, port_cdeg, starboard_cdeg, flags & ~_AUTH_BIT)
        return body + _CRC.pack(binascii.crc_hqx(body, 0xFFFF))
    body = _COMMAND.pack(_COMMAND_TYPE, seq & 0xFFFF, port_cdeg, starboard_cdeg, flags | _AUTH_BIT)
    return _with_auth(body, key, counter, nonce)


def encode_open(max_frame_bytes: int = 0, *, key: bytes | None = None, counter: int = 0,
                nonce: int = 0) -> bytes:
    """OPEN; `max_frame_bytes` tells the board how large a packet the host takes (BLE: MTU - 3)."""
    flags = CommandFlag.AUTH if key is not None else 0
    return _with_auth(_OPEN.pack(FrameType.OPEN, flags, min(max_frame_bytes, MAX_FRAME_BYTES)), key,
                      counter, nonce)


def encode(frame: Frame) -> bytes:
    """Encode any frame; authenticated frames keep the tag they carry."""
    if isinstance(frame, Hello):
        return encode_hello(frame)
    if isinstance(frame, ImuFrame):
        return encode_imu(frame.samples)
    if isinstance(frame, Status):
        return encode_status(frame)
    if isinstance(frame, Command):
        body = _COMMAND.pack(FrameType.COMMAND, frame.seq, frame.port_cdeg,
                             frame.starboard_cdeg, frame.flags)
    else:
        body = _OPEN.pack(FrameType.OPEN, frame.flags, frame.max_frame_bytes)
    if frame.auth is not None:
        body += _AUTH.pack(frame.auth.counter) + frame.auth.tag
    return _seal(body)


def _auth_fields(data: bytes, at: int, flags: int) -> Auth | None:
    if not flags & CommandFlag.AUTH:
        return None
    (counter,) = _AUTH.unpack_from(data, at)
    return Auth(counter, bytes(data[at + 4:at + 4 + AUTH_TAG_BYTES]))


def _expect(n: int, want: int, name: str) -> None:
    if n < want:
        raise FrameError("truncated", f"{name} frame of {n} bytes, needs {want}")
    if n > want:
        raise FrameError("oversize", f"{name} frame of {n} bytes, needs {want}")


def decode(data: bytes) -> Frame:
    """Validate and decode one bare frame (no COBS). Raises FrameError."""
    n = len(data)
    if n > MAX_FRAME_BYTES:
        raise FrameError("oversize", f"{n} bytes, the limit is {MAX_FRAME_BYTES}")
    if n < 3:
        raise FrameError("truncated", f"{n} bytes, a frame has at least 3")
    (crc,) = _CRC.unpack_from(data, n - 2)
    if crc != crc16(data[:-2]):
        raise FrameError("crc", f"CRC {crc:#06x} != computed {crc16(data[:-2]):#06x}")
    kind = data[0]
    if kind == FrameType.IMU:
        return _decode_imu(data)
    if kind == FrameType.STATUS:
        _expect(n, _STATUS_BYTES, "STATUS")
        _, flags, t_us, seq, age, port, stbd, crc_err, rejected = _STATUS.unpack_from(data)
        return Status(flags, t_us, seq, port, stbd, crc_err, rejected, age * 10)
    if kind == FrameType.HELLO:
        _expect(n, _HELLO_BYTES, "HELLO")
        (ver, fw0, fw1, fw2, who, afs, gfs, odr, uid, failsafe, batch, flags,
         nonce) = _HELLO.unpack_from(data, 1)
        return Hello(ver, (fw0, fw1, fw2), who, afs, gfs, odr, uid, failsafe, batch,
                     flags & 0x0F, (flags >> 4) & 0x03, nonce)
    if kind == FrameType.COMMAND:
        if n < _COMMAND_BYTES:
            _expect(n, _COMMAND_BYTES, "COMMAND")
        _, seq, port, stbd, flags = _COMMAND.unpack_from(data)
        _expect(n, _COMMAND_BYTES + (_AUTH_BYTES if flags & CommandFlag.AUTH else 0), "COMMAND")
        return Command(seq, port, stbd, flags, _auth_fields(data, _COMMAND.size, flags))
    if kind == FrameType.OPEN:
        if n < _OPEN_BYTES:
            _expect(n, _OPEN_BYTES, "OPEN")
        _, flags, max_frame = _OPEN.unpack_from(data)
        _expect(n, _OPEN_BYTES + (_AUTH_BYTES if flags & CommandFlag.AUTH else 0), "OPEN")
        return Open(flags, max_frame, _auth_fields(data, _OPEN.size, flags))
    raise FrameError("unknown_type", f"frame type {kind:#04x}")


def _decode_imu(data: bytes) -> ImuFrame:
    n = len(data)
    if n == IMU_FIRST_BYTES:  # the common case, kept short
        _, *fields = _IMU_HEAD.unpack_from(data)
        return ImuFrame((ImuSample(*fields),))
    if n < IMU_FIRST_BYTES:
        raise FrameError("truncated", f"IMU frame of {n} bytes, needs {IMU_FIRST_BYTES}")
    extra, rem = divmod(n - IMU_FIRST_BYTES, IMU_NEXT_BYTES)
    if rem:
        raise FrameError("bad_length", f"IMU frame of {n} bytes is not 20 + 14*k")
    _, seq, t_us, gx, gy, gz, ax, ay, az = _IMU_HEAD.unpack_from(data)
    samples = [ImuSample(seq, t_us, gx, gy, gz, ax, ay, az)]
    at = _IMU_HEAD.size
    for _ in range(extra):
        dt, gx, gy, gz, ax, ay, az = _IMU_NEXT.unpack_from(data, at)
        at += IMU_NEXT_BYTES
        seq = (seq + 1) & 0xFF
        t_us = (t_us + dt) & 0xFFFFFFFF
        samples.append(ImuSample(seq, t_us, gx, gy, gz, ax, ay, az))
    return ImuFrame(tuple(samples))


def verify_auth(frame: Command | Open, raw: bytes, key: bytes, nonce: int) -> bool:
    """True when `raw` (the bare frame) carries a tag that `key` and `nonce` produce."""
    if frame.auth is None:
        return False
    signed = raw[: len(raw) - 2 - AUTH_TAG_BYTES]
    return hmac.compare_digest(auth_tag(key, nonce, signed), frame.auth.tag)


def cobs_frame(frame: bytes) -> bytes:
    """Stream form of a frame: COBS-encoded, ended by a 0x00 delimiter."""
    encoded: bytes = cobs.encode(frame)
    return encoded + b"\x00"


class Packetizer:
    """Splits a COBS byte stream into bare frames, resynchronising at each 0x00.

    Bytes that do not COBS-decode, or a run longer than any frame can be, are
    counted as one resync and dropped; the next delimiter starts afresh.
    """

    MAX_ENCODED = MAX_FRAME_BYTES + MAX_FRAME_BYTES // 254 + 1

    def __init__(self) -> None:
        self._buf = bytearray()
        self._discarding = False
        self.resyncs = 0

    def feed(self, data: bytes) -> list[bytes]:
        frames: list[bytes] = []
        if not data:
            return frames
        if self._buf:
            self._buf += data
            data = bytes(self._buf)
        *complete, tail = data.split(b"\x00")
        for chunk in complete:
            if self._discarding:
                self._discarding = False
                continue
            if not chunk:
                continue
            try:
                frames.append(cobs.decode(chunk))
            except cobs.DecodeError:
                self.resyncs += 1
        if len(tail) > self.MAX_ENCODED:
            if not self._discarding:
                self.resyncs += 1
            self._discarding = True
            tail = b""
        self._buf = bytearray(tail)
        return frames


class TimeUnwrapper:
    """Board time (wrapping u32 us) -> monotonic int us since the first sample.

    A step of 2^31 us or more is read as going backwards (a stale frame),
    which the caller drops; nothing legitimate waits 35 minutes between samples.
    """

    def __init__(self) -> None:
        self._last_raw: int | None = None
        self._last = 0

    def reset(self) -> None:
        self._last_raw = None
        self._last = 0

    def unwrap(self, raw_us: int) -> int:
        if self._last_raw is None:
            self._last_raw = raw_us
            return 0
        d = (raw_us - self._last_raw) & 0xFFFFFFFF
        if d >= 0x80000000:
            return self._last - (0x100000000 - d)
        self._last_raw = raw_us
        self._last += d
        return self._last
