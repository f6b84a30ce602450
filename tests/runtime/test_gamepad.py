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
from typing import Any, NamedTuple

import pytest

from hpsctl.commands.run import RunOptions, run_meta
from hpsctl.core.config import PAD_AXES, PAD_BUTTONS, Config
from hpsctl.core.errors import HpsctlError
from hpsctl.core.metrics import RunMetrics, scored_band_deg
from hpsctl.core.pilot import PadReading, pilot_from_event
from hpsctl.core.station import Station
from hpsctl.core.surge import cruise_power_w
from hpsctl.links.sim import SimLink
from hpsctl.log.mcap_writer import Tee
from hpsctl.log.rows import LogRow
from hpsctl.log.writer import CsvLog
from hpsctl.platform.clock import SimClock
from hpsctl.runtime.config_file import load_config
from hpsctl.runtime.connect import LinkChoice
from hpsctl.runtime.gamepad import GamepadReader, load_sdl
from hpsctl.runtime.loop import ControlLoop
from hpsctl.sim.board import SimBoard
from hpsctl.sim.horizontal import HorizontalPlant
from hpsctl.sim.scenarios import make_scenario
from tests.conftest import ROOT, ListLog, hpsctl


class UsbPad(NamedTuple):
    vendor_id: int
    product_id: int
    name: bytes


F310_XINPUT = UsbPad(0x046D, 0xC21D, b"Logitech Gamepad F310")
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
        desc.vendor_id, desc.product_id, desc.name = F310_XINPUT.vendor_id, F310_XINPUT.product_id, F310_XINPUT.name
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
        # the virtual layout is SDL's own order (the mapping SDL made for it says a0 = leftx, ...); a trigger's 0 to 1
        # is its raw axis's whole travel, which SDL reads as 0 to 32767 (it rests at -32768)
        trigger = name.endswith("trigger")
        raw = max(-32768, min(32767, round(-32768 + value * 65535 if trigger else value * 32767)))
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
    board: SimBoard
    rows: Sequence[LogRow] = ()
    reader_error: str | None = None  # why the gamepad's reader thread stopped, if it did

    def cmds(self, from_s: float, to_s: float) -> list[LogRow]:
        return [r for r in self.rows if r.kind == "cmd" and from_s <= r.host_time_s < to_s]

    def events(self) -> list[Event]:
        return [Event(r.host_time_s, r.detail or "") for r in self.rows if r.kind == "event"]


class Event(NamedTuple):
    t_s: float
    text: str


def run_with_pad(cfg: Config, scenario: str, duration_s: float, actions: list[Action], *,
                 log: CsvLog | None = None) -> PadRun:
    clock = SimClock()
    sc = make_scenario(scenario, cfg)
    board = SimBoard(cfg, sc, 0)
    link = SimLink(board, clock)
    link.open()
    station = Station(cfg)
    metrics = RunMetrics(station.period_s, scored_band_deg(cfg.control), station.mixer.delta_limit_deg,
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
                           pilot=reader, vehicle=link)
        loop.run(duration_s, threading.Event())
    link.close()
    if loop.error is not None:
        raise loop.error
    assert not pending, "actions left: the run ended before their time"
    return PadRun(station, board, sink.rows, reader.error)


def _axis(name: str, value: float) -> Callable[[PadReading], bool]:
    return lambda r: r.connected and abs(r.axis(name) - value) < 1e-3


def _press(pad: VirtualPad, name: str, at_s: float, n: int) -> list[Action]:
    """Down at at_s, up a tick later; `n`: the reader's count of this button's presses once it is down."""
    return [Action(at_s, lambda: pad.button(name, True), lambda r: r.pressed(name) == n and name in r.held),
            Action(at_s + 0.01, lambda: pad.button(name, False), lambda r: name not in r.held)]


def test_the_left_stick_moves_the_roll_setpoint_and_the_vehicle_follows_it(
        virtual_pad: VirtualPad) -> None:
    cfg = load_config()
    run = run_with_pad(cfg, "calm", 24.0, [
        Action(2.0, lambda: virtual_pad.axis("leftx", 1.0), _axis("leftx", 1.0)),  # full right: +10 deg
        Action(12.0, lambda: virtual_pad.axis("leftx", 0.0), _axis("leftx", 0.0)),
    ])
    band = 0.6  # no band (the default) holds the setpoint: 0.45 deg at most off it (measured); the thesis's band 2
    leaning = run.cmds(5.0, 12.0)  # the true roll, not only the estimate; 3 s after the stick
    assert max(abs(_true_roll(r) - cfg.pilot.max_roll_deg) for r in leaning) <= band
    level = run.cmds(15.0, 24.0)
    assert max(abs(_true_roll(r)) for r in level) <= band
    pilot = [pilot_from_event(text) for _, text in run.events()]
    assert [p.roll_offset_deg for p in pilot if p is not None] == [10.0, 0.0]


def _true_roll(row: LogRow) -> float:
    assert row.true_roll_deg is not None, row
    return row.true_roll_deg


def _delta(row: LogRow) -> float:
    assert row.delta_deg is not None, row
    return row.delta_deg


def _fins_deg(row: LogRow) -> tuple[float, float]:
    assert row.port_deg is not None and row.starboard_deg is not None, row
    return row.port_deg, row.starboard_deg


def _first_engaged(rows: list[LogRow], after_s: float) -> int:
    return next(i for i, r in enumerate(rows) if r.kind == "cmd" and r.host_time_s > after_s
                and r.state in ("deadband", "active", "saturated"))


def _cmd_rows(run: PadRun) -> list[LogRow]:
    return [r for r in run.rows if r.kind == "cmd"]


def test_engage_and_override_buttons_hand_over_bumplessly(virtual_pad: VirtualPad) -> None:
    """Under the propeller's steady torque the controller holds several degrees of fin. Switched off, the fins go
    neutral; switched on again, the controller starts from the neutral fins the board reports and not from the
    integrator it had. A direct override holds the pilot's fin; released, control starts from that fin.

    The thesis's band pinned: it holds off the correction of the roll built up meanwhile for the first ticks, so
    they show the handover alone. With no band (the default) the re-engage ramp's first 0.3 deg step goes through
    the loop's stiffness at once: 2.4 deg of fin on the first tick (measured)."""
    cfg = load_config(overrides=["pilot.override='direct'", "control.deadband_deg=2",
                                 "control.deadband_release_deg=0.5"])
    run = run_with_pad(cfg, "sprint", 30.0, [
        *_press(virtual_pad, "start", 10.0, 1),  # autopilot off
        *_press(virtual_pad, "start", 12.0, 2),  # and on again
        Action(20.0, lambda: virtual_pad.axis("leftx", -0.6), _axis("leftx", -0.6)),
        Action(20.5, lambda: virtual_pad.button("rightshoulder", True), lambda r: "rightshoulder" in r.held),
        Action(22.0, lambda: virtual_pad.button("rightshoulder", False), lambda r: "rightshoulder" not in r.held),
        Action(22.0, lambda: virtual_pad.axis("leftx", 0.0), _axis("leftx", 0.0)),
    ])
    cmds = _cmd_rows(run)
    holding = [_delta(r) for r in run.cmds(8.0, 10.0)]
    # the torque needs fin (3.8 deg on the mean, the pedal ripple swinging it): a bump would show
    assert min(abs(d) for d in holding) > 1.0 and abs(sum(holding) / len(holding)) > 3.0
    off = run.cmds(10.05, 12.0)
    assert off and all(r.state == "autopilot-off" and r.port_deg == r.starboard_deg == 0.0 for r in off)
    i = _first_engaged(cmds, 12.0)
    assert abs(_delta(cmds[i]) - 0.0) <= BUMP_DEG, cmds[i]  # from the neutral fins, not the old integrator
    # the handover itself; the correction of the roll that built up meanwhile follows at the controller's pace
    assert all(abs(_delta(r)) <= BUMP_DEG for r in cmds[i:i + 5])

    pilot_fin = -round(cfg.pilot.max_direct_fin_deg * (0.7 * (0.5 / 0.9) + 0.3 * (0.5 / 0.9) ** 3), 3)
    manual = run.cmds(20.6, 22.0)
    assert manual and all(r.state == "manual" for r in manual)
    assert all(_delta(r) == pytest.approx(pilot_fin, abs=1e-9) for r in manual)
    j = _first_engaged(cmds, 22.0)
    assert all(abs(_delta(r) - pilot_fin) <= BUMP_DEG for r in cmds[j:j + 5]), (cmds[j:j + 5], pilot_fin)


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
    assert max(abs(_true_roll(r)) for r in run.cmds(10.0, 12.0)) <= 0.1  # level again (0.05 deg, no band)
    assert run.station.pilot.roll_offset_deg == -cfg.pilot.max_roll_deg  # the pad back in charge
    assert max(_true_roll(r) for r in run.cmds(17.0, 20.0)) < -7.0


def test_a_reader_thread_that_dies_leaves_neutral_inputs_and_says_why(
        virtual_pad: VirtualPad, monkeypatch: pytest.MonkeyPatch) -> None:
    """The one fault injected into the real library: from 5 s, SDL's axis read raises inside the reader's thread,
    as a broken SDL might. The reader's last reading held the stick hard over; the inputs must not stay there."""

    def broken(*args: object) -> int:
        raise OSError("SDL_GameControllerGetAxis failed")

    cfg = load_config()
    run = run_with_pad(cfg, "calm", 12.0, [
        Action(1.0, lambda: virtual_pad.axis("leftx", 1.0), _axis("leftx", 1.0)),
        Action(5.0, lambda: monkeypatch.setattr(virtual_pad.sdl, "SDL_GameControllerGetAxis", broken),
               lambda r: not r.connected),
    ])
    assert run.reader_error is not None and "SDL_GameControllerGetAxis failed" in run.reader_error
    lost = [t for t, text in run.events() if text.startswith("gamepad disconnected")]
    assert len(lost) == 1 and 5.0 <= lost[0] < 5.02
    assert run.station.pilot.roll_offset_deg == 0.0
    assert max(abs(_true_roll(r)) for r in run.cmds(9.0, 12.0)) <= 0.1  # level again (0.07 deg, no band)


def test_a_gamepad_run_replays_with_command_diff_0(virtual_pad: VirtualPad, tmp_path: Path) -> None:
    """Every input (sticks, both buttons, speed steps, the pad lost and back) replayed by `hpsctl replay`."""
    cfg = load_config(overrides=["pilot.override='direct'"])
    path = tmp_path / "pad.csv"
    log = CsvLog(path, run_meta(RunOptions(config=cfg, config_source="defaults",
                                           link=LinkChoice(scenario="sprint", fast=True))))
    try:
        run = run_with_pad(cfg, "sprint", 16.0, [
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
    states = {r.state for r in _cmd_rows(run)}
    assert {"manual", "autopilot-off", "active"} <= states
    assert run.station.speed_m_s != cfg.vehicle.speed_m_s  # the throttle and the steps moved the speed input
    assert run.station.pilot.speed_m_s == 0.6  # the stepped rest speed: the simulated pilot pedals for it
    assert run.board.power_w(16.0) == pytest.approx(cruise_power_w(cfg.vehicle, 0.6))
    r = hpsctl("replay", str(path), "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["max_command_diff_deg"] == 0.0
    pilots = [p for p in (pilot_from_event(text) for _, text in run.events()) if p is not None]
    assert len(pilots) >= 12
    assert any(p.yaw == pytest.approx(0.244, abs=1e-3) for p in pilots)  # right stick across: logged for the sim
    lim = cfg.fins.command_limit_deg  # a fin held at its limit takes less than the trim
    trimmed = [r for r in run.cmds(1.6, 2.9) if r.state in ("deadband", "active") and max(map(abs, _fins_deg(r))) < lim]
    assert trimmed and all(sum(_fins_deg(r)) / 2 == pytest.approx(1.687, abs=1e-3) for r in trimmed)  # common mode


def test_the_throttle_drives_the_simulated_hull_and_the_schedule_follows_its_speed(virtual_pad: VirtualPad) -> None:
    """Full throttle (twice the rest speed) is the power that holds 1 m/s: the hull gets there at its surge time
    constant, and the gains are scheduled on the speed it has (the simulated speed log), not the one asked for."""
    cfg = load_config()
    run = run_with_pad(cfg, "cruise", 24.0, [
        Action(12.0, lambda: virtual_pad.axis("righty", -1.0), _axis("righty", -1.0)),  # full throttle
    ])
    assert run.station.pilot.speed_m_s == 2 * cfg.vehicle.speed_m_s
    assert run.board.power_w(24.0) == pytest.approx(cruise_power_w(cfg.vehicle, 1.0))
    true = run.board.true_speed_m_s
    assert 0.8 < true < 1.0  # on its way: 12 s at a surge time constant of ~6 s at 1 m/s
    assert run.station.speed_m_s == pytest.approx(true, abs=0.011)


def test_the_reader_scales_sdls_ranges_sticks_to_plus_minus_1_and_triggers_from_0_to_1(
        virtual_pad: VirtualPad) -> None:
    """SDL gives a stick -32768 to 32767 and a trigger 0 to 32767 (at rest at its raw axis's minimum)."""
    with GamepadReader() as reader:
        assert reader.wait_for(lambda r: r.connected and r.axis("lefttrigger") == 0.0, WAIT_S), reader.reading
        virtual_pad.axis("lefttrigger", 1.0)
        lefty = PAD_AXES.index("lefty")  # raw -32768, one count past -32767: still full stick, no more
        assert virtual_pad.sdl.SDL_JoystickSetVirtualAxis(virtual_pad.joystick, lefty, -32768) == 0
        virtual_pad.axis("rightx", 0.5)
        got = reader.wait_for(lambda r: r.axis("lefttrigger") == 1.0 and r.axis("lefty") == -1.0
                              and r.axis("rightx") > 0.0, WAIT_S)
        assert got is not None, reader.reading
        assert got.axis("rightx") == round(0.5 * 32767) / 32767 and got.axis("righttrigger") == 0.0


class RawLayout(NamedTuple):
    """The F310's own raw layout in one of its modes, under the GUID SDL's database files it on Linux."""

    guid: str
    product_id: int
    n_axes: int
    n_buttons: int
    leftx: int  # the raw axis or button each default control is
    righty: int
    start: int
    rightshoulder: int


F310_MODES = {  # the switch on its back
    "xinput": RawLayout("030000006d0400001dc2000014400000", 0xC21D, 6, 11, 0, 4, 7, 5),
    "directinput": RawLayout("030000006d04000016c2000011010000", 0xC216, 4, 12, 0, 3, 9, 5),
}


@pytest.mark.skipif(sys.platform != "linux", reason="the database GUIDs used here are SDL's Linux ones")
@pytest.mark.parametrize("mode", sorted(F310_MODES))
def test_sdls_own_mapping_gives_the_f310_the_default_layout_in_both_modes(mode: str) -> None:
    """A virtual joystick with the F310's raw layout, given the mapping SDL's built-in database holds for the real
    pad: hpsctl's defaults (left stick across, right stick fore and aft, Start, RB) read the right controls."""
    sdl = _sdl()
    raw = F310_MODES[mode]
    sdl.SDL_SetHint(sdl.SDL_HINT_NO_SIGNAL_HANDLERS, b"1")
    assert sdl.SDL_InitSubSystem(sdl.SDL_INIT_GAMECONTROLLER) == 0
    try:
        builtin = sdl.SDL_GameControllerMappingForGUID(sdl.SDL_JoystickGetGUIDFromString(raw.guid.encode()))
        assert builtin, f"SDL's database has no mapping for the F310 in {mode} mode"
        desc = sdl.SDL_VirtualJoystickDesc()
        desc.version = sdl.SDL_VIRTUAL_JOYSTICK_DESC_VERSION
        desc.type = sdl.SDL_JOYSTICK_TYPE_UNKNOWN  # a bare joystick: only a mapping makes it a game controller
        desc.naxes, desc.nbuttons, desc.nhats = raw.n_axes, raw.n_buttons, 1
        desc.vendor_id, desc.product_id = 0x046D, raw.product_id
        desc.name = b"F310 " + mode.encode()
        index = sdl.SDL_JoystickAttachVirtualEx(ctypes.byref(desc))
        if index < 0:
            pytest.skip(f"SDL made no virtual joystick: {sdl.SDL_GetError().decode()}")
        virtual = ctypes.create_string_buffer(33)
        sdl.SDL_JoystickGetGUIDString(sdl.SDL_JoystickGetDeviceGUID(index), virtual, 33)
        assert sdl.SDL_GameControllerAddMapping(virtual.value + builtin[builtin.index(b","):]) >= 0
        joystick = sdl.SDL_JoystickOpen(index)
        with GamepadReader() as reader:
            assert sdl.SDL_JoystickSetVirtualAxis(joystick, raw.leftx, 32767) == 0
            assert sdl.SDL_JoystickSetVirtualAxis(joystick, raw.righty, -32768) == 0
            assert sdl.SDL_JoystickSetVirtualButton(joystick, raw.start, 1) == 0
            assert sdl.SDL_JoystickSetVirtualButton(joystick, raw.rightshoulder, 1) == 0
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


def test_the_gamepads_yaw_stick_steers_the_simulated_hull(virtual_pad: VirtualPad) -> None:
    """The route model's rudder (sim/horizontal.py, tests/commands/test_track.py): full right stick, full
    starboard rudder."""
    cfg = load_config(overrides=["sim.disturbance_rms_n_m=0"])
    run = run_with_pad(cfg, "calm", 12.0, [
        Action(2.0, lambda: virtual_pad.axis("rightx", 1.0), _axis("rightx", 1.0)),
        Action(6.0, lambda: virtual_pad.axis("rightx", 0.0), _axis("rightx", 0.0)),
    ])
    at = {round(r.host_time_s, 2): r.true_heading_deg or 0.0 for r in run.cmds(0.0, 12.0)}
    k, _ = HorizontalPlant(cfg).nomoto(cfg.vehicle.speed_m_s)
    turned = k * cfg.fins.command_limit_deg * (6.0 - 2.0)  # deg: the steady rate for as long as it was held
    assert abs(at[2.0]) < 1e-9  # straight on before the stick
    assert at[11.5] == pytest.approx(turned, rel=0.05)  # the lag in and out cancel, once settled
    assert at[11.9] - at[11.5] < 0.01 * turned  # stick centred: straight on again
