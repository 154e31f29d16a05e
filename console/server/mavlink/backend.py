"""The runtime's vehicle backend for a fleet of MAVLink boats, or of MAVLink and simulated.

:class:`MavlinkBackend` is step 4 of the tick (``VehicleBackend.step``) when some or all
rows of the fleet are real (or ``cbpa sim-vehicle``) boats:

* MAVLink rows: push the helm's ``desired_heading`` / ``desired_speed`` to the boat (HOLD
  instead while ``sim.held[i]``), copy its latest telemetry into ``sim.state`` (lat/lon →
  x east, y north through the scenario's origin), and set ``sim.link_up[i] = not lost``.
  The runtime passes ``link_up`` to the comms model, so a lost boat leaves the comm graph
  and the rest of the fleet decides without it; it rejoins when heard again.
* Simulated rows: integrate the project's USV dynamics for those rows only.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from console.agents.dynamics import FleetDynamics
from console.agents.geodesy import DEFAULT_ORIGIN as DEFAULT_ORIGIN  # re-exported
from console.agents.geodesy import GeoOrigin
from console.agents.geodesy import scenario_origin as scenario_origin  # re-exported
from console.runtime import VehicleLink
from console.server.mavlink.vehicle import MavlinkVehicle, mode_name

if TYPE_CHECKING:
    from console.runtime import Simulation

class MavlinkBackend:
    """Drives the MAVLink rows of a fleet and simulates the others.

    Args:
        sim: the simulation whose rows this backend serves.
        vehicles: one entry per fleet row: a :class:`MavlinkVehicle`, or None for a
            simulated boat. Shorter than the fleet: the remaining rows are simulated.
        origin: geodetic origin of the local frame; default: the scenario's.

    Raises:
        ValueError: more vehicles than fleet rows.
    """

    def __init__(self, sim: Simulation, vehicles: Sequence[MavlinkVehicle | None], *,
                 origin: GeoOrigin | None = None) -> None:
        n = sim.n_agents
        if len(vehicles) > n:
            raise ValueError(
                f"the fleet file lists {len(vehicles)} vehicles but scenario "
                f"{sim.scenario.name} has {n} boats; set the scenario's boat count")
        self.vehicles: list[MavlinkVehicle | None] = [*vehicles, *([None] * (n - len(vehicles)))]
        self.origin = origin if origin is not None else scenario_origin(sim.scenario)
        self.real = np.array([v is not None for v in self.vehicles], dtype=bool)
        self.sim_rows = np.flatnonzero(~self.real)
        self.dynamics = (FleetDynamics([sim.models[i] for i in self.sim_rows])
                         if len(self.sim_rows) else None)
        # Until a boat is heard it is not in the comm graph.
        sim.link_up[self.real] = False
        for i, v in enumerate(self.vehicles):
            if v is not None:
                sim.links[i] = link_of(v)

    def step(self, sim: Simulation, dt: float) -> None:
        """Command the MAVLink boats, read their telemetry, integrate the simulated ones."""
        st = sim.state
        for i, v in enumerate(self.vehicles):
            if v is None:
                continue
            command_and_read(sim, i, v, self.origin)
            sim.link_up[i] = not v.lost
            sim.links[i] = link_of(v)
        if self.dynamics is not None:
            rows = self.sim_rows
            sub = st.subset(rows)
            self.dynamics.step(sub, sim.desired_heading[rows], sim.desired_speed[rows], dt,
                               enabled=sim.enabled[rows])
            st.rows[:, rows] = sub.rows

    def status(self) -> list[dict[str, Any] | None]:
        """Per row: the MAVLink vehicle's status, or None for a simulated boat."""
        return [v.status() if v is not None else None for v in self.vehicles]


def link_of(v: MavlinkVehicle) -> VehicleLink:
    """What the console knows of ``v``'s link now: mode, override, last-heard age (s)."""
    tel = v.telemetry
    heard = tel.last_heartbeat
    return VehicleLink(
        source="mavlink", mode=mode_name(tel.custom_mode) if heard is not None else None,
        override=bool(v.override),
        last_heard=None if heard is None else round(max(0.0, v.clock() - heard), 3))


def command_and_read(sim: Simulation, i: int, v: MavlinkVehicle, origin: GeoOrigin) -> None:
    """Step 4 of the tick for MAVLink row i: HOLD, or send the helm's heading and speed
    (capped at the vehicle's maximum); then copy in its latest telemetry."""
    if sim.held[i]:
        v.hold()
    else:
        v.release()
        v.command(float(sim.desired_heading[i]),
                  float(max(0.0, min(sim.desired_speed[i], sim.speed_max[i]))))
    read_own_telemetry(sim, i, v, origin)


def read_own_telemetry(sim: Simulation, i: int, v: MavlinkVehicle, origin: GeoOrigin) -> None:
    """Copy the autopilot's latest pose, speed and battery into row i."""
    tel, st = v.telemetry, sim.state
    if tel.lat is not None and tel.lon is not None:
        x, y = origin.to_local(tel.lat, tel.lon)
        st.x[i], st.y[i] = float(x), float(y)
    if tel.heading is not None:
        st.heading[i] = tel.heading % 360.0
    if tel.speed is not None:
        st.speed[i] = tel.speed
    if tel.battery is not None:
        st.battery[i] = min(1.0, max(0.0, tel.battery))
