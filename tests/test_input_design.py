"""Input design (paper §V reductions, §VI equal cost burden)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from console.agents.analysis import linearization
from console.agents.graphs import erdos_renyi, laplacian, ring
from console.agents.input_design import (
    consensus_reduction_input,
    consensus_reduction_params,
    grad_f_obs,
    hessian_f_unobs,
    mean_field_restriction,
    second_order_rate,
)
from console.agents.nod import OpinionNetwork


def _costs(z: np.ndarray, a: np.ndarray, c: np.ndarray) -> np.ndarray:
    """A smooth κ_i(z_i) = a_i z_i + c_i z_i² + 1 (each agent's cost of its own opinion)."""
    return a * z + c * z * z + 1.0


def _f_obs(z: np.ndarray, a: np.ndarray, c: np.ndarray) -> float:
    n = z.size
    return float((1 - 1 / n) ** 2 * np.sum(_costs(z, a, c) ** 2))


def _f_total(z: np.ndarray, a: np.ndarray, c: np.ndarray) -> float:
    k = _costs(z, a, c)
    return float(np.sum((k - k.mean()) ** 2))


@settings(max_examples=25, deadline=None, derandomize=True)
@given(st.integers(2, 8), st.integers(0, 2**32 - 1))
def test_grad_f_obs_is_the_gradient_of_f_obs(n: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    a, c, z = rng.normal(size=n), rng.normal(size=n), rng.normal(size=n)
    g = grad_f_obs(_costs(z, a, c), a + 2 * c * z)
    h = 1e-6
    fd = np.array([(_f_obs(z + h * e, a, c) - _f_obs(z - h * e, a, c)) / (2 * h)
                   for e in np.eye(n)])
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-8)


def test_hessian_follows_the_papers_formula() -> None:
    n = 4
    dk = np.array([1.0, 2.0, -1.0, 0.5])
    H = hessian_f_unobs(dk)
    assert np.all(np.diag(H) == 0)
    coef = -(2 / n) * (1 - 1 / n)
    assert H[0, 1] == pytest.approx(coef * 2.0) and H[2, 3] == pytest.approx(coef * -0.5)
    np.testing.assert_array_equal(H, H.T)
    # The mixed-derivative matrix form gives the same H.
    np.testing.assert_allclose(hessian_f_unobs(np.outer(dk, dk)), H)


def test_hessian_off_diagonal_against_the_exact_hessian() -> None:
    """What the paper's H is, exactly: the off-diagonal of the true Hessian up to (1 − 1/N).

    With κ_i depending on z_i only, f_obs has no mixed terms, so the mixed partials of
    f_unobs are those of the whole cost Σ(κ_i − κ̄)², namely −(2/N) κ_i'κ_j'. The
    paper's −(2/N)(1 − 1/N) κ_i'κ_j' is that times (1 − 1/N): same sign pattern and
    same eigenvectors, scaled. (The paper also sets the diagonal to 0.)
    """
    rng = np.random.default_rng(7)
    n = 5
    a, c, z = rng.normal(size=n), rng.normal(size=n), rng.normal(size=n)
    dk = a + 2 * c * z
    h = 1e-4
    E = np.eye(n)
    exact = np.array([[(_f_total(z + h * (E[i] + E[j]), a, c)
                        - _f_total(z + h * (E[i] - E[j]), a, c)
                        - _f_total(z - h * (E[i] - E[j]), a, c)
                        + _f_total(z - h * (E[i] + E[j]), a, c)) / (4 * h * h)
                       for j in range(n)] for i in range(n)])
    H = hessian_f_unobs(dk)
    off = ~np.eye(n, dtype=bool)
    np.testing.assert_allclose(exact[off], -(2 / n) * np.outer(dk, dk)[off], rtol=1e-5)
    np.testing.assert_allclose(H[off], (1 - 1 / n) * exact[off], rtol=1e-5)


@pytest.mark.parametrize("n", [2, 5, 9])
def test_homogeneous_consensus_spectrum(n: int) -> None:
    """Paper: "eigenvalues of H are N − 1 (once) and −1 (N − 1 times)" — normalised.

    For homogeneous agents κ_i' = c, so every off-diagonal entry of H equals
    h = −(2/N)(1 − 1/N) c² < 0 and H = h (11ᵀ − I). The paper's statement is about the
    structure 11ᵀ − I = H / h = −H/|h|: eigenvalue N − 1 once, along 1, and −1 with
    multiplicity N − 1. H itself has h (N − 1) < 0 along 1 and −h > 0 on 1⊥, so the flow
    dż = −η H dz grows along 1 — consensus — as the paper says.
    """
    c = 0.7
    H = hessian_f_unobs(np.full(n, c))
    h = -(2 / n) * (1 - 1 / n) * c**2
    w, V = np.linalg.eigh(H / h)
    np.testing.assert_allclose(w, [-1.0] * (n - 1) + [n - 1.0], atol=1e-12)
    np.testing.assert_allclose(np.abs(V[:, -1]), 1 / np.sqrt(n), atol=1e-12)
    wh = np.linalg.eigvalsh(H)
    np.testing.assert_allclose(wh, sorted([h * (n - 1)] + [-h] * (n - 1)), atol=1e-12)


def test_second_order_flow_reaches_consensus_with_sign_of_minus_grad() -> None:
    """dż = −η H dz − η∇f_obs from 0: the state grows along 1 with sign −sign(1ᵀ∇f_obs)."""
    n, eta = 6, 1.0
    H = hessian_f_unobs(np.full(n, 1.0))
    rng = np.random.default_rng(2)
    for shift in (0.05, -0.05):
        g = shift + 0.01 * rng.standard_normal(n)
        sol = solve_ivp(lambda t, x, g=g: second_order_rate(x, H, g, eta), (0, 40), np.zeros(n),
                        rtol=1e-9, atol=1e-12)
        x = sol.y[:, -1]
        assert np.all(np.sign(x) == -np.sign(g.sum()))
        assert np.linalg.norm(x - x.mean()) < 0.05 * np.linalg.norm(x)  # along 1


def test_mean_field_restriction_keeps_edges_only() -> None:
    A = ring(5)
    H = hessian_f_unobs(np.arange(1.0, 6.0))
    Ht = mean_field_restriction(H, A)
    D = A.toarray()
    np.testing.assert_array_equal(Ht[D == 1], H[D == 1])
    assert np.all(Ht[D == 0] == 0)
    with pytest.raises(ValueError, match="shape"):
        mean_field_restriction(H, ring(4))


def test_bad_inputs_are_rejected() -> None:
    with pytest.raises(ValueError, match="shape"):
        grad_f_obs(np.ones(3), np.ones(4))
    with pytest.raises(ValueError, match="finite"):
        grad_f_obs(np.array([np.nan]), np.array([1.0]))
    with pytest.raises(ValueError, match="N ≥ 2"):
        hessian_f_unobs(np.ones((2, 3)))
    with pytest.raises(ValueError, match="eta"):
        second_order_rate(np.zeros(2), np.zeros((2, 2)), np.zeros(2), eta=-1.0)


# -- §V: reduction to consensus + gradient descent ------------------------------------


@settings(max_examples=15, deadline=None, derandomize=True)
@given(st.integers(3, 8), st.integers(0, 2**32 - 1))
def test_reduced_model_linearises_to_minus_laplacian(n: int, seed: int) -> None:
    """α = 0, u = 1, γ = a_ij, d_i = deg(i): the Jacobian at 0 (two options, scalar form) is −L."""
    rng = np.random.default_rng(seed)
    A = erdos_renyi(n, 0.5, rng)
    W = rng.uniform(0.5, 2.0, (n, n))
    A = A.multiply((W + W.T) / 2).tocsr()  # symmetric edge weights a_ij = γ_ij
    net = OpinionNetwork(A, consensus_reduction_params(A), n_options=2)
    # The sum-zero basis for two options is ±(1, −1)/√2, so the scalar coordinate is
    # z_i1 √2 and the restricted Jacobian is the scalar one.
    J = linearization(net, 1.0)
    np.testing.assert_allclose(J, -laplacian(A).toarray(), atol=1e-8)


def test_reduced_model_flow_matches_distributed_gradient_descent() -> None:
    """NOD with input −η∇F (quadratic F) follows ż = −L z − η∇F for small z."""
    rng = np.random.default_rng(5)
    n, eta = 6, 0.5
    A = erdos_renyi(n, 0.6, rng)
    L = laplacian(A).toarray()
    Qm = rng.normal(size=(n, n))
    Q = Qm @ Qm.T / n + np.eye(n)  # F(z) = ½ zᵀ Q z − cᵀ z, convex
    c = 1e-3 * rng.normal(size=n)

    def grad_F(z: np.ndarray) -> np.ndarray:
        return Q @ z - c

    net = OpinionNetwork(A, consensus_reduction_params(A), n_options=2)
    z0 = 1e-3 * rng.normal(size=n)
    t_eval = np.linspace(0, 10, 21)
    nod = net.solve_ivp(np.column_stack([z0, -z0]), None,
                        lambda t, Z, u: consensus_reduction_input(grad_F(Z[:, 0]), eta),
                        10.0, t_eval=t_eval, rtol=1e-10, atol=1e-14)
    ref = solve_ivp(lambda t, z: -L @ z - eta * grad_F(z), (0, 10), z0, t_eval=t_eval,
                    rtol=1e-10, atol=1e-14)
    scale = np.max(np.abs(ref.y))
    err = np.max(np.abs(nod.Z[:, :, 0] - ref.y.T))
    assert err < 1e-4 * scale  # tanh(x) = x − x³/3: relative error O(z²) ≈ 1e-6
    assert np.max(np.abs(nod.Z[-1, :, 0] - nod.Z[0, :, 0])) > 0.1 * scale  # it moved
