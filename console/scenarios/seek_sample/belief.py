"""Each vehicle's grid belief of the bloom field φ, the MVI-style reward and the MDP.

Paper §IX (Searching): every vehicle keeps its own grid of E[φ] and Var[φ] per cell,
initialised at 0.5 and 0.25² and relaxing back toward them as time passes (the field
changes). Its own sensor measures φ ∈ [0, 1] with a fixed noise; a neighbour seen in a
cell without a detection counts as a measurement φ = 0.5 with variance 0.1²; a
broadcast detection counts as φ = 1. Measurements are fused as independent Gaussians
(information form), so several in one cell in one update combine exactly.

The search value of a cell builds on a maximum-value-information style reward (after
Flaspohler et al. 2019): the expected exceedance E[(φ − τ)⁺] of a level τ under
N(E[φ], Var[φ]), which grows with both the mean and the uncertainty. Searching uses the
part of it the mean does not already show (:func:`search_reward`), so that searchers
look for blooms nobody has found rather than circle the known ones. An MDP over the
grid cells of one's own (discrete) Voronoi region with 8-connected moves and a fixed
tree depth turns the reward into the value of the best short path from each cell.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr

_SQRT_2PI = math.sqrt(2.0 * math.pi)
_MOVES = tuple((dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0))


@dataclass(frozen=True)
class BeliefParams:
    """How a belief grid starts, forgets and fuses measurements.

    Attributes:
        prior_mean: E[φ] of a cell nobody knows anything about (and its start value).
        prior_var: Var[φ] of such a cell (and the most uncertain a cell gets).
        relax_s: time constant (s) of the relaxation back to the prior.
        sensor_var: variance of one's own measurement of φ.
        neighbour_mean: the φ a neighbour's cell counts as when it reports no detection.
        neighbour_var: that pseudo-measurement's variance.
        detection_var: variance of a broadcast detection (φ = 1).
    """

    prior_mean: float = 0.5
    prior_var: float = 0.25 ** 2
    relax_s: float = 600.0
    sensor_var: float = 0.1 ** 2
    neighbour_mean: float = 0.5
    neighbour_var: float = 0.1 ** 2
    detection_var: float = 0.05 ** 2

    def __post_init__(self) -> None:
        for name in ("prior_var", "relax_s", "sensor_var", "neighbour_var", "detection_var"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be finite and > 0, got {v}")
        for name in ("prior_mean", "neighbour_mean"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 1.0):
                raise ValueError(f"{name} must be in [0, 1], got {v}")


class BeliefGrid:
    """E[φ] and Var[φ] per agent, zone and grid cell: arrays (N, Z, ny, nx).

    Agent i's rows are its own belief; nothing here reads another agent's rows.
    """

    def __init__(self, n_agents: int, n_zones: int, shape: tuple[int, int],
                 params: BeliefParams | None = None) -> None:
        if n_agents < 1 or n_zones < 1 or min(shape) < 1:
            raise ValueError(f"need n_agents, n_zones ≥ 1 and a non-empty shape, got "
                             f"{n_agents}, {n_zones}, {shape}")
        self.params = BeliefParams() if params is None else params
        self.shape = (int(shape[0]), int(shape[1]))
        full = (int(n_agents), int(n_zones), *self.shape)
        self.mean = np.full(full, self.params.prior_mean)
        self.var = np.full(full, self.params.prior_var)

    def relax(self, dt: float) -> None:
        """Let every cell forget for ``dt`` seconds: exponentially back to the prior."""
        if not (math.isfinite(dt) and dt >= 0):
            raise ValueError(f"dt must be finite and ≥ 0 s, got {dt}")
        p = self.params
        k = math.exp(-dt / p.relax_s)
        self.mean = p.prior_mean + (self.mean - p.prior_mean) * k
        self.var = p.prior_var + (self.var - p.prior_var) * k

    def observe(self, agent: np.ndarray, zone: np.ndarray, row: np.ndarray, col: np.ndarray,
                value: np.ndarray, var: np.ndarray | float) -> None:
        """Fuse measurements (value ± √var) into agent ``agent``'s cells; off-grid ones drop.

        All arrays are (M,) (var may be a scalar); repeated cells combine as independent
        Gaussian measurements.
        """
        agent, zone, row, col = (np.asarray(a, dtype=np.int64).ravel()
                                 for a in (agent, zone, row, col))
        value = np.asarray(value, dtype=float).ravel()
        var = np.broadcast_to(np.asarray(var, dtype=float), value.shape)
        if not (agent.shape == zone.shape == row.shape == col.shape == value.shape):
            raise ValueError("agent, zone, row, col and value must have the same length")
        if np.any(var <= 0) or not np.all(np.isfinite(value)):
            raise ValueError("measurement variances must be > 0 and values finite")
        n, nz, ny, nx = self.mean.shape
        ok = ((agent >= 0) & (agent < n) & (zone >= 0) & (zone < nz) & (row >= 0)
              & (row < ny) & (col >= 0) & (col < nx))
        if not ok.any():
            return
        idx = np.ravel_multi_index((agent[ok], zone[ok], row[ok], col[ok]), self.mean.shape)
        prec = np.zeros(self.mean.size)
        wsum = np.zeros(self.mean.size)
        np.add.at(prec, idx, 1.0 / var[ok])
        np.add.at(wsum, idx, value[ok] / var[ok])
        hit = np.unique(idx)
        m, v = self.mean.reshape(-1), self.var.reshape(-1)
        new_prec = 1.0 / v[hit] + prec[hit]
        m[hit] = (m[hit] / v[hit] + wsum[hit]) / new_prec
        v[hit] = 1.0 / new_prec


def mvi_reward(mean: np.ndarray, var: np.ndarray, level: float) -> np.ndarray:
    """E[(φ − level)⁺] for φ ~ N(mean, var): high for high mean or high uncertainty."""
    sd = np.sqrt(np.maximum(var, 1e-12))
    z = (mean - level) / sd
    return sd * (z * ndtr(z) + np.exp(-0.5 * z * z) / _SQRT_2PI)


def search_reward(mean: np.ndarray, var: np.ndarray, level: float) -> np.ndarray:
    """What searching a cell can still reveal: E[(φ − level)⁺] − (E[φ] − level)⁺ ≥ 0.

    The MVI-style exceedance minus the part the mean already shows. It grows with the
    uncertainty and with the mean up to ``level``, and vanishes for a cell known to be
    in a bloom (E[φ] ≈ 1, small variance): a found bloom is the samplers' work, and
    a searcher drawn back to it finds nothing new.
    """
    return mvi_reward(mean, var, level) - np.maximum(np.asarray(mean, dtype=float) - level,
                                                     0.0)


def mdp_value(reward: np.ndarray, mask: np.ndarray, depth: int,
              discount: float = 0.9) -> np.ndarray:
    """Value of the best path of ``depth`` 8-connected moves from each cell, inside ``mask``.

    Finite-horizon dynamic programming, V₀ = r, V_{k+1}(s) = r(s) + discount ·
    max_{s' ∈ N₈(s) ∩ mask} V_k(s'); cells outside ``mask`` are worth 0 and are never
    entered. ``reward`` and ``mask`` are (..., ny, nx) (a batch of grids); returns the same
    shape. A cell with no neighbour inside the mask is worth its own reward.
    """
    if int(depth) != depth or depth < 0:
        raise ValueError(f"depth must be an integer ≥ 0, got {depth}")
    if not 0.0 <= discount <= 1.0:
        raise ValueError(f"discount must be in [0, 1], got {discount}")
    mask = np.broadcast_to(mask, np.broadcast_shapes(np.shape(mask), np.shape(reward)))
    r = np.where(mask, reward, 0.0)
    V = r.copy()
    ny, nx = V.shape[-2:]
    pad = np.full((*V.shape[:-2], ny + 2, nx + 2), -np.inf)
    best = np.empty(V.shape)
    for _ in range(int(depth)):
        pad[..., 1:-1, 1:-1] = np.where(mask, V, -np.inf)
        best.fill(-np.inf)
        for dr, dc in _MOVES:
            np.maximum(best, pad[..., 1 + dr: 1 + dr + ny, 1 + dc: 1 + dc + nx], out=best)
        V = np.where(mask, r + discount * np.where(np.isfinite(best), best, 0.0), 0.0)
    return V


def voronoi_labels(points: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Index of the nearest point to each grid-cell centre, (ny, nx) int (first on ties)."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(p) == 0:
        raise ValueError("voronoi_labels needs at least one point")
    d2 = ((xs[None, None, :] - p[:, 0, None, None]) ** 2
          + (ys[None, :, None] - p[:, 1, None, None]) ** 2)
    return np.argmin(d2, axis=0)


def best_discounted(V: np.ndarray, mask: np.ndarray, points: np.ndarray, xs: np.ndarray,
                    ys: np.ndarray, scale_m: float) -> np.ndarray:
    """For each grid k of the batch, max over its mask of V / (1 + distance / scale), (K,).

    ``V`` and ``mask`` are (K, ny, nx); ``points`` (K, 2) the agent each grid belongs to.
    An empty mask gives 0.
    """
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    dist = np.sqrt((xs[None, None, :] - p[:, 0, None, None]) ** 2
                   + (ys[None, :, None] - p[:, 1, None, None]) ** 2)
    val = np.where(mask, V / (1.0 + dist / scale_m), -np.inf)
    out = val.reshape(len(p), -1).max(axis=1, initial=-np.inf)
    return np.where(np.isfinite(out), out, 0.0)


__all__ = ["BeliefGrid", "BeliefParams", "best_discounted", "mdp_value", "mvi_reward",
           "search_reward", "voronoi_labels"]
