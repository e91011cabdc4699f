// Glue between the coverage store and the live grid::CoverageMap: the store's geometry from the
// map's, loading a restored map, the change sink the cycle feeds, and the resync reader.
#pragma once

#include <cstdint>
#include <string>

#include "grid/coverage_map.h"
#include "io/coverage_store.h"

namespace fg::io {

/// A store configuration with the geometry of `map` (other fields default). Start-up only
/// (allocates the directory string).
CoverageStore::Config store_config_for(const grid::CoverageMap::Config& map, std::string state_dir);

/// Loads the restored cells (between restore() and start()) into the live map. Linear in the
/// map size, no allocation. False if the geometries differ.
inline bool load_map(grid::CoverageMap& map, const CoverageStore& store) {
  return map.load_passes(store.cells(), store.cell_count());
}

/// Hands every pass-count change of the live map to the store: attach it with
/// CoverageMap::set_change_sink. Constant time, lock-free, no allocation (record_change).
class StoreChangeSink final : public grid::CoverageChangeSink {
 public:
  explicit StoreChangeSink(CoverageStore& store) : store_(store) {}
  void on_pass_change(std::uint32_t index, std::uint8_t passes) override {
    store_.record_change(index, passes);
  }

 private:
  CoverageStore& store_;
};

/// Per-cycle resync reader for CoverageStore::resync_step(): store.resync_step(cell_reader(map)).
/// Constant time per cell read, no allocation.
inline auto cell_reader(const grid::CoverageMap& map) {
  return [&map](std::int64_t i, std::int64_t j) { return map.passes(i, j); };
}

}  // namespace fg::io
