"""Analysis of the NOD model: critical attention, linearisation, bifurcation diagram, cascades.

The homogeneous model linearised at the neutral state z = 0 on the sum-zero subspace is

    δż = (−D + u M ⊗ I) δz,   M = (α − β) I + (γ − δ) A

(a saturation with S'(0) = 1, as tanh, is assumed; Σ_{l≠j} z_il = −z_ij on the subspace
turns the cross-option terms into −β, −δ). For homogeneous d the neutral state loses
stability at u* = d / (α − β + (γ − δ) λ), with λ = λ_max(A) when γ − δ > 0 (cooperation,
consensus, critical eigenvector the positive Perron vector v+) and λ = λ_min(A) when
γ − δ < 0 (competition, dissensus, critical eigenvector v− of mixed sign). Every
eigenvalue of the option space (the N_o − 1 directions of 1⊥) is repeated N_o − 1 times.

The analysis assumes the paper's Assumption 1 (undirected, connected graph): functions
that need it raise ``ValueError`` on a disconnected or asymmetric graph.

Paper §VI turns a mission's cost into the model: the Hessian of the unobserved part of
the cost gives the influence parameters (:func:`equal_cost_burden_coupling`,
:func:`hessian_nod_params`), restricted to the graph's edges by the mean-field
approximation H̃.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from scipy.optimize import brentq, root
from scipy.sparse.linalg import eigsh

from console.agents.graphs import is_connected
from console.agents.input_design import hessian_f_unobs, mean_field_restriction
from console.agents.nod import NODParams, OpinionNetwork, as_sparse, project, strongest_option

Mode = Literal["consensus", "dissensus"]

_DENSE_LIMIT = 400
"""Graphs up to this many nodes use dense ``eigh``; larger ones sparse ``eigsh``."""


# -- graph spectrum ----------------------------------------------------------------------


def _fix_sign(v: np.ndarray) -> np.ndarray:
    """Deterministic sign: positive sum, or (sum ≈ 0) first significant entry positive."""
    v = v / np.linalg.norm(v)
    s = v.sum()
    if abs(s) > 1e-9:
        return v if s > 0 else -v
    first = v[np.argmax(np.abs(v) > 1e-9 * np.abs(v).max())]
    return v if first > 0 else -v


def _check_graph(adjacency: Any) -> sp.csr_matrix:
    A = as_sparse(adjacency)
    A = A - sp.diags(A.diagonal())
    A = sp.csr_matrix(A)
    A.eliminate_zeros()
    if A.shape[0] < 2:
        raise ValueError("the graph needs at least 2 agents")
    if abs(A - A.T).max() > 1e-12 * max(1.0, abs(A).max()):
        raise ValueError("adjacency is not symmetric; the analysis needs an undirected graph")
    if not is_connected(A):
        raise ValueError(
            "graph is disconnected; the critical-attention analysis assumes a connected "
            "graph (paper Assumption 1)"
        )
    return A


def _extreme_eigenpairs(S: sp.csr_matrix | np.ndarray) -> tuple[float, np.ndarray, float,
                                                                  np.ndarray]:
    """(λ_max, v_max, λ_min, v_min) of a symmetric matrix, dense or sparse by size."""
    n = S.shape[0]
    if n <= _DENSE_LIMIT:
        dense = S.toarray() if sp.issparse(S) else np.asarray(S)
        w, V = sla.eigh(dense)
        return float(w[-1]), V[:, -1], float(w[0]), V[:, 0]
    v0 = np.ones(n) / np.sqrt(n)
    w_hi, V_hi = eigsh(S, k=1, which="LA", v0=v0, tol=1e-12)
    w_lo, V_lo = eigsh(S, k=1, which="SA", v0=v0, tol=1e-12)
    return float(w_hi[0]), V_hi[:, 0], float(w_lo[0]), V_lo[:, 0]


def graph_eigenvectors(adjacency: Any) -> tuple[float, np.ndarray, float, np.ndarray]:
    """Extreme eigenpairs of a connected undirected graph's adjacency matrix.

    Returns:
        (λ_max, v+, λ_min, v−): unit eigenvectors; v+ is the Perron vector with all
        entries positive; v− has its sign fixed deterministically (positive sum, or the
        first significant entry positive).
    """
    A = _check_graph(adjacency)
    lmax, vp, lmin, vm = _extreme_eigenpairs(A)
    vp = np.abs(vp) / np.linalg.norm(vp)  # Perron–Frobenius: one sign; abs drops round-off
    return lmax, vp, lmin, _fix_sign(vm)


# -- critical attention ----------------------------------------------------------------


@dataclass(frozen=True)
class CriticalAttention:
    """Where the neutral state z = 0 loses stability.

    Attributes:
        u_star: the critical attention u* (1/s).
        eigenvalue: the adjacency eigenvalue λ used (λ_max or λ_min of A); for
            heterogeneous d it is λ_max of D^{-1/2} M D^{-1/2} (1/s per 1/s: equal to 1/u*).
        mode: "consensus" (γ − δ ≥ 0) or "dissensus" (γ − δ < 0).
        eigenvector: the critical direction over agents, unit norm, (N,); for consensus
            positive. For heterogeneous d it is the null vector of −D + u* M.
        v_plus: Perron eigenvector of A, unit, positive, (N,).
        v_minus: eigenvector of λ_min(A), unit, (N,).
        lambda_max: largest eigenvalue of A.
        lambda_min: smallest eigenvalue of A.
    """

    u_star: float
    eigenvalue: float
    mode: Mode
    eigenvector: np.ndarray = field(repr=False)
    v_plus: np.ndarray = field(repr=False)
    v_minus: np.ndarray = field(repr=False)
    lambda_max: float
    lambda_min: float

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready data."""
        return {
            "u_star": self.u_star,
            "eigenvalue": self.eigenvalue,
            "mode": self.mode,
            "eigenvector": self.eigenvector.tolist(),
            "lambda_max": self.lambda_max,
            "lambda_min": self.lambda_min,
        }


def critical_attention(adjacency: Any, params: NODParams) -> CriticalAttention:
    """The critical attention u* of the homogeneous model on a connected graph.

    Homogeneous d: u* = d / (α − β + (γ − δ) λ) with λ = λ_max(A) if γ − δ > 0,
    λ_min(A) if γ − δ < 0, and u* = d / (α − β) if γ = δ.

    Heterogeneous d (one value per agent): u* is the smallest u at which −D + u M gets a
    zero eigenvalue. −D + u M is congruent to D^{1/2}(−I + u K)D^{1/2} with
    K = D^{-1/2} M D^{-1/2}, so by Sylvester's law of inertia u* = 1/λ_max(K); the
    critical direction is D^{-1/2} y for the top eigenvector y of K.

    Assumes S1'(0) = S2'(0) = 1 (tanh). The attention ``params.u`` is not used.

    Raises:
        ValueError: the graph is disconnected or asymmetric, d has the wrong shape, or
            the denominator α − β + (γ − δ) λ is ≤ 0, in which case the neutral state is
            stable for every u ≥ 0 and there is no bifurcation.
    """
    A = _check_graph(adjacency)
    n = A.shape[0]
    lmax, vp, lmin, vm = graph_eigenvectors(A)
    g = params.gamma - params.delta
    ab = params.alpha - params.beta
    mode: Mode = "dissensus" if g < 0 else "consensus"
    d = np.asarray(params.d, dtype=float)
    if d.ndim and d.shape != (n,):
        raise ValueError(f"d has shape {d.shape}; expected a scalar or ({n},)")
    if d.ndim == 0 or np.allclose(d, d.flat[0], rtol=1e-14, atol=0):
        d0 = float(d.flat[0])
        lam = lmin if g < 0 else lmax
        denom = ab + g * lam
        if not denom > 0:
            raise ValueError(
                f"no bifurcation: α − β + (γ − δ)λ = {denom:.6g} ≤ 0 (λ = {lam:.6g}), so the "
                "neutral state is stable for every attention u ≥ 0"
            )
        vec = vm if g < 0 else vp
        return CriticalAttention(d0 / denom, lam, mode, vec.copy(), vp, vm, lmax, lmin)
    s = 1.0 / np.sqrt(d)
    K = sp.diags(s) @ (ab * sp.identity(n) + g * A) @ sp.diags(s)
    K = sp.csr_matrix(K)
    if n <= _DENSE_LIMIT:
        kmax, y, _, _ = _extreme_eigenpairs(K)
    else:
        w_hi, V_hi = eigsh(K, k=1, which="LA", v0=np.ones(n) / np.sqrt(n), tol=1e-12)
        kmax, y = float(w_hi[0]), V_hi[:, 0]
    if not kmax > 0:
        raise ValueError(
            f"no bifurcation: the largest eigenvalue of D^-1/2 ((α−β)I + (γ−δ)A) D^-1/2 is "
            f"{kmax:.6g} ≤ 0, so the neutral state is stable for every attention u ≥ 0"
        )
    x = s * y
    x = np.abs(x) / np.linalg.norm(x) if g > 0 else _fix_sign(x)
    return CriticalAttention(1.0 / kmax, kmax, mode, x, vp, vm, lmax, lmin)


# -- linearisation ---------------------------------------------------------------------


@dataclass(frozen=True)
class PairCriticalAttention:
    """Where z = 0 loses stability under option-pair coupling matrices.

    Attributes:
        u_star: the critical attention u* (1/s).
        eigenvalue: the adjacency eigenvalue λ of the critical mode.
        mode: "consensus" (λ = λ_max: the agents agree, along v+) or "dissensus"
            (λ = λ_min: they split, along v−).
        direction: the critical direction in option space, unit, summing to 0, (N_o,),
            signed so that its largest entry is positive.
        agents: the critical direction over agents (v+ or v−), unit, (N,).
        lambda_max, lambda_min: the extreme eigenvalues of A.
    """

    u_star: float
    eigenvalue: float
    mode: Mode
    direction: np.ndarray = field(repr=False)
    agents: np.ndarray = field(repr=False)
    lambda_max: float
    lambda_min: float


def pair_critical_attention(adjacency: Any, self_coupling: Any, neighbour_coupling: Any,
                            d: float) -> PairCriticalAttention:
    """u* of eq. (op_dynam1) with option-pair matrices on a connected undirected graph.

    Linearised at z = 0 (S'(0) = 1) on the sum-zero subspace z_i = Q q_i, each graph
    mode (λ_k, v_k) of A gives q̇ = (−d I + u K(λ_k)) q with K(λ) = Qᵀ C_self Q + λ Qᵀ
    C_nb Q, so u* = d / max_k κ_max(K(λ_k)). For symmetric matrices κ_max(K(λ)) is convex
    in λ and the maximum is at λ_min or λ_max; otherwise every λ_k is tried (dense) and
    κ is the largest real part. The homogeneous model is the case C_self = α I + β(11ᵀ −
    I), C_nb = γ I + δ(11ᵀ − I), where this is :func:`critical_attention`'s formula.

    Args:
        adjacency: connected undirected graph, (N, N).
        self_coupling: C_self = A_ii^jl, (N_o, N_o) (1/s per unit opinion).
        neighbour_coupling: C_nb = A_ik^jl / a_ik, (N_o, N_o).
        d: resistance (1/s), > 0.

    Raises:
        ValueError: a disconnected or asymmetric graph, matrices of the wrong shape or not
            finite, d ≤ 0, or no bifurcation (κ_max ≤ 0 on every mode: z = 0 is stable
            for every attention u ≥ 0).
    """
    A = _check_graph(adjacency)
    Cs = np.asarray(self_coupling, dtype=float)
    Cn = np.asarray(neighbour_coupling, dtype=float)
    no = Cs.shape[0] if Cs.ndim == 2 else 0
    if no < 2 or Cs.shape != (no, no) or Cn.shape != (no, no):
        raise ValueError(f"coupling matrices must be two (N_o, N_o), N_o ≥ 2; got "
                         f"{Cs.shape} and {Cn.shape}")
    if not (np.all(np.isfinite(Cs)) and np.all(np.isfinite(Cn))):
        raise ValueError("coupling matrices have NaN or infinite entries")
    if not (np.isfinite(d) and d > 0):
        raise ValueError(f"d must be a finite number > 0, got {d}")
    lmax, vp, lmin, vm = graph_eigenvectors(A)
    Q = sum_zero_basis(no)
    S, Nb = Q.T @ Cs @ Q, Q.T @ Cn @ Q
    symmetric = np.allclose(S, S.T) and np.allclose(Nb, Nb.T)
    if symmetric:
        lams, vecs = np.array([lmax, lmin]), np.column_stack([vp, vm])
    elif A.shape[0] <= _DENSE_LIMIT:
        lams, vecs = np.linalg.eigh(A.toarray())
    else:
        raise ValueError(f"non-symmetric coupling matrices on more than {_DENSE_LIMIT} "
                         "agents: not analysed")
    best: tuple[float, int, np.ndarray] | None = None
    for k, lam in enumerate(lams):
        w, V = np.linalg.eig(S + lam * Nb)
        j = int(np.argmax(w.real))
        if best is None or w.real[j] > best[0] + 1e-12:
            best = (float(w.real[j]), k, np.real(V[:, j]))
    assert best is not None
    kappa, k, q = best
    if not kappa > 0:
        raise ValueError(f"no bifurcation: the largest growth rate of the coupling on the "
                         f"sum-zero subspace is {kappa:.6g} ≤ 0, so the neutral state is "
                         "stable for every attention u ≥ 0")
    direction = Q @ q
    direction = direction / np.linalg.norm(direction)
    if direction[np.argmax(np.abs(direction))] < 0:
        direction = -direction
    lam = float(lams[k])
    mode: Mode = ("consensus" if np.isclose(lam, lmax, rtol=1e-9, atol=1e-12)
                  else "dissensus")
    return PairCriticalAttention(float(d) / kappa, lam, mode, direction,
                                 np.asarray(vecs[:, k], dtype=float), lmax, lmin)


def sum_zero_basis(n_options: int) -> np.ndarray:
    """An orthonormal basis Q of 1⊥ ⊂ R^{N_o}, shape (N_o, N_o − 1)."""
    if int(n_options) != n_options or n_options < 2:
        raise ValueError(f"n_options must be an integer ≥ 2, got {n_options}")
    no = int(n_options)
    # QR of [1 | I] gives 1/√N_o first; the remaining columns span its complement.
    Qf, _ = np.linalg.qr(np.column_stack([np.ones(no), np.eye(no)[:, : no - 1]]))
    Q = Qf[:, 1:no]
    return Q


def _restrict(J: np.ndarray, n_agents: int, n_options: int) -> np.ndarray:
    """B^T J B for B = I_N ⊗ Q: J on the sum-zero subspace (which the flow keeps)."""
    Q = sum_zero_basis(n_options)
    B = sp.kron(sp.identity(n_agents), sp.csr_matrix(Q)).toarray()
    return B.T @ J @ B


def linearization(network: OpinionNetwork, u: float | np.ndarray,
                  Z: np.ndarray | None = None) -> np.ndarray:
    """The Jacobian of ż at Z (default the neutral state) on the sum-zero subspace.

    Uses the numerical (central-difference) Jacobian of :meth:`OpinionNetwork.jacobian`
    with static attention ``u`` and no input, expressed in the orthonormal basis
    I_N ⊗ Q of the subspace: an (N (N_o − 1))² matrix.
    """
    n, no = network.n_agents, network.n_options
    Z0 = np.zeros((n, no)) if Z is None else np.asarray(Z, float)
    return _restrict(network.jacobian(Z0, u), n, no)


def max_real_eigenvalue(network: OpinionNetwork, u: float | np.ndarray,
                        Z: np.ndarray | None = None) -> float:
    """Largest real part of the eigenvalues of :func:`linearization` (1/s)."""
    return float(np.linalg.eigvals(linearization(network, u, Z)).real.max())


def numerical_critical_attention(network: OpinionNetwork, u_hi: float) -> float:
    """u at which :func:`max_real_eigenvalue` at z = 0 crosses zero, by Brent's method.

    Independent of the eigenvalue formula: a check on :func:`critical_attention`.
    ``u_hi`` must be above the crossing (and u = 0 below it).
    """
    return float(brentq(lambda uu: max_real_eigenvalue(network, uu), 0.0, u_hi,
                        xtol=1e-14, rtol=1e-13))


# -- bifurcation diagram ---------------------------------------------------------------


@dataclass(frozen=True)
class Branch:
    """One branch of equilibria sampled at values of u.

    Attributes:
        label: "neutral" (z = 0), "+" or "−" (the opinionated branches leaving along
            +φ / −φ, see :class:`BifurcationDiagram`).
        u: attention of each point (1/s), (K,).
        amplitude: ⟨z, φ⟩ of each point (dimensionless), (K,).
        stable: every eigenvalue on the sum-zero subspace has negative real part, (K,).
        max_real: largest real part of those eigenvalues (1/s), (K,).
        states: the equilibria, (K, N_a, N_o).
    """

    label: str
    u: np.ndarray
    amplitude: np.ndarray
    stable: np.ndarray
    max_real: np.ndarray
    states: np.ndarray = field(repr=False)

    def to_dict(self) -> dict[str, Any]:
        return {
            "label": self.label,
            "u": self.u.tolist(),
            "amplitude": self.amplitude.tolist(),
            "stable": self.stable.tolist(),
            "max_real": self.max_real.tolist(),
        }


@dataclass(frozen=True)
class BifurcationDiagram:
    """Equilibria of the static-attention model against the attention u.

    The scalar summary of a state is its amplitude ⟨z, φ⟩ along the unit critical
    direction φ = v* ⊗ w / ‖·‖, w = e_0 − 1/N_o: agents with v*_i > 0 favouring option 0.
    For two options the "+" branch has z_i1 with the sign of v*_i.

    Attributes:
        u_values: the sampled attentions (1/s).
        critical: the critical attention and eigenvectors.
        axis: φ as an (N_a, N_o) array.
        branches: the neutral branch first, then "+" and "−".
    """

    u_values: np.ndarray
    critical: CriticalAttention
    axis: np.ndarray = field(repr=False)
    branches: tuple[Branch, ...]

    def branch(self, label: str) -> Branch:
        """The branch with this label ("neutral", "+", "−")."""
        for b in self.branches:
            if b.label == label:
                return b
        raise KeyError(label)

    def to_dict(self) -> dict[str, Any]:
        return {
            "u_values": self.u_values.tolist(),
            "critical": self.critical.to_dict(),
            "branches": [b.to_dict() for b in self.branches],
        }


class _Equilibria:
    """Residual of equilibria of the form z_i = c_i w (w a unit vector of 1⊥ ⊂ R^{N_o}).

    With w ∝ e_0 − 1/N_o this is the set where every agent's options other than 0 are
    tied; the homogeneous model is equivariant under permutations of the options, so the
    flow leaves it invariant, and in it the critical eigenspace at u* is one-dimensional
    (v* ⊗ w) even for N_o ≥ 3, where on the whole sum-zero subspace it is (N_o − 1)-fold.
    The bifurcation is then a plain pitchfork in (c, u). Stability is always judged on
    the whole sum-zero subspace.
    """

    def __init__(self, network: OpinionNetwork, w: np.ndarray) -> None:
        self.net = network
        self.n, self.no = network.n_agents, network.n_options
        self.w = w / np.linalg.norm(w)

    def Z(self, q: np.ndarray) -> np.ndarray:
        return np.outer(q, self.w)

    def q(self, Z: np.ndarray) -> np.ndarray:
        return np.asarray(Z) @ self.w

    def residual(self, q: np.ndarray, u: float) -> np.ndarray:
        return self.net.opinion_rate(self.Z(q), u) @ self.w

    def max_real(self, q: np.ndarray, u: float) -> float:
        return max_real_eigenvalue(self.net, u, self.Z(q))

    def solve_fixed_u(self, q0: np.ndarray, u: float) -> np.ndarray | None:
        # Judge by the residual, not sol.success: hybr reports "not making good progress"
        # once it sits at the root to machine precision.
        sol = root(self.residual, q0, args=(u,), method="hybr", tol=1e-13)
        if not np.all(np.isfinite(sol.x)) or np.max(np.abs(self.residual(sol.x, u))) > 1e-10:
            return None
        return sol.x


def _continue_branch(eq: _Equilibria, phi_q: np.ndarray, u_star: float, u_hi: float,
                     s_cap: float, *, max_steps: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """Follow one opinionated branch from (0, u*) with the amplitude s = ⟨q, φ⟩ as parameter.

    Unknowns (q, u), equations residual(q, u) = 0 and ⟨q, φ⟩ = s. Parametrising by
    amplitude rather than u gets through the pitchfork point (where u ↦ z is not
    smooth) and around folds. A secant predictor and step halving keep Newton close.

    Returns:
        (u_k, q_k) along the branch, starting with the bifurcation point (u*, 0).
    """
    def aug(x: np.ndarray, s: float) -> np.ndarray:
        q, u = x[:-1], x[-1]
        return np.concatenate([eq.residual(q, u), [q @ phi_q - s]])

    us, qs, ss = [u_star], [np.zeros_like(phi_q)], [0.0]
    ds = ds_min = s_cap * 1e-5
    ds_max = s_cap / 40.0
    ds = s_cap * 1e-3
    for _ in range(max_steps):
        s = ss[-1] + ds
        if len(ss) >= 2:
            r = ds / (ss[-1] - ss[-2])
            guess_q = qs[-1] + r * (qs[-1] - qs[-2])
            guess_u = us[-1] + r * (us[-1] - us[-2])
        else:
            guess_q, guess_u = s * phi_q, u_star
        sol = root(aug, np.concatenate([guess_q, [guess_u]]), args=(s,), method="hybr",
                   tol=1e-12)
        ok = bool(np.all(np.isfinite(sol.x)) and np.max(np.abs(aug(sol.x, s))) < 1e-10
                  and sol.x[-1] >= 0)
        # A jump to another branch shows as a large move from the predictor.
        ok = ok and np.linalg.norm(sol.x[:-1] - guess_q) < 0.5 * max(abs(s), ds) + 10 * ds
        if not ok:
            ds /= 2.0
            if ds < ds_min:
                break
            continue
        ss.append(s)
        qs.append(sol.x[:-1])
        us.append(float(sol.x[-1]))
        if us[-1] > u_hi or s > s_cap:
            break
        ds = min(ds * 1.5, ds_max)
    return np.asarray(us), np.asarray(qs)


def _sample_branch(eq: _Equilibria, label: str, curve_u: np.ndarray, curve_q: np.ndarray,
                   u_values: np.ndarray, phi_q: np.ndarray) -> Branch:
    """Equilibria of a continued branch at the grid values of u (refined by Newton)."""
    pts: list[tuple[float, np.ndarray]] = []
    for u in u_values:
        for k in range(len(curve_u) - 1):
            a, b = curve_u[k], curve_u[k + 1]
            if (a - u) * (b - u) > 0 or a == b or (u == b and k + 1 < len(curve_u) - 1):
                continue
            t = (u - a) / (b - a)
            guess = (1 - t) * curve_q[k] + t * curve_q[k + 1]
            q = eq.solve_fixed_u(guess, float(u))
            # Keep the refined point only if it stayed on this branch; near u* Newton can
            # slide to z = 0, and then the interpolated point is the better answer.
            if q is None or np.linalg.norm(q - guess) > 0.25 * np.linalg.norm(guess) + 1e-12:
                q = guess
            pts.append((float(u), q))
    pts = [(u, q) for (u, q) in pts if abs(q @ phi_q) > 1e-12]
    pts.sort(key=lambda p: (p[0], abs(p[1] @ phi_q)))
    us = np.array([p[0] for p in pts])
    qs = [p[1] for p in pts]
    mr = np.array([eq.max_real(q, u) for u, q in pts])
    states = np.array([eq.Z(q) for q in qs]).reshape(-1, eq.n, eq.no)
    amp = np.array([q @ phi_q for q in qs])
    return Branch(label, us, amp, mr < 0, mr, states)


def bifurcation_diagram(adjacency: Any, params: NODParams, n_options: int,
                        u_values: np.ndarray, rng: np.random.Generator | None = None,
                        ) -> BifurcationDiagram:
    """Equilibria of the static-attention, input-free model over a range of u.

    For each u: the neutral state z = 0 with its stability (numerical Jacobian on the
    sum-zero subspace), and the two opinionated branches leaving the pitchfork at u*
    along ±φ (see :class:`BifurcationDiagram`), followed by amplitude-parametrised
    continuation and sampled at the given u by Newton (``scipy.optimize.root``), each
    point with its stability from the Jacobian eigenvalues on the sum-zero subspace.
    The branches are sought among states z_i = c_i w, w ∝ e_0 − 1/N_o (options other
    than 0 tied), an invariant set of the homogeneous model where the bifurcation is a
    simple pitchfork for every N_o; for N_o = 2 that is the whole sum-zero subspace.

    Args:
        adjacency: connected undirected graph, (N, N).
        params: coupling and d; the attention in it is ignored (u is swept).
        n_options: N_o ≥ 2.
        u_values: attentions to sample (1/s), ascending, ≥ 0.
        rng: only used when the critical eigenvalue is repeated (e.g. dissensus on a
            complete graph): a random unit vector of the eigenspace is then followed;
            without it the eigensolver's vector is used.

    Raises:
        ValueError: disconnected graph, no bifurcation, or bad u_values.
    """
    u_values = np.asarray(u_values, dtype=float).ravel()
    if u_values.size == 0 or not np.all(np.isfinite(u_values)) or np.any(u_values < 0):
        raise ValueError("u_values must be a non-empty array of finite attentions ≥ 0")
    u_values = np.sort(u_values)
    crit = critical_attention(adjacency, params)
    net = OpinionNetwork(adjacency, params.with_static_attention(), n_options=n_options)
    v = crit.eigenvector
    if rng is not None:
        v = _eigenspace_vector(adjacency, params, crit, rng)
    eq = _Equilibria(net, np.eye(net.n_options)[0] - 1.0 / net.n_options)
    phi = eq.Z(v / np.linalg.norm(v))
    phi_q = eq.q(phi)

    zeros = np.zeros((u_values.size, net.n_agents, net.n_options))
    mr0 = np.array([max_real_eigenvalue(net, float(u)) for u in u_values])
    branches = [Branch("neutral", u_values, np.zeros(u_values.size), mr0 < 0, mr0, zeros)]

    d_min = float(np.min(np.asarray(params.d, float)))
    u_hi = float(u_values[-1])
    # |z_ij| ≤ N_o u / d_min on an equilibrium (each saturation is bounded by 1).
    s_cap = 1.5 * np.sqrt(net.n_agents * net.n_options) * net.n_options * max(u_hi, crit.u_star
                                                                              ) / d_min
    for label, sign in (("+", 1.0), ("−", -1.0)):
        cu, cq = _continue_branch(eq, sign * phi_q, crit.u_star, u_hi, s_cap)
        branches.append(_sample_branch(eq, label, cu, cq, u_values, phi_q))
    return BifurcationDiagram(u_values, crit, phi, tuple(branches))


def _eigenspace_vector(adjacency: Any, params: NODParams, crit: CriticalAttention,
                       rng: np.random.Generator) -> np.ndarray:
    """A random unit vector of the critical eigenspace (the given vector if simple)."""
    A = _check_graph(adjacency).toarray()
    heterogeneous_d = np.ndim(params.d) > 0 and not np.allclose(params.d, np.ravel(params.d)[0])
    if A.shape[0] > _DENSE_LIMIT or heterogeneous_d:
        return crit.eigenvector
    w, V = np.linalg.eigh(A)
    sel = np.abs(w - crit.eigenvalue) < 1e-9 * max(1.0, abs(crit.eigenvalue))
    if sel.sum() <= 1:
        return crit.eigenvector
    x = V[:, sel] @ rng.standard_normal(int(sel.sum()))
    return _fix_sign(x)


# -- branch selection by inputs ----------------------------------------------------------


def selected_branch(adjacency: Any, params: NODParams, n_options: int,
                    b: np.ndarray) -> int:
    """The option an input selects near u*, by its projection on the critical eigenvector.

    With h = P0 (v*ᵀ b) ∈ R^{N_o} (the input seen by the critical mode), the selected
    branch is the one on which agents with v*_i > 0 favour option argmax_j h_j (first
    index on ties). For consensus (v*+ > 0) that is the whole group's option; for
    dissensus the agents with v*−_i < 0 oppose it. For two options, 0 means the "+"
    branch (z_i1 has the sign of v*_i, i.e. (v*)ᵀ(b_1 − b_2) > 0) and 1 the "−" branch.
    Confirm with :func:`simulated_branch`.
    """
    crit = critical_attention(adjacency, params)
    b = np.asarray(b, dtype=float)
    n = crit.eigenvector.size
    if b.shape != (n, int(n_options)):
        raise ValueError(f"b has shape {b.shape}; expected ({n}, {n_options})")
    h = project(crit.eigenvector @ b)
    return int(np.argmax(h))


def simulated_branch(adjacency: Any, params: NODParams, n_options: int, b: np.ndarray, *,
                     u_factor: float = 1.1, t_end: float = 150.0) -> int:
    """The option the simulation picks from z = 0 at u = u_factor · u* with input b.

    Integrates t_end seconds with scipy's adaptive LSODA and returns
    argmax_j (v*ᵀ Z(t_end))_j: the option favoured along the critical mode, to compare
    with :func:`selected_branch`.
    """
    crit = critical_attention(adjacency, params)
    net = OpinionNetwork(adjacency, params.with_static_attention(u_factor * crit.u_star),
                         n_options=n_options)
    traj = net.solve_ivp(np.zeros((net.n_agents, net.n_options)), None, np.asarray(b, float),
                         t_end, t_eval=np.array([t_end]), rtol=1e-7, atol=1e-10)
    return int(np.argmax(crit.eigenvector @ traj.Z[-1]))


# -- cascades with dynamic attention --------------------------------------------------


def cascade_reached(network: OpinionNetwork, agent: int, option: int, magnitude: float, *,
                    t_end: float = 200.0, dt: float = 0.2, decided: float = 0.1) -> bool:
    """Whether a constant input on one agent makes every agent choose that option.

    Starts from z = 0 and u = ``network.params.u`` (dynamic attention expected), applies
    b[agent, option] = magnitude (1/s) and integrates up to t_end seconds with RK4 (step
    dt s). The cascade happened when every agent's strongest option is ``option`` with
    z_i,option > decided; the run stops early once it has.
    """
    n, no = network.n_agents, network.n_options
    if not 0 <= agent < n:
        raise ValueError(f"agent index {agent} out of range 0..{n - 1}")
    if not 0 <= option < no:
        raise ValueError(f"option index {option} out of range 0..{no - 1}")
    b = np.zeros((n, no))
    b[agent, option] = magnitude
    Z, u = np.zeros((n, no)), network.initial_attention()

    def done(Z: np.ndarray) -> bool:
        return bool(np.all(strongest_option(Z).option == option)
                    and np.all(Z[:, option] > decided))

    n_steps = max(1, round(t_end / dt))
    for k in range(1, n_steps + 1):
        Z, u = network.step(Z, u, b, dt, method="rk4")
        if k % 25 == 0 and done(Z):
            return True
    return done(Z)


def cascade_threshold(network: OpinionNetwork, agent: int = 0, option: int = 0, *,
                      b_lo: float = 0.0, b_hi: float = 1.0, rtol: float = 1e-3,
                      t_end: float = 200.0, dt: float = 0.2, decided: float = 0.1) -> float:
    """The smallest constant input on one agent that triggers a full cascade, by bisection.

    Bisection on the magnitude between ``b_lo`` (no cascade) and ``b_hi`` (cascade)
    with :func:`cascade_reached` as the test, until the bracket is within ``rtol`` of
    ``b_hi``. Returns the upper end of the final bracket (an input that cascades).

    Raises:
        ValueError: if b_hi does not cascade or b_lo does.
    """
    def hit(m: float) -> bool:
        return cascade_reached(network, agent, option, m, t_end=t_end, dt=dt,
                               decided=decided)

    if not hit(b_hi):
        raise ValueError(f"b_hi = {b_hi} does not trigger a cascade; raise it")
    if b_lo > 0 and hit(b_lo):
        raise ValueError(f"b_lo = {b_lo} already triggers a cascade; lower it")
    lo, hi = b_lo, b_hi
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if hit(mid) else (mid, hi)
    return hi


# -- influence parameters from the Hessian of a cost (paper §VI) ---------------------------


@dataclass(frozen=True)
class HessianCoupling:
    """The linear neighbour influence of the second-order flow dż = −η H̃ dz − η ∇f_obs.

    Linearised at z = 0, the two-option model's scalar opinion z_i = z_i1 has the
    neighbour term u (γ − δ) Σ_k a_ik z_k; matching it to −η H̃ dz makes
    ``influence`` = −η H̃ the matrix of u (γ − δ) a_ik (the paper's "entries of H are
    the parameters of influence").

    Attributes:
        hessian: H of f_unobs on the complete graph, (N, N), zero diagonal (cost units
            per opinion unit squared).
        mean_field: H̃ = H on the graph's edges, zero elsewhere, (N, N).
        eta: the gain η of the flow (1/s per cost unit).
        influence: −η H̃, (N, N) (1/s).
        mode: "consensus" (the paper's Example "Equal Cost Burden") or "dissensus" (its
            mirror, the dissensus example of the paper's source).
    """

    hessian: np.ndarray = field(repr=False)
    mean_field: np.ndarray = field(repr=False)
    eta: float
    influence: np.ndarray = field(repr=False)
    mode: Mode

    def spectrum(self) -> np.ndarray:
        """Eigenvalues of ``influence``, ascending (1/s)."""
        return np.linalg.eigvalsh(self.influence)

    def edge_influence(self) -> float:
        """The influence u (γ − δ) on every edge when it is the same on all of them (1/s);
        0 when the Hessian vanishes on every edge.

        Raises:
            ValueError: the edges carry different influences (heterogeneous marginal
                costs): the homogeneous (α, β, γ, δ) form cannot hold them.
        """
        mask = self.mean_field != 0
        np.fill_diagonal(mask, False)
        vals = self.influence[mask]
        if vals.size == 0:
            return 0.0
        if not np.allclose(vals, vals[0], rtol=1e-12, atol=0.0):
            raise ValueError("edge influences differ; the homogeneous γ − δ cannot hold them")
        return float(vals[0])


def equal_cost_burden_eta(input_gain: float, n_agents: int) -> float:
    """The flow's gain η that makes −η ∇f_obs equal the input −η1 κ_i ∂κ_i/∂z_i (1/s).

    ∇f_obs = 2 (1 − 1/N)² κ ∂κ/∂z (paper §VI), so η = η1 / (2 (1 − 1/N)²).

    Args:
        input_gain: η1, the gain of the battery inputs f = ∓η1 (∂κ/∂z) κ_i (1/s).
        n_agents: N ≥ 2.
    """
    if not np.isfinite(input_gain) or input_gain < 0:
        raise ValueError(f"input_gain (η1, 1/s) must be finite and ≥ 0, got {input_gain}")
    if int(n_agents) != n_agents or n_agents < 2:
        raise ValueError(f"n_agents must be an integer ≥ 2, got {n_agents}")
    return float(input_gain) / (2.0 * (1.0 - 1.0 / n_agents) ** 2)


def equal_cost_burden_coupling(dkappa_dz: np.ndarray, eta: float, adjacency: Any = None, *,
                               mode: Mode = "consensus") -> HessianCoupling:
    """The influence parameters of the equal-cost-burden cost Σ_i (κ_i − κ̄)² (paper §VI).

    H_ij = −(2/N)(1 − 1/N) κ_i' κ_j' (i ≠ j) is the paper's Hessian of f_unobs
    (:func:`~console.agents.input_design.hessian_f_unobs`); the dissensus mirror flips
    its sign. With homogeneous κ' the influence −η H on the complete graph is
    η (2/N)(1 − 1/N) κ'² (11ᵀ − I) for consensus — eigenvalue N − 1 once (along 1) and
    −1 N − 1 times, in units of the edge influence — and its negative for dissensus
    (1 − N once, 1 N − 1 times). On another graph the mean-field H̃ keeps the entries
    on edges only.

    Args:
        dkappa_dz: each agent's marginal cost ∂κ_i/∂z_i (cost units per opinion unit), (N,).
        eta: the flow's gain η (1/s per cost unit), ≥ 0.
        adjacency: the graph, (N, N); None for the complete graph.
        mode: "consensus" or "dissensus".
    """
    dk = np.asarray(dkappa_dz, dtype=float).ravel()
    if mode not in ("consensus", "dissensus"):
        raise ValueError(f"mode must be 'consensus' or 'dissensus', got {mode!r}")
    if not np.isfinite(eta) or eta < 0:
        raise ValueError(f"eta (1/s) must be finite and ≥ 0, got {eta}")
    H = hessian_f_unobs(dk)
    if mode == "dissensus":
        H = -H
    n = dk.size
    A = np.ones((n, n)) - np.eye(n) if adjacency is None else adjacency
    Ht = mean_field_restriction(H, A)
    return HessianCoupling(H, Ht, float(eta), -float(eta) * Ht, mode)


def hessian_nod_params(coupling: HessianCoupling, *, d: float, u: float,
                       beta: float = 0.0) -> NODParams:
    """Homogeneous NOD parameters whose linearisation at z = 0 is the second-order flow.

    The two-option model linearised at the neutral state is
    (−d + u (α − β)) I + u (γ − δ) A. The flow dż = −η H̃ dz − η ∇f_obs has no self
    term (H_ii = 0) and the neighbour term −η H̃, so: α = β + d / u (the self terms
    cancel), γ = g / u with g the Hessian's edge influence, δ = 0. The resistance d and
    the attention u set the saturation's scale (|z| ≲ N_o u / d); they are not in H.
    The neutral state is then unstable on every connected graph with g ≠ 0:
    u* = d / (α − β + |γ| |λ|) < u for λ = λ_min(A) ≤ −1 (dissensus) or λ_max(A) ≥ 1
    (consensus), i.e. the attention margin over that bound is 1 + |g| / d.

    Args:
        coupling: the Hessian's influence (:func:`equal_cost_burden_coupling`).
        d: resistance (1/s), > 0.
        u: attention (1/s), > 0.
        beta: self cross-option coupling β.

    Raises:
        ValueError: d or u not finite and > 0, or edges with different influences.
    """
    for name, v in (("d", d), ("u", u)):
        if not np.isfinite(v) or v <= 0:
            raise ValueError(f"{name} (1/s) must be finite and > 0, got {v}")
    g = coupling.edge_influence()
    return NODParams(d=d, u=u, alpha=beta + d / u, beta=beta, gamma=g / u, delta=0.0)
