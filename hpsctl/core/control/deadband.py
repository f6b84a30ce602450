"""Roll-error deadband with hysteresis and a lean allowance."""

from __future__ import annotations

__all__ = ["Deadband"]


class Deadband:
    """Ignore roll errors inside +-`width_deg`; once outside, act until the error
    has stayed within `allowance_deg + release_deg` for `settle_ticks` calls.

    A plain deadband lets the vehicle park on the band's edge and chatter in
    and out of it under a steady disturbance. Finishing the correction, and
    holding it a moment (`settle_ticks`), lets the controller's integrator
    learn the trim a steady torque needs before the band lets go, so that the
    hull then stays where the correction left it instead of drifting back to
    the edge.

    `allowance_deg` is the steady lean the pilot accepts to spare fin: a
    correction aims for the nearest roll within +-allowance of the reference
    (it acts on the error beyond the allowance), so that under a steady
    torque the hull's righting moment carries part of it. 0 aims for the
    reference itself: the least roll, and the most fin.

    With a `predicted_error_deg` (the error the roll will have a lead time
    ahead at its present rate), the band engages when either the error or
    its prediction leaves it, and lets go only when both are back: a torque
    step is met while the roll is still rising through the band, not once it
    has left it, and a roll at rest inside the band is still left alone.

    `inside_gain` > 0 lets a fraction of the error through inside the band
    (the cascade still holds its integrator there): a proportional spring
    that keeps a small torque's lean down without the integrator's
    learning, for more fin travel (docs/bench.md). 0 is the thesis's band.
    """

    def __init__(self, width_deg: float, release_deg: float, *, settle_ticks: int = 0,
                 allowance_deg: float = 0.0, inside_gain: float = 0.0) -> None:
        if not 0.0 <= release_deg <= width_deg:
            raise ValueError("deadband release must lie between 0 and the deadband width")
        if not 0.0 <= allowance_deg <= width_deg - release_deg:
            raise ValueError("lean allowance must lie between 0 and the deadband width less the release")
        self.width_deg = width_deg
        self.release_deg = release_deg
        self.settle_ticks = settle_ticks
        self.allowance_deg = allowance_deg
        self.inside_gain = inside_gain
        self.active = False
        self._settled = 0

    def reset(self) -> None:
        """Inside the band again, not yet settled."""
        self.active = False
        self._settled = 0

    def __call__(self, error_deg: float, predicted_error_deg: float | None = None) -> float:
        """The error the controller should act on (0 while inside the band)."""
        magnitude = abs(error_deg) if predicted_error_deg is None else max(abs(error_deg), abs(predicted_error_deg))
        if self.active:
            if magnitude <= self.allowance_deg + self.release_deg:
                self._settled += 1
                if self._settled > self.settle_ticks:
                    self.active = False
            else:
                self._settled = 0
        elif magnitude > self.width_deg:
            self.active = True
            self._settled = 0
        if not self.active and self.inside_gain == 0.0:
            return 0.0
        a = self.allowance_deg
        beyond = error_deg - a if error_deg > a else error_deg + a if error_deg < -a else 0.0
        return beyond if self.active else self.inside_gain * beyond
