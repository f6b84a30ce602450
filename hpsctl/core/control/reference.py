"""The roll reference a controller steers to: the setpoint, reached by a ramp after re-engaging."""

from __future__ import annotations

__all__ = ["RollReference"]


class RollReference:
    """Where the controller wants the roll, in deg; moves at most `ramp_dps` toward the setpoint.

    On re-engaging (after stale data, failsafe or override) the reference
    starts at the roll the vehicle has then, so the roll error, and with it
    the fin command, starts from what the board holds: a bumpless transfer.
    Seeding the integrator instead to cancel a large error would charge it
    by its whole limit against the correction. The ramp then brings the
    vehicle back at a rate the loops can follow.
    """

    def __init__(self, setpoint_deg: float, ramp_dps: float, dt_s: float) -> None:
        self.setpoint_deg = setpoint_deg
        self.step_deg = ramp_dps * dt_s
        self.deg = setpoint_deg

    def start_at(self, roll_deg: float) -> None:
        """Start the ramp from the roll the hull is at (a bumpless engage)."""
        self.deg = roll_deg

    def advance(self) -> float:
        """One tick's step toward the setpoint; the reference now."""
        gap = self.setpoint_deg - self.deg
        step = self.step_deg
        self.deg = self.setpoint_deg if -step <= gap <= step else self.deg + (step if gap > 0 else -step)
        return self.deg
