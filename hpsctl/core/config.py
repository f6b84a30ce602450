"""The TOML configuration: dataclasses validated once, at load.

Every field carries its unit, range and meaning in its metadata; the loader
walks the dataclasses, so an unknown key or a value out of range is reported
as one line naming the file, the key, the value and what is allowed.
The defaults are the Underdawg's (`configs/underdawg.toml` states them with
their sources; a test keeps the two equal).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import reprlib
import sys
import typing
from collections.abc import Collection
from dataclasses import dataclass, field
from typing import Any

from hpsctl.core.controller_names import CONTROLLER_NAMES
from hpsctl.core.errors import HpsctlError

__all__ = [
    "PAD_AXES",
    "PAD_BUTTONS",
    "TOO_DEEP",
    "Config",
    "ControlConfig",
    "EstimatorConfig",
    "FinConfig",
    "IdentifiedConfig",
    "InnerLoopConfig",
    "LinkConfig",
    "LoopConfig",
    "MountingConfig",
    "OuterLoopConfig",
    "PilotConfig",
    "Px4UuvPdConfig",
    "SensorSimConfig",
    "SimConfig",
    "ThesisPidConfig",
    "TrackConfig",
    "VehicleConfig",
    "build_config",
    "choice",
    "from_table",
    "key_fingerprint",
    "loggable",
    "num",
    "parse_override",
    "reference_markdown",
    "refuse_unused",
    "renamed_notes",
    "to_dict",
    "toml_parser",
    "upgrade_recorded",
    "vec",
]


def num(default: float, lo: float | None = None, hi: float | None = None, unit: str = "",
        doc: str = "") -> Any:
    """A number setting's field: its default, range, unit and source (the doc the reference tables show)."""
    return field(default=default, metadata={"lo": lo, "hi": hi, "unit": unit, "doc": doc})


def vec(default: tuple[float, float, float], unit: str = "", doc: str = "", *, lo: float, hi: float) -> Any:
    """Three numbers, each from lo to hi: a bound on every one, or a typo (millimetres for metres) runs."""
    return field(default=default, metadata={"unit": unit, "doc": doc, "lo": lo, "hi": hi})


def choice(default: str, options: Collection[str], doc: str = "") -> Any:
    """A setting's field that takes one of `options`."""
    return field(default=default, metadata={"options": options, "doc": doc})


@dataclass(frozen=True)
class VehicleConfig:
    """[vehicle]: the hull's mass, stability, inertia, damping, speed and propulsion, each with its source."""
    name: str = field(default="underdawg", metadata={"doc": "label shown in logs"})
    mass_kg: float = num(181.44, 0.1, 5000, "kg", "thesis table 2.1")
    metacentric_height_m: float = num(0.0366, 0.0001, 2.0, "m",
                                      "z_CB - z_CG, thesis table 2.2")
    roll_inertia_kg_m2: float = num(7.0, 0.001, 1000, "kg m^2",
                                    "rigid body with the pilot; the fins' added inertia comes from [fins]. "
                                    "Assumed: not in the thesis (configs/underdawg.toml shows the estimate)")
    roll_damping_n_m_s: float = num(0.5, 0.0, 1000, "N m s/rad",
                                    "the bare hull's (skin friction); the fins' comes from their lift. Assumed")
    roll_damping_quadratic_n_m_s2: float = num(2.0, 0.0, 1000, "N m s^2/rad^2",
                                               "the bare hull's cross-flow; the fins' comes from their drag. "
                                               "Assumed")
    speed_m_s: float = num(0.5, 0.05, 10.0, "m/s", "thesis section 2.1.5")
    yaw_inertia_kg_m2: float = num(280.0, 1.0, 100000.0, "kg m^2", "about the vertical, with the pilot and the "
                                   "water the hull carries sideways; for the simulator's turns. Assumed "
                                   "(configs/underdawg.toml shows the estimate)")
    water_density_kg_m3: float = num(1000.0, 900, 1100, "kg/m^3", "thesis section 3.14")
    pilot_mass_kg: float = num(75.0, 0.0, 500.0, "kg", "the pilot, not in table 2.1's mass: moves with the hull "
                               "in surge. Assumed")
    floodwater_kg: float = num(290.0, 0.0, 100000.0, "kg", "the water inside the free-flooding hull, carried "
                               "along in surge. Assumed: table 2.1's contained 0.406 m^3 less the pilot and "
                               "the equipment (configs/underdawg.toml shows the estimate)")
    surge_added_mass_kg: float = num(25.0, 0.0, 100000.0, "kg", "the water the hull pushes ahead of it (a "
                                     "slender body's k1 ~0.06 of its displaced water). Assumed")
    drag_coefficient: float = num(0.2, 0.005, 3.0, "", "C_D on frontal_area_m2, hull with its fins and "
                                  "openings. Assumed: 0.1-0.3 for a flooded, streamlined hull")
    frontal_area_m2: float = num(0.3, 0.001, 100.0, "m^2", "the hull's cross-section: its beam by its draft "
                                 "(thesis section 2.1.1) as an ellipse. Assumed: ~0.5 x 0.75 m")
    propeller_efficiency: float = num(0.6, 0.05, 1.0, "", "thrust power over the pilot's shaft power. Assumed")
    propeller_diameter_m: float = num(0.6, 0.05, 5.0, "m", "bounds the thrust at rest (momentum theory). "
                                      "Assumed: the 2-bladed propeller (table 2.1) inside the hull's draft")


@dataclass(frozen=True)
class FinConfig:
    """[fins]: the elevators' size, arm, lift and limits, and the rudders that damp roll."""
    chord_m: float = num(0.247, 0.005, 2.0, "m", "thesis table 3.4")
    span_m: float = num(0.5, 0.005, 2.0, "m", "thesis table 3.4")
    root_radius_m: float = num(0.27, 0.0, 5.0, "m", "roll axis to the fins' roots (the hull's radius; all four "
                               "fins): each spans from here to root_radius_m + span_m, integrated strip by strip. "
                               "Assumed: the Underdawg's hull radius")
    rudder_count: int = num(2, 0, 2, "", "fins besides the two elevators (the pilot's rudders): they damp roll")
    rudder_arm_m: float = num(1.0, 0.05, 20.0, "m", "centre of gravity to the rudders' centre of lift, along the "
                              "hull: their turning moment. Assumed: at the stern of the 2.72 m hull (table 2.1)")
    lift_slope_per_rad: float = num(0.0, 0.0, 10.0, "1/rad",
                                    "0 = Helmbold low-aspect-ratio estimate from chord and span")
    stall_deg: float = num(22.0, 1.0, 60.0, "deg", "assumed")
    post_stall_floor: float = num(0.7, 0.0, 1.0, "", "lift left past the stall, as a fraction of the peak")
    post_stall_drop_deg: float = num(22.0, 0.5, 60.0, "deg", "how far past the stall the lift falls to the floor")
    zero_lift_drag: float = num(0.01, 0.0, 1.0, "", "C_D0 of the section; assumed")
    cross_flow_drag: float = num(1.2, 0.0, 3.0, "", "C_D of the fin broadside to the flow (a flat plate's)")
    kc_drag_scale: float = num(8.0, 0.0, 30.0, "", "still water: a plate oscillating normal to itself has C_D = "
                               "scale KC^(-1/3) at a low Keulegan-Carpenter number KC = 2 pi (amplitude) / chord "
                               "(Graham, J. Fluid Mech. 97, 1980: 8 for a flat plate; 5.5 at KC 3), where "
                               "cross_flow_drag is the steady flow's; identify's decay fits its level "
                               "(docs/identify.md); 0: cross_flow_drag at any amplitude")
    kc_drag_max: float = num(10.0, 0.0, 30.0, "", "C_D at the smallest amplitudes, where KC^(-1/3) grows without "
                             "bound; the upper end of Keulegan and Carpenter's plates (J. Res. NBS 60, 1958)")
    wagner_a1: float = num(0.165, 0.0, 1.0, "", "unsteady lift: the circulatory lift's slow lagging share (R. T. "
                           "Jones, NACA 1938: Wagner's function 1 - A1 e^-b1 s - A2 e^-b2 s, s in "
                           "semichords travelled); 0 with wagner_a2 0: quasi-steady lift")
    wagner_b1: float = num(0.0455, 0.001, 10.0, "1/semichord", "its rate (R. T. Jones 1938)")
    wagner_a2: float = num(0.335, 0.0, 1.0, "", "the fast lagging share (R. T. Jones 1938)")
    wagner_b2: float = num(0.3, 0.001, 10.0, "1/semichord", "its rate (R. T. Jones 1938)")
    stall_margin_deg: float = num(3.0, 0.0, 30.0, "deg", "commands stop this far below the stall: the usable lift")
    limit_deg: float = num(45.0, 1.0, 90.0, "deg", "thesis fin limit (structural)")
    pitch_trim_deg: float = num(0.0, -30.0, 30.0, "deg", "common-mode trim on both fins")
    servo_rate_dps: float = num(300.0, 1.0, 5000.0, "deg/s", "assumed hobby servo under load")

    @property
    def tip_radius_m(self) -> float:
        """Roll axis to the fins' tips."""
        return self.root_radius_m + self.span_m

    @property
    def command_limit_deg(self) -> float:
        """The largest deflection hpsctl commands: the structural limit, or a margin below the stall if less.

        Past the stall more deflection gives less lift, so a controller that
        asks for more would drive the fin further into the stall and lock it there.
        """
        return min(self.limit_deg, self.stall_deg - self.stall_margin_deg)


@dataclass(frozen=True)
class MountingConfig:
    """[mounting]: how the board sits in the hull: its rotation and its lever arm from the roll axis."""
    board_to_vehicle_rpy_deg: tuple[float, float, float] = vec(
        (180.0, 0.0, 0.0), "deg",
        "board->vehicle rotation (roll, pitch, yaw); 180,0,0 = component side up, antenna forward",
        lo=-360.0, hi=360.0)
    lever_arm_m: tuple[float, float, float] = vec(
        (0.4, 0.0, -0.12), "m", "board position from the roll axis, vehicle frame (z down); within a hull "
        "(human-powered submarines are under 5 m long)", lo=-5.0, hi=5.0)


@dataclass(frozen=True)
class EstimatorConfig:
    """[estimator]: the complementary filter's time constants, accelerometer gate and lever-arm compensation."""
    time_constant_s: float = num(1.0, 0.02, 100.0, "s", "accelerometer blend time constant")
    bias_time_constant_s: float = num(20.0, 0.5, 10000.0, "s", "gyro-bias tracking time")
    accel_gate_g: float = num(0.15, 0.01, 2.0, "g", "|f| deviation at which accel is ignored")
    lever_arm_compensation: bool = field(default=True, metadata={"doc": "subtract w'xr + wx(wxr)"})
    rate_derivative_cutoff_hz: float = num(8.0, 0.1, 200.0, "Hz")
    turn_compensation: bool = field(default=True, metadata={
        "doc": "subtract the hull's own acceleration along its curving path, w x (u, 0, 0): a turn's u r, which "
               "the accelerometer reads as roll (0.36 deg in the course's turn at 0.5 m/s); u is the speed the "
               "gains are scheduled on (vehicle.speed_m_s, the pilot's speed input, a speed log), q and r the "
               "gyro's, calibrated, less a still start's mean (docs/estimator.md)"})


@dataclass(frozen=True)
class OuterLoopConfig:
    """[control.outer]: the cascade's roll loop (roll error to rate setpoint)."""
    kp_per_s: float = num(2.1625, 0.0, 100.0, "1/s", "(deg/s) of rate setpoint per deg of roll error")
    rate_limit_dps: float = num(30.0, 0.1, 1000.0, "deg/s")
    large_error_gain: float = num(1.5, 1.0, 10.0, "", "the gain grows with the error to this many times kp_per_s at "
                                  "large_error_deg: a release is taken out faster, the loop near level as designed "
                                  "(1: linear). 1.5: bench control's release (docs/bench.md); 41.6 deg / 132 ms at "
                                  "the fin there (analyze with kp_per_s times it)")
    large_error_deg: float = num(2.0, 0.01, 90.0, "deg", "the roll error (beyond the deadband's allowance) at which "
                                 "the gain has grown to large_error_gain times kp_per_s: the band's width")


@dataclass(frozen=True)
class InnerLoopConfig:
    """[control.inner]: the cascade's rate PID (rate error to fin deflection)."""
    kp: float = num(5.1898, 0.0, 100.0, "deg/(deg/s)", "analyze --suggest: SIMC, tau_c = 0.206 s (docs/control.md)")
    ki: float = num(5.6115, 0.0, 1000.0, "deg/deg", "SIMC: kp / (4 (tau_c + delay))")
    kd: float = num(0.0, 0.0, 100.0, "deg/(deg/s^2)")
    ff: float = num(0.0, 0.0, 100.0, "deg/(deg/s)")
    i_limit_deg: float = num(30.0, 0.0, 90.0, "deg")
    d_cutoff_hz: float = num(10.0, 0.1, 500.0, "Hz", "low-pass on the derivative")
    notch_hz: float = num(0.0, 0.0, 100.0, "Hz", "notch on the measured rate at the pedal ripple, twice the "
                          "cadence (sim.cadence_rpm 60: 2 Hz); 0: none. Off by default: at 2 Hz it sits near "
                          "the crossover and takes the margin at the fin from 60 to 23 deg (docs/control.md)")
    notch_width_hz: float = num(1.5, 0.05, 100.0, "Hz", "the notch's -3 dB width: a pilot's cadence wanders")
    rate_cutoff_hz: float = num(30.0, 0.0, 1000.0, "Hz", "low-pass on the measured rate, as PX4's "
                                "IMU_GYRO_CUTOFF: keeps gyro noise off the fins (0: none)")
    lift_lag_inverse: bool = field(default=True, metadata={
        "doc": "the fins' lift lags their deflection (fins.wagner_*): the PID's output is the lift it wants, and "
               "the fins get the deflection whose lagging lift that is (core/control/lift_lag.py; docs/control.md)"})
    lift_lag_bandwidth_hz: float = num(0.3, 0.0, 100.0, "Hz", "the lag's inverse acts below this (the lift's slow "
                                       "building, not the pedal ripple at 2 Hz, which it would double); 0: at "
                                       "every frequency. 0.3: bench control's sprint (docs/bench.md)")
    handover_s: float = num(0.3, 0.0, 10.0, "s", "on engaging, the part of the first command that is not the "
                            "fins' trim (kp on the rate then) fades over this: bumpless, and no gyro bias stored as "
                            "trim (docs/control.md); 0: none, the integrator takes it all (before 2026-12-24). "
                            "Assumed: about the rate loop's closed-loop time (tau_c 0.2 s)")


@dataclass(frozen=True)
class ThesisPidConfig:
    """[control.thesis]: the thesis's PID as published (section 4.4), a baseline."""
    kp: float = num(4.0, 0.0, 100.0, "deg/deg", "thesis section 4.4")
    ki: float = num(1.0, 0.0, 100.0, "deg/(deg s)", "thesis section 4.4")
    kd: float = num(1.0, 0.0, 100.0, "deg/(deg/s)", "thesis section 4.4")
    dead_zone_deg: float = num(2.0, 0.0, 30.0, "deg", "its actuator constraint, thesis figure 4.13")
    output_limit_deg: float = num(45.0, 1.0, 90.0, "deg", "its output constraint, thesis figure 4.14")


@dataclass(frozen=True)
class Px4UuvPdConfig:
    """[control.px4_uuv_pd]: PX4's UUV attitude PD (controller px4-uuv-pd) with its defaults, a baseline."""
    roll_p: float = num(4.0, 0.0, 100.0, "1/rad", "UUV_ROLL_P, PX4's default: normalised output per rad")
    roll_d: float = num(1.5, 0.0, 100.0, "s/rad", "UUV_ROLL_D, PX4's default: normalised output per rad/s")
    full_deflection_deg: float = num(45.0, 1.0, 90.0, "deg", "the deflection PX4's +-1 stands for")


@dataclass(frozen=True)
class ControlConfig:
    """[control]: which controller, the setpoint, the deadband and its release, lean allowance and scheduling."""
    controller: str = choice("cascade", CONTROLLER_NAMES, "; ".join(f"{k}: {v}" for k, v in CONTROLLER_NAMES.items()))
    roll_setpoint_deg: float = num(0.0, -45.0, 45.0, "deg")
    deadband_deg: float = num(0.0, 0.0, 30.0, "deg", "the cascade's band (the thesis's PID keeps its own, "
                              "control.thesis.dead_zone_deg). 0: none, since 2026-12-24: at matched lean (bench "
                              "control --at-baseline-lean, docs/bench.md) the thesis's +-2 deg loses 10 of 24 figures "
                              "to the thesis's PID and PX4's PD, no band 1, for +3 to +46 % fin travel and 2.7-3x "
                              "the calm-water fin effort. The thesis's band back: --set control.deadband_deg=2 "
                              "--set control.deadband_release_deg=0.5")
    deadband_release_deg: float = num(0.0, 0.0, 30.0, "deg",
                                      "error (beyond the lean allowance) at which a correction ends: at most the "
                                      "band (0 with none; 0.5 with the thesis's 2 deg, docs/control.md)")
    deadband_settle_s: float = num(3.0, 0.0, 30.0, "s", "how long the error stays that small before it does: the "
                                    "integrator learns the trim, the lift lag's correction settled (docs/bench.md)")
    deadband_lead_s: float = num(0.6, 0.0, 10.0, "s", "the cascade's band is judged on the roll this far ahead "
                                 "at the present rate as well: it acts before a rising roll leaves the band "
                                 "(0: on the roll alone, as the thesis's). 0.6 s: bench control's list and sprint "
                                 "(docs/bench.md, Deadband lead)")
    deadband_inside_gain: float = num(0.0, 0.0, 1.0, "", "the cascade's outer loop acts on this fraction of the "
                                      "error inside the band, its integrator held: a spring against a small "
                                      "torque for more fin travel (0: the thesis's band; docs/bench.md)")
    lean_allowance_deg: float = num(0.0, 0.0, 30.0, "deg", "steady lean accepted to spare fin: a correction "
                                    "aims for within this of the setpoint, and the hull's righting moment "
                                    "carries part of a steady torque")
    reengage_ramp_dps: float = num(30.0, 0.1, 1000.0, "deg/s", "on re-engaging, the roll reference moves from "
                                   "the roll then to the setpoint at this rate")
    speed_scheduling: bool = field(default=True, metadata={
        "doc": "scale the inner-loop gains by (reference_speed / speed)^2: fin authority grows with v^2"})
    reference_speed_m_s: float = num(0.5, 0.05, 10.0, "m/s", "the speed the inner gains are tuned for")
    schedule_min: float = num(0.05, 0.001, 1.0, "", "smallest gain scale (fast)")
    schedule_max: float = num(4.0, 1.0, 100.0, "", "largest gain scale (slow)")
    outer: OuterLoopConfig = field(default_factory=OuterLoopConfig)
    inner: InnerLoopConfig = field(default_factory=InnerLoopConfig)
    thesis: ThesisPidConfig = field(default_factory=ThesisPidConfig)
    px4_uuv_pd: Px4UuvPdConfig = field(default_factory=Px4UuvPdConfig)


@dataclass(frozen=True)
class LoopConfig:
    """[loop]: the control rate and when data counts as stale."""
    rate_hz: float = num(100.0, 1.0, 2000.0, "Hz")
    stale_after_periods: int = num(5, 1, 1000, "periods", "no new sample this long -> neutral")


@dataclass(frozen=True)
class SensorSimConfig:
    """[sim.sensor]: the simulated IMU's settings and errors."""
    accel_fs_g: int = field(default=2, metadata={"options": (2, 4, 8, 16), "unit": "g"})
    gyro_fs_dps: int = field(default=245, metadata={"options": (125, 245, 500, 1000, 2000),
                                                    "unit": "dps"})
    odr_hz: float = field(default=104.0, metadata={"options": (52.0, 104.0, 208.0, 416.0),
                                                   "unit": "Hz"})
    gyro_noise_dps: float = num(0.05, 0.0, 100.0, "deg/s rms")
    accel_noise_mg: float = num(1.0, 0.0, 1000.0, "mg rms")
    gyro_bias_dps: tuple[float, float, float] = vec((0.3, -0.2, 0.1), "deg/s", "board frame", lo=-100.0, hi=100.0)
    accel_offset_mg: tuple[float, float, float] = vec((0.0, 0.0, 0.0), "mg", "board frame", lo=-1000.0, hi=1000.0)
    accel_scale: tuple[float, float, float] = vec((1.0, 1.0, 1.0), "", "board frame", lo=0.5, hi=1.5)
    whoami: int = field(default=0x69, metadata={"options": (0x69, 0x6A, 0x6C)})


@dataclass(frozen=True)
class SimConfig:
    """[sim]: the simulated pool: disturbances, the pilot's power and cadence, the link's faults."""
    sensor: SensorSimConfig = field(default_factory=SensorSimConfig)
    disturbance_rms_n_m: float = num(0.3, 0.0, 1000.0, "N m", "random moment (divers, walls)")
    pilot_power_w: float = num(50.0, 0.0, 2000.0, "W", "the pilot's sprint (push-off and sprint scenarios), at "
                               "the propeller shaft: its reaction torque on the hull is power / shaft speed. "
                               "Assumed: a hard effort for a pedalling pilot")
    cadence_rpm: float = num(60.0, 10.0, 200.0, "rpm", "pedalling cadence; assumed")
    prop_rpm_per_cadence: float = num(1.0, 0.1, 20.0, "", "drive ratio (propeller rpm per crank rpm); assumed")
    prop_turns_starboard_down: bool = field(default=True, metadata={
        "doc": "the propeller's reaction rolls the hull starboard-down (positive roll)"})
    cadence_ripple: float = num(0.5, 0.0, 1.0, "", "torque ripple at twice the cadence, as a fraction of the "
                                "mean (two pedal strokes per turn); assumed")
    prop_torque_at_s: float = num(2.0, 0.0, 1e6, "s", "when the pilot starts pedalling (prop-torque, push-off) "
                                  "or steps the power up (sprint)")
    list_cg_offset_m: float = num(0.0038, -0.1, 0.1, "m", "for the list scenario: y_G - y_B, thesis table 2.2 "
                                  "(0.0041 - 0.0003) before ballast")
    initial_roll_deg: float = num(15.0, -90.0, 90.0, "deg", "for the initial-roll and decay scenarios")
    incline_weight_kg: float = num(5.0, 0.0, 500.0, "kg", "for the incline scenario: the weight moved across")
    incline_shift_m: float = num(0.3, -5.0, 5.0, "m", "for the incline scenario: how far to starboard")
    incline_shift_at_s: float = num(0.0, 0.0, 1e6, "s", "for the incline scenario: when (0: 15 s in)")
    release_at_s: float = num(0.0, 0.0, 1e6, "s", "initial-roll: divers hold the hull at initial_roll_deg until "
                              "then (as in a pool test of the free roll)")
    samples_per_frame: int = num(1, 1, 16, "", "IMU samples batched per frame")
    link_latency_ms: float = num(0.0, 0.0, 5000.0, "ms", "one-way, each direction")
    link_loss: float = num(0.0, 0.0, 0.9, "", "fraction of frames dropped, each direction")
    board_time_start_us: int = num(0, 0, 2**32 - 1, "us", "board clock at power-on")
    failsafe_ms: int = num(300, 20, 10000, "ms")
    mounting_error_rpy_deg: tuple[float, float, float] = vec(
        (0.0, 0.0, 0.0), "deg", "how the real mounting differs from [mounting] (the level calibration finds it)",
        lo=-30.0, hi=30.0)
    calibration_bump_at_s: float = num(-1.0, -1.0, 1e6, "s",
                                       "the simulated user jostles the board for 1 s then (-1: never)")


@dataclass(frozen=True)
class TrackConfig:
    """What `replay --track`'s drift bound assumes of the gyro and the speed input (docs/track.md)."""

    gyro_bias_residual_dps: float = num(0.1, 0.0, 100.0, "deg/s", "yaw bias left after hpsctl calibrate (it "
                                        "moves with temperature); assumed")
    uncalibrated_gyro_bias_dps: float = num(10.0, 0.0, 1000.0, "deg/s", "yaw bias of a gyro never calibrated: "
                                            "a MEMS part's zero-rate offset as shipped; assumed")
    gyro_noise_density_dps_rt_hz: float = num(0.007, 0.0, 10.0, "deg/s/sqrt(Hz)", "angle random walk: "
                                              "sim.sensor.gyro_noise_dps over sqrt(odr_hz / 2); assumed for a "
                                              "real board")
    gyro_scale_error: float = num(0.01, 0.0, 1.0, "", "fraction of the angle turned; assumed")
    speed_uncertainty: float = num(0.1, 0.0, 1.0, "", "fraction: how far the speed input may be from the true "
                                   "speed (a pilot's pace); assumed")


@dataclass(frozen=True)
class IdentifiedConfig:
    """How well `hpsctl identify` knew what it set (docs/identify.md): carried into the next step's intervals."""

    metacentric_height_rel_se: float = num(0.0, 0.0, 10.0, "", "standard error of vehicle.metacentric_height_m "
                                           "as a fraction of it (identify --test incline); 0: taken as exact")
    roll_inertia_rel_se: float = num(0.0, 0.0, 10.0, "", "standard error of the total roll inertia (the rigid "
                                     "vehicle.roll_inertia_kg_m2 plus the fins' added) as a fraction of it "
                                     "(identify --test decay); 0: taken as exact")
    quadratic_damping_n_m_s2: float = num(0.0, 0.0, 10000.0, "N m s^2/rad^2", "the decay's total quadratic "
                                          "damping (hull and fins' cross flow), which the fin test takes as acting "
                                          "at speed; 0: vehicle.roll_damping_quadratic_n_m_s2 plus the fins' "
                                          "cross-flow part from [fins]")


@dataclass(frozen=True)
class LinkConfig:
    """[link]: the link key and the UDP command rate."""
    key_hex: str = field(default="", metadata={
        "doc": "link key, the firmware's HPS_LINK_KEY_HEX (32-64 hex digits); empty = commands are not authenticated"})
    udp_command_rate_hz: float = num(25.0, 1.0, 200.0, "Hz",
                                     "most commands per second over UDP (each costs the NINA ~10 ms)")


# SDL's game-controller names (SDL_GameControllerGetStringForAxis/Button): SDL maps each pad it knows, the F310
# in its XInput and its DirectInput mode alike, onto this one layout, so the [pilot] section names these.
PAD_AXES = ("leftx", "lefty", "rightx", "righty", "lefttrigger", "righttrigger")
PAD_BUTTONS = ("a", "b", "x", "y", "back", "guide", "start", "leftstick", "rightstick", "leftshoulder",
               "rightshoulder", "dpup", "dpdown", "dpleft", "dpright")


@dataclass(frozen=True)
class PilotConfig:
    """[pilot]: the gamepad's axes and buttons, deadzone, expo and limits."""
    roll_axis: str = choice("leftx", PAD_AXES, "roll-setpoint offset (right: starboard down); in a direct "
                            "override, the fin")
    pitch_axis: str = choice("lefty", PAD_AXES, "pitch trim as common-mode fin (forward: trailing edges down)")
    throttle_axis: str = choice("righty", PAD_AXES, "throttle, 0.5 of its range at rest as in the thesis "
                                "(forward: more): the speed input")
    yaw_axis: str = choice("rightx", PAD_AXES, "yaw (rudder), -1 to 1, right positive")
    engage_button: str = choice("start", PAD_BUTTONS, "press: autopilot off (fins neutral) or on again, "
                                "bumplessly")
    override_button: str = choice("rightshoulder", PAD_BUTTONS, "hold: manual override (pilot.override)")
    speed_up_button: str = choice("dpup", PAD_BUTTONS, "press: the speed at rest throttle up a step")
    speed_down_button: str = choice("dpdown", PAD_BUTTONS, "press: the speed at rest throttle down a step")
    override: str = choice("neutral", ("neutral", "direct"), "what the override holds: neutral fins, or the "
                           "roll axis straight to the fin (pilot.max_direct_fin_deg)")
    max_roll_deg: float = num(10.0, 0.0, 30.0, "deg", "roll-setpoint offset at full stick")
    max_pitch_deg: float = num(5.0, 0.0, 15.0, "deg", "common-mode fin at full stick")
    max_direct_fin_deg: float = num(10.0, 0.0, 45.0, "deg", "coupled fin at full stick in a direct override "
                                    "(held to the command limit)")
    deadzone: float = num(0.1, 0.0, 0.9, "", "stick travel that counts as centred, a fraction of full")
    expo: float = num(0.3, 0.0, 1.0, "", "0 linear, 1 cubic: finer control near the centre")
    speed_step_m_s: float = num(0.1, 0.01, 2.0, "m/s", "one speed step (as the + and - keys)")


@dataclass(frozen=True)
class Config:
    """Every setting, validated: built from defaults, a TOML file and --set overrides (`build_config`)."""
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    fins: FinConfig = field(default_factory=FinConfig)
    mounting: MountingConfig = field(default_factory=MountingConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    link: LinkConfig = field(default_factory=LinkConfig)
    pilot: PilotConfig = field(default_factory=PilotConfig)
    track: TrackConfig = field(default_factory=TrackConfig)
    identified: IdentifiedConfig = field(default_factory=IdentifiedConfig)

    @property
    def link_key(self) -> bytes | None:
        """The link key as bytes, or None for an unkeyed link."""
        return bytes.fromhex(self.link.key_hex) if self.link.key_hex else None


def _bound(x: float) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"  # a board id's 4294967295, not 4.29497e+09


def _describe(meta: typing.Mapping[str, Any]) -> str:
    if "options" in meta:
        return "one of " + ", ".join(str(o) for o in meta["options"])
    lo, hi, unit = meta.get("lo"), meta.get("hi"), meta.get("unit", "")
    unit = f" {unit}" if unit else ""
    if lo is not None and hi is not None:
        return f"a number from {_bound(lo)} to {_bound(hi)}{unit}"
    return f"a number{unit}"


def _number_problem(value: Any, tp: type, meta: typing.Mapping[str, Any]) -> str | None:
    """Why `value` is not a number this field allows, or None."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return f"expected {_describe(meta)}"
    if tp is int and not (isinstance(value, int) or float(value).is_integer()):
        return "expected a whole number"
    try:
        out = tp(value)
    except OverflowError:  # an integer past a double's range, which TOML and a log's meta may hold
        return f"expected {_describe(meta)}"
    if isinstance(out, float) and not math.isfinite(out):
        return "expected a finite number"
    if "options" in meta and out not in meta["options"]:
        return f"expected {_describe(meta)}"
    lo, hi = meta.get("lo"), meta.get("hi")
    if (lo is not None and out < lo) or (hi is not None and out > hi):
        return f"expected {_describe(meta)}"
    return None


def _millimetres(value: Any, meta: typing.Mapping[str, Any]) -> str:
    """A hint for a length in mm where metres were asked for: the likeliest typo in a lever arm."""
    lo, hi = meta.get("lo"), meta.get("hi")
    if meta.get("unit") != "m" or lo is None or hi is None or not isinstance(value, (int, float)):
        return ""
    return f" (in metres: {value:g} mm is {value / 1000:g})" if 1000 * lo <= value <= 1000 * hi else ""


def _convert(value: Any, tp: Any, meta: typing.Mapping[str, Any], where: str) -> Any:
    def bad(what: str) -> HpsctlError:
        return HpsctlError(f"{where} = {reprlib.repr(value)}: {what}")  # cut short: a value may be huge or deep

    origin = typing.get_origin(tp)
    if tp is bool:
        if not isinstance(value, bool):
            raise bad("expected true or false")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise bad("expected a string" + (f" ({_describe(meta)})" if "options" in meta else ""))
        if "options" in meta and value not in meta["options"]:
            raise bad(f"expected {_describe(meta)}")
        return value
    if tp in (int, float):
        problem = _number_problem(value, tp, meta)
        if problem is not None:
            raise bad(problem)
        return tp(value)
    if origin is tuple:
        if not isinstance(value, list) or len(value) != 3:
            raise bad(f"expected a list of 3 numbers, each {_describe(meta)}")
        for i, v in enumerate(value):
            problem = _number_problem(v, float, meta)
            if problem is not None:
                raise bad(f"item {i + 1} is {reprlib.repr(v)}: {problem}{_millimetres(v, meta)}")
        return tuple(float(v) for v in value)
    raise AssertionError(f"unsupported config type {tp}")  # pragma: no cover


# Keys an earlier version had, and what took their place.
RETIRED = {
    "sim.prop_torque_n_m": "sim.pilot_power_w and sim.cadence_rpm (the torque is power / shaft speed: "
                           "8 N m is 50 W at 60 rpm)",
    "control.thesis.i_limit_deg": "nothing: the thesis's PID as published has no integrator clamp",
    "fins.moment_arm_m": "fins.root_radius_m (where the fins' roots are: each fin is integrated over its span, "
                         "root to tip, not lumped at one arm)",
}
# Keys whose name changed, old -> new: the old one is still read (a file, --set, a recorded config), and
# `renamed_notes` says so in one line each.
RENAMED = {
    "control.px4": "control.px4_uuv_pd",  # one name for the controller px4-uuv-pd
}


def _upgrade_inner(control: Any) -> list[str]:
    """A log's cascade from before the lift lag's inverse ran without it: replayed so."""
    inner = control.get("inner") if isinstance(control, dict) else None
    if not isinstance(inner, dict) or "lift_lag_inverse" in inner:
        return []
    inner["lift_lag_inverse"] = False
    return ["the log's config predates control.inner.lift_lag_inverse: replayed without it (as it ran)"]


# the cascade's settings added since logs were first recorded, each with the value that replays a log as it ran
_CASCADE_SINCE = (("inner", "handover_s", 0.0, "its engage stored the whole first command as trim"),
                  ("outer", "large_error_gain", 1.0, "its outer gain was the same at any error"))


def _upgrade_cascade(control: Any) -> list[str]:
    notes = []
    for section, key, ran, why in _CASCADE_SINCE:
        table = control.get(section) if isinstance(control, dict) else None
        if isinstance(table, dict) and key not in table:
            table[key] = ran
            notes.append(f"the log's config predates control.{section}.{key}: replayed with {ran:g} ({why})")
    return notes


def upgrade_recorded(data: dict[str, Any]) -> list[str]:
    """Bring a config an earlier version recorded (in a log) up to this one, in place; notes on what changed."""
    notes = []
    sim = data.get("sim")
    if isinstance(sim, dict) and "prop_torque_n_m" in sim:
        q = sim.pop("prop_torque_n_m")
        if isinstance(q, (int, float)) and not isinstance(q, bool) and math.isfinite(q):
            cadence = sim.get("cadence_rpm", 60.0)
            cadence = cadence if isinstance(cadence, (int, float)) and cadence > 0 else 60.0
            sim["pilot_power_w"] = min(2000.0, abs(q) * cadence * 2 * math.pi / 60.0)
            sim["cadence_rpm"] = cadence
            sim["prop_turns_starboard_down"] = q >= 0
            sim["cadence_ripple"] = 0.0
            notes.append(f"the log's config has sim.prop_torque_n_m = {q:g}: replayed as "
                         f"sim.pilot_power_w = {sim['pilot_power_w']:.3g} at {cadence:g} rpm, without ripple")
    control = data.get("control")
    if isinstance(control, dict) and "deadband_lead_s" not in control:
        control["deadband_lead_s"] = 0.0  # the plain band the run had, so that its replay is the run
        notes.append("the log's config predates control.deadband_lead_s: replayed with 0 (the band it ran with)")
    estimator = data.get("estimator")
    if isinstance(estimator, dict) and "turn_compensation" not in estimator:
        estimator["turn_compensation"] = False  # the estimate the run had, so that its replay is the run
        notes.append("the log's config predates estimator.turn_compensation: replayed without it (as it ran)")
    notes += _upgrade_inner(control) + _upgrade_cascade(control)
    thesis = data.get("control", {}).get("thesis") if isinstance(data.get("control"), dict) else None
    if isinstance(thesis, dict) and thesis.pop("i_limit_deg", None) is not None:
        notes.append("the log's config has control.thesis.i_limit_deg: the thesis's PID as published has none")
    fins = data.get("fins")
    if isinstance(fins, dict) and fins.pop("moment_arm_m", None) is not None:
        notes.append("the log's config has fins.moment_arm_m (one lumped arm): its fins are taken from their span, "
                     f"from fins.root_radius_m = {fins.get('root_radius_m', FinConfig.root_radius_m)}")
    return notes


def _renamed(data: typing.Mapping[str, Any], prefix: str, source: str) -> typing.Mapping[str, Any]:
    """`data` with each key under an old name (RENAMED) moved to its new one; a setting given under both is an
    error."""
    old = [key for key in data if f"{prefix}{key}" in RENAMED]
    if not old:
        return data
    moved = dict(data)
    for key in old:
        new = RENAMED[prefix + key].removeprefix(prefix)
        value, there = moved.pop(key), moved.get(new)
        if isinstance(value, dict) and isinstance(there, dict) and not value.keys() & there.keys():
            value = {**there, **value}  # a file's new section and a --set of the old name: both apply
        elif there is not None:
            raise HpsctlError(f"{source}: '{prefix}{key}' is the old name of '{prefix}{new}': give one of them")
        moved[new] = value
    return moved


def renamed_notes(data: typing.Mapping[str, Any] | None, overrides: typing.Sequence[str] = ()) -> list[str]:
    """One line for each old key name (RENAMED) a config file or a --set uses, naming the new one."""
    used: list[str] = []
    for text in overrides:
        key = ".".join(parse_override(text)[0])
        used += [old for old in RENAMED if key == old or key.startswith(old + ".")]
    for old in RENAMED:
        table: Any = data or {}
        for part in old.split("."):
            table = table.get(part) if isinstance(table, dict) else None
        if table is not None:
            used.append(old)
    return [f"'{old}' is now '{RENAMED[old]}' (the old name is still read, for now)" for old in dict.fromkeys(used)]


def _build(cls: type, data: typing.Mapping[str, Any], prefix: str, source: str) -> Any:
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    data = _renamed(data, prefix, source)
    for key in data:
        if key not in fields:
            if f"{prefix}{key}" in RETIRED:
                raise HpsctlError(f"{source}: '{prefix}{key}' is no longer a setting: use "
                                  f"{RETIRED[prefix + key]}")
            known = ", ".join(fields)
            raise HpsctlError(f"{source}: unknown key '{prefix}{key}' (known here: {known})")
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        if name not in data:
            continue
        tp, where = hints[name], f"{source}: {prefix}{name}"
        if dataclasses.is_dataclass(tp):
            if not isinstance(data[name], dict):
                raise HpsctlError(f"{where} must be a table ([{prefix}{name}])")
            kwargs[name] = _build(tp, data[name], f"{prefix}{name}.", source)  # type: ignore[arg-type]
        else:
            kwargs[name] = _convert(data[name], tp, f.metadata, where)
    return cls(**kwargs)


T = typing.TypeVar("T")


def from_table(cls: type[T], data: typing.Mapping[str, Any], source: str) -> T:
    """A (nested) dataclass of config-style fields from a parsed TOML table, validated as a config is."""
    if not isinstance(data, dict):
        raise HpsctlError(f"{source} is not a table")
    built: T = _build(cls, data, "", source)
    return built


def _check(cfg: Config, source: str) -> Config:
    c = cfg.control
    if c.deadband_release_deg > c.deadband_deg:
        raise HpsctlError(f"{source}: control.deadband_release_deg = {c.deadband_release_deg:g} "
                          f"must not exceed control.deadband_deg = {c.deadband_deg:g}")
    if c.lean_allowance_deg + c.deadband_release_deg > c.deadband_deg:
        raise HpsctlError(f"{source}: control.lean_allowance_deg + control.deadband_release_deg = "
                          f"{c.lean_allowance_deg + c.deadband_release_deg:g} must not exceed "
                          f"control.deadband_deg = {c.deadband_deg:g}")
    f = cfg.fins
    if f.stall_deg + f.post_stall_drop_deg >= 90.0:
        raise HpsctlError(f"{source}: fins.stall_deg + fins.post_stall_drop_deg = "
                          f"{f.stall_deg + f.post_stall_drop_deg:g} must be below 90 deg")
    if f.wagner_a1 + f.wagner_a2 > 1.0:
        raise HpsctlError(f"{source}: fins.wagner_a1 + fins.wagner_a2 = {f.wagner_a1 + f.wagner_a2:g} must not "
                          "exceed 1 (the shares of the circulatory lift that lag)")
    if f.stall_margin_deg >= f.stall_deg:
        raise HpsctlError(f"{source}: fins.stall_margin_deg = {f.stall_margin_deg:g} must be smaller than "
                          f"fins.stall_deg = {f.stall_deg:g}")
    if abs(f.pitch_trim_deg) >= f.command_limit_deg:
        raise HpsctlError(f"{source}: fins.pitch_trim_deg = {f.pitch_trim_deg:g} must be smaller than the "
                          f"command limit {f.command_limit_deg:g} deg (fins.limit_deg, or fins.stall_deg less "
                          "fins.stall_margin_deg)")
    pitch = abs(f.pitch_trim_deg) + cfg.pilot.max_pitch_deg
    if pitch >= f.command_limit_deg:
        raise HpsctlError(f"{source}: |fins.pitch_trim_deg| + pilot.max_pitch_deg = {pitch:g} must be smaller than "
                          f"the command limit {f.command_limit_deg:g} deg")
    key = cfg.link.key_hex
    if key:
        try:
            raw = bytes.fromhex(key)
        except ValueError:
            raw = b""
        if not 16 <= len(raw) <= 32:
            raise HpsctlError(f"{source}: link.key_hex must be 32 to 64 hex digits "
                              "(make one with: python3 -c 'import secrets; print(secrets.token_hex(16))')")
    return cfg


def refuse_unused(overrides: typing.Sequence[str], unused: typing.Mapping[str, str], command: str) -> None:
    """A --set that `command` would ignore is an error naming the key: `unused` maps a key, or a section
    ending in '.', to why this command has no use for it."""
    for text in overrides:
        key = ".".join(parse_override(text)[0])
        for prefix, why in unused.items():
            if key == prefix or (prefix.endswith(".") and key.startswith(prefix)):
                raise HpsctlError(f"--set {text}: {command} does not use {key} ({why})")


def toml_parser() -> Any:
    """tomllib (tomli before Python 3.11), imported when first needed: a run with no --set and no --config
    parses no TOML, and starts faster without it."""
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover - Python 3.10
        import tomli as tomllib
    return tomllib


def parse_override(text: str) -> tuple[list[str], Any]:
    """'control.inner.kp=0.2' -> (['control','inner','kp'], 0.2); values are TOML."""
    if "=" not in text:
        raise HpsctlError(f"--set {text!r}: expected KEY=VALUE, e.g. control.inner.kp=0.2")
    key, raw = (part.strip() for part in text.split("=", 1))
    toml = toml_parser()
    try:
        value = toml.loads(f"v = {raw}")["v"]
    except toml.TOMLDecodeError:
        value = raw  # a bare word is a string: controller=thesis
    except RecursionError:
        raise HpsctlError(f"--set {key}=...: the value nests arrays or tables {TOO_DEEP}") from None
    return key.split("."), value


def _merge(data: dict[str, Any], path: list[str], value: Any) -> None:
    for part in path[:-1]:
        data = data.setdefault(part, {})
        if not isinstance(data, dict):
            raise HpsctlError(f"--set {'.'.join(path)}: {part} is not a table")
    data[path[-1]] = value


TOO_DEEP = "too deeply to be a setting (a config's tables go three deep)"


def build_config(data: typing.Mapping[str, Any] | None = None, overrides: typing.Sequence[str] = (),
                 source: str = "defaults") -> Config:
    """Defaults, then `data` (a parsed file, named `source` in errors), then --set overrides; all validated."""
    try:
        return _build_config(data, overrides, source)
    except RecursionError:  # a table 5000 deep: Python's recursion limit, not a setting
        raise HpsctlError(f"{source}: tables or arrays nested {TOO_DEEP}") from None


def _build_config(data: typing.Mapping[str, Any] | None, overrides: typing.Sequence[str], source: str) -> Config:
    merged = _deepcopy(data) if data is not None else {}
    for text in overrides:
        keys, value = parse_override(text)
        _merge(merged, keys, value)
        if source == "defaults":
            source = "--set"
    return _check(_build(Config, merged, "", source), source)


def _deepcopy(d: typing.Mapping[str, Any]) -> dict[str, Any]:
    return {k: _deepcopy(v) if isinstance(v, dict) else v for k, v in d.items()}


def to_dict(cfg: Any) -> dict[str, Any]:
    """A TOML/JSON-ready dict that `build_config(data)` turns back into `cfg`."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        out[f.name] = to_dict(v) if dataclasses.is_dataclass(v) else list(v) if isinstance(v, tuple) else v
    return out


def loggable(cfg: Config) -> dict[str, Any]:
    """`to_dict`, minus the link key: logs get shared, and the key would let anyone command the fins."""
    out = to_dict(cfg)
    out["link"]["key_hex"] = ""
    return out


def key_fingerprint(cfg: Config) -> str | None:
    """Enough of the key's SHA-256 to tell which key a log was made with, and no more."""
    key = cfg.link_key
    return None if key is None else hashlib.sha256(key).hexdigest()[:8]


def reference_markdown() -> str:
    """docs/config.md, from the dataclasses themselves (a test keeps the file current)."""
    lines = ["# Configuration reference", "",
             "Generated from `hpsctl/core/config.py`; `configs/underdawg.toml` gives the same defaults",
             "with their sources. Any key may be left out. `--set KEY=VALUE` overrides one.",
             "Old names still read (each use says so in one line): "
             + ", ".join(f"`{old}` is `{new}`" for old, new in RENAMED.items()) + ".", ""]

    def table(cls: type, prefix: str) -> None:
        hints = typing.get_type_hints(cls)
        rows: list[str] = []
        subs: list[tuple[type, str]] = []
        for f in dataclasses.fields(cls):
            tp = hints[f.name]
            if dataclasses.is_dataclass(tp):
                subs.append((typing.cast(type, tp), f"{prefix}{f.name}"))
                continue
            default = f.default
            shown = (f'"{default}"' if isinstance(default, str)
                     else str(default).lower() if isinstance(default, bool)
                     else f"[{', '.join(f'{x:g}' for x in default)}]" if isinstance(default, tuple)
                     else f"{default:g}" if isinstance(default, float) else str(default))
            allowed = _describe(f.metadata) if ("lo" in f.metadata or "options" in f.metadata) else ""
            rows.append(f"| `{f.name}` | {shown} | {f.metadata.get('unit', '')} | {allowed} | "
                        f"{f.metadata.get('doc', '')} |")
        if rows:
            lines.extend([f"## [{prefix.rstrip('.')}]", "", "| key | default | unit | allowed | meaning |",
                          "|---|---|---|---|---|", *rows, ""])
        for tp, name in subs:
            table(tp, f"{name}.")

    table(Config, "")
    return "\n".join(lines)
