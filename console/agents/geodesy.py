"""Geodetic (lat, lon) ↔ local tangent-plane (x east, y north) metres about an origin.

A scenario works in a local frame in metres; real vehicles and charts speak WGS-84
latitude and longitude. :class:`GeoOrigin` uses the exact local tangent plane of the
WGS-84 ellipsoid at the origin (the east/north axes of the ENU frame, as ROS, MAVLink
tools and pymap3d use), with the vertical dropped:

* ``to_local``: the point on the ellipsoid (height 0) → ECEF → ENU; returns (east, north).
* ``to_geodetic``: the inverse: the point on the ellipsoid straight below (along the
  origin's normal) the plane point (x, y) — one quadratic — then ECEF → (lat, lon),
  which is closed-form for a point on the ellipsoid surface.

Both directions are closed-form, so ``to_geodetic(to_local(p))`` returns ``p`` to about
1e-9 m. Distances in the plane are those of the orthographic projection: the horizontal
distance to a point d away on the surface is short by about d³/(6R²), i.e. 0.5 mm at
5 km and 3 cm at 20 km, at every latitude. For comparison the classic flat-earth
(equirectangular) formula y = M·Δφ, x = N·cos φ0·Δλ differs from this plane by 2 m at
5 km at 45° (it ignores the curvature of the parallels). Valid for offsets well under
the earth radius (a few hundred km at most); it is meant for fields a few km across.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

WGS84_A = 6_378_137.0
"""WGS-84 semi-major axis (m)."""
WGS84_F = 1.0 / 298.257223563
"""WGS-84 flattening (dimensionless)."""
_E2 = WGS84_F * (2.0 - WGS84_F)  # first eccentricity squared
_B = WGS84_A * (1.0 - WGS84_F)  # semi-minor axis (m)


def _as_finite(name: str, value: np.ndarray | float) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (got NaN or infinity)")
    return arr


def geodetic_to_ecef(lat_deg: np.ndarray | float, lon_deg: np.ndarray | float) -> np.ndarray:
    """WGS-84 surface point (height 0) → Earth-centred Earth-fixed coordinates (m), (..., 3)."""
    lat = np.radians(lat_deg)
    lon = np.radians(lon_deg)
    s = np.sin(lat)
    n = WGS84_A / np.sqrt(1.0 - _E2 * s * s)
    return np.stack(
        np.broadcast_arrays(n * np.cos(lat) * np.cos(lon), n * np.cos(lat) * np.sin(lon),
                            n * (1.0 - _E2) * s),
        axis=-1,
    )


@dataclass(frozen=True)
class GeoOrigin:
    """The geodetic origin of a scenario's local frame.

    Attributes:
        lat_deg: origin latitude (degrees north, −89..89).
        lon_deg: origin longitude (degrees east, −180..180).
    """

    lat_deg: float
    lon_deg: float

    def __post_init__(self) -> None:
        if not np.isfinite(self.lat_deg) or not -89.0 <= self.lat_deg <= 89.0:
            raise ValueError(f"lat_deg must be in [-89, 89] degrees, got {self.lat_deg}")
        if not np.isfinite(self.lon_deg) or not -180.0 <= self.lon_deg <= 180.0:
            raise ValueError(f"lon_deg must be in [-180, 180] degrees, got {self.lon_deg}")

    def _frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Origin in ECEF and the unit east, north, up vectors there."""
        lat = np.radians(self.lat_deg)
        lon = np.radians(self.lon_deg)
        sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
        east = np.array([-so, co, 0.0])
        north = np.array([-sl * co, -sl * so, cl])
        up = np.array([cl * co, cl * so, sl])
        return geodetic_to_ecef(self.lat_deg, self.lon_deg), east, north, up

    def to_local(
        self, lat: np.ndarray | float, lon: np.ndarray | float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Geodetic degrees → local metres.

        Args:
            lat: latitude (degrees north), any shape.
            lon: longitude (degrees east), broadcastable with ``lat``.

        Returns:
            (x, y): east and north coordinates in the origin's tangent plane (m).
        """
        lat = _as_finite("lat", lat)
        lon = _as_finite("lon", lon)
        origin, east, north, _ = self._frame()
        d = geodetic_to_ecef(lat, lon) - origin
        return np.asarray(d @ east), np.asarray(d @ north)

    def to_geodetic(
        self, x: np.ndarray | float, y: np.ndarray | float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Local metres → geodetic degrees (the inverse of :meth:`to_local`).

        Args:
            x: east coordinate in the tangent plane (m), any shape.
            y: north coordinate (m), broadcastable with ``x``.

        Returns:
            (lat, lon): latitude (degrees north) and longitude (degrees east, −180..180).

        Raises:
            ValueError: a point so far out that the normal through it misses the earth.
        """
        x = _as_finite("x", x)
        y = _as_finite("y", y)
        origin, east, north, up = self._frame()
        p0 = origin + x[..., None] * east + y[..., None] * north
        # Solve |P0 + t·up|² on the ellipsoid metric = 1 for the root near t = 0; the
        # form −2C / (B + √(B² − 4AC)) avoids cancellation when C ≈ 0.
        w = np.array([1.0 / WGS84_A**2, 1.0 / WGS84_A**2, 1.0 / _B**2])
        a = float(np.sum(up * up * w))
        b = 2.0 * np.sum(p0 * up * w, axis=-1)
        c = np.sum(p0 * p0 * w, axis=-1) - 1.0
        disc = b * b - 4.0 * a * c
        if np.any(disc < 0.0):
            raise ValueError("x, y lie too far from the origin to map onto the earth")
        t = -2.0 * c / (b + np.sqrt(disc))
        p = p0 + t[..., None] * up
        # On the ellipsoid surface tan φ = Z / (p·(1 − e²)) exactly: no iteration needed.
        lat = np.degrees(np.arctan2(p[..., 2], np.hypot(p[..., 0], p[..., 1]) * (1.0 - _E2)))
        lon = np.degrees(np.arctan2(p[..., 1], p[..., 0]))
        return np.asarray(lat), np.asarray(lon)


DEFAULT_ORIGIN = GeoOrigin(42.3580, -71.0870)
"""Origin used when a scenario declares none: MIT Sailing Pavilion on the Charles River,
where MOOS-IvP and Aquaticus boats are run (degrees)."""


def scenario_origin(scenario: object) -> GeoOrigin:
    """A scenario's geodetic origin (its ``origin()`` hook), or :data:`DEFAULT_ORIGIN`:
    the frame MAVLink boats, the map's latitude/longitude and a background image share."""
    hook = getattr(scenario, "origin", None)
    o = hook() if callable(hook) else None
    if o is None:
        return DEFAULT_ORIGIN
    lat, lon = o
    return GeoOrigin(float(lat), float(lon))
