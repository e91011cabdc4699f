// Downward-facing LiDAR ISM with error propagation (paper III.A.1, Eq. 3-6, Fig. 2-3).
//
// ## The paper's angles, as used here
// Eq. 3 is exactly X_S = Rx(xi) * Ry(phi) * Rz(gamma) * (S, 0, 0)^T + T (multiply it out: the
// x row cphi*cgamma, the y row cxi*sgamma + cgamma*sphi*sxi, the z row sxi*sgamma - cgamma*sphi*cxi),
// and Eq. 6 is the same with xi = 0 ("rolling is omitted"). Hence:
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
//   p_odom = R(base attitude) p_base + t,          Sigma_odom = R Sigma_base R^T + J_pose P J_pose^T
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
// ErrorModel::kNone writes only the cell of the measured point (the sparse baseline of Fig. 3).
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string>

#include "core/counter.h"
#include "grid/polygon_raster.h"
#include "ism/lidar_scan.h"
#include "pose/pose.h"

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

/// R = Rz(yaw) Ry(pitch) Rx(roll) (REP-103, the attitude of Pose3 and MountPose).
Eigen::Matrix3d rotation_rpy(double roll_rad, double pitch_rad, double yaw_rad);
/// d (R(pose) p + t) / d (x, y, z, roll, pitch, yaw) for a point p in base_link.
Eigen::Matrix<double, 3, 6> pose_jacobian(const pose::Pose3& pose, const Eigen::Vector3d& p_base);

/// The paper's mount angles from a URDF mount pose: R = Rz(psi) Rx(xi) Ry(phi).
struct PaperMount {
  double psi_rad = 0.0;  ///< mount yaw (outside Eq. 3)
  double phi_rad = 0.0;  ///< Eq. 3 phi
  double xi_rad = 0.0;   ///< Eq. 3 xi
};
PaperMount paper_mount(const MountPose& m);

// ---- the bounded Gaussian splat -------------------------------------------------------------

/// w(d^2) of the header comment for truncation k (k2 = k^2): 1 at 0, 0 at and beyond k.
inline double splat_weight(double d2, double k2);

/// Visits visit(i, j, w) for the cell containing `centre` (w = 1) and every other cell of `lat`
/// whose centre lies within Mahalanobis distance k of `centre` under `cov` with w > 0, at most
/// `max_cells` visits in all. k is reduced when the ellipse has more than max_cells cells
/// (`shrunk` set). A non-positive-definite `cov` visits the centre cell only.
/// Cost: O(visits + rows of the ellipse); no allocation. Returns the visits.
template <typename Visit>
std::uint32_t splat_gaussian(const Eigen::Vector2d& centre, const Eigen::Matrix2d& cov, double k,
                             std::uint32_t max_cells, const grid::Lattice& lat, bool& shrunk,
                             bool& capped, Visit&& visit);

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
  double truncation_sigma = 3.0;            ///< k, in sigmas (Mahalanobis)
  std::uint16_t max_cells_per_splat = 64;   ///< N, including the peak cell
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
    core::Counter scans;            ///< insert() calls with a valid pose
    core::Counter pose_invalid;     ///< insert() calls refused: pose not valid
    core::Counter beams_used;       ///< beams splatted
    core::Counter beams_no_return;  ///< kNoReturn, out of [min, max] range: nothing to map
    core::Counter beams_missing;    ///< kMissing or beyond the geometry's beam count
    core::Counter beams_unclassified;  ///< no class and no height rule, or class not mapped
    core::Counter splats_shrunk;    ///< truncation radius reduced to fit the cap
    core::Counter splats_capped;    ///< hard stop at the cap
    core::Counter cells_outside;    ///< splat cells outside the grid window (not written)
    core::Counter patch_full;       ///< entries a full patch refused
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
  std::uint8_t classify(const LidarBeam& beam, const Eigen::Vector3d& p_odom) const;

  /// Splats every usable beam of `scan` at `pose` into `patches[layer]` (appends; the caller
  /// resets before and fuses after, one patch per layer per scan). Cells outside `grid`'s
  /// window are skipped; layer kinds (log-odds / evidence) come from grid.spec().
  /// Cost per beam: constant (~ 0.3 k flops) + at most max_cells_per_splat cells x (1 + the
  /// other mapped layers with kComplement); kNone: one cell x layers. No allocation. validate()
  /// guarantees beam_count x max_cells_per_splat fits one patch, so a scan never overflows.
  /// Measured (x86-64 dev host, Release, one thread, 541 beams, cap 64, 3 layers, 0.1 m cells):
  /// kFull ~1.3 M beams/s, kSimplified ~1.3-1.9 M, kNone ~8-10 M through insert; ~1.1 M beams/s
  /// for kFull including the three fuses (~0.5 ms per 541-beam scan).
  /// Returns the number of patch entries written.
  std::uint32_t insert(const LidarScan& scan, const pose::PoseEstimate& pose,
                       const grid::SemanticGrid& grid, const PatchSet& patches);

  const DownwardConfig& config() const { return config_; }
  const Counters& counters() const { return counters_; }

 private:
  DownwardConfig config_;
  PaperMount mount_;
  Eigen::Matrix3d rz_mount_;
  Eigen::Vector3d t_mount_;
  std::array<std::int8_t, 256> layer_of_class_{};
  std::array<double, 256> p_of_class_{};
  std::array<int, grid::kMaxLayers> layers_{};  ///< distinct mapped layers
  int layer_count_ = 0;
  Counters counters_;
};

// ---- inline / template definitions ----------------------------------------------------------

inline double splat_weight(double d2, double k2) {
  if (d2 >= k2) return 0.0;
  const double c = std::exp(-0.5 * k2);
  return (std::exp(-0.5 * d2) - c) / (1.0 - c);
}

template <typename Visit>
std::uint32_t splat_gaussian(const Eigen::Vector2d& centre, const Eigen::Matrix2d& cov, double k,
                             std::uint32_t max_cells, const grid::Lattice& lat, bool& shrunk,
                             bool& capped, Visit&& visit) {
  shrunk = false;
  capped = false;
  if (max_cells == 0) return 0;
  const double res = lat.resolution_m;
  const double inv_res = 1.0 / res;
  const auto ic = static_cast<std::int64_t>(std::floor((centre.x() - lat.origin_x_m) * inv_res));
  const auto jc = static_cast<std::int64_t>(std::floor((centre.y() - lat.origin_y_m) * inv_res));
  visit(ic, jc, 1.0);
  std::uint32_t visits = 1;
  const double sxx = cov(0, 0), syy = cov(1, 1), sxy = 0.5 * (cov(0, 1) + cov(1, 0));
  const double det = sxx * syy - sxy * sxy;
  if (!(sxx > 0.0) || !(syy > 0.0) || !(det > 1e-18) || !(k > 0.0)) return visits;
  // Shrink k so that the ellipse area in cells fits the cap.
  const double cells = 3.141592653589793 * k * k * std::sqrt(det) * inv_res * inv_res;
  if (cells > static_cast<double>(max_cells)) {
    k *= std::sqrt(static_cast<double>(max_cells) / cells);
    shrunk = true;
  }
  const double k2 = k * k;
  const double floor_w = std::exp(-0.5 * k2), scale_w = 1.0 / (1.0 - floor_w);  // one exp per cell
  const double a = syy / det, b = -sxy / det, c = sxx / det;  // information matrix
  const double hy = k * std::sqrt(syy);
  const auto j_lo = static_cast<std::int64_t>(
      std::ceil((centre.y() - hy - lat.origin_y_m) * inv_res - 0.5));
  const auto j_hi = static_cast<std::int64_t>(
      std::floor((centre.y() + hy - lat.origin_y_m) * inv_res - 0.5));
  // Rows from the point outwards: jc, jc+1, jc-1, jc+2, ... so the hard cap drops far rows.
  const std::int64_t reach = std::max(j_hi - jc, jc - j_lo);
  for (std::int64_t r = 0; r <= reach; ++r) {
    for (int side = 0; side < (r == 0 ? 1 : 2); ++side) {
      const std::int64_t j = side == 0 ? jc + r : jc - r;
      if (j < j_lo || j > j_hi) continue;
      const double dy = lat.origin_y_m + (static_cast<double>(j) + 0.5) * res - centre.y();
      // a dx^2 + 2 b dy dx + c dy^2 <= k^2
      const double disc = b * b * dy * dy - a * (c * dy * dy - k2);
      if (disc < 0.0) continue;
      const double sq = std::sqrt(disc);
      const double x_lo = centre.x() + (-b * dy - sq) / a;
      const double x_hi = centre.x() + (-b * dy + sq) / a;
      const auto i_lo =
          static_cast<std::int64_t>(std::ceil((x_lo - lat.origin_x_m) * inv_res - 0.5));
      const auto i_hi =
          static_cast<std::int64_t>(std::floor((x_hi - lat.origin_x_m) * inv_res - 0.5));
      for (std::int64_t i = i_lo; i <= i_hi; ++i) {
        if (i == ic && j == jc) continue;
        const double dx = lat.origin_x_m + (static_cast<double>(i) + 0.5) * res - centre.x();
        const double d2 = a * dx * dx + 2.0 * b * dx * dy + c * dy * dy;
        if (!(d2 < k2)) continue;
        const double w = (std::exp(-0.5 * d2) - floor_w) * scale_w;
        if (!(w > 0.0)) continue;
        if (visits >= max_cells) {
          capped = true;
          return visits;
        }
        visit(i, j, w);
        ++visits;
      }
    }
  }
  return visits;
}

}  // namespace fg::ism
