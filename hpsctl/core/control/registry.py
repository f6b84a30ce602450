"""The controllers hpsctl can fly, by the name `control.controller` gives each: one entry a controller, and every
list of controllers (the config's choice, run --controller, analyze, bench control) read from here.

sim.analysis keys its linear models by the same names (tests/commands/test_registry.py checks the two agree).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from hpsctl.core.control.cascade import CascadeController
from hpsctl.core.control.controller import Controller
from hpsctl.core.control.deadband import Deadband
from hpsctl.core.control.lift_lag import LiftLagInverse
from hpsctl.core.control.mixer import FinMixer
from hpsctl.core.control.pid import Notch, RatePid
from hpsctl.core.control.px4 import Px4UuvPd
from hpsctl.core.control.thesis import ThesisPid
from hpsctl.core.controller_names import CONTROLLER_NAMES
from hpsctl.core.errors import HpsctlError
from hpsctl.core.fin_lift import lift_damping_arm_m, wagner_lags

if TYPE_CHECKING:
    from hpsctl.core.config import Config

__all__ = ["ControllerEntry", "build_controller", "controller_entry", "controllers", "register", "unregister"]


@dataclass(frozen=True, kw_only=True)
class ControllerEntry:
    """A controller: its name, what it is, the [control] sections that hold its gains,
    how to build it from a config and the fin mixer, and, for a published baseline, the config with the gains
    as published (bench control runs those)."""

    name: str
    sections: tuple[str, ...]
    build: Callable[[Config, FinMixer], Controller]
    published: Callable[[Config], Config] | None = None
    about: str = ""  # what it is, for one registered later (core.controller_names has the built-in ones')

    @property
    def baseline(self) -> bool:
        """A published controller, benchmarked with its published gains."""
        return self.published is not None


_ENTRIES: dict[str, ControllerEntry] = {}


def register(entry: ControllerEntry) -> ControllerEntry:
    """Add a controller (its name, if new, to core.controller_names too); a name may be registered once."""
    if entry.name in _ENTRIES:
        raise ValueError(f"controller {entry.name!r} is registered already")
    CONTROLLER_NAMES.setdefault(entry.name, entry.about)
    _ENTRIES[entry.name] = entry
    return entry


def unregister(name: str) -> None:
    """Remove a controller registered for a while (a test's)."""
    del _ENTRIES[name]
    del CONTROLLER_NAMES[name]


def controllers() -> tuple[ControllerEntry, ...]:
    """Every entry, in registration order."""
    return tuple(_ENTRIES.values())


def controller_entry(name: str) -> ControllerEntry:
    """The entry of `name`; one line naming the choices for a name no entry has."""
    entry = _ENTRIES.get(name)
    if entry is None:
        raise HpsctlError(f"unknown controller {name!r}: choose from {', '.join(_ENTRIES)}")
    return entry


def build_controller(config: Config, mixer: FinMixer) -> Controller:
    """The configured controller, its output held to the mixer's delta limit."""
    return controller_entry(config.control.controller).build(config, mixer)


def _cascade(config: Config, mixer: FinMixer) -> Controller:
    c = config.control
    dt = 1.0 / config.loop.rate_hz
    deadband = Deadband(c.deadband_deg, c.deadband_release_deg, settle_ticks=round(c.deadband_settle_s / dt),
                        allowance_deg=c.lean_allowance_deg, inside_gain=c.deadband_inside_gain)
    i = c.inner
    inner = RatePid(kp=i.kp, ki=i.ki, kd=i.kd, ff=i.ff, i_limit_deg=i.i_limit_deg, d_cutoff_hz=i.d_cutoff_hz,
                    dt_s=dt, output_limit_deg=mixer.delta_limit_deg, rate_cutoff_hz=i.rate_cutoff_hz,
                    notch=Notch.design(i.notch_hz, i.notch_width_hz, dt) if i.notch_hz > 0.0 else None,
                    handover_s=i.handover_s)
    return CascadeController(c.outer.kp_per_s, c.outer.rate_limit_dps, inner, deadband,
                             roll_setpoint_deg=c.roll_setpoint_deg, reengage_ramp_dps=c.reengage_ramp_dps,
                             deadband_lead_s=c.deadband_lead_s,
                             lift_lag=_lift_lag(config, dt, mixer.delta_limit_deg),
                             large_error_gain=c.outer.large_error_gain, large_error_deg=c.outer.large_error_deg)


def _lift_lag(config: Config, dt_s: float, limit_deg: float) -> LiftLagInverse | None:
    """The inverse of the fins' lift lag, at the speed the inner gains are tuned for (None: off, or no lag)."""
    fins = config.fins
    lags = wagner_lags(fins)
    if not config.control.inner.lift_lag_inverse or not any(lag.share > 0.0 for lag in lags):
        return None
    return LiftLagInverse(lags, speed_m_s=config.control.reference_speed_m_s, dt_s=dt_s, limit_deg=limit_deg,
                          damping_arm_m=lift_damping_arm_m(fins),
                          bandwidth_hz=config.control.inner.lift_lag_bandwidth_hz)


def _thesis(config: Config, mixer: FinMixer) -> Controller:
    c = config.control
    t = c.thesis
    return ThesisPid(t.kp, t.ki, t.kd, dt_s=1.0 / config.loop.rate_hz, dead_zone_deg=t.dead_zone_deg,
                     output_limit_deg=min(t.output_limit_deg, mixer.delta_limit_deg),
                     roll_setpoint_deg=c.roll_setpoint_deg)


def _thesis_published(config: Config) -> Config:
    """Kp=4 Ki=1 Kd=1, the +-2 deg dead zone and the 45 deg output constraint (thesis figures 4.13, 4.14)."""
    c = config.control
    thesis = replace(c.thesis, kp=4.0, ki=1.0, kd=1.0, dead_zone_deg=2.0, output_limit_deg=45.0)
    return replace(config, control=replace(c, controller="thesis", thesis=thesis))


def _px4(config: Config, mixer: FinMixer) -> Controller:
    c = config.control
    x = c.px4_uuv_pd
    return Px4UuvPd(x.roll_p, x.roll_d, full_deflection_deg=x.full_deflection_deg,
                    output_limit_deg=mixer.delta_limit_deg, roll_setpoint_deg=c.roll_setpoint_deg)


def _px4_published(config: Config) -> Config:
    """PX4's uuv_att_control defaults: UUV_ROLL_P 4.0, UUV_ROLL_D 1.5, +-1 standing for 45 deg."""
    c = config.control
    px4 = replace(c.px4_uuv_pd, roll_p=4.0, roll_d=1.5, full_deflection_deg=45.0)
    return replace(config, control=replace(c, controller="px4-uuv-pd", px4_uuv_pd=px4))


register(ControllerEntry(name="cascade", sections=("outer", "inner"), build=_cascade))
register(ControllerEntry(name="thesis", sections=("thesis",), build=_thesis,
                         published=_thesis_published))
register(ControllerEntry(name="px4-uuv-pd", sections=("px4_uuv_pd",), build=_px4,
                         published=_px4_published))
