"""The runtime tick's agents stage: inputs cleaned, one NOD step, the option each agent takes."""

from __future__ import annotations

import numpy as np
import pytest

from console.agents.nod import strongest_option
from console.commands import Hold
from console.runtime import Simulation
from console.scenarios import make_scenario


def _demo(seed: int = 2) -> Simulation:
    sim = Simulation(make_scenario("demo"), seed=seed)
    for _ in range(5):
        sim.tick()
    return sim


def test_nonfinite_inputs_are_counted_and_taken_as_zero(monkeypatch: pytest.MonkeyPatch
                                                        ) -> None:
    sim, ref = _demo(), _demo()
    clean = type(sim.scenario).inputs

    def inputs(sim_: Simulation, contacts: object) -> np.ndarray:
        b = np.array(clean(sim_.scenario, sim_, contacts), dtype=float)
        b[0, 0], b[1, 1] = np.nan, np.inf
        return b

    monkeypatch.setattr(sim.scenario, "inputs", inputs)
    sim.tick()
    ref.tick()
    assert sim.faults["nonfinite_inputs"] == 2
    assert sim.b[0, 0] == 0.0 and sim.b[1, 1] == 0.0
    assert np.isfinite(sim.Z).all()
    # The other agents' inputs, and so their opinions, are untouched.
    assert np.array_equal(sim.b[2:], ref.b[2:]) and np.array_equal(sim.Z[2:], ref.Z[2:])


def test_overflowing_opinions_raise_and_change_nothing(monkeypatch: pytest.MonkeyPatch
                                                       ) -> None:
    sim = _demo()
    monkeypatch.setattr(sim.scenario, "inputs",
                        lambda sim_, contacts: np.full((sim_.n_agents, 2), 1e308))
    before = (sim.Z.copy(), sim.u.copy(), sim.option.copy(), sim.undecided.copy(),
              sim.option_switches.copy())
    with pytest.raises(FloatingPointError, match="non-finite"):
        sim.tick()
    after = (sim.Z, sim.u, sim.option, sim.undecided, sim.option_switches)
    for a, b in zip(before, after, strict=True):
        assert np.array_equal(a, b)


def test_one_available_option_is_held_and_decided(monkeypatch: pytest.MonkeyPatch) -> None:
    sim = _demo()
    sim.option[0] = 0  # its option is about to become unavailable
    switches = sim.option_switches.copy()

    def available(sim_: Simulation) -> np.ndarray:
        a = np.ones((sim_.n_agents, 2), dtype=bool)
        a[0, 0] = False
        return a

    monkeypatch.setattr(sim.scenario, "available_options", available)
    sim.tick()
    assert sim.option[0] == 1 and not sim.undecided[0]
    assert np.array_equal(sim.Z[0], [0.0, 0.0])
    assert sim.option_switches[0] == switches[0] + 1


def test_an_agent_without_an_available_option_is_refused_and_changes_nothing(
        monkeypatch: pytest.MonkeyPatch) -> None:
    sim = _demo()

    def available(sim_: Simulation) -> np.ndarray:
        a = np.ones((sim_.n_agents, 2), dtype=bool)
        a[3] = False
        return a

    monkeypatch.setattr(sim.scenario, "available_options", available)
    before = (sim.Z.copy(), sim.u.copy(), sim.option.copy(), sim.undecided.copy(),
              sim.option_switches.copy(), sim.available.copy(), sim.b.copy())
    with pytest.raises(ValueError, match="one option per agent"):
        sim.tick()
    after = (sim.Z, sim.u, sim.option, sim.undecided, sim.option_switches, sim.available,
             sim.b)
    for a, b in zip(before, after, strict=True):
        assert np.array_equal(a, b)


def test_strongest_option_rules() -> None:
    Z = np.array([[0.1, 0.3, 0.3],     # tie: the first
                  [-1.0, -2.0, -3.0],  # undecided: keeps its previous option
                  [0.5, 0.2, 0.01],    # the best is unavailable
                  [0.0, 0.0, 0.0],     # undecided, previous unavailable: best available
                  [1.0, np.nan, 2.0]])  # a NaN wins, as in np.argmax
    avail = np.ones((5, 3), dtype=bool)
    avail[2, 0] = avail[3, 2] = False
    d = strongest_option(Z, 0.05, previous=np.array([0, 2, 0, 2, 0]), available=avail)
    assert d.option.tolist() == [1, 2, 1, 0, 1]
    assert d.undecided.tolist() == [False, True, False, True, False]
    plain = strongest_option(Z)
    assert plain.option.tolist() == np.argmax(Z, axis=1).tolist()
    with pytest.raises(ValueError, match="previous"):
        strongest_option(Z, previous=np.array([0, 0, 0, 0, 3]))
    with pytest.raises(ValueError, match="available"):
        strongest_option(Z, available=np.ones((5, 2), dtype=bool))


def test_the_vehicle_step_moves_the_vehicles_enabled_when_the_tick_read_them() -> None:
    sim = _demo()
    sim.apply(Hold(agent=1, on=True))
    sim.state.battery[2] = 0.0
    before = sim.state.rows.copy()
    sim.tick()
    assert sim.step_enabled.tolist() == sim.enabled.tolist()
    assert not sim.step_enabled[1] and not sim.step_enabled[2] and sim.step_enabled[0]
    assert sim.desired_speed[1] == 0.0 and sim.desired_speed[2] == 0.0
    assert sim.state.thrust[1] == 0.0 and sim.state.thrust[2] == 0.0
    assert sim.state.thrust[0] > 0.0 and before[0, 0] != sim.state.x[0]
    sim.apply(Hold(agent=1, on=False))
    for _ in range(3):
        sim.tick()
        assert sim.step_enabled[1]
    assert sim.state.thrust[1] > 0.0


def test_a_boat_released_from_hold_moves_on_at_the_next_tick() -> None:
    """Release takes the helm's last decision at once: no tick at zero speed waiting for
    the next decision (which comes up to 1 / helm_hz later)."""
    sim = _demo()
    for _ in range(3):
        sim.tick()
    sim.apply(Hold(agent=1, on=True))
    sim.tick()
    assert sim.desired_speed[1] == 0.0 and sim.helm_result.speed[1] > 0.0
    while sim.t < sim.next_helm_t - 2 * sim.dt:  # stop short of the next decision
        sim.tick()
    sim.apply(Hold(agent=1, on=False))
    decided = sim.next_helm_t
    sim.tick()
    assert sim.next_helm_t == decided  # no decision this tick
    assert sim.desired_speed[1] == sim.helm_result.speed[1] > 0.0
    assert sim.state.thrust[1] > 0.0
