"""Roll-error deadband with hysteresis."""

from __future__ import annotations


class Deadband:
    """Ignore roll errors inside +-`width_deg`; once outside, act until the error
    has stayed within `release_deg` for `settle_ticks` calls.

    A plain deadband lets the vehicle park on the band's edge and chatter in
    and out of it under a steady disturbance. Finishing the correction, and
    holding it a moment (`settle_ticks`), lets the controller's integrator
    learn the trim a steady torque needs before the band lets go, so that the
    hull then stays near level instead of drifting back to the edge.
    """

    def __init__(self, width_deg: float, release_deg: float, settle_ticks: int = 0) -> None:
        if not 0.0 <= release_deg <= width_deg:
            raise ValueError("deadband release must lie between 0 and the deadband width")
        self.width_deg = width_deg
        self.release_deg = release_deg
        self.settle_ticks = settle_ticks
        self.active = False
        self._settled = 0

    def reset(self) -> None:
        self.active = False
        self._settled = 0

    def __call__(self, error_deg: float) -> float:
        """The error the controller should act on (0 while inside the band)."""
        magnitude = abs(error_deg)
        if self.active:
            if magnitude <= self.release_deg:
                self._settled += 1
                if self._settled > self.settle_ticks:
                    self.active = False
            else:
                self._settled = 0
        elif magnitude > self.width_deg:
            self.active = True
            self._settled = 0
        return error_deg if self.active else 0.0
