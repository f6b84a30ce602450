"""Seed inputs for `make fuzz` from the shared vectors: every frame and every error vector (the
244-byte IMU frame of 17 samples among them), each as a stream chunk and as a datagram.

    python3 test/fuzz_seeds.py ../tests/vectors/protocol_v2.json build/fuzz-seeds
"""

import json
import sys
from pathlib import Path

vectors = json.loads(Path(sys.argv[1]).read_text())
out = Path(sys.argv[2])
MAX_LEN = 256  # the Makefile's -max_len: a longer seed would be cut short
out.mkdir(parents=True, exist_ok=True)
frames = [bytes.fromhex(v["hex"]) for v in vectors["frames"] + vectors["errors"]]
named = {v["name"]: bytes.fromhex(v["hex"]) for v in vectors["frames"]}
opening = named["open"]
for k, frame in enumerate(frames):
    for header in (0x00, 0x02):  # COBS on the stream, a datagram
        chunks = [opening, frame] if 3 + len(opening) + 2 + len(frame) <= MAX_LEN else [frame]
        for config in (0x00, 0x01):  # no key, a key
            data = bytes([config]) + b"".join(bytes([header, len(c)]) + c for c in chunks)
            (out / f"seed-{k:03d}-{header}-{config}").write_bytes(data)
# An authenticated session for a keyed board (signed with another key than the harness's): a board that
# stopped checking tags would open it and move a fin.
command = next(f for n, f in named.items() if n.startswith("command authenticated"))
chain = [named["open authenticated"], command, command]
(out / "seed-keyed-session").write_bytes(bytes([0x01]) + b"".join(bytes([0x02, len(c)]) + c for c in chain))
