"""Onboard mode: one CBPA agent beside one autopilot, deciding with its peers over MAVLink.

:class:`OnboardAgent` runs agent i (system id i + 1) of a scenario. Its step is exactly
the runtime's per-agent update for row i (:meth:`console.runtime.Simulation.tick`): it
keeps a :class:`Simulation` of the whole fleet in which

* row i is itself: pose, speed and battery from its autopilot's telemetry;
* every other row k holds the last report received from peer k over MAVLink (a
  ``DEBUG_FLOAT_ARRAY`` named ``cbpa_z``, ``array_id`` = sender's system id, ``data`` =
  [x, y, heading, speed, option, z_1 … z_No] in the scenario's local frame), with
  ``link_up[k]`` False once peer k has been silent for ``peer_timeout_s``;

and ticks it. Because the runtime computes agent i's inputs, opinion update, option and
helm from row i and i's inbox only (the locality the runtime guarantees and tests), the
other rows' results are simply discarded and overwritten by the next reports: agent i's
update is the N = 1 case fed by its inbox. Its desired heading and speed go to the
autopilot as GUIDED targets; its own report is broadcast on every peer link each tick.
The console need not take part: it can watch the same links.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from console.agents.geodesy import GeoOrigin
from console.server.mavlink.backend import command_and_read, read_own_telemetry, scenario_origin
from console.server.mavlink.link import MavlinkLink, mavlink
from console.server.mavlink.vehicle import MavlinkVehicle

if TYPE_CHECKING:
    from console.runtime import Simulation
    from console.scenarios.base import Scenario

OPINION_NAME = "cbpa_z"
"""DEBUG_FLOAT_ARRAY name of an agent's report."""
HEADER = 5
"""Floats before the opinion vector: x, y, heading, speed, option."""
MAX_FLOATS = 58
"""DEBUG_FLOAT_ARRAY capacity."""


@dataclass(frozen=True)
class PeerReport:
    """The last report of one peer.

    Attributes:
        x, y: position in the local frame (m).
        heading: nautical degrees. speed: m/s.
        option: option index. z: opinion vector (N_o,).
        sent_us: sender's timestamp (µs), used to drop duplicates and reordering.
        received: monotonic receive time (s).
    """

    x: float
    y: float
    heading: float
    speed: float
    option: int
    z: np.ndarray
    sent_us: int
    received: float


def encode_report(link: MavlinkLink, sysid: int, x: float, y: float, heading: float,
                  speed: float, option: int, z: Sequence[float], sent_us: int) -> Any:
    """The DEBUG_FLOAT_ARRAY of one agent's report."""
    data = [float(x), float(y), float(heading), float(speed), float(option),
            *(float(v) for v in z)]
    if len(data) > MAX_FLOATS:
        raise ValueError(f"{len(z)} options do not fit a DEBUG_FLOAT_ARRAY "
                         f"(at most {MAX_FLOATS - HEADER})")
    data += [0.0] * (MAX_FLOATS - len(data))
    return link.mav.debug_float_array_encode(sent_us, OPINION_NAME.encode(), sysid, data)


class _OnboardBackend:
    """Step 4 for row ``index`` only: command the own autopilot, read its telemetry."""

    def __init__(self, index: int, vehicle: MavlinkVehicle, origin: GeoOrigin) -> None:
        self.index, self.vehicle, self.origin = index, vehicle, origin

    def step(self, sim: Simulation, dt: float) -> None:
        command_and_read(sim, self.index, self.vehicle, self.origin)


class OnboardAgent:
    """One CBPA agent running beside its autopilot.

    Args:
        scenario: the mission (every agent of the fleet must run the same one, with the
            same configuration and seed, so that they share options, inputs and origin).
        sysid: this agent's system id; it is fleet row ``sysid - 1``.
        vehicle_url: link to the own autopilot.
        peer_urls: links to the peers (a radio, or a UDP mesh on one machine).
        seed: the run's seed (the initial opinions of every row come from it).
        dt: tick length (s); the agent ticks in real time.
        peer_timeout_s: a peer silent this long (s) leaves the agent's comm graph.
        passphrase: MAVLink 2 signing passphrase for every link.
        engage: put the autopilot in GUIDED and arm it.
    """

    def __init__(
        self,
        scenario: Scenario,
        sysid: int,
        vehicle_url: str,
        peer_urls: Sequence[str],
        *,
        seed: int = 0,
        dt: float = 0.1,
        peer_timeout_s: float = 3.0,
        passphrase: str | None = None,
        engage: bool = True,
    ) -> None:
        from console.runtime import Simulation

        if not (math.isfinite(peer_timeout_s) and peer_timeout_s > 0):
            raise ValueError(f"peer_timeout_s must be > 0 s, got {peer_timeout_s}")
        self.sysid = int(sysid)
        self.index = self.sysid - 1
        self.origin = scenario_origin(scenario)
        self.peer_timeout_s = float(peer_timeout_s)
        self.reports: dict[int, PeerReport] = {}
        self.rejected: dict[str, int] = {"bad_shape": 0, "bad_sysid": 0, "stale": 0}
        self._lock = threading.Lock()
        self.vehicle_link = MavlinkLink(
            vehicle_url, source_system=self.sysid,
            source_component=mavlink.MAV_COMP_ID_ONBOARD_COMPUTER, accept_sysids=(),
            passphrase=passphrase, heartbeat=True,
            heartbeat_type=mavlink.MAV_TYPE_ONBOARD_CONTROLLER)
        self.peer_links: list[MavlinkLink] = []
        try:
            # A companion computer is not the ground station the GCS failsafe watches
            # (SYSID_MYGCS): leave the autopilot's failsafe parameters to the console.
            self.vehicle = MavlinkVehicle(self.vehicle_link, self.sysid, name=f"agent{sysid}",
                                          engage=engage, gcs_failsafe=None)
            for url in peer_urls:
                link = MavlinkLink(url, source_system=self.sysid,
                                   source_component=mavlink.MAV_COMP_ID_ONBOARD_COMPUTER,
                                   passphrase=passphrase)
                link.subscribe(self._on_peer)
                self.peer_links.append(link)
            self.sim = Simulation(scenario, seed, dt=dt, backend_factory=lambda s: (
                _OnboardBackend(self.index, self.vehicle, self.origin)))
        except Exception:
            self.close()
            raise
        if not 0 <= self.index < self.sim.n_agents:
            self.close()
            raise ValueError(f"sysid {sysid} has no row in scenario {scenario.name} "
                             f"({self.sim.n_agents} boats: sysids 1..{self.sim.n_agents})")
        self.started_at: float | None = None

    # -- the inbox ------------------------------------------------------------------------------

    def _on_peer(self, m: Any) -> None:
        if m.get_type() != "DEBUG_FLOAT_ARRAY" or m.name != OPINION_NAME:
            return
        k = int(m.array_id) - 1
        if m.array_id != m.get_srcSystem() or not 0 <= k < self.sim.n_agents:
            self.rejected["bad_sysid"] += 1
            return
        if k == self.index:
            return  # our own broadcast echoed back
        no = self.sim.n_options
        d = m.data
        opt = d[4]
        if not (float(opt).is_integer() and 0 <= opt < no):
            self.rejected["bad_shape"] += 1
            return
        with self._lock:
            old = self.reports.get(k)
            if old is not None and m.time_usec <= old.sent_us:
                self.rejected["stale"] += 1
                return
            self.reports[k] = PeerReport(
                float(d[0]), float(d[1]), float(d[2]) % 360.0, max(0.0, float(d[3])),
                int(opt), np.asarray(d[HEADER:HEADER + no], dtype=float), int(m.time_usec),
                time.monotonic())

    def heard_peers(self) -> list[int]:
        """Fleet rows heard from within ``peer_timeout_s``."""
        now = time.monotonic()
        return sorted(k for k, r in self.reports.items()
                      if now - r.received <= self.peer_timeout_s)

    def _load_peers(self) -> None:
        sim, now = self.sim, time.monotonic()
        with self._lock:
            reports = dict(self.reports)
        for k in range(sim.n_agents):
            if k == self.index:
                continue
            r = reports.get(k)
            sim.link_up[k] = r is not None and now - r.received <= self.peer_timeout_s
            if r is None:
                continue
            st = sim.state
            st.x[k], st.y[k], st.heading[k], st.speed[k] = r.x, r.y, r.heading, r.speed
            sim.Z[k] = r.z
            sim.option[k] = r.option
            sim.undecided[k] = False

    # -- the step -------------------------------------------------------------------------------

    def step(self) -> None:
        """One tick of agent i: inbox → runtime update of row i → autopilot, broadcast."""
        sim, i = self.sim, self.index
        read_own_telemetry(sim, i, self.vehicle, self.origin)
        self._load_peers()
        sim.tick()
        self.broadcast()

    def broadcast(self) -> None:
        """Send the own report on every peer link."""
        sim, i = self.sim, self.index
        st = sim.state
        sent_us = int(time.time() * 1e6)
        for link in self.peer_links:
            link.send(encode_report(link, self.sysid, st.x[i], st.y[i], st.heading[i],
                                    st.speed[i], int(sim.option[i]), sim.Z[i], sent_us))

    def wait_ready(self, timeout_s: float, *, all_peers: bool = True) -> bool:
        """Block until the autopilot's position (and every peer, if asked) is known.

        Broadcasts the (initial) report meanwhile so that peers can find this agent.
        Returns False on timeout; the agent can still run with whom it has.
        """
        end = time.monotonic() + timeout_s
        need = self.sim.n_agents - 1 if all_peers else 0
        while time.monotonic() < end:
            read_own_telemetry(self.sim, self.index, self.vehicle, self.origin)
            self.broadcast()
            if (self.vehicle.telemetry.lat is not None and not self.vehicle.lost
                    and len(self.heard_peers()) >= need):
                return True
            time.sleep(self.sim.dt)
        return False

    def run(self, duration_s: float, stop: threading.Event | None = None) -> None:
        """Tick in real time for ``duration_s`` seconds (or until ``stop`` is set)."""
        stop = stop or threading.Event()
        dt = self.sim.dt
        self.started_at = time.monotonic()
        next_t = self.started_at
        end_tick = round(duration_s / dt)
        while self.sim.tick_count < end_tick and not stop.is_set():
            self.step()
            next_t += dt
            stop.wait(max(0.0, next_t - time.monotonic()))

    def status(self) -> dict[str, Any]:
        """The agent's own state, JSON-able."""
        sim, i = self.sim, self.index
        return {"sysid": self.sysid, "name": sim.names[i], "t": round(sim.t, 3),
                "tick": sim.tick_count, "option": sim.scenario.options[int(sim.option[i])],
                "option_index": int(sim.option[i]), "z": [float(v) for v in sim.Z[i]],
                "u": float(sim.u[i]), "x": float(sim.state.x[i]), "y": float(sim.state.y[i]),
                "desired_heading": float(sim.desired_heading[i]),
                "desired_speed": float(sim.desired_speed[i]), "peers": self.heard_peers(),
                "rejected": dict(self.rejected), "vehicle": self.vehicle.status(),
                "links": {ln.url: ln.stats.as_dict()
                          for ln in (self.vehicle_link, *self.peer_links)}}

    def close(self) -> None:
        """Stop the sender and close every link."""
        vehicle = getattr(self, "vehicle", None)
        if vehicle is not None:
            vehicle.stop()
        for link in (self.vehicle_link, *self.peer_links):
            link.close()
