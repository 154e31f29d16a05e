"""NOD analysis: graphs, critical attention, pitchfork, branch selection, cascades."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from console.agents import analysis
from console.agents.graphs import (
    complete,
    degrees,
    erdos_renyi,
    from_csv,
    is_connected,
    laplacian,
    parse_graph_spec,
    path,
    random_geometric,
    ring,
    star,
)
from console.agents.nod import NODParams, OpinionNetwork

SETTINGS = settings(max_examples=25, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])


# -- graphs -----------------------------------------------------------------------------


@pytest.mark.parametrize("build,n,edges", [(ring, 6, 6), (path, 5, 4), (complete, 5, 10),
                                           (star, 6, 5)])
def test_builders_give_symmetric_01_graphs(build, n: int, edges: int) -> None:
    A = build(n)
    assert isinstance(A, sp.csr_matrix) and A.shape == (n, n)
    D = A.toarray()
    assert np.array_equal(D, D.T) and set(np.unique(D)) <= {0.0, 1.0}
    assert np.all(np.diag(D) == 0) and A.nnz == 2 * edges and is_connected(A)


def test_erdos_renyi_is_connected_and_seeded() -> None:
    A1 = erdos_renyi(8, 0.35, np.random.default_rng(4))
    A2 = erdos_renyi(8, 0.35, np.random.default_rng(4))
    assert is_connected(A1) and (A1 != A2).nnz == 0
    with pytest.raises(ValueError, match="connected"):
        erdos_renyi(30, 0.01, np.random.default_rng(0))
    with pytest.raises(ValueError, match="probability"):
        erdos_renyi(5, 1.5, np.random.default_rng(0))


def test_random_geometric_mean_degree() -> None:
    A = random_geometric(5000, 8.0, np.random.default_rng(1))
    assert abs(degrees(A).mean() - 8.0) < 0.3
    D = A[:50, :50].toarray()
    assert np.array_equal(D, D.T) and np.all(np.diag(D) == 0)


def test_from_csv_and_errors(tmp_path: Path) -> None:
    good = tmp_path / "g.csv"
    good.write_text("0,1,0\n1,0,2.5\n0,2.5,0\n")
    A = from_csv(good)
    assert A.toarray()[1, 2] == 2.5 and is_connected(A)
    for name, text, msg in [("rect.csv", "0,1\n1,0\n1,1\n", "square"),
                            ("asym.csv", "0,1\n0,0\n", "symmetric"),
                            ("neg.csv", "0,-1\n-1,0\n", "negative"),
                            ("nan.csv", "0,nan\nnan,0\n", "NaN"),
                            ("txt.csv", "a,b\nc,d\n", "numeric")]:
        f = tmp_path / name
        f.write_text(text)
        with pytest.raises(ValueError, match=msg):
            from_csv(f)
    with pytest.raises(ValueError, match="does not exist"):
        from_csv(tmp_path / "missing.csv")


def test_parse_graph_spec() -> None:
    assert parse_graph_spec("ring:8").nnz == 16
    assert parse_graph_spec("complete:5").nnz == 20
    r1, r2 = parse_graph_spec("random:12:0.4:3"), parse_graph_spec("random:12:0.4:3")
    assert (r1 != r2).nnz == 0 and is_connected(r1)
    assert parse_graph_spec("geometric:200:6:2").shape == (200, 200)
    for bad in ["hexagon:5", "ring", "ring:x", "random:10", "ring:2", "random:5:nan:1"]:
        with pytest.raises(ValueError):
            parse_graph_spec(bad)


def test_laplacian_rows_sum_to_zero() -> None:
    L = laplacian(ring(5)).toarray()
    np.testing.assert_allclose(L.sum(axis=1), 0)
    np.testing.assert_allclose(np.diag(L), 2)


# -- critical attention ------------------------------------------------------------------


@st.composite
def models(draw: st.DrawFn, *, heterogeneous_d: bool = True, bounded_gain: bool = False
           ) -> tuple:
    """(A, params, n_options, rng): a connected graph ≤ 8 nodes and a bifurcating model.

    With ``bounded_gain`` the neighbour couplings are scaled by 1/|λ| of the critical
    eigenvalue, so that saturation sets in at opinions of order one (on a dense graph
    with γ λ_max ≈ 10 the opinionated state at 1.2 u* is only ≈ 0.07 in size).
    """
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    n = draw(st.integers(3, 8))
    A = erdos_renyi(n, draw(st.floats(0.35, 1.0)), rng)
    consensus = draw(st.booleans())
    no = draw(st.sampled_from([2, 3]))
    het = heterogeneous_d and draw(st.booleans())
    scale = 1.0
    if bounded_gain:
        w = np.linalg.eigvalsh(A.toarray())
        scale = 1.0 / (w[-1] if consensus else -w[0])
    g_minus_d = rng.uniform(0.3, 1.5) * (1 if consensus else -1) * scale
    delta = rng.uniform(-0.5, 0.5) * scale
    d = rng.uniform(0.5, 2.0, n) if het else float(rng.uniform(0.5, 2.0))
    params = NODParams(d=d, alpha=float(rng.uniform(0.0, 0.5)),
                       beta=float(rng.uniform(-0.3, 0.2)), gamma=float(delta + g_minus_d),
                       delta=float(delta))
    return A, params, no, rng


@SETTINGS
@given(models())
def test_u_star_is_where_the_jacobian_crosses_zero(case: tuple) -> None:
    """u* from the eigenvalue formula = root in u of max Re λ(J(0)) on the sum-zero subspace."""
    A, params, no, _ = case
    crit = analysis.critical_attention(A, params)
    g = params.gamma - params.delta
    assert crit.mode == ("consensus" if g > 0 else "dissensus")
    if np.ndim(params.d) == 0:
        lam = crit.lambda_max if g > 0 else crit.lambda_min
        assert crit.u_star == pytest.approx(
            params.d / (params.alpha - params.beta + g * lam), rel=1e-12)
    net = OpinionNetwork(A, params, n_options=no)
    u_num = analysis.numerical_critical_attention(net, 2.0 * crit.u_star)
    assert u_num == pytest.approx(crit.u_star, rel=1e-6)
    # The critical eigenvector spans the kernel direction of J(0) at u*: v* ⊗ w, w ∈ 1⊥.
    J = net.jacobian(np.zeros((A.shape[0], no)), crit.u_star)
    w = np.eye(no)[0] - 1.0 / no
    x = np.outer(crit.eigenvector, w).ravel()
    assert np.linalg.norm(J @ x) < 1e-6 * np.linalg.norm(x)
    if crit.mode == "consensus":
        assert np.all(crit.eigenvector > 0)
    assert np.linalg.norm(crit.eigenvector) == pytest.approx(1.0)


def _critical_sign_pattern(Z: np.ndarray) -> np.ndarray:
    """Signs of each agent's component along the dominant option direction.

    The settled state is ≈ c ⊗ w with c over agents and w ∈ 1⊥ over options; w is the top
    right singular vector of Z and c = Z w. For N_o = 2 this is the sign of z[:, 0] up to
    one global sign.
    """
    _, _, Vt = np.linalg.svd(Z)
    return np.sign(Z @ Vt[0])


@SETTINGS
@given(models(heterogeneous_d=False, bounded_gain=True))
def test_neutral_state_below_and_opinions_above_u_star(case: tuple) -> None:
    """0.8 u*: small perturbations decay. 1.2 u*: opinions form, |z| > 0.1, with the mode's signs.

    Sign check: the component of each agent along the dominant option direction (see
    _critical_sign_pattern) is one sign for every agent in consensus, and of both signs in
    dissensus.
    """
    A, params, no, rng = case
    crit = analysis.critical_attention(A, params)
    n = A.shape[0]
    Z0 = 0.01 * rng.standard_normal((n, no))
    Z0 -= Z0.mean(axis=1, keepdims=True)
    d = float(params.d)
    t_end = 120.0 / d  # rates scale with d: 0.2 d is the growth / decay rate at 1.2 / 0.8 u*

    low = OpinionNetwork(A, params.with_static_attention(0.8 * crit.u_star), n_options=no)
    tr = low.solve_ivp(Z0, None, 0.0, t_end, t_eval=np.array([t_end]))
    assert np.max(np.abs(tr.Z[-1])) < 1e-4

    high = OpinionNetwork(A, params.with_static_attention(1.2 * crit.u_star), n_options=no)
    tr = high.solve_ivp(Z0, None, 0.0, 3 * t_end, t_eval=np.array([3 * t_end]), rtol=1e-6,
                        atol=1e-9)
    Z = tr.Z[-1]
    assert np.max(np.abs(Z)) > 0.1
    # Settled: what motion is left is slow against the state (three-option dissensus can
    # creep along a nearly neutral direction for a long time).
    rate = high.opinion_rate(Z, high.initial_attention())
    assert np.max(np.abs(rate)) < 5e-3 * d * np.max(np.abs(Z))
    signs = _critical_sign_pattern(Z)
    if crit.mode == "consensus":
        assert abs(signs.sum()) == n
    else:
        assert np.any(signs > 0) and np.any(signs < 0)


def test_critical_attention_errors() -> None:
    disconnected = sp.block_diag([ring(3), ring(3)]).tocsr()
    with pytest.raises(ValueError, match="disconnected"):
        analysis.critical_attention(disconnected, NODParams())
    with pytest.raises(ValueError, match="no bifurcation"):
        analysis.critical_attention(ring(5), NODParams(alpha=0.0, gamma=0.0))
    with pytest.raises(ValueError, match="symmetric"):
        analysis.critical_attention(np.array([[0, 1, 1], [0, 0, 1], [1, 1, 0]]), NODParams())
    with pytest.raises(ValueError, match="shape"):
        analysis.critical_attention(ring(5), NODParams(d=np.ones(4)))


def test_graph_eigenvectors_of_known_graphs() -> None:
    lmax, vp, lmin, vm = analysis.graph_eigenvectors(ring(6))
    assert lmax == pytest.approx(2.0) and lmin == pytest.approx(-2.0)
    np.testing.assert_allclose(vp, np.full(6, 1 / np.sqrt(6)))
    np.testing.assert_allclose(np.abs(vm), 1 / np.sqrt(6))
    assert np.all(vm[::2] * vm[1::2] < 0)  # alternating: the bipartite dissensus mode
    lmax, vp, _, _ = analysis.graph_eigenvectors(star(5))
    assert lmax == pytest.approx(2.0) and np.argmax(vp) == 0


def test_heterogeneous_d_large_graph_uses_sparse_solver() -> None:
    """420 nodes (sparse eigsh path): formula agrees with the dense generalized problem."""
    rng = np.random.default_rng(3)
    A = parse_graph_spec("random:420:0.02:1")
    d = rng.uniform(0.5, 1.5, 420)
    crit = analysis.critical_attention(A, NODParams(d=d, alpha=0.1, gamma=1.0))
    M = 0.1 * np.eye(420) + A.toarray()
    w = np.linalg.eigvalsh(np.diag(d**-0.5) @ M @ np.diag(d**-0.5))
    assert crit.u_star == pytest.approx(1 / w[-1], rel=1e-8)


def test_linearization_is_on_the_sum_zero_subspace() -> None:
    Q = analysis.sum_zero_basis(4)
    np.testing.assert_allclose(Q.T @ Q, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(Q.sum(axis=0), 0, atol=1e-12)
    net = OpinionNetwork(ring(4), NODParams(d=1.0, alpha=0.2, gamma=1.0), n_options=3)
    J = analysis.linearization(net, 0.5)
    assert J.shape == (8, 8)
    # Analytic spectrum: −d + u (α − β + (γ − δ) λ_k), each twice (N_o − 1 = 2).
    expect = np.sort(np.repeat(-1 + 0.5 * (0.2 + np.array([2.0, 0.0, 0.0, -2.0])), 2))
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(J).real), expect, atol=1e-8)
    assert analysis.max_real_eigenvalue(net, 0.5) == pytest.approx(-1 + 0.5 * 2.2, abs=1e-8)


# -- bifurcation diagram -------------------------------------------------------------------


@pytest.mark.parametrize("spec,gamma", [("ring:6", 1.0), ("random:7:0.5:2", 1.0),
                                        ("random:7:0.5:2", -1.0)])
def test_pitchfork(spec: str, gamma: float) -> None:
    """Stable z = 0 below u*; above: unstable z = 0 and two stable opposite branches."""
    A = parse_graph_spec(spec)
    params = NODParams(d=1.0, alpha=0.1, gamma=gamma)
    u_values = np.linspace(0.0, 3.0, 31)
    diag = analysis.bifurcation_diagram(A, params, 2, u_values)
    u_star = diag.critical.u_star
    neutral = diag.branch("neutral")
    np.testing.assert_array_equal(neutral.stable, neutral.u < u_star)
    plus, minus = diag.branch("+"), diag.branch("−")
    above = u_values[u_values > u_star]
    for br, sign in ((plus, 1), (minus, -1)):
        np.testing.assert_allclose(br.u, above)  # exists exactly above u* (supercritical)
        assert np.all(br.stable)
        assert np.all(np.sign(br.amplitude) == sign)
        assert np.all(np.diff(np.abs(br.amplitude)) > 0)  # grows with u
    np.testing.assert_allclose(plus.states, -minus.states, atol=1e-7)  # odd symmetry
    # Every point is an equilibrium, and the stable one is what a simulation reaches.
    net = OpinionNetwork(A, params.with_static_attention(), n_options=2)
    for Z, u in zip(plus.states, plus.u, strict=True):
        assert np.max(np.abs(net.opinion_rate(Z, u))) < 1e-8
    k = len(plus.u) - 1
    sim = OpinionNetwork(A, params.with_static_attention(plus.u[k]), n_options=2)
    tr = sim.solve_ivp(0.01 * diag.axis, None, 0.0, 200.0, t_eval=np.array([200.0]))
    np.testing.assert_allclose(tr.Z[-1], plus.states[k], atol=1e-5)


@settings(max_examples=10, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(models())
def test_bifurcation_points_are_equilibria(case: tuple) -> None:
    """Any model: neutral stability switches at u*, branch points are equilibria of the flow."""
    A, params, no, _ = case
    crit = analysis.critical_attention(A, params)
    u_values = np.linspace(0.0, 2.5 * crit.u_star, 11)
    diag = analysis.bifurcation_diagram(A, params, no, u_values)
    neutral = diag.branch("neutral")
    off = np.abs(u_values - crit.u_star) > 1e-9 * crit.u_star
    np.testing.assert_array_equal(neutral.stable[off], (u_values < crit.u_star)[off])
    net = OpinionNetwork(A, params.with_static_attention(), n_options=no)
    found = 0
    for label, sign in (("+", 1), ("−", -1)):
        br = diag.branch(label)
        found += br.u.size
        assert np.all(np.sign(br.amplitude) == sign)
        for Z, u in zip(br.states, br.u, strict=True):
            assert np.max(np.abs(net.opinion_rate(Z, u))) < 1e-8
            assert np.max(np.abs(Z.sum(axis=1))) < 1e-12
    assert found > 0


def test_bifurcation_three_options_with_cross_coupling() -> None:
    """N_o = 3 with β, δ ≠ 0: the (N_o − 1)-fold kernel needs the tied-options subspace."""
    A = parse_graph_spec("random:8:0.4:3")
    params = NODParams(d=1.0, beta=0.2, gamma=1.0, delta=0.5)
    diag = analysis.bifurcation_diagram(A, params, 3, np.linspace(0, 4, 21))
    plus = diag.branch("+")
    np.testing.assert_allclose(plus.u, diag.u_values[diag.u_values > diag.critical.u_star])
    assert np.all(plus.stable)
    assert np.all(np.argmax(plus.states[-1], axis=1) == 0)


def test_bifurcation_three_options_and_bad_input() -> None:
    diag = analysis.bifurcation_diagram(ring(5), NODParams(d=1.0, gamma=1.0), 3,
                               np.linspace(0, 2, 11))
    plus = diag.branch("+")
    assert plus.u.min() > diag.critical.u_star and np.all(plus.stable)
    # Agreement on option 0: every agent's strongest option.
    assert np.all(np.argmax(plus.states[-1], axis=1) == 0)
    with pytest.raises(ValueError, match="u_values"):
        analysis.bifurcation_diagram(ring(5), NODParams(), 2, np.array([-1.0, 1.0]))


# -- branch selection -------------------------------------------------------------------


@settings(max_examples=12, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(models(heterogeneous_d=False))
def test_selected_branch_matches_simulation(case: tuple) -> None:
    """Near u*, the input's projection on the critical eigenvector picks the branch."""
    A, params, no, rng = case
    crit = analysis.critical_attention(A, params)
    n = A.shape[0]
    b = 0.01 * rng.standard_normal((n, no))
    h = crit.eigenvector @ (b - b.mean(axis=1, keepdims=True))
    top = np.sort(h)[::-1]
    assume(top[0] - top[1] > 0.3 * np.linalg.norm(b) / np.sqrt(n))  # a clear preference
    choice = analysis.selected_branch(A, params, no, b)
    assert choice == int(np.argmax(h))
    t_end = 200.0 / float(params.d)
    assert analysis.simulated_branch(A, params, no, b, t_end=t_end) == choice


def test_selected_branch_two_options_sign() -> None:
    A = ring(6)
    b = np.zeros((6, 2))
    b[2] = [0.0, 0.05]  # one agent leans to option 1: consensus on option 1
    assert analysis.selected_branch(A, NODParams(gamma=1.0), 2, b) == 1
    # Dissensus on the ring: v− alternates; agent 2 has v−_2 > 0, so the "+" branch is the
    # one where agent 2 holds option 1: selected option (for v− > 0 agents) is 1.
    p = NODParams(gamma=-1.0)
    assert analysis.selected_branch(A, p, 2, b) == 1
    assert analysis.simulated_branch(A, p, 2, b) == 1
    with pytest.raises(ValueError, match="shape"):
        analysis.selected_branch(A, p, 2, np.zeros((6, 3)))


# -- cascades ---------------------------------------------------------------------------

CASCADE_PARAMS = NODParams(d=1.0, u=0.3, alpha=0.0, gamma=1.0, tau_u=10.0, u_min=0.3,
                           u_max=1.0, u_th=0.1, n_hill=2.0)
"""Ring of 20, consensus: u* = d/(γ λ_max) = 0.5 and attention starts at u_min = 0.3.
analysis.cascade_threshold(...) with t_end = 200 s finds b ≈ 0.2334 (1/s) on agent 0, option 0."""


def test_cascade_above_threshold_not_below() -> None:
    net = OpinionNetwork(ring(20), CASCADE_PARAMS, n_options=2)
    assert analysis.critical_attention(ring(20), CASCADE_PARAMS).u_star == pytest.approx(0.5)
    assert analysis.cascade_reached(net, 0, 0, 0.30)
    assert not analysis.cascade_reached(net, 0, 0, 0.18)
    # The same input on option 1 cascades to option 1.
    assert analysis.cascade_reached(net, 5, 1, 0.30)


def test_cascade_threshold_bisection_brackets() -> None:
    net = OpinionNetwork(ring(20), CASCADE_PARAMS, n_options=2)
    th = analysis.cascade_threshold(net, 0, 0, b_lo=0.15, b_hi=0.4, rtol=0.2)
    assert 0.18 < th < 0.30
    with pytest.raises(ValueError, match="b_hi"):
        analysis.cascade_threshold(net, 0, 0, b_lo=0.0, b_hi=0.1)
