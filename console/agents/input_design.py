"""Input design for NOD (paper §V and §VI): second-order gradient flow and reductions.

Paper §VI, Example "Equal Cost Burden": the cost Σ_i (κ_i − mean κ)² splits into an
observable part, whose gradient agent i knows, and an unobserved part, whose Hessian
couples the agents:

    ∇f_obs = 2 (1 − 1/N)² κ ∂κ/∂z                      (elementwise)
    H_ij   = 0                                      if i = j
           = −(2/N)(1 − 1/N) ∂²(κ_i κ_j)/∂z_i∂z_j   if i ≠ j

and the second-order flow is dż = −η H dz − η ∇f_obs. On a graph that is not complete,
the mean-field approximation keeps only H_ij on edges (H̃ = H ∘ A).

Paper §V: with α = 0, u = 1, γ a_ik the edge weights and d_i = deg(i), the two-option
model linearised at 0 is ż = −L z + b; with b = −η∇F it is the classic distributed
gradient flow ż = −L z − η∇F.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from console.agents.graphs import degrees
from console.agents.nod import NODParams, as_sparse


def grad_f_obs(kappa: np.ndarray, dkappa_dz: np.ndarray) -> np.ndarray:
    """∇f_obs = 2 (1 − 1/N)² κ ∂κ/∂z of the equal-cost-burden example, (N,).

    Args:
        kappa: each agent's cost κ_i (cost units), (N,).
        dkappa_dz: each agent's marginal cost ∂κ_i/∂z_i (cost units per opinion unit), (N,).
    """
    k = np.asarray(kappa, dtype=float).ravel()
    dk = np.asarray(dkappa_dz, dtype=float).ravel()
    if k.shape != dk.shape:
        raise ValueError(f"kappa {k.shape} and dkappa_dz {dk.shape} must have the same shape")
    if k.size < 1 or not (np.all(np.isfinite(k)) and np.all(np.isfinite(dk))):
        raise ValueError("kappa and dkappa_dz must be non-empty and finite")
    n = k.size
    return 2.0 * (1.0 - 1.0 / n) ** 2 * k * dk


def hessian_f_unobs(cross: np.ndarray, n_agents: int | None = None) -> np.ndarray:
    """The Hessian H of f_unobs of the equal-cost-burden example, (N, N).

    Args:
        cross: either the marginal costs ∂κ_i/∂z_i, (N,) — each κ_i depends on z_i only,
            so ∂²(κ_i κ_j)/∂z_i∂z_j = κ_i' κ_j' — or the matrix of mixed derivatives
            ∂²(κ_i κ_j)/∂z_i∂z_j itself, (N, N) (its diagonal is not used).
        n_agents: the group size N in the coefficients; defaults to the size of ``cross``.

    Returns:
        H with zero diagonal and −(2/N)(1 − 1/N) ∂²(κ_iκ_j)/∂z_i∂z_j off the diagonal.
    """
    c = np.asarray(cross, dtype=float)
    if c.ndim == 1:
        c = np.outer(c, c)
    if c.ndim != 2 or c.shape[0] != c.shape[1] or c.shape[0] < 2:
        raise ValueError(f"cross must be (N,) or (N, N) with N ≥ 2, got shape {c.shape}")
    if not np.all(np.isfinite(c)):
        raise ValueError("cross has NaN or infinite entries")
    n = c.shape[0] if n_agents is None else int(n_agents)
    if n < 2:
        raise ValueError(f"n_agents must be ≥ 2, got {n_agents}")
    H = -(2.0 / n) * (1.0 - 1.0 / n) * c
    np.fill_diagonal(H, 0.0)
    return H


def mean_field_restriction(H: np.ndarray, adjacency: Any) -> np.ndarray:
    """H̃: H on the graph's edges (a_ij ≠ 0), zero elsewhere (paper's mean-field assumption)."""
    H = np.asarray(H, dtype=float)
    A = as_sparse(adjacency)
    if A.shape != H.shape:
        raise ValueError(f"H {H.shape} and adjacency {A.shape} must have the same shape")
    mask = (A != 0).toarray()
    np.fill_diagonal(mask, False)
    return np.where(mask, H, 0.0)


def second_order_rate(dz: np.ndarray, H: np.ndarray, grad_obs: np.ndarray,
                      eta: float) -> np.ndarray:
    """dż = −η H dz − η ∇f_obs, the paper's second-order distributed flow, (N,)."""
    if not np.isfinite(eta) or eta <= 0:
        raise ValueError(f"eta (gain, 1/s) must be finite and > 0, got {eta}")
    return -eta * (np.asarray(H) @ np.asarray(dz) + np.asarray(grad_obs))


def consensus_reduction_params(adjacency: Any) -> NODParams:
    """NOD parameters that reduce the two-option model to consensus −L z near 0 (§V).

    α = β = δ = 0, γ = 1 (so γ_ik = a_ik, the edge weights), u = 1, d_i = Σ_k a_ik.
    """
    deg = degrees(adjacency)
    if np.any(deg <= 0):
        raise ValueError("every agent needs a neighbour (d_i = deg(i) must be > 0)")
    return NODParams(d=deg, u=1.0, alpha=0.0, beta=0.0, gamma=1.0, delta=0.0)


def consensus_reduction_input(grad_F: np.ndarray, eta: float) -> np.ndarray:
    """The two-option input (N, 2) that makes the scalar opinion see −η ∇F.

    The scalar form z_i = z_i1 receives b_i = (b_i1 − b_i2)/2, so b_i1 = −η∇F_i and
    b_i2 = +η∇F_i.
    """
    g = np.asarray(grad_F, dtype=float).ravel()
    return np.column_stack([-eta * g, eta * g])

