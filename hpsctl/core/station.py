"""The ground station's core: frames in, fin commands out. Pure and deterministic.

The live loop and replay both drive this class, so a replay with the
recorded config reproduces the recorded commands exactly. Every input
carries the host time at which the loop processed it; nothing here reads
a clock, sleeps, or does I/O. The protocol session (what to trust, what to
send) is `hpsctl.core.session`, the gate every board frame passes first: the
station gets its trusted frames and verdicts, adds scaling, estimation and
control, and starts them afresh at each new board session (a reboot).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from enum import Enum
from typing import Final

from hpsctl.core import protocol as p
from hpsctl.core.board_clock import BoardClock, Step
from hpsctl.core.config import Config, VehicleConfig
from hpsctl.core.control import CascadeController, Controller, FinMixer, registry
from hpsctl.core.control.schedule import gain_scales
from hpsctl.core.estimator import EstimatorSettings, RollEstimator
from hpsctl.core.excitation import Excitation
from hpsctl.core.health import LinkHealth
from hpsctl.core.imu import DEG, Calibration, Scaler, SensorSettings, Vec3, rotation_rpy_deg
from hpsctl.core.limits import clamp, clamp_abs
from hpsctl.core.pilot import PilotInput, bounded
from hpsctl.core.session import Admitted, BoardLosses, Fault, HelloVerdict, HostSession, Kind, Phase
from hpsctl.core.tuning import param_value, tune_config, tune_event

__all__ = [
    "ENGAGED",
    "SPEED_RANGE_M_S",
    "SPEED_STEP_M_S",
    "ControlState",
    "Estimate",
    "Kind",
    "Received",
    "Station",
    "Tick",
    "build_controller",
    "estimator_settings",
    "fin_mixer",
    "losses_note",
    "mode",
    "speed_event",
    "speed_from_event",
    "speed_input",
]

# Final: the compiled build keeps these in C variables, not a lookup in the module's dict at each use (125
# instructions, ten a sample and a tick)
STATUS_FRESH_S: Final = 0.5
_RAD_TO_DEG: Final = 1.0 / DEG
_NEUTRAL: Final = int(p.CommandFlag.NEUTRAL)


class ControlState(str, Enum):
    """Who commands the fins at a tick, in the log's words."""
    WAITING = "waiting"  # no board session yet, or not open
    STALE = "stale"
    OPEN_LOOP = "open-loop"
    OVERRIDE = "override"  # the board's own override input
    MANUAL = "manual"  # the pilot's override button: neutral fins, or the pilot's fin (pilot.override)
    AUTOPILOT_OFF = "autopilot-off"  # the pilot switched the autopilot off: neutral fins
    DEADBAND = "deadband"
    ACTIVE = "active"
    SATURATED = "saturated"


ENGAGED = (ControlState.DEADBAND, ControlState.ACTIVE, ControlState.SATURATED)


# The members the per-tick path names, as module names: CPython 3.11 looks an enum member up through a
# Python-level descriptor, about 0.1 us a lookup, and a tick made seven of them (benchmarks/tick_compute.py).
_WAITING: Final = ControlState.WAITING
_STALE: Final = ControlState.STALE
_OPEN_LOOP: Final = ControlState.OPEN_LOOP
_OVERRIDE: Final = ControlState.OVERRIDE
_DEADBAND: Final = ControlState.DEADBAND
_ACTIVE: Final = ControlState.ACTIVE
_SATURATED: Final = ControlState.SATURATED
_MANUAL: Final = ControlState.MANUAL
_IMU: Final = Kind.IMU
_OPEN: Final = Phase.OPEN
_BACKWARDS: Final = Step.BACKWARDS
_AHEAD: Final = Step.AHEAD


# The records a sample or a tick makes write their __init__ out: mypyc compiles that one, while the one @dataclass
# generates runs as Python, called through a keyword dict (a tick of the compiled build spent 8700 of its 19 000
# instructions making its Tick). @dataclass still gives them their repr, equality and fields().


@dataclass(slots=True, kw_only=True)
class Estimate:
    """One accepted sample and the roll estimate right after it."""

    sample: p.ImuSample
    roll_deg: float
    rate_dps: float
    seeded: bool = True  # settled enough for control to act on it

    def __init__(self, *, sample: p.ImuSample, roll_deg: float, rate_dps: float, seeded: bool = True) -> None:
        self.sample, self.roll_deg, self.rate_dps, self.seeded = sample, roll_deg, rate_dps, seeded


@dataclass(slots=True, kw_only=True)
class Received:
    """What one board frame was, did and told the station."""
    kind: Kind
    frame: p.Frame | None = None
    estimates: tuple[Estimate, ...] = ()
    error: p.FrameError | None = None
    verdict: HelloVerdict | None = None
    note: str = ""  # for the log's event row, when something worth saying happened

    def __init__(self, *, kind: Kind, frame: p.Frame | None = None, estimates: tuple[Estimate, ...] = (),
                 error: p.FrameError | None = None, verdict: HelloVerdict | None = None, note: str = "") -> None:
        self.kind, self.frame, self.estimates, self.error, self.verdict, self.note = (kind, frame, estimates, error,
                                                                                      verdict, note)


LOSS_WORDS = {"queue_drops": "host frames its BLE queue dropped", "stream_resyncs": "USB garbage runs",
              "tx_unsent": "telemetry too long to send", "tx_failed": "sends that failed",
              "imu_restarts": "IMU restarts"}


def losses_note(rose: dict[str, int], losses: BoardLosses) -> str:
    """The log's event row for a HEALTH that shows new losses: what rose, and the run's totals."""
    parts = [f"{LOSS_WORDS[name]} +{d} ({getattr(losses, name)} this run)" for name, d in rose.items()]
    return "board health: " + ", ".join(parts)


@dataclass(slots=True, kw_only=True)
class Tick:
    """One control tick: the state, the estimate, the command and the frames to send."""
    t_s: float
    state: ControlState
    roll_deg: float
    rate_dps: float
    rate_setpoint_dps: float
    delta_deg: float
    port_deg: float
    starboard_deg: float
    command_seq: int | None
    frames: tuple[bytes, ...]
    fault: str = ""  # a command the station refused to send (and sent neutral instead)
    excite_deg: float | None = None  # the excitation in delta_deg; None without run --excite

    def __init__(self, *, t_s: float, state: ControlState, roll_deg: float, rate_dps: float, rate_setpoint_dps: float,
                 delta_deg: float, port_deg: float, starboard_deg: float, command_seq: int | None,
                 frames: tuple[bytes, ...], fault: str = "", excite_deg: float | None = None) -> None:
        self.t_s, self.state, self.roll_deg, self.rate_dps = t_s, state, roll_deg, rate_dps
        self.rate_setpoint_dps, self.delta_deg, self.port_deg, self.starboard_deg = (rate_setpoint_dps, delta_deg,
                                                                                     port_deg, starboard_deg)
        self.command_seq, self.frames, self.fault, self.excite_deg = command_seq, frames, fault, excite_deg


def mode(*, may_command: bool, fresh: bool, open_loop: bool, board_override: bool, pilot_override: bool,
         autopilot: bool) -> ControlState:
    """Who moves the fins this tick; the first that holds wins:

    1. no open board session: WAITING (nothing may be commanded);
    2. no fresh estimate: STALE (neutral);
    3. run --open-loop: OPEN_LOOP (neutral, or the excitation alone);
    4. the board's own override input: OVERRIDE (the board's);
    5. the pilot's override button: MANUAL (neutral, or the pilot's direct fin);
    6. the pilot switched the autopilot off: AUTOPILOT_OFF (neutral);
    7. else the controller: ACTIVE, which its output then makes DEADBAND, ACTIVE or SATURATED.
    """
    if not may_command:
        return _WAITING
    if not fresh:
        return _STALE
    if open_loop:
        return _OPEN_LOOP
    if board_override:
        return _OVERRIDE
    if pilot_override:
        return _MANUAL
    if not autopilot:
        return ControlState.AUTOPILOT_OFF
    return _ACTIVE


def fin_mixer(config: Config) -> FinMixer:
    """Every controller's output is held to the usable lift (fins.command_limit_deg), not the structural limit."""
    return FinMixer(config.fins.command_limit_deg, config.fins.pitch_trim_deg)


def build_controller(config: Config) -> Controller:
    """The configured controller (core.control.registry), held to the mixer of the configured trim."""
    return registry.build_controller(config, fin_mixer(config))


def estimator_settings(config: Config) -> EstimatorSettings:
    """The estimator's settings from the config."""
    e = config.estimator
    return EstimatorSettings(e.time_constant_s, e.bias_time_constant_s, e.accel_gate_g,
                             config.mounting.lever_arm_m, e.lever_arm_compensation,
                             e.rate_derivative_cutoff_hz, e.turn_compensation)


SPEED_STEP_M_S = 0.1  # one press of + or - on the dashboard
_SPEED = next(f.metadata for f in fields(VehicleConfig) if f.name == "speed_m_s")
SPEED_RANGE_M_S = (_SPEED["lo"], _SPEED["hi"])  # what the config accepts


def speed_event(speed_m_s: float, gain_scale: float) -> str:
    """The log's record of a speed input; replay reads it back with `speed_from_event`."""
    return f"speed {speed_m_s:.3f} m/s: inner gains x{gain_scale:.4g}"


def speed_from_event(text: str) -> float | None:
    """The speed a log's speed event set, or None for any other event."""
    if not text.startswith("speed ") or " m/s" not in text:
        return None
    try:
        return float(text[6:text.index(" m/s")])
    except ValueError:
        return None


def speed_input(speed_m_s: float) -> float:
    """A speed as the log records it (3 decimals), inside vehicle.speed_m_s's range, so that
    the live run and its replay schedule the gains from the very same number."""
    lo, hi = SPEED_RANGE_M_S
    return float(f"{clamp(speed_m_s, lo, hi):.3f}")


def _count_fault(health: LinkHealth, fault: Fault) -> None:
    """A board frame the gate did not pass, counted in the link health by why."""
    if fault is Fault.CRC:
        health.crc_errors += 1
    elif fault is Fault.UNAUTHENTICATED:
        health.unauthenticated += 1
    elif fault is Fault.BAD_HELLO:
        health.bad_hellos += 1
    else:
        health.malformed += 1


class Station:
    """The ground station's pipeline, pure: board frames in, estimates, commands and host frames out.

    Time is an input (`receive(raw, t_s)`, `tick(t_s)`); the shell owns the clock, the link and the log.
    """

    def __init__(self, config: Config, calibration: Calibration | None = None, *, open_loop: bool = False,
                 entropy: bytes = b"hpsctl", keyed: bool | None = None, excitation: Excitation | None = None,
                 sends: bool = True) -> None:
        """`entropy` makes the session's challenges unpredictable (the shell passes os.urandom);
        `keyed` tells replay, which has no key, that the run it replays had one; `excitation` is added to
        the fin command from the first tick that may command on fresh data; `sends` false (replay, which has no
        link): each tick's COMMAND is counted as sent but not framed, its `Tick.frames` hold no COMMAND."""
        self.config = config
        self.sends = sends
        self.calibration = calibration
        self.open_loop = open_loop
        self.period_s = 1.0 / config.loop.rate_hz
        self.mounting = rotation_rpy_deg(*config.mounting.board_to_vehicle_rpy_deg)
        self.mixer = fin_mixer(config)
        self.controller = build_controller(config)
        self.gain_scale = 1.0
        self.estimator = RollEstimator(estimator_settings(config))
        self.set_speed_m_s(config.vehicle.speed_m_s)
        self.pilot = PilotInput(speed_m_s=speed_input(config.vehicle.speed_m_s))
        self.key = config.link_key
        self.session = HostSession(key=self.key, entropy=entropy,
                                   keyed=self.key is not None if keyed is None else keyed)
        self.settings: SensorSettings | None = None
        self._scaler: Scaler | None = None
        self._clock = BoardClock()
        self.health = LinkHealth()
        self._place, self._classify = self._clock.place, self.health.sequence.classify  # bound once: a sample each
        self._period_us = 1e6 / 104.0
        self.stale_after_s = config.loop.stale_after_periods * self.period_s
        self._last_sample_s: float | None = None
        self._engaged = False
        self.calibration_applied = False
        # The board a calibration was made on, when a HELLO came from another one: its offsets were refused.
        self.foreign_calibration_uid: int | None = None
        self.samples_before_hello = 0
        self.excitation = None if excitation is None else excitation.clamped(self.mixer.delta_limit_deg)
        self._excite = None if self.excitation is None else self.excitation.signal()
        self.excite_started_s: float | None = None

    @property
    def hello(self) -> p.Hello | None:
        """The adopted board session's HELLO, or None before one."""
        board = self.session.board
        return None if board is None else board.hello

    @property
    def status(self) -> p.Status | None:
        """The board's last accepted STATUS."""
        return self.session.status

    def set_speed_m_s(self, speed_m_s: float) -> None:
        """The water speed, from the config or a pilot/telemetry input: the gains are scheduled on it, and the
        estimator takes the hull's own acceleration in a turn from it."""
        self.speed_m_s = self.estimator.speed_m_s = speed_m_s
        scales = gain_scales(self.config.control, speed_m_s)
        self.gain_scale = scales.proportional
        self.controller.set_gain_scale(scales)

    def set_pilot(self, pilot: PilotInput) -> None:
        """The pilot's inputs (hpsctl.pilot), live from the gamepad or read back from the log by replay; a number
        out of its range (a damaged log) is taken as neutral."""
        pilot = bounded(pilot, self.config.pilot, speed_range_m_s=SPEED_RANGE_M_S,
                        rest_speed_m_s=speed_input(self.config.vehicle.speed_m_s))
        old, self.pilot = self.pilot, pilot
        if pilot.roll_offset_deg != old.roll_offset_deg:
            self.controller.set_roll_setpoint(self.config.control.roll_setpoint_deg + pilot.roll_offset_deg)
        if pilot.pitch_trim_deg != old.pitch_trim_deg:
            # The controllers keep the delta limit of the configured trim; the mixer holds each fin to the limit.
            fins = self.config.fins
            self.mixer = FinMixer(fins.command_limit_deg, fins.pitch_trim_deg + pilot.pitch_trim_deg)
        if pilot.speed_m_s != old.speed_m_s:
            self.set_speed_m_s(pilot.speed_m_s)

    def tune(self, key: str, value: float) -> str:
        """One gain of the controller in use changed (a ground station's PARAM_SET, or replay of its event), at
        tick time; the log's event text back. HpsctlError (one line) for a change hpsctl.core.tuning refuses.

        The controller is built afresh from the new config and engages at the next tick from the fins the
        board reports, as after an override: a new gain never makes the fins jump.
        """
        old = param_value(self.config, key)
        self.config = tune_config(self.config, key, value)
        self.controller = build_controller(self.config)
        self.set_speed_m_s(self.speed_m_s)
        self.controller.set_roll_setpoint(self.config.control.roll_setpoint_deg + self.pilot.roll_offset_deg)
        self._engaged = False
        return tune_event(key, value, old)

    def set_link_resyncs(self, resyncs: int) -> None:
        """The link's own count of bytes its stream decoder threw away, for the link health."""
        self.health.resyncs = resyncs

    def set_max_frame_bytes(self, n: int) -> None:
        """The link's largest packet from the board (BLE: MTU - 3), for OPEN; 0: the medium's default."""
        self.session.max_frame_bytes = n

    def on_link_up(self, outage_s: float | None, t_s: float) -> None:
        """The link connected at `t_s`; `outage_s` when that ends an outage."""
        if outage_s is not None:
            self.health.reconnects += 1
            self.health.outages_s.append(outage_s)
            self.session.link_restored(t_s)

    # -- inputs ----------------------------------------------------------------
    def receive(self, raw: bytes, t_s: float, arrived_s: float | None = None) -> Received:
        """One bare frame from the link at tick time `t_s`: through the session's gate (decoded, authenticated,
        judged), then, trusted, into the pipeline.

        `arrived_s`, when the link knows it, is only used to time round trips.
        """
        got = self.session.admit(raw, t_s, arrived_s)
        frame = got.frame
        if got.kind is _IMU:
            assert isinstance(frame, p.ImuFrame)
            estimates = self.on_samples(frame.samples, t_s)
            self.health.on_frame(t_s)
            return Received(kind=_IMU, frame=frame, estimates=estimates)
        return self._on_verdict(got, t_s)

    def _on_verdict(self, got: Admitted, t_s: float) -> Received:
        """A board frame the gate judged that is not a trusted sample: counted in the link health, a new board
        session started, a round trip or the board's losses told."""
        health, kind = self.health, got.kind
        if got.error is None:
            health.on_frame(t_s)
        fault = got.fault
        if fault is not None:
            _count_fault(health, fault)
        self.samples_before_hello += got.samples_before_hello
        note = ""
        if kind is Kind.HELLO:
            assert isinstance(got.frame, p.Hello) and got.verdict is not None
            self._on_board(got.frame, got.verdict)
        elif kind is Kind.HELLO_IGNORED and got.verdict != HelloVerdict.IGNORED:
            assert isinstance(got.frame, p.Hello) and got.verdict is not None
            note = f"HELLO (nonce {got.frame.session_nonce:#010x}): {got.verdict.value}"
        elif kind is Kind.STATUS and got.rtt_ms is not None:
            health.rtt_ms.append(got.rtt_ms)
        elif kind is Kind.HEALTH and got.rose:
            note = losses_note(got.rose, self.session.losses)
        return Received(kind=kind, frame=got.frame, error=got.error, verdict=got.verdict, note=note)

    def apply_hello(self, hello: p.Hello, verdict: HelloVerdict, t_s: float) -> None:
        """Act on a HELLO that a log says was adopted (replay), as the session's gate does on a live one."""
        self.session.apply_hello(hello, verdict, t_s)
        self._on_board(hello, verdict)

    def _on_board(self, hello: p.Hello, verdict: HelloVerdict) -> None:
        """An adopted HELLO: a new board session starts the pipeline afresh, on the board's settings."""
        if not verdict.new_board:
            return
        board = self.session.board
        assert board is not None
        # No samples are counted lost across a reboot: the new boot numbers its samples from its start and, on UDP
        # and BLE, sends none before a host opens its session; the restart's gap is the board's, not the link's.
        self._clock.reset()
        self.health.sequence.reset()
        self.health.board_sessions = board.number
        self.estimator.reset()
        self._engaged = False
        self._last_sample_s = None
        settings = board.settings
        cal = self.calibration
        # Another board's offsets would be worse than none: refuse them, and say so.
        self.calibration_applied = cal is not None and cal.board_uid in (None, hello.board_uid)
        self.foreign_calibration_uid = None if cal is None or self.calibration_applied else cal.board_uid
        self._scaler = Scaler(settings, self.mounting, cal if self.calibration_applied else None)
        self.estimator.scale_with(self._scaler)
        self.settings = settings
        self._period_us = 1e6 / settings.odr_hz
        keyed = self.session.keyed
        batch = p.batch_for(self.session.max_frame_bytes or p.MAX_FRAME_BYTES, hello.max_samples_per_frame,
                            keyed=keyed)
        if hello.transport == p.Transport.BLE and not self.session.max_frame_bytes:
            batch = 1
        interval = p.frame_interval_s(batch, settings.odr_hz)
        self.stale_after_s = max(self.config.loop.stale_after_periods * self.period_s,
                                 2 * interval + self.period_s)

    def on_samples(self, samples: tuple[p.ImuSample, ...], t_s: float) -> tuple[Estimate, ...]:
        """IMU samples in: placed on the board's time line, scaled, estimated; the estimates they gave."""
        on_sample = self.on_sample
        if len(samples) == 1:  # a frame a tick at 100 Hz: no list, generator and tuple of the general case
            e = on_sample(samples[0], t_s)
            return () if e is None else (e,)
        return tuple(e for e in [on_sample(s, t_s) for s in samples] if e is not None)

    def on_sample(self, sample: p.ImuSample, t_s: float) -> Estimate | None:
        """One IMU sample in (`on_samples`' step: replay's rows hold one each); its estimate, or None for a sample
        that gave none (before a HELLO, a duplicate, a board time out of line)."""
        if self._scaler is None:
            self.samples_before_hello += 1
            return None
        seq, raw_us = sample[0], sample[1]
        step, t_us = self._place(raw_us, t_s)
        if step is _BACKWARDS or step is _AHEAD:
            self.health.implausible_time += 1
            self.session.board_time_suspect(t_s)
            return None
        if self._classify(seq, raw_us, self._period_us) != "new":
            return None
        self.health.samples += 1
        est = self.estimator
        est.update_sample(t_us * 1e-6, sample)  # scaled by the board's Scaler (_on_board), in the kernel
        self._last_sample_s = t_s
        return Estimate(sample=sample, roll_deg=est.roll_rad * _RAD_TO_DEG, rate_dps=est.rate_rad_s * _RAD_TO_DEG,
                        seeded=est.seeded)

    def vehicle_rate_rad_s(self, sample: p.ImuSample) -> Vec3:
        """A sample's gyro in the vehicle frame, scaled, mounted and calibrated as the estimator takes it."""
        if self._scaler is None:
            return (math.nan, math.nan, math.nan)
        return self._scaler.gyro(sample.gx, sample.gy, sample.gz)

    def on_status(self, status: p.Status, t_s: float) -> bool:
        """A STATUS the log says was accepted (replay), as the session's gate takes a live one; False when it is
        older than the last one (ignored)."""
        outcome = self.session.on_status(status, t_s)
        if outcome.rtt_ms is not None:
            self.health.rtt_ms.append(outcome.rtt_ms)
        return outcome.accepted

    # -- the control tick --------------------------------------------------------
    def tick(self, t_s: float) -> Tick:
        """The tick at `t_s`: who commands the fins (`mode`), the controller if it does, then the command shaped
        (excitation, the guard against a non-finite one, the mixer) and framed."""
        session = self.session
        est = self.estimator
        seeded = est.seeded
        roll = est.roll_rad * _RAD_TO_DEG if seeded else math.nan
        rate = est.rate_rad_s * _RAD_TO_DEG if seeded else math.nan
        fresh = self._fresh(t_s, seeded)
        frames: list[bytes] = []
        opening = session.open_frame(t_s)
        if opening is not None:
            frames.append(opening)
        status = session.status
        if status is not None and t_s - session.status_s > STATUS_FRESH_S:
            status = None  # too old to say where the fins are, or whether the board's override is on
        pilot = self.pilot
        board_override = status is not None and status.override
        if fresh and pilot.autopilot and not (self.open_loop or board_override or pilot.override) \
                and session.may_command:
            state = _ACTIVE  # what `mode` gives when every input leaves the fins to the controller: most ticks
        else:
            state = mode(may_command=session.may_command, fresh=fresh, open_loop=self.open_loop,
                         board_override=board_override, pilot_override=pilot.override, autopilot=pilot.autopilot)
        if state is _WAITING:
            self._engaged = False
            return Tick(t_s=t_s, state=_WAITING, roll_deg=roll, rate_dps=rate, rate_setpoint_dps=0.0,
                        delta_deg=0.0, port_deg=0.0, starboard_deg=0.0, command_seq=None, frames=tuple(frames))
        sp = delta = 0.0
        direct = False  # the pilot's own fin command
        if state is _ACTIVE:
            state, sp, delta = self._control(roll, rate, status)
        elif state is _MANUAL and self.config.pilot.override == "direct":
            direct = True
            delta = clamp_abs(pilot.direct_fin_deg, self.mixer.delta_limit_deg)
        return self._shape(t_s, state, roll=roll, rate=rate, sp=sp, delta=delta, direct=direct, frames=frames)

    def _fresh(self, t_s: float, seeded: bool) -> bool:
        """Whether the estimate is fresh enough to act on; an open session with no data for too long is told."""
        last, session = self._last_sample_s, self.session
        if session.phase == _OPEN:
            opened = session.opened_s
            if t_s - (last if last is not None and last >= opened else opened) > self.stale_after_s:  # max(), inline
                session.data_stale(t_s)
        return seeded and last is not None and t_s - last <= self.stale_after_s

    def _control(self, roll: float, rate: float, status: p.Status | None) -> tuple[ControlState, float, float]:
        """The controller's (state, rate setpoint, delta); on engaging, it starts from the fins the board reports
        (`status`, when fresh), so that taking over moves nothing."""
        if not self._engaged:
            applied = 0.0
            if status is not None:
                applied = FinMixer.delta_of(status.port_cdeg * 0.01, status.starboard_cdeg * 0.01)
            self.controller.reset(applied, roll, rate)
        controller = self.controller
        if isinstance(controller, CascadeController):  # the default, typed as its class: compiled, a direct call
            out = controller.update(roll, rate)
        else:  # any Controller: the compiled build calls it by a Python-level method lookup (2500 instructions)
            out = controller.update(roll, rate)
        return (_SATURATED if out.saturated else _ACTIVE if out.engaged else _DEADBAND), out.rate_setpoint_dps, \
            out.delta_deg

    def _shape(self, t_s: float, state: ControlState, *, roll: float, rate: float, sp: float, delta: float,
               direct: bool, frames: list[bytes]) -> Tick:
        """The command `mode` and the controller chose, made safe to send: the excitation added, a non-finite one
        replaced by neutral, the fins mixed (the mixer's saturation back to the controller), and framed."""
        engaged = state is _ACTIVE or state is _DEADBAND or state is _SATURATED  # in ENGAGED, without a tuple scan
        excited = None if self._excite is None else self._excited(t_s, state, engaged, delta)
        exciting = excited is not None and state is _OPEN_LOOP  # the excitation alone moves the fins
        excite = 0.0 if excited is None else excited
        if excited is not None:
            delta = clamp_abs(delta + excited, self.mixer.delta_limit_deg)
        fault = ""
        # x - x is 0 for a finite x, NaN for an infinity or a NaN: math.isfinite's answer, without the compiled
        # build's call through the math module (750 instructions a tick)
        if (engaged or direct) and not (delta - delta == 0.0 and sp - sp == 0.0):
            # Never a NaN on the wire, nor an infinity clamped to a full fin (the controller's or the pilot's
            # direct one): neutral, start the controller afresh at the next tick, and say so.
            fault = f"non-finite command (delta {delta!r}): sent neutral and reset the controller"
            state, sp, delta, engaged, direct = _STALE, 0.0, 0.0, False, False
        # The pilot's direct fin is sent, but the controller stays disengaged: taking over again starts from the
        # fins the board reports, as after the board's own override.
        commanding = engaged or direct or exciting
        port = stbd = 0.0
        if commanding:
            port, stbd, cut_up, cut_down = self.mixer.mix_cut(delta)
            if engaged:
                # the mixer's cut fins told to the controller, whose integrator then holds that way; an active tick
                # whose fin the mixer cut is a saturated one
                controller = self.controller
                if isinstance(controller, CascadeController):  # as in _control: a direct call, compiled
                    controller.set_saturation(cut_up, cut_down)
                else:
                    controller.set_saturation(cut_up, cut_down)
                if (cut_up or cut_down) and state is _ACTIVE:
                    state = _SATURATED
        self._engaged = engaged
        flags = 0 if commanding else _NEUTRAL
        if self.sends:
            counter, frame = self.session.command_frame(round(port * 100), round(stbd * 100), flags,
                                                        t_s)  # centidegrees
            frames.append(frame)
        else:
            counter = self.session.command_counter(flags, t_s)
        return Tick(t_s=t_s, state=state, roll_deg=roll, rate_dps=rate, rate_setpoint_dps=sp, delta_deg=delta,
                    port_deg=port, starboard_deg=stbd, command_seq=counter, frames=tuple(frames), fault=fault,
                    excite_deg=None if self._excite is None else excite if engaged or exciting else 0.0)

    def _excited(self, t_s: float, state: ControlState, engaged: bool, delta: float) -> float | None:
        """The excitation to add at `t_s`: from the first tick the controller is engaged (or, open loop, the data
        fresh), for its duration; None outside it, and on a command that is not a number."""
        signal = self._excite
        if signal is None or not (engaged or state is _OPEN_LOOP):
            return None
        if self.excite_started_s is None:
            self.excite_started_s = t_s
        since = t_s - self.excite_started_s
        if since >= signal.excitation.duration_s or not math.isfinite(delta):
            return None
        return signal.value_deg(since)

    def close_frame(self, t_s: float) -> bytes | None:
        """CLOSE: fins neutral and the session ends. None when no command ever went out."""
        self._engaged = False
        return self.session.close_frame(t_s)
