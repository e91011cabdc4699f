// Geometry every sensor ISM shares: a sensor's mount in base_link, and the rotations and the
// pose Jacobian that carry its points (and their covariance) into odom.
#pragma once

#include <Eigen/Core>

#include "pose/pose.h"

namespace fg::ism {

/// Pose of the sensor frame in base_link. Angles are REP-103 / URDF rpy: R = Rz(yaw) Ry(pitch)
/// Rx(roll), positive pitch tilts the sensor's x axis DOWN (towards -z). See
/// ism/lidar/lidar_downward.h for how these map to the paper's phi / xi.
struct MountPose {
  double x_m = 0.0;
  double y_m = 0.0;
  double z_m = 0.0;
  double roll_rad = 0.0;
  double pitch_rad = 0.0;
  double yaw_rad = 0.0;
};

/// R = Rz(yaw) Ry(pitch) Rx(roll) (REP-103, the attitude of Pose3 and MountPose).
Eigen::Matrix3d rotation_rpy(double roll_rad, double pitch_rad, double yaw_rad);
/// Rz(yaw): the yaw of rotation_rpy alone.
Eigen::Matrix3d rotation_z(double yaw_rad);
/// d (R(pose) p + t) / d (x, y, z, roll, pitch, yaw) for a point p in base_link.
Eigen::Matrix<double, 3, 6> pose_jacobian(const pose::Pose3& pose, const Eigen::Vector3d& p_base);

}  // namespace fg::ism
