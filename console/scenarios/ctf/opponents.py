"""Opponent teams shipped with the game: ``default`` and ``rule-based``.

Both are plain :class:`~console.scenarios.ctf.policy.TeamPolicy` objects that steer by
geometry (no helm), in the team's own frame (own flag on the left).

* :class:`DefaultTeam` — fixed roles in the spirit of the default strategy of Beason
  et al.: a third of the team (at least one boat) attacks straight for the flag and
  straight back; the rest defend, each standing between the flag and one enemy at a
  fixed perimeter and chasing that enemy once it crosses onto our side.
* :class:`RuleBasedTeam` — role switches on the flag state and the threats: everyone
  free chases an enemy carrier; otherwise one defender per intruder (at least one,
  preferring boats whose tag is ready), the rest attack; attackers steer by a potential
  field that goes round enemy defenders able to tag and keeps off the walls; a boat
  whose own flag is safe and whose teammate carries the enemy flag falls back to defend.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from console.scenarios.ctf.cbpa_team import CBPAParams, CBPATeam
from console.scenarios.ctf.policy import TeamObservation, TeamPolicy
from console.scenarios.ctf.rules import CTFRules


def course_to(own: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Nautical bearing (deg) from each own position (n, 2) to its target (n, 2)."""
    d = target - own
    return np.mod(np.degrees(np.arctan2(d[:, 0], d[:, 1])), 360.0)


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.hypot(v[..., 0], v[..., 1])[..., None]
    return np.where(n > 1e-9, v / np.maximum(n, 1e-9), 0.0)


# The push round a defender turns by ±70°: cos and sin of ±radians(70), taken once from
# numpy itself (so that the values are those np.cos/np.sin give on an array of them).
_TURN = np.radians(70.0) * np.array([1.0, -1.0])
_TURN_COS, _TURN_SIN = np.cos(_TURN).tolist(), np.sin(_TURN).tolist()
_TURN_EVEN = _TURN_COS[0] == _TURN_COS[1] and _TURN_SIN[0] == -_TURN_SIN[1]


def _home_point(obs: TeamObservation, y: np.ndarray) -> np.ndarray:
    """Just back over the line, straight across from ``y``: the capture run's target."""
    p = np.empty((y.shape[0], 2))
    p[:, 0] = obs.scrimmage_x - 12.0
    p[:, 1] = y
    return p


class DefaultTeam:
    """Fixed roles: the first third attack, the rest defend (see the module docstring).

    Args:
        perimeter: distance from the flag at which defenders stand (m).
    """

    def __init__(self, *, perimeter: float = 20.0) -> None:
        self.perimeter = perimeter

    def reset(self, team: int, n_boats: int, rules: CTFRules,
              rng: np.random.Generator) -> None:
        """Roles are fixed by boat index."""
        self.n_attack = max(1, n_boats // 3) if n_boats > 1 else 1
        self.n = n_boats

    def act(self, obs: TeamObservation) -> tuple[np.ndarray, np.ndarray]:
        """Attackers to the flag and back; defenders hold their perimeter points."""
        n = obs.n_own
        pos = obs.own_position
        target = np.empty((n, 2))
        speed = obs.own_max_speed.copy()
        att = np.arange(n) < self.n_attack
        target[att] = np.where(obs.own_has_flag[att, None], _home_point(obs, pos[att, 1]),
                               obs.enemy_flag)
        d_idx = (~att).nonzero()[0]
        if d_idx.size:
            live = (~obs.enemy_tagged).nonzero()[0]
            if live.size == 0:
                live = np.arange(obs.n_enemy)
            rel = obs.enemy_position[live] - obs.own_flag
            order = live[np.argsort(np.hypot(rel[:, 0], rel[:, 1]), kind="stable")].tolist()
            carrier = obs.enemy_has_flag.nonzero()[0].tolist()
            stations: dict[int, np.ndarray] = {}  # perimeter point facing each enemy
            for k, i in enumerate(d_idx.tolist()):
                e = carrier[0] if carrier else order[k % len(order)]
                ep = obs.enemy_position[e]
                if ep[0] < obs.scrimmage_x:
                    target[i] = ep  # on our side: chase it
                else:
                    if e not in stations:
                        stations[e] = obs.own_flag + self.perimeter * _unit(ep - obs.own_flag)
                    target[i] = stations[e]
            rel = target[d_idx] - pos[d_idx]
            near = np.hypot(rel[:, 0], rel[:, 1]) < 3.0
            speed[d_idx[near]] = 0.3
        return course_to(pos, target), speed


class RuleBasedTeam:
    """Role switches on the flag state and threats (see the module docstring).

    Args:
        threat_margin: enemies this far past the line already count as intruders (m).
        avoid_range: attackers steer round enemy defenders inside this range (m).
        guard_radius: a defender with nobody to chase waits this far from the flag
            toward the nearest enemy (m).
    """

    def __init__(self, *, threat_margin: float = 15.0, avoid_range: float = 30.0,
                 guard_radius: float = 12.0) -> None:
        self.threat_margin = threat_margin
        self.avoid_range = avoid_range
        self.guard_radius = guard_radius

    def reset(self, team: int, n_boats: int, rules: CTFRules,
              rng: np.random.Generator) -> None:
        """Nothing to remember between games."""
        self.rules = rules

    def _roles(self, obs: TeamObservation) -> list[int]:
        """0 attack, 1 defend, 2 chase the carrier, 3 carry home, 4 tagged."""
        n = obs.n_own
        v = obs.lists
        role = [4 if t else 3 if f else 0 for t, f in zip(v.otag, v.oflag, strict=True)]
        free = [i for i in range(n) if role[i] == 0]
        if not free:
            return role
        d_flag = np.hypot([v.ox[i] - v.ofx for i in free], [v.oy[i] - v.ofy for i in free]
                          ).tolist()
        # A boat whose tag is not ready is a poor defender: count it as farther away.
        d_flag = [d + 40.0 * (not v.oready[i]) for d, i in zip(d_flag, free, strict=True)]
        order = [free[k] for k in sorted(range(len(free)), key=d_flag.__getitem__)]
        if obs.own_flag_taken:
            for i in order[:max(1, n - 1) if n > 1 else 1]:
                role[i] = 2
            return role
        n_def = min(max(sum(self._threats(obs)), 1), max(1, n - 1)) if n > 1 else 0
        if obs.enemy_flag_taken:  # a teammate is running home with it: hold the fort
            n_def = len(order)
        for i in order[:n_def]:
            role[i] = 1
        return role

    def _threats(self, obs: TeamObservation) -> list[bool]:
        """Live enemies on our side or within ``threat_margin`` of the line, (m,)."""
        v = obs.lists
        lim = obs.scrimmage_x + self.threat_margin
        return [not t and x < lim for t, x in zip(v.etag, v.ex, strict=True)]

    def act(self, obs: TeamObservation) -> tuple[np.ndarray, np.ndarray]:
        """Roles, then one steering rule per role.

        Written on the observation's lists for a handful of boats (see
        :class:`~console.scenarios.ctf.policy.ObservationLists`): directions, pushes
        and walls are the whole-array expressions computed term by term, distances
        and courses from np.hypot and np.arctan2 in one call per batch.
        """
        n = obs.n_own
        v = obs.lists
        vmax = v.ovmax
        role = self._roles(obs)
        dx, dy = [0.0] * n, [0.0] * n
        speed = list(vmax)
        # enemy velocities: heading unit vector (math's sin and cos are numpy's) × speed
        evx, evy = [], []
        for h, s in zip(v.eh, v.es, strict=True):
            h = math.radians(h)
            evx.append(math.sin(h) * s)
            evy.append(math.cos(h) * s)

        # chase the carrier: aim ahead of it by the time it takes to get there
        chase = [i for i, r in enumerate(role) if r == 2]
        if chase:
            if True in v.eflag:
                c = v.eflag.index(True)
                rx = [v.ex[c] - v.ox[i] for i in chase]
                ry = [v.ey[c] - v.oy[i] for i in chase]
                cap = obs.scrimmage_x - 2.0
                for i, d in zip(chase, np.hypot(rx, ry).tolist(), strict=True):
                    m = vmax[i] if vmax[i] > 0.1 else 0.1
                    lead = d / (2.0 * m)
                    lead = lead if lead < 8.0 else 8.0
                    ax = v.ex[c] + evx[c] * lead
                    ax = ax if ax < cap else cap
                    dx[i], dy[i] = ax - v.ox[i], (v.ey[c] + evy[c] * lead) - v.oy[i]
            else:
                for i in chase:
                    role[i] = 1

        # defend: nearest-first greedy pairing with intruders, else guard the flag
        defend = [i for i, r in enumerate(role) if r == 1]
        if defend:
            self._defend(obs, defend, evx, evy, dx, dy, speed)

        # attack and carry home: potential field round dangerous defenders
        run = [i for i, r in enumerate(role) if r in (0, 3)]
        if run:
            home_x = obs.scrimmage_x - 12.0  # _home_point()
            gx = [(home_x if role[i] == 3 else v.efx) - v.ox[i] for i in run]
            gy = [(v.oy[i] if role[i] == 3 else v.efy) - v.oy[i] for i in run]
            px, py = _unit_lists(gx, gy)  # the pull
            sx = obs.scrimmage_x
            danger = [j for j in range(obs.n_enemy)
                      if not v.etag[j] and v.er[j] and v.ex[j] >= sx]
            if danger:
                qx, qy = self._push(obs, run, px, py, danger)
                for k, i in enumerate(run):
                    dx[i], dy[i] = px[k] + qx[k], py[k] + qy[k]
            else:
                for k, i in enumerate(run):  # as pull + a zero push: −0.0 becomes 0.0
                    dx[i], dy[i] = px[k] + 0.0, py[k] + 0.0
        # keep off the walls
        L, W = obs.field
        margin = 8.0
        ux, uy = _unit_lists(dx, dy)
        for i in range(n):
            wall = []
            for p, far in ((v.ox[i], L - margin), (v.oy[i], W - margin)):
                lo = (margin - p) / margin
                lo = lo if lo > 0.0 else 0.0
                lo = lo if lo < 1.0 else 1.0
                hi = (p - far) / margin
                hi = hi if hi > 0.0 else 0.0
                hi = hi if hi < 1.0 else 1.0
                wall.append(lo - hi)
            dx[i] = ux[i] + 1.5 * wall[0]
            dy[i] = uy[i] + 1.5 * wall[1]
        size = np.hypot(dx, dy).tolist()
        # np.mod(np.degrees(np.arctan2(x, y)), 360): np.degrees and np.mod are
        # math.degrees and Python's %
        ang = np.arctan2(dx, dy).tolist()
        course = [math.degrees(a) % 360.0 if d > 1e-9 else h
                  for a, d, h in zip(ang, size, v.oh, strict=True)]
        return np.array(course), np.array(speed)

    def _defend(self, obs: TeamObservation, defend: list[int], evx: list[float],
                evy: list[float], dx: list[float], dy: list[float], speed: list[float]
                ) -> None:
        """Nearest-first greedy pairing of defenders with intruders, in place.

        A defender takes the nearest intruder nobody took yet and aims a short lead
        ahead of it (never across the line); one left without an intruder waits
        ``guard_radius`` from the flag toward the nearest live enemy.
        """
        v = obs.lists
        sx = obs.scrimmage_x
        threats = [j for j, t in enumerate(self._threats(obs)) if t]
        m = obs.n_enemy
        if threats:
            # distances from every own boat to every enemy, as np.hypot gives them
            dist = np.hypot([ex - ox for ox in v.ox for ex in v.ex],
                            [ey - oy for oy in v.oy for ey in v.ey]).tolist()
        vmax = v.ovmax
        guard: tuple[float, float] | None = None
        taken: set[int] = set()
        for i in defend:
            free = [e for e in threats if e not in taken]
            if free:
                d = [dist[i * m + e] for e in free]
                dmin = min(d)
                e = free[d.index(dmin)]  # the nearest, the first one on ties
                taken.add(e)
                lead_t = min(dmin / (2.0 * max(vmax[i], 0.1)), 6.0)
                aim_x = min(v.ex[e] + evx[e] * lead_t, sx - 2.0)
                dx[i], dy[i] = aim_x - v.ox[i], v.ey[e] + evy[e] * lead_t - v.oy[i]
            else:
                if guard is None:
                    live = [j for j, t in enumerate(v.etag) if not t]
                    if live:
                        gap = np.hypot([v.ex[j] - v.ofx for j in live],
                                       [v.ey[j] - v.ofy for j in live]).tolist()
                        j = live[gap.index(min(gap))]  # np.argmin: the first one
                        tx, ty = v.ex[j], v.ey[j]
                    else:
                        tx, ty = v.efx, v.efy
                    ux, uy = _unit_lists([tx - v.ofx], [ty - v.ofy])
                    r = self.guard_radius
                    guard = (v.ofx + r * ux[0], v.ofy + r * uy[0])
                dx[i], dy[i] = guard[0] - v.ox[i], guard[1] - v.oy[i]
                if float(np.hypot(dx[i], dy[i])) < 3.0:
                    speed[i] = 0.3

    def _push(self, obs: TeamObservation, run: list[int], px: list[float], py: list[float],
              danger: list[int]) -> tuple[list[float], list[float]]:
        """Sum over the dangerous defenders of their push on each runner (x, y lists).

        Each pushes away with weight 3 (1 − d / avoid_range)², turned 70° toward the
        runner's goal (the pull ``px``, ``py``) so that the runner goes round, not back.
        The sum runs over the defenders in order, as numpy's sum over that axis does.
        """
        v = obs.lists
        ar = self.avoid_range
        rx = [v.ox[i] - v.ex[j] for i in run for j in danger]
        ry = [v.oy[i] - v.ey[j] for i in run for j in danger]
        dist = np.hypot(rx, ry).tolist()
        nd = len(danger)
        qx, qy = [], []
        for k in range(len(run)):
            sum_x = sum_y = 0.0
            for q in range(k * nd, k * nd + nd):
                d = dist[q]
                w = (ar - d) / ar
                w = w if w > 0.0 else 0.0
                w = w * w * 3.0
                # _unit(rel), whose norm is d
                if d > 1e-9:
                    dd = d if d > 1e-9 else 1e-9
                    ax, ay = rx[q] / dd, ry[q] / dd
                else:
                    ax = ay = 0.0
                side = px[k] * ay - py[k] * ax
                side = 1.0 if side > 0 else -1.0 if side < 0 else 1.0  # np.sign, 0 -> 1
                if _TURN_EVEN:  # cos(±70°) is one number, sin(±70°) = ±sin(70°)
                    ca, sa = _TURN_COS[0], side * _TURN_SIN[0]
                else:
                    ca, sa = _TURN_COS[side < 0], _TURN_SIN[side < 0]
                rot_x = ca * ax - sa * ay
                rot_y = sa * ax + ca * ay
                if q == k * nd:
                    sum_x, sum_y = w * rot_x, w * rot_y
                else:
                    sum_x += w * rot_x
                    sum_y += w * rot_y
            qx.append(sum_x)
            qy.append(sum_y)
        return qx, qy


def _unit_lists(x: list[float], y: list[float]) -> tuple[list[float], list[float]]:
    """:func:`_unit` of the vectors (x[k], y[k]), as lists."""
    size = np.hypot(x, y).tolist()
    ux, uy = [], []
    for a, b, n in zip(x, y, size, strict=True):
        if n > 1e-9:
            ux.append(a / n)  # n = max(n, 1e-9)
            uy.append(b / n)
        else:
            ux.append(0.0)
            uy.append(0.0)
    return ux, uy


POLICIES: dict[str, Callable[[], TeamPolicy]] = {
    "cbpa": lambda: CBPATeam(),
    "no-nod": lambda: CBPATeam(influence=False),
    "default": DefaultTeam,
    "rule-based": RuleBasedTeam,
}
"""Team policies by name: the CBPA team, its no-NOD ablation and the two opponents."""


def make_policy(name: str, params: CBPAParams | None = None) -> TeamPolicy:
    """A fresh policy by name (``cbpa``, ``no-nod``, ``default``, ``rule-based``).

    Args:
        name: the policy's name.
        params: CBPA parameters for ``cbpa`` / ``no-nod`` (defaults otherwise).

    Raises:
        ValueError: an unknown name.
    """
    if name not in POLICIES:
        raise ValueError(f"unknown team policy {name!r}; known: {', '.join(POLICIES)}")
    if params is not None and name in ("cbpa", "no-nod"):
        return CBPATeam(params, influence=name == "cbpa")
    return POLICIES[name]()
