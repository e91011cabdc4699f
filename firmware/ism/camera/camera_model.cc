#include "ism/camera/camera_model.h"

#include <Eigen/LU>
#include <limits>

#include "grid/ism_patch.h"
#include "ism/geometry.h"
#include "sensor/camera_frame.h"

namespace fg::ism {

namespace {

bool finite_in(double v, double lo, double hi) { return std::isfinite(v) && v >= lo && v <= hi; }

std::string range_msg(const std::string& field, double lo, double hi) {
  return field + " must be in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]";
}

}  // namespace

Eigen::Matrix3d level_rotation(double roll_rad, double pitch_rad) {
  return rotation_rpy(roll_rad, pitch_rad, 0.0);
}

bool CameraModel::validate(const CameraGeometry& g, std::string& error) {
  const PinholeIntrinsics& k = g.intrinsics;
  const MountPose& m = g.mount;
  if (k.width < 1 || k.width > sensor::kMaxLabelWidth) {
    error = "camera.width must be in [1, " + std::to_string(sensor::kMaxLabelWidth) + "] px";
    return false;
  }
  if (k.height < 1 || k.height > sensor::kMaxLabelHeight) {
    error = "camera.height must be in [1, " + std::to_string(sensor::kMaxLabelHeight) + "] px";
    return false;
  }
  const struct {
    const char* name;
    double v, lo, hi;
  } checks[] = {
      {"camera.fx_px", k.fx_px, 1.0, 1e5},
      {"camera.fy_px", k.fy_px, 1.0, 1e5},
      {"camera.cx_px", k.cx_px, -0.5, k.width - 0.5},
      {"camera.cy_px", k.cy_px, -0.5, k.height - 0.5},
      {"camera.mount_x_m", m.x_m, -20.0, 20.0},
      {"camera.mount_y_m", m.y_m, -20.0, 20.0},
      {"camera.mount_z_m", m.z_m, 0.1, 20.0},
      {"camera.mount_roll_rad", m.roll_rad, -3.15, 3.15},
      {"camera.mount_pitch_rad", m.pitch_rad, -1.5708, 1.5708},
      {"camera.mount_yaw_rad", m.yaw_rad, -3.15, 3.15},
  };
  for (const auto& c : checks) {
    if (!finite_in(c.v, c.lo, c.hi)) {
      error = range_msg(c.name, c.lo, c.hi);
      return false;
    }
  }
  return true;
}

CameraModel::CameraModel(const CameraGeometry& g) : geometry_(g) {
  const PinholeIntrinsics& k = g.intrinsics;
  k_ << k.fx_px, 0.0, k.cx_px, 0.0, k.fy_px, k.cy_px, 0.0, 0.0, 1.0;
  Eigen::Matrix3d camera_optical;
  camera_optical << 0.0, 0.0, 1.0,  //
      -1.0, 0.0, 0.0,               //
      0.0, -1.0, 0.0;
  r_base_optical_ =
      rotation_rpy(g.mount.roll_rad, g.mount.pitch_rad, g.mount.yaw_rad) * camera_optical;
  t_base_ = Eigen::Vector3d(g.mount.x_m, g.mount.y_m, g.mount.z_m);
}

bool CameraModel::project(const Eigen::Vector3d& p_base, Eigen::Vector2d& uv) const {
  const Eigen::Vector3d c = r_base_optical_.transpose() * (p_base - t_base_);
  if (!(c.z() > 0.0)) return false;
  const PinholeIntrinsics& k = geometry_.intrinsics;
  uv = Eigen::Vector2d(k.fx_px * c.x() / c.z() + k.cx_px, k.fy_px * c.y() / c.z() + k.cy_px);
  return true;
}

Eigen::Vector3d CameraModel::ray_base(const Eigen::Vector2d& uv) const {
  const PinholeIntrinsics& k = geometry_.intrinsics;
  const Eigen::Vector3d d((uv.x() - k.cx_px) / k.fx_px, (uv.y() - k.cy_px) / k.fy_px, 1.0);
  return r_base_optical_ * d.normalized();
}

Eigen::Matrix3d CameraModel::homography(double plane_z_m, double roll_rad, double pitch_rad) const {
  const Eigen::Matrix3d q = (level_rotation(roll_rad, pitch_rad) * r_base_optical_).transpose();
  const Eigen::Vector3d t = r_base_optical_.transpose() * t_base_;
  Eigen::Matrix3d m;
  m.col(0) = q.col(0);
  m.col(1) = q.col(1);
  m.col(2) = plane_z_m * q.col(2) - t;
  return k_ * m;
}

Eigen::Vector3d CameraModel::centre_fp(double roll_rad, double pitch_rad) const {
  return level_rotation(roll_rad, pitch_rad) * t_base_;
}

bool pixel_to_plane(const Eigen::Matrix3d& h, const Eigen::Vector2d& uv, Eigen::Vector2d& xy) {
  const Eigen::Vector3d x = h.inverse() * Eigen::Vector3d(uv.x(), uv.y(), 1.0);
  if (!(std::fabs(x.z()) > 1e-12)) return false;
  const Eigen::Vector2d p = x.head<2>() / x.z();
  if (!((h.row(2) * Eigen::Vector3d(p.x(), p.y(), 1.0))(0) > 0.0)) return false;  // behind
  xy = p;
  return true;
}

bool plane_to_pixel(const Eigen::Matrix3d& h, const Eigen::Vector2d& xy, Eigen::Vector2d& uv) {
  const Eigen::Vector3d p = h * Eigen::Vector3d(xy.x(), xy.y(), 1.0);
  if (!(p.z() > 0.0)) return false;
  uv = p.head<2>() / p.z();
  return true;
}

PlaneView make_plane_view(const CameraModel& camera, double plane_z_m, const pose::Pose3& pose,
                          PlaneMode mode, double max_range_m, double min_depth_m) {
  const bool dynamic = mode == PlaneMode::kDynamic;
  const double roll = dynamic ? pose.roll_rad : 0.0, pitch = dynamic ? pose.pitch_rad : 0.0;
  const double c = std::cos(pose.yaw_rad), s = std::sin(pose.yaw_rad);
  const double px = pose.position.x(), py = pose.position.y();
  PlaneView v;
  v.fp_from_odom_x = Eigen::Vector3d(c, s, -c * px - s * py);
  v.fp_from_odom_y = Eigen::Vector3d(-s, c, s * px - c * py);
  Eigen::Matrix3d a;
  a.row(0) = v.fp_from_odom_x.transpose();
  a.row(1) = v.fp_from_odom_y.transpose();
  a.row(2) = Eigen::RowVector3d(0.0, 0.0, 1.0);
  v.h_odom = camera.homography(plane_z_m, roll, pitch) * a;
  const Eigen::Vector3d centre = camera.centre_fp(roll, pitch);
  v.camera_height_m = centre.z() - plane_z_m;
  v.nadir_odom =
      Eigen::Vector2d(c * centre.x() - s * centre.y() + px, s * centre.x() + c * centre.y() + py);
  v.max_range_m = max_range_m;
  v.min_depth_m = min_depth_m;
  v.width_px = camera.geometry().intrinsics.width;
  v.height_px = camera.geometry().intrinsics.height;
  const Eigen::Vector3d h0 = v.h_odom.row(0).transpose(), h1 = v.h_odom.row(1).transpose();
  const Eigen::Vector3d h2 = v.h_odom.row(2).transpose();
  v.half_planes[0] = h2 - Eigen::Vector3d(0.0, 0.0, min_depth_m);  // w >= min_depth
  v.half_planes[1] = h0 + 0.5 * h2;                                // u >= -1/2
  v.half_planes[2] = (v.width_px - 0.5) * h2 - h0;                 // u <= W - 1/2
  v.half_planes[3] = h1 + 0.5 * h2;                                // v >= -1/2
  v.half_planes[4] = (v.height_px - 0.5) * h2 - h1;                // v <= H - 1/2
  return v;
}

bool row_span(const PlaneView& view, double y, double& x_lo, double& x_hi) {
  const double dy = y - view.nadir_odom.y();
  const double rem = view.max_range_m * view.max_range_m - dy * dy;
  if (rem < 0.0) return false;
  const double half = std::sqrt(rem);
  double lo = view.nadir_odom.x() - half, hi = view.nadir_odom.x() + half;
  for (const Eigen::Vector3d& c : view.half_planes) {
    const double a = c.x(), b = c.y() * y + c.z();  // a x + b >= 0
    if (a > 0.0) {
      lo = std::max(lo, -b / a);
    } else if (a < 0.0) {
      hi = std::min(hi, -b / a);
    } else if (b < 0.0) {
      return false;
    }
  }
  x_lo = lo;
  x_hi = hi;
  return lo <= hi;
}

StaticPixelLut::Box StaticPixelLut::bounds(const CameraModel& camera, double plane_z_m,
                                           double max_range_m, double min_depth_m,
                                           double resolution_m) {
  // The footprint in base_link: the view at the identity pose. Rows every half table cell;
  // the 2-cell margin covers the extremes between sampled rows.
  const PlaneView v =
      make_plane_view(camera, plane_z_m, pose::Pose3{Eigen::Vector3d::Zero(), 0.0, 0.0, 0.0},
                      PlaneMode::kStatic, max_range_m, min_depth_m);
  double x_min = std::numeric_limits<double>::infinity(), x_max = -x_min, y_min = x_min,
         y_max = -x_min;
  const double step = 0.5 * resolution_m;
  const auto rows = static_cast<std::int64_t>(std::ceil(2.0 * max_range_m / step));
  for (std::int64_t k = 0; k <= rows; ++k) {
    const double y = std::min(v.nadir_odom.y() - max_range_m + static_cast<double>(k) * step,
                              v.nadir_odom.y() + max_range_m);
    double lo = 0.0, hi = 0.0;
    if (!row_span(v, y, lo, hi)) continue;
    x_min = std::min(x_min, lo);
    x_max = std::max(x_max, hi);
    y_min = std::min(y_min, y);
    y_max = std::max(y_max, y);
  }
  Box b;
  if (!(x_min <= x_max)) return b;
  b.x0 = (std::floor(x_min / resolution_m) - 2.0) * resolution_m;
  b.y0 = (std::floor(y_min / resolution_m) - 2.0) * resolution_m;
  b.nx = static_cast<std::int64_t>(std::ceil(x_max / resolution_m) + 2.0 -
                                   std::floor(x_min / resolution_m) + 2.0);
  b.ny = static_cast<std::int64_t>(std::ceil(y_max / resolution_m) + 2.0 -
                                   std::floor(y_min / resolution_m) + 2.0);
  return b;
}

std::uint32_t StaticPixelLut::cells_needed(const CameraModel& camera, double plane_z_m,
                                           double max_range_m, double min_depth_m,
                                           double resolution_m) {
  const Box b = bounds(camera, plane_z_m, max_range_m, min_depth_m, resolution_m);
  const std::int64_t n = b.nx * b.ny;
  return n > 0xFFFFFFFFll ? 0xFFFFFFFFu : static_cast<std::uint32_t>(n);
}

StaticPixelLut::StaticPixelLut(const CameraModel& camera, double plane_z_m, double max_range_m,
                               double min_depth_m, double resolution_m)
    : res_m_(resolution_m), inv_res_(1.0 / resolution_m) {
  const Box b = bounds(camera, plane_z_m, max_range_m, min_depth_m, resolution_m);
  x0_m_ = b.x0;
  y0_m_ = b.y0;
  nx_ = b.nx;
  ny_ = b.ny;
  table_ = std::make_unique<PackedPixel[]>(
      static_cast<std::size_t>(std::max<std::int64_t>(1, nx_ * ny_)));
  const PlaneView v =
      make_plane_view(camera, plane_z_m, pose::Pose3{Eigen::Vector3d::Zero(), 0.0, 0.0, 0.0},
                      PlaneMode::kStatic, max_range_m, min_depth_m);
  for (std::int64_t bj = 0; bj < ny_; ++bj) {
    const double y = y0_m_ + (static_cast<double>(bj) + 0.5) * res_m_;
    for (std::int64_t a = 0; a < nx_; ++a) {
      const double x = x0_m_ + (static_cast<double>(a) + 0.5) * res_m_;
      const double w = v.h_odom(2, 0) * x + v.h_odom(2, 1) * y + v.h_odom(2, 2);
      table_[static_cast<std::size_t>(bj * nx_ + a)] = w > 0.0 ? view_pixel(v, x, y) : kNoPixel;
    }
  }
}

void FootprintPlan::band_ranks(const Band& b, std::uint32_t& begin, std::uint32_t& end) const {
  const auto n = static_cast<std::uint64_t>(b.n), k = static_cast<std::uint64_t>(b.k);
  begin = static_cast<std::uint32_t>(k * visits_ / n);
  end = static_cast<std::uint32_t>((k + 1) * visits_ / n);
}

bool validate_footprint(const char* prefix, double max_range_m, double min_depth_m,
                        std::uint32_t max_cells, std::string& error) {
  const std::string p = prefix;
  if (!finite_in(max_range_m, 0.5, 100.0)) {
    error = range_msg(p + ".max_range_m", 0.5, 100.0);
    return false;
  }
  if (!finite_in(min_depth_m, 0.01, max_range_m)) {
    error = range_msg(p + ".min_depth_m", 0.01, max_range_m);
    return false;
  }
  if (max_cells < 1 || max_cells > grid::IsmPatch::kMaxCells) {
    error = p + ".max_cells must be in [1, " + std::to_string(grid::IsmPatch::kMaxCells) + "]";
    return false;
  }
  return true;
}

}  // namespace fg::ism
