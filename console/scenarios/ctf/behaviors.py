"""Helm behaviours the CBPA team uses in capture the flag.

Small CTF-specific behaviours on the IvP helm of :mod:`console.agents.ivp`:

* :class:`GoTo` — head for a per-agent point at a per-agent speed (the attack
  waypoint, the defenders' lead points, the guard station, the tagged boat's run home),
  with the MOOS waypoint's objective (:func:`~console.agents.behaviors.
  steer_toward`): a course peak at the bearing falling linearly to 0 at the
  reciprocal, plus a speed peak, each worth up to 50.
* :class:`Steer` — hold a per-agent course and speed (the same objective peaking at a
  commanded course, :func:`~console.agents.behaviors.steer_course`): how a
  team policy that answers in courses and speeds drives the runtime's boats.
* :class:`EnemyAvoid` — :class:`~console.agents.behaviors.AvoidCollision` (CPA) against
  the enemy boats that could tag us; the enemy are not comm neighbours, so their
  reports are handed over as a contact list of their own each decision.
* :class:`KeepIn` — a course-only penalty on headings out of the rectangular field near
  its edge (leaving the field is a tag).

Every one but :class:`KeepIn` has a per-agent on/off mask set by the team logic, so that
for instance a tagged boat runs nothing but its way home.
"""

from __future__ import annotations

import numba
import numpy as np

from console.agents.behaviors import AvoidCollision, steer_course, steer_toward
from console.agents.contacts import Contacts
from console.agents.ivp import Behavior, HelmContext, IvPDomain, Objective


class _Masked(Behavior):
    """A behaviour with a per-agent on/off switch set by the team logic each decision."""

    enabled: np.ndarray

    def reset(self, n_agents: int) -> None:
        """Every agent off."""
        super().reset(n_agents)
        self.enabled = np.zeros(n_agents, dtype=bool)

    def set_enabled(self, enabled: np.ndarray) -> None:
        """Which agents may run this behaviour, (N,) bool."""
        e = np.array(enabled, dtype=bool)
        if e.shape != (self.n_agents,):
            self.reset(e.shape[0])
        self.enabled = e

    def active(self, ctx: HelmContext, agents: np.ndarray) -> np.ndarray:
        """Runs where enabled."""
        self._require_reset(ctx)
        return self.enabled[agents]


@numba.njit(cache=True)
def _finite(a: np.ndarray, lowest: float) -> bool:
    """Every value of ``a`` (any shape) finite and ≥ ``lowest`` (−inf: finite only)."""
    flat = a.ravel()
    k = 0
    while k < flat.shape[0] and np.isfinite(flat[k]) and flat[k] >= lowest:
        k += 1
    return k == flat.shape[0]


def _speeds(speed: np.ndarray | float, n: int) -> np.ndarray:
    """``speed`` as finite, ≥ 0 (n,) m/s, else ValueError."""
    s = np.array(speed, dtype=float)
    s = np.full(n, s) if s.ndim == 0 else s
    if s.shape != (n,) or not _finite(s, 0.0):
        raise ValueError(f"speed must be finite, ≥ 0 m/s and ({n},), got shape {s.shape}")
    return s


class GoTo(_Masked):
    """Head for each agent's own point at its own speed (no arrival state).

    Args:
        name: behaviour name.
        priority: weight w_q.
    """

    def __init__(self, name: str, priority: float = 100.0) -> None:
        super().__init__(name, priority)
        self.reset(0)

    def reset(self, n_agents: int) -> None:
        """No targets; every agent off."""
        super().reset(n_agents)
        self.targets = np.zeros((n_agents, 2))
        self.speed = np.zeros(n_agents)

    def set_targets(self, targets: np.ndarray, speed: np.ndarray | float) -> None:
        """Each agent's point (m), (N, 2), and speed (m/s), (N,) or scalar."""
        t = np.array(targets, dtype=float)
        if t.ndim != 2 or t.shape[1] != 2 or not _finite(t, -np.inf):
            raise ValueError(f"targets must be finite (N, 2) m, got shape {t.shape}")
        s = _speeds(speed, t.shape[0])
        if t.shape[0] != self.n_agents:
            self.reset(t.shape[0])
        self.targets, self.speed = t, s

    def objective(self, ctx: HelmContext, agents: np.ndarray) -> Objective:
        """Steer for the point at the speed."""
        return steer_toward(ctx, agents, self.targets[agents], self.speed[agents])


class Steer(_Masked):
    """Hold each agent's commanded course and speed.

    Args:
        name: behaviour name.
        priority: weight w_q.
    """

    def __init__(self, name: str = "steer", priority: float = 100.0) -> None:
        super().__init__(name, priority)
        self.reset(0)

    def reset(self, n_agents: int) -> None:
        """Course 0, speed 0; every agent off."""
        super().reset(n_agents)
        self.course = np.zeros(n_agents)
        self.speed = np.zeros(n_agents)

    def set_command(self, course: np.ndarray, speed: np.ndarray) -> None:
        """Each agent's course (nautical deg) and speed (m/s), each (N,)."""
        c = np.array(course, dtype=float)
        if c.ndim != 1 or not _finite(c, -np.inf):
            raise ValueError(f"course must be finite (N,) deg, got shape {c.shape}")
        s = _speeds(speed, c.shape[0])
        if c.shape[0] != self.n_agents:
            self.reset(c.shape[0])
        self.course, self.speed = np.mod(c, 360.0), s

    def objective(self, ctx: HelmContext, agents: np.ndarray) -> Objective:
        """Course peak at the command's course, speed peak at its speed."""
        return steer_course(ctx, agents, self.course[agents], self.speed[agents])


class KeepIn(Behavior):
    """Stay inside the rectangle [0, length] × [0, width] (m).

    Within ``margin_m`` of an edge, courses with a component out of the field lose
    utility in proportion to that component and to how close the edge is; inside the
    margin band nothing else changes. Course-only, so it costs the solver nothing.

    Args:
        length: field extent along x (m).
        width: field extent along y (m).
        name: behaviour name.
        priority: weight w_q.
        margin_m: depth of the band along the edges where it acts (m), > 0.
    """

    def __init__(self, length: float, width: float, name: str = "keep_in",
                 priority: float = 100.0, *, margin_m: float = 8.0) -> None:
        super().__init__(name, priority)
        if not (np.isfinite(margin_m) and margin_m > 0):
            raise ValueError(f"margin_m must be > 0 m, got {margin_m}")
        if not (np.isfinite(length) and length > 0 and np.isfinite(width) and width > 0):
            raise ValueError(f"length and width must be > 0 m, got {length}, {width}")
        self.length, self.width, self.margin = float(length), float(width), float(margin_m)

    def _urgency(self, pos: np.ndarray) -> np.ndarray:
        """(k, 4) closeness to the west, east, south, north edges, 0 (far) … 1 (on/out)."""
        x, y = pos[:, 0], pos[:, 1]
        gaps = np.column_stack([x, self.length - x, y, self.width - y])
        return np.clip(1.0 - gaps / self.margin, 0.0, 1.0)

    def active(self, ctx: HelmContext, agents: np.ndarray) -> np.ndarray:
        """Runs for agents inside the margin band (or outside the field)."""
        return _in_band(ctx.position, np.asarray(agents, dtype=np.int64), self.length,
                        self.width, self.margin)

    def objective(self, ctx: HelmContext, agents: np.ndarray) -> Objective:
        """100 less, per near edge, urgency × 100 × the course's outward component."""
        urg = self._urgency(ctx.position[agents])  # (k, 4)
        penalty = np.minimum(1.0, urg @ _outward(ctx.domain))  # (k, C)
        return Objective.of_course(100.0 * (1.0 - penalty))


@numba.njit(cache=True)
def _in_band(position: np.ndarray, agents: np.ndarray, length: float, width: float,
             margin: float) -> np.ndarray:
    """Which of ``agents`` are within ``margin`` (m) of an edge of [0, length] × [0, width]
    (m) or outside it: an urgency of :meth:`KeepIn._urgency` above 0, (k,) bool."""
    out = np.empty(agents.shape[0], dtype=np.bool_)
    for k in range(agents.shape[0]):
        x, y = position[agents[k], 0], position[agents[k], 1]
        out[k] = False
        for gap in (x, length - x, y, width - y):
            if 1.0 - gap / margin > 0.0:
                out[k] = True
    return out


_OUTWARD: dict[IvPDomain, np.ndarray] = {}


def _outward(domain: IvPDomain) -> np.ndarray:
    """Outward components of each course toward W, E, S, N: (4, C), made once per domain."""
    out = _OUTWARD.get(domain)
    if out is None:
        c = np.radians(domain.courses)
        out = np.maximum(0.0, np.stack([-np.sin(c), np.sin(c), -np.cos(c), np.cos(c)]))
        out.flags.writeable = False
        _OUTWARD[domain] = out
    return out


class EnemyAvoid(AvoidCollision, _Masked):
    """Collision avoidance (CPA) against the enemy boats each agent should stay clear of.

    The team logic hands over, each decision, one report per (own boat, threatening
    enemy) pair with :meth:`set_threats`; the helm context's own comm contacts are not
    used: this is :class:`AvoidCollision` on a context whose contacts are the threats.
    Extra keyword arguments are :class:`AvoidCollision`'s.
    """

    def __init__(self, name: str = "evade", priority: float = 100.0, **kwargs: float) -> None:
        super().__init__(name, priority, **kwargs)
        self.reset(0)

    def reset(self, n_agents: int) -> None:
        """No threats; every agent off."""
        super().reset(n_agents)
        self.threats = Contacts.empty(n_agents, 2)
        self._threat_ctx: tuple[HelmContext, Contacts, HelmContext] | None = None

    def set_threats(self, owner: np.ndarray, position: np.ndarray, heading: np.ndarray,
                    speed: np.ndarray) -> None:
        """The enemies to avoid: rows (owner boat, enemy position m, heading deg, speed m/s).

        ``owner`` must be sorted ascending (one run of rows per own boat). Enemy reports
        are numbered past the team so that none looks like its owner.
        """
        owner = np.asarray(owner, dtype=np.int64)
        e, n = owner.shape[0], self.n_agents
        self.threats = Contacts(
            n, owner, n + np.arange(e, dtype=np.int64),
            np.asarray(position, dtype=float).reshape(e, 2),
            np.asarray(heading, dtype=float).reshape(e),
            np.asarray(speed, dtype=float).reshape(e),
            np.zeros(e, dtype=np.int64), np.zeros((e, 2)), np.zeros(e))

    def _with_threats(self, ctx: HelmContext) -> HelmContext:
        """``ctx`` with the threats as its contacts: one context per (helm context,
        threats), so that :meth:`active` and :meth:`objective` of one decision share
        avoidance's once-per-context report selection."""
        if self.threats.n_agents != ctx.n_agents:
            self.reset(ctx.n_agents)
        memo = self._threat_ctx
        if memo is not None and memo[0] is ctx and memo[1] is self.threats:
            return memo[2]
        threat_ctx = ctx.with_contacts(self.threats)
        self._threat_ctx = (ctx, self.threats, threat_ctx)
        return threat_ctx

    def active(self, ctx: HelmContext, agents: np.ndarray) -> np.ndarray:
        """Runs for enabled agents with a threat inside ``completed_dist``."""
        on = _Masked.active(self, ctx, agents)
        if not on.any():
            return on
        return on & super().active(self._with_threats(ctx), agents)

    def objective(self, ctx: HelmContext, agents: np.ndarray) -> Objective:
        """Min over the agent's threats of the range-folded CPA utility."""
        return super().objective(self._with_threats(ctx), agents)
