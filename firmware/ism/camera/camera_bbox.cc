#include "ism/camera/camera_bbox.h"

#include <cmath>

#include "core/math.h"
#include "ism/geometry.h"
#include "ism/splat.h"
#include "sensor/camera_frame.h"

namespace fg::ism {

bool BboxIsm::validate(const BboxConfig& c, std::string& error) {
  if (!CameraModel::validate(c.camera, error)) return false;
  if (c.classes.count < 1 || c.classes.count > kMaxCameraClasses) {
    error = "bbox.classes: between 1 and " + std::to_string(kMaxCameraClasses) + " classes";
    return false;
  }
  for (int k = 0; k < c.classes.count; ++k) {
    const CameraClass& e = c.classes.entries[static_cast<std::size_t>(k)];
    const std::string name = "bbox.classes[" + std::to_string(k) + "]";
    for (int q = 0; q < k; ++q) {
      if (c.classes.entries[static_cast<std::size_t>(q)].class_id == e.class_id) {
        error = name + ".class_id " + std::to_string(e.class_id) + " appears twice";
        return false;
      }
    }
    if (e.layer < 0 || e.layer >= grid::kMaxLayers) {
      error = name + ".layer must be in [0, " + std::to_string(grid::kMaxLayers - 1) + "]";
      return false;
    }
    if (!(e.p_class > 0.5 && e.p_class < 1.0)) {
      error = name + ".p_class must be in (0.5, 1)";
      return false;
    }
  }
  const BboxNoise& n = c.noise;
  const struct {
    const char* name;
    double v, lo, hi;
  } checks[] = {
      {"bbox.sigma_r_m", n.sigma_r_m, 0.0, 10.0},
      {"bbox.sigma_r_per_m", n.sigma_r_per_m, 0.0, 1.0},
      {"bbox.sigma_angle_rad", n.sigma_angle_rad, 0.0, 0.5},
      {"bbox.sigma_angle_per_rad", n.sigma_angle_per_rad, 0.0, 1.0},
      {"bbox.min_confidence", c.min_confidence, 0.0, 0.999},
      {"bbox.max_range_m", c.max_range_m, 0.5, 100.0},
      {"bbox.truncation_sigma", c.truncation_sigma, 0.5, 6.0},
  };
  for (const auto& k : checks) {
    if (!(std::isfinite(k.v) && k.v >= k.lo && k.v <= k.hi)) {
      error = std::string(k.name) + " must be in [" + std::to_string(k.lo) + ", " +
              std::to_string(k.hi) + "]";
      return false;
    }
  }
  if (!(n.sigma_r_m > 0.0 || n.sigma_r_per_m > 0.0) ||
      !(n.sigma_angle_rad > 0.0 || n.sigma_angle_per_rad > 0.0)) {
    error =
        "bbox.sigma_r_m / sigma_r_per_m and sigma_angle_rad / sigma_angle_per_rad must not both be "
        "0";
    return false;
  }
  if (c.max_cells_per_blob < 1 || c.max_cells_per_blob > 4096) {
    error = "bbox.max_cells_per_blob must be in [1, 4096]";
    return false;
  }
  return true;
}

BboxIsm::BboxIsm(const BboxConfig& config) : config_(config), camera_(config.camera) {
  entry_of_class_.fill(-1);
  for (int k = 0; k < config_.classes.count; ++k) {
    entry_of_class_[config_.classes.entries[static_cast<std::size_t>(k)].class_id] =
        static_cast<std::int8_t>(k);
  }
}

bool BboxIsm::estimate(const sensor::Detection& d, const pose::PoseEstimate& pose,
                       Blob& blob) const {
  if (!(d.u_max > d.u_min) || !(d.v_max > d.v_min) ||
      !std::isfinite(d.u_min + d.u_max + d.v_min + d.v_max)) {
    return false;
  }
  const bool dynamic = config_.plane == PlaneMode::kDynamic;
  const double roll = dynamic ? pose.pose.roll_rad : 0.0,
               pitch = dynamic ? pose.pose.pitch_rad : 0.0;
  const Eigen::Matrix3d r_fp_base = level_rotation(roll, pitch);
  const Eigen::Vector3d cam = r_fp_base * camera_.position_base();
  const PinholeIntrinsics& k = config_.camera.intrinsics;
  const double uc = 0.5 * (d.u_min + d.u_max);
  Eigen::Vector3d p_fp;
  double depth = 0.0;
  if (config_.use_distance && d.has_distance) {
    if (!(d.distance_m > 0.0 && std::isfinite(d.distance_m))) return false;
    const double vc = 0.5 * (d.v_min + d.v_max);
    const Eigen::Vector3d ray =
        Eigen::Vector3d((uc - k.cx_px) / k.fx_px, (vc - k.cy_px) / k.fy_px, 1.0);
    depth = d.distance_m / ray.norm();
    p_fp = cam + d.distance_m * (r_fp_base * camera_.ray_base(Eigen::Vector2d(uc, vc)));
  } else {
    const Eigen::Matrix3d h = camera_.homography(0.0, roll, pitch);
    Eigen::Vector2d xy;
    if (!pixel_to_plane(h, Eigen::Vector2d(uc, d.v_max), xy)) return false;
    depth = (h.row(2) * Eigen::Vector3d(xy.x(), xy.y(), 1.0))(0);
    if (!(depth > 0.0)) return false;
    p_fp = Eigen::Vector3d(xy.x(), xy.y(), 0.0);
  }
  const Eigen::Vector2d delta = p_fp.head<2>() - cam.head<2>();
  const double r = delta.norm();
  if (!(r <= config_.max_range_m) || !(r > 1e-3)) return false;
  const double beta = std::atan2(delta.y(), delta.x());
  const Eigen::Vector3d axis = r_fp_base * camera_.r_base_optical().col(2);
  const double angle = core::wrap_angle(beta - std::atan2(axis.y(), axis.x()));
  const BboxNoise& n = config_.noise;
  const double sr = n.sigma_r_m + n.sigma_r_per_m * r;
  const double sa = n.sigma_angle_rad + n.sigma_angle_per_rad * std::fabs(angle);
  const double cb = std::cos(beta), sb = std::sin(beta);
  Eigen::Matrix2d rot;
  rot << cb, -sb, sb, cb;
  Eigen::Matrix2d cov =
      rot * Eigen::Vector2d(sr * sr, r * r * sa * sa).asDiagonal() * rot.transpose();
  blob.width_m = (d.u_max - d.u_min) * depth / k.fx_px;
  if (config_.add_extent) cov += Eigen::Matrix2d::Identity() * (blob.width_m * blob.width_m / 16.0);
  // FP -> odom: yaw and position.
  const double cy = std::cos(pose.pose.yaw_rad), sy = std::sin(pose.pose.yaw_rad);
  Eigen::Matrix2d ryaw;
  ryaw << cy, -sy, sy, cy;
  blob.centre = ryaw * p_fp.head<2>() + pose.pose.position.head<2>();
  blob.cov = ryaw * cov * ryaw.transpose();
  if (config_.add_pose_covariance) {
    const Eigen::Matrix<double, 3, 6> j = pose_jacobian(pose.pose, r_fp_base.transpose() * p_fp);
    blob.cov += (j * pose.covariance * j.transpose()).topLeftCorner<2, 2>();
  }
  blob.range_m = r;
  blob.angle_rad = angle;
  return true;
}

std::uint32_t BboxIsm::insert(const sensor::DetectionList& list, const pose::PoseEstimate& pose,
                              const grid::SemanticGrid& grid, const PatchSet& patches) {
  if (!pose.valid) {
    counters_.pose_invalid.inc();
    return 0;
  }
  counters_.lists.inc();
  std::uint32_t written = 0;
  const int n = std::clamp(list.count, 0, sensor::kMaxDetections);
  for (int q = 0; q < n; ++q) {
    const sensor::Detection& d = list.detections[static_cast<std::size_t>(q)];
    const int e = entry_of_class_[d.class_id];
    const CameraClass* cls =
        e >= 0 ? &config_.classes.entries[static_cast<std::size_t>(e)] : nullptr;
    grid::IsmPatch* patch =
        cls != nullptr ? patches[static_cast<std::size_t>(cls->layer)] : nullptr;
    if (patch == nullptr) {
      counters_.detections_unmapped.inc();
      continue;
    }
    if (!(d.confidence >= config_.min_confidence)) {
      counters_.detections_low_confidence.inc();
      continue;
    }
    Blob b;
    if (!estimate(d, pose, b)) {
      counters_.detections_invalid.inc();
      continue;
    }
    counters_.detections_mapped.inc();
    const bool log_odds =
        cls->layer >= grid.spec().layer_count ||
        grid.spec().layers[static_cast<std::size_t>(cls->layer)].kind == grid::LayerKind::kLogOdds;
    const double amp = (cls->p_class - 0.5) * std::min(1.0, d.confidence);
    std::uint32_t outside = 0, full = 0;
    bool shrunk = false, capped = false;
    splat_gaussian(
        b.centre, b.cov, config_.truncation_sigma, config_.max_cells_per_blob, grid.lattice(),
        shrunk, capped, [&](std::int64_t i, std::int64_t j, double w) {
          if (!grid.contains(i, j)) {
            ++outside;
            return;
          }
          const double p = 0.5 + amp * w;
          const bool ok =
              log_odds
                  ? patch->add(i, j, prob_u8_fast(p))
                  : patch->add(
                        i, j,
                        grid::Mass{
                            static_cast<std::uint16_t>((2.0 * p - 1.0) * grid::kMassOne + 0.5), 0});
          written += ok;
          full += !ok;
        });
    counters_.cells_outside.inc(outside);
    counters_.patch_full.inc(full);
    if (shrunk) counters_.blobs_shrunk.inc();
    if (capped) counters_.blobs_capped.inc();
  }
  return written;
}

}  // namespace fg::ism
