// Prior of the local processed-area layer from the global pass-count map: a cell that enters
// the window over ground already processed starts as processed, so leaving the window and
// coming back loses nothing (the global map holds every pass since the sweep wrote it).
#pragma once

#include <cmath>

#include "grid/coverage_map.h"
#include "grid/semantic_grid.h"

namespace fg::grid {

class CoveragePrior final : public PriorSource {
 public:
  /// `local` is the lattice of the grid this prior is attached to; `processed` the log-odds a
  /// cell over processed ground starts with. odom and map frames coincide until the pose
  /// estimator moves map->odom.
  CoveragePrior(const CoverageMap& map, const Lattice& local, std::int16_t processed)
      : map_(map), local_(local), processed_(processed) {}

  /// Constant time: one lookup of the global cell under the local cell's centre.
  std::int16_t prior_log_odds(std::int64_t i, std::int64_t j) const override {
    const Lattice& g = map_.lattice();
    const double x = local_.origin_x_m + (static_cast<double>(i) + 0.5) * local_.resolution_m;
    const double y = local_.origin_y_m + (static_cast<double>(j) + 0.5) * local_.resolution_m;
    const auto gi = static_cast<std::int64_t>(std::floor((x - g.origin_x_m) / g.resolution_m));
    const auto gj = static_cast<std::int64_t>(std::floor((y - g.origin_y_m) / g.resolution_m));
    return map_.passes(gi, gj) > 0 ? processed_ : std::int16_t{0};
  }

 private:
  const CoverageMap& map_;
  Lattice local_;
  std::int16_t processed_;
};

}  // namespace fg::grid
