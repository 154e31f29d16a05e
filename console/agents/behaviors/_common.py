"""What the behaviours share: the steering objective and parameter checks.

Steering is MOOS BHV_Waypoint's pair of ZAIC peaks coupled by sum: course peaked at
the wanted course (linear down to 0 at the opposite course, so every course keeps some
utility and the objective trades well against others) and speed peaked at the wanted
speed (linear down to 0 a full ``speed_max`` away), each 0..50 so the sum is 0..100.
"""

from __future__ import annotations

import abc

import numba
import numpy as np

from console.agents.ivp import Behavior, HelmContext, Objective
from console.agents.ivp.steer import HALF as HALF  # re-exported: the peaks' height
from console.agents.ivp.steer import STEER_COLUMNS, Aim, _set_steer_row, checked_basewidth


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

    A steering objective (:meth:`Objective.steering`): five numbers an agent, evaluated
    by the solver where it adds them (:mod:`console.agents.ivp.steer`).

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
    stop = (_NONE_BOOL if arrived is None
            else np.ascontiguousarray(arrived, dtype=np.bool_))
    if arrived is not None and stop.shape != (k,):
        raise ValueError(f"arrived must be ({k},) bool, got shape {stop.shape}")
    bw = checked_basewidth(course_basewidth_deg)
    # The rows are made here and filled by the kernel (an array a compiled call returns
    # costs more to hand back than to make).
    rows = np.empty((k, STEER_COLUMNS))
    fault = _steer_rows(vmax, _rows(course_deg, k, "course_deg"), _rows(speed, k, "speed"),
                        bw, stop, rows)
    if fault:
        raise ValueError("course_deg must be finite" if fault == 1 else "speed must be finite")
    return Objective.steering(rows, ctx.domain)


def _rows(a: np.ndarray | float, k: int, name: str) -> np.ndarray:
    """A scalar or (k,) parameter as (1,) or (k,) float64."""
    v = np.asarray(a, dtype=float).reshape(-1)
    if v.size != 1 and v.size != k:
        raise ValueError(f"{name} must be a scalar or ({k},), got {v.size} values")
    return v


_NONE_BOOL = np.zeros(0, dtype=np.bool_)


@numba.njit(cache=True)
def _steer_rows(vmax: np.ndarray, course_deg: np.ndarray, speed: np.ndarray,
                course_bw: float, arrived: np.ndarray, rows: np.ndarray) -> int:
    """Fill ``rows`` (k, 5), the steering rows of k agents of top speeds ``vmax`` (m/s),
    (k,), wanting course_deg (one or k values, deg).

    An agent has arrived if arrived[i] (when given, (k,) bool). The summit is speed (one
    or k values, m/s) clipped to [0, vmax[i]], 0 if arrived. Returns 0, or 1 (a course)
    or 2 (a speed) not finite, the rows then partly filled.
    """
    k = vmax.shape[0]
    for i in range(k):
        want = course_deg[0] if course_deg.shape[0] == 1 else course_deg[i]
        stop = arrived.shape[0] > 0 and arrived[i]
        v = speed[0] if speed.shape[0] == 1 else speed[i]
        if not np.isfinite(want):
            return 1
        if not np.isfinite(v):
            return 2
        _set_steer_row(rows, i, want, 0.0 if stop else min(max(v, 0.0), vmax[i]), vmax[i],
                       course_bw, stop)
    return 0


def steer_toward(
    ctx: HelmContext,
    agents: np.ndarray,
    targets: np.ndarray,
    speed: np.ndarray | float,
    *,
    course_basewidth_deg: float = 180.0,
    capture_radius: float | None = None,
) -> Objective:
    """:func:`steer_course` at the bearing from each agent to its target point: the
    objective of an :class:`~console.agents.ivp.steer.Aim` (what a
    :class:`SteeringBehavior` hands the helm instead).

    Args:
        ctx: the helm context (reads rows ``agents`` of position and speed_max).
        agents: agent indices, (k,).
        targets: point to head for (m), (k, 2).
        speed: wanted speed (m/s), (k,) or scalar, ≥ 0; clipped to speed_max.
        course_basewidth_deg: course utility reaches 0 this far from the bearing (deg).
        capture_radius: within this distance (m) of its target an agent stops and has
            no course preference; None: never.
    """
    k = len(agents)
    aim = np.asarray(targets, dtype=float)
    if aim.shape != (k, 2):
        raise ValueError(f"targets must be ({k}, 2) positions in m, got shape {aim.shape}")
    return Aim(aim, speed, capture_radius=capture_radius,
               course_basewidth_deg=course_basewidth_deg).objective(
        ctx.position[agents], ctx.speed_max[agents], ctx.domain)


class SteeringBehavior(Behavior):
    """A behaviour whose objective is to steer toward a point an agent: it hands the
    helm an :class:`~console.agents.ivp.steer.Aim` (:meth:`aim`), five numbers an agent
    that the helm's one compiled solve completes and evaluates, instead of an objective.

    Subclasses implement :meth:`aim`; :meth:`objective` is that aim's steering
    objective (:func:`steer_toward`), for whoever wants one (tests, the inspector).
    """

    steers = True

    @abc.abstractmethod
    def aim(self, ctx: HelmContext, agents: np.ndarray) -> Aim:
        """The aim of the agents ``agents`` (k,), one row each, in order."""

    def objective(self, ctx: HelmContext, agents: np.ndarray) -> Objective:
        """The steering objective of :meth:`aim`."""
        agents = np.asarray(agents, dtype=np.int64)
        return self.aim(ctx, agents).objective(ctx.position[agents], ctx.speed_max[agents],
                                               ctx.domain)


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
