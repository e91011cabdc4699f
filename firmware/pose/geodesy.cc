#include "pose/geodesy.h"

#include <cmath>

#include "core/math.h"

namespace fg::pose {

Eigen::Vector3d geodetic_to_ecef(const Geodetic& g) {
  const double lat = core::deg_to_rad(g.latitude_deg);
  const double lon = core::deg_to_rad(g.longitude_deg);
  const double s = std::sin(lat);
  const double c = std::cos(lat);
  const double n = Wgs84::kA / std::sqrt(1.0 - Wgs84::kE2 * s * s);  // prime vertical radius
  return {(n + g.height_m) * c * std::cos(lon), (n + g.height_m) * c * std::sin(lon),
          (n * (1.0 - Wgs84::kE2) + g.height_m) * s};
}

Geodetic ecef_to_geodetic(const Eigen::Vector3d& ecef) {
  // Vermeille (2002), "Direct transformation from geocentric coordinates to geodetic
  // coordinates", closed form.
  constexpr double e2 = Wgs84::kE2;
  constexpr double e4 = e2 * e2;
  constexpr double a2 = Wgs84::kA * Wgs84::kA;
  const double x = ecef.x();
  const double y = ecef.y();
  const double z = ecef.z();
  const double w2 = x * x + y * y;
  const double w = std::sqrt(w2);
  const double p = w2 / a2;
  const double q = (1.0 - e2) / a2 * z * z;
  const double r = (p + q - e4) / 6.0;
  const double s = e4 * p * q / (4.0 * r * r * r);
  const double t = std::cbrt(1.0 + s + std::sqrt(s * (2.0 + s)));
  const double u = r * (1.0 + t + 1.0 / t);
  const double v = std::sqrt(u * u + e4 * q);
  const double wk = e2 * (u + v - q) / (2.0 * v);
  const double k = std::sqrt(u + v + wk * wk) - wk;
  const double d = k * w / (k + e2);
  const double dz = std::sqrt(d * d + z * z);
  Geodetic g;
  g.latitude_deg = core::rad_to_deg(2.0 * std::atan2(z, d + dz));
  g.longitude_deg = core::rad_to_deg(std::atan2(y, x));
  g.height_m = (k + e2 - 1.0) / k * dz;
  return g;
}

LocalEnu::LocalEnu(const Geodetic& origin)
    : origin_(origin), origin_ecef_(geodetic_to_ecef(origin)) {
  const double lat = core::deg_to_rad(origin.latitude_deg);
  const double lon = core::deg_to_rad(origin.longitude_deg);
  const double sl = std::sin(lat);
  const double cl = std::cos(lat);
  const double so = std::sin(lon);
  const double co = std::cos(lon);
  r_enu_from_ecef_ << -so, co, 0.0,  //
      -sl * co, -sl * so, cl,        //
      cl * co, cl * so, sl;
}

Eigen::Vector3d LocalEnu::ecef_to_enu(const Eigen::Vector3d& ecef) const {
  return r_enu_from_ecef_ * (ecef - origin_ecef_);
}

Eigen::Vector3d LocalEnu::enu_to_ecef(const Eigen::Vector3d& enu) const {
  return origin_ecef_ + r_enu_from_ecef_.transpose() * enu;
}

Eigen::Vector3d LocalEnu::to_enu(const Geodetic& g) const {
  return ecef_to_enu(geodetic_to_ecef(g));
}

Geodetic LocalEnu::to_geodetic(const Eigen::Vector3d& enu) const {
  return ecef_to_geodetic(enu_to_ecef(enu));
}

}  // namespace fg::pose
