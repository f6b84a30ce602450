"""The fits' standard errors: batch means of the instrumental-variable scores and of a stretch's mean, and a
prior's Gaussian update."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

__all__ = [
    "BATCH_S",
    "batch_mean",
    "iv_cov",
    "with_prior",
]

BATCH_S = 2.0  # batch means this long for the standard errors: several times the random moment's correlation


def iv_cov(z: Any, a: Any, e: Any, segments: Sequence[slice], block: int) -> tuple[Any, float]:
    """The instrumental-variable estimate's covariance from batch means of its scores (each `block` samples
    long); and the number of batches, for the t quantile.

    The random moment on the hull is slow and the residual's variance is mostly the fast noise of the
    differentiated rate, so a Newey-West window chosen from the residual's own correlation is too short for
    the slow part, which is what moves the estimate: its intervals held the truth half as often as they
    said. Batches longer than the moment's correlation are independent whatever its spectrum."""
    import numpy as np

    za_inv = np.linalg.inv(z.T @ a)
    u = z * e[:, None]
    s = np.zeros((z.shape[1], z.shape[1]))
    batches = 0
    for seg in segments:
        us = u[seg]
        n = max(1, len(us) // block)
        for k in range(n):
            g = us[k * block: len(us) if k == n - 1 else (k + 1) * block].sum(axis=0)
            s += np.outer(g, g)
        batches += n
    return za_inv @ s @ za_inv.T, float(batches)



def with_prior(theta: Any, cov: Any, k: int, mean: float, sd: float, scale: float) -> tuple[Any, Any]:
    """The estimate conditioned on a prior of parameter k (mean +- sd, in the units that `scale` turns into
    theta's): the Gaussian update of (theta, cov) by one more observation, mean * scale = theta[k] + error."""
    import numpy as np

    h = np.zeros(len(theta))
    h[k] = 1.0
    gain = cov @ h / (float(h @ cov @ h) + (sd * scale) ** 2)
    return theta + gain * (mean * scale - float(theta[k])), cov - np.outer(gain, h @ cov)



def batch_mean(x: Any, dt: float) -> tuple[float, float]:
    """A stretch's mean and its standard error from batch means BATCH_S long (the spread where it is too short
    for two batches)."""
    import numpy as np

    size = max(1, int(BATCH_S / dt))
    n = len(x) // size
    if n < 2:
        return float(np.mean(x)), float(np.std(x))
    means = x[: n * size].reshape(n, size).mean(axis=1)
    return float(np.mean(x)), float(np.std(means, ddof=1) / math.sqrt(n))
