// Rolling local grid in the odom frame: a square window of cells in a circular buffer that
// follows the vehicle. Scrolling clears only the strips that enter (cost proportional to the
// cells entering, never a copy of the window).
#pragma once

#include <cstdint>
#include <memory>

#include "grid/polygon_raster.h"

namespace fg::grid {

class RollingGrid {
 public:
  /// Compile-time capacity of the window side.
  static constexpr std::int32_t kMaxSizeCells = 1024;

  struct Config {
    double resolution_m = 0.2;
    std::int32_t size_cells = 256;  ///< power of two, <= kMaxSizeCells
  };

  /// Allocates size x size bytes once (start-up only). Config must have been validated.
  explicit RollingGrid(const Config& config);

  /// World lattice of the grid: cell (i, j) of the odom frame, origin at odom (0, 0).
  const Lattice& lattice() const { return lattice_; }
  std::int32_t size() const { return size_; }
  /// World index of the window's lower-left cell.
  std::int64_t window_i0() const { return i0_; }
  std::int64_t window_j0() const { return j0_; }

  /// Moves the window so that (x, y) lies at its centre; cells that enter are cleared.
  /// Cost: O(size x cells shifted), bounded by O(size^2) for a jump; no allocation.
  /// Returns the number of cells cleared.
  std::int64_t recenter(double x_m, double y_m);

  bool contains(std::int64_t i, std::int64_t j) const {
    return i >= i0_ && j >= j0_ && i < i0_ + size_ && j < j0_ + size_;
  }
  /// Processed-area layer: passes of the implement over the cell in this window (saturating).
  /// (i, j) must be contained. Constant time.
  std::uint8_t processed(std::int64_t i, std::int64_t j) const { return cells_[slot(i, j)]; }
  void mark_processed(std::int64_t i, std::int64_t j) {
    std::uint8_t& c = cells_[slot(i, j)];
    if (c != 255) ++c;
  }

 private:
  std::size_t slot(std::int64_t i, std::int64_t j) const {
    return static_cast<std::size_t>((j & mask_) * size_ + (i & mask_));
  }
  void clear_column(std::int64_t i);
  void clear_row(std::int64_t j);

  Lattice lattice_;
  std::int32_t size_;
  std::int64_t mask_;
  std::int64_t i0_ = 0;
  std::int64_t j0_ = 0;
  std::unique_ptr<std::uint8_t[]> cells_;
};

}  // namespace fg::grid
