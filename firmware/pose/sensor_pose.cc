#include "pose/sensor_pose.h"

#include <cmath>

namespace fg::pose {

PoseEstimate sensor_pose(const Ekf& ekf, core::TimeUs t_us) {
  PoseEstimate e = ekf.odom_pose(t_us);
  const Transform2Estimate m = ekf.map_from_odom();
  if (!e.valid || !m.valid) return e;
  const PoseEstimate in_map = ekf.map_pose(t_us);
  const double c = std::cos(m.transform.yaw_rad);
  const double s = std::sin(m.transform.yaw_rad);
  Eigen::Matrix2d odom_from_map;
  odom_from_map << c, s, -s, c;
  PoseCovariance& C = e.covariance;
  C.topLeftCorner<2, 2>() =
      odom_from_map * in_map.covariance.topLeftCorner<2, 2>() * odom_from_map.transpose();
  const Eigen::Vector2d cross = odom_from_map * in_map.covariance.block<2, 1>(0, 5);
  C.block<2, 1>(0, 5) = cross;
  C.block<1, 2>(5, 0) = cross.transpose();
  C(5, 5) = in_map.covariance(5, 5);
  return e;
}

}  // namespace fg::pose
