"""Utility shapes and closed-loop behaviour of Waypoint, Loiter, Trail, Intercept,
MoveToRegion and OpRegion."""

from __future__ import annotations

import numpy as np
import pytest

from console.agents.behaviors import Intercept, Loiter, MoveToRegion, OpRegion, Trail, Waypoint
from console.agents.behaviors._common import HALF, steer_course, steer_toward
from console.agents.contacts import Contacts
from console.agents.ivp import (
    Behavior,
    Helm,
    HelmContext,
    IvPDomain,
    Objective,
    course_peak,
    solve,
    speed_peak,
)
from console.agents.ivp import steer as steer_module

DOMAIN = IvPDomain()  # 360 courses × 21 speeds
VMAX = 2.0  # m/s, so the speed grid step is 0.1 m/s


def ctx_for(position, heading=None, *, t: float = 0.0, vmax: float = VMAX) -> HelmContext:
    pos = np.atleast_2d(np.asarray(position, dtype=float))
    n = pos.shape[0]
    return HelmContext(
        t=t, position=pos, heading=np.zeros(n) if heading is None else np.asarray(heading),
        speed=np.zeros(n), speed_max=np.full(n, vmax), option=np.zeros(n, dtype=int),
        contacts=Contacts.empty(n), domain=DOMAIN,
    )


def decide_one(b: Behavior, ctx: HelmContext) -> tuple[np.ndarray, np.ndarray]:
    """Course (deg) and speed (m/s) of every agent with only ``b`` running."""
    agents = np.arange(ctx.n_agents)
    obj = b.objective(ctx, agents)
    dec = solve(DOMAIN, [obj], np.ones((ctx.n_agents, 1)), ctx.speed_max)
    return dec.course, dec.speed


def run_closed_loop(helm: Helm, position, *, steps: int, dt: float = 1.0, record=None):
    """Move agents at the helm's course and speed (ideal vehicle) for ``steps`` ticks."""
    pos = np.atleast_2d(np.asarray(position, dtype=float)).copy()
    heading = np.zeros(len(pos))
    for k in range(steps):
        ctx = ctx_for(pos, heading, t=k * dt)
        res = helm.decide(ctx)
        if record is not None:
            record(k, ctx, res)
        h = np.radians(res.course)
        pos += (res.speed * dt)[:, None] * np.stack([np.sin(h), np.cos(h)], axis=1)
        heading = res.course
    return pos


# -- Waypoint ---------------------------------------------------------------------------
def test_waypoint_peaks_at_bearing_and_speed():
    wp = Waypoint(speed=1.5)
    wp.set_targets(np.array([[100.0, 100.0], [-1.0, 100.0], [0.0, -50.0]]))
    course, speed = decide_one(wp, ctx_for(np.zeros((3, 2))))
    # bearing to (−1, 100) is 359.43° → nearest grid course 359, not 0 (wrap).
    np.testing.assert_array_equal(course, [45.0, 359.0, 180.0])
    np.testing.assert_allclose(speed, 1.5)
    obj = wp.objective(ctx_for(np.zeros((3, 2))), np.arange(3))
    c = obj.course[1]
    assert c[359] > c[0] > c[1] > c[180] and c[180] > 0  # basewidth 180 keeps some utility
    assert c.argmin() == 179  # the antipode of 359.43° lies between 179° and 180°


def test_waypoint_advances_captures_slips_and_finishes():
    wp = Waypoint(speed=1.0, capture_radius=3.0, slip_radius=15.0)
    wp.reset(1)
    wp.set_points(0, np.array([[0.0, 10.0], [0.0, 30.0], [30.0, 30.0]]))
    assert wp.active(ctx_for([[0, 0]]), np.array([0]))[0]
    wp.objective(ctx_for([[0.0, 8.0]]), np.array([0]))  # within 3 m of the first point
    assert wp.index[0] == 1
    wp.objective(ctx_for([[5.0, 22.0]]), np.array([0]))  # 9.4 m: inside slip, closing
    assert wp.index[0] == 1
    wp.objective(ctx_for([[9.0, 24.0]]), np.array([0]))  # range opened: passing → slip
    assert wp.index[0] == 2 and not wp.done[0]
    np.testing.assert_array_equal(wp.target[0], [30.0, 30.0])
    wp.objective(ctx_for([[29.0, 29.0]]), np.array([0]))
    assert wp.done[0] and not wp.active(ctx_for([[29.0, 29.0]]), np.array([0]))[0]


def test_waypoint_repeat_cycles():
    wp = Waypoint(speed=1.0, repeat=True)
    wp.reset(1)
    wp.set_points(0, np.array([[0.0, 10.0], [0.0, 20.0]]))
    wp.objective(ctx_for([[0.0, 10.0]]), np.array([0]))
    wp.objective(ctx_for([[0.0, 20.0]]), np.array([0]))
    assert wp.index[0] == 0 and not wp.done[0]


def test_waypoint_set_targets_keeps_standing_targets():
    wp = Waypoint(speed=1.0)
    wp.set_targets(np.array([[0.0, 10.0], [0.0, 50.0]]))
    wp.objective(ctx_for([[0.0, 9.0], [0.0, 0.0]]), np.arange(2))
    np.testing.assert_array_equal(wp.done, [True, False])
    wp.set_targets(np.array([[0.0, 10.0], [0.0, 50.0]]))  # unchanged: still done
    np.testing.assert_array_equal(wp.done, [True, False])
    wp.set_targets(np.array([[5.0, 10.0], [0.0, 50.0]]))  # moved: go again
    np.testing.assert_array_equal(wp.has_target, [True, True])
    np.testing.assert_array_equal(wp.target, [[5.0, 10.0], [0.0, 50.0]])


def test_waypoint_lead_point_pulls_onto_trackline():
    wp = Waypoint(speed=1.0, lead=20.0)
    wp.reset(1)
    wp.set_points(0, np.array([[0.0, 0.0], [0.0, 100.0]]))
    wp.objective(ctx_for([[0.0, 0.0]]), np.array([0]))  # reach the first: line 0→100
    course, _ = decide_one(wp, ctx_for([[10.0, 50.0]]))
    # aim at (0, 70): bearing atan2(−10, 20) = 333.43°
    assert course[0] == 333.0


def test_waypoint_closed_loop_visits_all_points():
    wp = Waypoint(speed=2.0, capture_radius=3.0)
    helm = Helm(DOMAIN, [wp], np.ones((1, 1)))
    helm.reset(2)
    wp.set_points(0, np.array([[50.0, 0.0], [50.0, 50.0]]))
    wp.set_points(1, np.array([[-40.0, -40.0]]))
    final = run_closed_loop(helm, [[0.0, 0.0], [0.0, 0.0]], steps=80)
    assert wp.done.all()
    assert np.hypot(*(final[0] - [50, 50])) <= 3.0
    assert np.hypot(*(final[1] - [-40, -40])) <= 3.0


# -- Loiter -------------------------------------------------------------------------------
SQUARE_CCW = np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 100.0], [0.0, 100.0]])


@pytest.mark.parametrize("vertices", [SQUARE_CCW, SQUARE_CCW[::-1]])
@pytest.mark.parametrize("clockwise", [True, False])
def test_loiter_enters_at_nearest_vertex_and_circulates(vertices, clockwise):
    lo = Loiter(vertices, speed=1.5, clockwise=clockwise, capture_radius=5.0)
    helm = Helm(DOMAIN, [lo], np.ones((1, 1)))
    visited: list[tuple[float, float]] = []

    def record(k, ctx, res):
        v = tuple(lo.target(1)[0])
        if not visited or visited[-1] != v:
            visited.append(v)

    run_closed_loop(helm, [[120.0, 110.0]], steps=400, record=record)
    assert visited[0] == (100.0, 100.0)  # nearest vertex
    cw = [(100.0, 100.0), (100.0, 0.0), (0.0, 0.0), (0.0, 100.0)]
    order = cw if clockwise else [cw[0], *cw[:0:-1]]
    assert len(visited) >= 6
    expected = [order[i % 4] for i in range(len(visited))]
    assert visited == expected


def test_loiter_course_and_speed():
    lo = Loiter(SQUARE_CCW, speed=1.2)
    course, speed = decide_one(lo, ctx_for([[-30.0, -30.0]]))
    assert course[0] == 45.0 and speed[0] == pytest.approx(1.2)
    with pytest.raises(ValueError, match="polygon_vertices"):
        Loiter(np.zeros((2, 2)), speed=1.0)
    with pytest.raises(ValueError, match="area"):
        Loiter(np.array([[0, 0], [1, 1], [2, 2]]), speed=1.0)


# -- Trail / Intercept ----------------------------------------------------------------------
def _contact(n: int, pos=(0.0, 0.0), heading=90.0, speed=1.0):
    return (np.tile(pos, (n, 1)), np.full(n, heading), np.full(n, speed), np.ones(n, bool))


def test_trail_chases_then_matches_speed():
    tr = Trail(range_m=20.0, relative_angle_deg=180.0, speed_max_factor=0.8, nm_radius=10.0)
    agents = np.array([[-100.0, 0.0], [-20.0, 0.0], [-25.0, 0.0], [-15.0, 0.0], [-20.0, 50.0]])
    tr.set_target(*_contact(5))
    np.testing.assert_allclose(tr.trail_point(np.array([0])), [[-20.0, 0.0]], atol=1e-9)
    course, speed = decide_one(tr, ctx_for(agents))
    assert course[0] == 90.0 and speed[0] == pytest.approx(1.6)  # chase at 0.8 × 2 m/s
    assert course[1] == 90.0 and speed[1] == pytest.approx(1.0)  # in position: match
    assert speed[2] > 1.0 and speed[3] < 1.0  # lagging → faster, ahead → slower
    assert course[4] == 180.0  # far off the point: head straight for it
    tr.set_target(*_contact(5)[:3], np.array([True, False, True, True, True]))
    np.testing.assert_array_equal(tr.active(ctx_for(agents), np.arange(5)),
                                  [True, False, True, True, True])


def test_intercept_heads_for_lead_point():
    it = Intercept(lead_time_s=10.0)
    it.set_target(*_contact(2, heading=0.0, speed=2.0))  # lead point (0, 20)
    course, speed = decide_one(it, ctx_for([[20.0, 20.0], [0.0, -50.0]]))
    np.testing.assert_array_equal(course, [270.0, 0.0])
    np.testing.assert_allclose(speed, VMAX)
    it.set_target(*_contact(2, heading=0.0, speed=2.0), lead=np.array([0.0, 10.0]))
    np.testing.assert_allclose(it.lead_point(np.arange(2)), [[0.0, 0.0], [0.0, 20.0]])
    by_dist = Intercept(lead_distance=30.0, speed=1.0)
    by_dist.set_target(*_contact(1, heading=90.0, speed=0.0))
    np.testing.assert_allclose(by_dist.lead_point(np.array([0])), [[30.0, 0.0]], atol=1e-9)
    with pytest.raises(ValueError, match="exactly one"):
        Intercept(lead_time_s=1.0, lead_distance=1.0)
    with pytest.raises(ValueError, match="heading"):
        it.set_target(np.zeros((2, 2)), np.array([np.nan, 0.0]), np.zeros(2), np.ones(2))


def test_clearing_a_target_is_setting_none_valid() -> None:
    # clear_target leaves the state set_target leaves with zero targets, no valid row and
    # no lead; a fleet of another size is resized.
    for make in (lambda: Trail(range_m=20.0), lambda: Intercept(lead_time_s=10.0)):
        cleared, set_ = make(), make()
        for b in (cleared, set_):
            b.set_target(*_contact(3, pos=(5.0, 7.0), speed=2.0))
        if isinstance(cleared, Intercept):
            cleared.set_target(*_contact(3), lead=np.array([1.0, 2.0, 3.0]))
        cleared.clear_target(3)
        set_.set_target(np.zeros((3, 2)), np.zeros(3), np.zeros(3), np.zeros(3, bool))
        for name in ("target_position", "target_heading", "target_speed", "target_valid"):
            np.testing.assert_array_equal(getattr(cleared, name), getattr(set_, name))
        if isinstance(cleared, Intercept):
            np.testing.assert_array_equal(cleared.lead, set_.lead)
        assert not cleared.active(ctx_for(np.zeros((3, 2))), np.arange(3)).any()
        cleared.clear_target(5)
        assert cleared.n_agents == 5 and cleared.target_valid.shape == (5,)


# -- MoveToRegion / OpRegion -------------------------------------------------------------------
def test_move_to_region_until_inside():
    mv = MoveToRegion(np.array([[100, 100], [200, 100], [200, 200], [100, 200]]), speed=1.0)
    ctx = ctx_for([[0.0, 0.0], [150.0, 150.0]])
    run = mv.active(ctx, np.arange(2))
    np.testing.assert_array_equal(run, [True, False])
    np.testing.assert_array_equal(mv.inside, [False, True])
    course, speed = decide_one(mv, ctx_for([[0.0, 0.0]]))
    assert course[0] == 45.0 and speed[0] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="polygon"):
        MoveToRegion(np.array([[0, 0], [1, 0]]))


def test_op_region_shapes():
    op = OpRegion(SQUARE_CCW, buffer_m=20.0)
    agents = np.array([[50.0, 50.0], [95.0, 50.0], [130.0, 50.0], [50.0, 100.0]])
    ctx = ctx_for(agents)
    np.testing.assert_array_equal(op.active(ctx, np.arange(4)), [False, True, True, True])
    c = op.objective(ctx, np.arange(4)).course
    assert np.all(c[0] == 100.0)  # well inside: flat, no bias
    # 5 m from the east edge: inward (west, 270) and parallel courses keep 100,
    # straight out (east, 90) falls to 100 · (5/20) = 25.
    assert c[1, 270] == c[1, 0] == c[1, 180] == 100.0
    assert c[1, 90] == pytest.approx(25.0)
    assert c[2].argmax() == 270 and c[2, 90] == 0.0  # outside by > buffer: peak inward
    assert c[3, 90] == 100.0 and c[3, 0] == 0.0  # on the north edge: never out


def test_op_region_overrides_a_waypoint_that_leads_out():
    wp = Waypoint(speed=1.0, priority=100.0)
    op = OpRegion(SQUARE_CCW, buffer_m=20.0, priority=200.0)
    helm = Helm(DOMAIN, [wp, op], np.ones((1, 2)))
    helm.reset(1)
    wp.set_targets(np.array([[300.0, 50.0]]))
    res = helm.decide(ctx_for([[99.0, 50.0]]))
    assert res.course[0] in (0.0, 180.0)  # along the edge, not out through it
    final = run_closed_loop(helm, [[50.0, 50.0]], steps=200)
    assert 0.0 <= final[0, 0] <= 100.0 and 0.0 <= final[0, 1] <= 100.0


def test_behaviours_are_local():
    """Agent 0's objective does not change when another agent's state does."""
    rng = np.random.default_rng(7)
    pos = rng.uniform(-50, 150, (4, 2))
    moved = pos.copy()
    moved[1:] += 30.0

    def build():
        wp = Waypoint(speed=1.0)
        wp.set_targets(rng.uniform(0, 100, (4, 2)))
        tr = Trail(range_m=10.0)
        tr.set_target(*_contact(4))
        it = Intercept(lead_distance=5.0)
        it.set_target(*_contact(4))
        return [wp, tr, it, Loiter(SQUARE_CCW, speed=1.0), MoveToRegion(SQUARE_CCW),
                OpRegion(SQUARE_CCW, buffer_m=500.0)]

    state = rng.bit_generator.state
    first = build()
    rng.bit_generator.state = state
    second = build()
    for a, b in zip(first, second, strict=True):
        oa = a.objective(ctx_for(pos), np.arange(4))
        ob = b.objective(ctx_for(moved), np.arange(4))
        np.testing.assert_array_equal(oa.take([0]).render(DOMAIN), ob.take([0]).render(DOMAIN))


def test_steering_is_the_waypoint_pair_of_zaic_peaks() -> None:
    ctx = ctx_for(np.zeros((4, 2)))
    agents = np.array([0, 1, 3])
    course, speed = np.array([10.0, 359.5, 181.0]), np.array([1.0, -2.0, 9.0])
    arrived = np.array([False, False, True])
    obj = steer_course(ctx, agents, course, speed, course_basewidth_deg=120.0,
                       arrived=arrived)
    vmax = ctx.speed_max[agents]
    want_course = course_peak(ctx.domain, course, peakwidth=0, basewidth=120.0, maxutil=HALF)
    want_course[2] = HALF  # arrived: no course preference, and content to stop
    summit = np.where(arrived, 0.0, np.clip(speed, 0.0, vmax))
    want_speed = speed_peak(ctx.domain.speed_grid(vmax), summit, peakwidth=0,
                            basewidth=vmax, maxutil=HALF)
    np.testing.assert_array_equal(obj.course, want_course)
    np.testing.assert_array_equal(obj.speed, want_speed)
    with pytest.raises(ValueError, match="course_deg"):
        steer_course(ctx, agents, np.array([0.0, np.nan, 0.0]), 1.0)
    with pytest.raises(ValueError, match="speed"):
        steer_course(ctx, agents, 0.0, np.ones(2))


def test_a_steering_row_is_written_and_read_in_its_named_columns() -> None:
    # The one writer and the one reader of the five columns agree with the names.
    rows = np.zeros((2, steer_module.STEER_COLUMNS))
    steer_module._set_steer_row(rows, 1, 33.0, 1.25, 2.0, 90.0, True)
    assert rows[0].tolist() == [0.0] * steer_module.STEER_COLUMNS
    assert rows[1, steer_module.STEER_COURSE] == 33.0
    assert rows[1, steer_module.STEER_SUMMIT] == 1.25
    assert rows[1, steer_module.STEER_VMAX] == 2.0
    assert rows[1, steer_module.STEER_BASEWIDTH] == 90.0
    assert rows[1, steer_module.STEER_ARRIVED] == 1.0
    assert steer_module._steer_row(rows, 1) == (33.0, 90.0, True, 2.0, 1.25)
    assert steer_module._steer_row(rows, 0) == (0.0, 0.0, False, 0.0, 0.0)


def test_the_solve_evaluates_steering_rows_as_their_rendered_parts() -> None:
    # The solver adds a steering objective from its five numbers an agent; the same
    # objective handed as its rendered course and speed parts must give the same
    # decisions and utilities, bit for bit (float32 weights that round, a grid term
    # after it, an arrived agent, a target behind and one within the capture radius).
    rng = np.random.default_rng(3)
    pos = rng.uniform(-50.0, 50.0, (6, 2))
    ctx = ctx_for(pos, vmax=1.7)
    agents = np.arange(6)
    targets = pos + rng.uniform(-30.0, 30.0, (6, 2))
    targets[4] = pos[4] + 0.5  # inside the capture radius: content to stop
    steer = steer_toward(ctx, agents, targets, rng.uniform(0.0, 2.5, 6),
                         course_basewidth_deg=97.0, capture_radius=1.0)
    assert steer.steer is not None and steer.steer.shape == (6, 5)
    parts = Objective.couple(np.array(steer.course), np.array(steer.speed))
    assert parts.steer is None
    grid = Objective.of_grid(rng.uniform(0.0, 100.0, (6, 360, 21)).astype(np.float32))
    weights = np.column_stack([rng.uniform(0.1, 3.0, 6), rng.uniform(0.1, 3.0, 6)])
    for with_grid in (False, True):
        objs = [steer, grid] if with_grid else [steer]
        same = [parts, grid] if with_grid else [parts]
        w = weights[:, :len(objs)]
        a, b = solve(DOMAIN, objs, w, ctx.speed_max), solve(DOMAIN, same, w, ctx.speed_max)
        np.testing.assert_array_equal(a.course_index, b.course_index)
        np.testing.assert_array_equal(a.speed_index, b.speed_index)
        np.testing.assert_array_equal(a.utility, b.utility)
    assert a.speed[4] == 0.0  # arrived: the speed peak is at 0
    np.testing.assert_array_equal(steer.take([1, 4]).render(DOMAIN),
                                  parts.take([1, 4]).render(DOMAIN))


def test_a_steering_objective_is_immutable_and_checks_its_targets() -> None:
    ctx = ctx_for(np.zeros((2, 2)))
    obj = steer_course(ctx, np.arange(2), 30.0, 1.0)
    with pytest.raises(AttributeError, match="immutable"):
        obj.course = np.zeros((2, 360))  # type: ignore[misc]
    with pytest.raises(ValueError, match="read-only"):
        obj.course[0, 0] = 1.0  # the rendered parts are not the solver's input
    with pytest.raises(ValueError, match="targets"):
        steer_toward(ctx, np.arange(2), np.zeros((3, 2)), 1.0)
    with pytest.raises(ValueError, match="targets must be finite"):
        steer_toward(ctx, np.arange(2), np.array([[1.0, 1.0], [np.nan, 0.0]]), 1.0)
    with pytest.raises(ValueError, match="speed"):
        steer_toward(ctx, np.arange(2), np.ones((2, 2)), np.array([1.0, np.inf]))
    with pytest.raises(ValueError, match="steering objective is over"):
        obj.check_domain(IvPDomain(36, 21))


def test_objectives_pickle_and_copy() -> None:
    # A simulation is deep-copied (check_scenario) and results cross processes: an
    # immutable objective must still rebuild, steering rows and parts alike.
    import copy
    import pickle

    ctx = ctx_for(np.array([[0.0, 0.0], [5.0, 5.0]]))
    steer = steer_toward(ctx, np.arange(2), np.array([[10.0, 0.0], [5.0, 5.2]]), 1.5,
                         capture_radius=1.0)
    grid = Objective.of_grid(np.arange(2 * 360 * 21, dtype=np.float32).reshape(2, 360, 21))
    for obj in (steer, grid, Objective.couple(np.ones((2, 360)), np.ones((2, 21)), "max")):
        for twin in (pickle.loads(pickle.dumps(obj)), copy.deepcopy(obj), copy.copy(obj)):
            assert type(twin) is Objective and twin.coupling == obj.coupling
            np.testing.assert_array_equal(twin.render(DOMAIN), obj.render(DOMAIN))
            assert (twin.steer is None) == (obj.steer is None)
