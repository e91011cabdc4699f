// Test helper: the real ImplementFootprint with the local grid it needs, behind one call, for
// the tests of the store fed by real sweeps (they live in app, which may use io and ism).
#pragma once

#include <cstdint>

#include "grid/coverage_map.h"
#include "grid/semantic_grid.h"
#include "ism/implement/implement_footprint.h"

namespace fg::app::testing {

inline ism::ImplementGeometry twelve_metre_implement() {
  ism::ImplementGeometry g;
  g.section_count = 8;
  for (unsigned s = 0; s < 8; ++s) g.section_width_m[s] = 1.5;
  return g;
}

inline grid::GridSpec processed_layer_spec() {
  grid::GridSpec s;
  s.resolution_m = 0.2;
  s.side_cells = 256;
  s.layer_count = 1;
  s.layers[0].name = "processed";
  return s;
}

struct FootprintRig {
  explicit FootprintRig(const ism::ImplementGeometry& g = twelve_metre_implement())
      : footprint(g, 0) {}
  /// One cycle's map stage: scroll the local window, sweep into both grids.
  void sweep(const pose::Pose2& pose, std::uint16_t sections_on, grid::CoverageMap& global) {
    local.recenter(pose.x_m, pose.y_m);
    footprint.sweep(pose, sections_on, global, local);
  }
  grid::SemanticGrid local{processed_layer_spec()};
  ism::ImplementFootprint footprint;
};

}  // namespace fg::app::testing
