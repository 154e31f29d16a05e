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

import bisect
import functools
import math
from dataclasses import dataclass, fields

import numpy as np
from scipy.optimize import linear_sum_assignment

from console.agents.contacts import Contacts
from console.agents.ivp import Behavior, Helm, HelmContext, IvPDomain
from console.agents.nod import NODParams, homogeneous_rate
from console.scenarios.config import param
from console.scenarios.ctf.behaviors import EnemyAvoid, GoTo, KeepIn
from console.scenarios.ctf.policy import ObservationLists, TeamObservation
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

    The inputs' gains and the tactics' distances and times are tunable while a game
    runs (the console's Tune tab, ``PUT /api/parameters``); the NOD's are tuned as every
    scenario's are; the behaviours' own (evade, own-side margin) are fixed per game.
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


_SMALL_TEAM = 3
"""Teams up to this size step static-attention opinions as lists (:func:`_static_step_lists`)."""


def _static_step_lists(z: list[float], u: list[float], f: list[float], nb: list[list[int]],
                       p: NODParams, h: float) -> tuple[list[float], list[float]]:
    """:func:`scalar_nod_step` with static attention on Python floats, for ≤ 3 boats.

    ``nb[i]`` lists agent i's neighbours (the 1s of row i of A, no self loop). With
    three boats or fewer a row of A z sums two opinions at most, which rounds the
    same in any order, so m_i is A z to the bit; the arithmetic is the array
    expression's, term by term, and the two tanh of all agents are one np.tanh call.
    """
    al, be, ga, de, d = p.alpha, p.beta, p.gamma, p.delta, p.d
    n = len(z)
    md = -d

    def zrate(zz: list[float]) -> list[float]:
        m = [0.0 if not js else zz[js[0]] if len(js) == 1 else zz[js[0]] + zz[js[1]]
             for js in nb]
        t = np.tanh([al * a + ga * b for a, b in zip(zz, m, strict=True)]
                    + [be * a + de * b for a, b in zip(zz, m, strict=True)]).tolist()
        return [md * zz[i] + u[i] * (t[i] - t[n + i]) + f[i] for i in range(n)]

    h2, h6 = h / 2, h / 6
    k1 = zrate(z)
    k2 = zrate([a + h2 * b for a, b in zip(z, k1, strict=True)])
    k3 = zrate([a + h2 * b for a, b in zip(z, k2, strict=True)])
    k4 = zrate([a + h * b for a, b in zip(z, k3, strict=True)])
    z_new = [z[i] + h6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]) for i in range(n)]
    return z_new, [x if x > 0.0 else 0.0 for x in u]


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
#
# A decision reads a team's few boats many times over. The functions below read them
# as Python lists (:attr:`TeamObservation.lists`, made once per observation) and compute with plain
# floats, which for a handful of boats is several times cheaper than numpy's per-call
# cost; distances still come from np.hypot (whose values differ from math.hypot's) in
# one call per batch. They compute what the whole-array expressions in
# tests/test_speed_equivalence.py compute, to the bit: np.maximum(a, b) is written
# ``a if a > b else b`` (the second operand on ties, as numpy picks it), and sorts are
# stable where numpy's were.

def _top_speed(v: ObservationLists) -> float:
    """max(own top speed, 0.1) (m/s), 2 without boats: the speed races are run at."""
    return max(max(v.ovmax), 0.1) if v.ovmax else 2.0


def _intruders(obs: TeamObservation, margin: float) -> list[bool]:
    v = obs.lists
    lim = obs.scrimmage_x + margin
    return [not t and (x < lim or f) for x, t, f in zip(v.ex, v.etag, v.eflag, strict=True)]


def intruders(obs: TeamObservation, margin: float) -> np.ndarray:
    """Untagged enemies on our side or within ``margin`` of the line, (m,) bool."""
    return np.array(_intruders(obs, margin), dtype=bool)


def wanted_attackers(obs: TeamObservation, p: CBPAParams) -> int:
    """How many boats should attack now, from the game state.

    Defenders: one per intruder (at least one, never all but with one boat), one more
    while an enemy carries our flag. In the last ``late_game`` seconds a lead of a
    capture's worth or more pulls everyone home, and trailing sends all but one out.
    """
    n = obs.n_own
    v = obs.lists
    if n == 1:
        return 0 if obs.own_flag_taken and True not in v.oflag else 1
    threats = sum(_intruders(obs, p.threat_margin))
    defenders = max(1, threats) + (1 if obs.own_flag_taken else 0)
    # A boat whose tag is cooling down cannot defend: it attacks instead.
    ready = sum(r and not t and not f for r, t, f in zip(v.oready, v.otag, v.oflag,
                                                       strict=True))
    defenders = min(defenders, max(1, ready))
    # Tagged boats are on their way home: they sit in the defend group (lowest
    # suitability) but defend nothing yet, so they do not fill a defender's place.
    tagged = sum(v.otag)
    defenders = min(defenders + tagged, n)
    if defenders == n and not all(v.otag) and not obs.own_flag_taken:
        defenders = n - 1
    if obs.time_left < p.late_game:
        lead = obs.own_score - obs.enemy_score
        if lead >= obs.rules.capture_points and True not in v.oflag:
            defenders = n
        elif lead < 0:
            defenders = max(1 + tagged, 1) if n > 1 else 0
            defenders = min(defenders, n - 1)
    return n - defenders


def _guard_times(obs: TeamObservation, rules: CTFRules) -> list[float]:
    v = obs.lists
    top = _top_speed(v)
    far = np.hypot([x - v.efx for x in v.ex], [y - v.efy for y in v.ey]).tolist()
    r = rules.tag_radius
    out = []
    for f, c in zip(far, v.ecool, strict=True):
        a = f - r
        a = (a if a > 0.0 else 0.0) / top
        out.append(a if a > c else c)
    return out


def guard_times(obs: TeamObservation, rules: CTFRules) -> np.ndarray:
    """Seconds until each enemy could tag at its own flag, (m,).

    An enemy guards once it is within tag range of its flag (a tagged one untags
    there) and its tag cooldown is full; it is assumed to move at our top speed.
    """
    return np.array(_guard_times(obs, rules), dtype=float)


def _arrival_times(obs: TeamObservation, rules: CTFRules, idx: list[int]) -> list[float]:
    v = obs.lists
    gap = np.hypot([v.ox[i] - v.efx for i in idx], [v.oy[i] - v.efy for i in idx]).tolist()
    c = 0.8 * rules.grab_radius
    out = []
    for i, g in zip(idx, gap, strict=True):
        m = v.ovmax[i]
        a = g - c
        out.append((a if a > 0.0 else 0.0) / (m if m > 0.1 else 0.1))
    return out


def arrival_times(obs: TeamObservation, rules: CTFRules, idx: np.ndarray) -> np.ndarray:
    """Seconds for own boats ``idx`` to get within grab range of the enemy flag, (k,)."""
    return np.array(_arrival_times(obs, rules, np.asarray(idx).tolist()), dtype=float)


def enemy_reach_time(obs: TeamObservation, rules: CTFRules) -> float:
    """Seconds before any enemy could be within grab range of our flag (s).

    A tagged enemy must first untag at its own flag. Enemies are assumed to move at
    our top speed.
    """
    if obs.n_enemy == 0:
        return np.inf
    v = obs.lists
    m = obs.n_enemy
    # one np.hypot: to our flag, to their flag, and their flag to ours
    d = np.hypot([x - v.ofx for x in v.ex] + [x - v.efx for x in v.ex] + [v.efx - v.ofx],
                 [y - v.ofy for y in v.ey] + [y - v.efy for y in v.ey] + [v.efy - v.ofy]
                 ).tolist()
    between = d[-1]
    grab, untag = rules.grab_radius, rules.untag_radius
    best = np.inf
    for k in range(m):
        g = (d[m + k] + between) - untag if v.etag[k] else d[k]
        g -= grab
        g = g if g > 0.0 else 0.0
        best = g if g < best else best
    return float(best / _top_speed(v))


_DIAGONAL: dict[tuple[float, float], float] = {}


def _diagonal(field: tuple[float, float]) -> float:
    """float(np.hypot(*field)) (m), once per field."""
    d = _DIAGONAL.get(field)
    if d is None:
        d = _DIAGONAL[field] = float(np.hypot(*field))
    return d


def _plan_wave(obs: TeamObservation, rules: CTFRules, p: CBPAParams,
               arrive: list[float] | None, guards: list[float] | None) -> list[bool]:
    n = obs.n_own
    wave = [False] * n
    if not p.wave or obs.enemy_flag_taken:
        return wave
    v = obs.lists
    free = [i for i in range(n) if not v.otag[i] and not v.oflag[i]]
    if not free:
        return wave
    # No enemy is further than two field diagonals from our flag (a tagged one via its
    # own flag), so enemy_reach_time need not be computed while more time is left.
    horizon = 2.0 * _diagonal(obs.field) / max(max(v.ovmax), 0.1)
    if (obs.time_left < p.late_game and obs.own_score < obs.enemy_score) or (
            obs.time_left < horizon and obs.time_left < enemy_reach_time(obs, rules)):
        # Behind at the end, or no enemy can reach our flag before the end: defending
        # gains nothing, so everyone free goes, the first ones as bait.
        for i in free:
            wave[i] = True
        return wave
    a = _arrival_times(obs, rules, free) if arrive is None else [arrive[i] for i in free]
    order = sorted(range(len(free)), key=a.__getitem__)  # np.argsort(kind="stable")
    ready = sorted(_guard_times(obs, rules) if guards is None else guards)
    limit = len(free) - (1 if True in _intruders(obs, p.threat_margin) and n > 1 else 0)
    for k in range(1, limit + 1):
        t = a[order[k - 1]] + p.wave_margin
        if bisect.bisect_right(ready, t) < k:  # np.searchsorted(side="right")
            for j in order[:k]:
                wave[free[j]] = True
            break
    return wave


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
    return np.array(_plan_wave(obs, rules, p, None if arrive is None else arrive.tolist(),
                               None if guards is None else guards.tolist()), dtype=bool)


def _suitability(obs: TeamObservation) -> list[float]:
    v = obs.lists
    L = obs.field[0]
    out = []
    for x, r, t in zip(v.ox, v.oready, v.otag, strict=True):
        a = x / L
        a = a if a > 0.0 else 0.0
        a = a if a < 1.0 else 1.0
        # A boat whose tag cooldown is running cannot defend; a tagged one is on its
        # way home.
        out.append(0.0 if t else 0.6 * a + 0.4 * (not r))
    return out


def attack_suitability(obs: TeamObservation) -> np.ndarray:
    """Per boat, how well placed it is to attack (higher = attack), (n,) in ~[0, 1]."""
    return np.array(_suitability(obs), dtype=float)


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
        n = obs.n_own
        # Race times, shared with configure() for the same observation.
        arrive = _arrival_times(obs, self.rules, list(range(n)))
        guards = _guard_times(obs, self.rules)
        self._geo = (obs, arrive, guards)
        wave = _plan_wave(obs, self.rules, p, arrive, guards)
        self.wave = np.array(wave, dtype=bool)
        wanted = max(wanted_attackers(obs, p), sum(wave))
        f_ave = self.f_ave[wanted]
        s = [2.0 if w else x for w, x in zip(wave, _suitability(obs), strict=True)]
        mean = float(np.add.reduce(np.array(s))) / n  # s.mean(), numpy's sum
        g, c = p.select_gain, p.carrier_input
        return np.array([f_ave + g * (x - mean) + c * f
                         for x, f in zip(s, obs.lists.oflag, strict=True)], dtype=float)

    def configure(self, obs: TeamObservation, option: np.ndarray) -> None:
        """Set every behaviour's targets and masks for this decision (own frame)."""
        n = obs.n_own
        v = obs.lists
        vmax = obs.own_max_speed
        opt = np.asarray(option).tolist()
        attacking = [o == ATTACK and not t for o, t in zip(opt, v.otag, strict=True)]
        defending = [o == DEFEND and not t for o, t in zip(opt, v.otag, strict=True)]
        # return home when tagged
        self.home.set_targets(np.array([(v.ofx, v.ofy)] * n).reshape(n, 2), vmax)
        self.home.set_enabled(obs.own_tagged)
        # attack: the enemy flag, or straight back over the line with it
        tx, ty = [v.efx] * n, [v.efy] * n
        runners = [i for i in range(n) if attacking[i] and not v.oflag[i]]
        if len(runners) > 1:
            # Attackers converge on the flag from different sides (south to north by
            # y), so that one guard cannot face them all.
            by_y = sorted(runners, key=v.oy.__getitem__)  # np.argsort(kind="stable")
            spread = 0.8 * self.rules.grab_radius
            for i, d in zip(by_y, np.linspace(-spread, spread, len(by_y)).tolist(),
                            strict=True):
                ty[i] = v.efy + d
        for i in range(n):
            if v.oflag[i]:
                tx[i], ty[i] = obs.scrimmage_x - 12.0, v.oy[i]
        self._set_threats(obs, attacking, runners)
        self._stage(obs, runners, tx, ty)
        self.attack.set_targets(np.array([tx, ty]).T, vmax)
        self.attack.set_enabled(np.array(attacking, dtype=bool))
        self._assign_defenders(obs, defending)

    def _set_threats(self, obs: TeamObservation, attacking: list[bool],
                     runners: list[int]) -> None:
        """Enemy defenders that could tag an attacker: untagged, ready, on their side.

        ``runners`` are the attackers without the flag.
        """
        p = self.params
        v = obs.lists
        n, sx = obs.n_own, obs.scrimmage_x
        danger = [j for j, (t, r, x) in enumerate(zip(v.etag, v.er, v.ex, strict=True))
                  if not t and r and x >= sx]
        exposed = [a and x > sx - 10.0 for a, x in zip(attacking, v.ox, strict=True)]
        # (own boat, enemy) pairs in row-major order, as np.nonzero lists them
        pairs = [(i, j) for i in range(n) if exposed[i] for j in danger]
        if pairs:
            rng = np.hypot([v.ox[i] - v.ex[j] for i, j in pairs],
                           [v.oy[i] - v.ey[j] for i, j in pairs]).tolist()
            pairs = [ij for ij, r in zip(pairs, rng, strict=True) if r < p.evade_range]
        dash, guards = self._race(obs, runners)
        self.guards = guards
        # Tags score nothing and cost the tagger its cooldown: when the runners
        # outnumber the enemies able to guard the flag in time, the one nearest the
        # flag goes straight in as bait and the others follow through the opening.
        bait = [False] * n
        if 1 <= guards < len(runners):
            gap = np.hypot([v.ox[i] - v.efx for i in runners],
                           [v.oy[i] - v.efy for i in runners]).tolist()
            if sorted(gap)[1] < p.bait_support:
                bait[runners[gap.index(min(gap))]] = True  # np.argmin: the first one
        wave = getattr(self, "wave", None)
        if wave is not None and wave.shape == (n,):
            dash = [d or (w and a) for d, w, a in zip(dash, wave.tolist(), attacking,
                                                      strict=True)]
        self.dash = np.array(dash, dtype=bool)
        self.bait = np.array(bait, dtype=bool)
        self.evade.set_enabled(np.array([e and not b and not d for e, b, d in
                                         zip(exposed, bait, dash, strict=True)], dtype=bool))
        self.evade.set_threats(np.array([i for i, _ in pairs], dtype=np.int64),
                               np.array([(v.ex[j], v.ey[j]) for _, j in pairs]),
                               np.array([v.eh[j] for _, j in pairs]),
                               np.array([v.es[j] for _, j in pairs]))

    def _stage(self, obs: TeamObservation, runners: list[int], tx: list[float],
               ty: list[float]) -> None:
        """Hold outnumbered runners just on our side of the line, for a while.

        While more enemies could guard the flag in time than we have runners, and none
        of them is bait or wins the race, a runner waits ``stage_depth`` on our side
        of the line (where it can still tag) for up to ``stage_time`` seconds, then
        tries anyway; the wait restarts once it has gone back home or been tagged.
        Changes the attack targets ``tx``, ``ty`` (m) in place.
        """
        p = self.params
        v = obs.lists
        n, t, sx = obs.n_own, obs.t, obs.scrimmage_x
        if not hasattr(self, "_staged_at") or len(self._staged_at) != n:
            self._staged_at = [math.nan] * n
        staged = self._staged_at
        wait = [False] * n
        if runners and self.guards > len(runners):
            dash, bait = self.dash.tolist(), self.bait.tolist()
            for i in runners:
                wait[i] = not dash[i] and not bait[i]
        line = sx - p.stage_depth - 6.0
        hold = [False] * n
        for i in range(n):
            if wait[i] and v.ox[i] > line and math.isnan(staged[i]):
                staged[i] = t
            expired = t - (t if math.isnan(staged[i]) else staged[i]) > p.stage_time
            if v.otag[i] or v.ox[i] < sx - 30.0:
                staged[i] = math.nan
            hold[i] = wait[i] and not expired
        if True in hold:
            # Spread out along the line: each one draws its own shadow away from the flag.
            W = obs.field[1]
            by_y = sorted(runners, key=v.oy.__getitem__)  # np.argsort(kind="stable")
            k = len(by_y)
            lane = [0.0] * n
            for j, i in enumerate(by_y):
                if k > 1:
                    lane[i] = W * (j + 1) / (k + 1)
                else:
                    y = v.oy[i]
                    y = y if y > 0.15 * W else 0.15 * W
                    lane[i] = y if y < 0.85 * W else 0.85 * W
            for i in range(n):
                if hold[i]:
                    tx[i], ty[i] = sx - p.stage_depth, lane[i]

    def _race(self, obs: TeamObservation, runners: list[int]) -> tuple[list[bool], int]:
        """Which runners (own indices) win the race to the enemy flag, and how many
        enemies guard it.

        An enemy is a tagger at its flag once it has got there (a tagged one untags
        there) and its cooldown has run out. A runner that gets within grab range
        ``dash_margin`` seconds before every such enemy stops evading and goes straight
        in; the enemies that would be there in time for the nearest runner are its
        guards. Returns a dash flag per own boat and the guard count.
        """
        dash = [False] * obs.n_own
        if not runners:
            return dash, 0
        geo = getattr(self, "_geo", None)
        if geo is not None and geo[0] is obs:
            reach, e_ready = [geo[1][i] for i in runners], geo[2]
        else:
            reach = _arrival_times(obs, self.rules, runners)
            e_ready = _guard_times(obs, self.rules)
        m = self.params.dash_margin
        first = min(e_ready) if e_ready else np.inf
        for i, r in zip(runners, reach, strict=True):
            dash[i] = r + m < first
        soon = min(reach) + m
        return dash, sum(e <= soon for e in e_ready)

    def _assign_defenders(self, obs: TeamObservation, defending: list[bool]) -> None:
        """Hungarian assignment of defenders to intruders with staggered lead points.

        A defender with no intruder guards: it holds a station ``guard_radius`` from
        the flag toward the nearest live enemy, circling slowly there.
        """
        p = self.params
        v = obs.lists
        n = obs.n_own
        d_idx = [i for i in range(n) if defending[i]]
        i_idx = [j for j, b in enumerate(_intruders(obs, p.threat_margin)) if b]
        chasing = [False] * n
        aim = [(0.0, 0.0)] * n
        if d_idx and i_idx:
            m = len(i_idx)
            rx = [v.ex[j] - v.ox[a] for a in d_idx for j in i_idx]
            ry = [v.ey[j] - v.oy[a] for a in d_idx for j in i_idx]
            dist = np.hypot(rx, ry).tolist()
            bearing = np.degrees(np.arctan2(rx, ry)).tolist()
            hc = p.heading_cost
            cost = []
            for k, (d, b) in enumerate(zip(dist, bearing, strict=True)):
                dh = abs((b - v.oh[d_idx[k // m]] + 180.0) % 360.0 - 180.0)
                # The flag carrier first; then every intruder may take several defenders.
                cost.append(d + hc * dh / 180.0 - 40.0 * v.eflag[i_idx[k % m]])
            reps = -(-len(d_idx) // m)
            big = np.array([[cost[r * m + j] + 25.0 * q for q in range(reps) for j in range(m)]
                            for r in range(len(d_idx))])
            rows, cols = linear_sum_assignment(big)
            which = [c % m for c in cols.tolist()]
            rows = rows.tolist()
            sx = obs.scrimmage_x
            for j in sorted(set(which)):
                mine = [r for r, w in zip(rows, which, strict=True) if w == j]
                mine.sort(key=lambda r, j=j: dist[r * m + j])  # np.argsort(kind="stable")
                e = i_idx[j]
                h = math.radians(v.eh[e])  # math's sin and cos are numpy's
                ux, uy = math.sin(h), math.cos(h)
                for rank, r in enumerate(mine):
                    lead = p.lead_first + rank * p.lead_step
                    # Never lead across the line: a defender over there is a target.
                    if ux > 1e-3:
                        room = (sx - 3.0 - v.ex[e]) / ux
                        lead = max(0.0, min(lead, room))
                    a = d_idx[r]
                    chasing[a] = True
                    aim[a] = (v.ex[e] + lead * ux, v.ey[e] + lead * uy)
        self.intercept.set_targets(np.array(aim), obs.own_max_speed)
        self.intercept.set_enabled(np.array([d and c for d, c in
                                             zip(defending, chasing, strict=True)], dtype=bool))
        # guard station between the flag and the nearest live enemy
        live = [j for j, t in enumerate(v.etag) if not t]
        if live:
            gx = [v.ex[j] - v.ofx for j in live]
            gy = [v.ey[j] - v.ofy for j in live]
            gap = np.hypot(gx, gy).tolist()
            k = gap.index(min(gap))  # np.argmin: the first one
            toward = (gx[k], gy[k])
        else:
            toward = (v.efx - v.ofx, v.efy - v.ofy)
        size = float(np.hypot(*toward))
        size = size if size > 1e-9 else 1e-9  # max(size, 1e-9): the same value
        r = p.guard_radius
        sx_, sy_ = v.ofx + r * toward[0] / size, v.ofy + r * toward[1] / size
        near = np.hypot([x - sx_ for x in v.ox], [y - sy_ for y in v.oy]).tolist()
        self.guard.set_targets(np.array([(sx_, sy_)] * n).reshape(n, 2),
                               np.array([0.3 if d < 4.0 else p.guard_speed for d in near]))
        self.guard.set_enabled(np.array([d and not c for d, c in
                                         zip(defending, chasing, strict=True)], dtype=bool))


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
        n = obs.n_own
        if h > 0 and n <= _SMALL_TEAM and not self.nod.dynamic_attention:
            # The comm graph as neighbour lists: boats within comm_range of each other.
            v = obs.lists
            pairs = [(i, j) for i in range(n) for j in range(n) if i != j]
            gap = np.hypot([v.ox[i] - v.ox[j] for i, j in pairs],
                           [v.oy[i] - v.oy[j] for i, j in pairs]).tolist()
            nb: list[list[int]] = [[] for _ in range(n)]
            for (i, j), g in zip(pairs, gap, strict=True):
                if g <= self.params.comm_range:
                    nb[i].append(j)
            z, u = _static_step_lists(self.z.tolist(), self.u.tolist(), self.f.tolist(), nb,
                                      self.nod, h)
            self.z, self.u = np.array(z), np.array(u)
        elif h > 0:
            rel = obs.own_position[:, None, :] - obs.own_position[None, :, :]
            A = (np.hypot(rel[..., 0], rel[..., 1]) <= self.params.comm_range).astype(float)
            np.fill_diagonal(A, 0.0)
            self.z, self.u = scalar_nod_step(self.z, self.u, self.f, A, self.nod, h)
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
    "nod_step",
    "scalar_nod_step",
    "wanted_attackers",
]
