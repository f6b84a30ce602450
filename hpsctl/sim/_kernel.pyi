# The types of hpsctl/sim/_kernel.c, the C extension hpsctl/sim/kernel.py loads.
from typing import Any

from hpsctl.core.track import Pose

API: int

class RollKernel:
    def __init__(self, *, r0: float, w0: float, r1: float, w1: float, r2: float, w2: float, rudders: float,
                 slope: float, stall: float, peak: float, floor: float, drop: float, cd0: float, cd90: float,
                 kc_scale: float, kc_max: float, kc0: float, kc1: float, kc2: float, wn2: float,
                 steady_share: float, share1: float, rate1: float, share2: float, rate2: float, damping: float,
                 damping_quad: float, restoring: float, inertia: float, efficiency: float, static_factor: float,
                 drag_factor: float, surge_mass: float) -> None: ...
    def accel(self, roll: float, rate: float, m_ext: float, port: float, stbd: float, speed: float, y1: float,
              y2: float, /) -> tuple[float, float, float]: ...
    def advance(self, dt: float, max_substep: float, servo_rate: float, port_target: float, stbd_target: float,
                m_ext: float, power: float, speed: float, port: float, stbd: float, roll: float, rate: float,
                y1: float, y2: float, /) -> tuple[float, float, float, float, float, float, float]: ...

class ImuKernel:
    def __init__(self, *, vehicle_to_board: tuple[float, ...], lever_arm_m: tuple[float, float, float],
                 scale: tuple[float, float, float], offset: tuple[float, ...], bias: tuple[float, ...],
                 gyro_noise: float, accel_noise: float, gyro_lsb: float, accel_lsb: float,
                 rng_state: tuple[Any, ...]) -> None: ...
    def read(self, roll: float, pitch: float, w0: float, w1: float, w2: float, wdot0: float, wdot1: float,
             wdot2: float, centripetal: float, /) -> tuple[int, int, int, int, int, int]: ...
    def piece(self, roll: float, pitch: float, w0: float, w1: float, w2: float, wdot0: float, wdot1: float,
              wdot2: float, centripetal: float, seq: int, t_us: int, prev_t_us: int, seal: bool, /) -> bytes: ...
    def getstate(self) -> tuple[Any, ...]: ...

def plain_command(raw: bytes, /) -> tuple[int, int, int, int] | None: ...

class BoardKernel:
    def __init__(self, *, plant: Any, surge: Any, horizontal: Any, inbox: Any, truth: dict[int, tuple[int, float]],
                 power_script: Any, rudder_script: Any, roll: RollKernel, imu: ImuKernel, rng_state: tuple[Any, ...],
                 odr_hz: float, disturb_a: float, sigma: float, torque_per_w: float, ripple: float, pedal: float,
                 heel_free: bool, list_moment: float, list_step: float, list_step_at: float, release_s: float,
                 max_substep: float, servo_rate: float, mass: float, gm: float, yaw_inertia: float, arm: float,
                 rudders: float, stall: float, half_rho_s_a: float, servo_period_us: int, pose: type[Pose],
                 lever_arm_m: tuple[float, float, float]) -> None: ...
    def run(self, board: Any, target_us: int, /) -> bool | None: ...
    def gauss(self) -> float: ...
    def getstate(self) -> tuple[Any, ...]: ...
    def pose(self) -> Pose: ...
