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

:class:`CBPATeamLogic` is the one place this lives: the fast game loop
(:class:`CBPATeam`) and the console adapter (:class:`CTFScenario`) both call it.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, fields

import numpy as np
from scipy.optimize import linear_sum_assignment

from console.agents.contacts import Contacts
from console.agents.ivp import Behavior, Helm, HelmContext, IvPDomain
from console.agents.nod import NODParams, homogeneous_rate
from console.scenarios.config import param
from console.scenarios.ctf.behaviors import EnemyAvoid, GoTo, KeepIn
from console.scenarios.ctf.policy import TeamObservation
from console.scenarios.ctf.rules import CTFRules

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
    """

    d: float = param(0.5, unit="1/s", min=1e-3, max=100.0, help="NOD resistance")
    u: float = param(0.7, unit="1/s", min=0.0, max=100.0,
                     help="attention (the initial value when dynamic); u* = 0.45 for 3 boats")
    alpha: float = param(0.25, min=0.0, max=10.0, help="self-reinforcement α")
    beta: float = param(-0.3, min=-10.0, max=10.0, help="self cross-option coupling β")
    gamma: float = param(-0.55, min=-10.0, max=10.0,
                         help="neighbour same-option coupling γ (< 0: dissensus)")
    delta: float = param(0.0, min=-10.0, max=10.0, help="neighbour cross-option coupling δ")
    dynamic_attention: bool = param(False, help="attention follows the Hill dynamics")
    tau_u: float = param(10.0, unit="s", min=0.01, max=1000.0, help="attention time constant")
    u_min: float = param(0.5, unit="1/s", min=0.0, max=100.0, help="attention floor")
    u_max: float = param(1.5, unit="1/s", min=0.0, max=100.0, help="attention ceiling")
    comm_range: float = param(160.0, unit="m", min=1.0, max=10_000.0,
                              help="team comm range (paper field runs: 160 m)")
    select_gain: float = param(2.0, unit="1/s", min=0.0, max=10.0,
                               help="gain of the suitability ranking in the inputs (the "
                                    "f_net direction); at 2 it outweighs f_ave's plateaus, "
                                    "so roles follow the ranking within seconds")
    carrier_input: float = param(2.0, unit="1/s", min=0.0, max=10.0,
                                 help="extra attack input of a boat carrying the flag")
    threat_margin: float = param(5.0, unit="m", min=0.0, max=100.0,
                                 help="enemies this far past the line already count as intruders")
    lead_first: float = param(4.0, unit="m", min=0.0, max=50.0,
                              help="lead of the nearest defender ahead of its intruder")
    lead_step: float = param(8.0, unit="m", min=0.0, max=50.0,
                             help="extra lead of each further defender")
    heading_cost: float = param(15.0, unit="m", min=0.0, max=200.0,
                                help="assignment cost of a 180° heading difference")
    guard_radius: float = param(8.0, unit="m", min=1.0, max=50.0,
                                help="distance of the guard station from one's own flag")
    guard_speed: float = param(1.2, unit="m/s", min=0.0, max=5.0, help="loiter speed")
    evade_range: float = param(35.0, unit="m", min=5.0, max=200.0,
                               help="enemy defenders inside this range are avoided")
    evade_cpa: float = param(13.0, unit="m", min=0.0, max=100.0,
                             help="CPA at or below which a course is worthless")
    evade_priority: float = param(150.0, min=0.0, max=1000.0, help="evade weight")
    bait_support: float = param(45.0, unit="m", min=0.0, max=500.0,
                                help="an attacker goes in as bait when a second one is this "
                                     "close to the enemy flag")
    stage_depth: float = param(4.0, unit="m", min=0.0, max=50.0,
                               help="outnumbered attackers wait this far on our side of the line")
    stage_time: float = param(20.0, unit="s", min=0.0, max=600.0,
                              help="longest such wait before trying anyway")
    dash_margin: float = param(2.0, unit="s", min=0.0, max=60.0,
                               help="an attacker stops evading when it wins the race to "
                                    "the flag by this much")
    late_game: float = param(90.0, unit="s", min=0.0, max=600.0,
                             help="in the last this many seconds the score shapes the roles")
    own_side_margin: float = param(8.0, unit="m", min=0.5, max=50.0,
                                   help="defenders turn away from the line within this")
    wave: bool = param(True, help="send a wave at the enemy flag whenever our boats can "
                                  "outnumber the enemies able to guard it in time")
    wave_margin: float = param(4.0, unit="s", min=0.0, max=60.0,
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

def nod_rate(Z: np.ndarray, u: np.ndarray, b: np.ndarray, A: np.ndarray,
             p: NODParams) -> tuple[np.ndarray, np.ndarray]:
    """(Ż, u̇) of the team, the runtime's tick in closed form (dynamic attention).

    Args:
        Z: opinions (n, 2). u: attention (n,) 1/s. b: inputs (n, 2) 1/s.
        A: adjacency (n, n) 0/1 without self loops.
        p: NOD parameters.
    """
    M = A @ Z
    dZ = homogeneous_rate(Z, M, u, b, p.d, p.alpha, p.beta, p.gamma, p.delta)
    if not p.dynamic_attention:
        return dZ, np.zeros_like(u)
    sq = (Z * Z).sum(axis=1)
    y = (sq + A @ sq) / Z.shape[1]
    du = (p.attention_saturation(y) - u) / p.tau
    return dZ, du


def nod_step(Z: np.ndarray, u: np.ndarray, b: np.ndarray, A: np.ndarray, p: NODParams,
             h: float) -> tuple[np.ndarray, np.ndarray]:
    """One RK4 step of length h (s), re-projected onto the sum-zero subspace."""
    k1z, k1u = nod_rate(Z, u, b, A, p)
    k2z, k2u = nod_rate(Z + h / 2 * k1z, u + h / 2 * k1u, b, A, p)
    k3z, k3u = nod_rate(Z + h / 2 * k2z, u + h / 2 * k2u, b, A, p)
    k4z, k4u = nod_rate(Z + h * k3z, u + h * k3u, b, A, p)
    Z = Z + h / 6 * (k1z + 2 * k2z + 2 * k3z + k4z)
    u = u + h / 6 * (k1u + 2 * k2u + 2 * k3u + k4u)
    return Z - Z.mean(axis=1, keepdims=True), np.maximum(u, 0.0)


def scalar_nod_step(z: np.ndarray, u: np.ndarray, f: np.ndarray, A: np.ndarray,
                    p: NODParams, h: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`nod_step` for two options in scalar form, z_i = z_i1 = −z_i2 (RK4, h s).

    With b_i = (f_i, −f_i): ż_i = −d z_i + u_i [S1(α z_i + γ m_i) − S2(β z_i + δ m_i)] + f_i,
    m = A z, and the attention drive y_i = z_i² + Σ_k a_ik z_k² (paper eq. 2optionNOD);
    it equals :func:`nod_step` on (z, −z) to rounding, at a fraction of the cost.
    """
    al, be, ga, de, d, tau = p.alpha, p.beta, p.gamma, p.delta, p.d, p.tau
    if not p.dynamic_attention:
        # Static attention: the same RK4 on z alone (u's increments are all zero).
        def zrate(z: np.ndarray) -> np.ndarray:
            m = A @ z
            return -d * z + u * (np.tanh(al * z + ga * m) - np.tanh(be * z + de * m)) + f

        k1 = zrate(z)
        k2 = zrate(z + h / 2 * k1)
        k3 = zrate(z + h / 2 * k2)
        k4 = zrate(z + h * k3)
        return z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), np.maximum(u, 0.0)
    sat = p.attention_saturation

    def rate(z: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        m = A @ z
        dz = -d * z + u * (np.tanh(al * z + ga * m) - np.tanh(be * z + de * m)) + f
        sq = z * z
        return dz, (sat(sq + A @ sq) - u) / tau

    k1z, k1u = rate(z, u)
    k2z, k2u = rate(z + h / 2 * k1z, u + h / 2 * k1u)
    k3z, k3u = rate(z + h / 2 * k2z, u + h / 2 * k2u)
    k4z, k4u = rate(z + h * k3z, u + h * k3u)
    return (z + h / 6 * (k1z + 2 * k2z + 2 * k3z + k4z),
            np.maximum(u + h / 6 * (k1u + 2 * k2u + 2 * k3u + k4u), 0.0))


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
    nod = p.nod(influence=influence)
    G = _FAVE_GRID.size
    # All f_ave values at once: G disconnected copies of the team (block-diagonal graph).
    A = np.kron(np.eye(G), np.ones((n, n)) - np.eye(n))
    rank = np.linspace(0.05, -0.05, n) if n > 1 else np.zeros(1)
    f = (_FAVE_GRID[:, None] + rank[None, :]).ravel()
    b = np.column_stack([f, -f])
    Z = np.zeros((G * n, 2))
    u = np.full(G * n, p.u)
    for _ in range(160):
        Z, u = nod_step(Z, u, b, A, nod, 0.25)
    counts = (Z[:, 0] > 0).reshape(G, n).sum(axis=1)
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

def intruders(obs: TeamObservation, margin: float) -> np.ndarray:
    """Untagged enemies on our side or within ``margin`` of the line, (m,) bool."""
    near = obs.enemy_position[:, 0] < obs.scrimmage_x + margin
    return ~obs.enemy_tagged & (near | obs.enemy_has_flag)


def wanted_attackers(obs: TeamObservation, p: CBPAParams) -> int:
    """How many boats should attack now, from the game state.

    Defenders: one per intruder (at least one, never all but with one boat), one more
    while an enemy carries our flag. In the last ``late_game`` seconds a lead of a
    capture's worth or more pulls everyone home, and trailing sends all but one out.
    """
    n = obs.n_own
    if n == 1:
        return 0 if obs.own_flag_taken and not obs.own_has_flag.any() else 1
    threats = int(intruders(obs, p.threat_margin).sum())
    defenders = max(1, threats) + (1 if obs.own_flag_taken else 0)
    # A boat whose tag is cooling down cannot defend: it attacks instead.
    ready = int((obs.own_tag_ready & ~obs.own_tagged & ~obs.own_has_flag).sum())
    defenders = min(defenders, max(1, ready))
    # Tagged boats are on their way home: they sit in the defend group (lowest
    # suitability) but defend nothing yet, so they do not fill a defender's place.
    defenders = min(defenders + int(obs.own_tagged.sum()), n)
    if defenders == n and not obs.own_tagged.all() and not obs.own_flag_taken:
        defenders = n - 1
    if obs.time_left < p.late_game:
        lead = obs.own_score - obs.enemy_score
        if lead >= obs.rules.capture_points and not obs.own_has_flag.any():
            defenders = n
        elif lead < 0:
            defenders = max(1 + int(obs.own_tagged.sum()), 1) if n > 1 else 0
            defenders = min(defenders, n - 1)
    return n - defenders


def guard_times(obs: TeamObservation, rules: CTFRules) -> np.ndarray:
    """Seconds until each enemy could tag at its own flag, (m,).

    An enemy guards once it is within tag range of its flag (a tagged one untags
    there) and its tag cooldown is full; it is assumed to move at our top speed.
    """
    v = max(float(obs.own_max_speed.max()), 0.1) if obs.n_own else 2.0
    far = np.hypot(*(obs.enemy_position - obs.enemy_flag).T)
    return np.maximum(np.maximum(far - rules.tag_radius, 0.0) / v, obs.enemy_cooldown_left)


def arrival_times(obs: TeamObservation, rules: CTFRules, idx: np.ndarray) -> np.ndarray:
    """Seconds for own boats ``idx`` to get within grab range of the enemy flag, (k,)."""
    v = np.maximum(obs.own_max_speed[idx], 0.1)
    gap = np.hypot(*(obs.own_position[idx] - obs.enemy_flag).T)
    return np.maximum(gap - 0.8 * rules.grab_radius, 0.0) / v


def enemy_reach_time(obs: TeamObservation, rules: CTFRules) -> float:
    """Seconds before any enemy could be within grab range of our flag (s).

    A tagged enemy must first untag at its own flag. Enemies are assumed to move at
    our top speed.
    """
    if obs.n_enemy == 0:
        return np.inf
    v = max(float(obs.own_max_speed.max()), 0.1) if obs.n_own else 2.0
    direct = np.hypot(*(obs.enemy_position - obs.own_flag).T)
    via_home = (np.hypot(*(obs.enemy_position - obs.enemy_flag).T)
                + float(np.hypot(*(obs.enemy_flag - obs.own_flag))))
    gap = np.where(obs.enemy_tagged, via_home - rules.untag_radius, direct)
    return float(np.maximum(gap - rules.grab_radius, 0.0).min() / v)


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
    already carries the flag. ``arrive`` (all own boats) and ``guards`` may be passed
    in when already computed for this observation.
    """
    n = obs.n_own
    wave = np.zeros(n, dtype=bool)
    if not p.wave or obs.enemy_flag_taken:
        return wave
    free = np.flatnonzero(~obs.own_tagged & ~obs.own_has_flag)
    if free.size == 0:
        return wave
    # No enemy is further than two field diagonals from our flag (a tagged one via its
    # own flag), so enemy_reach_time need not be computed while more time is left.
    v = max(float(obs.own_max_speed.max()), 0.1)
    horizon = 2.0 * float(np.hypot(*obs.field)) / v
    if (obs.time_left < p.late_game and obs.own_score < obs.enemy_score) or (
            obs.time_left < horizon and obs.time_left < enemy_reach_time(obs, rules)):
        # Behind at the end, or no enemy can reach our flag before the end: defending
        # gains nothing, so everyone free goes, the first ones as bait.
        wave[free] = True
        return wave
    a = (arrival_times(obs, rules, free) if arrive is None else arrive[free])
    order = np.argsort(a, kind="stable")
    guards = np.sort(guard_times(obs, rules) if guards is None else guards)
    limit = free.size - (1 if intruders(obs, p.threat_margin).any() and n > 1 else 0)
    for k in range(1, limit + 1):
        t = a[order[k - 1]] + p.wave_margin
        if int(np.searchsorted(guards, t, side="right")) < k:
            wave[free[order[:k]]] = True
            break
    return wave


def attack_suitability(obs: TeamObservation) -> np.ndarray:
    """Per boat, how well placed it is to attack (higher = attack), (n,) in ~[0, 1]."""
    L = obs.field[0]
    ahead = np.minimum(np.maximum(obs.own_position[:, 0] / L, 0.0), 1.0)
    # A boat whose tag cooldown is running cannot defend; a tagged one is on its way home.
    s = 0.6 * ahead + 0.4 * ~obs.own_tag_ready
    return np.where(obs.own_tagged, 0.0, s)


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

        A wave (:func:`plan_wave`) raises the wanted count to its size and ranks its
        boats first, so the NOD sends exactly them.
        """
        p = self.params
        # Race times, shared with configure() for the same observation.
        self._geo = (obs, arrival_times(obs, self.rules, np.arange(obs.n_own)),
                     guard_times(obs, self.rules))
        self.wave = plan_wave(obs, self.rules, p, arrive=self._geo[1], guards=self._geo[2])
        wanted = max(wanted_attackers(obs, p), int(self.wave.sum()))
        f_ave = self.f_ave[wanted]
        s = np.where(self.wave, 2.0, attack_suitability(obs))
        return f_ave + p.select_gain * (s - s.mean()) + p.carrier_input * obs.own_has_flag

    def configure(self, obs: TeamObservation, option: np.ndarray) -> None:
        """Set every behaviour's targets and masks for this decision (own frame)."""
        n = obs.n_own
        pos, tagged = obs.own_position, obs.own_tagged
        vmax = obs.own_max_speed
        attacking = (option == ATTACK) & ~tagged
        defending = (option == DEFEND) & ~tagged
        # return home when tagged
        self.home.set_targets(np.broadcast_to(obs.own_flag, (n, 2)), vmax)
        self.home.set_enabled(tagged)
        # attack: the enemy flag, or straight back over the line with it
        back = np.empty((n, 2))
        back[:, 0] = obs.scrimmage_x - 12.0
        back[:, 1] = pos[:, 1]
        # Attackers converge on the flag from different sides (south to north by y),
        # so that one guard cannot face them all.
        target = np.empty((n, 2))
        target[:] = obs.enemy_flag
        runners = np.flatnonzero(attacking & ~obs.own_has_flag)
        if runners.size > 1:
            by_y = runners[np.argsort(pos[runners, 1], kind="stable")]
            spread = 0.8 * self.rules.grab_radius
            target[by_y, 1] += np.linspace(-spread, spread, by_y.size)
        target = np.where(obs.own_has_flag[:, None], back, target)
        self._set_threats(obs, attacking)
        self._stage(obs, runners, target)
        self.attack.set_targets(target, vmax)
        self.attack.set_enabled(attacking)
        self._assign_defenders(obs, defending)

    def _set_threats(self, obs: TeamObservation, attacking: np.ndarray) -> None:
        """Enemy defenders that could tag an attacker: untagged, ready, on their side."""
        p = self.params
        danger = ~obs.enemy_tagged & obs.enemy_tag_ready & obs.enemy_on_own_side
        exposed = attacking & (obs.own_position[:, 0] > obs.scrimmage_x - 10.0)
        owners, rows = np.nonzero(exposed[:, None] & danger[None, :])
        if owners.size:
            rel = obs.own_position[owners] - obs.enemy_position[rows]
            near = np.hypot(rel[:, 0], rel[:, 1]) < p.evade_range
            owners, rows = owners[near], rows[near]
        runners = np.flatnonzero(attacking & ~obs.own_has_flag)
        self.dash, guards = self._race(obs, runners)
        self.guards = guards
        # Tags score nothing and cost the tagger its cooldown: when the runners
        # outnumber the enemies able to guard the flag in time, the one nearest the
        # flag goes straight in as bait and the others follow through the opening.
        self.bait = np.zeros(obs.n_own, dtype=bool)
        if 1 <= guards < runners.size:
            gap = np.hypot(*(obs.own_position[runners] - obs.enemy_flag).T)
            if np.sort(gap)[1] < p.bait_support:
                self.bait[runners[np.argmin(gap)]] = True
        wave = getattr(self, "wave", np.zeros(obs.n_own, dtype=bool)) & attacking
        self.dash = self.dash | wave
        self.evade.set_enabled(exposed & ~self.bait & ~self.dash)
        self.evade.set_threats(owners, obs.enemy_position[rows], obs.enemy_heading[rows],
                               obs.enemy_speed[rows])

    def _stage(self, obs: TeamObservation, runners: np.ndarray, target: np.ndarray) -> None:
        """Hold outnumbered runners just on our side of the line, for a while.

        While more enemies could guard the flag in time than we have runners, and none
        of them is bait or wins the race, a runner waits ``stage_depth`` on our side
        of the line (where it can still tag) for up to ``stage_time`` seconds, then
        tries anyway; the wait restarts once it has gone back home or been tagged.
        """
        p = self.params
        n = obs.n_own
        if not hasattr(self, "_staged_at") or self._staged_at.shape != (n,):
            self._staged_at = np.full(n, np.nan)
        wait = np.zeros(n, dtype=bool)
        if runners.size and self.guards > runners.size:
            wait[runners] = ~self.dash[runners] & ~self.bait[runners]
        at_line = obs.own_position[:, 0] > obs.scrimmage_x - p.stage_depth - 6.0
        start = wait & at_line & np.isnan(self._staged_at)
        self._staged_at[start] = obs.t
        staged = self._staged_at
        expired = obs.t - np.where(np.isnan(staged), obs.t, staged) > p.stage_time
        deep = obs.own_position[:, 0] < obs.scrimmage_x - 30.0
        self._staged_at[obs.own_tagged | deep] = np.nan
        hold = wait & ~expired
        if hold.any():
            # Spread out along the line: each one draws its own shadow away from the flag.
            W = obs.field[1]
            by_y = runners[np.argsort(obs.own_position[runners, 1], kind="stable")]
            lanes = W * (np.arange(by_y.size) + 1) / (by_y.size + 1) if by_y.size > 1 else (
                np.minimum(np.maximum(obs.own_position[by_y, 1], 0.15 * W), 0.85 * W))
            lane = np.zeros(n)
            lane[by_y] = lanes
            target[hold, 0] = obs.scrimmage_x - p.stage_depth
            target[hold, 1] = lane[hold]

    def _race(self, obs: TeamObservation, runners: np.ndarray) -> tuple[np.ndarray, int]:
        """Which runners win the race to the enemy flag, and how many enemies guard it.

        An enemy is a tagger at its flag once it has got there (a tagged one untags
        there) and its cooldown has run out. A runner that gets within grab range
        ``dash_margin`` seconds before every such enemy stops evading and goes straight
        in; the enemies that would be there in time for the nearest runner are its
        guards.
        """
        dash = np.zeros(obs.n_own, dtype=bool)
        if runners.size == 0:
            return dash, 0
        geo = getattr(self, "_geo", None)
        if geo is not None and geo[0] is obs:
            reach, e_ready = geo[1][runners], geo[2]
        else:
            reach, e_ready = arrival_times(obs, self.rules, runners), guard_times(obs, self.rules)
        m = self.params.dash_margin
        first = float(e_ready.min()) if e_ready.size else np.inf
        dash[runners] = reach + m < first
        guards = int((e_ready <= reach.min() + m).sum())
        return dash, guards

    def _assign_defenders(self, obs: TeamObservation, defending: np.ndarray) -> None:
        """Hungarian assignment of defenders to intruders with staggered lead points.

        A defender with no intruder guards: it holds a station ``guard_radius`` from
        the flag toward the nearest live enemy, circling slowly there.
        """
        p = self.params
        n = obs.n_own
        d_idx = np.flatnonzero(defending)
        i_idx = np.flatnonzero(intruders(obs, p.threat_margin))
        chasing = np.zeros(n, dtype=bool)
        aim = np.zeros((n, 2))
        if d_idx.size and i_idx.size:
            dpos = obs.own_position[d_idx]
            rel = obs.enemy_position[i_idx][None, :, :] - dpos[:, None, :]
            dist = np.hypot(rel[..., 0], rel[..., 1])
            bearing = np.degrees(np.arctan2(rel[..., 0], rel[..., 1]))
            dh = np.abs(np.mod(bearing - obs.own_heading[d_idx, None] + 180.0, 360.0) - 180.0)
            cost = dist + p.heading_cost * dh / 180.0
            # The flag carrier first; then every intruder may take several defenders.
            cost = cost - 40.0 * obs.enemy_has_flag[i_idx][None, :]
            reps = -(-d_idx.size // i_idx.size)
            big = np.concatenate([cost + 25.0 * r for r in range(reps)], axis=1)
            rows, cols = linear_sum_assignment(big)
            which = cols % i_idx.size
            h = np.radians(obs.enemy_heading)
            unit = np.column_stack([np.sin(h), np.cos(h)])
            for j in sorted(set(which.tolist())):
                mine = rows[which == j]
                mine = mine[np.argsort(dist[mine, j], kind="stable")]
                e = i_idx[j]
                for rank, r in enumerate(mine):
                    lead = p.lead_first + rank * p.lead_step
                    # Never lead across the line: a defender over there is a target.
                    if unit[e, 0] > 1e-3:
                        room = (obs.scrimmage_x - 3.0 - obs.enemy_position[e, 0]) / unit[e, 0]
                        lead = max(0.0, min(lead, room))
                    a = d_idx[r]
                    chasing[a] = True
                    aim[a] = obs.enemy_position[e] + lead * unit[e]
        self.intercept.set_targets(aim, obs.own_max_speed)
        self.intercept.set_enabled(defending & chasing)
        # guard station between the flag and the nearest live enemy
        live = np.flatnonzero(~obs.enemy_tagged)
        if live.size:
            gap = obs.enemy_position[live] - obs.own_flag
            toward = gap[np.argmin(np.hypot(gap[:, 0], gap[:, 1]))]
        else:
            toward = obs.enemy_flag - obs.own_flag
        station = obs.own_flag + p.guard_radius * toward / max(float(np.hypot(*toward)), 1e-9)
        near = np.hypot(*(obs.own_position - station).T) < 4.0
        self.guard.set_targets(np.broadcast_to(station, (n, 2)),
                               np.where(near, 0.3, p.guard_speed))
        self.guard.set_enabled(defending & ~chasing)


# -- the fast-loop policy -----------------------------------------------------------------

class CBPATeam:
    """The CBPA team as a :class:`~console.scenarios.ctf.policy.TeamPolicy`.

    Integrates the team's NOD itself (the runtime does it in the console) between
    decisions, over the comm graph of boats within ``comm_range``.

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
        self.nod = self.params.nod(influence=self.influence)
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
            rel = obs.own_position[:, None, :] - obs.own_position[None, :, :]
            A = (np.hypot(rel[..., 0], rel[..., 1]) <= self.params.comm_range).astype(float)
            np.fill_diagonal(A, 0.0)
            self.z, self.u = scalar_nod_step(self.z, self.u, self.f, A, self.nod, h)
        # The strongest option, first index on ties; exactly 0 keeps the last choice.
        self.option = np.where(self.z > 0, ATTACK, np.where(self.z < 0, DEFEND, self.option))
        self.logic.configure(obs, self.option)
        ctx = HelmContext(t=obs.t, position=obs.own_position, heading=obs.own_heading,
                          speed=obs.own_speed, speed_max=obs.own_max_speed,
                          option=self.option, contacts=self.contacts, domain=self.domain)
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
    "nod_step",
    "scalar_nod_step",
    "wanted_attackers",
]
