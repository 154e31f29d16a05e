"""The fast paths compute what the plain ones do, to the bit.

Each speed-up of the CTF game loop replaced a general numpy expression by a cheaper
one (a loop over a handful of boats, a cached constant, a shortcut of the solver);
these tests pin every such path to a straightforward reference on random and edge
inputs.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from console.agents.behaviors._geometry import cpa_distance_grid, heading_unit
from console.agents.contacts import Contacts
from console.agents.dynamics import MODELS, FleetDynamics, FleetState
from console.agents.ivp import HelmContext, IvPDomain, Objective, solver
from console.agents.ivp.solver import _Term, solve_terms
from console.scenarios.ctf.behaviors import KeepIn, steer_objective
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
    # An agent steering by a steer objective alone takes its best point from a few
    # course values; it must be the array solve's point and utility, in both of the
    # solver's rules (no grid term anywhere, or a grid term on another agent).
    rng = np.random.default_rng(17)
    for domain in (IvPDomain(), IvPDomain(24, 5), IvPDomain(7, 2), IvPDomain(1, 3)):
        for _ in range(150):
            k = int(rng.integers(1, 5))
            own, tgt, speed, vmax = _steer_case(rng, domain, k)
            obj = steer_objective(domain, own, tgt, speed, vmax)
            w = np.float32(rng.choice([100.0, 150.0, 33.3, 1e-3]))
            plain = Objective.unchecked(course=obj.course, speed=obj.speed)
            for grid in (False, True):
                terms = [_Term(plain, np.arange(k) if grid else None, w)]
                if grid:  # a grid term on one extra agent k
                    g = rng.uniform(0, 100, (1, *domain.shape)).astype(np.float32)
                    terms.append(_Term(Objective.of_grid(g), np.array([k]), np.float32(150.0)))
                n = k + grid
                want = solver._solve_arrays(domain, n, terms, np.append(vmax, 2.0)[:n])
                fresh = steer_objective(domain, own, tgt, speed, vmax)
                got = fresh.best_points(list(range(k)), w, grid=grid)
                assert got is not None and fresh.__dict__["_course"] is None
                assert [g[0] for g in got] == want.course_index[:k].tolist()
                assert [g[1] for g in got] == want.speed_index[:k].tolist()
                assert [g[2] for g in got] == want.utility[:k].tolist()


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 6))
def test_split_solve_equals_the_array_solve(seed: int, n: int) -> None:
    # solve_terms answers agents with a lone steer objective without arrays and solves
    # the others on a subset of the terms: every agent's answer must be the whole
    # array solve's, with and without grid terms, idle agents included.
    rng = np.random.default_rng(seed)
    domain = IvPDomain(36, 6)
    C, S = domain.shape
    terms = []
    for _ in range(int(rng.integers(1, 5))):
        rows = np.flatnonzero(rng.random(n) < 0.6)
        if rows.size == 0:
            continue
        k = rows.size
        kind = rng.integers(4)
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
