#include "ism/implement/section_hints.h"

#include <cmath>

namespace fg::ism {

void sample_ahead(const ImplementGeometry& implement, const grid::CoverageMap& coverage,
                  const pose::Pose2& machine, double look_ahead_m, double processed_fraction,
                  std::array<Ahead, core::kMaxSections>& out) {
  const double fx = std::cos(machine.yaw_rad), fy = std::sin(machine.yaw_rad);  // forward
  const double lx = -fy, ly = fx;                                               // left
  const double ahead = implement.offset_longitudinal_m + look_ahead_m;
  const unsigned n = implement.section_count;
  double total = 0.0;
  for (unsigned k = 0; k < n; ++k) total += implement.section_width_m[k];
  double left_edge = implement.offset_lateral_m + total / 2.0;  // section 1 is leftmost
  const grid::Lattice& lat = coverage.lattice();
  for (unsigned k = 0; k < n; ++k) {
    const double w = implement.section_width_m[k];
    int samples = static_cast<int>(std::ceil(w / lat.resolution_m));
    samples = samples < 1 ? 1 : (samples > 16 ? 16 : samples);
    int covered = 0, outside = 0;
    for (int q = 0; q < samples; ++q) {
      const double lateral = left_edge - (q + 0.5) * w / samples;
      const double x = machine.x_m + ahead * fx + lateral * lx;
      const double y = machine.y_m + ahead * fy + lateral * ly;
      const auto i = static_cast<std::int64_t>(std::floor((x - lat.origin_x_m) / lat.resolution_m));
      const auto j = static_cast<std::int64_t>(std::floor((y - lat.origin_y_m) / lat.resolution_m));
      if (i < 0 || j < 0 || i >= coverage.width() || j >= coverage.height()) {
        ++outside;
      } else if (coverage.passes(i, j) >= 1) {
        ++covered;
      }
    }
    if (2 * outside > samples) {
      out[k] = Ahead::kOutside;
    } else {
      out[k] = covered >= processed_fraction * samples ? Ahead::kProcessed : Ahead::kUnprocessed;
    }
    left_edge -= w;
  }
}

}  // namespace fg::ism
