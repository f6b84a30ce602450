"""The simulated link hands frames over as a COBS stream read back would: the same frames, the same garbage."""

from __future__ import annotations

import random

from hpsctl.core.protocol import MAX_FRAME_BYTES, Packetizer, cobs_frame
from hpsctl.links.sim import SimLink
from hpsctl.platform.clock import SimClock
from hpsctl.runtime.config_file import load_config
from hpsctl.sim.board import SimBoard
from hpsctl.sim.scenarios import make_scenario


def _frames(rng: random.Random) -> list[bytes]:
    lengths = [0, 1, 2, 253, 254, 255, 508, MAX_FRAME_BYTES, MAX_FRAME_BYTES + 1, 3 * MAX_FRAME_BYTES]
    lengths += [rng.randrange(0, 400) for _ in range(300)]
    # zeros are what COBS removes: frames of them, and random bytes with many
    return [bytes(rng.choice((0, 0, 1, 255, rng.randrange(256))) for _ in range(n)) for n in lengths]


def _stream(frames: list[bytes]) -> tuple[list[bytes], int]:
    rx = Packetizer()
    got = [f for frame in frames for f in rx.feed(cobs_frame(frame))]
    return got, rx.resyncs


def test_the_link_delivers_what_a_cobs_stream_read_back_gives_both_ways() -> None:
    """Mutation: the link handing an empty frame over (or dropping a frame with zeros in it, or a long one)."""
    cfg = load_config()
    frames = _frames(random.Random(5))
    want, want_resyncs = _stream(frames)
    assert want_resyncs > 0 and len(want) == len(frames) - want_resyncs  # the stream's only garbage: empty frames

    board = SimBoard(cfg, make_scenario("calm", cfg), 0)
    link = SimLink(board, SimClock())
    for frame in frames:
        board.inject(frame)  # bytes to the host that this firmware did not make
    got = [f for _, f in link.poll()]
    assert got == want and link.resyncs == want_resyncs

    delivered: list[bytes] = []
    board.deliver = lambda frame, at_s=None, peer=None: delivered.append(frame)  # type: ignore[method-assign]
    for frame in frames:
        link.send(frame)
    assert delivered == want
