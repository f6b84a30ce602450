"""LSM6DS3 / LSM6DSOX counts <-> SI units, calibration and board mounting.

Sensitivities are the datasheet's (ST DocID026899, table 3), per full-scale
setting. Note that the accel FS code order is not monotonic, and that the
gyro's +-245 dps range is 8.75 mdps/LSB, not 245/32768 or 250/32768.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from hpsctl.core.errors import HpsctlError

__all__ = [
    "ACCEL_MG_PER_LSB",
    "DEG",
    "G0_M_S2",
    "GYRO_MDPS_PER_LSB",
    "WHOAMI_CHIPS",
    "Calibration",
    "Mat3",
    "Scaler",
    "SensorSettings",
    "Vec3",
    "accel_fs_code",
    "calibration_from_record",
    "gyro_fs_code",
    "mat_mul",
    "mat_vec",
    "odr_code",
    "rotation_rpy_deg",
    "transpose",
]

G0_M_S2 = 9.80665
DEG = math.pi / 180.0

WHOAMI_CHIPS = {0x69: "LSM6DS3", 0x6A: "LSM6DS3TR-C", 0x6C: "LSM6DSOX"}  # 0x6A: register-compatible

# CTRL1_XL FS_XL[1:0] -> full scale in g (00=2, 01=16, 10=4, 11=8).
ACCEL_FS_G = {0: 2, 1: 16, 2: 4, 3: 8}
ACCEL_MG_PER_LSB = {2: 0.061, 4: 0.122, 8: 0.244, 16: 0.488}

# CTRL2_G FS_G[1:0] -> dps; code 4 stands for the FS_125 bit.
GYRO_FS_DPS = {0: 245, 1: 500, 2: 1000, 3: 2000, 4: 125}
GYRO_MDPS_PER_LSB = {125: 4.375, 245: 8.75, 500: 17.5, 1000: 35.0, 2000: 70.0}

# ODR_XL / ODR_G register nibble -> Hz.
ODR_HZ = {1: 12.5, 2: 26.0, 3: 52.0, 4: 104.0, 5: 208.0, 6: 416.0, 7: 833.0,
          8: 1660.0, 9: 3330.0, 10: 6660.0}


def accel_fs_code(fs_g: int) -> int:
    """The LSM6DS3 register code of an accelerometer full scale in g (00=2, 01=16, 10=4, 11=8)."""
    return {v: k for k, v in ACCEL_FS_G.items()}[fs_g]


def gyro_fs_code(fs_dps: int) -> int:
    """The LSM6DS3 register code of a gyro full scale in deg/s."""
    return {v: k for k, v in GYRO_FS_DPS.items()}[fs_dps]


def odr_code(odr_hz: float) -> int:
    """The LSM6DS3 register code of an output data rate in Hz."""
    return {v: k for k, v in ODR_HZ.items()}[odr_hz]


@dataclass(frozen=True)
class SensorSettings:
    """What the board reports in HELLO, resolved to physical units."""

    chip: str
    accel_fs_g: int
    gyro_fs_dps: int
    odr_hz: float

    @property
    def accel_m_s2_per_lsb(self) -> float:
        """One accelerometer count in m/s^2 at this full scale (the datasheet's mg/LSB)."""
        return ACCEL_MG_PER_LSB[self.accel_fs_g] * 1e-3 * G0_M_S2

    @property
    def gyro_rad_s_per_lsb(self) -> float:
        """One gyro count in rad/s at this full scale (8.75 mdps/LSB at 245 deg/s)."""
        return GYRO_MDPS_PER_LSB[self.gyro_fs_dps] * 1e-3 * DEG

    @classmethod
    def from_codes(cls, whoami: int, accel_code: int, gyro_code: int, odr: int) -> SensorSettings:
        """The settings a HELLO reports; HpsctlError (one line) for an IMU or a code hpsctl does not know."""
        if whoami not in WHOAMI_CHIPS:
            found = "no IMU answered" if whoami == 0 else f"IMU WHO_AM_I {whoami:#04x}"
            raise HpsctlError(f"board reports {found}; hpsctl knows 0x69 (LSM6DS3), 0x6A (LSM6DS3TR-C) and "
                              "0x6C (LSM6DSOX): check the board or firmware")
        if accel_code not in ACCEL_FS_G or gyro_code not in GYRO_FS_DPS or odr not in ODR_HZ:
            raise HpsctlError(f"board reports unknown IMU settings (accel FS code {accel_code}, "
                              f"gyro FS code {gyro_code}, ODR code {odr}): update hpsctl or the firmware")
        return cls(WHOAMI_CHIPS[whoami], ACCEL_FS_G[accel_code], GYRO_FS_DPS[gyro_code], ODR_HZ[odr])


Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]


def rotation_rpy_deg(roll: float, pitch: float, yaw: float) -> Mat3:
    """R = Rz(yaw) Ry(pitch) Rx(roll): maps a board-frame vector into the vehicle frame."""
    cr, sr = math.cos(roll * DEG), math.sin(roll * DEG)
    cp, sp = math.cos(pitch * DEG), math.sin(pitch * DEG)
    cy, sy = math.cos(yaw * DEG), math.sin(yaw * DEG)

    def clean(x: float) -> float:  # keep 180-degree mountings exact
        return 0.0 if abs(x) < 1e-15 else x

    rows = (
        (cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
        (sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
        (-sp, cp * sr, cp * cr),
    )
    return tuple(tuple(clean(x) for x in row) for row in rows)  # type: ignore[return-value]


def mat_vec(m: Mat3, v: Vec3) -> Vec3:
    """The 3x3 matrix `m` times the vector `v`."""
    return (m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
            m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
            m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2])


def mat_mul(a: Mat3, b: Mat3) -> Mat3:
    """The 3x3 product `a` `b`."""
    return tuple(tuple(sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3))
                 for i in range(3))  # type: ignore[return-value]


def transpose(m: Mat3) -> Mat3:
    """The transpose of `m` (its inverse, for a rotation)."""
    return tuple(tuple(m[j][i] for j in range(3)) for i in range(3))  # type: ignore[return-value]


@dataclass(frozen=True)
class Calibration:
    """Board-frame corrections: true = (measured - offset) / scale; gyro minus bias.

    `level_roll_deg`/`level_pitch_deg` are the vehicle's reading when it sits
    level; they are rotated out after the mounting rotation.
    """

    gyro_bias_rad_s: Vec3 = (0.0, 0.0, 0.0)
    accel_offset_m_s2: Vec3 = (0.0, 0.0, 0.0)
    accel_scale: Vec3 = (1.0, 1.0, 1.0)
    level_roll_deg: float = 0.0
    level_pitch_deg: float = 0.0
    source: str | None = field(default=None, compare=False)
    board_uid: int | None = None  # the board it was made on (HELLO's board_uid)


class Scaler:
    """Raw counts -> vehicle-frame rate (rad/s) and specific force (m/s^2).

    Scale, calibration and both rotations are folded into one affine map per
    sensor so that the per-sample cost is a 3x3 product.
    """

    def __init__(self, settings: SensorSettings, mounting: Mat3,
                 calibration: Calibration | None = None) -> None:
        cal = calibration or Calibration()
        self.settings = settings
        # A board that reads (roll, pitch) while the vehicle is level sits rotated by
        # R(roll, pitch)^T; R(roll, pitch) turns its readings back to level.
        level = rotation_rpy_deg(cal.level_roll_deg, cal.level_pitch_deg, 0.0)
        r = mat_mul(level, mounting)
        kg, ka = settings.gyro_rad_s_per_lsb, settings.accel_m_s2_per_lsb
        sa = cal.accel_scale
        mg = tuple(tuple(r[i][j] * kg for j in range(3)) for i in range(3))
        ma = tuple(tuple(r[i][j] * ka / sa[j] for j in range(3)) for i in range(3))
        bg = mat_vec(r, cal.gyro_bias_rad_s)
        ba = mat_vec(r, tuple(cal.accel_offset_m_s2[j] / sa[j] for j in range(3)))  # type: ignore[arg-type]
        # Each map as 12 flat numbers, matrix row by row and then the offset: one unpacking per sample
        # instead of 24 nested index operations (a third of the scaling's cost).
        self._gyro_map = (*mg[0], *mg[1], *mg[2], *bg)
        self._accel_map = (*ma[0], *ma[1], *ma[2], *ba)

    @property
    def maps(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(gyro, accel): each map's 12 numbers, for the estimator's kernel, which scales a sample as `gyro` and
        `accel` do (core.estimator's RollEstimator.update_sample)."""
        return self._gyro_map, self._accel_map

    def gyro(self, gx: int, gy: int, gz: int) -> Vec3:
        """Raw gyro counts -> vehicle-frame rate, rad/s, calibrated."""
        m00, m01, m02, m10, m11, m12, m20, m21, m22, b0, b1, b2 = self._gyro_map
        return (m00 * gx + m01 * gy + m02 * gz - b0,
                m10 * gx + m11 * gy + m12 * gz - b1,
                m20 * gx + m21 * gy + m22 * gz - b2)

    def accel(self, ax: int, ay: int, az: int) -> Vec3:
        """Raw accelerometer counts -> vehicle-frame specific force, m/s^2, calibrated."""
        m00, m01, m02, m10, m11, m12, m20, m21, m22, b0, b1, b2 = self._accel_map
        return (m00 * ax + m01 * ay + m02 * az - b0,
                m10 * ax + m11 * ay + m12 * az - b1,
                m20 * ax + m21 * ay + m22 * az - b2)


def _numbers(value: Any, n: int, what: str) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise HpsctlError(f"{what} must be a list of {n} numbers")
    out = []
    for x in value:
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise HpsctlError(f"{what} must be a list of {n} finite numbers, not {value!r}")
        out.append(float(x))
    return tuple(out)


def _number(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise HpsctlError(f"{what} must be a finite number, not {value!r}")
    return float(value)


def calibration_from_record(data: Any, where: str) -> Calibration:
    """A calibration as a log records it (the Calibration's own fields), checked as a file is."""
    if not isinstance(data, dict):
        raise HpsctlError(f"{where} is not a table of calibration values")
    try:
        bias = _numbers(data.get("gyro_bias_rad_s", [0.0, 0.0, 0.0]), 3, f"{where}: gyro_bias_rad_s")
        offset = _numbers(data.get("accel_offset_m_s2", [0.0, 0.0, 0.0]), 3, f"{where}: accel_offset_m_s2")
        scale = _numbers(data.get("accel_scale", [1.0, 1.0, 1.0]), 3, f"{where}: accel_scale")
        roll = _number(data.get("level_roll_deg", 0.0), f"{where}: level_roll_deg")
        pitch = _number(data.get("level_pitch_deg", 0.0), f"{where}: level_pitch_deg")
    except HpsctlError as e:
        raise HpsctlError(f"{e}: pass --calibration, or --no-calibration") from None
    if not all(0.5 < x < 1.5 for x in scale):
        raise HpsctlError(f"{where}: accel_scale {list(scale)} is not near 1: pass --calibration")
    uid = data.get("board_uid")
    if uid is not None and (isinstance(uid, bool) or not isinstance(uid, int) or not 0 <= uid < 2**32):
        raise HpsctlError(f"{where}: board_uid {uid!r} is not a board's id: pass --calibration")
    source = data.get("source")
    return Calibration(bias, offset, scale, roll, pitch,  # type: ignore[arg-type]
                       source=source if isinstance(source, str) else None, board_uid=uid)
