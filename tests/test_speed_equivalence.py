"""The fast paths compute what the plain ones do, to the bit.

Each speed-up of the CTF game loop replaced a general numpy expression by a cheaper
one (a loop over a handful of boats, a cached constant, a shortcut of the solver);
these tests pin every such path to a straightforward reference on random and edge
inputs.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment

from console.agents.behaviors import AvoidCollision
from console.agents.behaviors._geometry import cpa_distance_grid, heading_unit
from console.agents.contacts import Contacts
from console.agents.dynamics import MODELS, FleetDynamics, FleetState
from console.agents.ivp import HelmContext, IvPDomain, Objective, solver
from console.agents.ivp.solver import _Term, solve_terms
from console.scenarios.ctf import cbpa_team as team_logic
from console.scenarios.ctf.behaviors import EnemyAvoid, KeepIn, steer_objective
from console.scenarios.ctf.cbpa_team import (
    ATTACK,
    DEFEND,
    CBPAParams,
    CBPATeam,
    CBPATeamLogic,
    scalar_nod_step,
)
from console.scenarios.ctf.game import Game
from console.scenarios.ctf.opponents import (
    _TURN_COS,
    _TURN_EVEN,
    _TURN_SIN,
    RuleBasedTeam,
    _home_point,
    _unit,
)
from console.scenarios.ctf.policy import TeamObservation, observe
from console.scenarios.ctf.rules import (
    BLUE,
    CTFRules,
    GameState,
    StepEvents,
    _Radius,
    apply_rules,
    on_own_side,
    out_of_bounds,
    steer_tagged_home,
)

SETTINGS = settings(max_examples=40, deadline=None, derandomize=True)


# -- dynamics ---------------------------------------------------------------------------
def test_step_unchecked_is_step() -> None:
    rng = np.random.default_rng(7)
    names = sorted(MODELS)
    for trial in range(30):
        n = int(rng.integers(1, 7))
        models = [MODELS[names[int(i)]] for i in rng.integers(len(names), size=n)]
        if trial % 2:
            models = [models[0]] * n
        pos, hdg = rng.uniform(-50, 50, (n, 2)), rng.uniform(0, 360, n)
        bat = rng.choice([1.0, 0.3, 1e-5, 0.0], size=n)
        a, b = FleetState.at(pos, hdg, battery=bat), FleetState.at(pos, hdg, battery=bat)
        dyn = FleetDynamics(models)
        for k in range(60):
            want_h = rng.uniform(-400, 400, n)
            want_v = np.where(rng.random(n) < 0.2, 0.0, rng.uniform(-1, 6, n))
            en = rng.random(n) < 0.8 if k % 3 == 0 else None
            dt = float(rng.choice([0.1, 0.1, 0.37, 2.0]))
            dyn.step(a, want_h, want_v, dt, enabled=en)
            dyn.step_unchecked(b, want_h, want_v, dt, enabled=en)
            for f in dataclasses.fields(FleetState):
                np.testing.assert_array_equal(getattr(a, f.name), getattr(b, f.name))


def test_loop_step_equals_array_step() -> None:
    # A small fleet of one model steps in a per-boat loop; it must be the array update
    # to the bit, signs of zeros included, for every preset and every branch.
    rng = np.random.default_rng(11)
    for name in sorted(MODELS):
        for trial in range(6):
            n = int(rng.integers(1, 7))
            loop, arrays = FleetDynamics([MODELS[name]] * n), FleetDynamics([MODELS[name]] * n)
            assert loop._loop is not None
            arrays._loop = None
            pos, hdg = rng.uniform(-50, 50, (n, 2)), rng.uniform(0, 360, n)
            bat = rng.choice([1.0, 0.3, 1e-5, 0.0], size=n)
            a, b = FleetState.at(pos, hdg, battery=bat), FleetState.at(pos, hdg, battery=bat)
            for k in range(80):
                if k % 5 == 0:
                    want_h = rng.choice([0.0, -0.0, 359.9, rng.uniform(-720, 720)], n)
                    want_v = rng.choice([0.0, -0.0, 0.1, 2.0, 9.0, rng.uniform(-1, 6)], n)
                    en = rng.random(n) < 0.8 if trial % 2 else None
                dt = float(rng.choice([0.1, 0.1, 0.03, 1.7]))
                loop.step_unchecked(a, want_h, want_v, dt, enabled=en)
                arrays.step_unchecked(b, want_h, want_v, dt, enabled=en)
                for f in dataclasses.fields(FleetState):
                    x, y = getattr(a, f.name), getattr(b, f.name)
                    np.testing.assert_array_equal(x, y)
                    np.testing.assert_array_equal(np.signbit(x), np.signbit(y))


# -- rules ------------------------------------------------------------------------------
def _reference_rules(state: GameState, rules: CTFRules, dt: float) -> StepEvents:
    """apply_rules as whole-fleet numpy expressions (the definition the loops follow)."""
    state.t += dt
    np.minimum(state.cooldown + dt, rules.tag_cooldown, out=state.cooldown)
    x, y, team = state.fleet.x, state.fleet.y, state.team
    tagged, has_flag, flags = state.tagged, state.has_flag, rules.flags
    own, out = on_own_side(x, team, rules), out_of_bounds(x, y, rules)

    def drop(boats: np.ndarray) -> None:
        for b in boats[has_flag[boats]]:
            state.flag_carrier[1 - team[b]] = -1
        has_flag[boats] = False

    oob = np.flatnonzero(out & ~tagged)
    drop(oob)
    tagged[oob] = True
    np.add.at(state.oob, team[oob], 1)
    home = flags[team]
    back = tagged & (np.hypot(x - home[:, 0], y - home[:, 1]) < rules.untag_radius) & ~out
    tagged[back] = False
    pairs: list[tuple[int, int]] = []
    a = np.flatnonzero(~tagged & own & ~out & (state.cooldown >= rules.tag_cooldown))
    b = np.flatnonzero(~tagged & ~own)
    dist = np.hypot(x[a, None] - x[None, b], y[a, None] - y[None, b])
    ia, ib = np.nonzero((dist < rules.tag_radius) & (team[a, None] != team[None, b]))
    for k in np.argsort(dist[ia, ib], kind="stable"):
        tagger, target = int(a[ia[k]]), int(b[ib[k]])
        if all(tagger != p and target != q for p, q in pairs):
            pairs.append((tagger, target))
    for tagger, target in pairs:
        drop(np.array([target]))
        tagged[target] = True
        state.cooldown[tagger] = 0.0
        state.tags[team[tagger]] += 1
    enemy = flags[1 - team]
    d_flag = np.hypot(x - enemy[:, 0], y - enemy[:, 1])
    can = (~tagged & ~own & ~out & ~has_flag & (d_flag < rules.grab_radius)
           & (state.flag_carrier[1 - team] < 0))
    grabs = []
    for k in (0, 1):
        cand = np.flatnonzero(can & (team == k))
        if cand.size:
            g = int(cand[np.argmin(d_flag[cand])])
            has_flag[g] = True
            state.flag_carrier[1 - k] = g
            state.grabs[k] += 1
            state.score[k] += rules.grab_points
            grabs.append(g)
    caps = np.flatnonzero(has_flag & own & ~tagged)
    for g in caps:
        state.captures[team[g]] += 1
        state.score[team[g]] += rules.capture_points
    drop(caps)
    state.done = state.t >= rules.duration - 1e-9
    return StepEvents(tuple(int(i) for i in oob), tuple(int(i) for i in np.flatnonzero(back)),
                      tuple(pairs), tuple(grabs), tuple(int(i) for i in caps))


def _on_edge(rng: np.random.Generator, centre: np.ndarray, r: float) -> np.ndarray:
    """A point at distance r from ``centre`` give or take an ulp or so."""
    a = rng.uniform(0, 2 * np.pi)
    return centre + r * (1 + rng.choice([0.0, 2e-16, -2e-16, 1e-13])) * np.array(
        [np.cos(a), np.sin(a)])


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 4), cooldown=st.sampled_from([0.0, 60.0]))
def test_apply_rules_equals_the_vectorised_rules(seed: int, n: int, cooldown: float) -> None:
    rng = np.random.default_rng(seed)
    r = CTFRules(team_size=n, tag_cooldown=cooldown)
    pts: list[np.ndarray] = []
    for _ in range(2 * n):
        kind = rng.integers(4)
        if kind == 0:
            pts.append(_on_edge(rng, r.flags[rng.integers(2)], r.grab_radius))
        elif kind == 1 and pts:
            pts.append(_on_edge(rng, pts[rng.integers(len(pts))], r.tag_radius))
        elif kind == 2:
            pts.append(np.array([rng.choice([0.0, 80.0, 160.0, rng.uniform(-2, 162)]),
                                 rng.choice([0.0, 80.0, rng.uniform(-2, 82)])]))
        else:
            pts.append(rng.uniform([60.0, 20.0], [100.0, 60.0]))
    states = []
    for _ in range(2):
        s = GameState.start(r, np.random.default_rng(0))
        s.fleet = FleetState.at(np.array(pts), np.zeros(2 * n))
        s.tagged[:] = np.random.default_rng(seed + 1).random(2 * n) < 0.3
        s.cooldown[:] = np.random.default_rng(seed + 2).choice([0.0, 59.95, 60.0], 2 * n)
        states.append(s)
    fast, ref = states
    for _ in range(3):
        assert apply_rules(fast, r, 0.1) == _reference_rules(ref, r, 0.1)
        for f in ("tagged", "has_flag", "cooldown", "flag_carrier", "score", "grabs",
                  "captures", "tags", "oob"):
            np.testing.assert_array_equal(getattr(fast, f), getattr(ref, f))
        assert (fast.t, fast.done) == (ref.t, ref.done)
        step = rng.normal(0, 2, (2 * n, 2))
        for s in states:
            s.fleet.x += step[:, 0]
            s.fleet.y += step[:, 1]


def test_radius_test_decides_as_np_hypot() -> None:
    rng = np.random.default_rng(3)
    for r in (10.0, 0.1, 7.3, 0.0, -1.0):
        test = _Radius(r)
        for _ in range(3000):
            a = rng.uniform(0, 2 * np.pi)
            d = abs(r) * (1 + rng.choice([0.0, 1e-16, -1e-16, 3e-16, -3e-16, 1e-10, 0.5]))
            dx, dy = float(d * np.cos(a)), float(d * np.sin(a))
            assert test.within(dx, dy) == bool(np.hypot(dx, dy) < r)
        assert not test.within(np.nan, 0.0)
        assert not test.within(np.inf, 0.0)


# -- observation -----------------------------------------------------------------------
def test_observe_sets_every_field() -> None:
    r = CTFRules(team_size=2)
    st_ = GameState.start(r, np.random.default_rng(1))
    for team in (0, 1):
        obs = observe(st_, r, team, np.full(4, 2.0))
        assert set(obs.__dict__) == {f.name for f in dataclasses.fields(TeamObservation)}
        again = TeamObservation(**obs.__dict__)
        assert repr(again) == repr(obs)
        assert obs.own_flag[0] == (r.blue_flag[0] if team == BLUE else
                                   r.field_length - r.red_flag[0])


# -- helm, solver and behaviours --------------------------------------------------------
@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 6))
def test_solver_without_grid_rows_equals_the_full_grid(seed: int, n: int) -> None:
    # Float utilities (rounding, near-ties): agents without a grid term take the first
    # maximum of course ⊕ speed exactly as if their grid had been built.
    rng = np.random.default_rng(seed)
    domain = IvPDomain(24, 5)
    C, S = domain.shape

    def part(*shape: int) -> np.ndarray:
        u = rng.uniform(0, 100, shape).astype(np.float32)
        u[rng.random(shape) < 0.3] = np.float32(rng.choice([0.0, 50.0, 1e-6]))
        return u

    # A grid term on some agents (at least one; all of them now and then).
    rows = np.flatnonzero(rng.random(n) < 0.5)
    if rows.size == 0:
        rows = np.array([int(rng.integers(n))])
    terms = [_Term(Objective.couple(part(n, C), part(n, S)), None, np.float32(100.0)),
             _Term(Objective.of_course(part(n, C)), None, np.float32(33.3)),
             _Term(Objective.of_grid(part(rows.size, C, S)), rows, np.float32(150.0))]
    speed_max = np.full(n, 2.0)
    got = solve_terms(domain, n, terms, speed_max)
    # The full grid of every agent, built term by term in the solver's order.
    grid = np.zeros((n, C, S), dtype=np.float32)
    ca = terms[0].objective.course * terms[0].weight + terms[1].objective.course * terms[1].weight
    grid[:] = ca[:, :, None] + (terms[0].objective.speed * terms[0].weight)[:, None, :]
    grid[rows] += terms[2].objective.grid * terms[2].weight
    flat = grid.reshape(n, -1).argmax(axis=1)
    np.testing.assert_array_equal(got.course_index * S + got.speed_index, flat)
    np.testing.assert_array_equal(got.utility, grid.reshape(n, -1)[np.arange(n), flat])


def _ctx(pos: np.ndarray) -> HelmContext:
    n = len(pos)
    return HelmContext(t=0.0, position=pos, heading=np.zeros(n), speed=np.zeros(n),
                       speed_max=np.full(n, 2.0), option=np.zeros(n, dtype=np.int64),
                       contacts=Contacts.empty(n), domain=IvPDomain())


def test_keep_in_runs_exactly_where_its_urgency_is_positive() -> None:
    k = KeepIn(160.0, 80.0, margin_m=8.0)
    edge = [0.0, 8.0, 8.0 - 1e-14, 8.0 + 1e-14, 152.0, 160.0, 72.0, 80.0, -3.0, 163.0]
    pos = np.array([(x, y) for x in edge for y in (40.0, *edge)])
    ctx = _ctx(pos)
    agents = np.arange(len(pos))
    np.testing.assert_array_equal(k.active(ctx, agents), k._urgency(pos).max(axis=1) > 0.0)


def test_steer_objective_equals_its_formula() -> None:
    rng = np.random.default_rng(5)
    domain = IvPDomain()
    for _ in range(60):
        k = int(rng.integers(1, 5))
        own, tgt = rng.uniform(0, 100, (k, 2)), rng.uniform(0, 100, (k, 2))
        if rng.random() < 0.5:  # due south (bearing ±180), due north, on the spot
            tgt[0] = own[0] + rng.choice([(0.0, -5.0), (-0.0, -5.0), (0.0, 5.0), (0.0, 0.0)])
        vmax = rng.choice([2.0, 1.5], k)
        speed = rng.choice([0.3, 1.2, 2.0, 5.0, rng.uniform(0, 2)], k)
        obj = steer_objective(domain, own, tgt, speed, vmax)
        d = tgt - own
        bearing = np.degrees(np.arctan2(d[:, 0], d[:, 1]))
        off = np.abs(np.mod(domain.courses[None, :] - bearing[:, None] + 180.0, 360.0) - 180.0)
        want = np.minimum(np.maximum(speed, 0.0), vmax) / np.maximum(vmax, 1e-6)
        frac = np.arange(domain.speed_points) / (domain.speed_points - 1)
        spd = 50.0 * np.maximum(0.0, 1.0 - np.abs(frac[None, :] - want[:, None]))
        np.testing.assert_array_equal(obj.course, ((50.0 / 180.0) * (180.0 - off)).astype(
            np.float32))
        np.testing.assert_array_equal(obj.speed, spd.astype(np.float32))


def _steer_case(rng: np.random.Generator, domain: IvPDomain, k: int
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Own positions, targets, speeds and top speeds of k agents, near-ties included."""
    own, tgt = rng.uniform(0, 100, (k, 2)), rng.uniform(0, 100, (k, 2))
    step = 360.0 / domain.course_points
    for i in range(k):
        kind = rng.integers(5)
        if kind == 0:  # bearing on a grid course, or half-way between two, give or take
            b = np.radians(step * (int(rng.integers(-400, 400)) + rng.choice([0.0, 0.5]))
                           + rng.choice([0.0, 1e-13, -1e-13, 1e-7]))
            tgt[i] = own[i] + 30.0 * np.array([np.sin(b), np.cos(b)])
        elif kind == 1:  # due south (±180), due north, on the spot
            tgt[i] = own[i] + rng.choice([(0.0, -5.0), (-0.0, -5.0), (0.0, 5.0), (0.0, 0.0)])
    vmax = rng.choice([2.0, 1.5, 0.0], k, p=[0.6, 0.3, 0.1])
    speed = rng.choice([0.3, 1.2, 2.0, 5.0, 0.0, rng.uniform(0, 2)], k)
    return own, tgt, speed, vmax


def test_steer_best_points_are_the_solvers() -> None:
    # Agents steering by a steer objective alone take their best points from a few
    # course values; they must be the array solve's points and utilities.
    rng = np.random.default_rng(17)
    for domain in (IvPDomain(), IvPDomain(24, 5), IvPDomain(7, 2), IvPDomain(1, 3)):
        for _ in range(200):
            k = int(rng.integers(1, 5))
            own, tgt, speed, vmax = _steer_case(rng, domain, k)
            obj = steer_objective(domain, own, tgt, speed, vmax)
            w = np.float32(rng.choice([100.0, 150.0, 33.3, 1e-3]))
            plain = Objective.unchecked(course=obj.course, speed=obj.speed)
            want = solver._solve_arrays(domain, k, [_Term(plain, None, w)], vmax)
            fresh = steer_objective(domain, own, tgt, speed, vmax)
            got = fresh.best_points(list(range(k)), w)
            assert got is not None and fresh.__dict__["_course"] is None
            assert [g[0] for g in got] == want.course_index.tolist()
            assert [g[1] for g in got] == want.speed_index.tolist()
            assert [g[2] for g in got] == want.utility.tolist()


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 6))
def test_solve_without_arrays_equals_the_array_solve(seed: int, n: int) -> None:
    # solve_terms answers without arrays when every agent has one steer objective at
    # most: every answer must be the array solve's, with and without other terms,
    # idle agents included.
    rng = np.random.default_rng(seed)
    domain = IvPDomain(36, 6)
    C, S = domain.shape
    terms = []
    # Half the time disjoint groups of agents (some idle), the arrays-free case.
    group = rng.integers(-1, 3, n) if rng.random() < 0.5 else None
    for q in range(int(rng.integers(1, 5))):
        rows = (np.flatnonzero(rng.random(n) < 0.6) if group is None
                else np.flatnonzero(group == q))
        if rows.size == 0:
            continue
        k = rows.size
        kind = 0 if group is not None and rng.random() < 0.8 else rng.integers(4)
        if kind <= 1:
            own, tgt, speed, vmax = _steer_case(rng, domain, k)
            obj: Objective = steer_objective(domain, own, tgt, speed, vmax)
        elif kind == 2:
            obj = Objective.of_course(rng.uniform(0, 100, (k, C)).astype(np.float32))
        else:
            obj = Objective.of_grid(rng.uniform(0, 100, (k, C, S)).astype(np.float32))
        w = (np.float32(rng.choice([100.0, 150.0])) if rng.random() < 0.8
             else rng.uniform(0, 100, k).astype(np.float32))
        terms.append(_Term(obj, None if k == n and rng.random() < 0.5 else rows, w))
    vmax = rng.choice([2.0, 1.5], n)
    got = solve_terms(domain, n, terms, vmax)
    want = solver._solve_arrays(domain, n, terms, vmax)
    for f in dataclasses.fields(want):
        np.testing.assert_array_equal(getattr(got, f.name), getattr(want, f.name))


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_cpa_grid_with_given_course_units_is_the_same(dtype: type) -> None:
    rng = np.random.default_rng(2)
    courses = IvPDomain(36, 5).courses
    p, v = rng.normal(0, 30, (4, 2)), rng.normal(0, 2, (4, 2))
    s = np.linspace(0, 2, 5)[None, :] * np.ones((4, 1))
    a = cpa_distance_grid(p, v, courses, s, 20.0, dtype=dtype)
    b = cpa_distance_grid(p, v, courses, s, 20.0, dtype=dtype,
                          course_units=heading_unit(courses))
    np.testing.assert_array_equal(a, b)


# -- CBPA team logic --------------------------------------------------------------------
# The team logic reads its few boats as Python lists; below are its whole-array
# definitions (the code before the lists), and the tests pinning one to the other.
def _ref_intruders(obs: TeamObservation, margin: float) -> np.ndarray:
    near = obs.enemy_position[:, 0] < obs.scrimmage_x + margin
    return ~obs.enemy_tagged & (near | obs.enemy_has_flag)


def _ref_wanted_attackers(obs: TeamObservation, p: CBPAParams) -> int:
    n = obs.n_own
    if n == 1:
        return 0 if obs.own_flag_taken and not obs.own_has_flag.any() else 1
    threats = int(_ref_intruders(obs, p.threat_margin).sum())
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


def _ref_guard_times(obs: TeamObservation, rules: CTFRules) -> np.ndarray:
    v = max(float(obs.own_max_speed.max()), 0.1) if obs.n_own else 2.0
    far = np.hypot(*(obs.enemy_position - obs.enemy_flag).T)
    return np.maximum(np.maximum(far - rules.tag_radius, 0.0) / v, obs.enemy_cooldown_left)


def _ref_arrival_times(obs: TeamObservation, rules: CTFRules, idx: np.ndarray) -> np.ndarray:
    v = np.maximum(obs.own_max_speed[idx], 0.1)
    gap = np.hypot(*(obs.own_position[idx] - obs.enemy_flag).T)
    return np.maximum(gap - 0.8 * rules.grab_radius, 0.0) / v


def _ref_enemy_reach_time(obs: TeamObservation, rules: CTFRules) -> float:
    if obs.n_enemy == 0:
        return np.inf
    v = max(float(obs.own_max_speed.max()), 0.1) if obs.n_own else 2.0
    direct = np.hypot(*(obs.enemy_position - obs.own_flag).T)
    via_home = (np.hypot(*(obs.enemy_position - obs.enemy_flag).T)
                + float(np.hypot(*(obs.enemy_flag - obs.own_flag))))
    gap = np.where(obs.enemy_tagged, via_home - rules.untag_radius, direct)
    return float(np.maximum(gap - rules.grab_radius, 0.0).min() / v)


def _ref_plan_wave(obs: TeamObservation, rules: CTFRules, p: CBPAParams, *,
              arrive: np.ndarray | None = None, guards: np.ndarray | None = None
              ) -> np.ndarray:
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
            obs.time_left < horizon and obs.time_left < _ref_enemy_reach_time(obs, rules)):
        # Behind at the end, or no enemy can reach our flag before the end: defending
        # gains nothing, so everyone free goes, the first ones as bait.
        wave[free] = True
        return wave
    a = (_ref_arrival_times(obs, rules, free) if arrive is None else arrive[free])
    order = np.argsort(a, kind="stable")
    guards = np.sort(_ref_guard_times(obs, rules) if guards is None else guards)
    limit = free.size - (1 if _ref_intruders(obs, p.threat_margin).any() and n > 1 else 0)
    for k in range(1, limit + 1):
        t = a[order[k - 1]] + p.wave_margin
        if int(np.searchsorted(guards, t, side="right")) < k:
            wave[free[order[:k]]] = True
            break
    return wave


def _ref_attack_suitability(obs: TeamObservation) -> np.ndarray:
    L = obs.field[0]
    ahead = np.minimum(np.maximum(obs.own_position[:, 0] / L, 0.0), 1.0)
    # A boat whose tag cooldown is running cannot defend; a tagged one is on its way home.
    s = 0.6 * ahead + 0.4 * ~obs.own_tag_ready
    return np.where(obs.own_tagged, 0.0, s)




class _RefLogic(CBPATeamLogic):
    """CBPATeamLogic's decisions as whole-array expressions."""

    def inputs(self, obs: TeamObservation) -> np.ndarray:
        p = self.params
        # Race times, shared with configure() for the same observation.
        self._geo = (obs, _ref_arrival_times(obs, self.rules, np.arange(obs.n_own)),
                     _ref_guard_times(obs, self.rules))
        self.wave = _ref_plan_wave(obs, self.rules, p, arrive=self._geo[1], guards=self._geo[2])
        wanted = max(_ref_wanted_attackers(obs, p), int(self.wave.sum()))
        f_ave = self.f_ave[wanted]
        s = np.where(self.wave, 2.0, _ref_attack_suitability(obs))
        return f_ave + p.select_gain * (s - s.mean()) + p.carrier_input * obs.own_has_flag

    def configure(self, obs: TeamObservation, option: np.ndarray) -> None:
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
        dash = np.zeros(obs.n_own, dtype=bool)
        if runners.size == 0:
            return dash, 0
        geo = getattr(self, "_geo", None)
        if geo is not None and geo[0] is obs:
            reach, e_ready = geo[1][runners], geo[2]
        else:
            reach = _ref_arrival_times(obs, self.rules, runners)
            e_ready = _ref_guard_times(obs, self.rules)
        m = self.params.dash_margin
        first = float(e_ready.min()) if e_ready.size else np.inf
        dash[runners] = reach + m < first
        guards = int((e_ready <= reach.min() + m).sum())
        return dash, guards

    def _assign_defenders(self, obs: TeamObservation, defending: np.ndarray) -> None:
        p = self.params
        n = obs.n_own
        d_idx = np.flatnonzero(defending)
        i_idx = np.flatnonzero(_ref_intruders(obs, p.threat_margin))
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


def _random_observations(rng: np.random.Generator, n: int, count: int
                         ) -> list[tuple[TeamObservation, CTFRules]]:
    """Observations of random game states: boats anywhere, tags, flags, clock, score."""
    out = []
    for _ in range(count):
        r = CTFRules(team_size=n, tag_cooldown=float(rng.choice([0.0, 60.0])))
        s = GameState.start(r, rng)
        pos = rng.uniform([-5.0, -5.0], [165.0, 85.0], (2 * n, 2))
        for b in range(2 * n):
            kind = rng.integers(5)
            if kind == 0:  # at a flag
                pos[b] = r.flags[rng.integers(2)] + rng.normal(0, 6, 2)
            elif kind == 1:  # on the line
                pos[b, 0] = r.scrimmage_x + rng.choice([0.0, -10.0, 5.0, -4.0, rng.normal(0, 3)])
        s.fleet = FleetState.at(pos, rng.uniform(0, 360, 2 * n))
        s.fleet.speed[:] = rng.choice([0.0, 2.0, rng.uniform(0, 2)], 2 * n)
        s.tagged[:] = rng.random(2 * n) < 0.25
        s.cooldown[:] = rng.choice([0.0, 30.0, r.tag_cooldown], 2 * n)
        for k in (0, 1):  # at most one carrier of each flag, untagged
            cand = [b for b in range(2 * n) if s.team[b] != k and not s.tagged[b]]
            if cand and rng.random() < 0.3:
                b = int(rng.choice(cand))
                s.has_flag[b] = True
                s.flag_carrier[k] = b
        s.score[:] = rng.integers(0, 4, 2)
        s.t = float(rng.choice([0.0, 100.0, 560.0, 599.0, rng.uniform(0, 600)]))
        vmax = rng.choice([2.0, 1.5, 0.05], 2 * n, p=[0.7, 0.2, 0.1])
        out.append((observe(s, r, int(rng.integers(2)), vmax), r))
    return out


def test_team_functions_equal_their_array_definitions() -> None:
    rng = np.random.default_rng(23)
    p = CBPAParams()
    for n in (1, 2, 3, 4, 6):
        for obs, r in _random_observations(rng, n, 120):
            for margin in (0.0, p.threat_margin):
                np.testing.assert_array_equal(team_logic.intruders(obs, margin),
                                              _ref_intruders(obs, margin))
            assert team_logic.wanted_attackers(obs, p) == _ref_wanted_attackers(obs, p)
            np.testing.assert_array_equal(team_logic.guard_times(obs, r), _ref_guard_times(obs, r))
            idx = np.flatnonzero(rng.random(n) < 0.7)
            np.testing.assert_array_equal(team_logic.arrival_times(obs, r, idx),
                                          _ref_arrival_times(obs, r, idx))
            assert team_logic.enemy_reach_time(obs, r) == _ref_enemy_reach_time(obs, r)
            np.testing.assert_array_equal(team_logic.attack_suitability(obs),
                                          _ref_attack_suitability(obs))
            for q in (p, dataclasses.replace(p, wave_margin=0.0, late_game=600.0)):
                np.testing.assert_array_equal(team_logic.plan_wave(obs, r, q),
                                              _ref_plan_wave(obs, r, q))
                arrive = _ref_arrival_times(obs, r, np.arange(n))
                guards = _ref_guard_times(obs, r)
                np.testing.assert_array_equal(
                    team_logic.plan_wave(obs, r, q, arrive=arrive, guards=guards),
                    _ref_plan_wave(obs, r, q, arrive=arrive, guards=guards))


def _logic_state(logic: CBPATeamLogic) -> list[np.ndarray]:
    """Every target, speed and mask the logic set, and its race and staging state."""
    out = []
    for b in (logic.attack, logic.intercept, logic.guard, logic.home):
        out += [b.targets, b.speed, b.enabled]
    ev = logic.evade.threats
    out += [logic.evade.enabled, ev.owner, ev.position, ev.heading, ev.speed,
            logic.dash, logic.bait, np.array(logic.guards),
            np.array(getattr(logic, "_staged_at", []), dtype=float)]
    return out


def _assert_same_logic(fast: CBPATeamLogic, ref: CBPATeamLogic) -> None:
    for a, b in zip(_logic_state(fast), _logic_state(ref), strict=True):
        np.testing.assert_array_equal(a, b)
        assert a.dtype == b.dtype


@pytest.mark.parametrize(("red", "n"), [("rule-based", 3), ("no-nod", 3), ("default", 2),
                                         ("rule-based", 6)])
def test_team_logic_and_nod_equal_their_array_definitions(red: str, n: int) -> None:
    # Every decision of real games: inputs, behaviour targets and masks, and the NOD
    # step (its comm graph as neighbour lists) equal the whole-array code's.
    for seed in (0, 1):
        game = Game("cbpa", red, CTFRules(team_size=n, duration=240.0), seed=seed)
        pol = game.policies[0]
        assert isinstance(pol, CBPATeam)
        ref = _RefLogic(pol.params, game.rules)
        ref.behaviors((game.rules.field_length, game.rules.field_width))
        for b in (ref.attack, ref.intercept, ref.guard, ref.home, ref.evade):
            b.reset(n)
        inner = pol.act

        def act(obs: TeamObservation, pol: CBPATeam = pol, ref: _RefLogic = ref,
                inner: Callable = inner) -> tuple[np.ndarray, np.ndarray]:
            z, u, t_last = pol.z.copy(), pol.u.copy(), pol.t_last
            out = inner(obs)
            np.testing.assert_array_equal(pol.f, ref.inputs(obs))
            if t_last is not None and obs.t > t_last:
                rel = obs.own_position[:, None, :] - obs.own_position[None, :, :]
                A = (np.hypot(rel[..., 0], rel[..., 1]) <= pol.params.comm_range).astype(float)
                np.fill_diagonal(A, 0.0)
                z, u = scalar_nod_step(z, u, pol.f, A, pol.nod, obs.t - t_last)
            np.testing.assert_array_equal(pol.z, z)
            np.testing.assert_array_equal(pol.u, u)
            ref.configure(obs, pol.option)
            _assert_same_logic(pol.logic, ref)
            return out

        pol.act = act  # type: ignore[method-assign]
        game.play()


def test_static_nod_lists_equal_scalar_nod_step() -> None:
    rng = np.random.default_rng(31)
    for _ in range(400):
        n = int(rng.integers(1, 4))
        p = CBPAParams(u=float(rng.choice([0.7, 0.3, 1.5]))).nod(influence=rng.random() < 0.8)
        z = rng.normal(0, rng.choice([0.01, 1.0, 5.0]), n)
        u = np.full(n, p.u) * rng.choice([1.0, 0.0, -1.0])
        f = rng.normal(0, 2, n)
        A = (rng.random((n, n)) < 0.6).astype(float)
        np.fill_diagonal(A, 0.0)
        h = float(rng.choice([0.25, 0.1, 1e-3, 3.0]))
        nb = [np.flatnonzero(row).tolist() for row in A]
        zs, us = team_logic._static_step_lists(z.tolist(), u.tolist(), f.tolist(), nb, p, h)
        want_z, want_u = scalar_nod_step(z, u, f, A, p, h)
        np.testing.assert_array_equal(np.array(zs), want_z)
        np.testing.assert_array_equal(np.array(us), want_u)


def test_enemy_avoid_is_avoid_collision_on_the_threats() -> None:
    # EnemyAvoid's list set-up and run-wise minimum must give AvoidCollision's run
    # condition and objective on a context whose contacts are the threats.
    rng = np.random.default_rng(41)
    for _ in range(300):
        n = int(rng.integers(1, 5))
        kw = {"pwt_outer_dist": 35.0, "pwt_inner_dist": float(rng.choice([15.0, 35.0])),
              "min_util_cpa_dist": 13.0, "max_util_cpa_dist": 28.0, "cpa_horizon_s": 10.0}
        fast = EnemyAvoid("evade", 150.0, **kw)
        ref = AvoidCollision("evade", 150.0, **kw)
        fast.reset(n)
        ref.reset(n)
        pos = rng.uniform(0, 80, (n, 2))
        ctx = dataclasses.replace(_ctx(pos), speed_max=rng.choice([2.0, 1.5], n))
        e = int(rng.integers(0, 3 * n + 1))
        owner = np.sort(rng.integers(0, n, e))
        near = pos[owner] + rng.normal(0, 20, (e, 2)) * rng.choice([1.0, 0.3], (e, 1))
        hdg, spd = rng.uniform(0, 360, e), rng.choice([0.0, 2.0, rng.uniform(0, 2)], e)
        fast.set_enabled(rng.random(n) < 0.8)
        fast.set_threats(owner, near, hdg, spd)
        agents = np.flatnonzero(rng.random(n) < 0.7)
        if agents.size == 0:
            continue
        want_active = (ref.active(ctx.with_contacts(fast.threats), agents)
                       & fast.enabled[agents]) if e else np.zeros(agents.size, dtype=bool)
        np.testing.assert_array_equal(fast.active(ctx, agents), want_active)
        got = fast.objective(ctx, agents)
        want = ref.objective(ctx.with_contacts(fast.threats), agents)
        for part in ("course", "speed", "grid"):
            a, b = getattr(got, part), getattr(want, part)
            assert (a is None) == (b is None)
            if a is not None:
                np.testing.assert_array_equal(a, b)


# -- rule-based opponent ------------------------------------------------------------------
# RuleBasedTeam reads the observation's lists; its whole-array definition:
def _ref_course_of(vec: np.ndarray) -> np.ndarray:
    return np.mod(np.degrees(np.arctan2(vec[:, 0], vec[:, 1])), 360.0)


def _ref_velocity(heading: np.ndarray, speed: np.ndarray) -> np.ndarray:
    h = np.radians(heading)
    v = np.empty((h.shape[0], 2))
    v[:, 0] = np.sin(h)
    v[:, 1] = np.cos(h)
    v *= speed[:, None]
    return v


class _RefRuleBased(RuleBasedTeam):

    def _roles(self, obs: TeamObservation) -> np.ndarray:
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
        return ~obs.enemy_tagged & (obs.enemy_position[:, 0]
                                    < obs.scrimmage_x + self.threat_margin)

    def act(self, obs: TeamObservation) -> tuple[np.ndarray, np.ndarray]:
        n = obs.n_own
        pos = obs.own_position
        vmax = obs.own_max_speed
        role = self._roles(obs)
        direction = np.zeros((n, 2))
        speed = vmax.copy()
        epos = obs.enemy_position
        evel = _ref_velocity(obs.enemy_heading, obs.enemy_speed)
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
                          _ref_course_of(direction), obs.own_heading)
        return course, speed

    def _defend(self, obs: TeamObservation, defend: list[int], evel: np.ndarray,
                direction: np.ndarray, speed: np.ndarray) -> None:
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


def test_rule_based_team_equals_its_array_definition() -> None:
    rng = np.random.default_rng(43)
    for n in (1, 2, 3, 4, 6):
        for obs, r in _random_observations(rng, n, 150):
            for kw in ({}, {"avoid_range": 60.0, "threat_margin": 0.0}):
                fast, ref = RuleBasedTeam(**kw), _RefRuleBased(**kw)
                for t in (fast, ref):
                    t.reset(obs.team, n, r, rng)
                got, want = fast.act(obs), ref.act(obs)
                for a, b in zip(got, want, strict=True):
                    np.testing.assert_array_equal(a, b)
    for red_seed in range(3):  # every decision of real games
        game = Game("cbpa", "rule-based", CTFRules(duration=300.0), seed=red_seed)
        pol = game.policies[1]
        ref = _RefRuleBased()
        ref.reset(1, 3, game.rules, rng)
        inner = pol.act

        def act(obs: TeamObservation, inner: Callable = inner, ref: _RefRuleBased = ref
                ) -> tuple[np.ndarray, np.ndarray]:
            out = inner(obs)
            for a, b in zip(out, ref.act(obs), strict=True):
                np.testing.assert_array_equal(a, b)
            return out

        pol.act = act  # type: ignore[method-assign]
        game.play()


def test_course_of_in_python_is_numpys() -> None:
    # math.degrees(a) % 360 for the rule-based courses, np.mod(np.degrees(a), 360) before
    rng = np.random.default_rng(47)
    x = np.concatenate([rng.normal(0, 10, 20000), [0.0, -0.0, 1e-300, -1e-300]])
    y = np.concatenate([rng.normal(0, 10, 20000), [-1.0, -1.0, -1.0, -1.0]])
    a = np.arctan2(x, y)
    want = np.mod(np.degrees(a), 360.0)
    got = np.array([math.degrees(v) % 360.0 for v in a.tolist()])
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(np.signbit(got), np.signbit(want))


def test_steer_tagged_home_equals_its_array_definition() -> None:
    rng = np.random.default_rng(53)
    for _ in range(300):
        n = int(rng.integers(1, 5))
        r = CTFRules(team_size=n)
        s = GameState.start(r, rng)
        pos = rng.uniform([-5.0, -5.0], [165.0, 85.0], (2 * n, 2))
        home = r.flags[s.team]
        on_flag = rng.random(2 * n) < 0.2  # due north/south of, or on, the flag
        pos[on_flag] = home[on_flag] + rng.choice([0.0, -0.0, 3.0, -3.0], (on_flag.sum(), 2))
        s.fleet = FleetState.at(pos, np.zeros(2 * n))
        s.tagged[:] = rng.random(2 * n) < 0.5
        vmax = rng.choice([2.0, 1.5], 2 * n)
        c0, v0 = rng.uniform(0, 360, 2 * n), rng.uniform(0, 2, 2 * n)
        course, speed = c0.copy(), v0.copy()
        steer_tagged_home(s, r, course, speed, vmax)
        boats = np.flatnonzero(s.tagged)
        want_c, want_v = c0.copy(), v0.copy()
        if boats.size:
            d = r.flags[s.team[boats]] - pos[boats]
            want_c[boats] = np.mod(np.degrees(np.arctan2(d[:, 0], d[:, 1])), 360.0)
            want_v[boats] = vmax[boats]
        np.testing.assert_array_equal(course, want_c)
        np.testing.assert_array_equal(np.signbit(course), np.signbit(want_c))
        np.testing.assert_array_equal(speed, want_v)
