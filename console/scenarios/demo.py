"""``demo``: a handful of boats split between two survey stations.

The smallest complete CBPA mission, for tests and examples. Five Herons start near
the dock and choose between two options, *station A* and *station B*, by a two-option
dissensus (γ − δ < 0) over a range-limited comm graph. Each boat's input favours the
nearer station (b ∝ the normalised distance difference), so the split follows the
geometry; the coupling makes the fleet divide its effort instead of all going to one
station. The behavior for each option is one waypoint to its station.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from console.agents.behaviors import Waypoint
from console.agents.comms import CommsConfig
from console.agents.contacts import Contacts
from console.agents.ivp import Behavior
from console.agents.nod import NODParams
from console.messages import Region, RenderData
from console.runtime import Simulation
from console.scenarios import fields
from console.scenarios.base import Scenario, VehicleSpec, vehicle_name
from console.scenarios.config import nod_param, param


@dataclass(frozen=True)
class DemoConfig:
    """Parameters of the demo scenario."""

    boats: int = param(5, min=1, max=50, help="number of Herons")
    station_a: tuple[float, float] = param((-60.0, 140.0), unit="m", help="station A (x, y)")
    station_b: tuple[float, float] = param((60.0, 140.0), unit="m", help="station B (x, y)")
    start_spread: float = param(40.0, unit="m", min=0.0, max=500.0,
                                help="half-width of the start box around the dock")
    transit_speed: float = fields.speed(1.8, help="waypoint speed")
    input_gain: float = param(0.3, unit="1/s", min=0.0, max=10.0, tunable=True,
                              help="gain η of the nearer-station input")
    comm_range: float = fields.comm_range(150.0)
    d: float = nod_param("d", 1.0, help="resistance")
    u: float = nod_param("u", 2.0, help="attention")
    alpha: float = nod_param("alpha", 0.2, help="self-reinforcement")
    gamma: float = nod_param("gamma", -0.6,
                             help="neighbour same-option coupling (< 0: dissensus)")


class DemoScenario(Scenario[DemoConfig]):
    """Two stations, a small fleet, a dissensus split."""

    name = "demo"
    title = "Demo: split between two stations"
    options = ("station_a", "station_b")
    option_colors = ("#2b8cbe", "#e6550d")

    def vehicles(self, rng: np.random.Generator) -> list[VehicleSpec]:
        """Boats in a box around the dock at the origin, heading north."""
        c = self.config
        xy = rng.uniform(-c.start_spread, c.start_spread, size=(c.boats, 2))
        return [VehicleSpec(vehicle_name(i), "heron", float(x), float(y), 0.0)
                for i, (x, y) in enumerate(xy)]

    def nod_params(self) -> NODParams:
        """Two-option dissensus."""
        c = self.config
        return NODParams(d=c.d, u=c.u, alpha=c.alpha, beta=0.0, gamma=c.gamma, delta=0.0)

    def comms_config(self) -> CommsConfig:
        """Range-limited comms."""
        return CommsConfig(comm_range=self.config.comm_range)

    def behaviors(self) -> tuple[list[Behavior], np.ndarray]:
        """One waypoint behavior per station."""
        c = self.config
        self._wp_a = Waypoint(name="to_station_a", priority=100.0, speed=c.transit_speed,
                              capture_radius=8.0)
        self._wp_b = Waypoint(name="to_station_b", priority=100.0, speed=c.transit_speed,
                              capture_radius=8.0)
        return [self._wp_a, self._wp_b], np.eye(2, dtype=int)

    def reset(self, sim: Simulation, rng: np.random.Generator) -> None:
        """Stations are fixed; remember when each boat first decided."""
        super().reset(sim, rng)
        n = sim.n_agents
        self._wp_a.set_targets(np.tile(self.config.station_a, (n, 1)))
        self._wp_b.set_targets(np.tile(self.config.station_b, (n, 1)))
        self.first_decision = np.full(n, np.nan)

    def set_config(self, config: Any) -> None:
        """Tunable: transit speed and input gain."""
        super().set_config(config)
        for wp in (getattr(self, "_wp_a", None), getattr(self, "_wp_b", None)):
            if wp is not None:
                wp.speed = config.transit_speed

    def inputs(self, sim: Simulation, contacts: Contacts) -> np.ndarray:
        """b_i = η (dB − dA)/(dA + dB) · (+1, −1)/2: favour the nearer station."""
        pos = sim.position
        da = np.linalg.norm(pos - np.asarray(self.config.station_a), axis=1)
        db = np.linalg.norm(pos - np.asarray(self.config.station_b), axis=1)
        pref = self.config.input_gain * (db - da) / np.maximum(da + db, 1e-9)
        return np.column_stack([pref / 2, -pref / 2])

    def world_update(self, sim: Simulation, dt: float) -> None:
        """Record the first time each boat's strongest opinion passed 0.1."""
        decided = np.isnan(self.first_decision) & (np.abs(sim.Z).max(axis=1) > 0.1)
        self.first_decision[decided] = sim.t

    def metrics(self, sim: Simulation) -> dict[str, Any]:
        """Final split, time to decide, switches, distance to the chosen station."""
        stations = np.array([self.config.station_a, self.config.station_b])
        dist = np.linalg.norm(sim.position - stations[sim.option], axis=1)
        return {
            "t": round(sim.t, 3),
            "census": sim.fleet_count(),
            "first_decision_s": {name: (None if np.isnan(v) else round(float(v), 3))
                                 for name, v in zip(sim.names, self.first_decision,
                                                    strict=True)},
            "option_switches": {name: int(v) for name, v in
                                zip(sim.names, sim.option_switches, strict=True)},
            "distance_to_station_m": {name: round(float(v), 3) for name, v in
                                      zip(sim.names, dist, strict=True)},
            "mean_degree": float(np.mean(sim.contacts.degree())),
        }

    def render(self, sim: Simulation) -> RenderData:
        """The two stations as small squares."""
        regions: list[Region] = []
        for name, (x, y), color in (("station A", self.config.station_a, "#2b8cbe"),
                                    ("station B", self.config.station_b, "#e6550d")):
            r = 10.0
            regions.append({"name": name, "color": color, "fill": True,
                            "points": [[x - r, y - r], [x + r, y - r], [x + r, y + r],
                                       [x - r, y + r]]})
        return {"regions": regions, "objects": [], "lines": [],
                "bounds": [-140.0, -60.0, 140.0, 200.0]}
