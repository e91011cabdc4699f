// Links the local processed-area layer to the global pass-count map in both directions:
// a cell entering the window over ground already processed starts as processed (so coming
// back loses nothing), and a cell leaving the window that the layer holds as processed while
// the global map does not — evidence from an ISM other than the footprint sweep, which writes
// the global map itself — is folded into the global map as one pass.
#pragma once

#include <cmath>

#include "grid/coverage_map.h"
#include "grid/semantic_grid.h"

namespace fg::grid {

class CoveragePrior final : public PriorSource {
 public:
  /// `local` is the lattice of the grid this prior is attached to; `processed` the log-odds a
  /// cell over processed ground starts with; `occupied` the layer's processed threshold. odom
  /// and map frames coincide until the pose estimator moves map->odom.
  CoveragePrior(CoverageMap& map, const Lattice& local, std::int16_t processed,
                std::int16_t occupied)
      : map_(map), local_(local), processed_(processed), occupied_(occupied) {}

  /// Constant time: one lookup of the global cell under the local cell's centre.
  std::int16_t prior_log_odds(std::int64_t i, std::int64_t j) const override {
    std::int64_t gi = 0, gj = 0;
    global_cell(i, j, gi, gj);
    return map_.passes(gi, gj) > 0 ? processed_ : std::int16_t{0};
  }

  /// Constant time: at most one pass added to the global cell under the local cell.
  void fold(std::int64_t i, std::int64_t j, std::int16_t log_odds) override {
    if (log_odds < occupied_) return;
    std::int64_t gi = 0, gj = 0;
    global_cell(i, j, gi, gj);
    if (map_.passes(gi, gj) == 0) map_.add_pass(gi, gj);
  }

 private:
  void global_cell(std::int64_t i, std::int64_t j, std::int64_t& gi, std::int64_t& gj) const {
    const Lattice& g = map_.lattice();
    const double x = local_.origin_x_m + (static_cast<double>(i) + 0.5) * local_.resolution_m;
    const double y = local_.origin_y_m + (static_cast<double>(j) + 0.5) * local_.resolution_m;
    gi = static_cast<std::int64_t>(std::floor((x - g.origin_x_m) / g.resolution_m));
    gj = static_cast<std::int64_t>(std::floor((y - g.origin_y_m) / g.resolution_m));
  }

  CoverageMap& map_;
  Lattice local_;
  std::int16_t processed_;
  std::int16_t occupied_;
};

}  // namespace fg::grid
