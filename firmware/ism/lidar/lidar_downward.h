// Downward-facing LiDAR ISM with error propagation (paper III.A.1, Eq. 3-6, Fig. 2-3).
//
// ## The paper's angles, as used here
// Eq. 3 is exactly X_S = Rx(xi) * Ry(phi) * Rz(gamma) * (S, 0, 0)^T + T (multiply it out: the
// x row cphi*cgamma, the y row cxi*sgamma + cgamma*sphi*sxi, the z row sxi*sgamma -
// cgamma*sphi*cxi), and Eq. 6 is the same with xi = 0 ("rolling is omitted"). Hence:
//   gamma = the BEAM angle in the scan plane, about the scanner's z axis (varies per beam:
//           start_angle + beam * increment);
//   phi   = the mount PITCH about y (positive = tilted down: with phi = 90 deg the scan plane is
//           the vertical y-z plane and the beams fan across the swath, as in Fig. 2);
//   xi    = the mount ROLL about x, applied after the pitch (outermost).
// sigma_phi / sigma_xi are the attitude noise of the scanner (the paper's first assumption: the
// angular uncertainty lives in the scanner frame), sigma_gamma the beam-angle noise, sigma_x/y/z
// the vibration of the mount, uncorrelated with the angles (second assumption).
// MountPose is given in URDF rpy (R = Rz(yaw) Ry(pitch) Rx(roll)); it is decomposed once, at
// construction, into R = Rz(psi) Rx(xi) Ry(phi) (psi = mount yaw, an extra noise-free rotation
// outside Eq. 3). With zero mount roll, phi = pitch and psi = yaw exactly.
//
// ## Chain per beam
//   p_base = Rz(psi) X_S(S, phi, gamma, xi) + T,   Sigma_base = Rz(psi) Sigma_XS Rz(psi)^T + D_xyz
//   p_odom = R(base attitude) p_base + t,          Sigma_odom = R Sigma_base R^T + J_pose P
//   J_pose^T
// with P the 6x6 pose covariance (x y z roll pitch yaw, all terms used) and J_pose the 3x6
// Jacobian of the rigid transform. The xy block of Sigma_odom is the splat's covariance.
// ErrorModel::kSimplified uses Eq. 6 (no roll, no z: a 2x2 embedded with zero z rows) for
// Sigma_XS; the POINT is always Eq. 3 (identical to Eq. 6 when the mount roll is zero).
//
// ## Splat (bounded Gaussian)
// For each cell whose centre has Mahalanobis distance d <= k (k = truncation_sigma, possibly
// reduced so the ellipse fits the cap, see below):
//   w(d) = (exp(-d^2/2) - exp(-k^2/2)) / (1 - exp(-k^2/2)),   p = 0.5 + (p_class - 0.5) w(d).
// w is 1 in the cell that contains the measured point (the peak is exactly p_class there, as in
// the sparse map), decreases monotonically and is exactly 0 (p = 0.5, no information) at the
// truncation boundary, so the truncation leaves no step. p stays in (1 - p_class, p_class) inside
// (0, 1). Why the amplitude form and not a mass-normalised one (p - 0.5 proportional to the
// Gaussian's integral over the cell): the latter makes the information per cell depend on the
// grid resolution and on sigma (a wide splat would carry almost nothing), whereas the map
// class is spatially continuous (ground, crop rows) and the grid's one-value-per-cell fusion
// already keeps overlapping splats of one scan from being counted as independent evidence.
// Cap: if the ellipse (pi k^2 sqrt(det) / res^2 cells) exceeds max_cells_per_splat, k is reduced
// so that it fits (counted in splats_shrunk); rows are visited from the point outwards and a
// hard stop at the cap (splats_capped) guarantees the bound.
//
// ## Other layers
// OtherLayers::kComplement (default): every OTHER mapped layer with a patch receives the
// complement 1 - p in the same cells (the classes are mutually exclusive at the surface the
// downward scanner sees: a crop point is evidence against ground there); kUntouched writes the
// class layer only. Evidence layers get the least-committed mass with BetP(O) = p:
// m(O) = max(0, 2p - 1), m(F) = max(0, 1 - 2p).
//
// ## Visibility (clip_occluded, default on)
// The splat spreads a return's class over the posterior of its point. Most of that spread is
// common to the whole scan (mount angles, attitude, pose move every return together); relative
// to each other the returns of one scan are placed to the range noise. So across the scan line
// the scan itself says where each class is seen: a return speaks for the line only up to its
// neighbours' points (they saw the cells beyond), and where the scan saw nothing (the shadow
// behind a crop row) for no one. Along the track nothing in the scan observes the
// displacement: the splat keeps its full extent there, and that is the density gain of Fig. 3.
// Per scan (begin()), the returns are taken in beam order along the line: v = n . p_xy, n the
// direction in which the scan plane meets any horizontal surface (e_z x the plane's normal,
// signed so that v grows with the beam index). Consecutive returns a, b are NEIGHBOURS unless
// b lies farther along the line than a horizontal surface at the lower of their heights
// would put it by more than the range noise explains:
//   v_b - v_a > (z_sensor - z_low) (g_b - g_a) + max(res, 3 sigma_S sqrt(c_a^2 + c_b^2)),
// g = (n . u_xy) / -u_z and c = n . u_xy for a beam's unit direction u: an occlusion gap (the
// lower surface between them was hidden: a row's far edge, then the ground beyond its shadow).
// A return's span is its footprint (half the way to its neighbours' rays on a horizontal
// surface at its height), widened to the points of its neighbours; its splat writes only the
// cells whose centre lies in the span (the strip of the line's normal through it). The cell of
// the point itself always gets the point's class, as in the sparse map. Effect: no class in a
// row's shadow, and a row face's returns (all at one v, ~1 m along the track) no longer lay a
// crop band over the ground in front of the face; the span cut along the covariance's
// regression direction (the displaced line) was tried and spilled more (docs/lidar.md).
// Cost: one pass over the scan in begin() (two 3x3 products, a division and a square root per
// return; 16 bytes per beam held) and per splat row one clip of its run by arithmetic.
//
// ErrorModel::kNone writes only the cell of the measured point (the sparse baseline of Fig. 3).
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "core/counter.h"
#include "core/math.h"
#include "grid/polygon_raster.h"
#include "ism/geometry.h"
#include "ism/lidar/lidar_geometry.h"
#include "ism/patch_set.h"
#include "ism/splat.h"
#include "pose/pose.h"
#include "sensor/lidar_scan.h"

namespace fg::ism {

// ---- the paper's equations (constant time, no allocation) ------------------------------------

/// Arguments of Eq. 3: range S, pitch phi, beam angle gamma, roll xi.
struct BeamArgs {
  double s_m = 0.0;
  double phi_rad = 0.0;
  double gamma_rad = 0.0;
  double xi_rad = 0.0;
};

/// Eq. 3 without T: the point in the (yaw-free) vehicle frame.
Eigen::Vector3d eq3_point(const BeamArgs& a);
/// Eq. 4: d X_S / d (S, phi, gamma, xi), 3x4 (the paper prints its transpose).
Eigen::Matrix<double, 3, 4> eq4_jacobian(const BeamArgs& a);
/// Eq. 5: J diag(s_S^2, s_phi^2, s_gamma^2, s_xi^2) J^T + diag(s_x^2, s_y^2, s_z^2).
Eigen::Matrix3d eq5_covariance(const BeamArgs& a, const LidarNoise& n);
/// Eq. 6: X_S' (xi ignored), its 2x3 Jacobian d(x, y) / d(S, phi, gamma) and the 2x2 covariance.
Eigen::Vector3d eq6_point(const BeamArgs& a);
Eigen::Matrix<double, 2, 3> eq6_jacobian(const BeamArgs& a);
Eigen::Matrix2d eq6_covariance(const BeamArgs& a, const LidarNoise& n);

/// The paper's mount angles from a URDF mount pose: R = Rz(psi) Rx(xi) Ry(phi).
struct PaperMount {
  double psi_rad = 0.0;  ///< mount yaw (outside Eq. 3)
  double phi_rad = 0.0;  ///< Eq. 3 phi
  double xi_rad = 0.0;   ///< Eq. 3 xi
};
PaperMount paper_mount(const MountPose& m);

/// grid::to_prob_u8(p) and to_prob_u8(1 - p) for p in [0.5, 1], bit for bit, without its
/// std::round (a libm call per splat cell) or clamps: p is capped once below 511/512, where
/// both values would clamp. For x = 256 p (or 256 (1 - p)) in [0.5, 256), x + 0.5 is exact
/// except where it reaches a power of two, which cannot move its floor across an integer.
inline void prob_u8_pair(double p, grid::ProbU8& q, grid::ProbU8& q_complement) {
  constexpr double kMax = 511.0 / 512 - 0x1p-53;  // 256 kMax + 0.5 < 256
  const double c = p < kMax ? p : kMax;
  q = static_cast<grid::ProbU8>(static_cast<int>(c * 256.0 + 0.5));  // truncation = floor
  q_complement = static_cast<grid::ProbU8>(static_cast<int>((1.0 - c) * 256.0 + 0.5));
}

// ---- the ISM --------------------------------------------------------------------------------

enum class ErrorModel : std::uint8_t {
  kNone,        ///< single cell of the measured point (Fig. 3 right)
  kSimplified,  ///< Eq. 6
  kFull,        ///< Eq. 4-5
};
enum class OtherLayers : std::uint8_t { kUntouched, kComplement };

struct DownwardConfig {
  LidarGeometry geometry;
  ClassTable classes;
  HeightClassifier height;
  ErrorModel model = ErrorModel::kFull;
  bool add_pose_covariance = true;
  OtherLayers other_layers = OtherLayers::kComplement;
  double truncation_sigma = 3.0;           ///< k, in sigmas (Mahalanobis)
  std::uint16_t max_cells_per_splat = 64;  ///< N, including the peak cell
  bool clip_occluded = true;               ///< the visibility-aware splat (Visibility above)
};

/// The propagated estimate of one beam's point.
struct PointEstimate {
  Eigen::Vector3d p_odom = Eigen::Vector3d::Zero();
  Eigen::Matrix3d cov_odom = Eigen::Matrix3d::Zero();  ///< zero rows/cols of z in kSimplified
  Eigen::Matrix2d cov_xy = Eigen::Matrix2d::Zero();
};

class DownwardLidarIsm {
 public:
  struct Counters {
    core::Counter scans;               ///< insert() calls with a valid pose
    core::Counter pose_invalid;        ///< insert() calls refused: pose not valid
    core::Counter beams_used;          ///< beams splatted
    core::Counter beams_no_return;     ///< kNoReturn, out of [min, max] range: nothing to map
    core::Counter beams_missing;       ///< kMissing or beyond the geometry's beam count
    core::Counter beams_unclassified;  ///< no class and no height rule, or class not mapped
    core::Counter splats_shrunk;       ///< truncation radius reduced to fit the cap
    core::Counter splats_capped;       ///< hard stop at the cap
    core::Counter cells_outside;       ///< splat cells outside the grid window (not written)
    core::Counter patch_full;          ///< entries a full patch refused
    core::Counter splat_cells;         ///< splat cells inside the window (before the merge)
    core::Counter cells_merged;        ///< of those: folded into a cell the scan already had
    core::Counter occlusion_gaps;      ///< gaps between consecutive returns (clip_occluded)
  };

  /// The stretch lo_m <= v <= hi_m of the scan line (v = n . xy, n of Visibility above)
  /// whose cells a beam's splat may write.
  struct VisibleSpan {
    double lo_m = -std::numeric_limits<double>::infinity();
    double hi_m = std::numeric_limits<double>::infinity();
  };

  /// Checks a configuration; false and a message naming the field otherwise. Start-up only.
  static bool validate(const DownwardConfig& config, std::string& error);

  /// `config` must have passed validate(). Precomputes the mount angles and class tables.
  explicit DownwardLidarIsm(const DownwardConfig& config);

  /// Point and xy covariance of a beam (geometry index `beam`, range `range_m`) at `pose`.
  /// Constant time (a few hundred flops); no allocation.
  PointEstimate estimate(std::uint32_t beam, double range_m, const pose::PoseEstimate& pose) const;

  /// Class id of a beam: its own byte, or by height when it carries kNoClass and the height
  /// rule is enabled; kNoClass when neither. Constant time.
  std::uint8_t classify(const sensor::LidarBeam& beam, const Eigen::Vector3d& p_odom) const;

  /// Splats every usable beam of `scan` at `pose` into `patches[layer]` (appends; the caller
  /// resets before and fuses after, one patch per layer per scan): begin(scan, pose, grid,
  /// patches), add_beams(scan, 0, scan.beam_count), finish(). Cells outside `grid`'s window are
  /// skipped; layer kinds (log-odds / evidence) come from grid.spec(). Overlapping splats of the
  /// scan are merged before they reach the patches: per cell and layer only the value
  /// SemanticGrid::fuse would pick (most informative, ties the larger) is written, so the fused map
  /// is the same as with every splat cell appended, from ~8x fewer entries at 2 cm (see the merge
  /// below). A merge-cache collision writes the older cell out early; fuse resolves such a repeat
  /// as before, so the cache size bounds memory, never correctness. Cost per beam: constant (~ 0.3
  /// k flops) + per splat row a square root and two table exps + at most max_cells_per_splat cells
  /// x (two multiplies, one double max); kNone: one cell. Then one entry per merged cell and layer.
  /// No allocation. validate() guarantees beam_count x max_cells_per_splat fits one patch, so a
  /// scan never overflows. Measured (shared 2-core AMD EPYC host, one core pinned, Release; the
  /// Fig. 3 workload of docs/performance.md: 541 beams, 2 cm cells, cap 121 reached by every splat,
  /// 2 class layers with complement): see docs/performance.md, "LiDAR ISMs". Returns the number of
  /// patch entries written.
  std::uint32_t insert(const sensor::LidarScan& scan, const pose::PoseEstimate& pose,
                       const grid::SemanticGrid& grid, const PatchSet& patches);

  /// Resumable insert: one scan spread over several calls, e.g. over daemon cycles. The fused
  /// map is the same however the beams are split (the merge cache persists between calls).
  /// begin() takes what is per scan: it copies `pose` and `grid`'s window and lattice (so a
  /// recenter between calls changes nothing here: cells outside the window at begin stay
  /// skipped), keeps the pointers of `patches` and finds the scan's visible spans (Visibility
  /// above; `scan` is read during the call only, and add_beams must be given the same scan). Until
  /// finish() returns, those patches must stay alive and must not be reset or fused: add_beams
  /// writes slot collisions into them and finish() the rest. A begin() while a scan is open
  /// finishes that scan first. An invalid pose counts pose_invalid, and the scan's add_beams and
  /// finish do nothing. Cost: under a microsecond (per-scan pose terms, layer targets) + the
  /// visibility pass, linear in the scan's beams (see docs/lidar.md, "Cost of the downward ISM").
  void begin(const sensor::LidarScan& scan, const pose::PoseEstimate& pose,
             const grid::SemanticGrid& grid, const PatchSet& patches);
  /// Splats beams scan.beams[k_begin .. k_end) (clipped to the scan) of the scan begun; the
  /// scan is read during the call only. Cost: per beam as insert().
  void add_beams(const sensor::LidarScan& scan, std::uint32_t k_begin, std::uint32_t k_end);
  /// Writes out every cell the merge cache still holds, closes the scan and returns the
  /// entries written since begin(). Cost: one entry per held cell and layer.
  std::uint32_t finish();
  bool scan_open() const { return open_; }

  /// Of the scan of the last begin(): scan beam k's span (unbounded when clip_occluded is
  /// off, the scan plane is horizontal or k is no return) and whether cell (i, j)'s centre lies
  /// in a span, the splat's own test. Constant time.
  VisibleSpan visible_span(std::uint32_t k) const {
    return k < span_.size() ? span_[k] : VisibleSpan{};
  }
  bool cell_visible(const VisibleSpan& s, std::int64_t i, std::int64_t j) const {
    const double v =
        scan_dir_x_ *
            (lattice_.origin_x_m + (static_cast<double>(i) + 0.5) * lattice_.resolution_m) +
        scan_dir_y_ *
            (lattice_.origin_y_m + (static_cast<double>(j) + 0.5) * lattice_.resolution_m);
    return v >= s.lo_m && v <= s.hi_m;
  }

  const DownwardConfig& config() const { return config_; }
  const Counters& counters() const { return counters_; }

 private:
  /// The pose terms of a scan, computed once per scan: the base rotation and the three
  /// 3x3 factors of pose_jacobian's angle columns (column c = factor_c p_base).
  struct Frame {
    pose::PoseEstimate pose;
    Eigen::Matrix3d r;
    std::array<Eigen::Matrix3d, 3> jacobian_factor;
  };
  static Frame frame_of(const pose::PoseEstimate& pose);
  /// Scan beam k's geometry index and range if it is a return the ISM maps (else false).
  bool usable_return(const sensor::LidarScan& scan, std::uint32_t k, std::uint32_t& index,
                     double& range_m) const;
  /// The visibility pass of begin(): span_ for every beam of `scan`.
  void find_visible_spans(const sensor::LidarScan& scan);
  PointEstimate estimate(std::uint32_t beam, double range_m, const Frame& f) const;

  DownwardConfig config_;
  PaperMount mount_;
  double cos_phi_ = 1.0, sin_phi_ = 0.0, cos_xi_ = 1.0, sin_xi_ = 0.0;
  Eigen::Matrix3d rz_mount_;
  Eigen::Vector3d t_mount_;
  std::vector<double> cos_gamma_, sin_gamma_;  ///< per geometry beam, at construction
  std::array<std::int8_t, 256> layer_of_class_{};
  std::array<double, 256> p_of_class_{};
  std::array<int, grid::kMaxLayers> layers_{};  ///< distinct mapped layers
  int layer_count_ = 0;
  Counters counters_;

  // Per-scan merge of overlapping splats: a direct-mapped cache of kMergeSide^2 world cells
  // (slot = (j mod side, i mod side)) holding, per write target, the largest p of the beams of
  // its class: one max per splat cell. The fuse values are derived once per cell when it is
  // written out (the fuse order keys of the .cc are monotone in p, for the own value as for
  // the complement, so the best of a cell's values comes from the largest p of its class and
  // the largest p of the other classes). The side (1.28 m at 2 cm) exceeds a splat's reach, so
  // a slot is reused only once the scan has moved on; then its cell is written out early.
  // Memory: kMergeSide^2 x (12 + 8 x mapped layers) bytes (112 KiB for two layers),
  // allocated at construction.
  static constexpr std::uint32_t kMergeBits = 6;
  static constexpr std::uint32_t kMergeSide = 1u << kMergeBits;
  static std::uint64_t cell_key(std::int64_t i, std::int64_t j) {
    return static_cast<std::uint64_t>(static_cast<std::uint32_t>(j)) << 32 |
           static_cast<std::uint32_t>(i);
  }
  /// A key no cell of slot s has (its i differs from the slot's in the lowest bit).
  static std::uint64_t empty_key(std::uint32_t s) { return (s & (kMergeSide - 1)) ^ 1u; }
  /// What a beam merges: its target, class probability and visible span.
  struct BeamTarget;
  /// Splats the beam estimate `e` into the merge cache.
  void splat(const PointEstimate& e, const BeamTarget& k);
  /// Merges the p of weight w into cell (i, j) if it lies in the window.
  void visit(std::int64_t i, std::int64_t j, double w, const BeamTarget& k);
  /// Merges the p of weight w into cell (i, j) of the window, slot s.
  void merge(std::uint32_t s, std::int64_t i, std::int64_t j, double w, const BeamTarget& k);
  /// Gives slot `s` to `cell` (writing out the cell it held, if any), values 0.
  void claim(std::uint32_t s, std::uint64_t cell);
  /// Appends slot `s`'s values to the patches (counting entries written and refused).
  void emit(std::uint32_t s);

  // The open scan (begin .. finish).
  bool open_ = false;
  Frame frame_;
  grid::Lattice lattice_;
  std::int64_t window_i0_ = 0, window_j0_ = 0, window_side_ = 0;
  int targets_ = 0;  ///< the mapped layers with a patch
  std::array<grid::IsmPatch*, grid::kMaxLayers> target_patch_{};
  std::array<bool, grid::kMaxLayers> target_evidence_{};
  std::array<int, grid::kMaxLayers> target_of_layer_{};
  std::uint32_t merges_ = 0;   ///< merge calls (splat cells in the window)
  std::uint32_t claimed_ = 0;  ///< of those: a cell new to its slot
  std::uint32_t used_ = 0;     ///< slots in merge_touched_
  std::uint32_t outside_ = 0, written_ = 0, full_ = 0;
  double scan_dir_x_ = 0.0, scan_dir_y_ = 0.0;  ///< n of Visibility, 0 = no clipping
  std::vector<VisibleSpan> span_;               ///< per scan beam (kMaxLidarBeams)

  std::vector<std::uint64_t> merge_keys_;  ///< per slot: cell_key or empty_key
  std::vector<double> merge_p_;            ///< [slot * mapped layers + target]: largest p, 0 = none
  std::vector<std::uint32_t> merge_touched_;  ///< occupied slots, in first-touch order
};

}  // namespace fg::ism
