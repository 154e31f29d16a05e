"""The behaviours of each option (A_c) and the gate that enables them per agent.

- **search** — ``voronoi_disperse`` (to the centroid of one's Voronoi region) and
  ``mdp_search`` (to the best MDP cell in it); in ``kemna`` mode also ``sample_own``
  (the samples one found oneself);
- **sample** — ``sample_assigned``, the location the Hungarian assignment gives the ego;
- **migrate** — ``migrate_to_xray`` / ``migrate_to_yankee``, MoveToRegion gated so that
  each agent runs only the one toward the zone it is not in;
- every option — ``avoid_vehicles``.

Targets are set by the scenario at ``value_hz`` and followed with waypoints, which
keeps the helm cheap (no polygon clipping at 4 Hz).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from console.agents.behaviors import AvoidCollision, MoveToRegion, Waypoint
from console.agents.ivp import Behavior, HelmContext, Objective
from console.scenarios.seek_sample.config import ZONE_KEYS, SeekSampleConfig
from console.scenarios.seek_sample.world import Zone

OPTION_BEHAVIOURS = np.array([
    [1, 1, 0, 1, 0, 0, 1],  # search (+ own samples in kemna mode)
    [0, 0, 1, 0, 0, 0, 1],  # sample
    [0, 0, 0, 0, 1, 1, 1],  # migrate
])
"""A_c: rows = options (search, sample, migrate), columns = :meth:`Behaviours.as_list`."""


class ZoneGate(Behavior):
    """Runs ``inner`` only for the agents where ``mask`` is set (zone or destination)."""

    def __init__(self, inner: Behavior) -> None:
        super().__init__(inner.name, inner.priority)
        self.inner = inner
        self.mask = np.zeros(0, dtype=bool)

    def reset(self, n_agents: int) -> None:
        """Reset the inner behaviour; nobody enabled."""
        super().reset(n_agents)
        self.inner.reset(n_agents)
        self.mask = np.zeros(n_agents, dtype=bool)

    def active(self, ctx: HelmContext, agents: np.ndarray) -> np.ndarray:
        """The mask and the inner behaviour's own condition."""
        self._require_reset(ctx)
        on = self.mask[agents].copy()
        if on.any():
            on[on] = self.inner.active(ctx, agents[on])
        return on

    def objective(self, ctx: HelmContext, agents: np.ndarray) -> Objective:
        """The inner behaviour's objective."""
        return self.inner.objective(ctx, agents)


@dataclass
class Behaviours:
    """The scenario's behaviour instances (the scenario sets their targets)."""

    disperse: Waypoint
    """To the centroid of one's Voronoi region (search)."""
    mdp: Waypoint
    """To the best MDP cell of one's Voronoi region (search)."""
    sample: Waypoint
    """To the assigned sample location (sample, cbpa)."""
    own: Waypoint
    """To the nearest sample one detected oneself (search, kemna)."""
    migrate: list[ZoneGate]
    """MoveToRegion to each zone, in :data:`.config.ZONE_KEYS` order."""
    avoid: AvoidCollision
    """Collision avoidance among the vehicles (every option)."""

    def as_list(self) -> list[Behavior]:
        """In the column order of :data:`OPTION_BEHAVIOURS`."""
        return [self.disperse, self.mdp, self.sample, self.own, *self.migrate, self.avoid]


def make_behaviours(c: SeekSampleConfig, zones: tuple[Zone, Zone]) -> Behaviours:
    """The behaviours with the configured speeds (m/s) and capture radii (m)."""
    return Behaviours(
        disperse=Waypoint(name="voronoi_disperse", priority=60.0, speed=c.search_speed,
                          capture_radius=8.0, slip_radius=12.0),
        mdp=Waypoint(name="mdp_search", priority=100.0, speed=c.search_speed,
                     capture_radius=c.grid_resolution / 2, slip_radius=c.grid_resolution),
        sample=Waypoint(name="sample_assigned", priority=100.0, speed=c.sample_speed,
                        capture_radius=2.0, slip_radius=4.0),
        own=Waypoint(name="sample_own", priority=200.0, speed=c.sample_speed,
                     capture_radius=2.0, slip_radius=4.0),
        migrate=[ZoneGate(MoveToRegion(zn.polygon, name=f"migrate_to_{zk}", priority=100.0,
                                       speed=c.migrate_speed))
                 for zk, zn in zip(ZONE_KEYS, zones, strict=True)],
        avoid=AvoidCollision(name="avoid_vehicles", priority=60.0, pwt_outer_dist=40.0,
                             pwt_inner_dist=12.0, min_util_cpa_dist=4.0,
                             max_util_cpa_dist=20.0, cpa_horizon_s=20.0),
    )


__all__ = ["OPTION_BEHAVIOURS", "Behaviours", "ZoneGate", "make_behaviours"]
