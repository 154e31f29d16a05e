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

import math

import numpy as np

from console.agents.behaviors import AvoidCollision
from console.agents.behaviors._geometry import cpa_distance_grid
from console.agents.behaviors.avoid_collision import _EDGE_CHUNK, FLAT, _course_units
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
    utility 50 at the wanted speed, 0 a full ``speed_max`` away. The parts are made
    when first read (:class:`SteerObjective`): an agent that steers by this objective
    alone has its best point found without them.

    Args:
        domain: the decision domain.
        own: own positions (m), (k, 2).
        targets: points to head for (m), (k, 2).
        speed: wanted speeds (m/s), (k,), clipped to [0, speed_max].
        speed_max: each agent's top speed (m/s), (k,).
    """
    # np.degrees(np.arctan2(d[:, 0], d[:, 1])) for d = targets − own, with math's degrees
    # (numpy's), and min(max(speed, 0), speed_max) / max(speed_max, 1e-6) as numpy's
    # maximum and minimum take it (the second operand on ties)
    o, t = own.tolist(), targets.tolist()
    ang = np.arctan2([b[0] - a[0] for a, b in zip(o, t, strict=True)],
                     [b[1] - a[1] for a, b in zip(o, t, strict=True)]).tolist()
    want = []
    for s, m in zip(speed.tolist(), speed_max.tolist(), strict=True):
        x = s if s > 0.0 else 0.0
        x = x if x < m else m
        want.append(x / (m if m > 1e-6 else 1e-6))
    # Finite by construction: positions, targets and speeds are checked where set.
    return SteerObjective.of(domain, [math.degrees(a) for a in ang], want)


def _course_rows(domain: IvPDomain, bearing: np.ndarray) -> np.ndarray:
    """Course utilities (50/180)·(180 − off) of the course peaks at ``bearing`` (deg), (k, C).

    off = |((course − bearing + 180) mod 360) − 180|, in place in one (k, C) buffer;
    the last product is rounded straight to float32.
    """
    off = np.subtract(domain.course_values, bearing[:, None])
    off += 180.0
    # The mod: courses lie in [0, 360) and bearings from arctan2 in [−180, 180], so
    # off lies in [0, 720), where x mod 360 is x − 360 from 360 up, exactly (Sterbenz).
    np.subtract(off, 360.0, out=off, where=off >= 360.0)
    off -= 180.0
    np.abs(off, out=off)
    np.subtract(180.0, off, out=off)
    return np.multiply(HALF / 180.0, off, out=np.empty((bearing.shape[0], domain.course_points),
                                                       dtype=np.float32))


class SteerObjective(Objective):
    """The objective of :func:`steer_objective`, its parts made when first read.

    Holds each row's bearing (deg) and wanted fraction of top speed. The course part
    is :func:`_course_rows`, the speed part :func:`_speed_rows`; :meth:`best_points`
    finds a row's best point from a few course values computed one by one the way
    the course part computes them, and the speed row's best point, cached.
    """

    @classmethod
    def of(cls, domain: IvPDomain, bearing: list[float], want: list[float]
           ) -> SteerObjective:
        """The objective of rows with these bearings (deg) and speed fractions."""
        obj = object.__new__(cls)
        obj.__dict__.update(grid=None, coupling="sum", _domain=domain, _bearing=bearing,
                            _want=want, _course=None, _speed=None)
        return obj

    @property
    def course(self) -> np.ndarray:  # type: ignore[override]
        """Course utilities, (k, C) float32."""
        c = self.__dict__["_course"]
        if c is None:
            c = self.__dict__["_course"] = _course_rows(self._domain, np.array(self._bearing))
        return c

    @property
    def speed(self) -> np.ndarray:  # type: ignore[override]
        """Speed utilities, (k, S) float32."""
        v = self.__dict__["_speed"]
        if v is None:
            v = self.__dict__["_speed"] = _speed_rows(self._domain, self._want)
        return v

    @property
    def n_agents(self) -> int:
        """Number of rows."""
        return len(self._bearing)

    def check_domain(self, domain: IvPDomain) -> None:
        """Raise ValueError unless made for a domain of ``domain``'s shape."""
        if domain.shape != self._domain.shape:
            raise ValueError(f"objective made for a {self._domain.shape} domain, "
                             f"not {domain.shape}")

    def best_points(self, rows: list[int], weight: np.float32
                    ) -> list[tuple[int, int, float]] | None:
        """Each row's best point of weight · (course part ⊕ speed part), as the solver's.

        The course part of a row falls off linearly with the circular distance from the
        bearing, so its maximum lies at one of the two grid courses either side of the
        bearing; any other course is more than a grid step (over 40 after weighting)
        worse, far beyond float32 rounding, and can neither win nor tie. The four
        courses round the bearing are evaluated as :func:`_course_rows` computes them
        (the same float64 steps, then the same float32 products), and the first best
        taken; the speed part's first best is cached per wanted speed.
        """
        domain = self._domain
        C = domain.course_points
        if C > 3600:
            return None  # grid steps under 0.1°: leave it to the arrays
        step = 360.0 / C
        bearing = self._bearing
        offs = []
        cands = []
        for r in rows:
            b = bearing[r]
            c0 = math.floor(b / step)
            for c in (c0 - 1, c0, c0 + 1, c0 + 2):
                c %= C
                off = c * step - b  # course_values[c] − bearing
                off += 180.0
                if off >= 360.0:
                    off -= 360.0
                off -= 180.0
                offs.append(180.0 - abs(off))
                cands.append(c)
        # fl32(course · weight), as the solver's course accumulator holds it
        a = (np.multiply(HALF / 180.0, np.array(offs),
                         out=np.empty(len(offs), dtype=np.float32)) * weight).tolist()
        want = self._want
        out = []
        for j, r in enumerate(rows):
            best_c, best_u = -1, -np.inf
            for k in range(4 * j, 4 * j + 4):
                c, u = cands[k], a[k]
                if u > best_u or (u == best_u and c < best_c):
                    best_c, best_u = c, u
            s, su = _best_speed(domain, want[r], weight)
            # as the solver's utility: float64 sum of the accumulators (which start at 0)
            out.append((best_c, s, (0.0 + best_u) + (0.0 + su)))
        return out


_SPEED_ROWS: dict[tuple[int, float], np.ndarray] = {}


def _speed_row(domain: IvPDomain, want: float) -> np.ndarray:
    """Speed utilities 50 · max(0, 1 − |fraction − want|), (S,) float32, read-only.

    A team asks for a handful of distinct fractions of top speed ``want`` (full speed,
    a loiter speed), so each row is made once.
    """
    key = (domain.speed_points, want)
    row = _SPEED_ROWS.get(key)
    if row is None:
        gap = np.abs(domain.speed_fractions - want)
        row = (HALF * np.maximum(0.0, 1.0 - gap)).astype(np.float32)
        row.flags.writeable = False
        if len(_SPEED_ROWS) > 1024:
            _SPEED_ROWS.clear()
        _SPEED_ROWS[key] = row
    return row


def _speed_rows(domain: IvPDomain, want: list[float]) -> np.ndarray:
    """:func:`_speed_row` of each wanted fraction ``want`` (k), (k, S) float32."""
    rows = [_speed_row(domain, w) for w in want]
    if not rows:
        return np.zeros((0, domain.speed_points), dtype=np.float32)
    return np.array(rows)  # a new (k, S) float32 array (np.stack costs 6× more)


_BEST_SPEED: dict[tuple[int, float, float], tuple[int, float]] = {}


def _best_speed(domain: IvPDomain, want: float, weight: np.float32) -> tuple[int, float]:
    """First maximum of _speed_row(want) · weight (float32): (index, value), cached."""
    key = (domain.speed_points, want, float(weight))
    hit = _BEST_SPEED.get(key)
    if hit is None:
        prod = _speed_row(domain, want) * weight
        s = int(np.argmax(prod))
        hit = (s, float(prod[s]))
        if len(_BEST_SPEED) > 1024:
            _BEST_SPEED.clear()
        _BEST_SPEED[key] = hit
    return hit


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
        if s.shape != (t.shape[0],) or not _finite(s) or (
                s.size and (min(s.tolist()) if s.size <= 64 else float(s.min())) < 0):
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

    It is :class:`AvoidCollision` on a context whose contacts are the threats, written
    for the few threats of a game: the ranges are taken once per context and the
    per-threat set-up is plain float arithmetic, with the CPA grid and the utility
    folding on the same arrays as :meth:`AvoidCollision.objective`'s.
    """

    def __init__(self, name: str = "evade", priority: float = 100.0, **kwargs: float) -> None:
        super().__init__(name, priority, **kwargs)
        self.reset(0)

    def reset(self, n_agents: int) -> None:
        """No threats; every agent off."""
        super().reset(n_agents)
        self.enabled = np.zeros(n_agents, dtype=bool)
        self._ctx: tuple[int, HelmContext] | None = None
        self._ranges: tuple[HelmContext, list[float]] | None = None
        self.set_threat_lists([], [], [], [], [])

    def set_threats(self, owner: np.ndarray, position: np.ndarray, heading: np.ndarray,
                    speed: np.ndarray) -> None:
        """The enemies to avoid: rows (owner boat, enemy position m, heading deg, speed m/s).

        ``owner`` must be sorted ascending (one run of rows per own boat).
        """
        owner = np.asarray(owner, dtype=np.int64)
        e = owner.shape[0]
        pos = np.asarray(position, dtype=float).reshape(e, 2)
        self.set_threat_lists(owner.tolist(), pos[:, 0].tolist(), pos[:, 1].tolist(),
                              np.asarray(heading, dtype=float).reshape(e).tolist(),
                              np.asarray(speed, dtype=float).reshape(e).tolist())

    def set_threat_lists(self, owner: list[int], x: list[float], y: list[float],
                         heading: list[float], speed: list[float]) -> None:
        """:meth:`set_threats` from Python lists (owner sorted ascending; m, deg, m/s)."""
        self._threat_rows = (owner, x, y, heading, speed)
        self._threat_n = self.n_agents
        self._threats: Contacts | None = None
        self._ctx = None
        self._ranges = None

    @property
    def threats(self) -> Contacts:
        """The threats as contact reports for the fleet, made when first read.

        Enemy reports are numbered past the team so that none looks like its owner.
        """
        c = self._threats
        if c is None:
            owner, x, y, h, s = self._threat_rows
            e, n = len(owner), self._threat_n
            c = self._threats = Contacts(
                n, np.array(owner, dtype=np.int64), n + np.arange(e, dtype=np.int64),
                np.array(list(zip(x, y, strict=True)), dtype=float).reshape(e, 2),
                np.array(h, dtype=float),
                np.array(s, dtype=float), np.zeros(e, dtype=np.int64), np.zeros((e, 2)),
                np.zeros(e))
        return c

    def _with_threats(self, ctx: HelmContext) -> HelmContext:
        if self._threat_n != ctx.n_agents:
            self.reset(ctx.n_agents)
        if self._ctx is None or self._ctx[0] != id(ctx):
            self._ctx = (id(ctx), ctx.with_contacts(self.threats))
        return self._ctx[1]

    def _range_of_rows(self, ctx: HelmContext) -> list[float]:
        """Each threat's range from its owner (m), as np.hypot gives it, once per context."""
        hit = self._ranges
        if hit is not None and hit[0] is ctx:
            return hit[1]
        owner, tx, ty = self._threat_rows[:3]
        px, py = ctx.position[:, 0].tolist(), ctx.position[:, 1].tolist()
        rng = np.hypot([px[o] - x for o, x in zip(owner, tx, strict=True)],
                       [py[o] - y for o, y in zip(owner, ty, strict=True)]).tolist()
        self._ranges = (ctx, rng)
        return rng

    def active(self, ctx: HelmContext, agents: np.ndarray) -> np.ndarray:
        """Runs for enabled agents with a threat inside ``completed_dist``."""
        self._require_reset(ctx)
        m = self._mask(agents).tolist()
        if True not in m or not self._threat_rows[0]:
            return np.zeros(len(agents), dtype=bool)
        if self._threat_n != ctx.n_agents:
            self.reset(ctx.n_agents)
            return np.zeros(len(agents), dtype=bool)
        if self.contact_filter is not None:
            return super().active(self._with_threats(ctx), agents) & np.array(m)
        lim = self.completed_dist
        near = {o for o, r in zip(self._threat_rows[0], self._range_of_rows(ctx), strict=True)
                if r < lim}
        return np.array([on and a in near for on, a in zip(m, agents.tolist(), strict=True)],
                        dtype=bool)

    def objective(self, ctx: HelmContext, agents: np.ndarray) -> Objective:
        """Min over the agent's threats of the range-folded CPA utility."""
        if self._threat_n != ctx.n_agents or self.contact_filter is not None:
            return super().objective(self._with_threats(ctx), agents)
        self._require_reset(ctx)
        domain = ctx.domain
        C, S = domain.shape
        al = np.asarray(agents, dtype=np.int64).tolist()
        k = len(al)
        slot = {a: j for j, a in enumerate(al)}
        owner, tx, ty, th, ts = self._threat_rows
        rng = self._range_of_rows(ctx) if owner else []
        outer = self.pwt_outer_dist
        sel = [j for j, o in enumerate(owner) if o in slot and rng[j] < outer]
        if not sel:
            return Objective.of_course(np.full((k, C), FLAT, dtype=np.float32))
        if len(sel) > _EDGE_CHUNK:
            return super().objective(self._with_threats(ctx), agents)
        own = [owner[j] for j in sel]
        pos = ctx.position.tolist()
        vmax = ctx.speed_max.tolist()
        rel = np.array([(pos[o][0] - tx[j], pos[o][1] - ty[j]) for o, j in zip(own, sel,
                                                                              strict=True)])
        vel = []
        for j in sel:  # velocity(): heading_unit (math's sin and cos are numpy's) × speed
            h = math.radians(th[j])
            vel.append((math.sin(h) * ts[j], math.cos(h) * ts[j]))
        cpa = cpa_distance_grid(
            rel, np.array(vel), domain.course_values,
            np.array([vmax[o] for o in own])[:, None] * domain.speed_fractions[None, :],
            self.cpa_horizon_s, dtype=np.float32, course_units=_course_units(domain))
        inner = self.pwt_inner_dist
        span = outer - inner
        # range_ramp(): the range is under outer, so (outer − r) / span > 0
        ramp = np.array([min((outer - rng[j]) / span, 1.0) if span > 0 else
                         float(rng[j] <= inner) for j in sel], dtype=np.float32)[:, None, None]
        # As AvoidCollision.objective: u = 100 · (1 − ramp · (1 − x)), x = clip(…, 0, 1).
        util = cpa
        util -= self.min_util_cpa_dist
        util *= 1.0 / (self.max_util_cpa_dist - self.min_util_cpa_dist)
        np.maximum(util, 0.0, out=util)
        np.minimum(util, 1.0, out=util)
        util -= 1.0
        util *= ramp
        util += 1.0
        util *= FLAT
        first = [i for i in range(len(own)) if i == 0 or own[i] != own[i - 1]]
        if len(first) == len(own):
            worst = util
        else:  # np.minimum.reduceat(util, first, axis=0), run by run (min is exact)
            for a, b in zip(first, [*first[1:], len(own)], strict=True):
                for j in range(a + 1, b):
                    np.minimum(util[a], util[j], out=util[a])
            worst = util[first]
        dest = [slot[own[i]] for i in first]
        if dest == list(range(k)):
            grid = worst
        else:
            grid = np.full((k, C, S), FLAT, dtype=np.float32)
            grid[dest] = worst
        if not np.isfinite(np.add.reduce(grid, axis=None)):
            return Objective.of_grid(grid)
        return Objective.unchecked(grid=grid)
