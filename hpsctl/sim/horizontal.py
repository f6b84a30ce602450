"""The horizontal plane: where the simulated vehicle goes, as the roll plant rolls it.

Surge is the roll plant's speed state (core/surge.py: the pilot's power against
the hull's drag), the speed the fins' lift and damping read too. Yaw
follows the rudder through a first-order Nomoto model,

    T r' + r = K delta cos(phi),        T = I_z / N_r,   K = N_delta / N_r,

with r the turn rate in the horizontal plane. The pilot's two rudders (the
cross form's vertical pair, `fins.rudder_count`) sit `fins.rudder_arm_m`
behind the centre of gravity: each makes a side force 1/2 rho v^2 S a delta
there (N_delta), and a hull turning at r meets them at an inflow angle
r l / v, which damps the turn (N_r = n 1/2 rho v S a l^2). So K = v / l: the
rudders alone turn the hull until they meet the water edge-on. A rolled hull
tilts its rudders out of the horizontal plane by phi, hence the cos(phi).
The deflection counts up to the fin's stall angle, no further. First order:
the hull points along its path (no drift angle in a turn).

Roll couples back the other way too. A turn's centripetal force acts on the
centre of gravity, `vehicle.metacentric_height_m` below the centre of
buoyancy the hull rolls about: the moment m v r GM banks the hull into the
turn (the thesis's "induced roll while turning", its motivation). And the
hull sways as it rolls: a symmetric cross of fins makes no side force from a
heel (Y_phi = 0 for this hull), so the only sway is kinematic, the board (the
IMU, and a GPS antenna with it) swinging about the roll axis at its lever
arm. The true position logged is the board's.

A few multiplies a step: the roll plant's RK4 is the cost, not this.
"""

from __future__ import annotations

import math

from hpsctl.core.config import Config
from hpsctl.core.fin_lift import lift_slope_per_rad
from hpsctl.core.imu import DEG
from hpsctl.core.track import board_offset_m

__all__ = ["HorizontalPlant"]


class HorizontalPlant:
    def __init__(self, config: Config) -> None:
        vehicle, fins = config.vehicle, config.fins
        self.mass_kg = vehicle.mass_kg
        self.gm_m = vehicle.metacentric_height_m
        self.yaw_inertia = vehicle.yaw_inertia_kg_m2
        self.arm_m = fins.rudder_arm_m
        self.rudders = fins.rudder_count
        self.stall_rad = fins.stall_deg * DEG
        self._half_rho_s_a = (0.5 * vehicle.water_density_kg_m3 * fins.chord_m * fins.span_m
                              * lift_slope_per_rad(fins))
        self.lever_arm_m = config.mounting.lever_arm_m
        self.x_m = 0.0  # along the pool from the start, m
        self.y_m = 0.0  # to starboard of the start line, m
        self.heading_rad = 0.0  # 0: the start's direction; positive: turned to starboard (z down)
        self.turn_rate_rad_s = 0.0
        self.turn_accel_rad_s2 = 0.0
        self.rudder_deg = 0.0  # the one input: the scenario's script, or the pilot's yaw

    def nomoto(self, speed_m_s: float) -> tuple[float, float]:
        """(K in 1/s per rad of rudder, T in s) at a speed."""
        if not self.rudders:
            return 0.0, math.inf
        n_r = self.rudders * self._half_rho_s_a * speed_m_s * self.arm_m ** 2
        return speed_m_s / self.arm_m, self.yaw_inertia / n_r

    def step(self, dt: float, *, speed_m_s: float, roll_rad: float) -> None:
        """Advance by dt at a surge speed (0: held at the wall) with the hull rolled by roll_rad."""
        if speed_m_s <= 0.0 or not self.rudders:
            self.turn_rate_rad_s = self.turn_accel_rad_s2 = 0.0
            return
        r0 = self.turn_rate_rad_s
        if r0 == 0.0 and self.rudder_deg == 0.0:  # straight on: the common case costs two trig calls
            self.x_m += speed_m_s * math.cos(self.heading_rad) * dt
            self.y_m += speed_m_s * math.sin(self.heading_rad) * dt
            self.turn_accel_rad_s2 = 0.0
            return
        k, t = self.nomoto(speed_m_s)
        delta = max(-self.stall_rad, min(self.stall_rad, self.rudder_deg * DEG))
        # exact for a rudder held over the step (dt is a board event apart, T over a second)
        a = math.exp(-dt / t)
        target = k * delta * math.cos(roll_rad)
        r1 = target + (r0 - target) * a
        self.turn_accel_rad_s2 = (target - r1) / t
        if abs(r1) < 1e-12 and delta == 0.0:
            r1 = 0.0  # settled: back on the cheap path
        heading = self.heading_rad + 0.5 * (r0 + r1) * dt
        mid = 0.5 * (self.heading_rad + heading)
        self.x_m += speed_m_s * math.cos(mid) * dt
        self.y_m += speed_m_s * math.sin(mid) * dt
        self.heading_rad, self.turn_rate_rad_s = heading, r1

    def roll_moment_n_m(self, speed_m_s: float) -> float:
        """The turn's centripetal force at the centre of gravity, GM below the roll axis: it banks into the turn."""
        return self.mass_kg * speed_m_s * self.turn_rate_rad_s * self.gm_m

    def centripetal_m_s2(self, speed_m_s: float) -> float:
        """The hull's acceleration towards the turn's centre (positive: to starboard), horizontal."""
        return speed_m_s * self.turn_rate_rad_s

    def board_position_m(self, roll_rad: float) -> tuple[float, float]:
        """Where the board is: the hull's track plus its lever arm, which swings sideways as the hull rolls."""
        return board_offset_m(self.x_m, self.y_m, self.heading_rad, roll_rad, self.lever_arm_m)
