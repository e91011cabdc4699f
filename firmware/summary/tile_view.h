// The ECU's tile view: 2-bit summary states of the global coverage map and of every local grid
// layer, grouped in 8 x 8-state blocks (docs/summaries.md). It is what subscribers mirror: every
// change of a published block is reported to a BlockListener, so a subscriber that was sent
// every reported block holds exactly this view.
//
// Memory (all at construction): coverage blocks x 16 bytes (+1 dirty bit each), and per local
// layer one state byte per grid-tile slot of the grid's ring (2 x side / 8 tiles a side).
// Cost: update() is bounded by its arguments; queries are constant time.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <memory>

#include "grid/coverage_map.h"
#include "grid/semantic_grid.h"

namespace fg::summary {

inline constexpr int kBlockSide = 8;               ///< summary cells per block side
inline constexpr std::size_t kBlockBytes = 16;     ///< 64 states x 2 bits
inline constexpr std::uint8_t kCoverageLayer = 0;  ///< layer id of the coverage map
inline constexpr int kMaxLayerIds = 1 + grid::kMaxLayers;

using BlockStates = std::array<std::uint8_t, kBlockBytes>;

/// Coverage summary state of n1 cells with >= 1 pass and n2 with >= 2 out of n.
constexpr std::uint8_t coverage_state(int n1, int n2, int n) {
  if (2 * n1 < n) return 0;
  return 2 * n2 >= n ? 2 : 1;
}

/// The local window in grid tiles (summary cells of the local layers).
struct TileWindow {
  std::int64_t tile_i0 = 0;
  std::int64_t tile_j0 = 0;
  std::int32_t side_tiles = 0;
  bool contains(std::int64_t ti, std::int64_t tj) const {
    return ti >= tile_i0 && tj >= tile_j0 && ti < tile_i0 + side_tiles && tj < tile_j0 + side_tiles;
  }
  bool operator==(const TileWindow& o) const {
    return tile_i0 == o.tile_i0 && tile_j0 == o.tile_j0 && side_tiles == o.side_tiles;
  }
};

/// Told of every block whose published content changed. Constant time, inside the cycle.
class BlockListener {
 public:
  virtual ~BlockListener() = default;
  virtual void on_block_changed(std::uint8_t layer, std::int64_t bx, std::int64_t by) = 0;
};

class TileView : public grid::CoverageChangeSink {
 public:
  /// `coverage_cells` (1..16) coverage cells per summary cell side. Allocates (start-up).
  /// Every coverage block starts dirty: the first updates publish a restored map.
  TileView(const grid::CoverageMap& coverage, const grid::SemanticGrid& local, int coverage_cells);

  /// Forwards every coverage change to `next` too (the persistence writer). Start-up use.
  void chain(grid::CoverageChangeSink* next) { next_ = next; }
  void set_listener(BlockListener* listener) { listener_ = listener; }
  /// Marks every coverage block dirty (the map was replaced without telling the sink, e.g. a
  /// new field): update() then publishes whatever differs. Linear in the blocks.
  void mark_coverage_dirty();
  /// Marks the coverage block of the cell dirty, forwards. Constant time.
  void on_pass_change(std::uint32_t index, std::uint8_t passes) override;

  /// Publishes changes: recomputes up to `max_coverage_blocks` dirty coverage blocks (c^2 x 64
  /// cell reads each), follows the window (published tiles that left it are cleared: O(shift x
  /// side)), and drains the changed tiles of local layer `layer` (O(window tiles)). Returns the
  /// coverage blocks still dirty.
  std::size_t update(grid::SemanticGrid& local, int layer, std::size_t max_coverage_blocks);

  /// Content of a published block (local layers: states outside the window read 0).
  BlockStates block(std::uint8_t layer, std::int64_t bx, std::int64_t by) const;
  bool block_nonzero(std::uint8_t layer, std::int64_t bx, std::int64_t by) const;

  int layer_count() const { return layers_; }  ///< local layers
  int coverage_cells() const { return coverage_cells_; }
  std::int32_t coverage_blocks_x() const { return cov_bx_; }
  std::int32_t coverage_blocks_y() const { return cov_by_; }
  const TileWindow& window() const { return window_; }
  /// Blocks of the window of the local layers: [bx0, bx0 + n) x [by0, by0 + n).
  std::int64_t window_block_x0() const;
  std::int64_t window_block_y0() const;
  std::int32_t window_blocks() const;
  std::size_t dirty_coverage_blocks() const { return dirty_count_; }

 private:
  std::size_t cov_index(std::int64_t bx, std::int64_t by) const {
    return static_cast<std::size_t>(by * cov_bx_ + bx);
  }
  std::size_t tile_slot(std::int64_t ti, std::int64_t tj) const {
    return static_cast<std::size_t>((tj & ring_mask_) * ring_side_ + (ti & ring_mask_));
  }
  void recompute_coverage_block(std::size_t index);
  void set_local(int layer, std::int64_t ti, std::int64_t tj, std::uint8_t state);
  void follow_window(const TileWindow& now);

  const grid::CoverageMap& coverage_;
  int coverage_cells_;
  std::int32_t cov_bx_;
  std::int32_t cov_by_;
  std::unique_ptr<BlockStates[]> cov_states_;
  std::unique_ptr<std::uint64_t[]> cov_dirty_;  ///< one bit per coverage block
  std::size_t cov_words_;
  std::size_t dirty_count_ = 0;
  std::size_t dirty_cursor_ = 0;  ///< word to look at first (round robin)
  int layers_;
  std::int32_t ring_side_;
  std::int64_t ring_mask_;
  std::array<std::unique_ptr<std::uint8_t[]>, grid::kMaxLayers> local_{};
  TileWindow window_{};
  bool window_known_ = false;
  grid::CoverageChangeSink* next_ = nullptr;
  BlockListener* listener_ = nullptr;
};

}  // namespace fg::summary
