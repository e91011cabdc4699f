#include "pose/geodesy.h"

#include <gtest/gtest.h>

#include <cmath>

#include "core/math.h"

namespace fg::pose {
namespace {

using core::kDegToRad;

/// Vincenty's inverse formula (1975) on WGS84: the geodesic distance, an independent
/// reference for the ENU computation. Test-only (iterative).
double vincenty_m(double lat1_deg, double lon1_deg, double lat2_deg, double lon2_deg) {
  const double a = Wgs84::kA, f = Wgs84::kF, b = Wgs84::kB;
  const double L = (lon2_deg - lon1_deg) * kDegToRad;
  const double U1 = std::atan((1 - f) * std::tan(lat1_deg * kDegToRad));
  const double U2 = std::atan((1 - f) * std::tan(lat2_deg * kDegToRad));
  const double sU1 = std::sin(U1), cU1 = std::cos(U1), sU2 = std::sin(U2), cU2 = std::cos(U2);
  double lambda = L, sigma = 0, sS = 0, cS = 0, c2a = 0, c2sm = 0;
  for (int i = 0; i < 200; ++i) {
    const double sl = std::sin(lambda), cl = std::cos(lambda);
    sS = std::sqrt((cU2 * sl) * (cU2 * sl) +
                   (cU1 * sU2 - sU1 * cU2 * cl) * (cU1 * sU2 - sU1 * cU2 * cl));
    cS = sU1 * sU2 + cU1 * cU2 * cl;
    sigma = std::atan2(sS, cS);
    const double sa = cU1 * cU2 * sl / sS;
    c2a = 1 - sa * sa;
    c2sm = c2a != 0 ? cS - 2 * sU1 * sU2 / c2a : 0;
    const double C = f / 16 * c2a * (4 + f * (4 - 3 * c2a));
    const double prev = lambda;
    lambda = L + (1 - C) * f * sa * (sigma + C * sS * (c2sm + C * cS * (-1 + 2 * c2sm * c2sm)));
    if (std::fabs(lambda - prev) < 1e-14) break;
  }
  const double u2 = c2a * (a * a - b * b) / (b * b);
  const double A = 1 + u2 / 16384 * (4096 + u2 * (-768 + u2 * (320 - 175 * u2)));
  const double B = u2 / 1024 * (256 + u2 * (-128 + u2 * (74 - 47 * u2)));
  const double ds = B * sS *
                    (c2sm + B / 4 *
                                (cS * (-1 + 2 * c2sm * c2sm) -
                                 B / 6 * c2sm * (-3 + 4 * sS * sS) * (-3 + 4 * c2sm * c2sm)));
  return b * A * (sigma - ds);
}

TEST(Geodesy, KnownEcefPoints) {
  Eigen::Vector3d e = geodetic_to_ecef({0, 0, 0});
  EXPECT_NEAR(e.x(), Wgs84::kA, 1e-9);
  EXPECT_NEAR(e.y(), 0, 1e-9);
  EXPECT_NEAR(e.z(), 0, 1e-9);
  e = geodetic_to_ecef({90, 0, 100});
  EXPECT_NEAR(e.x(), 0, 1e-6);
  EXPECT_NEAR(e.z(), Wgs84::kB + 100, 1e-6);
  e = geodetic_to_ecef({0, 90, 0});
  EXPECT_NEAR(e.y(), Wgs84::kA, 1e-9);
}

TEST(Geodesy, EcefRoundTripIsSubMillimetre) {
  for (double lat : {-89.9, -60.0, -12.3, 0.0, 0.001, 23.4, 48.1, 52.5, 71.0, 89.99}) {
    for (double lon : {-179.5, -90.0, 0.0, 11.5, 135.0}) {
      for (double h : {-100.0, 0.0, 450.0, 9000.0}) {
        const Geodetic g = ecef_to_geodetic(geodetic_to_ecef({lat, lon, h}));
        // 1e-9 deg ~ 0.1 mm
        EXPECT_NEAR(g.latitude_deg, lat, 1e-9) << lat << " " << lon << " " << h;
        EXPECT_NEAR(g.longitude_deg, lon, 1e-9);
        EXPECT_NEAR(g.height_m, h, 1e-4);
      }
    }
  }
}

TEST(Geodesy, EnuAxesAtOrigin) {
  const LocalEnu enu({52.0, 10.0, 80.0});
  const Eigen::Vector3d o = enu.to_enu({52.0, 10.0, 80.0});
  EXPECT_LT(o.norm(), 1e-9);
  const Eigen::Vector3d north = enu.to_enu({52.0001, 10.0, 80.0});
  EXPECT_GT(north.y(), 11.0);
  EXPECT_NEAR(north.x(), 0.0, 1e-9);
  const Eigen::Vector3d east = enu.to_enu({52.0, 10.0001, 80.0});
  EXPECT_GT(east.x(), 6.8);
  EXPECT_NEAR(east.y(), 0.0, 1e-3);  // parallel curves north of the tangent: tiny
  const Eigen::Vector3d up = enu.to_enu({52.0, 10.0, 90.0});
  EXPECT_NEAR(up.z(), 10.0, 1e-9);
  EXPECT_NEAR(up.head<2>().norm(), 0.0, 1e-9);
}

TEST(Geodesy, FiveKilometreRoundTripBelowOneMillimetre) {
  const Geodetic origin{48.7, 9.2, 300.0};
  const LocalEnu enu(origin);
  for (int k = 0; k < 16; ++k) {
    const double az = k * 22.5 * kDegToRad;
    const Eigen::Vector3d p(5000.0 * std::sin(az), 5000.0 * std::cos(az), -2.0 + k * 0.5);
    const Geodetic g = enu.to_geodetic(p);
    const Eigen::Vector3d back = enu.to_enu(g);
    EXPECT_LT((back - p).norm(), 1e-3) << k;
    EXPECT_LT((back - p).norm(), 1e-6) << k;  // in fact: micrometres
  }
}

TEST(Geodesy, EnuDistancesAgreeWithVincentyOverFiveKm) {
  // Points on the ellipsoid (h = 0) 5 km from the origin in several directions; the ENU norm
  // is the chord, the geodesic the arc: they differ by s^3 / (24 R^2) ~ 0.13 mm at 5 km.
  for (double lat0 : {0.0, 35.0, 52.3, 65.0}) {
    const Geodetic origin{lat0, 9.2, 0.0};
    const LocalEnu enu(origin);
    for (int k = 0; k < 8; ++k) {
      const double az = (k * 45.0 + 10.0) * kDegToRad;
      // Place a point ~5 km away: rough ENU guess, then projected to h = 0.
      Geodetic g = enu.to_geodetic({5000.0 * std::sin(az), 5000.0 * std::cos(az), 0.0});
      g.height_m = 0.0;
      const Eigen::Vector3d p = enu.to_enu(g);
      const double s = vincenty_m(lat0, 9.2, g.latitude_deg, g.longitude_deg);
      EXPECT_NEAR(s, 5000.0, 5.0);
      EXPECT_LT(std::fabs(p.norm() - s), 0.01) << lat0 << " " << k;
      EXPECT_LT(std::fabs(p.norm() - s), 0.001) << lat0 << " " << k;
      // Independent chord from the ECEF formulas.
      const double chord = (geodetic_to_ecef(g) - geodetic_to_ecef(origin)).norm();
      EXPECT_NEAR(p.norm(), chord, 1e-6);
      // The tangent-plane azimuth matches the geodesic's to within its curvature (~1e-6).
      EXPECT_NEAR(std::atan2(p.x(), p.y()), core::wrap_angle(az), 2e-3);
    }
  }
}

}  // namespace
}  // namespace fg::pose
