// Global processed-area map in the map frame: one pass count per coarse cell over a field.
#pragma once

#include <cstdint>
#include <memory>

#include "core/counter.h"
#include "grid/polygon_raster.h"

namespace fg::grid {

/// Told of every change of a cell's pass count (the persistence hand-off). Must be constant
/// time and must not block: it runs inside the cycle.
class CoverageChangeSink {
 public:
  virtual ~CoverageChangeSink() = default;
  /// `index` = j * width + i; `passes` = the cell's new count.
  virtual void on_pass_change(std::uint32_t index, std::uint8_t passes) = 0;
};

class CoverageMap {
 public:
  /// Compile-time capacity: 16 Mi cells (16 MiB), e.g. 4096 x 4096 at 0.25 m = 104 ha.
  static constexpr std::int64_t kMaxCells = 16ll * 1024 * 1024;

  struct Config {
    double resolution_m = 0.25;
    std::int32_t width_cells = 4096;
    std::int32_t height_cells = 4096;
  };

  /// Allocates width x height bytes once (start-up only); the map frame origin is the centre.
  /// The config must have been validated (cells <= kMaxCells).
  explicit CoverageMap(const Config& config);

  const Lattice& lattice() const { return lattice_; }
  std::int32_t width() const { return width_; }
  std::int32_t height() const { return height_; }

  /// Records one more pass over cell (i, j); cells outside the map are counted, not stored.
  /// A changed count is reported to the change sink. Constant time.
  void add_pass(std::int64_t i, std::int64_t j);
  /// Reports every later change to `sink` (nullptr: none). Start-up use.
  void set_change_sink(CoverageChangeSink* sink) { sink_ = sink; }
  /// Replaces every cell with cells[0..n) (a restored map) and recomputes the processed and
  /// overlap counts; the sink is not told. False (map unchanged) unless n == width x height.
  /// Linear in n, no allocation.
  bool load_passes(const std::uint8_t* cells, std::size_t n);
  /// Sets every cell to 0 passes (a new field); the sink is not told. One memset of width x
  /// height bytes: ~2 ms for 16 Mi cells here. No allocation.
  void clear();
  /// All cells, row-major (index = j * width + i). Constant time.
  const std::uint8_t* cells() const { return passes_.get(); }
  std::size_t cell_count() const {
    return static_cast<std::size_t>(width_) * static_cast<std::size_t>(height_);
  }
  /// Pass count of cell (i, j), 0 outside. Saturates at 255. Constant time.
  std::uint8_t passes(std::int64_t i, std::int64_t j) const;

  /// Cells covered at least once / at least twice. Constant time (kept incrementally).
  std::int64_t processed_cells() const { return processed_cells_; }
  std::int64_t overlap_cells() const { return overlap_cells_; }
  double cell_area_m2() const { return lattice_.resolution_m * lattice_.resolution_m; }
  double processed_area_m2() const {
    return static_cast<double>(processed_cells_) * cell_area_m2();
  }
  double overlap_area_m2() const { return static_cast<double>(overlap_cells_) * cell_area_m2(); }
  std::uint32_t passes_outside() const { return outside_.value(); }

 private:
  bool inside(std::int64_t i, std::int64_t j) const {
    return i >= 0 && j >= 0 && i < width_ && j < height_;
  }

  Lattice lattice_;
  std::int32_t width_;
  std::int32_t height_;
  std::unique_ptr<std::uint8_t[]> passes_;
  std::int64_t processed_cells_ = 0;
  std::int64_t overlap_cells_ = 0;
  core::Counter outside_;
  CoverageChangeSink* sink_ = nullptr;
};

}  // namespace fg::grid
