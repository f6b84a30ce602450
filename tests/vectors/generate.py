"""Writes protocol_v1.json. Run only when the protocol version changes:

    python tests/vectors/generate.py > tests/vectors/protocol_v1.json

The committed file is the contract; tests compare both implementations with
it, never with this script's current output.
"""

from __future__ import annotations

import json
import sys
from dataclasses import asdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from hpsctl import protocol as p

KEY = bytes(range(0x10, 0x30))  # 32 bytes
NONCE = 0x12345678


def fields(frame: p.Frame) -> dict[str, object]:
    d = asdict(frame)
    if isinstance(frame, p.ImuFrame):
        d = {"samples": [asdict(s) for s in frame.samples]}
    if d.get("auth") is not None:
        d["auth"] = {"counter": frame.auth.counter, "tag_hex": frame.auth.tag.hex()}  # type: ignore[union-attr]
    if "firmware_version" in d:
        d["firmware_version"] = list(d["firmware_version"])  # type: ignore[call-overload]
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


def main() -> None:
    hello = p.Hello(1, (0, 1, 0), 0x69, 0, 0, 4, 0xA1B2C3D4, 300, 16,
                    p.HelloFlag.OVERRIDE_INPUT, p.Transport.USB, NONCE)
    hello_dsox = p.Hello(1, (0, 1, 0), 0x6C, 2, 3, 5, 1, 500, 4,
                         p.HelloFlag.AUTH_REQUIRED | p.HelloFlag.OVERRIDE_INPUT,
                         p.Transport.UDP, NONCE)
    status = p.Status(p.StatusFlag.SESSION | p.StatusFlag.COMMANDED, 123456789, 65535,
                      -4500, 4500, 3, 7, 12340)
    frames = [
        entry("hello LSM6DS3 2g 245dps 104Hz usb", p.encode_hello(hello)),
        entry("hello LSM6DSOX 4g 2000dps 208Hz udp auth", p.encode_hello(hello_dsox)),
        entry("imu one sample (20 bytes)", p.encode_imu(samples(1))),
        entry("imu three samples, counter and time wrap", p.encode_imu(samples(3, 254, 0xFFFFD000))),
        entry("imu sixteen samples (max)", p.encode_imu(samples(16, 0, 0))),
        entry("status", p.encode_status(status)),
        entry("status failsafe, age saturated", p.encode_status(
            p.Status(p.StatusFlag.FAILSAFE, 0, 0, 0, 0, 0, 0, p.COMMAND_AGE_MAX_US))),
        entry("command", p.encode_command(1, 1234, -1234)),
        entry("command neutral", p.encode_command(65535, 0, 0, p.CommandFlag.NEUTRAL)),
        entry("command authenticated", p.encode_command(7, -250, 250, key=KEY, counter=42,
                                                        nonce=NONCE),
              auth_valid=True),
        entry("open", p.encode_open()),
        entry("open from a BLE central with MTU 247", p.encode_open(244)),
        entry("open authenticated", p.encode_open(key=KEY, counter=1, nonce=NONCE),
              auth_valid=True),
    ]
    good_imu = p.encode_imu(samples(1))
    bad_crc = bytearray(good_imu)
    bad_crc[-1] ^= 0x01
    flipped = bytearray(good_imu)
    flipped[8] ^= 0x10
    cmd = p.encode_command(1, 0, 0)
    errors = [
        {"name": "bad crc", "hex": bytes(bad_crc).hex(), "error": "crc"},
        {"name": "bit flip in payload", "hex": bytes(flipped).hex(), "error": "crc"},
        {"name": "imu cut short", "hex": good_imu[:15].hex(), "error": "crc"},
        {"name": "two bytes", "hex": "0201", "error": "truncated"},
        {"name": "empty", "hex": "", "error": "truncated"},
        {"name": "imu 19 bytes with a valid crc", "hex": p._seal(good_imu[:17]).hex(),
         "error": "truncated"},
        {"name": "imu 21 bytes", "hex": p._seal(good_imu[:-2] + b"\x00").hex(),
         "error": "bad_length"},
        {"name": "status 21 bytes", "hex": p._seal(p.encode_status(status)[:-2] + b"\x00").hex(),
         "error": "oversize"},
        {"name": "command claims auth but has none", "hex": p._seal(cmd[:7] + b"\x80").hex(),
         "error": "truncated"},
        {"name": "frame over 244 bytes", "hex": p._seal(b"\x02" + bytes(243)).hex(),
         "error": "oversize"},
        {"name": "unknown type 0x7f", "hex": p._seal(b"\x7f\x00\x00").hex(),
         "error": "unknown_type"},
    ]
    a, b, c = (p.encode_imu(samples(1, s, 1000 * s)) for s in (1, 2, 3))
    streams = [
        {"name": "garbage, a bit flip and a truncated frame between good frames",
         "hex": (b"\x13\x37\xff\x00" + p.cobs_frame(a) + p.cobs_frame(bytes(flipped))
                 + p.cobs_frame(b)[:-6] + b"\x00" + p.cobs_frame(c)).hex(),
         "frames_hex": [a.hex(), c.hex()],
         "damaged": 3},
        {"name": "a partial frame at the start (port opened mid-stream)",
         "hex": (p.cobs_frame(a)[9:] + p.cobs_frame(b)).hex(),
         "frames_hex": [b.hex()], "damaged": 1},
        {"name": "two good frames back to back, empty chunks ignored",
         "hex": (b"\x00\x00" + p.cobs_frame(a) + b"\x00" + p.cobs_frame(b)).hex(),
         "frames_hex": [a.hex(), b.hex()], "damaged": 0},
    ]

    def cmd_hex(seq: int, port: int, stbd: int, flags: int = 0, **auth: object) -> str:
        return p.encode_command(seq, port, stbd, flags, **auth).hex()  # type: ignore[arg-type]

    rules = [
        {"name": "boot neutral, apply, clamp, stale, range, failsafe, restart",
         "fin_limit_cdeg": 4500, "failsafe_ms": 300, "key_hex": None,
         "steps": [
             {"t_ms": 0, "hex": p.encode_open(244).hex(), "outcome": "opened", "fins": [0, 0],
              "max_frame_bytes": 244},
             {"t_ms": 0, "hex": cmd_hex(10, 1000, -1000), "outcome": "applied", "fins": [1000, -1000]},
             {"t_ms": 10, "hex": cmd_hex(10, 2000, -2000), "outcome": "stale", "fins": [1000, -1000]},
             {"t_ms": 20, "hex": cmd_hex(9, 2000, -2000), "outcome": "stale", "fins": [1000, -1000]},
             {"t_ms": 30, "hex": cmd_hex(11, 6000, -6000), "outcome": "applied", "fins": [4500, -4500]},
             {"t_ms": 40, "hex": cmd_hex(12, 9001, 0), "outcome": "range", "fins": [4500, -4500]},
             {"t_ms": 50, "hex": bytes(bad_crc).hex(), "outcome": "crc", "fins": [4500, -4500]},
             {"t_ms": 60, "hex": cmd_hex(13, 500, -500, p.CommandFlag.NEUTRAL), "outcome": "applied",
              "fins": [0, 0]},
             {"t_ms": 70, "hex": cmd_hex(14, 500, -500), "outcome": "applied", "fins": [500, -500]},
             {"t_ms": 371, "hex": None, "outcome": "failsafe", "fins": [0, 0]},
             {"t_ms": 380, "hex": cmd_hex(1, 300, -300), "outcome": "applied", "fins": [300, -300]},
             {"t_ms": 390, "hex": cmd_hex(0x8001, 300, -300), "outcome": "stale", "fins": [300, -300]},
             {"t_ms": 400, "hex": cmd_hex(0x8000, 200, -200), "outcome": "applied", "fins": [200, -200]},
             {"t_ms": 410, "override": True, "hex": None, "outcome": "override", "fins": [0, 0]},
             {"t_ms": 420, "hex": cmd_hex(0x8001, 700, -700), "outcome": "override", "fins": [0, 0]},
             {"t_ms": 430, "override": False, "hex": cmd_hex(0x8002, 700, -700), "outcome": "applied",
              "fins": [700, -700]},
             {"t_ms": 440, "hex": "", "outcome": "truncated", "fins": [700, -700]},
             {"t_ms": 450, "hex": p._seal(b"\x7f\x00\x00").hex(), "outcome": "unknown_type",
              "fins": [700, -700]},
             {"t_ms": 460, "hex": p.encode_hello(hello).hex(), "outcome": "not a host frame",
              "fins": [700, -700]},
         ]},
        {"name": "with a link key: forged, replayed and unauthenticated commands are refused",
         "fin_limit_cdeg": 4500, "failsafe_ms": 300, "key_hex": KEY.hex(), "session_nonce": NONCE,
         "steps": [
             {"t_ms": 0, "hex": p.encode_open().hex(), "outcome": "hello only", "fins": [0, 0]},
             {"t_ms": 0, "hex": p.encode_open(key=KEY, counter=3, nonce=NONCE).hex(), "outcome": "opened",
              "fins": [0, 0]},
             {"t_ms": 0, "hex": p.encode_open(key=KEY, counter=3, nonce=NONCE).hex(), "outcome": "auth",
              "fins": [0, 0]},
             {"t_ms": 0, "hex": cmd_hex(1, 100, -100), "outcome": "auth", "fins": [0, 0]},
             {"t_ms": 10, "hex": cmd_hex(1, 100, -100, key=KEY, counter=5, nonce=NONCE),
              "outcome": "applied", "fins": [100, -100]},
             {"t_ms": 20, "hex": cmd_hex(1, 100, -100, key=KEY, counter=5, nonce=NONCE),
              "outcome": "auth", "fins": [100, -100]},
             {"t_ms": 30, "hex": cmd_hex(2, 900, -900, key=KEY, counter=4, nonce=NONCE),
              "outcome": "auth", "fins": [100, -100]},
             {"t_ms": 40, "hex": cmd_hex(2, 900, -900, key=bytes(32), counter=6, nonce=NONCE),
              "outcome": "auth", "fins": [100, -100]},
             {"t_ms": 50, "hex": cmd_hex(2, 900, -900, key=KEY, counter=6, nonce=NONCE + 1),
              "outcome": "auth", "fins": [100, -100]},
             {"t_ms": 60, "hex": cmd_hex(2, 900, -900, key=KEY, counter=6, nonce=NONCE),
              "outcome": "applied", "fins": [900, -900]},
         ]},
    ]
    doc = {
        "protocol_version": p.PROTOCOL_VERSION,
        "crc": {"name": "CRC-16/CCITT-FALSE", "input_ascii": "123456789", "check": "29b1"},
        "auth": {"key_hex": KEY.hex(), "session_nonce": NONCE},
        "frames": frames,
        "errors": errors,
        "streams": streams,
        "board_rules": rules,
    }
    json.dump(doc, sys.stdout, indent=1)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
