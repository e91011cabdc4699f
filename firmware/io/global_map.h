// The cycle's side of the global map: the global layers of the local grid, backed by the tile
// store (docs/maps.md). Log-odds layers add a late prior (Eq. 1); evidence layers combine it
// by Dempster's rule, so a prior and live evidence that disagree show as conflict.
//
// Each global layer's PriorSource answers, for a cell entering the window, the value of the map
// cell under its centre (map <- local, like the coverage prior): what the ECU saw there ("seen"
// tile) if it saw anything, else the imported prior, else unknown. A cell leaving the window is
// written into its seen tile (layers the ECU writes). Both are constant-time look-ups in
// resident tiles: a direct-mapped table of the tiles around the window (its map-frame bounding
// box plus a margin), kept by step() once a cycle:
//   - tiles leaving the neighbourhood (plus one tile of hysteresis) are evicted: a changed seen
//     tile is handed to the store for writing with its own buffer;
//   - tiles entering it are made resident: an existing file is loaded by the store; a tile with
//     no file starts empty at once;
//   - the window's own cells are copied into their seen tiles, sweep_rows_per_cycle rows a
//     cycle (a lap of the window every side / rows cycles), and a seen tile changed for longer
//     than the flush interval is copied and written: a power cut loses at most a lap plus a
//     flush interval plus one storage poll of what the machine saw;
//   - answers are taken. A cell that entered the window when its value could not be had (the
//     frame not anchored, the store not open, its tile not resident or still loading: "late",
//     counted) took unknown and is marked in a bitmap of the window; the refill adds its
//     entering value once it can be had (the cell held unknown plus the live evidence since,
//     so the sum is Eq. 1 with the prior as one more term). A marked cell that leaves first
//     gets the value added on its way out.
// A re-anchor (grid::WindowPlacement: the EKF initialises map <- odom again, a new epoch, or
// the frame moves the window more than 2 m on the map within one) moves the whole window at
// once: in that step every placed window cell leaves in the old frame (a written layer writes
// it into its seen tile there, as the sweep would) and enters again in the new one, late where
// its tile is not resident yet. A cell still late was never placed: it keeps its live evidence
// and the refill places it in the new frame. What the tiles hold stays where the old frame put
// it, the machine is now elsewhere on them; a prior-only layer's live evidence in the window
// starts over (it is written nowhere). O(window x layers) once, like a jump of the grid.
// Disk use is bounded per layer (max_tiles): at the bound a cache layer removes the stored
// tile farthest from the machine; any other layer refuses the new tile (counted: its cells
// are kept only while they are in the window).
//
// Prior tiles delivered over the bus (FG_PriorTile, docs/maps.md "Delivery over the bus"):
// deliver_prior() checks a whole tile file image against the configured layers and the store,
// copies it into a free buffer and hands it to the store to write as the layer's prior tile
// (tmp, fsync, rename, the prior directory fsynced); the index has it at once. At most
// kMaxPriorsInFlight are the store's at a time and kMaxPriorsPerCycle are taken a cycle (more:
// kBusy). The store's answer comes back through take_prior_answer(). A prior that arrives for
// a resident tile of a prior-only layer (write = false) takes effect at once: each window cell
// of the tile held the old prior (or unknown) plus its live evidence, so the difference to the
// new prior is added (an evidence layer: the new prior combined, if there was none before).
// A layer the ECU writes keeps what it had until the tile next enters the neighbourhood: its
// seen tiles already hold the old prior fused with what the machine saw, and seen wins.
//
// Fixed memory (all tables and the store's buffers at construction); step() is bounded by the
// table size, the sweep's and the refill's rows and max_requests_per_cycle requests, and a
// re-anchor's step by the window once per layer.
#pragma once

#include <array>
#include <cmath>
#include <cstdint>
#include <memory>

#include "core/clock.h"
#include "core/counter.h"
#include "grid/map_from_local.h"
#include "grid/semantic_grid.h"
#include "io/tile_store.h"

namespace fg::io {

class GlobalMap {
 public:
  struct LayerConfig {
    int grid_layer = -1;  ///< a layer of the grid: log-odds (probability8, log_odds16 tiles) or
                          ///< evidence (mass8 tiles)
    bool write = true;    ///< the ECU writes what it saw (seen tiles); false: prior only
    bool cache = false;   ///< at max_tiles, remove the farthest stored tile instead of refusing
  };
  struct Config {
    int layer_count = 0;  ///< the store's layers, in the same order
    std::array<LayerConfig, kMaxGlobalLayers> layers{};
    double margin_m = 10.0;                     ///< tiles loaded this far beyond the window
    core::TimeUs flush_interval_us = 500'000;   ///< a changed tile is written at least this often
    std::uint32_t sweep_rows_per_cycle = 8;     ///< window rows copied into their tiles a cycle
    std::uint32_t max_requests_per_cycle = 32;  ///< loads + writes handed over per cycle
    std::uint32_t refill_rows_per_cycle = 32;   ///< window rows the refill looks at a cycle
  };
  struct Counters {
    core::Counter tiles_loaded;    ///< loads answered with a tile
    core::Counter tiles_written;   ///< writes answered done
    core::Counter late_cells;      ///< cells that entered before their value could be had
    core::Counter filled_cells;    ///< ... of them given their value later by the refill
    core::Counter priors_adopted;  ///< delivered priors that took effect in the window at once
    core::Counter lost_cells;      ///< cells that left unwritten (no tile, failed tile)
    core::Counter unplaced_cells;  ///< cells that left while the frame was not anchored
    core::Counter buffer_shortages;
    core::Counter budget_refusals;  ///< new tiles refused at max_tiles (not a cache layer)
    core::Counter cache_evictions;  ///< stored tiles removed to make room (cache layers)
    core::Counter store_errors;     ///< loads or writes the store answered with an error
    core::Counter reanchors;        ///< windows placed again in a new frame (anchor resets)
  };

  /// What became of a prior tile delivered over the bus (the FG_PriorAck result byte).
  enum class PriorResult : std::uint8_t {
    kStored = 0,        ///< written and fsynced, in the index
    kCorrupt = 1,       ///< magic, version, sizes, encoding code or CRC
    kUnknownLayer = 2,  ///< no [[global_map.layers]] has its layer CRC
    kWrongFormat = 3,   ///< the layer's encoding or resolution differ
    kOtherDatum = 4,    ///< the store's datum differs (another field)
    kNoDatum = 5,       ///< the store is not open yet (no datum)
    kStoreFull = 6,     ///< the layer's prior index holds max_tiles
    kStorageError = 7,  ///< the write failed (EIO, ENOSPC): nothing changed on disk
    kBusy = 8,          ///< no buffer, no room in the ring, the cycle's bound: send it again
    kNotPrior = 9,      ///< kind is not prior
    kOutOfRange = 10,   ///< tx or ty outside int16 (the ack's fields)
  };
  struct PriorAnswer {
    PriorResult result = PriorResult::kStored;
    std::uint8_t layer = 0xFF;  ///< 0xFF: not known (corrupt, unknown layer)
    std::int32_t tx = 0, ty = 0;
    std::uint32_t ticket = 0;  ///< the caller's, from deliver_prior()
  };
  static constexpr std::uint32_t kMaxPriorsInFlight = 8;
  static constexpr std::uint32_t kMaxPriorsPerCycle = 2;

  /// Tiles per side the resident table needs for `grid` and `margin_m` at `resolution_m`.
  static std::int32_t table_side(const grid::GridSpec& grid, double resolution_m, double margin_m);
  /// Tiles of a layer resident at most (the neighbourhood plus its hysteresis).
  static std::uint32_t resident_tiles_max(const grid::GridSpec& grid, double resolution_m,
                                          double margin_m);
  /// Tile buffers the store needs for these layers (two per resident tile, plus staging).
  static std::uint32_t buffers_needed(const grid::GridSpec& grid, const TileStore::Config& store,
                                      double margin_m, std::uint32_t max_requests_per_cycle);

  /// Attaches a prior to each global layer of `grid` (start-up; allocates the tables). The
  /// store must have buffers_needed() buffers and must outlive this.
  GlobalMap(const Config& config, TileStore& store, grid::SemanticGrid& grid);

  /// map <- local frame (as CoveragePrior); `valid` false: priors unknown, nothing written.
  /// `epoch` changes when map <- odom is initialised again (an anchor reset): the next step()
  /// places the window again (see the file comment). Constant time.
  void set_map_from_local(double x_m, double y_m, double yaw_rad, bool valid,
                          std::uint32_t epoch = 0);
  /// The map datum is known (the store opens once). Constant time.
  void set_datum(const TileDatum& datum) { store_.open(datum); }
  /// Once a cycle, after the window has moved. Bounded (see the file comment).
  void step(core::TimeUs now_us);
  /// Stop: writes every changed resident tile and waits (up to timeout) until the store has
  /// answered everything; then stops the store. False if something was left unwritten.
  bool finish(core::TimeUs timeout_us);

  /// A prior tile file image delivered over the bus. True: accepted, the store writes it and
  /// take_prior_answer() gives its result with `ticket` later. False: refused now, `refusal`
  /// says why. Never blocks, no allocation; linear in `len` (one CRC, one copy).
  bool deliver_prior(const std::uint8_t* data, std::size_t len, std::uint32_t ticket,
                     PriorAnswer& refusal);
  /// The store's answer to an accepted prior tile (in the order answered). Constant time.
  bool take_prior_answer(PriorAnswer& out);
  /// The store is open (its datum known, its tiles listed): the prior index may be read.
  bool store_ready() const { return store_.ready(); }
  std::uint32_t layer_crc(int layer) const { return store_.layer_crc(layer); }
  /// A layer's prior tiles (on disk or being written). Only after store_ready().
  const TileStore::Index& prior_index(int layer) const {
    return static_cast<const TileStore&>(store_).index(layer, TileKind::kPrior);
  }

  const Counters& counters() const { return counters_; }
  const TileStore& store() const { return store_; }
  int layer_count() const { return config_.layer_count; }
  /// Resident tiles of a layer holding a prior. O(table).
  std::uint32_t prior_tiles(int layer) const;
  /// Window cells of a layer still waiting for their entering value (the refill's work).
  std::uint32_t unfilled_cells(int layer) const {
    return layers_[static_cast<std::size_t>(layer)].unfilled_count;
  }
  /// Requests handed to the store and not answered yet.
  std::uint32_t outstanding() const { return outstanding_; }

 private:
  static constexpr std::uint32_t kNone = 0xFFFFFFFFu;
  struct Entry {
    std::int32_t tx = 0, ty = 0;
    bool used = false;
    bool dirty = false;
    bool seen_failed = false;    ///< the seen tile could not be read: never written over
    bool prior_pending = false;  ///< its load is the store's
    bool seen_pending = false;
    bool pending() const { return prior_pending || seen_pending; }
    std::uint32_t prior_buf = kNone;
    std::uint32_t seen_buf = kNone;
    core::TimeUs dirty_since_us = 0;
  };
  class Source final : public grid::PriorSource {
   public:
    Source(GlobalMap& map, int layer) : map_(map), layer_(layer) {}
    std::int16_t prior_log_odds(std::int64_t i, std::int64_t j) const override;
    void prior_row(std::int64_t i, std::int64_t j, std::uint32_t n,
                   std::int16_t* out) const override;
    void fold(std::int64_t i, std::int64_t j, std::int16_t log_odds) override;
    void fold_row(std::int64_t i, std::int64_t j, std::uint32_t n,
                  const std::int16_t* values) override;
    void prior_mass_row(std::int64_t i, std::int64_t j, std::uint32_t n,
                        grid::Mass* out) const override;
    void fold_mass_row(std::int64_t i, std::int64_t j, std::uint32_t n,
                       const grid::EvidenceCell* cells) override;

   private:
    GlobalMap& map_;
    int layer_;
  };
  struct Layer {
    LayerConfig config;
    bool evidence = false;  ///< a Dempster-Shafer layer: mass8 tiles
    TileEncoding encoding = TileEncoding::kProbability8;
    double resolution_m = 0.1;
    std::int32_t side = 0;  ///< table side (power of two)
    std::unique_ptr<Entry[]> entries;
    std::unique_ptr<Source> source;
    std::int32_t tx0 = 0, ty0 = 0, tx1 = -1, ty1 = -1;  ///< the neighbourhood (tiles)
    std::int32_t sweep_row = 0;   ///< the next window row (0 .. side - 1) the sweep copies
    std::int32_t refill_row = 0;  ///< ... and the refill looks at
    std::unique_ptr<std::uint64_t[]> unfilled;  ///< a bit per window slot: entered unknown
    std::uint32_t unfilled_count = 0;
  };

  Entry* find(Layer& l, std::int32_t tx, std::int32_t ty) const;
  Entry& slot(Layer& l, std::int32_t tx, std::int32_t ty) const;
  /// Map cell under local cell (i, j)'s centre at the layer's resolution.
  void map_cell(const Layer& l, std::int64_t i, std::int64_t j, std::int64_t& gi,
                std::int64_t& gj) const;
  /// The value window cell (i, j) enters with (seen, else prior, else unknown): false when it
  /// cannot be had now. Constant time.
  bool stored_value(Layer& l, std::int64_t i, std::int64_t j, std::int16_t& v) const;
  std::int16_t entering_value(int layer, std::int64_t i, std::int64_t j);
  /// The evidence counterparts (mass8 tiles): seen if not vacuous, else prior.
  bool stored_mass(Layer& l, std::int64_t i, std::int64_t j, grid::Mass& m) const;
  grid::Mass entering_mass(int layer, std::int64_t i, std::int64_t j);
  void store_mass(int layer, std::int64_t i, std::int64_t j, grid::Mass m, bool leaving);
  /// The tile cell of window cell (i, j) in a resident, loaded entry: false otherwise.
  bool tile_cell(Layer& l, std::int64_t i, std::int64_t j, Entry*& e, std::size_t& k) const;
  /// Writes `bytes` at cell k of the entry's seen tile; marks it dirty if they changed.
  void put_seen(const Layer& l, Entry& e, std::size_t k, const std::uint8_t* bytes);
  /// Sets or clears the cell's "unfilled" bit; true if it changed. Constant time.
  bool mark(Layer& l, std::int64_t i, std::int64_t j, bool on);
  bool unfilled(const Layer& l, std::int64_t i, std::int64_t j) const {
    const std::int64_t m = grid_.side() - 1;
    const auto bit = static_cast<std::size_t>((j & m) * grid_.side() + (i & m));
    return (l.unfilled[bit / 64] & (std::uint64_t{1} << (bit % 64))) != 0;
  }
  /// Gives marked cells their value, refill_rows_per_cycle window rows from a cursor.
  void refill(int layer);
  /// Writes cell (i, j)'s value into its seen tile. `leaving`: the cell leaves the window (a
  /// cell that cannot be written is lost, counted); else it is the sweep's copy.
  void store_value(int layer, std::int64_t i, std::int64_t j, std::int16_t v, bool leaving);
  /// Copies `rows` window rows from the layer's cursor into their tiles. O(rows x side).
  void sweep(int layer, std::uint32_t rows);
  /// A re-anchor: every placed (not late) window cell of the layer leaves in the frame in force
  /// (written layers write it into its seen tile), then, in the new frame, enter_window() gives
  /// it its entering value, late where that cannot be had. O(window) each.
  void leave_window(int layer);
  void enter_window(int layer);
  std::int16_t decode(const Layer& l, const std::uint8_t* payload, std::size_t k) const;
  void encode(const Layer& l, std::uint8_t* payload, std::size_t k, std::int16_t v) const;
  void take_answers(core::TimeUs now_us);
  void update_neighbourhood(int layer);
  void evict(int layer, Entry& e);
  void admit(int layer, std::int32_t tx, std::int32_t ty);
  void flush(int layer, core::TimeUs now_us);
  /// Hands a seen tile to the store for writing (buffer = the image). False if refused.
  bool write_tile(int layer, Entry& e, std::uint32_t buffer);
  bool make_room(int layer);
  std::uint32_t take_buffer();
  void give_buffer(std::uint32_t b);
  void blank_seen(int layer, Entry& e);
  /// A prior written for resident tile `e` of a prior-only layer, its image in buffer `b`:
  /// the window's cells of the tile get the change and `b` becomes the tile's prior buffer.
  /// False (nothing changed) where that cannot be done exactly. O(the tile's window cells).
  bool adopt_prior(int layer, Entry& e, std::uint32_t b);

  struct PriorWrite {
    bool used = false;
    bool inserted = false;  ///< new in the index: taken out again if the write fails
    std::uint32_t buffer = kNone;
    PriorAnswer answer;
  };

  Config config_;
  TileStore& store_;
  std::array<PriorWrite, kMaxPriorsInFlight> prior_writes_{};
  std::array<PriorAnswer, kMaxPriorsInFlight> prior_answers_{};  ///< a ring
  std::uint32_t prior_answer_head_ = 0, prior_answer_count_ = 0;
  std::uint32_t priors_this_cycle_ = 0;
  grid::SemanticGrid& grid_;
  std::array<Layer, kMaxGlobalLayers> layers_{};
  std::unique_ptr<std::uint32_t[]> free_;  ///< free buffer indices (a stack)
  std::uint32_t free_count_ = 0;
  std::uint32_t outstanding_ = 0;
  std::uint32_t requests_this_cycle_ = 0;
  std::uint64_t sequence_ = 0;
  core::TimeUs now_us_ = 0;
  grid::MapFromLocal frame_{false};
  std::uint32_t epoch_ = 0;  ///< of frame_
  grid::WindowPlacement placement_;  ///< the frame and epoch the window's cells were placed with
  double machine_x_m_ = 0.0, machine_y_m_ = 0.0;  ///< the window's centre in the map frame
  std::array<std::int16_t, 256> p8_to_log_odds_{};
  std::array<std::int16_t, 255> p8_bounds_{};  ///< log-odds between q and q + 1 (q = 1..255)
  Counters counters_;
};

}  // namespace fg::io
