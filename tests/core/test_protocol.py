"""The codec against the shared vectors, plus hand-built bytes the vectors cannot fake."""

from __future__ import annotations

import binascii
from typing import Any

import pytest

from hpsctl.core import protocol as p
from tests.vectors.generate import hello as make_hello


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


def test_error_vectors_are_refused_with_their_kind(vectors: dict[str, Any]) -> None:
    kinds = set()
    for v in vectors["errors"]:
        with pytest.raises(p.FrameError) as info:
            p.decode(bytes.fromhex(v["hex"]))
        assert info.value.kind == v["error"], v["name"]
        kinds.add(v["error"])
    assert kinds == {"crc", "truncated", "oversize", "unknown_type", "bad_length", "version"}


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


def test_a_restarted_packetizer_forgets_the_old_streams_unfinished_frame_and_keeps_its_count() -> None:
    rx = p.Packetizer()
    good = p.encode_command(1, 0, 0)
    assert rx.feed(b"\x00\x00" + p.cobs_frame(good)[:4]) == []
    rx.restart()
    assert rx.feed(p.cobs_frame(good)) == [good]
    assert rx.feed(b"\x55" * 600) == [] and rx.resyncs == 1
    rx.restart()
    assert rx.feed(p.cobs_frame(good)) == [good] and rx.resyncs == 1  # not discarding the new stream's first


def test_tags_verify_only_with_the_key_the_nonce_and_the_bytes(vectors: dict[str, Any]) -> None:
    key = bytes.fromhex(vectors["auth"]["key_hex"])
    nonce = vectors["auth"]["session_nonce"]
    signed = [v for v in vectors["frames"] if v.get("auth_valid")]
    assert {v["type"] for v in signed} == {"HELLO", "IMU", "STATUS", "HEALTH", "COMMAND", "OPEN"}  # both directions
    for v in signed:
        raw = bytes.fromhex(v["hex"])
        frame = p.decode(raw)
        assert frame.tag is not None, v["name"]
        epoch = v.get("epoch")  # telemetry: the tag covers the board-time epoch too
        own = frame.session_nonce if isinstance(frame, p.Hello) else nonce  # a HELLO is signed with its nonce
        assert p.verify(raw, key, own, epoch), v["name"]
        assert not p.verify(raw, bytes(32), own, epoch), v["name"]
        assert not p.verify(raw, key, own ^ 1, epoch), v["name"]
        if epoch is not None:
            assert not p.verify(raw, key, own, epoch + 1), v["name"]  # a recording one wrap old
        flipped = bytearray(raw)
        flipped[3] ^= 0x01
        assert not p.verify(bytes(flipped), key, own, epoch), v["name"]


def test_batch_refuses_gaps() -> None:
    s = [p.ImuSample(1, 0, 0, 0, 0, 0, 0, 0), p.ImuSample(3, 10, 0, 0, 0, 0, 0, 0)]
    with pytest.raises(ValueError):
        p.encode_imu(s)


def test_an_imu_frame_of_seventeen_samples_is_refused_not_read(vectors: dict[str, Any]) -> None:
    v = next(v for v in vectors["errors"] if "17 samples" in v["name"])
    raw = bytes.fromhex(v["hex"])
    assert len(raw) == p.MAX_FRAME_BYTES  # within the frame limit: only the sample count refuses it
    with pytest.raises(p.FrameError, match="oversize"):
        p.decode(raw)


@pytest.mark.parametrize(("max_frame", "keyed", "batch"), [(20, False, 1), (20, True, 1), (244, False, 16),
                                                            (244, True, 16), (34, False, 2), (41, True, 1),
                                                            (42, True, 2)])
def test_batch_size_follows_the_hosts_packet_size(max_frame: int, keyed: bool, batch: int) -> None:
    assert p.batch_for(max_frame, 16, keyed=keyed) == batch
    assert len(p.encode_imu([p.ImuSample(k, k, 0, 0, 0, 0, 0, 0) for k in range(batch)],
                            key=bytes(16) if keyed else None)) <= max(max_frame, 20 if not keyed else 28)


def test_frame_interval_follows_the_15_ms_rule() -> None:
    assert p.frame_interval_s(1, 104.0) == pytest.approx(1 / 104)
    assert p.frame_interval_s(4, 104.0) == pytest.approx(2 / 104)  # flushed at 15 ms, with 2 samples
    assert p.frame_interval_s(16, 416.0) == pytest.approx(7 / 416)


def test_the_ble_packet_sizes_of_the_vectors(vectors: dict[str, Any]) -> None:
    """The sizes that decide what one BLE packet carries (docs/protocol.md, "BLE"), as the codec makes them;
    the firmware's tests check its own against the same numbers."""
    ble = vectors["ble_packets"]
    key, nonce = bytes(16), 1
    sample, following = p.ImuSample(0, 0, 0, 0, 0, 0, 0, 0), p.ImuSample(1, 9615, 0, 0, 0, 0, 0, 0)
    status = p.Status(flags=0, t_us=0, last_command=0, port_cdeg=0, starboard_cdeg=0, crc_errors=0,
                      commands_rejected=0, command_age_us=0)
    made = {
        "imu_one_sample": len(p.encode_imu([sample])),
        "imu_one_sample_keyed": len(p.encode_imu([sample], key=key, nonce=nonce)),
        "imu_next_sample": len(p.encode_imu([sample, following])) - len(p.encode_imu([sample])),
        "status": len(p.encode_status(status)), "status_keyed": len(p.encode_status(status, key=key, nonce=nonce)),
        "health": len(p.encode_health(p.Health(t_us=0))),
        "health_keyed": len(p.encode_health(p.Health(t_us=0), key=key, nonce=nonce)),
        "command": len(p.encode_command(1, 0, 0, 0)),
        "command_keyed": len(p.encode_command(1, 0, 0, 0, key=key, nonce=nonce)),
        "open": len(p.encode_open(1)), "open_keyed": len(p.encode_open(1, key=key, counter=1, nonce=nonce)),
        "hello": len(p.encode_hello(make_hello())), "hello_keyed": len(p.encode_hello(make_hello(), key=key)),
    }
    assert made == ble["frame_bytes"]
    assert ble["default_payload"] == ble["default_mtu"] - ble["att_header_bytes"] == p.BLE_DEFAULT_PAYLOAD
    assert ble["keyed_min_payload"] == p.KEYED_MIN_PACKET == ble["keyed_min_mtu"] - ble["att_header_bytes"]
    assert ble["keyed_min_payload"] == max(ble["frame_bytes"]["imu_one_sample_keyed"],
                                           ble["frame_bytes"]["status_keyed"])
    # HEALTH needs no more than the others: one default notification unkeyed, the keyed minimum keyed
    assert ble["frame_bytes"]["health"] <= ble["default_payload"]
    assert ble["frame_bytes"]["health_keyed"] <= ble["keyed_min_payload"]
