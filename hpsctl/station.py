"""The ground station's core: frames in, fin commands out. Pure and deterministic.

The live loop and replay both drive this class, so a replay with the
recorded config reproduces the recorded commands exactly. Every input
carries the host time at which the loop processed it; nothing here reads
a clock, sleeps, or does I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from . import protocol as p
from .config import Config, VehicleConfig
from .control import CascadeController, Controller, Deadband, FinMixer, RatePid, ThesisPid
from .errors import HpsctlError
from .estimator import EstimatorSettings, RollEstimator
from .health import LinkHealth
from .imu import DEG, Calibration, Scaler, SensorSettings, rotation_rpy_deg

OPEN_RETRY_S = 0.5
STATUS_FRESH_S = 0.5
_SENT_MASK = 4095
_RAD_TO_DEG = 1.0 / DEG
_NEUTRAL = int(p.CommandFlag.NEUTRAL)


@dataclass(slots=True)
class Estimate:
    """One accepted sample and the roll estimate right after it."""

    sample: p.ImuSample
    roll_deg: float
    rate_dps: float


@dataclass(slots=True)
class Received:
    kind: str  # hello, imu, status, command, open, error
    frame: p.Frame | None = None
    estimates: tuple[Estimate, ...] = ()
    error: p.FrameError | None = None


@dataclass(slots=True)
class Tick:
    t_s: float
    state: str  # waiting, stale, open-loop, override, deadband, active, saturated
    roll_deg: float
    rate_dps: float
    rate_setpoint_dps: float
    delta_deg: float
    port_deg: float
    starboard_deg: float
    command_seq: int | None
    frames: tuple[bytes, ...]


def check_key(hello: p.Hello, key: bytes | None) -> None:
    """A board built with a link key ignores every unauthenticated command: say so, once, clearly."""
    if hello.flags & p.HelloFlag.AUTH_REQUIRED and key is None:
        raise HpsctlError("the board requires a link key (it was built with HPS_LINK_KEY_HEX): set [link] "
                          "key_hex in your config to the same value")


def build_controller(config: Config) -> Controller:
    c = config.control
    dt = 1.0 / config.loop.rate_hz
    mixer = FinMixer(config.fins.limit_deg, config.fins.pitch_trim_deg)
    deadband = Deadband(c.deadband_deg, c.deadband_release_deg, round(c.deadband_settle_s / dt),
                        c.lean_allowance_deg)
    if c.controller == "thesis":
        t = c.thesis
        return ThesisPid(t.kp, t.ki, t.kd, t.i_limit_deg, dt, mixer.delta_limit_deg, deadband,
                         c.roll_setpoint_deg, c.reengage_ramp_dps)
    i = c.inner
    inner = RatePid(i.kp, i.ki, i.kd, i.ff, i.i_limit_deg, i.d_cutoff_hz, dt,
                    mixer.delta_limit_deg, i.rate_cutoff_hz)
    return CascadeController(c.outer.kp_per_s, c.outer.rate_limit_dps, inner, deadband,
                             c.roll_setpoint_deg, c.reengage_ramp_dps)


def estimator_settings(config: Config) -> EstimatorSettings:
    e = config.estimator
    return EstimatorSettings(e.time_constant_s, e.bias_time_constant_s, e.accel_gate_g,
                             config.mounting.lever_arm_m, e.lever_arm_compensation,
                             e.rate_derivative_cutoff_hz)


SPEED_STEP_M_S = 0.1  # one press of + or - on the dashboard
_SPEED = next(f.metadata for f in fields(VehicleConfig) if f.name == "speed_m_s")
SPEED_RANGE_M_S = (_SPEED["lo"], _SPEED["hi"])  # what the config accepts


def speed_event(speed_m_s: float, gain_scale: float) -> str:
    """The log's record of a speed input; replay reads it back with `speed_from_event`."""
    return f"speed {speed_m_s:.3f} m/s: inner gains x{gain_scale:.4g}"


def speed_from_event(text: str) -> float | None:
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
    return float(f"{min(hi, max(lo, speed_m_s)):.3f}")


class Station:
    def __init__(self, config: Config, calibration: Calibration | None = None,
                 open_loop: bool = False) -> None:
        self.config = config
        self.calibration = calibration
        self.open_loop = open_loop
        self.period_s = 1.0 / config.loop.rate_hz
        self.stale_after_s = config.loop.stale_after_periods * self.period_s
        self.mounting = rotation_rpy_deg(*config.mounting.board_to_vehicle_rpy_deg)
        self.mixer = FinMixer(config.fins.limit_deg, config.fins.pitch_trim_deg)
        self.controller = build_controller(config)
        self.gain_scale = 1.0
        self.set_speed_m_s(config.vehicle.speed_m_s)
        self.estimator = RollEstimator(estimator_settings(config))
        self.health = LinkHealth()
        self.key = config.link_key
        self.hello: p.Hello | None = None
        self.settings: SensorSettings | None = None
        self.status: p.Status | None = None
        self._scaler: Scaler | None = None
        self._unwrap = p.TimeUnwrapper()
        self._period_us = 1e6 / 104.0
        self._last_sample_s: float | None = None
        self._status_s = -math.inf
        self._open_sent_s = -math.inf
        self._engaged = False
        self._seq = 0
        self._auth_counter = 0
        self._sent_seq = [-1] * (_SENT_MASK + 1)  # when each recent command went out, for round trips
        self._sent_t = [0.0] * (_SENT_MASK + 1)
        self._rtt_seen_seq: int | None = None
        self.max_frame_bytes = 0  # the link's, for OPEN: the board batches samples to fit it
        self.calibration_applied = False
        self.samples_before_hello = 0
        self.stale_samples = 0

    def set_speed_m_s(self, speed_m_s: float) -> None:
        """The water speed, from the config or a pilot/telemetry input.

        Fin authority grows with v^2, so the inner-loop gains are scaled by
        (v_ref / v)^2, clamped, as ArduPilot's fixed-wing roll controller does
        with airspeed.
        """
        c = self.config.control
        self.speed_m_s = speed_m_s
        if c.speed_scheduling:
            scale = (c.reference_speed_m_s / max(speed_m_s, 1e-3)) ** 2
            self.gain_scale = min(c.schedule_max, max(c.schedule_min, scale))
        else:
            self.gain_scale = 1.0
        self.controller.set_gain_scale(self.gain_scale)

    # -- inputs ----------------------------------------------------------------
    def receive(self, raw: bytes, t_s: float, arrived_s: float | None = None) -> Received:
        """Decode one bare frame and act on it at tick time `t_s`.

        `arrived_s`, when the link knows it, is only used to time round trips.
        """
        try:
            frame = p.decode(raw)
        except p.FrameError as e:
            if e.kind == "crc":
                self.health.crc_errors += 1
            else:
                self.health.malformed += 1
            return Received("error", error=e)
        self.health.on_frame(t_s)
        if isinstance(frame, p.ImuFrame):
            return Received("imu", frame, self.on_samples(frame.samples, t_s))
        if isinstance(frame, p.Status):
            self.on_status(frame, t_s, arrived_s)
            return Received("status", frame)
        if isinstance(frame, p.Hello):
            self.on_hello(frame)
            return Received("hello", frame)
        return Received("command" if isinstance(frame, p.Command) else "open", frame)

    def on_hello(self, hello: p.Hello) -> None:
        settings = SensorSettings.from_codes(hello.whoami, hello.accel_fs_code,
                                             hello.gyro_fs_code, hello.odr_code)
        rebooted = self.hello is not None and hello.session_nonce != self.hello.session_nonce
        if rebooted:
            self._unwrap.reset()
            self.health.sequence.reset()
            self.estimator.reset()
            self._engaged = False
            self._auth_counter = 0
        if self.key is not None and (self.hello is None or rebooted):
            self._open_sent_s = -math.inf  # answer the nonce with an authenticated OPEN at once
        if self.hello is None or rebooted or settings != self.settings:
            cal = self.calibration
            # Another board's offsets would be worse than none: refuse them, and say so.
            self.calibration_applied = cal is not None and cal.board_uid in (None, hello.board_uid)
            self._scaler = Scaler(settings, self.mounting, cal if self.calibration_applied else None)
            self._period_us = 1e6 / settings.odr_hz
        self.hello, self.settings = hello, settings

    def on_samples(self, samples: tuple[p.ImuSample, ...], t_s: float) -> tuple[Estimate, ...]:
        scaler = self._scaler
        if scaler is None:
            self.samples_before_hello += len(samples)
            return ()
        out = []
        classify, unwrap = self.health.sequence.classify, self._unwrap.unwrap
        est, health, period = self.estimator, self.health, self._period_us
        for s in samples:
            if classify(s.seq, s.t_us, period) != "new":
                continue
            health.samples += 1
            est.update(unwrap(s.t_us) * 1e-6, scaler.gyro(s.gx, s.gy, s.gz), scaler.accel(s.ax, s.ay, s.az))
            out.append(Estimate(s, est.roll_rad * _RAD_TO_DEG, est.rate_rad_s * _RAD_TO_DEG))
        if out:
            self._last_sample_s = t_s
        return tuple(out)

    def on_status(self, status: p.Status, t_s: float, arrived_s: float | None = None) -> None:
        self.status, self._status_s = status, t_s
        seq = status.last_command_seq
        slot = seq & _SENT_MASK
        sent = self._sent_t[slot] if self._sent_seq[slot] == seq else None
        if (sent is not None and seq != self._rtt_seen_seq
                and status.command_age_us < p.COMMAND_AGE_MAX_US):
            self._rtt_seen_seq = seq
            rx = t_s if arrived_s is None else arrived_s
            rtt_ms = ((rx - sent) - status.command_age_us * 1e-6) * 1e3
            self.health.rtt_ms.append(round(rtt_ms, 6) + 0.0)  # + 0.0: no "-0.0" on the simulator

    # -- the control tick --------------------------------------------------------
    def _open_frame(self) -> bytes:
        if self.key is not None and self.hello is not None:
            self._auth_counter += 1
            return p.encode_open(self.max_frame_bytes, key=self.key, counter=self._auth_counter,
                                 nonce=self.hello.session_nonce)
        return p.encode_open(self.max_frame_bytes)

    def tick(self, t_s: float) -> Tick:
        est = self.estimator
        roll = est.roll_rad / DEG if est.initialised else math.nan
        rate = est.rate_rad_s / DEG if est.initialised else math.nan
        fresh = self._last_sample_s is not None and t_s - self._last_sample_s <= self.stale_after_s
        frames: list[bytes] = []
        if not fresh and t_s - self._open_sent_s >= OPEN_RETRY_S:
            self._open_sent_s = t_s
            frames.append(self._open_frame())
        if self.hello is None:
            return Tick(t_s, "waiting", roll, rate, 0.0, 0.0, 0.0, 0.0, None, tuple(frames))

        status = self.status
        override = status is not None and status.override and t_s - self._status_s <= STATUS_FRESH_S
        sp = delta = 0.0
        if not fresh:
            state = "stale"
        elif self.open_loop:
            state = "open-loop"
        elif override:
            state = "override"
        else:
            if not self._engaged:
                applied = 0.0
                if status is not None and t_s - self._status_s <= STATUS_FRESH_S:
                    applied = FinMixer.delta_of(status.port_cdeg * 0.01, status.starboard_cdeg * 0.01)
                self.controller.reset(applied, roll, rate)
            out = self.controller.update(roll, rate)
            sp, delta = out.rate_setpoint_dps, out.delta_deg
            state = "saturated" if out.saturated else "active" if out.engaged else "deadband"
        self._engaged = engaged = state in ("active", "deadband", "saturated")
        port, stbd = self.mixer.mix(delta) if engaged else (0.0, 0.0)
        flags = 0 if engaged else _NEUTRAL
        seq = self._seq = (self._seq + 1) & 0xFFFF
        if self.key is not None:
            self._auth_counter += 1
            frames.append(p.encode_command(seq, round(port * 100), round(stbd * 100), flags,
                                           key=self.key, counter=self._auth_counter,
                                           nonce=self.hello.session_nonce))
        else:
            frames.append(p.encode_command(seq, round(port * 100), round(stbd * 100), flags))
        slot = seq & _SENT_MASK  # the loop sends right after the tick
        self._sent_seq[slot] = seq
        self._sent_t[slot] = t_s
        return Tick(t_s, state, roll, rate, sp, delta, port, stbd, seq, tuple(frames))
