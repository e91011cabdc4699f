"""WGS84 geodesy: the firmware's formulas (pose/geodesy.cc) in Python, checked the same way."""

from __future__ import annotations

import math

import pytest

from fieldgrid.protocol.geodesy import (
    WGS84_A,
    WGS84_B,
    WGS84_E2,
    Geodetic,
    LocalEnu,
    ecef_to_geodetic,
    geodetic_to_ecef,
)


def _dist(a: tuple[float, float, float], b: tuple[float, float, float]) -> float:
    return math.dist(a, b)


def test_known_ecef_points() -> None:
    assert geodetic_to_ecef(Geodetic(0, 0, 0)) == pytest.approx((WGS84_A, 0, 0), abs=1e-9)
    x, _, z = geodetic_to_ecef(Geodetic(90, 0, 100))
    assert x == pytest.approx(0, abs=1e-6)
    assert z == pytest.approx(WGS84_B + 100, abs=1e-6)
    assert geodetic_to_ecef(Geodetic(0, 90, 0))[1] == pytest.approx(WGS84_A, abs=1e-9)


@pytest.mark.parametrize("lat", [-89.9, -60.0, -12.3, 0.0, 0.001, 23.4, 48.1, 52.5, 71.0, 89.99])
def test_ecef_round_trip_sub_millimetre(lat: float) -> None:
    for lon in (-179.5, -90.0, 0.0, 11.5, 135.0):
        for h in (-100.0, 0.0, 450.0, 9000.0):
            g = ecef_to_geodetic(geodetic_to_ecef(Geodetic(lat, lon, h)))
            assert g.latitude_deg == pytest.approx(lat, abs=1e-9)
            assert g.longitude_deg == pytest.approx(lon, abs=1e-9)
            assert g.height_m == pytest.approx(h, abs=1e-4)


def test_enu_axes_at_origin() -> None:
    enu = LocalEnu(Geodetic(52.0, 10.0, 80.0))
    assert _dist(enu.to_enu(Geodetic(52.0, 10.0, 80.0)), (0, 0, 0)) < 1e-9
    north = enu.to_enu(Geodetic(52.0001, 10.0, 80.0))
    assert north[1] > 11.0
    assert north[0] == pytest.approx(0.0, abs=1e-9)
    east = enu.to_enu(Geodetic(52.0, 10.0001, 80.0))
    assert east[0] > 6.8
    assert east[1] == pytest.approx(0.0, abs=1e-3)
    up = enu.to_enu(Geodetic(52.0, 10.0, 90.0))
    assert up[2] == pytest.approx(10.0, abs=1e-9)
    assert math.hypot(up[0], up[1]) < 1e-9


def test_five_km_round_trip_below_a_micrometre() -> None:
    for origin in (Geodetic(48.7, 9.2, 300.0), Geodetic(52.0, 10.0, 100.0), Geodetic(-33, -70, 0)):
        enu = LocalEnu(origin)
        for k in range(16):
            az = math.radians(k * 22.5)
            p = (5000.0 * math.sin(az), 5000.0 * math.cos(az), -2.0 + k * 0.5)
            back = enu.to_enu(enu.to_geodetic(p))
            assert _dist(back, p) < 1e-6, (origin, k)


def test_tangent_plane_curvature_and_metres_per_degree() -> None:
    origin = Geodetic(52.0, 10.0, 100.0)
    enu = LocalEnu(origin)
    # 5 km out on the tangent plane lies s^2 / (2 R) ~ 2 m above the ellipsoid
    g = enu.to_geodetic((0.0, 5000.0, 0.0))
    assert g.height_m - 100.0 == pytest.approx(1.96, abs=0.02)
    # small offsets: the meridian and prime-vertical radii of curvature
    s = math.sin(math.radians(52.0))
    n = WGS84_A / math.sqrt(1 - WGS84_E2 * s * s)
    m = WGS84_A * (1 - WGS84_E2) / (1 - WGS84_E2 * s * s) ** 1.5
    north = enu.to_geodetic((0.0, 10.0, 0.0))
    east = enu.to_geodetic((10.0, 0.0, 0.0))
    assert math.radians(north.latitude_deg - 52.0) * (m + 100.0) == pytest.approx(10.0, abs=1e-5)
    assert north.longitude_deg == pytest.approx(10.0, abs=1e-12)
    lon_m = math.radians(east.longitude_deg - 10.0) * (n + 100.0) * math.cos(math.radians(52.0))
    assert lon_m == pytest.approx(10.0, abs=1e-5)
