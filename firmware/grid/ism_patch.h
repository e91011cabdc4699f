// One measurement = one ISM patch: the bounded local P(m | z_t, x_t) of a scan, image or
// detection list for ONE layer, fused into the grid once per cell (see SemanticGrid::fuse).
#pragma once

#include <array>
#include <cstdint>

#include "core/counter.h"
#include "grid/evidence.h"
#include "grid/log_odds.h"

namespace fg::grid {

class IsmPatch {
 public:
  /// Capacity: a 541-beam splat or a 20 k-cell camera footprint fits with room to spare.
  static constexpr std::uint32_t kMaxCells = 1u << 16;

  struct Entry {
    std::int32_t i;  ///< world cell index (odom frame)
    std::int32_t j;
    std::uint16_t a;  ///< log-odds layer: ProbU8; evidence layer: m(O)
    std::uint16_t b;  ///< evidence layer: m(F)
  };

  /// Empties the patch and targets layer `layer`. `distinct_cells` is the producer's promise
  /// that no cell is added twice (a camera footprint from a per-cell table, a dense region):
  /// fuse() then skips its duplicate check and makes one pass instead of two. Constant time.
  void reset(std::uint8_t layer, bool distinct_cells = false) {
    layer_ = layer;
    size_ = 0;
    distinct_ = distinct_cells;
  }
  /// Adds an ISM probability for a log-odds layer. Constant time; false (and counted) when full.
  bool add(std::int64_t i, std::int64_t j, ProbU8 p) { return push(i, j, p, 0); }
  /// Adds a mass for an evidence layer (m(F) is cut so that m(O) + m(F) <= 1). Constant time;
  /// false (and counted) when full.
  bool add(std::int64_t i, std::int64_t j, const Mass& m) {
    const std::uint32_t f = m.o + m.f > kMassOne ? kMassOne - m.o : m.f;
    return push(i, j, m.o, static_cast<std::uint16_t>(f));
  }

  std::uint8_t layer() const { return layer_; }
  bool distinct_cells() const { return distinct_; }
  std::uint32_t size() const { return size_; }
  const Entry& operator[](std::uint32_t k) const { return entries_[k]; }
  std::uint32_t overflows() const { return overflows_.value(); }

 private:
  bool push(std::int64_t i, std::int64_t j, std::uint16_t a, std::uint16_t b) {
    if (size_ == kMaxCells) {
      overflows_.inc();
      return false;
    }
    entries_[size_++] = {static_cast<std::int32_t>(i), static_cast<std::int32_t>(j), a, b};
    return true;
  }

  std::uint8_t layer_ = 0;
  bool distinct_ = false;
  std::uint32_t size_ = 0;
  core::Counter overflows_;
  std::array<Entry, kMaxCells> entries_;
};

}  // namespace fg::grid
