#include "io/coverage_link.h"

#include <utility>

namespace fg::io {

CoverageStore::Config store_config_for(const grid::CoverageMap::Config& map,
                                       std::string state_dir) {
  CoverageStore::Config c;
  c.state_dir = std::move(state_dir);
  c.resolution_m = map.resolution_m;
  c.width_cells = map.width_cells;
  c.height_cells = map.height_cells;
  return c;
}

}  // namespace fg::io
