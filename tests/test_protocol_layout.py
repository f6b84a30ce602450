"""Frame layouts built by hand from docs/protocol.md's tables, with struct and binascii only.

The vectors are encoded by hpsctl's codec; these bytes are not, so a layout
bug in the codec (and in vectors made with it) shows up here. The firmware
is held to the same vectors by its host tests.
"""

from __future__ import annotations

import binascii
import hashlib
import hmac
import struct

from hpsctl import protocol as p

KEY = bytes(range(16))
NONCE = 0x01020304


def crc(body: bytes) -> bytes:
    return struct.pack("<H", binascii.crc_hqx(body, 0xFFFF))


def tag(body: bytes, nonce: int = NONCE, epoch: int | None = None) -> bytes:
    prefix = struct.pack("<I", nonce) + (b"" if epoch is None else struct.pack("<H", epoch))
    return hmac.new(KEY, prefix + body, hashlib.sha256).digest()[:8]


def test_hello_layout() -> None:
    # offsets 0..35 of the HELLO table: type, version, fw x3, whoami, afs, gfs, odr, uid, failsafe, batch,
    # flags (bits 4-5 transport, bit 6 opened), nonce, reset cause, last_counter, challenge, t_us, epoch
    body = (bytes([0x01, 2, 1, 2, 3, 0x6A, 2, 3, 5]) + struct.pack("<I", 0xDEADBEEF) + struct.pack("<H", 300)
            + bytes([4, 0x01 | 0x02 | (1 << 4) | 0x40]) + struct.pack("<I", NONCE) + bytes([0x20])
            + struct.pack("<I", 777) + struct.pack("<I", 0xABCDEF01) + struct.pack("<I", 0xFFFFFFF0)
            + struct.pack("<H", 513))
    assert len(body) == 36
    raw = body + tag(body) + crc(body + tag(body))
    assert len(raw) == 46
    h = p.decode(raw)
    assert isinstance(h, p.Hello)
    assert (h.protocol_version, h.firmware_version, h.whoami, h.accel_fs_code, h.gyro_fs_code, h.odr_code) == \
        (2, (1, 2, 3), 0x6A, 2, 3, 5)
    assert (h.board_uid, h.failsafe_ms, h.max_samples_per_frame, h.flags, h.transport) == \
        (0xDEADBEEF, 300, 4, 0x43, 1)
    assert h.flags & p.HelloFlag.OPENED and h.flags & p.HelloFlag.AUTH_REQUIRED
    assert (h.session_nonce, h.reset_cause, h.last_counter, h.challenge) == (NONCE, 0x20, 777, 0xABCDEF01)
    assert (h.t_us, h.epoch) == (0xFFFFFFF0, 513)
    assert h.tag == tag(body) and p.verify(raw, KEY, NONCE)
    assert p.encode(h) == raw
    assert len(body + crc(body)) == 38 and p.decode(body + crc(body)).tag is None  # type: ignore[union-attr]


def test_status_layout() -> None:
    flags = 0x01 | 0x08 | (4 << 5)  # failsafe, session open, last refusal: auth
    body = (bytes([0x03, flags]) + struct.pack("<IHHhhHH", 0x11223344, 0xBEEF, 1234, -4500, 4500, 7, 65535))
    raw = body + crc(body)
    assert len(raw) == 20
    s = p.decode(raw)
    assert isinstance(s, p.Status)
    assert (s.flags, s.t_us, s.last_command, s.command_age_us, s.port_cdeg, s.starboard_cdeg) == \
        (flags, 0x11223344, 0xBEEF, 12340, -4500, 4500)
    assert (s.crc_errors, s.commands_rejected, s.failsafe, s.refusal) == (7, 65535, True, p.Refusal.AUTH)
    signed = body + tag(body, epoch=7) + crc(body + tag(body, epoch=7))
    assert len(signed) == 28 and p.decode(signed).tag == tag(body, epoch=7)  # type: ignore[union-attr]
    assert p.verify(signed, KEY, NONCE, 7) and not p.verify(signed, KEY, NONCE, 6)


def test_command_layout() -> None:
    body = bytes([0x10, 0x01 | 0x02]) + struct.pack("<Ihh", 0x89ABCDEF, -4500, 4500)
    assert p.encode_command(0x89ABCDEF, -4500, 4500, 0x03) == body + crc(body)
    signed = bytes([0x10, 0x80]) + struct.pack("<Ihh", 5, 100, -100)
    raw = signed + tag(signed) + crc(signed + tag(signed))
    assert len(raw) == 20  # one BLE write without response at the default MTU
    assert p.encode_command(5, 100, -100, key=KEY, nonce=NONCE) == raw


def test_open_layout() -> None:
    body = bytes([0x11, 0x00, 2, 244]) + struct.pack("<I", 0x0A0B0C0D)
    assert p.encode_open(0x0A0B0C0D, 244) == body + crc(body)
    signed = bytes([0x11, 0x80, 2, 0]) + struct.pack("<II", 0x0A0B0C0D, 9)
    raw = signed + tag(signed) + crc(signed + tag(signed))
    assert len(raw) == 22
    assert p.encode_open(0x0A0B0C0D, 0, key=KEY, counter=9, nonce=NONCE) == raw
    o = p.decode(raw)
    assert isinstance(o, p.Open) and (o.challenge, o.counter, o.protocol_version) == (0x0A0B0C0D, 9, 2)


def test_imu_layout() -> None:
    body = struct.pack("<BBI6h", 0x02, 7, 0xDEADBEEF, 1, -2, 3, -4, 5, -6)
    body += struct.pack("<H6h", 10000, 11, 12, 13, 14, 15, 16)
    raw = body + crc(body)
    frame = p.decode(raw)
    assert isinstance(frame, p.ImuFrame)
    a, b = frame.samples
    assert (a.seq, a.t_us, a.gx, a.gy, a.gz, a.ax, a.ay, a.az) == (7, 0xDEADBEEF, 1, -2, 3, -4, 5, -6)
    assert (b.seq, b.t_us, b.gx, b.az) == (8, (0xDEADBEEF + 10000) & 0xFFFFFFFF, 11, 16)
    signed = body + tag(body, epoch=2) + crc(body + tag(body, epoch=2))
    assert len(signed) == 20 + 14 + 8
    assert p.decode(signed).samples == frame.samples  # type: ignore[union-attr]
    assert p.encode_imu(frame.samples, key=KEY, nonce=NONCE, epoch=2) == signed
