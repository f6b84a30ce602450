"""IMU calibration: the fits (pure), and the calibration file.

- Gyro bias: the mean rate while the board is still; "still" means the gyro
  and the accel magnitude barely vary (QGroundControl restarts the step if
  the vehicle moves, and so do we).
- Accelerometer: six poses (level, left side, right side, nose down, nose
  up, upside down); an axis-aligned ellipsoid fit (offset and scale per axis,
  as ArduPilot's AccelCalibrator does by default) so that every pose reads
  1 g. The poses must really differ, and each must be the one asked for.
- Level: with the board in the vehicle and the vehicle level, the roll and
  pitch it reads, rotated out afterwards.

The file is TOML in human units (deg/s, mg); `load_calibration` gives the
SI `Calibration` the station applies.
"""

from __future__ import annotations

import datetime as dt
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import tomli_w

from hpsctl import __version__
from hpsctl.core.config import from_table, num, vec
from hpsctl.core.errors import HpsctlError
from hpsctl.core.imu import DEG, G0_M_S2, Calibration, Mat3, mat_vec, transpose
from hpsctl.core.limits import clamp

__all__ = [
    "AccelFit",
    "AccelRecord",
    "BoardRecord",
    "CalibrationFile",
    "GyroRecord",
    "LevelRecord",
    "Stillness",
    "angle_deg",
    "check_distinct",
    "check_pose",
    "expected_board_direction",
    "fit_ellipsoid",
    "gyro_bias",
    "level_angles",
    "load_calibration",
    "save_calibration",
    "stillness",
]

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

DEFAULT_PATH = Path("calibration.toml")
STILL_GYRO_STD_DPS = 0.3
STILL_ACCEL_STD_G = 0.01
POSE_TOLERANCE_DEG = 35.0
POSES_MIN_SEPARATION_DEG = 60.0

Array = npt.NDArray[np.float64]

# Vehicle-frame specific force in each pose (z down): what the accelerometer feels.
POSES: dict[str, tuple[str, tuple[float, float, float]]] = {
    "level": ("level, right side up", (0.0, 0.0, -1.0)),
    "left": ("on its left (port) side", (0.0, 1.0, 0.0)),
    "right": ("on its right (starboard) side", (0.0, -1.0, 0.0)),
    "nose-down": ("nose down", (-1.0, 0.0, 0.0)),
    "nose-up": ("nose up", (1.0, 0.0, 0.0)),
    "upside-down": ("upside down", (0.0, 0.0, 1.0)),
}
# The same poses as vehicle attitudes (roll, pitch in degrees), for the simulator.
POSE_ATTITUDE_DEG = {"level": (0.0, 0.0), "left": (-90.0, 0.0), "right": (90.0, 0.0),
                     "nose-down": (0.0, -90.0), "nose-up": (0.0, 90.0), "upside-down": (180.0, 0.0)}


@dataclass(frozen=True)
class Stillness:
    still: bool
    gyro_std_dps: float
    accel_std_g: float

    def reason(self) -> str:
        return (f"the board moved (gyro varies {self.gyro_std_dps:.2f} deg/s, limit {STILL_GYRO_STD_DPS:g}; "
                f"accel varies {1000 * self.accel_std_g:.1f} mg, limit {1000 * STILL_ACCEL_STD_G:g})")


def stillness(gyro_rad_s: Array, accel_m_s2: Array) -> Stillness:
    g_std = float(np.max(np.std(gyro_rad_s, axis=0))) / DEG
    a_std = float(np.std(np.linalg.norm(accel_m_s2, axis=1))) / G0_M_S2
    return Stillness(g_std <= STILL_GYRO_STD_DPS and a_std <= STILL_ACCEL_STD_G, g_std, a_std)


def gyro_bias(gyro_rad_s: Array) -> tuple[float, float, float]:
    m = np.mean(gyro_rad_s, axis=0)
    return (float(m[0]), float(m[1]), float(m[2]))


@dataclass(frozen=True)
class AccelFit:
    offset_m_s2: tuple[float, float, float]
    scale: tuple[float, float, float]
    residual_mg: float


def fit_ellipsoid(means: Array, samples: Array | None = None, iterations: int = 50) -> AccelFit:
    """Offset o and scale s per axis with |(m_i - o) / s| = 1 g for every pose mean (Gauss-Newton).

    Six poses determine the six parameters exactly, so the residual is taken
    over every raw sample (`samples`, all poses): noise plus what the
    axis-aligned model cannot explain.
    """
    m = np.asarray(means, dtype=float)
    o = (m.max(axis=0) + m.min(axis=0)) / 2.0
    s = np.maximum((m.max(axis=0) - m.min(axis=0)) / (2.0 * G0_M_S2), 0.5)
    x = np.concatenate([o, s])
    for _ in range(iterations):
        o, s = x[:3], x[3:]
        u = (m - o) / s
        norm = np.linalg.norm(u, axis=1)
        r = norm - G0_M_S2
        # d|u|/do_j = -u_j / (s_j |u|); d|u|/ds_j = -u_j^2 / (s_j |u|)
        jo = -u / (s * norm[:, None])
        js = -(u * u) / (s * norm[:, None])
        jac = np.hstack([jo, js])
        step, *_ = np.linalg.lstsq(jac, -r, rcond=None)
        x = x + step
        if np.max(np.abs(step)) < 1e-12:
            break
    o, s = x[:3], x[3:]
    pts = m if samples is None else np.asarray(samples, dtype=float)
    r = np.linalg.norm((pts - o) / s, axis=1) - G0_M_S2
    residual = float(np.sqrt(np.mean(r * r))) / G0_M_S2 * 1000.0
    return AccelFit((float(o[0]), float(o[1]), float(o[2])), (float(s[0]), float(s[1]), float(s[2])), residual)


def expected_board_direction(pose: str, mounting: Mat3) -> tuple[float, float, float]:
    """Where gravity's reaction points in board axes for `pose`, given the board->vehicle rotation."""
    return mat_vec(transpose(mounting), POSES[pose][1])


def angle_deg(a: Any, b: Any) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    c = float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)))
    return math.degrees(math.acos(clamp(c, -1.0, 1.0)))


def check_pose(pose: str, mean_m_s2: Array, mounting: Mat3) -> str | None:
    """None if the board is in `pose`; else what is wrong."""
    off = angle_deg(mean_m_s2, expected_board_direction(pose, mounting))
    if off > POSE_TOLERANCE_DEG:
        return f"this does not look like '{POSES[pose][0]}': gravity is {off:.0f} deg from where it should be"
    return None


def check_distinct(means: dict[str, Array]) -> str | None:
    names = list(means)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            sep = angle_deg(means[a], means[b])
            if sep < POSES_MIN_SEPARATION_DEG:
                return f"poses '{a}' and '{b}' are only {sep:.0f} deg apart: they must really differ"
    return None


def level_angles(accel_vehicle_m_s2: Array) -> tuple[float, float]:
    """(roll_deg, pitch_deg) that a vehicle-frame specific force reads (as the estimator reads it)."""
    fx, fy, fz = (float(v) for v in accel_vehicle_m_s2)
    return math.degrees(math.atan2(-fy, -fz)), math.degrees(math.atan2(fx, math.hypot(fy, fz)))


# -- the file ------------------------------------------------------------------------------

# The file's tables, read through the config's validation: a wrong type, a value out of range or an
# unknown key is one line naming the file, the key and what is allowed.
@dataclass(frozen=True)
class BoardRecord:
    uid: int = num(0, 0, 2**32 - 1, "", "HELLO's board_uid; 0: not recorded (any board)")
    chip: str = "?"
    firmware: str = "?"
    accel_fs_g: int = num(0, 0, 16, "g")
    gyro_fs_dps: int = num(0, 0, 2000, "deg/s")


@dataclass(frozen=True)
class GyroRecord:
    bias_dps: tuple[float, float, float] = vec((0.0, 0.0, 0.0), "deg/s", lo=-100.0, hi=100.0)
    noise_dps: float = num(0.0, 0.0, None, "deg/s")
    still_s: float = num(0.0, 0.0, None, "s")
    source: str = "wizard"


@dataclass(frozen=True)
class AccelRecord:
    offset_mg: tuple[float, float, float] = vec((0.0, 0.0, 0.0), "mg", lo=-1000.0, hi=1000.0)
    scale: tuple[float, float, float] = vec((1.0, 1.0, 1.0), "", lo=0.5, hi=1.5)
    residual_mg: float = num(0.0, 0.0, None, "mg")
    poses: int = num(0, 0, 6)


@dataclass(frozen=True)
class LevelRecord:
    roll_deg: float = num(0.0, -180.0, 180.0, "deg")
    pitch_deg: float = num(0.0, -90.0, 90.0, "deg")


@dataclass(frozen=True)
class CalibrationFile:
    board: BoardRecord = field(default_factory=BoardRecord)
    gyro: GyroRecord = field(default_factory=GyroRecord)
    accel: AccelRecord = field(default_factory=AccelRecord)
    level: LevelRecord = field(default_factory=LevelRecord)


REQUIRED = (("gyro", "bias_dps"), ("accel", "offset_mg"), ("accel", "scale"))  # what every calibration measures
REWRITE = "write it again with hpsctl calibrate"


def _rounded(v: tuple[float, ...], digits: int) -> list[float]:
    return [round(x, digits) for x in v]


def save_calibration(path: Path, cal: Calibration, board: dict[str, Any], fit: dict[str, Any]) -> None:
    """Write the TOML; values in deg/s and mg, board frame; `board` and `fit` describe where it came from."""
    b, o = cal.gyro_bias_rad_s, cal.accel_offset_m_s2
    bias_dps = (b[0] / DEG, b[1] / DEG, b[2] / DEG)
    offset_mg = (o[0] / G0_M_S2 * 1e3, o[1] / G0_M_S2 * 1e3, o[2] / G0_M_S2 * 1e3)
    now = dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")
    document = {
        "board": {"uid": int(board.get("uid", 0)), "chip": str(board.get("chip", "?")),
                  "firmware": str(board.get("firmware", "?")), "accel_fs_g": int(board.get("accel_fs_g", 0)),
                  "gyro_fs_dps": int(board.get("gyro_fs_dps", 0))},
        "gyro": {"bias_dps": _rounded(bias_dps, 6), "noise_dps": round(float(fit.get("gyro_noise_dps", 0.0)), 4),
                 "still_s": float(fit.get("still_s", 0.0)), "source": str(fit.get("gyro_source", "wizard"))},
        "accel": {"offset_mg": _rounded(offset_mg, 3), "scale": _rounded(cal.accel_scale, 6),
                  "residual_mg": round(float(fit.get("residual_mg", 0.0)), 3), "poses": int(fit.get("poses", 0))},
        "level": {"roll_deg": round(cal.level_roll_deg, 4), "pitch_deg": round(cal.level_pitch_deg, 4)},
    }
    header = (f"# IMU calibration, written by hpsctl {__version__} calibrate on {now}.\n"
              "# Board frame (x USB->antenna, y toward the digital pins, z out of the component side).\n"
              "# Applied as: rate = measured - bias; accel = (measured - offset) / scale; then mounting, then level.\n"
              "\n")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(header + tomli_w.dumps(document), encoding="utf-8")
    except OSError as e:
        raise HpsctlError(f"cannot write the calibration {path}: {e.strerror or e}") from None


def load_calibration(path: Path) -> Calibration:
    where = str(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise HpsctlError(f"calibration {path} not found: run hpsctl calibrate, or leave out --calibration") from None
    except (OSError, UnicodeDecodeError) as e:
        raise HpsctlError(f"cannot read the calibration {path}: {e}") from None
    except tomllib.TOMLDecodeError as e:
        raise HpsctlError(f"calibration {path} is not valid TOML ({e}): {REWRITE}") from None
    try:
        f = from_table(CalibrationFile, data, where)
    except HpsctlError as e:
        raise HpsctlError(f"{e}: {REWRITE}") from None
    for section, key in REQUIRED:
        if key not in data.get(section, {}):
            raise HpsctlError(f"{where}: {section}.{key} is missing: {REWRITE}")
    bias, offset = f.gyro.bias_dps, f.accel.offset_mg
    return Calibration(
        gyro_bias_rad_s=(bias[0] * DEG, bias[1] * DEG, bias[2] * DEG),
        accel_offset_m_s2=(offset[0] * 1e-3 * G0_M_S2, offset[1] * 1e-3 * G0_M_S2, offset[2] * 1e-3 * G0_M_S2),
        accel_scale=f.accel.scale,
        level_roll_deg=f.level.roll_deg,
        level_pitch_deg=f.level.pitch_deg,
        source=where,
        board_uid=f.board.uid or None,
    )
