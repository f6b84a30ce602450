"""The codec against the shared vectors, plus hand-built bytes the vectors cannot fake."""

from __future__ import annotations

import binascii
import struct
from typing import Any

import pytest

from hpsctl import protocol as p


def _fields(frame: p.Frame) -> dict[str, Any]:
    from tests.vectors.generate import fields

    return fields(frame)


def test_crc_check_value(vectors: dict[str, Any]) -> None:
    assert p.crc16(b"123456789") == int(vectors["crc"]["check"], 16) == 0x29B1
    assert p.crc16(b"123456789") != binascii.crc_hqx(b"123456789", 0)  # not XMODEM


def test_every_vector_decodes_to_its_fields_and_encodes_back(vectors: dict[str, Any]) -> None:
    assert vectors["frames"], "no frame vectors"
    for v in vectors["frames"]:
        raw = bytes.fromhex(v["hex"])
        frame = p.decode(raw)
        assert p.FrameType(raw[0]).name == v["type"], v["name"]
        assert _fields(frame) == v["fields"], v["name"]
        assert p.encode(frame) == raw, v["name"]
        assert p.cobs_frame(raw).hex() == v["cobs_hex"], v["name"]


def test_one_sample_imu_frame_fits_a_default_ble_notification(vectors: dict[str, Any]) -> None:
    one = next(v for v in vectors["frames"] if v["name"].startswith("imu one sample"))
    assert len(bytes.fromhex(one["hex"])) == 20


def test_imu_layout_by_hand() -> None:
    body = struct.pack("<BBI6h", 0x02, 7, 0xDEADBEEF, 1, -2, 3, -4, 5, -6)
    body += struct.pack("<H6h", 10000, 11, 12, 13, 14, 15, 16)
    raw = body + struct.pack("<H", binascii.crc_hqx(body, 0xFFFF))
    frame = p.decode(raw)
    assert isinstance(frame, p.ImuFrame)
    a, b = frame.samples
    assert (a.seq, a.t_us, a.gx, a.gy, a.gz, a.ax, a.ay, a.az) == (7, 0xDEADBEEF, 1, -2, 3, -4, 5, -6)
    assert (b.seq, b.t_us, b.gx, b.az) == (8, (0xDEADBEEF + 10000) & 0xFFFFFFFF, 11, 16)


def test_command_layout_by_hand() -> None:
    raw = p.encode_command(0x1234, -4500, 4500, p.CommandFlag.NEUTRAL)
    assert raw[:8] == bytes([0x10, 0x34, 0x12]) + struct.pack("<hh", -4500, 4500) + b"\x01"
    assert struct.unpack("<H", raw[8:])[0] == binascii.crc_hqx(raw[:8], 0xFFFF)


def test_error_vectors_are_refused_with_their_kind(vectors: dict[str, Any]) -> None:
    kinds = set()
    for v in vectors["errors"]:
        with pytest.raises(p.FrameError) as info:
            p.decode(bytes.fromhex(v["hex"]))
        assert info.value.kind == v["error"], v["name"]
        kinds.add(v["error"])
    assert kinds == {"crc", "truncated", "oversize", "unknown_type", "bad_length"}


def test_streams_recover_exactly_the_good_frames(vectors: dict[str, Any]) -> None:
    for v in vectors["streams"]:
        data = bytes.fromhex(v["hex"])
        rx = p.Packetizer()
        good, damaged = [], rx.resyncs
        # byte by byte, so that the split points cannot help
        chunks = [rx.feed(data[i:i + 1]) for i in range(len(data))]
        for raw in (f for chunk in chunks for f in chunk):
            try:
                p.decode(raw)
                good.append(raw.hex())
            except p.FrameError:
                damaged += 1
        assert good == v["frames_hex"], v["name"]
        assert damaged + rx.resyncs == v["damaged"], v["name"]


def test_packetizer_drops_a_run_longer_than_any_frame_then_resyncs() -> None:
    rx = p.Packetizer()
    good = p.encode_command(1, 0, 0)
    assert rx.feed(b"\x55" * 600) == []
    assert rx.resyncs == 1
    assert rx.feed(b"\x55" * 10 + b"\x00" + p.cobs_frame(good)) == [good]
    assert rx.resyncs == 1


def test_auth_tag_verifies_only_with_key_nonce_and_bytes(vectors: dict[str, Any]) -> None:
    key = bytes.fromhex(vectors["auth"]["key_hex"])
    nonce = vectors["auth"]["session_nonce"]
    for v in vectors["frames"]:
        if not v.get("auth_valid"):
            continue
        raw = bytes.fromhex(v["hex"])
        frame = p.decode(raw)
        assert isinstance(frame, (p.Command, p.Open))
        assert p.verify_auth(frame, raw, key, nonce)
        assert not p.verify_auth(frame, raw, bytes(32), nonce)
        assert not p.verify_auth(frame, raw, key, nonce ^ 1)


def test_batch_refuses_gaps() -> None:
    s = [p.ImuSample(1, 0, 0, 0, 0, 0, 0, 0), p.ImuSample(3, 10, 0, 0, 0, 0, 0, 0)]
    with pytest.raises(ValueError):
        p.encode_imu(s)


def test_time_unwrapper_crosses_the_u32_wrap() -> None:
    u = p.TimeUnwrapper()
    assert u.unwrap(0xFFFFFF00) == 0
    assert u.unwrap(0x00000010) == 0x110
    assert u.unwrap(0x00001000) == 0x1100
    assert u.unwrap(0x00000F00) < 0x1100  # backwards: the caller drops it
    assert u.unwrap(0x00002000) == 0x2100
