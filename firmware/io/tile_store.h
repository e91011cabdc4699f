// The global tile store: fixed-size tiles of the global layers in the `map` frame, one file a
// tile (docs/maps.md has the lattice and the byte layout), read and written by a storage thread
// so that the cycle never waits for storage.
//
// Files in `<state_dir>/tiles/`:
//   datum                  the map datum the tiles are in (36 B, the layout of map.datum:
//                          magic "FGTD", version u16 = 1, size u16 = 36, latitude, longitude,
//                          height as f64 bits, CRC-32 u32 over the first 32 bytes).
//   <layer>/prior/<tx>_<ty>.tile   imported priors (fieldgrid prior import), or delivered over
//                          the bus (FG_PriorTile, GlobalMap::deliver_prior): written like seen
//                          tiles, the prior directory fsynced once per batch.
//   <layer>/seen/<tx>_<ty>.tile    what the ECU saw; written through <name>.tmp (write, fsync,
//                          rename), the directory fsynced once per batch.
//   *.rejected-<n>         a corrupt or foreign tile (or, for a whole store of another datum,
//                          the `tiles` directory itself) set aside; never deleted.
//
// Hand-off: the cycle owns tile buffers by index (a free list on its side, GlobalLayers). It
// submits a request naming a buffer: load (the thread reads the file into it, checks it and
// answers), write (the thread writes the buffer's tile and answers; the buffer is the thread's
// until then) or remove (a cache layer's evicted tile). Requests and answers go through two
// lock-free SPSC rings, so a buffer is only ever touched by the thread that holds its index.
//
// Open (before the cycle uses tiles: the map datum is known only once the pose is anchored):
// open(datum) hands the datum to the thread, which compares it with tiles/datum. Another datum
// is another field: the whole directory is set aside and a new one started (counted,
// foreign_stores). Then it lists every layer's tile files into the index, a fixed table per
// layer and kind, and publishes it (ready()); from then on only the cycle reads and changes the
// index (a write adds its tile, a removal drops it).
//
// Durability: a tile is written whole or not at all (tmp + rename), fsynced before the rename;
// the directory fsync that makes renames durable runs at most once per poll. The cycle flushes
// a changed tile at least every flush interval (GlobalLayers), so a power cut loses at most the
// changes of the last interval plus one poll. kill -9 loses what is still queued.
//
// Bounded: buffers, rings and the index are allocated at construction; the thread's I/O is one
// open/read/close per load and open/write/fsync/close/rename per write.
#pragma once

#include <array>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <thread>

#include "core/clock.h"
#include "io/coverage_store.h"
#include "io/file_ops.h"
#include "io/spsc_ring.h"

namespace fg::io {

inline constexpr std::int32_t kMapTileSide = 64;  ///< cells per side of a stored tile
inline constexpr std::size_t kMapTileCells = kMapTileSide * kMapTileSide;
inline constexpr std::size_t kTileHeaderBytes = 64;
inline constexpr std::size_t kMaxTilePayloadBytes = kMapTileCells * 2;
inline constexpr std::size_t kMaxTileFileBytes = kTileHeaderBytes + kMaxTilePayloadBytes + 4;
inline constexpr int kMaxGlobalLayers = 8;
inline constexpr std::size_t kTileDatumBytes = 36;

enum class TileEncoding : std::uint8_t { kLogOdds16 = 1, kProbability8 = 2, kMass8 = 3 };
enum class TileKind : std::uint8_t { kPrior = 1, kSeen = 2 };

constexpr std::size_t payload_bytes(TileEncoding e) {
  return e == TileEncoding::kProbability8 ? kMapTileCells : 2 * kMapTileCells;
}
constexpr std::size_t tile_file_bytes(TileEncoding e) {
  return kTileHeaderBytes + payload_bytes(e) + 4;
}

struct TileDatum {
  double latitude_deg = 0.0;
  double longitude_deg = 0.0;
  double height_m = 0.0;
  /// Same place: within ~1 mm (1e-8 degrees, 1 mm of height).
  bool same(const TileDatum& o) const;
};

/// One tile buffer: the whole file image (header, payload, CRC).
struct TileBuffer {
  alignas(8) std::array<std::uint8_t, kMaxTileFileBytes> bytes{};
  std::uint8_t* payload() { return bytes.data() + kTileHeaderBytes; }
  const std::uint8_t* payload() const { return bytes.data() + kTileHeaderBytes; }
};

/// Fills the header of a tile image (the CRC is added by the writer).
void write_tile_header(TileBuffer& b, TileEncoding encoding, TileKind kind, double resolution_m,
                       std::int32_t tx, std::int32_t ty, const TileDatum& datum,
                       std::uint32_t layer_crc, std::uint64_t sequence);

/// A tile file image's header, as parse_tile() reads it.
struct TileHeader {
  TileEncoding encoding = TileEncoding::kProbability8;
  TileKind kind = TileKind::kPrior;
  double resolution_m = 0.0;
  std::int32_t tx = 0, ty = 0;
  TileDatum datum;
  std::uint32_t layer_crc = 0;
  std::uint64_t sequence = 0;
};
/// Checks a whole file image of `size` bytes for its own consistency (magic, version, header
/// size, tile side, encoding code, the size its encoding gives, CRC) and reads its header.
/// False: corrupt (`out` then holds nothing meaningful). No allocation; linear in the size.
/// The one parser of untrusted tile images (a file, a tile delivered over the bus).
bool parse_tile(const std::uint8_t* data, std::size_t size, TileHeader& out);

/// FG_PriorTile's run-length form (docs/maps.md, "Delivery over the bus"): the tile's 64-byte
/// header with the magic "FGTR", runs of (count 1..255, one cell of the header's encoding) that
/// expand to exactly kMapTileCells cells, then the tile file's own CRC-32. Expands it into
/// `out` (kMaxTileFileBytes) as the tile file image with the magic "FGTL"; returns its size, or
/// 0 when malformed (magic, encoding code, a count of 0, too few or too many cells, bytes left
/// over). The image still goes through parse_tile() (this checks no CRC). Linear in `len`,
/// writes at most one tile; no allocation.
std::size_t expand_tile_runs(const std::uint8_t* data, std::size_t len, std::uint8_t* out);

/// What check_tile() found in a file image of `size` bytes.
enum class TileCheck : std::uint8_t { kOk, kCorrupt, kForeign };
/// Checks a file image against what it must be (magic, version, sizes, CRC: kCorrupt; another
/// layer, encoding, resolution, kind, place or datum: kForeign). Linear in the size.
TileCheck check_tile(const TileBuffer& b, std::size_t size, TileEncoding encoding, TileKind kind,
                     double resolution_m, std::int32_t tx, std::int32_t ty, const TileDatum& datum,
                     std::uint32_t layer_crc);

class TileStore {
 public:
  struct LayerConfig {
    std::string name;  ///< the grid layer; names the directory
    double resolution_m = 0.1;
    TileEncoding encoding = TileEncoding::kProbability8;
    std::uint32_t max_tiles = 4096;  ///< per kind: sizes the index; disk <= max_tiles x file
  };
  struct Config {
    std::string state_dir;
    int layer_count = 0;
    std::array<LayerConfig, kMaxGlobalLayers> layers{};
    std::uint32_t buffers = 256;           ///< tile buffers shared by loads and writes
    core::TimeUs poll_period_us = 10'000;  ///< thread wake-up when idle
    int writer_nice = 10;
  };
  enum class Op : std::uint8_t { kLoad, kWrite, kRemove };
  enum class Result : std::uint8_t {
    kOk,
    kCorrupt,  ///< set aside: the tile starts empty
    kForeign,  ///< another layer's or datum's tile under this name: set aside, starts empty
    kMissing,  ///< the index named a file that is gone: starts empty
    kError,    ///< a read or write failed (EIO, ENOSPC): the file is left as it was
  };
  struct Request {
    Op op = Op::kLoad;
    std::uint8_t layer = 0;
    TileKind kind = TileKind::kSeen;
    std::int32_t tx = 0, ty = 0;
    std::uint32_t buffer = 0;  ///< kRemove: unused
  };
  struct Done {
    Request request;
    Result result = Result::kOk;
  };
  struct Counters {
    SharedCounter loads, writes, removes;
    SharedCounter bytes_read, bytes_written;
    SharedCounter corrupt_tiles, foreign_tiles, missing_tiles;
    SharedCounter read_errors, write_errors;
    SharedCounter foreign_stores;  ///< a whole store of another datum set aside
    SharedCounter dir_syncs;
  };

  /// Index of one layer's tiles of one kind: open addressing, fixed capacity (2 x max_tiles
  /// slots), no deletion tombstones (backward shift). The cycle's after ready().
  class Index {
   public:
    explicit Index(std::uint32_t max_tiles);
    bool contains(std::int32_t tx, std::int32_t ty) const;
    /// False when full (max_tiles) or already present. Constant expected time.
    bool insert(std::int32_t tx, std::int32_t ty);
    bool erase(std::int32_t tx, std::int32_t ty);
    std::uint32_t size() const { return size_; }
    std::uint32_t max_tiles() const { return max_tiles_; }
    /// Visits every tile as visit(tx, ty). O(capacity).
    template <typename Visit>
    void for_each(Visit&& visit) const {
      for (std::uint32_t k = 0; k <= mask_; ++k)
        if (used_[k] != 0) visit(keys_[k].tx, keys_[k].ty);
    }

   private:
    struct Key {
      std::int32_t tx, ty;
    };
    std::uint32_t home(std::int32_t tx, std::int32_t ty) const;
    std::uint32_t max_tiles_;
    std::uint32_t mask_;
    std::uint32_t size_ = 0;
    std::unique_ptr<Key[]> keys_;
    std::unique_ptr<std::uint8_t[]> used_;
  };

  /// Allocates buffers, rings and indexes (start-up only). Does not touch the disk.
  TileStore(const Config& config, FileOps& files);
  ~TileStore();
  TileStore(const TileStore&) = delete;
  TileStore& operator=(const TileStore&) = delete;

  const Config& config() const { return config_; }
  std::uint32_t layer_crc(int layer) const { return layer_crc_[static_cast<std::size_t>(layer)]; }

  /// Starts the thread (idle until open()).
  void start();
  /// Finishes every submitted request, then stops the thread. Idempotent.
  void stop();

  /// The cycle: the map datum is known. The thread checks the store against it, sets a store
  /// of another datum aside, lists the tiles and then sets ready(). Once per run (later calls
  /// are ignored). Constant time.
  void open(const TileDatum& datum);
  bool ready() const { return ready_.load(std::memory_order_acquire); }
  const TileDatum& datum() const { return datum_; }
  /// The cycle's, after ready(): which tiles exist on disk.
  Index& index(int layer, TileKind kind) {
    return *index_[static_cast<std::size_t>(layer) * 2 + (kind == TileKind::kPrior ? 0 : 1)];
  }
  const Index& index(int layer, TileKind kind) const {
    return *index_[static_cast<std::size_t>(layer) * 2 + (kind == TileKind::kPrior ? 0 : 1)];
  }

  TileBuffer& buffer(std::uint32_t k) { return buffers_[k]; }
  std::uint32_t buffer_count() const { return config_.buffers; }
  /// Constant time, never blocks; false when the ring is full (the caller retries later).
  bool submit(const Request& r);
  /// Requests that surely fit now (the cycle is the only producer). Constant time.
  std::size_t request_room() { return requests_.free_slots(); }
  bool poll(Done& out) { return done_.pop(out); }
  const Counters& counters() const { return counters_; }

  /// The directory of a layer's tiles of a kind and a tile's path (start-up / tests: allocate).
  std::string tile_path(int layer, TileKind kind, std::int32_t tx, std::int32_t ty) const;

 private:
  void run();
  void open_store();
  void list_layer(int layer, TileKind kind);
  Result load(const Request& r);
  Result write(const Request& r);
  Result remove(const Request& r);
  /// Renames `path` to `path.rejected-<n>` (the first free n). False if that failed.
  bool set_aside(const char* path);
  /// The tile's path into path_ (no allocation).
  void format_path(int layer, TileKind kind, std::int32_t tx, std::int32_t ty, const char* suffix);

  Config config_;
  FileOps& files_;
  std::array<std::uint32_t, kMaxGlobalLayers> layer_crc_{};
  std::unique_ptr<TileBuffer[]> buffers_;
  std::array<std::unique_ptr<Index>, 2 * kMaxGlobalLayers> index_{};
  SpscRing<Request> requests_;
  SpscRing<Done> done_;
  Counters counters_;
  TileDatum datum_;
  std::atomic<bool> open_requested_{false};
  std::atomic<bool> ready_{false};
  std::atomic<bool> stop_{false};
  std::thread thread_;
  std::array<Done, 64> batch_{};  ///< the thread's answers of one batch
  std::array<char, 512> path_{};  ///< the thread's path scratch
  std::array<char, 512> path2_{};
  std::string tiles_dir_;
};

}  // namespace fg::io
