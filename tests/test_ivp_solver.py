"""The IvP solve equals brute force over the domain, with lowest-flat-index tie-break."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from console.agents.ivp import IvPDomain, Objective, solve
from console.agents.ivp.solver import _Term, solve_terms

KINDS = ("course", "speed", "sum", "max", "grid")
SETTINGS = settings(max_examples=30, deadline=None, derandomize=True)


def _random_objective(rng: np.random.Generator, kind: str, n: int, C: int, S: int,
                      hi: int) -> Objective:
    def draw(*shape: int) -> np.ndarray:
        return rng.integers(0, hi + 1, size=shape).astype(np.float32)

    if kind == "course":
        return Objective.of_course(draw(n, C))
    if kind == "speed":
        return Objective.of_speed(draw(n, S))
    if kind == "sum":
        return Objective.couple(draw(n, C), draw(n, S))
    if kind == "max":
        return Objective.couple(draw(n, C), draw(n, S), coupling="max")
    return Objective.of_grid(draw(n, C, S))


def _brute_force(domain: IvPDomain, objectives: list[Objective], weights: np.ndarray):
    """Evaluate every domain point in float64, return first max (flat index) and value."""
    n = weights.shape[0]
    C, S = domain.shape
    best_idx = np.zeros(n, dtype=np.int64)
    best_val = np.zeros(n)
    for i in range(n):
        total = np.zeros((C, S))
        for q, obj in enumerate(objectives):
            total += weights[i, q] * obj.take([i]).render(domain)[0].astype(float)
        flat = total.ravel()
        best_idx[i] = int(np.flatnonzero(flat == flat.max())[0])
        best_val[i] = flat.max()
    return best_idx, best_val


@SETTINGS
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 4),
    C=st.integers(1, 24),
    S=st.integers(2, 6),
    kinds=st.lists(st.sampled_from(KINDS), min_size=1, max_size=5),
    hi=st.sampled_from([1, 3, 100]),
)
def test_solve_equals_brute_force_exactly(seed, n, C, S, kinds, hi):
    # Small integer utilities and weights: every sum is exact in float32, so the
    # decision must match brute force point for point, ties (frequent with hi=1) included.
    rng = np.random.default_rng(seed)
    domain = IvPDomain(C, S)
    objectives = [_random_objective(rng, k, n, C, S, hi) for k in kinds]
    weights = rng.integers(0, 5, size=(n, len(kinds))).astype(float)
    speed_max = rng.uniform(0.5, 3.0, size=n)
    dec = solve(domain, objectives, weights, speed_max)
    idx, val = _brute_force(domain, objectives, weights)
    np.testing.assert_array_equal(dec.course_index * S + dec.speed_index, idx)
    np.testing.assert_array_equal(dec.utility, val)
    np.testing.assert_allclose(dec.course, domain.courses[dec.course_index])
    np.testing.assert_allclose(dec.speed, speed_max * dec.speed_index / (S - 1))


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1),
       kinds=st.lists(st.sampled_from(KINDS), min_size=1, max_size=4))
def test_solve_float_utilities_reach_brute_force_max(seed, kinds):
    rng = np.random.default_rng(seed)
    domain = IvPDomain()
    n = 3
    C, S = domain.shape
    objectives = []
    for k in kinds:
        obj = _random_objective(rng, k, n, C, S, 1)
        parts = [None if a is None else rng.uniform(0, 100, a.shape)
                 for a in (obj.course, obj.speed, obj.grid)]
        objectives.append(Objective(*parts, coupling=obj.coupling))
    weights = rng.uniform(0, 200, size=(n, len(kinds)))
    dec = solve(domain, objectives, weights, np.full(n, 2.0))
    _, val = _brute_force(domain, objectives, weights)
    np.testing.assert_allclose(dec.utility, val, rtol=1e-5)


def test_separable_sum_fast_path_tie_break_is_lowest_flat_index():
    domain = IvPDomain(8, 3)
    course = np.array([[0, 5, 1, 5, 0, 0, 0, 0]], dtype=np.float32)
    speed = np.array([[2, 7, 7]], dtype=np.float32)
    dec = solve(domain, [Objective.couple(course, speed)], np.ones((1, 1)), np.array([2.0]))
    assert (dec.course_index[0], dec.speed_index[0]) == (1, 1)
    assert dec.course[0] == 45.0 and dec.speed[0] == 1.0 and dec.utility[0] == 12.0


@pytest.mark.parametrize("kind", ["course", "grid"])
def test_terms_add_in_term_order_in_float32(kind):
    # float32: (1e8 + 1) − 1e8 = 0, while 1e8 − 1e8 + 1 = 1. Agent 0 gets the three
    # terms in that order (two of them on row subsets), agent 1 only the first and last,
    # so the utility at course 0 pins the order the solve adds them in.
    domain = IvPDomain(2, 2)

    def term(v: float, rows: list[int] | None) -> _Term:
        k = 2 if rows is None else len(rows)
        if kind == "course":
            obj = Objective.of_course(np.tile(np.float32([v, 0.0]), (k, 1)))
        else:
            obj = Objective.of_grid(np.tile(np.float32([[v, v], [0.0, 0.0]]), (k, 1, 1)))
        return _Term(obj, None if rows is None else np.array(rows), np.float32(1.0))

    terms = [term(1e8, None), term(1.0, [0]), term(-1e8, [1, 0])]
    dec = solve_terms(domain, 2, terms, np.array([1.0, 2.0]))
    np.testing.assert_array_equal(dec.utility, [0.0, 0.0])
    np.testing.assert_array_equal(dec.course_index * 2 + dec.speed_index, [0, 0])
    np.testing.assert_array_equal(dec.speed, [0.0, 0.0])
    alone = solve_terms(domain, 2, [term(1e8, None), term(-1e8, [1, 0]), term(1.0, [0])],
                        np.array([1.0, 2.0]))
    assert alone.utility[0] == 1.0  # the other order gives the other sum


def test_all_zero_weights_pick_first_point():
    domain = IvPDomain(12, 4)
    obj = Objective.of_grid(np.random.default_rng(0).uniform(0, 100, (2, 12, 4)))
    dec = solve(domain, [obj], np.zeros((2, 1)), np.ones(2))
    np.testing.assert_array_equal(dec.course_index, [0, 0])
    np.testing.assert_array_equal(dec.speed_index, [0, 0])


def test_solve_rejects_bad_input():
    domain = IvPDomain(12, 4)
    obj = Objective.of_course(np.zeros((2, 12)))
    with pytest.raises(ValueError, match="weights"):
        solve(domain, [obj], np.ones((2, 2)), np.ones(2))
    with pytest.raises(ValueError, match="weights"):
        solve(domain, [obj], np.full((2, 1), np.nan), np.ones(2))
    with pytest.raises(ValueError, match="rows"):
        solve(domain, [obj], np.ones((3, 1)), np.ones(3))
    with pytest.raises(ValueError, match="course part"):
        solve(IvPDomain(10, 4), [obj], np.ones((2, 1)), np.ones(2))


def test_objective_validation_and_render():
    with pytest.raises(ValueError, match="NaN"):
        Objective.of_course(np.array([[np.nan, 1.0]]))
    with pytest.raises(ValueError, match="max"):
        Objective(course=np.zeros((1, 4)), coupling="max")
    with pytest.raises(ValueError, match="coupling"):
        Objective.couple(np.zeros((1, 4)), np.zeros((1, 3)), coupling="min")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="agents"):
        Objective.couple(np.zeros((1, 4)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="either"):
        Objective(course=np.zeros((1, 4)), grid=np.zeros((1, 4, 3)))
    domain = IvPDomain(4, 3)
    c = np.arange(4, dtype=np.float32)[None]
    s = np.array([[0, 10, 1]], dtype=np.float32)
    np.testing.assert_array_equal(Objective.couple(c, s).render(domain)[0], c[0][:, None] + s[0])
    np.testing.assert_array_equal(
        Objective.couple(c, s, "max").render(domain)[0], np.maximum(c[0][:, None], s[0]))
    assert Objective.couple(c, s).take(np.array([0, 0])).n_agents == 2


def test_domain():
    d = IvPDomain()
    assert d.courses.shape == (360,) and d.courses[1] == 1.0
    np.testing.assert_allclose(d.speed_grid(np.array([2.0]))[0, [0, 10, 20]], [0, 1, 2])
    assert d.course_index(np.array([359.6, -0.4, 45.2])).tolist() == [0, 0, 45]
    with pytest.raises(ValueError, match="speed_points"):
        IvPDomain(360, 1)
    with pytest.raises(ValueError, match="speed_max"):
        d.speed_grid(np.array([-1.0]))
