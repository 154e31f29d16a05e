"""01 · A new scenario: one class on ``Scenario``, its TOML, one registry entry.

Run it:  python examples/01_new_scenario.py

Adding a mission to the console takes three things and touches nothing else:

1. a module with a frozen config dataclass (fields made with ``param``/``nod_param``,
   or the shared ones of :mod:`console.scenarios.fields`) and one class on
   ``Scenario[ThatConfig]`` (here, below; the generic argument is its ``Config``);
2. its TOML of defaults (in the package: ``console/scenarios/NAME.toml``; here a
   file written next to the run, which ``make_scenario`` reads as a config file);
3. one :class:`console.scenarios.ScenarioSpec` in the registry (in the package: the
   ``REGISTRY`` of ``console/scenarios/__init__.py``; here ``register``).

Then every tool has it: ``check_scenario`` checks it, ``make_scenario`` builds it by
name, the console, the REST API and the recorder show it.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from console.agents.behaviors import Waypoint
from console.agents.contacts import Contacts
from console.agents.ivp import Behavior
from console.agents.nod import NODParams
from console.messages import RenderData
from console.runtime import Simulation
from console.scenarios import (
    ScenarioSpec,
    check_scenario,
    make_scenario,
    register,
    scenario_class,
)
from console.scenarios.base import Scenario, VehicleSpec, vehicle_name
from console.scenarios.config import nod_param, param, to_toml


@dataclass(frozen=True)
class BuoysConfig:
    """Two buoys; the fleet splits between them."""

    boats: int = param(4, min=1, max=20, help="number of Herons")
    spacing: float = param(80.0, unit="m", min=10.0, max=1000.0, help="buoy separation")
    gain: float = param(0.4, unit="1/s", min=0.0, max=5.0, tunable=True,
                        help="input gain toward the nearer buoy")
    d: float = nod_param("d", 1.0, help="resistance")
    u: float = nod_param("u", 2.0, help="attention")
    gamma: float = nod_param("gamma", -0.5, help="neighbour coupling (< 0: split)")


class BuoysScenario(Scenario[BuoysConfig]):
    """Go to the west or the east buoy, as a two-option dissensus."""

    name = "buoys"
    title = "Example: two buoys"
    options = ("west", "east")

    def buoys(self) -> np.ndarray:
        """(2, 2) buoy positions (m)."""
        h = self.config.spacing / 2
        return np.array([[-h, 100.0], [h, 100.0]])

    def vehicles(self, rng: np.random.Generator) -> list[VehicleSpec]:
        """Boats in a row at the dock, heading north."""
        return [VehicleSpec(vehicle_name(i), "heron", float(x), 0.0)
                for i, x in enumerate(rng.uniform(-20, 20, self.config.boats))]

    def nod_params(self) -> NODParams:
        """The option structure."""
        c = self.config
        return NODParams(d=c.d, u=c.u, alpha=0.2, beta=0.0, gamma=c.gamma, delta=0.0)

    def behaviors(self) -> tuple[list[Behavior], np.ndarray]:
        """One waypoint per buoy; option j runs behaviour j."""
        self.to = [Waypoint(name=f"to_{o}", priority=100.0, speed=1.5, capture_radius=5.0)
                   for o in self.options]
        return list(self.to), np.eye(2, dtype=int)

    def reset(self, sim: Simulation, rng: np.random.Generator) -> None:
        """Point each waypoint at its buoy."""
        super().reset(sim, rng)
        for wp, xy in zip(self.to, self.buoys(), strict=True):
            wp.set_targets(np.tile(xy, (sim.n_agents, 1)))

    def inputs(self, sim: Simulation, contacts: Contacts) -> np.ndarray:
        """b_i favours the nearer buoy, from agent i's own position only."""
        d = np.linalg.norm(sim.position[:, None, :] - self.buoys()[None], axis=2)
        pref = self.config.gain * (d[:, 1] - d[:, 0]) / np.maximum(d.sum(axis=1), 1e-9)
        return np.column_stack([pref / 2, -pref / 2])

    def render(self, sim: Simulation) -> RenderData:
        """The two buoys."""
        return {"objects": [{"name": f"{o} buoy", "kind": "buoy", "x": float(x),
                             "y": float(y), "heading": 0.0, "color": "#ffbf00"}
                            for o, (x, y) in zip(self.options, self.buoys(), strict=True)],
                "bounds": [-150.0, -30.0, 150.0, 150.0]}


def main() -> None:
    register(ScenarioSpec("buoys", f"{__name__}:BuoysScenario", default_duration=120.0))
    assert scenario_class("buoys") is BuoysScenario
    check_scenario(BuoysScenario)  # the conformance check every scenario passes
    with tempfile.TemporaryDirectory() as tmp:
        toml = Path(tmp, "buoys.toml")
        toml.write_text(to_toml(BuoysConfig(boats=6), "buoys"))
        sim = Simulation(make_scenario("buoys", config_file=toml), seed=1)
        sim.run(60.0)
    print(f"buoys: {sim.n_agents} boats, fleet count after {sim.t:.0f} s: {sim.fleet_count()}")


if __name__ == "__main__":
    main()
