"""Geodetic ↔ local tangent-plane conversion."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from console.agents.geodesy import WGS84_A, GeoOrigin, geodetic_to_ecef

CHARLES_RIVER = GeoOrigin(42.358436, -71.087448)


@settings(max_examples=50, deadline=None)
@given(
    st.floats(-80.0, 80.0),
    st.floats(-180.0, 180.0),
)
def test_round_trip_within_5_km_is_sub_millimetre(lat0: float, lon0: float) -> None:
    origin = GeoOrigin(lat0, lon0)
    rng = np.random.default_rng(0)
    x = rng.uniform(-5000, 5000, 500)
    y = rng.uniform(-5000, 5000, 500)
    lat, lon = origin.to_geodetic(x, y)
    x2, y2 = origin.to_local(lat, lon)
    assert np.max(np.hypot(x2 - x, y2 - y)) < 1e-3
    # And the other way round, geodetic → local → geodetic.
    lat3, lon3 = origin.to_geodetic(x2, y2)
    assert np.max(np.abs(lat3 - lat)) < 1e-8
    assert np.max(np.abs(((lon3 - lon + 180) % 360) - 180)) < 1e-8


def test_origin_maps_to_zero_and_axes_point_east_and_north() -> None:
    o = CHARLES_RIVER
    x, y = o.to_local(o.lat_deg, o.lon_deg)
    assert abs(float(x)) < 1e-9 and abs(float(y)) < 1e-9
    x, y = o.to_local(o.lat_deg + 0.001, o.lon_deg)
    assert abs(float(x)) < 1e-6 and float(y) == pytest.approx(111.1, abs=0.3)
    x, y = o.to_local(o.lat_deg, o.lon_deg + 0.001)
    # A degree of longitude is cos(lat) times shorter: 82.3 m per 0.001° at 42.36°.
    assert float(x) == pytest.approx(82.3, abs=0.3)
    # The parallel curves toward the pole, off the tangent plane's east axis, by about
    # x²·tan(lat)/(2R).
    expected = float(x) ** 2 * np.tan(np.radians(o.lat_deg)) / (2 * WGS84_A)
    assert float(y) == pytest.approx(expected, rel=0.02)


def test_plane_distance_matches_surface_distance_to_a_millimetre_at_5_km() -> None:
    # For a point d along the surface the chord is 2R·sin(d/2R); on the equator with a
    # spherical cross-section (the equator is a circle of radius a) the tangent-plane
    # east coordinate is a·sin(d/a). Both are within 1 mm of d at d = 5 km.
    o = GeoOrigin(0.0, 10.0)
    d = 5000.0
    dlon = np.degrees(d / WGS84_A)
    x, _ = o.to_local(0.0, 10.0 + dlon)
    assert float(x) == pytest.approx(WGS84_A * np.sin(d / WGS84_A), abs=1e-6)
    assert abs(float(x) - d) < 1e-3


def test_vectorised_shapes_and_antimeridian() -> None:
    o = GeoOrigin(-33.86, 179.999)
    lat = np.full((3, 4), -33.86)
    lon = (np.linspace(179.99, 180.01, 12).reshape(3, 4) + 180.0) % 360.0 - 180.0
    x, y = o.to_local(lat, lon)
    assert x.shape == (3, 4) and np.all(np.abs(x) < 2000)
    lat2, lon2 = o.to_geodetic(x, y)
    np.testing.assert_allclose(lat2, lat, atol=1e-9)
    np.testing.assert_allclose(((lon2 - lon + 180) % 360) - 180, 0, atol=1e-9)


def test_ecef_of_equator_and_pole() -> None:
    np.testing.assert_allclose(geodetic_to_ecef(0.0, 0.0), [WGS84_A, 0, 0])
    assert geodetic_to_ecef(90.0, 0.0)[2] == pytest.approx(6_356_752.314, abs=1e-3)


def test_bad_input() -> None:
    with pytest.raises(ValueError, match="lat_deg"):
        GeoOrigin(95.0, 0.0)
    with pytest.raises(ValueError, match="lon_deg"):
        GeoOrigin(0.0, float("nan"))
    with pytest.raises(ValueError, match="lat"):
        CHARLES_RIVER.to_local(np.nan, 0.0)
    with pytest.raises(ValueError, match="x"):
        CHARLES_RIVER.to_geodetic(np.inf, 0.0)
    with pytest.raises(ValueError, match="too far"):
        CHARLES_RIVER.to_geodetic(2e7, 0.0)
