"""Piecewise-linear utility functions and the ZAIC-style builders behaviours use.

MOOS-IvP behaviours describe their wishes with a few shapes (the ZAIC tools): a *peak*
around a preferred value, and *HEQ*/*LEQ* ramps that prefer values at or above
(below) a threshold. The builders here evaluate those shapes directly on the domain
grid for a whole batch of agents at once; :class:`PiecewiseLinear` is the general 1-D
function they are special cases of (used to check them and for custom shapes).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from console.agents.ivp.domain import IvPDomain
from console.agents.ivp.objective import Objective

ArrayLike = float | np.ndarray


class PiecewiseLinear:
    """A 1-D piecewise-linear function.

    Linear between breakpoints and constant beyond the first and last one, or, with
    ``period``, periodic (e.g. 360 for courses in degrees: the segment from the last
    breakpoint wraps to the first one plus the period).

    Args:
        breakpoints: strictly increasing x values, (K,), K ≥ 1. With a period they
            must span less than one period.
        values: function values at the breakpoints, (K,).
        period: wrap x modulo this, or None for no wrap.
    """

    def __init__(
        self, breakpoints: np.ndarray, values: np.ndarray, period: float | None = None
    ) -> None:
        x = np.asarray(breakpoints, dtype=float).ravel()
        y = np.asarray(values, dtype=float).ravel()
        if x.size == 0 or x.shape != y.shape:
            raise ValueError(
                f"breakpoints and values must be non-empty and the same length, "
                f"got {x.size} and {y.size}"
            )
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
            raise ValueError("breakpoints and values must be finite")
        if np.any(np.diff(x) <= 0):
            raise ValueError("breakpoints must be strictly increasing")
        if period is not None:
            if not period > 0:
                raise ValueError(f"period must be > 0, got {period}")
            if x[-1] - x[0] >= period:
                raise ValueError("periodic breakpoints must span less than one period")
        self.breakpoints = x
        self.values = y
        self.period = period

    def __call__(self, x: ArrayLike) -> np.ndarray:
        """Evaluate at ``x`` (any shape); returns float64 of the same shape."""
        xa = np.asarray(x, dtype=float)
        if self.period is None:
            return np.interp(xa, self.breakpoints, self.values)
        return np.interp(xa, self.breakpoints, self.values, period=self.period)


def _col(a: ArrayLike, name: str) -> np.ndarray:
    """A parameter as a column (n, 1) or (1, 1) so it broadcasts over the domain axis."""
    arr = np.asarray(a, dtype=float)
    if arr.ndim > 1:
        raise ValueError(f"{name} must be a scalar or (n,), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return arr.reshape(-1, 1)


def _nonneg(a: np.ndarray, name: str) -> None:
    if np.any(a < 0):
        raise ValueError(f"{name} must be ≥ 0")


def _peak_of_distance(
    d: np.ndarray,
    peakwidth: np.ndarray,
    basewidth: np.ndarray,
    summitdelta: np.ndarray,
    minutil: np.ndarray,
    maxutil: np.ndarray,
) -> np.ndarray:
    """ZAIC_PEAK as a function of the distance d ≥ 0 from the summit."""
    # Inside the peak: maxutil at the summit, falling by summitdelta at ±peakwidth.
    # With peakwidth 0 there is no plateau to drop across, so summitdelta is moot.
    edge = np.where(peakwidth > 0, maxutil - summitdelta, maxutil)
    with np.errstate(divide="ignore", invalid="ignore"):
        in_peak = maxutil - summitdelta * np.where(peakwidth > 0, d / peakwidth, 0.0)
        ramp = edge - (edge - minutil) * np.where(
            basewidth > 0, (d - peakwidth) / basewidth, 1.0
        )
    u = np.where(d <= peakwidth, in_peak, np.where(d <= peakwidth + basewidth, ramp, minutil))
    return u


def _peak_params(
    peakwidth: ArrayLike, basewidth: ArrayLike, summitdelta: ArrayLike,
    minutil: ArrayLike, maxutil: ArrayLike,
) -> tuple[np.ndarray, ...]:
    """Validated ZAIC_PEAK parameters as broadcastable columns."""
    pw, bw = _col(peakwidth, "peakwidth"), _col(basewidth, "basewidth")
    sd, lo = _col(summitdelta, "summitdelta"), _col(minutil, "minutil")
    hi = _col(maxutil, "maxutil")
    _nonneg(pw, "peakwidth")
    _nonneg(bw, "basewidth")
    _nonneg(sd, "summitdelta")
    if np.any(lo > hi):
        raise ValueError("minutil must be ≤ maxutil")
    if np.any(sd > hi - lo):
        raise ValueError("summitdelta must be ≤ maxutil − minutil")
    return pw, bw, sd, lo, hi


def course_peak(
    domain: IvPDomain,
    summit_deg: ArrayLike,
    *,
    peakwidth: ArrayLike,
    basewidth: ArrayLike,
    summitdelta: ArrayLike = 0.0,
    minutil: ArrayLike = 0.0,
    maxutil: ArrayLike = 100.0,
) -> np.ndarray:
    """ZAIC_PEAK over course, wrapping at 360°, for n agents.

    Utility is ``maxutil`` at the summit, falls linearly to ``maxutil − summitdelta`` at
    ±peakwidth, then linearly to ``minutil`` at ±(peakwidth + basewidth), and is
    ``minutil`` beyond. Distances are angular (the short way round).

    Args:
        domain: the decision domain.
        summit_deg: preferred course of each agent (deg), (n,) or scalar.
        peakwidth: half-width of the peak (deg), ≥ 0.
        basewidth: width of the ramp beyond the peak (deg), ≥ 0.
        summitdelta: utility drop across the peak.
        minutil: utility far from the summit.
        maxutil: utility at the summit.

    Returns:
        (n, C) float32 (n = 1 when every argument is a scalar).
    """
    summit = _col(summit_deg, "summit_deg")
    pw, bw, sd, lo, hi = _peak_params(peakwidth, basewidth, summitdelta, minutil, maxutil)
    d = np.abs(np.mod(domain.courses[None, :] - summit + 180.0, 360.0) - 180.0)
    return _peak_of_distance(d, pw, bw, sd, lo, hi).astype(np.float32)


def speed_peak(
    speed_grid: np.ndarray,
    summit: ArrayLike,
    *,
    peakwidth: ArrayLike,
    basewidth: ArrayLike,
    summitdelta: ArrayLike = 0.0,
    minutil: ArrayLike = 0.0,
    maxutil: ArrayLike = 100.0,
) -> np.ndarray:
    """ZAIC_PEAK over speed (no wrap), for n agents.

    Args:
        speed_grid: each agent's speed values (m/s), (n, S), from ``IvPDomain.speed_grid``.
        summit: preferred speed (m/s), (n,) or scalar.
        peakwidth: half-width of the peak (m/s), ≥ 0.
        basewidth: width of the ramp beyond the peak (m/s), ≥ 0.
        summitdelta, minutil, maxutil: as in :func:`course_peak`.

    Returns:
        (n, S) float32.
    """
    v = np.asarray(speed_grid, dtype=float)
    if v.ndim != 2:
        raise ValueError(f"speed_grid must be (n, S), got shape {v.shape}")
    summit_c = _col(summit, "summit")
    pw, bw, sd, lo, hi = _peak_params(peakwidth, basewidth, summitdelta, minutil, maxutil)
    d = np.abs(v - summit_c)
    return _peak_of_distance(d, pw, bw, sd, lo, hi).astype(np.float32)


def _ramp(
    values: np.ndarray, summit: ArrayLike, basewidth: ArrayLike, minutil: ArrayLike,
    maxutil: ArrayLike, sign: float,
) -> np.ndarray:
    v = np.asarray(values, dtype=float)
    if v.ndim not in (1, 2):
        raise ValueError(f"values must be (K,) or (n, K), got shape {v.shape}")
    s, bw = _col(summit, "summit"), _col(basewidth, "basewidth")
    lo, hi = _col(minutil, "minutil"), _col(maxutil, "maxutil")
    _nonneg(bw, "basewidth")
    if np.any(lo > hi):
        raise ValueError("minutil must be ≤ maxutil")
    # Distance on the wrong side of the summit; 0 on the preferred side.
    short = np.maximum(sign * (s - v), 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = np.where(bw > 0, short / bw, np.where(short > 0, 1.0, 0.0))
    return (hi - (hi - lo) * np.minimum(frac, 1.0)).astype(np.float32)


def heq(
    values: np.ndarray,
    summit: ArrayLike,
    *,
    basewidth: ArrayLike,
    minutil: ArrayLike = 0.0,
    maxutil: ArrayLike = 100.0,
) -> np.ndarray:
    """ZAIC_HEQ: ``maxutil`` at or above the summit, down to ``minutil`` over basewidth below.

    Args:
        values: domain values, (K,) shared or (n, K) per agent (e.g. a speed grid, m/s).
        summit: threshold, (n,) or scalar, in the units of ``values``.
        basewidth: ramp width below the summit, ≥ 0 (0 is a step).
        minutil, maxutil: utility bounds.

    Returns:
        (n, K) float32.
    """
    return _ramp(values, summit, basewidth, minutil, maxutil, +1.0)


def leq(
    values: np.ndarray,
    summit: ArrayLike,
    *,
    basewidth: ArrayLike,
    minutil: ArrayLike = 0.0,
    maxutil: ArrayLike = 100.0,
) -> np.ndarray:
    """ZAIC_LEQ: ``maxutil`` at or below the summit, down to ``minutil`` over basewidth above.

    Arguments and result as in :func:`heq`.
    """
    return _ramp(values, summit, basewidth, minutil, maxutil, -1.0)


GridFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""fn(course_deg (C,), speed (n, S)) -> utilities (n, C, S)."""


def reflect(fn: GridFn, domain: IvPDomain, speed_max: np.ndarray) -> Objective:
    """Sample an arbitrary vectorised utility function on the domain (MOOS "reflector").

    Args:
        fn: fn(course_deg (C,), speed (n, S)) -> (n, C, S) utilities.
        domain: the decision domain.
        speed_max: each agent's maximum speed (m/s), (n,).

    Returns:
        A grid objective.
    """
    speeds = domain.speed_grid(speed_max)
    grid = np.asarray(fn(domain.courses, speeds))
    expected = (speeds.shape[0], *domain.shape)
    if grid.shape != expected:
        raise ValueError(f"reflected function returned shape {grid.shape}, expected {expected}")
    return Objective.of_grid(grid)
