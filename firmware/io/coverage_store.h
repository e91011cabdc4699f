// Crash-safe persistence of the global pass-count map: a snapshot plus an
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
//                     must map in the same frame. Written by the writer (tmp, fsync, rename,
//                     fsync dir) when the cycle hands it over, and again after a loss.
//   storage.faults    the fault record (40 B: magic "FGFR", version u16 = 1, size u16 = 40,
//                     kinds u16 = 6, reserved u16, one u32 occurrence count per FaultKind,
//                     CRC-32 u32 over the first 36 bytes): what went wrong in earlier runs,
//                     kept until clear_previous_faults(). Written atomically by the writer.
//   archive-<slot>.field  the map of a previous field (new field, request_new_field()): header
//                     (64 B: magic "FGFA", version u16 = 1, header size u16 = 64, archive
//                     number u32, flags u32 (bit 0: datum present), resolution f64 bits, width
//                     u32, height u32, processed cells u64, datum latitude, longitude, height
//                     as f64 bits) + width*height pass counts + CRC-32 u32 over header and
//                     cells. Archive numbers count 1, 2, ... across runs; number n goes to slot
//                     (n - 1) % field_archives, replacing the oldest archive. Written through
//                     archive.field.tmp (write, fsync, rename, fsync dir).
//   *.tmp             a file being written (write, fsync, rename, fsync dir); never read,
//                     removed by restore() (left behind by a crash).
//   *.rejected-<n>    a corrupt, foreign or unplaceable file set aside; never deleted.
//
// Generations: no snapshot = generation 0 (empty map). Each snapshot gets generation + 1 and
// restarts the journal (truncated, sequence 0). Restore loads the snapshot and replays the
// journal blocks of the same generation with increasing sequence numbers. A bad block does not
// end the replay: the scan resynchronises on the next valid block (magic, geometry tag, CRC,
// same generation, a higher sequence) and replays every intact block after it; the records of
// skipped blocks are lost (those cells keep the snapshot's or an earlier block's value, never a
// value that was not written) and counted (blocks_lost from the sequence gaps, bytes_skipped).
//   - Torn tail (normal, no fault): bad bytes only at the end, starting like a block (its magic,
//     or zeros after a power cut) and with nothing but zeros beyond one block: a crash mid-write.
//     The journal is cut there and appended to.
//   - Damage (fault): bad bytes followed by a valid block, a bad first header, or more than a
//     block of non-zero garbage at the end. The intact blocks are applied, a snapshot makes them
//     durable and the damaged file is then set aside (kept until that snapshot succeeds).
//   - Stale blocks (older generation: a crash between a snapshot's rename and the journal reset)
//     are ignored. A journal whose first valid block is newer than the snapshot, or with no
//     valid block at all, is set aside unapplied (journal_rejected).
// The scan reads each byte once and checks a candidate block's CRC from prefix CRC registers in
// O(log n) (crc32_zeros), so restore is linear in the journal size whatever its content.
//
// Datum (require_datum, set by the daemon: its map is always GNSS-anchored): a restored map
// with processed cells but no valid map.datum cannot be placed. Its snapshot and journal (and a
// corrupt datum) are set aside, the map starts empty, the fault is raised and recorded. The
// operator's way back: `fieldgridd --state-dir DIR --set-datum LAT,LON,HEIGHT`
// (write_datum_file(), refused while a valid datum exists) after renaming the files back.
// While require_datum holds and no datum is known, the writer keeps changes in its shadow only
// (no journal, no snapshot) so that cells never reach the disk ahead of their datum.
//
// Durability: kill -9 loses only what is still in the ring or the writer's block buffer (at
// most one poll period, 50 ms by default, or the length of a snapshot being written); a power
// cut additionally loses what was written since the last fsync (fsync_interval, 500 ms).
//
// Threads: the cycle thread (the single producer) calls record_change(), resync_step(),
// set_datum() and clear_previous_faults(); the writer thread (start()/stop()) owns the files and
// the shadow copy. Counters, fault flags and the fault record may be read from any thread.
//
// Ring overflow (writer stalled on a slow disk for longer than the ring lasts): the change is
// dropped, counted, and a resync lap starts: resync_step(), called once per cycle, re-sends
// up to resync_cells_per_cycle cells of the live map from a cursor through the ring (keeping a
// quarter of the ring free for real changes), wrapping around until every cell has been sent
// once after the last overflow. Because the ring is FIFO and a cell's record always carries
// its absolute live value, the shadow equals the live map once a lap completes without a new
// overflow (a new overflow restarts the lap). The writer journals only records that differ
// from its shadow, so a lap over an unchanged map writes nothing. A lap unfinished at stop()
// is completed from the live map passed to stop().
//
// Storage errors (ENOSPC, EIO, EROFS): counted, `storage` fault set, the writer keeps draining
// the ring into its shadow (nothing is lost in memory) and stops appending (the journal may end
// in a torn block); every retry_interval it tries a repair (directory, datum, snapshot), which
// rewrites everything and clears the fault (held at least fault_min_active so a 1 s DM1 shows it).
//
// Lost state directory: every poll the writer compares the directory's identity (st_dev,
// st_ino; the directory is held open so its inode cannot be renumbered) and those of its open
// journal and of the snapshot and datum it wrote with what the paths name (5 stat calls). A
// directory removed or replaced, or a file of ours removed or replaced under it, raises the fault
// and is repaired at once from the shadow: the directory is created again, anything foreign in a
// replaced directory is set aside, the datum, a snapshot and a fresh journal are written. Counted
// (state_dir_losses) and recorded (kStateDirLost).
//
// New field (request_new_field(), the cycle thread): a marker in the ring splits the changes
// into the old field's (before it) and the new field's (after it). At the marker the writer
// stops draining, writes the shadow (= the old field, whole) as an archive, then zeroes the
// shadow and writes an empty snapshot of a new generation, which restarts the journal; then it
// drains on. A crash or power cut before the archive's rename leaves the old field current
// (snapshot + journal; the new field's changes were never written); after it, the old field is
// whole in the archive (and, until the new snapshot's rename, still current too). A failed
// archive write counts a write error, raises the storage fault and is retried every
// retry_interval; the new field's changes wait in the ring (an overflow starts a resync lap as
// always). A final save with the archive still unwritten saves the old field and drops the new
// field's changes (the command was never acknowledged).
//
// Known limits: a snapshot is written by the writer thread itself, so changes arriving while it
// runs wait in the ring (8 Mi cells: ~20 ms on ext4 here; an SD card's fsync can take longer, and
// a kill during it loses those changes). If the directory fsync after the snapshot's rename fails
// AND power is then cut, the journal written since can be set aside as newer than the snapshot.
// The fault record of a failed final save is written only if the directory still accepts it;
// the exit status is the reliable report (docs/deployment.md).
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
  static constexpr std::size_t kMaxBlockBytes =
      kBlockHeaderBytes + kMaxRecordsPerBlock * kRecordBytes;
  static constexpr std::size_t kDatumBytes = 36;
  static constexpr std::size_t kFaultRecordBytes = 40;
  static constexpr std::size_t kArchiveHeaderBytes = 64;
  static constexpr std::uint32_t kMaxFieldArchives = 64;

  struct Config {
    std::string state_dir;       ///< created (one level) if missing
    double resolution_m = 0.25;  ///< geometry: must equal the live map's
    std::int32_t width_cells = 4096;
    std::int32_t height_cells = 4096;
    std::size_t ring_capacity = 1u << 16;             ///< records (8 B each), power of two
    std::uint32_t records_per_block = 4096;           ///< journal block size limit
    core::TimeUs poll_period_us = 50'000;             ///< writer wake-up: drain, write a block
    core::TimeUs fsync_interval_us = 500'000;         ///< at most one journal fsync per interval
    core::TimeUs snapshot_interval_us = 300'000'000;  ///< periodic snapshot
    std::uint64_t snapshot_journal_bytes = 4u << 20;  ///< ... or when the journal is larger
    core::TimeUs retry_interval_us = 1'000'000;       ///< after a storage error
    core::TimeUs fault_min_active_us = 2'000'000;     ///< a raised storage fault stays this long
    std::uint32_t resync_cells_per_cycle = 16384;
    bool snapshot_on_stop = true;
    /// A map with cells needs its datum: without one it is set aside at restore, and the writer
    /// writes no cells before a datum is known (the daemon sets it; tests of the store alone
    /// leave it off).
    bool require_datum = false;
    int writer_nice = 10;  ///< niceness of the writer thread (lower priority than the cycle)
    std::uint32_t field_archives = 8;  ///< archive slots of previous fields, 1..kMaxFieldArchives
  };

  /// Monotonic counters (never decremented; saturate at 2^32 - 1).
  struct Counters {
    std::uint32_t blocks_written = 0;
    std::uint32_t records_written = 0;
    std::uint32_t bytes_written = 0;  ///< journal + snapshot bytes (saturates at 4 GiB)
    std::uint32_t fsyncs = 0;
    std::uint32_t snapshots = 0;
    std::uint32_t ring_overflows = 0;       ///< changes dropped at a full ring
    std::uint32_t resync_laps = 0;          ///< resync laps started by overflows
    std::uint32_t resync_cells = 0;         ///< cells re-sent by resync_step()
    std::uint32_t invalid_changes = 0;      ///< record_change() with an index outside the map
    std::uint32_t write_errors = 0;         ///< failed write/fsync/rename/truncate/mkdir
    std::uint32_t read_errors = 0;          ///< failed reads during restore
    std::uint32_t files_rejected = 0;       ///< corrupt, foreign or unplaceable files set aside
    std::uint32_t journal_torn_tails = 0;   ///< restores that stopped at a torn block (normal)
    std::uint32_t journal_blocks_lost = 0;  ///< blocks missing from damaged journals at restore
    std::uint32_t state_dir_losses = 0;     ///< state directory (or a file of ours) vanished
    std::uint32_t archives_written = 0;     ///< previous fields archived (new field)
    std::uint32_t archive_failures = 0;     ///< failed attempts to write an archive
  };

  /// What is persisted in storage.faults: occurrences per kind, across runs, until cleared.
  /// The daemon reports them as previously active DTCs (DM2) and clears them on DM3.
  enum class FaultKind : std::uint8_t {
    kSnapshotSetAside,  ///< a corrupt or foreign snapshot set aside at restore
    kJournalDamaged,    ///< a journal with damaged blocks (some lost) or set aside at restore
    kDatumSetAside,     ///< map.datum corrupt, or missing for a map with cells (map set aside)
    kFinalSaveFailed,   ///< the save at stop failed (recorded if the directory still took it)
    kStateDirLost,      ///< the state directory or a file of ours vanished while running
    kWriteErrors,       ///< an episode of failing writes (counted once until repaired)
    kCount
  };
  static constexpr std::size_t kFaultKinds = static_cast<std::size_t>(FaultKind::kCount);
  struct FaultCounts {
    std::uint32_t count[kFaultKinds] = {};
    std::uint32_t of(FaultKind k) const { return count[static_cast<std::size_t>(k)]; }
    bool any() const {
      for (std::uint32_t c : count) {
        if (c != 0) return true;
      }
      return false;
    }
  };
  /// "snapshot set aside", ... (for event lines). Constant time.
  static const char* fault_kind_name(FaultKind k);

  /// This run's faults (the record above is the history).
  struct Faults {
    bool storage = false;            ///< storage is failing now (cleared by a repair, held
                                     ///< at least fault_min_active)
    bool snapshot_rejected = false;  ///< latched by restore(): snapshot set aside
    bool journal_rejected = false;   ///< latched by restore(): journal damaged or set aside
    bool datum_rejected = false;     ///< latched by restore(): map.datum corrupt or missing for
                                     ///< a map with cells: set aside
    bool state_dir_lost = false;     ///< latched: the directory or a file of ours vanished
    bool final_save_failed = false;  ///< latched by stop()
    bool any() const {
      return storage || snapshot_rejected || journal_rejected || datum_rejected || state_dir_lost ||
             final_save_failed;
    }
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
    bool torn_tail = false;  ///< the journal ended in a torn block, cut off (normal)
    std::uint64_t torn_tail_bytes = 0;
    bool stale_journal = false;         ///< journal of an older generation ignored (normal)
    bool journal_rejected = false;      ///< journal set aside unapplied (foreign, newer, no valid
                                        ///< block, or extending a rejected snapshot)
    bool journal_corrupt = false;       ///< damaged: its intact blocks were applied, a snapshot
                                        ///< written and the file set aside
    std::uint32_t damaged_regions = 0;  ///< runs of bad bytes skipped (not the torn tail)
    std::uint64_t bytes_skipped = 0;    ///< their bytes
    std::uint32_t blocks_lost = 0;      ///< sequence numbers missing before or between the
                                        ///< replayed blocks: those blocks' records are lost
    std::int64_t processed_cells = 0;   ///< restored cells with >= 1 pass
    bool datum_present = false;         ///< map.datum read: the restored cells are in its frame
    Datum datum;
    bool datum_rejected = false;         ///< map.datum corrupt: set aside
    bool map_without_datum = false;      ///< cells but no valid datum (require_datum): the snapshot
                                         ///< and journal were set aside, the map starts empty
    std::int64_t set_aside_cells = 0;    ///< processed cells of that map
    std::string set_aside;               ///< the names given to files set aside, space-separated
    std::uint32_t last_archive = 0;      ///< highest archive number found (0: none)
    FaultCounts recorded_faults;         ///< storage.faults, including this restore's findings
    bool fault_record_rejected = false;  ///< storage.faults corrupt: set aside, counts from 0
  };

  /// The outcome of the final save (stop()).
  struct StopReport {
    bool saved = true;              ///< everything the writer held is durable on disk
    bool snapshot_written = false;  ///< ... by a final snapshot (else by the fsynced journal)
    bool without_datum = false;     ///< cells saved while require_datum and no datum known
    int error = 0;                  ///< errno of the first failure, 0 if none
    const char* operation = "";     ///< what failed first: "write", "fsync", "rename", ...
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

  /// Start-up, before start(): reads the fault record, the snapshot into the shadow, replays
  /// the journal, reads the datum, sets corrupt/foreign/unplaceable files aside and opens the
  /// journal for appending (after a damaged journal: writes a snapshot first). Cost: linear in
  /// the map size + journal size; allocates file-name strings and a 0.4 MiB scan window, freed
  /// before it returns. Not while the writer thread runs (then it returns an empty report).
  RestoreReport restore();

  /// The restored (shadow) map, width*height bytes: load it into the live map between
  /// restore() and start(), or read it after stop(). Not while the writer thread runs.
  /// Constant time.
  const std::uint8_t* cells() const { return shadow_.get(); }
  std::size_t cell_count() const { return cells_; }

  /// Starts the writer thread (allocation: the thread, start-up only) at `writer_nice`.
  /// False if restore() has not run or the thread already runs.
  bool start();
  /// Cycle thread, after the last cycle: drains the ring, writes the last block, fsyncs,
  /// snapshots if snapshot_on_stop (or to repair), joins, and says whether it all reached the
  /// disk. A resync lap still pending is completed from `live_cells` (width*height bytes, the
  /// live map, no longer changing); without it the save is reported incomplete. The previous
  /// snapshot is never replaced by a partial one. Cost: one block write + fsync (+ one
  /// snapshot). Idempotent: later calls return the first report.
  StopReport stop(const std::uint8_t* live_cells = nullptr);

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

  /// Hands the map's datum to the writer, which persists it (retrying after a storage error,
  /// rewriting it after a loss). Ignored while a previous hand-off is still pending or when it
  /// equals the datum on disk. Constant time, no allocation, no system call.
  void set_datum(const Datum& d) {
    if (datum_pending_.load(std::memory_order_acquire)) return;
    if (datum_on_disk_.load(std::memory_order_acquire) && same_datum(d, disk_datum_)) return;
    pending_datum_ = d;
    datum_pending_.store(true, std::memory_order_release);
  }
  /// map.datum is on disk (restored or written). Any thread.
  bool datum_persisted() const { return datum_on_disk_.load(std::memory_order_acquire); }

  /// Asks the writer to zero the fault record (DM3: clear previously active DTCs) and write it.
  /// Constant time, no allocation, no system call; the record reads zero once the writer has
  /// done it (next poll).
  void clear_previous_faults() { clear_faults_requested_.store(true, std::memory_order_release); }
  /// The fault record as the writer holds it (restored counts + this run's). Any thread;
  /// constant time.
  FaultCounts recorded_faults() const;

  /// Starts a new field: every change recorded before belongs to the field the writer archives,
  /// every later one to the new field (see "New field" above). The caller clears its live map
  /// right after a true return. False (nothing queued) while a previous new field is pending
  /// or the ring is full. Constant time, no allocation, no system call.
  bool request_new_field() {
    if (new_field_pending() || !ring_.push(pack(kNewFieldMarker, 0))) return false;
    ++new_field_requests_;
    return true;
  }
  /// A requested new field is not archived yet. Cycle thread; constant time.
  bool new_field_pending() const {
    return new_field_requests_ != fields_archived_.load(std::memory_order_acquire);
  }
  /// Number of the latest archive written (0: none yet). Any thread; constant time.
  std::uint32_t last_archive_number() const {
    return last_archive_.load(std::memory_order_acquire);
  }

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

  /// One writer iteration at time `now_us`: checks the directory's identity, writes a pending
  /// datum, drains the ring (at most its capacity) into the shadow, writes the changed cells as
  /// journal blocks, fsyncs when due, snapshots when due, repairs after a storage error, writes
  /// the fault record when it changed. The writer thread calls it every poll period; tests may
  /// call it by hand instead of start() (then from one thread only). No allocation; system
  /// calls only (5 stat, one write per block, at most one fsync, a snapshot = linear in the map).
  void writer_step(core::TimeUs now_us);
  /// Writes a snapshot now (writer context). Linear in the map size. True on success.
  bool snapshot_now(core::TimeUs now_us);
  /// The final save (writer context; stop() runs it on the writer thread): as writer_step,
  /// then a snapshot if due at stop. `live_cells` as for stop(). Tests driving the writer by
  /// hand call it instead of stop().
  StopReport finish(core::TimeUs now_us, const std::uint8_t* live_cells = nullptr);

  // --- any thread: constant time, no allocation ---------------------------------------------
  Counters counters() const;
  Faults faults() const;
  const Config& config() const { return config_; }
  /// Generation of the snapshot the journal currently extends (writer's view; relaxed).
  std::uint64_t generation() const { return generation_.load(std::memory_order_relaxed); }

  // --- start-up tools (the operator's --set-datum) ------------------------------------------

  /// An archive file's content (read_archive_file). `cells` holds width*height pass counts.
  struct Archive {
    std::uint32_t number = 0;
    bool datum_present = false;
    Datum datum;
    double resolution_m = 0.0;
    std::uint32_t width = 0, height = 0;
    std::uint64_t processed_cells = 0;
    std::unique_ptr<std::uint8_t[]> cells;
  };
  /// Reads `state_dir`/archive-<slot>.field whole and checks it (magic, version, CRC). False if
  /// missing, unreadable or damaged. Start-up and tools only (allocates the cells).
  static bool read_archive_file(FileOps& files, const std::string& state_dir, std::uint32_t slot,
                                Archive& out);

  enum class DatumFile : std::uint8_t { kMissing, kValid, kCorrupt, kUnreadable };
  /// Reads `state_dir`/map.datum. Start-up only (allocates the path).
  static DatumFile read_datum_file(FileOps& files, const std::string& state_dir, Datum& out);
  /// Writes `state_dir`/map.datum atomically (tmp, fsync, rename, fsync dir); 0 or -errno.
  /// Start-up only.
  static int write_datum_file(FileOps& files, const std::string& state_dir, const Datum& d);

 private:
  /// A ring record that is no cell (validate() keeps the map below 2^32 - 1 cells).
  static constexpr std::uint32_t kNewFieldMarker = 0xFFFFFFFFu;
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
  enum class JournalOutcome : std::uint8_t { kClean, kTorn, kStale, kRejected, kDamaged };

  // writer internals
  bool write_datum(const Datum& d);
  void drain(core::TimeUs now_us);
  /// At the new-field marker: the archive, then the empty map of the new field. Writer.
  void start_new_field(core::TimeUs now_us);
  bool write_archive(std::uint32_t number);
  void archive_path(std::uint32_t slot, char* out, std::size_t n) const;
  void flush_block(core::TimeUs now_us);
  bool write_all(int fd, const void* data, std::size_t n);
  void note_error(std::int64_t result, const char* operation);
  void storage_failed(core::TimeUs now_us);
  void raise_fault(core::TimeUs now_us);
  void repaired();
  StopReport final_save(core::TimeUs now_us, const std::uint8_t* live_cells);
  bool reset_journal();
  bool repair(core::TimeUs now_us);
  bool check_identity();
  void hold_dir();
  void state_lost(core::TimeUs now_us);
  bool held() const;
  void bump(FaultKind k);
  bool write_fault_record();
  void run();
  // restore internals
  bool set_aside(const char* path, RestoreReport* report);
  bool load_snapshot(int fd);
  JournalOutcome replay_journal(int fd, RestoreReport& report, std::int64_t& keep_bytes,
                                std::int64_t& next_sequence);
  void load_fault_record(RestoreReport& report);

  Config config_;
  FileOps& files_;
  const core::Clock& clock_;
  std::size_t cells_;
  std::uint32_t width_;
  std::uint32_t geometry_tag_;
  std::string archive_tmp_path_;
  std::string snap_path_, snap_tmp_path_, journal_path_, datum_path_, datum_tmp_path_, faults_path_,
      faults_tmp_path_;

  // cycle thread
  SpscRing<std::uint64_t> ring_;
  std::size_t resync_remaining_ = 0;
  std::uint32_t resync_i_ = 0, resync_j_ = 0;
  std::uint32_t new_field_requests_ = 0;

  // writer thread
  std::unique_ptr<std::uint8_t[]> shadow_;
  std::int64_t shadow_processed_ = 0;  ///< cells with >= 1 pass in the shadow
  std::unique_ptr<std::uint8_t[]> block_;
  std::uint32_t block_records_ = 0;
  int journal_fd_ = -1;
  bool journal_ok_ = false;  ///< journal is consistent and may be appended to
  bool journal_dirty_ = false;
  bool journal_set_aside_pending_ = false;  ///< damaged journal: set aside by the next snapshot
  std::uint32_t next_sequence_ = 0;
  std::uint64_t journal_bytes_ = 0;
  core::TimeUs last_fsync_us_ = 0;
  core::TimeUs last_snapshot_us_ = 0;
  core::TimeUs last_failure_us_ = 0;
  bool failing_ = false;     ///< an episode of storage failure, until a repair succeeds
  bool repair_now_ = false;  ///< repair without waiting for the retry interval
  core::TimeUs fault_raised_us_ = 0;
  bool restored_ = false;
  // new field (writer): the marker was drained, the archive is still to be written
  bool archive_due_ = false;
  core::TimeUs archive_retry_us_ = 0;
  std::atomic<std::uint32_t> fields_archived_{0};  ///< requests done, compared by the cycle
  std::atomic<std::uint32_t> last_archive_{0};
  std::atomic<std::uint64_t> generation_{0};
  // identities (writer): the directory and the files we wrote, to notice them vanish
  FileId dir_id_, snap_id_, datum_id_;
  int dir_fd_ = -1;  ///< the directory held open: its inode (number) cannot be recycled
  bool have_dir_id_ = false, snap_on_disk_ = false, datum_file_on_disk_ = false;
  bool dir_lost_ = false;        ///< a loss not yet repaired: foreign files are set aside
  std::int64_t last_error_ = 0;  ///< -errno of the latest failure
  const char* last_error_op_ = "";
  std::int64_t first_error_ = 0;  ///< first failure of the final save
  const char* first_error_op_ = "";
  bool capture_first_error_ = false;

  // datum hand-off: the cycle writes pending_datum_ then releases the flag; the writer
  // acquires it, persists, and clears it. disk_datum_ is written before datum_on_disk_ is set
  // and never changed afterwards.
  Datum pending_datum_;
  std::atomic<bool> datum_pending_{false};
  Datum disk_datum_;
  std::atomic<bool> datum_on_disk_{false};
  core::TimeUs datum_retry_us_ = 0;  ///< writer: next attempt after a failed write

  // the fault record: counts written by the writer (and restore), read by anyone
  std::atomic<std::uint32_t> fault_counts_[kFaultKinds] = {};
  bool fault_record_dirty_ = false;
  core::TimeUs fault_record_retry_us_ = 0;
  std::atomic<bool> clear_faults_requested_{false};

  std::thread thread_;
  std::atomic<bool> stop_requested_{false};
  const std::uint8_t* stop_live_cells_ = nullptr;  ///< handed to the writer with stop_requested_
  bool stop_resync_pending_ = false;
  bool stopped_ = false;
  StopReport stop_report_;

  // counters, each written by one thread
  SharedCounter blocks_written_, records_written_, bytes_written_, fsyncs_, snapshots_,
      ring_overflows_, resync_laps_, resync_cells_, invalid_changes_, write_errors_, read_errors_,
      files_rejected_, journal_torn_tails_, journal_blocks_lost_, state_dir_losses_,
      archives_written_, archive_failures_;
  std::atomic<bool> storage_fault_{false};
  bool snapshot_rejected_ = false;  // written by restore() before start()
  bool journal_rejected_ = false;
  bool datum_rejected_ = false;
  std::atomic<bool> state_dir_lost_{false};
  std::atomic<bool> final_save_failed_{false};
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
