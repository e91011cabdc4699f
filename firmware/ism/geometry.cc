#include "ism/geometry.h"

#include <cmath>

namespace fg::ism {

namespace {
Eigen::Matrix3d rx(double r) {
  const double c = std::cos(r), s = std::sin(r);
  Eigen::Matrix3d m;
  m << 1, 0, 0, 0, c, -s, 0, s, c;
  return m;
}
Eigen::Matrix3d ry(double p) {
  const double c = std::cos(p), s = std::sin(p);
  Eigen::Matrix3d m;
  m << c, 0, s, 0, 1, 0, -s, 0, c;
  return m;
}
Eigen::Matrix3d rz(double y) {
  const double c = std::cos(y), s = std::sin(y);
  Eigen::Matrix3d m;
  m << c, -s, 0, s, c, 0, 0, 0, 1;
  return m;
}
}  // namespace

Eigen::Matrix3d rotation_rpy(double roll_rad, double pitch_rad, double yaw_rad) {
  return rz(yaw_rad) * ry(pitch_rad) * rx(roll_rad);
}

Eigen::Matrix3d rotation_z(double yaw_rad) { return rz(yaw_rad); }

Eigen::Matrix<double, 3, 6> pose_jacobian(const pose::Pose3& pose, const Eigen::Vector3d& p) {
  const double cr = std::cos(pose.roll_rad), sr = std::sin(pose.roll_rad);
  const double cp = std::cos(pose.pitch_rad), sp = std::sin(pose.pitch_rad);
  const double cy = std::cos(pose.yaw_rad), sy = std::sin(pose.yaw_rad);
  const Eigen::Matrix3d x = rx(pose.roll_rad), y = ry(pose.pitch_rad), z = rz(pose.yaw_rad);
  Eigen::Matrix3d dx, dy, dz;
  dx << 0, 0, 0, 0, -sr, -cr, 0, cr, -sr;
  dy << -sp, 0, cp, 0, 0, 0, -cp, 0, -sp;
  dz << -sy, -cy, 0, cy, -sy, 0, 0, 0, 0;
  Eigen::Matrix<double, 3, 6> j;
  j.leftCols<3>().setIdentity();
  j.col(3) = z * y * dx * p;
  j.col(4) = z * dy * x * p;
  j.col(5) = dz * y * x * p;
  return j;
}

}  // namespace fg::ism
