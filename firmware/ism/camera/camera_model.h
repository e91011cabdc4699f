// Pinhole camera, Eq. 7 as a plane homography, and the camera's footprint on a plane as grid
// cells: the geometry shared by the camera ISMs (camera_ipm.h, camera_bbox.h,
// camera_contradicting.h). Math and frames: docs/camera.md.
//
// ## Frames
//   base_link  x forward, y left, z up; origin on the ground (z = 0 is the ground plane).
//   camera     MountPose in base_link, URDF rpy like the LiDAR mounts: x along the optical
//              axis, y left, z up; positive pitch tilts the optical axis DOWN.
//   optical    REP-103 "_optical": z along the optical axis, x right, y down (image u, v).
//              R_camera_optical has columns (0,-1,0), (0,0,-1), (1,0,0).
//   FP         the flat-plane frame of Eq. 7: base_link's origin, base_link's yaw, level.
//              Dynamic (IMU): R_FP_base = Ry(pitch) Rx(roll) of the pose; static: FP = base_link.
// Pixels: u right, v down, integer values at pixel CENTRES (OpenCV); label pixel (u, v) covers
// [u - 1/2, u + 1/2) x [v - 1/2, v + 1/2). fx, fy, cx, cy are in label-image pixels.
//
// ## Eq. 7 as a homography
// A point (x, y, h) of the plane z = h in FP has optical coordinates
//   X_c = Q (x, y, h)^T - q,   Q = (R_FP_base R_base_optical)^T,  q = R_base_optical^T t_cam
// so (w u, w v, w)^T = K [Q_0  Q_1  h Q_2 - q] (x, y, 1)^T = H (x, y, 1)^T with w the optical
// depth in metres (K's last row is (0, 0, 1)). Odom cells go through A (odom xy -> FP xy:
// yaw and position of the pose): H_odom = H A, still w = depth.
//
// ## Footprint (cell -> pixel, never pixel -> cell)
// A cell is visible when its centre projects into the image (u in [-1/2, W - 1/2), v likewise)
// with depth >= min_depth and lies within max_range of the camera's nadir (horizontal distance
// in the plane). With w > 0 the four image borders and the depth bound are half-planes in odom
// xy and the range a disc, so the visible set is convex: each grid row is ONE interval, solved
// in closed form (5 divisions + a sqrt per row). Every visible cell is visited exactly once.
// Cost: O(rows + visible cells), visible cells <= cells of the disc of radius max_range within
// the grid window, and <= max_cells (hard stop, rows from the nadir outwards).
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <memory>
#include <string>

#include "core/math.h"
#include "grid/log_odds.h"
#include "grid/polygon_raster.h"
#include "ism/geometry.h"
#include "pose/pose.h"
#include "sensor/camera_frame.h"

namespace fg::ism {

struct PinholeIntrinsics {
  double fx_px = 138.6;  ///< 60 deg horizontal field of view over 160 px
  double fy_px = 138.6;
  double cx_px = 79.5;  ///< image centre of 160 x 120 (pixel centres at integers)
  double cy_px = 59.5;
  std::uint16_t width = sensor::kMaxLabelWidth;  ///< label images must have this size
  std::uint16_t height = sensor::kMaxLabelHeight;
};

struct CameraGeometry {
  PinholeIntrinsics intrinsics;
  /// Cab-roof camera 2 m up, 1 m ahead of base_link, pitched 25 deg down.
  MountPose mount{1.0, 0.0, 2.0, 0.0, core::deg_to_rad(25.0), 0.0};
};

/// How the flat plane follows the vehicle (paper III.A.2): kStatic: the plane is fixed in
/// base_link (attitude ignored, a start-up lookup table); kDynamic: levelled per frame by the
/// pose's roll and pitch (per-frame homography).
enum class PlaneMode : std::uint8_t { kStatic, kDynamic };

/// Eq. 8: depth error sigma_d = d / h * sigma_h of a feature at horizontal distance d (m) from
/// the camera's nadir, mapped onto a plane that the camera is h (m) above, when the plane's
/// height is uncertain by sigma_h (m). Exact for a height error sigma_h (similar triangles:
/// the ray through the plane point at d meets the plane sigma_h higher at d (h - sigma_h) / h).
inline double eq8_depth_sigma(double d_m, double h_m, double sigma_h_m) {
  return d_m / h_m * sigma_h_m;
}

/// R = Rz(yaw) Ry(pitch) Rx(roll) without the yaw: the base_link attitude relative to FP.
Eigen::Matrix3d level_rotation(double roll_rad, double pitch_rad);

class CameraModel {
 public:
  /// False and a message naming the field and its range otherwise. Start-up only.
  static bool validate(const CameraGeometry& g, std::string& error);

  /// `g` must have passed validate(). Constant time.
  explicit CameraModel(const CameraGeometry& g);

  const CameraGeometry& geometry() const { return geometry_; }
  /// Optical axes (x right, y down, z forward) as columns in base_link.
  const Eigen::Matrix3d& r_base_optical() const { return r_base_optical_; }
  const Eigen::Vector3d& position_base() const { return t_base_; }

  /// Pixel of a base_link point; false when it is not in front of the camera (depth <= 0).
  bool project(const Eigen::Vector3d& p_base, Eigen::Vector2d& uv) const;
  /// Unit direction of pixel uv's ray in base_link.
  Eigen::Vector3d ray_base(const Eigen::Vector2d& uv) const;

  /// Eq. 7 for the plane z = plane_z_m of FP, FP levelled by (roll, pitch) (both 0: static).
  /// About 60 flops.
  Eigen::Matrix3d homography(double plane_z_m, double roll_rad, double pitch_rad) const;
  /// Camera centre in FP.
  Eigen::Vector3d centre_fp(double roll_rad, double pitch_rad) const;

 private:
  CameraGeometry geometry_;
  Eigen::Matrix3d k_;
  Eigen::Matrix3d r_base_optical_;
  Eigen::Vector3d t_base_;
};

/// Plane point (x, y) of pixel uv under homography h (either direction of Eq. 7); false when
/// the pixel's ray does not meet the plane in front of the camera. Start-up / per-detection.
bool pixel_to_plane(const Eigen::Matrix3d& h, const Eigen::Vector2d& uv, Eigen::Vector2d& xy);
/// Pixel of plane point (x, y); false when the point is not in front of the camera.
bool plane_to_pixel(const Eigen::Matrix3d& h, const Eigen::Vector2d& xy, Eigen::Vector2d& uv);

/// floor of a double well inside the int64 range, inline (std::floor is a libm call without
/// SSE4.1).
inline std::int64_t floor_to_i64(double x) {
  const auto t = static_cast<std::int64_t>(x);
  return t - (x < static_cast<double>(t));
}

/// grid::to_prob_u8(p) for p in [0, 1] without its std::round (a libm call per cell).
inline grid::ProbU8 prob_u8_fast(double p) {
  const int q = static_cast<int>(p * 256.0 + 0.5);  // truncation = floor for p >= 0
  return static_cast<grid::ProbU8>(q < 1 ? 1 : (q > 255 ? 255 : q));
}

/// Packed pixel (v << 8 | u) and "none".
using PackedPixel = std::uint16_t;
inline constexpr PackedPixel kNoPixel = 0xFFFF;

/// One frame's view of a plane z = h: the odom homography and the footprint bounds.
struct PlaneView {
  Eigen::Matrix3d h_odom = Eigen::Matrix3d::Zero();      ///< (w u, w v, w) = h_odom (x, y, 1), odom
  Eigen::Vector2d nadir_odom = Eigen::Vector2d::Zero();  ///< camera centre, straight down
  double camera_height_m = 0.0;                          ///< camera above the plane
  double max_range_m = 0.0;
  double min_depth_m = 0.0;
  double width_px = 0.0;
  double height_px = 0.0;
  /// c . (x, y, 1) >= 0 for the depth bound and the four image borders (valid where w > 0).
  std::array<Eigen::Vector3d, 5> half_planes{};
  Eigen::Vector3d fp_from_odom_x = Eigen::Vector3d::Zero();  ///< FP x = row . (x, y, 1)
  Eigen::Vector3d fp_from_odom_y = Eigen::Vector3d::Zero();  ///< FP y = row . (x, y, 1)
};

/// The view of plane z = plane_z_m (FP) at `pose`. kStatic ignores the pose's roll and pitch.
/// Constant time (~150 flops).
PlaneView make_plane_view(const CameraModel& camera, double plane_z_m, const pose::Pose3& pose,
                          PlaneMode mode, double max_range_m, double min_depth_m);

/// The visible x interval [x_lo, x_hi] of the line y (odom); false when empty. Constant time.
bool row_span(const PlaneView& view, double y, double& x_lo, double& x_hi);

/// Visible cells of `view` in the window [i0, i1) x [j0, j1) of `lat`, rows from the nadir's
/// row outwards, at most max_cells (then `capped` is set): visit(i, j, x, y) with (x, y) the
/// cell centre. Cost: O(rows + visits); no allocation. Returns the visits.
template <typename Visit>
std::uint32_t for_each_visible_cell(const PlaneView& view, const grid::Lattice& lat,
                                    std::int64_t i0, std::int64_t i1, std::int64_t j0,
                                    std::int64_t j1, std::uint32_t max_cells, bool& capped,
                                    Visit&& visit);

/// The same over the union of N views of ONE camera and pose (same nadir and range, e.g. the
/// ground and the crop plane): visit(i, j, x, y, mask), bit k of mask set when view k sees the
/// cell. Each cell of the union once; cost O(rows + cells of the union's row hulls).
template <std::size_t N, typename Visit>
std::uint32_t for_each_visible_cell_of(const std::array<const PlaneView*, N>& views,
                                       const grid::Lattice& lat, std::int64_t i0, std::int64_t i1,
                                       std::int64_t j0, std::int64_t j1, std::uint32_t max_cells,
                                       bool& capped, Visit&& visit);

/// Band k of n of one image's footprint (the camera ISMs' insert): the visits of ranks
/// [k N / n, (k + 1) N / n) of the N cells the whole insert visits (for_each_visible_cell_of's
/// order, max_cells applied), so the n bands write disjoint cell sets that together are the
/// whole insert's, and each band about N / n of them. Band{0, 1} is the whole image.
struct Band {
  int k = 0;
  int n = 1;
  bool valid() const { return n >= 1 && k >= 0 && k < n; }
};

/// The visits of for_each_visible_cell_of (N <= 2 views) as row pieces: built in O(rows) (the
/// same row spans), then any rank range of the visits is walked as runs of cells, so the ISMs
/// map a row at a time and a Band costs its rows plus O(log rows). kMaxRows rows (a grid
/// window's side, grid::kMaxWindowSide); 96 KiB.
class FootprintPlan {
 public:
  static constexpr std::size_t kMaxRows = 1024;
  struct Row {
    std::int64_t j = 0;
    double y = 0.0;                        ///< row centre (odom)
    std::array<std::int64_t, 2> a{}, b{};  ///< view k sees cells [a[k], b[k]] (a > b: none)
    std::array<std::int64_t, 2> seg_begin{}, seg_end{};  ///< the union: 1 or 2 [begin, end)
    int segments = 0;
    std::uint32_t first = 0;  ///< visit rank of the row's first cell
    std::uint32_t cells = 0;  ///< visits of the row (the union, cut at max_cells)
  };

  /// Plans the visits of `views` over the window [i0, i1) x [j0, j1) (j1 - j0 <= kMaxRows).
  template <std::size_t N>
  void build(const std::array<const PlaneView*, N>& views, const grid::Lattice& lat,
             std::int64_t i0, std::int64_t i1, std::int64_t j0, std::int64_t j1,
             std::uint32_t max_cells);

  std::uint32_t visits() const { return visits_; }
  bool capped() const { return capped_; }
  /// Visit ranks of band `b` (which must be valid).
  void band_ranks(const Band& b, std::uint32_t& begin, std::uint32_t& end) const;
  /// run(row, i_begin, i_end) for the visits of ranks [begin, end): runs of consecutive cells
  /// of one row, in visit order.
  template <typename Run>
  void for_each_run(std::uint32_t begin, std::uint32_t end, Run&& run) const;

 private:
  std::array<Row, kMaxRows> rows_{};
  std::size_t count_ = 0;
  std::uint32_t visits_ = 0;
  bool capped_ = false;
};

/// Pixel of odom point (x, y) under `view` (which must see it: depth >= min_depth), clamped
/// into the image against rounding at the borders. 9 flops and a division.
inline PackedPixel view_pixel(const PlaneView& view, double x, double y) {
  const Eigen::Matrix3d& h = view.h_odom;
  const double inv_w = 1.0 / (h(2, 0) * x + h(2, 1) * y + h(2, 2));
  const double u = (h(0, 0) * x + h(0, 1) * y + h(0, 2)) * inv_w + 0.5;
  const double v = (h(1, 0) * x + h(1, 1) * y + h(1, 2)) * inv_w + 0.5;
  const int iu = std::clamp(static_cast<int>(u), 0, static_cast<int>(view.width_px) - 1);
  const int iv = std::clamp(static_cast<int>(v), 0, static_cast<int>(view.height_px) - 1);
  return static_cast<PackedPixel>((iv << 8) | iu);
}

/// view_pixel of the cell centres i_begin + k, k < n, of row y of `lat`: the same arithmetic,
/// bit for bit, in a loop the compiler vectorises (two cells per division on SSE2 / NEON).
/// The view must see every one of the cells.
inline void view_pixels(const PlaneView& view, const grid::Lattice& lat, double y,
                        std::int64_t i_begin, int n, PackedPixel* out) {
  const Eigen::Matrix3d& h = view.h_odom;
  const double h00 = h(0, 0), h01 = h(0, 1), h02 = h(0, 2), h10 = h(1, 0), h11 = h(1, 1),
               h12 = h(1, 2), h20 = h(2, 0), h21 = h(2, 1), h22 = h(2, 2);
  const double ox = lat.origin_x_m, res = lat.resolution_m;
  const int u_max = static_cast<int>(view.width_px) - 1,
            v_max = static_cast<int>(view.height_px) - 1;
  const auto i0 = static_cast<std::int32_t>(i_begin);  // int32: a packed conversion
  for (int k = 0; k < n; ++k) {
    const double x = ox + (static_cast<double>(i0 + k) + 0.5) * res;
    const double inv_w = 1.0 / (h20 * x + h21 * y + h22);
    const double u = (h00 * x + h01 * y + h02) * inv_w + 0.5;
    const double v = (h10 * x + h11 * y + h12) * inv_w + 0.5;
    const int iu = std::clamp(static_cast<int>(u), 0, u_max);
    const int iv = std::clamp(static_cast<int>(v), 0, v_max);
    out[k] = static_cast<PackedPixel>((iv << 8) | iu);
  }
}

/// Cell -> pixel table of a static mount (paper: "treated as a static scenario"): the pixel of
/// every cell centre of a base_link lattice over the camera's footprint on plane z = h, built
/// once at start-up. Per grid cell the map then costs a 2D rotation into base_link and a
/// load (no division), and a table could equally hold a lens-distortion model at no extra
/// per-cell cost. Nearest-centre lookup: the pixel is that of the table cell containing the
/// point, so resolution_m below the grid's (default: half) keeps the error under a table cell.
/// Memory: 2 bytes per table cell over the footprint's bounding box (+ 2 cells margin); the
/// default camera at 15 m range and 5 cm: ~ 291 x 293 cells = 167 KiB. Capacity kMaxCells.
class StaticPixelLut {
 public:
  static constexpr std::uint32_t kMaxCells = 1u << 19;  ///< 1 MiB

  /// Table cells needed (0 if the footprint is empty). Start-up only (O(rows)).
  static std::uint32_t cells_needed(const CameraModel& camera, double plane_z_m, double max_range_m,
                                    double min_depth_m, double resolution_m);

  /// Builds the table (must fit kMaxCells: check cells_needed first). Allocates once.
  StaticPixelLut(const CameraModel& camera, double plane_z_m, double max_range_m,
                 double min_depth_m, double resolution_m);

  /// Pixel of base_link point (x, y): that of the table cell containing it (clamped into the
  /// image), kNoPixel outside the table or behind the camera. Constant time.
  PackedPixel at(double x_m, double y_m) const {
    const std::int64_t a = floor_to_i64((x_m - x0_m_) * inv_res_);
    const std::int64_t b = floor_to_i64((y_m - y0_m_) * inv_res_);
    if (a < 0 || b < 0 || a >= nx_ || b >= ny_) return kNoPixel;
    return table_[static_cast<std::size_t>(b * nx_ + a)];
  }
  std::uint32_t cells() const { return static_cast<std::uint32_t>(nx_ * ny_); }
  /// Table lattice: cell (a, b) spans [x0 + a res, x0 + (a+1) res) x (same in y).
  double x0_m() const { return x0_m_; }
  double y0_m() const { return y0_m_; }
  double resolution_m() const { return res_m_; }

 private:
  struct Box {
    double x0 = 0, y0 = 0;
    std::int64_t nx = 0, ny = 0;
  };
  static Box bounds(const CameraModel& camera, double plane_z_m, double max_range_m,
                    double min_depth_m, double resolution_m);
  double x0_m_ = 0.0, y0_m_ = 0.0, res_m_ = 1.0, inv_res_ = 1.0;
  std::int64_t nx_ = 0, ny_ = 0;
  std::unique_ptr<PackedPixel[]> table_;
};

/// Checks the footprint settings shared by the camera ISMs (`prefix` names the config).
bool validate_footprint(const char* prefix, double max_range_m, double min_depth_m,
                        std::uint32_t max_cells, std::string& error);

// ---- template definition --------------------------------------------------------------------

/// The rows of a footprint, visited from the nadir's row jc outwards to `reach`: those whose
/// centre lies within the range disc, clipped to the window rows [j0, j1); none if r_lo > r_hi.
struct VisibleRows {
  std::int64_t r_lo, r_hi, jc, reach;
};
inline VisibleRows visible_rows(const PlaneView& view, const grid::Lattice& lat, std::int64_t j0,
                                std::int64_t j1) {
  const double inv_res = 1.0 / lat.resolution_m;
  const double r = view.max_range_m;
  const double ny = view.nadir_odom.y();
  VisibleRows v{};
  v.r_lo =
      std::max(j0, static_cast<std::int64_t>(std::ceil((ny - r - lat.origin_y_m) * inv_res - 0.5)));
  v.r_hi = std::min(
      j1 - 1, static_cast<std::int64_t>(std::floor((ny + r - lat.origin_y_m) * inv_res - 0.5)));
  if (v.r_lo > v.r_hi) return v;
  v.jc = std::clamp(static_cast<std::int64_t>(std::floor((ny - lat.origin_y_m) * inv_res)), v.r_lo,
                    v.r_hi);
  v.reach = std::max(v.r_hi - v.jc, v.jc - v.r_lo);
  return v;
}

template <std::size_t N, typename Visit>
std::uint32_t for_each_visible_cell_of(const std::array<const PlaneView*, N>& views,
                                       const grid::Lattice& lat, std::int64_t i0, std::int64_t i1,
                                       std::int64_t j0, std::int64_t j1, std::uint32_t max_cells,
                                       bool& capped, Visit&& visit) {
  capped = false;
  const double res = lat.resolution_m, inv_res = 1.0 / res;
  const VisibleRows rows = visible_rows(*views[0], lat, j0, j1);
  if (rows.r_lo > rows.r_hi) return 0;
  const std::int64_t r_lo = rows.r_lo, r_hi = rows.r_hi, jc = rows.jc, reach = rows.reach;
  std::uint32_t visits = 0;
  for (std::int64_t d = 0; d <= reach; ++d) {
    for (int side = 0; side < (d == 0 ? 1 : 2); ++side) {
      const std::int64_t j = side == 0 ? jc + d : jc - d;
      if (j < r_lo || j > r_hi) continue;
      const double y = lat.origin_y_m + (static_cast<double>(j) + 0.5) * res;
      std::array<std::int64_t, N> a{}, b{};
      std::int64_t lo = i1, hi = i0 - 1;
      for (std::size_t k = 0; k < N; ++k) {
        double x_lo = 0.0, x_hi = 0.0;
        a[k] = i1;
        b[k] = i0 - 1;
        if (!row_span(*views[k], y, x_lo, x_hi)) continue;
        a[k] = std::max(
            i0, static_cast<std::int64_t>(std::ceil((x_lo - lat.origin_x_m) * inv_res - 0.5)));
        b[k] = std::min(
            i1 - 1, static_cast<std::int64_t>(std::floor((x_hi - lat.origin_x_m) * inv_res - 0.5)));
        if (a[k] > b[k]) continue;
        lo = std::min(lo, a[k]);
        hi = std::max(hi, b[k]);
      }
      for (std::int64_t i = lo; i <= hi; ++i) {
        unsigned mask = 0;
        for (std::size_t k = 0; k < N; ++k)
          mask |= static_cast<unsigned>(i >= a[k] && i <= b[k]) << k;
        if (mask == 0) continue;  // between two disjoint spans
        if (visits == max_cells) {
          capped = true;
          return visits;
        }
        visit(i, j, lat.origin_x_m + (static_cast<double>(i) + 0.5) * res, y, mask);
        ++visits;
      }
    }
  }
  return visits;
}

template <typename Visit>
std::uint32_t for_each_visible_cell(const PlaneView& view, const grid::Lattice& lat,
                                    std::int64_t i0, std::int64_t i1, std::int64_t j0,
                                    std::int64_t j1, std::uint32_t max_cells, bool& capped,
                                    Visit&& visit) {
  const std::array<const PlaneView*, 1> views{&view};
  return for_each_visible_cell_of(
      views, lat, i0, i1, j0, j1, max_cells, capped,
      [&](std::int64_t i, std::int64_t j, double x, double y, unsigned) { visit(i, j, x, y); });
}

template <std::size_t N>
void FootprintPlan::build(const std::array<const PlaneView*, N>& views, const grid::Lattice& lat,
                          std::int64_t i0, std::int64_t i1, std::int64_t j0, std::int64_t j1,
                          std::uint32_t max_cells) {
  static_assert(N >= 1 && N <= 2, "one or two views");
  count_ = 0;
  visits_ = 0;
  capped_ = false;
  // The row order and spans of for_each_visible_cell_of, expression for expression.
  const double res = lat.resolution_m, inv_res = 1.0 / res;
  const VisibleRows rows = visible_rows(*views[0], lat, j0, j1);
  if (rows.r_lo > rows.r_hi) return;
  const std::int64_t r_lo = rows.r_lo, r_hi = rows.r_hi, jc = rows.jc, reach = rows.reach;
  for (std::int64_t d = 0; d <= reach; ++d) {
    for (int side = 0; side < (d == 0 ? 1 : 2); ++side) {
      const std::int64_t j = side == 0 ? jc + d : jc - d;
      if (j < r_lo || j > r_hi) continue;
      if (count_ == kMaxRows) return;
      Row& row = rows_[count_];
      row.j = j;
      row.y = lat.origin_y_m + (static_cast<double>(j) + 0.5) * res;
      row.segments = 0;
      std::int64_t lo = i1, hi = i0 - 1;
      for (std::size_t k = 0; k < 2; ++k) {
        row.a[k] = i1;
        row.b[k] = i0 - 1;
        double x_lo = 0.0, x_hi = 0.0;
        if (k >= N || !row_span(*views[k], row.y, x_lo, x_hi)) continue;
        row.a[k] = std::max(
            i0, static_cast<std::int64_t>(std::ceil((x_lo - lat.origin_x_m) * inv_res - 0.5)));
        row.b[k] = std::min(
            i1 - 1, static_cast<std::int64_t>(std::floor((x_hi - lat.origin_x_m) * inv_res - 0.5)));
        if (row.a[k] > row.b[k]) continue;
        if (row.segments == 1 && row.a[k] <= hi + 1 && lo <= row.b[k] + 1) {
          row.seg_begin[0] = std::min(lo, row.a[k]);  // overlapping or touching: one run
          row.seg_end[0] = std::max(hi, row.b[k]) + 1;
        } else {
          row.seg_begin[static_cast<std::size_t>(row.segments)] = row.a[k];
          row.seg_end[static_cast<std::size_t>(row.segments)] = row.b[k] + 1;
          ++row.segments;
        }
        lo = std::min(lo, row.a[k]);
        hi = std::max(hi, row.b[k]);
      }
      if (row.segments == 2 && row.seg_begin[1] < row.seg_begin[0]) {
        std::swap(row.seg_begin[0], row.seg_begin[1]);
        std::swap(row.seg_end[0], row.seg_end[1]);
      }
      std::uint64_t cells = 0;
      for (int s = 0; s < row.segments; ++s)
        cells += static_cast<std::uint64_t>(row.seg_end[static_cast<std::size_t>(s)] -
                                            row.seg_begin[static_cast<std::size_t>(s)]);
      if (cells == 0) continue;
      if (visits_ == max_cells) {  // for_each_visible_cell_of stops at the next visit
        capped_ = true;
        return;
      }
      row.first = visits_;
      row.cells = static_cast<std::uint32_t>(
          std::min<std::uint64_t>(cells, static_cast<std::uint64_t>(max_cells - visits_)));
      capped_ = row.cells < cells;
      visits_ += row.cells;
      ++count_;
      if (capped_) return;
    }
  }
}

template <typename Run>
void FootprintPlan::for_each_run(std::uint32_t begin, std::uint32_t end, Run&& run) const {
  // The first row with visits at or after `begin`.
  std::size_t lo = 0, hi = count_;
  while (lo < hi) {
    const std::size_t mid = (lo + hi) / 2;
    if (rows_[mid].first + rows_[mid].cells <= begin) {
      lo = mid + 1;
    } else {
      hi = mid;
    }
  }
  for (std::size_t k = lo; k < count_ && rows_[k].first < end; ++k) {
    const Row& row = rows_[k];
    // Row-relative ranks [s, e), cut by the band and the row's cap.
    const std::int64_t s = std::max<std::int64_t>(0, std::int64_t{begin} - row.first);
    const std::int64_t e = std::min<std::int64_t>(row.cells, std::int64_t{end} - row.first);
    std::int64_t base = 0;  // rank of the segment's first cell
    for (int g = 0; g < row.segments; ++g) {
      const auto u = static_cast<std::size_t>(g);
      const std::int64_t len = row.seg_end[u] - row.seg_begin[u];
      const std::int64_t rs = std::max(s, base), re = std::min(e, base + len);
      if (rs < re) run(row, row.seg_begin[u] + (rs - base), row.seg_begin[u] + (re - base));
      base += len;
    }
  }
}

}  // namespace fg::ism
