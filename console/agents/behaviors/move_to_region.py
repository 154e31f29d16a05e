"""Go to a region (the migrate behaviour of the seek-and-sample mission, paper §IX).

Heads for the region's centroid until the agent is inside, then stops running, so
whatever the new option's other behaviours want takes over. ``inside`` is kept per
agent for the console and for scenario logic.
"""

from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry import Polygon

from console.agents.behaviors._common import SteeringBehavior, check_points, check_positive
from console.agents.ivp import HelmContext
from console.agents.ivp.steer import Aim


def as_polygon(polygon: Polygon | np.ndarray, name: str = "polygon") -> Polygon:
    """A valid shapely polygon with area from a Polygon or (K ≥ 3, 2) vertices (m)."""
    if isinstance(polygon, Polygon):
        poly = polygon
    else:
        v = check_points(polygon, name)
        if len(v) < 3:
            raise ValueError(f"{name} needs at least 3 vertices, got {len(v)}")
        poly = Polygon(v)
    if poly.is_empty or not poly.is_valid or poly.area <= 0:
        raise ValueError(f"{name} must be a valid, simple polygon with positive area")
    return poly


def aim_point(poly: Polygon) -> np.ndarray:
    """The centroid, or a point on the surface when the centroid falls outside (m), (2,)."""
    c = poly.centroid
    if not poly.contains(c):
        c = poly.representative_point()
    return np.array([c.x, c.y])


class MoveToRegion(SteeringBehavior):
    """Head for a polygon's centroid until inside it.

    Args:
        polygon: the destination, shapely Polygon or (K, 2) vertices (m).
        name: behaviour name.
        priority: weight w_q.
        speed: transit speed (m/s), or None for each agent's maximum.

    Attributes:
        inside: per agent, it was inside the region when last checked, (N,) bool.
    """

    def __init__(
        self,
        polygon: Polygon | np.ndarray,
        name: str = "move_to_region",
        priority: float = 100.0,
        *,
        speed: float | None = None,
    ) -> None:
        super().__init__(name, priority)
        self.speed = None if speed is None else check_positive("speed", speed)
        self.set_polygon(polygon)
        self.reset(0)

    def reset(self, n_agents: int) -> None:
        """Nobody is known to be inside yet."""
        super().reset(n_agents)
        self.inside = np.zeros(n_agents, dtype=bool)

    def set_polygon(self, polygon: Polygon | np.ndarray) -> None:
        """Change the destination region."""
        self.polygon = as_polygon(polygon)
        self.goal = aim_point(self.polygon)

    def active(self, ctx: HelmContext, agents: np.ndarray) -> np.ndarray:
        """Runs for the agents outside the region (and records ``inside``)."""
        self._require_reset(ctx)
        pos = ctx.position[agents]
        inside = shapely.contains_xy(self.polygon, pos[:, 0], pos[:, 1])
        self.inside[agents] = inside
        return ~inside

    def aim(self, ctx: HelmContext, agents: np.ndarray) -> Aim:
        """Course to the centroid at the transit speed."""
        agents = np.asarray(agents, dtype=np.int64)
        speed = ctx.speed_max[agents] if self.speed is None else self.speed
        targets = np.broadcast_to(self.goal, (len(agents), 2))
        return Aim(targets, speed)
