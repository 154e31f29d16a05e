"""Seek-and-sample attention (paper §IX "Migrating", eq. atten_dynam): only a migration
input arouses the fleet; the allocation opinions, however strong their inputs, cannot
hold attention up once it is raised (before, an aroused fleet stayed at u_max for the
rest of the mission, its split locked and its neutral migrate state unstable)."""

from __future__ import annotations

import numpy as np
import pytest

from console.agents.nod import OpinionNetwork
from console.scenarios.config import build
from console.scenarios.seek_sample import MIGRATE, SAMPLE, SEARCH, SeekSampleConfig
from console.scenarios.seek_sample.scenario import SeekSampleScenario


def _network(c: SeekSampleConfig) -> OpinionNetwork:
    """The shipped NOD on the densest graph the fleet has (every boat hears every other,
    the start box)."""
    n = c.vehicles
    return OpinionNetwork(np.ones((n, n)) - np.eye(n), SeekSampleScenario(c).nod_params(),
                          n_options=3)


def test_an_aroused_fleet_with_strong_allocation_inputs_calms_down() -> None:
    """Every boat at u_max with a saturated split, half of them with a sample input at
    the largest the cap lets through (3 1/s if the cap is higher: the old code's inputs
    reached 26 1/s), no migration input: attention returns to u_min."""
    c = SeekSampleConfig()
    n = c.vehicles
    big = min(c.allocation_input_max, 3.0)
    b = np.zeros((n, 3))
    b[:, SEARCH] = 0.65  # the f_search of an unexplored zone
    b[::2, SAMPLE] = big
    Z0 = np.zeros((n, 3))
    Z0[:, SEARCH] = np.where(np.arange(n) % 2, 5.0, -5.0)
    Z0[:, SAMPLE] = -Z0[:, SEARCH]
    tr = _network(c).simulate(Z0, np.full(n, c.u_max), b, 120.0, dt=0.05)
    assert np.all(np.isfinite(tr.Z)) and np.all(np.isfinite(tr.u))
    np.testing.assert_allclose(tr.u[-1], c.u_min, atol=0.02)
    assert np.all(tr.Z[-1, :, MIGRATE] < 0.5)  # nobody leans to migrate


def test_old_threshold_would_hold_the_fleet_aroused() -> None:
    """The same set-up with the previous attention threshold and uncapped inputs
    (u_th 60, f_migrate 20, cap 100) stays at u_max: what the fix removes."""
    c = build(SeekSampleConfig, {"u_th": 60.0, "f_migrate": 20.0,
                                 "allocation_input_max": 100.0})
    n = c.vehicles
    b = np.zeros((n, 3))
    b[:, SEARCH] = 0.65
    b[::2, SAMPLE] = 3.0
    Z0 = np.zeros((n, 3))
    Z0[:, SEARCH] = np.where(np.arange(n) % 2, 5.0, -5.0)
    Z0[:, SAMPLE] = -Z0[:, SEARCH]
    tr = _network(c).simulate(Z0, np.full(n, c.u_max), b, 120.0, dt=0.05)
    assert np.all(tr.u[-1] > 0.9 * c.u_max)


@pytest.mark.parametrize("boats", [2, 8])
def test_a_migration_input_arouses_the_neighbours_past_the_migrate_bifurcation(
        boats: int) -> None:
    """One boat with f_migrate, the rest at rest with allocation inputs at the cap:
    the neighbours' attention rises above the largest u*_migrate of the fleet (the
    start box's) within 20 s, and their migrate opinions follow."""
    from console.scenarios.seek_sample.couplings import critical_attentions

    c = SeekSampleConfig()
    n = c.vehicles
    sub = np.zeros((n, n))
    sub[:boats, :boats] = 1.0  # the signalled boat hears boats − 1 others
    np.fill_diagonal(sub, 0.0)
    if boats < n:  # the others form their own chain, out of range
        for k in range(boats, n - 1):
            sub[k, k + 1] = sub[k + 1, k] = 1.0
    net = OpinionNetwork(sub, SeekSampleScenario(c).nod_params(), n_options=3)
    b = np.zeros((n, 3))
    b[:, SEARCH] = c.allocation_input_max
    b[0, MIGRATE] = c.f_migrate
    tr = net.simulate(np.zeros((n, 3)), np.full(n, c.u_min), b, 20.0, dt=0.05)
    complete = np.ones((n, n)) - np.eye(n)
    u_mig = critical_attentions(c, complete)[1]
    assert np.all(tr.u[-1, :boats] > u_mig)
    assert np.all(tr.u[-1, boats:] < c.u_min + 0.05)  # nobody else is aroused


def test_allocation_inputs_are_capped() -> None:
    """b_search and b_sample never exceed allocation_input_max: a boat that knows many
    unserved locations (J1 differences of thousands of metres) cannot arouse anyone."""
    from console.runtime import Simulation

    c = SeekSampleConfig()
    sim = Simulation(SeekSampleScenario(c), seed=0)
    sim.run(2.0)
    sc = sim.scenario
    assert isinstance(sc, SeekSampleScenario)
    sc.f_sample[:] = 40.0
    sc.f_search[:] = -40.0
    sc._last_value_t = sim.t  # keep the planted values for this tick
    b = sc.inputs(sim, sim.contacts)
    assert np.all(np.abs(b[:, :2]) <= c.allocation_input_max + 1e-12)
    assert c.allocation_input_max < 10.0


def test_the_first_to_arrive_do_not_go_back_while_a_straggler_keeps_them_aroused() -> None:
    """A migration whose last boat is still under way (held here, latched, in range of
    the others) keeps the fleet's attention up; the boats that have arrived must not take
    migrate again meanwhile (with the old 120 s cooldown they went back to X-ray by
    t ≈ 260 s, then off again)."""
    from console.commands import Signal
    from console.runtime import Simulation

    cfg = build(SeekSampleConfig, {"vehicles": 5, "zone_width": 160.0, "zone_height": 180.0,
                                   "zone_gap": 40.0, "storms": False, "first_bloom": 1e5})
    sim = Simulation(SeekSampleScenario(cfg), seed=0)
    sc = sim.scenario
    assert isinstance(sc, SeekSampleScenario)
    sim.run(40.0)
    sim.apply(Signal(name="migrate", agent=2))
    while not sc.committed[0]:
        assert sim.t < 100.0
        sim.tick()
    sim.held[0] = True  # boat 0 keeps migrating and never arrives
    arrived = np.zeros(cfg.vehicles, dtype=bool)
    while sim.t < 300.0:
        sim.tick()
        arrived |= sc.zone == 1
        assert not np.any(arrived & (sim.option == MIGRATE) & (sc.zone == 1)
                          & (sim.t - sc.arrived_t > 1.0))
        assert np.all(sc.zone[arrived] == 1)  # nobody went back
    assert arrived[1:].all() and sim.u[0] > cfg.u_max - 0.2  # it was aroused throughout
