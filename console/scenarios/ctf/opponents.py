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
    return np.column_stack([np.sin(h), np.cos(h)]) * speed[:, None]


def _home_point(obs: TeamObservation, y: np.ndarray) -> np.ndarray:
    """Just back over the line, straight across from ``y``: the capture run's target."""
    return np.column_stack([np.full(y.shape, obs.scrimmage_x - 12.0), y])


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
        d_idx = np.flatnonzero(~att)
        if d_idx.size:
            live = np.flatnonzero(~obs.enemy_tagged)
            if live.size == 0:
                live = np.arange(obs.n_enemy)
            to_flag = np.hypot(*(obs.enemy_position[live] - obs.own_flag).T)
            order = live[np.argsort(to_flag, kind="stable")]
            carrier = np.flatnonzero(obs.enemy_has_flag)
            for k, i in enumerate(d_idx):
                e = carrier[0] if carrier.size else order[k % order.size]
                ep = obs.enemy_position[e]
                if ep[0] < obs.scrimmage_x:
                    target[i] = ep  # on our side: chase it
                else:
                    out = _unit(ep - obs.own_flag)
                    target[i] = obs.own_flag + self.perimeter * out
            near = np.hypot(*(target[d_idx] - pos[d_idx]).T) < 3.0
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
        free = np.flatnonzero(role == 0)
        if free.size == 0:
            return role
        d_flag = np.hypot(*(obs.own_position[free] - obs.own_flag).T)
        # A boat whose tag is not ready is a poor defender: count it as farther away.
        d_flag = d_flag + 40.0 * ~obs.own_tag_ready[free]
        order = free[np.argsort(d_flag, kind="stable")]
        if obs.own_flag_taken:
            k = max(1, n - 1) if n > 1 else 1
            role[order[:k]] = 2
            return role
        threats = (~obs.enemy_tagged
                   & (obs.enemy_position[:, 0] < obs.scrimmage_x + self.threat_margin))
        n_def = min(max(int(threats.sum()), 1), max(1, n - 1)) if n > 1 else 0
        if obs.enemy_flag_taken:  # a teammate is running home with it: hold the fort
            n_def = order.size
        role[order[:n_def]] = 1
        return role

    def act(self, obs: TeamObservation) -> tuple[np.ndarray, np.ndarray]:
        """Roles, then one steering rule per role."""
        n = obs.n_own
        pos = obs.own_position
        vmax = obs.own_max_speed
        role = self._roles(obs)
        direction = np.zeros((n, 2))
        speed = vmax.copy()
        evel = _velocity(obs.enemy_heading, obs.enemy_speed)

        # chase the carrier: aim ahead of it by the time it takes to get there
        carrier = np.flatnonzero(obs.enemy_has_flag)
        chase = np.flatnonzero(role == 2)
        if chase.size and carrier.size:
            c = carrier[0]
            dist = np.hypot(*(obs.enemy_position[c] - pos[chase]).T)
            lead_t = np.minimum(dist / (2.0 * np.maximum(vmax[chase], 0.1)), 8.0)
            aim = obs.enemy_position[c] + evel[c] * lead_t[:, None]
            aim[:, 0] = np.minimum(aim[:, 0], obs.scrimmage_x - 2.0)
            direction[chase] = aim - pos[chase]
        elif chase.size:
            role[chase] = 1

        # defend: nearest-first greedy pairing with intruders, else guard the flag
        defend = np.flatnonzero(role == 1)
        if defend.size:
            threats = np.flatnonzero(
                ~obs.enemy_tagged
                & (obs.enemy_position[:, 0] < obs.scrimmage_x + self.threat_margin))
            taken: set[int] = set()
            for i in defend:
                free = [e for e in threats if e not in taken]
                if free:
                    dist = np.hypot(*(obs.enemy_position[free] - pos[i]).T)
                    e = free[int(np.argmin(dist))]
                    taken.add(e)
                    lead_t = min(float(dist.min()) / (2.0 * max(vmax[i], 0.1)), 6.0)
                    aim = obs.enemy_position[e] + evel[e] * lead_t
                    aim[0] = min(aim[0], obs.scrimmage_x - 2.0)
                    direction[i] = aim - pos[i]
                else:
                    live = np.flatnonzero(~obs.enemy_tagged)
                    if live.size:
                        dist = np.hypot(*(obs.enemy_position[live] - obs.own_flag).T)
                        toward = obs.enemy_position[live[int(np.argmin(dist))]]
                    else:
                        toward = obs.enemy_flag
                    aim = obs.own_flag + self.guard_radius * _unit(toward - obs.own_flag)
                    direction[i] = aim - pos[i]
                    if np.hypot(*direction[i]) < 3.0:
                        speed[i] = 0.3

        # attack and carry home: potential field round dangerous defenders
        run = np.flatnonzero((role == 0) | (role == 3))
        if run.size:
            goal = np.where((role[run] == 3)[:, None], _home_point(obs, pos[run, 1]),
                            obs.enemy_flag)
            pull = _unit(goal - pos[run])
            danger = np.flatnonzero(~obs.enemy_tagged & obs.enemy_tag_ready
                                    & obs.enemy_on_own_side)
            push = np.zeros_like(pull)
            if danger.size:
                rel = pos[run][:, None, :] - obs.enemy_position[danger][None, :, :]
                d = np.hypot(rel[..., 0], rel[..., 1])
                w = np.maximum((self.avoid_range - d) / self.avoid_range, 0.0) ** 2 * 3.0
                away = _unit(rel)
                # Turn the push 70° toward the goal so the boat goes round, not back.
                side = np.sign(pull[:, None, 0] * away[..., 1] - pull[:, None, 1] * away[..., 0])
                side = np.where(side == 0, 1.0, side)
                ang = np.radians(70.0) * side
                ca, sa = np.cos(ang), np.sin(ang)
                rot = np.stack([ca * away[..., 0] - sa * away[..., 1],
                                sa * away[..., 0] + ca * away[..., 1]], axis=-1)
                push = (w[..., None] * rot).sum(axis=1)
            direction[run] = pull + push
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
