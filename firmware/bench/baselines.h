// The naive implementations a reviewer would compare fieldgrid against, in the same binary.
//
// They do the same job with the textbook approach and no tricks, but they are not strawmen:
// buffers are preallocated (costmap_2d allocates its temporary on every updateOrigin), the
// float log-odds grid clamps like fieldgrid does, and the Dempster grid keeps the conflict
// channel too. Bookkeeping fieldgrid does on top (occupied-area counts, tile changed flags)
// has no counterpart here. The LiDAR ISM baselines choose one value per cell and scan like
// fieldgrid does, in the usual containers (a hash map, std::set), whose nodes do allocate.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <set>
#include <unordered_map>
#include <utility>
#include <vector>

#include "core/math.h"
#include "grid/evidence.h"
#include "grid/semantic_grid.h"
#include "ism/lidar/lidar_downward.h"
#include "ism/lidar/lidar_planar.h"
#include "sensor/lidar_scan.h"

namespace fg::bench {

/// One ISM value as a naive pipeline carries it: the cell and a float probability.
struct NaiveEntry {
  std::int32_t i;
  std::int32_t j;
  float p;
};

/// Log-odds layer in T (float, or double for the ray-march baseline) over a fixed
/// (non-circular) window. Every update is an independent Bayes update (no update marker);
/// each update takes log(p / (1 - p)), reads the probability back with exp and clamps in
/// probability space.
template <typename T>
class BasicNaiveLogOddsGrid {
 public:
  BasicNaiveLogOddsGrid(std::int32_t side, std::int64_t i0, std::int64_t j0, T clamp_min_p,
                        T clamp_max_p)
      : side_(side),
        i0_(i0),
        j0_(j0),
        p_min_(clamp_min_p),
        p_max_(clamp_max_p),
        l_min_(std::log(clamp_min_p / (T{1} - clamp_min_p))),
        l_max_(std::log(clamp_max_p / (T{1} - clamp_max_p))),
        cells_(static_cast<std::size_t>(side) * static_cast<std::size_t>(side), T{0}) {}

  void update(std::int64_t i, std::int64_t j, T p) {
    const std::int64_t di = i - i0_, dj = j - j0_;
    if (di < 0 || dj < 0 || di >= side_ || dj >= side_) return;
    T& l = cells_[static_cast<std::size_t>(dj * side_ + di)];
    const T v = l + std::log(p / (T{1} - p));
    const T q = T{1} / (T{1} + std::exp(-v));
    l = q < p_min_ ? l_min_ : (q > p_max_ ? l_max_ : v);
  }
  void update(const NaiveEntry* entries, std::size_t n) {
    for (std::size_t k = 0; k < n; ++k) update(entries[k].i, entries[k].j, entries[k].p);
  }
  /// Back to the prior (all unknown). Cost: O(window).
  void clear() { std::fill(cells_.begin(), cells_.end(), T{0}); }
  T log_odds(std::int64_t i, std::int64_t j) const {
    return cells_[static_cast<std::size_t>((j - j0_) * side_ + (i - i0_))];
  }
  const T* data() const { return cells_.data(); }

 private:
  std::int32_t side_;
  std::int64_t i0_, j0_;
  T p_min_, p_max_, l_min_, l_max_;
  std::vector<T> cells_;
};
using NaiveLogOddsGrid = BasicNaiveLogOddsGrid<float>;

/// Double-precision Dempster-Shafer layer: per cell m(O), m(F) and the recent conflict k (the
/// same exponential average k += (K - k) / 8 as fieldgrid; m(Theta) = 1 - m(O) - m(F)),
/// combined by Dempster's rule with a division per cell.
class NaiveEvidenceGrid {
 public:
  using Cell = std::array<double, 3>;  ///< m(O), m(F), k
  struct Entry {
    std::int32_t i;
    std::int32_t j;
    double o;
    double f;
  };

  NaiveEvidenceGrid(std::int32_t side, std::int64_t i0, std::int64_t j0)
      : side_(side),
        i0_(i0),
        j0_(j0),
        cells_(static_cast<std::size_t>(side) * static_cast<std::size_t>(side),
               Cell{0.0, 0.0, 0.0}) {}

  void combine(const Entry* entries, std::size_t n) {
    for (std::size_t k = 0; k < n; ++k) {
      const Entry& e = entries[k];
      const std::int64_t di = e.i - i0_, dj = e.j - j0_;
      if (di < 0 || dj < 0 || di >= side_ || dj >= side_) continue;
      Cell& c = cells_[static_cast<std::size_t>(dj * side_ + di)];
      const double at = 1.0 - c[0] - c[1], bt = 1.0 - e.o - e.f;
      const double clash = c[0] * e.f + c[1] * e.o;
      const double denom = 1.0 - clash;
      if (denom <= 0.0) {  // total conflict: the cell keeps its masses, K = 1
        c[2] += (1.0 - c[2]) / 8.0;
        continue;
      }
      const double o = (c[0] * e.o + c[0] * bt + at * e.o) / denom;
      const double f = (c[1] * e.f + c[1] * bt + at * e.f) / denom;
      c[0] = o;
      c[1] = f;
      c[2] += (clash - c[2]) / 8.0;
    }
  }
  std::vector<Cell>& cells() { return cells_; }
  const Cell& cell(std::int64_t i, std::int64_t j) const {
    return cells_[static_cast<std::size_t>((j - j0_) * side_ + (i - i0_))];
  }

 private:
  std::int32_t side_;
  std::int64_t i0_, j0_;
  std::vector<Cell> cells_;
};

/// costmap_2d `updateOrigin` scrolling on the same layer set and cell sizes as fieldgrid
/// (int16 log-odds layers, 6-byte evidence cells): per layer, copy the region that stays into a
/// temporary buffer, clear the whole window to the prior, copy the region back at its new
/// place. Row-major, row by row (costmap_2d's copyMapRegion). Buffers are preallocated.
class CopyClearCopyWindow {
 public:
  CopyClearCopyWindow(std::int32_t side, int log_odds_layers, int evidence_layers)
      : side_(side),
        cells_(static_cast<std::size_t>(side) * static_cast<std::size_t>(side)),
        tmp_lo_(cells_),
        tmp_ev_(cells_) {
    for (int l = 0; l < log_odds_layers; ++l) lo_.emplace_back(cells_, std::int16_t{0});
    for (int l = 0; l < evidence_layers; ++l) ev_.emplace_back(cells_, grid::EvidenceCell{});
    i0_ = -side / 2;
    j0_ = -side / 2;
  }

  /// Moves the window origin to (new_i0, new_j0). Cost: O(window x layers) whatever the shift.
  void update_origin(std::int64_t new_i0, std::int64_t new_j0) {
    const std::int64_t di = new_i0 - i0_, dj = new_j0 - j0_;
    i0_ = new_i0;
    j0_ = new_j0;
    // Overlap in old-window coordinates; its size.
    const std::int64_t ox = std::max<std::int64_t>(0, di), oy = std::max<std::int64_t>(0, dj);
    const std::int64_t w = side_ - (di < 0 ? -di : di), h = side_ - (dj < 0 ? -dj : dj);
    for (auto& layer : lo_) move_layer(layer, tmp_lo_, ox, oy, w, h, di, dj, std::int16_t{0});
    for (auto& layer : ev_) move_layer(layer, tmp_ev_, ox, oy, w, h, di, dj, grid::EvidenceCell{});
  }
  const std::int16_t* log_odds_data(int layer) const {
    return lo_[static_cast<std::size_t>(layer)].data();
  }
  std::int16_t* log_odds_layer(int layer) { return lo_[static_cast<std::size_t>(layer)].data(); }

 private:
  template <typename T>
  void move_layer(std::vector<T>& layer, std::vector<T>& tmp, std::int64_t ox, std::int64_t oy,
                  std::int64_t w, std::int64_t h, std::int64_t di, std::int64_t dj, T prior) {
    const auto s = static_cast<std::size_t>(side_);
    const bool overlap = w > 0 && h > 0;
    if (overlap) {
      for (std::int64_t r = 0; r < h; ++r) {  // copy out the region that stays
        std::memcpy(&tmp[static_cast<std::size_t>(r) * static_cast<std::size_t>(w)],
                    &layer[static_cast<std::size_t>(oy + r) * s + static_cast<std::size_t>(ox)],
                    static_cast<std::size_t>(w) * sizeof(T));
      }
    }
    std::fill(layer.begin(), layer.end(), prior);  // clear the window
    if (!overlap) return;
    // New coordinates of the region: old minus the shift.
    const std::int64_t nx = ox - di, ny = oy - dj;
    for (std::int64_t r = 0; r < h; ++r) {  // copy back
      std::memcpy(&layer[static_cast<std::size_t>(ny + r) * s + static_cast<std::size_t>(nx)],
                  &tmp[static_cast<std::size_t>(r) * static_cast<std::size_t>(w)],
                  static_cast<std::size_t>(w) * sizeof(T));
    }
  }

  std::int32_t side_;
  std::size_t cells_;
  std::int64_t i0_, j0_;
  std::vector<std::vector<std::int16_t>> lo_;
  std::vector<std::vector<grid::EvidenceCell>> ev_;
  std::vector<std::int16_t> tmp_lo_;
  std::vector<grid::EvidenceCell> tmp_ev_;
};

/// What a copying grid pays per scroll, whatever the shift: one copy of every layer's cells
/// (int16 log-odds layers, 6-byte evidence cells) into a second, preallocated window, one
/// memcpy per layer. The lower bound of any grid that shifts its storage instead of its index.
class FullCopyWindow {
 public:
  FullCopyWindow(std::int32_t side, int log_odds_layers, int evidence_layers) {
    const std::size_t cells = static_cast<std::size_t>(side) * static_cast<std::size_t>(side);
    const std::size_t bytes =
        cells * (static_cast<std::size_t>(log_odds_layers) * sizeof(std::int16_t) +
                 static_cast<std::size_t>(evidence_layers) * sizeof(grid::EvidenceCell));
    for (int l = 0; l < log_odds_layers; ++l) layer_bytes_.push_back(cells * sizeof(std::int16_t));
    for (int l = 0; l < evidence_layers; ++l)
      layer_bytes_.push_back(cells * sizeof(grid::EvidenceCell));
    bytes_ = bytes;
    store_a_.assign(bytes + kPage, 1);
    store_b_.assign(bytes + kPage, 0);
    a_ = page_aligned(store_a_);
    b_ = page_aligned(store_b_);
  }
  /// Copies every layer from the current window into the other one, which becomes current.
  void copy() {
    std::size_t offset = 0;
    for (const std::size_t n : layer_bytes_) {
      std::memcpy(b_ + offset, a_ + offset, n);
      offset += n;
    }
    std::swap(a_, b_);
  }
  const std::uint8_t* data() const { return a_; }
  std::size_t bytes() const { return bytes_; }

 private:
  // Both windows start on a page: two plain heap blocks 16 bytes apart modulo 4 KiB made
  // glibc 2.36's memcpy (rep movsb) 5x slower on an AMD EPYC (Zen 3), which would flatter the
  // scroll; a copying grid can align its buffers, so the baseline does.
  static constexpr std::size_t kPage = 4096;
  static std::uint8_t* page_aligned(std::vector<std::uint8_t>& v) {
    const auto p = reinterpret_cast<std::uintptr_t>(v.data());
    return v.data() + ((kPage - p % kPage) % kPage);
  }
  std::vector<std::size_t> layer_bytes_;
  std::size_t bytes_ = 0;
  std::vector<std::uint8_t> store_a_, store_b_;
  std::uint8_t* a_ = nullptr;
  std::uint8_t* b_ = nullptr;
};

/// The downward LiDAR ISM (ism/lidar/lidar_downward.h) the textbook way, same configuration, same
/// result:
///  - propagation: the whole chain (Eq. 3 or Eq. 6 point, mount, pose) is one function of its
///    13 inputs (S, phi, gamma, xi, mount x y z, pose x y z roll pitch yaw); its Jacobian by
///    central differences (26 evaluations of the chain in Eigen rotations per beam), then
///    J Sigma J^T on dynamic-size matrices;
///  - splat: every cell of the truncated ellipse's bounding box is tested, its weight with
///    double exp(); the radius shrink and the hard cap as the ISM defines them (the cap in the
///    ISM's visiting order), so that both write the same cells;
///  - fusion: the ISM value is rounded to the patch's ProbU8, as the grid benchmarks hand the
///    float baseline fieldgrid's quantised values; per layer and scan a hash map keeps each
///    cell's most informative value (ties: the larger; OctoMap collects a scan's cells in a
///    hash set the same way), then one float log/exp update per cell.
class NaiveDownwardIsm {
 public:
  struct Estimate {
    Eigen::Vector3d p_odom;
    Eigen::Matrix2d cov_xy;
  };

  /// `config.model`: kFull or kSimplified. A float grid per layer `config` maps: the window
  /// (side, i0, j0) of `spec`.
  NaiveDownwardIsm(const ism::DownwardConfig& config, const grid::GridSpec& spec, std::int64_t i0,
                   std::int64_t j0)
      : config_(config),
        resolution_m_(spec.resolution_m),
        mount_(ism::paper_mount(config.geometry.mount)),
        t_mount_(config.geometry.mount.x_m, config.geometry.mount.y_m, config.geometry.mount.z_m),
        x_(kInputs),
        jac_(3, kInputs),
        inputs_cov_(Eigen::MatrixXd::Zero(kInputs, kInputs)) {
    const ism::LidarNoise& n = config.geometry.noise;
    const bool full = config.model == ism::ErrorModel::kFull;  // Eq. 6 has no roll and no z
    const double sigma[7] = {
        n.sigma_s_m, n.sigma_phi_rad, n.sigma_gamma_rad,       full ? n.sigma_xi_rad : 0.0,
        n.sigma_x_m, n.sigma_y_m,     full ? n.sigma_z_m : 0.0};
    for (int k = 0; k < 7; ++k) inputs_cov_(k, k) = sigma[k] * sigma[k];
    slot_of_class_.fill(-1);
    slot_of_layer_.fill(-1);
    layers_.reserve(grid::kMaxLayers);
    for (int k = 0; k < config.classes.count; ++k) {
      const ism::LidarClass& c = config.classes.entries[static_cast<std::size_t>(k)];
      int& slot = slot_of_layer_[static_cast<std::size_t>(c.layer)];
      if (slot < 0) {
        const grid::LayerSpec& ls = spec.layers[static_cast<std::size_t>(c.layer)];
        slot = static_cast<int>(layers_.size());
        layers_.push_back(
            {NaiveLogOddsGrid(spec.side_cells, i0, j0, static_cast<float>(ls.clamp_min_p),
                              static_cast<float>(ls.clamp_max_p)),
             {}});
        layers_.back().best.reserve(grid::IsmPatch::kMaxCells);
      }
      slot_of_class_[c.class_id] = slot;
      p_of_class_[c.class_id] = c.probability;
    }
  }

  /// Point and xy covariance of a beam, as DownwardLidarIsm::estimate.
  Estimate estimate(std::uint32_t beam, double range_m, const pose::PoseEstimate& pose) {
    const ism::LidarGeometry& g = config_.geometry;
    const pose::Pose3& b = pose.pose;
    x_ << range_m, mount_.phi_rad, g.start_angle_rad + beam * g.angle_increment_rad, mount_.xi_rad,
        0.0, 0.0, 0.0, b.position.x(), b.position.y(), b.position.z(), b.roll_rad, b.pitch_rad,
        b.yaw_rad;
    if (config_.add_pose_covariance) inputs_cov_.bottomRightCorner(6, 6) = pose.covariance;
    z_sensor_ = eq3(x_).z();
    const Eigen::Vector3d p = chain(x_, false);  // the point is always Eq. 3's
    const bool eq6 = config_.model == ism::ErrorModel::kSimplified;
    for (int c = 0; c < kInputs; ++c) {
      const double x0 = x_(c);
      x_(c) = x0 + kStep;
      const Eigen::Vector3d hi = chain(x_, eq6);
      x_(c) = x0 - kStep;
      const Eigen::Vector3d lo = chain(x_, eq6);
      x_(c) = x0;
      jac_.col(c) = (hi - lo) / (2.0 * kStep);
    }
    const Eigen::MatrixXd cov = jac_ * inputs_cov_ * jac_.transpose();
    return {p, cov.topLeftCorner(2, 2)};
  }

  /// Maps every usable beam of `scan` at `pose` into the grids (ISM and fusion).
  void insert(const sensor::LidarScan& scan, const pose::PoseEstimate& pose) {
    for (Layer& l : layers_) l.best.clear();
    const ism::LidarGeometry& g = config_.geometry;
    for (std::uint32_t k = 0; k < scan.beam_count; ++k) {
      const sensor::LidarBeam& beam = scan.beams[k];
      const std::uint32_t index = scan.first_beam + k;
      const double range = beam.range_m();
      if (beam.status != sensor::BeamStatus::kValid || index >= g.beam_count ||
          range < g.min_range_m || range > g.max_range_m || slot_of_class_[beam.class_id] < 0) {
        continue;
      }
      splat(estimate(index, range, pose), slot_of_class_[beam.class_id],
            p_of_class_[beam.class_id]);
    }
    for (Layer& l : layers_) {
      for (const auto& kv : l.best) l.grid.update(kv.second.i, kv.second.j, kv.second.p);
    }
  }

  /// The grid of `layer`, which the configuration maps.
  const NaiveLogOddsGrid& grid(int layer) const {
    return layers_[static_cast<std::size_t>(slot_of_layer_[static_cast<std::size_t>(layer)])].grid;
  }
  void clear() {
    for (Layer& l : layers_) l.grid.clear();
  }

 private:
  static constexpr int kInputs = 13;
  static constexpr double kStep = 1e-6;  ///< central differences

  struct Layer {
    NaiveLogOddsGrid grid;
    std::unordered_map<std::uint64_t, NaiveEntry> best;  ///< this scan's value per cell
  };

  static Eigen::Vector3d eq3(const Eigen::VectorXd& x) {
    using A = Eigen::AngleAxisd;
    return (A(x(3), Eigen::Vector3d::UnitX()) * A(x(1), Eigen::Vector3d::UnitY()) *
            A(x(2), Eigen::Vector3d::UnitZ())) *
           Eigen::Vector3d(x(0), 0.0, 0.0);
  }
  /// The point in odom as a function of all inputs. `eq6`: the sensor point of Eq. 6, x and y
  /// without the roll, z (which Eq. 6 does not model) held at the measured point's.
  Eigen::Vector3d chain(const Eigen::VectorXd& x, bool eq6) const {
    using A = Eigen::AngleAxisd;
    Eigen::Vector3d s;
    if (eq6) {
      s = (A(x(1), Eigen::Vector3d::UnitY()) * A(x(2), Eigen::Vector3d::UnitZ())) *
          Eigen::Vector3d(x(0), 0.0, 0.0);
      s.z() = z_sensor_;
    } else {
      s = eq3(x);
    }
    const Eigen::Vector3d base = A(mount_.psi_rad, Eigen::Vector3d::UnitZ()) * s + t_mount_ +
                                 Eigen::Vector3d(x(4), x(5), x(6));
    return (A(x(12), Eigen::Vector3d::UnitZ()) * A(x(11), Eigen::Vector3d::UnitY()) *
            A(x(10), Eigen::Vector3d::UnitX())) *
               base +
           Eigen::Vector3d(x(7), x(8), x(9));
  }

  void splat(const Estimate& e, int slot, double pc) {
    const double res = resolution_m_;
    const double cx = e.p_odom.x(), cy = e.p_odom.y();
    const auto ic = static_cast<std::int64_t>(std::floor(cx / res));
    const auto jc = static_cast<std::int64_t>(std::floor(cy / res));
    offer(slot, ic, jc, pc);
    const double det = e.cov_xy.determinant();
    if (!(det > 0.0)) return;
    const Eigen::Matrix2d info = e.cov_xy.inverse();
    const std::uint32_t cap = config_.max_cells_per_splat;
    double k = config_.truncation_sigma;
    const double cells = core::kPi * k * k * std::sqrt(det) / (res * res);
    if (cells > cap) k *= std::sqrt(cap / cells);  // the ISM's area cap
    const double k2 = k * k;
    const double hx = k * std::sqrt(e.cov_xy(0, 0)), hy = k * std::sqrt(e.cov_xy(1, 1));
    const auto i_lo = static_cast<std::int64_t>(std::floor((cx - hx) / res));
    const auto i_hi = static_cast<std::int64_t>(std::floor((cx + hx) / res));
    const auto j_lo = static_cast<std::int64_t>(std::floor((cy - hy) / res));
    const auto j_hi = static_cast<std::int64_t>(std::floor((cy + hy) / res));
    std::uint32_t visits = 1;
    // Rows from the point outwards, the ISM's order, so that the hard cap drops the same cells.
    for (std::int64_t r = 0; r <= std::max(j_hi - jc, jc - j_lo); ++r) {
      for (int side = 0; side < (r == 0 ? 1 : 2); ++side) {
        const std::int64_t j = side == 0 ? jc + r : jc - r;
        if (j < j_lo || j > j_hi) continue;
        for (std::int64_t i = i_lo; i <= i_hi; ++i) {
          if (i == ic && j == jc) continue;
          const Eigen::Vector2d d((i + 0.5) * res - cx, (j + 0.5) * res - cy);
          const double d2 = d.dot(info * d);
          if (!(d2 < k2)) continue;
          const double w =
              (std::exp(-0.5 * d2) - std::exp(-0.5 * k2)) / (1.0 - std::exp(-0.5 * k2));
          if (!(w > 0.0)) continue;
          if (visits >= cap) return;
          offer(slot, i, j, 0.5 + (pc - 0.5) * w);
          ++visits;
        }
      }
    }
  }

  /// The class layer gets p, every other mapped layer the complement (OtherLayers::kComplement).
  void offer(int slot, std::int64_t i, std::int64_t j, double p) {
    for (int s = 0; s < static_cast<int>(layers_.size()); ++s) {
      if (s == slot || config_.other_layers == ism::OtherLayers::kComplement) {
        const float q = grid::to_prob_u8(s == slot ? p : 1.0 - p) / 256.0f;  // exact in float
        keep(layers_[static_cast<std::size_t>(s)], i, j, q);
      }
    }
  }
  static void keep(Layer& l, std::int64_t i, std::int64_t j, float p) {
    const std::uint64_t key = (static_cast<std::uint64_t>(static_cast<std::uint32_t>(i)) << 32) |
                              static_cast<std::uint32_t>(j);
    const auto [it, fresh] = l.best.try_emplace(
        key, NaiveEntry{static_cast<std::int32_t>(i), static_cast<std::int32_t>(j), p});
    if (fresh) return;
    float& b = it->second.p;
    const float ip = std::fabs(p - 0.5f), ib = std::fabs(b - 0.5f);
    if (ip > ib || (ip == ib && p > b)) b = p;
  }

  ism::DownwardConfig config_;
  double resolution_m_;
  ism::PaperMount mount_;
  Eigen::Vector3d t_mount_;
  Eigen::VectorXd x_;
  Eigen::MatrixXd jac_;
  Eigen::MatrixXd inputs_cov_;
  double z_sensor_ = 0.0;
  std::array<int, 256> slot_of_class_{};  ///< index into layers_, -1 = not mapped
  std::array<double, 256> p_of_class_{};
  std::array<int, grid::kMaxLayers> slot_of_layer_{};
  std::vector<Layer> layers_;
};

/// The planar range ISM the textbook way, as a ray model: each ray sampled every resolution / 4
/// from the sensor to its end point (a visited check skips repeats of the last cell), the cells
/// of a scan collected in std::sets (a hit wins over another ray's free), then fused with double
/// log-odds of the patch's ProbU8 values. fieldgrid fills the polygon of the returns instead
/// (ism/lidar/lidar_planar.h); the agreement check counts where the two models differ.
class NaivePlanarIsm {
 public:
  NaivePlanarIsm(const ism::PlanarConfig& config, const grid::GridSpec& spec, std::int64_t i0,
                 std::int64_t j0)
      : config_(config),
        resolution_m_(spec.resolution_m),
        p_free_(grid::to_prob_u8(config.p_free) / 256.0),
        p_occ_(grid::to_prob_u8(config.p_occ) / 256.0),
        grid_(spec.side_cells, i0, j0,
              spec.layers[static_cast<std::size_t>(config.layer)].clamp_min_p,
              spec.layers[static_cast<std::size_t>(config.layer)].clamp_max_p) {
    rays_.reserve(sensor::kMaxLidarBeams);
  }

  void insert(const sensor::LidarScan& scan, const pose::PoseEstimate& pose) {
    using A = Eigen::AngleAxisd;
    const ism::LidarGeometry& g = config_.geometry;
    const pose::Pose3& b = pose.pose;
    const ism::MountPose& m = g.mount;
    const Eigen::Matrix3d r =
        (A(b.yaw_rad, Eigen::Vector3d::UnitZ()) * A(b.pitch_rad, Eigen::Vector3d::UnitY()) *
         A(b.roll_rad, Eigen::Vector3d::UnitX()))
            .toRotationMatrix();
    const Eigen::Matrix3d rs =
        r * (A(m.yaw_rad, Eigen::Vector3d::UnitZ()) * A(m.pitch_rad, Eigen::Vector3d::UnitY()) *
             A(m.roll_rad, Eigen::Vector3d::UnitX()))
                .toRotationMatrix();
    const Eigen::Vector2d o = (r * Eigen::Vector3d(m.x_m, m.y_m, m.z_m) + b.position).head<2>();
    hits_.clear();
    free_.clear();
    rays_.clear();
    for (std::uint32_t k = 0; k < scan.beam_count; ++k) {
      const sensor::LidarBeam& beam = scan.beams[k];
      const std::uint32_t index = scan.first_beam + k;
      if (beam.status == sensor::BeamStatus::kMissing || index >= g.beam_count) continue;
      double range = beam.range_m();
      const bool hit = beam.status == sensor::BeamStatus::kValid && range <= g.max_range_m;
      if (hit && range < g.min_range_m) continue;
      if (!hit && !config_.no_return_clears) continue;
      if (!hit) range = g.max_range_m;
      const double a = g.start_angle_rad + index * g.angle_increment_rad;
      const Eigen::Vector2d end =
          (rs * Eigen::Vector3d(range * std::cos(a), range * std::sin(a), 0.0)).head<2>() + o;
      rays_.push_back({end, hit});
      if (hit) hits_.insert(cell(end));
    }
    const double step = 0.25 * resolution_m_;
    for (const Ray& ray : rays_) {
      const Eigen::Vector2d d = ray.end - o;
      const double length = d.norm();
      const Cell end = cell(ray.end);
      Cell last{std::numeric_limits<std::int64_t>::min(), 0};
      for (double t = 0.0;; t += step) {
        const Cell c = t < length ? cell(o + d * (t / length)) : end;
        if (c != last) {  // visited check: the same cell again changes nothing
          last = c;
          if (ray.hit && c == end) break;
          if (hits_.count(c) == 0) free_.insert(c);
        }
        if (t >= length) break;
      }
    }
    for (const Cell& c : hits_) grid_.update(c.first, c.second, p_occ_);
    for (const Cell& c : free_) grid_.update(c.first, c.second, p_free_);
  }

  const BasicNaiveLogOddsGrid<double>& grid() const { return grid_; }
  void clear() { grid_.clear(); }

 private:
  using Cell = std::pair<std::int64_t, std::int64_t>;
  struct Ray {
    Eigen::Vector2d end;
    bool hit;
  };
  Cell cell(const Eigen::Vector2d& p) const {
    return {static_cast<std::int64_t>(std::floor(p.x() / resolution_m_)),
            static_cast<std::int64_t>(std::floor(p.y() / resolution_m_))};
  }

  ism::PlanarConfig config_;
  double resolution_m_;
  double p_free_, p_occ_;
  BasicNaiveLogOddsGrid<double> grid_;
  std::set<Cell> hits_, free_;
  std::vector<Ray> rays_;
};

}  // namespace fg::bench
