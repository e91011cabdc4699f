"""WGS84 geodetic <-> ECEF <-> local ENU, the same formulas as ``firmware/pose/geodesy.cc``.

The local frame is the simulator's (and the daemon's REP-105 ``map``) frame: x east, y north,
z up at a field origin. Geodetic -> ECEF is closed form; ECEF -> geodetic is Vermeille's
closed-form solution (J. Geodesy 76, 2002; valid everywhere except within ~43 km of the Earth's
centre), no iteration. ENU is the rotation of the ECEF difference, so it is exact, not a
flat-earth approximation: a point on the tangent plane 5 km from the origin lies about 2 m above
the ellipsoid.

Pure Python (``math`` only); every function is constant time. Doubles throughout, operation for
operation as the C++ code, so both sides agree to a few ulp (``hil_tests/
test_navigation_agreement.py`` checks it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

WGS84_A = 6378137.0
"""Semi-major axis, m."""
WGS84_F = 1.0 / 298.257223563
"""Flattening."""
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)
"""First eccentricity squared."""
WGS84_B = WGS84_A * (1.0 - WGS84_F)
"""Semi-minor axis, m."""

_DEG_TO_RAD = 0.017453292519943295
_RAD_TO_DEG = 57.29577951308232

Vector3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class Geodetic:
    """WGS84 latitude and longitude (deg, north / east positive) and height above the ellipsoid."""

    latitude_deg: float = 0.0
    longitude_deg: float = 0.0
    height_m: float = 0.0


def geodetic_to_ecef(g: Geodetic) -> Vector3:
    """ECEF (m) of a geodetic position; closed form."""
    lat = g.latitude_deg * _DEG_TO_RAD
    lon = g.longitude_deg * _DEG_TO_RAD
    s = math.sin(lat)
    c = math.cos(lat)
    n = WGS84_A / math.sqrt(1.0 - WGS84_E2 * s * s)  # prime vertical radius
    return (
        (n + g.height_m) * c * math.cos(lon),
        (n + g.height_m) * c * math.sin(lon),
        (n * (1.0 - WGS84_E2) + g.height_m) * s,
    )


def ecef_to_geodetic(ecef: Vector3) -> Geodetic:
    """Geodetic position of an ECEF point (Vermeille 2002, closed form).

    Raises:
        ValueError: the point is too close to the Earth's centre (math domain error).
    """
    e2 = WGS84_E2
    e4 = e2 * e2
    a2 = WGS84_A * WGS84_A
    x, y, z = ecef
    w2 = x * x + y * y
    w = math.sqrt(w2)
    p = w2 / a2
    q = (1.0 - e2) / a2 * z * z
    r = (p + q - e4) / 6.0
    s = e4 * p * q / (4.0 * r * r * r)
    t = math.cbrt(1.0 + s + math.sqrt(s * (2.0 + s)))
    u = r * (1.0 + t + 1.0 / t)
    v = math.sqrt(u * u + e4 * q)
    wk = e2 * (u + v - q) / (2.0 * v)
    k = math.sqrt(u + v + wk * wk) - wk
    d = k * w / (k + e2)
    dz = math.sqrt(d * d + z * z)
    return Geodetic(
        2.0 * math.atan2(z, d + dz) * _RAD_TO_DEG,
        math.atan2(y, x) * _RAD_TO_DEG,
        (k + e2 - 1.0) / k * dz,
    )


class LocalEnu:
    """The local tangent plane (east, north, up) at ``origin``; precomputes ECEF and rotation."""

    def __init__(self, origin: Geodetic) -> None:
        """Set up the plane at ``origin``."""
        self.origin = origin
        self.origin_ecef = geodetic_to_ecef(origin)
        lat = origin.latitude_deg * _DEG_TO_RAD
        lon = origin.longitude_deg * _DEG_TO_RAD
        sl, cl = math.sin(lat), math.cos(lat)
        so, co = math.sin(lon), math.cos(lon)
        # rows: east, north, up unit vectors in ECEF
        self.rotation: tuple[Vector3, Vector3, Vector3] = (
            (-so, co, 0.0),
            (-sl * co, -sl * so, cl),
            (cl * co, cl * so, sl),
        )

    def ecef_to_enu(self, ecef: Vector3) -> Vector3:
        """ENU (m) of an ECEF point."""
        dx = ecef[0] - self.origin_ecef[0]
        dy = ecef[1] - self.origin_ecef[1]
        dz = ecef[2] - self.origin_ecef[2]
        e, n, u = self.rotation
        return (
            e[0] * dx + e[1] * dy + e[2] * dz,
            n[0] * dx + n[1] * dy + n[2] * dz,
            u[0] * dx + u[1] * dy + u[2] * dz,
        )

    def enu_to_ecef(self, enu: Vector3) -> Vector3:
        """ECEF (m) of an ENU point."""
        e, n, u = self.rotation
        x, y, z = enu
        o = self.origin_ecef
        return (
            o[0] + (e[0] * x + n[0] * y + u[0] * z),
            o[1] + (e[1] * x + n[1] * y + u[1] * z),
            o[2] + (e[2] * x + n[2] * y + u[2] * z),
        )

    def to_enu(self, g: Geodetic) -> Vector3:
        """ENU (m) of a geodetic position."""
        return self.ecef_to_enu(geodetic_to_ecef(g))

    def to_geodetic(self, enu: Vector3) -> Geodetic:
        """Geodetic position of an ENU point."""
        return ecef_to_geodetic(self.enu_to_ecef(enu))
