"""Helm behaviours the CBPA team uses in capture the flag.

Small CTF-specific behaviours on the IvP helm of :mod:`console.agents.ivp`:

* :class:`GoTo` — head for a per-agent point at a per-agent speed (the attack
  waypoint, the defenders' lead points, the guard station, the tagged boat's run home).
  Its objective is the MOOS waypoint's: a course peak at the bearing falling linearly
  to 0 at the reciprocal, plus a speed peak, each worth up to 50.
* :class:`EnemyAvoid` — :class:`~console.agents.behaviors.AvoidCollision` (CPA) against
  the enemy boats that could tag us; the enemy are not comm neighbours, so their
  reports are handed over as a contact list of their own each decision.
* :class:`KeepIn` — a course-only penalty on headings out of the rectangular field near
  its edge (leaving the field is a tag).

Every one has a per-agent on/off mask set by the team logic, so that for instance a
tagged boat runs nothing but its way home. They are written for a fleet of a few boats
deciding at 4 Hz: few numpy calls per decision.
"""

from __future__ import annotations

import numpy as np

from console.agents.behaviors import AvoidCollision
from console.agents.contacts import Contacts
from console.agents.ivp import Behavior, HelmContext, IvPDomain, Objective
from console.agents.ivp.behavior import _finite

HALF = 50.0
"""Course and speed parts of a steering objective each peak at 50 (sum up to 100)."""


class _Masked:
    """A per-agent on/off switch set by the team logic each decision."""

    n_agents: int
    enabled: np.ndarray

    def set_enabled(self, enabled: np.ndarray) -> None:
        """Which agents may run this behaviour, (N,) bool."""
        e = np.array(enabled, dtype=bool)
        if e.shape != (self.n_agents,):
            self.reset(e.shape[0])  # type: ignore[attr-defined]
        self.enabled = e

    def _mask(self, agents: np.ndarray) -> np.ndarray:
        if self.enabled.shape[0] != self.n_agents:
            return np.zeros(len(agents), dtype=bool)
        return self.enabled[agents]


def steer_objective(domain: IvPDomain, own: np.ndarray, targets: np.ndarray,
                    speed: np.ndarray, speed_max: np.ndarray) -> Objective:
    """Course peak at the bearing to each target and speed peak at ``speed`` (sum-coupled).

    The same shape as MOOS's waypoint (and :func:`console.agents.behaviors.waypoint.
    steer_toward`): course utility 50 at the bearing, 0 at the reciprocal; speed
    utility 50 at the wanted speed, 0 a full ``speed_max`` away.

    Args:
        domain: the decision domain.
        own: own positions (m), (k, 2).
        targets: points to head for (m), (k, 2).
        speed: wanted speeds (m/s), (k,), clipped to [0, speed_max].
        speed_max: each agent's top speed (m/s), (k,).
    """
    d = targets - own
    bearing = np.degrees(np.arctan2(d[:, 0], d[:, 1]))
    k = bearing.shape[0]
    # off = |((course − bearing + 180) mod 360) − 180|, course = (50/180)·(180 − off),
    # in place in one (k, C) buffer; the last product is rounded straight to float32.
    off = np.subtract(domain.course_values, bearing[:, None])
    off += 180.0
    # The mod: courses lie in [0, 360) and bearings from arctan2 in [−180, 180], so
    # off lies in [0, 720), where x mod 360 is x − 360 from 360 up, exactly (Sterbenz).
    np.subtract(off, 360.0, out=off, where=off >= 360.0)
    off -= 180.0
    np.abs(off, out=off)
    np.subtract(180.0, off, out=off)
    course = np.multiply(HALF / 180.0, off, out=np.empty((k, domain.course_points),
                                                         dtype=np.float32))
    vmax = np.maximum(speed_max, 1e-6)
    want = np.minimum(np.maximum(speed, 0.0), speed_max) / vmax
    # Finite by construction: positions, targets and speeds are checked where set.
    return Objective.unchecked(course=course, speed=_speed_rows(domain, want))


_SPEED_ROWS: dict[tuple[IvPDomain, float], np.ndarray] = {}


def _speed_rows(domain: IvPDomain, want: np.ndarray) -> np.ndarray:
    """Speed utilities 50 · max(0, 1 − |fraction − want|), (k, S) float32.

    ``want`` is the wanted fraction of top speed, (k,). A team asks for a handful of
    distinct fractions (full speed, a loiter speed), so each row is made once.
    """
    rows = []
    for w in want.tolist():
        row = _SPEED_ROWS.get((domain, w))
        if row is None:
            gap = np.abs(domain.speed_fractions - w)
            row = (HALF * np.maximum(0.0, 1.0 - gap)).astype(np.float32)
            row.flags.writeable = False
            if len(_SPEED_ROWS) > 1024:
                _SPEED_ROWS.clear()
            _SPEED_ROWS[(domain, w)] = row
        rows.append(row)
    if not rows:
        return np.zeros((0, domain.speed_points), dtype=np.float32)
    return np.array(rows)  # a new (k, S) float32 array (np.stack costs 6× more)


class GoTo(Behavior, _Masked):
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
        self.enabled = np.zeros(n_agents, dtype=bool)

    def set_targets(self, targets: np.ndarray, speed: np.ndarray | float) -> None:
        """Each agent's point (m), (N, 2), and speed (m/s), (N,) or scalar."""
        t = np.array(targets, dtype=float)
        if t.ndim != 2 or t.shape[1] != 2 or not _finite(t):
            raise ValueError(f"targets must be finite (N, 2) m, got shape {t.shape}")
        s = np.array(speed, dtype=float)
        if s.ndim == 0:
            s = np.full(t.shape[0], s)
        if s.shape != (t.shape[0],) or not _finite(s) or (s.size and float(s.min()) < 0):
            raise ValueError(f"speed must be finite, ≥ 0 m/s and ({t.shape[0]},)")
        if t.shape[0] != self.n_agents:
            self.reset(t.shape[0])
        self.targets = t
        self.speed = s

    def active(self, ctx: HelmContext, agents: np.ndarray) -> np.ndarray:
        """Runs where enabled."""
        self._require_reset(ctx)
        return self._mask(agents)

    def objective(self, ctx: HelmContext, agents: np.ndarray) -> Objective:
        """Steer for the point at the speed."""
        return steer_objective(ctx.domain, ctx.position[agents], self.targets[agents],
                               self.speed[agents], ctx.speed_max[agents])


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
        m = self.margin
        gaps = np.empty((pos.shape[0], 4))
        gaps[:, 0] = pos[:, 0]
        np.subtract(self.length, pos[:, 0], out=gaps[:, 1])
        gaps[:, 2] = pos[:, 1]
        np.subtract(self.width, pos[:, 1], out=gaps[:, 3])
        return np.minimum(np.maximum(1.0 - gaps / m, 0.0), 1.0)

    def active(self, ctx: HelmContext, agents: np.ndarray) -> np.ndarray:
        """Runs for agents inside the margin band (or outside the field)."""
        # max over the edges of clip(1 − gap/m, 0, 1) > 0, i.e. some 1 − gap/m > 0;
        # a loop over the few agents is cheaper than the (k, 4) arrays.
        m, L, W = self.margin, self.length, self.width
        return np.array([1.0 - x / m > 0.0 or 1.0 - (L - x) / m > 0.0
                         or 1.0 - y / m > 0.0 or 1.0 - (W - y) / m > 0.0
                         for x, y in ctx.position[agents].tolist()], dtype=bool)

    def objective(self, ctx: HelmContext, agents: np.ndarray) -> Objective:
        """100 less, per near edge, urgency × 100 × the course's outward component."""
        urg = self._urgency(ctx.position[agents])  # (k, 4)
        penalty = np.minimum(1.0, urg @ _outward(ctx.domain))  # (k, C)
        return Objective.unchecked(course=(100.0 * (1.0 - penalty)).astype(np.float32))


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
    used. Extra keyword arguments are :class:`AvoidCollision`'s.
    """

    def __init__(self, name: str = "evade", priority: float = 100.0, **kwargs: float) -> None:
        super().__init__(name, priority, **kwargs)
        self.reset(0)

    def reset(self, n_agents: int) -> None:
        """No threats; every agent off."""
        super().reset(n_agents)
        self.enabled = np.zeros(n_agents, dtype=bool)
        self._threats = Contacts.empty(n_agents, 2)
        self._ctx: tuple[int, HelmContext] | None = None

    def set_threats(self, owner: np.ndarray, position: np.ndarray, heading: np.ndarray,
                    speed: np.ndarray) -> None:
        """The enemies to avoid: rows (owner boat, enemy position m, heading deg, speed m/s).

        ``owner`` must be sorted ascending (one run of rows per own boat).
        """
        owner = np.asarray(owner, dtype=np.int64)
        e = owner.shape[0]
        self._ctx = None
        if e == 0 and self._threats.n_agents == self.n_agents and len(self._threats) == 0:
            return  # no threats, as before: keep the empty list
        # Enemy reports are numbered past the team so that none looks like its owner.
        self._threats = Contacts(
            self.n_agents, owner, self.n_agents + np.arange(e, dtype=np.int64),
            np.asarray(position, dtype=float).reshape(e, 2),
            np.asarray(heading, dtype=float).reshape(e),
            np.asarray(speed, dtype=float).reshape(e), np.zeros(e, dtype=np.int64),
            np.zeros((e, 2)), np.zeros(e))

    def _with_threats(self, ctx: HelmContext) -> HelmContext:
        if self._threats.n_agents != ctx.n_agents:
            self.reset(ctx.n_agents)
        if self._ctx is None or self._ctx[0] != id(ctx):
            self._ctx = (id(ctx), ctx.with_contacts(self._threats))
        return self._ctx[1]

    def active(self, ctx: HelmContext, agents: np.ndarray) -> np.ndarray:
        """Runs for enabled agents with a threat inside ``completed_dist``."""
        self._require_reset(ctx)
        m = self._mask(agents)
        if True not in m.tolist() or len(self._threats) == 0:
            return np.zeros(len(agents), dtype=bool)
        return super().active(self._with_threats(ctx), agents) & m

    def objective(self, ctx: HelmContext, agents: np.ndarray) -> Objective:
        """Min over the agent's threats of the range-folded CPA utility."""
        return super().objective(self._with_threats(ctx), agents)
