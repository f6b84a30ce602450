"""What a pool test's fit gives: estimates with their 95 % intervals, the fit's record, and the refusal of a log
that cannot give a test's numbers."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple

__all__ = [
    "DEGENERATE_REL_SE",
    "Curve",
    "Estimate",
    "Identified",
    "TestNeeds",
    "estimate",
]

DEGENERATE_REL_SE = 0.25  # a fit's main estimate this uncertain (standard error) is refused, not written


class TestNeeds(ValueError):
    """The log cannot give this test's numbers; the message says what the test needs."""


@dataclass(frozen=True)
class Estimate:
    """A fitted value with its 95 % interval, unit and standard error."""
    value: float
    ci95: tuple[float, float]
    unit: str
    se: float = 0.0  # the standard error the interval came from (0: taken as known)

    def as_dict(self) -> dict[str, Any]:
        """The estimate as `--json` gives it."""
        return {"value": self.value, "ci95": [self.ci95[0], self.ci95[1]], "unit": self.unit}

    def contains(self, x: float) -> bool:
        """`x` lies in the 95 % interval."""
        return self.ci95[0] <= x <= self.ci95[1]


def estimate(value: float, se: float, unit: str, dof: float = math.inf) -> Estimate:
    """An estimate whose interval is Student's t at `dof` degrees of freedom times `se`."""
    q = _t95(dof)
    return Estimate(value, (value - q * se, value + q * se), unit, se)


def _t95(dof: float) -> float:
    from scipy.stats import t

    return float(t.ppf(0.975, max(dof, 2.0))) if math.isfinite(dof) else 1.959964



class Curve(NamedTuple):
    """Model against data, for the plot."""

    label: str
    t_s: Any
    data: Any
    model: Any
    unit: str


@dataclass(frozen=True)
class Identified:
    """One test's fit: its estimates, residual, samples, the curves to plot, notes and warnings."""
    test: str
    estimates: dict[str, Estimate]
    residual_rms: float
    residual_unit: str
    samples: int
    curves: tuple[Curve, ...] = ()
    notes: tuple[str, ...] = field(default_factory=tuple)
    warnings: tuple[str, ...] = field(default_factory=tuple)  # one line each: the fit ran, but look at this

    def as_dict(self) -> dict[str, Any]:
        """The fit as `--json` gives it."""
        return {"test": self.test, "estimates": {k: e.as_dict() for k, e in self.estimates.items()},
                "residual_rms": self.residual_rms, "residual_unit": self.residual_unit, "samples": self.samples,
                "notes": list(self.notes), "warnings": list(self.warnings)}
