// The patches a sensor ISM writes one measurement into, one per grid layer.
#pragma once

#include <array>

#include "grid/ism_patch.h"
#include "grid/semantic_grid.h"

namespace fg::ism {

/// The caller-owned patches of one measurement, indexed by grid layer; nullptr = layer not
/// written. Protocol per measurement: reset(layer) every patch, insert(), then
/// SemanticGrid::fuse each patch.
using PatchSet = std::array<grid::IsmPatch*, grid::kMaxLayers>;

}  // namespace fg::ism
