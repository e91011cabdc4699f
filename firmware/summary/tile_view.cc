#include "summary/tile_view.h"

namespace fg::summary {
namespace {

void put_state(BlockStates& b, int u, int v, std::uint8_t state) {
  const int k = v * kBlockSide + u;
  b[static_cast<std::size_t>(k / 4)] = static_cast<std::uint8_t>(
      b[static_cast<std::size_t>(k / 4)] | ((state & 0x3u) << (2 * (k % 4))));
}

std::int32_t ceil_div(std::int64_t a, std::int64_t b) {
  return static_cast<std::int32_t>((a + b - 1) / b);
}

}  // namespace

TileView::TileView(const grid::CoverageMap& coverage, const grid::SemanticGrid& local,
                   int coverage_cells)
    : coverage_(coverage),
      coverage_cells_(coverage_cells),
      cov_bx_(ceil_div(ceil_div(coverage.width(), coverage_cells), kBlockSide)),
      cov_by_(ceil_div(ceil_div(coverage.height(), coverage_cells), kBlockSide)),
      cov_states_(
          new BlockStates[static_cast<std::size_t>(cov_bx_) * static_cast<std::size_t>(cov_by_)]()),
      cov_words_((static_cast<std::size_t>(cov_bx_) * static_cast<std::size_t>(cov_by_) + 63) / 64),
      layers_(local.spec().layer_count),
      ring_side_(2 * local.side() / grid::kTileSide),
      ring_mask_(ring_side_ - 1) {
  cov_dirty_.reset(new std::uint64_t[cov_words_]());
  mark_coverage_dirty();
  const auto ring = static_cast<std::size_t>(ring_side_) * static_cast<std::size_t>(ring_side_);
  for (int l = 0; l < layers_; ++l)
    local_[static_cast<std::size_t>(l)].reset(new std::uint8_t[ring]());
}

void TileView::mark_coverage_dirty() {
  const std::size_t blocks = static_cast<std::size_t>(cov_bx_) * static_cast<std::size_t>(cov_by_);
  for (std::size_t k = 0; k < blocks; ++k) cov_dirty_[k / 64] |= 1ull << (k % 64);
  dirty_count_ = blocks;
}

void TileView::on_pass_change(std::uint32_t index, std::uint8_t passes) {
  // Only the first and second pass can change a summary state (n1, n2).
  if (passes <= 2) {
    const std::int64_t i = index % static_cast<std::uint32_t>(coverage_.width());
    const std::int64_t j = index / static_cast<std::uint32_t>(coverage_.width());
    const std::size_t k =
        cov_index(i / coverage_cells_ / kBlockSide, j / coverage_cells_ / kBlockSide);
    const std::uint64_t bit = 1ull << (k % 64);
    if ((cov_dirty_[k / 64] & bit) == 0) {
      cov_dirty_[k / 64] |= bit;
      ++dirty_count_;
    }
  }
  if (next_ != nullptr) next_->on_pass_change(index, passes);
}

void TileView::recompute_coverage_block(std::size_t index) {
  const std::int64_t bx = static_cast<std::int64_t>(index) % cov_bx_;
  const std::int64_t by = static_cast<std::int64_t>(index) / cov_bx_;
  const int c = coverage_cells_;
  BlockStates b{};
  for (int v = 0; v < kBlockSide; ++v) {
    const std::int64_t j0 = (by * kBlockSide + v) * c;
    for (int u = 0; u < kBlockSide; ++u) {
      const std::int64_t i0 = (bx * kBlockSide + u) * c;
      int n1 = 0, n2 = 0;
      for (std::int64_t j = j0; j < j0 + c; ++j) {
        for (std::int64_t i = i0; i < i0 + c; ++i) {
          const std::uint8_t p = coverage_.passes(i, j);  // 0 outside the map
          n1 += p >= 1;
          n2 += p >= 2;
        }
      }
      put_state(b, u, v, coverage_state(n1, n2, c * c));
    }
  }
  if (b != cov_states_[index]) {
    cov_states_[index] = b;
    if (listener_ != nullptr) listener_->on_block_changed(kCoverageLayer, bx, by);
  }
}

void TileView::set_local(int layer, std::int64_t ti, std::int64_t tj, std::uint8_t state) {
  std::uint8_t& s = local_[static_cast<std::size_t>(layer)][tile_slot(ti, tj)];
  if (s == state) return;
  s = state;
  if (listener_ != nullptr) {
    listener_->on_block_changed(static_cast<std::uint8_t>(1 + layer),
                                grid::floor_div(ti, kBlockSide), grid::floor_div(tj, kBlockSide));
  }
}

void TileView::follow_window(const TileWindow& now) {
  if (window_known_ && !(now == window_)) {
    // Clear what left, so a slot that is reused later starts from "absent" (0) here. A
    // subscriber clears it only once a message carries a window without it: a tile that left
    // and comes back before that (the machine backing up over a tile boundary) would keep its
    // old state there while it starts from 0 here. So a tile that held a state marks its block
    // changed: sent with its state of the moment if it is back (or its block still is), skipped
    // as absent on both sides otherwise.
    for (std::int64_t tj = window_.tile_j0; tj < window_.tile_j0 + window_.side_tiles; ++tj) {
      const bool row_kept = tj >= now.tile_j0 && tj < now.tile_j0 + now.side_tiles;
      for (std::int64_t ti = window_.tile_i0; ti < window_.tile_i0 + window_.side_tiles; ++ti) {
        if (row_kept && ti >= now.tile_i0 && ti < now.tile_i0 + now.side_tiles) {
          ti = now.tile_i0 + now.side_tiles - 1;  // skip the kept span of this row
          continue;
        }
        for (int l = 0; l < layers_; ++l) {
          std::uint8_t& state = local_[static_cast<std::size_t>(l)][tile_slot(ti, tj)];
          if (state != 0 && listener_ != nullptr) {
            listener_->on_block_changed(static_cast<std::uint8_t>(1 + l),
                                        grid::floor_div(ti, kBlockSide),
                                        grid::floor_div(tj, kBlockSide));
          }
          state = 0;
        }
      }
    }
  }
  window_ = now;
  window_known_ = true;
}

std::size_t TileView::update(grid::SemanticGrid& local, int layer,
                             std::size_t max_coverage_blocks) {
  std::size_t done = 0;
  for (std::size_t n = 0; n < cov_words_ && done < max_coverage_blocks && dirty_count_ > 0; ++n) {
    const std::size_t w = (dirty_cursor_ + n) % cov_words_;
    while (cov_dirty_[w] != 0 && done < max_coverage_blocks) {
      const int bit = __builtin_ctzll(cov_dirty_[w]);
      cov_dirty_[w] &= cov_dirty_[w] - 1;
      --dirty_count_;
      ++done;
      recompute_coverage_block(w * 64 + static_cast<std::size_t>(bit));
    }
    if (cov_dirty_[w] != 0) {
      dirty_cursor_ = w;  // budget spent inside this word
      break;
    }
    dirty_cursor_ = (w + 1) % cov_words_;
  }

  TileWindow now;
  now.tile_i0 = grid::floor_div(local.window_i0(), grid::kTileSide);
  now.tile_j0 = grid::floor_div(local.window_j0(), grid::kTileSide);
  now.side_tiles = local.side() / grid::kTileSide + 1;
  follow_window(now);
  if (layer >= 0 && layer < layers_) {
    local.for_each_changed_tile(layer, [&](std::int64_t ti, std::int64_t tj, grid::CellState s) {
      set_local(layer, ti, tj, static_cast<std::uint8_t>(s));
    });
  }
  return dirty_count_;
}

std::int64_t TileView::window_block_x0() const {
  return grid::floor_div(window_.tile_i0, kBlockSide);
}
std::int64_t TileView::window_block_y0() const {
  return grid::floor_div(window_.tile_j0, kBlockSide);
}
std::int32_t TileView::window_blocks() const {
  const std::int64_t x1 = grid::floor_div(window_.tile_i0 + window_.side_tiles - 1, kBlockSide);
  const std::int64_t y1 = grid::floor_div(window_.tile_j0 + window_.side_tiles - 1, kBlockSide);
  const std::int64_t nx = x1 - window_block_x0() + 1;
  const std::int64_t ny = y1 - window_block_y0() + 1;
  return static_cast<std::int32_t>(nx > ny ? nx : ny);
}

BlockStates TileView::block(std::uint8_t layer, std::int64_t bx, std::int64_t by) const {
  if (layer == kCoverageLayer) {
    if (bx < 0 || by < 0 || bx >= cov_bx_ || by >= cov_by_) return BlockStates{};
    return cov_states_[cov_index(bx, by)];
  }
  BlockStates b{};
  const int l = layer - 1;
  if (l < 0 || l >= layers_) return b;
  for (int v = 0; v < kBlockSide; ++v) {
    for (int u = 0; u < kBlockSide; ++u) {
      const std::int64_t ti = bx * kBlockSide + u;
      const std::int64_t tj = by * kBlockSide + v;
      if (!window_.contains(ti, tj)) continue;
      put_state(b, u, v, local_[static_cast<std::size_t>(l)][tile_slot(ti, tj)]);
    }
  }
  return b;
}

bool TileView::block_nonzero(std::uint8_t layer, std::int64_t bx, std::int64_t by) const {
  const BlockStates b = block(layer, bx, by);
  for (std::uint8_t x : b) {
    if (x != 0) return true;
  }
  return false;
}

}  // namespace fg::summary
