"""The paper's per-agent census (console/agents/census.py)."""

from __future__ import annotations

import numpy as np
import pytest

from console.agents.census import agent_census
from console.agents.contacts import Contacts
from console.runtime import Simulation
from console.scenarios.hvu import HVUConfig, HVUScenario


def _contacts(z: np.ndarray, option: np.ndarray) -> Contacts:
    """Agent 0 holds reports from 1 and 2, agent 1 from 0, agent 2 from nobody."""
    owner = np.array([0, 0, 1])
    index = np.array([1, 2, 0])
    e = owner.size
    return Contacts(3, owner, index, np.zeros((e, 2)), np.zeros(e), np.zeros(e),
                    option[index], z[index], np.zeros(e))


def test_census_is_each_agents_weighted_count_of_its_neighbours() -> None:
    z = np.array([[0.5, -0.5], [-0.2, 0.2], [0.9, -0.9]])
    c = agent_census(_contacts(z, np.array([0, 1, 0])), 2)
    np.testing.assert_allclose(c.opinion_sum, [[0.7, -0.7], [0.5, -0.5], [0.0, 0.0]])
    np.testing.assert_allclose(c.option_count, [[1, 1], [1, 0], [0, 0]])
    np.testing.assert_allclose(c.neighbors, [2, 1, 0])
    w = agent_census(_contacts(z, np.array([0, 1, 0])), 2, weights=np.array([2.0, 0.5, 1.0]))
    np.testing.assert_allclose(w.opinion_sum[0], 2.0 * z[1] + 0.5 * z[2])
    assert c.of(0, ("patrol", "loiter")) == {
        "neighbors": 2.0, "opinion_sum": {"patrol": pytest.approx(0.7),
                                          "loiter": pytest.approx(-0.7)},
        "option_count": {"patrol": 1.0, "loiter": 1.0}}


def test_census_reads_only_the_agents_own_inbox() -> None:
    z = np.array([[0.5, -0.5], [-0.2, 0.2], [0.9, -0.9]])
    opt = np.array([0, 1, 0])
    before = agent_census(_contacts(z, opt), 2)
    z2 = z.copy()
    z2[2] = [-3.0, 3.0]  # only agent 0 holds a report from agent 2
    after = agent_census(_contacts(z2, np.array([0, 1, 1])), 2)
    np.testing.assert_array_equal(after.opinion_sum[1:], before.opinion_sum[1:])
    assert not np.allclose(after.opinion_sum[0], before.opinion_sum[0])


def test_census_in_a_run_is_what_the_opinion_coupling_sees() -> None:
    sim = Simulation(HVUScenario(HVUConfig(protectors=4, comm_range=60.0)), seed=2)
    sim.run(20.0)
    c = agent_census(sim.contacts, sim.n_options)
    for i in range(sim.n_agents):
        rows = sim.contacts.rows_of(i)
        np.testing.assert_allclose(c.opinion_sum[i], sim.contacts.z[rows].sum(axis=0))
        counts = np.bincount(sim.contacts.option[rows], minlength=sim.n_options)
        np.testing.assert_array_equal(c.option_count[i], counts)
    assert c.neighbors.sum() == len(sim.contacts)


def test_census_refuses_bad_input() -> None:
    z = np.zeros((3, 2))
    ct = _contacts(z, np.zeros(3, dtype=int))
    with pytest.raises(ValueError, match="n_options"):
        agent_census(ct, 1)
    with pytest.raises(ValueError, match="expected 3"):
        agent_census(ct, 3)
    with pytest.raises(ValueError, match="weights"):
        agent_census(ct, 2, weights=np.array([1.0, -1.0, 1.0]))
    with pytest.raises(ValueError, match="out of range"):
        agent_census(ct, 2).of(5, ("a", "b"))


def test_census_sums_each_column_in_report_order_as_a_bincount_does() -> None:
    # The census is one per-owner sum (contacts._owner_sums): its float64 sums must be
    # the sums in report order, bit for bit (np.bincount's), weighted or not.
    rng = np.random.default_rng(7)
    n, e, no = 40, 400, 3
    owner = np.sort(rng.integers(0, n - 1, e))  # the last agent holds nothing
    z = rng.normal(0.0, 1e3, (e, no)) * rng.choice([1e-9, 1.0, 1e9], (e, 1))
    option = rng.integers(0, no, e)
    c = Contacts(n, owner, rng.integers(0, n, e), np.zeros((e, 2)), np.zeros(e),
                 np.zeros(e), option, z, np.zeros(e))
    w = rng.uniform(0.0, 3.0, e)
    for weights in (None, w):
        census = agent_census(c, no, weights)
        ones = np.ones(e) if weights is None else weights
        for j in range(no):
            np.testing.assert_array_equal(
                census.opinion_sum[:, j], np.bincount(owner, weights=ones * z[:, j], minlength=n))
            np.testing.assert_array_equal(
                census.option_count[:, j],
                np.bincount(owner, weights=ones * (option == j), minlength=n))
        np.testing.assert_array_equal(census.neighbors, np.bincount(owner, ones, minlength=n))
        assert census.neighbors[-1] == 0.0
