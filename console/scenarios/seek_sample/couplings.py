"""The seek-and-sample option structure: the neighbour coupling matrix of eq. (op_dynam1).

Options (search, sample, migrate). The neighbour matrix C_nb (A_ik^jl = a_ik C_nb^jl)
acts on two directions of an agent's sum-zero opinion space:

* the split v1 = (1, −1, 0)/√2 (search against sample), with eigenvalue ``split`` < 0:
  a neighbour leaning to search pushes one toward sample — the search/sample
  *dissensus*;
* the migrate direction v2 = (−1, −1, 2)/√6, with eigenvalue ``migrate`` > 0: a
  neighbour leaning to migrate pulls one along — the *cooperative* migration;

C_nb = split · v1 v1ᵀ + migrate · v2 v2ᵀ, so the two do not mix at the neutral point
(a neighbour that migrates does not tip one's split, a split does not push anybody into
migrating). The self matrix is built the same way, C_self = α v1 v1ᵀ + α_migrate
v2 v2ᵀ (:func:`self_matrix`). Linearised at z = 0 on a graph with adjacency
eigenvalues λ_min < 0 < λ_max, the split loses stability at u*_split = d / (α + split ·
λ_min) and migration at u*_migrate = d / (α_migrate + migrate · λ_max)
(:func:`critical_attentions`).

The two eigenvalues are either hand-tuned (``couplings = "tuned"``: ``gamma``,
``gamma_migrate``) or derived from the mission cost by the paper's §VI
(``couplings = "hessian"``, :func:`hessian_couplings`): the Hessian of the allocation
cost J = η11 J1 − η10 J2 + η_battery J3 with respect to the agents' search/sample
opinions, on a nominal layout of the fleet, restricted to the comm graph's edges (the
mean-field H̃), gives the split; the equal-cost-burden Hessian of "everybody makes the
same migrate choice" gives the migrate coupling.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.spatial.distance import cdist

from console.agents.dynamics import get_model
from console.agents.input_design import hessian_f_unobs, mean_field_restriction
from console.scenarios.seek_sample.assignment import sampling_cost
from console.scenarios.seek_sample.belief import search_reward
from console.scenarios.seek_sample.config import SeekSampleConfig
from console.scenarios.seek_sample.targets import team_search_value
from console.scenarios.seek_sample.world import make_zones

V_SPLIT = np.array([1.0, -1.0, 0.0]) / np.sqrt(2.0)
"""The search-against-sample direction of the opinion space."""
V_MIGRATE = np.array([-1.0, -1.0, 2.0]) / np.sqrt(6.0)
"""The migrate direction of the opinion space."""


def neighbour_matrix(split: float, migrate: float) -> np.ndarray:
    """C_nb = split · v1 v1ᵀ + migrate · v2 v2ᵀ, (3, 3) (1/s per unit opinion)."""
    if not (np.isfinite(split) and np.isfinite(migrate)):
        raise ValueError(f"couplings must be finite, got split={split}, migrate={migrate}")
    return split * np.outer(V_SPLIT, V_SPLIT) + migrate * np.outer(V_MIGRATE, V_MIGRATE)


def comm_graph(positions: np.ndarray, comm_range: float) -> np.ndarray:
    """0/1 adjacency of boats within ``comm_range`` m of each other, (N, N)."""
    A = (cdist(positions, positions) <= comm_range).astype(float)
    np.fill_diagonal(A, 0.0)
    return A


def self_matrix(split: float, migrate: float) -> np.ndarray:
    """C_self = split · v1 v1ᵀ + migrate · v2 v2ᵀ, (3, 3): self-reinforcement α of the
    search/sample split and ``alpha_migrate`` of the migrate direction (≥ 0 each)."""
    if split < 0 or migrate < 0:
        raise ValueError(f"self-reinforcement must be ≥ 0, got {split}, {migrate}")
    return neighbour_matrix(split, migrate)


def nominal_layout(config: SeekSampleConfig) -> np.ndarray:
    """The fleet spread over its start zone as the Voronoi search spreads it, (N, 2) m.

    A grid of ⌈√N⌉ columns, 0.8 × comm range apart at most (the search keeps its
    minimum-spanning-tree links within that), centred on the zone.
    """
    zone = make_zones(config.zone_width, config.zone_height, config.zone_gap)[
        0 if config.start_zone == "xray" else 1]
    n = config.vehicles
    cols = int(np.ceil(np.sqrt(n)))
    rows = int(np.ceil(n / cols))
    step = min(config.link_keep * config.comm_range, config.zone_width / cols,
               config.zone_height / rows)
    ij = np.array([(k // cols, k % cols) for k in range(n)], dtype=float)
    xy = (ij[:, ::-1] - [(cols - 1) / 2, (rows - 1) / 2]) * step
    return zone.centre + xy


@dataclass(frozen=True)
class DerivedCouplings:
    """Couplings derived from the mission cost (paper §VI), with what they came from.

    Attributes:
        split: eigenvalue of C_nb on the search/sample direction (1/s per unit opinion).
        migrate: eigenvalue of C_nb on the migrate direction.
        hessian: the allocation cost's Hessian H (N, N) on the nominal layout (1/s).
        mean_field: H̃, H on the nominal comm graph's edges (N, N).
        adjacency: the nominal comm graph (N, N), 0/1.
    """

    split: float
    migrate: float
    hessian: np.ndarray
    mean_field: np.ndarray
    adjacency: np.ndarray


def allocation_cost(config: SeekSampleConfig, layout: np.ndarray, searching: np.ndarray,
                    samples: np.ndarray, reward: np.ndarray, xs: np.ndarray,
                    ys: np.ndarray) -> float:
    """J = η11 J1(samplers) − η10 J2(searchers) (1/s, the units of the inputs f).

    J1 is the iterated-Hungarian completion cost (m) of ``samples``, J2 the searchers'
    summed best discounted MDP value on ``reward`` — the functions the inputs use.
    """
    c = config
    j1, _ = sampling_cost(layout[~searching], samples, dwell_m=c.sample_time * c.sample_speed,
                          unserved_cost_m=c.unserved_cost)
    j2 = 0.0
    if searching.any():
        j2 = team_search_value(reward, layout[searching], xs, ys, depth=c.mdp_depth,
                               discount=c.mdp_discount,
                               distance_scale=c.value_distance_scale)[0]
    return c.eta11 * j1 - c.eta10 * j2


def allocation_hessian(config: SeekSampleConfig) -> tuple[np.ndarray, np.ndarray]:
    """H_ik = ∂²J/∂x_i∂x_k on the nominal layout, and the layout's comm graph.

    x_i = +1 searches, −1 samples. The nominal state: the fleet on
    :func:`nominal_layout`, one bloom of ``n_samples`` locations at the zone centre
    (their cells known, worth nothing to search), the prior belief elsewhere, the half
    of the fleet nearest the bloom sampling. Mixed second differences with the other
    agents held: H_ik = [J(+,+) − J(+,−) − J(−,+) + J(−,−)] / 4, plus the battery
    term η_battery · H(J3), the equal-cost-burden Hessian (:func:`hessian_f_unobs`)
    with ∂κ/∂z the relative power difference of searching and sampling.
    """
    c = config
    P = nominal_layout(c)
    n = len(P)
    zone = make_zones(c.zone_width, c.zone_height, c.zone_gap)[
        0 if c.start_zone == "xray" else 1]
    res = c.grid_resolution
    nx = max(1, int(np.ceil(c.zone_width / res - 1e-9)))
    ny = max(1, int(np.ceil(c.zone_height / res - 1e-9)))
    xs = zone.xmin + (np.arange(nx) + 0.5) * res
    ys = zone.ymin + (np.arange(ny) + 0.5) * res
    ang = 2 * np.pi * np.arange(c.n_samples) / c.n_samples
    samples = zone.centre + 0.5 * c.bloom_radius * np.column_stack([np.cos(ang), np.sin(ang)])
    X, Y = np.meshgrid(xs, ys)
    in_bloom = np.hypot(X - zone.centre[0], Y - zone.centre[1]) <= c.bloom_radius
    reward = search_reward(np.where(in_bloom, 1.0, 0.5),
                           np.where(in_bloom, 0.05 ** 2, 0.25 ** 2), c.mvi_level)
    d_bloom = np.hypot(*(P - zone.centre).T)
    base = np.ones(n, dtype=bool)
    base[np.argsort(d_bloom, kind="stable")[: n // 2]] = False
    A = comm_graph(P, c.comm_range)
    H = np.zeros((n, n))
    for i in range(n):
        for k in range(i + 1, n):
            acc = 0.0
            for si, sk, w in ((True, True, 1), (True, False, -1), (False, True, -1),
                              (False, False, 1)):
                s = base.copy()
                s[i], s[k] = si, sk
                acc += w * allocation_cost(c, P, s, samples, reward, xs, ys)
            H[i, k] = H[k, i] = acc / 4.0
    heron = get_model("heron")
    p_s, p_m = heron.power_w(c.search_speed), heron.power_w(c.sample_speed)
    H += c.eta_battery * hessian_f_unobs(np.full(n, (p_s - p_m) / p_s))
    return H, A


@lru_cache(maxsize=16)
def hessian_couplings(config: SeekSampleConfig) -> DerivedCouplings:
    """The split and migrate couplings from the mission cost (paper §VI, mean-field H̃).

    Second-order flow near the nominal state: ẋ_i = −∂J/∂x_i − Σ_k H̃_ik dx_k. The NOD
    linearised along v1 (x_i = v1 · z_i, a decided opinion has |x| = 1 in the unit ball
    Z̄) is ẋ_i = −d x_i + u (α x_i + split Σ_k a_ik x_k) + v1 · b_i, and its input
    v1 · b_i = (f_search − f_sample)/√2 = −√2 ∂J/∂x_i (the f are differences of J over
    Δx = 2). Matching the social term to the Hessian term on the same scale,
    u_min · split · a_ik = −√2 H̃_ik, averaged over the edges (attention at rest, where
    the allocation happens).

    Migration: the cost "every agent makes the same migrate choice",
    ``migrate_weight`` · Σ_i (x_i − x̄)² over migrate opinions x, is the paper's equal
    cost burden with ∂κ/∂x = 1: H = :func:`hessian_f_unobs` (ones), mean-field H̃ on
    the same graph, u_min · migrate · a_ik = −H̃_ik averaged over the edges.
    """
    H, A = allocation_hessian(config)
    Ht = mean_field_restriction(H, A)
    edges = A > 0
    if not edges.any():
        raise ValueError("the nominal layout has no comm links; the couplings need a graph")
    u = config.u_min if config.u_min > 0 else 1.0
    split = float(-np.sqrt(2.0) * Ht[edges].mean() / u)
    Hm = mean_field_restriction(config.migrate_weight * hessian_f_unobs(
        np.ones(config.vehicles)), A)
    migrate = float(-Hm[edges].mean() / u)
    return DerivedCouplings(split, migrate, H, Ht, A)


def couplings(config: SeekSampleConfig) -> tuple[float, float]:
    """(split, migrate) eigenvalues in use: derived (``hessian``) or hand-tuned."""
    if config.couplings == "hessian":
        d = hessian_couplings(config)
        return d.split, d.migrate
    return config.gamma, config.gamma_migrate


def critical_attentions(config: SeekSampleConfig, adjacency: np.ndarray | None = None
                        ) -> tuple[float, float]:
    """(u*_split, u*_migrate) (1/s) on a graph (default the nominal layout's).

    d / (α + split λ_min) and d / (α_migrate + migrate λ_max), ∞ where the denominator
    is ≤ 0.
    """
    A = (comm_graph(nominal_layout(config), config.comm_range)
         if adjacency is None else np.asarray(adjacency, dtype=float))
    w = np.linalg.eigvalsh(0.5 * (A + A.T))
    split, migrate = couplings(config)
    out = []
    for lam in (config.alpha + split * w[0], config.alpha_migrate + migrate * w[-1]):
        out.append(config.d / lam if lam > 0 else float("inf"))
    return out[0], out[1]


__all__ = ["V_MIGRATE", "V_SPLIT", "DerivedCouplings", "allocation_cost",
           "allocation_hessian", "comm_graph", "couplings", "critical_attentions",
           "hessian_couplings", "neighbour_matrix", "nominal_layout", "self_matrix"]
