#include "bench/workloads.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <stdexcept>
#include <string>
#include <utility>

#include "core/math.h"
#include "ism/geometry.h"
#include "sensor/lidar_scan.h"

namespace fg::bench {
namespace {

using core::kDegToRad;
using core::kPi;

void add_log_odds(LogOddsWorkload& w, std::int64_t i, std::int64_t j, double p) {
  const grid::ProbU8 q = grid::to_prob_u8(p);
  w.patch->add(i, j, q);
  // The naive pipeline gets the same quantised probability, so both fuse the same evidence.
  w.naive.push_back(
      {static_cast<std::int32_t>(i), static_cast<std::int32_t>(j), static_cast<float>(q) / 256.0f});
}

/// `distinct`: the producer knows each cell comes once (a camera footprint does; overlapping
/// LiDAR splats do not, and the worst-case bound is measured without the promise).
LogOddsWorkload make(int layer, bool distinct = false) {
  LogOddsWorkload w;
  w.patch = std::make_unique<grid::IsmPatch>();
  w.patch->reset(static_cast<std::uint8_t>(layer), distinct);
  return w;
}

grid::GridSpec checked(const grid::GridSpec& s) {
  std::string error;
  if (!grid::validate(s, error)) throw std::runtime_error(error);
  return s;
}

ism::LidarGeometry lidar_geometry() {
  ism::LidarGeometry g;
  g.beam_count = static_cast<std::uint16_t>(kLidarBeams);
  g.start_angle_rad = -45.0 * kDegToRad;
  g.angle_increment_rad = 90.0 / 540.0 * kDegToRad;
  g.mount.x_m = 1.5;
  g.mount.z_m = 2.0;
  g.mount.pitch_rad = 30.0 * kDegToRad;
  g.noise.sigma_s_m = 0.02;
  g.noise.sigma_phi_rad = 0.02;
  g.noise.sigma_gamma_rad = 0.005;
  g.noise.sigma_xi_rad = 0.01;
  g.noise.sigma_x_m = g.noise.sigma_y_m = g.noise.sigma_z_m = 0.01;
  return g;
}

/// Range and class of the first surface along o + t d (d unit, pointing down): the ground
/// z = 0 or a crop row, a box x in [c - 0.15, c + 0.15], z in [0, 0.5], unbounded in y (slab
/// test in x and z).
std::pair<double, std::uint8_t> cast(const Eigen::Vector3d& o, const Eigen::Vector3d& d) {
  double range = -o.z() / d.z();
  std::uint8_t cls = kLidarGroundClass;
  for (int k = 0; k < 22; ++k) {  // FieldWorld's rows (x0 -8.25 m, pitch 0.75 m) within 8 m
    const double c = -8.25 + (k + 0.5) * 0.75;
    double t_near = (0.5 - o.z()) / d.z(), t_far = range;
    if (std::fabs(d.x()) < 1e-12) {
      if (std::fabs(o.x() - c) > 0.15) continue;
    } else {
      double t1 = (c - 0.15 - o.x()) / d.x(), t2 = (c + 0.15 - o.x()) / d.x();
      if (t1 > t2) std::swap(t1, t2);
      t_near = std::max(t_near, t1);
      t_far = std::min(t_far, t2);
    }
    if (t_near <= t_far && t_near < range) {
      range = t_near;
      cls = kLidarCropClass;
    }
  }
  return {range, cls};
}

}  // namespace

grid::GridSpec bench_spec(std::int32_t side) {
  grid::GridSpec s;
  s.resolution_m = kResolutionM;
  s.side_cells = side;
  s.layer_count = kLogOddsLayers + kEvidenceLayers;
  const char* names[] = {"obstacle", "processed", "crop_row", "person", "ipm_evidence"};
  for (int l = 0; l < s.layer_count; ++l) {
    grid::LayerSpec& ls = s.layers[static_cast<std::size_t>(l)];
    ls.name = names[l];
    ls.kind = l < kLogOddsLayers ? grid::LayerKind::kLogOdds : grid::LayerKind::kEvidence;
  }
  return checked(s);
}

grid::GridSpec scroll_spec(std::int32_t side) {
  grid::GridSpec s;
  s.resolution_m = kResolutionM;
  s.side_cells = side;
  s.layer_count = kScrollLogOddsLayers + kScrollEvidenceLayers;
  const char* names[] = {"obstacle", "processed", "crop_row", "person",
                         "ground",   "vehicle",   "water",    "ipm_evidence"};
  for (int l = 0; l < s.layer_count; ++l) {
    grid::LayerSpec& ls = s.layers[static_cast<std::size_t>(l)];
    ls.name = names[l];
    ls.kind = l < kScrollLogOddsLayers ? grid::LayerKind::kLogOdds : grid::LayerKind::kEvidence;
  }
  return checked(s);
}

LogOddsWorkload dense_rows_workload(int layer, bool invert) {
  LogOddsWorkload w = make(layer, /*distinct=*/true);
  std::mt19937 rng(17);
  std::uniform_real_distribution<double> prob(0.1, 0.9);
  std::vector<grid::ProbU8> q(kDenseSide);
  for (std::int64_t j = -kDenseSide / 2; j < kDenseSide / 2; ++j) {
    const std::int64_t i0 = -kDenseSide / 2;
    for (std::int32_t k = 0; k < kDenseSide; ++k) {
      const double p = prob(rng);
      q[static_cast<std::size_t>(k)] = grid::to_prob_u8(invert ? 1.0 - p : p);
      w.naive.push_back({static_cast<std::int32_t>(i0 + k), static_cast<std::int32_t>(j),
                         static_cast<float>(q[static_cast<std::size_t>(k)]) / 256.0f});
    }
    if (!w.patch->add_row(i0, j, kDenseSide, q.data()))
      throw std::runtime_error("dense_rows_workload: patch full");
  }
  return w;
}

LogOddsWorkload dense_spans_workload(int layer, bool invert) {
  LogOddsWorkload w = make(layer, /*distinct=*/true);
  std::mt19937 rng(19);
  std::uniform_real_distribution<double> prob(0.1, 0.9);
  for (std::int64_t j = -kDenseSide / 2; j < kDenseSide / 2; ++j) {
    const double p = prob(rng);
    const grid::ProbU8 q = grid::to_prob_u8(invert ? 1.0 - p : p);
    const std::int64_t i0 = -kDenseSide / 2;
    if (!w.patch->add_span(i0, i0 + kDenseSide, j, q))
      throw std::runtime_error("dense_spans_workload: patch full");
    for (std::int32_t k = 0; k < kDenseSide; ++k) {
      w.naive.push_back({static_cast<std::int32_t>(i0 + k), static_cast<std::int32_t>(j),
                         static_cast<float>(q) / 256.0f});
    }
  }
  return w;
}

LogOddsWorkload lidar_workload(int layer, bool hit) {
  LogOddsWorkload w = make(layer);
  const double sigma = 0.2, peak = 0.4;  // p = 0.5 +- 0.4 exp(-d^2 / 2 sigma^2)
  for (int b = 0; b < kLidarBeams; ++b) {
    const double a = (-135.0 + 0.5 * b) * kPi / 180.0;
    // A smooth field boundary with some clutter: 3 .. 19 m.
    const double r = 11.0 + 6.0 * std::sin(3.0 * a) + 2.0 * std::sin(17.0 * a);
    const double x = r * std::cos(a), y = r * std::sin(a);
    const auto ci = static_cast<std::int64_t>(std::floor(x / kResolutionM));
    const auto cj = static_cast<std::int64_t>(std::floor(y / kResolutionM));
    for (std::int64_t dj = -2; dj <= 2; ++dj) {
      for (std::int64_t di = -2; di <= 2; ++di) {
        const double cx = (static_cast<double>(ci + di) + 0.5) * kResolutionM;
        const double cy = (static_cast<double>(cj + dj) + 0.5) * kResolutionM;
        const double d2 = (cx - x) * (cx - x) + (cy - y) * (cy - y);
        const double g = peak * std::exp(-d2 / (2.0 * sigma * sigma));
        add_log_odds(w, ci + di, cj + dj, hit ? 0.5 + g : 0.5 - g);
      }
    }
  }
  return w;
}

LogOddsWorkload camera_workload(int layer, bool invert) {
  LogOddsWorkload w = make(layer, /*distinct=*/true);
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> prob(0.1, 0.9);
  // Rows 2 m .. ahead of the centre, half width growing from 8 m with distance, clipped to the
  // 256-cell window (+-128 cells), until exactly kCameraCells cells.
  for (std::int64_t j = 10; w.patch->size() < kCameraCells; ++j) {
    const auto half = std::min<std::int64_t>(127, 40 + (j - 10) * 4 / 5);
    for (std::int64_t i = -half; i < half && w.patch->size() < kCameraCells; ++i) {
      const double p = prob(rng);
      add_log_odds(w, i, j, invert ? 1.0 - p : p);
    }
  }
  return w;
}

LogOddsWorkload scattered_workload(int layer, std::int32_t side, std::uint32_t count, bool invert) {
  LogOddsWorkload w = make(layer);
  std::vector<std::int64_t> cells(static_cast<std::size_t>(side) * static_cast<std::size_t>(side));
  for (std::size_t k = 0; k < cells.size(); ++k) cells[k] = static_cast<std::int64_t>(k);
  std::mt19937 rng(13);
  std::shuffle(cells.begin(), cells.end(), rng);
  std::uniform_real_distribution<double> prob(0.1, 0.9);
  for (std::uint32_t k = 0; k < count && k < cells.size(); ++k) {
    const std::int64_t i = cells[k] % side - side / 2, j = cells[k] / side - side / 2;
    const double p = prob(rng);
    add_log_odds(w, i, j, invert ? 1.0 - p : p);
  }
  return w;
}

EvidenceWorkload evidence_workload(int layer, std::int32_t side, std::uint32_t seed) {
  EvidenceWorkload w;
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> mass(0.0, 0.6);
  for (std::int64_t j = -side / 2; j < side / 2; ++j) {
    for (std::int64_t i = -side / 2; i < side / 2; ++i) {
      if (w.patches.empty() || w.patches.back()->size() == grid::IsmPatch::kMaxCells) {
        w.patches.push_back(std::make_unique<grid::IsmPatch>());
        w.patches.back()->reset(static_cast<std::uint8_t>(layer), /*distinct=*/true);
      }
      const double o = mass(rng);
      const double f = std::min(mass(rng), 0.9 - o);
      const grid::Mass m = grid::to_mass(o, f);
      w.patches.back()->add(i, j, m);
      w.naive.push_back({static_cast<std::int32_t>(i), static_cast<std::int32_t>(j),
                         m.o / double{grid::kMassOne}, m.f / double{grid::kMassOne}});
    }
  }
  return w;
}

grid::GridSpec lidar_downward_spec() {
  grid::GridSpec s;
  s.resolution_m = 0.02;
  s.side_cells = 1024;
  s.layer_count = 3;
  s.layers[0].name = "processed";
  s.layers[kLidarGroundLayer].name = "ground";
  s.layers[kLidarCropLayer].name = "crop";
  return checked(s);
}

grid::GridSpec lidar_planar_spec() {
  grid::GridSpec s;
  s.resolution_m = 0.05;
  s.side_cells = 1024;
  s.layer_count = 1;
  s.layers[0].name = "obstacle";
  return checked(s);
}

ism::DownwardConfig lidar_downward_config(ism::ErrorModel model) {
  ism::DownwardConfig c;
  c.geometry = lidar_geometry();
  c.model = model;
  c.truncation_sigma = 2.0;
  c.max_cells_per_splat = 121;
  c.classes.count = 2;
  c.classes.entries[0] = {kLidarGroundClass, static_cast<std::int8_t>(kLidarGroundLayer), 0.8};
  c.classes.entries[1] = {kLidarCropClass, static_cast<std::int8_t>(kLidarCropLayer), 0.8};
  std::string error;
  if (!ism::DownwardLidarIsm::validate(c, error)) throw std::runtime_error(error);
  return c;
}

ism::PlanarConfig lidar_planar_config() {
  ism::PlanarConfig c;
  c.geometry = lidar_geometry();
  c.resolution_m = lidar_planar_spec().resolution_m;
  std::string error;
  if (!ism::PlanarLidarIsm::validate(c, error)) throw std::runtime_error(error);
  return c;
}

pose::PoseEstimate LidarDrive::pose(std::uint32_t k) const {
  pose::PoseEstimate e;
  e.pose.position = Eigen::Vector3d(0.0, -12.0 + kLidarSpeedMps / kLidarScanHz * k, 0.0);
  e.pose.yaw_rad = 0.5 * kPi;
  e.covariance(0, 0) = e.covariance(1, 1) = 0.05 * 0.05;
  e.covariance(5, 5) = 0.5 * kDegToRad * 0.5 * kDegToRad;
  e.valid = true;
  return e;
}

const LidarDrive& lidar_drive() {
  static const LidarDrive drive = [] {
    LidarDrive d;
    const ism::LidarGeometry g = lidar_geometry();
    const pose::PoseEstimate p = d.pose(0);
    const Eigen::Matrix3d r = ism::rotation_rpy(0.0, 0.0, p.pose.yaw_rad);
    const Eigen::Matrix3d rs = r * ism::rotation_rpy(0.0, g.mount.pitch_rad, 0.0);
    const Eigen::Vector3d o = p.pose.position + r * Eigen::Vector3d(g.mount.x_m, 0.0, g.mount.z_m);
    std::mt19937 rng(3);
    std::normal_distribution<double> noise(0.0, g.noise.sigma_s_m);
    d.scans.resize(kLidarScanHz);
    for (std::size_t s = 0; s < d.scans.size(); ++s) {
      sensor::LidarScan& scan = d.scans[s];
      scan.sequence = static_cast<std::uint32_t>(s);
      scan.beam_count = g.beam_count;
      for (std::uint16_t b = 0; b < g.beam_count; ++b) {
        const double a = g.start_angle_rad + b * g.angle_increment_rad;
        const auto [range, cls] = cast(o, rs * Eigen::Vector3d(std::cos(a), std::sin(a), 0.0));
        sensor::LidarBeam& beam = scan.beams[b];
        beam.range_mm = static_cast<std::uint16_t>(std::lround((range + noise(rng)) * 1000.0));
        beam.class_id = cls;
        beam.status = sensor::BeamStatus::kValid;
      }
    }
    return d;
  }();
  return drive;
}

}  // namespace fg::bench
