// Application ISM (paper III.C, Fig. 11): each working section's footprint swept between two
// consecutive poses, rasterised into the global pass-count map and the local processed layer.
#pragma once

#include <array>
#include <cstdint>
#include <memory>

#include "core/counter.h"
#include "grid/coverage_map.h"
#include "grid/ism_patch.h"
#include "grid/polygon_raster.h"
#include "grid/semantic_grid.h"
#include "pose/dead_reckoning.h"
#include "proto/messages.h"

namespace fg::ism {

struct ImplementGeometry {
  std::uint8_t section_count = 8;
  std::array<double, proto::kMaxSections> section_width_m{};  ///< section 1 = leftmost
  double offset_longitudinal_m = 0.0;  ///< working line ahead (+) / behind (-) the reference
  double offset_lateral_m = 0.0;       ///< implement centre left (+) / right (-)
  double processed_probability = 0.9;  ///< ISM value of a swept cell in the local layer
};

class ImplementFootprint {
 public:
  /// Per-sweep cap on cells visited per section and grid: bounds the cycle cost even for a
  /// pose jump that slipped through (the pose stage rejects steps > its max_step_m).
  static constexpr std::int64_t kMaxCellsPerSection = 1 << 15;

  struct Counters {
    core::Counter sweeps;          ///< sweeps with at least one working section
    core::Counter truncated;       ///< sections whose sweep hit kMaxCellsPerSection
  };

  /// `layer` is the log-odds layer of `local` that receives the processed-area patch.
  /// Allocates its patch buffer (start-up only).
  ImplementFootprint(const ImplementGeometry& geometry, int layer);

  /// Sweeps the working sections (bit i of `sections_on` = section i+1) from the pose of the
  /// previous call to `pose`: every covered global cell gets one more pass, and the covered
  /// local cells form ONE patch fused into the processed layer. The first call (and the first
  /// after reset()) only records the pose. Boundary points are computed once per pose and
  /// reused by the next sweep, so consecutive sweeps and neighbouring sections share
  /// bit-identical edges: no gaps, no double counting. Cost: O(cells covered), bounded by
  /// kMaxCellsPerSection per section and grid.
  void sweep(const pose::Pose2& pose, std::uint16_t sections_on, grid::CoverageMap& global,
             grid::SemanticGrid& local);

  /// Forgets the previous pose so that no sweep bridges a gap in the pose (e.g. pose lost).
  void reset() { have_previous_ = false; }

  const ImplementGeometry& geometry() const { return geometry_; }
  const Counters& counters() const { return counters_; }

 private:
  using Boundaries = std::array<grid::Vec2, proto::kMaxSections + 1>;
  void boundaries_at(const pose::Pose2& pose, Boundaries& out) const;

  ImplementGeometry geometry_;
  int layer_;
  grid::ProbU8 processed_q_;
  std::unique_ptr<grid::IsmPatch> patch_;
  std::array<double, proto::kMaxSections + 1> lateral_m_{};  ///< boundary offsets, left first
  Boundaries previous_{};
  bool have_previous_ = false;
  Counters counters_;
};

}  // namespace fg::ism
