"""A simulated Nano 33 IoT running hps_link, down to the bytes it sends.

The board keeps integer microseconds from power-on and works through its
events in time order: IMU samples at the output data rate, batch flushes
(15 ms), servo refreshes at 50 Hz (a new command reaches the fin only at the
next pulse), STATUS at 5 Hz, HEALTH once a second to a host that asked, HELLO once a second on USB, and host frames at
their arrival times. Between events the roll plant is integrated. Nothing
here reads a clock: `advance_to` is driven by the simulated or the wall
clock from outside.

`reboot()` restarts the board as a power cycle would (the vehicle keeps
rolling): a new nonce unless told otherwise, board time from the start
again, no session, fins neutral.
"""

from __future__ import annotations

import functools
import math
import random
from collections import deque
from collections.abc import Callable
from typing import Any

from hpsctl import __version__
from hpsctl.core import protocol as p
from hpsctl.core.config import Config
from hpsctl.core.imu import DEG, Vec3, accel_fs_code, gyro_fs_code, odr_code
from hpsctl.core.servo import SERVO_PERIOD_S
from hpsctl.core.surge import cruise_power_w
from hpsctl.core.track import Pose
from hpsctl.sim import kernel
from hpsctl.sim.firmware import FirmwareCore, Reply
from hpsctl.sim.horizontal import HorizontalPlant
from hpsctl.sim.nonce import session_nonce
from hpsctl.sim.plant import MAX_STEP_S, RollPlant
from hpsctl.sim.scenarios import Scenario, ScriptReader
from hpsctl.sim.sensor import ImuSensor

__all__ = ["SimBoard", "firmware_version"]

SERVO_PERIOD_US = round(SERVO_PERIOD_S * 1e6)
STATUS_PERIOD_US = 200_000
HEALTH_PERIOD_US = 1_000_000  # to a host whose OPEN asked for it
HELLO_PERIOD_US = 1_000_000
UDP_SESSION_IDLE_US = 2_000_000  # a UDP session with no valid frame from its holder this long ends
DISTURBANCE_TAU_S = 0.5


def firmware_version() -> tuple[int, int, int]:
    parts = [*__version__.split("."), "0", "0"][:3]
    return tuple(int("".join(c for c in x if c.isdigit()) or 0) for x in parts)  # type: ignore[return-value]


class SimBoard:
    def __init__(self, config: Config, scenario: Scenario, seed: int = 0,
                 transport: p.Transport = p.Transport.USB, *, boot_count: int = 0) -> None:
        """`boot_count`: the firmware's boot counter in flash at power-on, the boots before this one (0: a board
        fresh from an upload, which erases it); `hpsctl simboard` keeps it across its processes, as flash does."""
        self.config = config
        self.scenario = scenario
        self._power_script = ScriptReader(scenario.power_w_from_s)
        self._rudder_script = ScriptReader(scenario.rudder_deg_from_s)
        # Scenario's moments written out (_external_moment): the same operations, without two calls a step
        self._heel_free = not scenario.list_moment_n_m and not scenario.list_step_n_m  # its moment is then 0.0
        self._torque_per_w, self._ripple = scenario.torque_per_w, scenario.ripple
        self._pedal_rad_per_s = 2.0 * math.pi * 2.0 * scenario.cadence_hz  # the phase's factors, in their order
        self.transport = transport
        self._udp = transport == p.Transport.UDP  # an enum's comparison, at every sample otherwise
        # the firmware ends a UDP session its holder left idle; read once, not at every event
        self._session_idle_us = UDP_SESSION_IDLE_US if transport == p.Transport.UDP else 0
        sim = config.sim
        self._rng_sensor = random.Random(seed * 7919 + 1)
        self._rng_disturb = random.Random(seed * 7919 + 2)
        self._rng_boot = random.Random(seed * 7919 + 3)
        self.plant = RollPlant(config.vehicle, config.fins, scenario.initial_roll_deg, scenario.initial_speed_m_s)
        self.horizontal = HorizontalPlant(config)
        self._pilot_rudder_deg: float | None = None
        self._pilot_power_w: float | None = None  # the pilot's throttle; None: the scenario's script pedals
        self.sensor = ImuSensor(sim.sensor, config.mounting, self._rng_sensor, sim.mounting_error_rpy_deg)
        # While someone holds the board in a pose (calibration), the plant is not in charge.
        self.pose_deg: tuple[float, float] | None = None
        self._bump_at_us = -1 if sim.calibration_bump_at_s < 0 else round(sim.calibration_bump_at_s * 1e6)
        self.board_uid = self._rng_boot.getrandbits(32)
        self.key = config.link_key
        self._send: Callable[[bytes, object], None] = lambda frame, peer: None
        self._inbox: deque[tuple[int, bytes, object]] = deque()
        self.t_us = 0  # since the simulation began; the board's own clock restarts at each boot
        self._odr_hz = sim.sensor.odr_hz
        self._batch_cap = sim.samples_per_frame
        self._servo_port_rad = 0.0
        self._servo_stbd_rad = 0.0
        self._next_servo_us = 0
        self._random_moment = 0.0
        self._disturb_a = math.exp(-SERVO_PERIOD_US * 1e-6 / DISTURBANCE_TAU_S)
        self.truth: dict[int, tuple[int, float]] = {}
        self.frames_sent = 0
        self.unsent_frames = 0  # telemetry larger than the link could carry: never sent, as the firmware
        self.boots = 0
        self._host_connected = True
        self.crypto_chip = True  # the ATECC608A gives random bits (False: the boot counter alone, as without it)
        self.boot_count = boot_count  # the firmware's counter in flash: it survives every reboot and power cycle
        self._boot(self._next_nonce(), sim.board_time_start_us, p.ResetCause.POWER_ON)
        self._kernel = self._board_kernel()
        # the servo pulse's random moment: from the board's kernel's copy of the generator where it runs
        self._normal = (functools.partial(self._rng_disturb.gauss, 0, 1) if self._kernel is None else
                        self._kernel.gauss)

    def _board_kernel(self) -> Any:
        """The kernel's event loop for this board (kernel.py), or None: the board's Python runs every iteration.
        Not for a key (every frame's tag) or UDP (its session's idle end): those iterations are the Python's."""
        compiled, sensor = kernel.compiled, self.sensor._compiled
        if compiled is None or self.plant.compiled is None or sensor is None or self.key is not None or self._udp:
            return None
        sc, h = self.scenario, self.horizontal
        return compiled.BoardKernel(
            plant=self.plant, surge=self.plant.surge, horizontal=h, inbox=self._inbox, truth=self.truth,
            power_script=self._power_script, rudder_script=self._rudder_script, roll=self.plant.compiled,
            imu=sensor, rng_state=self._rng_disturb.getstate(), odr_hz=self._odr_hz, disturb_a=self._disturb_a,
            sigma=sc.disturbance_rms_n_m, torque_per_w=self._torque_per_w, ripple=self._ripple,
            pedal=self._pedal_rad_per_s, heel_free=self._heel_free, list_moment=sc.list_moment_n_m,
            list_step=sc.list_step_n_m, list_step_at=sc.list_step_at_s, release_s=sc.release_at_s,
            max_substep=MAX_STEP_S, servo_rate=self.plant.servo_rate_rad_s, mass=h.mass_kg, gm=h.gm_m,
            yaw_inertia=h.yaw_inertia, arm=h.arm_m, rudders=h.rudders, stall=h.stall_rad,
            half_rho_s_a=h._half_rho_s_a, servo_period_us=SERVO_PERIOD_US, pose=Pose, lever_arm_m=h.lever_arm_m)

    def _next_nonce(self) -> int:
        self.boot_count += 1
        random16 = self._rng_boot.getrandbits(16) if self.crypto_chip else None
        return session_nonce(self.boot_count, self.board_uid, random16)

    def _boot(self, nonce: int, clock_start_us: int, cause: int) -> None:
        cfg = self.config
        self.boots += 1
        self.core = FirmwareCore(fin_limit_cdeg=round(cfg.fins.limit_deg * 100), failsafe_us=cfg.sim.failsafe_ms * 1000,
                                 key=self.key, session_nonce=nonce)
        self.reset_cause = cause
        self.session_peer: object = None
        self._boot_us = self.t_us
        self._clock_start_us = clock_start_us
        self._periods = 0  # sample periods since boot: the IMU counter
        self._next_sample_us = self.t_us
        self._next_status_us = self.t_us + STATUS_PERIOD_US
        self._next_health_us = self.t_us + HEALTH_PERIOD_US
        self._health = False  # the session's host asked for HEALTH in its OPEN
        self._next_hello_us = self.t_us if self.transport == p.Transport.USB else math.inf
        self._flush_at_us = math.inf
        self._batch: list[bytes] = []  # the waiting samples, each its part of the IMU frame (ImuSensor.piece)
        self._batch_t_us = 0  # the last one's board time
        self._batch_epoch = 0
        # BLE notifications carry 20 bytes until the host says otherwise in OPEN
        self._max_frame = self._default_max_frame()
        self._batch_size = self._default_batch()
        self._inbox.clear()

    def reboot(self, *, same_nonce: bool = False, cause: int = p.ResetCause.WATCHDOG) -> None:
        """Restart the firmware: fins neutral, a new nonce (or the old one), board time from 0."""
        nonce = self.core.session_nonce if same_nonce else self._next_nonce()
        self._boot(nonce, 0, cause)

    @property
    def session_nonce(self) -> int:
        return self.core.session_nonce

    def _default_max_frame(self) -> int:
        return p.BLE_DEFAULT_PAYLOAD if self.transport == p.Transport.BLE else p.MAX_FRAME_BYTES

    def _default_batch(self) -> int:
        return p.batch_for(self._default_max_frame(), self._batch_cap, keyed=self.key is not None)

    def attach(self, send: Callable[[bytes, object], None]) -> None:
        """Where the board's bare frames go: send(frame, peer).

        `peer` is where the frame is addressed: the host that holds the
        session, for telemetry (None on USB and BLE), or the sender of the
        frame being answered. The link frames bytes for its medium. `send`
        runs within `advance_to` and may read the board's time (`t_us`,
        `t_s`) but not the rest of its state, which the kernel's loop
        writes back only at its end; nor may it change the board.
        """
        self._send = send

    def micros(self) -> int:
        return (self._clock_start_us + self.t_us - self._boot_us) & 0xFFFFFFFF

    @property
    def t_s(self) -> float:
        return self.t_us * 1e-6

    @property
    def true_roll_deg(self) -> float:
        return self.plant.roll_rad / DEG

    @property
    def true_pose(self) -> Pose:
        if self._kernel is not None:  # the same arithmetic; the loop logs it at every tick
            return self._kernel.pose()  # type: ignore[no-any-return]
        h = self.horizontal
        x, y = h.board_position_m(self.plant.roll_rad)
        return Pose(x, y, h.heading_rad / DEG)

    def set_rudder_deg(self, deg: float | None) -> None:
        """The pilot's yaw, as a rudder angle (positive: nose to starboard); None: the scenario's script."""
        self._pilot_rudder_deg = deg

    def set_override(self, active: bool) -> None:
        self.core.set_override(active)

    def set_water_speed_m_s(self, speed_m_s: float) -> None:
        """The pilot's throttle: from now on the pilot pedals at the power that holds `speed_m_s`, and the hull
        gets there at its surge time constant (core.surge). From the host's thread: the plant belongs to the
        thread that advances the board, which takes the new power up at its next step."""
        self._pilot_power_w = cruise_power_w(self.config.vehicle, speed_m_s)  # one assignment: old or new

    def power_w(self, t_s: float) -> float:
        """The pilot's shaft power at t_s: the throttle's, once it has moved, else the scenario's script."""
        pilot = self._pilot_power_w
        return self.scenario.power_w(t_s) if pilot is None else pilot

    @property
    def true_speed_m_s(self) -> float:
        return self.plant.speed_m_s

    def hello(self, *, challenge: int | None = None, busy: bool = False, opened: bool = False) -> p.Hello:
        s = self.config.sim.sensor
        flags = p.HelloFlag.OVERRIDE_INPUT | (p.HelloFlag.AUTH_REQUIRED if self.key else 0)
        if self.crypto_chip:
            flags |= p.HelloFlag.NONCE_RANDOM
        if busy:
            flags |= p.HelloFlag.BUSY
        if opened:
            flags |= p.HelloFlag.OPENED
        return p.Hello(protocol_version=p.PROTOCOL_VERSION, firmware_version=firmware_version(), whoami=s.whoami,
                       accel_fs_code=accel_fs_code(s.accel_fs_g), gyro_fs_code=gyro_fs_code(s.gyro_fs_dps),
                       odr_code=odr_code(s.odr_hz), board_uid=self.board_uid,
                       failsafe_ms=self.config.sim.failsafe_ms, max_samples_per_frame=self._batch_cap,
                       flags=int(flags), transport=int(self.transport), session_nonce=self.core.session_nonce,
                       reset_cause=self.reset_cause, last_counter=self.core.last_counter,
                       challenge=self.core.challenge if challenge is None else challenge, t_us=self.micros(),
                       epoch=self.epoch())

    def hello_frame(self, *, busy: bool = False, opened: bool = False) -> bytes:
        return p.encode_hello(self.hello(busy=busy, opened=opened), key=self.key)

    def epoch(self) -> int:
        """How often the board's micros() has wrapped since boot: telemetry tags cover it."""
        return (self._clock_start_us + self.t_us - self._boot_us) >> 32

    def deliver(self, frame: bytes, at_s: float | None = None, peer: object = None) -> None:
        """A bare host frame from `peer` that reaches the board at `at_s` (default: now)."""
        at_us = self.t_us if at_s is None else max(self.t_us, round(at_s * 1e6))
        self._inbox.append((at_us, frame, peer))

    def inject(self, frame: bytes) -> None:
        """Put bytes on the wire that this firmware did not make (a forgery), to the session's host."""
        self._send(frame, self.session_peer)

    def _emit(self, frame: bytes, peer: object = None) -> None:
        # A notification longer than MTU - 3 would be cut short by ArduinoBLE; HELLO is the info
        # characteristic's value on BLE, read whole.
        if frame[0] != p.FrameType.HELLO and len(frame) > self._max_frame:
            self.unsent_frames += 1
            return
        self.frames_sent += 1
        self._send(frame, self.session_peer if peer is None else peer)

    def set_host_connected(self, connected: bool) -> None:
        """A host on the medium (USB: DTR high; BLE: a central connected and subscribed), or none.

        Without one the firmware ends the session and streams nothing, and the next host starts at the
        medium's default frame size until its OPEN says its own (hps_board.cpp, Board::poll and sample)."""
        self._host_connected = connected
        if not connected:
            self.core.end_session()
            self.session_peer = None
            self._batch, self._flush_at_us = [], math.inf
            self._max_frame, self._batch_size = self._default_max_frame(), self._default_batch()

    def _streaming(self) -> bool:
        if self._udp:
            return self.core.session
        return self._host_connected

    def _external_moment(self, t_s: float, power_w: float) -> float:
        """The moment on the hull at `t_s` but the fins': list, propeller (at the pilot's `power_w` then), waves,
        a turn's."""
        heel = 0.0 if self._heel_free else self.scenario.external_moment_n_m(t_s, self.plant.roll_rad)
        torque = self._torque_per_w
        propeller = (0.0 if power_w <= 0.0 or not torque else
                     torque * power_w * (1.0 + self._ripple * math.sin(self._pedal_rad_per_s * t_s)))
        m = heel + propeller + self._random_moment
        h = self.horizontal
        return m + h.roll_moment_n_m(self.plant.speed_m_s) if h.turn_rate_rad_s else m

    def next_event_s(self) -> float:
        """When the board next has work (a sample, batch flush, servo pulse, STATUS, HELLO, a host frame due)."""
        inbox_us = self._inbox[0][0] if self._inbox else math.inf
        return min(self._next_sample_us, self._next_servo_us, self._next_status_us, self._next_hello_us,
                   self._next_health_us, self._flush_at_us, inbox_us) * 1e-6

    def advance_to(self, t_s: float) -> None:
        target = round(t_s * 1e6)
        run = self._kernel
        while True:
            # the kernel's iterations while they are plain, each as _iterate's (a sample's frame to _emit)
            if run is not None and run.run(self, target) is None:
                return
            if self._iterate(target) >= target:
                return

    def _iterate(self, target: int) -> int:
        """One iteration of advance_to's: the plant stepped to the next event, then the events due; the time."""
        plant, inbox, scenario, horizontal = self.plant, self._inbox, self.scenario, self.horizontal
        # power_w, the hold and the surge written out: the same operations on the same values (a step's Python
        # was a third of the board's)
        inbox_us = inbox[0][0] if inbox else math.inf
        nxt = min(self._next_sample_us, self._next_servo_us, self._next_status_us, self._next_health_us,
                  self._next_hello_us, self._flush_at_us, inbox_us, target)
        now = self.t_us
        if nxt > now:
            t_s = now * 1e-6  # the step's start
            dt = (nxt - now) * 1e-6
            pilot_power = self._pilot_power_w
            power = self._power_script.at(t_s) if pilot_power is None else pilot_power
            plant.step(dt, self._servo_port_rad, self._servo_stbd_rad, self._external_moment(t_s, power), power)
            pilot = self._pilot_rudder_deg
            horizontal.rudder_deg = self._rudder_script.at(t_s) if pilot is None else pilot
            surge = 0.0 if t_s < scenario.release_at_s or self.pose_deg is not None else plant.speed_m_s
            horizontal.step(dt, speed_m_s=surge, roll_rad=plant.roll_rad)
            self.t_us = now = int(nxt)
            if now * 1e-6 < scenario.release_at_s:
                plant.hold(scenario.initial_roll_deg * DEG)
        while inbox and inbox[0][0] <= now:
            _, frame, peer = inbox.popleft()
            self._on_host_frame(frame, peer)
        core = self.core
        if core.poll(now - self._boot_us, session_timeout_us=self._session_idle_us):
            self.session_peer = None
        if now >= self._next_servo_us:
            self._servo_port_rad = core.port_cdeg * 0.01 * DEG
            self._servo_stbd_rad = core.starboard_cdeg * 0.01 * DEG
            sigma = self.scenario.disturbance_rms_n_m
            a = self._disturb_a
            self._random_moment = a * self._random_moment + sigma * math.sqrt(1 - a * a) * self._normal()
            self._next_servo_us += SERVO_PERIOD_US
        if now >= self._next_sample_us:
            self._sample()
        if now >= self._flush_at_us:
            self._flush()
        self._reports(now)
        return now

    def _reports(self, now: int) -> None:
        """STATUS, HEALTH and HELLO when each is due."""
        if now >= self._next_status_us:
            if self._streaming():
                self._emit(self._status_frame())
            self._next_status_us += STATUS_PERIOD_US
        if now >= self._next_health_us:
            self._health = self._health and self._streaming()  # the host that asked is gone
            if self._health:
                self._emit(self._health_frame())
            self._next_health_us += HEALTH_PERIOD_US
        if now >= self._next_hello_us:
            self._emit(self.hello_frame(opened=self.core.session))
            self._next_hello_us += HELLO_PERIOD_US

    def _status_frame(self) -> bytes:
        return p.encode_status(self.core.status(self.t_us - self._boot_us, self.micros()), key=self.key,
                               nonce=self.core.session_nonce, epoch=self.epoch())

    def _health_frame(self) -> bytes:
        """What the firmware lost; a simulated board has no radio queue, no stream to garble and no loop to hold
        up: only telemetry too long for the host."""
        return p.encode_health(p.Health(t_us=self.micros(), tx_unsent=self.unsent_frames & 0xFFFF), key=self.key,
                               nonce=self.core.session_nonce, epoch=self.epoch())

    def set_pose(self, roll_deg: float, pitch_deg: float) -> None:
        """Hold the board at a fixed attitude (the simulated user doing a calibration)."""
        self.pose_deg = (roll_deg, pitch_deg)

    def release_pose(self) -> None:
        self.pose_deg = None

    def _attitude(self) -> tuple[float, float, Vec3, Vec3, float]:
        """(roll, pitch, body rates, their derivatives, the turn's centripetal acceleration) for the IMU."""
        plant, pose = self.plant, self.pose_deg
        # divers hold the hull at the scenario's initial roll until its release; the pilot's power as in advance_to
        t_s = self.t_us * 1e-6
        held = t_s < self.scenario.release_at_s
        centripetal = self.horizontal.centripetal_m_s2(0.0 if held or pose is not None else plant.speed_m_s)
        if pose is None and held:
            return plant.roll_rad, 0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), centripetal
        if pose is None:
            # turning at r in the horizontal plane, rolled by phi: the body feels r about its tilted z axis
            roll, r, rdot = plant.roll_rad, self.horizontal.turn_rate_rad_s, self.horizontal.turn_accel_rad_s2
            s, c = math.sin(roll), math.cos(roll)
            w = (plant.rate_rad_s, r * s, r * c)
            pilot = self._pilot_power_w
            power = self._power_script.at(t_s) if pilot is None else pilot
            return roll, 0.0, w, (plant.current_accel(self._external_moment(t_s, power)), rdot * s,
                                  rdot * c), centripetal
        roll, pitch = pose[0] * DEG, pose[1] * DEG
        since_bump = self.t_us - self._bump_at_us
        if self._bump_at_us >= 0 and 0 <= since_bump < 1_000_000:  # a hand knocks the table
            wn = 2 * math.pi * 2.0
            a = 4.0 * DEG
            ph = wn * since_bump * 1e-6
            return (roll + a * math.sin(ph), pitch, (a * wn * math.cos(ph), 0.0, 0.0),
                    (-a * wn * wn * math.sin(ph), 0.0, 0.0), centripetal)
        return roll, pitch, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), centripetal

    def _sample(self) -> None:
        roll, pitch, w, wdot, centripetal = self._attitude()
        seq = self._periods & 0xFF
        since = self._clock_start_us + self.t_us - self._boot_us  # micros() and epoch() from one sum
        t = since & 0xFFFFFFFF
        self.truth[seq] = (t, roll / DEG)
        self._periods = periods = self._periods + 1
        self._next_sample_us = self._boot_us + round(periods * 1e6 / self._odr_hz)
        batch = self._batch
        first = not batch
        # USB's default, one sample a frame without a key: the whole frame from the kernel, sent at once
        alone = first and self._batch_size == 1 and self.key is None
        piece = self.sensor.piece(roll, pitch, w, wdot, centripetal, seq=seq, t_us=t,
                                  prev_t_us=-1 if first else self._batch_t_us, seal=alone)
        if not self._streaming():  # read all the same: the noise generator moves on
            self._batch = []
            return
        if alone:
            self._flush_at_us = math.inf
            self._emit(piece)
            return
        batch.append(piece)
        self._batch_t_us = t
        if first:
            self._batch_epoch = since >> 32
            if self._batch_size == 1:  # a key's tag: sent at once, as _flush would
                self._flush_at_us = math.inf
                self._send_batch()
                return
            self._flush_at_us = float(self.t_us + p.BATCH_FLUSH_US)  # a float like its math.inf (mypyc)
        if len(batch) >= self._batch_size:
            self._flush()

    def _flush(self) -> None:
        self._flush_at_us = math.inf
        if self._batch and self._streaming():
            self._send_batch()
        self._batch = []

    def _send_batch(self) -> None:
        """The batch as one IMU frame (signed with the key, if any), sent; the batch emptied."""
        body = b"".join(self._batch)
        key = self.key
        self._emit(p.seal(body if key is None else
                          body + p.auth_tag(key, self.core.session_nonce, body, self._batch_epoch)))
        self._batch = []

    def _on_host_frame(self, raw: bytes, peer: object) -> None:
        result = self.core.on_frame(raw, self.t_us - self._boot_us, peer)  # the core's time does not wrap
        if result.opened:
            self._flush()
            self.session_peer = peer
            self._max_frame = result.max_frame_bytes or self._default_max_frame()
            self._batch_size = p.batch_for(self._max_frame, self._batch_cap, keyed=self.key is not None)
            self._health = bool(raw[1] & p.OpenFlag.HEALTH)  # an opening frame is an OPEN
        if result.closed:
            self._flush()
            self.session_peer = None
        if result.reply == Reply.HELLO:
            holder = self.core.session and peer == self.core.session_origin
            self._emit(self.hello_frame(busy=result.busy, opened=holder), peer)
        elif result.reply == Reply.STATUS:
            self._emit(self._status_frame(), peer)
