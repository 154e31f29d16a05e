"""Trail a contact (MOOS BHV_Trail): hold station at a range and bearing from it.

The trail point is ``range_m`` from the contact at ``relative_angle_deg`` off its
heading (180 = dead astern). Away from the point the agent heads for it at a catch-up
speed; within ``nm_radius`` ("in position") it aims a little ahead of the point along
the contact's heading, matching the contact's speed, a little faster when it lags
behind the point and slower when it is ahead. Used by the HVU protectors to intercept
and escort an intruder (paper §VII).
"""

from __future__ import annotations

import numpy as np

from console.agents.behaviors._common import SteeringBehavior, check_points, check_positive
from console.agents.behaviors._geometry import heading_unit
from console.agents.ivp import HelmContext
from console.agents.ivp.steer import Aim


class TargetTrack:
    """Per-agent contact to act on (position, heading, speed, valid), set by the scenario.

    Mixed into the behaviours that chase a moving target; they run for the agents that
    have a valid contact.
    """

    n_agents: int
    target_valid: np.ndarray

    def active(self, ctx: HelmContext, agents: np.ndarray) -> np.ndarray:
        """Runs for agents that have a valid contact."""
        self._require_reset(ctx)  # type: ignore[attr-defined]
        return self.target_valid[agents]

    def _reset_target(self, n_agents: int) -> None:
        self.target_position = np.zeros((n_agents, 2))
        self.target_heading = np.zeros(n_agents)
        self.target_speed = np.zeros(n_agents)
        self.target_valid = np.zeros(n_agents, dtype=bool)

    def clear_target(self, n_agents: int) -> None:
        """No agent of a fleet of ``n_agents`` has a contact (zero targets, none valid):
        :meth:`set_target` with zeros and no valid row, without building and checking them."""
        if n_agents != self.n_agents:
            self.reset(n_agents)  # type: ignore[attr-defined]
        else:
            self._reset_target(n_agents)

    def _store_target(
        self, position: np.ndarray, heading: np.ndarray, speed: np.ndarray, valid: np.ndarray
    ) -> None:
        pos = check_points(position, "position")
        n = pos.shape[0]
        if n != self.n_agents:
            self.reset(n)  # type: ignore[attr-defined]
        arrays = {}
        for name, a in (("heading", heading), ("speed", speed)):
            arr = np.asarray(a, dtype=float)
            if arr.shape != (n,) or not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} must be finite ({n},), got shape {arr.shape}")
            arrays[name] = arr
        ok = np.asarray(valid, dtype=bool)
        if ok.shape != (n,):
            raise ValueError(f"valid must be ({n},), got shape {ok.shape}")
        if np.any(arrays["speed"] < 0):
            raise ValueError("speed must be ≥ 0 m/s")
        self.target_position = pos.copy()
        self.target_heading = np.mod(arrays["heading"], 360.0)
        self.target_speed = arrays["speed"].copy()
        self.target_valid = ok.copy()


class Trail(TargetTrack, SteeringBehavior):
    """Hold a point at a range and relative bearing from each agent's contact.

    Args:
        name: behaviour name.
        priority: weight w_q.
        range_m: distance of the trail point from the contact (m), ≥ 0.
        relative_angle_deg: bearing of the trail point off the contact's heading
            (deg, 180 = astern).
        speed_max_factor: catch-up speed as a fraction of the agent's maximum, (0, 1];
            never slower than the contact.
        nm_radius: within this range (m) of the trail point the agent is in position.
        speed: catch-up speed (m/s), or None for ``speed_max_factor`` × each agent's
            maximum; never above the agent's maximum nor below the contact's speed.
    """

    def __init__(self, name: str = "trail", priority: float = 100.0, *, range_m: float,
                 relative_angle_deg: float = 180.0, speed_max_factor: float = 1.0,
                 nm_radius: float = 10.0, speed: float | None = None) -> None:
        super().__init__(name, priority)
        self.range_m = check_positive("range_m", range_m, allow_zero=True)
        if not np.isfinite(relative_angle_deg):
            raise ValueError(f"relative_angle_deg must be finite, got {relative_angle_deg}")
        self.relative_angle_deg = float(relative_angle_deg)
        f = check_positive("speed_max_factor", speed_max_factor)
        if f > 1:
            raise ValueError(f"speed_max_factor must be in (0, 1], got {speed_max_factor}")
        self.speed_max_factor = f
        self.nm_radius = check_positive("nm_radius", nm_radius)
        self.speed = None if speed is None else check_positive("speed", speed)
        self.reset(0)

    def reset(self, n_agents: int) -> None:
        """No agent has a contact."""
        super().reset(n_agents)
        self._reset_target(n_agents)

    def set_target(
        self, pos: np.ndarray, heading: np.ndarray, speed: np.ndarray, valid: np.ndarray
    ) -> None:
        """Each agent's contact: position (m) (N, 2), heading (deg) (N,), speed (m/s) (N,),
        and whether it has one, (N,) bool."""
        self._store_target(pos, heading, speed, valid)

    def trail_point(self, agents: np.ndarray) -> np.ndarray:
        """Trail point of each listed agent (m), (k, 2)."""
        ang = self.target_heading[agents] + self.relative_angle_deg
        return self.target_position[agents] + self.range_m * heading_unit(ang)

    def aim(self, ctx: HelmContext, agents: np.ndarray) -> Aim:
        """Chase the trail point, or keep station on it when in position."""
        self._require_reset(ctx)
        agents = np.asarray(agents, dtype=np.int64)
        point = self.trail_point(agents)
        own = ctx.position[agents]
        vmax = ctx.speed_max[agents]
        tspeed = self.target_speed[agents]
        along_t = heading_unit(self.target_heading[agents])
        gap = point - own
        dist = np.hypot(gap[:, 0], gap[:, 1])
        in_position = dist <= self.nm_radius
        wanted = self.speed_max_factor * vmax if self.speed is None else self.speed
        chase = np.minimum(vmax, np.maximum(wanted, tspeed))
        # Along-track lag behind the point (m): > 0 behind it, < 0 ahead of it.
        lag = np.einsum("ij,ij->i", gap, along_t)
        frac = np.clip(lag / self.nm_radius, -1.0, 1.0)
        station = np.where(frac > 0, tspeed + frac * (chase - tspeed), tspeed * (1.0 + frac))
        speed = np.where(in_position, station, chase)
        # In position, aim one radius ahead of the point: the course converges on the
        # contact's heading as the agent settles onto the point.
        aim = np.where(in_position[:, None], point + self.nm_radius * along_t, point)
        return Aim(aim, speed)
