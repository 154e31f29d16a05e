"""What the behaviours share: the steering objective and parameter checks.

Steering is MOOS BHV_Waypoint's pair of ZAIC peaks coupled by sum: course peaked at
the wanted course (linear down to 0 at the opposite course, so every course keeps some
utility and the objective trades well against others) and speed peaked at the wanted
speed (linear down to 0 a full ``speed_max`` away), each 0..50 so the sum is 0..100.
"""

from __future__ import annotations

import numpy as np

from console.agents.behaviors._geometry import bearing_deg
from console.agents.ivp import HelmContext, Objective
from console.agents.ivp.pieces import peak_rows

HALF = 50.0
"""Course and speed parts each peak at 50 so the coupled sum spans 0..100."""

_ZERO, _HALF = np.zeros(1), np.full(1, HALF)  # the peaks' constant parameters, as rows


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
        course_deg: wanted course (deg), (k,) or scalar.
        speed: wanted speed (m/s), (k,) or scalar, ≥ 0; clipped to speed_max.
        course_basewidth_deg: course utility reaches 0 this far from the course (deg).
        arrived: (k,) bool, agents content to stop: flat course utility, speed peak at 0.
    """
    vmax = ctx.speed_max[agents]
    k = vmax.shape[0]
    course_deg = np.asarray(course_deg, dtype=float).reshape(-1)
    course = peak_rows(ctx.domain.course_values[None, :],
                       np.full(k, course_deg[0]) if course_deg.size == 1 else course_deg,
                       _ZERO, np.full(1, float(course_basewidth_deg)), _ZERO, _ZERO, _HALF,
                       wrap=True, summit_name="course_deg")
    summit = np.minimum(np.maximum(np.asarray(speed, dtype=float), 0.0), vmax)  # clip, (k,)
    if arrived is not None:
        course[arrived] = HALF
        summit = np.where(arrived, 0.0, summit)
    # ctx.speed_max is finite and ≥ 0 (HelmContext checks it): the speed grid as-is.
    grid = vmax[:, None] * ctx.domain.speed_fractions[None, :]
    spd = peak_rows(grid, summit, _ZERO, np.maximum(vmax, 1e-6), _ZERO, _ZERO, _HALF,
                    wrap=False, summit_name="speed")
    # The peak kernel refuses non-finite inputs, so both parts are finite float32.
    return Objective.unchecked(course=course, speed=spd)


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
