"""An LSM6DS3 on a lever arm: what the chip would report, as raw counts.

The sensor sits at `lever_arm_m` from the roll axis, so besides gravity it
feels its own acceleration w' x r + w x (w x r). Errors are applied in the
board frame: accel = scale*f + offset + noise, gyro = w + bias + noise, then
quantised at the datasheet sensitivity and saturated at the int16 range.
"""

from __future__ import annotations

import binascii
import math
import random
import struct

from hpsctl.core.config import MountingConfig, SensorSimConfig
from hpsctl.core.imu import (
    DEG,
    G0_M_S2,
    WHOAMI_CHIPS,
    SensorSettings,
    Vec3,
    mat_mul,
    mat_vec,
    rotation_rpy_deg,
    transpose,
)
from hpsctl.sim import kernel

__all__ = ["ImuSensor", "six_normals"]

# docs/protocol.md's IMU frame: a head (type, seq, t_us, six counts), then each later sample (its time step from
# the one before, six counts); tests/sim/test_kernel.py holds the frames made of them to protocol.encode_imu
_IMU_HEAD = struct.Struct("<BBI6h")
_IMU_NEXT = struct.Struct("<H6h")
_CRC = struct.Struct("<H")
_IMU_TYPE = 0x02


def _cross(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


_TAU = math.tau  # random.TWOPI


def six_normals(rng: random.Random) -> tuple[float, float, float, float, float, float]:
    """What six `rng.gauss(0.0, 1.0)` calls return, bit for bit, and the generator left as they leave it.

    `random.Random.gauss` draws its normals in pairs (Box-Muller, the second kept in `gauss_next`) through a
    Python-level call each; a reading takes six, so three pairs written out here cost half as much. Only from
    a generator with no normal kept back (always, when every draw comes six at a time); otherwise its own
    calls. tests/sim/test_plant.py compares the two."""
    if rng.gauss_next is not None:  # type: ignore[attr-defined]
        g = rng.gauss
        return g(0.0, 1.0), g(0.0, 1.0), g(0.0, 1.0), g(0.0, 1.0), g(0.0, 1.0), g(0.0, 1.0)
    uniform, sqrt, log, cos, sin = rng.random, math.sqrt, math.log, math.cos, math.sin
    x0 = uniform() * _TAU
    r0 = sqrt(-2.0 * log(1.0 - uniform()))
    x1 = uniform() * _TAU
    r1 = sqrt(-2.0 * log(1.0 - uniform()))
    x2 = uniform() * _TAU
    r2 = sqrt(-2.0 * log(1.0 - uniform()))
    # gauss returns mu + z * sigma: with mu 0.0 and sigma 1.0 that is 0.0 + z (which makes a -0.0 a 0.0)
    return (0.0 + cos(x0) * r0, 0.0 + sin(x0) * r0, 0.0 + cos(x1) * r1, 0.0 + sin(x1) * r1,
            0.0 + cos(x2) * r2, 0.0 + sin(x2) * r2)


def _count(x: float) -> int:
    c = round(x)
    return -32768 if c < -32768 else 32767 if c > 32767 else c


class ImuSensor:
    def __init__(self, cfg: SensorSimConfig, mounting: MountingConfig, rng: random.Random,
                 error_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        self.settings = SensorSettings(WHOAMI_CHIPS[cfg.whoami],
                                       cfg.accel_fs_g, cfg.gyro_fs_dps, cfg.odr_hz)
        self.cfg = cfg
        self.rng = rng
        self.vehicle_to_board = transpose(rotation_rpy_deg(*mounting.board_to_vehicle_rpy_deg))
        if any(error_rpy_deg):
            # the board really sits a little rotated from where the config says
            actual = mat_mul(rotation_rpy_deg(*error_rpy_deg), rotation_rpy_deg(*mounting.board_to_vehicle_rpy_deg))
            self.vehicle_to_board = transpose(actual)
        self.lever_arm_m = mounting.lever_arm_m
        self._gyro_lsb = self.settings.gyro_rad_s_per_lsb
        self._accel_lsb = self.settings.accel_m_s2_per_lsb
        self._gyro_noise = cfg.gyro_noise_dps * DEG
        self._accel_noise = cfg.accel_noise_mg * 1e-3 * G0_M_S2
        self._bias = tuple(b * DEG for b in cfg.gyro_bias_dps)
        self._offset = tuple(o * 1e-3 * G0_M_S2 for o in cfg.accel_offset_mg)
        # The compiled kernel carries a copy of `rng`'s state from here on and draws the noise itself (the same
        # numbers: hpsctl/sim/kernel.py): the sensor owns the generator it is given.
        self._compiled = None if kernel.compiled is None else kernel.compiled.ImuKernel(
            vehicle_to_board=tuple(x for row in self.vehicle_to_board for x in row), lever_arm_m=self.lever_arm_m,
            scale=cfg.accel_scale, offset=self._offset, bias=self._bias, gyro_noise=self._gyro_noise,
            accel_noise=self._accel_noise, gyro_lsb=self._gyro_lsb, accel_lsb=self._accel_lsb,
            rng_state=rng.getstate())

    def rng_state(self) -> tuple[object, ...]:
        """The noise generator's state, as `random.Random.getstate` gives it (the compiled kernel's copy, if it
        draws the noise)."""
        return self.rng.getstate() if self._compiled is None else self._compiled.getstate()

    def specific_force(self, roll_rad: float, pitch_rad: float, w: Vec3, wdot: Vec3,
                       centripetal_m_s2: float = 0.0) -> Vec3:
        """Vehicle-frame specific force at the sensor (m/s^2); `centripetal_m_s2`: the hull's own acceleration
        in a turn, horizontal, to starboard."""
        r = self.lever_arm_m
        tangential, centripetal = _cross(wdot, r), _cross(w, _cross(w, r))
        a = (tangential[0] + centripetal[0], tangential[1] + centripetal[1], tangential[2] + centripetal[2])
        sphi, cphi = math.sin(roll_rad), math.cos(roll_rad)
        cth = math.cos(pitch_rad)
        g = (-G0_M_S2 * math.sin(pitch_rad), G0_M_S2 * sphi * cth, G0_M_S2 * cphi * cth)
        ay, az = centripetal_m_s2 * cphi, -centripetal_m_s2 * sphi
        return (a[0] - g[0], a[1] + ay - g[1], a[2] + az - g[2])

    def read(self, roll_rad: float, pitch_rad: float, w: Vec3, wdot: Vec3,
             centripetal_m_s2: float = 0.0) -> tuple[int, int, int, int, int, int]:
        """(gx, gy, gz, ax, ay, az) counts for a vehicle attitude, rate, angular accel (and turn)."""
        if self._compiled is not None:
            counts: tuple[int, int, int, int, int, int] = self._compiled.read(
                roll_rad, pitch_rad, w[0], w[1], w[2], wdot[0], wdot[1], wdot[2], centripetal_m_s2)
            return counts
        m = self.vehicle_to_board
        f = mat_vec(m, self.specific_force(roll_rad, pitch_rad, w, wdot, centripetal_m_s2))
        wb = mat_vec(m, w)
        n0, n1, n2, n3, n4, n5 = six_normals(self.rng)
        scale, off, bias = self.cfg.accel_scale, self._offset, self._bias
        gn, an, kg, ka = self._gyro_noise, self._accel_noise, self._gyro_lsb, self._accel_lsb
        return (
            _count((wb[0] + bias[0] + gn * n0) / kg),
            _count((wb[1] + bias[1] + gn * n1) / kg),
            _count((wb[2] + bias[2] + gn * n2) / kg),
            _count((scale[0] * f[0] + off[0] + an * n3) / ka),
            _count((scale[1] * f[1] + off[1] + an * n4) / ka),
            _count((scale[2] * f[2] + off[2] + an * n5) / ka),
        )

    def piece(self, roll_rad: float, pitch_rad: float, w: Vec3, wdot: Vec3, centripetal_m_s2: float, *, seq: int,
              t_us: int, prev_t_us: int, seal: bool) -> bytes:
        """`read`'s reading as its part of an IMU frame: the frame's head (`prev_t_us` < 0) or a later sample, its
        time step from `prev_t_us`; with `seal`, a head made a whole one-sample frame (its CRC appended). The
        compiled kernel reads and packs in one call (docs/benchmarks.md, "The board's frames and steps in the
        kernel")."""
        if self._compiled is not None:
            piece: bytes = self._compiled.piece(roll_rad, pitch_rad, w[0], w[1], w[2], wdot[0], wdot[1], wdot[2],
                                                centripetal_m_s2, seq, t_us, prev_t_us, seal)
            return piece
        counts = self.read(roll_rad, pitch_rad, w, wdot, centripetal_m_s2)
        if prev_t_us >= 0:
            dt = (t_us - prev_t_us) & 0xFFFFFFFF
            if dt > 0xFFFF:
                raise ValueError("batched samples must be < 65.536 ms apart")
            return _IMU_NEXT.pack(dt, *counts)
        head = _IMU_HEAD.pack(_IMU_TYPE, seq & 0xFF, t_us & 0xFFFFFFFF, *counts)
        return head + _CRC.pack(binascii.crc_hqx(head, 0xFFFF)) if seal else head
