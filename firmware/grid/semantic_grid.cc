#include "grid/semantic_grid.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <set>

#if defined(__SSE2__)
#include <emmintrin.h>
#elif defined(__ARM_NEON)
#include <arm_neon.h>
#else
#error "the run kernels need SSE2 or NEON"
#endif

namespace fg::grid {
namespace {

bool is_pow2(std::int32_t v) { return v > 0 && (v & (v - 1)) == 0; }

// One tile row: 8 int16 cells in one 128-bit vector (SSE2 on x86-64, NEON on aarch64; GCC and
// Clang vector extensions, so both compilers and both targets get the same code). Comparisons
// give -1 / 0 per lane.
using V8 = std::int16_t __attribute__((vector_size(16)));
static_assert(kTileSide == 8, "the run kernels handle one tile row per vector");

V8 load8(const std::int16_t* p) {
  V8 v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
void store8(std::int16_t* p, V8 v) { std::memcpy(p, &v, sizeof v); }
V8 splat8(std::int16_t x) { return V8{x, x, x, x, x, x, x, x}; }
V8 clamp8(V8 v, V8 lo, V8 hi) {  // one pmaxsw + pminsw (SSE2) / smax + smin (NEON)
  v = v < lo ? lo : v;
  return v > hi ? hi : v;
}
bool any8(V8 v) {  // in registers: a round trip through memory would stall the store
  using U2 = std::uint64_t __attribute__((vector_size(16)));
  const U2 w = __builtin_bit_cast(U2, v);
  return (w[0] | w[1]) != 0;
}
// Narrows a and b to int8 with saturation, a in bytes 0..7 and b in 8..15 (packsswb / sqxtn):
// a lane that was nonzero stays nonzero in its byte.
V8 pack8(V8 a, V8 b) {
#if defined(__SSE2__)
  return __builtin_bit_cast(
      V8, _mm_packs_epi16(__builtin_bit_cast(__m128i, a), __builtin_bit_cast(__m128i, b)));
#else
  return __builtin_bit_cast(V8, vcombine_s8(vqmovn_s16(__builtin_bit_cast(int16x8_t, a)),
                                            vqmovn_s16(__builtin_bit_cast(int16x8_t, b))));
#endif
}
// An empty asm that keeps v in a vector register at this point. After each tile row's count
// update it stops GCC's reassociation from summing the 8 rows' changes at the end of a block,
// which kept them all live and spilled them (~30 extra moves per block on x86-64).
void keep(V8& v) {
#if defined(__SSE2__)
  asm("" : "+x"(v));
#else
  asm("" : "+w"(v));
#endif
}
// The tile flags of 8 tile rows: `r` holds row k's changes in lane k, packed from the rows'
// change vectors by three levels of pack8 (rows 2m and 2m + 1, then pairs, then quads; a lane
// stays nonzero exactly if one of its sources was). Returns byte k = 1 if lane k is nonzero:
// 7 + 4 vector ops for 8 tile rows, instead of a vector-to-scalar test and a byte store each.
std::uint64_t flags8(V8 r) {
  const V8 f = (r != 0) & 1;
  using U2 = std::uint64_t __attribute__((vector_size(16)));
  return __builtin_bit_cast(U2, pack8(f, f))[0];
}
// floor(v / kTileSide) by an arithmetic shift (GCC and Clang; C++20 defines it): floor_div
// branches on the sign, which a room around the origin mispredicts.
constexpr std::int64_t tile_of(std::int64_t v) { return v >> 3; }
static_assert(tile_of(-1) == -1 && tile_of(-8) == -1 && tile_of(-9) == -2 && tile_of(8) == 1);

// Lane masks by two unaligned loads: lanes k >= a from kLaneMask + 8 - a, lanes k < b from
// kLaneMask + 16 - b (a, b in 0 .. 8).
constexpr std::int16_t kLaneMask[24] = {0,  0,  0,  0,  0, 0, 0, 0, -1, -1, -1, -1,
                                        -1, -1, -1, -1, 0, 0, 0, 0, 0,  0,  0,  0};
int sum8(V8 v) {
  int s = 0;
  for (int k = 0; k < 8; ++k) s += v[k];
  return s;
}

}  // namespace

std::size_t grid_bytes(const GridSpec& spec) {
  const auto cells =
      static_cast<std::size_t>(spec.side_cells) * static_cast<std::size_t>(spec.side_cells);
  const auto tiles = static_cast<std::size_t>(2 * spec.side_cells / kTileSide) *
                     static_cast<std::size_t>(2 * spec.side_cells / kTileSide);
  std::size_t bytes = cells * sizeof(std::uint32_t) +  // patch scratch
                      static_cast<std::size_t>(spec.side_cells) * sizeof(std::int16_t);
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
  run_scratch_.reset(new std::int16_t[static_cast<std::size_t>(side_)]());
  mass_scratch_.reset(new Mass[static_cast<std::size_t>(side_)]());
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
  if (layer >= 0 && layer < spec_.layer_count) priors_[static_cast<std::size_t>(layer)] = prior;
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

void SemanticGrid::add_log_odds(int layer, std::int64_t i, std::int64_t j, std::int16_t delta) {
  if (!contains(i, j)) return;
  const Thresholds& t = thresholds_[static_cast<std::size_t>(layer)];
  const int v = logodds_[static_cast<std::size_t>(layer)][slot(i, j)] + delta;
  write_log_odds(
      layer, i, j,
      static_cast<std::int16_t>(v < t.clamp_lo ? t.clamp_lo : (v > t.clamp_hi ? t.clamp_hi : v)));
}

void SemanticGrid::set_log_odds(int layer, std::int64_t i, std::int64_t j, std::int16_t value) {
  if (!contains(i, j)) return;
  const Thresholds& t = thresholds_[static_cast<std::size_t>(layer)];
  write_log_odds(layer, i, j, std::clamp(value, t.clamp_lo, t.clamp_hi));
}

void SemanticGrid::set_evidence(int layer, std::int64_t i, std::int64_t j, const Mass& m) {
  if (contains(i, j)) write_evidence(layer, i, j, EvidenceCell{m, 0});
}

void SemanticGrid::combine_evidence(int layer, std::int64_t i, std::int64_t j, const Mass& m) {
  if (!contains(i, j)) return;
  EvidenceCell c = evidence_[static_cast<std::size_t>(layer)][slot(i, j)];
  combine_into(c, m);
  write_evidence(layer, i, j, c);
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

struct SemanticGrid::RunCounts {
  V8 occupied{}, free{};  ///< per lane: new - old counts
  std::uint32_t ops = 0;  ///< vector ops since the last flush (a lane moves by <= 1 per op)
};

void SemanticGrid::flush_counts(int layer, RunCounts& c) {
  occupied_[static_cast<std::size_t>(layer)] += sum8(c.occupied);
  free_[static_cast<std::size_t>(layer)] += sum8(c.free);
  c = RunCounts{};
}

template <SemanticGrid::RunOp op>
void SemanticGrid::update_run(int layer, std::int64_t i, std::int64_t j, std::uint32_t n,
                              std::int16_t value, const std::int16_t* values, RunCounts& counts) {
  // The lanes count in int16: flush before a run could carry one past 32767.
  if (counts.ops > 32767u - (n / kTileSide + 2)) flush_counts(layer, counts);
  counts.ops += n / kTileSide + 2;
  constexpr bool kSet = op == RunOp::kSetConst || op == RunOp::kSetCells;
  constexpr bool kPerCell = op == RunOp::kAddCells || op == RunOp::kSetCells;
  const auto u = static_cast<std::size_t>(layer);
  const Thresholds& t = thresholds_[u];
  std::int16_t* row = logodds_[u].get() + (j & mask_) * side_;
  std::uint8_t* tiles = tile_dirty_[u].get() + (tile_of(j) & tile_mask_) * tiles_side_;
  if (n < kTileSide) {  // a few cells (an entering column, a short span): no vector set-up
    for (std::uint32_t k = 0; k < n; ++k) {
      const std::int64_t wi = i + k;
      std::int16_t& cell = row[wi & mask_];
      const std::int16_t v = kPerCell ? values[k] : value;
      const std::int16_t nv = kSet ? std::min(std::max(v, t.clamp_lo), t.clamp_hi)
                                   : fuse_log_odds(cell, v, t.clamp_lo, t.clamp_hi);
      const CellState before = log_odds_state(layer, cell), after = log_odds_state(layer, nv);
      cell = nv;
      occupied_[u] += (after == CellState::kOccupied) - (before == CellState::kOccupied);
      free_[u] += (after == CellState::kFree) - (before == CellState::kFree);
      tiles[tile_of(wi) & tile_mask_] |= static_cast<std::uint8_t>(kSet || before != after);
    }
    return;
  }
  const V8 lo = splat8(t.clamp_lo), hi = splat8(t.clamp_hi);
  // l >= occupied as l > occupied - 1, l <= free as !(l > free): each state test is one compare
  // against a constant, and !(o > free) - !(nv > free) = (nv > free) - (o > free).
  const V8 occ_m1 = splat8(static_cast<std::int16_t>(t.occupied - 1));
  const V8 free_v = splat8(t.free);
  const V8 one = splat8(value);
  // Locals, not members: the byte stores to the tile flags may alias anything, which made the
  // compiler reload them from `counts` and `this` in every tile row.
  V8 d_occ = counts.occupied, d_free = counts.free;
  const std::int64_t tile_mask = tile_mask_, mask = mask_;
  const std::int32_t tiles_side = tiles_side_;
  // One tile row of 8 cells; `in` marks the lanes of the run (all of them but at its ends).
  // Returns the lanes' state changes, nonzero where a lane changed state. A stored value is
  // within the clamps (priors are clamped as they enter) and an increment within the table's
  // +-5.7 k: the int16 sum cannot overflow.
  auto tile_row = [&](std::int16_t* cell, V8 v, V8 in, bool whole) {
    const V8 o = load8(cell);
    V8 nv = kSet ? clamp8(v, lo, hi) : clamp8(o + v, lo, hi);
    if (!whole) nv = in ? nv : o;
    store8(cell, nv);
    const V8 occ_change = (o > occ_m1) - (nv > occ_m1);  // -1, 0, +1 a lane
    const V8 free_change = (nv > free_v) - (o > free_v);
    d_occ += occ_change;
    d_free += free_change;
    keep(d_occ);
    keep(d_free);
    return occ_change | free_change;
  };
  const V8 lanes{0, 1, 2, 3, 4, 5, 6, 7};
  std::uint32_t k = 0;
  while (k < n) {
    const std::int64_t wi = i + k;
    const std::int64_t tile = tile_of(wi);
    const auto lane0 = static_cast<std::uint32_t>(wi - tile * kTileSide);
    const std::uint32_t m = std::min(kTileSide - lane0, n - k);  // run cells in this tile row
    std::int16_t* cell = row + ((tile * kTileSide) & mask);      // a tile row never wraps
    if (m == kTileSide) {
      // Whole tile rows, until the storage row wraps (at most once per run): 8 at a time where
      // their flags are contiguous (the tile ring does not wrap among them), else one by one.
      const auto to_wrap = static_cast<std::uint32_t>(side_ - ((tile * kTileSide) & mask));
      std::uint32_t whole = std::min(n - k, to_wrap) / kTileSide;
      std::int64_t ti = tile;
      while (whole != 0) {
        std::uint8_t* flags = tiles + (ti & tile_mask);
        if (whole >= 8 && (ti & tile_mask) + 8 <= tiles_side) {
          // Changes packed pair by pair as they come, so that few vectors are live (x86-64
          // has 16 registers, the constants and counts take 7).
          V8 p[4];
#pragma GCC unroll 4
          for (std::uint32_t b = 0; b < 4; ++b) {
            const std::uint32_t o = 2 * b * kTileSide, o1 = o + kTileSide;
            const V8 c0 = tile_row(cell + o, kPerCell ? load8(values + k + o) : one, one, true);
            const V8 c1 = tile_row(cell + o1, kPerCell ? load8(values + k + o1) : one, one, true);
            p[b] = pack8(c0, c1);
          }
          std::uint64_t f;
          std::memcpy(&f, flags, sizeof f);
          f |= kSet ? 0x0101010101010101u : flags8(pack8(pack8(p[0], p[1]), pack8(p[2], p[3])));
          std::memcpy(flags, &f, sizeof f);
          cell += 8 * kTileSide;
          ti += 8;
          k += 8 * kTileSide;
          whole -= 8;
          continue;
        }
        const V8 c = tile_row(cell, kPerCell ? load8(values + k) : one, one, true);
        *flags |= static_cast<std::uint8_t>(kSet || any8(c));
        cell += kTileSide;
        ++ti;
        k += kTileSide;
        --whole;
      }
      continue;
    }
    const V8 in = (lanes >= splat8(static_cast<std::int16_t>(lane0))) &
                  (lanes < splat8(static_cast<std::int16_t>(lane0 + m)));
    V8 v = one;
    if (kPerCell) {  // only the run's own values: the lanes beyond may be outside `values`
      v = V8{};
      for (std::uint32_t c = 0; c < m; ++c) v[lane0 + c] = values[k + c];
    }
    const V8 c = tile_row(cell, v, in, false);
    tiles[tile & tile_mask] |= static_cast<std::uint8_t>(kSet || any8(c));
    k += m;
  }
  counts.occupied = d_occ;
  counts.free = d_free;
}

void SemanticGrid::enter_runs(std::int64_t i, std::uint32_t n, std::int64_t j_begin,
                              std::int64_t j_end, std::int64_t li, std::int64_t dj) {
  enter_runs(i, n, j_begin, j_end, li, dj, 0, spec_.layer_count, initialized_);
}

void SemanticGrid::enter_runs(std::int64_t i, std::uint32_t n, std::int64_t j_begin,
                              std::int64_t j_end, std::int64_t li, std::int64_t dj,
                              int layer_begin, int layer_end, bool fold) {
  // Layer by layer, then row by row: the per-layer set-up (thresholds, counts) once per block,
  // which is what makes an entering column (n = 1 in each of `side` rows) cheap.
  for (int l = layer_begin; l < layer_end; ++l) {
    const auto u = static_cast<std::size_t>(l);
    PriorSource* prior = priors_[u];
    if (spec_.layers[u].kind == LayerKind::kLogOdds) {
      RunCounts counts;
      if (prior == nullptr) {
        for (std::int64_t j = j_begin; j < j_end; ++j) {
          update_run<RunOp::kSetConst>(l, i, j, n, 0, nullptr, counts);
        }
        flush_counts(l, counts);
        continue;
      }
      for (std::int64_t j = j_begin; j < j_end; ++j) {
        const std::int64_t lj = j + dj;
        // Per storage piece (a run wraps the storage row at most once): the leavers' values are
        // contiguous there, and the priors are fetched into the scratch row.
        std::uint32_t k = 0;
        while (k < n) {
          const std::int64_t wi = i + k;
          const std::uint32_t piece =
              std::min(n - k, static_cast<std::uint32_t>(side_ - (wi & mask_)));
          if (fold) prior->fold_row(li + k, lj, piece, &logodds_[u][slot(wi, j)]);
          prior->prior_row(wi, j, piece, run_scratch_.get());
          update_run<RunOp::kSetCells>(l, wi, j, piece, 0, run_scratch_.get(), counts);
          k += piece;
        }
      }
      flush_counts(l, counts);
      continue;
    }
    if (prior != nullptr) {
      // Evidence with a prior: the leavers are handed over, the newcomers take the prior's
      // masses (no conflict yet); counts and tile flags per cell. O(n x rows).
      for (std::int64_t j = j_begin; j < j_end; ++j) {
        EvidenceCell* row = evidence_[u].get() + (j & mask_) * side_;
        for (std::uint32_t k = 0; k < n;) {
          const std::int64_t wi = i + k;
          const std::uint32_t piece =
              std::min(n - k, static_cast<std::uint32_t>(side_ - (wi & mask_)));
          if (fold) prior->fold_mass_row(li + k, j + dj, piece, row + (wi & mask_));
          prior->prior_mass_row(wi, j, piece, mass_scratch_.get());
          for (std::uint32_t c = 0; c < piece; ++c) {
            const std::int64_t ci = wi + static_cast<std::int64_t>(c);
            write_evidence(l, ci, j, EvidenceCell{mass_scratch_[c], 0});
            tile_dirty_[u][tile_slot(floor_div(ci, kTileSide), floor_div(j, kTileSide))] = 1;
          }
          k += piece;
        }
      }
      continue;
    }
    // Evidence layers without a prior enter vacuous (unknown, all bytes 0); their leavers are
    // only counted out: per storage piece a branch-free count, a clear, and the tile flags per
    // tile.
    const Thresholds& t = thresholds_[u];
    std::int64_t occupied = 0, free = 0;
    for (std::int64_t j = j_begin; j < j_end; ++j) {
      EvidenceCell* row = evidence_[u].get() + (j & mask_) * side_;
      std::uint8_t* tiles =
          tile_dirty_[u].get() + (floor_div(j, kTileSide) & tile_mask_) * tiles_side_;
      for (std::uint32_t k = 0; k < n;) {
        const std::int64_t wi = i + k;
        const std::uint32_t piece =
            std::min(n - k, static_cast<std::uint32_t>(side_ - (wi & mask_)));
        EvidenceCell* cells = row + (wi & mask_);
        for (std::uint32_t c = 0; c < piece; ++c) {
          const EvidenceCell& e = cells[c];
          const bool conflict = e.k >= t.conflict && e.k != 0;
          const std::uint32_t betp2 = kMassOne + e.m.o - e.m.f;  // 2 o + theta (evidence_state)
          occupied += !conflict && betp2 >= t.occupied_mass2;
          free += !conflict && betp2 <= t.free_mass2;
        }
        std::memset(static_cast<void*>(cells), 0, piece * sizeof(EvidenceCell));
        const std::int64_t last_tile = floor_div(wi + piece - 1, kTileSide);
        for (std::int64_t tile = floor_div(wi, kTileSide); tile <= last_tile; ++tile) {
          tiles[tile & tile_mask_] = 1;
        }
        k += piece;
      }
    }
    occupied_[u] -= occupied;
    free_[u] -= free;
  }
}

void SemanticGrid::reinitialize() {
  // Each slot is handed over (if it held a real cell) before it is rewritten.
  enter_runs(i0_, static_cast<std::uint32_t>(side_), j0_, j0_ + side_, i0_, 0);
  initialized_ = true;
}

void SemanticGrid::reenter_layer(int layer) {
  enter_runs(i0_, static_cast<std::uint32_t>(side_), j0_, j0_ + side_, i0_, 0, layer, layer + 1,
             false);
}

std::int64_t SemanticGrid::recenter(double x_m, double y_m) {
  const auto ci = static_cast<std::int64_t>(std::floor(x_m / lattice_.resolution_m));
  const auto cj = static_cast<std::int64_t>(std::floor(y_m / lattice_.resolution_m));
  const std::int64_t new_i0 = ci - side_ / 2;
  const std::int64_t new_j0 = cj - side_ / 2;
  const std::int64_t di = new_i0 - i0_;
  const std::int64_t dj = new_j0 - j0_;
  if (di == 0 && dj == 0) return 0;
  const auto side = static_cast<std::uint32_t>(side_);
  if (di >= side_ || -di >= side_ || dj >= side_ || -dj >= side_) {
    // A jump: hand the whole old window over, then every slot takes a new cell.
    for (std::int64_t j = j0_; j < j0_ + side_; ++j) {
      for (int l = 0; l < spec_.layer_count; ++l) {
        const auto u = static_cast<std::size_t>(l);
        if (priors_[u] == nullptr || !initialized_) continue;
        for (std::uint32_t k = 0; k < side;) {
          const std::int64_t wi = i0_ + k;
          const std::uint32_t piece =
              std::min(side - k, static_cast<std::uint32_t>(side_ - (wi & mask_)));
          if (spec_.layers[u].kind == LayerKind::kLogOdds) {
            priors_[u]->fold_row(wi, j, piece, &logodds_[u][slot(wi, j)]);
          } else {
            priors_[u]->fold_mass_row(wi, j, piece, &evidence_[u][slot(wi, j)]);
          }
          k += piece;
        }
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
  const auto ncols = static_cast<std::uint32_t>(di > 0 ? di : -di);
  const std::int64_t nrows = dj > 0 ? dj : -dj;
  const std::int64_t col0 = di > 0 ? i0_ + side_ : new_i0;  // entering columns [col0, +ncols)
  const std::int64_t row0 = dj > 0 ? j0_ + side_ : new_j0;  // entering rows [row0, +nrows)
  const std::int64_t col_shift = di > 0 ? -side_ : side_;
  const std::int64_t row_shift = dj > 0 ? -side_ : side_;
  const std::int64_t shared_j0 = dj > 0 ? new_j0 : j0_;  // rows in both windows
  const std::int64_t shared_j1 = dj > 0 ? j0_ + side_ : new_j0 + side_;
  // The new columns that are not entering ones: [rest0, rest0 + side - ncols).
  const std::int64_t rest0 = di > 0 ? new_i0 : new_i0 + ncols;
  if (ncols != 0) enter_runs(col0, ncols, shared_j0, shared_j1, col0 + col_shift, 0);
  if (nrows != 0) {
    if (ncols != 0) enter_runs(col0, ncols, row0, row0 + nrows, col0 + col_shift, row_shift);
    if (ncols < side) enter_runs(rest0, side - ncols, row0, row0 + nrows, rest0, row_shift);
  }
  i0_ = new_i0;
  j0_ = new_j0;
  flag_trailing_tiles(di, dj);
  return ncols * (shared_j1 - shared_j0) + nrows * side_;
}

void SemanticGrid::flag_trailing_tiles(std::int64_t di, std::int64_t dj) {
  // The entering cells flagged their own tiles. A tile the new window's trailing edge cuts
  // lost cells to the move and stays in the window: tile_state counts only the cells inside,
  // so its state may have changed too (a processed row leaving it, say). Flag that tile column
  // and row: O(window tiles x layers), about 65 flags a layer at 512 cells.
  constexpr std::int64_t kInTile = kTileSide - 1;
  const std::int64_t ti0 = floor_div(i0_, kTileSide), ti1 = floor_div(i0_ + side_ - 1, kTileSide);
  const std::int64_t tj0 = floor_div(j0_, kTileSide), tj1 = floor_div(j0_ + side_ - 1, kTileSide);
  // Moving +x the first column is the edge, moving -x the last; it cuts a tile unless it is
  // the tile's first (last) column.
  const bool cut_x = di > 0 ? (i0_ & kInTile) != 0 : di < 0 && ((i0_ + side_) & kInTile) != 0;
  const bool cut_y = dj > 0 ? (j0_ & kInTile) != 0 : dj < 0 && ((j0_ + side_) & kInTile) != 0;
  const std::int64_t ti = di > 0 ? ti0 : ti1;
  const std::int64_t tj = dj > 0 ? tj0 : tj1;
  for (int l = 0; l < spec_.layer_count; ++l) {
    std::uint8_t* dirty = tile_dirty_[static_cast<std::size_t>(l)].get();
    if (cut_x) {
      for (std::int64_t t = tj0; t <= tj1; ++t) dirty[tile_slot(ti, t)] = 1;
    }
    if (cut_y) {
      for (std::int64_t t = ti0; t <= ti1; ++t) dirty[tile_slot(t, tj)] = 1;
    }
  }
}

bool SemanticGrid::clip_run(std::int64_t& i, std::int64_t j, std::uint32_t& n) const {
  if (j < j0_ || j >= j0_ + side_) return false;
  const std::int64_t b = std::max(i, i0_);
  const std::int64_t e = std::min(i + static_cast<std::int64_t>(n), i0_ + side_);
  if (e <= b) return false;
  i = b;
  n = static_cast<std::uint32_t>(e - b);
  return true;
}

FuseResult SemanticGrid::fuse(const IsmPatch& patch) {
  FuseResult r;
  const int layer = patch.layer();
  if (layer >= spec_.layer_count) {  // a patch for a layer this grid does not have
    r.outside = static_cast<std::uint32_t>(patch.cell_count());
    fuse_outside_.inc(r.outside);
    return r;
  }
  const auto u = static_cast<std::size_t>(layer);
  const bool log_odds = spec_.layers[u].kind == LayerKind::kLogOdds;
  fuse_runs(patch, log_odds, r);
  const std::uint32_t n = patch.size();
  if (patch.distinct_cells() && log_odds) {
    fuse_log_odds_entries<false>(patch, layer, r);
    if (r.outside != 0) fuse_outside_.inc(r.outside);
    return r;
  }
  auto apply = [&](const IsmPatch::Entry& e) {  // an evidence layer's entry
    ++r.applied;
    EvidenceCell c = evidence_[u][slot(e.i, e.j)];
    combine_into(c, Mass{e.a, e.b});
    write_evidence(layer, e.i, e.j, c);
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
  if (log_odds) {
    fuse_log_odds_entries<true>(patch, layer, r);
    if (r.outside != 0) fuse_outside_.inc(r.outside);
    return r;
  }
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

// Counts into r; fuse() adds r.outside to fuse_outside_ once, for all three forms.
void SemanticGrid::fuse_runs(const IsmPatch& patch, bool log_odds, FuseResult& r) {
  const int layer = patch.layer();
  RunCounts counts;
  // Clips a run to the window, counting its cells outside and applied; false if none is left.
  auto clip = [&](std::int64_t& i, std::int64_t j, std::uint32_t& n) {
    const std::uint32_t all = n;
    const bool inside = clip_run(i, j, n);
    r.outside += inside ? all - n : all;
    r.applied += inside ? n : 0;
    return inside;
  };
  if (log_odds) fuse_log_odds_spans(patch, r, counts);
  for (std::uint32_t k = 0; !log_odds && k < patch.span_count(); ++k) {
    const IsmPatch::Span& s = patch.span(k);
    std::int64_t i = s.i;
    std::uint32_t n = s.n;
    if (!clip(i, s.j, n)) continue;
    for (std::int64_t c = i; c < i + n; ++c) {
      EvidenceCell cell = evidence_[static_cast<std::size_t>(layer)][slot(c, s.j)];
      combine_into(cell, Mass{s.a, s.b});
      write_evidence(layer, c, s.j, cell);
    }
  }
  for (std::uint32_t k = 0; k < patch.row_count(); ++k) {
    const IsmPatch::Row& row = patch.row(k);
    if (!log_odds) {
      r.wrong_kind += row.n;
      continue;
    }
    std::int64_t i = row.i;
    std::uint32_t n = row.n;
    if (!clip(i, row.j, n)) continue;
    const std::int16_t* values = patch.row_values() + row.offset + (i - row.i);
    update_run<RunOp::kAddCells>(layer, i, row.j, n, 0, values, counts);
  }
  if (log_odds) flush_counts(layer, counts);
}

// A planar scan's ~400 spans are mostly 1 .. 6 tile rows long. Through update_run they cost
// 162 k instructions a scan and ~1.9 mispredicted branches a span (callgrind): per-run set-up
// (constants, row pointers, clipping into r in memory), the scalar path for n < 8, partial or
// whole tile row, floor_div's sign. Here the set-up is per patch and a span is one loop over
// its tile rows, the first and last masked by a table load (111 k, ~0.9 a span): the lanes
// outside the span add 0, which leaves them as they are as a stored value is within the clamps.
// Spans of kLongRun cells or more keep update_run's blocks of 8 tile rows (dense patches).
void SemanticGrid::fuse_log_odds_spans(const IsmPatch& patch, FuseResult& r, RunCounts& counts) {
  constexpr std::uint32_t kLongRun = 16 * kTileSide;
  const int layer = patch.layer();
  const auto u = static_cast<std::size_t>(layer);
  const Thresholds& t = thresholds_[u];
  const V8 lo = splat8(t.clamp_lo), hi = splat8(t.clamp_hi);
  const V8 occ_m1 = splat8(static_cast<std::int16_t>(t.occupied - 1));  // as in update_run
  const V8 free_v = splat8(t.free);
  // Locals: the byte stores to the tile flags may alias members.
  std::int16_t* const cells = logodds_[u].get();
  std::uint8_t* const dirty = tile_dirty_[u].get();
  const std::int64_t mask = mask_, tile_mask = tile_mask_, side = side_;
  const std::int64_t i0 = i0_, j0 = j0_, i1 = i0_ + side_, j1 = j0_ + side_;
  const std::int64_t tiles_side = tiles_side_;
  V8 d_occ = counts.occupied, d_free = counts.free;
  std::uint32_t ops = counts.ops, applied = 0, outside = 0;
  const IsmPatch::Span* const spans = &patch.span(0);  // the table holds >= 1 span
  const std::uint32_t span_count = patch.span_count();
  for (std::uint32_t k = 0; k < span_count; ++k) {
    const IsmPatch::Span& s = spans[k];
    const std::int64_t j = s.j;
    const std::int64_t b = std::max<std::int64_t>(s.i, i0);
    const std::int64_t e = std::min<std::int64_t>(s.i + static_cast<std::int64_t>(s.n), i1);
    if (j < j0 || j >= j1 || e <= b) {
      outside += s.n;
      continue;
    }
    const auto n = static_cast<std::uint32_t>(e - b);
    applied += n;
    outside += s.n - n;
    const std::int16_t inc = table_[static_cast<ProbU8>(s.a)];
    if (n >= kLongRun) {
      counts.occupied = d_occ;
      counts.free = d_free;
      counts.ops = ops;
      update_run<RunOp::kAddConst>(layer, b, j, n, inc, nullptr, counts);
      d_occ = counts.occupied;
      d_free = counts.free;
      ops = counts.ops;
      continue;
    }
    if (ops > 32767u - (n / kTileSide + 2)) {  // the int16 lanes, as in update_run
      counts = RunCounts{d_occ, d_free, ops};
      flush_counts(layer, counts);
      d_occ = d_free = V8{};
      ops = 0;
    }
    ops += n / kTileSide + 2;
    std::int16_t* const row = cells + (j & mask) * side;
    std::uint8_t* const tiles = dirty + (tile_of(j) & tile_mask) * tiles_side;
    const V8 one = splat8(inc);
    std::int64_t tile = tile_of(b);
    std::int64_t left = e - tile * kTileSide;  // from this tile row's first cell to the end
    auto tile_row = [&](V8 add) {
      std::int16_t* const cell = row + ((tile * kTileSide) & mask);  // a tile row never wraps
      const V8 o = load8(cell);
      const V8 nv = clamp8(o + add, lo, hi);
      store8(cell, nv);
      const V8 occ_change = (o > occ_m1) - (nv > occ_m1);
      const V8 free_change = (nv > free_v) - (o > free_v);
      d_occ += occ_change;
      d_free += free_change;
      tiles[tile & tile_mask] |= static_cast<std::uint8_t>(any8(occ_change | free_change));
    };
    // The first tile row from the span's first lane, the last up to its last, the ones between
    // whole: no mask to compute there, and the test of `left` is the loop's exit.
    V8 add = one & load8(kLaneMask + 8 - (b - tile * kTileSide));
    while (left > kTileSide) {
      tile_row(add);
      add = one;
      ++tile;
      left -= kTileSide;
    }
    tile_row(add & load8(kLaneMask + 16 - left));
  }
  counts.occupied = d_occ;
  counts.free = d_free;
  counts.ops = ops;
  r.applied += applied;
  r.outside += outside;
}

// Like write_log_odds per entry (the same value, counts and tile flag), with the area counts in
// registers and no call per entry: a planar scan's ~360 hits in 23 k instructions instead of
// 26 k, and 0.4-0.7 us less a scan.
template <bool kChosenOnly>
void SemanticGrid::fuse_log_odds_entries(const IsmPatch& patch, int layer, FuseResult& r) {
  const auto u = static_cast<std::size_t>(layer);
  std::uint32_t* const pending = pending_.get();
  const Thresholds t = thresholds_[u];  // locals: the byte stores may alias members
  std::int16_t* const cells = logodds_[u].get();
  std::uint8_t* const dirty = tile_dirty_[u].get();
  const std::int64_t mask = mask_, tile_mask = tile_mask_, side = side_;
  const std::int64_t i0 = i0_, j0 = j0_, tiles_side = tiles_side_;
  std::int64_t occupied = 0, free = 0;
  std::uint32_t applied = 0;
  const IsmPatch::Entry* const entries = &patch[0];
  const std::uint32_t size = patch.size();
  for (std::uint32_t k = 0; k < size; ++k) {
    const IsmPatch::Entry& e = entries[k];
    // contains(): 0 <= i - i0 < side, as one unsigned compare
    if (static_cast<std::uint64_t>(e.i - i0) >= static_cast<std::uint64_t>(side) ||
        static_cast<std::uint64_t>(e.j - j0) >= static_cast<std::uint64_t>(side)) {
      continue;
    }
    const auto at = static_cast<std::size_t>((e.j & mask) * side + (e.i & mask));  // slot()
    if constexpr (kChosenOnly) {
      if (pending[at] != k + 1) continue;  // another entry is this cell's
      pending[at] = 0;
    }
    ++applied;
    std::int16_t& cell = cells[at];
    const std::int16_t l = cell;
    const std::int16_t nv =
        fuse_log_odds(l, table_[static_cast<ProbU8>(e.a)], t.clamp_lo, t.clamp_hi);
    cell = nv;
    const int occ_change = (nv >= t.occupied) - (l >= t.occupied);
    const int free_change = (nv <= t.free) - (l <= t.free);
    occupied += occ_change;
    free += free_change;
    const std::int64_t ti = tile_of(e.i), tj = tile_of(e.j);
    dirty[(tj & tile_mask) * tiles_side + (ti & tile_mask)] |=  // tile_slot()
        static_cast<std::uint8_t>((occ_change | free_change) != 0);
  }
  occupied_[u] += occupied;
  free_[u] += free;
  r.applied += applied;
  if constexpr (!kChosenOnly) r.outside += size - applied;  // else pass 1 counted them
}

CellState SemanticGrid::tile_state(int layer, std::int64_t ti, std::int64_t tj) const {
  // The tile clipped to the window once; a tile row is kTileSide contiguous slots (tiles are
  // aligned to kTileSide and the storage side is a multiple of it), read without per-cell
  // bounds checks or layer dispatch: this runs for every changed tile of every published cycle.
  const std::int64_t i_lo = std::max(ti * kTileSide, i0_);
  const std::int64_t i_hi = std::min((ti + 1) * kTileSide, i0_ + side_);
  const std::int64_t j_lo = std::max(tj * kTileSide, j0_);
  const std::int64_t j_hi = std::min((tj + 1) * kTileSide, j0_ + side_);
  if (i_lo >= i_hi || j_lo >= j_hi) return CellState::kUnknown;
  const auto u = static_cast<std::size_t>(layer);
  const auto n = static_cast<std::size_t>(i_hi - i_lo);
  const auto counted = static_cast<int>(n) * static_cast<int>(j_hi - j_lo);
  int free = 0;
  if (spec_.layers[u].kind == LayerKind::kLogOdds) {
    const Thresholds& t = thresholds_[u];
    int occupied = 0;
    for (std::int64_t j = j_lo; j < j_hi; ++j) {
      const std::int16_t* row = &logodds_[u][slot(i_lo, j)];
      for (std::size_t k = 0; k < n; ++k) {  // branch-free: vectorises over the tile row
        occupied += row[k] >= t.occupied;
        free += row[k] <= t.free;
      }
    }
    if (occupied != 0) return CellState::kOccupied;
    return 2 * free > counted ? CellState::kFree : CellState::kUnknown;
  }
  bool conflict = false;
  for (std::int64_t j = j_lo; j < j_hi; ++j) {
    const EvidenceCell* row = &evidence_[u][slot(i_lo, j)];
    for (std::size_t k = 0; k < n; ++k) {
      const CellState s = evidence_state(layer, row[k]);
      if (s == CellState::kOccupied) return CellState::kOccupied;
      conflict = conflict || s == CellState::kConflict;
      free += s == CellState::kFree;
    }
  }
  if (conflict) return CellState::kConflict;
  return 2 * free > counted ? CellState::kFree : CellState::kUnknown;
}

}  // namespace fg::grid
