"""Lloyd dispersal over a region: head for the centroid of one's own Voronoi cell.

Paper §VII (patrolling) and §IX (searching): the region around the HVU (or a search
zone) is partitioned into Voronoi cells among the agents that take part, and each
agent steers toward its cell's centroid (Lloyd's algorithm run through the vehicles'
motion). Agent i's cell is computed from its own position and the positions in its
own inbox only — a neighbour it has no fresh report of does not exist for it — so
the cells of two agents may overlap while the comm graph is incomplete, as they do on
real boats.

The objective is a MOOS waypoint-style pair of ZAIC peaks coupled by sum: course
peaked at the bearing to the target (linear down to 0 at the opposite course) and
speed peaked at the transit speed, each scaled to 0..50 so the sum is 0..100. Inside
``capture_radius`` the course part is flat and the speed peak moves to 0: the agent
is content to stop.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from shapely.geometry import MultiPolygon, Polygon

from console.agents.behaviors._cells import (
    Cell,
    Cells,
    Region,
    RegionLike,
    agent_cells,
)
from console.agents.behaviors._common import SteeringBehavior, check_positive
from console.agents.contacts import Contacts
from console.agents.ivp import HelmContext
from console.agents.ivp.steer import Aim


def _check_options(allowed_options: tuple[int, ...] | None) -> tuple[int, ...] | None:
    if allowed_options is None:
        return None
    opts = tuple(int(o) for o in allowed_options)
    if not opts:
        raise ValueError("allowed_options must name at least one option (or be None)")
    return opts


class CellBehavior(SteeringBehavior):
    """What the Voronoi behaviours share: a region, the neighbour rule, each agent's cell.

    Args:
        name: behaviour name.
        priority: weight w_q.
        region: the polygon to partition (m), or a :class:`Region`; change it with
            :meth:`set_region`.
        speed: transit speed toward the target (m/s).
        capture_radius: within this distance of the target (m) the agent stops.
        allowed_options: only reports from agents whose chosen option is in this
            set take part (e.g. ``(PATROL,)``); None: every reported agent.
        neighbor_filter: optional ``filter(contacts) -> (E,) bool`` on the report
            rows, ANDed with ``allowed_options``.

    Attributes:
        cells_time: when each agent's cell was last computed (s), (N,), NaN for never.
    """

    def __init__(self, name: str, priority: float, *, region: RegionLike, speed: float,
                 capture_radius: float, allowed_options: tuple[int, ...] | None,
                 neighbor_filter: Callable[[Contacts], np.ndarray] | None) -> None:
        super().__init__(name, priority)
        self.set_region(region)
        self.speed = check_positive("speed", speed, allow_zero=True)
        self.capture_radius = check_positive("capture_radius", capture_radius, allow_zero=True)
        self.allowed_options = _check_options(allowed_options)
        if neighbor_filter is not None and not callable(neighbor_filter):
            raise ValueError("neighbor_filter must be callable: filter(contacts) -> (E,) bool")
        self.neighbor_filter = neighbor_filter

    def reset(self, n_agents: int) -> None:
        """Forget every cell; arrays sized for ``n_agents``."""
        super().reset(n_agents)
        self._cell_set = np.full(self.n_agents, None, dtype=object)  # the Cells holding it
        self._cell_row = np.zeros(self.n_agents, dtype=np.int64)  # its row there
        self.cells_time = np.full(self.n_agents, np.nan)

    def set_region(self, region: RegionLike) -> None:
        """Partition this region from the next tick on (e.g. the patrol area moved).

        A :class:`Region` is used as it is (checked and split when it was made; a
        region that moves is best handed as ``Region.translated``); a polygon is
        checked and split here.
        """
        self._region = region if isinstance(region, Region) else Region(region)

    @property
    def region(self) -> Polygon | MultiPolygon:
        """The polygon partitioned (m)."""
        return self._region.polygon

    @property
    def cells(self) -> list[Cell | None]:
        """The last cell computed for each agent (None until computed), length N."""
        return [None if s is None else s.polygon(r)
                for s, r in zip(self._cell_set.tolist(), self._cell_row.tolist(), strict=True)]

    def _agent_cells(self, ctx: HelmContext, agents: np.ndarray) -> Cells:
        """Compute (or reuse, see :meth:`cells_for`) and store the cells of ``agents``."""
        cells = self._shared_cells(ctx, agents)
        if cells is None:
            cells = agent_cells(ctx.position, ctx.contacts, agents, self._region.pieces,
                                allowed_options=self.allowed_options,
                                neighbor_filter=self.neighbor_filter)
        self._cell_set[agents] = cells
        self._cell_row[agents] = np.arange(len(agents))
        self.cells_time[agents] = float(ctx.t)
        return cells

    def _shared_cells(self, ctx: HelmContext, agents: np.ndarray) -> Cells | None:
        """Cells another behaviour computed this tick for the same question; default none."""
        return None

    def cells_for(self, ctx: HelmContext, agents: np.ndarray, region: Region,
                  allowed_options: tuple[int, ...] | None) -> Cells | None:
        """The cells computed this tick for ``agents``, if they answer the same question
        (same :class:`Region` object and neighbour rule, no custom filter); else None."""
        agents = np.asarray(agents, dtype=np.int64)
        if (not region.same_as(self._region) or allowed_options != self.allowed_options
                or self.neighbor_filter is not None or agents.size == 0
                or not np.all(self.cells_time[agents] == float(ctx.t))):
            return None
        sets = self._cell_set[agents]
        first = sets[0]
        if not all(s is first for s in sets.tolist()):
            return None
        rows = self._cell_row[agents]
        return first if np.array_equal(first.agents, agents) else first.take(rows)


class Voronoi(CellBehavior):
    """Lloyd dispersal: steer to the centroid of one's own Voronoi cell in ``region``.

    Args:
        name, priority, region, allowed_options, neighbor_filter: as
            :class:`CellBehavior`.
        speed: transit speed toward the centroid (m/s).
        capture_radius: within this distance of the centroid (m) the agent stops.
        course_basewidth_deg: width of the course peak's ramp (deg).

    Attributes:
        cells: the last cell computed for each agent (None until computed), length N.
        centroids: the point each agent last steered to (m), (N, 2) — the cell centroid,
            or the region's nearest point when the agent's cell was empty.
        has_cell: which agents have a computed cell, (N,) bool.
    """

    def __init__(self, name: str = "voronoi", priority: float = 100.0, *, region: RegionLike,
                 speed: float, capture_radius: float = 5.0,
                 allowed_options: tuple[int, ...] | None = None,
                 neighbor_filter: Callable[[Contacts], np.ndarray] | None = None,
                 course_basewidth_deg: float = 180.0) -> None:
        super().__init__(name, priority, region=region, speed=speed,
                         capture_radius=capture_radius, allowed_options=allowed_options,
                         neighbor_filter=neighbor_filter)
        bw = float(course_basewidth_deg)
        if not (np.isfinite(bw) and 0 <= bw <= 180):
            raise ValueError(f"course_basewidth_deg must be in [0, 180], got {bw}")
        self.course_basewidth_deg = bw
        self.reset(0)

    def reset(self, n_agents: int) -> None:
        """Forget every cell; arrays sized for ``n_agents``."""
        super().reset(n_agents)
        self.centroids = np.zeros((self.n_agents, 2))
        self.has_cell = np.zeros(self.n_agents, dtype=bool)

    def compute_cells(self, ctx: HelmContext, agents: np.ndarray) -> np.ndarray:
        """Compute and store the cells and targets of ``agents``; returns targets (k, 2) m."""
        self._require_reset(ctx)
        agents = np.asarray(agents, dtype=np.int64)
        targets = self._agent_cells(ctx, agents).targets
        self.centroids[agents] = targets
        self.has_cell[agents] = True
        return targets

    def aim(self, ctx: HelmContext, agents: np.ndarray) -> Aim:
        """Each agent's cell centroid at the transit speed (course and speed peaks)."""
        return Aim(self.compute_cells(ctx, agents), self.speed,
                   capture_radius=self.capture_radius,
                   course_basewidth_deg=self.course_basewidth_deg)
