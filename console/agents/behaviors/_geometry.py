"""Plane geometry shared by the geometric behaviours: headings, CPA, bounded Voronoi cells.

Conventions: metres, x east / y north; headings and bearings in nautical degrees
(0 = north, clockwise), so a heading h has the unit vector (sin h, cos h).

Voronoi cells are computed the exact way for a handful of neighbours: the region is
clipped by the half-plane on the agent's side of the perpendicular bisector to each
neighbour. That needs no bounding tricks (scipy's Voronoi has unbounded cells and
needs mirrored points), works for any region polygon, and handles one or two
neighbours, collinear points and agents outside the region without special cases.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Point, Polygon
from shapely.geometry.base import BaseGeometry
from shapely.ops import nearest_points

from console.agents.contacts import Contacts

Cell = Polygon | MultiPolygon
"""A Voronoi cell clipped to a region; a MultiPolygon only when the region is not convex."""

_CPA_BLOCK = 8
"""Contacts per block in :func:`cpa_distance_grid` (keeps its temporaries in L2 cache)."""

_COINCIDENT_M = 1e-9
"""Neighbours closer than this (m) have no bisector and do not cut the cell."""

_SPLIT_M = 1e-3
"""How far (m) :func:`agent_cells` moves a coincident neighbour to split the cell."""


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
    p·w = s (p·u_c) − p·v and |w|² = s² − 2 s (u_c·v) + |v|². The work runs in small
    blocks of contacts with in-place operations, which keeps the temporaries in cache
    (about 15× faster than whole-array expressions at a few hundred contacts).

    Args:
        rel_pos: own position minus contact position (m), (E, 2).
        contact_vel: contact velocity (m/s), (E, 2).
        courses_deg: own candidate courses (deg), (C,).
        speeds: own candidate speeds (m/s) for each contact's owner, (E, S).
        horizon: look-ahead (s), ≥ 0.
        dtype: working and result precision. float32 is ~1.5× faster; its error is
            a few cm at ranges of a few hundred metres (|p|² − (p·w)²/|w|² cancels).
        course_units: ``heading_unit(courses_deg)``, (C, 2), if the caller keeps it
            (it depends on the domain only); computed here otherwise.

    Returns:
        (E, C, S) CPA distances (m) in ``dtype``.
    """
    h = _check_horizon(horizon)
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
    E, C, S = p.shape[0], u.shape[0], s.shape[1]
    pu, vu = (p @ u.T).astype(dtype), (v @ u.T).astype(dtype)  # (E, C)
    p0, p1, v0, v1 = p[:, 0], p[:, 1], v[:, 0], v[:, 1]
    pv = (p0 * v0 + p1 * v1).astype(dtype)  # row dot products, as einsum sums them
    vv = (v0 * v0 + v1 * v1).astype(dtype)
    pp = (p0 * p0 + p1 * p1).astype(dtype)
    s = s.astype(dtype)
    m2vu = vu * -2.0  # (E, C): the −2 u·v of |w|², rounded as on the whole grid
    blk = min(_CPA_BLOCK, max(E, 1))
    pw_buf, ww_buf, t_buf = (np.empty((blk, C, S), dtype=dtype) for _ in range(3))
    # One block: the result is the |w|² buffer itself, square-rooted in place.
    out = ww_buf[:E] if blk >= E else np.empty((E, C, S), dtype=dtype)
    for a in range(0, E, blk):
        b = min(a + blk, E)
        pw, ww, t = pw_buf[: b - a], ww_buf[: b - a], t_buf[: b - a]
        sg = s[a:b, None, :]
        # npw = −(p·w) = p·v − s (p·u): negating a rounded difference is exact, so
        # −pw/|w|² and x − npw below round as −(pw/|w|²) and x + pw would.
        np.multiply(sg, pu[a:b, :, None], out=pw)
        np.subtract(pv[a:b, None, None], pw, out=pw)
        np.add(m2vu[a:b, :, None], sg, out=ww)  # |w|² = s (s − 2 u·v) + |v|²
        ww *= sg
        ww += vv[a:b, None, None]
        np.maximum(ww, 1e-12, out=ww)  # equal velocities: t* = 0 below, no division by 0
        np.divide(pw, ww, out=t)  # t* = −p·w / |w|²
        np.maximum(t, 0.0, out=t)  # clip to [0, horizon]
        np.minimum(t, h, out=t)
        ww *= t  # d² = |p|² + t (2 p·w + t |w|²)
        ww -= pw
        ww -= pw
        ww *= t
        ww += pp[a:b, None, None]
        np.maximum(ww, 0.0, out=ww)
        np.sqrt(ww, out=out[a:b])
    return out


# -- Voronoi cells ----------------------------------------------------------------------
def check_region(region: BaseGeometry) -> Polygon | MultiPolygon:
    """``region`` itself if it is a valid polygon with area, else ValueError."""
    if not isinstance(region, Polygon | MultiPolygon):
        raise ValueError(f"region must be a shapely Polygon, got {type(region).__name__}")
    if region.is_empty or not region.is_valid or region.area <= 0:
        raise ValueError("region must be a valid, non-empty polygon with positive area")
    return region


def _polygonal(geom: BaseGeometry) -> Cell:
    """The polygonal part of an intersection result (drops stray points and lines)."""
    if isinstance(geom, Polygon | MultiPolygon):
        return geom
    parts = [g for g in getattr(geom, "geoms", []) if isinstance(g, Polygon) and not g.is_empty]
    if not parts:
        return Polygon()
    return parts[0] if len(parts) == 1 else MultiPolygon(parts)


def _as_point(a: np.ndarray, name: str) -> np.ndarray:
    p = np.asarray(a, dtype=float)
    if p.shape != (2,) or not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be a finite (2,) position in m, got {p!r}")
    return p


def _as_points(a: np.ndarray, name: str) -> np.ndarray:
    q = np.asarray(a, dtype=float).reshape(-1, 2) if np.size(a) else np.zeros((0, 2))
    if not np.all(np.isfinite(q)):
        raise ValueError(f"{name} must be finite positions in m")
    return q


def voronoi_cell(own: np.ndarray, others: np.ndarray, region: Polygon) -> Cell:
    """The part of ``region`` closer to ``own`` than to any of ``others``.

    Args:
        own: the agent's position (m), (2,).
        others: the neighbours it knows of (m), (k, 2); k = 0 gives the whole region.
            A neighbour at the agent's own position does not cut (it has no bisector).
        region: the polygon to partition.

    Returns:
        The clipped cell: a Polygon, a MultiPolygon if the region is not convex, or an
        empty Polygon when every point of the region is closer to a neighbour (which
        can happen only if ``own`` is outside the region).
    """
    p = _as_point(own, "own")
    q = _as_points(others, "others")
    region = check_region(region)
    d = q - p
    dist = np.hypot(d[:, 0], d[:, 1])
    # A bisector farther from p than the farthest point of the region cannot cut it.
    xs, ys = np.asarray(region.exterior.coords if isinstance(region, Polygon)
                        else np.vstack([g.exterior.coords for g in region.geoms])).T
    reach = float(np.max(np.hypot(xs - p[0], ys - p[1])))
    keep = (dist > _COINCIDENT_M) & (0.5 * dist < reach)
    if not np.any(keep):
        return region
    d, dist = d[keep], dist[keep]
    n = d / dist[:, None]  # unit normal pointing at the neighbour
    t = np.stack([-n[:, 1], n[:, 0]], axis=1)  # along the bisector
    m = p + 0.5 * d
    # A rectangle covering the agent's side of the bisector out to beyond the region.
    L = (reach + 0.5 * dist + 1.0)[:, None]
    corners = np.stack([m + L * t, m + L * t - 2 * L * n, m - L * t - 2 * L * n, m - L * t], axis=1)
    halfplanes = shapely.polygons(corners)
    cell = shapely.intersection_all(np.concatenate([[region], halfplanes]))
    return _polygonal(cell)


def bounded_voronoi(points: np.ndarray, region: Polygon) -> list[Cell]:
    """Every point's cell when each knows all the others (a reference for tests and plots).

    Args:
        points: positions (m), (N, 2).
        region: the polygon to partition.
    """
    pts = _as_points(points, "points")
    return [voronoi_cell(pts[i], np.delete(pts, i, axis=0), region) for i in range(len(pts))]


def lloyd_centroid(cell: Cell) -> np.ndarray:
    """The Lloyd target of a cell: its centroid (m), (2,).

    In a non-convex cell the centroid can fall outside; then the cell's point nearest
    to the centroid is used, so the target is always reachable inside the cell.

    Raises:
        ValueError: if the cell is empty.
    """
    if cell.is_empty or cell.area <= 0:
        raise ValueError("cell is empty: it has no centroid")
    c = cell.centroid
    if not cell.covers(c):
        c = nearest_points(cell, c)[0]
    return np.array([c.x, c.y])


def cell_target(own: np.ndarray, cell: Cell, region: Polygon) -> np.ndarray:
    """Where a Lloyd agent heads (m), (2,): its cell's centroid, else the region's nearest point.

    An agent outside the region whose cell came out empty (every point of the region
    is closer to a neighbour) heads for the nearest point of the region; once there it
    has a cell again.
    """
    if not cell.is_empty and cell.area > 0:
        return lloyd_centroid(cell)
    p = _as_point(own, "own")
    q = nearest_points(check_region(region), Point(p))[0]
    return np.array([q.x, q.y])


def neighbor_rows(
    contacts: Contacts,
    *,
    allowed_options: tuple[int, ...] | None = None,
    neighbor_filter: Callable[[Contacts], np.ndarray] | None = None,
) -> np.ndarray:
    """Which report rows count as Voronoi neighbours, (E,) bool.

    Args:
        contacts: the fleet's report rows.
        allowed_options: keep only reports whose sender's option is in this set
            (e.g. only agents that also patrol); None keeps all.
        neighbor_filter: ``filter(contacts) -> (E,) bool``, ANDed with the above.
    """
    keep = contacts.index != contacts.owner
    if allowed_options is not None:
        keep &= np.isin(contacts.option, np.asarray(allowed_options, dtype=np.int64))
    if neighbor_filter is not None:
        mask = np.asarray(neighbor_filter(contacts))
        if mask.shape != (len(contacts),) or mask.dtype != bool:
            raise ValueError(
                f"neighbor_filter must return a ({len(contacts)},) bool array given the "
                f"Contacts, got {getattr(mask, 'dtype', type(mask))} of shape {np.shape(mask)}"
            )
        keep &= mask
    return keep


def agent_cells(
    position: np.ndarray, contacts: Contacts, agents: np.ndarray, region: Polygon,
    keep: np.ndarray | None = None,
) -> list[Cell]:
    """Each listed agent's Voronoi cell from its own position and its own report rows only.

    Args:
        position: own positions of the fleet (m), (N, 2); only rows ``agents`` are read.
        contacts: the fleet's report rows; agent i reads only the rows it owns.
        agents: the agents to compute, (k,).
        region: the polygon to partition.
        keep: (E,) bool, which rows count as neighbours (see :func:`neighbor_rows`).

    A neighbour reported at the agent's own position splits the cell east/west by
    index (lower index west), so coincident agents still disperse.
    """
    starts = contacts.starts
    out: list[Cell] = []
    for i in np.asarray(agents, dtype=np.int64):
        rows = slice(int(starts[i]), int(starts[i + 1]))
        others, index = contacts.position[rows], contacts.index[rows]
        if keep is not None:
            others, index = others[keep[rows]], index[keep[rows]]
        out.append(voronoi_cell(position[i], _split_coincident(position[i], i, others, index),
                                region))
    return out


def _split_coincident(own: np.ndarray, i: int, others: np.ndarray, index: np.ndarray
                      ) -> np.ndarray:
    """Move neighbours at the agent's very position a hair east (higher index) or west.

    Boats launched from one point would otherwise share one cell and one centroid for
    ever; with this both sides agree that the lower index takes the west half.
    """
    gap = np.hypot(*(others - own).T) if len(others) else np.zeros(0)
    same = gap <= _COINCIDENT_M
    if not same.any():
        return others
    others = others.copy()
    others[same] = own + np.outer(np.where(index[same] > i, 1.0, -1.0), [_SPLIT_M, 0.0])
    return others
