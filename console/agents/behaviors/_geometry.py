"""Plane geometry shared by the geometric behaviours: headings and CPA.

Conventions: metres, x east / y north; headings and bearings in nautical degrees
(0 = north, clockwise), so a heading h has the unit vector (sin h, cos h). The
Voronoi cells are in :mod:`console.agents.behaviors._cells`.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np


# -- headings ---------------------------------------------------------------------
def heading_unit(heading_deg: np.ndarray | float) -> np.ndarray:
    """Unit vectors (x east, y north) of nautical headings (deg), shape (..., 2)."""
    h = np.radians(np.asarray(heading_deg, dtype=float))
    return np.stack([np.sin(h), np.cos(h)], axis=-1)


def bearing_deg(origin: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Nautical bearing (deg, [0, 360)) from ``origin`` (..., 2) to ``target`` (..., 2) in m."""
    d = np.asarray(target, dtype=float) - np.asarray(origin, dtype=float)
    return np.mod(np.degrees(np.arctan2(d[..., 0], d[..., 1])), 360.0)


def velocity(heading_deg: np.ndarray | float, speed: np.ndarray | float) -> np.ndarray:
    """Velocity vectors (m/s, x east / y north) from headings (deg) and speeds (m/s)."""
    return heading_unit(heading_deg) * np.asarray(speed, dtype=float)[..., None]


# -- closest point of approach ------------------------------------------------------
def _check_horizon(horizon: float) -> float:
    h = float(horizon)
    if not (np.isfinite(h) and h >= 0):
        raise ValueError(f"horizon must be finite and ≥ 0 s, got {horizon}")
    return h


def cpa_distance(
    own_pos: np.ndarray,
    own_vel: np.ndarray,
    contact_pos: np.ndarray,
    contact_vel: np.ndarray,
    horizon: float,
) -> np.ndarray:
    """Closest-approach distance of two constant-velocity tracks over [0, horizon].

    With relative position p = own − contact and relative velocity w, the range
    |p + w t| is smallest at t* = −p·w / |w|², clipped to [0, horizon]; an opening
    range (p·w ≥ 0) or equal velocities give t* = 0, the range now.

    Args:
        own_pos: own position (m), (..., 2).
        own_vel: own velocity (m/s), (..., 2), e.g. (C, S, 2) for every course and speed.
        contact_pos: contact position (m), (..., 2).
        contact_vel: contact velocity (m/s), (..., 2).
        horizon: how far ahead to look (s), ≥ 0.

    Returns:
        CPA distance (m), the broadcast shape of the inputs without the last axis.
    """
    h = _check_horizon(horizon)
    p = np.asarray(own_pos, dtype=float) - np.asarray(contact_pos, dtype=float)
    w = np.asarray(own_vel, dtype=float) - np.asarray(contact_vel, dtype=float)
    p, w = np.broadcast_arrays(p, w)
    pw = np.einsum("...i,...i->...", p, w)
    ww = np.einsum("...i,...i->...", w, w)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(ww > 0, np.clip(-pw / ww, 0.0, h), 0.0)
    closest = p + w * t[..., None]
    return np.hypot(closest[..., 0], closest[..., 1])


class CPATerms(NamedTuple):
    """The per-contact and per-course parts of the expanded CPA form, in one dtype.

    With p = own − contact position, v the contact's velocity, u_c the unit vector of
    course c and s an own speed: ``pu`` = p·u_c and ``m2vu`` = −2 u_c·v, (E, C); ``pv`` =
    p·v, ``vv`` = |v|², ``pp`` = |p|², (E,); ``speeds`` (E, S).
    """

    pu: np.ndarray
    m2vu: np.ndarray
    pv: np.ndarray
    vv: np.ndarray
    pp: np.ndarray
    speeds: np.ndarray


def cpa_terms(rel_pos: np.ndarray, contact_vel: np.ndarray, courses_deg: np.ndarray,
              speeds: np.ndarray, *, dtype: type[np.floating] = np.float64,
              course_units: np.ndarray | None = None) -> CPATerms:
    """The expanded terms of :func:`cpa_distance_grid` (its arguments, same meaning)."""
    p = np.asarray(rel_pos, dtype=float).reshape(-1, 2)
    v = np.asarray(contact_vel, dtype=float).reshape(-1, 2)
    s = np.asarray(speeds, dtype=float)
    if s.ndim != 2 or s.shape[0] != p.shape[0] or v.shape[0] != p.shape[0]:
        raise ValueError(
            f"rel_pos (E, 2), contact_vel (E, 2) and speeds (E, S) must agree, got "
            f"{p.shape}, {v.shape}, {s.shape}"
        )
    u = (heading_unit(np.asarray(courses_deg, dtype=float)).reshape(-1, 2)
         if course_units is None else course_units)  # (C, 2)
    e, c = p.shape[0], u.shape[0]
    out = CPATerms(np.empty((e, c), dtype), np.empty((e, c), dtype), np.empty(e, dtype),
                   np.empty(e, dtype), np.empty(e, dtype), s.astype(dtype))
    _fill_cpa_terms(np.ascontiguousarray(p), np.ascontiguousarray(v),
                    np.ascontiguousarray(u, dtype=float), *out[:5])
    return out


@numba.njit(cache=True)
def _fill_cpa_terms(p: np.ndarray, v: np.ndarray, u: np.ndarray, pu: np.ndarray,
                    m2vu: np.ndarray, pv: np.ndarray, vv: np.ndarray, pp: np.ndarray
                    ) -> None:
    """The terms of :class:`CPATerms` from p, v (E, 2) and the course units u (C, 2):
    each dot product in float64, rounded once to the outputs' type (−2 u·v is exact)."""
    for e in range(p.shape[0]):
        pv[e], vv[e], pp[e] = contact_terms(p[e, 0], p[e, 1], v[e, 0], v[e, 1], u,
                                            pu[e], m2vu[e])


@numba.njit(cache=True)
def contact_terms(p0: float, p1: float, v0: float, v1: float, u: np.ndarray,
                  pu: np.ndarray, m2vu: np.ndarray) -> tuple[float, float, float]:
    """One contact's :class:`CPATerms` (p, v in m and m/s, the course units u (C, 2)):
    fills the rows ``pu`` and ``m2vu`` (C,) and returns (p·v, |v|², |p|²), each dot
    product in float64 (rounded once by the rows' type)."""
    for c in range(u.shape[0]):
        pu[c] = p0 * u[c, 0] + p1 * u[c, 1]
        m2vu[c] = -2.0 * (v0 * u[c, 0] + v1 * u[c, 1])
    return p0 * v0 + p1 * v1, v0 * v0 + v1 * v1, p0 * p0 + p1 * p1


@numba.njit(cache=True, error_model="numpy")
def at_least(x: float, lo: float) -> float:
    """np.maximum(x, lo) for a number lo (NaN in x stays NaN), as a plain compare."""
    return lo if x < lo else x


@numba.njit(cache=True, error_model="numpy")
def at_most(x: float, hi: float) -> float:
    """np.minimum(x, hi) for a number hi (NaN in x stays NaN), as a plain compare."""
    return hi if x > hi else x


@numba.njit(cache=True, error_model="numpy")
def cpa_one(pu: float, m2vu: float, pv: float, vv: float, pp: float, s: float, h: float,
            eps: float, zero: float) -> float:
    """CPA distance (m) of one (contact, course, speed) from its expanded terms.

    All arguments share one float type (h the horizon, eps 1e-12, zero 0 in it), so the
    arithmetic is that type's: −(p·w) = p·v − s (p·u) (negating a rounded difference is
    exact), |w|² = s (s − 2 u·v) + |v|² (at least eps: equal velocities give t* = 0),
    t* = clip(−p·w / |w|², 0, h), d² = |p|² + t (2 p·w + t |w|²).
    """
    npw = pv - s * pu
    ww = at_least((m2vu + s) * s + vv, eps)
    t = at_most(at_least(npw / ww, zero), h)
    return np.sqrt(at_least((ww * t - npw - npw) * t + pp, zero))


@numba.njit(cache=True, error_model="numpy")
def _cpa_rows(pu: np.ndarray, m2vu: np.ndarray, pv: np.ndarray, vv: np.ndarray,
              pp: np.ndarray, speeds: np.ndarray, h: float, eps: float, zero: float,
              out: np.ndarray) -> None:
    """out[e, c, k] = :func:`cpa_one` of contact e, course c, speed k (the speed loop
    innermost with the rest hoisted, so it vectorises; |w|² ≥ eps, so no division by 0)."""
    for e in range(out.shape[0]):
        speed, pv_e, vv_e, pp_e = speeds[e], pv[e], vv[e], pp[e]
        for c in range(out.shape[1]):
            row, pu_ec, m2vu_ec = out[e, c], pu[e, c], m2vu[e, c]
            for k in range(row.shape[0]):
                row[k] = cpa_one(pu_ec, m2vu_ec, pv_e, vv_e, pp_e, speed[k], h, eps, zero)


def cpa_distance_grid(
    rel_pos: np.ndarray,
    contact_vel: np.ndarray,
    courses_deg: np.ndarray,
    speeds: np.ndarray,
    horizon: float,
    *,
    dtype: type[np.floating] = np.float64,
    course_units: np.ndarray | None = None,
) -> np.ndarray:
    """CPA distance for every own (course, speed) against E contacts at once.

    The same closed form as :func:`cpa_distance`, expanded so that no (E, C, S, 2)
    velocity array is built: with u_c the unit vector of course c and s the own speed,
    p·w = s (p·u_c) − p·v and |w|² = s² − 2 s (u_c·v) + |v|² (:func:`cpa_terms`), then
    one compiled pass over the grid (:func:`cpa_one`).

    Args:
        rel_pos: own position minus contact position (m), (E, 2).
        contact_vel: contact velocity (m/s), (E, 2).
        courses_deg: own candidate courses (deg), (C,).
        speeds: own candidate speeds (m/s) for each contact's owner, (E, S).
        horizon: look-ahead (s), ≥ 0.
        dtype: working and result precision. float32 is faster; its error is a few cm
            at ranges of a few hundred metres (|p|² − (p·w)²/|w|² cancels).
        course_units: ``heading_unit(courses_deg)``, (C, 2), if the caller keeps it
            (it depends on the domain only); computed here otherwise.

    Returns:
        (E, C, S) CPA distances (m) in ``dtype``.
    """
    h = _check_horizon(horizon)
    terms = cpa_terms(rel_pos, contact_vel, courses_deg, speeds, dtype=dtype,
                      course_units=course_units)
    E, C = terms.pu.shape
    out = np.empty((E, C, terms.speeds.shape[1]), dtype=dtype)
    f = np.dtype(dtype).type
    _cpa_rows(*terms, f(h), f(1e-12), f(0.0), out)
    return out
