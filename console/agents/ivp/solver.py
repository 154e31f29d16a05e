"""The IvP solve: argmax over the domain of Σ_q w_q f_q, vectorised over the fleet.

MOOS-IvP searches a tree of interval pieces; on the fixed course × speed grid the exact
answer is simply the best grid point. Two shortcuts keep that cheap:

* every sum-coupled separable objective is folded into one course vector (n, C) and one
  speed vector (n, S) first, so they cost O(C + S) per agent, not O(C·S);
* for an agent whose objectives are *all* sum-coupled separable,
  max_{c,s} [a_c + b_s] = max a + max b, and its grid is never built.

One compiled call (:func:`_solve_rows`) folds the sum-coupled parts into those vectors
and then finds every agent's best point: from the two vectors alone, or on its grid
with the other objectives (grids, max-coupled pairs) added in the order of the terms.
Ties are broken deterministically by the lowest flat index (course-major, index =
c·S + s) on a grid, and by the lowest course, then the lowest speed, without one.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np

from console.agents.ivp.domain import IvPDomain
from console.agents.ivp.objective import Objective
from console.agents.ivp.steer import (
    AIM_FAULTS,
    STEER_COLUMNS,
    Aim,
    _aim_fault,
    _aim_row,
    _steer_course_value,
    _steer_row,
    _steer_speed_value,
)


@dataclass(frozen=True)
class HelmDecision:
    """The best decision of each agent.

    Attributes:
        course: desired course (deg, nautical), (n,).
        speed: desired speed (m/s), (n,).
        course_index: index into ``IvPDomain.courses``, (n,) int.
        speed_index: index into the agent's speed grid, (n,) int.
        utility: Σ_q w_q f_q at the decision, (n,).
    """

    course: np.ndarray
    speed: np.ndarray
    course_index: np.ndarray
    speed_index: np.ndarray
    utility: np.ndarray


class _Term(NamedTuple):
    """One weighted objective (or a steering behaviour's :class:`Aim`) applied to a subset
    of agents (rows None = all n).

    ``weight`` is a (k,) float32 array, one per row of the objective, or a float32
    scalar when every row has the same weight (the helm's priorities).
    """

    objective: Objective | Aim
    rows: np.ndarray | None
    weight: np.ndarray | np.float32


def solve(
    domain: IvPDomain,
    objectives: Sequence[Objective],
    weights: np.ndarray,
    speed_max: np.ndarray,
) -> HelmDecision:
    """Best (course, speed) per agent for Σ_q w_q f_q.

    Args:
        domain: the decision domain.
        objectives: Q objectives, each with n rows.
        weights: w_q per agent, (n, Q), finite.
        speed_max: each agent's maximum speed (m/s), (n,).

    Returns:
        The argmax per agent, ties to the lowest flat index (c·S + s).
    """
    vmax = np.atleast_1d(np.asarray(speed_max, dtype=float))
    n = vmax.shape[0]
    w = np.asarray(weights, dtype=float)
    if w.shape != (n, len(objectives)):
        raise ValueError(f"weights must be (n, Q) = {(n, len(objectives))}, got {w.shape}")
    if not np.all(np.isfinite(w)):
        raise ValueError("weights must be finite")
    terms = []
    for q, obj in enumerate(objectives):
        if obj.n_agents != n:
            raise ValueError(f"objective {q} has {obj.n_agents} rows, expected {n}")
        obj.check_domain(domain)
        terms.append(_Term(obj, None, w[:, q].astype(np.float32)))
    return solve_terms(domain, n, terms, vmax)


class AimError(ValueError):
    """A steering aim's target or speed was not finite; ``term`` is its term's index."""

    def __init__(self, message: str, term: int) -> None:
        super().__init__(message)
        self.term = term


def solve_terms(
    domain: IvPDomain, n: int, terms: Sequence[_Term], speed_max: np.ndarray,
    position: np.ndarray | None = None,
) -> HelmDecision:
    """Solve for n agents given weighted objectives on row subsets (used by the helm).

    The terms go to one compiled call, :func:`_solve_rows`, as tables: per term its
    kind and where its rows start; per row its agent and weight; and the terms' parts
    stacked by kind (steering rows, aim rows, sum-coupled course and speed parts, grids,
    max-coupled pairs), each in term order. ``position`` (m), (n, 2), is needed when a
    term is an :class:`Aim` (the solve completes it with the agent's position).

    Raises:
        AimError: an aim's target or speed is not finite.
    """
    C, S = domain.shape
    T = len(terms)
    kinds = np.empty(T, dtype=np.int64)
    start = np.zeros(T + 1, dtype=np.int64)
    for t, term in enumerate(terms):
        start[t + 1] = start[t] + term.objective.n_agents
    # Every row's agent and weight, filled term by term into arrays made once.
    agents = np.empty(start[T], dtype=np.int64)
    weights = np.empty(start[T], dtype=np.float32)
    steers: list[np.ndarray] = []
    aim_targets: list[np.ndarray] = []
    aim_speeds = np.empty(start[T])  # each aim row's speed (m/s), filled term by term
    aim_terms = np.empty((T, 2))  # each aim term's capture radius (m) and basewidth (deg)
    courses: list[np.ndarray] = []
    speeds: list[np.ndarray] = []
    grids: list[np.ndarray] = []
    max_courses: list[np.ndarray] = []
    max_speeds: list[np.ndarray] = []
    for t, term in enumerate(terms):
        obj = term.objective
        a, b = start[t], start[t + 1]
        agents[a:b] = _every(b - a) if term.rows is None else term.rows
        weights[a:b] = term.weight
        if type(obj) is Aim:
            kinds[t] = _AIM
            aim_targets.append(obj.targets)
            aim_speeds[a:b] = obj.speeds
            aim_terms[t, 0], aim_terms[t, 1] = obj.capture, obj.basewidth
        elif obj.steer is not None:
            kinds[t] = _STEER
            steers.append(obj.steer)
        elif obj.grid is not None:
            kinds[t] = _GRID
            grids.append(obj.grid)
        elif obj.coupling == "max":  # both parts (the Objective checks it)
            assert obj.course is not None and obj.speed is not None
            kinds[t] = _MAX
            max_courses.append(obj.course)
            max_speeds.append(obj.speed)
        else:
            kinds[t] = (_SUM_COURSE if obj.course is not None else 0) + (
                _SUM_SPEED if obj.speed is not None else 0)
            if obj.course is not None:
                courses.append(obj.course)
            if obj.speed is not None:
                speeds.append(obj.speed)
    # The decision's arrays are made here and filled by the kernel (arrays a compiled
    # call returns cost more to hand back than to make).
    course, speed, utility = np.empty(n), np.empty(n), np.empty(n)
    ci, si = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
    if aim_targets and position is None:
        raise ValueError("an Aim term needs the agents' positions")
    fault = _solve_rows(
        n, kinds, start, agents, weights, _stack(steers, (0, STEER_COLUMNS), np.float64),
        _stack(aim_targets, (0, 2), np.float64), aim_speeds, aim_terms,
        _NO_POSITION if position is None else position,
        _stack(courses, (0, C)), _stack(speeds, (0, S)), _stack(grids, (0, C, S)),
        _stack(max_courses, (0, C)), _stack(max_speeds, (0, S)), domain.course_values,
        domain.speed_fractions, np.ascontiguousarray(speed_max, dtype=float),
        course, speed, ci, si, utility)
    if fault:
        raise AimError(AIM_FAULTS[fault % 4], fault // 4 - 1)
    return HelmDecision(course, speed, ci, si, utility)


_NO_POSITION = np.zeros((0, 2))

_SUM_COURSE, _SUM_SPEED, _STEER, _GRID, _MAX, _AIM = 1, 2, 4, 8, 16, 32
"""Kinds of term :func:`_solve_rows` takes: sum-coupled separable with a course part
and/or a speed part (the two flags added), steering rows (:mod:`~console.agents.ivp.
steer`, sum-coupled too), a grid, a max-coupled pair, and aim rows (a steering
behaviour's :class:`Aim`, completed into steering rows there)."""


def _stack(parts: list[np.ndarray], empty: tuple[int, ...], dtype: type = np.float32
           ) -> np.ndarray:
    """The parts one after the other along their first axis, as one contiguous array of
    ``dtype`` (of shape ``empty`` when there are none: one array made per shape and
    dtype, which the kernel only reads)."""
    if not parts:
        return _empty(empty, dtype)
    if len(parts) == 1:
        return np.ascontiguousarray(parts[0], dtype=dtype)
    return np.concatenate(parts).astype(dtype, copy=False)


@functools.cache
def _empty(shape: tuple[int, ...], dtype: type) -> np.ndarray:
    """A zero-length array of this shape and dtype (made once; never written)."""
    return np.zeros(shape, dtype=dtype)


@functools.cache
def _every(n: int) -> np.ndarray:
    """arange(n) as int64 (made once per n; never written)."""
    return np.arange(n, dtype=np.int64)


@numba.njit(cache=True)
def _solve_rows(n: int, kinds: np.ndarray, start: np.ndarray, agent: np.ndarray,
                weight: np.ndarray, steers: np.ndarray, aim_targets: np.ndarray,
                aim_speeds: np.ndarray, aim_terms: np.ndarray,
                position: np.ndarray, courses: np.ndarray,
                speeds: np.ndarray, grids: np.ndarray, max_courses: np.ndarray,
                max_speeds: np.ndarray, course_values: np.ndarray,
                speed_fractions: np.ndarray, speed_max: np.ndarray, course: np.ndarray,
                speed: np.ndarray, ci: np.ndarray, si: np.ndarray, utility: np.ndarray
                ) -> int:
    """Fill ``course`` (deg), ``speed`` (m/s), ``ci`` (course index), ``si`` (speed
    index) and ``utility``, each (n,), with every agent's best point for the terms t,
    rows start[t] … start[t+1] − 1 of ``agent`` and ``weight``, of kind kinds[t].

    Each kind's parts are stacked in term order (``steers`` the steering rows;
    ``aim_targets`` (m) the aim rows' targets, their speeds (m/s) ``aim_speeds[r]`` by
    row r, each aim term t's capture radius and basewidth ``aim_terms[t]``, made
    steering rows with the agent's ``position`` (m) and top speed by
    :func:`~console.agents.ivp.steer._aim_row`; ``courses``/``speeds`` the sum-coupled
    parts, ``grids``, ``max_courses``/``max_speeds`` the max-coupled pairs). First every
    sum-coupled row is added, times its weight, to its agent's course vector a (C,) and
    speed vector b (S,), in term order; a steering row's parts are evaluated there, over
    ``course_values`` and ``speed_fractions``, by the functions
    :func:`~console.agents.ivp.steer._steer_parts` renders them with. Agent i's utility
    at (c, s) is then a_c + b_s plus, for each of its grid or max-coupled rows in term
    order, the weight times grid[c, s] or max(course[c], speed[s]); all in float32, as
    numpy's float32 ops round them (one product, then one sum). Without such rows the
    best point is the first best course with the first best speed, its utility their
    float64 sum; with them, the first maximum of the grid in flat order (c·S + s). The
    speed is speed_max[i] · speed index / (S − 1).

    Returns 0, or 4 · (t + 1) + the fault of term t's first aim row whose target or
    speed is not finite (:func:`~console.agents.ivp.steer._aim_fault`); the outputs are
    then not filled.
    """
    C, S = course_values.shape[0], speed_fractions.shape[0]
    acc_c = np.zeros((n, C), dtype=np.float32)
    acc_s = np.zeros((n, S), dtype=np.float32)
    # The sum-coupled rows, and where each heavy row's part lies in its stack.
    h = 0
    for t in range(kinds.shape[0]):
        if kinds[t] in (_GRID, _MAX):
            h += start[t + 1] - start[t]
    heavy = np.empty(h, dtype=np.int64)  # row of each heavy row
    part = np.empty(h, dtype=np.int64)  # its index in grids or max_*
    is_grid = np.empty(h, dtype=np.bool_)  # a grid (else a max-coupled pair)
    count = np.zeros(n + 1, dtype=np.int64)
    pc = ps = pt = pa = pg = pm = h = 0
    for t in range(kinds.shape[0]):
        kind = kinds[t]
        for r in range(start[t], start[t + 1]):
            i, w = agent[r], weight[r]
            if kind in (_STEER, _AIM):
                if kind == _STEER:
                    want, bw, arrived, vmax, summit = _steer_row(steers, pt)
                    pt += 1
                else:
                    want, bw, arrived, vmax, summit = _aim_row(
                        aim_targets[pa, 0], aim_targets[pa, 1], aim_speeds[r],
                        aim_terms[t, 0], aim_terms[t, 1], position[i, 0], position[i, 1],
                        speed_max[i])
                    fault = _aim_fault(want, summit)
                    if fault:
                        return 4 * (t + 1) + fault
                    pa += 1
                for c in range(C):
                    acc_c[i, c] += _steer_course_value(course_values[c], want, bw, arrived) * w
                for s in range(S):
                    acc_s[i, s] += _steer_speed_value(speed_fractions[s], vmax, summit) * w
                continue
            if kind & _SUM_COURSE:
                for c in range(C):
                    acc_c[i, c] += courses[pc, c] * w
                pc += 1
            if kind & _SUM_SPEED:
                for s in range(S):
                    acc_s[i, s] += speeds[ps, s] * w
                ps += 1
            if kind in (_GRID, _MAX):
                heavy[h], is_grid[h] = r, kind == _GRID
                if kind == _GRID:
                    part[h] = pg
                    pg += 1
                else:
                    part[h] = pm
                    pm += 1
                count[i + 1] += 1
                h += 1
    # Each agent's heavy rows in order (a stable counting sort).
    for i in range(n):
        count[i + 1] += count[i]
    fill = count[:-1].copy()
    mine = np.empty(h, dtype=np.int64)
    for j in range(h):
        i = agent[heavy[j]]
        mine[fill[i]] = j
        fill[i] += 1
    grid = np.empty((C, S), dtype=np.float32)  # every agent's ci, si, utility set below
    for i in range(n):
        a, b = acc_c[i], acc_s[i]
        if count[i] == count[i + 1]:
            c0, s0 = np.argmax(a), np.argmax(b)
            ci[i], si[i] = c0, s0
            utility[i] = np.float64(a[c0]) + np.float64(b[s0])
            continue
        for c in range(C):
            for s in range(S):
                grid[c, s] = a[c] + b[s]
        for jj in range(count[i], count[i + 1]):
            j = mine[jj]
            w, p = weight[heavy[j]], part[j]
            if is_grid[j]:
                for c in range(C):
                    for s in range(S):
                        grid[c, s] += grids[p, c, s] * w
            else:
                for c in range(C):
                    mc = max_courses[p, c]
                    for s in range(S):
                        grid[c, s] += max(mc, max_speeds[p, s]) * w
        flat = np.argmax(grid)
        ci[i], si[i] = flat // S, flat % S
        utility[i] = np.float64(grid.ravel()[flat])
    for i in range(n):
        course[i] = course_values[ci[i]]
        speed[i] = speed_max[i] * np.float64(si[i]) / np.float64(S - 1)
    return 0
