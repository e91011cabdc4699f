// Section control look-ahead: for each section of the implement, whether the ground its
// working line reaches after the hint latency is already processed in the global map.
#pragma once

#include <array>
#include <cstdint>

#include "grid/coverage_map.h"
#include "ism/implement/implement_footprint.h"
#include "pose/pose.h"

namespace fg::ism {

enum class Ahead : std::uint8_t {
  kUnprocessed,  ///< work on
  kProcessed,    ///< at least the processed fraction of the section's samples covered
  kOutside,      ///< more than half of the samples outside the map: no hint
};

/// The working line `look_ahead_m` ahead of `machine` (map frame, ENU yaw) sampled across
/// each section, at most 16 points a section (one per coverage cell): constant cost per
/// section. `out[k]` is section k+1's (section 1 leftmost); entries beyond the section count
/// are left alone.
void sample_ahead(const ImplementGeometry& implement, const grid::CoverageMap& coverage,
                  const pose::Pose2& machine, double look_ahead_m, double processed_fraction,
                  std::array<Ahead, core::kMaxSections>& out);

}  // namespace fg::ism
