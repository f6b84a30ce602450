"""The session is the gate (issue 28, item 3): a board frame's raw bytes go to the session, which decodes,
authenticates and judges them (one call into `protocol`), and the station behind it gets only trusted frames
and verdicts. Checked on the real route: an IMU frame the simulated firmware sent through a link, delivered
into a Station, traced with `sys.setprofile` up to the estimator's update.

A module is *entered* when one of its functions is called from another module's (a call inside a module is
that module at work). The route may enter each hpsctl module once: a module that hands the data on and gets it
back to hand it on again (a decode, then a verify, each a call into protocol) enters it twice. `LEAVES` may be
entered more than once: leaf helpers that call nothing of hpsctl back, `limits` (the one clamp) and `imu` (the
sample's gyro, then its accelerometer, scaled); docs/architecture.md, "Rules that keep it so", says the same.
Consecutive entries of one module are one visit in the route's picture (`visits`).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from types import FrameType
from typing import Any

import pytest

from hpsctl.core import kernel
from hpsctl.core import protocol as p
from hpsctl.core.estimator import RollEstimator
from hpsctl.core.session import Kind
from hpsctl.core.station import Station
from hpsctl.links.sim import SimLink
from hpsctl.platform.clock import SimClock
from hpsctl.runtime.config_file import load_config
from hpsctl.sim.board import SimBoard
from hpsctl.sim.scenarios import make_scenario

LEAVES = frozenset({"hpsctl.core.limits", "hpsctl.core.imu"})  # leaf helpers: they call nothing of hpsctl
KEY_HEX = "00112233445566778899aabbccddeeff"
# The scaling is the estimator's (RollEstimator.update_sample: the Scaler's maps, in the kernel where it was built).
# Where the station's kernel was built, the sample's place on the board's time line and its counter are its C
# methods, called straight from the station (BoardClock.place, SampleSequence.classify): no Python frame in
# board_clock or health to see.
THE_ROUTE = ["hpsctl.core.station", "hpsctl.core.session", "hpsctl.core.protocol",
             *(["hpsctl.core.board_clock", "hpsctl.core.health"] if kernel.compiled is None else []),
             "hpsctl.core.estimator"]


def _module_of(frame: FrameType | None) -> str:
    """The hpsctl module whose code runs `frame`, or of its nearest hpsctl caller ("" outside hpsctl)."""
    while frame is not None:
        name = str(frame.f_globals.get("__name__", ""))
        if name.startswith("hpsctl."):
            return name
        frame = frame.f_back
    return ""


def route(call: Callable[[], Any], until: Callable[[FrameType], bool] | None = None) -> list[str]:
    """The hpsctl modules `call` enters, in order, an item each entry, up to the first call `until` names
    (included; None: the whole call)."""
    entries: list[str] = []
    reached = False

    def profile(frame: FrameType, event: str, arg: object) -> None:
        nonlocal reached
        if reached or event != "call":
            return
        module = str(frame.f_globals.get("__name__", ""))
        if not module.startswith("hpsctl.") or _module_of(frame.f_back) == module:
            return
        entries.append(module)
        reached = until is not None and until(frame)

    sys.setprofile(profile)
    try:
        call()
    finally:
        sys.setprofile(None)
    assert reached or until is None, f"the call never reached its end: {entries}"
    return entries


def doubled_back(entries: list[str]) -> list[str]:
    """The modules entered more than once, leaves aside."""
    return sorted({m for m in entries if entries.count(m) > 1} - LEAVES)


def visits(entries: list[str]) -> list[str]:
    """The route's picture: consecutive entries of one module as one visit."""
    return [m for k, m in enumerate(entries) if k == 0 or entries[k - 1] != m]


def _estimator_update(frame: FrameType) -> bool:
    return frame.f_code is RollEstimator.update_sample.__code__


def _a_frame_through_a_link(keyed: bool, kind: p.FrameType = p.FrameType.IMU) -> tuple[Station, bytes, float]:
    """A station whose session the simulated board opened through a SimLink, and the next frame of `kind` the
    board sent (raw, as the link hands it on) with its tick time: the frames before it received as the loop
    does."""
    cfg = load_config(overrides=[f"link.key_hex='{KEY_HEX}'"] if keyed else [])
    clock = SimClock()
    link = SimLink(SimBoard(cfg, make_scenario("calm", cfg), 0), clock)
    link.open()
    station = Station(cfg, entropy=b"gate")
    t = 0.0
    try:
        for _ in range(200):
            for frame in station.tick(t).frames:
                link.send(frame)
            t += station.period_s
            clock.sleep_until(t)
            for _, raw in link.poll():
                if raw[0] == kind and station.session.may_command and station.estimator.seeded:
                    return station, raw, t
                station.receive(raw, t)
    finally:
        link.close()
    raise AssertionError(f"the simulated board sent no {kind.name} frame into an open session")


@pytest.mark.parametrize("keyed", [False, True], ids=["unkeyed", "keyed"])
def test_a_links_imu_frame_enters_each_module_once_on_its_way_to_the_estimate(keyed: bool) -> None:
    station, raw, t = _a_frame_through_a_link(keyed)
    got: list[Any] = []
    entries = route(lambda: got.append(station.receive(raw, t)), _estimator_update)
    assert got[0].kind is Kind.IMU and got[0].estimates  # it was the sample path, to an estimate
    assert not doubled_back(entries), entries
    # The picture docs/architecture.md draws: the station hands the bytes to the session, which decodes and
    # authenticates them in one call into protocol; the trusted samples go down the pipeline to the estimator.
    assert visits(entries) == THE_ROUTE


@pytest.mark.parametrize("kind", [p.FrameType.STATUS, p.FrameType.HEALTH, p.FrameType.HELLO],
                         ids=["status", "health", "hello"])
def test_the_boards_other_frames_pass_the_gate_entering_each_module_once(kind: p.FrameType) -> None:
    # What the board sends beside its samples, in an open session (a HELLO: its answer to a keep-alive OPEN): the
    # whole of Station.receive. (The HELLO of a new board session, which starts the pipeline afresh, is not held
    # to this: it is once a boot, not a route.)
    station, raw, t = _a_frame_through_a_link(True, kind)
    got: list[Any] = []
    entries = route(lambda: got.append(station.receive(raw, t)))
    assert got[0].kind in (Kind.STATUS, Kind.HEALTH, Kind.IGNORED, Kind.HELLO, Kind.HELLO_IGNORED), got[0]
    assert got[0].kind is not Kind.REFUSED
    assert not doubled_back(entries), entries
    assert entries[:3] == THE_ROUTE[:3]  # station, then the gate: session, protocol


def test_a_route_that_doubles_back_is_caught() -> None:
    # The route before the gate: the station decoded the frame itself, then the session verified it.
    station, raw, t = _a_frame_through_a_link(True)

    def decoded_twice() -> None:
        p.decode(raw)
        station.receive(raw, t)

    entries = route(decoded_twice, _estimator_update)
    assert doubled_back(entries) == ["hpsctl.core.protocol"], entries


def test_a_refused_frame_hands_the_station_nothing() -> None:
    # Another boot's signature (a recording, a forgery): refused at the gate, counted, and no frame handed on.
    station, raw, t = _a_frame_through_a_link(True)
    forged = bytearray(raw)
    forged[5] ^= 0x01  # a board time the tag does not cover
    body = bytes(forged[:-2])
    got = station.receive(p.seal(body), t)
    assert got.kind is Kind.REFUSED and got.frame is None and not got.estimates
    assert station.health.unauthenticated == 1 and station.session.problems == {"unauthenticated": 1}
