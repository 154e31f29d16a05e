"""MavlinkBackend in process: a mixed fleet (two MAVLink boats + one simulated), HOLD."""

from __future__ import annotations

import time

import numpy as np
import pytest

from console.commands import Hold
from console.runtime import Simulation
from console.scenarios.demo import DemoConfig, DemoScenario
from console.server.mavlink.backend import DEFAULT_ORIGIN, MavlinkBackend, scenario_origin
from console.server.mavlink.fleet import MavlinkFleet, VehicleEntry
from console.server.mavlink.simvehicle import SimVehicle
from console.server.mavlink.vehicle import GUIDED, HOLD

WAIT_S = 45.0


def run_until(sim: Simulation, pred, what: str) -> None:
    """Tick in real time (the boats are real-time threads) until ``pred()``."""
    end = time.monotonic() + WAIT_S
    while time.monotonic() < end:
        sim.tick()
        if pred():
            return
        time.sleep(sim.dt)
    raise AssertionError(f"not {what} within {WAIT_S} s")


@pytest.fixture
def mixed():
    probe = Simulation(DemoScenario(DemoConfig(boats=3)), seed=1)
    start = probe.position.copy()
    boats = []
    for k in range(2):
        lat, lon = DEFAULT_ORIGIN.to_geodetic(start[k, 0], start[k, 1])
        boats.append(SimVehicle("udpin:127.0.0.1:0", k + 1, (float(lat), float(lon))))
    fleet = MavlinkFleet([VehicleEntry("mavlink", url=f"udpout:127.0.0.1:{b.link.port}",
                                       sysid=k + 1) for k, b in enumerate(boats)])
    sim = Simulation(DemoScenario(DemoConfig(boats=3)), seed=1, backend_factory=fleet)
    yield sim, fleet, boats, start
    fleet.close()
    for b in boats:
        b.stop()


def test_mixed_fleet_moves_and_holds(mixed):
    sim, fleet, boats, start = mixed
    assert isinstance(sim.backend, MavlinkBackend)
    assert not sim.link_up[:2].any() and sim.link_up[2]  # unheard boats are out of the graph
    run_until(sim, lambda: sim.link_up.all(), "all heard")
    # Telemetry lands where the boats are: their start positions, through the origin.
    np.testing.assert_allclose(sim.position[:2], start[:2], atol=0.5)
    moved = lambda: bool(np.all(np.linalg.norm(sim.position - start, axis=1) > 2.0))  # noqa: E731
    run_until(sim, moved, "all three boats moving")
    for k, b in enumerate(boats):
        assert b.mode == GUIDED and b.armed
        assert fleet.vehicles[k].targets_sent > 0
    # Per-vehicle HOLD: boat 0 goes to HOLD, boat 1 stays GUIDED.
    sim.apply(Hold(agent=0, on=True))
    run_until(sim, lambda: boats[0].mode == HOLD, "boat 0 in HOLD")
    assert boats[1].mode == GUIDED
    sim.apply(Hold(agent=0, on=False))
    run_until(sim, lambda: boats[0].mode == GUIDED, "boat 0 back in GUIDED")
    # Fleet-wide HOLD, and the simulated row stops being driven too.
    sim.apply(Hold(agent=None, on=True))
    run_until(sim, lambda: all(b.mode == HOLD for b in boats), "fleet in HOLD")
    assert np.all(sim.desired_speed == 0.0)
    assert fleet.stats() and all(s["dropped"] == 0 for s in fleet.stats().values())


def test_reset_keeps_the_same_vehicles(mixed):
    sim, fleet, _, _ = mixed
    first = list(fleet.vehicles)
    sim.reset(2)
    assert fleet.vehicles == first
    assert isinstance(sim.backend, MavlinkBackend)


def test_too_many_vehicles_for_the_scenario():
    fleet = MavlinkFleet([VehicleEntry("mavlink", url="udpout:127.0.0.1:9", sysid=k + 1)
                          for k in range(4)])
    with pytest.raises(ValueError, match="boat count"):
        Simulation(DemoScenario(DemoConfig(boats=3)), backend_factory=fleet)
    fleet.close()


def test_scenario_origin_hook():
    class Placed(DemoScenario):
        def origin(self) -> tuple[float, float] | None:
            return (10.0, 20.0)

    assert scenario_origin(Placed()).lat_deg == 10.0
    assert scenario_origin(DemoScenario()) == DEFAULT_ORIGIN


def test_one_shared_link_carries_two_system_ids():
    import socket

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    from console.server.mavlink.fleet import backend_factory_from_args

    fleet = backend_factory_from_args(
        f"udpin:127.0.0.1:{port}@1,udpin:127.0.0.1:{port}@2", None)
    sim = Simulation(DemoScenario(DemoConfig(boats=2)), seed=0, backend_factory=fleet)
    assert len(fleet.links) == 1
    boats = [SimVehicle(f"udpout:127.0.0.1:{port}", k + 1, (42.3580, -71.0870 + k * 1e-4))
             for k in range(2)]
    try:
        run_until(sim, lambda: all(b.mode == GUIDED and b.armed for b in boats),
                  "both boats engaged through one link")
        run_until(sim, lambda: abs(sim.state.x[1] - sim.state.x[0]) > 5.0,
                  "the two system ids kept apart")
        assert sim.link_up.all()
    finally:
        fleet.close()
        for b in boats:
            b.stop()
