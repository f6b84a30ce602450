"""The board's event loop in the kernel (BoardKernel.run, hpsctl/sim/_kernel.c) against SimBoard's Python: the
same frames at the same board times and the same state after every advance, for a host that does odd things.

The kernel runs the board's plain iterations and hands every other one back to the Python; the story below
mixes both (COMMANDs in and out of order, out of range, neutral, closing, from a stranger, damaged; OPENs; the
override; a pose; the pilot's throttle and rudder; a host that goes away; reboots; gaps past the failsafe), so a
kernel that drifts from the Python in any of them, or in where it hands back, gives other bytes or state."""

from __future__ import annotations

import math
import random
import struct
from dataclasses import replace
from typing import Any

import pytest

from hpsctl.core import protocol as p
from hpsctl.core.config import Config
from hpsctl.core.imu import DEG
from hpsctl.core.track import Pose
from hpsctl.sim import kernel
from hpsctl.sim.board import SimBoard
from hpsctl.sim.horizontal import HorizontalPlant
from hpsctl.sim.scenarios import make_scenario

needs_kernel = pytest.mark.skipif(kernel.compiled is None, reason="the simulator's C kernel is not built here")

PLANT = ("port_rad", "starboard_rad", "roll_rad", "rate_rad_s", "lift_lag_n_m", "speed_m_s")
HORIZONTAL = ("x_m", "y_m", "heading_rad", "turn_rate_rad_s", "turn_accel_rad_s2", "rudder_deg")
CORE = ("port_cdeg", "starboard_cdeg", "last_counter", "applied_counter", "commanded", "last_valid_us",
        "session", "session_frame_us", "override")
BOARD = ("t_us", "_periods", "_next_sample_us", "_next_servo_us", "_next_status_us", "_next_health_us",
         "_next_hello_us", "_flush_at_us", "_servo_port_rad", "_servo_stbd_rad", "_random_moment", "frames_sent",
         "unsent_frames", "boots")


def _state(board: SimBoard) -> tuple[Any, ...]:
    return (tuple(getattr(board, n) for n in BOARD), tuple(getattr(board.plant, n) for n in PLANT),
            tuple(getattr(board.horizontal, n) for n in HORIZONTAL), tuple(getattr(board.core, n) for n in CORE),
            dict(board.truth), board.true_pose)


def _host_frame(rng: random.Random, counter: int) -> tuple[bytes, object]:
    """A frame a host might send, and from whom (None: the USB host; "stranger": another one)."""
    peer = "stranger" if rng.random() < 0.05 else None
    r = rng.random()
    if r < 0.04:
        return p.encode_open(rng.getrandbits(32), rng.choice([0, 20, 64]), health=rng.random() < 0.5), peer
    if r < 0.07:
        good = bytearray(p.encode_command(counter, 100, -100))
        good[rng.randrange(len(good))] ^= 1 << rng.randrange(8)  # the CRC fails
        return bytes(good), peer
    if r < 0.08:
        return b"\x00garbage", peer
    cdeg = rng.choice([0, 1, -1, 2500, -2500, 8999, 9000, -9000, 9001, 12000, -30000])
    flags = rng.choice([0] * 12 + [int(p.CommandFlag.NEUTRAL)] + [2])  # 2: CLOSE
    return p.encode_command(counter, cdeg, rng.randrange(-9500, 9500), flags), peer


def _act(board: SimBoard, rng: random.Random) -> None:
    """Something the pilot, the bench or the test harness does to the board now and then."""
    r = rng.random()
    if r < 0.2:
        board.set_override(not board.core.override)
    elif r < 0.35:
        board.set_pose(rng.uniform(-20, 20), rng.uniform(-5, 5))
    elif r < 0.5:
        board.release_pose()
    elif r < 0.65:
        board.set_water_speed_m_s(rng.uniform(0.0, 2.5))
    elif r < 0.8:
        board.set_rudder_deg(rng.choice([None, 0.0, rng.uniform(-20, 20)]))
    elif r < 0.9:
        board.set_host_connected(rng.random() < 0.6)
    else:
        board.reboot(same_nonce=rng.random() < 0.5)


def _story(scenario: str, seed: int, *, acts: bool) -> tuple[list[Any], list[Any]]:
    cfg = Config()
    board = SimBoard(cfg, make_scenario(scenario, cfg), seed)
    sent: list[Any] = []
    board.attach(lambda frame, peer: sent.append((board.t_us, frame, peer)))
    rng = random.Random(seed)
    states = []
    board.deliver(p.encode_open(7))
    for k in range(1, 6):  # then quiet: the failsafe falls due at a servo pulse exactly (0.42 s), no STATUS's
        board.deliver(p.encode_command(k, 1500, -1500), 0.02 * k + 0.02)
        board.advance_to(0.02 * k + 0.02)
        states.append(_state(board))
    t, counter = 0.5, 5
    for _ in range(400):
        t += rng.choice([0.0, 1e-6, 0.001, 0.0047, 0.01, 0.01, 0.01, 0.0311, 0.2, 1.3])
        for _ in range(rng.choice([0, 1, 1, 1, 2, 3])):
            counter += rng.choice([1, 1, 1, 1, 0, -1, 3])
            frame, peer = _host_frame(rng, counter)
            board.deliver(frame, t + rng.choice([0.0, 0.0, 0.002, -0.01, 0.03]), peer)
        if acts and rng.random() < 0.03:
            _act(board, rng)
        board.advance_to(t)
        states.append(_state(board))
    return sent, states


@needs_kernel
@pytest.mark.parametrize(("scenario", "seed", "acts"), [
    ("calm", 1, False), ("course", 2, False), ("list", 3, True), ("push-off", 4, True), ("sprint", 5, True),
    ("initial-roll", 6, True), ("calm", 7, True), ("decay", 8, True)])
def test_the_boards_kernel_is_its_python_frame_for_frame(scenario: str, seed: int, acts: bool,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    compiled = _story(scenario, seed, acts=acts)
    monkeypatch.setattr(kernel, "compiled", None)
    pure = _story(scenario, seed, acts=acts)
    assert len(compiled[0]) > 300
    assert compiled[0] == pure[0]
    for i, (a, b) in enumerate(zip(compiled[1], pure[1], strict=True)):
        assert a == b, f"the state after advance {i}"


@needs_kernel
def test_the_boards_kernel_runs_the_plain_iterations() -> None:
    """The kernel is used at all: a calm stream of COMMANDs leaves its iterations to it, not to the Python."""
    cfg = Config()
    board = SimBoard(cfg, make_scenario("calm", cfg), 0)
    board.attach(lambda frame, peer: None)
    python = 0
    iterate = board._iterate

    def counted(target: int) -> int:
        nonlocal python
        python += 1
        return iterate(target)

    board._iterate = counted  # type: ignore[method-assign]
    board.deliver(p.encode_open(7))
    for i in range(1, 1001):
        board.deliver(p.encode_command(i, 100, -100), i * 0.01)
        board.advance_to(i * 0.01)
    assert board.core.applied_counter == 1000
    assert python <= 2  # the first OPEN: the rest in the kernel, STATUS and HELLO on the way


@needs_kernel
def test_the_kernel_sets_through_a_property_the_class_gains_mid_run(monkeypatch: pytest.MonkeyPatch) -> None:
    """The kernel puts an attribute straight into its object's __dict__ only while the class has no data
    descriptor of that name (what setattr would do then): once one appears, it goes through setattr."""
    cfg = Config()
    board = SimBoard(cfg, make_scenario("course", cfg), 3)
    board.attach(lambda frame, peer: None)
    board.deliver(p.encode_open(7))
    seen: list[float] = []

    def steps(first: int) -> None:
        for i in range(first, first + 200):
            board.deliver(p.encode_command(i, 100, -100), i * 0.01)
            board.advance_to(i * 0.01)

    def put(plant: HorizontalPlant, value: float) -> None:
        seen.append(value)
        plant.__dict__["x_m"] = value

    steps(1)
    monkeypatch.setattr(HorizontalPlant, "x_m", property(lambda plant: plant.__dict__["x_m"], put), raising=False)
    assert board.horizontal.x_m > 0  # a lookup: the changed class has a valid version tag again, a new one
    steps(201)
    assert len(seen) > 150  # one a run of the kernel's (200), besides the Python's STATUS iterations (10)
    assert board.horizontal.x_m == seen[-1] > 0


@needs_kernel
def test_the_kernels_pose_is_the_pythons_bit_for_bit() -> None:
    """SimBoard.true_pose from the kernel and from HorizontalPlant.board_position_m (core.track's board_offset_m)
    on any state, odd ones too: the same Pose, the same bits."""
    cfg = Config()
    cfg = replace(cfg, mounting=replace(cfg.mounting, lever_arm_m=(0.4, 0.07, -0.12)))  # each part of the arm
    board = SimBoard(cfg, make_scenario("course", cfg), 0)
    assert board._kernel is not None
    h, rng = board.horizontal, random.Random(5)
    odd = [0.0, -0.0, 1e-300, -1e308, math.inf, -math.inf, math.nan, math.pi, 1e17]
    for _ in range(3000):
        h.x_m, h.y_m = rng.choice([*odd, rng.uniform(-1e4, 1e4)]), rng.choice([*odd, rng.uniform(-50, 50)])
        h.heading_rad = rng.choice([*odd, rng.uniform(-20, 20)])
        board.plant.roll_rad = rng.choice([*odd, rng.uniform(-3.2, 3.2)])
        try:
            x, y = h.board_position_m(board.plant.roll_rad)
        except ValueError:  # math.cos of an infinity
            with pytest.raises(ValueError, match="math domain error"):
                board._kernel.pose()
            continue
        got, want = board._kernel.pose(), Pose(x, y, h.heading_rad / DEG)
        assert type(got) is Pose
        assert struct.pack("<3d", *got) == struct.pack("<3d", *want), (got, want)
