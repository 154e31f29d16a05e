"""Opponent teams shipped with the game: ``default`` and ``rule-based``.

Both are plain :class:`~console.scenarios.ctf.policy.TeamPolicy` objects that steer by
geometry (no helm), in the team's own frame (own flag on the left); each decision is one
compiled pass over the boats (:func:`_default_act`, :func:`_rule_based_act`).

* :class:`DefaultTeam` — fixed roles, the 3-boat extension of the default strategy of
  Beason et al. (one attacker, one defender for two boats): ⌈n / 2⌉ boats attack,
  straight to the flag and home with it (``avoid_range`` > 0: round enemy defenders
  able to tag and off the walls, as pyquaticus' ``hard`` BaseAttacker); the rest
  defend, each standing between the flag and one enemy at a fixed perimeter and
  chasing that enemy once it crosses onto our side.
* :class:`RuleBasedTeam` — role switches on the flag state and the threats: all but
  one of its boats (n − 1 of the free ones, nearest the flag first) chase an enemy
  carrier; otherwise one defender per intruder (an enemy on our side; at least one, at
  most ⌊n / 2⌋, one more while ahead on score, preferring boats whose tag is ready),
  the rest attack; a boat whose own flag is safe and whose teammate carries the enemy
  flag falls back to defend. Its attackers attack together: they rush the flag when
  they outnumber the enemy guards (within 40 m of their flag, or tagged and on their
  way home) that can be ready there when they arrive (two against one ready guard;
  one alone while the only guard cools down after a tag or is on its way home to be
  untagged), going round the other enemies able to tag and straight in near the
  flag; otherwise they wait behind the line on lanes north and south of the flag (one
  already across goes round every enemy able to tag). A carrier runs home to the
  nearest point of the line with time to spare before an enemy could tag it there;
  everyone keeps off the walls.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable

import numba
import numpy as np

from console.scenarios.ctf.cbpa_team import CBPAParams, CBPATeam
from console.scenarios.ctf.policy import TeamObservation, TeamPolicy, guard_point, nearest_free
from console.scenarios.ctf.rules import CTFRules


@numba.njit(cache=True)
def _unit(v: np.ndarray) -> np.ndarray:
    """Unit vectors of the rows of ``v`` (k, 2) (0 where a row is 0), (k, 2)."""
    out = np.zeros_like(v)
    for i in range(v.shape[0]):
        n = math.hypot(v[i, 0], v[i, 1])
        if n > 1e-9:
            out[i, 0], out[i, 1] = v[i, 0] / n, v[i, 1] / n
    return out


class DefaultTeam:
    """Fixed roles: the first ``n_attack`` boats attack, the rest defend (see the module
    docstring).

    Args:
        n_attack: attackers (at least one, at most all but one with two boats or more);
            None: ⌈n / 2⌉ (two of three).
        perimeter: distance from the flag at which defenders stand (m).
        avoid_range: attackers steer round enemy defenders able to tag inside this
            range (m), as pyquaticus' ``hard`` BaseAttacker does within 30 m; 0 (the
            default): straight to the flag and back, as waypoints.
    """

    def __init__(self, *, n_attack: int | None = None, perimeter: float = 20.0,
                 avoid_range: float = 0.0) -> None:
        self.n_attack_given = n_attack
        self.perimeter = perimeter
        self.avoid_range = avoid_range

    def reset(self, team: int, n_boats: int, rules: CTFRules,
              rng: np.random.Generator) -> None:
        """Roles are fixed by boat index."""
        k = -(-n_boats // 2) if self.n_attack_given is None else self.n_attack_given
        self.n_attack = int(np.clip(k, 1, max(1, n_boats - 1)))
        self.n = n_boats

    def act(self, obs: TeamObservation) -> tuple[np.ndarray, np.ndarray]:
        """Attackers to the flag and back round the defenders; defenders hold their
        perimeter points and chase (one compiled pass, :func:`_default_act`)."""
        return _default_act(
            obs.own_position, obs.own_max_speed, obs.own_has_flag, obs.enemy_position,
            obs.enemy_tagged, obs.enemy_has_flag, obs.enemy_tag_ready, obs.own_flag,
            obs.enemy_flag, obs.field[0], obs.field[1], obs.scrimmage_x,
            obs.enemy_flag_taken, self.n_attack, float(self.perimeter),
            float(self.avoid_range))


@numba.njit(cache=True)
def _default_act(pos: np.ndarray, max_speed: np.ndarray, has_flag: np.ndarray,
                 e_pos: np.ndarray, e_tagged: np.ndarray, e_has_flag: np.ndarray,
                 e_tag_ready: np.ndarray, own_flag: np.ndarray, enemy_flag: np.ndarray,
                 length: float, width: float, sx: float, enemy_flag_taken: bool,
                 n_attack: int, perimeter: float, avoid_range: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The default team's course (deg) and speed (m/s) of each own boat, (n,) each, from
    a :class:`TeamObservation`'s arrays (own frame, m, deg, m/s).

    * The first ``n_attack`` boats attack: a carrier runs to just back over the line,
      straight across; the others go for the enemy flag, or home to our flag while a
      teammate carries it (pyquaticus' BaseAttacker); each steers 10 m along the pull
      to its goal plus :func:`_repel` (``avoid_range``) and the walls (:func:`_walls`).
    * The others defend: the k-th defender takes our flag's carrier, or else the k-th
      live enemy by distance from our flag (cycling); it chases that enemy on our side
      and otherwise holds the point ``perimeter`` (m) from our flag toward it, slowly
      (0.3 m/s) once within 3 m of its aim.
    """
    n, m = pos.shape[0], e_pos.shape[0]
    k = min(n_attack, n)
    target = np.empty((n, 2))
    speed = max_speed.copy()
    to_goal = np.empty((k, 2))
    home = own_flag if enemy_flag_taken else enemy_flag
    for i in range(k):
        gx, gy = (sx - 12.0, pos[i, 1]) if has_flag[i] else (home[0], home[1])
        to_goal[i, 0], to_goal[i, 1] = gx - pos[i, 0], gy - pos[i, 1]
    pull = _unit(to_goal)
    danger = e_pos[~e_tagged & e_tag_ready & (e_pos[:, 0] >= sx)]
    steer = _unit(pull + _repel(pos[:k], pull, danger, avoid_range))
    target[:k] = pos[:k] + 10.0 * (steer + _walls(pos[:k], length, width))
    if k < n:
        live = np.flatnonzero(~e_tagged)
        if live.size == 0:
            live = np.arange(m)
        gap = np.empty(live.size)
        for q in range(live.size):
            gap[q] = math.hypot(e_pos[live[q], 0] - own_flag[0],
                                e_pos[live[q], 1] - own_flag[1])
        order = live[np.argsort(gap, kind="mergesort")]
        carrier = np.flatnonzero(e_has_flag)
        for q in range(n - k):
            i = k + q
            e = carrier[0] if carrier.size else order[q % order.size]
            if e_pos[e, 0] < sx:
                target[i] = e_pos[e]  # on our side: chase it
            else:  # the perimeter point facing it
                toward = _unit((e_pos[e] - own_flag).reshape(1, 2))[0]
                target[i] = own_flag + perimeter * toward
            if math.hypot(target[i, 0] - pos[i, 0], target[i, 1] - pos[i, 1]) < 3.0:
                speed[i] = 0.3
    course = np.empty(n)
    for i in range(n):
        course[i] = np.mod(math.degrees(math.atan2(target[i, 0] - pos[i, 0],
                                                   target[i, 1] - pos[i, 1])), 360.0)
    return course, speed


@numba.njit(cache=True)
def _repel(own: np.ndarray, pull: np.ndarray, danger: np.ndarray,
           avoid_range: float) -> np.ndarray:
    """The push on runners at ``own`` (k, 2) heading along the unit ``pull`` (k, 2) from
    the enemy defenders at ``danger`` (d, 2), (k, 2).

    Each defender inside ``avoid_range`` (m) pushes away with weight 3 (1 − d / range)²,
    turned 70° toward the runner's goal so that the runner goes round, not back; no
    push at all for a range of 0.
    """
    out = np.zeros_like(own)
    if avoid_range <= 0.0:
        return out
    turn = math.radians(70.0)
    for i in range(own.shape[0]):
        for j in range(danger.shape[0]):
            r0, r1 = own[i, 0] - danger[j, 0], own[i, 1] - danger[j, 1]
            r = math.hypot(r0, r1)
            weight = 3.0 * max((avoid_range - r) / avoid_range, 0.0) ** 2
            a0, a1 = (r0 / r, r1 / r) if r > 1e-9 else (0.0, 0.0)
            # the side of the runner's path the defender is on: turn away from it
            side = np.sign(pull[i, 0] * a1 - pull[i, 1] * a0)
            t = turn * (1.0 if side == 0 else side)
            cos, sin = math.cos(t), math.sin(t)
            out[i, 0] += weight * (cos * a0 - sin * a1)
            out[i, 1] += weight * (sin * a0 + cos * a1)
    return out


@numba.njit(cache=True)
def _walls(own: np.ndarray, length: float, width: float) -> np.ndarray:
    """The walls' push on boats at ``own`` (k, 2) in a length × width field (m): off each
    wall within 8 m, up to 1.5, (k, 2)."""
    margin = 8.0
    out = np.empty_like(own)
    for i in range(own.shape[0]):
        for a, far in ((0, length - margin), (1, width - margin)):
            near_lo = min(max((margin - own[i, a]) / margin, 0.0), 1.0)
            near_hi = min(max((own[i, a] - far) / margin, 0.0), 1.0)
            out[i, a] = 1.5 * (near_lo - near_hi)
    return out


@numba.njit(cache=True)
def _courses(want: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """The course (nautical deg) along each wanted direction (k, 2); the boat's own
    heading (deg) where the direction is 0, (k,)."""
    out = np.empty(want.shape[0])
    for i in range(want.shape[0]):
        if math.hypot(want[i, 0], want[i, 1]) > 1e-9:
            out[i] = np.mod(math.degrees(math.atan2(want[i, 0], want[i, 1])), 360.0)
        else:
            out[i] = heading[i]
    return out


ATTACK, DEFEND, CHASE, CARRY, TAGGED = range(5)
"""The rule-based team's roles: attack, defend, chase the carrier, carry home, tagged."""


class RuleBasedTeam:
    """Role switches on the flag state and threats (see the module docstring).

    The whole decision is one compiled pass over the boats, :func:`_rule_based_act`
    (roles, then one steering rule per role, then the walls).

    Args:
        threat_margin: enemies this far past the line already count as intruders (m).
        avoid_range: attackers steer round enemy defenders inside this range (m).
        guard_radius: a defender with nobody to chase waits this far from the flag
            toward the nearest enemy (m).
        max_defenders: most defenders while our flag is home and no teammate carries
            the enemy's (one more while we lead); None: ⌊n / 2⌋.
        guard_zone: an enemy within this of its own flag (m) is one of its guards; the
            attack counts the guards that can be ready at the flag when the attackers
            get there (:func:`_rush`).
        rush_margin: a guard counts if it can be ready at the flag this long (s) after
            an attacker's arrival.
        commit_range: a rushing attacker this close to the flag (m) goes straight in,
            round no one.
        stage_back: an attacker that waits stands this far behind the line (m), on its
            own side, where it cannot be tagged.
        stage_offset: the waiting attackers' lanes, this far (m) north and south of the
            enemy flag's y.
        home_lanes: points along the line a carrier chooses its run home among (≥ 1).
        home_margin: a carrier takes the nearest of them with this much time (s) to
            spare before an enemy could tag it there (:func:`_home_lane`).
    """

    def __init__(self, *, threat_margin: float = 0.0, avoid_range: float = 30.0,
                 guard_radius: float = 12.0, max_defenders: int | None = None,
                 guard_zone: float = 40.0, rush_margin: float = 2.0,
                 commit_range: float = 20.0, stage_back: float = 6.0,
                 stage_offset: float = 20.0, home_lanes: int = 9,
                 home_margin: float = 8.0) -> None:
        if home_lanes < 1:
            raise ValueError(f"home_lanes must be at least 1, got {home_lanes}")
        for name, v in (("guard_zone", guard_zone), ("rush_margin", rush_margin),
                        ("commit_range", commit_range), ("stage_back", stage_back),
                        ("stage_offset", stage_offset), ("home_margin", home_margin)):
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be finite and ≥ 0, got {v}")
        self.threat_margin = threat_margin
        self.avoid_range = avoid_range
        self.guard_radius = guard_radius
        self.max_defenders = max_defenders
        self.guard_zone = guard_zone
        self.rush_margin = rush_margin
        self.commit_range = commit_range
        self.stage_back = stage_back
        self.stage_offset = stage_offset
        self.home_lanes = home_lanes
        self.home_margin = home_margin

    def reset(self, team: int, n_boats: int, rules: CTFRules,
              rng: np.random.Generator) -> None:
        """Nothing to remember between games."""
        self.rules = rules

    def act(self, obs: TeamObservation) -> tuple[np.ndarray, np.ndarray]:
        """Roles, then one steering rule per role, then the walls."""
        cap = obs.n_own // 2 if self.max_defenders is None else self.max_defenders
        # One more defender while we lead.
        cap += int(obs.own_score > obs.enemy_score)
        r = obs.rules
        return _rule_based_act(
            obs.own_position, obs.own_heading, obs.own_max_speed, obs.own_tagged,
            obs.own_has_flag, obs.own_tag_ready, obs.enemy_position, obs.enemy_heading,
            obs.enemy_speed, obs.enemy_tagged, obs.enemy_has_flag, obs.enemy_tag_ready,
            obs.enemy_cooldown_left, obs.own_flag, obs.enemy_flag, obs.field[0],
            obs.field[1], obs.scrimmage_x, obs.own_flag_taken, obs.enemy_flag_taken, cap,
            float(self.threat_margin), float(self.avoid_range), float(self.guard_radius),
            float(self.guard_zone), float(self.rush_margin), float(self.commit_range),
            float(self.stage_back), float(self.stage_offset), int(self.home_lanes),
            float(self.home_margin), float(r.grab_radius), float(r.tag_radius),
            float(r.untag_radius))


@numba.njit(cache=True)
def _roles(pos: np.ndarray, tagged: np.ndarray, has_flag: np.ndarray,
           tag_ready: np.ndarray, own_flag: np.ndarray, threats: int, cap: int,
           own_flag_taken: bool, enemy_flag_taken: bool) -> np.ndarray:
    """Each own boat's role (:data:`ATTACK` … :data:`TAGGED`), (n,) int.

    Tagged boats are TAGGED, carriers CARRY; of the free boats, nearest our flag first
    (a boat whose tag is not ready counts 40 m farther: a poor defender), all but one
    CHASE while our flag is taken; otherwise one DEFENDs per intruder (``threats``),
    at least one, at most ``cap`` and all but one, every free one while a teammate
    runs home with the enemy flag (hold the fort); the rest ATTACK.
    """
    n = pos.shape[0]
    role = np.full(n, ATTACK)
    for i in range(n):
        if tagged[i]:
            role[i] = TAGGED
        elif has_flag[i]:
            role[i] = CARRY
    free = np.flatnonzero(role == ATTACK)
    if free.size == 0:
        return role
    d_flag = np.empty(free.size)
    for k in range(free.size):
        i = free[k]
        d_flag[k] = (math.hypot(pos[i, 0] - own_flag[0], pos[i, 1] - own_flag[1])
                     + (0.0 if tag_ready[i] else 40.0))
    order = free[np.argsort(d_flag, kind="mergesort")]  # stable: ties in boat order
    if own_flag_taken:
        role[order[:max(1, n - 1)]] = CHASE
        return role
    n_def = max(1, min(threats, cap, n - 1))
    if enemy_flag_taken:
        n_def = order.size
    role[order[:n_def]] = DEFEND
    return role


@numba.njit(cache=True)
def _lead_point(e_pos: np.ndarray, e_vel: np.ndarray, gap: float, v_max: float,
                most: float, line: float) -> tuple[float, float]:
    """Where a chaser ``gap`` (m) from an enemy at ``e_pos`` moving at ``e_vel`` (m/s)
    aims: ahead of it by the time it takes to get there at half of ``v_max`` (m/s), at
    most ``most`` seconds, never past x = ``line`` (m)."""
    lead = min(gap / (2.0 * max(v_max, 0.1)), most)
    return min(e_pos[0] + lead * e_vel[0], line), e_pos[1] + lead * e_vel[1]


@numba.njit(cache=True)
def _rush(pos: np.ndarray, max_speed: np.ndarray, attackers: np.ndarray,
          e_pos: np.ndarray, e_tagged: np.ndarray, e_cooldown_left: np.ndarray,
          e_max_speed: float, enemy_flag: np.ndarray, guard_zone: float,
          rush_margin: float, grab_radius: float, tag_radius: float,
          untag_radius: float) -> np.ndarray:
    """Which of the ``attackers`` (indices into ``pos``) rush the flag now, (k,) bool.

    Each attacker's arrival is the time (s) to within ``grab_radius`` of
    ``enemy_flag`` at its top speed. An enemy guard — untagged within ``guard_zone``
    (m) of its flag, or tagged and on its way to be untagged there — can meet an
    attacker at the flag if it can be within ``tag_radius`` of the grab zone and its
    cooldown full by ``rush_margin`` after that arrival (``e_max_speed``, m/s). Each
    guard tags one attacker and then cools down, so with the attackers in order of
    arrival, the first j rush while fewer than j guards can meet the j-th (the
    largest such j): two attackers go against one ready guard, one alone goes while
    the only guard cools down or is away; otherwise none rushes (they wait,
    :func:`_rule_based_act`).
    """
    k = attackers.size
    go = np.zeros(k, dtype=np.bool_)
    if k == 0:
        return go
    arrive = np.empty(k)
    for q in range(k):
        i = attackers[q]
        d = math.hypot(pos[i, 0] - enemy_flag[0], pos[i, 1] - enemy_flag[1])
        arrive[q] = max(d - grab_radius, 0.0) / max(max_speed[i], 0.1)
    ready_at = np.full(e_pos.shape[0], np.inf)  # when each guard can tag at the flag
    reach = grab_radius + tag_radius
    for e in range(e_pos.shape[0]):
        d = math.hypot(e_pos[e, 0] - enemy_flag[0], e_pos[e, 1] - enemy_flag[1])
        if e_tagged[e]:  # untagged at its flag, right where the attackers go
            there = max(d - untag_radius, 0.0) / max(e_max_speed, 0.1)
        elif d <= guard_zone:
            there = max(d - reach, 0.0) / max(e_max_speed, 0.1)
        else:
            continue
        ready_at[e] = max(there, e_cooldown_left[e])
    order = np.argsort(arrive, kind="mergesort")
    last = 0
    for j in range(1, k + 1):
        t = arrive[order[j - 1]] + rush_margin
        meet = 0
        for e in range(e_pos.shape[0]):
            if ready_at[e] <= t:
                meet += 1
        if meet < j:
            last = j
    for j in range(last):
        go[order[j]] = True
    return go


@numba.njit(cache=True)
def _home_lane(pos: np.ndarray, v: float, e_pos: np.ndarray, e_tagged: np.ndarray,
               e_cooldown_left: np.ndarray, e_max_speed: float, sx: float,
               width: float, lanes: int, tag_radius: float, margin: float
               ) -> tuple[float, float]:
    """The point a carrier at ``pos`` (2,) m, top speed ``v`` (m/s), runs home to.

    ``lanes`` points 12 m back over the line x = ``sx`` (m), evenly over the field's
    ``width`` (m) (one: straight across). For each, the spare time is the least, over
    the untagged enemies, of the time an enemy needs to get within ``tag_radius`` of
    the point, or until its cooldown is full if later, less the carrier's time to the
    line there; the carrier takes the nearest point with ``margin`` (s) to spare, or
    with none the one with the most, the nearer on ties (within 0.5 s). With no
    untagged enemy it runs straight across."""
    if lanes == 1:
        return sx - 12.0, pos[1]
    spare = np.full(lanes, np.inf)
    dist = np.empty(lanes)
    for q in range(lanes):
        y = width * (q + 0.5) / lanes
        dist[q] = math.hypot(pos[0] - sx, pos[1] - y)
        t_me = dist[q] / max(v, 0.1)
        for e in range(e_pos.shape[0]):
            if e_tagged[e]:
                continue
            g = math.hypot(e_pos[e, 0] - sx, e_pos[e, 1] - y)
            t_e = max(max(g - tag_radius, 0.0) / max(e_max_speed, 0.1), e_cooldown_left[e])
            spare[q] = min(spare[q], t_e - t_me)
    if spare[0] == np.inf:  # nobody can tag
        return sx - 12.0, pos[1]
    pick = -1  # the nearest with ``margin`` to spare …
    for q in range(lanes):
        if spare[q] >= margin and (pick < 0 or dist[q] < dist[pick]):
            pick = q
    if pick < 0:  # … else the most spare, the nearer on ties within 0.5 s
        most = spare.max()
        for q in range(lanes):
            if spare[q] >= most - 0.5 and (pick < 0 or dist[q] < dist[pick]):
                pick = q
    return sx - 12.0, width * (pick + 0.5) / lanes


@numba.njit(cache=True)
def _rule_based_act(pos: np.ndarray, heading: np.ndarray, max_speed: np.ndarray,
                    tagged: np.ndarray, has_flag: np.ndarray, tag_ready: np.ndarray,
                    e_pos: np.ndarray, e_heading: np.ndarray, e_speed: np.ndarray,
                    e_tagged: np.ndarray, e_has_flag: np.ndarray, e_tag_ready: np.ndarray,
                    e_cooldown_left: np.ndarray, own_flag: np.ndarray,
                    enemy_flag: np.ndarray, length: float, width: float, sx: float,
                    own_flag_taken: bool, enemy_flag_taken: bool, cap: int,
                    threat_margin: float, avoid_range: float, guard_radius: float,
                    guard_zone: float, rush_margin: float, commit_range: float,
                    stage_back: float, stage_offset: float, home_lanes: int,
                    home_margin: float, grab_radius: float, tag_radius: float,
                    untag_radius: float
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The rule-based team's course (deg) and speed (m/s) of each own boat, (n,) each,
    from a :class:`TeamObservation`'s arrays (own frame, m, deg, m/s, s).

    * roles (:func:`_roles`), intruders being the live enemies on our side or within
      ``threat_margin`` of the line;
    * chasers of our flag's carrier aim ahead of it (:func:`_lead_point`, up to 8 s);
      with no carrier they defend;
    * defenders, in boat order, each take the nearest intruder no earlier one took and
      aim a short lead ahead of it (up to 6 s, never across the line); one left
      without an intruder waits at the guard point ``guard_radius`` from our flag
      toward the nearest live enemy, slowly (0.3 m/s) once within 3 m of it;
    * attackers rush together or wait (:func:`_rush`; the enemies' top speed is taken
      as our fastest boat's): a rushing attacker goes for the flag round the enemies
      able to tag that are not guards (:func:`_repel` within ``avoid_range``), and
      straight in once within ``commit_range`` of it; an attacker that does not rush
      and is still on our side waits on its lane ``stage_back`` behind the line,
      ``stage_offset`` north or south of the enemy flag (the waiting attackers by y,
      south first; a lone one on the lane nearer it), slowly once within 3 m; one
      that does not rush and is already across goes round every enemy able to tag;
    * a carrier runs to the nearest point back over the line with ``home_margin`` to
      spare before an enemy could tag it there, or the one with the most
      (:func:`_home_lane`, ``home_lanes``), round the enemies able to tag within
      ``avoid_range``;
    * everyone adds the walls' push (:func:`_walls`).
    """
    n, m = pos.shape[0], e_pos.shape[0]
    threat = ~e_tagged & (e_pos[:, 0] < sx + threat_margin)
    role = _roles(pos, tagged, has_flag, tag_ready, own_flag, int(threat.sum()), cap,
                  own_flag_taken, enemy_flag_taken)
    e_vel = np.empty((m, 2))
    for e in range(m):
        h = math.radians(e_heading[e])
        e_vel[e, 0], e_vel[e, 1] = math.sin(h) * e_speed[e], math.cos(h) * e_speed[e]
    e_vmax = max_speed.max() if n else 0.0
    want = np.zeros_like(pos)  # the direction each boat wants to go
    speed = max_speed.copy()
    carrier = np.flatnonzero(e_has_flag)
    for i in range(n):
        if role[i] != CHASE:
            continue
        if carrier.size == 0:
            role[i] = DEFEND
            continue
        c = carrier[0]
        gap = math.hypot(pos[i, 0] - e_pos[c, 0], pos[i, 1] - e_pos[c, 1])
        ax, ay = _lead_point(e_pos[c], e_vel[c], gap, max_speed[i], 8.0, sx - 2.0)
        want[i, 0], want[i, 1] = ax - pos[i, 0], ay - pos[i, 1]
    guard = guard_point(e_pos, e_tagged, own_flag, enemy_flag, guard_radius)
    free = threat.copy()
    for i in range(n):
        if role[i] != DEFEND:
            continue
        best, gap = nearest_free(e_pos, free, pos[i, 0], pos[i, 1])
        if best < 0:
            ax, ay = guard[0], guard[1]
            if math.hypot(ax - pos[i, 0], ay - pos[i, 1]) < 3.0:
                speed[i] = 0.3
        else:
            free[best] = False
            ax, ay = _lead_point(e_pos[best], e_vel[best], gap, max_speed[i], 6.0, sx - 2.0)
        want[i, 0], want[i, 1] = ax - pos[i, 0], ay - pos[i, 1]
    can_tag = ~e_tagged & e_tag_ready & (e_pos[:, 0] >= sx)
    is_guard = np.zeros(m, dtype=np.bool_)
    for e in range(m):
        is_guard[e] = math.hypot(e_pos[e, 0] - enemy_flag[0],
                                 e_pos[e, 1] - enemy_flag[1]) <= guard_zone
    attackers = np.flatnonzero(role == ATTACK)
    go = _rush(pos, max_speed, attackers, e_pos, e_tagged, e_cooldown_left, e_vmax,
               enemy_flag, guard_zone, rush_margin, grab_radius, tag_radius, untag_radius)
    here = np.empty(attackers.size, dtype=np.bool_)
    for q in range(attackers.size):
        here[q] = not go[q] and pos[attackers[q], 0] < sx
    waiting = attackers[here]
    by_y = waiting[np.argsort(pos[waiting, 1], kind="mergesort")]  # south first
    for q in range(by_y.size):
        i = by_y[q]
        if waiting.size == 1:
            side = -1.0 if pos[i, 1] < enemy_flag[1] else 1.0
        else:
            side = -1.0 if q < waiting.size / 2 else 1.0
        ax = sx - stage_back
        ay = min(max(enemy_flag[1] + side * stage_offset, 0.0), width)
        want[i, 0], want[i, 1] = ax - pos[i, 0], ay - pos[i, 1]
        if math.hypot(want[i, 0], want[i, 1]) < 3.0:
            speed[i] = 0.3
    for q in range(attackers.size):
        i = attackers[q]
        if here[q]:
            continue
        d = math.hypot(enemy_flag[0] - pos[i, 0], enemy_flag[1] - pos[i, 1])
        if go[q] and d <= commit_range:
            danger = e_pos[:0]  # straight in, round no one
        else:
            danger = e_pos[can_tag & ~is_guard] if go[q] else e_pos[can_tag]
        want[i, 0], want[i, 1] = _round_to(pos[i:i + 1], enemy_flag[0], enemy_flag[1],
                                           danger, avoid_range)
    for i in range(n):
        if role[i] != CARRY:
            continue
        gx, gy = _home_lane(pos[i], max_speed[i], e_pos, e_tagged, e_cooldown_left,
                            e_vmax, sx, width, home_lanes, tag_radius, home_margin)
        want[i, 0], want[i, 1] = _round_to(pos[i:i + 1], gx, gy, e_pos[can_tag],
                                           avoid_range)
    return _courses(_unit(want) + _walls(pos, length, width), heading), speed


@numba.njit(cache=True)
def _round_to(own: np.ndarray, gx: float, gy: float, danger: np.ndarray,
              avoid_range: float) -> tuple[float, float]:
    """The direction a runner at ``own`` (1, 2) m wants toward the goal (gx, gy) (m):
    the unit pull plus :func:`_repel` from the enemies at ``danger`` (d, 2) m."""
    pull = _unit(np.array([[gx - own[0, 0], gy - own[0, 1]]]))
    push = _repel(own, pull, danger, avoid_range)
    return pull[0, 0] + push[0, 0], pull[0, 1] + push[0, 1]


POLICIES: dict[str, Callable[[], TeamPolicy]] = {
    "cbpa": lambda: CBPATeam(),
    "no-nod": lambda: CBPATeam(influence=False),
    "default": DefaultTeam,
    "rule-based": RuleBasedTeam,
}
"""Team policies by name: the CBPA team, its no-NOD ablation and the two opponents."""


def load_factory(spec: str) -> Callable[[], TeamPolicy]:
    """The team factory named by ``spec``, ``module:attribute`` (an outside team).

    ``module`` is imported as Python imports it (it must be on ``sys.path``);
    ``attribute`` may be dotted (``module:Class.make``). The factory is called with no
    arguments and must return a :class:`TeamPolicy`.

    Raises:
        ValueError: a malformed spec, a module that does not import, a missing or
            non-callable attribute (each named).
    """
    module_name, sep, attr = spec.partition(":")
    if not sep or not module_name or not attr:
        raise ValueError(f"an outside team is given as module:factory, got {spec!r}")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"team {spec!r}: cannot import module {module_name!r} ({exc})"
                         ) from None
    factory: object = module
    for part in attr.split("."):
        if not hasattr(factory, part):
            raise ValueError(f"team {spec!r}: module {module_name!r} has no attribute "
                             f"{attr!r}")
        factory = getattr(factory, part)
    if not callable(factory):
        raise ValueError(f"team {spec!r}: {attr!r} is a {type(factory).__name__}, not a "
                         "factory (a callable returning a TeamPolicy)")
    return factory


def make_policy(name: str, params: CBPAParams | None = None) -> TeamPolicy:
    """A fresh policy by name (``cbpa``, ``no-nod``, ``default``, ``rule-based``) or from
    an outside factory ``module:factory`` (:func:`load_factory`).

    Args:
        name: the policy's name or ``module:factory``.
        params: CBPA parameters for ``cbpa`` / ``no-nod`` (defaults otherwise).

    Raises:
        ValueError: an unknown name, a factory that cannot be loaded, or one whose
            product is not a :class:`TeamPolicy` (with ``reset`` and ``act``).
    """
    if name in POLICIES:
        if params is not None and name in ("cbpa", "no-nod"):
            return CBPATeam(params, influence=name == "cbpa")
        return POLICIES[name]()
    if ":" not in name:
        raise ValueError(f"unknown team policy {name!r}; known: {', '.join(POLICIES)}, "
                         "or module:factory for an outside team")
    policy = load_factory(name)()
    if not isinstance(policy, TeamPolicy):
        raise ValueError(f"team {name!r}: the factory returned a {type(policy).__name__}, "
                         "not a TeamPolicy (an object with reset(team, n_boats, rules, rng) "
                         "and act(obs))")
    return policy


def check_policy(name: str) -> None:
    """Refuse (``ValueError``, see :func:`make_policy`) a policy name or outside factory
    that would not give a team; builds one and drops it."""
    make_policy(name)
