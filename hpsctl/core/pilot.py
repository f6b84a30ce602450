"""The pilot's gamepad as control inputs: stick shaping, the button logic, and the log's record of them. Pure.

A `PadReading` is what the gamepad reader (hpsctl.runtime.gamepad, the shell) saw
last, in SDL's game-controller layout; `step` turns the readings, one per
control tick, into a `PilotInput`, the only thing the station takes
(`Station.set_pilot`). Every value a `PilotInput` holds is rounded as the
log writes it (`pilot_event`), so a replay that reads the event back
(`pilot_from_event`) hands the station the very same numbers.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from hpsctl.core.config import PAD_AXES, PAD_BUTTONS, PilotConfig

__all__ = [
    "NO_PAD",
    "PadReading",
    "PilotInput",
    "PilotState",
    "bounded",
    "pilot_event",
    "pilot_from_event",
    "shape",
    "start",
    "step",
]

THROTTLE_AT_REST = 0.5  # the thesis's default: half the throttle's range


def _q(x: float) -> float:
    """Rounded as the log writes it (3 decimals), and never -0.0, which the log would write as such."""
    return float(f"{x:.3f}") + 0.0


@dataclass(frozen=True, slots=True, kw_only=True)
class PadReading:
    """One look at the pad: axes in PAD_AXES order (sticks -1 to 1, SDL's sign: right and back positive;
    triggers 0 to 1), the buttons held, and how often each was pressed since the reader opened this pad (so a
    press shorter than a control tick still counts)."""

    connected: bool
    name: str = ""
    axes: tuple[float, ...] = (0.0,) * len(PAD_AXES)
    held: frozenset[str] = frozenset()
    presses: tuple[int, ...] = (0,) * len(PAD_BUTTONS)

    def axis(self, name: str) -> float:
        """The named axis's position, -1 to 1."""
        return self.axes[PAD_AXES.index(name)]

    def pressed(self, name: str) -> int:
        """How many times the named button was pressed since the pad was opened."""
        return self.presses[PAD_BUTTONS.index(name)]


NO_PAD = PadReading(connected=False)


@dataclass(frozen=True, slots=True, kw_only=True)
class PilotInput:
    """What the pilot asks of the station."""

    roll_offset_deg: float = 0.0  # added to control.roll_setpoint_deg
    pitch_trim_deg: float = 0.0  # common-mode fin, added to fins.pitch_trim_deg
    yaw: float = 0.0  # rudder, -1 to 1 (for the simulator's route model)
    throttle: float = THROTTLE_AT_REST  # 0 to 1
    speed_m_s: float  # the speed input the gains are scheduled on
    autopilot: bool = True  # False: fins neutral until engaged again
    override: bool = False  # the override button is held
    direct_fin_deg: float = 0.0  # the coupled fin an override holds (0: neutral)

    @property
    def text(self) -> str:
        """The dashboard's line."""
        mode = ("override" + (f" fin {self.direct_fin_deg:+.1f} deg" if self.direct_fin_deg else " (neutral)")
                if self.override else "autopilot on" if self.autopilot else "autopilot OFF")
        return (f"roll {self.roll_offset_deg:+.1f} deg  pitch {self.pitch_trim_deg:+.1f} deg  yaw {self.yaw:+.2f}  "
                f"throttle {self.throttle:.2f}  {mode}")


@dataclass(frozen=True, slots=True, kw_only=True)
class PilotState:
    """What `step` carries from one tick to the next."""

    input: PilotInput
    rest_speed_m_s: float  # the speed at rest throttle, moved by the speed steps
    presses: tuple[int, ...] = (0,) * len(PAD_BUTTONS)  # the last reading's counters
    connected: bool = False


def start(speed_m_s: float) -> PilotState:
    """No pad yet: neutral inputs, the autopilot on, the speed as configured."""
    v = _q(speed_m_s)
    return PilotState(input=PilotInput(speed_m_s=v), rest_speed_m_s=v)


def shape(x: float, deadzone: float, expo: float) -> float:
    """A stick's -1..1 after the deadzone (rescaled so full stick stays 1) and expo (1-e) x + e x^3. A reading no
    stick gives (not a number, or past full travel) is centred: a broken reading must not be full stick."""
    mag = abs(x)
    if not mag <= 1.0 or mag <= deadzone:
        return 0.0
    y = min(1.0, (mag - deadzone) / (1.0 - deadzone))
    y = (1.0 - expo) * y + expo * y * y * y
    return y if x > 0 else -y


def _speed(rest_m_s: float, throttle: float, *, range_m_s: tuple[float, float]) -> float:
    """Rest throttle is the rest speed; full throttle twice it, none the slowest the config allows."""
    lo, hi = range_m_s
    return _q(min(hi, max(lo, rest_m_s * throttle / THROTTLE_AT_REST)))


def step(state: PilotState, pad: PadReading, cfg: PilotConfig, *, speed_range_m_s: tuple[float, float]) -> PilotState:
    """The pilot's inputs after `pad`. A pad that is gone leaves every input neutral (sticks centred, no
    override), the autopilot as it was, and the rest speed where the steps left it."""
    lo, hi = speed_range_m_s
    if not pad.connected:
        inp = PilotInput(speed_m_s=_speed(state.rest_speed_m_s, THROTTLE_AT_REST, range_m_s=speed_range_m_s),
                         autopilot=state.input.autopilot)
        return PilotState(input=inp, rest_speed_m_s=state.rest_speed_m_s, presses=state.presses, connected=False)
    # The reader counts a pad's presses from when it opened it: a pad that (re)connects starts from none.
    before = state.presses if state.connected else (0,) * len(PAD_BUTTONS)

    def presses(button: str) -> int:
        i = PAD_BUTTONS.index(button)
        return max(0, pad.presses[i] - before[i])

    def stick(axis: str) -> float:
        return shape(pad.axis(axis), cfg.deadzone, cfg.expo)

    rest = state.rest_speed_m_s
    steps = presses(cfg.speed_up_button) - presses(cfg.speed_down_button)
    if steps:
        rest = _q(min(hi, max(lo, rest + steps * cfg.speed_step_m_s)))
    autopilot = state.input.autopilot != (presses(cfg.engage_button) % 2 == 1)
    override = cfg.override_button in pad.held
    roll = stick(cfg.roll_axis)
    throttle = _q(min(1.0, max(0.0, THROTTLE_AT_REST - THROTTLE_AT_REST * stick(cfg.throttle_axis))))
    inp = PilotInput(roll_offset_deg=_q(roll * cfg.max_roll_deg),
                     pitch_trim_deg=_q(-stick(cfg.pitch_axis) * cfg.max_pitch_deg), yaw=_q(stick(cfg.yaw_axis)),
                     throttle=throttle, speed_m_s=_speed(rest, throttle, range_m_s=speed_range_m_s),
                     autopilot=autopilot, override=override,
                     direct_fin_deg=_q(roll * cfg.max_direct_fin_deg) if override and cfg.override == "direct" else 0.0)
    return PilotState(input=inp, rest_speed_m_s=rest, presses=pad.presses, connected=True)


def bounded(inp: PilotInput, cfg: PilotConfig, *, speed_range_m_s: tuple[float, float],
            rest_speed_m_s: float) -> PilotInput:
    """`inp` with each number that `step` could not have made (not finite, or past its limit, as a damaged log
    may hold) at its neutral value instead: such an input never moves a fin past the pilot's limits. What `step`
    makes comes back unchanged, so a replay applies the very numbers the run did."""

    def within(x: float, limit: float) -> float:
        return x if abs(x) <= _q(limit) else 0.0  # as `step` rounds: full stick is the limit rounded; NaN is out

    lo, hi = speed_range_m_s
    speed = inp.speed_m_s if _q(lo) <= inp.speed_m_s <= _q(hi) else rest_speed_m_s
    throttle = inp.throttle if 0.0 <= inp.throttle <= 1.0 else THROTTLE_AT_REST
    return PilotInput(roll_offset_deg=within(inp.roll_offset_deg, cfg.max_roll_deg),
                      pitch_trim_deg=within(inp.pitch_trim_deg, cfg.max_pitch_deg), yaw=within(inp.yaw, 1.0),
                      throttle=throttle, speed_m_s=speed, autopilot=inp.autopilot, override=inp.override,
                      direct_fin_deg=within(inp.direct_fin_deg, cfg.max_direct_fin_deg))


def pilot_event(inp: PilotInput) -> str:
    """The log's record of a pilot input; replay reads it back with `pilot_from_event`."""
    return (f"pilot: roll {inp.roll_offset_deg:+.3f} deg, pitch {inp.pitch_trim_deg:+.3f} deg, yaw {inp.yaw:+.3f}, "
            f"throttle {inp.throttle:.3f}, speed {inp.speed_m_s:.3f} m/s, "
            f"autopilot {'on' if inp.autopilot else 'off'}, override {'on' if inp.override else 'off'}, "
            f"fin {inp.direct_fin_deg:+.3f} deg")


_EVENT = re.compile(r"pilot: roll (\S+) deg, pitch (\S+) deg, yaw (\S+), throttle (\S+), speed (\S+) m/s, "
                    r"autopilot (on|off), override (on|off), fin (\S+) deg$")


def pilot_from_event(text: str) -> PilotInput | None:
    """The pilot's input recorded in a log event, or None for any other event."""
    m = _EVENT.match(text)
    if m is None:
        return None
    try:
        roll, pitch, yaw, throttle, speed, fin = (float(m.group(i)) for i in (1, 2, 3, 4, 5, 8))
    except ValueError:
        return None
    return PilotInput(roll_offset_deg=roll, pitch_trim_deg=pitch, yaw=yaw, throttle=throttle, speed_m_s=speed,
                      autopilot=m.group(6) == "on", override=m.group(7) == "on", direct_fin_deg=fin)
