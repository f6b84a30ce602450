"""Cascade roll controller: outer P on roll angle, inner PID on roll rate."""

from __future__ import annotations

from hpsctl.core import kernel
from hpsctl.core.control.controller import ControlOutput
from hpsctl.core.control.deadband import Deadband
from hpsctl.core.control.lift_lag import LiftLagInverse
from hpsctl.core.control.pid import RatePid
from hpsctl.core.control.reference import RollReference
from hpsctl.core.control.schedule import GainScale
from hpsctl.core.limits import clamp_abs

__all__ = ["CascadeController"]


class CascadeController:
    """roll error -> (deadband) -> rate setpoint (clamped) -> RatePid -> delta.

    outer_kp is in (deg/s) per deg, i.e. 1/s; rate_limit_dps clamps the
    setpoint. Inside the deadband the setpoint is zero and the inner
    integrator holds its value: the fins keep the trim that cancels a steady
    torque and still damp the roll rate, but nothing fights the hull's own
    righting moment (which is what a rate integrator would do, turning every
    small gyro bias into a slow drift).

    `deadband_lead_s` > 0 judges the band on the roll predicted that far
    ahead at the present rate as well (core.control.deadband): the loop acts
    before a rising roll leaves the band. Not while the reference ramps back
    after re-engaging: the handover stays bumpless.

    `large_error_gain` > 1 raises the outer gain with the error, from `outer_kp` at level to that many times it
    at `large_error_deg` and beyond: near level (the margins `analyze` gives) the loop is the design, and a large
    error (a release) is taken out faster where the fins are on their limit anyway.

    With a `lift_lag` (core.control.lift_lag) the rate PID's output is the lift it wants, and the fins are sent the
    deflection whose lagging lift that is: the integrator charges against lift that has arrived, not lift still
    building, and the loop sees the quasi-steady fins it was designed on.

    `update` and `set_saturation` run in _kernel.c where the install built it (core.kernel): the same arithmetic in
    the same order, the same bits (tests/core/test_cascade_kernel.py). The parts (`inner`, `deadband`, `lift_lag`,
    `reference`) stay the authority: the kernel loads their numbers before its first update after Python changed
    anything, and writes its state back before Python reads or changes a part through these properties (a part
    held from before an update shows its state as of then). The cascade's own gains are set at construction.
    """

    def __init__(self, outer_kp: float, rate_limit_dps: float, inner: RatePid,
                 deadband: Deadband, *, roll_setpoint_deg: float = 0.0, reengage_ramp_dps: float = 30.0,
                 deadband_lead_s: float = 0.0, lift_lag: LiftLagInverse | None = None,
                 large_error_gain: float = 1.0, large_error_deg: float = 2.0) -> None:
        self.outer_kp = outer_kp
        self.large_error_gain = large_error_gain
        self.large_error_deg = large_error_deg
        self.rate_limit_dps = rate_limit_dps
        self._inner = inner
        self._deadband = deadband
        self.deadband_lead_s = deadband_lead_s
        self._lift_lag = lift_lag
        self._reference = RollReference(roll_setpoint_deg, reengage_ramp_dps, inner.dt_s)
        self._k = None if kernel.compiled is None else kernel.compiled.Cascade()
        self._loaded = False  # the kernel holds the state: the parts' is as of its load

    def _held(self) -> None:
        """Python holds the state from here: the kernel's written back to the parts, loaded again at the next
        update (with what Python changed meanwhile)."""
        if self._loaded:
            assert self._k is not None
            self._k.store(self)
            self._loaded = False

    @property
    def inner(self) -> RatePid:
        """The rate PID, its state as of the last update."""
        self._held()
        return self._inner

    @property
    def deadband(self) -> Deadband:
        """The roll error's band, its state as of the last update."""
        self._held()
        return self._deadband

    @property
    def lift_lag(self) -> LiftLagInverse | None:
        """The lift lag's inverse (None: the fins' deflection is the PID's), its state as of the last update."""
        self._held()
        return self._lift_lag

    @property
    def reference(self) -> RollReference:
        """The roll reference, as of the last update."""
        self._held()
        return self._reference

    def set_gain_scale(self, scale: GainScale) -> None:
        """Speed scheduling: the rate PID's gains times the schedule's factors."""
        self.inner.scale_gains(scale.proportional, scale.integral)
        if self.lift_lag is not None and scale.speed_m_s is not None:
            self.lift_lag.set_speed(scale.speed_m_s)

    def set_saturation(self, positive: bool, negative: bool) -> None:
        """Which way the mixer (or the lag's inverse, at the limit) cut the last command: the rate PID integrates
        no further that way."""
        if self._loaded:  # every tick: the kernel's own
            assert self._k is not None
            self._k.set_saturation(positive, negative)
            return
        lag_up, lag_down = (False, False) if self.lift_lag is None else self.lift_lag.cut
        self.inner.set_saturation(positive or lag_up, negative or lag_down)

    def set_roll_setpoint(self, roll_deg: float) -> None:
        """A new roll setpoint, reached along the reference's ramp."""
        self.reference.setpoint_deg = roll_deg

    def reset(self, delta_deg: float, roll_deg: float, rate_dps: float) -> None:
        """Engage bumplessly from the fins' `delta_deg` at this roll and rate."""
        self.deadband.reset()
        if self.lift_lag is not None:
            self.lift_lag.reset(delta_deg, rate_dps)
        self.reference.start_at(roll_deg)
        self.inner.reset(delta_deg, rate_dps=rate_dps, setpoint_dps=0.0)  # zero roll error, so a zero rate setpoint

    def update(self, roll_deg: float, rate_dps: float) -> ControlOutput:
        """One tick: the roll through the deadband to a rate setpoint, the rate PID to the deflection."""
        k = self._k
        if k is None:
            return self._update(roll_deg, rate_dps)
        if not self._loaded:
            k.load(self)
            self._loaded = True
        delta, sp, engaged, saturated = k.update(roll_deg, rate_dps)  # unpacked: a compiled call, not a *args one
        return ControlOutput(delta_deg=delta, rate_setpoint_dps=sp, engaged=engaged, saturated=saturated)

    def _update(self, roll_deg: float, rate_dps: float) -> ControlOutput:
        """`update` in Python, where the kernel was not built: its every step is the kernel's, in the same order."""
        ref = self._reference
        error = ref.advance() - roll_deg
        # the lead judges a roll moving away from a reference at rest; during the re-engage ramp the band acts as
        # the thesis's, so a hull still rolling when control comes back is taken over from the fins it has
        lead = self.deadband_lead_s if ref.deg == ref.setpoint_deg else 0.0
        band = self._deadband
        acted = band(error, error - rate_dps * lead) if lead > 0.0 else band(error)
        share = abs(acted) / self.large_error_deg
        grown = (self.large_error_gain - 1.0) * (1.0 if share > 1.0 else share)  # min(share, 1.0), a NaN kept
        sp = clamp_abs(self.outer_kp * (1.0 + grown) * acted, self.rate_limit_dps)
        inner, lag = self._inner, self._lift_lag
        active = band.active
        delta, saturated = inner.update(sp, rate_dps, integrate=active)
        if lag is not None:
            delta = lag.command(delta, inner.filtered_rate_dps)
            cut_up, cut_down = lag.cut
            saturated = saturated or cut_up or cut_down
        return ControlOutput(delta, sp, active, saturated)
