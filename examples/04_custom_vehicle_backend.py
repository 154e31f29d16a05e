"""04 · A custom vehicle backend: what moves (or commands) the boats, step 4 of the tick.

Run it:  python examples/04_custom_vehicle_backend.py

A backend has one method, ``step(sim, dt)`` (``console.runtime.VehicleBackend``): it
reads the helm's ``sim.desired_heading`` / ``sim.desired_speed`` and ``sim.enabled``
and updates ``sim.state`` (pose, speed, battery) and ``sim.link_up`` in place. The
simulated fleet integrates USV dynamics; the MAVLink fleet sends the targets to real or
SITL boats. This one wraps the simulated fleet and adds a steady current (m/s) that
carries every boat, as a river would.
"""

from __future__ import annotations

import numpy as np

from console.runtime import SimulatedBackend, Simulation, VehicleBackend
from console.scenarios import make_scenario


class DriftingBackend:
    """The simulated fleet, plus a current of ``(east, north)`` m/s."""

    def __init__(self, sim: Simulation, current: tuple[float, float]) -> None:
        self.inner: VehicleBackend = SimulatedBackend(sim.dynamics)
        self.current = np.asarray(current, dtype=float)

    def step(self, sim: Simulation, dt: float) -> None:
        """Move as the simulated fleet does, then drift with the current."""
        self.inner.step(sim, dt)
        sim.state.x += self.current[0] * dt
        sim.state.y += self.current[1] * dt


def main() -> None:
    calm = Simulation(make_scenario("demo"), seed=0)
    river = Simulation(make_scenario("demo"), seed=0,
                       backend_factory=lambda sim: DriftingBackend(sim, (0.3, 0.0)))
    for sim in (calm, river):
        sim.run(30.0)
    shift = river.position.mean(axis=0) - calm.position.mean(axis=0)
    print(f"after 30 s the current moved the fleet's centre by {shift.round(1).tolist()} m")


if __name__ == "__main__":
    main()
