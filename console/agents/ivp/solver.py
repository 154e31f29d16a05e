"""The IvP solve: argmax over the domain of Σ_q w_q f_q, vectorised over the fleet.

MOOS-IvP searches a tree of interval pieces; on the fixed course × speed grid the exact
answer is simply the best grid point. Two shortcuts keep that cheap:

* every sum-coupled separable objective is folded into one course vector (n, C) and one
  speed vector (n, S) first, so they cost O(C + S) per agent, not O(C·S);
* for an agent whose objectives are *all* sum-coupled separable,
  max_{c,s} [a_c + b_s] = max a + max b, and its grid is never built.

One compiled pass (:func:`_best_points`) then finds every agent's best point: from the
two vectors alone, or on its grid with the other objectives (grids, max-coupled pairs)
added in the order of the terms. Ties are broken deterministically by the lowest flat
index (course-major, index = c·S + s) on a grid, and by the lowest course, then the
lowest speed, without one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np

from console.agents.ivp.domain import IvPDomain
from console.agents.ivp.objective import Objective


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
    """One weighted objective applied to a subset of agents (rows None = all n).

    ``weight`` is a (k,) float32 array, one per row of the objective, or a float32
    scalar when every row has the same weight (the helm's priorities).
    """

    objective: Objective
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


def _add_rows(acc: np.ndarray, rows: np.ndarray | None, values: np.ndarray) -> None:
    """acc[rows] += values (rows unique), in place."""
    if rows is None:
        acc += values
    elif rows.size <= 4:  # row by row in place: cheaper than a fancy gather and scatter
        for j, r in enumerate(rows.tolist()):
            row = acc[r]
            row += values[j]
    else:
        acc[rows] += values


def _column(weight: np.ndarray | np.float32, ndim: int) -> np.ndarray | np.float32:
    """A term's weight shaped to multiply a (k, ...) part with ``ndim`` dimensions."""
    if weight.ndim == 0:
        return weight
    return weight.reshape((-1,) + (1,) * (ndim - 1))


def solve_terms(
    domain: IvPDomain, n: int, terms: Sequence[_Term], speed_max: np.ndarray
) -> HelmDecision:
    """Solve for n agents given weighted objectives on row subsets (used by the helm).

    The sum-coupled separable parts are accumulated per agent (float32, in term order);
    the other terms are handed, row by row, to :func:`_best_points` with the sums.
    """
    C, S = domain.shape
    course_acc = np.zeros((n, C), dtype=np.float32)
    speed_acc = np.zeros((n, S), dtype=np.float32)
    grids: list[np.ndarray] = []
    pairs: list[tuple[np.ndarray, np.ndarray]] = []
    heavy: list[tuple[np.ndarray, np.ndarray, int]] = []  # (agents, weights, kind)
    for term in terms:
        obj = term.objective
        if obj.grid is None and obj.coupling == "sum":
            w = _column(term.weight, 2)
            if obj.course is not None:
                _add_rows(course_acc, term.rows, obj.course * w)
            if obj.speed is not None:
                _add_rows(speed_acc, term.rows, obj.speed * w)
            continue
        k = obj.n_agents
        agents: np.ndarray = np.arange(n) if term.rows is None else term.rows
        weights: np.ndarray = (np.full(k, term.weight, dtype=np.float32)
                               if term.weight.ndim == 0 else np.asarray(term.weight))
        if obj.grid is not None:
            grids.append(obj.grid)
            heavy.append((agents, weights, _GRID))
        else:  # separable, max-coupled: both parts (the Objective checks it)
            assert obj.course is not None and obj.speed is not None
            pairs.append((obj.course, obj.speed))
            heavy.append((agents, weights, _MAX))
    if heavy:
        h_agent = np.concatenate([a for a, _, _ in heavy]).astype(np.int64, copy=False)
        h_weight = np.concatenate([w for _, w, _ in heavy]).astype(np.float32, copy=False)
        h_kind = np.concatenate([np.full(a.size, kind, dtype=np.int64)
                                 for a, _, kind in heavy])
    else:
        h_agent, h_weight, h_kind = _NO_ROWS, _NO_WEIGHTS, _NO_ROWS
    ci, si, utility = _best_points(
        course_acc, speed_acc, h_agent, h_weight, h_kind,
        _stack(grids, (0, C, S)), _stack([c for c, _ in pairs], (0, C)),
        _stack([v for _, v in pairs], (0, S)))
    return _decision(domain, ci, si, utility, speed_max)


_GRID, _MAX = 0, 1
"""Kinds of the terms :func:`_best_points` adds on a grid: a grid, a max-coupled pair."""
_NO_ROWS = np.zeros(0, dtype=np.int64)
_NO_WEIGHTS = np.zeros(0, dtype=np.float32)


def _stack(parts: list[np.ndarray], empty: tuple[int, ...]) -> np.ndarray:
    """The parts one after the other along their first axis (float32)."""
    if not parts:
        return np.zeros(empty, dtype=np.float32)
    if len(parts) == 1:
        return np.ascontiguousarray(parts[0], dtype=np.float32)
    return np.concatenate(parts).astype(np.float32, copy=False)


@numba.njit(cache=True)
def _best_points(course_acc: np.ndarray, speed_acc: np.ndarray, h_agent: np.ndarray,
                 h_weight: np.ndarray, h_kind: np.ndarray, grids: np.ndarray,
                 max_course: np.ndarray, max_speed: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Course index, speed index and utility of every agent's best point.

    Agent i's utility at (c, s) is a_c + b_s (a = course_acc[i], b = speed_acc[i]) plus,
    for each heavy row h with h_agent[h] = i in order, h_weight[h] times the term's
    value: grids[g][c, s] for a grid (h_kind 0) or max(max_course[m][c],
    max_speed[m][s]) for a max-coupled pair (h_kind 1), g and m counting that kind's
    rows in order; all in float32, as numpy's float32 ops round them. Without heavy
    rows the best point is the first best course with the first best speed, its
    utility their float64 sum; with them, the first maximum of the grid in flat order.
    """
    n, C = course_acc.shape
    S = speed_acc.shape[1]
    ci = np.zeros(n, dtype=np.int64)
    si = np.zeros(n, dtype=np.int64)
    utility = np.zeros(n)
    # Each agent's heavy rows in order (a stable counting sort), and each row's part.
    h = h_agent.shape[0]
    part = np.empty(h, dtype=np.int64)
    seen = np.zeros(2, dtype=np.int64)
    start = np.zeros(n + 1, dtype=np.int64)
    for r in range(h):
        part[r] = seen[h_kind[r]]
        seen[h_kind[r]] += 1
        start[h_agent[r] + 1] += 1
    for i in range(n):
        start[i + 1] += start[i]
    fill = start[:-1].copy()
    rows = np.empty(h, dtype=np.int64)
    for r in range(h):
        rows[fill[h_agent[r]]] = r
        fill[h_agent[r]] += 1
    grid = np.empty((C, S), dtype=np.float32)
    for i in range(n):
        a, b = course_acc[i], speed_acc[i]
        if start[i] == start[i + 1]:
            c0, s0 = np.argmax(a), np.argmax(b)
            ci[i], si[i] = c0, s0
            utility[i] = np.float64(a[c0]) + np.float64(b[s0])
            continue
        for c in range(C):
            for s in range(S):
                grid[c, s] = a[c] + b[s]
        for j in range(start[i], start[i + 1]):
            r = rows[j]
            w, p = h_weight[r], part[r]
            if h_kind[r] == 0:
                for c in range(C):
                    for s in range(S):
                        grid[c, s] += grids[p, c, s] * w
            else:
                for c in range(C):
                    mc = max_course[p, c]
                    for s in range(S):
                        grid[c, s] += max(mc, max_speed[p, s]) * w
        flat = np.argmax(grid)
        ci[i], si[i] = flat // S, flat % S
        utility[i] = np.float64(grid.ravel()[flat])
    return ci, si, utility


def _decision(
    domain: IvPDomain, ci: np.ndarray, si: np.ndarray, utility: np.ndarray,
    speed_max: np.ndarray,
) -> HelmDecision:
    ci = ci.astype(np.int64, copy=False)
    si = si.astype(np.int64, copy=False)
    speed = np.asarray(speed_max, dtype=float) * si / (domain.speed_points - 1)
    return HelmDecision(domain.course_values[ci], speed, ci, si, utility)
