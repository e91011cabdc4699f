// Links the local processed-area layer to the global pass-count map: a cell entering the
// window over ground already processed starts as processed, so coming back loses nothing.
// Leaving cells have nothing to fold: the footprint ISM, the layer's only writer, puts every
// pass into the global map at the moment it sweeps. Folding the local copy back would count
// the swath edges again wherever the two resolutions disagree (measured: +0.2 .. 0.4 % area).
#pragma once

#include <algorithm>
#include <cmath>

#include "grid/coverage_map.h"
#include "grid/map_from_local.h"
#include "grid/semantic_grid.h"

namespace fg::grid {

class CoveragePrior final : public PriorSource {
 public:
  /// `local` is the lattice of the grid this prior is attached to; `processed` the log-odds a
  /// cell over processed ground starts with. The frames coincide until set_map_from_local().
  CoveragePrior(const CoverageMap& map, const Lattice& local, std::int16_t processed)
      : map_(map), local_(local), processed_(processed) {}

  /// The global map's frame from the local grid's (map_from_odom): a local cell looks up the
  /// global cell under its centre mapped by it. `valid` false (the local frame is not anchored
  /// to the global map) makes every prior unknown: coverage of another frame is never shown.
  /// Constant time.
  void set_map_from_local(double x_m, double y_m, double yaw_rad, bool valid) {
    frame_.set(x_m, y_m, yaw_rad, valid);
  }

  /// Constant time: one lookup of the global cell under the local cell's centre.
  std::int16_t prior_log_odds(std::int64_t i, std::int64_t j) const override {
    if (!frame_.valid()) return 0;
    std::int64_t gi = 0, gj = 0;
    global_cell(i, j, gi, gj);
    return map_.passes(gi, gj) > 0 ? processed_ : std::int16_t{0};
  }

  /// A row in one call (no virtual call per cell); the same look-up as prior_log_odds, so a
  /// cell's prior does not depend on how it entered.
  void prior_row(std::int64_t i, std::int64_t j, std::uint32_t n,
                 std::int16_t* out) const override {
    if (!frame_.valid()) {
      std::fill(out, out + n, std::int16_t{0});
      return;
    }
    for (std::uint32_t k = 0; k < n; ++k) {
      std::int64_t gi = 0, gj = 0;
      global_cell(i + static_cast<std::int64_t>(k), j, gi, gj);
      out[k] = map_.passes(gi, gj) > 0 ? processed_ : std::int16_t{0};
    }
  }

  /// Nothing to do: the global map already holds every pass (see the file comment).
  void fold(std::int64_t, std::int64_t, std::int16_t) override {}
  void fold_row(std::int64_t, std::int64_t, std::uint32_t, const std::int16_t*) override {}

 private:
  void global_cell(std::int64_t i, std::int64_t j, std::int64_t& gi, std::int64_t& gj) const {
    const Lattice& g = map_.lattice();
    const double lx = local_.origin_x_m + (static_cast<double>(i) + 0.5) * local_.resolution_m;
    const double ly = local_.origin_y_m + (static_cast<double>(j) + 0.5) * local_.resolution_m;
    double x = 0.0, y = 0.0;
    frame_.apply(lx, ly, x, y);
    gi = static_cast<std::int64_t>(std::floor((x - g.origin_x_m) / g.resolution_m));
    gj = static_cast<std::int64_t>(std::floor((y - g.origin_y_m) / g.resolution_m));
  }

  const CoverageMap& map_;
  Lattice local_;
  std::int16_t processed_;
  MapFromLocal frame_{true};
};

}  // namespace fg::grid
