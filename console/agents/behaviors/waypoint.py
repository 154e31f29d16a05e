"""Waypoint following (MOOS BHV_Waypoint).

Each agent has its own list of points. It heads for the current one — or, with
``lead``, for a point that far ahead on the trackline from the previous point, which
pulls the vehicle back onto the line instead of letting it crab toward the point —
and moves on when it comes within ``capture_radius``, or within ``slip_radius`` and
the range starts to open (it is passing the point and will not get closer).
"""

from __future__ import annotations

import numpy as np

from console.agents.behaviors._common import SteeringBehavior, check_points, check_positive
from console.agents.ivp import HelmContext
from console.agents.ivp.steer import Aim

_OPENING_M = 0.05
"""Range growth (m) beyond the closest approach that counts as passing a point."""


class Waypoint(SteeringBehavior):
    """Visit each agent's list of points in order.

    Args:
        name: behaviour name.
        priority: weight w_q.
        speed: transit speed (m/s), clipped to each agent's maximum.
        capture_radius: a point is reached within this range (m).
        slip_radius: within this range (m) a point also counts as reached once the range
            starts to grow again; ≥ capture_radius.
        lead: steer for a point this far (m) ahead on the trackline (MOOS ``lead``),
            or None to steer straight at the point.
        repeat: start the list again after the last point instead of finishing.

    Attributes:
        done: per agent, the last point was reached (never with repeat), (N,) bool.
        index: per agent, index of the current point in its list, (N,) int.
    """

    def __init__(self, name: str = "waypoint", priority: float = 100.0, *, speed: float,
                 capture_radius: float = 3.0, slip_radius: float = 15.0,
                 lead: float | None = None, repeat: bool = False) -> None:
        super().__init__(name, priority)
        self.speed = check_positive("speed", speed, allow_zero=True)
        self.capture_radius = check_positive("capture_radius", capture_radius)
        self.slip_radius = check_positive("slip_radius", slip_radius)
        if self.slip_radius < self.capture_radius:
            raise ValueError("slip_radius must be ≥ capture_radius")
        self.lead = None if lead is None else check_positive("lead", lead)
        self.repeat = bool(repeat)
        self.reset(0)

    def reset(self, n_agents: int) -> None:
        """Forget all points: every agent has none and is not done."""
        super().reset(n_agents)
        self._points: list[np.ndarray] = [np.zeros((0, 2)) for _ in range(n_agents)]
        self._count = np.zeros(n_agents, dtype=np.int64)
        self.index = np.zeros(n_agents, dtype=np.int64)
        self.done = np.zeros(n_agents, dtype=bool)
        self._target = np.zeros((n_agents, 2))
        self._start = np.zeros((n_agents, 2))
        self._has_start = np.zeros(n_agents, dtype=bool)
        self._closest = np.full(n_agents, np.inf)

    def _ensure(self, n_agents: int) -> None:
        if self.n_agents != n_agents:
            self.reset(n_agents)

    # -- parameters set by the scenario ---------------------------------------------
    def set_points(self, agent: int, points: np.ndarray) -> None:
        """Give agent ``agent`` a new list of points (m), (K, 2); starts from the first."""
        if not 0 <= agent < self.n_agents:
            raise ValueError(f"agent must be in [0, {self.n_agents}), call reset(n) first")
        p = check_points(points, "points")
        self._points[agent] = p
        self._count[agent] = len(p)
        self.index[agent] = 0
        self.done[agent] = False
        self._has_start[agent] = False
        self._closest[agent] = np.inf
        if len(p):
            self._target[agent] = p[0]

    def set_targets(self, points: np.ndarray) -> None:
        """One target per agent (m), (N, 2); an agent whose target moves starts afresh."""
        p = check_points(points, "points")
        self._ensure(p.shape[0])
        # A standing target keeps its progress (done stays done); a moved one starts over.
        same = (self._count == 1) & np.all(self._target == p, axis=1)
        changed = np.flatnonzero(~same)
        for i in changed:
            self._points[i] = p[i : i + 1]
        self._count[changed] = 1
        self.index[changed] = 0
        self.done[changed] = False
        self._has_start[changed] = False
        self._closest[changed] = np.inf
        self._target[changed] = p[changed]

    # -- what the console shows -------------------------------------------------------
    @property
    def has_target(self) -> np.ndarray:
        """Per agent: it has a point to go to, (N,) bool."""
        return (self._count > 0) & ~self.done

    @property
    def target(self) -> np.ndarray:
        """Each agent's current point (m), (N, 2); meaningful where ``has_target``."""
        return self._target.copy()

    # -- behaviour ----------------------------------------------------------------------
    def active(self, ctx: HelmContext, agents: np.ndarray) -> np.ndarray:
        """Runs while an agent has a point it has not finished."""
        self._ensure(ctx.n_agents)
        return self.has_target[agents]

    def _advance(self, ctx: HelmContext, agents: np.ndarray) -> None:
        """Move on past reached points (several in one tick if they are bunched)."""
        for _ in range(int(self._count[agents].max(initial=0)) + 1):
            pos = ctx.position[agents]
            start_missing = ~self._has_start[agents]
            self._start[agents[start_missing]] = pos[start_missing]
            self._has_start[agents] = True
            dist = np.hypot(*(self._target[agents] - pos).T)
            passing = (dist <= self.slip_radius) & (dist > self._closest[agents] + _OPENING_M)
            reached = ((dist <= self.capture_radius) | passing) & ~self.done[agents]
            self._closest[agents] = np.minimum(self._closest[agents], dist)
            if not reached.any():
                return
            for i in agents[reached]:
                self._start[i] = self._target[i]
                self._closest[i] = np.inf
                nxt = self.index[i] + 1
                if nxt >= len(self._points[i]):
                    if not self.repeat:
                        self.done[i] = True
                        continue
                    nxt = 0
                self.index[i] = nxt
                self._target[i] = self._points[i][nxt]
            agents = agents[~self.done[agents]]

    def aim(self, ctx: HelmContext, agents: np.ndarray) -> Aim:
        """Head for the current (or lead) point at the transit speed."""
        self._ensure(ctx.n_agents)
        agents = np.asarray(agents, dtype=np.int64)
        self._advance(ctx, agents[self.has_target[agents]])
        aim = self._target[agents].copy()
        if self.lead is not None:
            aim = _lead_point(self._start[agents], aim, ctx.position[agents], self.lead)
        # An agent that finished this very tick has nowhere to go: hold position.
        speed = np.where(self.done[agents], 0.0, self.speed)
        return Aim(aim, speed)


def _lead_point(start: np.ndarray, end: np.ndarray, pos: np.ndarray, lead: float) -> np.ndarray:
    """The point ``lead`` m ahead of pos's projection on segment start→end (not past end)."""
    seg = end - start
    length = np.hypot(seg[:, 0], seg[:, 1])
    ok = length > 1e-9
    unit = np.where(ok[:, None], seg / np.where(ok, length, 1.0)[:, None], 0.0)
    along = np.einsum("ij,ij->i", pos - start, unit)
    s = np.clip(along + lead, 0.0, length)
    return np.where(ok[:, None], start + unit * s[:, None], end)
