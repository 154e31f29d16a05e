"""Piecewise-linear utility functions and the ZAIC-style builders behaviours use.

MOOS-IvP behaviours describe their wishes with a few shapes (the ZAIC tools): a *peak*
around a preferred value, and *HEQ*/*LEQ* ramps that prefer values at or above
(below) a threshold. The builders here evaluate those shapes directly on the domain
grid for a whole batch of agents at once; :class:`PiecewiseLinear` is the general 1-D
function they are special cases of (used to check them and for custom shapes).
"""

from __future__ import annotations

from collections.abc import Callable

import numba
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


@numba.njit(cache=True, error_model="numpy")  # divisions are guarded
def _zaic_peak(d: float, pw: float, bw: float, sd: float, lo: float, hi: float) -> float:
    """ZAIC_PEAK at the distance d ≥ 0 from the summit (see :func:`course_peak`)."""
    if d <= pw:
        # Inside the peak: hi at the summit, falling by sd at ±pw; with pw 0 there is
        # no plateau to drop across, so sd is moot.
        return hi - sd * (d / pw if pw > 0 else 0.0)
    if d <= pw + bw:
        edge = hi - sd if pw > 0 else hi
        return edge - (edge - lo) * ((d - pw) / bw if bw > 0 else 1.0)
    return lo


@numba.njit(cache=True)
def _finite(a: np.ndarray) -> bool:
    return np.isfinite(a).all()


@numba.njit(cache=True)
def _negative(a: np.ndarray) -> bool:
    return (a < 0).any()


@numba.njit(cache=True, error_model="numpy")  # divisions are guarded
def _peak_rows(values: np.ndarray, summit: np.ndarray, wrap: bool, pw: np.ndarray,
               bw: np.ndarray, sd: np.ndarray, lo: np.ndarray, hi: np.ndarray
               ) -> tuple[int, np.ndarray]:
    """out[i, k] = ZAIC_PEAK of values[i, k] around summit[i], wrapping at 360 if ``wrap``.

    Every input has n rows or one row shared by all (values (·, K), the others (·,)).
    Returns (0, out (n, K) float32), or the position + 1 in ``_PEAK_ERRORS`` of the
    first fault found and an empty array.
    """
    none = np.empty((0, values.shape[1]), dtype=np.float32)
    n = max(values.shape[0], summit.shape[0], pw.shape[0], bw.shape[0], sd.shape[0],
            lo.shape[0], hi.shape[0])
    for rows in (values.shape[0], summit.shape[0], pw.shape[0], bw.shape[0], sd.shape[0],
                 lo.shape[0], hi.shape[0]):
        if rows != 1 and rows != n:
            return 6, none
    if not _finite(summit):
        return 1, none
    if not (_finite(pw) and _finite(bw) and _finite(sd) and _finite(lo) and _finite(hi)):
        return 2, none
    if _negative(pw) or _negative(bw) or _negative(sd):
        return 3, none
    m = max(lo.shape[0], hi.shape[0], sd.shape[0])
    for i in range(m):
        top, bottom = hi[min(i, hi.shape[0] - 1)], lo[min(i, lo.shape[0] - 1)]
        if bottom > top:
            return 4, none
        if sd[min(i, sd.shape[0] - 1)] > top - bottom:
            return 5, none
    k_points = values.shape[1]
    out = np.empty((n, k_points), dtype=np.float32)
    for i in range(n):
        row = values[min(i, values.shape[0] - 1)]
        s = summit[min(i, summit.shape[0] - 1)]
        p, b = pw[min(i, pw.shape[0] - 1)], bw[min(i, bw.shape[0] - 1)]
        delta = sd[min(i, sd.shape[0] - 1)]
        bottom, top = lo[min(i, lo.shape[0] - 1)], hi[min(i, hi.shape[0] - 1)]
        for k in range(k_points):
            d = abs(_wrap_360(row[k] - s + 180.0) - 180.0) if wrap else abs(row[k] - s)
            out[i, k] = _zaic_peak(d, p, b, delta, bottom, top)
    return 0, out


@numba.njit(cache=True, error_model="numpy")  # divisions are guarded
def _wrap_360(x: float) -> float:
    """x mod 360 as Python's % gives it, without the division for x in [−360, 720)."""
    if 0.0 <= x < 360.0:
        return x
    if 360.0 <= x < 720.0:
        return x - 360.0  # exact, as fmod is
    if -360.0 <= x < 0.0:
        return x + 360.0  # fmod(x, 360) is x itself; % then adds 360 once
    return x % 360.0


_PEAK_ERRORS = ("{summit} must be finite", "peakwidth, basewidth, summitdelta, minutil and "
                "maxutil must be finite", "peakwidth, basewidth and summitdelta must be ≥ 0",
                "minutil must be ≤ maxutil", "summitdelta must be ≤ maxutil − minutil",
                "{summit} and the peak parameters must be scalars or agree on the number of "
                "agents")


def _peak(values: np.ndarray, summit: ArrayLike, summit_name: str, wrap: bool,
          params: tuple[ArrayLike, ...]) -> np.ndarray:
    """ZAIC_PEAK of (n or 1, K) ``values`` around the summits, (n, K) float32 (n: broadcast)."""
    cols = [_row(a, name) for a, name in zip((summit, *params), (summit_name, *_PEAK_NAMES),
                                             strict=True)]
    return peak_rows(values, *cols, wrap=wrap, summit_name=summit_name)


def peak_rows(values: np.ndarray, summit: np.ndarray, peakwidth: np.ndarray,
              basewidth: np.ndarray, summitdelta: np.ndarray, minutil: np.ndarray,
              maxutil: np.ndarray, *, wrap: bool, summit_name: str = "summit") -> np.ndarray:
    """ZAIC_PEAK rows from parameters already shaped as float arrays (the builders' core).

    Args:
        values: the domain values, (n or 1, K) float64.
        summit, peakwidth, basewidth, summitdelta, minutil, maxutil: (n,) or (1,) float64
            each, as in :func:`course_peak`.
        wrap: distances wrap at 360 (courses).
        summit_name: what to call the summit in an error.

    Returns:
        (n, K) float32.
    """
    fault, out = _peak_rows(values, summit, wrap, peakwidth, basewidth, summitdelta, minutil,
                            maxutil)
    if fault:
        raise ValueError(_PEAK_ERRORS[fault - 1].format(summit=summit_name))
    return out


_PEAK_NAMES = ("peakwidth", "basewidth", "summitdelta", "minutil", "maxutil")


def _row(a: ArrayLike, name: str) -> np.ndarray:
    """A parameter as a (n,) or (1,) float array."""
    arr = np.asarray(a, dtype=float)
    if arr.ndim > 1:
        raise ValueError(f"{name} must be a scalar or (n,), got shape {arr.shape}")
    return arr.reshape(-1)


def course_peak(domain: IvPDomain, summit_deg: ArrayLike, *, peakwidth: ArrayLike,
                basewidth: ArrayLike, summitdelta: ArrayLike = 0.0, minutil: ArrayLike = 0.0,
                maxutil: ArrayLike = 100.0) -> np.ndarray:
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
    return _peak(domain.course_values[None, :], summit_deg, "summit_deg", True,
                 (peakwidth, basewidth, summitdelta, minutil, maxutil))


def speed_peak(speed_grid: np.ndarray, summit: ArrayLike, *, peakwidth: ArrayLike,
               basewidth: ArrayLike, summitdelta: ArrayLike = 0.0, minutil: ArrayLike = 0.0,
               maxutil: ArrayLike = 100.0) -> np.ndarray:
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
    return _peak(v, summit, "summit", False, (peakwidth, basewidth, summitdelta, minutil,
                                               maxutil))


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


def heq(values: np.ndarray, summit: ArrayLike, *, basewidth: ArrayLike,
        minutil: ArrayLike = 0.0, maxutil: ArrayLike = 100.0) -> np.ndarray:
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


def leq(values: np.ndarray, summit: ArrayLike, *, basewidth: ArrayLike,
        minutil: ArrayLike = 0.0, maxutil: ArrayLike = 100.0) -> np.ndarray:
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
