"""Option-pair coupling matrices (eq. op_dynam1 with A_ik^jl = C_self^jl [i=k] + a_ik C_nb^jl)."""

from __future__ import annotations

import numpy as np
import pytest

from console.agents.graphs import random_geometric
from console.agents.nod import (
    AgentParams,
    HeldCoupling,
    NODParams,
    OpinionNetwork,
    nod_rates,
    nod_step,
)


def _graph(n: int = 7) -> np.ndarray:
    return random_geometric(n, 0.6, np.random.default_rng(3)).toarray()


def test_pairs_from_alpha_to_delta_match_the_homogeneous_model() -> None:
    rng = np.random.default_rng(0)
    A = _graph()
    n, no = A.shape[0], 3
    hom = NODParams(d=1.0, u=0.8, alpha=0.6, beta=-0.2, gamma=0.4, delta=-0.1)
    eye = np.eye(no)
    pairs = NODParams(d=1.0, u=0.8, self_coupling=0.6 * eye - 0.2 * (1 - eye),
                      neighbour_coupling=0.4 * eye - 0.1 * (1 - eye))
    Z = rng.normal(0, 0.5, (n, no))
    b = rng.normal(0, 0.3, (n, no))
    avail = np.ones((n, no), dtype=bool)
    avail[2, 1] = False
    held = HeldCoupling.of(A @ Z, (A @ (Z ** 2).sum(axis=1)))
    for av in (None, avail):
        r_h = nod_rates(Z, 0.8, b, AgentParams.from_nod(hom, n), held, av)[0]
        r_p = nod_rates(Z, 0.8, b, AgentParams.from_nod(pairs, n), held, av)[0]
        np.testing.assert_allclose(r_p, r_h, rtol=0, atol=1e-13)


def test_pairs_match_the_general_tensor() -> None:
    rng = np.random.default_rng(1)
    A = _graph(6)
    n, no = A.shape[0], 3
    c_self = np.diag([0.6, 0.6, 0.6])
    c_nb = np.array([[-0.3, 0.3, 0.0], [0.3, -0.3, 0.0], [0.0, 0.0, 0.15]])
    p = NODParams(d=1.0, u=1.1, self_coupling=c_self, neighbour_coupling=c_nb)
    net = OpinionNetwork(A, p, n_options=no)
    T = A[:, :, None, None] * c_nb + np.eye(n)[:, :, None, None] * c_self
    np.testing.assert_allclose(net.tensor(), T)
    ref = OpinionNetwork.from_tensor(T, NODParams(d=1.0, u=1.1), )
    Z = rng.normal(0, 0.5, (n, no))
    np.testing.assert_allclose(net.rates(Z, 1.1)[0], ref.rates(Z, 1.1)[0], atol=1e-13)
    Z1, _ = net.step(Z, 1.1, 0.1, 0.05)
    Z2, _ = ref.step(Z, 1.1, 0.1, 0.05)
    np.testing.assert_allclose(Z1, Z2, atol=1e-13)
    assert abs(Z1.sum(axis=1)).max() < 1e-12


def test_bad_pairs_are_refused() -> None:
    with pytest.raises(ValueError, match="N_o, N_o"):
        NODParams(neighbour_coupling=np.ones((2, 3)))
    with pytest.raises(ValueError, match="NaN"):
        NODParams(self_coupling=np.array([[np.nan, 0], [0, 1]]))
    with pytest.raises(ValueError, match="diagonal"):
        NODParams(self_coupling=-np.eye(2))
    with pytest.raises(ValueError, match="same size"):
        NODParams(self_coupling=np.eye(2), neighbour_coupling=np.eye(3))
    p = AgentParams.from_nod(NODParams(neighbour_coupling=np.eye(3)), 2)
    with pytest.raises(ValueError, match="options"):
        nod_step(np.zeros((2, 2)), 1.0, 0.0, p, HeldCoupling.of(np.zeros((2, 2))), 0.1)
    with pytest.raises(ValueError, match="pairs"):
        AgentParams(p.rows, np.zeros((2, 2, 3)))


def test_pairs_survive_copy_and_row() -> None:
    p = AgentParams.from_nod(NODParams(neighbour_coupling=2 * np.eye(3)), 4)
    q = p.copy()
    assert q.pairs is not None and q.pairs is not p.pairs
    np.testing.assert_array_equal(q.pairs, p.pairs)
    assert q.row(1)["neighbour_coupling"][0][0] == 2.0
    assert "neighbour_coupling" not in AgentParams.from_nod(NODParams(), 2).row(0)
