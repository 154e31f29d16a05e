"""Map arithmetic for the console: scale bar lengths, distance and bearing, readouts.

Pure functions of plain numbers (no viser), so each is unit-tested. Frame: the
scenario's local metres, x east, y north; bearings nautical (0° = north, clockwise),
as everywhere in the console.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from console.agents.geodesy import GeoOrigin

NICE_STEPS = (1.0, 2.0, 5.0)
"""Mantissas of the lengths a scale bar may show: 1, 2, 5 × 10^k m."""


def nice_at_least(raw: float) -> float:
    """The smallest 1-2-5 × 10^k value at or above ``raw`` (> 0): grid cells, slider steps.

    >>> nice_at_least(13.0)
    20.0
    """
    mag = 10.0 ** math.floor(math.log10(raw))
    return next(m * mag for m in (*NICE_STEPS, 10.0) if m * mag >= raw - 1e-9)


def nice_length(at_most: float) -> float:
    """The largest 1-2-5 × 10^k length (m) not above ``at_most`` (m); 0 for none.

    >>> nice_length(173.0)
    100.0
    >>> nice_length(0.3)
    0.2
    """
    if not math.isfinite(at_most) or at_most <= 0:
        return 0.0
    mag = 10.0 ** math.floor(math.log10(at_most))
    best = 0.0
    for scale in (mag / 10.0, mag):
        for m in NICE_STEPS:
            v = m * scale
            if v <= at_most * (1 + 1e-9):
                best = max(best, v)
    return best


@dataclass(frozen=True)
class ScaleBar:
    """A scale bar: ``length_m`` metres drawn ``pixels`` screen pixels long."""

    length_m: float
    """Ground length the bar stands for (m)."""
    pixels: float
    """Its length on screen (CSS px)."""

    @property
    def text(self) -> str:
        """``"50 m"``, ``"2 km"``, ``"0.5 m"``."""
        if self.length_m >= 1000.0:
            return f"{self.length_m / 1000.0:g} km"
        return f"{self.length_m:g} m"


def metres_per_pixel(height_m: float, fov_rad: float, image_height_px: float) -> float:
    """Ground metres per screen pixel at the centre of a camera looking straight down.

    Args:
        height_m: the camera's distance to the water plane along its view (m).
        fov_rad: its vertical field of view (rad).
        image_height_px: the canvas height (CSS px).

    Raises:
        ValueError: a non-positive or non-finite argument.
    """
    for name, v in (("height_m", height_m), ("fov_rad", fov_rad),
                    ("image_height_px", image_height_px)):
        if not math.isfinite(v) or v <= 0:
            raise ValueError(f"{name} must be a positive finite number, got {v!r}")
    return 2.0 * height_m * math.tan(fov_rad / 2.0) / image_height_px


def scale_bar(m_per_px: float, max_px: float = 160.0) -> ScaleBar:
    """The longest nice length that fits in ``max_px`` pixels at ``m_per_px`` m/px.

    Raises:
        ValueError: a non-positive scale or width.
    """
    if not math.isfinite(m_per_px) or m_per_px <= 0 or not max_px > 0:
        raise ValueError(f"scale_bar needs positive m_per_px and max_px, got "
                         f"{m_per_px!r}, {max_px!r}")
    length = nice_length(m_per_px * max_px)
    return ScaleBar(length, length / m_per_px)


def distance_bearing(a: tuple[float, float], b: tuple[float, float]
                     ) -> tuple[float, float]:
    """(distance m, bearing ° nautical 0..360) from point ``a`` to point ``b`` (local m)."""
    dx, dy = float(b[0]) - float(a[0]), float(b[1]) - float(a[1])
    return math.hypot(dx, dy), math.degrees(math.atan2(dx, dy)) % 360.0


def lat_lon_text(lat: float, lon: float) -> str:
    """``42.358000° N, 71.087000° W`` (six decimals: 0.1 m)."""
    return (f"{abs(lat):.6f}° {'N' if lat >= 0 else 'S'}, "
            f"{abs(lon):.6f}° {'E' if lon >= 0 else 'W'}")


def position_text(x: float, y: float, origin: GeoOrigin | None) -> str:
    """A point as the operator reads it: local metres, then latitude and longitude."""
    text = f"x {x:.1f} m E, y {y:.1f} m N"
    if origin is not None:
        try:
            lat, lon = origin.to_geodetic(x, y)
        except ValueError:
            return text
        text += " · " + lat_lon_text(float(lat), float(lon))
    return text
