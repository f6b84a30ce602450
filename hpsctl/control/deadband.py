"""Roll-error deadband with hysteresis."""

from __future__ import annotations


class Deadband:
    """Ignore roll errors inside +-`width_deg`; once outside, act until `release_deg`.

    A plain deadband lets the vehicle park on the band's edge and chatter in
    and out of it under a steady disturbance; the release threshold makes the
    controller finish the correction before it lets go.
    """

    def __init__(self, width_deg: float, release_deg: float) -> None:
        if not 0.0 <= release_deg <= width_deg:
            raise ValueError("deadband release must lie between 0 and the deadband width")
        self.width_deg = width_deg
        self.release_deg = release_deg
        self.active = False

    def reset(self) -> None:
        self.active = False

    def __call__(self, error_deg: float) -> float:
        """The error the controller should act on (0 while inside the band)."""
        magnitude = abs(error_deg)
        if self.active:
            if magnitude <= self.release_deg:
                self.active = False
        elif magnitude > self.width_deg:
            self.active = True
        return error_deg if self.active else 0.0
