"""A gamepad through the real library: SDL2's game-controller API (PySDL2), driven by SDL's virtual joystick.

SDL_JoystickAttachVirtualEx makes a joystick inside SDL itself, no kernel device needed, that SDL lists,
maps and hot-plugs like a real one; it lives in this process, so the loop runs here too, on the simulated
board and clock. hpsctl's reader thread opens it through the same calls as a real pad. The test moves the
virtual sticks and presses its buttons when the simulated clock reaches a given time, and holds the loop
there until the reader has published what it set: the tick that applies it is the same on every run.
"""

from __future__ import annotations

import ctypes
import json
import os
import subprocess
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from hpsctl.commands.run import RunOptions, run_meta
from hpsctl.core.config import PAD_AXES, PAD_BUTTONS, Config
from hpsctl.core.errors import HpsctlError
from hpsctl.core.metrics import RunMetrics
from hpsctl.core.pilot import PadReading, pilot_from_event
from hpsctl.core.station import Station
from hpsctl.links.sim import SimLink
from hpsctl.log.mcap_writer import Tee
from hpsctl.log.rows import COLUMNS
from hpsctl.log.writer import CsvLog
from hpsctl.runtime.clock import SimClock
from hpsctl.runtime.config_file import load_config
from hpsctl.runtime.connect import LinkChoice
from hpsctl.runtime.gamepad import GamepadReader, load_sdl
from hpsctl.runtime.loop import ControlLoop
from hpsctl.sim.board import SimBoard
from hpsctl.sim.scenarios import make_scenario
from tests.conftest import ROOT, ListLog, hpsctl

F310_XINPUT = (0x046D, 0xC21D, b"Logitech Gamepad F310")
WAIT_S = 10.0  # for the reader thread to publish what the test set: far more than it takes on a busy machine
BUMP_DEG = 1.0  # the most the fins may move at the tick the controller takes over again


def _sdl() -> Any:
    try:
        return load_sdl()
    except HpsctlError as e:
        pytest.skip(f"no SDL2 for a virtual joystick: {e}")


class VirtualPad:
    """An SDL virtual game controller with the F310's USB ids (XInput mode): SDL gives it the standard layout."""

    def __init__(self, sdl: Any) -> None:
        self.sdl = sdl
        self.index = -1
        self.joystick: Any = None
        self.plug()

    def plug(self) -> None:
        sdl = self.sdl
        desc = sdl.SDL_VirtualJoystickDesc()
        desc.version = sdl.SDL_VIRTUAL_JOYSTICK_DESC_VERSION
        desc.type = sdl.SDL_JOYSTICK_TYPE_GAMECONTROLLER
        desc.naxes, desc.nbuttons, desc.nhats = len(PAD_AXES), len(PAD_BUTTONS), 0
        desc.vendor_id, desc.product_id, desc.name = F310_XINPUT
        self.index = sdl.SDL_JoystickAttachVirtualEx(ctypes.byref(desc))
        if self.index < 0:
            pytest.skip(f"SDL made no virtual joystick: {sdl.SDL_GetError().decode()}")
        self.joystick = sdl.SDL_JoystickOpen(self.index)
        assert self.joystick, sdl.SDL_GetError()

    def unplug(self) -> None:
        self.sdl.SDL_JoystickClose(self.joystick)
        assert self.sdl.SDL_JoystickDetachVirtual(self.index) == 0, self.sdl.SDL_GetError()
        self.joystick = None

    def axis(self, name: str, value: float) -> None:
        # the virtual layout is SDL's own order (the mapping SDL made for it says a0 = leftx, ...)
        raw = max(-32768, min(32767, round(value * 32767)))
        assert self.sdl.SDL_JoystickSetVirtualAxis(self.joystick, PAD_AXES.index(name), raw) == 0

    def button(self, name: str, down: bool) -> None:
        assert self.sdl.SDL_JoystickSetVirtualButton(self.joystick, PAD_BUTTONS.index(name), int(down)) == 0


@pytest.fixture
def virtual_pad() -> Iterator[VirtualPad]:
    sdl = _sdl()
    sdl.SDL_SetHint(sdl.SDL_HINT_NO_SIGNAL_HANDLERS, b"1")
    if sdl.SDL_InitSubSystem(sdl.SDL_INIT_GAMECONTROLLER) != 0:
        pytest.skip(f"SDL's game-controller support did not start: {sdl.SDL_GetError().decode()}")
    pad = VirtualPad(sdl)
    try:
        yield pad
    finally:
        if pad.joystick is not None:
            pad.unplug()
        sdl.SDL_QuitSubSystem(sdl.SDL_INIT_GAMECONTROLLER)


@dataclass
class Action:
    at_s: float
    do: Callable[[], None]
    until: Callable[[PadReading], bool]  # what the reader publishes once it has seen it


@dataclass
class PadRun:
    station: Station
    rows: Sequence[tuple[Any, ...]] = ()  # LogRows, read by column index

    def cmds(self, t0: float, t1: float) -> list[tuple[Any, ...]]:
        return [r for r in self.rows if r[1] == "cmd" and t0 <= r[0] < t1]

    def events(self) -> list[tuple[float, str]]:
        return [(r[0], r[COLUMNS.index("detail")]) for r in self.rows if r[1] == "event"]


def run_with_pad(cfg: Config, scenario: str, duration_s: float, actions: list[Action], *,
                 log: CsvLog | None = None) -> PadRun:
    clock = SimClock()
    sc = make_scenario(scenario, cfg)
    link = SimLink(SimBoard(cfg, sc, 0), clock)
    link.open()
    station = Station(cfg)
    metrics = RunMetrics(station.period_s, cfg.control.deadband_deg, station.mixer.delta_limit_deg,
                         sc.disturbance_at_s)
    pending = sorted(actions, key=lambda a: a.at_s)

    with GamepadReader() as reader:
        assert reader.wait_for(lambda r: r.connected, WAIT_S), "the reader did not open the virtual pad"

        def at(t: float) -> None:  # on the loop's thread, as the simulated clock reaches t
            while pending and t >= pending[0].at_s:
                action = pending.pop(0)
                action.do()
                assert reader.wait_for(action.until, WAIT_S) is not None, f"the reader missed the action at {t}"

        clock.on_advance(at)
        sink = ListLog()
        tee = Tee(sink, log) if log is not None else sink
        loop = ControlLoop(station=station, link=link, clock=clock, metrics=metrics, log=tee, truth=link,
                           pilot=reader)
        loop.run(duration_s, threading.Event())
    link.close()
    if loop.error is not None:
        raise loop.error
    assert not pending, "actions left: the run ended before their time"
    return PadRun(station, sink.rows)


def _axis(name: str, value: float) -> Callable[[PadReading], bool]:
    return lambda r: r.connected and abs(r.axis(name) - value) < 1e-3


def _press(pad: VirtualPad, name: str, at_s: float, n: int) -> list[Action]:
    """Down at at_s, up a tick later; `n`: the reader's count of this button's presses once it is down."""
    return [Action(at_s, lambda: pad.button(name, True), lambda r: r.pressed(name) == n and name in r.held),
            Action(at_s + 0.01, lambda: pad.button(name, False), lambda r: name not in r.held)]


def test_the_left_stick_moves_the_roll_setpoint_and_the_vehicle_follows_within_the_deadband(
        virtual_pad: VirtualPad) -> None:
    cfg = load_config()
    run = run_with_pad(cfg, "calm", 24.0, [
        Action(2.0, lambda: virtual_pad.axis("leftx", 1.0), _axis("leftx", 1.0)),  # full right: +10 deg
        Action(12.0, lambda: virtual_pad.axis("leftx", 0.0), _axis("leftx", 0.0)),
    ])
    band = cfg.control.deadband_deg
    leaning = run.cmds(5.0, 12.0)  # the true roll, not only the estimate; within the band 1.5 s after the stick
    assert max(abs(r[17] - cfg.pilot.max_roll_deg) for r in leaning) <= band
    level = run.cmds(15.0, 24.0)
    assert max(abs(r[17]) for r in level) <= band
    pilot = [pilot_from_event(text) for _, text in run.events()]
    assert [p.roll_offset_deg for p in pilot if p is not None] == [10.0, 0.0]


def _first_engaged(rows: list[tuple[Any, ...]], after_s: float) -> int:
    return next(i for i, r in enumerate(rows) if r[1] == "cmd" and r[0] > after_s
                and r[16] in ("deadband", "active", "saturated"))


def _cmd_rows(run: PadRun) -> list[tuple[Any, ...]]:
    return [r for r in run.rows if r[1] == "cmd"]


def test_engage_and_override_buttons_hand_over_bumplessly(virtual_pad: VirtualPad) -> None:
    """Under the propeller's steady torque the controller holds several degrees of fin. Switched off, the fins go
    neutral; switched on again, the controller starts from the neutral fins the board reports and not from the
    integrator it had. A direct override holds the pilot's fin; released, control starts from that fin."""
    cfg = load_config(overrides=["pilot.override='direct'"])
    run = run_with_pad(cfg, "prop-torque", 30.0, [
        *_press(virtual_pad, "start", 10.0, 1),  # autopilot off
        *_press(virtual_pad, "start", 12.0, 2),  # and on again
        Action(20.0, lambda: virtual_pad.axis("leftx", -0.6), _axis("leftx", -0.6)),
        Action(20.5, lambda: virtual_pad.button("rightshoulder", True), lambda r: "rightshoulder" in r.held),
        Action(22.0, lambda: virtual_pad.button("rightshoulder", False), lambda r: "rightshoulder" not in r.held),
        Action(22.0, lambda: virtual_pad.axis("leftx", 0.0), _axis("leftx", 0.0)),
    ])
    cmds = _cmd_rows(run)
    holding = [r[13] for r in run.cmds(8.0, 10.0)]
    assert min(abs(d) for d in holding) > 2.0  # the torque needs fin: a bump would show
    off = run.cmds(10.05, 12.0)
    assert off and all(r[16] == "autopilot-off" and r[14] == r[15] == 0.0 for r in off)
    i = _first_engaged(cmds, 12.0)
    assert abs(cmds[i][13] - 0.0) <= BUMP_DEG, cmds[i]  # from the neutral fins, not the old integrator
    # the handover itself; the correction of the roll that built up meanwhile follows at the controller's pace
    assert all(abs(r[13]) <= BUMP_DEG for r in cmds[i:i + 5])

    pilot_fin = -round(cfg.pilot.max_direct_fin_deg * (0.7 * (0.5 / 0.9) + 0.3 * (0.5 / 0.9) ** 3), 3)
    manual = run.cmds(20.6, 22.0)
    assert manual and all(r[16] == "manual" for r in manual)
    assert all(r[13] == pytest.approx(pilot_fin, abs=1e-9) for r in manual)
    j = _first_engaged(cmds, 22.0)
    assert all(abs(r[13] - pilot_fin) <= BUMP_DEG for r in cmds[j:j + 5]), (cmds[j:j + 5], pilot_fin)


def test_an_unplugged_pad_leaves_neutral_inputs_and_an_event_and_is_picked_up_again(
        virtual_pad: VirtualPad) -> None:
    cfg = load_config()
    run = run_with_pad(cfg, "calm", 20.0, [
        Action(1.0, lambda: virtual_pad.axis("leftx", 1.0), _axis("leftx", 1.0)),
        Action(1.0, lambda: virtual_pad.axis("righty", -1.0), _axis("righty", -1.0)),
        Action(6.0, virtual_pad.unplug, lambda r: not r.connected),
        Action(12.0, virtual_pad.plug, lambda r: r.connected),
        Action(12.5, lambda: virtual_pad.axis("leftx", -1.0), _axis("leftx", -1.0)),
    ])
    events = run.events()
    lost = [t for t, text in events if text.startswith("gamepad disconnected")]
    back = [t for t, text in events if text.startswith("gamepad connected")]
    assert len(lost) == 1 and 6.0 <= lost[0] < 6.02
    assert len(back) == 2 and back[0] == 0.0 and 12.0 <= back[1] < 12.02  # at the start, and again
    after_loss = [pilot_from_event(text) for t, text in events if t == lost[0]]
    neutral = next(p for p in after_loss if p is not None)
    assert neutral.roll_offset_deg == 0.0 and neutral.throttle == 0.5 and neutral.autopilot
    assert max(abs(r[17]) for r in run.cmds(10.0, 12.0)) <= cfg.control.deadband_deg  # level again
    assert run.station.pilot.roll_offset_deg == -cfg.pilot.max_roll_deg  # the pad back in charge
    assert max(r[17] for r in run.cmds(17.0, 20.0)) < -7.0


def test_a_gamepad_run_replays_with_command_diff_0(virtual_pad: VirtualPad, tmp_path: Path) -> None:
    """Every input (sticks, both buttons, speed steps, the pad lost and back) replayed by `hpsctl replay`."""
    cfg = load_config(overrides=["pilot.override='direct'"])
    path = tmp_path / "pad.csv"
    log = CsvLog(path, run_meta(RunOptions(config=cfg, config_source="defaults",
                                           link=LinkChoice(scenario="prop-torque", fast=True))))
    try:
        run = run_with_pad(cfg, "prop-torque", 16.0, [
            Action(1.0, lambda: virtual_pad.axis("leftx", 0.8), _axis("leftx", 0.8)),
            Action(1.5, lambda: virtual_pad.axis("lefty", -0.5), _axis("lefty", -0.5)),
            Action(2.0, lambda: virtual_pad.axis("rightx", 0.4), _axis("rightx", 0.4)),
            Action(2.5, lambda: virtual_pad.axis("righty", -0.7), _axis("righty", -0.7)),
            *_press(virtual_pad, "dpup", 3.0, 1),
            *_press(virtual_pad, "dpdown", 4.0, 1),
            *_press(virtual_pad, "dpup", 4.5, 2),
            *_press(virtual_pad, "start", 5.0, 1),
            *_press(virtual_pad, "start", 6.0, 2),
            Action(7.0, lambda: virtual_pad.button("rightshoulder", True), lambda r: "rightshoulder" in r.held),
            Action(8.0, lambda: virtual_pad.button("rightshoulder", False), lambda r: "rightshoulder" not in r.held),
            Action(10.0, virtual_pad.unplug, lambda r: not r.connected),
            Action(12.0, virtual_pad.plug, lambda r: r.connected),
            Action(12.5, lambda: virtual_pad.axis("leftx", -0.3), _axis("leftx", -0.3)),
        ], log=log)
    finally:
        log.close()
    states = {r[16] for r in _cmd_rows(run)}
    assert {"manual", "autopilot-off", "active"} <= states
    assert run.station.speed_m_s != cfg.vehicle.speed_m_s  # the throttle and the steps moved the speed input
    r = hpsctl("replay", str(path), "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["max_command_diff_deg"] == 0.0
    pilots = [p for p in (pilot_from_event(text) for _, text in run.events()) if p is not None]
    assert len(pilots) >= 12
    assert any(p.yaw == pytest.approx(0.244, abs=1e-3) for p in pilots)  # right stick across: logged for the sim
    limit = cfg.fins.command_limit_deg  # a fin held at its limit takes less than the trim
    trimmed = [r for r in run.cmds(1.6, 2.9) if r[16] in ("deadband", "active") and max(abs(r[14]), abs(r[15])) < limit]
    assert trimmed and all((r[14] + r[15]) / 2 == pytest.approx(1.687, abs=1e-3) for r in trimmed)  # common mode


# The F310's own raw layouts in its two modes (the switch on its back), with the USB ids SDL's database files them
# under on Linux: (GUID, USB product id, axes, buttons, raw leftx, raw righty, raw start, raw RB).
F310_MODES = {
    "xinput": ("030000006d0400001dc2000014400000", 0xC21D, 6, 11, 0, 4, 7, 5),
    "directinput": ("030000006d04000016c2000011010000", 0xC216, 4, 12, 0, 3, 9, 5),
}


@pytest.mark.skipif(sys.platform != "linux", reason="the database GUIDs used here are SDL's Linux ones")
@pytest.mark.parametrize("mode", sorted(F310_MODES))
def test_sdls_own_mapping_gives_the_f310_the_default_layout_in_both_modes(mode: str) -> None:
    """A virtual joystick with the F310's raw layout, given the mapping SDL's built-in database holds for the real
    pad: hpsctl's defaults (left stick across, right stick fore and aft, Start, RB) read the right controls."""
    sdl = _sdl()
    guid, product, n_axes, n_buttons, leftx, righty, start_b, rb = F310_MODES[mode]
    sdl.SDL_SetHint(sdl.SDL_HINT_NO_SIGNAL_HANDLERS, b"1")
    assert sdl.SDL_InitSubSystem(sdl.SDL_INIT_GAMECONTROLLER) == 0
    try:
        builtin = sdl.SDL_GameControllerMappingForGUID(sdl.SDL_JoystickGetGUIDFromString(guid.encode()))
        assert builtin, f"SDL's database has no mapping for the F310 in {mode} mode"
        desc = sdl.SDL_VirtualJoystickDesc()
        desc.version = sdl.SDL_VIRTUAL_JOYSTICK_DESC_VERSION
        desc.type = sdl.SDL_JOYSTICK_TYPE_UNKNOWN  # a bare joystick: only a mapping makes it a game controller
        desc.naxes, desc.nbuttons, desc.nhats = n_axes, n_buttons, 1
        desc.vendor_id, desc.product_id = 0x046D, product
        desc.name = b"F310 " + mode.encode()
        index = sdl.SDL_JoystickAttachVirtualEx(ctypes.byref(desc))
        if index < 0:
            pytest.skip(f"SDL made no virtual joystick: {sdl.SDL_GetError().decode()}")
        virtual = ctypes.create_string_buffer(33)
        sdl.SDL_JoystickGetGUIDString(sdl.SDL_JoystickGetDeviceGUID(index), virtual, 33)
        assert sdl.SDL_GameControllerAddMapping(virtual.value + builtin[builtin.index(b","):]) >= 0
        joystick = sdl.SDL_JoystickOpen(index)
        with GamepadReader() as reader:
            assert sdl.SDL_JoystickSetVirtualAxis(joystick, leftx, 32767) == 0
            assert sdl.SDL_JoystickSetVirtualAxis(joystick, righty, -32768) == 0
            assert sdl.SDL_JoystickSetVirtualButton(joystick, start_b, 1) == 0
            assert sdl.SDL_JoystickSetVirtualButton(joystick, rb, 1) == 0
            got = reader.wait_for(lambda r: r.connected and r.axis("leftx") == 1.0 and r.axis("righty") == -1.0
                                  and {"start", "rightshoulder"} <= r.held, WAIT_S)
            assert got is not None, reader.reading
            assert got.axis("rightx") == 0.0 and got.axis("lefty") == 0.0
        sdl.SDL_JoystickClose(joystick)
        sdl.SDL_JoystickDetachVirtual(index)
    finally:
        sdl.SDL_QuitSubSystem(sdl.SDL_INIT_GAMECONTROLLER)


def test_without_the_library_gamepad_says_what_to_install_before_anything_moves(tmp_path: Path) -> None:
    """The one test double here: a `sdl2` that fails to import, as on a machine without the gamepad extra (the
    suite's own environment has it, and removing it would break the other tests)."""
    shadow = tmp_path / "shadow"
    (shadow / "sdl2").mkdir(parents=True)
    (shadow / "sdl2" / "__init__.py").write_text("raise ImportError(\"No module named 'sdl2'\")\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(shadow), str(ROOT)]))
    r = subprocess.run([sys.executable, "-m", "hpsctl", "run", "--gamepad", "--fast", "--duration", "5",
                        "--log", str(tmp_path / "x.csv")], cwd=tmp_path, env=env, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "pip install -e '.[gamepad]'" in lines[0], r.stderr
    assert not (tmp_path / "x.csv").exists() and "link:" not in r.stderr


def test_gamepad_without_a_value_takes_the_first_pad_and_a_run_without_one_waits_for_it(tmp_path: Path) -> None:
    _sdl()
    for args in (["--gamepad", "--fast", "--duration", "2"], ["--fast", "--duration", "2", "--gamepad"]):
        r = hpsctl("run", *args, "--no-log", "--json", cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        assert "gamepad: none connected yet: pilot inputs neutral until one is" in r.stderr
        assert json.loads(r.stdout)["duration_s"] == pytest.approx(2.0, abs=0.05)  # --fast was not taken as a NAME
    named = hpsctl("run", "--gamepad", "F310", "--fast", "--duration", "1", "--no-log", cwd=tmp_path)
    assert named.returncode == 0 and "none matching 'F310'" in named.stderr, named.stderr
