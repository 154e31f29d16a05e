"""The team-policy interface: what a team sees of the game and what it answers.

Every team — the CBPA team, the shipped opponents and any outside policy — plugs into
the game through :class:`TeamPolicy`. Each decision (4 Hz, like the MOOS helm) the game
hands the policy a :class:`TeamObservation` and the policy returns a desired course
(nautical degrees) and speed (m/s) for each of its own boats.

Observations are in the team's **own frame**: the field is mirrored for red (x → L − x,
course → 360 − course) so that every team sees its own flag on the left, the enemy's on
the right, and x increasing toward the enemy. Courses a policy returns are in that same
frame; the game mirrors them back. A policy is therefore written once and plays either
side.

Example — a team that sends everyone at the enemy flag and back::

    class AllIn:
        def reset(self, team, n_boats, rules, rng):
            pass

        def act(self, obs):
            target = np.where(obs.own_has_flag[:, None], obs.own_flag, obs.enemy_flag)
            d = target - obs.own_position
            course = np.degrees(np.arctan2(d[:, 0], d[:, 1])) % 360
            return course, np.full(obs.n_own, 2.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numba
import numpy as np

from console.scenarios.ctf.rules import BLUE, CTFRules, GameState


@dataclass(frozen=True)
class TeamObservation:
    """The game as one team sees it, in its own frame (own flag on the left).

    Arrays over the team's own boats have n rows, over the enemy's m rows.

    Attributes:
        team: 0 blue, 1 red.
        t: game clock (s).
        time_left: until the game ends (s).
        rules: the game's rules (positions in them are in the world frame).
        field: (length, width) of the field (m).
        scrimmage_x: the scrimmage line in this frame; own side is x < this (m).
        own_flag: own flag home (2,) m; enemy_flag: the enemy's (2,) m.
        own_flag_taken: an enemy carries our flag.
        enemy_flag_taken: one of ours carries theirs.
        own_position, enemy_position: (n, 2) / (m, 2) m.
        own_heading, enemy_heading: nautical degrees in this frame.
        own_speed, enemy_speed: m/s.
        own_tagged, enemy_tagged: tagged (heading home, harmless, immune).
        own_has_flag, enemy_has_flag: carrying the other team's flag.
        own_tag_ready, enemy_tag_ready: tag cooldown is full.
        own_cooldown_left, enemy_cooldown_left: time until the tag cooldown is full (s).
        own_score, enemy_score, own_grabs, enemy_grabs, own_captures, enemy_captures,
        own_tags, enemy_tags: the game's counters.
        own_max_speed: each own boat's top speed (m/s), (n,).
    """

    team: int
    t: float
    time_left: float
    rules: CTFRules
    field: tuple[float, float]
    scrimmage_x: float
    own_flag: np.ndarray
    enemy_flag: np.ndarray
    own_flag_taken: bool
    enemy_flag_taken: bool
    own_position: np.ndarray
    own_heading: np.ndarray
    own_speed: np.ndarray
    own_tagged: np.ndarray
    own_has_flag: np.ndarray
    own_tag_ready: np.ndarray
    own_cooldown_left: np.ndarray
    own_max_speed: np.ndarray
    enemy_position: np.ndarray
    enemy_heading: np.ndarray
    enemy_speed: np.ndarray
    enemy_tagged: np.ndarray
    enemy_has_flag: np.ndarray
    enemy_tag_ready: np.ndarray
    enemy_cooldown_left: np.ndarray
    own_score: int
    enemy_score: int
    own_grabs: int
    enemy_grabs: int
    own_captures: int
    enemy_captures: int
    own_tags: int
    enemy_tags: int

    @property
    def n_own(self) -> int:
        """n."""
        return int(self.own_position.shape[0])

    @property
    def n_enemy(self) -> int:
        """m."""
        return int(self.enemy_position.shape[0])

    @property
    def own_on_own_side(self) -> np.ndarray:
        """Own boats in their own half, (n,) bool."""
        return self.own_position[:, 0] < self.scrimmage_x

    @property
    def enemy_on_own_side(self) -> np.ndarray:
        """Enemy boats in *their* half (where they can tag), (m,) bool."""
        return self.enemy_position[:, 0] >= self.scrimmage_x


@runtime_checkable
class TeamPolicy(Protocol):
    """A team's decision maker (the contract every team implements)."""

    def reset(self, team: int, n_boats: int, rules: CTFRules,
              rng: np.random.Generator) -> None:
        """Start a new game as ``team`` (0 blue, 1 red) with ``n_boats`` boats.

        ``rng`` is the policy's own seeded generator for the whole game.
        """
        ...

    def act(self, obs: TeamObservation) -> tuple[np.ndarray, np.ndarray]:
        """Desired course (deg, own frame) and speed (m/s) of each own boat, each (n,)."""
        ...


def mirror_x(team: int, x: np.ndarray, rules: CTFRules) -> np.ndarray:
    """World x to the team's frame (and back: the map is its own inverse)."""
    return x if team == BLUE else rules.field_length - x


def mirror_course(team: int, course: np.ndarray) -> np.ndarray:
    """World course to the team's frame (and back), degrees in [0, 360)."""
    c = np.asarray(course, dtype=float)
    return c if team == BLUE else np.mod(360.0 - c, 360.0)


def observe(state: GameState, rules: CTFRules, team: int,
            max_speed: np.ndarray) -> TeamObservation:
    """What ``team`` sees of ``state``, in its own frame.

    One compiled call (:func:`_observe_fill`) copies and mirrors the state into a few
    arrays made here; each of the observation's arrays is a contiguous view of one of
    them (own boats first), so the observation holds copies, not views of the live state.

    Args:
        state: the true game state.
        rules: the rules.
        team: 0 blue, 1 red.
        max_speed: top speed of every boat in the game (m/s), (2n,).
    """
    n2 = state.fleet.rows.shape[1]
    n = n2 // 2
    vmax = np.asarray(max_speed, dtype=float)
    if vmax.shape != (n2,) or n2 != 2 * rules.team_size:
        raise ValueError(f"max_speed must be ({2 * rules.team_size},) m/s and the game "
                         f"{2 * rules.team_size} boats, got {vmax.shape} and {n2}")
    pos = np.empty((n2, 2))
    real = np.empty((4, n2))  # heading, speed, cooldown left, top speed
    flag = np.empty((3, n2), dtype=np.bool_)  # tagged, has the flag, tag ready
    homes = np.empty((2, 2))  # own flag, enemy flag
    counts = np.empty(10, dtype=np.int64)
    _observe_fill(int(team), state.fleet.rows, state.cooldown, state.tagged, state.has_flag,
                  vmax, rules.kernel_values[0],
                  state.flag_carrier, state.score, state.grabs, state.captures, state.tags,
                  float(rules.field_length), float(rules.tag_cooldown),
                  pos, real, flag, homes, counts)
    c = counts.tolist()
    obs = object.__new__(TeamObservation)
    # The frozen dataclass's __init__ sets its 33 fields one object.__setattr__ at a
    # time; every field is set here (test_an_observation_sets_every_field_as_its_init).
    obs.__dict__.update(
        team=team, t=state.t, time_left=max(0.0, rules.duration - state.t), rules=rules,
        field=(rules.field_length, rules.field_width),
        scrimmage_x=float(mirror_x(team, rules.scrimmage_x, rules)),
        own_flag=homes[0], enemy_flag=homes[1],
        own_flag_taken=c[8] >= 0, enemy_flag_taken=c[9] >= 0,
        own_position=pos[:n], own_heading=real[0, :n], own_speed=real[1, :n],
        own_tagged=flag[0, :n], own_has_flag=flag[1, :n],
        own_tag_ready=flag[2, :n], own_cooldown_left=real[2, :n], own_max_speed=real[3, :n],
        enemy_position=pos[n:], enemy_heading=real[0, n:], enemy_speed=real[1, n:],
        enemy_tagged=flag[0, n:], enemy_has_flag=flag[1, n:],
        enemy_tag_ready=flag[2, n:], enemy_cooldown_left=real[2, n:],
        own_score=c[0], enemy_score=c[1], own_grabs=c[2], enemy_grabs=c[3],
        own_captures=c[4], enemy_captures=c[5], own_tags=c[6], enemy_tags=c[7],
    )
    return obs


@numba.njit(cache=True)
def _observe_fill(team: int, rows: np.ndarray, cooldown: np.ndarray, tagged: np.ndarray,
                  has_flag: np.ndarray, max_speed: np.ndarray, flags: np.ndarray,
                  carrier: np.ndarray, score: np.ndarray, grabs: np.ndarray,
                  captures: np.ndarray, tags: np.ndarray, length: float,
                  tag_cooldown: float, pos: np.ndarray, real: np.ndarray, flag: np.ndarray,
                  homes: np.ndarray, counts: np.ndarray) -> None:
    """Fill ``team``'s view of a game of 2n boats (blue first), own boats first.

    Reads the fleet's state ``rows`` (x, y, heading, speed first; m, deg, m/s), the
    boats' ``cooldown`` (s), ``tagged``, ``has_flag`` and ``max_speed`` (m/s), each
    (2n,), the flag homes ``flags`` (2, 2) m and the per-team counters, each (2,).
    Fills ``pos`` (2n, 2) m mirrored (x → ``length`` − x for red), ``real`` (4, 2n):
    heading mirrored (360 − course, mod 360), speed, cooldown left
    (``tag_cooldown`` − cooldown, s) and top speed; ``flag`` (3, 2n): tagged, has the
    flag, cooldown full; ``homes`` (2, 2): own flag, enemy flag (m, mirrored); and
    ``counts`` (10,): score, grabs, captures, tags (own, enemy each), then the carriers
    of the own and the enemy flag.
    """
    n2 = rows.shape[1]
    n = n2 // 2
    blue = team == 0
    o, e = team, 1 - team
    for j in range(n2):
        # own boats first: blue's are 0 … n − 1, red's n … 2n − 1
        b = j if blue else (j + n) % n2
        x, hdg = rows[0, b], rows[2, b]
        pos[j, 0] = x if blue else length - x
        pos[j, 1] = rows[1, b]
        real[0, j] = hdg if blue else np.mod(360.0 - hdg, 360.0)
        real[1, j] = rows[3, b]
        real[2, j] = tag_cooldown - cooldown[b]
        real[3, j] = max_speed[b]
        flag[0, j] = tagged[b]
        flag[1, j] = has_flag[b]
        flag[2, j] = cooldown[b] >= tag_cooldown
    for k, t in enumerate((o, e)):
        homes[k, 0] = flags[t, 0] if blue else length - flags[t, 0]
        homes[k, 1] = flags[t, 1]
    for k, arr in enumerate((score, grabs, captures, tags)):
        counts[2 * k], counts[2 * k + 1] = arr[o], arr[e]
    counts[8], counts[9] = carrier[o], carrier[e]


def guard_station(obs: TeamObservation, radius: float) -> np.ndarray:
    """The point ``radius`` (m) from our flag toward the nearest live enemy (toward the
    enemy flag when every enemy is tagged), (2,) m: where a defender with nobody to
    chase waits (:func:`guard_point` on the observation)."""
    return guard_point(obs.enemy_position, obs.enemy_tagged, obs.own_flag, obs.enemy_flag,
                       float(radius))


@numba.njit(cache=True)
def nearest_free(points: np.ndarray, free: np.ndarray, x: float, y: float
                 ) -> tuple[int, float]:
    """The nearest of ``points`` (k, 2) m with ``free`` (k,) set to (x, y) m, and its
    distance (m); (−1, inf) if none is free. Ties go to the lower index."""
    best, near = -1, np.inf
    for i in range(points.shape[0]):
        if free[i]:
            d = math.hypot(points[i, 0] - x, points[i, 1] - y)
            if d < near:
                best, near = i, d
    return best, near


@numba.njit(cache=True)
def guard_point(enemy_position: np.ndarray, enemy_tagged: np.ndarray, own_flag: np.ndarray,
                enemy_flag: np.ndarray, radius: float) -> np.ndarray:
    """The point ``radius`` (m) from ``own_flag`` (2,) toward the nearest untagged enemy
    of ``enemy_position`` (m, 2) (the first on ties; toward ``enemy_flag`` when every
    enemy is tagged), (2,) m."""
    toward = enemy_flag - own_flag
    gap = np.inf
    for e in range(enemy_position.shape[0]):
        if enemy_tagged[e]:
            continue
        g0, g1 = enemy_position[e, 0] - own_flag[0], enemy_position[e, 1] - own_flag[1]
        d = math.hypot(g0, g1)
        if d < gap:
            gap, toward = d, np.array([g0, g1])
    return own_flag + radius * toward / max(math.hypot(toward[0], toward[1]), 1e-9)


def check_action(course: np.ndarray, speed: np.ndarray, n: int,
                 max_speed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A policy's answer as clean (n,) arrays: course wrapped to [0, 360), speed clipped.

    Raises:
        ValueError: wrong shapes or NaN/infinite values (naming which).
    """
    c = np.asarray(course, dtype=float)
    s = np.asarray(speed, dtype=float)
    c = c if c.ndim == 1 else c.reshape(-1)
    s = s if s.ndim == 1 else s.reshape(-1)
    if c.shape != (n,) or s.shape != (n,):
        raise ValueError(f"a policy must return course and speed of shape ({n},), "
                         f"got {c.shape} and {s.shape}")
    if not (np.isfinite(c).all() and np.isfinite(s).all()):
        raise ValueError("a policy returned a NaN or infinite course or speed")
    return np.mod(c, 360.0), np.minimum(np.maximum(s, 0.0), max_speed)
