// Planar range ISM (paper III.A.1, the "common planar model"): free inside the scan, occupied
// at the hits, unknown beyond.
//
// Free space is the polygon the returns outline: neighbouring used beams k, k + 1 and the
// sensor span a triangle, a run of them a star-shaped fan, and the fans are filled by scan
// lines with the cell-centre rule (a cell is free when its centre is inside; half-open edges).
// Each cell is written once by construction, as row spans the grid fuses 8 cells per vector
// operation; the gaps between diverging beams far out are filled too (a ray model leaves them
// unknown: at 20 m, 0.5 deg beams are 17 cm apart).
//
// Cell values, one patch per scan:
//   hit beam (min_range <= r <= max_range): its end cell p_occ (an entry; two beams ending in
//     one cell are fused once), excluded from every free span;
//   no-return beam, or r > max_range: a vertex at max_range, nothing occupied, only if
//     no_return_clears (off by default: a dropout is also a black or wet surface, a window, a
//     wall beyond a gap; clearing 20 m through it erases what is behind the wall);
//   otherwise (kMissing, r < min_range, no-return without no_return_clears) the beam is not
//     used: the fans break there, and its sector stays as it was.
// A used beam with no used neighbour spans no triangle: it contributes its hit only (counted).
// validate() requires |q_occ - 128| >= |128 - q_free| (quantised), the rule that a hit is the
// stronger evidence.
// Budget: max_spans() bounds the spans of any scan of the configuration (each polygon edge
// gives at most one crossing per row it crosses, a span takes two, a hit splits one); the
// daemon reserves it in the layer's patch at start-up and config validation refuses a
// configuration above IsmPatch::kMaxSpans, so a configured scan always fits. Should one not
// (another grid), the refused cells are counted (patch_full), hits never: they go first.
// Evidence layers get m(O) = 2 p_occ - 1 at hits and m(F) = 1 - 2 p_free on free cells
// (BetP = p).
#pragma once

#include <Eigen/Core>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <memory>
#include <string>

#include "core/counter.h"
#include "grid/ism_patch.h"
#include "grid/polygon_raster.h"
#include "grid/semantic_grid.h"
#include "ism/lidar/lidar_geometry.h"
#include "pose/pose.h"
#include "sensor/lidar_scan.h"

namespace fg::ism {

struct PlanarConfig {
  LidarGeometry geometry;
  int layer = 0;         ///< grid layer of the patch (log-odds or evidence)
  double p_free = 0.40;  ///< ISM probability of the cells a ray passes, in (0, 0.5)
  double p_occ = 0.70;   ///< ISM probability of the hit cell, in (0.5, 1)
  bool no_return_clears = false;
  double resolution_m = 0.1;  ///< of the grid it writes: sizes the scan-line scratch
};

class PlanarLidarIsm {
 public:
  struct Counters {
    core::Counter scans;
    core::Counter pose_invalid;
    core::Counter beams_hit;       ///< beams with an occupied end cell
    core::Counter beams_clear;     ///< no-return / beyond max range: free only
    core::Counter beams_skipped;   ///< not used: kMissing, beyond the beam count, below min
                                   ///< range, a no-return without no_return_clears
    core::Counter beams_isolated;  ///< used, but no used neighbour: no free space
    core::Counter patch_full;      ///< cells a full patch (or scratch) refused (free cells only)
  };

  /// Checks a configuration; false and a message naming the field otherwise. Start-up only.
  static bool validate(const PlanarConfig& config, std::string& error);
  /// Edge crossings of the scan lines any scan of `config` can produce: 2 beams + 1 edges at
  /// most, each crossing at most ceil(reach / resolution) + 1 rows (reach: max_range for the
  /// edges from the sensor, max_range (1 + increment) between neighbours).
  static std::uint64_t max_crossings(const PlanarConfig& config);
  /// Spans of any scan: half the crossings, or the cells of the field of view's sector of the
  /// max_range disc if fewer (a span holds a cell), plus one per hit that splits a span.
  static std::uint64_t max_spans(const PlanarConfig& config);

  /// Allocates the scan-line scratch for max_crossings() (start-up only).
  explicit PlanarLidarIsm(const PlanarConfig& config);
  /// Sizes `patch`'s span table for max_spans(), so that any scan fits (start-up only).
  void reserve(grid::IsmPatch& patch) const {
    patch.reserve_spans(static_cast<std::uint32_t>(max_spans(config_)));
  }

  /// Writes the scan at `pose` into `patch` (appends: hits as entries, free space as spans,
  /// every cell once, so the caller resets it to config().layer with distinct_cells = true
  /// before, and fuses it after; one patch per scan).
  /// Cells outside `grid`'s window are not written. Cost: O(beams + crossings + rows of the
  /// window); no allocation. Returns the cells written.
  std::uint32_t insert(const sensor::LidarScan& scan, const pose::PoseEstimate& pose,
                       const grid::SemanticGrid& grid, grid::IsmPatch& patch);

  const PlanarConfig& config() const { return config_; }
  const Counters& counters() const { return counters_; }

 private:
  struct End {
    double u, v;  ///< end point, window cell units
    bool used;
  };
  struct Edge {
    double u0, v0, slope;  ///< lower end (window cell units), du / dv
    std::int32_t r0, r1;   ///< window rows [r0, r1) whose centre it crosses
  };
  struct Hit {
    std::int64_t j, i;
  };
  /// Adds edge a -> b (window cell units) if it crosses a row centre of the window.
  void add_edge(double ua, double va, double ub, double vb, std::int32_t side);
  /// Free spans of window row r (its crossings sorted, paired), minus the hits of that row.
  std::uint32_t fill_row(std::int32_t r, const grid::SemanticGrid& grid, bool log_odds,
                         grid::IsmPatch& patch, const Hit*& hit, const Hit* hits_end);

  PlanarConfig config_;
  Eigen::Matrix3d r_mount_;
  Eigen::Vector3d t_mount_;
  grid::ProbU8 q_free_, q_occ_;
  grid::Mass m_free_, m_occ_;
  std::array<End, sensor::kMaxLidarBeams> ends_{};
  std::array<Edge, 2 * sensor::kMaxLidarBeams + 1> edges_{};
  std::uint32_t edge_count_ = 0;
  std::int32_t edge_lo_ = 0, edge_hi_ = -1;                   ///< window rows the edges cross
  std::array<double, sensor::kMaxLidarBeams> cos_{}, sin_{};  ///< of each beam's angle
  std::array<Hit, sensor::kMaxLidarBeams> hits_{}, sorted_hits_{};
  std::array<std::uint32_t, grid::kMaxWindowSide + 1> row_start_{};  ///< crossings by row
  std::array<std::uint32_t, grid::kMaxWindowSide> row_fill_{};
  std::array<std::uint64_t, grid::kMaxWindowSide / 64> row_bits_{};  ///< a row's hits, by column
  std::unique_ptr<float[]> crossings_;  ///< x of each crossing, window cell units
  std::uint64_t crossing_capacity_;
  Counters counters_;
};

}  // namespace fg::ism
