#include "ism/lidar/lidar_downward.h"

#include <cmath>

#include "grid/evidence.h"
#include "grid/log_odds.h"
#include "sensor/lidar_scan.h"

namespace fg::ism {

Eigen::Vector3d eq3_point(const BeamArgs& a) {
  const double cp = std::cos(a.phi_rad), sp = std::sin(a.phi_rad);
  const double cg = std::cos(a.gamma_rad), sg = std::sin(a.gamma_rad);
  const double cx = std::cos(a.xi_rad), sx = std::sin(a.xi_rad);
  return Eigen::Vector3d(cp * cg, cx * sg + cg * sp * sx, sx * sg - cg * sp * cx) * a.s_m;
}

Eigen::Matrix<double, 3, 4> eq4_jacobian(const BeamArgs& a) {
  const double s = a.s_m;
  const double cp = std::cos(a.phi_rad), sp = std::sin(a.phi_rad);
  const double cg = std::cos(a.gamma_rad), sg = std::sin(a.gamma_rad);
  const double cx = std::cos(a.xi_rad), sx = std::sin(a.xi_rad);
  Eigen::Matrix<double, 3, 4> j;
  // columns: d/dS, d/dphi, d/dgamma, d/dxi (the rows of the paper's J^T)
  j << cp * cg, -s * sp * cg, -s * cp * sg, 0.0, cx * sg + cg * sp * sx, s * cg * cp * sx,
      s * cx * cg - s * sg * sp * sx, -s * sx * sg + s * cg * sp * cx, sx * sg - cg * sp * cx,
      -s * cg * cp * cx, s * sx * cg + s * sg * sp * cx, s * cx * sg + s * cg * sp * sx;
  return j;
}

namespace {

Eigen::Matrix3d eq5_angular(const BeamArgs& a, const LidarNoise& n) {
  const Eigen::Matrix<double, 3, 4> j = eq4_jacobian(a);
  const Eigen::Vector4d d(n.sigma_s_m * n.sigma_s_m, n.sigma_phi_rad * n.sigma_phi_rad,
                          n.sigma_gamma_rad * n.sigma_gamma_rad, n.sigma_xi_rad * n.sigma_xi_rad);
  return j * d.asDiagonal() * j.transpose();
}

Eigen::Matrix2d eq6_angular(const BeamArgs& a, const LidarNoise& n) {
  const Eigen::Matrix<double, 2, 3> j = eq6_jacobian(a);
  const Eigen::Vector3d d(n.sigma_s_m * n.sigma_s_m, n.sigma_phi_rad * n.sigma_phi_rad,
                          n.sigma_gamma_rad * n.sigma_gamma_rad);
  return j * d.asDiagonal() * j.transpose();
}

bool finite_nonneg(double v) { return std::isfinite(v) && v >= 0.0; }

}  // namespace

Eigen::Matrix3d eq5_covariance(const BeamArgs& a, const LidarNoise& n) {
  Eigen::Matrix3d s = eq5_angular(a, n);
  s(0, 0) += n.sigma_x_m * n.sigma_x_m;
  s(1, 1) += n.sigma_y_m * n.sigma_y_m;
  s(2, 2) += n.sigma_z_m * n.sigma_z_m;
  return s;
}

Eigen::Vector3d eq6_point(const BeamArgs& a) {
  const double cp = std::cos(a.phi_rad), sp = std::sin(a.phi_rad);
  const double cg = std::cos(a.gamma_rad), sg = std::sin(a.gamma_rad);
  return Eigen::Vector3d(cp * cg, sg, -cg * sp) * a.s_m;
}

Eigen::Matrix<double, 2, 3> eq6_jacobian(const BeamArgs& a) {
  const double s = a.s_m;
  const double cp = std::cos(a.phi_rad), sp = std::sin(a.phi_rad);
  const double cg = std::cos(a.gamma_rad), sg = std::sin(a.gamma_rad);
  Eigen::Matrix<double, 2, 3> j;
  j << cp * cg, -s * sp * cg, -s * cp * sg, sg, 0.0, s * cg;
  return j;
}

Eigen::Matrix2d eq6_covariance(const BeamArgs& a, const LidarNoise& n) {
  Eigen::Matrix2d s = eq6_angular(a, n);
  s(0, 0) += n.sigma_x_m * n.sigma_x_m;
  s(1, 1) += n.sigma_y_m * n.sigma_y_m;
  return s;
}

PaperMount paper_mount(const MountPose& m) {
  // R = Rz(psi) Rx(xi) Ry(phi): row 2 = (-cxi sphi, sxi, cxi cphi), col 1 = (-spsi cxi, cpsi cxi,
  // sxi).
  const Eigen::Matrix3d r = rotation_rpy(m.roll_rad, m.pitch_rad, m.yaw_rad);
  PaperMount p;
  const double s = r(2, 1) > 1.0 ? 1.0 : (r(2, 1) < -1.0 ? -1.0 : r(2, 1));
  p.xi_rad = std::asin(s);
  p.phi_rad = std::atan2(-r(2, 0), r(2, 2));
  p.psi_rad = std::atan2(-r(0, 1), r(1, 1));
  return p;
}

// ---- DownwardLidarIsm -----------------------------------------------------------------------

bool DownwardLidarIsm::validate(const DownwardConfig& c, std::string& error) {
  const LidarGeometry& g = c.geometry;
  const LidarNoise& n = g.noise;
  if (g.beam_count == 0 || g.beam_count > sensor::kMaxLidarBeams) {
    error = "lidar: beam_count " + std::to_string(g.beam_count) + " not in 1.." +
            std::to_string(sensor::kMaxLidarBeams);
    return false;
  }
  if (!std::isfinite(g.start_angle_rad) || !std::isfinite(g.angle_increment_rad)) {
    error = "lidar: start_angle / angle_increment must be finite";
    return false;
  }
  if (!finite_nonneg(g.min_range_m) || !(g.max_range_m > g.min_range_m) || g.max_range_m > 65.535) {
    error = "lidar: need 0 <= min_range_m < max_range_m <= 65.535";
    return false;
  }
  for (double s : {n.sigma_s_m, n.sigma_phi_rad, n.sigma_gamma_rad, n.sigma_xi_rad, n.sigma_x_m,
                   n.sigma_y_m, n.sigma_z_m}) {
    if (!finite_nonneg(s)) {
      error = "lidar: noise sigmas must be finite and >= 0";
      return false;
    }
  }
  if (c.classes.count < 0 || c.classes.count > kMaxLidarClasses) {
    error = "lidar: classes: at most " + std::to_string(kMaxLidarClasses) + " entries";
    return false;
  }
  for (int k = 0; k < c.classes.count; ++k) {
    const LidarClass& e = c.classes.entries[static_cast<std::size_t>(k)];
    if (e.class_id == sensor::kNoClass || e.layer < 0 || e.layer >= grid::kMaxLayers ||
        !(e.probability > 0.5 && e.probability < 1.0)) {
      error = "lidar: classes[" + std::to_string(k) +
              "]: need class_id != 0, layer in 0..7, probability in (0.5, 1)";
      return false;
    }
    for (int m = 0; m < k; ++m) {
      if (c.classes.entries[static_cast<std::size_t>(m)].class_id == e.class_id) {
        error = "lidar: classes[" + std::to_string(k) + "]: duplicate class_id";
        return false;
      }
    }
  }
  if (c.height.enabled &&
      (!(c.height.crop_min_m < c.height.obstacle_min_m) ||
       c.height.ground_class == sensor::kNoClass || c.height.crop_class == sensor::kNoClass ||
       c.height.obstacle_class == sensor::kNoClass)) {
    error = "lidar: height: need crop_min_m < obstacle_min_m and non-zero classes";
    return false;
  }
  if (!(c.truncation_sigma > 0.0 && c.truncation_sigma <= 6.0)) {
    error = "lidar: truncation_sigma not in (0, 6]";
    return false;
  }
  const std::uint32_t per_beam = c.model == ErrorModel::kNone ? 1u : c.max_cells_per_splat;
  if (per_beam == 0 ||
      static_cast<std::uint64_t>(per_beam) * g.beam_count > grid::IsmPatch::kMaxCells) {
    error = "lidar: beam_count x max_cells_per_splat = " +
            std::to_string(static_cast<std::uint64_t>(per_beam) * g.beam_count) + " not in 1.." +
            std::to_string(grid::IsmPatch::kMaxCells) + " (patch capacity)";
    return false;
  }
  return true;
}

DownwardLidarIsm::DownwardLidarIsm(const DownwardConfig& config)
    : config_(config),
      mount_(paper_mount(config.geometry.mount)),
      rz_mount_(rotation_z(mount_.psi_rad)),
      t_mount_(config.geometry.mount.x_m, config.geometry.mount.y_m, config.geometry.mount.z_m) {
  layer_of_class_.fill(-1);
  p_of_class_.fill(0.5);
  for (int k = 0; k < config_.classes.count; ++k) {
    const LidarClass& e = config_.classes.entries[static_cast<std::size_t>(k)];
    layer_of_class_[e.class_id] = e.layer;
    p_of_class_[e.class_id] = e.probability;
    bool seen = false;
    for (int m = 0; m < layer_count_; ++m)
      seen = seen || layers_[static_cast<std::size_t>(m)] == e.layer;
    if (!seen) layers_[static_cast<std::size_t>(layer_count_++)] = e.layer;
  }
  detail::splat_exp_table();  // built here, not in the first scan
  const std::size_t slots = std::size_t{kMergeSide} * kMergeSide;
  merge_keys_.resize(slots);
  for (std::uint32_t k = 0; k < slots; ++k) merge_keys_[k] = empty_key(k);
  merge_p_.resize(slots * 2 * static_cast<std::size_t>(layer_count_));
  merge_touched_.resize(slots);
}

PointEstimate DownwardLidarIsm::estimate(std::uint32_t beam, double range_m,
                                         const pose::PoseEstimate& pose) const {
  const LidarGeometry& g = config_.geometry;
  const BeamArgs a{range_m, mount_.phi_rad,
                   g.start_angle_rad + static_cast<double>(beam) * g.angle_increment_rad,
                   mount_.xi_rad};
  const Eigen::Vector3d p_base = rz_mount_ * eq3_point(a) + t_mount_;
  const pose::Pose3& b = pose.pose;
  const Eigen::Matrix3d r = rotation_rpy(b.roll_rad, b.pitch_rad, b.yaw_rad);
  PointEstimate e;
  e.p_odom = r * p_base + b.position;
  if (config_.model == ErrorModel::kNone) return e;
  const LidarNoise& n = g.noise;
  Eigen::Matrix3d s_base = Eigen::Matrix3d::Zero();
  if (config_.model == ErrorModel::kFull) {
    s_base = eq5_angular(a, n);
    s_base(2, 2) += n.sigma_z_m * n.sigma_z_m;
  } else {
    s_base.topLeftCorner<2, 2>() = eq6_angular(a, n);
  }
  s_base = rz_mount_ * s_base * rz_mount_.transpose();
  s_base(0, 0) += n.sigma_x_m * n.sigma_x_m;
  s_base(1, 1) += n.sigma_y_m * n.sigma_y_m;
  e.cov_odom = r * s_base * r.transpose();
  if (config_.add_pose_covariance) {
    const Eigen::Matrix<double, 3, 6> jp = pose_jacobian(b, p_base);
    e.cov_odom += jp * pose.covariance * jp.transpose();
  }
  e.cov_xy = e.cov_odom.topLeftCorner<2, 2>();
  return e;
}

std::uint8_t DownwardLidarIsm::classify(const sensor::LidarBeam& beam,
                                        const Eigen::Vector3d& p) const {
  if (beam.class_id != sensor::kNoClass) return beam.class_id;
  const HeightClassifier& h = config_.height;
  if (!h.enabled) return sensor::kNoClass;
  const double above = p.z() - h.ground_z_m;
  if (above < h.crop_min_m) return h.ground_class;
  if (above < h.obstacle_min_m) return h.crop_class;
  return h.obstacle_class;
}

namespace {

// Fuse order keys: SemanticGrid::fuse keeps, per cell, the most informative entry, ties the
// larger value. key = informativeness << 1 | (value above "unknown") orders the values of this
// ISM the same way as unsigned integers, and is the whole value: its log-odds entries are
// q = 128 +- informativeness, its masses have m(O) = 0 or m(F) = 0. 0 = no entry.
// Both keys grow with the own class's p: its own value p >= 0.5 (q >= 128) and the complement
// 1 - p <= 0.5 (q <= 128) both become more informative. Hence the best of a cell's values is
// the better of the keys of its largest own p and its largest p behind a complement.
std::uint32_t own_key(bool evidence, double p) {
  if (evidence) {
    const grid::Mass m = grid::to_mass(2.0 * p - 1.0, 1.0 - 2.0 * p);
    return static_cast<std::uint32_t>(m.o) << 1 | (m.o != 0);
  }
  grid::ProbU8 q, q_complement;
  prob_u8_pair(p, q, q_complement);
  const int d = q - grid::kProbUnknown;
  return static_cast<std::uint32_t>(2 * d + (d > 0));
}
std::uint32_t complement_key(bool evidence, double p) {
  if (evidence) {
    const double c = 1.0 - p;
    return static_cast<std::uint32_t>(grid::to_mass(2.0 * c - 1.0, 1.0 - 2.0 * c).f) << 1;
  }
  grid::ProbU8 q, q_complement;
  prob_u8_pair(p, q, q_complement);
  return static_cast<std::uint32_t>(2 * (grid::kProbUnknown - q_complement));
}

}  // namespace

inline void DownwardLidarIsm::merge(const Targets& t, std::int64_t i, std::int64_t j,
                                    const Select& select, double p, Tally& tally) {
  const std::uint32_t s = (static_cast<std::uint32_t>(j) & (kMergeSide - 1)) << kMergeBits |
                          (static_cast<std::uint32_t>(i) & (kMergeSide - 1));
  const std::uint64_t key = cell_key(i, j);
  const std::uint64_t held = merge_keys_[s];
  const bool fresh = held != key;
  const bool empty = held == empty_key(s);
  if (fresh & !empty) emit(t, s);  // a slot collision: the older cell is written out early
  merge_touched_[tally.used] = s;  // branch-free: kept only for an empty slot
  tally.used += fresh & empty;
  tally.claimed += fresh;
  merge_keys_[s] = key;
  double* v = &merge_p_[static_cast<std::size_t>(s) * 2 * static_cast<std::size_t>(t.count)];
  for (int k = 0; k < 2 * t.count; ++k) {  // branch-free: a fresh cell starts from 0 (none)
    const double x = fresh ? 0.0 : v[k];
    const double y = select.update[static_cast<std::size_t>(k)] ? p : 0.0;
    v[k] = x > y ? x : y;
  }
}

void DownwardLidarIsm::emit(const Targets& t, std::uint32_t s) {
  const std::uint64_t cell = merge_keys_[s];
  const auto i = static_cast<std::int32_t>(static_cast<std::uint32_t>(cell));
  const auto j = static_cast<std::int32_t>(static_cast<std::uint32_t>(cell >> 32));
  const double* v = &merge_p_[static_cast<std::size_t>(s) * 2 * static_cast<std::size_t>(t.count)];
  for (int m = 0; m < t.count; ++m) {
    const bool evidence = t.evidence[static_cast<std::size_t>(m)];
    const double own = v[2 * m], other = v[2 * m + 1];  // 0 = none (p > 0.5 otherwise)
    const std::uint32_t a = own > 0.0 ? own_key(evidence, own) : 0;
    const std::uint32_t b = other > 0.0 ? complement_key(evidence, other) : 0;
    const std::uint32_t key = a > b ? a : b;
    if (key == 0) continue;
    const auto inf = static_cast<std::uint16_t>(key >> 1);
    const bool above = (key & 1) != 0;
    grid::IsmPatch* patch = t.patch[static_cast<std::size_t>(m)];
    const bool ok = evidence
                        ? patch->add(i, j, above ? grid::Mass{inf, 0} : grid::Mass{0, inf})
                        : patch->add(i, j,
                                     static_cast<grid::ProbU8>(above ? grid::kProbUnknown + inf
                                                                     : grid::kProbUnknown - inf));
    if (ok) {
      ++written_;
    } else {
      ++full_;
    }
  }
}

std::uint32_t DownwardLidarIsm::insert(const sensor::LidarScan& scan,
                                       const pose::PoseEstimate& pose,
                                       const grid::SemanticGrid& grid, const PatchSet& patches) {
  if (!pose.valid) {
    counters_.pose_invalid.inc();
    return 0;
  }
  counters_.scans.inc();
  const LidarGeometry& g = config_.geometry;
  const std::uint32_t n =
      scan.beam_count < sensor::kMaxLidarBeams ? scan.beam_count : sensor::kMaxLidarBeams;
  Targets t;
  std::array<int, grid::kMaxLayers> target_of_layer;
  target_of_layer.fill(-1);
  for (int m = 0; m < layer_count_; ++m) {
    const int layer = layers_[static_cast<std::size_t>(m)];
    grid::IsmPatch* patch = patches[static_cast<std::size_t>(layer)];
    if (patch == nullptr) continue;
    target_of_layer[static_cast<std::size_t>(layer)] = t.count;
    t.patch[static_cast<std::size_t>(t.count)] = patch;
    t.evidence[static_cast<std::size_t>(t.count)] =
        grid.spec().layers[static_cast<std::size_t>(layer)].kind == grid::LayerKind::kEvidence;
    ++t.count;
  }
  const bool complement = config_.other_layers == OtherLayers::kComplement;
  std::uint32_t outside = 0;
  Tally tally;
  written_ = full_ = 0;

  for (std::uint32_t k = 0; k < n; ++k) {
    const sensor::LidarBeam& beam = scan.beams[k];
    const std::uint32_t index = static_cast<std::uint32_t>(scan.first_beam) + k;
    if (beam.status == sensor::BeamStatus::kMissing || index >= g.beam_count) {
      counters_.beams_missing.inc();
      continue;
    }
    const double range = beam.range_m();
    if (beam.status != sensor::BeamStatus::kValid || range < g.min_range_m ||
        range > g.max_range_m) {
      counters_.beams_no_return.inc();
      continue;
    }
    const PointEstimate e = estimate(index, range, pose);
    const std::uint8_t cls = classify(beam, e.p_odom);
    const int layer = layer_of_class_[cls];
    const int own = layer < 0 ? -1 : target_of_layer[static_cast<std::size_t>(layer)];
    if (own < 0) {
      counters_.beams_unclassified.inc();
      continue;
    }
    counters_.beams_used.inc();
    const double pc = p_of_class_[cls];
    Select select;
    for (int m = 0; m < t.count; ++m) {
      select.update[static_cast<std::size_t>(2 * m)] = m == own;
      select.update[static_cast<std::size_t>(2 * m + 1)] = m != own && complement;
    }
    auto visit = [&](std::int64_t i, std::int64_t j, double w) {
      if (!grid.contains(i, j)) {
        ++outside;
        return;
      }
      ++tally.merges;
      merge(t, i, j, select, 0.5 + (pc - 0.5) * w, tally);
    };
    if (config_.model == ErrorModel::kNone) {
      const grid::Lattice& lat = grid.lattice();
      visit(
          static_cast<std::int64_t>(std::floor((e.p_odom.x() - lat.origin_x_m) / lat.resolution_m)),
          static_cast<std::int64_t>(std::floor((e.p_odom.y() - lat.origin_y_m) / lat.resolution_m)),
          1.0);
      continue;
    }
    bool shrunk = false, capped = false;
    splat_gaussian(e.p_odom.head<2>(), e.cov_xy, config_.truncation_sigma,
                   config_.max_cells_per_splat, grid.lattice(), shrunk, capped, visit);
    if (shrunk) counters_.splats_shrunk.inc();
    if (capped) counters_.splats_capped.inc();
  }
  for (std::uint32_t m = 0; m < tally.used; ++m) {
    const std::uint32_t slot = merge_touched_[m];
    emit(t, slot);
    merge_keys_[slot] = empty_key(slot);
  }
  if (outside != 0) counters_.cells_outside.inc(outside);
  if (tally.merges != 0) counters_.splat_cells.inc(tally.merges);
  if (tally.merges != tally.claimed) counters_.cells_merged.inc(tally.merges - tally.claimed);
  if (full_ != 0) counters_.patch_full.inc(full_);
  return written_;
}

}  // namespace fg::ism
