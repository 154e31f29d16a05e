"""Confidence intervals shared by the tournament tables and the experiment results.

Pure numpy; every interval is 95 % and every resampling is seeded, so a table is the same
each time it is printed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

Z95 = 1.959964
"""The two-sided 95 % normal quantile."""


def wilson(successes: float, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a proportion (fractions in [0, 1])."""
    if n <= 0:
        return (0.0, 1.0)
    p = successes / n
    den = 1.0 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(max(p * (1 - p) / n + z * z / (4 * n * n), 0.0)) / den
    return (max(0.0, mid - half), min(1.0, mid + half))


def bootstrap_mean(x: Sequence[float], *, resamples: int = 2000, seed: int = 0
                   ) -> tuple[float, float]:
    """Seeded percentile-bootstrap 95 % interval of the mean (the mean twice for n = 1)."""
    a = np.asarray(x, dtype=float)
    if a.size == 0:
        return (math.nan, math.nan)
    if a.size == 1:
        return (float(a[0]), float(a[0]))
    rng = np.random.default_rng(seed)
    means = a[rng.integers(0, a.size, size=(resamples, a.size))].mean(axis=1)
    lo, hi = np.percentile(means, [2.5, 97.5])
    return (float(lo), float(hi))


__all__ = ["Z95", "bootstrap_mean", "wilson"]
