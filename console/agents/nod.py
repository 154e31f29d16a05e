"""Nonlinear opinion dynamics (NOD): the group-choice layer of CBPA.

The model of Bizyaeva et al. (TAC 2023) as used in the CBPA paper (§IV-A):

    ż_i = P0 F_i(z),   P0 = I − 11ᵀ/N_o
    F_ij = −d_i z_ij + u_i Σ_l S( Σ_k A_ik^jl z_kl ) + b_ij

with S = tanh. Between the homogeneous case below and the general tensor, agents may
carry option-pair matrices (:attr:`NODParams.self_coupling`, ``neighbour_coupling``):
A_ii^jl = C_self^jl, A_ik^jl = a_ik C_nb^jl, one saturation per acting option l, held or
recomputed neighbour sums alike (seek-and-sample's search/sample/migrate couplings).
The common homogeneous case has A_ii^jj = α, A_ik^jj = γ a_ik,
A_ii^jl = β, A_ik^jl = δ a_ik, so

    F_ij = −d_i z_ij + u_i [ S(α z_ij + γ (A z)_ij) + Σ_{l≠j} S(β z_il + δ (A z)_il) ] + b_ij.

Attention is static, or dynamic (paper eq. atten_dynam):

    τ_u u̇_i = −u_i + S_u( (1/N_o) Σ_k Σ_l (ā_ik z_kl)² ).

Time is in seconds; d, u, α…δ and b are rates in 1/s (opinions are dimensionless).
Opinions are kept on the sum-zero subspace: the flow preserves it exactly and every
step re-projects to remove floating-point drift, so Σ_j z_ij = 0 to machine precision
however long a run lasts.

**One integrator.** The compiled :func:`_step` is the only place opinions are
integrated: :func:`nod_step` wraps it for :class:`OpinionNetwork` (analysis, the CLI
lab), the CTF team and the benchmarks, and the runtime's tick calls it from its own
compiled agents stage (``console.runtime._agents_step``: inputs, step and choice of
option in one call). What differs between them is only where an agent's neighbour
sums come from, a :class:`Coupling`:

* :class:`HeldCoupling` — the sums Σ_k a_ik z_k as received in the agent's inbox, held
  over the step: each agent integrates its own (z_i, u_i) from its own row and its
  messages, as onboard (the runtime);
* :class:`GraphCoupling` — the sums recomputed from the whole network's opinions at every
  stage of the step: the network's ODE (analysis, trajectories, the CTF team's table).

The right-hand side is one compiled kernel (numba, cached on disk), a plain loop over
agents and options that reads as the equation above. It also applies each agent's
*available options*: an unavailable option's opinion is held at 0 and the projection
acts on the available ones only.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Literal, Protocol

import numba
import numpy as np
import scipy.sparse as sp

from console.agents._rows import row_views

InputFn = Callable[[float, np.ndarray, np.ndarray], np.ndarray]
"""b(t, Z, u) -> (N_a, N_o) input array, for time-varying or state-dependent inputs
(sampled once per step by :meth:`OpinionNetwork.step`; at every evaluation by
:meth:`OpinionNetwork.solve_ivp`)."""

Method = Literal["euler", "rk4"]


def project(Z: np.ndarray) -> np.ndarray:
    """Apply P0 row-wise: subtract each agent's mean opinion (a new array)."""
    return Z - Z.mean(axis=-1, keepdims=True)


def hill(y: np.ndarray, u_min: float | np.ndarray, u_max: float | np.ndarray,
         u_th: float | np.ndarray, n: float | np.ndarray) -> np.ndarray:
    """S_u(y) = u_min + (u_max − u_min) yⁿ / (u_thⁿ + yⁿ) for y ≥ 0 (negative y as 0).

    The parameters may be scalars or per-agent arrays broadcasting against ``y``.
    """
    y = np.maximum(y, 0.0)
    yn = y**n
    return u_min + (u_max - u_min) * yn / (u_th**n + yn)


@dataclass(frozen=True)
class HillSaturation:
    """Attention saturation S_u(y) = u_min + (u_max − u_min) yⁿ / (u_thⁿ + yⁿ).

    Attributes:
        u_min: attention with no opinionated neighbours (1/s); below u* for cascades.
        u_max: attention as y → ∞ (1/s); above u*.
        u_th: half-activation level of y (dimensionless, squared opinion units).
        n: Hill exponent (dimensionless, ≥ 1).
    """

    u_min: float = 0.5
    u_max: float = 1.5
    u_th: float = 0.1
    n: float = 2.0

    def __post_init__(self) -> None:
        for name in ("u_min", "u_max", "u_th", "n"):
            v = getattr(self, name)
            if not np.isfinite(v):
                raise ValueError(f"attention {name} must be finite, got {v}")
        if self.u_min < 0 or self.u_max < self.u_min:
            raise ValueError(
                f"attention needs 0 ≤ u_min ≤ u_max, got u_min={self.u_min}, u_max={self.u_max}"
            )
        if self.u_th <= 0:
            raise ValueError(f"attention u_th must be > 0, got {self.u_th}")
        if self.n < 1:
            raise ValueError(f"attention Hill exponent n must be ≥ 1, got {self.n}")

    def __call__(self, y: np.ndarray) -> np.ndarray:
        return hill(y, self.u_min, self.u_max, self.u_th, self.n)


_ATTENTION_KEYS = ("tau_u", "u_min", "u_max", "u_th", "n_hill")


@dataclass(frozen=True)
class NODParams:
    """Parameters of the homogeneous NOD model.

    Attention is static (u fixed) unless any of ``tau_u``, ``u_min``, ``u_max``, ``u_th``
    or ``n_hill`` is given; then it follows the Hill-saturated attention dynamics, with
    the unspecified ones taking the authors' onboard defaults (τ_u 10 s, u_min 0.5,
    u_max 1.5, u_th 0.1, n 2).

    Attributes:
        d: resistance to forming opinions (1/s), > 0; a scalar or one value per agent.
        u: attention (1/s), ≥ 0; the static value, or the initial value when dynamic.
        alpha: self, same-option coupling (A_ii^jj), ≥ 0.
        beta: self, cross-option coupling (A_ii^jl).
        gamma: neighbour, same-option coupling (A_ik^jj / a_ik).
        delta: neighbour, cross-option coupling (A_ik^jl / a_ik).
        tau_u: attention time constant (s), > 0.
        u_min, u_max, u_th, n_hill: the Hill saturation S_u (see :class:`HillSaturation`).
        self_coupling: A_ii^jl as an (N_o, N_o) matrix (row j: the option whose opinion
            changes, column l: the option whose opinion acts), or None for α on the
            diagonal and β off it.
        neighbour_coupling: A_ik^jl / a_ik as an (N_o, N_o) matrix, or None for γ on the
            diagonal and δ off it. With either matrix the model is eq. (op_dynam1) with
            the tensor A_ik^jl = C_self^jl [i = k] + a_ik C_nb^jl: one saturation per
            acting option l, F_ij = −d z_ij + u Σ_l S(C_self^jl z_il + C_nb^jl (A z)_il)
            + b_ij, and α…δ are not used.

    The saturation S of the opinion coupling is tanh, as in the authors' implementation.
    """

    d: float | np.ndarray = 1.0
    u: float | np.ndarray = 1.0
    alpha: float = 0.0
    beta: float = 0.0
    gamma: float = 1.0
    delta: float = 0.0
    tau_u: float | None = None
    u_min: float | None = None
    u_max: float | None = None
    u_th: float | None = None
    n_hill: float | None = None
    self_coupling: tuple[tuple[float, ...], ...] | None = None
    neighbour_coupling: tuple[tuple[float, ...], ...] | None = None

    def __post_init__(self) -> None:
        for name in ("alpha", "beta", "gamma", "delta"):
            v = getattr(self, name)
            if not np.isfinite(v):
                raise ValueError(f"{name} must be finite, got {v}")
        sizes = set()
        for name in ("self_coupling", "neighbour_coupling"):
            m = getattr(self, name)
            if m is None:
                continue
            a = np.asarray(m, dtype=float)
            if a.ndim != 2 or a.shape[0] != a.shape[1] or a.shape[0] < 2:
                raise ValueError(f"{name} must be an (N_o, N_o) matrix, N_o ≥ 2, got "
                                 f"shape {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{name} has NaN or infinite entries")
            sizes.add(a.shape[0])
            object.__setattr__(self, name, tuple(tuple(float(x) for x in r) for r in a))
        if len(sizes) > 1:
            raise ValueError("self_coupling and neighbour_coupling must have the same size")
        if self.self_coupling is not None and np.any(np.diag(self.self_coupling) < 0):
            raise ValueError("self_coupling's diagonal (self-reinforcement) must be ≥ 0")
        if self.alpha < 0:
            raise ValueError(f"alpha (self-reinforcement) must be ≥ 0, got {self.alpha}")
        d = np.asarray(self.d, dtype=float)
        if not np.all(np.isfinite(d)) or np.any(d <= 0):
            raise ValueError(f"d (resistance) must be finite and > 0, got {self.d}")
        u = np.asarray(self.u, dtype=float)
        if not np.all(np.isfinite(u)) or np.any(u < 0):
            raise ValueError(f"u (attention) must be finite and ≥ 0, got {self.u}")
        if self.tau_u is not None and (not np.isfinite(self.tau_u) or self.tau_u <= 0):
            raise ValueError(f"tau_u must be finite and > 0 s, got {self.tau_u}")
        if self.dynamic_attention:
            self.attention_saturation  # validates the Hill parameters  # noqa: B018

    @property
    def dynamic_attention(self) -> bool:
        """True when any attention-dynamics parameter was given."""
        return any(getattr(self, k) is not None for k in _ATTENTION_KEYS)

    @property
    def tau(self) -> float:
        """The attention time constant in use (s)."""
        return 10.0 if self.tau_u is None else float(self.tau_u)

    @property
    def attention_saturation(self) -> HillSaturation:
        """The Hill function S_u, with defaults for parameters not given."""
        dflt = HillSaturation()
        return HillSaturation(
            u_min=dflt.u_min if self.u_min is None else float(self.u_min),
            u_max=dflt.u_max if self.u_max is None else float(self.u_max),
            u_th=dflt.u_th if self.u_th is None else float(self.u_th),
            n=dflt.n if self.n_hill is None else float(self.n_hill),
        )

    @property
    def has_pair_couplings(self) -> bool:
        """True when an option-pair coupling matrix replaces α…δ."""
        return self.self_coupling is not None or self.neighbour_coupling is not None

    def pair_couplings(self, n_options: int) -> tuple[np.ndarray, np.ndarray]:
        """(C_self, C_nb), each (N_o, N_o): the given matrices, or α/β and γ/δ as matrices."""
        same = np.eye(n_options)
        out = []
        for m, on, off in ((self.self_coupling, self.alpha, self.beta),
                           (self.neighbour_coupling, self.gamma, self.delta)):
            if m is None:
                out.append(on * same + off * (1.0 - same))
            else:
                a = np.array(m, dtype=float)
                if a.shape != (n_options, n_options):
                    raise ValueError(f"coupling matrix is {a.shape}; the model has "
                                     f"{n_options} options")
                out.append(a)
        return out[0], out[1]

    def with_static_attention(self, u: float | np.ndarray | None = None) -> NODParams:
        """A copy with attention dynamics switched off (and optionally a new u)."""
        return replace(
            self,
            u=self.u if u is None else u,
            tau_u=None,
            u_min=None,
            u_max=None,
            u_th=None,
            n_hill=None,
        )


def as_sparse(adjacency: np.ndarray | sp.spmatrix | sp.sparray) -> sp.csr_matrix:
    """Validate a square, finite adjacency matrix and return it as CSR."""
    A = sp.csr_matrix(adjacency, dtype=float)
    if A.shape[0] != A.shape[1]:
        raise ValueError(f"adjacency must be square, got shape {A.shape}")
    if not np.all(np.isfinite(A.data)):
        raise ValueError("adjacency has NaN or infinite entries")
    return A


_NO_PAIRS = np.zeros((1, 2, 1, 1))

_P_ROWS = ("d", "alpha", "beta", "gamma", "delta", "dynamic", "tau_u", "u_min", "u_max",
           "u_th", "n_hill", "u_static", "threshold")
"""The rows of :class:`AgentParams`' array, as the kernels read them."""


class AgentParams:
    """Per-agent NOD parameters: one (13, N) float array, a row per parameter.

    Each parameter is a view of its row, so the runtime edits them in place
    (``params.alpha[agents] = v``) and the compiled step reads :attr:`rows` as it is,
    without packing.

    Attributes:
        d: resistance (1/s), > 0. u_static: attention when static (1/s), ≥ 0.
        alpha, beta, gamma, delta: couplings (1/s per unit opinion).
        dynamic: 1.0 where attention follows τ_u u̇ = −u + S_u(y), 0.0 where static.
        tau_u: attention time constant (s). u_min, u_max, u_th, n_hill: S_u.
        threshold: undecided threshold on the strongest opinion (dimensionless).
        pairs: None for the homogeneous model (α…δ), or the option-pair couplings of
            eq. (op_dynam1), (N, 2, N_o, N_o): ``pairs[i, 0]`` = C_self (A_ii^jl),
            ``pairs[i, 1]`` = C_nb (A_ik^jl / a_ik) of agent i; then α…δ are not read.
    """

    # Views of the rows (properties made below from _P_ROWS).
    d: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    gamma: np.ndarray
    delta: np.ndarray
    dynamic: np.ndarray
    tau_u: np.ndarray
    u_min: np.ndarray
    u_max: np.ndarray
    u_th: np.ndarray
    n_hill: np.ndarray
    u_static: np.ndarray
    threshold: np.ndarray

    def __init__(self, rows: np.ndarray, pairs: np.ndarray | None = None) -> None:
        rows = np.array(rows, dtype=np.float64, order="C")
        if rows.ndim != 2 or rows.shape[0] != len(_P_ROWS):
            raise ValueError(f"AgentParams needs ({len(_P_ROWS)}, N) rows, got {rows.shape}")
        self.rows = rows
        self.pairs: np.ndarray | None = None
        if pairs is not None:
            pairs = np.array(pairs, dtype=np.float64, order="C")
            n = rows.shape[1]
            if (pairs.ndim != 4 or pairs.shape[:2] != (n, 2)
                    or pairs.shape[2] != pairs.shape[3]):
                raise ValueError(f"pairs must be ({n}, 2, N_o, N_o), got {pairs.shape}")
            if not np.all(np.isfinite(pairs)):
                raise ValueError("pairs has NaN or infinite entries")
            self.pairs = pairs

    @classmethod
    def from_nod(cls, p: NODParams, n: int, threshold: float = 0.0) -> AgentParams:
        """Broadcast fleet-wide :class:`NODParams` to per-agent rows for n agents (and
        to per-agent option-pair matrices when ``p`` has them)."""
        s = p.attention_saturation
        values = {"d": p.d, "alpha": p.alpha, "beta": p.beta, "gamma": p.gamma,
                  "delta": p.delta, "dynamic": float(p.dynamic_attention), "tau_u": p.tau,
                  "u_min": s.u_min, "u_max": s.u_max, "u_th": s.u_th, "n_hill": s.n,
                  "u_static": p.u, "threshold": threshold}
        rows = np.array([np.broadcast_to(np.asarray(values[k], dtype=float), (n,))
                         for k in _P_ROWS])
        if not p.has_pair_couplings:
            return cls(rows)
        m = p.self_coupling if p.self_coupling is not None else p.neighbour_coupling
        pair = np.stack(p.pair_couplings(len(m)))
        return cls(rows, np.broadcast_to(pair, (n, *pair.shape)))

    @property
    def n_agents(self) -> int:
        """How many agents the rows describe."""
        return int(self.rows.shape[1])

    def copy(self) -> AgentParams:
        """A deep copy."""
        return AgentParams(self.rows, self.pairs)

    def row(self, i: int) -> dict[str, Any]:
        """Agent i's parameters as plain values (with its coupling matrices if any)."""
        out: dict[str, Any] = {("u" if k == "u_static" else k): float(self.rows[r, i])
                               for r, k in enumerate(_P_ROWS)}
        out["dynamic_attention"] = bool(out.pop("dynamic"))
        if self.pairs is not None:
            out["self_coupling"] = self.pairs[i, 0].tolist()
            out["neighbour_coupling"] = self.pairs[i, 1].tolist()
        return out

    def kernel_pairs(self) -> tuple[bool, np.ndarray]:
        """(use the option-pair matrices?, the (N, 2, N_o, N_o) array or a dummy)."""
        return (False, _NO_PAIRS) if self.pairs is None else (True, self.pairs)


row_views(AgentParams, _P_ROWS)


class Coupling(Protocol):
    """Where the neighbour terms of a step come from, as the compiled step reads them.

    ``kernel_args()`` returns the tuple the kernel unpacks: (held, M, y, a_ptr, a_idx,
    a_val, s_ptr, s_idx, s_val, self_weight, tensor, t_ptr, t_idx, t_val):

    * held: True to use the fixed sums M_ij = Σ_{k≠i} a_ik z_kj (N, N_o) and
      y_i = Σ_{k≠i} ā_ik² |z_k|² (N,) over the whole step; False to recompute them
      from the network at every stage, with the adjacency a (CSR: ptr, idx, val, no
      diagonal) and the squared attention adjacency s = ā∘ā (CSR, no diagonal);
    * self_weight: ā_ii², (N,): how much an agent's own opinion strength drives its
      attention;
    * tensor: True for the general model X_ijl = Σ_k A_ik^jl z_kl, the tensor as CSR
      rows (i, j, l) over columns (k, l); then α…δ are not used.
    """

    def kernel_args(self) -> tuple[Any, ...]:
        """The coupling as the kernel's tuple (see the class docstring)."""
        ...


_NO_INT = np.zeros(1, dtype=np.int64)
_NO_FLOAT = np.zeros(1)
_NO_SUMS = np.zeros((1, 1))


@dataclass(frozen=True)
class HeldCoupling:
    """Neighbour sums as an agent received them, held fixed over the step (onboard).

    Attributes:
        M: Σ_k a_ik z_k over agent i's fresh reports, (N, N_o).
        y: Σ_k |z_k|² over the same reports, (N,).
        self_weight: ā_ii², (N,); 1 (an agent attends to its own opinion strength).
    """

    M: np.ndarray
    y: np.ndarray
    self_weight: np.ndarray

    @classmethod
    def of(cls, M: np.ndarray, y: np.ndarray | None = None) -> HeldCoupling:
        """Held sums with unit self weight; y = 0 when attention is static anyway."""
        M = np.ascontiguousarray(M, dtype=float)
        y = np.zeros(M.shape[0]) if y is None else np.ascontiguousarray(y, dtype=float)
        return cls(M, y, np.ones(M.shape[0]))

    def kernel_args(self) -> tuple[Any, ...]:
        """The held sums; no graph."""
        return (True, self.M, self.y, _NO_INT, _NO_INT, _NO_FLOAT, _NO_INT, _NO_INT,
                _NO_FLOAT, self.self_weight, False, _NO_INT, _NO_INT, _NO_FLOAT)


def _csr_parts(A: sp.csr_matrix) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(indptr, indices, data) as int64 / float64 arrays for the kernel."""
    return (A.indptr.astype(np.int64), A.indices.astype(np.int64),
            A.data.astype(np.float64))


class GraphCoupling:
    """Neighbour sums from the whole network's current opinions (the network ODE).

    Args:
        adjacency: a_ik, (N, N): a scipy sparse matrix, or a dense array (a team of a
            few boats: made into the kernel's arrays without scipy); the diagonal is
            ignored (α and β are the self couplings).
        attention_adjacency: ā_ik, (N, N); defaults to the adjacency with unit self
            loops, so an agent attends to its own and its neighbours' opinion strength.
        tensor: a general adjacency tensor as CSR rows (i, j, l) over columns (k, l), for
            :meth:`OpinionNetwork.from_tensor`; None for the homogeneous model.
    """

    def __init__(self, adjacency: np.ndarray | sp.spmatrix | sp.sparray,
                 attention_adjacency: np.ndarray | sp.spmatrix | sp.sparray | None = None,
                 tensor: sp.csr_matrix | None = None) -> None:
        t = (_NO_INT, _NO_INT, _NO_FLOAT) if tensor is None else _csr_parts(tensor)
        if isinstance(adjacency, np.ndarray) and attention_adjacency is None:
            A = _dense_square(adjacency)
            self._args = (False, _NO_SUMS, _NO_FLOAT, *_dense_csr(A), *_dense_csr(A * A),
                          np.ones(A.shape[0]), tensor is not None, *t)
            return
        A = as_sparse(adjacency)
        A.setdiag(0.0)
        A.eliminate_zeros()
        n = A.shape[0]
        att = (A + sp.identity(n, format="csr")) if attention_adjacency is None else (
            as_sparse(attention_adjacency))
        if att.shape != A.shape:
            raise ValueError("attention_adjacency must have the same shape as adjacency")
        self.adjacency: sp.csr_matrix = A
        self.attention_adjacency: sp.csr_matrix = sp.csr_matrix(att)
        sq = self.attention_adjacency.multiply(self.attention_adjacency).tocsr()
        self_weight = np.ascontiguousarray(sq.diagonal(), dtype=float)
        sq.setdiag(0.0)
        sq.eliminate_zeros()
        self._args = (False, _NO_SUMS, _NO_FLOAT, *_csr_parts(A), *_csr_parts(sq),
                      self_weight, tensor is not None, *t)

    def kernel_args(self) -> tuple[Any, ...]:
        """The network's CSR arrays."""
        return self._args


def _dense_square(adjacency: np.ndarray) -> np.ndarray:
    """A validated dense square adjacency without its diagonal (a new array)."""
    A = np.array(adjacency, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"adjacency must be square, got shape {A.shape}")
    if not np.all(np.isfinite(A)):
        raise ValueError("adjacency has NaN or infinite entries")
    np.fill_diagonal(A, 0.0)
    return A


def _dense_csr(A: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(indptr, indices, data) of a dense matrix's non-zero entries, row by row."""
    rows, cols = np.nonzero(A)
    ptr = np.zeros(A.shape[0] + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=A.shape[0]), out=ptr[1:])
    return ptr, cols.astype(np.int64), A[rows, cols]


@numba.njit(cache=True)
def _neighbor_sums(Z: np.ndarray, a_ptr: np.ndarray, a_idx: np.ndarray, a_val: np.ndarray,
                   s_ptr: np.ndarray, s_idx: np.ndarray, s_val: np.ndarray, M: np.ndarray,
                   y: np.ndarray) -> None:
    """M = A Z and y = (ā∘ā) |Z|² over the neighbours (k ≠ i), from the CSR arrays."""
    n, no = Z.shape
    for i in range(n):
        for j in range(no):
            M[i, j] = 0.0
        for p in range(a_ptr[i], a_ptr[i + 1]):
            k, w = a_idx[p], a_val[p]
            for j in range(no):
                M[i, j] += w * Z[k, j]
        acc = 0.0
        for p in range(s_ptr[i], s_ptr[i + 1]):
            k = s_idx[p]
            sq = 0.0
            for j in range(no):
                sq += Z[k, j] * Z[k, j]
            acc += s_val[p] * sq
        y[i] = acc


@numba.njit(cache=True)
def _rates(Z: np.ndarray, u: np.ndarray, b: np.ndarray, avail: np.ndarray, held: bool,
           M0: np.ndarray, y0: np.ndarray, a_ptr: np.ndarray, a_idx: np.ndarray,
           a_val: np.ndarray, s_ptr: np.ndarray, s_idx: np.ndarray, s_val: np.ndarray,
           self_w: np.ndarray, tensor: bool, t_ptr: np.ndarray, t_idx: np.ndarray,
           t_val: np.ndarray, P: np.ndarray, use_pairs: bool, pairs: np.ndarray,
           M: np.ndarray, y: np.ndarray, S: np.ndarray, dZ: np.ndarray, du: np.ndarray
           ) -> None:
    """(ż, u̇) into dZ (N, N_o) and du (N,), agent by agent.

    Homogeneous model, over agent i's available options j:
        F_ij = −d z_ij + u [tanh(α z_ij + γ M_ij) + Σ_{l≠j} tanh(β z_il + δ M_il)] + b_ij;
    option-pair matrices (``use_pairs``, C_self = pairs[i, 0], C_nb = pairs[i, 1]):
        F_ij = −d z_ij + u Σ_l tanh(C_self^jl z_il + C_nb^jl M_il) + b_ij
    (l over the available options, as the homogeneous form's cross terms);
    general model (``tensor``): F_ij = −d z_ij + u Σ_l tanh(X_ijl) + b_ij. Then
    ż_i = F_i minus its mean over the available options (0 on the others), and
        u̇_i = (S_u(y_i) − u_i) / τ_u,  y_i = (ā_ii² |z_i|² + Σ_{k≠i} ā_ik² |z_k|²) / N_o,
    0 where attention is static. The coupling arrays are :class:`Coupling`'s, P the
    :attr:`AgentParams.rows` (rows of :data:`_P_ROWS`); M, y and S (N_o,) are scratch.
    """
    d, alpha, beta, gamma, delta, dynamic, tau, u_min, u_max, u_th, n_hill = P[:11]
    if held:
        Ms, ys = M0, y0
    else:
        _neighbor_sums(Z, a_ptr, a_idx, a_val, s_ptr, s_idx, s_val, M, y)
        Ms, ys = M, y
    n, no = Z.shape
    for i in range(n):
        n_av = 0
        total = 0.0
        if tensor or use_pairs:
            for j in range(no):
                if avail[i, j]:
                    social = 0.0
                    for l in range(no):
                        if tensor:
                            r = (i * no + j) * no + l
                            x = 0.0
                            for p in range(t_ptr[r], t_ptr[r + 1]):
                                c = t_idx[p]
                                x += t_val[p] * Z[c // no, c % no]
                            social += np.tanh(x)
                        elif avail[i, l]:
                            social += np.tanh(pairs[i, 0, j, l] * Z[i, l]
                                              + pairs[i, 1, j, l] * Ms[i, l])
                    f = u[i] * social - d[i] * Z[i, j] + b[i, j]
                    dZ[i, j] = f
                    total += f
                    n_av += 1
                else:
                    dZ[i, j] = 0.0
        else:
            cross_sum = 0.0
            for j in range(no):
                if avail[i, j]:
                    S[j] = np.tanh(beta[i] * Z[i, j] + delta[i] * Ms[i, j])
                    cross_sum += S[j]
            for j in range(no):
                if avail[i, j]:
                    same = np.tanh(alpha[i] * Z[i, j] + gamma[i] * Ms[i, j])
                    f = u[i] * (same + cross_sum - S[j]) - d[i] * Z[i, j] + b[i, j]
                    dZ[i, j] = f
                    total += f
                    n_av += 1
                else:
                    dZ[i, j] = 0.0
        mean = total / n_av if n_av > 0 else 0.0
        sq = 0.0
        for j in range(no):
            if avail[i, j]:
                dZ[i, j] -= mean
            sq += Z[i, j] * Z[i, j]
        if dynamic[i] != 0.0:
            yy = max((self_w[i] * sq + ys[i]) / no, 0.0)
            yn = yy ** n_hill[i]
            s_u = u_min[i] + (u_max[i] - u_min[i]) * yn / (u_th[i] ** n_hill[i] + yn)
            du[i] = (s_u - u[i]) / tau[i]
        else:
            du[i] = 0.0


@numba.njit(cache=True)
def _axpy(Z: np.ndarray, u: np.ndarray, c: float, kz: np.ndarray, ku: np.ndarray,
          Z_out: np.ndarray, u_out: np.ndarray) -> None:
    """(Z_out, u_out) = (Z + c kz, u + c ku), element by element (the outputs may be Z, u)."""
    n, no = Z.shape
    for i in range(n):
        for j in range(no):
            Z_out[i, j] = Z[i, j] + c * kz[i, j]
        u_out[i] = u[i] + c * ku[i]


@numba.njit(cache=True)
def _step(Z: np.ndarray, u: np.ndarray, b: np.ndarray, avail: np.ndarray, held: bool,
          M0: np.ndarray, y0: np.ndarray, a_ptr: np.ndarray, a_idx: np.ndarray,
          a_val: np.ndarray, s_ptr: np.ndarray, s_idx: np.ndarray, s_val: np.ndarray,
          self_w: np.ndarray, tensor: bool, t_ptr: np.ndarray, t_idx: np.ndarray,
          t_val: np.ndarray, P: np.ndarray, use_pairs: bool, pairs: np.ndarray, h: float,
          substeps: int, euler: bool) -> None:
    """Advance Z (N, N_o) and u (N,) in place by ``substeps`` Euler or RK4 steps of h s,
    then project Z onto each agent's available options' sum-zero subspace and clip u ≥ 0.
    The other arguments are :func:`_rates`'.
    """
    cpl = (held, M0, y0, a_ptr, a_idx, a_val, s_ptr, s_idx, s_val, self_w, tensor, t_ptr,
           t_idx, t_val, P, use_pairs, pairs)
    n, no = Z.shape
    M, y, S = np.empty((n, no)), np.empty(n), np.empty(no)
    k1, k2, k3, k4 = np.empty((n, no)), np.empty((n, no)), np.empty((n, no)), np.empty((n, no))
    q1, q2, q3, q4 = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    Zs, us = np.empty((n, no)), np.empty(n)
    for _ in range(substeps):
        _rates(Z, u, b, avail, *cpl, M, y, S, k1, q1)
        if euler:
            _axpy(Z, u, h, k1, q1, Z, u)
            continue
        _axpy(Z, u, 0.5 * h, k1, q1, Zs, us)
        _rates(Zs, us, b, avail, *cpl, M, y, S, k2, q2)
        _axpy(Z, u, 0.5 * h, k2, q2, Zs, us)
        _rates(Zs, us, b, avail, *cpl, M, y, S, k3, q3)
        _axpy(Z, u, h, k3, q3, Zs, us)
        _rates(Zs, us, b, avail, *cpl, M, y, S, k4, q4)
        # Z += h/6 (k1 + 2 k2 + 2 k3 + k4), and u likewise.
        for i in range(n):
            for j in range(no):
                Z[i, j] += h / 6.0 * (k1[i, j] + 2.0 * k2[i, j] + 2.0 * k3[i, j] + k4[i, j])
            u[i] += h / 6.0 * (q1[i] + 2.0 * q2[i] + 2.0 * q3[i] + q4[i])
    # Remove floating-point drift off the sum-zero subspace; unavailable opinions are 0.
    for i in range(n):
        total, n_av = 0.0, 0
        for j in range(no):
            if avail[i, j]:
                total += Z[i, j]
                n_av += 1
        for j in range(no):
            Z[i, j] = Z[i, j] - total / n_av if avail[i, j] else 0.0
        u[i] = max(u[i], 0.0)


def _prepare(Z: np.ndarray, u: np.ndarray | float, b: np.ndarray | float,
             available: np.ndarray | None) -> tuple[np.ndarray, ...]:
    """Fresh C-contiguous float64 Z (N, N_o) and u (N,) (the kernel updates them in
    place), b (N, N_o) and the bool mask of available options."""
    Z = np.array(Z, dtype=np.float64, order="C")
    if Z.ndim != 2:
        raise ValueError(f"opinions must be (N, N_o), got shape {Z.shape}")
    n, no = Z.shape
    u = np.full(n, float(u)) if np.ndim(u) == 0 else np.array(u, dtype=np.float64)
    if u.shape != (n,):
        raise ValueError(f"attention must be a scalar or ({n},), got shape {u.shape}")
    if not (isinstance(b, np.ndarray) and b.shape == (n, no) and b.dtype == np.float64
            and b.flags.c_contiguous):
        b = np.ascontiguousarray(np.broadcast_to(np.asarray(b, dtype=np.float64), (n, no)))
    if available is None:
        avail = np.ones((n, no), dtype=np.bool_)
    else:
        avail = np.ascontiguousarray(available, dtype=np.bool_)
        if avail.shape != (n, no) or not avail.any(axis=1).all():
            raise ValueError("available must be (N, N_o) with at least one option per agent")
    return Z, u, b, avail


def _checked_pairs(params: AgentParams, n_options: int) -> tuple[bool, np.ndarray]:
    """The params' option-pair matrices for the kernel, checked against N_o."""
    use, pairs = params.kernel_pairs()
    if use and pairs.shape[2] != n_options:
        raise ValueError(f"the coupling matrices are {pairs.shape[2]}×{pairs.shape[3]}; "
                         f"the opinions have {n_options} options")
    return use, pairs


def nod_rates(Z: np.ndarray, u: np.ndarray | float, b: np.ndarray | float,
              params: AgentParams, coupling: Coupling, available: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
    """The right-hand side (ż, u̇) at (Z, u), the same kernel :func:`nod_step` integrates.

    Args:
        Z: opinions (N, N_o). u: attention (N,) 1/s. b: inputs (N, N_o) 1/s.
        params: per-agent parameters. coupling: the neighbour sums.
        available: (N, N_o) bool, None for all options available.

    Returns:
        ż (N, N_o), summing to zero over each agent's available options, and u̇ (N,).
    """
    Z, u, b, avail = _prepare(Z, u, b, available)
    n, no = Z.shape
    dZ, du = np.empty((n, no)), np.empty(n)
    _rates(Z, u, b, avail, *coupling.kernel_args(), params.rows,
           *_checked_pairs(params, no), np.empty((n, no)), np.empty(n), np.empty(no), dZ, du)
    return dZ, du


def nod_step(
    Z: np.ndarray,
    u: np.ndarray | float,
    b: np.ndarray | float,
    params: AgentParams,
    coupling: Coupling,
    h: float,
    *,
    available: np.ndarray | None = None,
    method: Method = "rk4",
    substeps: int = 1,
) -> tuple[np.ndarray, np.ndarray]:
    """Advance opinions and attention by ``substeps`` steps of h seconds: the one integrator.

    Inputs are held over the step (sampled once, as onboard). The whole step is one call
    of a compiled kernel, so it costs a few microseconds for a handful of boats and runs
    near the cost of its saturations for a large fleet.

    Args:
        Z: opinions (N, N_o). u: attention (N,) 1/s; static agents keep theirs.
        b: inputs (1/s), a scalar or (N, N_o).
        params: per-agent parameters. coupling: held or graph neighbour sums.
        h: step (s), > 0.
        available: (N, N_o) bool, None for all; unavailable opinions are held at 0.
        method: ``rk4`` (classic fourth order) or ``euler``.
        substeps: how many steps of h to take (≥ 1).

    Returns:
        New (Z, u): Z on the sum-zero subspace of each agent's available options, u ≥ 0.
    """
    if not np.isfinite(h) or h <= 0:
        raise ValueError(f"dt must be finite and > 0 s, got {h}")
    if method not in ("rk4", "euler"):
        raise ValueError(f"unknown integration method {method!r}; use 'euler' or 'rk4'")
    if int(substeps) != substeps or substeps < 1:
        raise ValueError(f"substeps must be a positive integer, got {substeps}")
    Z, u, b, avail = _prepare(Z, u, b, available)
    _step(Z, u, b, avail, *coupling.kernel_args(), params.rows,
          *_checked_pairs(params, Z.shape[1]), float(h), int(substeps), method == "euler")
    return Z, u


@dataclass(frozen=True)
class Trajectory:
    """A simulated opinion trajectory.

    Attributes:
        t: sample times (s), (T,).
        Z: opinions at those times, (T, N_a, N_o).
        u: attention at those times (1/s), (T, N_a).
    """

    t: np.ndarray
    Z: np.ndarray
    u: np.ndarray


class OpinionNetwork:
    """NOD on a fixed graph: the model for analysis, simulation and the CLI lab.

    Built from an adjacency matrix (dense or scipy sparse, weights allowed, no self loops
    needed: the diagonal is ignored in favour of α and β) and :class:`NODParams`, or from
    a general adjacency tensor with :meth:`from_tensor`. Every step goes through
    :func:`nod_step` with a :class:`GraphCoupling`, the integrator the runtime uses.

    Args:
        adjacency: a_ik, (N_a, N_a).
        params: the homogeneous coupling parameters and attention.
        n_options: N_o ≥ 2.
        attention_adjacency: ā for the attention dynamics, (N_a, N_a); defaults to the
            adjacency with self loops, so an agent attends to its own and its
            neighbours' opinion strength.
    """

    def __init__(
        self,
        adjacency: np.ndarray | sp.spmatrix | sp.sparray,
        params: NODParams,
        n_options: int = 2,
        attention_adjacency: np.ndarray | sp.spmatrix | sp.sparray | None = None,
    ) -> None:
        if int(n_options) != n_options or n_options < 2:
            raise ValueError(f"n_options must be an integer ≥ 2, got {n_options}")
        self.coupling = GraphCoupling(as_sparse(adjacency), attention_adjacency)
        self.adjacency: sp.csr_matrix = self.coupling.adjacency
        self.attention_adjacency: sp.csr_matrix = self.coupling.attention_adjacency
        self.params = params
        self.n_agents: int = self.adjacency.shape[0]
        self.n_options: int = int(n_options)
        for name in ("d", "u"):
            v = np.asarray(getattr(params, name))
            if v.ndim and v.shape != (self.n_agents,):
                raise ValueError(
                    f"{name} has shape {v.shape}; expected a scalar or ({self.n_agents},)"
                )
        self.agent_params = AgentParams.from_nod(params, self.n_agents)
        self._tensor: sp.csr_matrix | None = None

    # -- construction -------------------------------------------------------------------

    @classmethod
    def from_tensor(
        cls,
        tensor: np.ndarray,
        params: NODParams,
        attention_adjacency: np.ndarray | sp.spmatrix | None = None,
    ) -> OpinionNetwork:
        """A network with a general adjacency tensor A_ik^jl, shape (N_a, N_a, N_o, N_o).

        The tensor's entries replace α…δ of ``params`` (only d, u and attention are
        used). The graph used for attention and analysis is the pattern of inter-agent
        entries.
        """
        T = np.asarray(tensor, dtype=float)
        if T.ndim != 4 or T.shape[0] != T.shape[1] or T.shape[2] != T.shape[3]:
            raise ValueError(f"tensor must have shape (N, N, No, No), got {T.shape}")
        if not np.all(np.isfinite(T)):
            raise ValueError("tensor has NaN or infinite entries")
        n, _, no, _ = T.shape
        pattern = (np.abs(T).sum(axis=(2, 3)) > 0).astype(float)
        np.fill_diagonal(pattern, 0.0)
        net = cls(pattern, params, n_options=no, attention_adjacency=attention_adjacency)
        # Row (i, j, l), column (k, l): X_ijl = Σ_k A_ik^jl z_kl.
        i, k, j, l = np.nonzero(T)
        rows = (i * no + j) * no + l
        cols = k * no + l
        net._tensor = sp.csr_matrix(
            (T[i, k, j, l], (rows, cols)), shape=(n * no * no, n * no)
        )
        net.coupling = GraphCoupling(net.adjacency, net.attention_adjacency, net._tensor)
        return net

    def tensor(self) -> np.ndarray:
        """The adjacency tensor A_ik^jl as a dense (N_a, N_a, N_o, N_o) array."""
        n, no = self.n_agents, self.n_options
        if self._tensor is not None:
            dense = self._tensor.toarray().reshape(n, no, no, n, no)
            out = np.zeros((n, n, no, no))
            for l in range(no):
                out[:, :, :, l] = dense[:, :, l, :, l].transpose(0, 2, 1)
            return out
        c_self, c_nb = self.params.pair_couplings(no)
        A = self.adjacency.toarray()
        return A[:, :, None, None] * c_nb + np.eye(n)[:, :, None, None] * c_self

    # -- dynamics -----------------------------------------------------------------------

    def _check(self, Z: np.ndarray) -> np.ndarray:
        Z = np.asarray(Z, dtype=float)
        if Z.shape != (self.n_agents, self.n_options):
            raise ValueError(
                f"opinions have shape {Z.shape}; expected ({self.n_agents}, {self.n_options})"
            )
        return Z

    def _attention(self, u: np.ndarray | float | None) -> np.ndarray:
        if u is None:
            return self.initial_attention()
        return np.array(np.broadcast_to(np.asarray(u, float), (self.n_agents,)))

    def rates(self, Z: np.ndarray, u: np.ndarray | float | None = None,
              b: np.ndarray | float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """The right-hand side (ż, u̇) at opinions Z (N_a, N_o) and attention u (N_a,)."""
        return nod_rates(self._check(Z), self._attention(u), b, self.agent_params,
                         self.coupling)

    def rate(self, Z: np.ndarray, u: np.ndarray | float | None = None,
             b: np.ndarray | float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Alias of :meth:`rates` (ż, u̇)."""
        return self.rates(Z, u, b)

    def opinion_rate(self, Z: np.ndarray, u: np.ndarray | float,
                     b: np.ndarray | float = 0.0) -> np.ndarray:
        """ż = P0 F(z) for the whole network, (N_a, N_o)."""
        return self.rates(Z, u, b)[0]

    def attention_rate(self, Z: np.ndarray, u: np.ndarray) -> np.ndarray:
        """u̇ = (−u + S_u(y)) / τ_u, (N_a,); zeros when attention is static."""
        return self.rates(Z, u)[1]

    def initial_attention(self) -> np.ndarray:
        """The attention vector given by ``params.u``, (N_a,)."""
        return np.broadcast_to(np.asarray(self.params.u, float), (self.n_agents,)).copy()

    def step(self, Z: np.ndarray, u: np.ndarray | float | None,
             b: np.ndarray | float | InputFn, dt: float, method: Method = "rk4",
             t: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Advance (Z, u) by dt seconds with fixed-step Euler or RK4; returns new arrays.

        ``b`` may be an array or a callable b(t, Z, u), sampled at the start of the step
        and held over it (as onboard). The result is on the sum-zero subspace.
        """
        Z, uu = self._check(Z), self._attention(u)
        bb = b(t, Z, uu) if callable(b) else b
        return nod_step(Z, uu, bb, self.agent_params, self.coupling, dt, method=method)

    def simulate(self, Z0: np.ndarray, u0: np.ndarray | float | None,
                 b: np.ndarray | float | InputFn, t_end: float, dt: float = 0.05,
                 method: Method = "rk4", record_every: int = 1) -> Trajectory:
        """Integrate from (Z0, u0) to t_end seconds with a fixed step dt.

        Returns every ``record_every``-th sample, always including t = 0 and the end.
        """
        if not np.isfinite(t_end) or t_end <= 0:
            raise ValueError(f"t_end must be finite and > 0 s, got {t_end}")
        if not np.isfinite(dt) or dt <= 0:
            raise ValueError(f"dt must be finite and > 0 s, got {dt}")
        if int(record_every) != record_every or record_every < 1:
            raise ValueError(f"record_every must be an integer ≥ 1, got {record_every}")
        n_steps = max(1, round(t_end / dt))
        Z = project(self._check(Z0))
        u = self._attention(u0)
        ts, Zs, us = [0.0], [Z.copy()], [u.copy()]
        for s in range(1, n_steps + 1):
            Z, u = self.step(Z, u, b, dt, method=method, t=(s - 1) * dt)
            if s % record_every == 0 or s == n_steps:
                ts.append(s * dt)
                Zs.append(Z.copy())
                us.append(u.copy())
        return Trajectory(np.asarray(ts), np.stack(Zs), np.stack(us))

    def solve_ivp(self, Z0: np.ndarray, u0: np.ndarray | float | None,
                  b: np.ndarray | float | InputFn, t_end: float,
                  t_eval: np.ndarray | None = None, rtol: float = 1e-8,
                  atol: float = 1e-10) -> Trajectory:
        """Integrate the same right-hand side with scipy's adaptive LSODA, for analysis."""
        from scipy.integrate import solve_ivp

        n, no = self.n_agents, self.n_options
        Z0 = project(self._check(Z0))
        u_init = self._attention(u0)

        def f(t: float, y: np.ndarray) -> np.ndarray:
            Z = y[: n * no].reshape(n, no)
            u = y[n * no:]
            dZ, du = self.rates(Z, u, b(t, Z, u) if callable(b) else b)
            return np.concatenate([dZ.ravel(), du])

        sol = solve_ivp(f, (0.0, t_end), np.concatenate([Z0.ravel(), u_init]),
                        method="LSODA", t_eval=t_eval, rtol=rtol, atol=atol)
        if not sol.success:
            raise RuntimeError(f"solve_ivp failed: {sol.message}")
        Y = sol.y.T
        Zs = project(Y[:, : n * no].reshape(-1, n, no))
        return Trajectory(sol.t, Zs, Y[:, n * no:])

    def jacobian(self, Z: np.ndarray, u: np.ndarray | float, b: np.ndarray | float = 0.0,
                 eps: float = 1e-6) -> np.ndarray:
        """Numerical Jacobian of ż (static attention) by central differences.

        Returns an (N_a·N_o, N_a·N_o) matrix; restrict it to the sum-zero subspace with
        :func:`console.agents.analysis` helpers for stability questions.
        """
        Z = self._check(Z)
        n = Z.size
        J = np.empty((n, n))
        flat = Z.ravel()
        for c in range(n):
            e = np.zeros(n)
            e[c] = eps
            fp = self.opinion_rate((flat + e).reshape(Z.shape), u, b).ravel()
            fm = self.opinion_rate((flat - e).reshape(Z.shape), u, b).ravel()
            J[:, c] = (fp - fm) / (2 * eps)
        return J


@dataclass(frozen=True)
class Decision:
    """The option each agent acts on.

    Attributes:
        option: index of the chosen option per agent, (N_a,) int.
        undecided: True where the strongest opinion was below the threshold and the
            agent kept its previous option, (N_a,) bool.
    """

    option: np.ndarray
    undecided: np.ndarray


@numba.njit(cache=True)
def _strongest(Z: np.ndarray, avail: np.ndarray, threshold: np.ndarray,
               previous: np.ndarray, has_previous: bool, option: np.ndarray,
               undecided: np.ndarray) -> None:
    """Per agent i: the first strongest available option (an unavailable option counts
    as −∞; a NaN opinion wins, as in ``np.argmax``), undecided where its opinion is at
    most ``threshold[i]``, and then the previous option, if it is available, in its
    place. Writes ``option`` (N,) int64 and ``undecided`` (N,) bool."""
    n, no = Z.shape
    for i in range(n):
        best = 0
        top = Z[i, 0] if avail[i, 0] else -np.inf
        if not np.isnan(top):
            for j in range(1, no):
                v = Z[i, j] if avail[i, j] else -np.inf
                if np.isnan(v):
                    best, top = j, v
                    break
                if v > top:
                    best, top = j, v
        und = top <= threshold[i]
        if und and has_previous and avail[i, previous[i]]:
            best = previous[i]
        option[i] = best
        undecided[i] = und


def strongest_option(
    Z: np.ndarray, threshold: float | np.ndarray = 0.0, previous: np.ndarray | None = None,
    available: np.ndarray | None = None,
) -> Decision:
    """The strongest option per agent, first index on ties (paper eq. 1).

    An agent whose largest opinion is at most ``threshold`` is undecided: it keeps its
    ``previous`` option (or the strongest one when there is no previous choice, or when
    its previous option is not available). ``available`` (N, N_o) bool, None for all:
    only available options are chosen from.
    """
    Z = np.ascontiguousarray(Z, dtype=float)
    if Z.ndim != 2 or Z.shape[1] == 0:
        raise ValueError(f"opinions must be (N, N_o) with N_o ≥ 1, got shape {Z.shape}")
    n, no = Z.shape
    avail = (np.ones((n, no), dtype=np.bool_) if available is None
             else np.ascontiguousarray(available, dtype=np.bool_))
    if avail.shape != (n, no):
        raise ValueError(f"available must be ({n}, {no}), got shape {avail.shape}")
    thr = np.ascontiguousarray(np.broadcast_to(np.asarray(threshold, dtype=float), (n,)))
    prev = (np.zeros(n, dtype=np.int64) if previous is None
            else np.ascontiguousarray(previous, dtype=np.int64))
    if prev.shape != (n,) or (n and (prev.min() < 0 or prev.max() >= no)):
        raise ValueError(f"previous must be ({n},) option indices in [0, {no})")
    option, undecided = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.bool_)
    _strongest(Z, avail, thr, prev, previous is not None, option, undecided)
    return Decision(option, undecided)
