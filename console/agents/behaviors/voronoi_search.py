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

import numpy as np
import shapely
from shapely.geometry import Polygon

from console.agents.behaviors._geometry import (
    Cell,
    agent_cells,
    cell_target,
    check_region,
    neighbor_rows,
)
from console.agents.behaviors.voronoi import _check_options, _check_speed, steer_objective
from console.agents.contacts import Contacts
from console.agents.ivp import Behavior, HelmContext, Objective

_TIE = 1e-9
"""Values closer than this count as equal when choosing a target."""


def _positive(name: str, v: float) -> float:
    f = float(v)
    if not (np.isfinite(f) and f > 0):
        raise ValueError(f"{name} must be finite and > 0, got {v}")
    return f


class VoronoiSearch(Behavior):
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

    def __init__(
        self,
        name: str = "voronoi_search",
        priority: float = 100.0,
        *,
        region: Polygon,
        speed: float,
        grid_resolution_m: float = 10.0,
        revisit_time_s: float = 300.0,
        visit_radius_m: float | None = None,
        grid_bounds: tuple[float, float, float, float] | None = None,
        distance_scale_m: float | None = None,
        capture_radius: float | None = None,
        allowed_options: tuple[int, ...] | None = None,
        neighbor_filter: Callable[[Contacts], np.ndarray] | None = None,
        share_cells_with: Any = None,
    ) -> None:
        super().__init__(name, priority)
        self.share_cells_with = share_cells_with
        self.region = check_region(region)
        self.speed = _check_speed(speed)
        self.resolution = _positive("grid_resolution_m", grid_resolution_m)
        self.revisit_time_s = _positive("revisit_time_s", revisit_time_s)
        self.visit_radius_m = (
            self.resolution if visit_radius_m is None
            else _positive("visit_radius_m", visit_radius_m)
        )
        self.distance_scale_m = (
            None if distance_scale_m is None else _positive("distance_scale_m", distance_scale_m)
        )
        self.capture_radius = (
            0.5 * self.resolution if capture_radius is None
            else float(capture_radius)
        )
        if not (np.isfinite(self.capture_radius) and self.capture_radius >= 0):
            raise ValueError(f"capture_radius must be finite and ≥ 0 m, got {capture_radius}")
        self.allowed_options = _check_options(allowed_options)
        if neighbor_filter is not None and not callable(neighbor_filter):
            raise ValueError("neighbor_filter must be callable: filter(contacts) -> (E,) bool")
        self.neighbor_filter = neighbor_filter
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
        self.cells: list[Cell | None] = [None] * self.n_agents
        self.targets = np.zeros((self.n_agents, 2))
        self.target_index = np.full((self.n_agents, 2), -1, dtype=np.int64)
        self._updated_at: float | None = None
        if self._external is not None and self._external.shape[0] != self.n_agents:
            self._external = None

    def set_region(self, region: Polygon) -> None:
        """Partition this polygon from the next tick on; the grid stays where it is."""
        self.region = check_region(region)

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
        n = ctx.n_agents
        owner = np.concatenate([np.arange(n), c.owner])
        pts = np.concatenate([ctx.position, c.position])
        when = np.concatenate([np.full(n, float(ctx.t)), float(ctx.t) - c.age])
        rc = self.cell_of(pts)
        k = math.ceil(self.visit_radius_m / self.resolution) + 1
        ny, nx = self.shape
        for dr in range(-k, k + 1):
            for dc in range(-k, k + 1):
                r, col = rc[:, 0] + dr, rc[:, 1] + dc
                inside = (r >= 0) & (r < ny) & (col >= 0) & (col < nx)
                cx = self.origin[0] + (col + 0.5) * self.resolution
                cy = self.origin[1] + (r + 0.5) * self.resolution
                near = np.hypot(cx - pts[:, 0], cy - pts[:, 1]) <= self.visit_radius_m
                hit = inside & (near | ((dr == 0) and (dc == 0)))
                np.maximum.at(self.last_visit, (owner[hit], r[hit], col[hit]), when[hit])
        self._updated_at = float(ctx.t)

    # -- targets ------------------------------------------------------------------
    def _best_in(self, i: int, own: np.ndarray, cell: Cell, t: float) -> tuple[int, int] | None:
        """Grid (row, col) of the best cell centre inside ``cell``, or None if none is."""
        minx, miny, maxx, maxy = cell.bounds
        c0, c1 = np.searchsorted(self.xs, minx), np.searchsorted(self.xs, maxx, side="right")
        r0, r1 = np.searchsorted(self.ys, miny), np.searchsorted(self.ys, maxy, side="right")
        if c0 >= c1 or r0 >= r1:
            return None
        X, Y = np.meshgrid(self.xs[c0:c1], self.ys[r0:r1])
        inside = shapely.intersects_xy(cell, X, Y)
        if not inside.any():
            return None
        if self._external is not None:
            value = self._external[i, r0:r1, c0:c1]
        else:
            value = self._age(self.last_visit[i, r0:r1, c0:c1], t)
        dist = np.hypot(X - own[0], Y - own[1])
        if self.distance_scale_m is not None:
            value = value / (1.0 + dist / self.distance_scale_m)
        value = np.where(inside, value, -np.inf)
        best = value >= value.max() - _TIE
        flat = int(np.argmin(np.where(best, dist, np.inf)))  # nearest, then lowest index
        r, col = np.unravel_index(flat, value.shape)
        return int(r0 + r), int(c0 + col)

    def compute_targets(self, ctx: HelmContext, agents: np.ndarray) -> np.ndarray:
        """Compute and store the cells and targets of ``agents``; returns targets (k, 2) m."""
        self._require_reset(ctx)
        agents = np.asarray(agents, dtype=np.int64)
        cells = None
        if self.share_cells_with is not None and self.neighbor_filter is None:
            cells = self.share_cells_with.cells_for(ctx, agents, self.region,
                                                    self.allowed_options)
        if cells is None:
            keep = neighbor_rows(ctx.contacts, allowed_options=self.allowed_options,
                                 neighbor_filter=self.neighbor_filter)
            cells = agent_cells(ctx.position, ctx.contacts, agents, self.region, keep)
        out = np.zeros((len(agents), 2))
        for k, (i, cell) in enumerate(zip(agents, cells, strict=True)):
            own = ctx.position[i]
            self.cells[i] = cell
            rc = None if cell.is_empty else self._best_in(int(i), own, cell, float(ctx.t))
            if rc is None:
                out[k] = cell_target(own, cell, self.region)
                self.target_index[i] = -1
            else:
                out[k] = (self.xs[rc[1]], self.ys[rc[0]])
                self.target_index[i] = rc
        self.targets[agents] = out
        return out

    def objective(self, ctx: HelmContext, agents: np.ndarray) -> Objective:
        """Course and speed peaks toward each agent's best grid cell."""
        self._require_reset(ctx)
        if self._updated_at != float(ctx.t):
            self.update(ctx)
        targets = self.compute_targets(ctx, agents)
        speed = np.full(len(agents), self.speed)
        return steer_objective(ctx, agents, targets, speed, capture_radius=self.capture_radius)
