// WGS84 geodetic <-> ECEF <-> local ENU (the `map` frame: x east, y north, z up at a field
// origin). Exact formulas in double: geodetic -> ECEF is closed form; ECEF -> geodetic is
// Vermeille's closed-form solution (J. Geodesy 76, 2002; valid everywhere except within ~43 km
// of the Earth's centre), no iteration. ENU is the rotation of the ECEF difference, so the
// ENU vector of a point is exact (not a flat-earth approximation): 5 km from the origin the
// "up" component is about -2 m (Earth curvature) and the norm is the ECEF chord.
// All functions: constant time, no allocation.
#pragma once

#include <Eigen/Core>

namespace fg::pose {

struct Wgs84 {
  static constexpr double kA = 6378137.0;            ///< semi-major axis, m
  static constexpr double kF = 1.0 / 298.257223563;  ///< flattening
  static constexpr double kE2 = kF * (2.0 - kF);     ///< first eccentricity squared
  static constexpr double kB = kA * (1.0 - kF);      ///< semi-minor axis, m
};

struct Geodetic {
  double latitude_deg = 0.0;
  double longitude_deg = 0.0;
  double height_m = 0.0;  ///< above the ellipsoid
};

Eigen::Vector3d geodetic_to_ecef(const Geodetic& g);
Geodetic ecef_to_geodetic(const Eigen::Vector3d& ecef);

/// The local tangent plane (ENU) at an origin; precomputes the origin's ECEF and rotation.
class LocalEnu {
 public:
  LocalEnu() : LocalEnu(Geodetic{}) {}
  explicit LocalEnu(const Geodetic& origin);

  const Geodetic& origin() const { return origin_; }
  Eigen::Vector3d to_enu(const Geodetic& g) const;
  Geodetic to_geodetic(const Eigen::Vector3d& enu) const;
  Eigen::Vector3d ecef_to_enu(const Eigen::Vector3d& ecef) const;
  Eigen::Vector3d enu_to_ecef(const Eigen::Vector3d& enu) const;
  /// Rows: east, north, up unit vectors in ECEF.
  const Eigen::Matrix3d& rotation() const { return r_enu_from_ecef_; }

 private:
  Geodetic origin_;
  Eigen::Vector3d origin_ecef_;
  Eigen::Matrix3d r_enu_from_ecef_;
};

}  // namespace fg::pose
