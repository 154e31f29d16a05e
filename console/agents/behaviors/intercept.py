"""Intercept a moving contact by heading for a lead point ahead of it.

The lead point is the contact's position advanced along its heading, either by
``lead_time_s`` at its current speed or by a fixed ``lead_distance`` (m). The
capture-the-flag defence (paper §VIII) gives each defender assigned to an intruder
its own lead, increasing with its rank, through ``set_target(..., lead=...)``.
"""

from __future__ import annotations

import numpy as np

from console.agents.behaviors._common import SteeringBehavior, check_positive
from console.agents.behaviors._geometry import heading_unit
from console.agents.behaviors.trail import TargetTrack
from console.agents.ivp import HelmContext
from console.agents.ivp.steer import Aim


class Intercept(TargetTrack, SteeringBehavior):
    """Head for a lead point on each agent's contact.

    Exactly one of ``lead_time_s`` and ``lead_distance`` is given.

    Args:
        name: behaviour name.
        priority: weight w_q.
        lead_time_s: lead = contact speed × this (s).
        lead_distance: lead = this distance along the contact's heading (m).
        speed: intercept speed (m/s), or None for each agent's maximum.
    """

    def __init__(
        self,
        name: str = "intercept",
        priority: float = 100.0,
        *,
        lead_time_s: float | None = None,
        lead_distance: float | None = None,
        speed: float | None = None,
    ) -> None:
        super().__init__(name, priority)
        if (lead_time_s is None) == (lead_distance is None):
            raise ValueError("give exactly one of lead_time_s and lead_distance")
        self.by_time = lead_time_s is not None
        value = lead_time_s if self.by_time else lead_distance
        self.default_lead = check_positive(
            "lead_time_s" if self.by_time else "lead_distance", value, allow_zero=True
        )
        self.speed = None if speed is None else check_positive("speed", speed)
        self.reset(0)

    def reset(self, n_agents: int) -> None:
        """No agent has a contact."""
        super().reset(n_agents)
        self._reset_target(n_agents)
        self.lead = np.full(n_agents, self.default_lead)

    def clear_target(self, n_agents: int) -> None:
        """No agent has a contact; every lead back to the constructor's (as
        :meth:`set_target` with no valid row and no ``lead``)."""
        super().clear_target(n_agents)
        self.lead = np.full(self.n_agents, self.default_lead)

    def set_target(
        self,
        pos: np.ndarray,
        heading: np.ndarray,
        speed: np.ndarray,
        valid: np.ndarray,
        *,
        lead: np.ndarray | None = None,
    ) -> None:
        """Each agent's contact (as :meth:`Trail.set_target`) and optionally its own lead,
        (N,) in s or m as configured (default: the constructor's)."""
        self._store_target(pos, heading, speed, valid)
        if lead is None:
            self.lead = np.full(self.n_agents, self.default_lead)
            return
        lead_a = np.asarray(lead, dtype=float)
        if lead_a.shape != (self.n_agents,) or not np.all(np.isfinite(lead_a)) or np.any(
            lead_a < 0
        ):
            raise ValueError(f"lead must be finite, ≥ 0 and ({self.n_agents},)")
        self.lead = lead_a.copy()

    def lead_point(self, agents: np.ndarray) -> np.ndarray:
        """Lead point of each listed agent (m), (k, 2)."""
        ahead = self.lead[agents] * (self.target_speed[agents] if self.by_time else 1.0)
        return self.target_position[agents] + ahead[:, None] * heading_unit(
            self.target_heading[agents]
        )

    def aim(self, ctx: HelmContext, agents: np.ndarray) -> Aim:
        """The lead point at the intercept speed."""
        self._require_reset(ctx)
        agents = np.asarray(agents, dtype=np.int64)
        speed = ctx.speed_max[agents] if self.speed is None else self.speed
        return Aim(self.lead_point(agents), speed)
