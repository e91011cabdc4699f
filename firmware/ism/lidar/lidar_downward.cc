#include "ism/lidar/lidar_downward.h"

#include <cmath>

#include "grid/evidence.h"
#include "grid/log_odds.h"
#include "sensor/lidar_scan.h"

namespace fg::ism {

namespace {

/// The sines and cosines of Eq. 3-6, so that a scan computes phi's and xi's once.
struct BeamTrig {
  double s, cp, sp, cg, sg, cx, sx;
};
BeamTrig trig_of(const BeamArgs& a) {
  return {a.s_m,
          std::cos(a.phi_rad),
          std::sin(a.phi_rad),
          std::cos(a.gamma_rad),
          std::sin(a.gamma_rad),
          std::cos(a.xi_rad),
          std::sin(a.xi_rad)};
}

Eigen::Vector3d eq3_point(const BeamTrig& t) {
  const double cp = t.cp, sp = t.sp, cg = t.cg, sg = t.sg, cx = t.cx, sx = t.sx;
  return Eigen::Vector3d(cp * cg, cx * sg + cg * sp * sx, sx * sg - cg * sp * cx) * t.s;
}

Eigen::Matrix<double, 3, 4> eq4_jacobian(const BeamTrig& t) {
  const double s = t.s, cp = t.cp, sp = t.sp, cg = t.cg, sg = t.sg, cx = t.cx, sx = t.sx;
  Eigen::Matrix<double, 3, 4> j;
  // columns: d/dS, d/dphi, d/dgamma, d/dxi (the rows of the paper's J^T)
  j << cp * cg, -s * sp * cg, -s * cp * sg, 0.0, cx * sg + cg * sp * sx, s * cg * cp * sx,
      s * cx * cg - s * sg * sp * sx, -s * sx * sg + s * cg * sp * cx, sx * sg - cg * sp * cx,
      -s * cg * cp * cx, s * sx * cg + s * sg * sp * cx, s * cx * sg + s * cg * sp * sx;
  return j;
}

Eigen::Matrix<double, 2, 3> eq6_jacobian(const BeamTrig& t) {
  const double s = t.s, cp = t.cp, sp = t.sp, cg = t.cg, sg = t.sg;
  Eigen::Matrix<double, 2, 3> j;
  j << cp * cg, -s * sp * cg, -s * cp * sg, sg, 0.0, s * cg;
  return j;
}

}  // namespace

Eigen::Vector3d eq3_point(const BeamArgs& a) { return eq3_point(trig_of(a)); }

Eigen::Matrix<double, 3, 4> eq4_jacobian(const BeamArgs& a) { return eq4_jacobian(trig_of(a)); }

namespace {

Eigen::Matrix3d eq5_angular(const BeamTrig& a, const LidarNoise& n) {
  const Eigen::Matrix<double, 3, 4> j = eq4_jacobian(a);
  const Eigen::Vector4d d(n.sigma_s_m * n.sigma_s_m, n.sigma_phi_rad * n.sigma_phi_rad,
                          n.sigma_gamma_rad * n.sigma_gamma_rad, n.sigma_xi_rad * n.sigma_xi_rad);
  return j * d.asDiagonal() * j.transpose();
}

Eigen::Matrix2d eq6_angular(const BeamTrig& a, const LidarNoise& n) {
  const Eigen::Matrix<double, 2, 3> j = eq6_jacobian(a);
  const Eigen::Vector3d d(n.sigma_s_m * n.sigma_s_m, n.sigma_phi_rad * n.sigma_phi_rad,
                          n.sigma_gamma_rad * n.sigma_gamma_rad);
  return j * d.asDiagonal() * j.transpose();
}

bool finite_nonneg(double v) { return std::isfinite(v) && v >= 0.0; }

}  // namespace

Eigen::Matrix3d eq5_covariance(const BeamArgs& a, const LidarNoise& n) {
  Eigen::Matrix3d s = eq5_angular(trig_of(a), n);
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

Eigen::Matrix<double, 2, 3> eq6_jacobian(const BeamArgs& a) { return eq6_jacobian(trig_of(a)); }

Eigen::Matrix2d eq6_covariance(const BeamArgs& a, const LidarNoise& n) {
  Eigen::Matrix2d s = eq6_angular(trig_of(a), n);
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
      cos_phi_(std::cos(mount_.phi_rad)),
      sin_phi_(std::sin(mount_.phi_rad)),
      cos_xi_(std::cos(mount_.xi_rad)),
      sin_xi_(std::sin(mount_.xi_rad)),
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
  const LidarGeometry& g = config_.geometry;
  cos_gamma_.resize(g.beam_count);
  sin_gamma_.resize(g.beam_count);
  for (std::uint32_t b = 0; b < g.beam_count; ++b) {
    const double gamma = g.start_angle_rad + static_cast<double>(b) * g.angle_increment_rad;
    cos_gamma_[b] = std::cos(gamma);
    sin_gamma_[b] = std::sin(gamma);
  }
  span_.resize(sensor::kMaxLidarBeams);
  detail::splat_exp_table();  // built here, not in the first scan
  const std::size_t slots = std::size_t{kMergeSide} * kMergeSide;
  merge_keys_.resize(slots);
  for (std::uint32_t k = 0; k < slots; ++k) merge_keys_[k] = empty_key(k);
  merge_p_.resize(slots * static_cast<std::size_t>(layer_count_));
  merge_touched_.resize(slots);
}

DownwardLidarIsm::Frame DownwardLidarIsm::frame_of(const pose::PoseEstimate& pose) {
  Frame f;
  f.pose = pose;
  const pose::Pose3& b = pose.pose;
  f.r = rotation_rpy(b.roll_rad, b.pitch_rad, b.yaw_rad);
  // pose_jacobian is linear in p: its angle columns at the unit vectors are the factors'
  // columns, bit for bit (x * 1 + 0 + 0), so factor * p is pose_jacobian's own product.
  for (int k = 0; k < 3; ++k) {
    const Eigen::Matrix<double, 3, 6> jk = pose_jacobian(b, Eigen::Vector3d::Unit(k));
    for (int c = 0; c < 3; ++c)
      f.jacobian_factor[static_cast<std::size_t>(c)].col(k) = jk.col(3 + c);
  }
  return f;
}

PointEstimate DownwardLidarIsm::estimate(std::uint32_t beam, double range_m,
                                         const pose::PoseEstimate& pose) const {
  return estimate(beam, range_m, frame_of(pose));
}

PointEstimate DownwardLidarIsm::estimate(std::uint32_t beam, double range_m, const Frame& f) const {
  const LidarGeometry& g = config_.geometry;
  const double gamma = g.start_angle_rad + static_cast<double>(beam) * g.angle_increment_rad;
  const bool known = beam < cos_gamma_.size();
  const BeamTrig a{range_m,
                   cos_phi_,
                   sin_phi_,
                   known ? cos_gamma_[beam] : std::cos(gamma),
                   known ? sin_gamma_[beam] : std::sin(gamma),
                   cos_xi_,
                   sin_xi_};
  const Eigen::Vector3d p_base = rz_mount_ * eq3_point(a) + t_mount_;
  PointEstimate e;
  e.p_odom = f.r * p_base + f.pose.pose.position;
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
  e.cov_odom = f.r * s_base * f.r.transpose();
  if (config_.add_pose_covariance) {
    Eigen::Matrix<double, 3, 6> jp;
    jp.leftCols<3>().setIdentity();
    for (int c = 0; c < 3; ++c)
      jp.col(3 + c) = f.jacobian_factor[static_cast<std::size_t>(c)] * p_base;
    e.cov_odom += jp * f.pose.covariance * jp.transpose();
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

/// Per beam: its target, its class probability and its visible span.
struct DownwardLidarIsm::BeamTarget {
  int own = 0;
  double pc = 0.5;
  VisibleSpan span;
};

inline void DownwardLidarIsm::visit(std::int64_t i, std::int64_t j, double w, const BeamTarget& k) {
  if (i < window_i0_ || i >= window_i0_ + window_side_ || j < window_j0_ ||
      j >= window_j0_ + window_side_) {
    ++outside_;
    return;
  }
  merge((static_cast<std::uint32_t>(j) & (kMergeSide - 1)) << kMergeBits |
            (static_cast<std::uint32_t>(i) & (kMergeSide - 1)),
        i, j, w, k);
}

inline void DownwardLidarIsm::merge(std::uint32_t s, std::int64_t i, std::int64_t j, double w,
                                    const BeamTarget& k) {
  ++merges_;
  const double p = 0.5 + (k.pc - 0.5) * w;
  const std::uint64_t cell = cell_key(i, j);
  if (merge_keys_[s] != cell) claim(s, cell);
  double& x = merge_p_[static_cast<std::size_t>(s) * static_cast<std::size_t>(layer_count_) +
                       static_cast<std::size_t>(k.own)];
  x = x > p ? x : p;
}

void DownwardLidarIsm::claim(std::uint32_t s, std::uint64_t cell) {
  if (merge_keys_[s] != empty_key(s)) {
    emit(s);  // a slot collision: the older cell is written out early
  } else {
    merge_touched_[used_++] = s;
  }
  merge_keys_[s] = cell;
  ++claimed_;
  double* v = &merge_p_[static_cast<std::size_t>(s) * static_cast<std::size_t>(layer_count_)];
  for (int m = 0; m < targets_; ++m) v[m] = 0.0;
}

void DownwardLidarIsm::emit(std::uint32_t s) {
  const std::uint64_t cell = merge_keys_[s];
  const auto i = static_cast<std::int32_t>(static_cast<std::uint32_t>(cell));
  const auto j = static_cast<std::int32_t>(static_cast<std::uint32_t>(cell >> 32));
  const double* v = &merge_p_[static_cast<std::size_t>(s) * static_cast<std::size_t>(layer_count_)];
  // The largest p behind a complement into target m is the largest own p of the others:
  // the first of the two largest, or the second for the target that holds the first.
  double first = 0.0, second = 0.0;
  int first_at = -1;
  if (config_.other_layers == OtherLayers::kComplement) {
    for (int n = 0; n < targets_; ++n) {
      if (v[n] > first) {
        second = first;
        first = v[n];
        first_at = n;
      } else if (v[n] > second) {
        second = v[n];
      }
    }
  }
  for (int m = 0; m < targets_; ++m) {
    const bool evidence = target_evidence_[static_cast<std::size_t>(m)];
    const double other = m == first_at ? second : first;
    const std::uint32_t a = v[m] > 0.0 ? own_key(evidence, v[m]) : 0;  // 0 = none (p > 0.5)
    const std::uint32_t b = other > 0.0 ? complement_key(evidence, other) : 0;
    const std::uint32_t key = a > b ? a : b;
    if (key == 0) continue;
    const auto inf = static_cast<std::uint16_t>(key >> 1);
    const bool above = (key & 1) != 0;
    grid::IsmPatch* patch = target_patch_[static_cast<std::size_t>(m)];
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

// The bounded Gaussian of splat_gaussian (ism/splat.h), cell for cell: the same rows in the
// same order, the same spans, membership by the same d^2 < k^2 and w > 0, the same cap. What
// differs: (1) a row's members are a run (d^2 is convex in i), found from the span's ends, and
// the cap and the window cut the run by arithmetic, not per cell; (2) exp(-d^2 / 2) along the
// run: consecutive values have the ratio r_i = exp(-(d^2_{i+1} - d^2_i) / 2), and
// r_{i+1} = r_i exp(-a res^2), so two table exps start a row and two multiplies replace
// splat_exp's look-up and degree-6 polynomial per cell. The products drift by ~ n^2 / 2 ulp
// over n cells (~1e-13 for n = 25, as the table's 1e-14). A row whose run ends within 1e-9 of
// d^2 = k^2 (where w > 0 is decided) goes cell by cell with splat_exp, so the visited cells
// are splat_gaussian's.
void DownwardLidarIsm::splat(const PointEstimate& e, const BeamTarget& bk) {
  // Everything the cell loop reads is a local: stores through the cache's pointers could
  // otherwise alias the members, and each cell would reload them.
  const double ox = lattice_.origin_x_m, oy = lattice_.origin_y_m;
  const double res = lattice_.resolution_m;
  const double inv_res = 1.0 / res;
  const double cx = e.p_odom.x(), cy = e.p_odom.y();
  const std::int64_t ic = detail::floor_i64((cx - ox) * inv_res);
  const std::int64_t jc = detail::floor_i64((cy - oy) * inv_res);
  visit(ic, jc, 1.0, bk);
  std::uint32_t visits = 1;
  const std::uint32_t max_cells = config_.max_cells_per_splat;
  const Eigen::Matrix2d& cov = e.cov_xy;
  const double sxx = cov(0, 0), syy = cov(1, 1), sxy = 0.5 * (cov(0, 1) + cov(1, 0));
  const double det = sxx * syy - sxy * sxy;
  double k = config_.truncation_sigma;
  if (!(sxx > 0.0) || !(syy > 0.0) || !(det > 1e-18) || !(k > 0.0)) return;
  const double cells = core::kPi * k * k * std::sqrt(det) * inv_res * inv_res;
  if (cells > static_cast<double>(max_cells)) {
    k *= std::sqrt(static_cast<double>(max_cells) / cells);
    counters_.splats_shrunk.inc();
  }
  const double k2 = k * k;
  // splat_gaussian's exp: the table inside it (k2 < 36), else std::exp.
  const detail::SplatExpTable& table = detail::splat_exp_table();
  const bool in_table = k2 < 2.0 * kSplatExpMax;
  auto gauss = [&](double u) {
    return in_table ? detail::splat_exp_in_range(table, u < 0.0 ? 0.0 : u) : std::exp(-u);
  };
  const double floor_w = gauss(0.5 * k2);
  const double scale_w = 1.0 / (1.0 - floor_w);
  const double a = syy / det, b = -sxy / det, c = sxx / det;  // information matrix
  const double inv_a = 1.0 / a;
  const double ares2 = a * res * res;
  const double step = splat_exp(ares2);  // r_{i+1} / r_i
  const double hy = k * std::sqrt(syy);
  const std::int64_t j_lo = detail::ceil_i64((cy - hy - oy) * inv_res - 0.5);
  const std::int64_t j_hi = detail::floor_i64((cy + hy - oy) * inv_res - 0.5);
  const std::int64_t wi0 = window_i0_, wi1 = window_i0_ + window_side_ - 1;
  const std::int64_t wj0 = window_j0_, wj1 = window_j0_ + window_side_ - 1;
  const double amp = bk.pc - 0.5;
  const int own = bk.own;
  std::uint64_t* const keys = merge_keys_.data();
  double* const best = merge_p_.data() + own;
  const auto stride = static_cast<std::size_t>(layer_count_);
  std::uint32_t merges = 0, outside = 0;
  const bool clip = std::isfinite(bk.span.lo_m);
  const double nx = scan_dir_x_, ny = scan_dir_y_;
  const double v_lo = bk.span.lo_m, v_hi = bk.span.hi_m;
  constexpr double kExactMargin = 1e-9;  // k^2 - d^2 below which w > 0 takes splat_exp
  const std::int64_t reach = std::max(j_hi - jc, jc - j_lo);
  for (std::int64_t r = 0; r <= reach; ++r) {
    for (int side = 0; side < (r == 0 ? 1 : 2); ++side) {
      const std::int64_t j = side == 0 ? jc + r : jc - r;
      if (j < j_lo || j > j_hi) continue;
      const double dy = oy + (static_cast<double>(j) + 0.5) * res - cy;
      const double disc = b * b * dy * dy - a * (c * dy * dy - k2);
      if (disc < 0.0) continue;
      const double sq = std::sqrt(disc);
      const double x_lo = cx + (-b * dy - sq) * inv_a;
      const double x_hi = cx + (-b * dy + sq) * inv_a;
      const std::int64_t i_lo = detail::ceil_i64((x_lo - ox) * inv_res - 0.5) - 1;
      const std::int64_t i_hi = detail::floor_i64((x_hi - ox) * inv_res - 0.5) + 1;
      const double by = 2.0 * b * dy, cyy = c * dy * dy;  // d2 = dx (a dx + 2 b dy) + c dy^2
      auto d2_of = [&](std::int64_t i) {
        const double dx = ox + (static_cast<double>(i) + 0.5) * res - cx;
        return dx * (a * dx + by) + cyy;
      };
      // splat_gaussian's membership.
      auto member = [&](double d2) {
        return d2 < k2 && (k2 - d2 >= kExactMargin || gauss(0.5 * d2) - floor_w > 0.0);
      };
      // The run of members: d2 is convex in i, so they are the cells between the first and the
      // last member (found from the widened span's ends), and with both ends kExactMargin
      // inside k2, every cell between is too: a member with w > 0 whichever exp decides.
      std::int64_t lo = i_lo, hi = i_hi;
      double d2_lo = d2_of(lo);
      while (lo <= hi && !member(d2_lo)) d2_lo = d2_of(++lo);
      if (lo > hi) continue;
      double d2_hi = hi == lo ? d2_lo : d2_of(hi);
      while (hi > lo && !member(d2_hi)) d2_hi = d2_of(--hi);
      const bool grazing = k2 - d2_lo < kExactMargin || k2 - d2_hi < kExactMargin;
      if (clip) {
        // The visible cells of the run: v is linear in i, so they are a run too; its ends by
        // arithmetic, then settled by cell_visible's own test (the rounding of the division).
        const double vy = ny * (oy + (static_cast<double>(j) + 0.5) * res);
        auto visible = [&](std::int64_t i) {
          const double v = nx * (ox + (static_cast<double>(i) + 0.5) * res) + vy;
          return v >= v_lo && v <= v_hi;
        };
        if (nx == 0.0) {
          if (!visible(lo)) continue;
        } else {
          double ia = ((v_lo - vy) / nx - ox) * inv_res - 0.5;
          double ib = ((v_hi - vy) / nx - ox) * inv_res - 0.5;
          if (ia > ib) std::swap(ia, ib);
          const double lim_lo = static_cast<double>(lo) - 2.0,
                       lim_hi = static_cast<double>(hi) + 2.0;
          ia = ia > lim_lo ? ia : lim_lo;  // also takes an infinite bound
          ib = ib < lim_hi ? ib : lim_hi;
          lo = std::max(lo, detail::ceil_i64(ia) - 1);
          hi = std::min(hi, detail::floor_i64(ib) + 1);
          while (lo <= hi && !visible(lo)) ++lo;
          while (hi >= lo && !visible(hi)) --hi;
          if (lo > hi) continue;
        }
      }
      const std::int64_t skip = j == jc ? ic : hi + 1;  // the centre cell, visited first
      const bool row_inside = j >= wj0 && j <= wj1;
      const std::uint32_t row_slot = (static_cast<std::uint32_t>(j) & (kMergeSide - 1))
                                     << kMergeBits;
      const std::uint64_t row_key = cell_key(0, j);
      auto merge_cell = [&](std::int64_t i, double w) {
        ++merges;
        const double p = 0.5 + amp * (w * scale_w);
        const std::uint32_t slot = row_slot | (static_cast<std::uint32_t>(i) & (kMergeSide - 1));
        const std::uint64_t cell = row_key | static_cast<std::uint32_t>(i);
        if (keys[slot] != cell) claim(slot, cell);
        double& x = best[slot * stride];
        x = x > p ? x : p;
      };
      if (grazing) {
        // A row grazing the boundary: cell by cell, as splat_gaussian.
        for (std::int64_t i = lo; i <= hi; ++i) {
          const double d2 = d2_of(i);
          if (i == skip || !member(d2)) continue;
          if (visits >= max_cells) {
            counters_.splats_capped.inc();
            merges_ += merges;
            outside_ += outside;
            return;
          }
          ++visits;
          if (!row_inside || i < wi0 || i > wi1) {
            ++outside;
          } else {
            merge_cell(i, gauss(0.5 * d2) - floor_w);
          }
        }
        continue;
      }
      // Every cell of [lo, hi] but the centre is a member: the cap cuts the run at `last`.
      const bool has_skip = skip <= hi && skip >= lo;
      const std::int64_t members = hi - lo + 1 - has_skip;
      const std::int64_t room = static_cast<std::int64_t>(max_cells - visits);
      std::int64_t last = hi;
      if (members > room) {
        last = lo + room - 1;
        if (has_skip && skip <= last) ++last;
      }
      const std::int64_t in_lo = row_inside ? std::max(lo, wi0) : last + 1;
      const std::int64_t in_hi = row_inside ? std::min(last, wi1) : last;
      const std::int64_t taken = std::min(members, room);
      visits += static_cast<std::uint32_t>(taken);
      const std::int64_t inside = in_hi - in_lo + 1 - (has_skip && skip >= in_lo && skip <= in_hi);
      outside += static_cast<std::uint32_t>(taken - (in_lo <= in_hi ? inside : 0));
      if (in_lo <= in_hi) {
        const double dx = ox + (static_cast<double>(in_lo) + 0.5) * res - cx;
        const double d2_first = dx * (a * dx + by) + cyy;          // d2_of(in_lo)
        const double h = 0.5 * res * (a * (2.0 * dx + res) + by);  // half the step of d2
        double g = detail::splat_exp_in_range(table, d2_first < 0.0 ? 0.0 : 0.5 * d2_first);
        double ratio = h >= 0.0 ? splat_exp(h) : 1.0 / splat_exp(-h);  // g_{i+1} / g_i
        for (std::int64_t i = in_lo; i <= in_hi; ++i) {
          const double gi = g;
          g *= ratio;
          ratio *= step;
          if (i != skip) merge_cell(i, gi - floor_w);
        }
      }
      if (members > room) {
        counters_.splats_capped.inc();
        merges_ += merges;
        outside_ += outside;
        return;
      }
    }
  }
  merges_ += merges;
  outside_ += outside;
}

void DownwardLidarIsm::begin(const sensor::LidarScan& scan, const pose::PoseEstimate& pose,
                             const grid::SemanticGrid& grid, const PatchSet& patches) {
  if (open_) finish();
  if (!pose.valid) {
    counters_.pose_invalid.inc();
    return;
  }
  counters_.scans.inc();
  open_ = true;
  frame_ = frame_of(pose);
  lattice_ = grid.lattice();
  window_i0_ = grid.window_i0();
  window_j0_ = grid.window_j0();
  window_side_ = grid.side();
  targets_ = 0;
  target_of_layer_.fill(-1);
  for (int m = 0; m < layer_count_; ++m) {
    const int layer = layers_[static_cast<std::size_t>(m)];
    grid::IsmPatch* patch = patches[static_cast<std::size_t>(layer)];
    if (patch == nullptr) continue;
    const bool evidence =
        grid.spec().layers[static_cast<std::size_t>(layer)].kind == grid::LayerKind::kEvidence;
    target_of_layer_[static_cast<std::size_t>(layer)] = targets_;
    target_patch_[static_cast<std::size_t>(targets_)] = patch;
    target_evidence_[static_cast<std::size_t>(targets_)] = evidence;
    ++targets_;
  }
  merges_ = claimed_ = used_ = 0;
  outside_ = written_ = full_ = 0;
  find_visible_spans(scan);
}

bool DownwardLidarIsm::usable_return(const sensor::LidarScan& scan, std::uint32_t k,
                                     std::uint32_t& index, double& range_m) const {
  const sensor::LidarBeam& beam = scan.beams[k];
  index = static_cast<std::uint32_t>(scan.first_beam) + k;
  range_m = beam.range_m();
  return beam.status == sensor::BeamStatus::kValid && index < config_.geometry.beam_count &&
         range_m >= config_.geometry.min_range_m && range_m <= config_.geometry.max_range_m;
}

void DownwardLidarIsm::find_visible_spans(const sensor::LidarScan& scan) {
  const std::uint32_t n =
      scan.beam_count < sensor::kMaxLidarBeams ? scan.beam_count : sensor::kMaxLidarBeams;
  for (std::uint32_t k = 0; k < n; ++k) span_[k] = VisibleSpan{};
  scan_dir_x_ = scan_dir_y_ = 0.0;
  if (!config_.clip_occluded || config_.model == ErrorModel::kNone) return;
  // The scanner's axes in odom: beams u(gamma) = m (cos gamma, sin gamma, 0); the scan plane's
  // normal is m e_z, gamma grows along m e_y.
  const Eigen::Matrix3d m = frame_.r * rz_mount_ * rotation_rpy(mount_.xi_rad, 0.0, 0.0) *
                            rotation_rpy(0.0, mount_.phi_rad, 0.0);  // Rx(xi) Ry(phi): Eq. 3
  const Eigen::Vector3d normal = m.col(2), ahead = m.col(1);
  double nx = -normal.y(), ny = normal.x();
  const double len = std::hypot(nx, ny);
  if (!(len > 1e-6)) return;  // a horizontal scan plane: no line on the ground
  const double sign =
      (nx * ahead.x() + ny * ahead.y()) * config_.geometry.angle_increment_rad < 0.0 ? -1.0 : 1.0;
  nx *= sign / len;
  ny *= sign / len;
  const Eigen::Vector3d o = frame_.r * t_mount_ + frame_.pose.pose.position;
  const double noise3 = 3.0 * config_.geometry.noise.sigma_s_m;
  const double floor_m = lattice_.resolution_m;
  const double half_step = 0.5 * std::fabs(config_.geometry.angle_increment_rad);
  // The previous return: its beam, point on the line and line terms (none: prev = n).
  std::uint32_t prev = n;
  double v_prev = 0.0, z_prev = 0.0, g_prev = 0.0, c_prev = 0.0;
  bool down_prev = false;
  for (std::uint32_t k = 0; k < n; ++k) {
    std::uint32_t index = 0;
    double range = 0.0;
    if (!usable_return(scan, k, index, range)) continue;
    const double cg = cos_gamma_[index], sg = sin_gamma_[index];
    const Eigen::Vector3d u = m * Eigen::Vector3d(cg, sg, 0.0);
    const Eigen::Vector3d du = m * Eigen::Vector3d(-sg, cg, 0.0);  // d u / d gamma
    const Eigen::Vector3d p = o + range * u;
    const double v = nx * p.x() + ny * p.y();
    const double c = nx * u.x() + ny * u.y();
    const bool down = u.z() < -1e-9;
    const double g = down ? c / -u.z() : 0.0;
    // The return's footprint: half the way to its neighbours' rays on a horizontal surface at
    // its height, (z_sensor - z) |dg/dgamma| |increment| / 2 either side.
    const double dg =
        down ? ((nx * du.x() + ny * du.y()) * -u.z() + c * du.z()) / (u.z() * u.z()) : 0.0;
    const double foot = (o.z() - p.z()) * std::fabs(dg) * half_step;
    VisibleSpan& own = span_[k];
    own = VisibleSpan{v - foot, v + foot};
    if (prev < n) {
      bool gap = false;
      if (down && down_prev) {
        const double z_low = p.z() < z_prev ? p.z() : z_prev;
        const double expected = (o.z() - z_low) * (g - g_prev);
        const double tol = std::max(floor_m, noise3 * std::sqrt(c * c + c_prev * c_prev));
        gap = v - v_prev > expected + tol;
      }
      if (gap) {
        counters_.occlusion_gaps.inc();
      } else {  // neighbours: each reaches the other's point
        VisibleSpan& before = span_[prev];
        before.lo_m = v < before.lo_m ? v : before.lo_m;
        before.hi_m = v > before.hi_m ? v : before.hi_m;
        own.lo_m = v_prev < own.lo_m ? v_prev : own.lo_m;
        own.hi_m = v_prev > own.hi_m ? v_prev : own.hi_m;
      }
    }
    prev = k;
    v_prev = v;
    z_prev = p.z();
    g_prev = g;
    c_prev = c;
    down_prev = down;
  }
  scan_dir_x_ = nx;
  scan_dir_y_ = ny;
}

void DownwardLidarIsm::add_beams(const sensor::LidarScan& scan, std::uint32_t k_begin,
                                 std::uint32_t k_end) {
  if (!open_) return;
  const LidarGeometry& g = config_.geometry;
  const std::uint32_t n =
      scan.beam_count < sensor::kMaxLidarBeams ? scan.beam_count : sensor::kMaxLidarBeams;
  for (std::uint32_t k = k_begin; k < k_end && k < n; ++k) {
    const sensor::LidarBeam& beam = scan.beams[k];
    std::uint32_t index = 0;
    double range = 0.0;
    if (!usable_return(scan, k, index, range)) {
      if (beam.status == sensor::BeamStatus::kMissing || index >= g.beam_count) {
        counters_.beams_missing.inc();
      } else {
        counters_.beams_no_return.inc();
      }
      continue;
    }
    const PointEstimate e = estimate(index, range, frame_);
    const std::uint8_t cls = classify(beam, e.p_odom);
    const int layer = layer_of_class_[cls];
    const int own = layer < 0 ? -1 : target_of_layer_[static_cast<std::size_t>(layer)];
    if (own < 0) {
      counters_.beams_unclassified.inc();
      continue;
    }
    counters_.beams_used.inc();
    BeamTarget bk;
    bk.own = own;
    bk.pc = p_of_class_[cls];
    bk.span = span_[k];
    if (config_.model == ErrorModel::kNone) {
      const grid::Lattice& lat = lattice_;
      visit(
          static_cast<std::int64_t>(std::floor((e.p_odom.x() - lat.origin_x_m) / lat.resolution_m)),
          static_cast<std::int64_t>(std::floor((e.p_odom.y() - lat.origin_y_m) / lat.resolution_m)),
          1.0, bk);
      continue;
    }
    splat(e, bk);
  }
}

std::uint32_t DownwardLidarIsm::finish() {
  if (!open_) return 0;
  open_ = false;
  for (std::uint32_t m = 0; m < used_; ++m) {
    const std::uint32_t slot = merge_touched_[m];
    emit(slot);
    merge_keys_[slot] = empty_key(slot);
  }
  if (outside_ != 0) counters_.cells_outside.inc(outside_);
  if (merges_ != 0) counters_.splat_cells.inc(merges_);
  if (merges_ != claimed_) counters_.cells_merged.inc(merges_ - claimed_);
  if (full_ != 0) counters_.patch_full.inc(full_);
  return written_;
}

std::uint32_t DownwardLidarIsm::insert(const sensor::LidarScan& scan,
                                       const pose::PoseEstimate& pose,
                                       const grid::SemanticGrid& grid, const PatchSet& patches) {
  begin(scan, pose, grid, patches);
  add_beams(scan, 0, scan.beam_count);
  return finish();
}

}  // namespace fg::ism
