"""Where a searcher goes, and what its search is worth to the team (all local).

Agent i partitions its zone's belief cells among itself and the searchers it hears
(a discrete Voronoi partition), values each region's cells with the MVI-reward MDP of
:mod:`.belief`, and heads for the best cell of its own region that keeps its local
minimum-spanning-tree links (Li et al. 2003) within reach.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse.csgraph import minimum_spanning_tree

from console.scenarios.seek_sample.belief import best_discounted, mdp_value, voronoi_labels


def local_mst_neighbours(own: np.ndarray, nbrs: np.ndarray) -> np.ndarray:
    """Positions of own neighbours in the Euclidean MST of {own} ∪ nbrs, (k, 2) m."""
    nb = np.asarray(nbrs, dtype=float).reshape(-1, 2)
    if len(nb) <= 1:
        return nb
    P = np.vstack([np.asarray(own, dtype=float).reshape(1, 2), nb])
    D = np.hypot(P[:, None, 0] - P[None, :, 0], P[:, None, 1] - P[None, :, 1])
    T = minimum_spanning_tree(D + 1e-9).toarray()  # +ε: coincident boats stay an edge
    linked = (T[0, 1:] > 0) | (T[1:, 0] > 0)
    return nb[linked]


def team_search_value(reward: np.ndarray, P: np.ndarray, xs: np.ndarray, ys: np.ndarray, *,
                      depth: int, discount: float,
                      distance_scale: float) -> tuple[float, np.ndarray, np.ndarray]:
    """J̄2 of searchers at P (m, first = ego) on one belief's reward grid.

    Returns the summed best discounted MDP value of the searchers' Voronoi regions, the
    ego's value grid (rows × cols) and the ego's region mask (rows × cols, bool).
    ``xs``/``ys`` are the cell centres (m), ``distance_scale`` (m) discounts a cell's
    value by 1 / (1 + distance / scale).
    """
    labels = voronoi_labels(P, xs, ys)
    masks = labels[None, :, :] == np.arange(len(P))[:, None, None]
    V = mdp_value(np.broadcast_to(reward, masks.shape), masks, depth, discount)
    best = best_discounted(V, masks, P, xs, ys, distance_scale)
    return float(best.sum()), V[0], masks[0]


def search_targets(V: np.ndarray, mask: np.ndarray, own: np.ndarray, nbrs: np.ndarray,
                   xs: np.ndarray, ys: np.ndarray, *, resolution: float, keep: float,
                   distance_scale: float) -> tuple[np.ndarray, np.ndarray]:
    """An agent's Voronoi centroid and best MDP cell inside its own region, (2,) m each.

    The best cell is the highest V / (1 + distance / ``distance_scale``) among the
    region's cells that stay within ``keep`` m of the agent's neighbours in the local
    minimum spanning tree of itself and the boats it hears (LMST, Li et al. 2003: if the
    comm graph is connected, the LMST links alone keep it connected), so searching does
    not tear the graph apart (fallback: the whole region). The dispersal target is moved
    into the same set. ``resolution`` is the cell size (m); with an empty region both
    targets are the agent's own position ``own``.
    """
    X, Y = np.meshgrid(xs, ys)
    if not mask.any():
        return np.array(own, dtype=float), np.array(own, dtype=float)
    centroid = np.array([X[mask].mean(), Y[mask].mean()])
    ok = mask.copy()
    for p in local_mst_neighbours(own, nbrs):
        ok &= np.hypot(X - p[0], Y - p[1]) <= keep
    if not ok.any():
        ok = mask
    cx, cy = centroid
    if not ok[min(int((cy - ys[0]) // resolution + 0.5), len(ys) - 1),
              min(int((cx - xs[0]) // resolution + 0.5), len(xs) - 1)]:
        k = int(np.argmin(np.where(ok, np.hypot(X - cx, Y - cy), np.inf)))
        centroid = np.array([X.flat[k], Y.flat[k]])
    score = np.where(ok, V / (1.0 + np.hypot(X - own[0], Y - own[1]) / distance_scale),
                     -np.inf)
    k = int(np.argmax(score))
    return centroid, np.array([X.flat[k], Y.flat[k]])


__all__ = ["local_mst_neighbours", "search_targets", "team_search_value"]
