// The local grid as the map stage writes it: the patches the ISMs fill (one per layer, shared
// by the sensor channels, whose steps run one after the other and each fuse what they fill), the
// count of patches fused per layer (FG_LayerStats) and of the cells full patches refused
// (FG_LayerRefused, DTC 520212). Patches are allocated at start-up; fusing allocates nothing.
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
    const grid::FuseResult r = grid_.fuse(patch);
    count(patch.layer());
    const auto l = static_cast<std::size_t>(patch.layer());
    const std::uint32_t lost = patch.overflows() + r.wrong_kind;  // since the patch's reset
    if (lost != 0) {
      const std::uint32_t sum = refused_cells_[l] + lost;
      refused_cells_[l] = sum < lost ? ~0u : sum;  // saturates
      ++patches_refused_[l];
      ++refusals_;
    }
  }
  /// Counts a patch of `layer` fused elsewhere (the footprint sweeps the grid itself).
  void count(int layer) { ++fused_[static_cast<std::size_t>(layer)]; }  // wraps, as on the bus
  std::uint16_t fused(int layer) const { return fused_[static_cast<std::size_t>(layer)]; }
  /// Cells of `layer` that ISMs produced and a full patch refused, since start (saturates).
  std::uint32_t refused_cells(int layer) const {
    return refused_cells_[static_cast<std::size_t>(layer)];
  }
  /// Patches of `layer` that lost cells, since start.
  std::uint32_t patches_refused(int layer) const {
    return patches_refused_[static_cast<std::size_t>(layer)];
  }
  /// Patches of any layer that lost cells (the DM1 watches it grow).
  std::uint32_t refusals() const { return refusals_; }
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
  std::array<std::uint32_t, grid::kMaxLayers> refused_cells_{};
  std::array<std::uint32_t, grid::kMaxLayers> patches_refused_{};
  std::uint32_t refusals_ = 0;
};

}  // namespace fg::app
