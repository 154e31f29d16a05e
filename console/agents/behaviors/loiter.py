"""Loiter (MOOS BHV_Loiter): circulate a polygon's vertices in a fixed direction.

On (re)activation the agent enters at the nearest vertex, then steps to the next
vertex clockwise or counter-clockwise (as seen from above, x east / y north) each
time it comes within ``capture_radius``. The polygon may be shared or one per agent
(a loiter region that moves with the HVU is re-set every tick; the vertex being
steered for is kept as long as the vertex count does not change).
"""

from __future__ import annotations

import numpy as np

from console.agents.behaviors._common import SteeringBehavior, check_positive
from console.agents.ivp import HelmContext
from console.agents.ivp.steer import Aim


def _signed_area(v: np.ndarray) -> np.ndarray:
    """Shoelace signed area of (..., K, 2) polygons (m²): > 0 counter-clockwise."""
    x, y = v[..., 0], v[..., 1]
    return 0.5 * np.sum(x * np.roll(y, -1, axis=-1) - np.roll(x, -1, axis=-1) * y, axis=-1)


class Loiter(SteeringBehavior):
    """Circulate the vertices of a polygon.

    Args:
        polygon_vertices: (K, 2) shared by every agent, or (N, K, 2) one per agent (m),
            K ≥ 3, in either winding order.
        name: behaviour name.
        priority: weight w_q.
        speed: loiter speed (m/s), clipped to each agent's maximum.
        clockwise: circulate clockwise seen from above (else counter-clockwise).
        capture_radius: a vertex is reached within this range (m).
        reacquire_after_s: an agent not steered for this long (s) re-enters at its
            nearest vertex, as MOOS does when a loiter becomes active again.

    Attributes:
        index: per agent, the vertex being steered for, (N,) int.
    """

    def __init__(
        self,
        polygon_vertices: np.ndarray,
        name: str = "loiter",
        priority: float = 100.0,
        *,
        speed: float,
        clockwise: bool = True,
        capture_radius: float = 5.0,
        reacquire_after_s: float = 1.0,
    ) -> None:
        super().__init__(name, priority)
        self.speed = check_positive("speed", speed, allow_zero=True)
        self.clockwise = bool(clockwise)
        self.capture_radius = check_positive("capture_radius", capture_radius)
        self.reacquire_after_s = check_positive("reacquire_after_s", reacquire_after_s)
        self._vertices = self._check_vertices(polygon_vertices)
        self.reset(0)

    @staticmethod
    def _check_vertices(polygon_vertices: np.ndarray) -> np.ndarray:
        v = np.asarray(polygon_vertices, dtype=float)
        if v.ndim not in (2, 3) or v.shape[-1] != 2 or v.shape[-2] < 3:
            raise ValueError(
                f"polygon_vertices must be (K ≥ 3, 2) or (N, K, 2) in m, got shape {v.shape}"
            )
        if not np.all(np.isfinite(v)):
            raise ValueError("polygon_vertices must be finite")
        if np.any(np.abs(_signed_area(v)) <= 1e-9):
            raise ValueError("polygon_vertices must enclose a positive area")
        return v

    def reset(self, n_agents: int) -> None:
        """Every agent will enter at its nearest vertex."""
        super().reset(n_agents)
        self.index = np.zeros(n_agents, dtype=np.int64)
        self._last_t = np.full(n_agents, -np.inf)

    def set_polygon(self, polygon_vertices: np.ndarray) -> None:
        """New vertices, (K, 2) shared or (N, K, 2); progress is kept if K is unchanged."""
        v = self._check_vertices(polygon_vertices)
        if v.shape[-2] != self._vertices.shape[-2]:
            self._last_t[:] = -np.inf
        self._vertices = v

    def vertices(self, n_agents: int) -> np.ndarray:
        """Each agent's polygon (m), (N, K, 2)."""
        v = self._vertices
        if v.ndim == 2:
            return np.broadcast_to(v, (n_agents, *v.shape))
        if v.shape[0] != n_agents:
            raise ValueError(
                f"per-agent polygons are for {v.shape[0]} agents, fleet has {n_agents}"
            )
        return v

    def target(self, n_agents: int) -> np.ndarray:
        """Each agent's current vertex (m), (N, 2)."""
        v = self.vertices(n_agents)
        return v[np.arange(n_agents), self.index]

    def aim(self, ctx: HelmContext, agents: np.ndarray) -> Aim:
        """The current vertex, stepping around when it is reached."""
        self._require_reset(ctx)
        agents = np.asarray(agents, dtype=np.int64)
        verts = self.vertices(ctx.n_agents)[agents]  # (k, K, 2)
        K = verts.shape[1]
        pos = ctx.position[agents]
        dist_all = np.hypot(*(verts - pos[:, None, :]).transpose(2, 0, 1))  # (k, K)
        fresh = ctx.t - self._last_t[agents] > self.reacquire_after_s
        idx = np.where(fresh, dist_all.argmin(axis=1), self.index[agents])
        # Polygon winding decides which neighbour is "next" in the wanted direction.
        ccw = _signed_area(verts) > 0
        step = np.where(ccw == self.clockwise, -1, 1)
        rows = np.arange(len(agents))
        for _ in range(K):  # a small polygon may have several vertices inside the radius
            reached = dist_all[rows, idx] <= self.capture_radius
            if not reached.any():
                break
            idx = np.where(reached, (idx + step) % K, idx)
        self.index[agents] = idx
        self._last_t[agents] = ctx.t
        return Aim(verts[rows, idx], self.speed)
