#include "io/coverage_store.h"

#include <fcntl.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <ctime>

#include "io/crc32.h"

namespace fg::io {
namespace {

constexpr std::uint32_t kSnapshotMagic = 0x53434746u;  // "FGCS"
constexpr std::uint32_t kBlockMagic = 0x314A4746u;     // "FGJ1"
constexpr std::uint16_t kSnapshotVersion = 1;
constexpr std::uint32_t kDatumMagic = 0x54444746u;  // "FGDT"
constexpr std::uint16_t kDatumVersion = 1;
constexpr std::size_t kDatumBytes = 36;

void put16(std::uint8_t* p, std::uint16_t v) {
  p[0] = static_cast<std::uint8_t>(v);
  p[1] = static_cast<std::uint8_t>(v >> 8);
}
void put32(std::uint8_t* p, std::uint32_t v) {
  for (int k = 0; k < 4; ++k) p[k] = static_cast<std::uint8_t>(v >> (8 * k));
}
void put64(std::uint8_t* p, std::uint64_t v) {
  for (int k = 0; k < 8; ++k) p[k] = static_cast<std::uint8_t>(v >> (8 * k));
}
std::uint16_t get16(const std::uint8_t* p) {
  return static_cast<std::uint16_t>(p[0] | p[1] << 8);
}
std::uint32_t get32(const std::uint8_t* p) {
  std::uint32_t v = 0;
  for (int k = 3; k >= 0; --k) v = v << 8 | p[k];
  return v;
}
std::uint64_t get64(const std::uint8_t* p) {
  std::uint64_t v = 0;
  for (int k = 7; k >= 0; --k) v = v << 8 | p[k];
  return v;
}
std::uint64_t double_bits(double d) {
  std::uint64_t b;
  std::memcpy(&b, &d, sizeof b);
  return b;
}

std::uint32_t geometry_tag(const CoverageStore::Config& c) {
  std::uint8_t g[16];
  put64(g, double_bits(c.resolution_m));
  put32(g + 8, static_cast<std::uint32_t>(c.width_cells));
  put32(g + 12, static_cast<std::uint32_t>(c.height_cells));
  return crc32(g, sizeof g);
}

/// Reads exactly n bytes unless the file ends first; returns bytes read or -errno.
std::int64_t read_full(FileOps& files, int fd, void* buf, std::size_t n) {
  auto* p = static_cast<std::uint8_t*>(buf);
  std::size_t got = 0;
  while (got < n) {
    const std::int64_t r = files.read(fd, p + got, n - got);
    if (r < 0) return r;
    if (r == 0) break;
    got += static_cast<std::size_t>(r);
  }
  return static_cast<std::int64_t>(got);
}

std::uint32_t clamp32(std::uint64_t v) {
  return v > 0xFFFFFFFFu ? 0xFFFFFFFFu : static_cast<std::uint32_t>(v);
}

}  // namespace

std::string CoverageStore::validate(const Config& c) {
  if (c.state_dir.empty()) return "coverage store: state_dir is empty";
  if (!(c.resolution_m > 0.0)) return "coverage store: resolution must be > 0";
  if (c.width_cells <= 0 || c.height_cells <= 0) return "coverage store: empty geometry";
  const std::uint64_t cells =
      static_cast<std::uint64_t>(c.width_cells) * static_cast<std::uint64_t>(c.height_cells);
  if (cells > 0xFFFFFFFFull) return "coverage store: more than 2^32 cells";
  if (c.ring_capacity < 16 || (c.ring_capacity & (c.ring_capacity - 1)) != 0) {
    return "coverage store: ring_capacity must be a power of two >= 16";
  }
  if (c.records_per_block == 0 || c.records_per_block > kMaxRecordsPerBlock) {
    return "coverage store: records_per_block must be in 1.." + std::to_string(kMaxRecordsPerBlock);
  }
  if (c.poll_period_us == 0) return "coverage store: poll period must be > 0";
  if (c.resync_cells_per_cycle == 0) return "coverage store: resync_cells_per_cycle must be > 0";
  return {};
}

CoverageStore::CoverageStore(const Config& config, FileOps& files, const core::Clock& clock)
    : config_(config),
      files_(files),
      clock_(clock),
      cells_(static_cast<std::size_t>(config.width_cells) *
             static_cast<std::size_t>(config.height_cells)),
      width_(static_cast<std::uint32_t>(config.width_cells)),
      geometry_tag_(geometry_tag(config)),
      snap_path_(config.state_dir + "/coverage.snap"),
      snap_tmp_path_(config.state_dir + "/coverage.snap.tmp"),
      journal_path_(config.state_dir + "/coverage.journal"),
      datum_path_(config.state_dir + "/map.datum"),
      datum_tmp_path_(config.state_dir + "/map.datum.tmp"),
      ring_(config.ring_capacity),
      shadow_(new std::uint8_t[cells_]()),
      block_(new std::uint8_t[kBlockHeaderBytes + kMaxRecordsPerBlock * kRecordBytes]()) {}

CoverageStore::~CoverageStore() {
  stop();
  if (journal_fd_ >= 0) files_.close(journal_fd_);
}

// ------------------------------------------------------------------------------------------
// restore

bool CoverageStore::set_aside(const std::string& path) {
  for (int n = 1; n < 1000; ++n) {
    const std::string target = path + ".rejected-" + std::to_string(n);
    const int e = files_.exists(target.c_str());
    if (e == 1) continue;
    if (e < 0 || files_.rename(path.c_str(), target.c_str()) < 0) break;
    files_rejected_.inc();
    files_.fsync_dir(config_.state_dir.c_str());
    return true;
  }
  write_errors_.inc();
  return false;
}

bool CoverageStore::load_snapshot(int fd) {
  std::uint8_t h[kSnapshotHeaderBytes];
  const std::int64_t n = read_full(files_, fd, h, sizeof h);
  if (n < 0) read_errors_.inc();
  if (n != static_cast<std::int64_t>(sizeof h)) return false;
  if (get32(h) != kSnapshotMagic || get16(h + 4) != kSnapshotVersion ||
      get16(h + 6) != kSnapshotHeaderBytes || get64(h + 8) != double_bits(config_.resolution_m) ||
      get32(h + 16) != width_ || get32(h + 20) != static_cast<std::uint32_t>(config_.height_cells) ||
      get64(h + 32) != cells_) {
    return false;  // foreign: another format, version or geometry
  }
  const std::int64_t p = read_full(files_, fd, shadow_.get(), cells_);
  std::uint8_t trailer[5];
  const std::int64_t t = p == static_cast<std::int64_t>(cells_) ? read_full(files_, fd, trailer, 5) : 0;
  if (p < 0 || t < 0) read_errors_.inc();
  const bool ok = p == static_cast<std::int64_t>(cells_) && t == 4 &&
                  crc32(shadow_.get(), cells_, crc32(h, sizeof h)) == get32(trailer);
  if (!ok) {
    std::memset(shadow_.get(), 0, cells_);
    return false;
  }
  generation_.store(get64(h + 24), std::memory_order_relaxed);
  return true;
}

// Returns the length of the valid prefix of the journal, or -1 when the journal is foreign or
// newer than the snapshot (to be set aside).
std::int64_t CoverageStore::replay_journal(int fd, RestoreReport& report) {
  const std::uint64_t gen = generation_.load(std::memory_order_relaxed);
  std::int64_t valid = 0;
  std::int64_t consumed = 0;  // bytes read past the valid prefix when the loop stops
  std::uint8_t* h = block_.get();
  for (std::uint32_t seq = 0;; ++seq) {
    const std::int64_t n = read_full(files_, fd, h, kBlockHeaderBytes);
    if (n < 0) read_errors_.inc();
    if (n == 0) return valid;  // clean end
    consumed = n > 0 ? n : 0;
    const bool first = valid == 0;
    if (n != static_cast<std::int64_t>(kBlockHeaderBytes)) break;
    const std::uint32_t magic = get32(h);
    if (magic != kBlockMagic || get32(h + 4) != geometry_tag_) {
      if (first && magic != 0) return -1;  // not our journal (zeros: torn by a power cut)
      break;
    }
    const std::uint64_t block_gen = get64(h + 8);
    if (block_gen < gen) {
      if (first) {
        report.stale_journal = true;
        return 0;
      }
      break;
    }
    if (block_gen > gen) {
      if (first) return -1;
      break;
    }
    const std::uint32_t count = get32(h + 20);
    if (get32(h + 16) != seq || count == 0 || count > kMaxRecordsPerBlock) break;
    std::uint8_t* records = h + kBlockHeaderBytes;
    const std::size_t bytes = count * kRecordBytes;
    const std::int64_t r = read_full(files_, fd, records, bytes);
    if (r < 0) read_errors_.inc();
    consumed += r > 0 ? r : 0;
    if (r != static_cast<std::int64_t>(bytes)) break;
    std::uint32_t crc = crc32(h, 24);
    crc = crc32(records, bytes, crc);
    if (crc != get32(h + 24)) break;
    bool in_range = true;
    for (std::uint32_t k = 0; k < count; ++k) in_range &= get32(records + k * kRecordBytes) < cells_;
    if (!in_range) break;
    for (std::uint32_t k = 0; k < count; ++k) {
      const std::uint8_t* rec = records + k * kRecordBytes;
      shadow_[get32(rec)] = rec[4];
    }
    ++report.blocks_replayed;
    report.records_replayed += count;
    valid += static_cast<std::int64_t>(kBlockHeaderBytes + bytes);
  }
  // A crash tears only the end: the block being written (at most one block of data) and, after
  // a power cut, zeros where unsynced blocks were allocated. Data beyond one block after the
  // valid prefix means a bad block in the middle of the journal: corrupt, not torn.
  const auto max_block =
      static_cast<std::int64_t>(kBlockHeaderBytes + config_.records_per_block * kRecordBytes);
  std::int64_t offset = consumed;  // bytes of the trailing region seen so far
  bool data_beyond_one_block = false;
  for (;;) {
    const std::int64_t m = files_.read(fd, h, kBlockHeaderBytes + kMaxRecordsPerBlock * kRecordBytes);
    if (m <= 0) break;
    for (std::int64_t k = 0; k < m && !data_beyond_one_block; ++k) {
      data_beyond_one_block = offset + k >= max_block && h[k] != 0;
    }
    offset += m;
  }
  if (data_beyond_one_block) {
    report.journal_corrupt = true;
  } else {
    report.torn_tail = true;
  }
  return valid;
}

CoverageStore::RestoreReport CoverageStore::restore() {
  RestoreReport report;
  if (thread_.joinable()) return report;
  if (journal_fd_ >= 0) {
    files_.close(journal_fd_);
    journal_fd_ = -1;
  }
  std::memset(shadow_.get(), 0, cells_);
  generation_.store(0, std::memory_order_relaxed);
  if (files_.mkdir(config_.state_dir.c_str()) < 0) write_errors_.inc();

  const int sfd = files_.open(snap_path_.c_str(), O_RDONLY, 0);
  if (sfd >= 0) {
    const bool ok = load_snapshot(sfd);
    files_.close(sfd);
    if (ok) {
      report.snapshot = SnapshotState::kLoaded;
    } else {
      report.snapshot = SnapshotState::kRejected;
      snapshot_rejected_ = true;
      set_aside(snap_path_);
    }
  } else if (sfd != -ENOENT) {
    read_errors_.inc();
    report.snapshot = SnapshotState::kRejected;
    snapshot_rejected_ = true;
    set_aside(snap_path_);
  }

  std::int64_t valid = 0;
  const int jfd = files_.open(journal_path_.c_str(), O_RDONLY, 0);
  if (jfd >= 0) {
    std::uint8_t probe;
    if (report.snapshot == SnapshotState::kRejected) {
      // Its blocks extend a snapshot we no longer have: keep them aside, unread.
      valid = read_full(files_, jfd, &probe, 1) == 0 ? 0 : -1;
    } else {
      valid = replay_journal(jfd, report);
    }
    files_.close(jfd);
    if (valid < 0) {
      report.journal_rejected = true;
      journal_rejected_ = true;
      report.blocks_replayed = 0;
      report.records_replayed = 0;
      report.torn_tail = false;
      set_aside(journal_path_);  // rejected only at its first block: nothing was applied
      valid = 0;
    }
    if (report.torn_tail) journal_torn_tails_.inc();
    if (report.journal_corrupt) {
      // Keep what it holds (the valid prefix is in the shadow), set the file aside, and make
      // the shadow durable below with a snapshot before anything is appended again.
      journal_rejected_ = true;
      set_aside(journal_path_);
      valid = 0;
    }
  } else if (jfd != -ENOENT) {
    read_errors_.inc();
  }
  report.generation = generation_.load(std::memory_order_relaxed);

  datum_on_disk_.store(false, std::memory_order_release);
  const int dfd = files_.open(datum_path_.c_str(), O_RDONLY, 0);
  if (dfd >= 0) {
    std::uint8_t d[kDatumBytes + 1];
    const std::int64_t n = read_full(files_, dfd, d, sizeof d);
    files_.close(dfd);
    if (n == static_cast<std::int64_t>(kDatumBytes) && get32(d) == kDatumMagic &&
        get16(d + 4) == kDatumVersion && get16(d + 6) == kDatumBytes &&
        get32(d + 32) == crc32(d, 32)) {
      auto f64 = [](const std::uint8_t* p) {
        const std::uint64_t bits = get64(p);
        double v;
        std::memcpy(&v, &bits, sizeof v);
        return v;
      };
      report.datum_present = true;
      report.datum = {f64(d + 8), f64(d + 16), f64(d + 24)};
      disk_datum_ = report.datum;
      datum_on_disk_.store(true, std::memory_order_release);
    } else {
      if (n < 0) read_errors_.inc();
      report.datum_rejected = true;
      set_aside(datum_path_);
    }
  } else if (dfd != -ENOENT) {
    read_errors_.inc();
  }

  // Append after the valid prefix: a torn tail or stale blocks are cut off first.
  journal_fd_ = files_.open(journal_path_.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
  journal_ok_ = journal_fd_ >= 0 && files_.ftruncate(journal_fd_, valid) >= 0;
  if (!journal_ok_) storage_failed(clock_.now_us());
  next_sequence_ = report.stale_journal ? 0 : report.blocks_replayed;
  journal_bytes_ = static_cast<std::uint64_t>(valid);
  block_records_ = 0;
  last_fsync_us_ = last_snapshot_us_ = clock_.now_us();
  restored_ = true;
  if (report.journal_corrupt && !snapshot_now(clock_.now_us())) storage_failed(clock_.now_us());

  std::int64_t processed = 0;
  for (std::size_t k = 0; k < cells_; ++k) processed += shadow_[k] != 0;
  report.processed_cells = processed;
  return report;
}

// ------------------------------------------------------------------------------------------
// writer

bool CoverageStore::write_all(int fd, const void* data, std::size_t n) {
  const auto* p = static_cast<const std::uint8_t*>(data);
  while (n > 0) {
    const std::int64_t w = files_.write(fd, p, n);
    if (w <= 0) return false;
    p += w;
    n -= static_cast<std::size_t>(w);
    bytes_written_.inc(clamp32(static_cast<std::uint64_t>(w)));
  }
  return true;
}

void CoverageStore::storage_failed(core::TimeUs now_us) {
  write_errors_.inc();
  storage_fault_.store(true, std::memory_order_relaxed);
  journal_ok_ = false;  // the journal may end in a torn block: only a snapshot repairs it
  last_failure_us_ = now_us;
}

void CoverageStore::flush_block(core::TimeUs now_us) {
  if (block_records_ == 0) return;
  const std::uint32_t count = block_records_;
  block_records_ = 0;
  if (!journal_ok_) return;  // the shadow holds the changes; the repairing snapshot saves them
  std::uint8_t* h = block_.get();
  put32(h, kBlockMagic);
  put32(h + 4, geometry_tag_);
  put64(h + 8, generation_.load(std::memory_order_relaxed));
  put32(h + 16, next_sequence_);
  put32(h + 20, count);
  const std::size_t bytes = kBlockHeaderBytes + count * kRecordBytes;
  std::uint32_t crc = crc32(h, 24);
  crc = crc32(h + kBlockHeaderBytes, count * kRecordBytes, crc);
  put32(h + 24, crc);
  if (!write_all(journal_fd_, h, bytes)) {
    storage_failed(now_us);
    return;
  }
  ++next_sequence_;
  journal_bytes_ += bytes;
  journal_dirty_ = true;
  blocks_written_.inc();
  records_written_.inc(count);
}

void CoverageStore::drain(core::TimeUs now_us) {
  std::uint64_t rec;
  const std::uint32_t limit = config_.records_per_block;
  for (std::size_t k = 0; k < ring_.capacity() && ring_.pop(rec); ++k) {
    const auto index = static_cast<std::uint32_t>(rec >> 8);
    const auto passes = static_cast<std::uint8_t>(rec);
    if (shadow_[index] == passes) continue;  // e.g. a resync of an unchanged cell
    shadow_[index] = passes;
    std::uint8_t* r = block_.get() + kBlockHeaderBytes + block_records_ * kRecordBytes;
    put32(r, index);
    r[4] = passes;
    if (++block_records_ == limit) flush_block(now_us);
  }
  flush_block(now_us);
}

bool CoverageStore::reset_journal() {
  if (journal_fd_ >= 0) {
    if (files_.ftruncate(journal_fd_, 0) >= 0) return true;
    files_.close(journal_fd_);
  }
  journal_fd_ = files_.open(journal_path_.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_TRUNC, 0644);
  return journal_fd_ >= 0;
}

bool CoverageStore::snapshot_now(core::TimeUs now_us) {
  block_records_ = 0;  // pending changes are in the shadow, hence in the snapshot
  last_snapshot_us_ = now_us;
  const std::uint64_t gen = generation_.load(std::memory_order_relaxed) + 1;
  std::uint8_t h[kSnapshotHeaderBytes] = {};
  put32(h, kSnapshotMagic);
  put16(h + 4, kSnapshotVersion);
  put16(h + 6, kSnapshotHeaderBytes);
  put64(h + 8, double_bits(config_.resolution_m));
  put32(h + 16, width_);
  put32(h + 20, static_cast<std::uint32_t>(config_.height_cells));
  put64(h + 24, gen);
  put64(h + 32, cells_);
  std::uint8_t trailer[4];
  put32(trailer, crc32(shadow_.get(), cells_, crc32(h, sizeof h)));

  const int fd = files_.open(snap_tmp_path_.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  bool ok = fd >= 0 && write_all(fd, h, sizeof h) && write_all(fd, shadow_.get(), cells_) &&
            write_all(fd, trailer, sizeof trailer) && files_.fsync(fd) >= 0;
  if (fd >= 0) ok = files_.close(fd) >= 0 && ok;
  if (ok) ok = files_.rename(snap_tmp_path_.c_str(), snap_path_.c_str()) >= 0;
  if (!ok) {
    files_.unlink(snap_tmp_path_.c_str());  // our own temporary; the old snapshot stays
    storage_failed(now_us);
    return false;
  }
  // From here the snapshot on disk is generation `gen`: the journal must follow it.
  generation_.store(gen, std::memory_order_relaxed);
  next_sequence_ = 0;
  journal_bytes_ = 0;
  journal_dirty_ = false;
  snapshots_.inc();
  if (files_.fsync_dir(config_.state_dir.c_str()) < 0 || !reset_journal()) {
    storage_failed(now_us);
    return false;
  }
  fsyncs_.inc();
  journal_ok_ = true;
  last_fsync_us_ = now_us;
  storage_fault_.store(false, std::memory_order_relaxed);
  return true;
}

bool CoverageStore::write_datum(const Datum& datum) {
  std::uint8_t d[kDatumBytes] = {};
  put32(d, kDatumMagic);
  put16(d + 4, kDatumVersion);
  put16(d + 6, static_cast<std::uint16_t>(kDatumBytes));
  put64(d + 8, double_bits(datum.latitude_deg));
  put64(d + 16, double_bits(datum.longitude_deg));
  put64(d + 24, double_bits(datum.height_m));
  put32(d + 32, crc32(d, 32));
  const int fd = files_.open(datum_tmp_path_.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  bool ok = fd >= 0 && write_all(fd, d, sizeof d) && files_.fsync(fd) >= 0;
  if (fd >= 0) ok = files_.close(fd) >= 0 && ok;
  ok = ok && files_.rename(datum_tmp_path_.c_str(), datum_path_.c_str()) >= 0 &&
       files_.fsync_dir(config_.state_dir.c_str()) >= 0;
  if (!ok) {
    files_.unlink(datum_tmp_path_.c_str());
    write_errors_.inc();
    return false;
  }
  disk_datum_ = datum;
  datum_on_disk_.store(true, std::memory_order_release);
  return true;
}

void CoverageStore::writer_step(core::TimeUs now_us) {
  // The datum first: journal records written after it are in its frame.
  if (datum_pending_.load(std::memory_order_acquire) && now_us >= datum_retry_us_) {
    if (write_datum(pending_datum_)) {
      datum_pending_.store(false, std::memory_order_release);
    } else {
      storage_fault_.store(true, std::memory_order_relaxed);
      datum_retry_us_ = now_us + config_.retry_interval_us;
    }
  }
  drain(now_us);
  if (!journal_ok_) {
    if (now_us - last_failure_us_ >= config_.retry_interval_us) snapshot_now(now_us);
    return;
  }
  if (journal_dirty_ && now_us - last_fsync_us_ >= config_.fsync_interval_us) {
    last_fsync_us_ = now_us;
    if (files_.fsync(journal_fd_) < 0) {
      storage_failed(now_us);
      return;
    }
    fsyncs_.inc();
    journal_dirty_ = false;
  }
  if (journal_bytes_ >= config_.snapshot_journal_bytes ||
      now_us - last_snapshot_us_ >= config_.snapshot_interval_us) {
    snapshot_now(now_us);
  }
}

void CoverageStore::run() {
  // Lower priority than the cycle; failure (e.g. a sandbox) is harmless.
  setpriority(PRIO_PROCESS, static_cast<id_t>(syscall(SYS_gettid)), config_.writer_nice);
  while (!stop_requested_.load(std::memory_order_acquire)) {
    const core::TimeUs t0 = clock_.now_us();
    writer_step(t0);
    const core::TimeUs spent = clock_.now_us() - t0;
    if (spent < config_.poll_period_us) {
      const core::TimeUs rest = config_.poll_period_us - spent;
      timespec ts{static_cast<time_t>(rest / 1'000'000),
                  static_cast<long>((rest % 1'000'000) * 1000)};
      nanosleep(&ts, nullptr);
    }
  }
  const core::TimeUs now = clock_.now_us();
  if (datum_pending_.load(std::memory_order_acquire) && write_datum(pending_datum_)) {
    datum_pending_.store(false, std::memory_order_release);
  }
  drain(now);
  if (journal_ok_ && journal_dirty_) {
    if (files_.fsync(journal_fd_) < 0) {
      storage_failed(now);
    } else {
      fsyncs_.inc();
      journal_dirty_ = false;
    }
  }
  if (config_.snapshot_on_stop || !journal_ok_) snapshot_now(now);
}

bool CoverageStore::start() {
  if (!restored_ || thread_.joinable()) return false;
  stop_requested_.store(false, std::memory_order_release);
  thread_ = std::thread([this] { run(); });
  return true;
}

void CoverageStore::stop() {
  if (!thread_.joinable()) return;
  stop_requested_.store(true, std::memory_order_release);
  thread_.join();
}

CoverageStore::Counters CoverageStore::counters() const {
  Counters c;
  c.blocks_written = blocks_written_.value();
  c.records_written = records_written_.value();
  c.bytes_written = bytes_written_.value();
  c.fsyncs = fsyncs_.value();
  c.snapshots = snapshots_.value();
  c.ring_overflows = ring_overflows_.value();
  c.resync_laps = resync_laps_.value();
  c.resync_cells = resync_cells_.value();
  c.invalid_changes = invalid_changes_.value();
  c.write_errors = write_errors_.value();
  c.read_errors = read_errors_.value();
  c.files_rejected = files_rejected_.value();
  c.journal_torn_tails = journal_torn_tails_.value();
  return c;
}

CoverageStore::Faults CoverageStore::faults() const {
  return {storage_fault_.load(std::memory_order_relaxed), snapshot_rejected_, journal_rejected_};
}

}  // namespace fg::io
