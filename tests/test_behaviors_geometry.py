"""Geometric behaviours: CPA collision avoidance, Lloyd (Voronoi) dispersal, Voronoi search."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Point, Polygon, box

from console.agents.behaviors._cells import (
    Region,
    agent_cells,
    bounded_voronoi,
    convex_pieces,
    lloyd_centroid,
    neighbor_rows,
    voronoi_cell,
)
from console.agents.behaviors._geometry import (
    bearing_deg,
    cpa_distance,
    cpa_distance_grid,
    heading_unit,
    velocity,
)
from console.agents.behaviors.avoid_collision import AvoidCollision
from console.agents.behaviors.voronoi import Voronoi
from console.agents.behaviors.voronoi_search import VoronoiSearch
from console.agents.contacts import Contacts
from console.agents.ivp import HelmContext, IvPDomain, Objective, course_peak, speed_peak

DOMAIN = IvPDomain()
SQUARE = box(0.0, 0.0, 100.0, 100.0)


# -- fixtures -------------------------------------------------------------------------
def contacts_from(
    pos: np.ndarray,
    heading: np.ndarray,
    speed: np.ndarray,
    pairs: list[tuple[int, int]],
    *,
    option: np.ndarray | None = None,
    age: float = 0.0,
) -> Contacts:
    """Reports (owner, index) carrying the reported agent's true state."""
    n = len(pos)
    pairs = sorted(pairs)
    owner = np.array([p[0] for p in pairs], dtype=np.int64)
    index = np.array([p[1] for p in pairs], dtype=np.int64)
    opt = np.zeros(n, dtype=np.int64) if option is None else np.asarray(option)
    return Contacts(
        n, owner, index, np.asarray(pos, float)[index].reshape(-1, 2),
        np.asarray(heading, float)[index], np.asarray(speed, float)[index], opt[index],
        np.zeros((len(pairs), 2)), np.full(len(pairs), age),
    )


def all_pairs(n: int) -> list[tuple[int, int]]:
    return [(i, j) for i in range(n) for j in range(n) if i != j]


def make_ctx(
    pos: np.ndarray,
    heading: np.ndarray | None = None,
    speed: np.ndarray | None = None,
    *,
    pairs: list[tuple[int, int]] | None = None,
    option: np.ndarray | None = None,
    speed_max: float = 2.0,
    t: float = 0.0,
    age: float = 0.0,
) -> HelmContext:
    pos = np.asarray(pos, dtype=float)
    n = len(pos)
    heading = np.zeros(n) if heading is None else np.asarray(heading, float)
    speed = np.zeros(n) if speed is None else np.asarray(speed, float)
    pairs = all_pairs(n) if pairs is None else pairs
    opt = np.zeros(n, dtype=np.int64) if option is None else np.asarray(option)
    return HelmContext(
        t=t, position=pos, heading=heading, speed=speed, speed_max=np.full(n, speed_max),
        option=opt, contacts=contacts_from(pos, heading, speed, pairs, option=opt, age=age),
        domain=DOMAIN,
    )


def argmax_cs(grid: np.ndarray) -> tuple[float, int]:
    """(course deg, speed index) of the best point of a (C, S) grid, lowest flat index."""
    c, s = np.unravel_index(int(np.argmax(grid)), grid.shape)
    return float(DOMAIN.courses[c]), int(s)


def ang_diff(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


# -- headings ---------------------------------------------------------------------
def test_nautical_convention() -> None:
    np.testing.assert_allclose(heading_unit(np.array([0.0, 90.0, 180.0, 270.0])),
                               [[0, 1], [1, 0], [0, -1], [-1, 0]], atol=1e-12)
    assert bearing_deg(np.zeros(2), np.array([1.0, 0.0])) == pytest.approx(90.0)
    assert bearing_deg(np.zeros(2), np.array([0.0, -1.0])) == pytest.approx(180.0)
    assert bearing_deg(np.zeros(2), np.array([-1.0, 1.0])) == pytest.approx(315.0)


# -- CPA ----------------------------------------------------------------------------
vec = st.tuples(st.floats(-200, 200), st.floats(-200, 200))
vel = st.tuples(st.floats(-3, 3), st.floats(-3, 3))


@settings(max_examples=60, deadline=None, derandomize=True)
@given(p=vec, q=vec, v=vel, u=vel, horizon=st.floats(0.0, 120.0))
def test_cpa_matches_brute_force_sampling(p, q, v, u, horizon) -> None:
    p, q, v, u = (np.array(a) for a in (p, q, v, u))
    t = np.linspace(0.0, horizon, 4001)
    brute = np.min(np.hypot(*((p - q)[:, None] + np.outer(v - u, t))))
    closed = float(cpa_distance(p, v, q, u, horizon))
    # Sampling can only overestimate, by at most |w|·dt/2.
    step = np.hypot(*(v - u)) * horizon / 4000
    assert closed <= brute + 1e-9
    assert closed >= brute - step / 2 - 1e-9


def test_cpa_grid_equals_pointwise_form() -> None:
    rng = np.random.default_rng(3)
    E = 5
    own = rng.uniform(-100, 100, (E, 2))
    other = rng.uniform(-100, 100, (E, 2))
    cv = rng.uniform(-2, 2, (E, 2))
    speeds = DOMAIN.speed_grid(rng.uniform(0.5, 3.0, E))
    grid = cpa_distance_grid(own - other, cv, DOMAIN.courses, speeds, 60.0)
    assert grid.shape == (E, *DOMAIN.shape)
    for e in range(E):
        ov = heading_unit(DOMAIN.courses)[:, None, :] * speeds[e][None, :, None]
        np.testing.assert_allclose(grid[e], cpa_distance(own[e], ov, other[e], cv[e], 60.0),
                                   atol=1e-6)
    fast = cpa_distance_grid(own - other, cv, DOMAIN.courses, speeds, 60.0, dtype=np.float32)
    assert fast.dtype == np.float32
    np.testing.assert_allclose(fast, grid, atol=0.2)


def test_cpa_opening_range_is_range_now() -> None:
    # Moving straight apart: the CPA is now.
    d = cpa_distance(np.zeros(2), np.array([0.0, -2.0]), np.array([0.0, 30.0]),
                     np.array([0.0, 1.0]), 60.0)
    assert float(d) == pytest.approx(30.0)
    with pytest.raises(ValueError, match="horizon"):
        cpa_distance(np.zeros(2), np.zeros(2), np.ones(2), np.zeros(2), -1.0)


def test_head_on_contact_penalises_courses_toward_it() -> None:
    ctx = make_ctx([[0.0, 0.0], [0.0, 100.0]], heading=[0.0, 180.0], speed=[2.0, 2.0])
    beh = AvoidCollision(priority=100.0)
    obj = beh.objective(ctx, np.array([0]))
    assert not obj.separable
    u = obj.render(DOMAIN)[0]
    top = DOMAIN.speed_points - 1
    toward, beam = u[0, top], u[90, top]
    assert toward < 40.0  # straight at it: CPA 0, ramp 2/3 at 100 m
    assert beam > 90.0
    course, s = argmax_cs(u)
    assert ang_diff(course, 0.0) > 45.0 or s == 0
    assert beh.active(ctx, np.array([0, 1])).tolist() == [True, True]


def test_contact_beyond_outer_range_has_no_influence() -> None:
    ctx = make_ctx([[0.0, 0.0], [0.0, 250.0]], heading=[0.0, 180.0], speed=[2.0, 2.0])
    beh = AvoidCollision()
    obj = beh.objective(ctx, np.array([0, 1]))
    assert obj.separable  # no grid built at all
    np.testing.assert_array_equal(obj.render(DOMAIN), 100.0)
    assert not beh.active(ctx, np.array([0, 1])).any()


def test_far_agent_gets_flat_row_next_to_a_near_one() -> None:
    # Agents 0 and 1 close, agent 2 far from both: row 2 is flat 100, rows 0, 1 are not.
    pos = [[0.0, 0.0], [0.0, 60.0], [1000.0, 0.0]]
    ctx = make_ctx(pos, heading=[0.0, 180.0, 0.0], speed=[2.0, 2.0, 2.0])
    grid = AvoidCollision().objective(ctx, np.array([0, 1, 2])).render(DOMAIN)
    assert grid[0].min() < 50.0 and grid[1].min() < 50.0
    np.testing.assert_array_equal(grid[2], 100.0)


def _waypoint_north(ctx: HelmContext) -> Objective:
    """A transit objective: course 0, 2 m/s, each part 0..50."""
    course = course_peak(DOMAIN, np.array([0.0]), peakwidth=0.0, basewidth=180.0, maxutil=50.0)
    spd = speed_peak(DOMAIN.speed_grid(ctx.speed_max[:1]), 2.0, peakwidth=0.0, basewidth=2.0,
                     maxutil=50.0)
    return Objective.couple(course, spd)


def test_crossing_contact_ahead_is_avoided() -> None:
    # Own boat heads north at 2 m/s; a contact from the east crosses its track at
    # (0, 100) at the same moment (t = 50 s).
    ctx = make_ctx([[0.0, 0.0], [100.0, 100.0]], heading=[0.0, 270.0], speed=[2.0, 2.0])
    transit = _waypoint_north(ctx).render(DOMAIN)[0]
    avoid = AvoidCollision().objective(ctx, np.array([0])).render(DOMAIN)[0]
    alone = argmax_cs(transit)
    assert alone == (0.0, DOMAIN.speed_points - 1)  # without avoidance: straight on
    course, s = argmax_cs(transit + avoid)
    own_v = velocity(course, DOMAIN.speed_grid(ctx.speed_max[:1])[0, s])
    cpa = float(cpa_distance(ctx.position[0], own_v, ctx.position[1],
                             velocity(270.0, 2.0), 60.0))
    straight = float(cpa_distance(ctx.position[0], velocity(0.0, 2.0), ctx.position[1],
                                  velocity(270.0, 2.0), 60.0))
    assert straight < 1.0
    assert cpa > 40.0
    assert (course, s) != alone


def test_several_contacts_combine_by_minimum_and_filter_applies() -> None:
    pos = [[0.0, 0.0], [0.0, 80.0], [80.0, 0.0]]
    heading, speed = [0.0, 180.0, 270.0], [2.0, 2.0, 2.0]
    both = make_ctx(pos, heading, speed, pairs=[(0, 1), (0, 2)])
    only1 = make_ctx(pos, heading, speed, pairs=[(0, 1)])
    only2 = make_ctx(pos, heading, speed, pairs=[(0, 2)])
    beh = AvoidCollision()
    g = beh.objective(both, np.array([0])).render(DOMAIN)[0]
    g1 = beh.objective(only1, np.array([0])).render(DOMAIN)[0]
    g2 = beh.objective(only2, np.array([0])).render(DOMAIN)[0]
    np.testing.assert_array_equal(g, np.minimum(g1, g2))
    assert not np.array_equal(g1, g2)
    filtered = AvoidCollision(contact_filter=lambda c: c.index != 2)
    np.testing.assert_array_equal(filtered.objective(both, np.array([0])).render(DOMAIN)[0], g1)


def test_avoid_refuses_a_non_finite_report() -> None:
    # A NaN heading in an inbox must not vanish into a plausible utility.
    ctx = make_ctx([[0.0, 0.0], [0.0, 20.0]])
    bad = contacts_from(ctx.position, np.array([0.0, np.nan]), np.zeros(2), all_pairs(2))
    with pytest.raises(ValueError, match="NaN"):
        AvoidCollision().objective(ctx.with_contacts(bad), np.arange(2))


def test_avoid_rows_follow_agents_order_and_locality() -> None:
    pos = np.array([[0.0, 0.0], [0.0, 80.0], [60.0, 20.0], [500.0, 500.0]])
    heading, speed = np.array([0.0, 180.0, 270.0, 0.0]), np.full(4, 2.0)
    pairs = [(0, 1), (1, 0), (1, 2), (2, 1)]
    ctx = make_ctx(pos, heading, speed, pairs=pairs)
    beh = AvoidCollision()
    all_rows = beh.objective(ctx, np.arange(4)).render(DOMAIN)
    picked = beh.objective(ctx, np.array([2, 0])).render(DOMAIN)
    np.testing.assert_array_equal(picked, all_rows[[2, 0]])
    # Agent 2 is not agent 0's neighbour: moving it changes nothing for agent 0.
    moved = pos.copy()
    moved[2] = [5.0, 10.0]
    ctx2 = make_ctx(moved, heading, speed, pairs=pairs)
    np.testing.assert_array_equal(beh.objective(ctx2, np.array([0])).render(DOMAIN)[0],
                                  all_rows[0])
    assert not np.array_equal(beh.objective(ctx2, np.array([1])).render(DOMAIN)[0], all_rows[1])


def test_avoid_selects_its_reports_once_per_context() -> None:
    # The helm asks active() and then objective() on one context: the filter runs once
    # for both; a new context (the next decision) selects afresh.
    pos = [[0.0, 0.0], [0.0, 30.0], [30.0, 0.0]]
    calls: list[int] = []

    def no_agent_2(c: Contacts) -> np.ndarray:
        calls.append(len(c))
        return c.index != 2

    beh = AvoidCollision(contact_filter=no_agent_2)
    ctx = make_ctx(pos, [0.0, 180.0, 270.0], [2.0, 2.0, 2.0])
    assert beh.active(ctx, np.arange(3)).tolist() == [True, True, True]
    grid = beh.objective(ctx, np.array([0, 1])).render(DOMAIN)
    assert calls == [6]
    fresh = AvoidCollision(contact_filter=lambda c: c.index != 2)
    np.testing.assert_array_equal(grid, fresh.objective(ctx, np.array([0, 1])).render(DOMAIN))
    moved = make_ctx([[0.0, 0.0], [0.0, 300.0], [300.0, 0.0]], [0.0, 180.0, 270.0],
                     [2.0, 2.0, 2.0])
    assert beh.active(moved, np.arange(3)).tolist() == [False, False, False]
    assert calls == [6, 6]


@settings(max_examples=25, deadline=None, derandomize=True)
@given(seed=st.integers(0, 10_000))
def test_avoid_utility_equals_pointwise_formula(seed: int) -> None:
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-120.0, 120.0, (3, 2))
    heading, speed = rng.uniform(0.0, 360.0, 3), rng.uniform(0.0, 2.5, 3)
    ctx = make_ctx(pos, heading, speed, pairs=[(0, 1), (0, 2)], speed_max=2.5)
    beh = AvoidCollision()
    grid = beh.objective(ctx, np.array([0])).render(DOMAIN)[0]
    assert grid.min() >= 0.0 and grid.max() <= 100.0
    speeds = DOMAIN.speed_grid(ctx.speed_max[:1])[0]
    for c, si in zip(rng.integers(0, 360, 8), rng.integers(0, 21, 8), strict=True):
        own_v = velocity(DOMAIN.courses[c], speeds[si])
        expect = 100.0
        for j in (1, 2):
            rng_j = np.hypot(*(pos[0] - pos[j]))
            cpa = cpa_distance(pos[0], own_v, pos[j], velocity(heading[j], speed[j]), 60.0)
            u = beh.cpa_utility(cpa)
            expect = min(expect, 100.0 - beh.range_ramp(np.array(rng_j)) * (100.0 - u))
        assert grid[c, si] == pytest.approx(float(expect), abs=0.05)


def test_completed_dist_keeps_behaviour_alive_but_flat() -> None:
    ctx = make_ctx([[0.0, 0.0], [0.0, 250.0]], heading=[0.0, 180.0], speed=[2.0, 2.0])
    beh = AvoidCollision(completed_dist=300.0)
    assert beh.active(ctx, np.array([0])).tolist() == [True]
    np.testing.assert_array_equal(beh.objective(ctx, np.array([0])).render(DOMAIN), 100.0)


def test_range_ramp_and_bad_parameters() -> None:
    beh = AvoidCollision(pwt_outer_dist=200.0, pwt_inner_dist=50.0)
    np.testing.assert_allclose(beh.range_ramp(np.array([10.0, 50.0, 125.0, 200.0, 300.0])),
                               [1.0, 1.0, 0.5, 0.0, 0.0])
    np.testing.assert_allclose(beh.cpa_utility(np.array([0.0, 10.0, 42.5, 75.0, 100.0])),
                               [0.0, 0.0, 50.0, 100.0, 100.0])
    with pytest.raises(ValueError, match="pwt_inner_dist"):
        AvoidCollision(pwt_outer_dist=40.0, pwt_inner_dist=50.0)
    with pytest.raises(ValueError, match="max_util_cpa_dist"):
        AvoidCollision(min_util_cpa_dist=20.0, max_util_cpa_dist=20.0)
    with pytest.raises(ValueError, match="completed_dist"):
        AvoidCollision(completed_dist=100.0)
    ctx = make_ctx([[0.0, 0.0], [0.0, 50.0]])
    with pytest.raises(ValueError, match="contact_filter"):
        AvoidCollision(contact_filter=lambda c: 1).objective(ctx, np.array([0]))


# -- Voronoi cells ----------------------------------------------------------------
def test_voronoi_cell_quadrant_and_empty_others() -> None:
    cell = voronoi_cell(np.array([25.0, 25.0]),
                        np.array([[75.0, 25.0], [25.0, 75.0], [75.0, 75.0]]), SQUARE)
    assert cell.symmetric_difference(box(0, 0, 50, 50)).area < 1e-6
    assert voronoi_cell(np.array([10.0, 10.0]), np.zeros((0, 2)), SQUARE).equals(SQUARE)
    with pytest.raises(ValueError, match="region"):
        voronoi_cell(np.zeros(2), np.zeros((0, 2)), Point(0, 0).buffer(0))


@settings(max_examples=40, deadline=None, derandomize=True)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 9))
def test_full_knowledge_cells_tile_the_region(seed: int, n: int) -> None:
    pts = np.random.default_rng(seed).uniform(0.0, 100.0, (n, 2))
    cells = bounded_voronoi(pts, SQUARE)
    assert sum(c.area for c in cells) == pytest.approx(SQUARE.area, rel=1e-6)
    for p, c in zip(pts, cells, strict=True):
        assert c.buffer(1e-6).contains(Point(p))
        assert c.buffer(1e-6).contains(Point(lloyd_centroid(c)))


def test_lloyd_centroid_stays_inside_a_nonconvex_cell() -> None:
    ring = Polygon([(0, 0), (100, 0), (100, 100), (90, 100), (90, 10), (10, 10), (10, 100),
                    (0, 100)])  # a U: its centroid lies in the gap
    assert not ring.contains(ring.centroid)
    c = lloyd_centroid(ring)
    assert ring.buffer(1e-6).contains(Point(c))
    with pytest.raises(ValueError, match="empty"):
        lloyd_centroid(Polygon())


U_REGION = Polygon([(0, 0), (100, 0), (100, 100), (70, 100), (70, 30), (30, 30), (30, 100),
                    (0, 100)])  # not convex: cells can come out in two parts


def _cell_by_definition(p: np.ndarray, others: np.ndarray, region: Polygon) -> Polygon:
    """region ∩ every half-plane {x : |x − p| ≤ |x − q|}, each a big box built by shapely."""
    cell = region
    for q in others:
        n = (q - p) / np.hypot(*(q - p))
        t = np.array([-n[1], n[0]])
        m = 0.5 * (p + q)
        half = Polygon([m + 1e4 * t, m + 1e4 * t - 2e4 * n, m - 1e4 * t - 2e4 * n, m - 1e4 * t])
        cell = cell.intersection(half)
    return cell


@settings(max_examples=60, deadline=None, derandomize=True)
@given(seed=st.integers(0, 10_000), n=st.integers(0, 12),
       region=st.sampled_from([SQUARE, Point(50, 50).buffer(60, quad_segs=8), U_REGION]))
def test_cells_equal_the_half_plane_definition(seed: int, n: int, region: Polygon) -> None:
    rng = np.random.default_rng(seed)
    p = rng.uniform(-20.0, 120.0, 2)
    others = rng.uniform(-20.0, 120.0, (n, 2))
    cell = voronoi_cell(p, others, region)
    ref = _cell_by_definition(p, others, region)
    assert cell.is_empty == (ref.area < 1e-9)
    if not ref.is_empty:
        assert cell.symmetric_difference(ref).area < 1e-9
        assert cell.hausdorff_distance(ref) < 1e-9


def test_agent_cells_in_a_nonconvex_region_target_their_own_part() -> None:
    # Agents in the two arms of the U: each cell is its arm, the target inside it.
    beh = Voronoi(region=U_REGION, speed=1.0)
    ctx = make_ctx([[15.0, 80.0], [85.0, 80.0]])
    targets = beh.compute_cells(ctx, np.arange(2))
    for i in range(2):
        ref = _cell_by_definition(ctx.position[i], ctx.position[[1 - i]], U_REGION)
        assert beh.cells[i].symmetric_difference(ref).area < 1e-9
        assert ref.buffer(1e-6).contains(Point(targets[i]))
        if ref.covers(ref.centroid):
            np.testing.assert_allclose(targets[i], [ref.centroid.x, ref.centroid.y], atol=1e-9)
    # One agent alone: the U's centroid lies in the gap, so it heads for the nearest point.
    alone = Voronoi(region=U_REGION, speed=1.0)
    target = alone.compute_cells(make_ctx([[50.0, 10.0]], pairs=[]), np.array([0]))[0]
    np.testing.assert_allclose(target, lloyd_centroid(U_REGION), atol=1e-9)
    assert U_REGION.buffer(1e-6).contains(Point(target))


# -- Voronoi behaviour ----------------------------------------------------------------
def test_lloyd_iterations_converge_to_quadrant_centroids() -> None:
    rng = np.random.default_rng(7)
    quad = np.array([[0, 0], [50, 0], [0, 50], [50, 50]], dtype=float)
    pos = quad + rng.uniform(5.0, 45.0, (4, 2))
    beh = Voronoi(region=SQUARE, speed=1.0)
    for _ in range(30):
        targets = beh.compute_cells(make_ctx(pos), np.arange(4))
        pos = pos + 0.5 * (targets - pos)
    np.testing.assert_allclose(pos, quad + 25.0, atol=1.0)
    assert all(c is not None and c.area == pytest.approx(2500.0, rel=0.05) for c in beh.cells)
    assert beh.has_cell.all()


def test_coincident_agents_split_their_cell() -> None:
    beh = Voronoi(region=SQUARE, speed=1.0)
    targets = beh.compute_cells(make_ctx([[40.0, 30.0], [40.0, 30.0]]), np.arange(2))
    assert beh.cells[0].area + beh.cells[1].area == pytest.approx(SQUARE.area, rel=1e-4)
    assert targets[0][0] < 40.0 < targets[1][0]  # lower index takes the west side


def test_isolated_agent_heads_for_region_centroid() -> None:
    ctx = make_ctx([[10.0, 10.0], [90.0, 90.0]], pairs=[])
    beh = Voronoi(region=SQUARE, speed=1.5)
    grid = beh.objective(ctx, np.array([0])).render(DOMAIN)[0]
    course, s = argmax_cs(grid)
    assert ang_diff(course, 45.0) <= 0.5
    assert DOMAIN.speed_grid(np.array([2.0]))[0, s] == pytest.approx(1.5)
    np.testing.assert_allclose(beh.centroids[0], [50.0, 50.0])
    assert grid.max() == pytest.approx(100.0) and grid.min() >= 0.0


def test_non_neighbour_does_not_change_own_cell() -> None:
    pos = np.array([[20.0, 50.0], [60.0, 50.0], [90.0, 90.0]])
    pairs = [(0, 1), (1, 0), (1, 2), (2, 1)]  # 0 and 2 cannot hear each other
    beh = Voronoi(region=SQUARE, speed=1.0)
    before = beh.objective(make_ctx(pos, pairs=pairs), np.arange(3)).render(DOMAIN)
    cell0 = beh.cells[0]
    moved = pos.copy()
    moved[2] = [25.0, 55.0]  # right next to agent 0, but unheard
    after = beh.objective(make_ctx(moved, pairs=pairs), np.arange(3)).render(DOMAIN)
    assert beh.cells[0].equals(cell0)
    np.testing.assert_array_equal(after[0], before[0])
    assert not beh.cells[1].equals(cell0)
    assert not np.array_equal(after[1], before[1])  # agent 1 does hear agent 2


def test_allowed_options_drop_other_roles_from_the_partition() -> None:
    pos = np.array([[25.0, 50.0], [75.0, 50.0]])
    ctx = make_ctx(pos, option=np.array([0, 1]))
    beh = Voronoi(region=SQUARE, speed=1.0, allowed_options=(0,))
    beh.compute_cells(ctx, np.array([0]))
    assert beh.cells[0].equals(SQUARE)  # agent 1 loiters: not a patrol neighbour
    both = Voronoi(region=SQUARE, speed=1.0)
    both.compute_cells(ctx, np.array([0]))
    assert both.cells[0].area == pytest.approx(5000.0)
    with pytest.raises(ValueError, match="neighbor_filter"):
        Voronoi(region=SQUARE, speed=1.0, neighbor_filter=lambda option: option == 0
                ).compute_cells(ctx, np.array([0]))


def test_the_neighbour_rule_inside_the_cells_call_is_neighbor_rows() -> None:
    # agent_cells applies the neighbour rule (no self-reports, allowed options, the
    # filter) in its own compiled call: the same cells as handing it neighbor_rows'
    # mask. Agent 0 also holds a report of itself and of a loiterer (option 1).
    rng = np.random.default_rng(5)
    pos = rng.uniform(0.0, 100.0, (6, 2))
    option = np.array([0, 0, 1, 0, 0, 1])
    pairs = [*all_pairs(6), (0, 0), (3, 3)]
    ctx = make_ctx(pos, option=option, pairs=pairs)
    pieces = Region(SQUARE).pieces
    agents = np.array([4, 0, 3])
    for allowed, filt in ((None, None), ((0,), None), ((0,), lambda c: c.index != 1)):
        keep = neighbor_rows(ctx.contacts, allowed_options=allowed, neighbor_filter=filt)
        a = agent_cells(ctx.position, ctx.contacts, agents, pieces, keep)
        b = agent_cells(ctx.position, ctx.contacts, agents, pieces, allowed_options=allowed,
                        neighbor_filter=filt)
        for x, y in zip(a.__dict__.values(), b.__dict__.values(), strict=True):
            np.testing.assert_array_equal(x, y)
    assert not keep[(ctx.contacts.owner == 0) & (ctx.contacts.index == 0)].any()
    assert not keep[ctx.contacts.option == 1].any() and not keep[ctx.contacts.index == 1].any()
    every = agent_cells(ctx.position, ctx.contacts, agents, pieces,
                        np.ones(len(ctx.contacts), dtype=bool))  # a self-report does not cut
    assert every.area.sum() < a.area.sum()  # the loiterers and agent 1 now cut
    with pytest.raises(ValueError, match="either keep or the neighbour rule"):
        agent_cells(ctx.position, ctx.contacts, agents, pieces, keep, allowed_options=(0,))
    with pytest.raises(ValueError, match="keep must be"):
        agent_cells(ctx.position, ctx.contacts, agents, pieces, keep[:-1])


def test_agent_outside_region_heads_into_it() -> None:
    beh = Voronoi(region=SQUARE, speed=1.0)
    # Alone and outside: the whole region is its cell, so it heads for the centroid.
    beh.compute_cells(make_ctx([[-100.0, 50.0]], pairs=[]), np.array([0]))
    np.testing.assert_allclose(beh.centroids[0], [50.0, 50.0])
    # Outside with a neighbour inside that owns all of the region: nearest region point.
    ctx = make_ctx([[-100.0, 50.0], [10.0, 50.0]])
    targets = beh.compute_cells(ctx, np.array([0, 1]))
    assert beh.cells[0].is_empty
    np.testing.assert_allclose(targets[0], [0.0, 50.0])
    course, _ = argmax_cs(beh.objective(ctx, np.array([0])).render(DOMAIN)[0])
    assert ang_diff(course, 90.0) <= 0.5


def test_capture_radius_stops_and_region_can_move() -> None:
    beh = Voronoi(region=SQUARE, speed=1.0, capture_radius=5.0)
    ctx = make_ctx([[52.0, 49.0]], pairs=[])
    grid = beh.objective(ctx, np.array([0])).render(DOMAIN)[0]
    assert np.all(grid[:, 0] == grid.max())  # stop, any course
    beh.set_region(box(200.0, 0.0, 300.0, 100.0))
    course, s = argmax_cs(beh.objective(ctx, np.array([0])).render(DOMAIN)[0])
    assert ang_diff(course, 90.0) <= 1.0 and s > 0
    with pytest.raises(ValueError, match="region"):
        beh.set_region(Polygon())
    with pytest.raises(ValueError, match="speed"):
        Voronoi(region=SQUARE, speed=-1.0)


# -- Voronoi search -------------------------------------------------------------------
def test_a_translated_region_is_the_moved_polygon_split_anew() -> None:
    # A convex ring moved: the same pieces, float for float, as splitting the moved
    # polygon; the polygon is built on demand; the original stays where it was.
    disc = Region(Point(0.0, 0.0).buffer(60.0, quad_segs=8))
    moved = disc.translated(123.25, -40.5)
    ring = shapely.get_coordinates(disc.polygon) + np.array([123.25, -40.5])
    want = convex_pieces(shapely.polygons(ring))
    np.testing.assert_array_equal(moved.pieces.vertices, want.vertices)
    np.testing.assert_array_equal(moved.pieces.lo, want.lo)
    np.testing.assert_array_equal(moved.pieces.hi, want.hi)
    np.testing.assert_array_equal(shapely.get_coordinates(moved.polygon), ring)
    assert moved.offset == (123.25, -40.5) and disc.offset == (0.0, 0.0)
    assert disc.pieces.vertices[:, 0].max() == pytest.approx(60.0)
    assert moved.same_as(disc.translated(123.25, -40.5)) and not moved.same_as(disc)
    with pytest.raises(ValueError, match="finite"):
        disc.translated(np.nan, 0.0)
    with pytest.raises(ValueError, match="region"):
        Region(Polygon())


def test_a_search_shares_the_cells_of_a_translated_region() -> None:
    region = Region(SQUARE).translated(50.0, 0.0)
    patrol = Voronoi(region=region, speed=1.0)
    search = VoronoiSearch(region=region, speed=1.0, grid_resolution_m=10.0,
                           revisit_time_s=100.0, grid_bounds=(0.0, 0.0, 200.0, 100.0),
                           share_cells_with=patrol)
    ctx = make_ctx([[60.0, 50.0], [130.0, 50.0]])
    for b in (patrol, search):
        b.reset(2)
    patrol.compute_cells(ctx, np.arange(2))
    shared = patrol.cells_for(ctx, np.arange(2), search._region, search.allowed_options)
    assert shared is not None
    assert shared.polygon(0).bounds == pytest.approx((50.0, 0.0, 95.0, 100.0))
    elsewhere = Region(SQUARE).translated(60.0, 0.0)
    assert patrol.cells_for(ctx, np.arange(2), elsewhere, None) is None


def _search(**kw) -> VoronoiSearch:
    return VoronoiSearch(region=SQUARE, speed=1.0, grid_resolution_m=10.0,
                         revisit_time_s=100.0, **kw)


def test_grid_geometry_exposed() -> None:
    s = _search()
    assert s.shape == (10, 10) and s.resolution == 10.0
    np.testing.assert_array_equal(s.origin, [0.0, 0.0])
    assert s.xs[0] == 5.0 and s.ys[-1] == 95.0
    np.testing.assert_array_equal(s.cell_of(np.array([[12.0, 37.0]])), [[3, 1]])


def test_search_target_is_oldest_cell_inside_own_cell() -> None:
    rng = np.random.default_rng(11)
    s = _search()
    ctx = make_ctx([[25.0, 50.0], [75.0, 50.0]], t=200.0)
    s.reset(2)
    s.last_visit[:] = rng.uniform(100.0, 200.0, (2, *s.shape))
    targets = s.compute_targets(ctx, np.arange(2))  # no update: planted history stays
    X, _ = np.meshgrid(s.xs, s.ys)
    for i in range(2):
        cell = s.cells[i]
        assert cell.buffer(1e-6).contains(Point(targets[i]))
        mine = (X < 50.0) if i == 0 else (X > 50.0)
        age = 200.0 - s.last_visit[i]
        r, c = s.target_index[i]
        assert age[r, c] == pytest.approx(age[mine].max())
    assert targets[0][0] < 50.0 < targets[1][0]


@settings(max_examples=30, deadline=None, derandomize=True)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 6), scaled=st.booleans())
def test_search_target_is_the_best_covered_centre(seed: int, n: int, scaled: bool) -> None:
    # Against the definition on shapely's cells: the highest value among the grid centres
    # the cell covers (ties within 1e-9 to the nearest, then to the lowest flat index).
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0.0, 100.0, (n, 2))
    s = _search(distance_scale_m=30.0 if scaled else None)
    s.reset(n)
    s.last_visit[:] = np.round(rng.uniform(0.0, 150.0, (n, *s.shape)), 0)  # many ties
    ctx = make_ctx(pos, t=200.0)
    s.compute_targets(ctx, np.arange(n))
    X, Y = np.meshgrid(s.xs, s.ys)
    for i in range(n):
        cell = _cell_by_definition(pos[i], np.delete(pos, i, axis=0), SQUARE)
        inside = cell.buffer(1e-9).covers(shapely.points(X, Y))
        dist = np.hypot(X - pos[i, 0], Y - pos[i, 1])
        value = np.clip(200.0 - s.last_visit[i], 0.0, 100.0)
        if scaled:
            value = value / (1.0 + dist / 30.0)
        value = np.where(inside, value, -np.inf)
        best = value >= value.max() - 1e-9
        r, c = np.unravel_index(int(np.argmin(np.where(best, dist, np.inf))), value.shape)
        assert s.target_index[i].tolist() == [r, c]


def test_visiting_marks_cells_for_the_right_agent() -> None:
    s = _search()
    # Agent 1 heard of agent 2 (report sent 4 s ago); agent 0 heard of nobody.
    ctx = make_ctx([[12.0, 12.0], [55.0, 55.0], [85.0, 85.0]], pairs=[(1, 2)], t=10.0, age=4.0)
    s.update(ctx)
    v = s.value_grid(10.0)
    assert v[0, 1, 1] == 0.0  # own cell, just visited
    assert v[0, 8, 8] == 100.0  # never visited: saturated
    assert v[1, 8, 8] == pytest.approx(4.0)  # agent 2's report, 4 s old
    assert v[0, 8, 8] == 100.0 and v[2, 1, 1] == 100.0  # others' grids untouched
    assert np.isfinite(v).all()
    assert s.value_grid(500.0).max() == 100.0  # saturates
    # The visited cell is no longer the target; the nearest unvisited one is.
    target = s.compute_targets(ctx, np.array([0]))[0]
    r, c = s.cell_of(target[None])[0]
    assert v[0, r, c] == 100.0
    assert np.hypot(*(target - ctx.position[0])) < 25.0


def test_single_searcher_covers_its_region() -> None:
    region = box(0.0, 0.0, 60.0, 60.0)
    s = VoronoiSearch(region=region, speed=2.0, grid_resolution_m=10.0, revisit_time_s=1000.0)
    pos = np.array([[5.0, 5.0]])
    for k in range(200):
        ctx = make_ctx(pos, pairs=[], t=float(k))
        course, si = argmax_cs(s.objective(ctx, np.array([0])).render(DOMAIN)[0])
        spd = DOMAIN.speed_grid(ctx.speed_max)[0, si]
        pos = pos + velocity(course, spd)[None] * 1.0
    visited = np.isfinite(s.last_visit[0]).mean()
    assert visited > 0.9


def test_external_value_grid_overrides_age() -> None:
    s = _search()
    s.reset(2)
    ctx = make_ctx([[25.0, 50.0], [75.0, 50.0]])
    vals = np.zeros((2, *s.shape))
    vals[0, 2, 8] = 5.0  # best overall, but in agent 1's cell
    vals[0, 7, 3] = 3.0  # best within agent 0's cell
    s.set_value_grid(vals)
    s.compute_targets(ctx, np.arange(2))
    assert s.target_index[0].tolist() == [7, 3]
    with pytest.raises(ValueError, match="shape"):
        s.set_value_grid(np.zeros((3, 2, 2)))
    with pytest.raises(ValueError, match="finite"):
        s.set_value_grid(np.full((2, *s.shape), np.nan))
    s.set_value_grid(None)
    assert s.value_grid(0.0).max() == 100.0
    with pytest.raises(ValueError, match="grid_resolution_m"):
        VoronoiSearch(region=SQUARE, speed=1.0, grid_resolution_m=0.0)


# -- through the helm -------------------------------------------------------------------
def test_helm_disperses_a_clustered_fleet() -> None:
    from console.agents.ivp.helm import Helm

    lloyd = Voronoi(region=SQUARE, speed=2.0, capture_radius=3.0)
    avoid = AvoidCollision(priority=100.0, pwt_outer_dist=60.0, pwt_inner_dist=15.0,
                           min_util_cpa_dist=5.0, max_util_cpa_dist=20.0, cpa_horizon_s=20.0)
    helm = Helm(DOMAIN, [lloyd, avoid], np.array([[1, 1]]))
    pos = np.array([[10.0, 10.0], [20.0, 10.0], [10.0, 20.0], [20.0, 20.0]])
    heading, speed = np.zeros(4), np.zeros(4)
    closest = np.inf
    for k in range(150):
        ctx = make_ctx(pos, heading, speed, t=float(k))
        out = helm.decide(ctx)
        heading, speed = out.course, out.speed
        pos = pos + velocity(heading, speed) * 1.0
        gaps = np.hypot(*(pos[:, None] - pos[None]).transpose(2, 0, 1))
        closest = min(closest, gaps[np.triu_indices(4, 1)].min())
    assert closest > 5.0
    quad = np.array([[25.0, 25.0], [75.0, 25.0], [25.0, 75.0], [75.0, 75.0]])
    np.testing.assert_allclose(pos, quad, atol=6.0)


def _swap_sides(with_avoid: bool) -> float:
    """Two boats bound for each other's side of the field, head-on; closest gap (m)."""
    from console.agents.ivp.helm import Helm

    east = Voronoi("east", region=box(150.0, 0.0, 200.0, 100.0), speed=2.0, allowed_options=(0,))
    west = Voronoi("west", region=box(0.0, 0.0, 50.0, 100.0), speed=2.0, allowed_options=(1,))
    avoid = AvoidCollision(priority=150.0)
    helm = Helm(DOMAIN, [east, west, avoid], np.array([[1, 0, int(with_avoid)],
                                                       [0, 1, int(with_avoid)]]))
    pos = np.array([[25.0, 50.0], [175.0, 50.0]])
    option = np.array([0, 1])
    heading, speed = np.array([90.0, 270.0]), np.zeros(2)
    closest = np.inf
    for k in range(120):
        out = helm.decide(make_ctx(pos, heading, speed, option=option, t=float(k)))
        heading, speed = out.course, out.speed
        pos = pos + velocity(heading, speed) * 1.0
        closest = min(closest, float(np.hypot(*(pos[0] - pos[1]))))
    assert pos[0, 0] > 150.0 and pos[1, 0] < 50.0  # both got across
    return closest


def test_helm_avoids_a_head_on_swap() -> None:
    assert _swap_sides(with_avoid=False) < 5.0
    assert _swap_sides(with_avoid=True) > 30.0
