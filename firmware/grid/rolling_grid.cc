#include "grid/rolling_grid.h"

#include <cmath>
#include <cstring>

namespace fg::grid {

RollingGrid::RollingGrid(const Config& config)
    : size_(config.size_cells), mask_(config.size_cells - 1),
      cells_(new std::uint8_t[static_cast<std::size_t>(config.size_cells) *
                              static_cast<std::size_t>(config.size_cells)]()) {
  lattice_.resolution_m = config.resolution_m;
  i0_ = -size_ / 2;
  j0_ = -size_ / 2;
}

void RollingGrid::clear_column(std::int64_t i) {
  const std::size_t col = static_cast<std::size_t>(i & mask_);
  for (std::int32_t r = 0; r < size_; ++r) {
    cells_[static_cast<std::size_t>(r) * static_cast<std::size_t>(size_) + col] = 0;
  }
}

void RollingGrid::clear_row(std::int64_t j) {
  std::memset(&cells_[static_cast<std::size_t>(j & mask_) * static_cast<std::size_t>(size_)], 0,
              static_cast<std::size_t>(size_));
}

std::int64_t RollingGrid::recenter(double x_m, double y_m) {
  const auto ci = static_cast<std::int64_t>(std::floor(x_m / lattice_.resolution_m));
  const auto cj = static_cast<std::int64_t>(std::floor(y_m / lattice_.resolution_m));
  const std::int64_t new_i0 = ci - size_ / 2;
  const std::int64_t new_j0 = cj - size_ / 2;
  const std::int64_t di = new_i0 - i0_;
  const std::int64_t dj = new_j0 - j0_;
  if (di == 0 && dj == 0) return 0;
  std::int64_t cleared = 0;
  if (di >= size_ || -di >= size_ || dj >= size_ || -dj >= size_) {
    std::memset(cells_.get(), 0, static_cast<std::size_t>(size_) * static_cast<std::size_t>(size_));
    cleared = static_cast<std::int64_t>(size_) * size_;
  } else {
    // Columns entering on the side we move towards; the whole column is new.
    for (std::int64_t k = 0; k < (di > 0 ? di : -di); ++k) {
      clear_column(di > 0 ? i0_ + size_ + k : new_i0 + k);
    }
    cleared += (di > 0 ? di : -di) * size_;
    for (std::int64_t k = 0; k < (dj > 0 ? dj : -dj); ++k) {
      clear_row(dj > 0 ? j0_ + size_ + k : new_j0 + k);
    }
    cleared += (dj > 0 ? dj : -dj) * size_;
  }
  i0_ = new_i0;
  j0_ = new_j0;
  return cleared;
}

}  // namespace fg::grid
