"""Nonlinear opinion dynamics (NOD): the group-choice layer of CBPA.

The model of Bizyaeva et al. (TAC 2023) as used in the CBPA paper (§IV-A):

    ż_i = P0 F_i(z),   P0 = I − 11ᵀ/N_o
    F_ij = −d_i z_ij + u_i Σ_l S_jl( Σ_k A_ik^jl z_kl ) + b_ij

with S_jl = S1 on the same option (l = j) and S2 across options (l ≠ j). The common
homogeneous case has A_ii^jj = α, A_ik^jj = γ a_ik, A_ii^jl = β, A_ik^jl = δ a_ik, so

    F_ij = −d_i z_ij + u_i [ S1(α z_ij + γ (A z)_ij) + Σ_{l≠j} S2(β z_il + δ (A z)_il) ] + b_ij.

Attention is static, or dynamic (paper eq. atten_dynam):

    τ_u u̇_i = −u_i + S_u( (1/N_o) Σ_k Σ_l (ā_ik z_kl)² ).

Time is in seconds; d, u, α…δ and b are rates in 1/s (opinions are dimensionless).
Opinions are kept on the sum-zero subspace: the flow preserves it exactly and every
step re-projects to remove floating-point drift, so Σ_j z_ij = 0 to machine precision
however long a run lasts.

Everything here is a pure function of arrays; the tick loop in the runtime uses
:func:`homogeneous_rate` directly with each agent's *received* neighbour sums, so that
an agent's update reads only its own row and the messages in its inbox.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
import scipy.sparse as sp

Saturation = Callable[[np.ndarray], np.ndarray]
"""An odd, increasing, bounded function applied elementwise (tanh by default)."""

InputFn = Callable[[float, np.ndarray, np.ndarray], np.ndarray]
"""b(t, Z, u) -> (N_a, N_o) input array, for time-varying or state-dependent inputs."""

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
        s1: same-option saturation (odd, bounded; tanh by default).
        s2: cross-option saturation (odd, bounded; tanh by default).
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
    s1: Saturation = field(default=np.tanh, repr=False, compare=False)
    s2: Saturation = field(default=np.tanh, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("alpha", "beta", "gamma", "delta"):
            v = getattr(self, name)
            if not np.isfinite(v):
                raise ValueError(f"{name} must be finite, got {v}")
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


def homogeneous_rate(
    Z: np.ndarray,
    M: np.ndarray,
    u: np.ndarray | float,
    b: np.ndarray | float,
    d: np.ndarray | float,
    alpha: float,
    beta: float,
    gamma: float,
    delta: float,
    s1: Saturation = np.tanh,
    s2: Saturation = np.tanh,
) -> np.ndarray:
    """ż = P0 F(z) for the homogeneous model, given the neighbour sums M = A z.

    Args:
        Z: opinions, (N_a, N_o).
        M: Σ_k a_ik z_k for each agent as that agent knows it, (N_a, N_o).
        u: attention per agent (1/s), scalar or (N_a,).
        b: inputs (1/s), scalar or (N_a, N_o).
        d: resistance per agent (1/s), scalar or (N_a,).

    Returns:
        The opinion rate, (N_a, N_o), summing to zero along each row.
    """
    u_col = np.reshape(u, (-1, 1)) if np.ndim(u) else u
    d_col = np.reshape(d, (-1, 1)) if np.ndim(d) else d
    same = s1(alpha * Z + gamma * M)
    cross = s2(beta * Z + delta * M)
    social = same + cross.sum(axis=1, keepdims=True) - cross
    F = u_col * social - d_col * Z + b
    F -= F.mean(axis=1, keepdims=True)
    return F


def attention_drive(
    Z: np.ndarray, attention_adjacency: sp.csr_matrix
) -> np.ndarray:
    """y_i = (1/N_o) Σ_k Σ_l (ā_ik z_kl)², the argument of S_u, (N_a,)."""
    sq = attention_adjacency.multiply(attention_adjacency).tocsr()
    return np.asarray(sq @ (Z * Z).sum(axis=1)).ravel() / Z.shape[1]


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
    a general adjacency tensor with :meth:`from_tensor`.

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
        A = as_sparse(adjacency)
        A.setdiag(0.0)
        A.eliminate_zeros()
        self.adjacency: sp.csr_matrix = A
        self.params = params
        self.n_agents: int = A.shape[0]
        self.n_options: int = int(n_options)
        for name in ("d", "u"):
            v = np.asarray(getattr(params, name))
            if v.ndim and v.shape != (self.n_agents,):
                raise ValueError(
                    f"{name} has shape {v.shape}; expected a scalar or ({self.n_agents},)"
                )
        if attention_adjacency is None:
            attention_adjacency = A + sp.identity(self.n_agents, format="csr")
        self.attention_adjacency: sp.csr_matrix = as_sparse(attention_adjacency)
        if self.attention_adjacency.shape != A.shape:
            raise ValueError("attention_adjacency must have the same shape as adjacency")
        self._sq_attention = self.attention_adjacency.multiply(
            self.attention_adjacency
        ).tocsr()
        self._tensor: sp.csr_matrix | None = None
        self._d = np.broadcast_to(np.asarray(params.d, float), (self.n_agents,)).copy()

    # -- construction -------------------------------------------------------------------

    @classmethod
    def from_tensor(
        cls,
        tensor: np.ndarray,
        params: NODParams,
        attention_adjacency: np.ndarray | sp.spmatrix | None = None,
    ) -> OpinionNetwork:
        """A network with a general adjacency tensor A_ik^jl, shape (N_a, N_a, N_o, N_o).

        The tensor's entries replace α…δ of ``params`` (only d, u, attention and the
        saturations are used). The graph used for attention and analysis is the pattern
        of inter-agent entries.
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
        p = self.params
        A = self.adjacency.toarray()
        same = np.eye(no)
        out = (
            A[:, :, None, None] * (p.gamma * same + p.delta * (1 - same))
            + np.eye(n)[:, :, None, None] * (p.alpha * same + p.beta * (1 - same))
        )
        return out

    # -- dynamics -----------------------------------------------------------------------

    def _check(self, Z: np.ndarray) -> np.ndarray:
        Z = np.asarray(Z, dtype=float)
        if Z.shape != (self.n_agents, self.n_options):
            raise ValueError(
                f"opinions have shape {Z.shape}; expected ({self.n_agents}, {self.n_options})"
            )
        return Z

    def _inputs(self, b: np.ndarray | float | InputFn, t: float, Z: np.ndarray,
                u: np.ndarray) -> np.ndarray | float:
        if callable(b):
            return np.asarray(b(t, Z, u), dtype=float)
        return b

    def opinion_rate(self, Z: np.ndarray, u: np.ndarray | float,
                     b: np.ndarray | float = 0.0) -> np.ndarray:
        """ż = P0 F(z) for the whole network, (N_a, N_o)."""
        p = self.params
        if self._tensor is None:
            M = np.asarray(self.adjacency @ Z)
            return homogeneous_rate(Z, M, u, b, self._d, p.alpha, p.beta, p.gamma,
                                    p.delta, p.s1, p.s2)
        n, no = self.n_agents, self.n_options
        X = np.asarray(self._tensor @ Z.ravel()).reshape(n, no, no)
        same = np.eye(no, dtype=bool)
        S = np.where(same, p.s1(X), p.s2(X)).sum(axis=2)
        u_col = np.reshape(u, (-1, 1)) if np.ndim(u) else u
        F = -self._d[:, None] * Z + u_col * S + b
        return project(F)

    def attention_rate(self, Z: np.ndarray, u: np.ndarray) -> np.ndarray:
        """u̇ = (−u + S_u(y)) / τ_u, (N_a,); zeros when attention is static."""
        if not self.params.dynamic_attention:
            return np.zeros_like(u)
        y = np.asarray(self._sq_attention @ (Z * Z).sum(axis=1)).ravel() / self.n_options
        return (self.params.attention_saturation(y) - u) / self.params.tau

    def rate(self, Z: np.ndarray, u: np.ndarray | float | None = None,
             b: np.ndarray | float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """The right-hand side (ż, u̇) at opinions Z (N_a, N_o) and attention u (N_a,)."""
        Z = self._check(Z)
        u_arr = self.initial_attention() if u is None else np.broadcast_to(
            np.asarray(u, float), (self.n_agents,)
        )
        return self.opinion_rate(Z, u_arr, b), self.attention_rate(Z, u_arr)

    def initial_attention(self) -> np.ndarray:
        """The attention vector given by ``params.u``, (N_a,)."""
        return np.broadcast_to(np.asarray(self.params.u, float), (self.n_agents,)).copy()

    def step(self, Z: np.ndarray, u: np.ndarray | float | None, b: np.ndarray | float,
             dt: float, method: Method = "rk4", t: float = 0.0
             ) -> tuple[np.ndarray, np.ndarray]:
        """Advance (Z, u) by dt seconds with fixed-step Euler or RK4; returns new arrays.

        ``b`` may be an array or a callable b(t, Z, u). The result is re-projected onto
        the sum-zero subspace.
        """
        if not np.isfinite(dt) or dt <= 0:
            raise ValueError(f"dt must be finite and > 0 s, got {dt}")
        Z = self._check(Z)
        u0 = self.initial_attention() if u is None else np.broadcast_to(
            np.asarray(u, float), (self.n_agents,)
        ).copy()

        def f(tt: float, ZZ: np.ndarray, uu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            bb = self._inputs(b, tt, ZZ, uu)
            return self.opinion_rate(ZZ, uu, bb), self.attention_rate(ZZ, uu)

        if method == "euler":
            dZ, du = f(t, Z, u0)
            Zn, un = Z + dt * dZ, u0 + dt * du
        elif method == "rk4":
            k1z, k1u = f(t, Z, u0)
            k2z, k2u = f(t + dt / 2, Z + dt / 2 * k1z, u0 + dt / 2 * k1u)
            k3z, k3u = f(t + dt / 2, Z + dt / 2 * k2z, u0 + dt / 2 * k2u)
            k4z, k4u = f(t + dt, Z + dt * k3z, u0 + dt * k3u)
            Zn = Z + dt / 6 * (k1z + 2 * k2z + 2 * k3z + k4z)
            un = u0 + dt / 6 * (k1u + 2 * k2u + 2 * k3u + k4u)
        else:
            raise ValueError(f"unknown integration method {method!r}; use 'euler' or 'rk4'")
        return project(Zn), un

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
        u = self.initial_attention() if u0 is None else np.broadcast_to(
            np.asarray(u0, float), (self.n_agents,)
        ).copy()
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
        """Integrate with scipy's adaptive ``solve_ivp`` (LSODA), for analysis."""
        from scipy.integrate import solve_ivp

        n, no = self.n_agents, self.n_options
        Z0 = project(self._check(Z0))
        u_init = self.initial_attention() if u0 is None else np.broadcast_to(
            np.asarray(u0, float), (n,)
        ).copy()

        def f(t: float, y: np.ndarray) -> np.ndarray:
            Z = y[: n * no].reshape(n, no)
            u = y[n * no:]
            bb = self._inputs(b, t, Z, u)
            return np.concatenate(
                [self.opinion_rate(Z, u, bb).ravel(), self.attention_rate(Z, u)]
            )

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


def _saturate(S: Saturation, x: np.ndarray) -> None:
    """x ← S(x) in place (no temporary for numpy ufuncs such as tanh)."""
    if isinstance(S, np.ufunc):
        S(x, out=x)
    else:
        np.copyto(x, S(x))


class HomogeneousStepper:
    """A preallocated fixed-step Euler kernel for the homogeneous model (fleet-scale runs).

    Computes the same update as ``network.step(Z, u, b, dt, method="euler")`` but in
    place, with scratch arrays allocated once: per step one sparse product A Z, one or
    two saturations (the cross-option one is skipped when β = δ = 0, since S2 is odd and
    S2(0) = 0) and a few in-place passes. Row-wise sums and means over the N_o options are
    small (N_o × N_o) matrix products, much faster in numpy than reductions or
    broadcasts along a short last axis. One projection at the end, on Z + dt F, applies
    P0 to the rate and removes floating-point drift (Z is on the sum-zero subspace).

    Args:
        network: a homogeneous :class:`OpinionNetwork` (not built ``from_tensor``).
        dt: the step (s).
    """

    def __init__(self, network: OpinionNetwork, dt: float) -> None:
        if network._tensor is not None:
            raise ValueError("HomogeneousStepper needs a homogeneous network (no tensor)")
        if not np.isfinite(dt) or dt <= 0:
            raise ValueError(f"dt must be finite and > 0 s, got {dt}")
        self.network = network
        self.dt = float(dt)
        n, no = network.n_agents, network.n_options
        p = network.params
        self._A = network.adjacency
        d = network._d
        # Scalars where the agents agree: a scalar multiply beats a column broadcast.
        self._d: float | np.ndarray = float(d[0]) if np.all(d == d[0]) else d[:, None].copy()
        u0 = network.initial_attention()
        self._u0: float | np.ndarray = float(u0[0]) if np.all(u0 == u0[0]) else u0[:, None]
        self._cross = not (p.beta == 0.0 and p.delta == 0.0)
        self._dynamic = p.dynamic_attention
        self._same = np.empty((n, no))
        self._tmp = np.empty((n, no))
        self._P0 = np.eye(no) - 1.0 / no
        self._C = np.ones((no, no)) - np.eye(no)  # x ↦ Σ_{l≠j} x_l

    def advance(self, Z: np.ndarray, u: np.ndarray | float | None = None,
                b: np.ndarray | float = 0.0) -> None:
        """Advance opinions Z (N_a, N_o) by one step, in place.

        Args:
            Z: opinions, C-contiguous float array, updated in place.
            u: attention (1/s): None for the network's static ``params.u``; with dynamic
                attention an (N_a,) float array, updated in place.
            b: inputs (1/s), scalar or (N_a, N_o).
        """
        p = self.network.params
        same, tmp = self._same, self._tmp
        M = self._A @ Z
        if self._dynamic:
            if u is None or np.ndim(u) != 1:
                raise ValueError("dynamic attention needs u as an (N_a,) array to update")
            du = self.network.attention_rate(Z, u)
            u_col: float | np.ndarray = np.reshape(u, (-1, 1))
        elif u is None:
            u_col = self._u0
        else:
            u_col = np.reshape(u, (-1, 1)) if np.ndim(u) else float(u)
        # same = S1(α Z + γ M)
        np.multiply(Z, p.alpha, out=same)
        np.multiply(M, p.gamma, out=tmp)
        same += tmp
        _saturate(p.s1, same)
        if self._cross:
            # social = same + Σ_{l≠j} S2(β z_il + δ M_il)
            np.multiply(Z, p.beta, out=tmp)
            M *= p.delta
            tmp += M
            _saturate(p.s2, tmp)
            np.matmul(tmp, self._C, out=M)
            same += M
        # F = u social − d Z + b (unprojected), then Z ← P0 (Z + dt F)
        same *= u_col
        np.multiply(Z, self._d, out=tmp)
        same -= tmp
        if np.ndim(b) or b != 0:
            same += b
        same *= self.dt
        same += Z
        np.matmul(same, self._P0, out=Z)
        if self._dynamic:
            u += self.dt * du  # type: ignore[operator]

    def step(self, Z: np.ndarray, u: np.ndarray | float | None = None,
             b: np.ndarray | float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """One Euler step on copies: (Z_next, u_next), like :meth:`OpinionNetwork.step`."""
        Zn = np.array(self.network._check(Z), dtype=float, order="C", copy=True)
        un = (self.network.initial_attention() if u is None
              else np.broadcast_to(np.asarray(u, float), (self.network.n_agents,)).copy())
        self.advance(Zn, un if self._dynamic else (None if u is None else un), b)
        return Zn, un


def scalar_two_option_rate(
    z: np.ndarray,
    adjacency: np.ndarray | sp.spmatrix,
    u: np.ndarray | float,
    b: np.ndarray | float,
    d: np.ndarray | float = 1.0,
    alpha: float = 0.0,
    gamma: float = 1.0,
    beta: float = 0.0,
    delta: float = 0.0,
    s1: Saturation = np.tanh,
    s2: Saturation = np.tanh,
) -> np.ndarray:
    """The two-option scalar form (paper eq. 2optionNOD), z_i := z_i1 = −z_i2.

        ż_i = −d_i z_i + u_i [ S1(α z_i + γ Σ_k a_ik z_k) − S2(β z_i + δ Σ_k a_ik z_k) ] + b_i

    With β = δ = 0 this is the paper's form ż_i = −d_i z_i + u_i Ŝ(α z_i + Σ_k γ_ik z_k) + b_i.
    It equals the general model with N_o = 2 for odd S2, where b_i = (b_i1 − b_i2)/2.
    """
    A = as_sparse(adjacency)
    m = np.asarray(A @ z).ravel()
    return -np.asarray(d) * z + np.asarray(u) * (
        s1(alpha * z + gamma * m) - s2(beta * z + delta * m)
    ) + b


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


def strongest_option(
    Z: np.ndarray, threshold: float = 0.0, previous: np.ndarray | None = None
) -> Decision:
    """The strongest option per agent, first index on ties (paper eq. 1).

    An agent whose largest opinion is at most ``threshold`` is undecided: it keeps its
    ``previous`` option (or the strongest one when there is no previous choice).
    """
    Z = np.asarray(Z, dtype=float)
    best = np.argmax(Z, axis=1)  # numpy returns the first maximum: the paper's tie rule
    undecided = Z[np.arange(Z.shape[0]), best] <= threshold
    if previous is not None:
        best = np.where(undecided, np.asarray(previous), best)
    return Decision(best.astype(np.int64), undecided)
