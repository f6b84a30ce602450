"""The fits' standard errors: batch means of the instrumental-variable scores and of a stretch's mean, and a
prior's Gaussian update."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

__all__ = [
    "BATCH_S",
    "batch_mean",
    "effective_dof",
    "iv_cov",
    "iv_influence",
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
    influence = iv_influence(z, a, e, segments, block)
    return influence.T @ influence, float(len(influence))


def iv_influence(z: Any, a: Any, e: Any, segments: Sequence[slice], block: int, *,
                 leverage_corrected: bool = False) -> Any:
    """Each batch's share of the instrumental-variable estimate's error (one row per batch, `block` samples long
    within each segment): (Z'A)^-1 times the batch's sum of scores. Their outer products sum to iv_cov's.

    `leverage_corrected`: each share scaled by (I - P_b)^(-1/2), P_b = (Z'A)^-1 Z_b'A_b the batch's leverage on
    the estimate: Bell and McCaffrey's bias-reduced linearisation (CR2, 2002) taken in the parameters' space. A
    residual is what the fit left, and where a few batches carry most of the information (a decay's first swings,
    under the random moments that drive its error) the fit takes in a share (1 - P_b) of their error's effect, so
    plain batch means count too little of it: the decay's damping ratio held the independent simulator's truth 16
    times in 20 (seeds 1, 2, 11, 12 missing by 1.2-2.2 times their half-width), 18 with this. The full inverse,
    the delete-one-batch jackknife (CR3, which this is the square root of), held 18 too but widened the intervals
    by half again (the clean draws' from +-0.5-1.0 % to +-1.0-1.6 %); a delete-one-release jackknife and release
    clusters (3 releases) saw no more spread than the batches did."""
    import numpy as np

    za = z.T @ a
    za_inv = np.linalg.inv(za)
    u = z * e[:, None]
    rows: list[Any] = []
    for seg in segments:
        start = seg.start or 0
        n = max(1, (seg.stop - start) // block)
        for k in range(n):
            b = slice(start + k * block, seg.stop if k == n - 1 else start + (k + 1) * block)
            share = za_inv @ u[b].sum(axis=0)
            rows.append(_leverage_scaled(za_inv @ (z[b].T @ a[b]), share) if leverage_corrected else share)
    return np.array(rows)


def _leverage_scaled(leverage: Any, share: Any) -> Any:
    """(I - P)^(-1/2) share, through P's eigenvalues (in [0, 1) for a batch that does not hold all the
    information; a complex pair's parts cancel)."""
    import numpy as np

    lam, vec = np.linalg.eig(leverage)
    rest = 1.0 - lam.astype(complex)
    rest = np.where(rest.real < 1e-6, 1e-6, rest)  # a batch alone fixing a direction: held, not infinite
    return np.real(vec @ (np.linalg.solve(vec, share) / np.sqrt(rest)))


def effective_dof(influence: Any, h: Any, known_var: float = 0.0) -> float:
    """The degrees of freedom of the variance of h'theta that the batches give (Satterthwaite's): (sum s_k + known)^2
    / sum s_k^2 with s_k = (h' row_k)^2, `known_var` a part known without sampling error (a prior's).

    A decay's information is in its first swings, so a few batches carry most of the variance: counting every batch
    took the t quantile of 20 degrees of freedom where the variance had 4-6, and the intervals held the truth less
    often than they said."""
    import numpy as np

    s = (np.asarray(influence) @ np.asarray(h)) ** 2
    total, squares = float(np.sum(s)) + known_var, float(np.sum(s ** 2))
    return total * total / squares if squares > 0 else math.inf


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
