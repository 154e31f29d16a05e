"""Stay inside an operating region (MOOS BHV_OpRegion, as a utility rather than a veto).

Well inside the region (more than ``buffer_m`` from its boundary) the behaviour does
not run; if asked, its utility is flat (100 everywhere) so it biases nothing. Within
the buffer, courses that point out of the region lose utility — the closer to the
boundary, the more — while every course within 90° of the inward normal keeps 100.
Outside, the preference narrows smoothly to a peak at the course straight back in.
"""

from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry import Polygon

from console.agents.behaviors._common import check_positive
from console.agents.behaviors._geometry import bearing_deg
from console.agents.behaviors.move_to_region import aim_point, as_polygon
from console.agents.ivp import Behavior, HelmContext, Objective, course_peak

_ON_BOUNDARY_M = 1e-6
"""Closer than this (m) to the boundary the normal is undefined; aim at the centre."""


class OpRegion(Behavior):
    """Keep agents inside a polygon.

    Args:
        polygon: the region, shapely Polygon or (K, 2) vertices (m).
        name: behaviour name.
        priority: weight w_q.
        buffer_m: depth (m) inside the boundary where the behaviour starts to act, > 0.

    Attributes:
        inside: per agent, inside the region when last checked, (N,) bool.
        depth: per agent, signed distance to the boundary (m, > 0 inside), (N,).
    """

    def __init__(
        self,
        polygon: Polygon | np.ndarray,
        name: str = "op_region",
        priority: float = 100.0,
        *,
        buffer_m: float,
    ) -> None:
        super().__init__(name, priority)
        self.buffer_m = check_positive("buffer_m", buffer_m)
        self.set_polygon(polygon)
        self.reset(0)

    def reset(self, n_agents: int) -> None:
        """Clear the per-agent flags."""
        super().reset(n_agents)
        self.inside = np.zeros(n_agents, dtype=bool)
        self.depth = np.zeros(n_agents)

    def set_polygon(self, polygon: Polygon | np.ndarray) -> None:
        """Change the region."""
        self.polygon = as_polygon(polygon)
        self._boundary = self.polygon.boundary
        self._centre = aim_point(self.polygon)

    def _measure(self, ctx: HelmContext, agents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed depth (k,) and the nearest boundary point (k, 2) of each agent."""
        self._require_reset(ctx)
        pos = ctx.position[agents]
        inside = shapely.contains_xy(self.polygon, pos[:, 0], pos[:, 1])
        pts = shapely.points(pos)
        lines = shapely.shortest_line(pts, self._boundary)
        nearest = shapely.get_coordinates(lines).reshape(-1, 2, 2)[:, 1, :]
        dist = np.hypot(*(nearest - pos).T)
        depth = np.where(inside, dist, -dist)
        self.inside[agents] = inside
        self.depth[agents] = depth
        return depth, nearest

    def active(self, ctx: HelmContext, agents: np.ndarray) -> np.ndarray:
        """Runs for agents outside or within ``buffer_m`` of the boundary."""
        depth, _ = self._measure(ctx, np.asarray(agents, dtype=np.int64))
        return depth < self.buffer_m

    def objective(self, ctx: HelmContext, agents: np.ndarray) -> Objective:
        """Course utility: 100 for inward courses, less for outward ones near the edge."""
        agents = np.asarray(agents, dtype=np.int64)
        depth, nearest = self._measure(ctx, agents)
        pos = ctx.position[agents]
        inward = np.where((depth > 0)[:, None], pos - nearest, nearest - pos)
        degenerate = np.abs(depth) < _ON_BOUNDARY_M
        inward[degenerate] = self._centre - pos[degenerate]
        normal = bearing_deg(np.zeros_like(inward), inward)
        b = self.buffer_m
        urgency = np.clip(1.0 - depth / b, 0.0, 1.0)  # 0 well inside, 1 at and beyond the edge
        # Inside: keep ±90° of the normal at 100, outward courses down to 100·(1 − urgency).
        # Outside: the ±90° plateau shrinks to a single peak one buffer width out.
        plateau = 90.0 * np.clip(1.0 + np.minimum(depth, 0.0) / b, 0.0, 1.0)
        course = course_peak(
            ctx.domain, normal, peakwidth=plateau, basewidth=180.0 - plateau,
            minutil=np.where(depth > 0, 100.0 * (1.0 - urgency), 0.0),
        )
        return Objective.of_course(course)
