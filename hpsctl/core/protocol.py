"""Wire protocol v2: frames <-> bytes.

`docs/protocol.md` is the authority; this module and the firmware's
`hps_protocol.cpp` implement it and share `tests/vectors/protocol_v2.json`.

A frame is ``type:u8 | payload | [auth] | crc:u16le`` where the CRC is
CRC-16/CCITT-FALSE over every byte before it. Byte streams carry frames
COBS-encoded and ended by 0x00; datagrams and BLE notifications carry one
bare frame each. With a link key every frame, in both directions, carries
an 8-byte HMAC tag bound to the board's session nonce; this module encodes,
decodes and checks tags, and `hpsctl.core.session` decides what to trust.
"""

from __future__ import annotations

import binascii
import hashlib
import hmac
import struct
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum, IntFlag
from typing import ClassVar, Final, NamedTuple, Union

from cobs import cobs

__all__ = [
    "BLE_DEFAULT_PAYLOAD",
    "KEYED_MIN_PACKET",
    "MAX_FRAME_BYTES",
    "Command",
    "CommandFlag",
    "FrameError",
    "FrameType",
    "Health",
    "Hello",
    "HelloFlag",
    "ImuFrame",
    "ImuSample",
    "Open",
    "OpenFlag",
    "Packetizer",
    "Refusal",
    "ResetCause",
    "Status",
    "StatusFlag",
    "Transport",
    "Verified",
    "auth_tag",
    "batch_for",
    "cobs_frame",
    "crc16",
    "decode",
    "decode_verified",
    "encode",
    "encode_command",
    "encode_health",
    "encode_hello",
    "encode_imu",
    "encode_open",
    "encode_status",
    "epoch_near",
    "frame_interval_s",
    "reset_cause_text",
    "seal",
    "verify",
]

PROTOCOL_VERSION = 2
MAX_FRAME_BYTES = 244  # an ATT_MTU of 247 minus the 3-byte notification header
MAX_SAMPLES_PER_FRAME = 16
AUTH_TAG_BYTES = 8
CDEG_LIMIT = 9000  # commands beyond +-90.00 deg are malformed, not merely large
COUNTER_MAX: Final = 0xFFFFFFFF  # Final: the compiled build reads it from a C variable at each command

IMU_FIRST_BYTES = 20  # type, seq, t_us, 12 raw bytes, crc
IMU_NEXT_BYTES = 14  # dt_us, 12 raw bytes
BLE_DEFAULT_PAYLOAD = 20  # ATT_MTU 23 - 3
KEYED_MIN_PACKET = IMU_FIRST_BYTES + AUTH_TAG_BYTES  # 28: a signed one-sample IMU frame, or a signed STATUS


class FrameType(IntEnum):
    """The first byte of every frame (docs/protocol.md)."""
    HELLO = 0x01
    IMU = 0x02
    STATUS = 0x03
    HEALTH = 0x04  # only to a host whose OPEN asked for it (OpenFlag.HEALTH)
    COMMAND = 0x10
    OPEN = 0x11


class HelloFlag(IntFlag):
    """HELLO's flags byte (bits 4-5 hold the transport instead)."""
    AUTH_REQUIRED = 0x01
    OVERRIDE_INPUT = 0x02
    KEY_ERROR = 0x04  # the board's key is malformed: it refuses every command
    BUSY = 0x08  # this OPEN was refused: another host holds the session
    OPENED = 0x40  # this HELLO answers an OPEN that gave its sender the session (bits 4-5 are the transport)
    NONCE_RANDOM = 0x80  # the session nonce holds the board's crypto chip's random bits, not the boot counter's alone


_HELLO_FLAG_BITS = 0xCF


class Transport(IntEnum):
    """The medium a board's HELLO says it answers on."""
    USB = 0
    UDP = 1
    BLE = 2


class StatusFlag(IntFlag):
    """STATUS's flags byte (bits 5-7 hold the last refusal instead)."""
    FAILSAFE = 0x01
    OVERRIDE = 0x02
    IMU_FAULT = 0x04
    SESSION = 0x08
    COMMANDED = 0x10


# plain ints: IntFlag & is slow; Final, read from C variables in the compiled build (override: every tick)
_FAILSAFE_BIT: Final = int(StatusFlag.FAILSAFE)
_OVERRIDE_BIT: Final = int(StatusFlag.OVERRIDE)


class Refusal(IntEnum):
    """Why the board last refused a host frame: STATUS flags bits 5-7."""

    NONE = 0
    CRC = 1
    MALFORMED = 2
    VERSION = 3
    AUTH = 4
    STALE = 5
    RANGE = 6
    NO_SESSION = 7


class CommandFlag(IntFlag):
    """COMMAND's flags byte."""
    NEUTRAL = 0x01  # host asks for neutral fins (its data is stale, or open loop)
    CLOSE = 0x02  # host is leaving: fins neutral, session ends, STATUS at once
    AUTH = 0x80  # a tag follows the values


class OpenFlag(IntFlag):
    """OPEN's flags byte."""
    HEALTH = 0x01  # send this host HEALTH frames (a board that predates them ignores the bit)
    AUTH = 0x80  # counter and tag follow


class ResetCause(IntFlag):
    """SAMD21 PM.RCAUSE, as HELLO reports it."""

    POWER_ON = 0x01
    BROWN_OUT_1V2 = 0x02
    BROWN_OUT_3V3 = 0x04
    RESET_PIN = 0x10
    WATCHDOG = 0x20
    SOFTWARE = 0x40


RESET_CAUSE_WORDS = {ResetCause.POWER_ON: "power-on", ResetCause.BROWN_OUT_1V2: "brown-out (1.2 V)",
                     ResetCause.BROWN_OUT_3V3: "brown-out (3.3 V)", ResetCause.RESET_PIN: "reset pin",
                     ResetCause.WATCHDOG: "watchdog", ResetCause.SOFTWARE: "software reset"}


def reset_cause_text(code: int) -> str:
    """HELLO's reset cause as a user reads it: "watchdog", "power-on and reset pin", "none given"."""
    words = [text for bit, text in RESET_CAUSE_WORDS.items() if code & bit]
    unknown = code & ~sum(RESET_CAUSE_WORDS) & 0xFF
    if unknown:
        words.append(f"unknown bits {unknown:#04x}")
    return " and ".join(words) if words else "none given"


class FrameError(ValueError):
    """A frame that fails validation. `kind` is one of KINDS."""

    KINDS: ClassVar[tuple[str, ...]] = ("truncated", "oversize", "crc", "unknown_type", "bad_length", "version")

    def __init__(self, kind: str, detail: str) -> None:
        assert kind in self.KINDS
        super().__init__(f"{kind}: {detail}")
        self.kind = kind


@dataclass(frozen=True, slots=True, kw_only=True)
class Hello:
    """The board's HELLO: who it is, its IMU settings, its session nonce and counters, and the challenge it answers."""
    protocol_version: int
    firmware_version: tuple[int, int, int]
    whoami: int
    accel_fs_code: int
    gyro_fs_code: int
    odr_code: int
    board_uid: int
    failsafe_ms: int
    max_samples_per_frame: int
    flags: int  # HelloFlag bits (the transport is its own field)
    transport: int
    session_nonce: int
    reset_cause: int = 0
    last_counter: int = 0  # the highest host counter the board accepted this boot
    challenge: int = 0  # of the OPEN this HELLO answers
    t_us: int = 0  # board time when the HELLO was made
    epoch: int = 0  # how often board time has wrapped since boot, at t_us
    tag: bytes | None = None


class ImuSample(NamedTuple):
    """One raw LSM6DS3 reading: board counts, board time in wrapping u32 us.

    A NamedTuple: built once per sample on the loop's hot path, where a
    dataclass costs several times as much to construct.
    """

    seq: int
    t_us: int
    gx: int
    gy: int
    gz: int
    ax: int
    ay: int
    az: int


class ImuFrame(NamedTuple):
    """The samples of one IMU frame (and its tag, on a keyed link). A NamedTuple, like ImuSample: one is built
    per frame on the decode path, where a frozen dataclass costs twice as much to construct."""

    samples: tuple[ImuSample, ...]
    tag: bytes | None = None


@dataclass(frozen=True, slots=True, kw_only=True)
class Status:
    """The board's STATUS: the fins it holds, the last command it applied, its counts and the last refusal."""
    flags: int
    t_us: int
    last_command: int  # low 16 bits of the counter of the last applied COMMAND
    port_cdeg: int
    starboard_cdeg: int
    crc_errors: int
    commands_rejected: int
    command_age_us: int  # since last_command was applied; 10 us steps, saturates
    tag: bytes | None = None

    @property
    def failsafe(self) -> bool:
        """The board's failsafe has the fins neutral."""
        return bool(self.flags & _FAILSAFE_BIT)

    @property
    def override(self) -> bool:
        """The pilot's override input holds the fins."""
        return bool(self.flags & _OVERRIDE_BIT)

    @property
    def refusal(self) -> Refusal:
        """Why the board refused the last host frame it refused."""
        return Refusal((self.flags >> 5) & 0x07)


@dataclass(frozen=True, slots=True, kw_only=True)
class Health:
    """What the board itself lost (docs/protocol.md, HEALTH): running totals since boot, each wrapping at 2^16."""

    t_us: int
    pass_max_ms: int = 0  # the longest main-loop pass since the previous HEALTH; sent in 4 ms steps, up to 1020
    queue_drops: int = 0  # host frames its receive queue dropped, full (BLE's written-value queue)
    stream_resyncs: int = 0  # USB: runs of bytes that were not a frame
    tx_unsent: int = 0  # telemetry longer than the host takes, not sent
    tx_failed: int = 0  # frames the medium did not take
    imu_restarts: int = 0  # the IMU started again after a fault
    tag: bytes | None = None


@dataclass(frozen=True, slots=True, kw_only=True)
class Command:
    """A host COMMAND: the counter, each fin's deflection in centidegrees, the flags and the tag if keyed."""
    counter: int
    port_cdeg: int
    starboard_cdeg: int
    flags: int = 0
    tag: bytes | None = None


@dataclass(frozen=True, slots=True, kw_only=True)
class Open:
    """A host OPEN: the challenge the board must answer, the largest frame the host takes, flags, counter and tag."""
    challenge: int
    max_frame_bytes: int = 0  # the largest frame the host takes in one packet; 0 = the medium's default
    flags: int = 0
    protocol_version: int = PROTOCOL_VERSION
    counter: int = 0  # only with AUTH
    tag: bytes | None = None


Frame = Union[Hello, ImuFrame, Status, Health, Command, Open]

_HELLO = struct.Struct("<BB3BBBBBIHBBIBIIIH")
HELLO_BYTES = _HELLO.size + 2
_IMU_HEAD = struct.Struct("<BBI6h")
_IMU_TYPE = int(FrameType.IMU)
# tuple.__new__ builds a NamedTuple from a tuple of its fields in C, without the Python-level __new__ a call of
# the class runs (0.4 us of the 1.4 us that decoding a one-sample frame took): only where the arity is certain.
_new_tuple = tuple.__new__
crc_hqx = binascii.crc_hqx
_IMU_NEXT = struct.Struct("<H6h")
_STATUS = struct.Struct("<BBIHHhhHH")
STATUS_BYTES = _STATUS.size + 2
COMMAND_AGE_MAX_US = 0xFFFF * 10
_HEALTH = struct.Struct("<BBIHHHHH")
HEALTH_BYTES = _HEALTH.size + 2
PASS_STEP_MS = 4  # HEALTH's pass_max is sent in these steps, rounded down: 255 of them outlast the 1 s watchdog
_COMMAND = struct.Struct("<BBIhh")
COMMAND_BYTES = _COMMAND.size + 2
_OPEN = struct.Struct("<BBBBI")
OPEN_BYTES = _OPEN.size + 2
_COUNTER = struct.Struct("<I")
_CRC = struct.Struct("<H")
_NONCE = struct.Struct("<I")
_EPOCH = struct.Struct("<H")
MAX_IMU_BYTES = IMU_FIRST_BYTES + IMU_NEXT_BYTES * (MAX_SAMPLES_PER_FRAME - 1) + AUTH_TAG_BYTES


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection); check 0x29B1."""
    return binascii.crc_hqx(data, 0xFFFF)


def seal(body: bytes) -> bytes:
    """`body` with its CRC appended: a complete bare frame."""
    return body + _CRC.pack(binascii.crc_hqx(body, 0xFFFF))


def auth_tag(key: bytes, session_nonce: int, signed: bytes, epoch: int | None = None) -> bytes:
    """HMAC-SHA256(key, nonce_le32 [|| epoch_le16] || signed)[:8]: `signed` is the frame up to the tag.

    Telemetry (IMU, STATUS) carries the board-time epoch in its tag (not on the wire), so that a frame
    recorded one wrap of board time earlier (71.6 min) no longer verifies.
    """
    prefix = _NONCE.pack(session_nonce) + (b"" if epoch is None else _EPOCH.pack(epoch & 0xFFFF))
    return hmac.new(key, prefix + signed, hashlib.sha256).digest()[:AUTH_TAG_BYTES]


def _signed(body: bytes, key: bytes | None, nonce: int, epoch: int | None = None) -> bytes:
    return seal(body if key is None else body + auth_tag(key, nonce, body, epoch))


def _tagged(body: bytes, tag: bytes | None) -> bytes:
    return seal(body if tag is None else body + tag)


def _hello_body(h: Hello) -> bytes:
    return _HELLO.pack(FrameType.HELLO, h.protocol_version, *h.firmware_version, h.whoami,
                       h.accel_fs_code, h.gyro_fs_code, h.odr_code, h.board_uid, h.failsafe_ms,
                       h.max_samples_per_frame, (h.flags & _HELLO_FLAG_BITS) | ((h.transport & 0x03) << 4),
                       h.session_nonce, h.reset_cause, h.last_counter & COUNTER_MAX, h.challenge & COUNTER_MAX,
                       h.t_us & 0xFFFFFFFF, h.epoch & 0xFFFF)


def encode_hello(h: Hello, *, key: bytes | None = None) -> bytes:
    """HELLO; with `key` it is signed with the nonce it carries."""
    return _signed(_hello_body(h), key, h.session_nonce)


def _imu_body(samples: tuple[ImuSample, ...] | list[ImuSample]) -> bytes:
    if not 1 <= len(samples) <= MAX_SAMPLES_PER_FRAME:
        raise ValueError(f"an IMU frame holds 1..{MAX_SAMPLES_PER_FRAME} samples")
    first = samples[0]
    parts = [_IMU_HEAD.pack(FrameType.IMU, first.seq & 0xFF, first.t_us & 0xFFFFFFFF,
                            first.gx, first.gy, first.gz, first.ax, first.ay, first.az)]
    prev = first
    for s in samples[1:]:
        dt = (s.t_us - prev.t_us) & 0xFFFFFFFF
        if dt > 0xFFFF:
            raise ValueError("batched samples must be < 65.536 ms apart")
        if s.seq != (prev.seq + 1) & 0xFF:
            raise ValueError("batched samples must be consecutive")
        parts.append(_IMU_NEXT.pack(dt, s.gx, s.gy, s.gz, s.ax, s.ay, s.az))
        prev = s
    return b"".join(parts)


def encode_imu(samples: tuple[ImuSample, ...] | list[ImuSample], *, key: bytes | None = None,
               nonce: int = 0, epoch: int = 0) -> bytes:
    """Batch consecutive samples; each later sample is stored as a u16 time step. `epoch`: the
    board-time wraps since boot at the first sample, which a tag covers."""
    return _signed(_imu_body(samples), key, nonce, epoch)


def _status_body(s: Status) -> bytes:
    age = min(s.command_age_us, COMMAND_AGE_MAX_US) // 10
    return _STATUS.pack(FrameType.STATUS, s.flags, s.t_us & 0xFFFFFFFF, s.last_command & 0xFFFF, age,
                        s.port_cdeg, s.starboard_cdeg, s.crc_errors & 0xFFFF, s.commands_rejected & 0xFFFF)


def encode_status(s: Status, *, key: bytes | None = None, nonce: int = 0, epoch: int = 0) -> bytes:
    """STATUS as the board sends it (signed with `key` when given): for tests and the simulated board."""
    return _signed(_status_body(s), key, nonce, epoch)


def _health_body(h: Health) -> bytes:
    return _HEALTH.pack(FrameType.HEALTH, min(h.pass_max_ms // PASS_STEP_MS, 255), h.t_us & 0xFFFFFFFF,
                        h.queue_drops & 0xFFFF, h.stream_resyncs & 0xFFFF, h.tx_unsent & 0xFFFF, h.tx_failed & 0xFFFF,
                        h.imu_restarts & 0xFFFF)


def encode_health(h: Health, *, key: bytes | None = None, nonce: int = 0, epoch: int = 0) -> bytes:
    """HEALTH as the board sends it (signed with `key` when given): for tests and the simulated board."""
    return _signed(_health_body(h), key, nonce, epoch)


_AUTH_BIT = int(CommandFlag.AUTH)  # plain ints: IntFlag arithmetic is slow on the hot path
_COMMAND_TYPE = int(FrameType.COMMAND)
_HEALTH_BIT = int(OpenFlag.HEALTH)


def encode_command(counter: int, port_cdeg: int, starboard_cdeg: int, flags: int = 0, *,
                   key: bytes | None = None, nonce: int = 0) -> bytes:
    """A COMMAND; with `key` it carries an HMAC tag bound to `nonce`."""
    if key is None:
        return seal(_COMMAND.pack(_COMMAND_TYPE, flags & ~_AUTH_BIT, counter & COUNTER_MAX, port_cdeg,
                                  starboard_cdeg))
    body = _COMMAND.pack(_COMMAND_TYPE, flags | _AUTH_BIT, counter & COUNTER_MAX, port_cdeg, starboard_cdeg)
    return seal(body + auth_tag(key, nonce, body))


def encode_open(challenge: int, max_frame_bytes: int = 0, *, key: bytes | None = None, counter: int = 0,
                nonce: int = 0, health: bool = False) -> bytes:
    """OPEN; `max_frame_bytes` tells the board how large a packet the host takes (BLE: MTU - 3); `health` asks
    for HEALTH frames."""
    flags = (_AUTH_BIT if key is not None else 0) | (_HEALTH_BIT if health else 0)
    body = _OPEN.pack(FrameType.OPEN, flags, PROTOCOL_VERSION, min(max_frame_bytes, MAX_FRAME_BYTES),
                      challenge & COUNTER_MAX)
    if key is None:
        return seal(body)
    body += _COUNTER.pack(counter & COUNTER_MAX)
    return seal(body + auth_tag(key, nonce, body))


def encode(frame: Frame) -> bytes:
    """Encode any frame; authenticated frames keep the tag they carry."""
    if isinstance(frame, Hello):
        return _tagged(_hello_body(frame), frame.tag)
    if isinstance(frame, ImuFrame):
        return _tagged(_imu_body(frame.samples), frame.tag)
    if isinstance(frame, Status):
        return _tagged(_status_body(frame), frame.tag)
    if isinstance(frame, Health):
        return _tagged(_health_body(frame), frame.tag)
    if isinstance(frame, Command):
        flags = (frame.flags | _AUTH_BIT) if frame.tag is not None else (frame.flags & ~_AUTH_BIT)
        return _tagged(_COMMAND.pack(FrameType.COMMAND, flags, frame.counter, frame.port_cdeg,
                                     frame.starboard_cdeg), frame.tag)
    flags = (frame.flags | _AUTH_BIT) if frame.tag is not None else (frame.flags & ~_AUTH_BIT)
    body = _OPEN.pack(FrameType.OPEN, flags, frame.protocol_version, frame.max_frame_bytes, frame.challenge)
    if frame.tag is not None:
        body += _COUNTER.pack(frame.counter)
    return _tagged(body, frame.tag)


def _expect(n: int, want: int, name: str) -> None:
    if n < want:
        raise FrameError("truncated", f"{name} frame of {n} bytes, needs {want}")
    if n > want:
        raise FrameError("oversize", f"{name} frame of {n} bytes, needs {want}")


def _board_tag(data: bytes, plain: int, name: str) -> bytes | None:
    """A board frame is `plain` bytes, or `plain` + a tag: the tag, None, or a FrameError."""
    n = len(data)
    if n == plain:
        return None
    if n == plain + AUTH_TAG_BYTES:
        return bytes(data[n - 2 - AUTH_TAG_BYTES:n - 2])
    if n < plain:
        raise FrameError("truncated", f"{name} frame of {n} bytes, needs {plain}")
    if n > plain + AUTH_TAG_BYTES:
        raise FrameError("oversize", f"{name} frame of {n} bytes, needs {plain} or {plain + AUTH_TAG_BYTES}")
    raise FrameError("bad_length", f"{name} frame of {n} bytes, needs {plain} or {plain + AUTH_TAG_BYTES}")


def decode(data: bytes) -> Frame:
    """Validate and decode one bare frame (no COBS), in the spec's order of checks. Raises FrameError."""
    n = len(data)
    if n > MAX_FRAME_BYTES:
        raise FrameError("oversize", f"{n} bytes, the limit is {MAX_FRAME_BYTES}")
    if n < 3:
        raise FrameError("truncated", f"{n} bytes, a frame has at least 3")
    (crc,) = _CRC.unpack_from(data, n - 2)
    if crc != crc_hqx(data[:-2], 0xFFFF):
        raise FrameError("crc", f"CRC {crc:#06x} != computed {crc16(data[:-2]):#06x}")
    kind = data[0]
    if kind == _IMU_TYPE:
        if n == IMU_FIRST_BYTES:  # one sample, unkeyed: nearly all of the traffic, kept short
            return _new_tuple(ImuFrame, ((_new_tuple(ImuSample, _IMU_HEAD.unpack_from(data)[1:]),), None))
        return _decode_imu(data)
    decoder = _DECODERS.get(kind)
    if decoder is None:
        raise FrameError("unknown_type", f"frame type {kind:#04x}")
    return decoder(data)


def _decode_status(data: bytes) -> Status:
    tag = _board_tag(data, STATUS_BYTES, "STATUS")
    _, flags, t_us, last, age, port, stbd, crc_err, rejected = _STATUS.unpack_from(data)
    return Status(flags=flags, t_us=t_us, last_command=last, port_cdeg=port, starboard_cdeg=stbd,
                  crc_errors=crc_err, commands_rejected=rejected, command_age_us=age * 10, tag=tag)


def _decode_health(data: bytes) -> Health:
    tag = _board_tag(data, HEALTH_BYTES, "HEALTH")
    _, steps, t_us, queue, resyncs, unsent, failed, restarts = _HEALTH.unpack_from(data)
    return Health(t_us=t_us, pass_max_ms=steps * PASS_STEP_MS, queue_drops=queue, stream_resyncs=resyncs,
                  tx_unsent=unsent, tx_failed=failed, imu_restarts=restarts, tag=tag)


def _decode_hello(data: bytes) -> Hello:
    if len(data) >= 4 and data[1] != PROTOCOL_VERSION:
        raise FrameError("version", f"HELLO of protocol version {data[1]}, this hpsctl speaks {PROTOCOL_VERSION}")
    tag = _board_tag(data, HELLO_BYTES, "HELLO")
    (_, ver, fw0, fw1, fw2, who, afs, gfs, odr, uid, failsafe, batch, flags, nonce, reset, last,
     challenge, t_us, epoch) = _HELLO.unpack_from(data)
    return Hello(protocol_version=ver, firmware_version=(fw0, fw1, fw2), whoami=who, accel_fs_code=afs,
                 gyro_fs_code=gfs, odr_code=odr, board_uid=uid, failsafe_ms=failsafe,
                 max_samples_per_frame=batch, flags=flags & _HELLO_FLAG_BITS, transport=(flags >> 4) & 0x03,
                 session_nonce=nonce, reset_cause=reset, last_counter=last, challenge=challenge, t_us=t_us,
                 epoch=epoch, tag=tag)


def _decode_command(data: bytes) -> Command:
    n = len(data)
    if n < COMMAND_BYTES:
        _expect(n, COMMAND_BYTES, "COMMAND")
    _, flags, counter, port, stbd = _COMMAND.unpack_from(data)
    authed = bool(flags & _AUTH_BIT)
    _expect(n, COMMAND_BYTES + (AUTH_TAG_BYTES if authed else 0), "COMMAND")
    return Command(counter=counter, port_cdeg=port, starboard_cdeg=stbd, flags=flags,
                   tag=bytes(data[_COMMAND.size:_COMMAND.size + AUTH_TAG_BYTES]) if authed else None)


def _decode_open(data: bytes) -> Open:
    n = len(data)
    if n >= 5 and data[2] != PROTOCOL_VERSION:
        raise FrameError("version", f"OPEN of protocol version {data[2]}")
    if n < OPEN_BYTES:
        _expect(n, OPEN_BYTES, "OPEN")
    _, flags, version, max_frame, challenge = _OPEN.unpack_from(data)
    authed = bool(flags & _AUTH_BIT)
    _expect(n, OPEN_BYTES + (_COUNTER.size + AUTH_TAG_BYTES if authed else 0), "OPEN")
    counter = _COUNTER.unpack_from(data, _OPEN.size)[0] if authed else 0
    at = _OPEN.size + _COUNTER.size
    return Open(challenge=challenge, max_frame_bytes=max_frame, flags=flags, protocol_version=version,
                counter=counter, tag=bytes(data[at:at + AUTH_TAG_BYTES]) if authed else None)



def _decode_imu(data: bytes) -> ImuFrame:
    n = len(data)
    if n == IMU_FIRST_BYTES:  # the common case, kept short
        _, *fields = _IMU_HEAD.unpack_from(data)
        return ImuFrame((ImuSample(*fields),))
    if n < IMU_FIRST_BYTES:
        raise FrameError("truncated", f"IMU frame of {n} bytes, needs {IMU_FIRST_BYTES}")
    extra, rem = divmod(n - IMU_FIRST_BYTES, IMU_NEXT_BYTES)
    tag = None
    if rem:
        extra, rem = divmod(n - IMU_FIRST_BYTES - AUTH_TAG_BYTES, IMU_NEXT_BYTES)
        if rem or extra < 0:
            raise FrameError("bad_length", f"IMU frame of {n} bytes is neither 20 + 14k nor 28 + 14k")
        tag = bytes(data[n - 2 - AUTH_TAG_BYTES:n - 2])
    if extra + 1 > MAX_SAMPLES_PER_FRAME:
        raise FrameError("oversize", f"IMU frame of {extra + 1} samples, at most {MAX_SAMPLES_PER_FRAME}")
    _, seq, t_us, gx, gy, gz, ax, ay, az = _IMU_HEAD.unpack_from(data)
    samples = [ImuSample(seq, t_us, gx, gy, gz, ax, ay, az)]
    at = _IMU_HEAD.size
    for _ in range(extra):
        dt, gx, gy, gz, ax, ay, az = _IMU_NEXT.unpack_from(data, at)
        at += IMU_NEXT_BYTES
        seq = (seq + 1) & 0xFF
        t_us = (t_us + dt) & 0xFFFFFFFF
        samples.append(ImuSample(seq, t_us, gx, gy, gz, ax, ay, az))
    return ImuFrame(tuple(samples), tag)


def verify(raw: bytes, key: bytes, nonce: int, epoch: int | None = None) -> bool:
    """True when the bare frame `raw` ends in a tag that `key`, `nonce` (and, for telemetry, `epoch`)
    produce (CRC not checked here)."""
    n = len(raw)
    if n < 2 + AUTH_TAG_BYTES + 1:
        return False
    at = n - 2 - AUTH_TAG_BYTES
    return hmac.compare_digest(auth_tag(key, nonce, raw[:at], epoch), raw[at:n - 2])


def epoch_near(t_us: int, ref_t_us: int, ref_epoch: int) -> int:
    """The wrap count of board time `t_us`, counted from a known (`ref_t_us`, `ref_epoch`) near it, on either side
    of a wrap: the epoch a telemetry frame's tag covers."""
    d = ((t_us - ref_t_us + 0x80000000) & 0xFFFFFFFF) - 0x80000000  # signed distance
    if d >= 0:
        return ref_epoch + (1 if t_us < ref_t_us else 0)  # forward, across the wrap or not
    return ref_epoch - (1 if t_us > ref_t_us else 0)  # backward, across the wrap or not


class Verified(NamedTuple):
    """A decoded frame and what its tag proved (`decode_verified`)."""
    frame: Frame
    authentic: bool  # its tag verifies with the key given (never without a key, or without a tag)
    epoch: int | None = None  # telemetry: the board-time epoch its tag was checked with


def decode_verified(data: bytes, key: bytes | None, nonce: int = 0,
                    near: tuple[int, int] | None = None) -> Verified:
    """`decode(data)`, and with `key`, whether its tag verifies (docs/protocol.md, "Authentication"): a HELLO's
    with its own session nonce, telemetry's (IMU, STATUS, HEALTH) with `nonce` and the epoch of its board time
    counted from `near` = (t_us, epoch) of the board session. Raises FrameError."""
    frame = decode(data)
    if key is None or frame.tag is None:
        return Verified(frame, False)
    if isinstance(frame, Hello):
        return Verified(frame, verify(data, key, frame.session_nonce))
    if near is None or isinstance(frame, (Command, Open)):
        return Verified(frame, False)  # no board session to check it against, or not a board frame
    t_us = frame.samples[0].t_us if isinstance(frame, ImuFrame) else frame.t_us
    epoch = epoch_near(t_us, *near)
    return Verified(frame, verify(data, key, nonce, epoch), epoch)


def cobs_frame(frame: bytes) -> bytes:
    """Stream form of a frame: COBS-encoded, ended by a 0x00 delimiter."""
    encoded: bytes = cobs.encode(frame)
    return encoded + b"\x00"


def batch_for(max_frame_bytes: int, cap: int, *, keyed: bool) -> int:
    """How many samples the board puts in one IMU frame for a host that takes `max_frame_bytes`."""
    first = IMU_FIRST_BYTES + (AUTH_TAG_BYTES if keyed else 0)
    if max_frame_bytes < first:
        return 1
    return max(1, min(cap, MAX_SAMPLES_PER_FRAME, (max_frame_bytes - first) // IMU_NEXT_BYTES + 1))


BATCH_FLUSH_US = 15_000  # a batched sample never waits longer than this


def frame_interval_s(batch: int, odr_hz: float) -> float:
    """How often the board sends an IMU frame: when it holds `batch` samples or the oldest is 15 ms old."""
    n = min(batch, int(BATCH_FLUSH_US * 1e-6 * odr_hz) + 1)
    return max(1, n) / odr_hz


class Packetizer:
    """Splits a COBS byte stream into bare frames, resynchronising at each 0x00.

    Bytes that do not COBS-decode, or a run longer than any frame can be, are
    counted as one resync and dropped; the next delimiter starts afresh.
    """

    MAX_ENCODED: ClassVar[int] = MAX_FRAME_BYTES + MAX_FRAME_BYTES // 254 + 1

    def __init__(self) -> None:
        self._buf = bytearray()
        self._discarding = False
        self.resyncs = 0

    def feed(self, data: bytes) -> list[bytes]:
        """Bytes from a stream link -> the COBS-decoded frames completed in them (garbage counted in `resyncs`)."""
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
                frame = cobs.decode(chunk)
            except cobs.DecodeError:
                frame = b""
            if frame:
                frames.append(frame)
            else:  # not COBS, or COBS of nothing (0x01 0x00): garbage, as the firmware counts it
                self.resyncs += 1
        if len(tail) > self.MAX_ENCODED:
            if not self._discarding:
                self.resyncs += 1
            self._discarding = True
            tail = b""
        self._buf = bytearray(tail)
        return frames

    def restart(self) -> None:
        """A new stream (the port opened again): the head of a frame the old one ended inside goes, since its tail
        never comes (a pty's or a USB port's hangup drops what was unread) and would spoil the new stream's first
        frame, the HELLO that answers the first OPEN. The resync count carries on."""
        self._buf = bytearray()
        self._discarding = False


# Each frame type's decoder but the IMU's (`decode` takes that one first: nearly all of the traffic).
_DECODERS: dict[int, Callable[[bytes], Frame]] = {
    FrameType.STATUS: _decode_status, FrameType.HEALTH: _decode_health, FrameType.HELLO: _decode_hello,
    FrameType.COMMAND: _decode_command, FrameType.OPEN: _decode_open,
}
