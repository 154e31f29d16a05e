"""What the behaviours share: the steering objective and parameter checks.

Steering is MOOS BHV_Waypoint's pair of ZAIC peaks coupled by sum: course peaked at
the wanted course (linear down to 0 at the opposite course, so every course keeps some
utility and the objective trades well against others) and speed peaked at the wanted
speed (linear down to 0 a full ``speed_max`` away), each 0..50 so the sum is 0..100.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from console.agents.behaviors._geometry import bearing_deg
from console.agents.ivp import HelmContext, Objective
from console.agents.ivp.pieces import _wrap_360, _zaic_peak

HALF = 50.0
"""Course and speed parts each peak at 50 so the coupled sum spans 0..100."""


def steer_course(
    ctx: HelmContext,
    agents: np.ndarray,
    course_deg: np.ndarray | float,
    speed: np.ndarray | float,
    *,
    course_basewidth_deg: float = 180.0,
    arrived: np.ndarray | None = None,
) -> Objective:
    """Course peak at ``course_deg``, speed peak at ``speed``, coupled by sum.

    Args:
        ctx: the helm context (reads rows ``agents`` of speed_max).
        agents: agent indices, (k,).
        course_deg: wanted course (deg), (k,) or scalar, finite.
        speed: wanted speed (m/s), (k,) or scalar, finite; clipped to 0..speed_max.
        course_basewidth_deg: course utility reaches 0 this far from the course (deg), ≥ 0.
        arrived: (k,) bool, agents content to stop: flat course utility, speed peak at 0.
    """
    vmax = ctx.speed_max[agents]
    k = vmax.shape[0]
    bw = float(course_basewidth_deg)
    if not (math.isfinite(bw) and bw >= 0):
        raise ValueError(f"course_basewidth_deg must be finite and ≥ 0, got {bw}")
    stop = (np.zeros(k, dtype=np.bool_) if arrived is None
            else np.ascontiguousarray(arrived, dtype=np.bool_))
    if stop.shape != (k,):
        raise ValueError(f"arrived must be ({k},) bool, got shape {stop.shape}")
    fault, course, spd = _steer_parts(
        ctx.domain.course_values, ctx.domain.speed_fractions, vmax,
        _rows(course_deg, k, "course_deg"), _rows(speed, k, "speed"), bw, stop)
    if fault:
        raise ValueError("course_deg must be finite" if fault == 1 else "speed must be finite")
    # The parts are finite float32 of the domain's shape: no need for the checks.
    return Objective.unchecked(course=course, speed=spd)


def _rows(a: np.ndarray | float, k: int, name: str) -> np.ndarray:
    """A scalar or (k,) parameter as (k,) float64."""
    v = np.asarray(a, dtype=float).reshape(-1)
    if v.size == 1:
        return np.full(k, v[0])
    if v.size != k:
        raise ValueError(f"{name} must be a scalar or ({k},), got {v.size} values")
    return v


@numba.njit(cache=True, error_model="numpy")  # _zaic_peak guards its divisions
def _steer_parts(courses: np.ndarray, fractions: np.ndarray, vmax: np.ndarray,
                 course_deg: np.ndarray, speed: np.ndarray, course_bw: float,
                 arrived: np.ndarray) -> tuple[int, np.ndarray, np.ndarray]:
    """The two ZAIC peaks of :func:`steer_course` for k agents.

    Course row i: ZAIC_PEAK over ``courses`` (deg, wrapping at 360) at course_deg[i],
    no plateau, falling from HALF to 0 over ``course_bw``; HALF everywhere if
    arrived[i]. Speed row i: ZAIC_PEAK over vmax[i]·fractions at speed[i] clipped to
    [0, vmax[i]] (0 if arrived[i]), falling from HALF to 0 over max(vmax[i], 1e-6).
    Returns (0, course (k, C), speed (k, S)) float32, or 1 (a course) or 2 (a speed)
    not finite, and empty parts.
    """
    k, n_c, n_s = vmax.shape[0], courses.shape[0], fractions.shape[0]
    course = np.empty((k, n_c), dtype=np.float32)
    spd = np.empty((k, n_s), dtype=np.float32)
    for i in range(k):
        if not np.isfinite(course_deg[i]):
            return 1, course[:0], spd[:0]
        if not np.isfinite(speed[i]):
            return 2, course[:0], spd[:0]
        if arrived[i]:
            course[i, :] = HALF
            summit = 0.0
        else:
            for j in range(n_c):
                d = abs(_wrap_360(courses[j] - course_deg[i] + 180.0) - 180.0)
                course[i, j] = _zaic_peak(d, 0.0, course_bw, 0.0, 0.0, HALF)
            summit = min(max(speed[i], 0.0), vmax[i])
        bw = max(vmax[i], 1e-6)
        for j in range(n_s):
            spd[i, j] = _zaic_peak(abs(vmax[i] * fractions[j] - summit), 0.0, bw, 0.0, 0.0,
                                   HALF)
    return 0, course, spd


def steer_toward(
    ctx: HelmContext,
    agents: np.ndarray,
    targets: np.ndarray,
    speed: np.ndarray | float,
    *,
    course_basewidth_deg: float = 180.0,
    capture_radius: float | None = None,
) -> Objective:
    """:func:`steer_course` at the bearing from each agent to its target point.

    Args:
        ctx: the helm context (reads rows ``agents`` of position and speed_max).
        agents: agent indices, (k,).
        targets: point to head for (m), (k, 2).
        speed: wanted speed (m/s), (k,) or scalar, ≥ 0; clipped to speed_max.
        course_basewidth_deg: course utility reaches 0 this far from the bearing (deg).
        capture_radius: within this distance (m) of its target an agent stops and has
            no course preference; None: never.
    """
    own = ctx.position[agents]
    arrived = None
    if capture_radius is not None:
        gap = targets - own
        arrived = np.hypot(gap[:, 0], gap[:, 1]) <= capture_radius
    return steer_course(ctx, agents, bearing_deg(own, targets), speed,
                        course_basewidth_deg=course_basewidth_deg, arrived=arrived)


def check_positive(name: str, value: float, *, allow_zero: bool = False) -> float:
    """``value`` as float if finite and > 0 (≥ 0 with allow_zero), else ValueError."""
    v = float(value)
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        bound = "≥ 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be finite and {bound}, got {value}")
    return v


def check_points(points: np.ndarray, name: str) -> np.ndarray:
    """Positions (m) as a finite (K, 2) float array, else ValueError."""
    p = np.asarray(points, dtype=float)
    if p.ndim == 1 and p.shape == (2,):
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] != 2 or not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be finite (K, 2) positions in m, got shape {p.shape}")
    return p
