"""The CBPA capture-the-flag team (paper §VIII): NOD for attack/defend, IvP for the rest.

Group choice. Each boat holds a two-option opinion (attack, defend) over the team's
comm graph with competitive coupling (γ − δ < 0: dissensus, roles spread). The inputs
follow the paper's heuristic: a common part f_ave sets *how many* boats attack, a
zero-mean part (the direction of f_net) sets *which* ones. For a dissensus network the
number of boats that end up attacking is a step function of f_ave (for three boats,
small f_ave > 0 gives one attacker, small f_ave < 0 two, large |f_ave| all or none);
:func:`attack_count_table` measures that function for the team's size and parameters
by integrating the NOD from rest, and :meth:`CBPATeamLogic.inputs` picks the f_ave whose plateau
gives the wanted count. The wanted count comes from the game state: threats on our
side, our flag taken, the score and the clock.

Individual choice. The option picks a row of A_c:

* attack — ``attack_waypoint`` to the enemy flag, and straight back across the line
  once carrying it, plus ``evade``: CPA collision avoidance against enemy defenders
  that can tag;
* defend — ``intercept``: defenders are assigned to intruders by the Hungarian
  algorithm on distance and heading difference (scipy ``linear_sum_assignment``); the
  nearest defender of an intruder aims a short lead ahead of it and each later one
  further ahead; defenders with nobody to chase ``guard`` (loiter) around the flag;
* always — ``return_home`` for a tagged boat (nothing else runs for it) and
  ``keep_in`` (the field as an op region).

:class:`CBPATeamLogic` is the one place this lives: the ``ctf`` scenario runs it for
our boats on the runtime (:class:`~console.scenarios.ctf.scenario.CTFScenario`), and
:class:`CBPATeam` wraps it as a team policy for the red side (``--red cbpa`` / ``no-nod``).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, fields

import numpy as np
from scipy.optimize import linear_sum_assignment

from console.agents.contacts import Contacts
from console.agents.ivp import Behavior, Helm, HelmContext, IvPDomain
from console.agents.nod import AgentParams, GraphCoupling, NODParams, nod_step
from console.scenarios.config import nod_param, param
from console.scenarios.ctf.behaviors import EnemyAvoid, GoTo, KeepIn
from console.scenarios.ctf.policy import TeamObservation, guard_station
from console.scenarios.ctf.rules import CTFRules, distance

OPTIONS = ("attack", "defend")
ATTACK, DEFEND = 0, 1


@dataclass(frozen=True)
class CBPAParams:
    """Parameters of the CBPA team (NOD, inputs, behaviours).

    The NOD couplings are the authors' onboard attack/defend configuration (d 0.5,
    α 0.25, β −0.3, γ −0.55). Attention is static at 0.7 by default (u* = 0.45 for
    three boats): with the authors' dynamic attention, which saturates at 1.5 here,
    the opinions grow so strong (|z| ≈ 6) that a change of the wanted number of
    attackers no longer moves them within a game; at 0.7 a 1 ↔ 2 attacker switch
    takes about 10 s and a switch to all or none 3–4 s.

    The inputs' gains and the tactics' distances and times are tunable while a game
    runs (the console's Tune tab, ``PUT /api/parameters``); the NOD's are tuned as every
    scenario's are; the behaviours' own (evade, own-side margin) are fixed per game.
    """

    d: float = nod_param("d", 0.5, help="NOD resistance")
    u: float = nod_param("u", 0.7,
                         help="attention (the initial value when dynamic); u* = 0.45 for 3 boats")
    alpha: float = nod_param("alpha", 0.25, help="self-reinforcement α")
    beta: float = nod_param("beta", -0.3, help="self cross-option coupling β")
    gamma: float = nod_param("gamma", -0.55,
                             help="neighbour same-option coupling γ (< 0: dissensus)")
    delta: float = nod_param("delta", 0.0, help="neighbour cross-option coupling δ")
    dynamic_attention: bool = param(False, help="attention follows the Hill dynamics")
    tau_u: float = nod_param("tau_u", 10.0, help="attention time constant")
    u_min: float = nod_param("u_min", 0.5, help="attention floor")
    u_max: float = nod_param("u_max", 1.5, help="attention ceiling")
    comm_range: float = param(160.0, unit="m", min=1.0, max=10_000.0,
                              help="team comm range (paper field runs: 160 m)")
    select_gain: float = param(2.0, tunable=True, unit="1/s", min=0.0, max=10.0,
                               help="gain of the suitability ranking in the inputs (the "
                                    "f_net direction); at 2 it outweighs f_ave's plateaus, "
                                    "so roles follow the ranking within seconds")
    carrier_input: float = param(2.0, tunable=True, unit="1/s", min=0.0, max=10.0,
                                 help="extra attack input of a boat carrying the flag")
    threat_margin: float = param(5.0, tunable=True, unit="m", min=0.0, max=100.0,
                                 help="enemies this far past the line already count as intruders")
    lead_first: float = param(4.0, tunable=True, unit="m", min=0.0, max=50.0,
                              help="lead of the nearest defender ahead of its intruder")
    lead_step: float = param(8.0, tunable=True, unit="m", min=0.0, max=50.0,
                             help="extra lead of each further defender")
    heading_cost: float = param(15.0, tunable=True, unit="m", min=0.0, max=200.0,
                                help="assignment cost of a 180° heading difference")
    guard_radius: float = param(8.0, tunable=True, unit="m", min=1.0, max=50.0,
                                help="distance of the guard station from one's own flag")
    guard_speed: float = param(1.2, tunable=True, unit="m/s", min=0.0, max=5.0, help="loiter speed")
    evade_range: float = param(35.0, unit="m", min=5.0, max=200.0,
                               help="enemy defenders inside this range are avoided")
    evade_cpa: float = param(13.0, unit="m", min=0.0, max=100.0,
                             help="CPA at or below which a course is worthless")
    evade_priority: float = param(150.0, min=0.0, max=1000.0, help="evade weight")
    bait_support: float = param(45.0, tunable=True, unit="m", min=0.0, max=500.0,
                                help="an attacker goes in as bait when a second one is this "
                                     "close to the enemy flag")
    stage_depth: float = param(4.0, tunable=True, unit="m", min=0.0, max=50.0,
                               help="outnumbered attackers wait this far on our side of the line")
    stage_time: float = param(20.0, tunable=True, unit="s", min=0.0, max=600.0,
                              help="longest such wait before trying anyway")
    dash_margin: float = param(2.0, tunable=True, unit="s", min=0.0, max=60.0,
                               help="an attacker stops evading when it wins the race to "
                                    "the flag by this much")
    late_game: float = param(90.0, tunable=True, unit="s", min=0.0, max=600.0,
                             help="in the last this many seconds the score shapes the roles")
    own_side_margin: float = param(8.0, unit="m", min=0.5, max=50.0,
                                   help="defenders turn away from the line within this")
    wave: bool = param(True, tunable=True,
                       help="send a wave at the enemy flag whenever our boats can "
                            "outnumber the enemies able to guard it in time")
    wave_margin: float = param(4.0, tunable=True, unit="s", min=0.0, max=60.0,
                               help="a wave needs its last runner at the flag this much "
                                    "before an extra guard can be there")

    def nod(self, *, influence: bool = True) -> NODParams:
        """The NOD parameters (all couplings 0 for the no-NOD ablation)."""
        k = 1.0 if influence else 0.0
        dyn = {"tau_u": self.tau_u, "u_min": self.u_min, "u_max": self.u_max} if (
            self.dynamic_attention) else {}
        return NODParams(d=self.d, u=self.u, alpha=k * self.alpha, beta=k * self.beta,
                         gamma=k * self.gamma, delta=k * self.delta, **dyn)


def cbpa_params_of(config: object) -> CBPAParams:
    """The :class:`CBPAParams` fields of any config that has them."""
    return CBPAParams(**{f.name: getattr(config, f.name) for f in fields(CBPAParams)})


# -- the NOD ----------------------------------------------------------------------------

def team_nod_step(z: np.ndarray, u: np.ndarray, f: np.ndarray, A: np.ndarray,
                  params: AgentParams, h: float) -> tuple[np.ndarray, np.ndarray]:
    """One RK4 step of h seconds of the team's attack/defend NOD in scalar form.

    z_i = z_i,attack = −z_i,defend and the input b_i = (f_i, −f_i) (paper eq.
    2optionNOD); the team's comm graph A (n, n, 0/1) couples the boats. Goes through the
    one integrator, :func:`console.agents.nod.nod_step`.

    Returns:
        (z, u) after the step.
    """
    Z, u = nod_step(np.column_stack([z, -z]), u, np.column_stack([f, -f]), params,
                    GraphCoupling(A), h)
    return Z[:, 0], u


_FAVE_GRID = np.round(np.arange(-3.0, 3.0001, 0.1), 3)


@functools.lru_cache(maxsize=64)
def attack_count_table(n: int, p: CBPAParams, *, influence: bool = True
                       ) -> tuple[tuple[float, int], ...]:
    """How many of n fully connected boats end up attacking for each common input f_ave.

    Integrates the team's NOD from rest for 40 s with input f_ave + a small ranking
    (the f_net direction) and counts positive opinions. Cached per (n, parameters).

    Returns:
        ((f_ave, attackers), …) over f_ave from −3 to 3 in steps of 0.1 (1/s).
    """
    G = _FAVE_GRID.size
    # All f_ave values at once: G disconnected copies of the team (block-diagonal graph).
    A = np.kron(np.eye(G), np.ones((n, n)) - np.eye(n))
    rank = np.linspace(0.05, -0.05, n) if n > 1 else np.zeros(1)
    f = (_FAVE_GRID[:, None] + rank[None, :]).ravel()
    z = np.zeros(G * n)
    u = np.full(G * n, p.u)
    params = AgentParams.from_nod(p.nod(influence=influence), G * n)
    for _ in range(160):
        z, u = team_nod_step(z, u, f, A, params, 0.25)
    counts = (z > 0).reshape(G, n).sum(axis=1)
    out = [(float(v), int(c)) for v, c in zip(_FAVE_GRID, counts, strict=True)]
    return tuple(out)


def f_ave_for(count: int, table: tuple[tuple[float, int], ...]) -> float:
    """The f_ave at the middle of the widest plateau giving ``count`` attackers.

    A count no f_ave reaches is replaced by the nearest one that some f_ave does.
    """
    counts = np.array([c for _, c in table])
    values = np.array([f for f, _ in table])
    reach = np.unique(counts)
    want = int(reach[np.argmin(np.abs(reach - count))])
    best: tuple[int, float] = (-1, 0.0)
    start = None
    for k in range(len(counts) + 1):
        inside = k < len(counts) and counts[k] == want
        if inside and start is None:
            start = k
        if not inside and start is not None:
            width = k - start
            # Prefer wide plateaus, then the one nearer 0 (the smaller input).
            mid = float(values[(start + k - 1) // 2])
            if width > best[0] or (width == best[0] and abs(mid) < abs(best[1])):
                best = (width, mid)
            start = None
    return best[1]


# -- inputs ----------------------------------------------------------------------------

def _top_speed(obs: TeamObservation) -> float:
    """The speed races are run at: our fastest boat's (at least 0.1 m/s), 2 without boats."""
    return max(float(obs.own_max_speed.max()), 0.1) if obs.n_own else 2.0


def intruders(obs: TeamObservation, margin: float) -> np.ndarray:
    """Untagged enemies on our side or within ``margin`` (m) of the line, or carrying our
    flag, (m,) bool."""
    near = obs.enemy_position[:, 0] < obs.scrimmage_x + margin
    return ~obs.enemy_tagged & (near | obs.enemy_has_flag)


def wanted_attackers(obs: TeamObservation, p: CBPAParams) -> int:
    """How many boats should attack now, from the game state.

    Defenders: one per intruder (at least one, never all but with one boat), one more
    while an enemy carries our flag. In the last ``late_game`` seconds a lead of a
    capture's worth or more pulls everyone home, and trailing sends all but one out.
    """
    n = obs.n_own
    carrying = bool(obs.own_has_flag.any())
    if n == 1:
        return 0 if obs.own_flag_taken and not carrying else 1
    threats = int(intruders(obs, p.threat_margin).sum())
    defenders = max(1, threats) + (1 if obs.own_flag_taken else 0)
    # A boat whose tag is cooling down cannot defend: it attacks instead.
    ready = int((obs.own_tag_ready & ~obs.own_tagged & ~obs.own_has_flag).sum())
    defenders = min(defenders, max(1, ready))
    # Tagged boats are on their way home: they sit in the defend group (lowest
    # suitability) but defend nothing yet, so they do not fill a defender's place.
    tagged = int(obs.own_tagged.sum())
    defenders = min(defenders + tagged, n)
    if defenders == n and tagged < n and not obs.own_flag_taken:
        defenders = n - 1
    if obs.time_left < p.late_game:
        lead = obs.own_score - obs.enemy_score
        if lead >= obs.rules.capture_points and not carrying:
            defenders = n
        elif lead < 0:
            defenders = min(1 + tagged, n - 1)
    return n - defenders


def guard_times(obs: TeamObservation, rules: CTFRules) -> np.ndarray:
    """Seconds until each enemy could tag at its own flag, (m,).

    An enemy guards once it is within tag range of its flag (a tagged one untags
    there) and its tag cooldown is full; it is assumed to move at our top speed.
    """
    travel = np.maximum(distance(obs.enemy_position, obs.enemy_flag) - rules.tag_radius, 0.0)
    return np.maximum(travel / _top_speed(obs), obs.enemy_cooldown_left)


def arrival_times(obs: TeamObservation, rules: CTFRules) -> np.ndarray:
    """Seconds for each own boat to get within grab range of the enemy flag, (n,)."""
    gap = distance(obs.own_position, obs.enemy_flag) - 0.8 * rules.grab_radius
    return np.maximum(gap, 0.0) / np.maximum(obs.own_max_speed, 0.1)


def enemy_reach_time(obs: TeamObservation, rules: CTFRules) -> float:
    """Seconds before any enemy could be within grab range of our flag (s).

    A tagged enemy must first untag at its own flag. Enemies are assumed to move at
    our top speed.
    """
    if obs.n_enemy == 0:
        return np.inf
    direct = distance(obs.enemy_position, obs.own_flag)
    via_home = (distance(obs.enemy_position, obs.enemy_flag)
                + distance(obs.enemy_flag, obs.own_flag) - rules.untag_radius)
    gap = np.where(obs.enemy_tagged, via_home, direct) - rules.grab_radius
    return float(np.maximum(gap, 0.0).min() / _top_speed(obs))


def plan_wave(obs: TeamObservation, rules: CTFRules, p: CBPAParams, *,
              arrive: np.ndarray | None = None, guards: np.ndarray | None = None
              ) -> np.ndarray:
    """The fewest own boats that, sent now, outnumber the enemy's guards in time, (n,) bool.

    A tagger's cooldown restarts when it tags, so k runners beat k − 1 guards: each
    guard stops one runner at most, and the last one grabs. The wave is the k boats
    nearest (in time) to the enemy flag, for the smallest k such that fewer than k
    enemies can guard (:func:`guard_times`) by the time the k-th arrives plus
    ``wave_margin``. Every boat may go only while no enemy threatens our flag;
    otherwise one stays home. Empty when no wave can win the race, or one of ours
    already carries the flag. Everyone free goes when we are behind in the last
    ``late_game`` seconds or no enemy can reach our flag before the end. ``arrive``
    (:func:`arrival_times`) and ``guards`` may be passed in when already computed for
    this observation.
    """
    n = obs.n_own
    wave = np.zeros(n, dtype=bool)
    if not p.wave or obs.enemy_flag_taken:
        return wave
    free = np.flatnonzero(~obs.own_tagged & ~obs.own_has_flag)
    if free.size == 0:
        return wave
    behind_late = obs.time_left < p.late_game and obs.own_score < obs.enemy_score
    if behind_late or obs.time_left < enemy_reach_time(obs, rules):
        # Defending gains nothing: everyone free goes, the first ones as bait.
        wave[free] = True
        return wave
    a = (arrival_times(obs, rules) if arrive is None else arrive)[free]
    order = np.argsort(a, kind="stable")
    ready = np.sort(guard_times(obs, rules) if guards is None else guards)
    stay = 1 if n > 1 and intruders(obs, p.threat_margin).any() else 0
    k = np.arange(1, free.size - stay + 1)
    # k runners win when fewer than k guards are ready by the k-th one's arrival.
    wins = np.searchsorted(ready, a[order[k - 1]] + p.wave_margin, side="right") < k
    if wins.any():
        wave[free[order[: k[np.argmax(wins)]]]] = True
    return wave


def attack_suitability(obs: TeamObservation) -> np.ndarray:
    """Per boat, how well placed it is to attack (higher = attack), (n,) in [0, 1].

    0.6 · how far forward (x / L) + 0.4 if its tag cooldown is running (it cannot
    defend); 0 for a tagged boat (on its way home).
    """
    forward = np.clip(obs.own_position[:, 0] / obs.field[0], 0.0, 1.0)
    return np.where(obs.own_tagged, 0.0, 0.6 * forward + 0.4 * ~obs.own_tag_ready)


# -- behaviours ------------------------------------------------------------------------

class CBPATeamLogic:
    """Inputs and behaviour targets of the CBPA team, from a :class:`TeamObservation`.

    Args:
        params: the team's parameters.
        rules: the game's rules.
    """

    def __init__(self, params: CBPAParams, rules: CTFRules) -> None:
        self.params = params
        self.rules = rules
        table = attack_count_table(rules.team_size, params)
        # f_ave for each wanted number of attackers (the NOD's plateaus, see module doc).
        self.f_ave = np.array([f_ave_for(k, table) for k in range(rules.team_size + 1)])
        self.wave = np.zeros(0, dtype=bool)
        self._race_times: tuple[TeamObservation, np.ndarray, np.ndarray] | None = None
        self._staged_at = np.zeros(0)

    def behaviors(self, field: tuple[float, float]) -> tuple[list[Behavior], np.ndarray]:
        """Fresh behaviours and A_c (options attack, defend) for a field (length, width)."""
        p = self.params
        self.attack = GoTo("attack_waypoint", priority=100.0)
        self.evade = EnemyAvoid(
            "evade", priority=p.evade_priority, pwt_outer_dist=p.evade_range,
            pwt_inner_dist=min(15.0, p.evade_range), min_util_cpa_dist=p.evade_cpa,
            max_util_cpa_dist=p.evade_cpa + 15.0, cpa_horizon_s=10.0)
        self.intercept = GoTo("intercept", priority=100.0)
        self.guard = GoTo("guard", priority=100.0)
        self.home = GoTo("return_home", priority=100.0)
        self.keep_in = KeepIn(field[0], field[1], "keep_in", priority=100.0, margin_m=8.0)
        # A defender over the line is a target and tags nobody: it stays on our side.
        self.own_side = KeepIn(self.rules.scrimmage_x - 1.0, field[1], "own_side",
                               priority=100.0, margin_m=p.own_side_margin)
        bs: list[Behavior] = [self.attack, self.evade, self.intercept, self.guard,
                              self.home, self.keep_in, self.own_side]
        A_c = np.array([[1, 1, 0, 0, 1, 1, 0],
                        [0, 0, 1, 1, 1, 1, 1]])
        return bs, A_c

    def inputs(self, obs: TeamObservation) -> np.ndarray:
        """The attack input f_i of each boat (1/s), (n,); b_i = (f_i, −f_i).

        f_i = f_ave + select_gain · (s_i − mean s) + carrier_input · (carries the flag),
        s = :func:`attack_suitability`. A wave (:func:`plan_wave`) raises the wanted
        count to its size and ranks its boats first, so the NOD sends exactly them.
        """
        p = self.params
        # Race times, shared with configure() for the same observation.
        arrive, guards = arrival_times(obs, self.rules), guard_times(obs, self.rules)
        self._race_times = (obs, arrive, guards)
        self.wave = plan_wave(obs, self.rules, p, arrive=arrive, guards=guards)
        wanted = max(wanted_attackers(obs, p), int(self.wave.sum()))
        s = np.where(self.wave, 2.0, attack_suitability(obs))
        return (self.f_ave[wanted] + p.select_gain * (s - s.mean())
                + p.carrier_input * obs.own_has_flag)

    def configure(self, obs: TeamObservation, option: np.ndarray) -> None:
        """Set every behaviour's targets and masks for this decision (own frame)."""
        n = obs.n_own
        vmax = obs.own_max_speed
        option = np.asarray(option)
        attacking = (option == ATTACK) & ~obs.own_tagged
        defending = (option == DEFEND) & ~obs.own_tagged
        # return home when tagged
        self.home.set_targets(np.broadcast_to(obs.own_flag, (n, 2)), vmax)
        self.home.set_enabled(obs.own_tagged)
        # attack: the enemy flag, or straight back over the line with it
        target = np.broadcast_to(obs.enemy_flag, (n, 2)).copy()
        runners = np.flatnonzero(attacking & ~obs.own_has_flag)
        if runners.size > 1:
            # Attackers converge on the flag from different sides (south to north by
            # y), so that one guard cannot face them all.
            by_y = runners[np.argsort(obs.own_position[runners, 1], kind="stable")]
            spread = 0.8 * self.rules.grab_radius
            target[by_y, 1] += np.linspace(-spread, spread, by_y.size)
        carrying = obs.own_has_flag
        target[carrying, 0] = obs.scrimmage_x - 12.0
        target[carrying, 1] = obs.own_position[carrying, 1]
        self._set_threats(obs, attacking, runners)
        self._stage(obs, runners, target)
        self.attack.set_targets(target, vmax)
        self.attack.set_enabled(attacking)
        self._assign_defenders(obs, defending)

    def _set_threats(self, obs: TeamObservation, attacking: np.ndarray,
                     runners: np.ndarray) -> None:
        """Enemy defenders that could tag an attacker: untagged, ready, on their side.

        ``runners`` are the attackers without the flag (own indices).
        """
        p = self.params
        n, sx = obs.n_own, obs.scrimmage_x
        danger = ~obs.enemy_tagged & obs.enemy_tag_ready & (obs.enemy_position[:, 0] >= sx)
        exposed = attacking & (obs.own_position[:, 0] > sx - 10.0)
        near = distance(obs.own_position[:, None, :], obs.enemy_position[None, :, :])
        # (own boat, enemy) pairs, owners ascending as np.nonzero lists them
        owner, enemy = np.nonzero(exposed[:, None] & danger[None, :] & (near < p.evade_range))
        dash, guards = self._race(obs, runners)
        self.guards = guards
        # Tags score nothing and cost the tagger its cooldown: when the runners
        # outnumber the enemies able to guard the flag in time, the one nearest the
        # flag goes straight in as bait and the others follow through the opening.
        bait = np.zeros(n, dtype=bool)
        if 1 <= guards < runners.size:
            gap = distance(obs.own_position[runners], obs.enemy_flag)
            if np.sort(gap)[1] < p.bait_support:
                bait[runners[np.argmin(gap)]] = True
        if self.wave.shape == (n,):
            dash |= self.wave & attacking
        self.dash, self.bait = dash, bait
        self.evade.set_enabled(exposed & ~bait & ~dash)
        self.evade.set_threats(owner, obs.enemy_position[enemy], obs.enemy_heading[enemy],
                               obs.enemy_speed[enemy])

    def _stage(self, obs: TeamObservation, runners: np.ndarray, target: np.ndarray) -> None:
        """Hold outnumbered runners just on our side of the line, for a while.

        While more enemies could guard the flag in time than we have runners, and none
        of them is bait or wins the race, a runner waits ``stage_depth`` on our side
        of the line (where it can still tag) for up to ``stage_time`` seconds, then
        tries anyway; the wait restarts once it has gone back home or been tagged.
        Changes the attack targets ``target`` (m), (n, 2), in place.
        """
        p = self.params
        n, t, sx = obs.n_own, obs.t, obs.scrimmage_x
        if self._staged_at.shape != (n,):
            self._staged_at = np.full(n, np.nan)  # when each one started waiting (s)
        staged = self._staged_at
        wait = np.zeros(n, dtype=bool)
        if runners.size and self.guards > runners.size:
            wait[runners] = ~self.dash[runners] & ~self.bait[runners]
        x = obs.own_position[:, 0]
        staged[wait & (x > sx - p.stage_depth - 6.0) & np.isnan(staged)] = t
        expired = t - np.where(np.isnan(staged), t, staged) > p.stage_time
        staged[obs.own_tagged | (x < sx - 30.0)] = np.nan
        hold = wait & ~expired
        if hold.any():
            # Spread out along the line: each one draws its own shadow away from the flag.
            W = obs.field[1]
            by_y = runners[np.argsort(obs.own_position[runners, 1], kind="stable")]
            lane = np.zeros(n)
            if by_y.size > 1:
                lane[by_y] = W * np.arange(1, by_y.size + 1) / (by_y.size + 1)
            else:
                lane[by_y] = np.clip(obs.own_position[by_y, 1], 0.15 * W, 0.85 * W)
            target[hold, 0] = sx - p.stage_depth
            target[hold, 1] = lane[hold]

    def _race(self, obs: TeamObservation, runners: np.ndarray) -> tuple[np.ndarray, int]:
        """Which runners (own indices) win the race to the enemy flag, and how many
        enemies guard it.

        An enemy is a tagger at its flag once it has got there (a tagged one untags
        there) and its cooldown has run out. A runner that gets within grab range
        ``dash_margin`` seconds before every such enemy stops evading and goes straight
        in; the enemies that would be there in time for the nearest runner are its
        guards. Returns a dash flag per own boat and the guard count.
        """
        dash = np.zeros(obs.n_own, dtype=bool)
        if runners.size == 0:
            return dash, 0
        cached = self._race_times
        if cached is not None and cached[0] is obs:
            arrive, ready = cached[1], cached[2]
        else:
            arrive, ready = arrival_times(obs, self.rules), guard_times(obs, self.rules)
        reach = arrive[runners]
        m = self.params.dash_margin
        first = ready.min() if ready.size else np.inf
        dash[runners] = reach + m < first
        return dash, int((ready <= reach.min() + m).sum())

    def _assign_defenders(self, obs: TeamObservation, defending: np.ndarray) -> None:
        """Hungarian assignment of defenders to intruders with staggered lead points.

        A defender with no intruder guards: it holds a station ``guard_radius`` from
        the flag toward the nearest live enemy, circling slowly there.
        """
        p = self.params
        n, sx = obs.n_own, obs.scrimmage_x
        d_idx = np.flatnonzero(defending)
        i_idx = np.flatnonzero(intruders(obs, p.threat_margin))
        chasing = np.zeros(n, dtype=bool)
        aim = np.zeros((n, 2))
        if d_idx.size and i_idx.size:
            m = i_idx.size
            rel = obs.enemy_position[i_idx][None, :, :] - obs.own_position[d_idx][:, None, :]
            dist = np.hypot(rel[..., 0], rel[..., 1])  # (defenders, intruders)
            bearing = np.degrees(np.arctan2(rel[..., 0], rel[..., 1]))
            turn = np.abs(np.mod(bearing - obs.own_heading[d_idx][:, None] + 180.0, 360.0)
                          - 180.0)
            # The flag carrier first; then every intruder may take several defenders.
            cost = dist + p.heading_cost * turn / 180.0 - 40.0 * obs.enemy_has_flag[i_idx]
            copies = -(-d_idx.size // m)
            rows, cols = linear_sum_assignment(
                np.concatenate([cost + 25.0 * q for q in range(copies)], axis=1))
            which = cols % m
            for j in np.unique(which):
                mine = rows[which == j]
                mine = mine[np.argsort(dist[mine, j], kind="stable")]
                e = i_idx[j]
                h = np.radians(obs.enemy_heading[e])
                ahead = np.array([np.sin(h), np.cos(h)])
                lead = p.lead_first + np.arange(mine.size) * p.lead_step
                if ahead[0] > 1e-3:
                    # Never lead across the line: a defender over there is a target.
                    room = (sx - 3.0 - obs.enemy_position[e, 0]) / ahead[0]
                    lead = np.maximum(np.minimum(lead, room), 0.0)
                chasing[d_idx[mine]] = True
                aim[d_idx[mine]] = obs.enemy_position[e] + lead[:, None] * ahead
        self.intercept.set_targets(aim, obs.own_max_speed)
        self.intercept.set_enabled(defending & chasing)
        station = guard_station(obs, p.guard_radius)
        slow = distance(obs.own_position, station) < 4.0
        self.guard.set_targets(np.broadcast_to(station, (n, 2)),
                               np.where(slow, 0.3, p.guard_speed))
        self.guard.set_enabled(defending & ~chasing)


# -- the team as a policy -------------------------------------------------------------

class CBPATeam:
    """The CBPA team as a :class:`~console.scenarios.ctf.policy.TeamPolicy`.

    For a team that is not the runtime's agents (the red side of a game): it
    integrates the team's NOD itself between decisions, over the comm graph of boats
    within ``comm_range``, and runs its own helm on the same :class:`CBPATeamLogic`.

    Args:
        params: team parameters.
        influence: False gives the paper's no-NOD ablation (α = β = γ = δ = 0).
        domain: the helm's decision domain (MOOS default 360 × 21).
    """

    def __init__(self, params: CBPAParams | None = None, *, influence: bool = True,
                 domain: IvPDomain | None = None) -> None:
        self.params = params or CBPAParams()
        self.influence = influence
        self.domain = domain or IvPDomain()

    def reset(self, team: int, n_boats: int, rules: CTFRules,
              rng: np.random.Generator) -> None:
        """New game: opinions at small seeded noise, attention at u."""
        self.team = team
        self.logic = CBPATeamLogic(self.params, rules)
        self.nod = AgentParams.from_nod(self.params.nod(influence=self.influence), n_boats)
        behaviors, A_c = self.logic.behaviors((rules.field_length, rules.field_width))
        self.helm = Helm(self.domain, behaviors, A_c)
        self.helm.reset(n_boats)
        z = rng.normal(0.0, 0.01, size=n_boats)
        self.z = z - 0.0
        self.u = np.full(n_boats, self.params.u)
        self.option = (self.z <= 0).astype(np.int64)
        self.f = np.zeros(n_boats)
        self.t_last: float | None = None
        self.contacts = Contacts.empty(n_boats, 2)

    def act(self, obs: TeamObservation) -> tuple[np.ndarray, np.ndarray]:
        """NOD step over the elapsed time, strongest option, helm."""
        self.f = self.logic.inputs(obs)
        h = 0.0 if self.t_last is None else obs.t - self.t_last
        self.t_last = obs.t
        if h > 0:
            # The comm graph: boats within comm_range of each other.
            A = (distance(obs.own_position[:, None, :], obs.own_position[None, :, :])
                 <= self.params.comm_range).astype(float)
            self.z, self.u = team_nod_step(self.z, self.u, self.f, A, self.nod, h)
        # The strongest option, first index on ties; exactly 0 keeps the last choice.
        self.option = np.where(self.z > 0, ATTACK, np.where(self.z < 0, DEFEND, self.option))
        self.logic.configure(obs, self.option)
        # The observation's arrays are the game's: float, finite, one row per boat.
        ctx = HelmContext.unchecked(obs.t, obs.own_position, obs.own_heading, obs.own_speed,
                                    obs.own_max_speed, self.option, self.contacts,
                                    self.domain)
        res = self.helm.decide(ctx)
        return res.course, res.speed


__all__ = [
    "ATTACK",
    "DEFEND",
    "OPTIONS",
    "CBPAParams",
    "CBPATeam",
    "CBPATeamLogic",
    "attack_count_table",
    "cbpa_params_of",
    "f_ave_for",
    "team_nod_step",
    "wanted_attackers",
]
