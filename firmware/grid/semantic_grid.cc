#include "grid/semantic_grid.h"

#include <cmath>
#include <set>

namespace fg::grid {
namespace {

bool is_pow2(std::int32_t v) { return v > 0 && (v & (v - 1)) == 0; }

}  // namespace

std::size_t grid_bytes(const GridSpec& spec) {
  const auto cells =
      static_cast<std::size_t>(spec.side_cells) * static_cast<std::size_t>(spec.side_cells);
  const auto tiles = static_cast<std::size_t>(2 * spec.side_cells / kTileSide) *
                     static_cast<std::size_t>(2 * spec.side_cells / kTileSide);
  std::size_t bytes = cells * sizeof(std::uint32_t);  // patch scratch
  for (int l = 0; l < spec.layer_count; ++l) {
    bytes += cells * bytes_per_cell(spec.layers[static_cast<std::size_t>(l)].kind) + tiles;
  }
  return bytes;
}

bool validate(const GridSpec& spec, std::string& error) {
  if (!(spec.resolution_m >= 0.02 && spec.resolution_m <= 2.0)) {
    error = "grid.resolution_m = " + std::to_string(spec.resolution_m) + ": allowed 0.02 .. 2 m";
    return false;
  }
  if (!is_pow2(spec.side_cells) || spec.side_cells < 16 || spec.side_cells > kMaxWindowSide) {
    error = "grid.size_cells = " + std::to_string(spec.side_cells) +
            ": must be a power of two in 16 .. " + std::to_string(kMaxWindowSide);
    return false;
  }
  if (spec.layer_count < 1 || spec.layer_count > kMaxLayers) {
    error = "grid.layers: " + std::to_string(spec.layer_count) + " layers, allowed 1 .. " +
            std::to_string(kMaxLayers);
    return false;
  }
  std::set<std::string> names;
  for (int l = 0; l < spec.layer_count; ++l) {
    const LayerSpec& ls = spec.layers[static_cast<std::size_t>(l)];
    const std::string where = "grid.layers[" + std::to_string(l) + "]";
    if (ls.name.empty() || ls.name.size() > 23 || !names.insert(ls.name).second) {
      error = where + ".name = '" + ls.name + "': must be unique and 1 .. 23 characters";
      return false;
    }
    auto in01 = [](double v) { return v > 0.0 && v < 1.0; };
    if (!(in01(ls.clamp_min_p) && in01(ls.clamp_max_p) && ls.clamp_min_p < 0.5 &&
          ls.clamp_max_p > 0.5)) {
      error = where + " (" + ls.name +
              "): clamp_min_probability must be in (0, 0.5) and "
              "clamp_max_probability in (0.5, 1)";
      return false;
    }
    if (!(ls.free_p > 0.0 && ls.free_p < 0.5 && ls.occupied_p > 0.5 && ls.occupied_p < 1.0)) {
      error = where + " (" + ls.name +
              "): free_probability must be in (0, 0.5) and "
              "occupied_probability in (0.5, 1)";
      return false;
    }
    if (ls.occupied_p > ls.clamp_max_p || ls.free_p < ls.clamp_min_p) {
      error = where + " (" + ls.name +
              "): occupied_probability must not exceed "
              "clamp_max_probability, nor free_probability fall below clamp_min_probability "
              "(the state could never be reached)";
      return false;
    }
    if (!(ls.conflict > 0.0 && ls.conflict <= 1.0)) {
      error = where + " (" + ls.name + ").conflict_threshold: allowed (0, 1]";
      return false;
    }
  }
  const std::size_t bytes = grid_bytes(spec);
  if (bytes > kGridBudgetBytes) {
    error = "grid: " + std::to_string(spec.layer_count) + " layers of " +
            std::to_string(spec.side_cells) + "^2 cells need " + std::to_string(bytes >> 10) +
            " KiB, over the fixed budget of " + std::to_string(kGridBudgetBytes >> 10) + " KiB";
    return false;
  }
  return true;
}

SemanticGrid::SemanticGrid(const GridSpec& spec)
    : spec_(spec),
      side_(spec.side_cells),
      mask_(spec.side_cells - 1),
      tiles_side_(2 * spec.side_cells / kTileSide),
      tile_mask_(2 * spec.side_cells / kTileSide - 1) {
  lattice_.resolution_m = spec.resolution_m;
  const auto cells = static_cast<std::size_t>(side_) * static_cast<std::size_t>(side_);
  const auto tiles = static_cast<std::size_t>(tiles_side_) * static_cast<std::size_t>(tiles_side_);
  for (int l = 0; l < spec.layer_count; ++l) {
    const auto u = static_cast<std::size_t>(l);
    const LayerSpec& ls = spec.layers[u];
    Thresholds& t = thresholds_[u];
    t.clamp_lo = to_log_odds(ls.clamp_min_p);
    t.clamp_hi = to_log_odds(ls.clamp_max_p);
    t.occupied = to_log_odds(ls.occupied_p);
    t.free = to_log_odds(ls.free_p);
    t.conflict = static_cast<std::uint16_t>(std::lround(ls.conflict * kMassOne));
    t.occupied_mass2 = static_cast<std::uint32_t>(std::lround(2.0 * ls.occupied_p * kMassOne));
    t.free_mass2 = static_cast<std::uint32_t>(std::lround(2.0 * ls.free_p * kMassOne));
    if (ls.kind == LayerKind::kLogOdds) {
      logodds_[u].reset(new std::int16_t[cells]());
    } else {
      evidence_[u].reset(new EvidenceCell[cells]());
    }
    tile_dirty_[u].reset(new std::uint8_t[tiles]());
  }
  pending_.reset(new std::uint32_t[cells]());
  i0_ = -side_ / 2;
  j0_ = -side_ / 2;
  initialized_ = true;  // all cells unknown: valid, and folding them would change nothing
}

int SemanticGrid::layer_index(const std::string& name) const {
  for (int l = 0; l < spec_.layer_count; ++l) {
    if (spec_.layers[static_cast<std::size_t>(l)].name == name) return l;
  }
  return -1;
}

void SemanticGrid::set_prior(int layer, PriorSource* prior) {
  const bool log_odds_layer =
      layer >= 0 && layer < spec_.layer_count &&
      spec_.layers[static_cast<std::size_t>(layer)].kind == LayerKind::kLogOdds;
  if (log_odds_layer) priors_[static_cast<std::size_t>(layer)] = prior;  // evidence: unknown only
}

CellState SemanticGrid::log_odds_state(int layer, std::int16_t l) const {
  const Thresholds& t = thresholds_[static_cast<std::size_t>(layer)];
  if (l >= t.occupied) return CellState::kOccupied;
  if (l <= t.free) return CellState::kFree;
  return CellState::kUnknown;
}

CellState SemanticGrid::evidence_state(int layer, const EvidenceCell& c) const {
  const Thresholds& t = thresholds_[static_cast<std::size_t>(layer)];
  if (c.k >= t.conflict && c.k != 0) return CellState::kConflict;
  const std::uint32_t betp2 = 2u * c.m.o + c.m.theta();  // 2 x BetP(O) x 65535
  if (betp2 >= t.occupied_mass2) return CellState::kOccupied;
  if (betp2 <= t.free_mass2) return CellState::kFree;
  return CellState::kUnknown;
}

CellState SemanticGrid::state(int layer, std::int64_t i, std::int64_t j) const {
  const auto u = static_cast<std::size_t>(layer);
  return spec_.layers[u].kind == LayerKind::kLogOdds
             ? log_odds_state(layer, logodds_[u][slot(i, j)])
             : evidence_state(layer, evidence_[u][slot(i, j)]);
}

double SemanticGrid::probability(int layer, std::int64_t i, std::int64_t j) const {
  const auto u = static_cast<std::size_t>(layer);
  return spec_.layers[u].kind == LayerKind::kLogOdds
             ? to_probability(logodds_[u][slot(i, j)])
             : pignistic_occupied(evidence_[u][slot(i, j)].m);
}

int SemanticGrid::most_likely_layer(std::int64_t i, std::int64_t j) const {
  int best = -1;
  std::int16_t best_l = 0;
  for (int l = 0; l < spec_.layer_count; ++l) {
    const auto u = static_cast<std::size_t>(l);
    if (spec_.layers[u].kind != LayerKind::kLogOdds) continue;
    const std::int16_t v = logodds_[u][slot(i, j)];
    if (v >= thresholds_[u].occupied && (best < 0 || v > best_l)) {
      best = l;
      best_l = v;
    }
  }
  return best;
}

void SemanticGrid::write_log_odds(int layer, std::int64_t i, std::int64_t j, std::int16_t value) {
  const auto u = static_cast<std::size_t>(layer);
  std::int16_t& cell = logodds_[u][slot(i, j)];
  const CellState before = log_odds_state(layer, cell);
  const CellState after = log_odds_state(layer, value);
  cell = value;
  if (before == after) return;
  occupied_[u] += (after == CellState::kOccupied) - (before == CellState::kOccupied);
  free_[u] += (after == CellState::kFree) - (before == CellState::kFree);
  tile_dirty_[u][tile_slot(floor_div(i, kTileSide), floor_div(j, kTileSide))] = 1;
}

void SemanticGrid::write_evidence(int layer, std::int64_t i, std::int64_t j,
                                  const EvidenceCell& value) {
  const auto u = static_cast<std::size_t>(layer);
  EvidenceCell& cell = evidence_[u][slot(i, j)];
  const CellState before = evidence_state(layer, cell);
  const CellState after = evidence_state(layer, value);
  cell = value;
  if (before == after) return;
  occupied_[u] += (after == CellState::kOccupied) - (before == CellState::kOccupied);
  free_[u] += (after == CellState::kFree) - (before == CellState::kFree);
  tile_dirty_[u][tile_slot(floor_div(i, kTileSide), floor_div(j, kTileSide))] = 1;
}

void SemanticGrid::fold_cell(std::int64_t i, std::int64_t j) {
  for (int l = 0; l < spec_.layer_count; ++l) {
    const auto u = static_cast<std::size_t>(l);
    if (priors_[u] != nullptr) priors_[u]->fold(i, j, logodds_[u][slot(i, j)]);
  }
}

void SemanticGrid::enter_cell(std::int64_t i, std::int64_t j, std::int64_t li, std::int64_t lj) {
  if (initialized_) fold_cell(li, lj);
  for (int l = 0; l < spec_.layer_count; ++l) {
    const auto u = static_cast<std::size_t>(l);
    if (spec_.layers[u].kind == LayerKind::kLogOdds) {
      write_log_odds(l, i, j, priors_[u] != nullptr ? priors_[u]->prior_log_odds(i, j) : 0);
    } else {
      write_evidence(l, i, j, EvidenceCell{});
    }
    tile_dirty_[u][tile_slot(floor_div(i, kTileSide), floor_div(j, kTileSide))] = 1;
  }
}

void SemanticGrid::reinitialize() {
  if (initialized_) {  // hand the whole window over before it is rewritten
    for (std::int64_t j = j0_; j < j0_ + side_; ++j) {
      for (std::int64_t i = i0_; i < i0_ + side_; ++i) fold_cell(i, j);
    }
  }
  initialized_ = false;  // the slots now hold nothing worth folding
  for (std::int64_t j = j0_; j < j0_ + side_; ++j) {
    for (std::int64_t i = i0_; i < i0_ + side_; ++i) enter_cell(i, j, i, j);
  }
  initialized_ = true;
}

std::int64_t SemanticGrid::recenter(double x_m, double y_m) {
  const auto ci = static_cast<std::int64_t>(std::floor(x_m / lattice_.resolution_m));
  const auto cj = static_cast<std::int64_t>(std::floor(y_m / lattice_.resolution_m));
  const std::int64_t new_i0 = ci - side_ / 2;
  const std::int64_t new_j0 = cj - side_ / 2;
  const std::int64_t di = new_i0 - i0_;
  const std::int64_t dj = new_j0 - j0_;
  if (di == 0 && dj == 0) return 0;
  if (di >= side_ || -di >= side_ || dj >= side_ || -dj >= side_) {
    if (initialized_) {
      for (std::int64_t j = j0_; j < j0_ + side_; ++j) {
        for (std::int64_t i = i0_; i < i0_ + side_; ++i) fold_cell(i, j);
      }
    }
    i0_ = new_i0;
    j0_ = new_j0;
    initialized_ = false;
    reinitialize();
    return static_cast<std::int64_t>(side_) * side_;
  }
  // Every cell of the new window that was not in the old one enters exactly once, in the slot
  // of the old cell a window side away in x and/or y (the one that leaves): first the entering
  // columns over the rows both windows share, then the entering rows over all new columns.
  const std::int64_t ncols = di > 0 ? di : -di;
  const std::int64_t nrows = dj > 0 ? dj : -dj;
  const std::int64_t col0 = di > 0 ? i0_ + side_ : new_i0;  // entering columns [col0, +ncols)
  const std::int64_t row0 = dj > 0 ? j0_ + side_ : new_j0;  // entering rows [row0, +nrows)
  const std::int64_t col_shift = di > 0 ? -side_ : side_;
  const std::int64_t row_shift = dj > 0 ? -side_ : side_;
  const std::int64_t shared_j0 = dj > 0 ? new_j0 : j0_;  // rows in both windows
  const std::int64_t shared_j1 = dj > 0 ? j0_ + side_ : new_j0 + side_;
  for (std::int64_t c = col0; c < col0 + ncols; ++c) {
    for (std::int64_t j = shared_j0; j < shared_j1; ++j) enter_cell(c, j, c + col_shift, j);
  }
  for (std::int64_t r = row0; r < row0 + nrows; ++r) {
    for (std::int64_t i = new_i0; i < new_i0 + side_; ++i) {
      const bool new_column = i >= col0 && i < col0 + ncols;
      enter_cell(i, r, new_column ? i + col_shift : i, r + row_shift);
    }
  }
  i0_ = new_i0;
  j0_ = new_j0;
  return ncols * (shared_j1 - shared_j0) + nrows * side_;
}

FuseResult SemanticGrid::fuse(const IsmPatch& patch) {
  FuseResult r;
  const int layer = patch.layer();
  if (layer >= spec_.layer_count) {  // a patch for a layer this grid does not have
    r.outside = patch.size();
    fuse_outside_.inc(r.outside);
    return r;
  }
  const auto u = static_cast<std::size_t>(layer);
  const bool log_odds = spec_.layers[u].kind == LayerKind::kLogOdds;
  const std::uint32_t n = patch.size();
  const Thresholds& t = thresholds_[u];
  auto apply = [&](const IsmPatch::Entry& e) {
    ++r.applied;
    if (log_odds) {
      const std::int16_t l = logodds_[u][slot(e.i, e.j)];
      write_log_odds(layer, e.i, e.j,
                     fuse_log_odds(l, table_[static_cast<ProbU8>(e.a)], t.clamp_lo, t.clamp_hi));
    } else {
      EvidenceCell c = evidence_[u][slot(e.i, e.j)];
      combine_into(c, Mass{e.a, e.b});
      write_evidence(layer, e.i, e.j, c);
    }
  };
  if (patch.distinct_cells()) {  // the producer promised one entry per cell: one pass
    for (std::uint32_t k = 0; k < n; ++k) {
      const IsmPatch::Entry& e = patch[k];
      if (contains(e.i, e.j)) {
        apply(e);
      } else {
        ++r.outside;
      }
    }
    if (r.outside != 0) fuse_outside_.inc(r.outside);
    return r;
  }
  // Pass 1: per cell, the most informative entry (ties: the larger value), order-independent.
  auto informativeness = [log_odds](const IsmPatch::Entry& e) -> std::uint32_t {
    if (log_odds) return e.a >= kProbUnknown ? e.a - kProbUnknown : kProbUnknown - e.a;
    return static_cast<std::uint32_t>(e.a) + e.b;  // 1 - m(Theta)
  };
  for (std::uint32_t k = 0; k < n; ++k) {
    const IsmPatch::Entry& e = patch[k];
    if (!contains(e.i, e.j)) {
      ++r.outside;
      continue;
    }
    std::uint32_t& best = pending_[slot(e.i, e.j)];
    if (best == 0) {
      best = k + 1;
      continue;
    }
    ++r.duplicates;
    const IsmPatch::Entry& b = patch[best - 1];
    const std::uint32_t ie = informativeness(e), ib = informativeness(b);
    if (ie > ib || (ie == ib && (e.a > b.a || (e.a == b.a && e.b > b.b)))) best = k + 1;
  }
  // Pass 2: apply each cell's chosen entry once and clear the scratch.
  for (std::uint32_t k = 0; k < n; ++k) {
    const IsmPatch::Entry& e = patch[k];
    if (!contains(e.i, e.j)) continue;
    std::uint32_t& best = pending_[slot(e.i, e.j)];
    if (best != k + 1) continue;
    best = 0;
    apply(e);
  }
  if (r.outside != 0) fuse_outside_.inc(r.outside);
  return r;
}

CellState SemanticGrid::tile_state(int layer, std::int64_t ti, std::int64_t tj) const {
  int free = 0, counted = 0;
  bool conflict = false;
  for (std::int64_t j = tj * kTileSide; j < (tj + 1) * kTileSide; ++j) {
    for (std::int64_t i = ti * kTileSide; i < (ti + 1) * kTileSide; ++i) {
      if (!contains(i, j)) continue;
      ++counted;
      const CellState s = state(layer, i, j);
      if (s == CellState::kOccupied) return CellState::kOccupied;
      conflict = conflict || s == CellState::kConflict;
      free += s == CellState::kFree;
    }
  }
  if (conflict) return CellState::kConflict;
  return 2 * free > counted ? CellState::kFree : CellState::kUnknown;
}

}  // namespace fg::grid
