"""Search inside one's own Voronoi cell: go to the grid cell that has waited longest.

Paper §VII (an efficient scouting behaviour within the USV's Voronoi cell, after Evans
et al. 2022) and §IX (go to the grid cell of highest expected value within the cell).
The search area is a regular grid. Every agent keeps its *own* copy of the grid (an
N × ny × nx array: what agent i believes), marking as visited the cells near its own
position and near the positions its neighbours report — agent i reads only its own
row and its own report rows, as onboard. A cell's value is the time since it was
last visited, saturating at ``revisit_time_s`` (never-visited cells start saturated),
optionally discounted by distance. The target is the best grid cell whose centre lies
in the agent's Voronoi cell (the same cell :class:`~console.agents.behaviors.voronoi.
Voronoi` computes); ties go to the nearest, then to the lowest flat index.

An external value grid (e.g. the seek-and-sample MVI reward) can replace the
age-based value with :meth:`VoronoiSearch.set_value_grid`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numba
import numpy as np

from console.agents.behaviors._cells import Cells, RegionLike, search_targets
from console.agents.behaviors._common import check_positive
from console.agents.behaviors.voronoi import CellBehavior
from console.agents.contacts import Contacts
from console.agents.ivp import HelmContext
from console.agents.ivp.steer import Aim

_TIE = 1e-9
"""Values closer than this count as equal when choosing a target."""


@numba.njit(cache=True)
def _mark_visits(last_visit: np.ndarray, position: np.ndarray, t: float, owner: np.ndarray,
                 pts: np.ndarray, age: np.ndarray, origin: np.ndarray, resolution: float,
                 radius: float, reach: int) -> None:
    """Every agent i's own position (``position[i]``, m) marks its grid at time t (s),
    and every report e (at ``pts[e]``, m) marks its owner's grid at t − age[e]: the
    last_visit of every grid cell within ``radius`` (m) of the point (and the one
    holding it) is raised to that time; cells up to ``reach`` rows/columns away are
    tried."""
    ny, nx = last_visit.shape[1], last_visit.shape[2]
    n = position.shape[0]
    for p in range(n + owner.shape[0]):
        if p < n:
            i, x, y, when = p, position[p, 0], position[p, 1], t
        else:
            e = p - n
            i, x, y, when = owner[e], pts[e, 0], pts[e, 1], t - age[e]
        r0 = math.floor((y - origin[1]) / resolution)
        c0 = math.floor((x - origin[0]) / resolution)
        for r in range(max(r0 - reach, 0), min(r0 + reach + 1, ny)):
            cy = origin[1] + (r + 0.5) * resolution
            for c in range(max(c0 - reach, 0), min(c0 + reach + 1, nx)):
                cx = origin[0] + (c + 0.5) * resolution
                near = (r == r0 and c == c0) or math.hypot(cx - x, cy - y) <= radius
                if near and when > last_visit[i, r, c]:
                    last_visit[i, r, c] = when


class VoronoiSearch(CellBehavior):
    """Steer to the highest-value grid cell inside one's own Voronoi cell.

    Args:
        name: behaviour name.
        priority: weight w_q.
        region: the polygon partitioned into Voronoi cells (m); see :meth:`set_region`.
        speed: transit speed (m/s).
        grid_resolution_m: side of a grid cell (m).
        revisit_time_s: age (s) at which a cell's value saturates.
        visit_radius_m: a cell is visited when its centre is within this distance (m)
            of an agent (the cell holding the agent always is). Default: the resolution.
        grid_bounds: (min_x, min_y, max_x, max_y) of the grid (m), fixed for the run;
            default the region's bounds. Make it cover the region's whole path if the
            region moves; grid cells outside the current region are never targets.
        distance_scale_m: if set, value is divided by (1 + distance / scale).
        capture_radius: within this distance (m) of the target the agent stops.
            Default half a grid cell.
        allowed_options, neighbor_filter: which report rows count as Voronoi
            neighbours, as in :class:`~console.agents.behaviors.voronoi.Voronoi`.
            Every report still marks visits.
        share_cells_with: a Voronoi behaviour over the same region and neighbours that
            runs before this one in the helm; its cells of this tick are reused instead
            of computed again (the patrol option runs both).

    Attributes:
        origin: the grid's lower-left corner (m), (2,).
        resolution: cell side (m).
        shape: (ny, nx); cell (r, c) has centre origin + ((c + ½), (r + ½)) · resolution.
        last_visit: when each agent believes each cell was last visited (s),
            (N, ny, nx), −inf for never.
        cells: each agent's last Voronoi cell (None until computed), length N.
        targets: the point each agent last steered to (m), (N, 2).
        target_index: its grid (row, col), (N, 2) int, −1 when the cell centroid was
            used because no grid centre lay inside the Voronoi cell.
    """

    def __init__(self, name: str = "voronoi_search", priority: float = 100.0, *,
                 region: RegionLike, speed: float, grid_resolution_m: float = 10.0,
                 revisit_time_s: float = 300.0, visit_radius_m: float | None = None,
                 grid_bounds: tuple[float, float, float, float] | None = None,
                 distance_scale_m: float | None = None, capture_radius: float | None = None,
                 allowed_options: tuple[int, ...] | None = None,
                 neighbor_filter: Callable[[Contacts], np.ndarray] | None = None,
                 share_cells_with: Any = None) -> None:
        resolution = check_positive("grid_resolution_m", grid_resolution_m)
        super().__init__(name, priority, region=region, speed=speed,
                         capture_radius=0.5 * resolution if capture_radius is None
                         else capture_radius,
                         allowed_options=allowed_options, neighbor_filter=neighbor_filter)
        self.share_cells_with = share_cells_with
        self.resolution = resolution
        self.revisit_time_s = check_positive("revisit_time_s", revisit_time_s)
        self.visit_radius_m = (
            self.resolution if visit_radius_m is None
            else check_positive("visit_radius_m", visit_radius_m)
        )
        self.distance_scale_m = (None if distance_scale_m is None
                                 else check_positive("distance_scale_m", distance_scale_m))
        b = np.asarray(self.region.bounds if grid_bounds is None else grid_bounds, dtype=float)
        if b.shape != (4,) or not np.all(np.isfinite(b)) or b[2] <= b[0] or b[3] <= b[1]:
            raise ValueError(f"grid_bounds must be finite (min_x, min_y, max_x, max_y), got {b}")
        self.origin = b[:2].copy()
        self.shape = (
            max(1, math.ceil((b[3] - b[1]) / self.resolution - 1e-9)),
            max(1, math.ceil((b[2] - b[0]) / self.resolution - 1e-9)),
        )
        self.xs = self.origin[0] + (np.arange(self.shape[1]) + 0.5) * self.resolution
        """Cell-centre x (m) of each grid column, (nx,)."""
        self.ys = self.origin[1] + (np.arange(self.shape[0]) + 0.5) * self.resolution
        """Cell-centre y (m) of each grid row, (ny,)."""
        self._external: np.ndarray | None = None
        self.reset(0)

    # -- state --------------------------------------------------------------------
    def reset(self, n_agents: int) -> None:
        """Every cell never visited, for a fleet of ``n_agents``."""
        super().reset(n_agents)
        self.last_visit = np.full((self.n_agents, *self.shape), -np.inf)
        self.targets = np.zeros((self.n_agents, 2))
        self.target_index = np.full((self.n_agents, 2), -1, dtype=np.int64)
        self._updated_at: float | None = None
        if self._external is not None and self._external.shape[0] != self.n_agents:
            self._external = None

    def set_value_grid(self, values: np.ndarray | None) -> None:
        """Use ``values`` (N, ny, nx), finite, instead of the age; None goes back to age."""
        if values is None:
            self._external = None
            return
        v = np.asarray(values, dtype=float)
        if v.shape != (self.n_agents, *self.shape):
            raise ValueError(
                f"values must have shape {(self.n_agents, *self.shape)} (N, ny, nx), got "
                f"{v.shape}; call reset(N) first if the fleet size changed"
            )
        if not np.all(np.isfinite(v)):
            raise ValueError("values must be finite")
        self._external = v.copy()

    def value_grid(self, t: float) -> np.ndarray:
        """Each agent's value of each cell at time ``t`` (s), (N, ny, nx)."""
        if self._external is not None:
            return self._external
        return self._age(self.last_visit, t)

    def _age(self, last_visit: np.ndarray, t: float) -> np.ndarray:
        # −inf (never visited) saturates to revisit_time: no NaN, no inf.
        return np.clip(t - last_visit, 0.0, self.revisit_time_s)

    def cell_of(self, points: np.ndarray) -> np.ndarray:
        """Grid (row, col) holding each point (m), (M, 2) int; may be outside the grid."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        rc = np.floor((p - self.origin) / self.resolution).astype(np.int64)
        return rc[:, ::-1]

    def update(self, ctx: HelmContext) -> None:
        """Mark the cells near each agent and near each position it heard of as visited.

        Call once per tick before the helm (the objective does it itself if not done
        for this ``ctx.t``). A neighbour's report marks its cells at the time it was
        sent (t − age).
        """
        self._require_reset(ctx)
        c = ctx.contacts
        reach = math.ceil(self.visit_radius_m / self.resolution) + 1
        _mark_visits(self.last_visit, ctx.position, float(ctx.t), c.owner,
                     np.ascontiguousarray(c.position, dtype=float),
                     np.asarray(c.age, dtype=float), self.origin, self.resolution,
                     self.visit_radius_m, reach)
        self._updated_at = float(ctx.t)

    # -- targets ------------------------------------------------------------------
    def _shared_cells(self, ctx: HelmContext, agents: np.ndarray) -> Cells | None:
        if self.share_cells_with is None or self.neighbor_filter is not None:
            return None
        return self.share_cells_with.cells_for(ctx, agents, self._region, self.allowed_options)

    def compute_targets(self, ctx: HelmContext, agents: np.ndarray) -> np.ndarray:
        """Compute and store the cells and targets of ``agents``; returns targets (k, 2) m."""
        self._require_reset(ctx)
        agents = np.asarray(agents, dtype=np.int64)
        cells = self._agent_cells(ctx, agents)
        external = self._external is not None
        return search_targets(cells, ctx.position, self.xs, self.ys,
                              self._external if external else self.last_visit,
                              is_age=not external, t=float(ctx.t),
                              revisit=self.revisit_time_s, scale=self.distance_scale_m,
                              tie=_TIE, target_index=self.target_index, targets=self.targets)

    def aim(self, ctx: HelmContext, agents: np.ndarray) -> Aim:
        """Each agent's best grid cell at the transit speed (course and speed peaks)."""
        self._require_reset(ctx)
        if self._updated_at != float(ctx.t):
            self.update(ctx)
        return Aim(self.compute_targets(ctx, agents), self.speed,
                   capture_radius=self.capture_radius)
