#include "grid/coverage_map.h"

#include <cstring>

namespace fg::grid {

CoverageMap::CoverageMap(const Config& config)
    : width_(config.width_cells),
      height_(config.height_cells),
      passes_(new std::uint8_t[static_cast<std::size_t>(config.width_cells) *
                               static_cast<std::size_t>(config.height_cells)]()) {
  lattice_.resolution_m = config.resolution_m;
  lattice_.origin_x_m = -0.5 * config.resolution_m * config.width_cells;
  lattice_.origin_y_m = -0.5 * config.resolution_m * config.height_cells;
}

void CoverageMap::add_pass(std::int64_t i, std::int64_t j) {
  if (!inside(i, j)) {
    outside_.inc();
    return;
  }
  const auto index = static_cast<std::size_t>(j * width_ + i);
  std::uint8_t& p = passes_[index];
  if (p == 255) return;  // saturated: nothing changes
  if (p == 0) ++processed_cells_;
  if (p == 1) ++overlap_cells_;
  ++p;
  if (sink_ != nullptr) sink_->on_pass_change(static_cast<std::uint32_t>(index), p);
}

bool CoverageMap::load_passes(const std::uint8_t* cells, std::size_t n) {
  if (n != cell_count()) return false;
  // Counts in locals: the byte stores may alias the members, which would be reloaded and
  // stored per cell (5x slower on 16 Mi cells); this way the loop vectorises.
  std::uint8_t* const out = passes_.get();
  std::int64_t processed = 0, overlap = 0;
  for (std::size_t k = 0; k < n; ++k) {
    out[k] = cells[k];
    processed += cells[k] >= 1;
    overlap += cells[k] >= 2;
  }
  processed_cells_ = processed;
  overlap_cells_ = overlap;
  return true;
}

void CoverageMap::clear() {
  std::memset(passes_.get(), 0, cell_count());
  processed_cells_ = 0;
  overlap_cells_ = 0;
}

std::uint8_t CoverageMap::passes(std::int64_t i, std::int64_t j) const {
  return inside(i, j) ? passes_[static_cast<std::size_t>(j * width_ + i)] : 0;
}

}  // namespace fg::grid
