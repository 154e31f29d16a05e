"""Influence parameters from the Hessian of a cost (paper §VI, console/agents/analysis.py)."""

from __future__ import annotations

import numpy as np
import pytest

from console.agents.analysis import (
    critical_attention,
    equal_cost_burden_coupling,
    equal_cost_burden_eta,
    hessian_nod_params,
    linearization,
)
from console.agents.graphs import ring
from console.agents.input_design import grad_f_obs
from console.agents.nod import OpinionNetwork


@pytest.mark.parametrize("n", [2, 3, 7, 12])
def test_equal_cost_burden_spectrum_as_the_paper_has_it(n: int) -> None:
    """Homogeneous agents, complete graph: N − 1 once (along 1) and −1 N − 1 times for
    consensus, in units of the edge influence; the dissensus mirror has 1 − N and 1."""
    dk, eta = np.full(n, 0.84), 2.0
    con = equal_cost_burden_coupling(dk, eta)
    g = con.edge_influence()
    assert g == pytest.approx(eta * (2 / n) * (1 - 1 / n) * 0.84 ** 2)
    np.testing.assert_allclose(con.spectrum() / g, [-1.0] * (n - 1) + [n - 1.0], atol=1e-12)
    _, V = np.linalg.eigh(con.influence)
    np.testing.assert_allclose(np.abs(V[:, -1]), np.full(n, 1 / np.sqrt(n)), atol=1e-12)
    dis = equal_cost_burden_coupling(dk, eta, mode="dissensus")
    assert dis.edge_influence() == pytest.approx(-g)
    np.testing.assert_allclose(dis.spectrum() / abs(g), [1.0 - n] + [1.0] * (n - 1),
                               atol=1e-12)


def test_mean_field_keeps_the_hessian_on_edges_only() -> None:
    n = 8
    A = ring(n).toarray()
    c = equal_cost_burden_coupling(np.full(n, 0.5), 1.5, A, mode="dissensus")
    g = c.edge_influence()
    np.testing.assert_allclose(c.influence, g * A, atol=1e-15)
    np.testing.assert_allclose(c.spectrum(), np.sort(g * np.linalg.eigvalsh(A)), atol=1e-12)
    assert np.count_nonzero(c.hessian) == n * (n - 1)


def test_eta_makes_the_flows_gradient_term_the_battery_input() -> None:
    n, eta1, dk = 7, 3.0, 0.84
    kappa = np.linspace(0.0, 0.3, n)
    eta = equal_cost_burden_eta(eta1, n)
    np.testing.assert_allclose(eta * grad_f_obs(kappa, np.full(n, dk)), eta1 * dk * kappa)


@pytest.mark.parametrize("mode", ["consensus", "dissensus"])
def test_derived_parameters_make_the_models_linearisation_the_second_order_flow(
        mode: str) -> None:
    """The two-option model linearised at 0 is −η H̃ exactly (no self term, H_ii = 0),
    on the complete graph and on a ring, so it has the Hessian's spectrum."""
    for A in (np.ones((6, 6)) - np.eye(6), ring(6).toarray()):
        c = equal_cost_burden_coupling(np.full(6, 0.84), 2.0, A, mode=mode)
        p = hessian_nod_params(c, d=1.0, u=2.0)
        J = linearization(OpinionNetwork(A, p, n_options=2), p.u)
        np.testing.assert_allclose(J, c.influence, atol=1e-6)
        np.testing.assert_allclose(np.linalg.eigvalsh(J), c.spectrum(), atol=1e-6)
        assert p.u > critical_attention(A, p).u_star


def test_hessian_derivation_refuses_bad_input() -> None:
    with pytest.raises(ValueError, match="mode"):
        equal_cost_burden_coupling(np.ones(3), 1.0, mode="both")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="eta"):
        equal_cost_burden_coupling(np.ones(3), -1.0)
    with pytest.raises(ValueError, match="n_agents"):
        equal_cost_burden_eta(1.0, 1)
    c = equal_cost_burden_coupling(np.array([1.0, 2.0, 3.0]), 1.0)
    with pytest.raises(ValueError, match="differ"):
        c.edge_influence()
    ok = equal_cost_burden_coupling(np.full(4, 0.5), 1.0)
    with pytest.raises(ValueError, match="u"):
        hessian_nod_params(ok, d=1.0, u=0.0)
    with pytest.raises(ValueError, match="d"):
        hessian_nod_params(ok, d=float("nan"), u=1.0)
