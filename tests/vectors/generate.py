"""Writes protocol_v2.json. Run only when the protocol changes:

    python tests/vectors/generate.py > tests/vectors/protocol_v2.json

The committed file is the contract; tests compare both implementations with
it, never with this script's current output. The frames are encoded with
hpsctl's codec, but their layout is pinned independently by
tests/core/test_protocol_layout.py (bytes built by hand from docs/protocol.md),
and every rule outcome below is written by hand, not computed.
"""

from __future__ import annotations

import json
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from hpsctl.core import protocol as p

KEY = bytes(range(0x10, 0x30))  # 32 bytes
OTHER_KEY = bytes(32)
NONCE = 0x12345678


def fields(frame: p.Frame) -> dict[str, object]:
    if isinstance(frame, p.ImuFrame):
        return {"samples": [s._asdict() for s in frame.samples],
                "tag_hex": None if frame.tag is None else frame.tag.hex()}
    d = asdict(frame)
    d["tag_hex"] = None if d.pop("tag") is None else frame.tag.hex()  # type: ignore[union-attr]
    if "firmware_version" in d:
        d["firmware_version"] = list(d["firmware_version"])
    return d


def entry(name: str, raw: bytes, **extra: object) -> dict[str, object]:
    frame = p.decode(raw)
    return {"name": name, "type": p.FrameType(raw[0]).name, "hex": raw.hex(),
            "cobs_hex": p.cobs_frame(raw).hex(), "fields": fields(frame), **extra}


def samples(n: int, seq: int = 250, t_us: int = 0xFFFFF000) -> list[p.ImuSample]:
    out = []
    t = t_us
    for k in range(n):
        out.append(p.ImuSample((seq + k) & 0xFF, t & 0xFFFFFFFF, 100 + k, -200 - k, 0,
                               -32768 + k, 32767 - k, 16393 + k))
        t += 9615 + (k % 2)
    return out


def hello(**changes: Any) -> p.Hello:
    base: dict[str, Any] = {
        "protocol_version": 2, "firmware_version": (0, 2, 0), "whoami": 0x69, "accel_fs_code": 0,
        "gyro_fs_code": 0, "odr_code": 4, "board_uid": 0xA1B2C3D4, "failsafe_ms": 300,
        "max_samples_per_frame": 16, "flags": int(p.HelloFlag.OVERRIDE_INPUT), "transport": int(p.Transport.USB),
        "session_nonce": NONCE, "reset_cause": int(p.ResetCause.POWER_ON), "last_counter": 0, "challenge": 0,
        "t_us": 1_000_000, "epoch": 0}
    base.update(changes)
    return p.Hello(**base)


def status(**changes: Any) -> p.Status:
    base: dict[str, Any] = {"flags": int(p.StatusFlag.SESSION | p.StatusFlag.COMMANDED), "t_us": 123456789,
                            "last_command": 65535, "port_cdeg": -4500, "starboard_cdeg": 4500, "crc_errors": 3,
                            "commands_rejected": 7, "command_age_us": 12340}
    base.update(changes)
    return p.Status(**base)


def health(**changes: Any) -> p.Health:
    base: dict[str, Any] = {"pass_max_ms": 12, "t_us": 0xFFFFFF00, "queue_drops": 2, "stream_resyncs": 65535,
                            "tx_unsent": 1, "tx_failed": 4, "imu_restarts": 0x0102}
    base.update(changes)
    return p.Health(**base)


EPOCH = 3  # the board-time wraps the signed telemetry vectors were made in


def frames() -> list[dict[str, object]]:
    keyed_hello = hello(whoami=0x6C, accel_fs_code=2, gyro_fs_code=3, odr_code=5, board_uid=1, failsafe_ms=500,
                        max_samples_per_frame=4,
                        flags=int(p.HelloFlag.AUTH_REQUIRED | p.HelloFlag.OVERRIDE_INPUT | p.HelloFlag.OPENED),
                        transport=int(p.Transport.UDP), reset_cause=int(p.ResetCause.WATCHDOG),
                        last_counter=41, challenge=0xCAFEF00D, t_us=0xFFFFF000, epoch=EPOCH)
    signed = {"auth_valid": True, "epoch": EPOCH}
    return [
        entry("hello LSM6DS3 2g 245dps 104Hz usb", p.encode_hello(hello())),
        entry("hello LSM6DS3TR-C, busy, after a brown-out",
              p.encode_hello(hello(whoami=0x6A, flags=int(p.HelloFlag.BUSY),
                                   reset_cause=int(p.ResetCause.BROWN_OUT_3V3), last_counter=0xFFFFFFFE,
                                   challenge=1, t_us=0, epoch=0xFFFF))),
        entry("hello LSM6DSOX 4g 2000dps 208Hz udp, keyed, signed, opened", p.encode_hello(keyed_hello, key=KEY),
              auth_valid=True),
        entry("hello with a malformed board key", p.encode_hello(hello(flags=int(p.HelloFlag.KEY_ERROR)))),
        entry("hello whose nonce holds the crypto chip's random bits",
              p.encode_hello(hello(flags=int(p.HelloFlag.OVERRIDE_INPUT | p.HelloFlag.NONCE_RANDOM)))),
        entry("imu one sample (20 bytes)", p.encode_imu(samples(1))),
        entry("imu three samples, counter and time wrap", p.encode_imu(samples(3, 254, 0xFFFFD000))),
        entry("imu sixteen samples (max, 230 bytes)", p.encode_imu(samples(16, 0, 0))),
        entry("imu one sample, signed (28 bytes)", p.encode_imu(samples(1), key=KEY, nonce=NONCE, epoch=EPOCH),
              **signed),
        entry("imu sixteen samples, signed (238 bytes)",
              p.encode_imu(samples(16, 0, 0), key=KEY, nonce=NONCE, epoch=EPOCH), **signed),
        entry("status", p.encode_status(status())),
        entry("status failsafe, age saturated, last refusal auth", p.encode_status(
            status(flags=int(p.StatusFlag.FAILSAFE) | (int(p.Refusal.AUTH) << 5), t_us=0, last_command=0, port_cdeg=0,
                   starboard_cdeg=0, crc_errors=0, commands_rejected=0, command_age_us=p.COMMAND_AGE_MAX_US))),
        entry("status signed, last refusal no_session", p.encode_status(
            status(flags=int(p.StatusFlag.SESSION) | (int(p.Refusal.NO_SESSION) << 5)), key=KEY, nonce=NONCE,
            epoch=EPOCH), **signed),
        entry("health (18 bytes: one default BLE notification)", p.encode_health(health())),
        entry("health, nothing lost, a pass of 1020 ms or more", p.encode_health(
            health(pass_max_ms=1020, t_us=0, queue_drops=0, stream_resyncs=0, tx_unsent=0, tx_failed=0,
                   imu_restarts=0))),
        entry("health signed (26 bytes)", p.encode_health(health(), key=KEY, nonce=NONCE, epoch=EPOCH), **signed),
        entry("command", p.encode_command(1, 1234, -1234)),
        entry("command neutral, counter 2^32 - 1", p.encode_command(0xFFFFFFFF, 0, 0, p.CommandFlag.NEUTRAL)),
        entry("command authenticated (20 bytes: one default BLE write)",
              p.encode_command(42, -250, 250, key=KEY, nonce=NONCE), auth_valid=True),
        entry("command close, authenticated", p.encode_command(
            43, 0, 0, p.CommandFlag.CLOSE | p.CommandFlag.NEUTRAL, key=KEY, nonce=NONCE), auth_valid=True),
        entry("open", p.encode_open(0x01020304)),
        entry("open from a BLE central with MTU 247", p.encode_open(0xFFFFFFFF, 244)),
        entry("open authenticated", p.encode_open(0xCAFEF00D, 0, key=KEY, counter=1, nonce=NONCE), auth_valid=True),
        entry("open asking for HEALTH", p.encode_open(0x01020304, health=True)),
        entry("open authenticated, asking for HEALTH, MTU 247",
              p.encode_open(0xCAFEF00D, 244, key=KEY, counter=2, nonce=NONCE, health=True), auth_valid=True),
    ]


def errors() -> list[dict[str, object]]:
    good_imu = p.encode_imu(samples(1))
    bad_crc = bytearray(good_imu)
    bad_crc[-1] ^= 0x01
    flipped = bytearray(good_imu)
    flipped[8] ^= 0x10
    cmd = p.encode_command(1, 0, 0)
    imu17 = p.seal(p.encode_imu(samples(16, 0, 0))[:-2] + bytes(14))  # the shape of 17 samples: 244 bytes
    assert len(imu17) == 244
    v1_hello = p.seal(bytes([0x01, 0x01, 0, 1, 0, 0x69, 0, 0, 4]) + bytes(12))
    v1_open = p.seal(bytes([0x11, 0x00, 0xF4]))
    return [
        {"name": "bad crc", "hex": bytes(bad_crc).hex(), "error": "crc"},
        {"name": "bit flip in payload", "hex": bytes(flipped).hex(), "error": "crc"},
        {"name": "imu cut short", "hex": good_imu[:15].hex(), "error": "crc"},
        {"name": "two bytes", "hex": "0201", "error": "truncated"},
        {"name": "empty", "hex": "", "error": "truncated"},
        {"name": "imu 19 bytes with a valid crc", "hex": p.seal(good_imu[:17]).hex(), "error": "truncated"},
        {"name": "imu 21 bytes", "hex": p.seal(good_imu[:-2] + b"\x00").hex(), "error": "bad_length"},
        {"name": "imu of 17 samples (244 bytes: overflowed the v1 firmware)", "hex": imu17.hex(),
         "error": "oversize"},
        {"name": "status 21 bytes", "hex": p.seal(p.encode_status(status())[:-2] + b"\x00").hex(),
         "error": "bad_length"},
        {"name": "status 29 bytes", "hex": p.seal(p.encode_status(status())[:-2] + bytes(9)).hex(),
         "error": "oversize"},
        {"name": "health 19 bytes", "hex": p.seal(p.encode_health(health())[:-2] + b"\x00").hex(),
         "error": "bad_length"},
        {"name": "health 17 bytes", "hex": p.seal(p.encode_health(health())[:-3]).hex(), "error": "truncated"},
        {"name": "command claims auth but has no tag", "hex": p.seal(bytes([0x10, 0x80]) + cmd[2:10]).hex(),
         "error": "truncated"},
        {"name": "command with a tag it does not claim", "hex": p.seal(cmd[:-2] + bytes(8)).hex(),
         "error": "oversize"},
        {"name": "frame over 244 bytes", "hex": p.seal(b"\x02" + bytes(243)).hex(), "error": "oversize"},
        {"name": "unknown type 0x7f", "hex": p.seal(b"\x7f\x00\x00").hex(), "error": "unknown_type"},
        {"name": "a protocol v1 HELLO", "hex": v1_hello.hex(), "error": "version"},
        {"name": "a protocol v1 OPEN", "hex": v1_open.hex(), "error": "version"},
        {"name": "open of version 3", "hex": p.seal(bytes([0x11, 0, 3, 0]) + bytes(4)).hex(), "error": "version"},
    ]


def streams() -> list[dict[str, object]]:
    good_imu = p.encode_imu(samples(1))
    flipped = bytearray(good_imu)
    flipped[8] ^= 0x10
    a, b, c = (p.encode_imu(samples(1, s, 1000 * s)) for s in (1, 2, 3))
    return [
        {"name": "garbage, a bit flip and a truncated frame between good frames",
         "hex": (b"\x13\x37\xff\x00" + p.cobs_frame(a) + p.cobs_frame(bytes(flipped))
                 + p.cobs_frame(b)[:-6] + b"\x00" + p.cobs_frame(c)).hex(),
         "frames_hex": [a.hex(), c.hex()], "damaged": 3},
        {"name": "a partial frame at the start (port opened mid-stream)",
         "hex": (p.cobs_frame(a)[9:] + p.cobs_frame(b)).hex(), "frames_hex": [b.hex()], "damaged": 1},
        {"name": "two good frames back to back, empty chunks ignored",
         "hex": (b"\x00\x00" + p.cobs_frame(a) + b"\x00" + p.cobs_frame(b)).hex(),
         "frames_hex": [a.hex(), b.hex()], "damaged": 0},
        {"name": "COBS of nothing (0x01 0x00) is garbage, not a frame",
         "hex": (b"\x01\x00" + p.cobs_frame(a)).hex(), "frames_hex": [a.hex()], "damaged": 1},
        {"name": "a run longer than any frame, then a good frame",
         "hex": (b"\x01" * 400 + b"\x00" + p.cobs_frame(a)).hex(), "frames_hex": [a.hex()], "damaged": 1},
    ]


def cmd(counter: int, port: int, stbd: int, flags: int = 0, **auth: Any) -> str:
    return p.encode_command(counter, port, stbd, flags, **auth).hex()


def step(t_ms: int, hex_: str | None, outcome: str, fins: tuple[int, int], **more: Any) -> dict[str, Any]:
    """One host frame (or none) at t_ms and what the board does. Unless given: origin 0, no reply."""
    return {"t_ms": t_ms, "hex": hex_, "outcome": outcome, "fins": list(fins), **more}


CLOSE = p.CommandFlag.CLOSE | p.CommandFlag.NEUTRAL
NEUTRAL = p.CommandFlag.NEUTRAL


def board_rules() -> list[dict[str, Any]]:
    good_imu = p.encode_imu(samples(1))
    bad_crc = bytearray(good_imu)
    bad_crc[-1] ^= 0x01
    imu17 = p.seal(p.encode_imu(samples(16, 0, 0))[:-2] + bytes(14))
    v1_open = p.seal(bytes([0x11, 0x00, 0xF4]))
    v1_hello = p.seal(bytes([0x01, 0x01, 0, 1, 0, 0x69, 0, 0, 4]) + bytes(12))
    K: dict[str, Any] = {"key": KEY, "nonce": NONCE}
    return [
        {"name": "unkeyed: session, apply, clamp, stale, range, override, failsafe, close",
         "fin_limit_cdeg": 4500, "failsafe_ms": 300, "key_hex": None, "session_nonce": NONCE,
         "steps": [
             step(0, cmd(1, 500, -500), "no_session", (0, 0), refusal="no_session", rejected=1, session=False),
             step(0, p.encode_open(7, 244).hex(), "opened", (0, 0), reply="hello", challenge=7, max_frame_bytes=244,
                  session=True),
             step(0, cmd(10, 1000, -1000), "applied", (1000, -1000), last_counter=10, applied=10),
             step(10, cmd(10, 2000, -2000), "stale", (1000, -1000), refusal="stale", rejected=2),
             step(20, cmd(9, 2000, -2000), "stale", (1000, -1000), rejected=3),
             step(30, cmd(11, 6000, -6000), "applied", (4500, -4500)),
             step(40, cmd(12, 9001, 0), "range", (4500, -4500), refusal="range", rejected=4, last_counter=12,
                  applied=11),
             step(50, bytes(bad_crc).hex(), "crc", (4500, -4500), refusal="crc", crc_errors=1, rejected=4),
             step(60, cmd(13, 500, -500, NEUTRAL), "applied", (0, 0)),
             step(70, cmd(14, 500, -500), "applied", (500, -500), failsafe=False),
             step(370, None, "none", (500, -500), failsafe=False),
             step(371, None, "failsafe", (0, 0), failsafe=True, session=True),
             step(380, cmd(15, 300, -300), "applied", (300, -300), failsafe=False),
             step(390, None, "override", (0, 0), override=True),
             step(400, cmd(16, 700, -700), "override", (0, 0), last_counter=16, applied=15, rejected=4),
             step(691, None, "failsafe", (0, 0), failsafe=True),
             step(700, cmd(16, 700, -700), "stale", (0, 0), override=False, rejected=5),
             step(710, cmd(17, 700, -700), "applied", (700, -700), failsafe=False),
             step(720, "", "truncated", (700, -700), refusal="malformed", rejected=6),
             step(730, p.seal(b"\x7f\x00\x00").hex(), "unknown_type", (700, -700), rejected=7),
             step(740, p.encode_hello(hello()).hex(), "not a host frame", (700, -700), rejected=8),
             step(745, v1_hello.hex(), "not a host frame", (700, -700), refusal="malformed", rejected=9),
             step(750, v1_open.hex(), "version", (700, -700), refusal="version", rejected=10),
             step(760, imu17.hex(), "oversize", (700, -700), refusal="malformed", rejected=11),
             step(765, None, "override", (0, 0), override=True),
             step(770, cmd(18, 0, 0, CLOSE), "closed", (0, 0), reply="status", session=False, failsafe=True,
                  applied=18),
             step(775, None, "failsafe", (0, 0), override=False),
             step(780, cmd(19, 0, 0, CLOSE), "no_session", (0, 0), reply="status", refusal="no_session",
                  rejected=12, last_counter=18),
             step(790, cmd(20, 900, -900), "no_session", (0, 0), rejected=13),
             step(800, p.encode_open(3, key=KEY, counter=1, nonce=NONCE).hex(), "opened", (0, 0), reply="hello",
                  session=True, last_counter=18),  # no key here: AUTH, counter and tag are ignored
         ]},
        {"name": "keyed: plain OPEN gives the nonce only; forged, replayed, unsigned and other-boot frames refused",
         "fin_limit_cdeg": 4500, "failsafe_ms": 300, "key_hex": KEY.hex(), "session_nonce": NONCE,
         "steps": [
             step(0, p.encode_open(5).hex(), "hello only", (0, 0), reply="hello", challenge=5, session=False,
                  rejected=0),
             step(0, p.encode_open(6, key=OTHER_KEY, counter=1, nonce=NONCE).hex(), "auth", (0, 0), reply="hello",
                  refusal="auth", rejected=1, session=False, challenge=6),
             step(0, p.encode_open(7, key=KEY, counter=3, nonce=NONCE).hex(), "opened", (0, 0), reply="hello",
                  challenge=7, session=True, last_counter=3),
             step(0, p.encode_open(8, key=KEY, counter=3, nonce=NONCE).hex(), "stale", (0, 0), refusal="stale",
                  rejected=2, reply="hello", challenge=8),
             step(0, cmd(4, 100, -100), "auth", (0, 0), refusal="auth", rejected=3),
             step(10, cmd(5, 100, -100, **K), "applied", (100, -100), last_counter=5),
             step(20, cmd(5, 100, -100, **K), "stale", (100, -100), refusal="stale", rejected=4),
             step(30, cmd(4, 900, -900, **K), "stale", (100, -100), rejected=5),
             step(40, cmd(6, 900, -900, key=OTHER_KEY, nonce=NONCE), "auth", (100, -100), refusal="auth",
                  rejected=6),
             step(50, cmd(6, 900, -900, key=KEY, nonce=NONCE + 1), "auth", (100, -100), rejected=7, last_counter=5),
             step(60, cmd(6, 900, -900, **K), "applied", (900, -900)),
             # The checks before the tag: a forged frame from the holder with a spent counter is stale, one
             # from anyone else no_session, both without an HMAC; a forged CLOSE from anyone else gets no STATUS
             # (auth), a genuine one does.
             step(62, cmd(6, 900, -900, key=OTHER_KEY, nonce=NONCE), "stale", (900, -900), refusal="stale",
                  rejected=8, last_counter=6),
             step(64, cmd(7, 900, -900, key=OTHER_KEY, nonce=NONCE), "no_session", (900, -900), origin=9,
                  refusal="no_session", rejected=9, last_counter=6),
             step(66, cmd(7, 0, 0, CLOSE, key=OTHER_KEY, nonce=NONCE), "auth", (900, -900), origin=9,
                  refusal="auth", rejected=10, session=True),
             step(68, cmd(7, 0, 0, CLOSE, **K), "no_session", (900, -900), origin=9, reply="status",
                  refusal="no_session", rejected=11, session=True, last_counter=6),
             step(70, cmd(1000, 0, 0, CLOSE, **K), "closed", (0, 0), reply="status", session=False, failsafe=True,
                  last_counter=1000),
             step(80, p.encode_open(9, key=KEY, counter=999, nonce=NONCE).hex(), "stale", (0, 0), rejected=12,
                  reply="hello"),
             step(90, p.encode_open(9, key=KEY, counter=1001, nonce=NONCE).hex(), "opened", (0, 0),
                  reply="hello", session=True, last_counter=1001),
         ]},
        {"name": "one holder at a time: busy while active, taken over when idle, ended by the transport",
         "fin_limit_cdeg": 4500, "failsafe_ms": 300, "key_hex": None, "session_nonce": NONCE,
         "steps": [
             step(0, p.encode_open(1).hex(), "opened", (0, 0), origin=1, reply="hello", session=True),
             step(10, cmd(1, 100, -100), "applied", (100, -100), origin=1),
             step(100, p.encode_open(2).hex(), "no_session", (100, -100), origin=2, reply="hello", busy=True,
                  refusal="no_session", rejected=1, challenge=2),
             step(110, cmd(2, 900, -900), "no_session", (100, -100), origin=2, rejected=2, last_counter=1),
             step(120, cmd(2, 200, -200), "applied", (200, -200), origin=1, last_counter=2),
             step(421, None, "failsafe", (0, 0), failsafe=True, session=True),
             step(430, p.encode_open(3).hex(), "opened", (0, 0), origin=2, reply="hello", busy=False),
             step(440, cmd(3, 300, -300), "no_session", (0, 0), origin=1, rejected=3),
             step(450, cmd(3, 300, -300), "applied", (300, -300), origin=2),
             step(460, None, "session ended", (300, -300), end_session=True, session=False),
             step(470, cmd(4, 400, -400), "no_session", (300, -300), origin=2, rejected=4),
         ]},
        {"name": "keyed: a second host's OPEN while the first is active consumes no counter",
         "fin_limit_cdeg": 4500, "failsafe_ms": 300, "key_hex": KEY.hex(), "session_nonce": NONCE,
         "steps": [
             step(0, p.encode_open(1, key=KEY, counter=10, nonce=NONCE).hex(), "opened", (0, 0), origin=1,
                  reply="hello"),
             step(10, cmd(11, 100, -100, **K), "applied", (100, -100), origin=1),
             step(20, p.encode_open(2, key=KEY, counter=12, nonce=NONCE).hex(), "no_session", (100, -100),
                  origin=2, reply="hello", busy=True, last_counter=11),
             step(30, cmd(12, 200, -200, **K), "applied", (200, -200), origin=1, last_counter=12),
         ]},
        {"name": "UDP: the holder's session ends after 2 s without a valid frame",
         "fin_limit_cdeg": 4500, "failsafe_ms": 300, "key_hex": None, "session_nonce": NONCE,
         "session_timeout_ms": 2000,
         "steps": [
             step(0, p.encode_open(1).hex(), "opened", (0, 0), origin=7, reply="hello", session=True),
             step(10, cmd(1, 100, -100), "applied", (100, -100), origin=7),
             step(2010, None, "failsafe", (0, 0), session=True, failsafe=True),
             step(2011, None, "session ended", (0, 0), session=False),
             step(2020, cmd(2, 100, -100), "no_session", (0, 0), origin=7, rejected=1),
         ]},
        {"name": "a malformed board key refuses everything and never fails open",
         "fin_limit_cdeg": 4500, "failsafe_ms": 300, "key_hex": None, "key_error": True, "session_nonce": NONCE,
         "steps": [
             step(0, p.encode_open(1).hex(), "hello only", (0, 0), reply="hello", session=False),
             step(0, p.encode_open(1, key=KEY, counter=1, nonce=NONCE).hex(), "auth", (0, 0), refusal="auth",
                  rejected=1, reply="hello"),
             step(10, cmd(2, 100, -100), "auth", (0, 0), rejected=2),
             step(20, cmd(3, 100, -100, **K), "auth", (0, 0), rejected=3, session=False),
         ]},
        {"name": "an OPEN asking for HEALTH opens like any other; a HEALTH sent to the board is not a host frame",
         "fin_limit_cdeg": 4500, "failsafe_ms": 300, "key_hex": None, "session_nonce": NONCE,
         "steps": [
             step(0, p.encode_open(9, 244, health=True).hex(), "opened", (0, 0), reply="hello", challenge=9,
                  max_frame_bytes=244, session=True),
             step(10, cmd(1, 100, -100), "applied", (100, -100)),
             step(20, p.encode_health(health()).hex(), "not a host frame", (100, -100), refusal="malformed",
                  rejected=1),
         ]},
        {"name": "keyed: an authenticated OPEN asking for HEALTH opens; the flag is under the tag",
         "fin_limit_cdeg": 4500, "failsafe_ms": 300, "key_hex": KEY.hex(), "session_nonce": NONCE,
         "steps": [
             step(0, p.encode_open(5, 244, key=KEY, counter=1, nonce=NONCE, health=True).hex(), "opened", (0, 0),
                  reply="hello", session=True, last_counter=1),
             step(10, _flip_flag(p.encode_open(6, 244, key=KEY, counter=2, nonce=NONCE, health=True)), "auth",
                  (0, 0), refusal="auth", rejected=1, reply="hello", last_counter=1),
         ]},
    ]


def _flip_flag(frame: bytes) -> str:
    """`frame` with OPEN's HEALTH bit cleared and its CRC made good again: only the tag can tell."""
    body = bytearray(frame[:-2])
    body[1] &= ~int(p.OpenFlag.HEALTH) & 0xFF
    return p.seal(bytes(body)).hex()


def _h(**changes: Any) -> dict[str, Any]:
    """A HELLO in a host rule, by its fields; "challenge": "current" is the host's outstanding one. A signed
    HELLO (sign=True, or "other" for another key) also gets the auth-required flag."""
    return {"frame": "hello", "fields": changes}


OPENED = int(p.HelloFlag.OVERRIDE_INPUT | p.HelloFlag.OPENED)  # the answer to an OPEN that opened the session
PLAIN = int(p.HelloFlag.OVERRIDE_INPUT)  # any other HELLO


def host_rules() -> list[dict[str, Any]]:
    """Board frames at host times, and what the host must make of them (tests/core/test_session.py)."""
    N2, N3 = 0x0BADF00D, 0x600DCAFE
    return [
        {"name": "unkeyed: an unasked HELLO is not adopted; the answer is, and the counter continues the board's",
         "key_hex": None,
         "steps": [
             {"t_ms": 0, **_h(challenge=0, last_counter=500), "expect": {"verdict": "ignored", "phase": "waiting"}},
             {"t_ms": 1, "tick": True, "expect": {"open": "plain"}},
             {"t_ms": 2, **_h(challenge="current", last_counter=500, flags=OPENED),
              "expect": {"verdict": "new board session, open", "phase": "open", "board_sessions": 1}},
             {"t_ms": 10, "tick": True, "expect": {"open": None, "command_counter": 501}},
         ]},
        {"name": "unkeyed: after the first adopted HELLO, a last_counter may move the host's counter forward by at "
                 "most 4096 + 1000 per second since the last adopted HELLO (a forged one cannot push it far)",
         "key_hex": None,
         "steps": [
             {"t_ms": 0, **_h(challenge="current", last_counter=500, flags=OPENED),
              "expect": {"verdict": "new board session, open", "phase": "open"}},
             {"t_ms": 10, "tick": True, "expect": {"command_counter": 501}},
             {"t_ms": 20, **_h(challenge="current", last_counter=(1 << 31) - 300, flags=OPENED),
              "expect": {"verdict": "failed", "board_sessions": 1}},
             {"t_ms": 30, **_h(challenge="current", last_counter=501 + 4096 + 30, flags=OPENED),
              "expect": {"verdict": "same board"}},
             {"t_ms": 40, "tick": True, "expect": {"command_counter": 501 + 4096 + 30 + 1}},
             {"t_ms": 1040, **_h(challenge="current", last_counter=4628 + 4096 + 1000, flags=OPENED),
              "expect": {"verdict": "same board"}},
             {"t_ms": 1041, **_h(challenge="current", last_counter=9725 + 4096 + 2, flags=OPENED),
              "expect": {"verdict": "failed"}},
         ]},
        {"name": "keyed: an unsigned HELLO with the key-error flag is judged by its tag: counted as unauthenticated "
                 "and ignored; the board's signed answer opens the session",
         "key_hex": KEY.hex(),
         "steps": [
             {"t_ms": 0, **_h(challenge="current", flags=int(p.HelloFlag.KEY_ERROR | p.HelloFlag.AUTH_REQUIRED)),
              "expect": {"verdict": "failed", "unauthenticated": 1, "phase": "waiting"}},
             {"t_ms": 1, **_h(challenge="current", flags=PLAIN, sign=True),
              "expect": {"verdict": "new board session, opening", "board_sessions": 1}},
         ]},
        {"name": "unkeyed: an answer without the opened flag opens nothing",
         "key_hex": None,
         "steps": [
             {"t_ms": 0, **_h(challenge="current", flags=PLAIN), "expect": {"verdict": "ignored", "phase": "waiting"}},
         ]},
        {"name": "unkeyed: a reboot's unasked HELLO with a new nonce is probed, and its answer starts a new board "
                 "session; the host's counter does not go down to the rebooted board's last_counter",
         "key_hex": None,
         "steps": [
             {"t_ms": 0, **_h(challenge="current", last_counter=0, flags=OPENED),
              "expect": {"verdict": "new board session, open", "board_sessions": 1}},
             {"t_ms": 10, "tick": True, "expect": {"command_counter": 1}},
             {"t_ms": 20, "tick": True, "expect": {"command_counter": 2}},
             {"t_ms": 30, **_h(challenge=0, session_nonce=N2, reset_cause=int(p.ResetCause.WATCHDOG)),
              "expect": {"verdict": "probe", "board_sessions": 1}},
             {"t_ms": 30, "tick": True, "expect": {"open": "plain"}},
             {"t_ms": 31, **_h(challenge="current", session_nonce=N2, last_counter=0, flags=OPENED),
              "expect": {"verdict": "new board session, open", "board_sessions": 2}},
             {"t_ms": 40, "tick": True, "expect": {"command_counter": 4}},
         ]},
        {"name": "a same-nonce reboot: board time far back is dropped and probed; an answer with a last_counter "
                 "below what the board acknowledged is a new board session",
         "key_hex": None,
         "steps": [
             {"t_ms": 0, **_h(challenge="current", last_counter=0, flags=OPENED), "expect": {"board_sessions": 1}},
             {"t_ms": 5, "frame": "imu", "t_us": 5_000_000, "expect": {"accepted": 1}},
             {"t_ms": 10, "tick": True, "expect": {"command_counter": 1}},
             {"t_ms": 12, "frame": "status", "last_command": 1, "t_us": 5_002_000, "expect": {"acked_counter": 1}},
             {"t_ms": 15, "frame": "imu", "t_us": 5_010_000, "expect": {"accepted": 1}},
             {"t_ms": 20, "frame": "imu", "t_us": 3_000, "expect": {"accepted": 0, "implausible": 1,
                                                                  "phase": "open"}},
             {"t_ms": 20, "tick": True, "expect": {"open": "plain"}},
             {"t_ms": 21, **_h(challenge="current", last_counter=0, flags=OPENED),
              "expect": {"verdict": "new board session, open", "board_sessions": 2}},
             {"t_ms": 22, "frame": "imu", "t_us": 13_000, "expect": {"accepted": 1}},
         ]},
        {"name": "a same-nonce reboot whose first answer was lost: the next answer's last_counter is above what the "
                 "board acknowledged (the lost answer's OPEN opened the new boot, which took the tick's COMMANDs), "
                 "but its board time is far short of where the board session's clock had reached by the first "
                 "OPEN with this challenge: a new board session",
         "key_hex": None,
         "steps": [
             {"t_ms": 0, **_h(challenge="current", last_counter=0, flags=OPENED, t_us=10_000_000),
              "expect": {"board_sessions": 1}},
             {"t_ms": 5, "frame": "imu", "t_us": 10_005_000, "expect": {"accepted": 1}},
             {"t_ms": 10, "tick": True, "expect": {"command_counter": 1}},
             {"t_ms": 12, "frame": "status", "last_command": 1, "t_us": 10_012_000, "expect": {"acked_counter": 1}},
             {"t_ms": 2000, "frame": "imu", "t_us": 3_000, "expect": {"accepted": 0, "implausible": 1}},
             {"t_ms": 2000, "tick": True, "expect": {"open": "plain"}},
             {"t_ms": 2500, "tick": True, "expect": {"open": "plain"}},
             {"t_ms": 2501, **_h(challenge="current", last_counter=40, flags=OPENED, t_us=520_000),
              "expect": {"verdict": "new board session, open", "board_sessions": 2}},
         ]},
        {"name": "board time that runs ahead of the host's clock is dropped (a recording half a wrap old)",
         "key_hex": None,
         "steps": [
             {"t_ms": 0, **_h(challenge="current", flags=OPENED), "expect": {"board_sessions": 1}},
             {"t_ms": 5, "frame": "imu", "t_us": 1_000_000, "expect": {"accepted": 1}},
             {"t_ms": 15, "frame": "imu", "t_us": 1_010_000, "expect": {"accepted": 1}},
             {"t_ms": 25, "frame": "imu", "t_us": 1_000_000 + 2_100_000_000, "expect": {"accepted": 0,
                                                                                     "implausible": 1}},
             {"t_ms": 35, "frame": "imu", "t_us": 1_030_000, "expect": {"accepted": 1}},
             {"t_ms": 2035, "frame": "imu", "t_us": 3_030_000, "expect": {"accepted": 1}},
         ]},
        {"name": "STATUS that runs ahead of the host's clock is not taken either",
         "key_hex": None,
         "steps": [
             {"t_ms": 0, **_h(challenge="current", flags=OPENED), "expect": {"board_sessions": 1}},
             {"t_ms": 10, "tick": True, "expect": {"command_counter": 1}},
             {"t_ms": 11, "frame": "status", "last_command": 1, "t_us": 1_011_000, "expect": {"acked_counter": 1}},
             {"t_ms": 20, "tick": True, "expect": {"command_counter": 2}},
             {"t_ms": 21, "frame": "status", "last_command": 2, "t_us": 1_011_000 + 2_000_000_000,
              "expect": {"acked_counter": 1, "status_accepted": False}},
             {"t_ms": 22, "frame": "status", "last_command": 2, "t_us": 1_022_000,
              "expect": {"acked_counter": 2, "status_accepted": True}},
         ]},
        {"name": "keyed: plain OPEN, the answer, an authenticated OPEN counting from last_counter, then open",
         "key_hex": KEY.hex(),
         "steps": [
             {"t_ms": 0, "tick": True, "expect": {"open": "plain"}},
             {"t_ms": 1, **_h(challenge="current", last_counter=5000, flags=PLAIN, sign=True),
              "expect": {"verdict": "new board session, opening", "phase": "opening"}},
             {"t_ms": 10, "tick": True, "expect": {"open": "auth", "open_counter": 5001, "command_counter": None}},
             {"t_ms": 11, **_h(challenge="current", last_counter=5001, flags=OPENED, sign=True),
              "expect": {"verdict": "session open", "phase": "open", "board_sessions": 1}},
             {"t_ms": 20, "tick": True, "expect": {"open": None, "command_counter": 5002}},
         ]},
        {"name": "keyed: an authenticated OPEN refused as stale is answered, and the next one counts above it",
         "key_hex": KEY.hex(),
         "steps": [
             {"t_ms": 0, **_h(challenge="current", last_counter=10, flags=PLAIN, sign=True),
              "expect": {"phase": "opening"}},
             {"t_ms": 10, "tick": True, "expect": {"open": "auth", "open_counter": 11}},
             {"t_ms": 11, **_h(challenge="current", last_counter=900, flags=PLAIN, sign=True),
              "expect": {"verdict": "opening", "phase": "opening"}},
             {"t_ms": 12, "tick": True, "expect": {"open": "auth", "open_counter": 901}},
         ]},
        {"name": "keyed: the board reboots while the host opens; the refused OPEN's answer has the new nonce",
         "key_hex": KEY.hex(),
         "steps": [
             {"t_ms": 0, **_h(challenge="current", last_counter=10, flags=PLAIN, sign=True),
              "expect": {"phase": "opening", "board_sessions": 1}},
             {"t_ms": 10, "tick": True, "expect": {"open": "auth"}},
             {"t_ms": 11, **_h(challenge="current", session_nonce=N2, flags=PLAIN, sign=True),
              "expect": {"verdict": "new board session, opening", "phase": "opening", "board_sessions": 2}},
             {"t_ms": 12, "tick": True, "expect": {"open": "auth", "open_counter": 12}},
             {"t_ms": 13, **_h(challenge="current", session_nonce=N2, last_counter=12, flags=OPENED, sign=True),
              "expect": {"verdict": "session open", "phase": "open"}},
         ]},
        {"name": "keyed: three authenticated OPENs without an answer, and the host asks plainly again",
         "key_hex": KEY.hex(),
         "steps": [
             {"t_ms": 0, **_h(challenge="current", flags=PLAIN, sign=True), "expect": {"phase": "opening"}},
             {"t_ms": 10, "tick": True, "expect": {"open": "auth"}},
             {"t_ms": 510, "tick": True, "expect": {"open": "auth"}},
             {"t_ms": 1010, "tick": True, "expect": {"open": "auth"}},
             {"t_ms": 1510, "tick": True, "expect": {"open": "plain", "phase": "waiting"}},
         ]},
        {"name": "keyed: an unsigned HELLO before any session is counted as a downgrade, and named after 5 s",
         "key_hex": KEY.hex(),
         "steps": [
             {"t_ms": 0, **_h(challenge="current"), "expect": {"verdict": "failed", "board_sessions": 0}},
             {"t_ms": 4000, "tick": True, "expect": {"cause": None}},
             {"t_ms": 5000, "tick": True, "expect": {"cause": "refusing to run unauthenticated"}},
         ]},
        {"name": "keyed: a HELLO signed with another key is a wrong key, and a real one still opens",
         "key_hex": KEY.hex(),
         "steps": [
             {"t_ms": 0, **_h(challenge="current", sign="other"), "expect": {"verdict": "failed",
                                                                            "cause_at_5s": "does not verify"}},
             {"t_ms": 1, **_h(challenge="current", sign=True), "expect": {"verdict": "new board session, opening"}},
         ]},
        {"name": "unkeyed: a board that wants a key is named, naming key_hex",
         "key_hex": None,
         "steps": [{"t_ms": 0, **_h(challenge="current", flags=int(p.HelloFlag.AUTH_REQUIRED), sign=True),
                    "expect": {"verdict": "failed", "cause_at_5s": "requires a link key"}}]},
        {"name": "a last_counter of 2^31 or more is no honest board's: refused",
         "key_hex": None,
         "steps": [{"t_ms": 0, **_h(challenge="current", last_counter=0xFFFFFFF0, flags=OPENED),
                    "expect": {"verdict": "failed", "board_sessions": 0, "cause_at_5s": "counter"}}]},
        {"name": "keyed: mid-session, forged and other-boot frames change nothing",
         "key_hex": KEY.hex(),
         "steps": [
             {"t_ms": 0, **_h(challenge="current", flags=PLAIN, sign=True), "expect": {"phase": "opening"}},
             {"t_ms": 1, **_h(challenge="current", flags=OPENED, sign=True), "expect": {"phase": "open"}},
             {"t_ms": 5, "frame": "imu", "t_us": 1_005_000, "sign": True, "expect": {"accepted": 1}},
             {"t_ms": 6, **_h(challenge="current", session_nonce=N2, sign="other"),
              "expect": {"verdict": "failed", "board_sessions": 1, "phase": "open"}},
             {"t_ms": 7, **_h(challenge="current", session_nonce=N2, flags=PLAIN),
              "expect": {"verdict": "failed", "board_sessions": 1}},
             {"t_ms": 8, "frame": "imu", "t_us": 1_010_000, "expect": {"accepted": 0, "unauthenticated": 3}},
             {"t_ms": 9, "frame": "imu", "t_us": 1_020_000, "sign": "nonce", "nonce": N2,
              "expect": {"accepted": 0, "unauthenticated": 4}},
             {"t_ms": 10, "frame": "imu", "t_us": 1_030_000, "sign": True, "expect": {"accepted": 1}},
         ]},
        {"name": "keyed: telemetry is signed with its board-time epoch, counted from HELLO's t_us and epoch",
         "key_hex": KEY.hex(),
         "steps": [
             {"t_ms": 0, **_h(challenge="current", flags=PLAIN, sign=True, t_us=0xFFFF0000, epoch=5),
              "expect": {"phase": "opening"}},
             {"t_ms": 1, **_h(challenge="current", flags=OPENED, sign=True, t_us=0xFFFF1000, epoch=5),
              "expect": {"phase": "open"}},
             {"t_ms": 2, "frame": "imu", "t_us": 0xFFFF2000, "sign": True, "epoch": 5, "expect": {"accepted": 1}},
             {"t_ms": 70, "frame": "imu", "t_us": 0x00000100, "sign": True, "epoch": 5,
              "expect": {"accepted": 0, "unauthenticated": 1}},
             {"t_ms": 71, "frame": "imu", "t_us": 0x00000200, "sign": True, "epoch": 6, "expect": {"accepted": 1}},
             {"t_ms": 72, "frame": "status", "last_command": 0, "t_us": 0x00000300, "sign": True, "epoch": 6,
              "expect": {"status_accepted": True}},
         ]},
        {"name": "keyed: a recorded HELLO of another boot is only probed; the real board's answer keeps the session",
         "key_hex": KEY.hex(),
         "steps": [
             {"t_ms": 0, **_h(challenge="current", flags=PLAIN, sign=True, last_counter=10),
              "expect": {"phase": "opening"}},
             {"t_ms": 1, **_h(challenge="current", flags=OPENED, sign=True, last_counter=11),
              "expect": {"phase": "open"}},
             {"t_ms": 10, "tick": True, "expect": {"command_counter": 12}},
             {"t_ms": 12, "frame": "status", "last_command": 12, "t_us": 1_012_000, "sign": True,
              "expect": {"acked_counter": 12}},
             {"t_ms": 20, **_h(challenge=12345, session_nonce=N3, sign=True, last_counter=3),
              "expect": {"verdict": "probe", "board_sessions": 1}},
             {"t_ms": 20, "tick": True, "expect": {"open": "plain", "command_counter": 13}},
             {"t_ms": 21, **_h(challenge="current", flags=OPENED, sign=True, last_counter=13),
              "expect": {"verdict": "same board", "board_sessions": 1, "phase": "open"}},
         ]},
        {"name": "stale data in OPEN sends the host back to WAITING and a fresh challenge",
         "key_hex": None,
         "steps": [
             {"t_ms": 0, **_h(challenge="current", flags=OPENED), "expect": {"phase": "open"}},
             {"t_ms": 5, "frame": "imu", "t_us": 1_005_000, "expect": {"accepted": 1}},
             {"t_ms": 10, "tick": True, "expect": {"phase": "open"}},
             {"t_ms": 80, "tick": True, "expect": {"phase": "waiting", "open": "plain", "command_counter": 2}},
         ]},
        {"name": "the stale time covers one lost frame at the board's frame interval (26 Hz: 38.5 ms frames)",
         "key_hex": None,
         "steps": [
             {"t_ms": 0, **_h(challenge="current", odr_code=2, transport=int(p.Transport.UDP),
                              max_samples_per_frame=4, flags=OPENED), "expect": {"phase": "open"}},
             {"t_ms": 1, "frame": "imu", "t_us": 1_001_000, "expect": {"accepted": 1}},
             {"t_ms": 78, "tick": True, "expect": {"phase": "open"}},
             {"t_ms": 79, "frame": "imu", "t_us": 1_078_000, "expect": {"accepted": 1}},
             {"t_ms": 170, "tick": True, "expect": {"phase": "waiting"}},
         ]},
        {"name": "a busy answer: another host holds the session; the host's counter rises to the board's",
         "key_hex": KEY.hex(),
         "steps": [
             {"t_ms": 0, **_h(challenge="current", flags=int(p.HelloFlag.BUSY), sign=True, last_counter=700),
              "expect": {"verdict": "busy", "phase": "waiting", "board_sessions": 0, "cause_at_5s": "another host"}},
             {"t_ms": 600, "tick": True, "expect": {"open": "plain"}},
             {"t_ms": 601, **_h(challenge="current", flags=PLAIN, sign=True, last_counter=700),
              "expect": {"verdict": "new board session, opening"}},
             {"t_ms": 610, "tick": True, "expect": {"open": "auth", "open_counter": 701}},
         ]},
        {"name": "close: acknowledged only by a STATUS that echoes a CLOSE, fins neutral, failsafe, no session",
         "key_hex": None,
         "steps": [
             {"t_ms": 0, **_h(challenge="current", last_counter=99, flags=OPENED), "expect": {"phase": "open"}},
             {"t_ms": 10, "tick": True, "expect": {"command_counter": 100}},
             {"t_ms": 20, "close": True, "expect": {"close_counter": 101, "acknowledged": False}},
             {"t_ms": 21, "frame": "status", "last_command": 100, "t_us": 1_020_000, "port_cdeg": 0,
              "flags": int(p.StatusFlag.FAILSAFE), "expect": {"acknowledged": False}},
             {"t_ms": 22, "frame": "status", "last_command": 101, "t_us": 1_021_000, "port_cdeg": 0,
              "flags": int(p.StatusFlag.SESSION | p.StatusFlag.COMMANDED), "expect": {"acknowledged": False}},
             {"t_ms": 23, "frame": "status", "last_command": 101, "t_us": 1_022_000, "port_cdeg": 0,
              "flags": int(p.StatusFlag.FAILSAFE | p.StatusFlag.COMMANDED), "expect": {"acknowledged": True}},
         ]},
    ]


def ble_packets() -> dict[str, Any]:
    """What decides whether a frame fits one BLE packet (docs/protocol.md, "BLE"), written from the
    frame tables, not from the codec: ATT_MTU - 3 bytes a notification or a write without response."""
    return {
        "default_mtu": 23, "att_header_bytes": 3, "default_payload": 20,
        "frame_bytes": {"imu_one_sample": 20, "imu_one_sample_keyed": 28, "imu_next_sample": 14,
                        "status": 20, "status_keyed": 28, "health": 18, "health_keyed": 26,
                        "command": 12, "command_keyed": 20, "open": 10, "open_keyed": 22,
                        "hello": 38, "hello_keyed": 46},
        # a keyed board's smallest telemetry frame, and the MTU that carries it: below it, refused
        "keyed_min_payload": 28, "keyed_min_mtu": 31,
    }


def main() -> None:
    doc = {
        "protocol_version": p.PROTOCOL_VERSION,
        "crc": {"name": "CRC-16/CCITT-FALSE", "input_ascii": "123456789", "check": "29b1"},
        "auth": {"key_hex": KEY.hex(), "other_key_hex": OTHER_KEY.hex(), "session_nonce": NONCE},
        "frames": frames(),
        "errors": errors(),
        "streams": streams(),
        "board_rules": board_rules(),
        "host_rules": host_rules(),
        "ble_packets": ble_packets(),
    }
    json.dump(doc, sys.stdout, indent=1)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
