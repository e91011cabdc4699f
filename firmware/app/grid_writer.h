// The local grid as the map stage writes it: the patches the ISMs fill (one per layer, shared
// by the sensor channels, which run one after the other) and the count of patches fused per
// layer (FG_LayerStats). Patches are allocated at start-up; fusing allocates nothing.
#pragma once

#include <array>
#include <cstdint>
#include <memory>

#include "grid/semantic_grid.h"
#include "ism/patch_set.h"

namespace fg::app {

class GridWriter {
 public:
  explicit GridWriter(grid::SemanticGrid& grid) : grid_(grid) {}

  grid::SemanticGrid& grid() { return grid_; }
  /// The patch of `layer`, allocated on first use. Start-up only.
  grid::IsmPatch* patch_for(int layer) {
    auto& p = patches_[static_cast<std::size_t>(layer)];
    if (!p) p = std::make_unique<grid::IsmPatch>();
    return p.get();
  }
  void fuse(const grid::IsmPatch& patch) {
    grid_.fuse(patch);
    count(patch.layer());
  }
  /// Counts a patch of `layer` fused elsewhere (the footprint sweeps the grid itself).
  void count(int layer) { ++fused_[static_cast<std::size_t>(layer)]; }  // wraps, as on the bus
  std::uint16_t fused(int layer) const { return fused_[static_cast<std::size_t>(layer)]; }
  /// Resets the patches of `set` (`distinct_cells`: each cell is written once per patch),
  /// fills them with `insert(set)` and fuses them.
  template <typename Insert>
  void fuse_set(const ism::PatchSet& set, bool distinct_cells, Insert&& insert) {
    for (std::size_t l = 0; l < set.size(); ++l) {
      if (set[l] != nullptr) set[l]->reset(static_cast<std::uint8_t>(l), distinct_cells);
    }
    insert(set);
    for (const grid::IsmPatch* patch : set) {
      if (patch != nullptr) fuse(*patch);
    }
  }

 private:
  grid::SemanticGrid& grid_;
  std::array<std::unique_ptr<grid::IsmPatch>, grid::kMaxLayers> patches_{};
  std::array<std::uint16_t, grid::kMaxLayers> fused_{};
};

}  // namespace fg::app
