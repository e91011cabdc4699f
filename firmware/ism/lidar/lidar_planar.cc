#include "ism/lidar/lidar_planar.h"

#include "grid/evidence.h"
#include "grid/log_odds.h"
#include "ism/geometry.h"
#include "sensor/lidar_scan.h"

namespace fg::ism {

bool PlanarLidarIsm::validate(const PlanarConfig& c, std::string& error) {
  const LidarGeometry& g = c.geometry;
  if (g.beam_count == 0 || g.beam_count > sensor::kMaxLidarBeams) {
    error = "lidar: beam_count " + std::to_string(g.beam_count) + " not in 1.." +
            std::to_string(sensor::kMaxLidarBeams);
    return false;
  }
  if (!std::isfinite(g.start_angle_rad) || !std::isfinite(g.angle_increment_rad)) {
    error = "lidar: start_angle / angle_increment must be finite";
    return false;
  }
  if (!(g.min_range_m >= 0.0) || !(g.max_range_m > g.min_range_m) || g.max_range_m > 65.535) {
    error = "lidar: need 0 <= min_range_m < max_range_m <= 65.535";
    return false;
  }
  if (c.layer < 0 || c.layer >= grid::kMaxLayers) {
    error = "lidar: layer not in 0..7";
    return false;
  }
  if (!(c.p_free > 0.0 && c.p_free < 0.5) || !(c.p_occ > 0.5 && c.p_occ < 1.0)) {
    error = "lidar: need 0 < p_free < 0.5 < p_occ < 1";
    return false;
  }
  const int q_occ = grid::to_prob_u8(c.p_occ), q_free = grid::to_prob_u8(c.p_free);
  if (q_occ - grid::kProbUnknown < grid::kProbUnknown - q_free) {
    error =
        "lidar: p_occ must be at least as informative as p_free (|p_occ - 0.5| >= "
        "|0.5 - p_free|) so that a hit wins over a neighbouring ray's free in one scan";
    return false;
  }
  return true;
}

PlanarLidarIsm::PlanarLidarIsm(const PlanarConfig& config)
    : config_(config),
      r_mount_(rotation_rpy(config.geometry.mount.roll_rad, config.geometry.mount.pitch_rad,
                            config.geometry.mount.yaw_rad)),
      t_mount_(config.geometry.mount.x_m, config.geometry.mount.y_m, config.geometry.mount.z_m) {}

std::uint32_t PlanarLidarIsm::max_cells_per_ray(double resolution_m) const {
  return 2u * static_cast<std::uint32_t>(std::ceil(config_.geometry.max_range_m / resolution_m)) +
         2u;
}

std::uint32_t PlanarLidarIsm::insert(const sensor::LidarScan& scan, const pose::PoseEstimate& pose,
                                     const grid::SemanticGrid& grid, grid::IsmPatch& patch) {
  if (!pose.valid) {
    counters_.pose_invalid.inc();
    return 0;
  }
  counters_.scans.inc();
  const LidarGeometry& g = config_.geometry;
  const pose::Pose3& b = pose.pose;
  const Eigen::Matrix3d r = rotation_rpy(b.roll_rad, b.pitch_rad, b.yaw_rad);
  const Eigen::Matrix3d r_sensor = r * r_mount_;
  const Eigen::Vector3d origin = r * t_mount_ + b.position;
  const std::uint32_t n =
      scan.beam_count < sensor::kMaxLidarBeams ? scan.beam_count : sensor::kMaxLidarBeams;
  const bool log_odds =
      grid.spec().layers[static_cast<std::size_t>(config_.layer)].kind == grid::LayerKind::kLogOdds;
  const grid::ProbU8 q_free = grid::to_prob_u8(config_.p_free);
  const grid::ProbU8 q_occ = grid::to_prob_u8(config_.p_occ);
  const grid::Mass m_free = grid::to_mass(0.0, 1.0 - 2.0 * config_.p_free);
  const grid::Mass m_occ = grid::to_mass(2.0 * config_.p_occ - 1.0, 0.0);
  std::uint32_t written = 0, full = 0;
  auto add = [&](std::int64_t i, std::int64_t j, bool occupied) {
    const bool ok = log_odds ? patch.add(i, j, occupied ? q_occ : q_free)
                             : patch.add(i, j, occupied ? m_occ : m_free);
    if (ok) {
      ++written;
    } else {
      ++full;
    }
  };

  // Pass 1: end points; hits go into the patch first.
  const grid::Lattice& lat = grid.lattice();
  for (std::uint32_t k = 0; k < n; ++k) {
    Ray& ray = rays_[k];
    ray.used = false;
    const sensor::LidarBeam& beam = scan.beams[k];
    const std::uint32_t index = static_cast<std::uint32_t>(scan.first_beam) + k;
    if (beam.status == sensor::BeamStatus::kMissing || index >= g.beam_count) {
      counters_.beams_skipped.inc();
      continue;
    }
    double range = beam.range_m();
    ray.hit = beam.status == sensor::BeamStatus::kValid && range <= g.max_range_m;
    if (ray.hit && range < g.min_range_m) {
      counters_.beams_skipped.inc();
      continue;
    }
    if (!ray.hit) {
      if (!config_.no_return_clears) {
        counters_.beams_skipped.inc();
        continue;
      }
      range = g.max_range_m;
    }
    const double angle = g.start_angle_rad + static_cast<double>(index) * g.angle_increment_rad;
    const Eigen::Vector3d end =
        r_sensor * Eigen::Vector3d(range * std::cos(angle), range * std::sin(angle), 0.0) + origin;
    ray = {origin.x(), origin.y(), end.x(), end.y(), ray.hit, true};
    if (ray.hit) {
      counters_.beams_hit.inc();
      const auto i =
          static_cast<std::int64_t>(std::floor((end.x() - lat.origin_x_m) / lat.resolution_m));
      const auto j =
          static_cast<std::int64_t>(std::floor((end.y() - lat.origin_y_m) / lat.resolution_m));
      if (grid.contains(i, j)) add(i, j, true);
    } else {
      counters_.beams_clear.inc();
    }
  }

  // Pass 2: free cells along the rays (the hit cell excluded), stopping where a ray leaves the
  // window after having been inside it (the window is convex).
  const std::uint32_t cap = max_cells_per_ray(lat.resolution_m);
  for (std::uint32_t k = 0; k < n; ++k) {
    const Ray& ray = rays_[k];
    if (!ray.used) continue;
    const auto ie =
        static_cast<std::int64_t>(std::floor((ray.x1 - lat.origin_x_m) / lat.resolution_m));
    const auto je =
        static_cast<std::int64_t>(std::floor((ray.y1 - lat.origin_y_m) / lat.resolution_m));
    bool inside = false;
    traverse_ray(lat, ray.x0, ray.y0, ray.x1, ray.y1, cap, [&](std::int64_t i, std::int64_t j) {
      if (!grid.contains(i, j)) return !inside;
      inside = true;
      if (ray.hit && i == ie && j == je) return false;
      add(i, j, false);
      return true;
    });
  }
  if (full != 0) counters_.patch_full.inc(full);
  return written;
}

}  // namespace fg::ism
