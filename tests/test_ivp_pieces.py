"""ZAIC-style builders: shapes, wrap at 360°, and agreement with PiecewiseLinear."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from console.agents.ivp import IvPDomain, pieces

SETTINGS = settings(max_examples=30, deadline=None, derandomize=True)
DOMAIN = IvPDomain()


def _peak_function(summit, pw, bw, sd, lo, hi, period=None) -> pieces.PiecewiseLinear:
    xs = [summit - pw - bw, summit - pw, summit, summit + pw, summit + pw + bw]
    ys = [lo, hi - sd, hi, hi - sd, lo]
    if pw == 0:
        xs, ys = [xs[0], xs[2], xs[4]], [lo, hi, lo]
    if bw == 0:  # a vertical drop: shift the foot by a hair (beyond the grid resolution)
        xs[0] -= 1e-9
        xs[-1] += 1e-9
    return pieces.PiecewiseLinear(np.array(xs), np.array(ys), period=period)


@SETTINGS
@given(
    summit=st.floats(-720, 720),
    pw=st.sampled_from([0.0, 5.0, 12.5]),
    bw=st.sampled_from([0.0, 30.0, 150.0]),
    sd=st.sampled_from([0.0, 20.0]),
    lo=st.sampled_from([0.0, 25.0]),
)
def test_course_peak_matches_piecewise_linear(summit, pw, bw, sd, lo):
    assume(pw + bw > 0)  # a zero-width spike is only defined on exact grid points
    got = pieces.course_peak(DOMAIN, summit, peakwidth=pw, basewidth=bw, summitdelta=sd, minutil=lo)
    fn = _peak_function(summit, pw, bw, sd if pw > 0 else 0.0, lo, 100.0, period=360.0)
    assert got.shape == (1, 360) and got.dtype == np.float32
    np.testing.assert_allclose(got[0], fn(DOMAIN.courses), atol=1e-3)


@SETTINGS
@given(summit=st.floats(0, 3), pw=st.sampled_from([0.0, 0.3]), bw=st.sampled_from([0.0, 1.0]),
       vmax=st.floats(0.5, 4))
def test_speed_peak_matches_piecewise_linear(summit, pw, bw, vmax):
    assume(pw + bw > 0)
    grid = DOMAIN.speed_grid(np.array([vmax]))
    sd = 10.0 if pw else 0.0
    got = pieces.speed_peak(grid, summit, peakwidth=pw, basewidth=bw, summitdelta=sd)
    fn = _peak_function(summit, pw, bw, sd, 0.0, 100.0)
    np.testing.assert_allclose(got[0], fn(grid[0]), atol=1e-3)


def test_course_peak_wraps_at_360():
    u = pieces.course_peak(DOMAIN, np.array([359.0, 1.0]), peakwidth=10, basewidth=40,
                           summitdelta=5)
    assert u[0].argmax() == 359 and u[1].argmax() == 1
    # 359° and 1° are mirror images across north: u_359(c) == u_1(−c).
    np.testing.assert_array_equal(u[0], u[1][(-np.arange(360)) % 360])
    assert u[0, 0] == u[1, 0] == pytest.approx(100 - 5 * 1 / 10)
    assert u[0, 9] == pytest.approx(100 - 5)  # 10° away, at the plateau edge
    assert u[0, 180] == 0.0


def test_builders_vectorise_over_agents():
    summits = np.array([0.0, 90.0, 270.5])
    u = pieces.course_peak(DOMAIN, summits, peakwidth=0, basewidth=180)
    assert u.shape == (3, 360)
    assert u.argmax(axis=1).tolist() == [0, 90, 270]
    # basewidth 180: only an antipode on the grid (180°, 270°; not 90.5°) reaches 0.
    assert np.argwhere(u == 0).tolist() == [[0, 180], [1, 270]]
    v = pieces.speed_peak(DOMAIN.speed_grid(np.array([2.0, 4.0])), np.array([1.0, 3.0]),
                   peakwidth=0, basewidth=1)
    assert v.argmax(axis=1).tolist() == [10, 15]


def test_heq_leq():
    vals = np.array([0.0, 0.5, 1.0, 1.5, 2.0])
    np.testing.assert_allclose(pieces.heq(vals, 1.0, basewidth=1.0)[0], [0, 50, 100, 100, 100])
    np.testing.assert_allclose(pieces.leq(vals, 1.0, basewidth=1.0)[0], [100, 100, 100, 50, 0])
    step = pieces.heq(vals, 1.0, basewidth=0.0, minutil=10)[0]
    np.testing.assert_allclose(step, [10, 10, 100, 100, 100])
    fn = pieces.PiecewiseLinear(np.array([0.5, 1.0]), np.array([0.0, 100.0]))
    np.testing.assert_allclose(pieces.heq(vals, 1.0, basewidth=0.5)[0], fn(vals))


def test_piecewise_linear_periodic_and_clamped():
    f = pieces.PiecewiseLinear(np.array([350.0, 370.0]), np.array([0.0, 100.0]), period=360.0)
    assert f(0.0) == pytest.approx(50.0) and f(360.0) == pytest.approx(50.0)
    g = pieces.PiecewiseLinear(np.array([0.0, 1.0]), np.array([2.0, 4.0]))
    np.testing.assert_allclose(g(np.array([-5.0, 0.5, 9.0])), [2.0, 3.0, 4.0])
    with pytest.raises(ValueError, match="increasing"):
        pieces.PiecewiseLinear(np.array([1.0, 0.0]), np.array([0.0, 1.0]))
    with pytest.raises(ValueError, match="period"):
        pieces.PiecewiseLinear(np.array([0.0, 400.0]), np.array([0.0, 1.0]), period=360.0)


def test_reflect_and_bad_parameters():
    obj = pieces.reflect(lambda c, v: c[None, :, None] / 360.0 * 100 + 0 * v[:, None, :], DOMAIN,
                  np.array([2.0, 3.0]))
    assert obj.grid.shape == (2, 360, 21) and obj.grid[1, 359, 3] == pytest.approx(99.72, abs=0.01)
    with pytest.raises(ValueError, match="shape"):
        pieces.reflect(lambda c, v: np.zeros((1, 2)), DOMAIN, np.array([2.0]))
    with pytest.raises(ValueError, match="peakwidth"):
        pieces.course_peak(DOMAIN, 0.0, peakwidth=-1, basewidth=10)
    with pytest.raises(ValueError, match="summit_deg"):
        pieces.course_peak(DOMAIN, np.nan, peakwidth=0, basewidth=10)
    with pytest.raises(ValueError, match="minutil"):
        pieces.course_peak(DOMAIN, 0.0, peakwidth=0, basewidth=10, minutil=200)
