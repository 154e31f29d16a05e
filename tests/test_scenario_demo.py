"""The demo scenario: conformance, a seeded rollout, and the runtime's contracts."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from console.commands import CommandError, CutComms, SetComms, SetNOD, SetScenario
from console.runtime import Simulation
from console.scenarios import ConfigError, check_scenario, make_scenario
from console.scenarios.demo import DemoScenario


def test_demo_conforms() -> None:
    check_scenario(DemoScenario, ticks=40)


def test_demo_rollout_splits_between_stations() -> None:
    sim = Simulation(make_scenario("demo"), seed=3)
    sim.run(240.0)
    census = sim.fleet_count()
    assert census["station_a"] >= 1 and census["station_b"] >= 1
    m = sim.scenario.metrics(sim)
    # Every boat ended at the station of the option it holds.
    assert max(m["distance_to_station_m"].values()) < 15.0
    assert np.abs(sim.Z.sum(axis=1)).max() < 1e-9


def test_same_seed_same_run_different_seed_differs() -> None:
    a, b, c = (Simulation(make_scenario("demo"), seed=s) for s in (5, 5, 6))
    for _ in range(100):
        a.tick()
        b.tick()
        c.tick()
    assert np.array_equal(a.Z, b.Z) and np.array_equal(a.state.x, b.state.x)
    assert not np.array_equal(a.Z, c.Z)


def test_non_neighbour_state_does_not_reach_agent() -> None:
    """Agent i's next opinion and decision ignore an agent outside its inbox."""
    sc = make_scenario("demo", overrides={"comm_range": "30", "start_spread": "200"})
    sim = Simulation(sc, seed=11)
    for _ in range(20):
        sim.tick()
    i = 0
    nbrs = set(sim.contacts.neighbors_of(i).tolist())
    j = next(k for k in range(sim.n_agents) if k != i and k not in nbrs)
    a, b = copy.deepcopy(sim), copy.deepcopy(sim)
    b.Z[j] = -b.Z[j]
    b.state.heading[j] = (b.state.heading[j] + 90.0) % 360.0
    b.state.battery[j] = 0.5
    a.tick()
    b.tick()
    assert j not in set(b.contacts.neighbors_of(i).tolist())
    assert np.array_equal(a.Z[i], b.Z[i])
    assert a.option[i] == b.option[i]
    assert a.desired_heading[i] == b.desired_heading[i]
    assert a.desired_speed[i] == b.desired_speed[i]
    # ...while the perturbed agent itself did change.
    assert not np.array_equal(a.Z[j], b.Z[j])


def test_commands_validate_before_changing_anything() -> None:
    sim = Simulation(make_scenario("demo"), seed=0)
    before = sim.params.copy()
    with pytest.raises(CommandError):
        sim.apply(SetNOD(values={"d": 1.0, "alpha": float("nan")}))
    with pytest.raises(CommandError):
        sim.apply(SetNOD(values={"u": 2.0}, agents=(99,)))
    with pytest.raises(CommandError):
        sim.apply(SetNOD(values={"bogus": 1.0}))
    assert np.array_equal(before.d, sim.params.d) and np.array_equal(before.u_static,
                                                                    sim.params.u_static)
    with pytest.raises(CommandError):
        sim.apply(SetScenario(values={"boats": 3}))  # not tunable live
    with pytest.raises(CommandError):
        sim.apply(SetComms(values={"comm_range": -5.0}))
    with pytest.raises(CommandError):
        sim.apply(CutComms(agent="nobody"))
    assert sim.events == []
    sim.apply(SetNOD(values={"u": 3.0}, agents=("abe",)))
    assert sim.params.u_static[0] == 3.0 and sim.u[0] == 3.0 and sim.params.u_static[1] != 3.0
    sim.apply(SetScenario(values={"input_gain": 0.5}))
    assert sim.scenario.config.input_gain == 0.5
    assert [e["command"]["kind"] for e in sim.events] == ["set_nod", "set_scenario"]


def test_cut_comms_isolates_one_vehicle_and_the_rest_carry_on() -> None:
    sim = Simulation(make_scenario("demo"), seed=2)
    for _ in range(5):
        sim.tick()
    sim.apply(CutComms(agent=1))
    for _ in range(60):  # longer than the 5 s staleness timeout
        sim.tick()
    assert sim.contacts.degree()[1] == 0
    assert 1 not in set(sim.contacts.index.tolist())
    others = [k for k in range(sim.n_agents) if k != 1]
    assert all(sim.contacts.degree()[k] > 0 for k in others)


def test_bad_config_is_refused_with_the_key() -> None:
    with pytest.raises(ConfigError, match="boats"):
        make_scenario("demo", overrides={"boats": "0"})
    with pytest.raises(ConfigError, match="nope"):
        make_scenario("demo", overrides={"nope": "1"})
    with pytest.raises(ConfigError, match="input_gain"):
        make_scenario("demo", overrides={"input_gain": "nan"})


def test_cli_metrics_are_byte_identical_for_a_seed(tmp_path) -> None:
    from console.cli import main

    paths = [tmp_path / f"m{k}.json" for k in range(3)]
    for path, seed in zip(paths, (7, 7, 8), strict=True):
        rc = main(["run", "demo", "--duration", "30", "--seed", str(seed), "--metrics",
                   str(path), "--quiet", "--no-record"])
        assert rc == 0
    a, b, c = (p.read_bytes() for p in paths)
    assert a == b
    assert a != c


def test_cli_run_refuses_bad_parameters(capsys) -> None:
    from console.cli import main

    for item, key in (("boats=2.5", "boats"), ("gamma=nan", "gamma"), ("speed=1", "speed"),
                      ("transit_speed=9", "transit_speed")):
        assert main(["run", "demo", "--duration", "1", "--set", item, "--no-record"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and key in err[0] and "Traceback" not in err[0]


@pytest.mark.parametrize(("dt", "hz"), [(0.1, 4.0), (0.1, 3.0), (0.2, 4.0), (0.05, 10.0)])
def test_helm_decides_at_its_rate_whatever_the_tick(dt: float, hz: float) -> None:
    """The helm decides helm_hz times a second on average, not every round(1/(hz·dt))
    ticks (which made 4 Hz at dt = 0.1 s a 5 Hz helm)."""
    sim = Simulation(make_scenario("demo"), seed=0, dt=dt, helm_hz=hz)
    decisions, last = 0, None
    for _ in range(round(10.0 / dt)):
        sim.tick()
        if sim.helm_result is not last:
            decisions += 1
            last = sim.helm_result
    assert decisions == round(10.0 * min(hz, 1.0 / dt))
