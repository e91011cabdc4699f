// The poses the mapping stages consume: base_link in a REP-105 frame (`odom` for the local grid,
// `map` for the global map), planar for footprints, 3D with covariance for sensor ISMs.
#pragma once

#include <cmath>

#include <Eigen/Core>

#include "core/clock.h"
#include "core/math.h"

namespace fg::pose {

/// base_link in the plane of a parent frame: x east, y north (m), yaw counter-clockwise from
/// east (rad, REP-103).
struct Pose2 {
  double x_m = 0.0;
  double y_m = 0.0;
  double yaw_rad = core::kHalfPi;  ///< facing north
};

/// A 2D rigid transform parent_from_child: p_parent = R(yaw) p_child + (x, y). map_from_odom is
/// one (pose/ekf.h); the identity stands for "the child frame is the parent frame".
struct Transform2 {
  double x_m = 0.0;
  double y_m = 0.0;
  double yaw_rad = 0.0;

  /// `child` expressed in the parent frame (yaw wrapped to [-pi, pi]). Constant time.
  Pose2 apply(const Pose2& child) const {
    const double c = std::cos(yaw_rad);
    const double s = std::sin(yaw_rad);
    return {c * child.x_m - s * child.y_m + x_m, s * child.x_m + c * child.y_m + y_m,
            core::wrap_angle(child.yaw_rad + yaw_rad)};
  }
};

/// base_link in a parent frame (odom or map): position in metres, ENU (x east, y north, z up),
/// attitude as roll, pitch, yaw in radians (yaw counter-clockwise from east, REP-103).
struct Pose3 {
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
  double roll_rad = 0.0;
  double pitch_rad = 0.0;
  double yaw_rad = core::kHalfPi;  ///< facing north
};

/// Covariance of (x, y, z, roll, pitch, yaw), SI units.
using PoseCovariance = Eigen::Matrix<double, 6, 6>;

struct PoseEstimate {
  Pose3 pose;
  PoseCovariance covariance = PoseCovariance::Zero();
  bool valid = false;  ///< speed and heading fresh: mapping may use it
  core::TimeUs stamp_us = 0;
};

}  // namespace fg::pose
