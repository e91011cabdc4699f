// Semantic occupancy grid (Eq. 2): N layers over one rolling window in the odom frame.
//
// Storage is a power-of-two circular buffer indexed by world cell (i, j): scrolling rewrites
// only the cells that enter (cost proportional to them, never a copy of the window); entering
// cells take their prior (unknown, or a PriorSource). Log-odds layers hold int16 fixed point
// with per-layer clamp bounds, updated by table lookup (Eq. 1); evidence layers hold
// Dempster-Shafer masses and a recent conflict. All memory is allocated in the
// constructor from a validated GridSpec; nothing after.
#pragma once

#include <algorithm>
#include <array>
#include <cstdint>
#include <memory>
#include <string>

#include "core/counter.h"
#include "grid/evidence.h"
#include "grid/ism_patch.h"
#include "grid/log_odds.h"
#include "grid/polygon_raster.h"

namespace fg::grid {

// ---- compile-time capacities ----------------------------------------------------------------
inline constexpr int kMaxLayers = 8;
inline constexpr std::int32_t kMaxWindowSide = 1024;
inline constexpr std::size_t kGridBudgetBytes = 32u << 20;  ///< all layers + scratch
inline constexpr std::int32_t kTileSide = 8;  ///< cells per tile side of the tile view

enum class LayerKind : std::uint8_t { kLogOdds, kEvidence };

/// 2-bit cell/tile states of the summaries.
enum class CellState : std::uint8_t { kUnknown = 0, kFree = 1, kOccupied = 2, kConflict = 3 };

struct LayerSpec {
  std::string name;
  LayerKind kind = LayerKind::kLogOdds;
  double clamp_min_p = 0.12;  ///< log-odds: OctoMap-like bounds keep the map updatable
  double clamp_max_p = 0.97;
  double occupied_p = 0.65;  ///< at or above: occupied (also the area threshold)
  double free_p = 0.35;      ///< at or below: free
  double conflict = 0.5;     ///< evidence: recent conflict at or above: conflict
};

struct GridSpec {
  double resolution_m = 0.2;
  std::int32_t side_cells = 256;
  int layer_count = 0;
  std::array<LayerSpec, kMaxLayers> layers{};
};

/// Bytes a layer of `kind` needs per cell (the shared patch scratch is 4 more per cell).
constexpr std::size_t bytes_per_cell(LayerKind kind) {
  return kind == LayerKind::kLogOdds ? sizeof(std::int16_t) : sizeof(EvidenceCell);
}
/// Total bytes the grid allocates for `spec` (cells, scratch, tile flags, tables).
std::size_t grid_bytes(const GridSpec& spec);

/// Checks a spec against the capacities; false and a message naming the field and the allowed
/// range otherwise. Start-up only (allocates the message).
bool validate(const GridSpec& spec, std::string& error);

/// Links a layer to a map beyond the window (a prior raster, the global processed-area map,
/// the global tile store): supplies the value a cell takes when it enters the window, and is
/// handed each cell's value when it leaves, before its slot is reused. Log-odds layers use the
/// int16 calls, evidence layers the mass calls.
class PriorSource {
 public:
  virtual ~PriorSource() = default;
  /// Log-odds prior of world cell (i, j) of the grid's lattice. Must be constant time.
  virtual std::int16_t prior_log_odds(std::int64_t i, std::int64_t j) const = 0;
  /// World cell (i, j) leaves the window holding `log_odds`. Must be constant time.
  virtual void fold(std::int64_t i, std::int64_t j, std::int16_t log_odds) = 0;
  /// The priors of cells (i .. i + n - 1, j) into out[0 .. n): what the grid calls, once per
  /// entering run. O(n); override where a row is cheaper than n single look-ups.
  virtual void prior_row(std::int64_t i, std::int64_t j, std::uint32_t n, std::int16_t* out) const {
    for (std::uint32_t k = 0; k < n; ++k)
      out[k] = prior_log_odds(i + static_cast<std::int64_t>(k), j);
  }
  /// Cells (i .. i + n - 1, j) leave holding values[0 .. n). O(n).
  virtual void fold_row(std::int64_t i, std::int64_t j, std::uint32_t n,
                        const std::int16_t* values) {
    for (std::uint32_t k = 0; k < n; ++k) fold(i + static_cast<std::int64_t>(k), j, values[k]);
  }
  /// Evidence layers: the prior masses of cells (i .. i + n - 1, j) into out[0 .. n); the
  /// default is vacuous (no prior). O(n).
  virtual void prior_mass_row(std::int64_t, std::int64_t, std::uint32_t n, Mass* out) const {
    std::fill(out, out + n, kVacuous);
  }
  /// Evidence layers: cells (i .. i + n - 1, j) leave holding cells[0 .. n). O(n).
  virtual void fold_mass_row(std::int64_t, std::int64_t, std::uint32_t, const EvidenceCell*) {}
};

struct FuseResult {
  std::uint32_t applied = 0;     ///< cells updated
  std::uint32_t duplicates = 0;  ///< entries of a cell already updated by this patch
  std::uint32_t outside = 0;     ///< cells outside the window
  std::uint32_t wrong_kind = 0;  ///< cells of log-odds rows in a patch for an evidence layer
};

class SemanticGrid {
 public:
  /// `spec` must have passed validate(). Allocates everything (start-up only).
  explicit SemanticGrid(const GridSpec& spec);

  const GridSpec& spec() const { return spec_; }
  const Lattice& lattice() const { return lattice_; }
  std::int32_t side() const { return side_; }
  std::int64_t window_i0() const { return i0_; }
  std::int64_t window_j0() const { return j0_; }
  bool contains(std::int64_t i, std::int64_t j) const {
    return i >= i0_ && j >= j0_ && i < i0_ + side_ && j < j0_ + side_;
  }
  /// Index of the layer called `name`, or -1. Start-up use.
  int layer_index(const std::string& name) const;

  /// Attaches a prior to a layer (nullptr = unknown: log-odds 0, evidence vacuous). Start-up
  /// use.
  void set_prior(int layer, PriorSource* prior);
  /// Sets every window cell of every layer to its prior (after priors were attached or their
  /// source was restored). Cost: O(window x layers).
  void reinitialize();

  /// Moves the window so that (x, y) is at its centre. Leaving cells are first folded into
  /// their layer's PriorSource, then entering cells of every layer are set to their prior;
  /// area counts and tile flags follow. Cost: O(cells entering x layers) (a jump rewrites the
  /// window once). Returns the number of cells that entered.
  std::int64_t recenter(double x_m, double y_m);
  /// Sets every window cell of `layer` to its prior again without handing it over first (a
  /// layer without a prior is cleared): for a PriorSource whose frame jumped and which has
  /// nothing to take back (the coverage prior). Area counts and tile flags follow. O(window).
  void reenter_layer(int layer);

  /// Fuses one ISM patch into its layer: each cell once, with the patch's most informative
  /// entry for it when beams overlap (the "update marker" rule: overlapping beams of one
  /// measurement are not independent evidence). Order of entries does not matter. Spans and
  /// rows of a log-odds layer are fused row by row, 8 cells (one tile row) per vector
  /// operation, their area counts and tile flags folded per tile. Cost: O(entries + spans +
  /// rows + their cells / 8); no allocation.
  FuseResult fuse(const IsmPatch& patch);

  /// Adds `delta` to log-odds cell (i, j) of the window, clamped to the layer's bounds, keeping
  /// area counts and tile flags: a prior that arrived after its cell entered is one more term
  /// of Eq. 1's sum. Cells outside the window are ignored. Constant time.
  void add_log_odds(int layer, std::int64_t i, std::int64_t j, std::int16_t delta);
  /// Combines `m` into evidence cell (i, j) of the window by Dempster's rule (its conflict
  /// recorded), keeping area counts and tile flags: the evidence counterpart of add_log_odds.
  /// Cells outside the window are ignored. Constant time.
  void combine_evidence(int layer, std::int64_t i, std::int64_t j, const Mass& m);
  /// Sets log-odds cell (i, j) to `value` (clamped to the layer's bounds), or evidence cell
  /// (i, j) to `m` without conflict, keeping area counts and tile flags: a value entering again
  /// (a PriorSource whose frame jumped). Cells outside the window are ignored. Constant time.
  void set_log_odds(int layer, std::int64_t i, std::int64_t j, std::int16_t value);
  void set_evidence(int layer, std::int64_t i, std::int64_t j, const Mass& m);

  // ---- queries (constant time unless stated) ----
  std::int16_t log_odds(int layer, std::int64_t i, std::int64_t j) const {
    return logodds_[static_cast<std::size_t>(layer)][slot(i, j)];
  }
  const EvidenceCell& evidence(int layer, std::int64_t i, std::int64_t j) const {
    return evidence_[static_cast<std::size_t>(layer)][slot(i, j)];
  }
  /// P(occupied) of a cell: log-odds via exp (not for the cycle), evidence via BetP(O).
  double probability(int layer, std::int64_t i, std::int64_t j) const;
  CellState state(int layer, std::int64_t i, std::int64_t j) const;
  /// The log-odds layer with the highest probability at (i, j), or -1 if none is occupied.
  int most_likely_layer(std::int64_t i, std::int64_t j) const;
  /// Window cells at or above the layer's occupied threshold, and their area (kept
  /// incrementally: O(1)).
  std::int64_t occupied_cells(int layer) const {
    return occupied_[static_cast<std::size_t>(layer)];
  }
  /// Window cells at or below the layer's free threshold (kept like occupied_cells: O(1)).
  std::int64_t free_cells(int layer) const { return free_[static_cast<std::size_t>(layer)]; }
  double occupied_area_m2(int layer) const {
    return static_cast<double>(occupied_cells(layer)) * lattice_.resolution_m *
           lattice_.resolution_m;
  }

  // ---- tile view: kTileSide x kTileSide cells, world tile (ti, tj) = cell / kTileSide ----
  /// Aggregate state of a tile: occupied if any cell is, else conflict if any is, else free if
  /// more than half are, else unknown. Cost: kTileSide^2.
  CellState tile_state(int layer, std::int64_t ti, std::int64_t tj) const;
  bool tile_changed(int layer, std::int64_t ti, std::int64_t tj) const {
    return tile_dirty_[static_cast<std::size_t>(layer)][tile_slot(ti, tj)] != 0;
  }
  /// Visits every changed tile of `layer` in the window as visit(ti, tj, state) and clears
  /// its flag. Cost: O(tiles in window + changed tiles x kTileSide^2). Returns tiles visited.
  template <typename Visit>
  int for_each_changed_tile(int layer, Visit&& visit);

  const core::Counter& fuse_outside() const { return fuse_outside_; }

 private:
  std::size_t slot(std::int64_t i, std::int64_t j) const {
    return static_cast<std::size_t>((j & mask_) * side_ + (i & mask_));
  }
  std::size_t tile_slot(std::int64_t ti, std::int64_t tj) const {
    return static_cast<std::size_t>((tj & tile_mask_) * tiles_side_ + (ti & tile_mask_));
  }
  CellState log_odds_state(int layer, std::int16_t l) const;
  CellState evidence_state(int layer, const EvidenceCell& c) const;
  enum class RunOp : std::uint8_t { kAddConst, kAddCells, kSetConst, kSetCells };
  /// Cells (i .. i + n - 1, j), all in the window, of log-odds layer `layer`: kAdd* adds the
  /// increment `value` / values[k] with clamping (Eq. 1), kSet* writes them (a prior, clamped
  /// to the layer's bounds) and marks their tiles changed. Tile flags follow at once, area
  /// counts into `counts`.
  /// O(n / 8) vector operations of 8 cells.
  /// Area-count changes of runs, kept in vector lanes and added to the layer's counts by
  /// flush_counts() (once per patch or entering run: a horizontal sum costs as much as a run).
  struct RunCounts;
  void flush_counts(int layer, RunCounts& counts);
  template <RunOp op>
  void update_run(int layer, std::int64_t i, std::int64_t j, std::uint32_t n, std::int16_t value,
                  const std::int16_t* values, RunCounts& counts);
  /// Cells (i .. i + n - 1, j) for j in [j_begin, j_end) enter, in the slots of
  /// (li .. li + n - 1, j + dj): each layer's leavers are folded into its prior, then the runs
  /// take their priors. O(n x rows x layers).
  void enter_runs(std::int64_t i, std::uint32_t n, std::int64_t j_begin, std::int64_t j_end,
                  std::int64_t li, std::int64_t dj);
  /// enter_runs() for layers [layer_begin, layer_end) only; `fold` false: nothing handed over.
  void enter_runs(std::int64_t i, std::uint32_t n, std::int64_t j_begin, std::int64_t j_end,
                  std::int64_t li, std::int64_t dj, int layer_begin, int layer_end, bool fold);
  /// After a move by (di, dj) cells: flags the tiles the trailing edges cut (they lost cells).
  void flag_trailing_tiles(std::int64_t di, std::int64_t dj);
  /// Fuses the spans and rows of `patch` (counted into r). No allocation.
  void fuse_runs(const IsmPatch& patch, bool log_odds, FuseResult& r);
  /// The spans of `patch`, a log-odds layer's, into `counts` (counted into r). No allocation.
  void fuse_log_odds_spans(const IsmPatch& patch, FuseResult& r, RunCounts& counts);
  /// The entries of a patch for log-odds layer `layer` (counted into r): what write_log_odds
  /// does per entry, with the area counts kept in registers. All of them for a distinct-cell
  /// patch; with kChosenOnly, only the entry pass 1 chose for its cell (pending_ holds k + 1),
  /// clearing the mark. No allocation.
  template <bool kChosenOnly>
  void fuse_log_odds_entries(const IsmPatch& patch, int layer, FuseResult& r);
  /// Clips [i, i + n) of row j to the window: false if nothing is left.
  bool clip_run(std::int64_t& i, std::int64_t j, std::uint32_t& n) const;
  /// Writes a new log-odds value, keeping area counts and tile flags. Constant time.
  void write_log_odds(int layer, std::int64_t i, std::int64_t j, std::int16_t value);
  void write_evidence(int layer, std::int64_t i, std::int64_t j, const EvidenceCell& value);

  GridSpec spec_;
  Lattice lattice_;
  std::int32_t side_;
  std::int64_t mask_;
  std::int32_t tiles_side_;  ///< tile storage side: 2 x side / kTileSide, so the up to
  std::int64_t tile_mask_;   ///< side / kTileSide + 1 tiles a window touches never alias
  std::int64_t i0_ = 0;
  std::int64_t j0_ = 0;
  LogOddsTable table_;
  struct Thresholds {
    std::int16_t clamp_lo, clamp_hi, occupied, free;
    std::uint16_t conflict;
    std::uint32_t occupied_mass2, free_mass2;  ///< BetP thresholds x 2 x 65535
  };
  std::array<Thresholds, kMaxLayers> thresholds_{};
  std::array<std::unique_ptr<std::int16_t[]>, kMaxLayers> logodds_{};
  std::array<std::unique_ptr<EvidenceCell[]>, kMaxLayers> evidence_{};
  std::array<std::unique_ptr<std::uint8_t[]>, kMaxLayers> tile_dirty_{};
  std::array<PriorSource*, kMaxLayers> priors_{};
  bool initialized_ = false;  ///< the window holds real cells (nothing to fold before that)
  std::array<std::int64_t, kMaxLayers> occupied_{};
  std::array<std::int64_t, kMaxLayers> free_{};
  std::unique_ptr<std::uint32_t[]> pending_;     ///< per cell: best patch entry + 1, 0 = none
  std::unique_ptr<std::int16_t[]> run_scratch_;  ///< one window row of priors
  std::unique_ptr<Mass[]> mass_scratch_;         ///< ... of evidence priors
  core::Counter fuse_outside_;
};

/// floor(a / b) for b > 0.
constexpr std::int64_t floor_div(std::int64_t a, std::int64_t b) {
  return a >= 0 ? a / b : -((-a + b - 1) / b);
}

template <typename Visit>
int SemanticGrid::for_each_changed_tile(int layer, Visit&& visit) {
  std::uint8_t* dirty = tile_dirty_[static_cast<std::size_t>(layer)].get();
  const std::int64_t ti0 = floor_div(i0_, kTileSide);
  const std::int64_t tj0 = floor_div(j0_, kTileSide);
  const std::int64_t ti1 = floor_div(i0_ + side_ - 1, kTileSide);
  const std::int64_t tj1 = floor_div(j0_ + side_ - 1, kTileSide);
  int visited = 0;
  for (std::int64_t tj = tj0; tj <= tj1; ++tj) {
    for (std::int64_t ti = ti0; ti <= ti1; ++ti) {
      std::uint8_t& flag = dirty[tile_slot(ti, tj)];
      if (flag == 0) continue;
      flag = 0;
      visit(ti, tj, tile_state(layer, ti, tj));
      ++visited;
    }
  }
  return visited;
}

}  // namespace fg::grid
