// Crash-safe persistence of the global pass-count map (issue 3): a snapshot plus an
// append-only journal of cell changes, both CRC-protected, written by a low-priority writer
// thread so that the cycle never waits for storage.
//
// Files in `state_dir` (all integers little-endian):
//   coverage.snap     header (48 B: magic "FGCS", version u16 = 1, header size u16 = 48,
//                     resolution f64 bits, width u32, height u32, generation u64,
//                     payload size u64, reserved u64) + width*height pass counts (row-major,
//                     index = j * width + i) + CRC-32 u32 over header and payload.
//   coverage.journal  blocks: header (28 B: magic "FGJ1", geometry tag u32 = CRC-32 of the
//                     geometry, generation u64, sequence u32, record count u32, CRC-32 u32
//                     over the first 24 header bytes and the records) + records
//                     (cell index u32, new pass count u8; 5 B each).
//   map.datum         the map's geodetic origin (36 B: magic "FGDT", version u16 = 1, size
//                     u16 = 36, latitude, longitude, height as f64 bits, CRC-32 u32 over the
//                     first 32 bytes): the cells are ENU cells at this point, so a restart
//                     must map in the same frame. Written once by the writer (tmp, fsync,
//                     rename, fsync dir) when the cycle hands it over.
//   coverage.snap.tmp a snapshot being written (write, fsync, rename, fsync dir).
//   *.rejected-<n>    a corrupt or foreign file set aside by restore(); never deleted.
//
// Generations: no snapshot = generation 0 (empty map). Each snapshot gets generation + 1 and
// restarts the journal (truncated, sequence 0). Restore loads the snapshot and replays the
// journal blocks of the same generation in sequence order up to the first torn or corrupt
// block (a crash mid-write: normal, the journal is truncated there and appended to). Journal
// blocks of an older generation are stale (the snapshot already holds them; crash between
// rename and journal reset). A journal of a newer generation, or with a foreign first block,
// is set aside like a corrupt snapshot.
//
// Durability: kill -9 loses only what is still in the ring or the writer's block buffer (at
// most one poll period, 50 ms by default); a power cut additionally loses what was written
// since the last fsync (fsync_interval, 500 ms): together well under 1 s of coverage.
//
// Threads: the cycle thread (the single producer) calls record_change() and resync_step();
// the writer thread (start()/stop()) owns the files and the shadow copy. Counters and fault
// flags may be read from any thread.
//
// Ring overflow (writer stalled on a slow disk for longer than the ring lasts): the change is
// dropped, counted, and a resync lap starts: resync_step(), called once per cycle, re-sends
// up to resync_cells_per_cycle cells of the live map from a cursor through the ring (keeping a
// quarter of the ring free for real changes), wrapping around until every cell has been sent
// once after the last overflow. Because the ring is FIFO and a cell's record always carries
// its absolute live value, the shadow equals the live map once a lap completes without a new
// overflow (a new overflow restarts the lap). The writer journals only records that differ
// from its shadow, so a lap over an unchanged map writes nothing.
//
// Storage errors (ENOSPC, EIO, a missing directory): counted, `storage` fault set, the writer
// keeps draining the ring into its shadow (nothing is lost in memory) and stops appending
// (the journal may end in a torn block); every retry_interval it tries a snapshot, which
// repairs everything and clears the fault.
//
// Known limits: a snapshot is written by the writer thread itself, so changes arriving while it
// runs wait in the ring (8 Mi cells: ~20 ms on ext4 here; an SD card's fsync can take longer, and
// a kill during it loses those changes). If the directory fsync after the snapshot's rename fails
// AND power is then cut, the journal written since can be set aside as newer than the snapshot.
#pragma once

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <memory>
#include <string>
#include <thread>

#include "core/clock.h"
#include "io/file_ops.h"
#include "io/spsc_ring.h"

namespace fg::io {

/// Monotonic, saturating counter written by one thread and readable from any. Constant time.
class SharedCounter {
 public:
  void inc(std::uint32_t by = 1) {
    const std::uint32_t v = value_.load(std::memory_order_relaxed);
    const std::uint32_t room = std::numeric_limits<std::uint32_t>::max() - v;
    value_.store(v + (by < room ? by : room), std::memory_order_relaxed);
  }
  std::uint32_t value() const { return value_.load(std::memory_order_relaxed); }

 private:
  std::atomic<std::uint32_t> value_{0};
};

class CoverageStore {
 public:
  /// Largest journal block (records); sizes the block buffer.
  static constexpr std::uint32_t kMaxRecordsPerBlock = 8192;
  static constexpr std::size_t kSnapshotHeaderBytes = 48;
  static constexpr std::size_t kBlockHeaderBytes = 28;
  static constexpr std::size_t kRecordBytes = 5;

  struct Config {
    std::string state_dir;              ///< created (one level) if missing
    double resolution_m = 0.25;         ///< geometry: must equal the live map's
    std::int32_t width_cells = 4096;
    std::int32_t height_cells = 4096;
    std::size_t ring_capacity = 1u << 16;        ///< records (8 B each), power of two
    std::uint32_t records_per_block = 4096;      ///< journal block size limit
    core::TimeUs poll_period_us = 50'000;        ///< writer wake-up: drain, write a block
    core::TimeUs fsync_interval_us = 500'000;    ///< at most one journal fsync per interval
    core::TimeUs snapshot_interval_us = 300'000'000;  ///< periodic snapshot
    std::uint64_t snapshot_journal_bytes = 4u << 20;  ///< ... or when the journal is larger
    core::TimeUs retry_interval_us = 1'000'000;  ///< after a storage error
    std::uint32_t resync_cells_per_cycle = 16384;
    bool snapshot_on_stop = true;
    int writer_nice = 10;  ///< niceness of the writer thread (lower priority than the cycle)
  };

  /// Monotonic counters (never decremented; saturate at 2^32 - 1).
  struct Counters {
    std::uint32_t blocks_written = 0;
    std::uint32_t records_written = 0;
    std::uint32_t bytes_written = 0;       ///< journal + snapshot bytes (saturates at 4 GiB)
    std::uint32_t fsyncs = 0;
    std::uint32_t snapshots = 0;
    std::uint32_t ring_overflows = 0;      ///< changes dropped at a full ring
    std::uint32_t resync_laps = 0;         ///< resync laps started by overflows
    std::uint32_t resync_cells = 0;        ///< cells re-sent by resync_step()
    std::uint32_t invalid_changes = 0;     ///< record_change() with an index outside the map
    std::uint32_t write_errors = 0;        ///< failed write/fsync/rename/truncate
    std::uint32_t read_errors = 0;         ///< failed reads during restore
    std::uint32_t files_rejected = 0;      ///< corrupt or foreign files set aside
    std::uint32_t journal_torn_tails = 0;  ///< restores that stopped at a torn block (normal)
  };

  struct Faults {
    bool storage = false;            ///< storage is failing now (cleared by the next success)
    bool snapshot_rejected = false;  ///< latched by restore(): snapshot set aside
    bool journal_rejected = false;   ///< latched by restore(): journal set aside
  };

  /// The map's geodetic origin (WGS84 degrees, metres above the ellipsoid).
  struct Datum {
    double latitude_deg = 0.0;
    double longitude_deg = 0.0;
    double height_m = 0.0;
  };

  enum class SnapshotState : std::uint8_t { kMissing, kLoaded, kRejected };
  struct RestoreReport {
    SnapshotState snapshot = SnapshotState::kMissing;
    std::uint64_t generation = 0;
    std::uint32_t blocks_replayed = 0;
    std::uint32_t records_replayed = 0;
    bool torn_tail = false;         ///< replay stopped at a torn/corrupt block (normal)
    bool stale_journal = false;     ///< journal of an older generation ignored (normal)
    bool journal_rejected = false;  ///< journal set aside (foreign or newer: nothing applied)
    bool journal_corrupt = false;   ///< a bad block mid-journal: its valid prefix was applied,
                                    ///< the file set aside and a fresh snapshot written
    std::int64_t processed_cells = 0;  ///< restored cells with >= 1 pass
    bool datum_present = false;     ///< map.datum read: the restored cells are in its frame
    Datum datum;
    bool datum_rejected = false;    ///< map.datum corrupt: set aside
  };

  /// Checks a configuration; empty string when valid, else a message. Start-up only.
  static std::string validate(const Config& config);

  /// Allocates the shadow map (width*height bytes), the ring and one block buffer; start-up
  /// only. `files` and `clock` must outlive the store. The config must be valid.
  CoverageStore(const Config& config, FileOps& files, const core::Clock& clock);
  /// Stops the writer thread if running (see stop()).
  ~CoverageStore();
  CoverageStore(const CoverageStore&) = delete;
  CoverageStore& operator=(const CoverageStore&) = delete;

  /// Start-up, before start(): reads the snapshot into the shadow, replays the journal, sets
  /// corrupt/foreign files aside and opens the journal for appending. Cost: reads both files
  /// (linear in the map size + journal size); allocates only file-name strings. Not while the
  /// writer thread runs (then it returns an empty report and does nothing).
  RestoreReport restore();

  /// The restored (shadow) map, width*height bytes: load it into the live map between
  /// restore() and start(), or read it after stop(). Not while the writer thread runs.
  /// Constant time.
  const std::uint8_t* cells() const { return shadow_.get(); }
  std::size_t cell_count() const { return cells_; }

  /// Starts the writer thread (allocation: the thread, start-up only) at `writer_nice`.
  /// False if restore() has not run or the thread already runs.
  bool start();
  /// Drains the ring, writes the last block, fsyncs, snapshots if snapshot_on_stop, joins.
  /// Cost: one block write + fsync (+ one snapshot). Idempotent.
  void stop();

  // --- cycle thread (single producer) -----------------------------------------------------

  /// Records that cell `index` (= j * width + i) now has `passes` passes. Constant time, no
  /// allocation, never blocks, no system call. A full ring drops the change, counts an
  /// overflow and starts a resync lap.
  void record_change(std::uint32_t index, std::uint8_t passes) {
    if (index >= cells_) {
      invalid_changes_.inc();
      return;
    }
    if (!ring_.push(pack(index, passes))) {
      ring_overflows_.inc();
      start_resync_lap();
    }
  }

  /// Hands the map's datum to the writer, which persists it once (retrying after a storage
  /// error). Ignored while a previous hand-off is still pending or when it equals the datum on
  /// disk. Constant time, no allocation, no system call.
  void set_datum(const Datum& d) {
    if (datum_pending_.load(std::memory_order_acquire)) return;
    if (datum_on_disk_.load(std::memory_order_acquire) && same_datum(d, disk_datum_)) return;
    pending_datum_ = d;
    datum_pending_.store(true, std::memory_order_release);
  }
  /// map.datum is on disk (restored or written). Any thread.
  bool datum_persisted() const { return datum_on_disk_.load(std::memory_order_acquire); }

  /// Starts a resync lap without an overflow (e.g. after a change the caller could not track).
  /// Constant time.
  void request_resync() { start_resync_lap(); }
  /// A resync lap is unfinished. Constant time.
  bool resync_pending() const { return resync_remaining_ != 0; }

  /// Once per cycle: if a resync lap is pending, re-sends up to resync_cells_per_cycle cells
  /// from the cursor, reading each live value as `read(i, j)` (-> uint8_t). Stops early when
  /// only a quarter of the ring is free. Cost: O(resync_cells_per_cycle) calls of read; no
  /// allocation. Returns the cells sent.
  template <typename ReadCell>
  std::uint32_t resync_step(ReadCell&& read);

  // --- writer (thread, or called by hand in tests) ----------------------------------------

  /// One writer iteration at time `now_us`: drains the ring (at most its capacity) into the
  /// shadow, writes the changed cells as journal blocks, fsyncs when due, snapshots when due,
  /// retries after a storage error. The writer thread calls it every poll period; tests may
  /// call it by hand instead of start() (then from one thread only). No allocation; system
  /// calls only (one write per block, at most one fsync, a snapshot = linear in the map).
  void writer_step(core::TimeUs now_us);
  /// Writes a snapshot now (writer context). Linear in the map size. True on success.
  bool snapshot_now(core::TimeUs now_us);

  // --- any thread: constant time, no allocation ---------------------------------------------
  Counters counters() const;
  Faults faults() const;
  const Config& config() const { return config_; }
  /// Generation of the snapshot the journal currently extends (writer's view; relaxed).
  std::uint64_t generation() const { return generation_.load(std::memory_order_relaxed); }

 private:
  static std::uint64_t pack(std::uint32_t index, std::uint8_t passes) {
    return static_cast<std::uint64_t>(index) << 8 | passes;
  }
  void start_resync_lap() {
    if (resync_remaining_ == 0) resync_laps_.inc();
    resync_remaining_ = cells_;
  }

  static bool same_datum(const Datum& a, const Datum& b) {
    return a.latitude_deg == b.latitude_deg && a.longitude_deg == b.longitude_deg &&
           a.height_m == b.height_m;
  }
  // writer internals
  bool write_datum(const Datum& d);
  void drain(core::TimeUs now_us);
  void flush_block(core::TimeUs now_us);
  bool write_all(int fd, const void* data, std::size_t n);
  void storage_failed(core::TimeUs now_us);
  bool reset_journal();
  void run();
  // restore internals
  bool set_aside(const std::string& path);
  bool load_snapshot(int fd);
  std::int64_t replay_journal(int fd, RestoreReport& report);

  Config config_;
  FileOps& files_;
  const core::Clock& clock_;
  std::size_t cells_;
  std::uint32_t width_;
  std::uint32_t geometry_tag_;
  std::string snap_path_, snap_tmp_path_, journal_path_, datum_path_, datum_tmp_path_;

  // cycle thread
  SpscRing<std::uint64_t> ring_;
  std::size_t resync_remaining_ = 0;
  std::uint32_t resync_i_ = 0, resync_j_ = 0;

  // writer thread
  std::unique_ptr<std::uint8_t[]> shadow_;
  std::unique_ptr<std::uint8_t[]> block_;
  std::uint32_t block_records_ = 0;
  int journal_fd_ = -1;
  bool journal_ok_ = false;  ///< journal is consistent and may be appended to
  bool journal_dirty_ = false;
  std::uint32_t next_sequence_ = 0;
  std::uint64_t journal_bytes_ = 0;
  core::TimeUs last_fsync_us_ = 0;
  core::TimeUs last_snapshot_us_ = 0;
  core::TimeUs last_failure_us_ = 0;
  bool restored_ = false;
  std::atomic<std::uint64_t> generation_{0};

  // datum hand-off: the cycle writes pending_datum_ then releases the flag; the writer
  // acquires it, persists, and clears it. disk_datum_ is written before datum_on_disk_ is set.
  Datum pending_datum_;
  std::atomic<bool> datum_pending_{false};
  Datum disk_datum_;
  std::atomic<bool> datum_on_disk_{false};
  core::TimeUs datum_retry_us_ = 0;  ///< writer: next attempt after a failed write

  std::thread thread_;
  std::atomic<bool> stop_requested_{false};

  // counters, each written by one thread
  SharedCounter blocks_written_, records_written_, bytes_written_, fsyncs_, snapshots_,
      ring_overflows_, resync_laps_, resync_cells_, invalid_changes_, write_errors_,
      read_errors_, files_rejected_, journal_torn_tails_;
  std::atomic<bool> storage_fault_{false};
  bool snapshot_rejected_ = false;  // written by restore() before start()
  bool journal_rejected_ = false;
};

template <typename ReadCell>
std::uint32_t CoverageStore::resync_step(ReadCell&& read) {
  if (resync_remaining_ == 0) return 0;
  std::size_t room = ring_.free_slots();
  const std::size_t reserve = ring_.capacity() / 4;
  room = room > reserve ? room - reserve : 0;
  std::size_t budget = config_.resync_cells_per_cycle;
  if (budget > room) budget = room;
  if (budget > resync_remaining_) budget = resync_remaining_;
  const std::uint32_t height = static_cast<std::uint32_t>(config_.height_cells);
  std::uint32_t sent = 0;
  for (; sent < budget; ++sent) {
    const std::uint8_t v = static_cast<std::uint8_t>(
        read(static_cast<std::int64_t>(resync_i_), static_cast<std::int64_t>(resync_j_)));
    ring_.push(pack(resync_j_ * width_ + resync_i_, v));  // room was reserved above
    if (++resync_i_ == width_) {
      resync_i_ = 0;
      if (++resync_j_ == height) resync_j_ = 0;
    }
  }
  resync_remaining_ -= sent;
  resync_cells_.inc(sent);
  return sent;
}

}  // namespace fg::io
