"""Properties of the NOD model itself (console.agents.nod)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from console.agents.graphs import erdos_renyi
from console.agents.nod import (
    AgentParams,
    GraphCoupling,
    HeldCoupling,
    HillSaturation,
    NODParams,
    OpinionNetwork,
    nod_step,
    strongest_option,
)

SETTINGS = settings(max_examples=25, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])


@st.composite
def networks(draw: st.DrawFn, *, dynamic: bool | None = None) -> tuple[OpinionNetwork,
                                                                       np.random.Generator]:
    """A random connected graph (≤ 8 agents) with random couplings, d and u per agent."""
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    n = draw(st.integers(3, 8))
    no = draw(st.integers(2, 4))
    A = erdos_renyi(n, draw(st.floats(0.4, 1.0)), rng)
    het = draw(st.booleans())
    d = rng.uniform(0.5, 2.0, n) if het else float(rng.uniform(0.5, 2.0))
    u = rng.uniform(0.0, 3.0, n) if het else float(rng.uniform(0.0, 3.0))
    dyn = draw(st.booleans()) if dynamic is None else dynamic
    extra = dict(tau_u=float(rng.uniform(1, 10)), u_min=0.2, u_max=2.0) if dyn else {}
    params = NODParams(d=d, u=u, alpha=float(rng.uniform(0, 1)),
                       beta=float(rng.uniform(-1, 1)), gamma=float(rng.uniform(-2, 2)),
                       delta=float(rng.uniform(-2, 2)), **extra)
    return OpinionNetwork(A, params, n_options=no), rng


@SETTINGS
@given(networks(), st.sampled_from(["euler", "rk4"]))
def test_projection_invariant_after_long_runs(case: tuple, method: str) -> None:
    """Σ_j z_ij = 0 to 1e-9 after 600 steps with inputs, for both integrators."""
    net, rng = case
    b = rng.normal(0, 2.0, (net.n_agents, net.n_options))
    Z0 = rng.normal(0, 1.0, (net.n_agents, net.n_options))
    traj = net.simulate(Z0, None, b, t_end=60.0, dt=0.1, method=method,
                        record_every=500)
    assert np.all(np.isfinite(traj.Z))
    assert np.max(np.abs(traj.Z.sum(axis=2))) < 1e-9
    # Not trivially zero: the run did form opinions.
    assert np.max(np.abs(traj.Z[-1])) > 1e-3


@SETTINGS
@given(networks())
def test_tensor_form_equals_homogeneous_form(case: tuple) -> None:
    """The general tensor model built from α…δ gives the same rate and trajectory."""
    net, rng = case
    tnet = OpinionNetwork.from_tensor(net.tensor(), net.params)
    Z = rng.normal(0, 1.0, (net.n_agents, net.n_options))
    Z -= Z.mean(axis=1, keepdims=True)
    b = rng.normal(0, 1.0, Z.shape)
    u = net.initial_attention()
    np.testing.assert_allclose(tnet.opinion_rate(Z, u, b), net.opinion_rate(Z, u, b),
                               atol=1e-12)
    tr1 = net.simulate(Z, None, b, t_end=5.0, dt=0.05, record_every=50)
    tr2 = tnet.simulate(Z, None, b, t_end=5.0, dt=0.05, record_every=50)
    np.testing.assert_allclose(tr2.Z, tr1.Z, atol=1e-9)
    np.testing.assert_allclose(tr2.u, tr1.u, atol=1e-9)
    assert np.max(np.abs(tr2.Z[-1].sum(axis=1))) < 1e-9


def test_tensor_round_trip_is_a_real_tensor() -> None:
    """tensor() places γ/δ on edges and α/β on the diagonal (guards the comparison above)."""
    A = np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]], float)
    p = NODParams(alpha=0.1, beta=0.2, gamma=0.3, delta=0.4)
    T = OpinionNetwork(A, p, n_options=2).tensor()
    assert T[0, 1, 0, 0] == 0.3 and T[0, 1, 0, 1] == 0.4
    assert T[1, 1, 1, 1] == 0.1 and T[1, 1, 1, 0] == 0.2
    assert np.all(T[0, 2] == 0)
    rebuilt = OpinionNetwork.from_tensor(T, p).tensor()
    np.testing.assert_array_equal(rebuilt, T)


@SETTINGS
@given(networks(dynamic=False))
def test_scalar_two_option_form_equals_general_model(case: tuple) -> None:
    """ż_i1 of the general model with N_o = 2 is the scalar form with b_i = (b_i1 − b_i2)/2."""
    net, rng = case
    net = OpinionNetwork(net.adjacency, net.params, n_options=2)
    p = net.params
    z = rng.normal(0, 1.5, net.n_agents)
    Z = np.column_stack([z, -z])
    b = rng.normal(0, 1.0, Z.shape)
    u = net.initial_attention()
    general = net.opinion_rate(Z, u, b)
    # The paper's eq. (2optionNOD), with β, δ: ż_i = −d z_i + u [S(α z_i + γ m_i)
    # − S(β z_i + δ m_i)] + (b_i1 − b_i2)/2, m = A z.
    m = net.adjacency @ z
    scalar = (-np.asarray(p.d) * z + u * (np.tanh(p.alpha * z + p.gamma * m)
                                          - np.tanh(p.beta * z + p.delta * m))
              + (b[:, 0] - b[:, 1]) / 2)
    np.testing.assert_allclose(general[:, 0], scalar, atol=1e-12)
    np.testing.assert_allclose(general[:, 1], -scalar, atol=1e-12)


def test_hill_saturation_limits() -> None:
    h = HillSaturation(u_min=0.3, u_max=1.2, u_th=0.1, n=2)
    assert h(np.array([0.0]))[0] == pytest.approx(0.3)
    assert h(np.array([1e9]))[0] == pytest.approx(1.2, abs=1e-9)
    assert h(np.array([0.1]))[0] == pytest.approx(0.75)  # half way at y = u_th
    y = np.linspace(0, 5, 200)
    assert np.all(np.diff(h(y)) >= 0)
    with pytest.raises(ValueError, match="u_min"):
        HillSaturation(u_min=2.0, u_max=1.0)
    with pytest.raises(ValueError, match="u_th"):
        HillSaturation(u_th=0.0)


def test_attention_relaxes_to_floor_and_ceiling() -> None:
    """With z = 0 attention relaxes to u_min; with strong opinions towards u_max."""
    A = np.ones((4, 4)) - np.eye(4)
    p = NODParams(d=1.0, u=1.0, gamma=1.0, tau_u=2.0, u_min=0.25, u_max=1.5, u_th=0.1)
    net = OpinionNetwork(A, p, n_options=2)
    tr = net.simulate(np.zeros((4, 2)), 1.0, 0.0, t_end=40.0, dt=0.05)
    np.testing.assert_allclose(tr.u[-1], 0.25, atol=1e-6)
    b = np.tile([5.0, -5.0], (4, 1))
    tr = net.simulate(np.zeros((4, 2)), 0.25, b, t_end=40.0, dt=0.05)
    assert np.all(tr.u[-1] > 1.49)


def test_decision_first_index_on_ties() -> None:
    Z = np.array([[0.5, 0.5, -1.0], [0.0, 0.3, 0.3], [-0.2, 0.1, 0.1]])
    d = strongest_option(Z)
    assert d.option.tolist() == [0, 1, 1]


def test_undecided_keeps_previous_option() -> None:
    Z = np.array([[0.05, -0.05], [0.4, -0.4], [-0.01, 0.01]])
    d = strongest_option(Z, threshold=0.1, previous=np.array([1, 1, 0]))
    assert d.undecided.tolist() == [True, False, True]
    assert d.option.tolist() == [1, 0, 0]
    # Without a previous choice an undecided agent takes the strongest option.
    d2 = strongest_option(Z, threshold=0.1)
    assert d2.option.tolist() == [0, 0, 1]


def test_bad_parameters_are_rejected() -> None:
    with pytest.raises(ValueError, match="d"):
        NODParams(d=-1.0)
    with pytest.raises(ValueError, match="alpha"):
        NODParams(alpha=float("nan"))
    with pytest.raises(ValueError, match="n_options"):
        OpinionNetwork(np.ones((3, 3)), NODParams(), n_options=1)
    net = OpinionNetwork(np.ones((3, 3)), NODParams(), n_options=2)
    with pytest.raises(ValueError, match="dt"):
        net.step(np.zeros((3, 2)), None, 0.0, dt=0.0)
    with pytest.raises(ValueError, match="shape"):
        net.rate(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="record_every"):
        net.simulate(np.zeros((3, 2)), None, 0.0, t_end=1.0, record_every=0)


@SETTINGS
@given(networks())
def test_held_sums_equal_graph_sums_for_one_euler_step(case: tuple) -> None:
    """An Euler step reads the neighbour sums once: held (inbox) and graph coupling agree.

    Over RK4 they differ (held sums do not move within the step), which is the onboard
    semantics of the runtime; both keep the sum-zero invariant.
    """
    net, rng = case
    Z = rng.normal(0, 1.0, (net.n_agents, net.n_options))
    Z -= Z.mean(axis=1, keepdims=True)
    b = rng.normal(0, 1.0, Z.shape)
    u = net.initial_attention()
    graph = GraphCoupling(net.adjacency)
    held = HeldCoupling.of(net.adjacency @ Z, net.adjacency @ (Z * Z).sum(axis=1))
    p = net.agent_params
    Zg, ug = nod_step(Z, u, b, p, graph, 0.05, method="euler")
    Zh, uh = nod_step(Z, u, b, p, held, 0.05, method="euler")
    np.testing.assert_allclose(Zh, Zg, atol=1e-12)
    np.testing.assert_allclose(uh, ug, atol=1e-12)
    Zg4, _ = nod_step(Z, u, b, p, graph, 0.5)
    Zh4, _ = nod_step(Z, u, b, p, held, 0.5)
    assert np.max(np.abs(Zg4.sum(axis=1))) < 1e-12
    assert np.max(np.abs(Zh4.sum(axis=1))) < 1e-12


def test_unavailable_options_stay_at_zero() -> None:
    """An unavailable option's opinion is held at 0; the others still sum to zero."""
    rng = np.random.default_rng(3)
    n, no = 6, 3
    A = np.ones((n, n)) - np.eye(n)
    p = AgentParams.from_nod(NODParams(d=1.0, u=1.5, alpha=0.3, beta=-0.2, gamma=0.8,
                                       delta=-0.1), n)
    avail = np.ones((n, no), dtype=bool)
    avail[:3, 2] = False
    Z = rng.normal(0, 0.5, (n, no))
    b = rng.normal(0, 1.0, (n, no))
    for _ in range(100):
        Z, _ = nod_step(Z, p.u_static, b, p, GraphCoupling(A), 0.1, available=avail)
    assert np.all(Z[:3, 2] == 0.0)
    assert np.max(np.abs(Z.sum(axis=1))) < 1e-12
    assert np.max(np.abs(Z[:3, :2])) > 1e-2  # the two left still formed opinions
