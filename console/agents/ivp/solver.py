"""The IvP solve: argmax over the domain of Σ_q w_q f_q, vectorised over the fleet.

MOOS-IvP searches a tree of interval pieces; on the fixed course × speed grid the exact
answer is simply the best grid point, which numpy finds fastest by brute force over
an accumulated grid. Two shortcuts keep that cheap:

* every sum-coupled separable objective is folded into one course vector (n, C) and one
  speed vector (n, S) first, so they cost O(C + S) per agent, not O(C·S);
* when *all* objectives are sum-coupled separable, max_{c,s} [a_c + b_s] = max a + max b,
  and the grid is never built.

Ties are broken deterministically by the lowest flat index (course-major,
index = c·S + s), which is what ``argmax`` over the flattened grid returns; the
decomposed path returns the same point (lowest c among best courses, then lowest s).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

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

    When every agent has one term at most and each term's objective knows its best
    point (:meth:`Objective.best_points`), the answer is taken from them without any
    array (an agent with no term takes (0, 0) at utility 0, as its grid of zeros
    would give); otherwise the arrays are built (:func:`_solve_arrays`).
    """
    if n == 0 or not terms or len(terms) > n:
        return _solve_arrays(domain, n, terms, speed_max)
    seen = [False] * n
    for term in terms:
        w = term.weight
        if w.ndim != 0 or not 0.0 < float(w) < np.inf or term.objective.grid is not None:
            return _solve_arrays(domain, n, terms, speed_max)
        for r in range(n) if term.rows is None else term.rows.tolist():
            if seen[r]:
                return _solve_arrays(domain, n, terms, speed_max)
            seen[r] = True
    ci = [0] * n
    si = [0] * n
    utility = [0.0] * n
    for term in terms:
        k = term.objective.n_agents
        best = term.objective.best_points(list(range(k)), term.weight)
        if best is None:
            return _solve_arrays(domain, n, terms, speed_max)
        rows = range(n) if term.rows is None else term.rows.tolist()
        for i, (c, s, u) in zip(rows, best, strict=True):
            ci[i], si[i], utility[i] = c, s, u
    return _decision(domain, np.array(ci, dtype=np.int64), np.array(si, dtype=np.int64),
                     np.array(utility), speed_max)


def _solve_arrays(
    domain: IvPDomain, n: int, terms: Sequence[_Term], speed_max: np.ndarray
) -> HelmDecision:
    """:func:`solve_terms` on the accumulated arrays, for every agent."""
    C, S = domain.shape
    course_acc = np.zeros((n, C), dtype=np.float32)
    speed_acc = np.zeros((n, S), dtype=np.float32)
    heavy: list[_Term] = []
    for term in terms:
        obj = term.objective
        if obj.grid is None and obj.coupling == "sum":
            w = _column(term.weight, 2)
            if obj.course is not None:
                _add_rows(course_acc, term.rows, obj.course * w)
            if obj.speed is not None:
                _add_rows(speed_acc, term.rows, obj.speed * w)
        else:
            heavy.append(term)

    if not heavy:
        ci = np.argmax(course_acc, axis=1) if n else np.zeros(0, dtype=np.int64)
        si = np.argmax(speed_acc, axis=1) if n else np.zeros(0, dtype=np.int64)
        ar = np.arange(n)
        utility = course_acc[ar, ci].astype(float) + speed_acc[ar, si].astype(float)
        return _decision(domain, ci, si, utility, speed_max)

    # Only agents with a heavy term need the grid. For the others the grid would be
    # g[c, s] = fl(a_c + b_s) (a = course_acc, b = speed_acc), and its first maximum in
    # flat order is found without it: rounding is monotonic, so row c peaks at
    # fl(a_c + max b), the first row reaching the overall peak holds the first maximum,
    # and within that row it is the first s reaching it. Same point, same value.
    heavy_rows = np.zeros(n, dtype=bool)
    for term in heavy:
        heavy_rows[slice(None) if term.rows is None else term.rows] = True
    if heavy_rows.all():
        ci, si, utility = _grid_argmax(course_acc, speed_acc, heavy, None)
        return _decision(domain, ci, si, utility, speed_max)
    hv = heavy_rows.nonzero()[0]
    lt = (~heavy_rows).nonzero()[0]
    ci = np.empty(n, dtype=np.int64)
    si = np.empty(n, dtype=np.int64)
    utility = np.empty(n)
    slot = np.full(n, -1, dtype=np.int64)
    slot[hv] = np.arange(hv.size)
    ci[hv], si[hv], utility[hv] = _grid_argmax(course_acc[hv], speed_acc[hv], heavy, slot)
    a, b = course_acc[lt], speed_acc[lt]
    peak = a + b.max(axis=1)[:, None]  # (L, C): each row's best sum
    c0 = np.argmax(peak, axis=1)
    ar = np.arange(lt.size)
    ci[lt] = c0
    si[lt] = np.argmax(a[ar, c0][:, None] + b, axis=1)
    utility[lt] = peak[ar, c0]
    return _decision(domain, ci, si, utility, speed_max)


def _grid_argmax(course_acc: np.ndarray, speed_acc: np.ndarray, heavy: Sequence[_Term],
                 slot: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Course index, speed index and utility of the best point of each agent's full grid.

    The grid is course_acc ⊕ speed_acc plus every heavy term; ``slot`` maps the terms'
    rows to rows of these arrays (None: they are the same).
    """
    h, C = course_acc.shape
    S = speed_acc.shape[1]
    grid = np.empty((h, C, S), dtype=np.float32)
    np.add(course_acc[:, :, None], speed_acc[:, None, :], out=grid)
    tmp: np.ndarray | None = None
    for term in heavy:
        obj = term.objective
        k = obj.n_agents
        w = _column(term.weight, 3)
        if tmp is None or tmp.shape[0] < k:
            tmp = np.empty((k, C, S), dtype=np.float32)
        buf = tmp[:k]
        if obj.grid is not None:
            np.multiply(obj.grid, w, out=buf)
        else:  # separable, max-coupled
            np.maximum(obj.course[:, :, None], obj.speed[:, None, :], out=buf)
            buf *= w
        rows = term.rows if slot is None or term.rows is None else slot[term.rows]
        _add_rows(grid, rows, buf)
    flat_grid = grid.reshape(h, C * S)
    flat = np.argmax(flat_grid, axis=1)
    utility = flat_grid[np.arange(h), flat].astype(float)
    ci, si = np.divmod(flat, S)
    return ci, si, utility


def _decision(
    domain: IvPDomain, ci: np.ndarray, si: np.ndarray, utility: np.ndarray,
    speed_max: np.ndarray,
) -> HelmDecision:
    ci = ci.astype(np.int64, copy=False)
    si = si.astype(np.int64, copy=False)
    speed = np.asarray(speed_max, dtype=float) * si / (domain.speed_points - 1)
    return HelmDecision(domain.course_values[ci], speed, ci, si, utility)
