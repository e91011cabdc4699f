// Planar range ISM (paper III.A.1, the "common planar model"): free along each ray, occupied at
// the hit, unknown beyond. Rays are traced by an exact grid DDA (Amanatides & Woo, 1987).
//
// Ray semantics: a ray visits every cell that contains a point of the segment from the sensor
// to the end point, cells being half-open ([lo, hi) in x and y, the grid's floor convention).
// Consequences, all tested: a ray exactly through a lattice corner steps diagonally; it also
// visits the one side cell that owns the corner point when exactly one of its direction
// components is negative; a ray along a grid line visits the row/column above/right of it.
//
// One scan = ONE patch. Cell values:
//   hit beam (min_range <= r <= max_range): cells before the end cell p_free, end cell p_occ;
//   no-return beam, or r > max_range: every cell up to max_range p_free, nothing occupied
//   (only if no_return_clears; a no-return can also be a black or wet surface);
//   kMissing beams, r < min_range: nothing.
// Where several beams of the scan touch a cell, SemanticGrid::fuse applies the most informative
// value (ties: the larger). validate() requires |q_occ - 128| >= |128 - q_free| (quantised), so
// a hit ALWAYS wins over another beam's free in the same cell: a thin pole or stalk seen by one
// beam is not erased by its neighbours grazing the same cell in the same scan (Cartographer
// inserts hits the same way). All hits of the scan are added before any free cell, so a full
// patch (65 536 entries) loses free cells first, never hits; losses are counted.
// Patch budget: a scan writes about beams x (range / resolution) entries; 541 beams at 5-10 m
// with 0.1 m cells is ~62 k, close to the 65 536 of one patch (measured: ~0.55 ms insert and
// ~1.8 ms insert + fuse per such scan, x86-64 host, Release). Longer ranges or finer cells need
// a coarser layer or a shorter max_range_m; overflow drops free cells only and is counted.
// Evidence layers get m(O) = 2 p_occ - 1 at hits and m(F) = 1 - 2 p_free on free cells
// (BetP = p).
#pragma once

#include <Eigen/Core>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <string>

#include "core/counter.h"
#include "grid/ism_patch.h"
#include "grid/polygon_raster.h"
#include "grid/semantic_grid.h"
#include "ism/lidar/lidar_geometry.h"
#include "pose/pose.h"
#include "sensor/lidar_scan.h"

namespace fg::ism {

/// Exact DDA: calls visit(i, j) for the cells of the segment (x0, y0) -> (x1, y1) of `lat` in
/// order, start cell first, end cell last, at most `max_cells` visits; stops early when visit
/// returns false. Cost: O(|di| + |dj| + 1) with di, dj the cell distance of the end points;
/// no allocation. Returns the visits.
template <typename Visit>
std::uint32_t traverse_ray(const grid::Lattice& lat, double x0, double y0, double x1, double y1,
                           std::uint32_t max_cells, Visit&& visit);

struct PlanarConfig {
  LidarGeometry geometry;
  int layer = 0;         ///< grid layer of the patch (log-odds or evidence)
  double p_free = 0.40;  ///< ISM probability of the cells a ray passes, in (0, 0.5)
  double p_occ = 0.70;   ///< ISM probability of the hit cell, in (0.5, 1)
  bool no_return_clears = true;
};

class PlanarLidarIsm {
 public:
  struct Counters {
    core::Counter scans;
    core::Counter pose_invalid;
    core::Counter beams_hit;      ///< beams with an occupied end cell
    core::Counter beams_clear;    ///< no-return / beyond max range: free only
    core::Counter beams_skipped;  ///< kMissing, beyond the beam count, below min range
    core::Counter patch_full;     ///< entries a full patch refused (free cells first)
  };

  /// Checks a configuration; false and a message naming the field otherwise. Start-up only.
  static bool validate(const PlanarConfig& config, std::string& error);

  explicit PlanarLidarIsm(const PlanarConfig& config);

  /// Cells a ray may visit: 2 * ceil(max_range / resolution) + 2. Every beam costs at most this
  /// many DDA steps (plus a constant transform).
  std::uint32_t max_cells_per_ray(double resolution_m) const;

  /// Traces every beam of `scan` at `pose` into `patch` (appends; the caller resets it to
  /// config().layer before and fuses it after; one patch per scan). Cells outside `grid`'s
  /// window are not written (a ray stops when it leaves the window). Cost per beam: O(1) +
  /// at most max_cells_per_ray() DDA steps; no allocation. Returns the patch entries written.
  std::uint32_t insert(const sensor::LidarScan& scan, const pose::PoseEstimate& pose,
                       const grid::SemanticGrid& grid, grid::IsmPatch& patch);

  const PlanarConfig& config() const { return config_; }
  const Counters& counters() const { return counters_; }

 private:
  struct Ray {
    double x0, y0, x1, y1;
    bool hit;
    bool used;
  };
  PlanarConfig config_;
  Eigen::Matrix3d r_mount_;
  Eigen::Vector3d t_mount_;
  std::array<Ray, sensor::kMaxLidarBeams> rays_{};  ///< per-scan scratch (member: no heap per scan)
  Counters counters_;
};

// ---- template definition --------------------------------------------------------------------

template <typename Visit>
std::uint32_t traverse_ray(const grid::Lattice& lat, double x0, double y0, double x1, double y1,
                           std::uint32_t max_cells, Visit&& visit) {
  if (max_cells == 0) return 0;
  const double u0 = (x0 - lat.origin_x_m) / lat.resolution_m;
  const double v0 = (y0 - lat.origin_y_m) / lat.resolution_m;
  const double u1 = (x1 - lat.origin_x_m) / lat.resolution_m;
  const double v1 = (y1 - lat.origin_y_m) / lat.resolution_m;
  auto i = static_cast<std::int64_t>(std::floor(u0));
  auto j = static_cast<std::int64_t>(std::floor(v0));
  const auto ie = static_cast<std::int64_t>(std::floor(u1));
  const auto je = static_cast<std::int64_t>(std::floor(v1));
  const double du = u1 - u0, dv = v1 - v0;
  const int sx = du > 0.0 ? 1 : (du < 0.0 ? -1 : 0);
  const int sy = dv > 0.0 ? 1 : (dv < 0.0 ? -1 : 0);
  // The next x / y cell boundary in cell units. Which comes first along the ray is decided by
  // cross-multiplication (|bx - u0| |dv| vs |by - v0| |du|) evaluated afresh at every step:
  // no accumulated increments, no division, and exact ties for exactly representable input.
  double bx = static_cast<double>(i) + (sx > 0 ? 1.0 : 0.0);
  double by = static_cast<double>(j) + (sy > 0 ? 1.0 : 0.0);
  const double adu = std::fabs(du), adv = std::fabs(dv);
  std::uint32_t visits = 1;
  if (!visit(i, j)) return visits;
  while ((i != ie || j != je) && visits < max_cells) {
    // Step the axis whose boundary comes first; never step an axis already at its end cell
    // (rounding cannot overshoot). At an exact corner the corner point belongs to the cell on
    // the positive side of each axis: positive-direction axes step now, negative ones with
    // them only if both are negative.
    bool step_x, step_y;
    const double tx = std::fabs(bx - u0) * adv;  // t_x * |du| |dv|
    const double ty = std::fabs(by - v0) * adu;
    if (i == ie) {
      step_x = false, step_y = true;
    } else if (j == je) {
      step_x = true, step_y = false;
    } else if (tx < ty) {
      step_x = true, step_y = false;
    } else if (ty < tx) {
      step_x = false, step_y = true;
    } else if (sx == sy) {
      step_x = true, step_y = true;
    } else {
      step_x = sx > 0, step_y = sy > 0;
    }
    if (step_x) {
      i += sx;
      bx += sx;
    }
    if (step_y) {
      j += sy;
      by += sy;
    }
    ++visits;
    if (!visit(i, j)) return visits;
  }
  return visits;
}

}  // namespace fg::ism
