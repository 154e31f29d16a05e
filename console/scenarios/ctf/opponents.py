"""Opponent teams shipped with the game: ``default`` and ``rule-based``.

Both are plain :class:`~console.scenarios.ctf.policy.TeamPolicy` objects that steer by
geometry (no helm), in the team's own frame (own flag on the left).

* :class:`DefaultTeam` — fixed roles, the 3-boat extension of the default strategy of
  Beason et al. (one attacker, one defender for two boats): ⌈n / 2⌉ boats attack,
  straight to the flag and home with it (``avoid_range`` > 0: round enemy defenders
  able to tag and off the walls, as pyquaticus' ``hard`` BaseAttacker); the rest
  defend, each standing between the flag and one enemy at a fixed perimeter and
  chasing that enemy once it crosses onto our side.
* :class:`RuleBasedTeam` — role switches on the flag state and the threats: everyone
  free chases an enemy carrier; otherwise one defender per intruder (an enemy on our
  side; at least one, at most ⌊n / 2⌋, one more while ahead on score,
  preferring boats whose tag is ready), the rest attack; attackers steer by a potential
  field that goes round enemy defenders able to tag and keeps off the walls; a boat
  whose own flag is safe and whose teammate carries the enemy flag falls back to defend.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable

import numpy as np

from console.agents.behaviors._geometry import velocity
from console.scenarios.ctf.cbpa_team import CBPAParams, CBPATeam
from console.scenarios.ctf.policy import TeamObservation, TeamPolicy, guard_station
from console.scenarios.ctf.rules import CTFRules, distance


def course_to(own: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Nautical bearing (deg) from each own position (n, 2) to its target (n, 2)."""
    d = target - own
    return np.mod(np.degrees(np.arctan2(d[:, 0], d[:, 1])), 360.0)


def _unit(v: np.ndarray) -> np.ndarray:
    """Unit vectors along the last axis of ``v`` (0 where ``v`` is 0)."""
    n = np.hypot(v[..., 0], v[..., 1])[..., None]
    return np.where(n > 1e-9, v / np.maximum(n, 1e-9), 0.0)


def _home_point(obs: TeamObservation, y: np.ndarray) -> np.ndarray:
    """Just back over the line, straight across from ``y``: the capture run's target."""
    p = np.empty((y.shape[0], 2))
    p[:, 0] = obs.scrimmage_x - 12.0
    p[:, 1] = y
    return p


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
        perimeter points and chase."""
        n = obs.n_own
        pos = obs.own_position
        target = np.empty((n, 2))
        speed = obs.own_max_speed.copy()
        att = np.arange(n) < self.n_attack
        # The carrier runs back over the line; the other attackers go home to our flag
        # while it does (pyquaticus' BaseAttacker).
        goal = np.where(obs.own_has_flag[att, None], _home_point(obs, pos[att, 1]),
                        obs.own_flag if obs.enemy_flag_taken else obs.enemy_flag)
        pull = _unit(goal - pos[att])
        steer = _unit(pull + _repel(obs, pos[att], pull, self.avoid_range))
        target[att] = pos[att] + 10.0 * (steer + _walls(obs, pos[att]))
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


def _repel(obs: TeamObservation, own: np.ndarray, pull: np.ndarray,
           avoid_range: float) -> np.ndarray:
    """The push on runners at ``own`` (k, 2) heading along ``pull`` (k, 2) from the enemy
    defenders able to tag (untagged, tag ready, in their half), (k, 2).

    Each defender inside ``avoid_range`` pushes away with weight 3 (1 − d / range)²,
    turned 70° toward the runner's goal so that the runner goes round, not back; no
    push at all for a range of 0.
    """
    if avoid_range <= 0.0:
        return np.zeros_like(own)
    danger = obs.enemy_position[~obs.enemy_tagged & obs.enemy_tag_ready
                                & (obs.enemy_position[:, 0] >= obs.scrimmage_x)]
    rel = own[:, None, :] - danger[None, :, :]  # (k, d, 2)
    weight = 3.0 * np.maximum((avoid_range - np.hypot(rel[..., 0], rel[..., 1]))
                              / avoid_range, 0.0) ** 2
    away = _unit(rel)
    side = np.sign(pull[:, None, 0] * away[..., 1] - pull[:, None, 1] * away[..., 0])
    turn = np.radians(70.0) * np.where(side == 0, 1.0, side)
    cos, sin = np.cos(turn), np.sin(turn)
    rot = np.stack([cos * away[..., 0] - sin * away[..., 1],
                    sin * away[..., 0] + cos * away[..., 1]], axis=-1)
    return (weight[..., None] * rot).sum(axis=1)


def _walls(obs: TeamObservation, own: np.ndarray) -> np.ndarray:
    """The walls' push on boats at ``own`` (k, 2): off each wall within 8 m, up to 1.5."""
    margin = 8.0
    far = np.array(obs.field) - margin
    return 1.5 * (np.clip((margin - own) / margin, 0.0, 1.0)
                  - np.clip((own - far) / margin, 0.0, 1.0))


def _course_of(obs: TeamObservation, want: np.ndarray) -> np.ndarray:
    """The course (deg) along each wanted direction (n, 2); the heading where it is 0."""
    moving = np.hypot(want[:, 0], want[:, 1]) > 1e-9
    return np.where(moving, course_to(np.zeros_like(want), want), obs.own_heading)


ATTACK, DEFEND, CHASE, CARRY, TAGGED = range(5)
"""The rule-based team's roles: attack, defend, chase the carrier, carry home, tagged."""


class RuleBasedTeam:
    """Role switches on the flag state and threats (see the module docstring).

    Args:
        threat_margin: enemies this far past the line already count as intruders (m).
        avoid_range: attackers steer round enemy defenders inside this range (m).
        guard_radius: a defender with nobody to chase waits this far from the flag
            toward the nearest enemy (m).
        max_defenders: most defenders while our flag is home and no teammate carries
            the enemy's (one more while we lead); None: ⌊n / 2⌋.
    """

    def __init__(self, *, threat_margin: float = 0.0, avoid_range: float = 30.0,
                 guard_radius: float = 12.0, max_defenders: int | None = None) -> None:
        self.threat_margin = threat_margin
        self.avoid_range = avoid_range
        self.guard_radius = guard_radius
        self.max_defenders = max_defenders

    def reset(self, team: int, n_boats: int, rules: CTFRules,
              rng: np.random.Generator) -> None:
        """Nothing to remember between games."""
        self.rules = rules

    def _threats(self, obs: TeamObservation) -> np.ndarray:
        """Live enemies on our side or within ``threat_margin`` of the line, (m,) bool."""
        return ~obs.enemy_tagged & (obs.enemy_position[:, 0] < obs.scrimmage_x
                                    + self.threat_margin)

    def _roles(self, obs: TeamObservation) -> np.ndarray:
        """Each own boat's role (:data:`ATTACK` … :data:`TAGGED`), (n,) int."""
        n = obs.n_own
        role = np.where(obs.own_tagged, TAGGED, np.where(obs.own_has_flag, CARRY, ATTACK))
        free = np.flatnonzero(role == ATTACK)
        if free.size == 0:
            return role
        # A boat whose tag is not ready is a poor defender: count it as farther away.
        d_flag = (distance(obs.own_position[free], obs.own_flag)
                  + 40.0 * ~obs.own_tag_ready[free])
        order = free[np.argsort(d_flag, kind="stable")]
        if obs.own_flag_taken:
            role[order[:max(1, n - 1)]] = CHASE
            return role
        # One defender per intruder, at least one, at most half the team (⌊n / 2⌋, as
        # many as attack in the 2-boat entry) — one more while we lead.
        cap = n // 2 if self.max_defenders is None else self.max_defenders
        cap += int(obs.own_score > obs.enemy_score)
        n_def = max(1, min(int(self._threats(obs).sum()), cap, n - 1))
        if obs.enemy_flag_taken:  # a teammate is running home with it: hold the fort
            n_def = order.size
        role[order[:n_def]] = DEFEND
        return role

    def act(self, obs: TeamObservation) -> tuple[np.ndarray, np.ndarray]:
        """Roles, then one steering rule per role, then the walls."""
        pos = obs.own_position
        role = self._roles(obs)
        enemy_velocity = velocity(obs.enemy_heading, obs.enemy_speed)
        want = np.zeros_like(pos)  # the direction each boat wants to go
        speed = obs.own_max_speed.copy()

        # chase the carrier: aim ahead of it by the time it takes to get there
        chase = role == CHASE
        if chase.any() and obs.enemy_has_flag.any():
            c = int(np.argmax(obs.enemy_has_flag))
            lead = np.minimum(distance(pos[chase], obs.enemy_position[c])
                              / (2.0 * np.maximum(obs.own_max_speed[chase], 0.1)), 8.0)
            aim = obs.enemy_position[c] + lead[:, None] * enemy_velocity[c]
            aim[:, 0] = np.minimum(aim[:, 0], obs.scrimmage_x - 2.0)
            want[chase] = aim - pos[chase]
        elif chase.any():
            role[chase] = DEFEND

        # defend: nearest-first greedy pairing with intruders, else guard the flag
        defend = np.flatnonzero(role == DEFEND)
        if defend.size:
            aim, slow = self._defend(obs, defend, enemy_velocity)
            want[defend] = aim - pos[defend]
            speed[defend[slow]] = 0.3

        # attack and carry home: a potential field round dangerous defenders
        run = (role == ATTACK) | (role == CARRY)
        if run.any():
            goal = np.where((role[run] == CARRY)[:, None], _home_point(obs, pos[run, 1]),
                            obs.enemy_flag)
            pull = _unit(goal - pos[run])
            want[run] = pull + _repel(obs, pos[run], pull, self.avoid_range)

        # keep off the walls
        return _course_of(obs, _unit(want) + _walls(obs, pos)), speed

    def _defend(self, obs: TeamObservation, defend: np.ndarray, enemy_velocity: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
        """The defenders' aim points (m), (k, 2), and which of them loiter there slowly.

        Defenders pair nearest-first with the intruders, in boat order: each takes the
        nearest intruder no earlier defender took and aims a short lead ahead of it
        (never across the line); one left without an intruder waits ``guard_radius``
        from the flag toward the nearest live enemy.
        """
        guard = guard_station(obs, self.guard_radius)
        free = self._threats(obs)
        aim = np.empty((defend.size, 2))
        guarding = np.zeros(defend.size, dtype=bool)
        for k, i in enumerate(defend):
            own = obs.own_position[i]
            if not free.any():
                aim[k], guarding[k] = guard, True
                continue
            d = np.where(free, distance(obs.enemy_position, own), np.inf)
            e = int(np.argmin(d))
            free[e] = False
            lead = min(d[e] / (2.0 * max(obs.own_max_speed[i], 0.1)), 6.0)
            aim[k] = obs.enemy_position[e] + lead * enemy_velocity[e]
            aim[k, 0] = min(aim[k, 0], obs.scrimmage_x - 2.0)
        return aim, guarding & (distance(aim, obs.own_position[defend]) < 3.0)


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
