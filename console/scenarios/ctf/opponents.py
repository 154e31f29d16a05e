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

import numpy as np

from console.scenarios.ctf.policy import TeamObservation
from console.scenarios.ctf.rules import CTFRules


def course_to(own: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Nautical bearing (deg) from each own position (n, 2) to its target (n, 2)."""
    d = target - own
    return np.mod(np.degrees(np.arctan2(d[:, 0], d[:, 1])), 360.0)


def course_of(vec: np.ndarray) -> np.ndarray:
    """Nautical course (deg) of vectors (n, 2) (x east, y north)."""
    return np.mod(np.degrees(np.arctan2(vec[:, 0], vec[:, 1])), 360.0)


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.hypot(v[..., 0], v[..., 1])[..., None]
    return np.where(n > 1e-9, v / np.maximum(n, 1e-9), 0.0)


def _velocity(heading: np.ndarray, speed: np.ndarray) -> np.ndarray:
    h = np.radians(heading)
    v = np.empty((h.shape[0], 2))
    v[:, 0] = np.sin(h)
    v[:, 1] = np.cos(h)
    v *= speed[:, None]
    return v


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

    def _roles(self, obs: TeamObservation) -> np.ndarray:
        """0 attack, 1 defend, 2 chase the carrier, 3 carry home, 4 tagged."""
        n = obs.n_own
        role = np.zeros(n, dtype=np.int64)
        role[obs.own_has_flag] = 3
        role[obs.own_tagged] = 4
        free = (role == 0).nonzero()[0]
        if free.size == 0:
            return role
        rel = obs.own_position[free] - obs.own_flag
        d_flag = np.hypot(rel[:, 0], rel[:, 1])
        # A boat whose tag is not ready is a poor defender: count it as farther away.
        d_flag = d_flag + 40.0 * ~obs.own_tag_ready[free]
        order = free[np.argsort(d_flag, kind="stable")]
        if obs.own_flag_taken:
            k = max(1, n - 1) if n > 1 else 1
            role[order[:k]] = 2
            return role
        n_def = min(max(int(np.count_nonzero(self._threats(obs))), 1),
                    max(1, n - 1)) if n > 1 else 0
        if obs.enemy_flag_taken:  # a teammate is running home with it: hold the fort
            n_def = order.size
        role[order[:n_def]] = 1
        return role

    def _threats(self, obs: TeamObservation) -> np.ndarray:
        """Live enemies on our side or within ``threat_margin`` of the line, (m,) bool."""
        return ~obs.enemy_tagged & (obs.enemy_position[:, 0]
                                    < obs.scrimmage_x + self.threat_margin)

    def act(self, obs: TeamObservation) -> tuple[np.ndarray, np.ndarray]:
        """Roles, then one steering rule per role."""
        n = obs.n_own
        pos = obs.own_position
        vmax = obs.own_max_speed
        role = self._roles(obs)
        direction = np.zeros((n, 2))
        speed = vmax.copy()
        epos = obs.enemy_position
        evel = _velocity(obs.enemy_heading, obs.enemy_speed)
        roles = role.tolist()

        # chase the carrier: aim ahead of it by the time it takes to get there
        chase = [i for i, r in enumerate(roles) if r == 2]
        if chase:
            carrier = obs.enemy_has_flag.nonzero()[0]
            if carrier.size:
                c = carrier[0]
                rel = epos[c] - pos[chase]
                dist = np.hypot(rel[:, 0], rel[:, 1])
                lead_t = np.minimum(dist / (2.0 * np.maximum(vmax[chase], 0.1)), 8.0)
                aim = epos[c] + evel[c] * lead_t[:, None]
                aim[:, 0] = np.minimum(aim[:, 0], obs.scrimmage_x - 2.0)
                direction[chase] = aim - pos[chase]
            else:
                role[chase] = 1
                roles = role.tolist()

        # defend: nearest-first greedy pairing with intruders, else guard the flag
        defend = [i for i, r in enumerate(roles) if r == 1]
        if defend:
            self._defend(obs, defend, evel, direction, speed)

        # attack and carry home: potential field round dangerous defenders
        run = (role == 0) | (role == 3)
        if run.any():
            run = run.nonzero()[0]
            prun = pos[run]
            goal = np.where((role[run] == 3)[:, None], _home_point(obs, prun[:, 1]),
                            obs.enemy_flag)
            pull = _unit(goal - prun)
            danger = (~obs.enemy_tagged & obs.enemy_tag_ready
                      & obs.enemy_on_own_side).nonzero()[0]
            if danger.size:
                direction[run] = pull + self._push(prun, pull, epos[danger])
            else:
                direction[run] = pull + 0.0  # as pull + a zero push: −0.0 becomes 0.0
        # keep off the walls
        L, W = obs.field
        margin = 8.0
        lo = np.minimum(np.maximum((margin - pos) / margin, 0.0), 1.0)
        hi = np.minimum(np.maximum((pos - np.array([L - margin, W - margin])) / margin, 0.0),
                        1.0)
        wall = lo - hi
        direction = _unit(direction) + 1.5 * wall
        course = np.where(np.hypot(direction[:, 0], direction[:, 1]) > 1e-9,
                          course_of(direction), obs.own_heading)
        return course, speed

    def _defend(self, obs: TeamObservation, defend: list[int], evel: np.ndarray,
                direction: np.ndarray, speed: np.ndarray) -> None:
        """Nearest-first greedy pairing of defenders with intruders, in place.

        A defender takes the nearest intruder nobody took yet and aims a short lead
        ahead of it (never across the line); one left without an intruder waits
        ``guard_radius`` from the flag toward the nearest live enemy.
        """
        pos, epos = obs.own_position, obs.enemy_position
        sx = obs.scrimmage_x
        threats = self._threats(obs).nonzero()[0].tolist()
        if threats:
            # distances from every own boat to every enemy, as np.hypot gives them
            rel = epos[None, :, :] - pos[:, None, :]
            dist = np.hypot(rel[..., 0], rel[..., 1]).tolist()
        vmax = obs.own_max_speed.tolist()
        ex, ey = epos[:, 0].tolist(), epos[:, 1].tolist()
        vx, vy = evel[:, 0].tolist(), evel[:, 1].tolist()
        px, py = pos[:, 0].tolist(), pos[:, 1].tolist()
        guard: np.ndarray | None = None
        taken: set[int] = set()
        for i in defend:
            free = [e for e in threats if e not in taken]
            if free:
                d = [dist[i][e] for e in free]
                dmin = min(d)
                e = free[d.index(dmin)]  # the nearest, the first one on ties
                taken.add(e)
                lead_t = min(dmin / (2.0 * max(vmax[i], 0.1)), 6.0)
                aim_x = min(ex[e] + vx[e] * lead_t, sx - 2.0)
                direction[i] = (aim_x - px[i], ey[e] + vy[e] * lead_t - py[i])
            else:
                if guard is None:
                    live = (~obs.enemy_tagged).nonzero()[0]
                    if live.size:
                        rel = epos[live] - obs.own_flag
                        toward = epos[live[int(np.argmin(np.hypot(rel[:, 0], rel[:, 1])))]]
                    else:
                        toward = obs.enemy_flag
                    guard = obs.own_flag + self.guard_radius * _unit(toward - obs.own_flag)
                direction[i] = guard - pos[i]
                if np.hypot(direction[i, 0], direction[i, 1]) < 3.0:
                    speed[i] = 0.3

    def _push(self, prun: np.ndarray, pull: np.ndarray, danger: np.ndarray) -> np.ndarray:
        """Sum over the dangerous defenders of their push on each runner, (k, 2).

        Each pushes away with weight 3 (1 − d / avoid_range)², turned 70° toward the
        runner's goal (``pull``) so that the runner goes round, not back.
        """
        rel = prun[:, None, :] - danger[None, :, :]
        d = np.hypot(rel[..., 0], rel[..., 1])
        w = np.maximum((self.avoid_range - d) / self.avoid_range, 0.0) ** 2 * 3.0
        # _unit(rel), whose norm is d
        away = np.where(d[..., None] > 1e-9, rel / np.maximum(d, 1e-9)[..., None], 0.0)
        ax, ay = away[..., 0], away[..., 1]
        side = np.sign(pull[:, None, 0] * ay - pull[:, None, 1] * ax)
        side = np.where(side == 0, 1.0, side)
        if _TURN_EVEN:  # cos(±70°) is one number, sin(±70°) = ±sin(70°)
            ca, sa = _TURN_COS[0], side * _TURN_SIN[0]
        else:
            ang = np.radians(70.0) * side
            ca, sa = np.cos(ang), np.sin(ang)
        rot = np.empty(rel.shape)
        rot[..., 0] = ca * ax - sa * ay
        rot[..., 1] = sa * ax + ca * ay
        return (w[..., None] * rot).sum(axis=1)
