#include "io/coverage_store.h"

#include <fcntl.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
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
constexpr std::uint32_t kFaultMagic = 0x52464746u;  // "FGFR"
constexpr std::uint16_t kFaultVersion = 1;
constexpr std::uint32_t kArchiveMagic = 0x41464746u;  // "FGFA"
constexpr std::uint16_t kArchiveVersion = 1;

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
std::uint16_t get16(const std::uint8_t* p) { return static_cast<std::uint16_t>(p[0] | p[1] << 8); }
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
double bits_double(std::uint64_t b) {
  double d;
  std::memcpy(&d, &b, sizeof d);
  return d;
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

void encode_datum(const CoverageStore::Datum& datum, std::uint8_t* d) {
  std::memset(d, 0, CoverageStore::kDatumBytes);
  put32(d, kDatumMagic);
  put16(d + 4, kDatumVersion);
  put16(d + 6, static_cast<std::uint16_t>(CoverageStore::kDatumBytes));
  put64(d + 8, double_bits(datum.latitude_deg));
  put64(d + 16, double_bits(datum.longitude_deg));
  put64(d + 24, double_bits(datum.height_m));
  put32(d + 32, crc32(d, 32));
}

bool decode_datum(const std::uint8_t* d, std::int64_t n, CoverageStore::Datum& out) {
  if (n != static_cast<std::int64_t>(CoverageStore::kDatumBytes) || get32(d) != kDatumMagic ||
      get16(d + 4) != kDatumVersion || get16(d + 6) != CoverageStore::kDatumBytes ||
      get32(d + 32) != crc32(d, 32)) {
    return false;
  }
  out = {bits_double(get64(d + 8)), bits_double(get64(d + 16)), bits_double(get64(d + 24))};
  return true;
}

/// Writes a small file atomically: tmp, write, fsync, close, rename, fsync of the directory.
/// 0 or -errno; `op` names the step that failed. No allocation.
int write_atomically(FileOps& files, const char* tmp, const char* path, const char* dir,
                     const std::uint8_t* data, std::size_t n, const char*& op) {
  const int fd = files.open(tmp, O_WRONLY | O_CREAT | O_TRUNC, 0644);
  if (fd < 0) {
    op = "open";
    return fd;
  }
  std::int64_t err = 0;
  for (std::size_t done = 0; done < n && err == 0;) {
    const std::int64_t w = files.write(fd, data + done, n - done);
    if (w <= 0) {
      err = w < 0 ? w : -EIO;
      op = "write";
    } else {
      done += static_cast<std::size_t>(w);
    }
  }
  if (err == 0) {
    const int r = files.fsync(fd);
    if (r < 0) {
      err = r;
      op = "fsync";
    }
  }
  const int c = files.close(fd);
  if (err == 0 && c < 0) {
    err = c;
    op = "close";
  }
  if (err == 0) {
    const int r = files.rename(tmp, path);
    if (r < 0) {
      err = r;
      op = "rename";
    }
  }
  if (err != 0) {
    files.unlink(tmp);  // our own temporary; the previous file stays
    return static_cast<int>(err);
  }
  const int s = files.fsync_dir(dir);
  if (s < 0) {
    op = "fsync dir";
    return s;
  }
  return 0;
}

}  // namespace

const char* CoverageStore::fault_kind_name(FaultKind k) {
  switch (k) {
    case FaultKind::kSnapshotSetAside: return "snapshot set aside";
    case FaultKind::kJournalDamaged: return "journal damaged";
    case FaultKind::kDatumSetAside: return "datum missing or set aside";
    case FaultKind::kFinalSaveFailed: return "final save failed";
    case FaultKind::kStateDirLost: return "state directory lost";
    case FaultKind::kWriteErrors: return "write errors";
    case FaultKind::kCount: break;
  }
  return "?";
}

std::string CoverageStore::validate(const Config& c) {
  if (c.state_dir.empty()) return "coverage store: state_dir is empty";
  if (c.state_dir.size() > 3900) return "coverage store: state_dir is too long";
  if (!(c.resolution_m > 0.0)) return "coverage store: resolution must be > 0";
  if (c.width_cells <= 0 || c.height_cells <= 0) return "coverage store: empty geometry";
  const std::uint64_t cells =
      static_cast<std::uint64_t>(c.width_cells) * static_cast<std::uint64_t>(c.height_cells);
  if (cells >= 0xFFFFFFFFull) return "coverage store: 2^32 - 1 cells or more";
  if (c.ring_capacity < 16 || (c.ring_capacity & (c.ring_capacity - 1)) != 0) {
    return "coverage store: ring_capacity must be a power of two >= 16";
  }
  if (c.records_per_block == 0 || c.records_per_block > kMaxRecordsPerBlock) {
    return "coverage store: records_per_block must be in 1.." + std::to_string(kMaxRecordsPerBlock);
  }
  if (c.poll_period_us == 0) return "coverage store: poll period must be > 0";
  if (c.resync_cells_per_cycle == 0) return "coverage store: resync_cells_per_cycle must be > 0";
  if (c.field_archives == 0 || c.field_archives > kMaxFieldArchives) {
    return "coverage store: field_archives must be in 1.." + std::to_string(kMaxFieldArchives);
  }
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
      archive_tmp_path_(config.state_dir + "/archive.field.tmp"),
      snap_path_(config.state_dir + "/coverage.snap"),
      snap_tmp_path_(config.state_dir + "/coverage.snap.tmp"),
      journal_path_(config.state_dir + "/coverage.journal"),
      datum_path_(config.state_dir + "/map.datum"),
      datum_tmp_path_(config.state_dir + "/map.datum.tmp"),
      faults_path_(config.state_dir + "/storage.faults"),
      faults_tmp_path_(config.state_dir + "/storage.faults.tmp"),
      ring_(config.ring_capacity),
      shadow_(new std::uint8_t[cells_]()),
      block_(new std::uint8_t[kMaxBlockBytes]()) {}

CoverageStore::~CoverageStore() {
  stop();
  if (journal_fd_ >= 0) files_.close(journal_fd_);
  if (dir_fd_ >= 0) files_.close(dir_fd_);
}

// Records the directory's identity and keeps it open (file systems that number inodes only
// while they are cached, such as vfat, would otherwise renumber it and fake a loss).
void CoverageStore::hold_dir() {
  if (dir_fd_ >= 0) files_.close(dir_fd_);
  dir_fd_ = files_.open(config_.state_dir.c_str(), O_RDONLY | O_DIRECTORY, 0);
  have_dir_id_ = files_.stat_id(config_.state_dir.c_str(), dir_id_) == 0;
}

// ------------------------------------------------------------------------------------------
// restore

bool CoverageStore::set_aside(const char* path, RestoreReport* report) {
  // A fixed buffer: the writer sets files aside too (after a loss) and must not allocate.
  char target[4096];
  for (int n = 1; n < 1000; ++n) {
    std::snprintf(target, sizeof target, "%s.rejected-%d", path, n);
    const int e = files_.exists(target);
    if (e == 1) continue;
    const int r = e < 0 ? e : files_.rename(path, target);
    if (r < 0) {
      note_error(r, "rename");
      break;
    }
    files_rejected_.inc();
    files_.fsync_dir(config_.state_dir.c_str());
    if (report != nullptr) {
      const char* slash = std::strrchr(target, '/');
      if (!report->set_aside.empty()) report->set_aside += ' ';
      report->set_aside += slash != nullptr ? slash + 1 : target;
    }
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
      get32(h + 16) != width_ ||
      get32(h + 20) != static_cast<std::uint32_t>(config_.height_cells) ||
      get64(h + 32) != cells_) {
    return false;  // foreign: another format, version or geometry
  }
  const std::int64_t p = read_full(files_, fd, shadow_.get(), cells_);
  std::uint8_t trailer[5];
  const std::int64_t t =
      p == static_cast<std::int64_t>(cells_) ? read_full(files_, fd, trailer, 5) : 0;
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

// One pass over the journal through a window of two maximal blocks. At each offset: a block
// header (magic, geometry tag, count) whose CRC holds is a block; the CRC of its records comes
// from the window's prefix CRC registers in O(log n), so a run of false candidates (garbage
// that happens to start with the magic) costs no re-reading. Blocks of the snapshot's
// generation with a higher sequence are applied; anything else is skipped byte by byte.
CoverageStore::JournalOutcome CoverageStore::replay_journal(int fd, RestoreReport& report,
                                                            std::int64_t& keep_bytes,
                                                            std::int64_t& next_sequence) {
  const std::uint64_t gen = generation_.load(std::memory_order_relaxed);
  constexpr std::size_t kAhead = kMaxBlockBytes;  // a candidate needs at most this many bytes
  constexpr std::size_t kCap = 2 * kMaxBlockBytes;
  std::unique_ptr<std::uint8_t[]> buf(new std::uint8_t[kCap]);
  std::unique_ptr<std::uint32_t[]> reg(new std::uint32_t[kCap + 1]);  // register before buf[k]
  std::int64_t base = 0;                                              // file offset of buf[0]
  std::size_t len = 0;
  bool eof = false, read_failed = false;
  reg[0] = 0;  // any start: only differences of registers are used
  auto fill = [&] {
    while (!eof && len < kCap) {
      const std::int64_t r = files_.read(fd, buf.get() + len, kCap - len);
      if (r <= 0) {
        if (r < 0) {  // the rest is unreadable: keep the file (set aside), never cut it
          read_errors_.inc();
          read_failed = true;
        }
        eof = true;
        break;
      }
      crc32_prefix(buf.get() + len, static_cast<std::size_t>(r), reg[len], reg.get() + len + 1);
      len += static_cast<std::size_t>(r);
    }
  };
  fill();

  std::uint8_t expected_head[8];  // how a block (torn or not) starts: magic, geometry tag
  put32(expected_head, kBlockMagic);
  put32(expected_head + 4, geometry_tag_);
  std::int64_t pos = 0, last_seq = -1, valid_end = 0;
  std::int64_t bad_start = -1;     // start of the current run of unexplained bytes
  std::int64_t last_nonzero = -1;  // its last non-zero byte
  bool bad_starts_like_block = false;
  bool accepted = false, stale = false, damaged = false;
  auto mark_bad = [&](std::int64_t at, std::size_t avail, const std::uint8_t* p) {
    if (bad_start >= 0) return;
    bad_start = at;
    const std::size_t n = avail < 8 ? avail : 8;
    bad_starts_like_block = p[0] == 0 || std::memcmp(p, expected_head, n) == 0;
  };
  for (;;) {
    if (!eof && static_cast<std::size_t>(pos - base) + kAhead > len) {
      const auto drop = static_cast<std::size_t>(pos - base);
      std::memmove(buf.get(), buf.get() + drop, len - drop);
      std::memmove(reg.get(), reg.get() + drop, (len - drop + 1) * sizeof(std::uint32_t));
      base = pos;
      len -= drop;
      fill();
    }
    const auto at = static_cast<std::size_t>(pos - base);
    if (at >= len) break;
    const std::size_t avail = len - at;
    const std::uint8_t* h = buf.get() + at;
    std::size_t total = 0;
    bool valid = false;
    if (avail >= kBlockHeaderBytes && get32(h) == kBlockMagic && get32(h + 4) == geometry_tag_) {
      const std::uint32_t count = get32(h + 20);
      if (count >= 1 && count <= kMaxRecordsPerBlock) {
        total = kBlockHeaderBytes + count * kRecordBytes;
        if (total <= avail) {
          const std::uint32_t head = ~crc32(h, 24);  // raw register after the header bytes
          const std::size_t a = at + kBlockHeaderBytes, b = at + total;
          valid = ~(reg[b] ^ crc32_zeros(reg[a] ^ head, b - a)) == get32(h + 24);
        }
      }
    }
    if (valid) {
      const std::uint64_t block_gen = get64(h + 8);
      const std::int64_t seq = get32(h + 16);
      const std::uint32_t count = get32(h + 20);
      const std::uint8_t* records = h + kBlockHeaderBytes;
      if (block_gen == gen && seq > last_seq) {
        bool in_range = true;
        for (std::uint32_t k = 0; k < count; ++k)
          in_range &= get32(records + k * kRecordBytes) < cells_;
        if (in_range) {
          if (bad_start >= 0) {  // bad bytes followed by a valid block: damage, not a tear
            ++report.damaged_regions;
            report.bytes_skipped += static_cast<std::uint64_t>(pos - bad_start);
            damaged = true;
            bad_start = last_nonzero = -1;
          }
          report.blocks_lost += static_cast<std::uint32_t>(seq - (last_seq + 1));
          for (std::uint32_t k = 0; k < count; ++k) {
            const std::uint8_t* rec = records + k * kRecordBytes;
            shadow_[get32(rec)] = rec[4];
          }
          ++report.blocks_replayed;
          report.records_replayed += count;
          last_seq = seq;
          pos += static_cast<std::int64_t>(total);
          valid_end = pos;
          accepted = true;
          continue;
        }
      } else if (block_gen < gen) {  // stale: the snapshot already holds it
        stale = true;
        pos += static_cast<std::int64_t>(total);
        continue;
      } else if (block_gen > gen && !accepted) {
        return JournalOutcome::kRejected;  // extends a snapshot we do not have; nothing applied
      }
      // Intact but out of place (an old sequence, a newer generation later on, a cell outside
      // the map): skipped whole as damage.
      mark_bad(pos, avail, h);
      last_nonzero = pos + static_cast<std::int64_t>(total) - 1;
      pos += static_cast<std::int64_t>(total);
      continue;
    }
    mark_bad(pos, avail, h);
    if (*h != 0) last_nonzero = pos;
    ++pos;
  }

  if (bad_start >= 0) {
    // A crash tears only the end: the block being written, starting with its magic (or zeros
    // where a power cut left allocated but unwritten pages), nothing non-zero past one block.
    const std::int64_t tear_limit =
        bad_start +
        static_cast<std::int64_t>(kBlockHeaderBytes + config_.records_per_block * kRecordBytes);
    const std::uint64_t n = static_cast<std::uint64_t>(pos - bad_start);
    if (!read_failed && bad_starts_like_block && last_nonzero < tear_limit) {
      report.torn_tail = true;
      report.torn_tail_bytes = n;
    } else {
      ++report.damaged_regions;
      report.bytes_skipped += n;
      damaged = true;
    }
  }
  damaged |= read_failed;
  damaged |= report.blocks_lost != 0;  // a gap without bad bytes: blocks vanished (never normal)
  next_sequence = last_seq + 1;
  keep_bytes = valid_end;
  if (damaged) return accepted ? JournalOutcome::kDamaged : JournalOutcome::kRejected;
  if (!accepted && stale) {
    keep_bytes = 0;
    next_sequence = 0;
    return JournalOutcome::kStale;
  }
  return report.torn_tail ? JournalOutcome::kTorn : JournalOutcome::kClean;
}

void CoverageStore::load_fault_record(RestoreReport& report) {
  for (auto& c : fault_counts_) c.store(0, std::memory_order_relaxed);
  const int fd = files_.open(faults_path_.c_str(), O_RDONLY, 0);
  if (fd < 0) {
    if (fd != -ENOENT) read_errors_.inc();
    fault_record_dirty_ =
        true;  // a zero record now, so a full disk can later overwrite it in place
    return;
  }
  std::uint8_t d[kFaultRecordBytes + 1];
  const std::int64_t n = read_full(files_, fd, d, sizeof d);
  files_.close(fd);
  const bool ok = n == static_cast<std::int64_t>(kFaultRecordBytes) && get32(d) == kFaultMagic &&
                  get16(d + 4) == kFaultVersion && get16(d + 6) == kFaultRecordBytes &&
                  get16(d + 8) == kFaultKinds &&
                  get32(d + kFaultRecordBytes - 4) == crc32(d, kFaultRecordBytes - 4);
  if (!ok) {
    if (n < 0) read_errors_.inc();
    report.fault_record_rejected = true;
    set_aside(faults_path_.c_str(), &report);
    fault_record_dirty_ = true;  // a fresh record replaces it
    return;
  }
  for (std::size_t k = 0; k < kFaultKinds; ++k) {
    fault_counts_[k].store(get32(d + 12 + 4 * k), std::memory_order_relaxed);
  }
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
  journal_set_aside_pending_ = false;
  snap_on_disk_ = datum_file_on_disk_ = have_dir_id_ = false;
  dir_lost_ = failing_ = false;
  const core::TimeUs now = clock_.now_us();
  const int mk = files_.mkdir(config_.state_dir.c_str());
  if (mk < 0) {
    note_error(mk, "mkdir");
    storage_failed(now);
  } else {
    hold_dir();
  }
  // Temporaries of a write a crash interrupted: never read, and a partial snapshot may hold
  // megabytes a full disk needs.
  for (const std::string* tmp :
       {&snap_tmp_path_, &datum_tmp_path_, &faults_tmp_path_, &archive_tmp_path_}) {
    files_.unlink(tmp->c_str());
  }
  load_fault_record(report);
  // The next archive number follows the highest one in any slot (also slots beyond a lowered
  // field_archives: their numbers stay taken).
  std::uint32_t last_archive = 0;
  for (std::uint32_t slot = 0; slot < kMaxFieldArchives; ++slot) {
    char path[4096];
    archive_path(slot, path, sizeof path);
    const int fd = files_.open(path, O_RDONLY, 0);
    if (fd < 0) continue;
    std::uint8_t h[kArchiveHeaderBytes];
    if (read_full(files_, fd, h, sizeof h) == static_cast<std::int64_t>(sizeof h) &&
        get32(h) == kArchiveMagic && get32(h + 8) > last_archive) {
      last_archive = get32(h + 8);
    }
    files_.close(fd);
  }
  last_archive_.store(last_archive, std::memory_order_release);
  report.last_archive = last_archive;

  const int sfd = files_.open(snap_path_.c_str(), O_RDONLY, 0);
  if (sfd >= 0) {
    const bool ok = load_snapshot(sfd);
    files_.close(sfd);
    if (ok) {
      report.snapshot = SnapshotState::kLoaded;
      snap_on_disk_ = files_.stat_id(snap_path_.c_str(), snap_id_) == 0;
    } else {
      report.snapshot = SnapshotState::kRejected;
      set_aside(snap_path_.c_str(), &report);
    }
  } else if (sfd != -ENOENT) {
    read_errors_.inc();
    report.snapshot = SnapshotState::kRejected;
    set_aside(snap_path_.c_str(), &report);
  }
  const bool snapshot_bad = report.snapshot == SnapshotState::kRejected;

  JournalOutcome outcome = JournalOutcome::kClean;
  bool journal_present = false;
  bool journal_read = false;  // scanned (not set aside unread for a rejected snapshot)
  std::int64_t keep = 0, next_seq = 0;
  const int jfd = files_.open(journal_path_.c_str(), O_RDONLY, 0);
  if (jfd >= 0) {
    journal_present = true;
    if (snapshot_bad) {
      // Its blocks extend a snapshot we no longer have: keep them aside, unread.
      std::uint8_t probe;
      outcome = read_full(files_, jfd, &probe, 1) == 0 ? JournalOutcome::kClean
                                                       : JournalOutcome::kRejected;
    } else {
      outcome = replay_journal(jfd, report, keep, next_seq);
      journal_read = true;
    }
    files_.close(jfd);
  } else if (jfd != -ENOENT) {  // there but unreadable: set aside, never truncated
    read_errors_.inc();
    journal_present = true;
    outcome = JournalOutcome::kRejected;
  }
  switch (outcome) {
    case JournalOutcome::kRejected:
      report.journal_rejected = true;
      report.blocks_replayed = report.records_replayed = report.blocks_lost = 0;
      report.torn_tail = false;
      set_aside(journal_path_.c_str(), &report);  // nothing of it was applied
      keep = next_seq = 0;
      break;
    case JournalOutcome::kDamaged:
      // Its intact blocks are in the shadow: a snapshot below makes them durable and only then
      // sets the file aside (a crash before that finds the same journal again).
      report.journal_corrupt = true;
      journal_set_aside_pending_ = true;
      break;
    case JournalOutcome::kStale:
      report.stale_journal = true;
      keep = next_seq = 0;
      break;
    case JournalOutcome::kTorn:
    case JournalOutcome::kClean: break;
  }
  if (report.torn_tail) journal_torn_tails_.inc();
  journal_blocks_lost_.inc(report.blocks_lost);

  datum_on_disk_.store(false, std::memory_order_release);
  const int dfd = files_.open(datum_path_.c_str(), O_RDONLY, 0);
  if (dfd >= 0) {
    std::uint8_t d[kDatumBytes + 1];
    const std::int64_t n = read_full(files_, dfd, d, sizeof d);
    files_.close(dfd);
    if (decode_datum(d, n, report.datum)) {
      report.datum_present = true;
      disk_datum_ = report.datum;
      datum_on_disk_.store(true, std::memory_order_release);
      datum_file_on_disk_ = files_.stat_id(datum_path_.c_str(), datum_id_) == 0;
    } else {
      if (n < 0) read_errors_.inc();
      report.datum = {};
      report.datum_rejected = true;
      set_aside(datum_path_.c_str(), &report);
    }
  } else if (dfd != -ENOENT) {
    read_errors_.inc();
  }

  std::int64_t processed = 0;
  for (std::size_t k = 0; k < cells_; ++k) processed += shadow_[k] != 0;
  if (config_.require_datum && processed > 0 && !report.datum_present) {
    // Cells that cannot be placed must not count as coverage anywhere: keep them aside (the
    // operator may restore them with their datum, --set-datum) and start empty.
    report.map_without_datum = true;
    report.set_aside_cells = processed;
    if (report.snapshot == SnapshotState::kLoaded) {
      set_aside(snap_path_.c_str(), &report);
      report.snapshot = SnapshotState::kRejected;
      snap_on_disk_ = false;
    }
    // The journal goes with it unless there is nothing in it (it is cut to zero below anyway).
    const bool journal_has_data = keep > 0 || report.torn_tail || report.journal_corrupt ||
                                  report.stale_journal || report.damaged_regions > 0;
    if (journal_present && outcome != JournalOutcome::kRejected && journal_has_data) {
      set_aside(journal_path_.c_str(), &report);
      report.journal_rejected = true;
    }
    journal_set_aside_pending_ = false;
    report.journal_corrupt = false;
    std::memset(shadow_.get(), 0, cells_);
    generation_.store(0, std::memory_order_relaxed);
    processed = 0;
    keep = next_seq = 0;
    bump(FaultKind::kDatumSetAside);
  } else {
    if (report.datum_rejected) bump(FaultKind::kDatumSetAside);
    if (snapshot_bad) bump(FaultKind::kSnapshotSetAside);
    if (journal_read &&
        (outcome == JournalOutcome::kRejected || outcome == JournalOutcome::kDamaged)) {
      bump(FaultKind::kJournalDamaged);
    }
  }
  snapshot_rejected_ = snapshot_rejected_ || report.snapshot == SnapshotState::kRejected;
  journal_rejected_ = journal_rejected_ || report.journal_rejected || report.journal_corrupt;
  datum_rejected_ = datum_rejected_ || report.datum_rejected || report.map_without_datum;
  report.generation = generation_.load(std::memory_order_relaxed);

  if (journal_set_aside_pending_) {
    journal_ok_ = false;  // the snapshot below sets the damaged file aside and starts afresh
  } else {
    // Append after the valid prefix: a torn tail or stale blocks are cut off first.
    journal_fd_ = files_.open(journal_path_.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
    int r = journal_fd_;
    if (r >= 0) r = files_.ftruncate(journal_fd_, keep);
    journal_ok_ = r >= 0;
    if (!journal_ok_) {
      note_error(r, journal_fd_ < 0 ? "open" : "truncate");
      storage_failed(now);
    }
  }
  next_sequence_ = static_cast<std::uint32_t>(next_seq);
  journal_bytes_ = static_cast<std::uint64_t>(keep);
  block_records_ = 0;
  journal_dirty_ = false;
  last_fsync_us_ = last_snapshot_us_ = now;
  restored_ = true;
  shadow_processed_ = processed;
  if (journal_set_aside_pending_) snapshot_now(now);  // on failure the writer retries

  report.processed_cells = processed;
  report.recorded_faults = recorded_faults();
  return report;
}

// ------------------------------------------------------------------------------------------
// writer

void CoverageStore::note_error(std::int64_t result, const char* operation) {
  last_error_ = result < 0 ? result : -EIO;
  last_error_op_ = operation;
  if (capture_first_error_ && first_error_ == 0) {
    first_error_ = last_error_;
    first_error_op_ = operation;
  }
}

bool CoverageStore::write_all(int fd, const void* data, std::size_t n) {
  const auto* p = static_cast<const std::uint8_t*>(data);
  while (n > 0) {
    const std::int64_t w = files_.write(fd, p, n);
    if (w <= 0) {
      note_error(w, "write");
      return false;
    }
    p += w;
    n -= static_cast<std::size_t>(w);
    bytes_written_.inc(clamp32(static_cast<std::uint64_t>(w)));
  }
  return true;
}

void CoverageStore::bump(FaultKind k) {
  auto& c = fault_counts_[static_cast<std::size_t>(k)];
  const std::uint32_t v = c.load(std::memory_order_relaxed);
  if (v != 0xFFFFFFFFu) c.store(v + 1, std::memory_order_relaxed);
  fault_record_dirty_ = true;
}

void CoverageStore::raise_fault(core::TimeUs now_us) {
  if (!storage_fault_.load(std::memory_order_relaxed)) fault_raised_us_ = now_us;
  storage_fault_.store(true, std::memory_order_relaxed);
  failing_ = true;
  journal_ok_ = false;  // the journal may end in a torn block: only a snapshot repairs it
  last_failure_us_ = now_us;
}

void CoverageStore::storage_failed(core::TimeUs now_us) {
  write_errors_.inc();
  if (!failing_) bump(FaultKind::kWriteErrors);  // once per episode
  raise_fault(now_us);
}

void CoverageStore::repaired() {
  failing_ = false;
  dir_lost_ = false;
  journal_ok_ = true;
}

bool CoverageStore::held() const {
  return config_.require_datum && shadow_processed_ > 0 &&
         !datum_on_disk_.load(std::memory_order_relaxed) &&
         !datum_pending_.load(std::memory_order_acquire);
}

void CoverageStore::flush_block(core::TimeUs now_us) {
  if (block_records_ == 0) return;
  const std::uint32_t count = block_records_;
  block_records_ = 0;
  if (!journal_ok_) return;  // the shadow holds the changes; the repairing snapshot saves them
  if (config_.require_datum && !datum_on_disk_.load(std::memory_order_relaxed)) {
    // No cell reaches the disk before its datum: hold them in the shadow; the snapshot after
    // the datum's write saves them (not a fault: the datum is normally a cycle away).
    journal_ok_ = false;
    repair_now_ = true;
    return;
  }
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
  for (std::size_t k = 0; k < ring_.capacity() && !archive_due_ && ring_.pop(rec); ++k) {
    const auto index = static_cast<std::uint32_t>(rec >> 8);
    const auto passes = static_cast<std::uint8_t>(rec);
    if (index == kNewFieldMarker) {  // the records after it are the new field's: wait
      archive_due_ = true;
      break;
    }
    const std::uint8_t old = shadow_[index];
    if (old == passes) continue;  // e.g. a resync of an unchanged cell
    shadow_processed_ += (old == 0) - (passes == 0);
    shadow_[index] = passes;
    std::uint8_t* r = block_.get() + kBlockHeaderBytes + block_records_ * kRecordBytes;
    put32(r, index);
    r[4] = passes;
    if (++block_records_ == limit) flush_block(now_us);
  }
  flush_block(now_us);
}

bool CoverageStore::reset_journal() {
  if (journal_set_aside_pending_) {
    if (journal_fd_ >= 0) {
      files_.close(journal_fd_);
      journal_fd_ = -1;
    }
    if (files_.exists(journal_path_.c_str()) == 1 && !set_aside(journal_path_.c_str(), nullptr)) {
      return false;
    }
    journal_set_aside_pending_ = false;
  }
  if (journal_fd_ >= 0) {
    const int r = files_.ftruncate(journal_fd_, 0);
    if (r >= 0) return true;
    note_error(r, "truncate");
    files_.close(journal_fd_);
  }
  journal_fd_ = files_.open(journal_path_.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_TRUNC, 0644);
  if (journal_fd_ < 0) note_error(journal_fd_, "open");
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
  if (fd < 0) note_error(fd, "open");
  bool ok = fd >= 0 && write_all(fd, h, sizeof h) && write_all(fd, shadow_.get(), cells_) &&
            write_all(fd, trailer, sizeof trailer);
  if (ok) {
    const int r = files_.fsync(fd);
    if (r < 0) note_error(r, "fsync");
    ok = r >= 0;
  }
  if (fd >= 0) {
    const int r = files_.close(fd);
    if (ok && r < 0) note_error(r, "close");
    ok = ok && r >= 0;
  }
  if (ok) {
    const int r = files_.rename(snap_tmp_path_.c_str(), snap_path_.c_str());
    if (r < 0) note_error(r, "rename");
    ok = r >= 0;
  }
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
  snap_on_disk_ = files_.stat_id(snap_path_.c_str(), snap_id_) == 0;
  const int d = files_.fsync_dir(config_.state_dir.c_str());
  if (d < 0) note_error(d, "fsync dir");
  if (d < 0 || !reset_journal()) {
    storage_failed(now_us);
    return false;
  }
  fsyncs_.inc();
  last_fsync_us_ = now_us;
  repaired();  // the fault itself clears in writer_step once it was visible long enough
  return true;
}

bool CoverageStore::write_datum(const Datum& datum) {
  std::uint8_t d[kDatumBytes];
  encode_datum(datum, d);
  const char* op = "";
  const int r = write_atomically(files_, datum_tmp_path_.c_str(), datum_path_.c_str(),
                                 config_.state_dir.c_str(), d, sizeof d, op);
  if (r < 0) {
    note_error(r, op);
    return false;
  }
  bytes_written_.inc(static_cast<std::uint32_t>(sizeof d));
  datum_file_on_disk_ = files_.stat_id(datum_path_.c_str(), datum_id_) == 0;
  return true;
}

bool CoverageStore::write_fault_record() {
  std::uint8_t d[kFaultRecordBytes] = {};
  put32(d, kFaultMagic);
  put16(d + 4, kFaultVersion);
  put16(d + 6, static_cast<std::uint16_t>(kFaultRecordBytes));
  put16(d + 8, static_cast<std::uint16_t>(kFaultKinds));
  for (std::size_t k = 0; k < kFaultKinds; ++k) {
    put32(d + 12 + 4 * k, fault_counts_[k].load(std::memory_order_relaxed));
  }
  put32(d + kFaultRecordBytes - 4, crc32(d, kFaultRecordBytes - 4));
  const char* op = "";
  const int r = write_atomically(files_, faults_tmp_path_.c_str(), faults_path_.c_str(),
                                 config_.state_dir.c_str(), d, sizeof d, op);
  if (r < 0) {
    // No room for a new file (a full disk, the usual reason a final save fails): overwrite the
    // record in place, its blocks are allocated already. 40 bytes in one sector; the CRC
    // rejects a torn one.
    const int fd = files_.open(faults_path_.c_str(), O_WRONLY, 0);
    bool ok = fd >= 0 && write_all(fd, d, sizeof d) && files_.fsync(fd) >= 0;
    if (fd >= 0) ok = files_.close(fd) >= 0 && ok;
    if (!ok) {
      note_error(r, op);
      write_errors_.inc();
      return false;
    }
  }
  fault_record_dirty_ = false;
  return true;
}

// True when the directory and our files are still what the paths name.
bool CoverageStore::check_identity() {
  FileId id;
  const int r = files_.stat_id(config_.state_dir.c_str(), id);
  if (r == -ENOSYS) return true;
  if (r < 0 || (have_dir_id_ && !id.same_file(dir_id_))) return false;
  if (journal_fd_ >= 0) {
    FileId open_id, path_id;
    if (files_.fstat_id(journal_fd_, open_id) == 0) {
      if (open_id.links == 0) return false;
      if (files_.stat_id(journal_path_.c_str(), path_id) < 0 || !path_id.same_file(open_id)) {
        return false;
      }
    }
  }
  if (snap_on_disk_ && (files_.stat_id(snap_path_.c_str(), id) < 0 || !id.same_file(snap_id_))) {
    return false;
  }
  if (datum_file_on_disk_ &&
      (files_.stat_id(datum_path_.c_str(), id) < 0 || !id.same_file(datum_id_))) {
    return false;
  }
  return true;
}

void CoverageStore::state_lost(core::TimeUs now_us) {
  if (!dir_lost_) {  // once per loss until repaired
    state_dir_losses_.inc();
    bump(FaultKind::kStateDirLost);
  }
  dir_lost_ = true;
  state_dir_lost_.store(true, std::memory_order_relaxed);
  note_error(-ENOENT, "state directory lost");
  raise_fault(now_us);
  repair_now_ = true;
  fault_record_dirty_ = true;  // rewritten with the rest
}

// Rewrites everything from the shadow: the directory, the datum, a snapshot and a fresh
// journal. Whatever now carries one of our names but is not the file we wrote (a replaced
// directory, a file put there by hand) is set aside first, never overwritten.
bool CoverageStore::repair(core::TimeUs now_us) {
  repair_now_ = false;
  const char* dir = config_.state_dir.c_str();
  const int mk = files_.mkdir(dir);
  if (mk < 0) {
    note_error(mk, "mkdir");
    storage_failed(now_us);
    return false;
  }
  FileId id;
  if (files_.stat_id(dir, id) == 0 && have_dir_id_ && !id.same_file(dir_id_)) {
    snap_on_disk_ = datum_file_on_disk_ = false;  // another directory: nothing in it is ours
  }
  hold_dir();
  // Our file is still there (true), or gone (false; anything foreign under the name set aside).
  bool ok = true;
  auto still_ours = [&](const std::string& path, bool ours, const FileId& our_id) {
    FileId f;
    if (files_.stat_id(path.c_str(), f) < 0) return false;
    if (ours && f.same_file(our_id)) return true;
    ok = set_aside(path.c_str(), nullptr) && ok;
    return false;
  };
  FileId journal_id;
  const bool journal_open =
      journal_fd_ >= 0 && files_.fstat_id(journal_fd_, journal_id) == 0 && journal_id.links != 0;
  if (!journal_set_aside_pending_ && !still_ours(journal_path_, journal_open, journal_id) &&
      journal_fd_ >= 0) {
    files_.close(journal_fd_);  // removed or replaced: reset_journal opens a new one
    journal_fd_ = -1;
  }
  snap_on_disk_ = still_ours(snap_path_, snap_on_disk_, snap_id_);
  datum_file_on_disk_ = still_ours(datum_path_, datum_file_on_disk_, datum_id_);
  if (!ok) {
    storage_failed(now_us);
    return false;
  }
  if (datum_on_disk_.load(std::memory_order_relaxed) && !datum_file_on_disk_ &&
      !write_datum(disk_datum_)) {
    storage_failed(now_us);
    return false;
  }
  if (datum_pending_.load(std::memory_order_acquire)) {
    if (!write_datum(pending_datum_)) {
      storage_failed(now_us);
      return false;
    }
    disk_datum_ = pending_datum_;  // the cycle reads it only once datum_on_disk_ is set
    datum_on_disk_.store(true, std::memory_order_release);
    datum_pending_.store(false, std::memory_order_release);
  }
  return snapshot_now(now_us);
}

void CoverageStore::archive_path(std::uint32_t slot, char* out, std::size_t n) const {
  std::snprintf(out, n, "%s/archive-%u.field", config_.state_dir.c_str(), slot);
}

bool CoverageStore::write_archive(std::uint32_t number) {
  std::uint8_t h[kArchiveHeaderBytes] = {};
  put32(h, kArchiveMagic);
  put16(h + 4, kArchiveVersion);
  put16(h + 6, kArchiveHeaderBytes);
  put32(h + 8, number);
  const bool datum = datum_on_disk_.load(std::memory_order_acquire);
  put32(h + 12, datum ? 1u : 0u);
  put64(h + 16, double_bits(config_.resolution_m));
  put32(h + 24, width_);
  put32(h + 28, static_cast<std::uint32_t>(config_.height_cells));
  put64(h + 32, static_cast<std::uint64_t>(shadow_processed_));
  if (datum) {
    put64(h + 40, double_bits(disk_datum_.latitude_deg));
    put64(h + 48, double_bits(disk_datum_.longitude_deg));
    put64(h + 56, double_bits(disk_datum_.height_m));
  }
  std::uint8_t trailer[4];
  put32(trailer, crc32(shadow_.get(), cells_, crc32(h, sizeof h)));
  char path[4096];
  archive_path((number - 1) % config_.field_archives, path, sizeof path);
  const char* tmp = archive_tmp_path_.c_str();
  const int fd = files_.open(tmp, O_WRONLY | O_CREAT | O_TRUNC, 0644);
  if (fd < 0) note_error(fd, "open");
  bool ok = fd >= 0 && write_all(fd, h, sizeof h) && write_all(fd, shadow_.get(), cells_) &&
            write_all(fd, trailer, sizeof trailer);
  if (ok) {
    const int r = files_.fsync(fd);
    if (r < 0) note_error(r, "fsync");
    ok = r >= 0;
  }
  if (fd >= 0) {
    const int r = files_.close(fd);
    if (ok && r < 0) note_error(r, "close");
    ok = ok && r >= 0;
  }
  if (ok) {
    const int r = files_.rename(tmp, path);  // replaces the slot's oldest archive
    if (r < 0) note_error(r, "rename");
    ok = r >= 0;
  }
  if (!ok) {
    files_.unlink(tmp);  // our own temporary; the slot keeps its archive
    return false;
  }
  const int d = files_.fsync_dir(config_.state_dir.c_str());
  if (d < 0) note_error(d, "fsync dir");
  return d >= 0;
}

void CoverageStore::start_new_field(core::TimeUs now_us) {
  flush_block(now_us);  // the old field's last changes: in the journal, and in the archive
  const std::uint32_t number = last_archive_.load(std::memory_order_relaxed) + 1;
  if (!write_archive(number)) {
    archive_failures_.inc();
    archive_retry_us_ = now_us + config_.retry_interval_us;
    storage_failed(now_us);
    return;
  }
  archives_written_.inc();
  bytes_written_.inc(clamp32(cells_ + kArchiveHeaderBytes + 4));
  std::memset(shadow_.get(), 0, cells_);
  shadow_processed_ = 0;
  archive_due_ = false;
  // The new field's empty map replaces the old one on disk (a failure is repaired as always).
  if (journal_ok_) {
    snapshot_now(now_us);
  } else {
    repair_now_ = true;
  }
  last_archive_.store(number, std::memory_order_release);
  fields_archived_.fetch_add(1, std::memory_order_acq_rel);
}

bool CoverageStore::read_archive_file(FileOps& files, const std::string& state_dir,
                                      std::uint32_t slot, Archive& out) {
  const std::string path = state_dir + "/archive-" + std::to_string(slot) + ".field";
  const int fd = files.open(path.c_str(), O_RDONLY, 0);
  if (fd < 0) return false;
  std::uint8_t h[kArchiveHeaderBytes];
  bool ok = read_full(files, fd, h, sizeof h) == static_cast<std::int64_t>(sizeof h) &&
            get32(h) == kArchiveMagic && get16(h + 4) == kArchiveVersion &&
            get16(h + 6) == kArchiveHeaderBytes;
  const std::uint64_t n = ok ? std::uint64_t{get32(h + 24)} * get32(h + 28) : 0;
  ok = ok && n < 0xFFFFFFFFull;
  if (ok) {
    out.cells.reset(new std::uint8_t[n + 1]);  // one byte more: a longer file is damaged
    std::uint8_t trailer[4];
    ok = read_full(files, fd, out.cells.get(), n) == static_cast<std::int64_t>(n) &&
         read_full(files, fd, trailer, 4) == 4 &&
         read_full(files, fd, out.cells.get() + n, 1) == 0 &&
         get32(trailer) == crc32(out.cells.get(), n, crc32(h, sizeof h));
  }
  files.close(fd);
  if (!ok) return false;
  out.number = get32(h + 8);
  out.datum_present = (get32(h + 12) & 1u) != 0;
  out.datum = {bits_double(get64(h + 40)), bits_double(get64(h + 48)), bits_double(get64(h + 56))};
  out.resolution_m = bits_double(get64(h + 16));
  out.width = get32(h + 24);
  out.height = get32(h + 28);
  out.processed_cells = get64(h + 32);
  return true;
}

void CoverageStore::writer_step(core::TimeUs now_us) {
  if (clear_faults_requested_.exchange(false, std::memory_order_acq_rel)) {
    for (auto& c : fault_counts_) c.store(0, std::memory_order_relaxed);
    fault_record_dirty_ = true;
  }
  if (journal_ok_ && !check_identity()) state_lost(now_us);
  // The datum first: journal records written after it are in its frame. While the journal is
  // not ok, the repair writes it before its snapshot.
  if (journal_ok_ && datum_pending_.load(std::memory_order_acquire) && now_us >= datum_retry_us_) {
    if (write_datum(pending_datum_)) {
      disk_datum_ = pending_datum_;
      datum_on_disk_.store(true, std::memory_order_release);
      datum_pending_.store(false, std::memory_order_release);
    } else {
      datum_retry_us_ = now_us + config_.retry_interval_us;
      storage_failed(now_us);  // no cell goes to the journal ahead of its datum
    }
  }
  drain(now_us);
  if (archive_due_ && now_us >= archive_retry_us_) {
    start_new_field(now_us);
    drain(now_us);
  }
  if (!journal_ok_) {
    if (!held() && (repair_now_ || now_us - last_failure_us_ >= config_.retry_interval_us)) {
      repair(now_us);
    }
  } else {
    if (journal_dirty_ && now_us - last_fsync_us_ >= config_.fsync_interval_us) {
      last_fsync_us_ = now_us;
      const int r = files_.fsync(journal_fd_);
      if (r < 0) {
        note_error(r, "fsync");
        storage_failed(now_us);
      } else {
        fsyncs_.inc();
        journal_dirty_ = false;
      }
    }
    if (journal_ok_ && (journal_bytes_ >= config_.snapshot_journal_bytes ||
                        now_us - last_snapshot_us_ >= config_.snapshot_interval_us)) {
      snapshot_now(now_us);
    }
  }
  if (fault_record_dirty_ && !failing_ && now_us >= fault_record_retry_us_ &&
      !write_fault_record()) {
    fault_record_retry_us_ = now_us + config_.retry_interval_us;
  }
  if (!failing_ && storage_fault_.load(std::memory_order_relaxed) &&
      now_us - fault_raised_us_ >= config_.fault_min_active_us) {
    storage_fault_.store(false, std::memory_order_relaxed);
  }
}

CoverageStore::StopReport CoverageStore::finish(core::TimeUs now_us,
                                                const std::uint8_t* live_cells) {
  stop_resync_pending_ = resync_pending();  // by hand: the caller is the cycle thread
  return final_save(now_us, live_cells);
}

CoverageStore::StopReport CoverageStore::final_save(core::TimeUs now_us,
                                                    const std::uint8_t* live_cells) {
  StopReport rep;
  capture_first_error_ = true;
  first_error_ = 0;
  first_error_op_ = "";
  if (clear_faults_requested_.exchange(false, std::memory_order_acq_rel)) {
    for (auto& c : fault_counts_) c.store(0, std::memory_order_relaxed);
    fault_record_dirty_ = true;
  }
  if (journal_ok_ && !check_identity()) state_lost(now_us);
  if (journal_ok_ && datum_pending_.load(std::memory_order_acquire)) {
    if (write_datum(pending_datum_)) {
      disk_datum_ = pending_datum_;
      datum_on_disk_.store(true, std::memory_order_release);
      datum_pending_.store(false, std::memory_order_release);
    } else {
      storage_failed(now_us);
    }
  }
  drain(now_us);
  if (archive_due_) start_new_field(now_us);
  bool whole_shadow = true;
  bool force = false;
  if (archive_due_) {
    // The old field could not be archived: it stays the map on disk, the new field's changes
    // (in the ring, and the live map) are dropped.
    std::uint64_t rec;
    while (ring_.pop(rec)) {
    }
    stop_resync_pending_ = false;
  } else {
    drain(now_us);
  }
  if (stop_resync_pending_) {
    if (live_cells != nullptr) {  // the cycle has stopped: the live map is the truth
      std::memcpy(shadow_.get(), live_cells, cells_);
      std::int64_t processed = 0;
      for (std::size_t k = 0; k < cells_; ++k) processed += shadow_[k] != 0;
      shadow_processed_ = processed;
      force = true;
    } else {
      whole_shadow = false;
      note_error(-EAGAIN, "resync incomplete");
    }
    stop_resync_pending_ = false;
  }
  if (journal_ok_ && journal_dirty_) {
    const int r = files_.fsync(journal_fd_);
    if (r < 0) {
      note_error(r, "fsync");
      storage_failed(now_us);
    } else {
      fsyncs_.inc();
      journal_dirty_ = false;
    }
  }
  // What the journal already holds is durable whatever happens to the snapshot: a failed
  // snapshot never replaces the previous one and leaves the journal as it is.
  const bool journal_durable = journal_ok_ && !journal_dirty_ && !force;
  bool snapshot_ok = false;
  if (config_.snapshot_on_stop || force || !journal_ok_) {
    snapshot_ok = journal_ok_ ? snapshot_now(now_us) : repair(now_us);
  }
  rep.snapshot_written = snapshot_ok;
  rep.saved = whole_shadow && (snapshot_ok || journal_durable) &&
              !datum_pending_.load(std::memory_order_acquire);
  rep.without_datum = config_.require_datum && shadow_processed_ > 0 &&
                      !datum_on_disk_.load(std::memory_order_relaxed);
  if (!rep.saved) {
    final_save_failed_.store(true, std::memory_order_relaxed);
    bump(FaultKind::kFinalSaveFailed);
  }
  if (fault_record_dirty_) write_fault_record();  // best effort: the directory may refuse it
  rep.error = first_error_ < 0 ? static_cast<int>(-first_error_) : 0;
  rep.operation = first_error_op_;
  capture_first_error_ = false;
  return rep;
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
  stop_report_ = final_save(clock_.now_us(), stop_live_cells_);
}

bool CoverageStore::start() {
  if (!restored_ || thread_.joinable()) return false;
  stop_requested_.store(false, std::memory_order_release);
  stopped_ = false;
  stop_report_ = {};
  thread_ = std::thread([this] { run(); });
  return true;
}

CoverageStore::StopReport CoverageStore::stop(const std::uint8_t* live_cells) {
  if (stopped_ || !thread_.joinable()) return stop_report_;
  // Written before the release below, read by the writer after its acquire.
  stop_live_cells_ = live_cells;
  stop_resync_pending_ = resync_pending();
  stop_requested_.store(true, std::memory_order_release);
  thread_.join();
  stopped_ = true;
  return stop_report_;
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
  c.journal_blocks_lost = journal_blocks_lost_.value();
  c.state_dir_losses = state_dir_losses_.value();
  c.archives_written = archives_written_.value();
  c.archive_failures = archive_failures_.value();
  return c;
}

CoverageStore::Faults CoverageStore::faults() const {
  Faults f;
  f.storage = storage_fault_.load(std::memory_order_relaxed);
  f.snapshot_rejected = snapshot_rejected_;
  f.journal_rejected = journal_rejected_;
  f.datum_rejected = datum_rejected_;
  f.state_dir_lost = state_dir_lost_.load(std::memory_order_relaxed);
  f.final_save_failed = final_save_failed_.load(std::memory_order_relaxed);
  return f;
}

CoverageStore::FaultCounts CoverageStore::recorded_faults() const {
  FaultCounts f;
  for (std::size_t k = 0; k < kFaultKinds; ++k) {
    f.count[k] = fault_counts_[k].load(std::memory_order_relaxed);
  }
  return f;
}

// ------------------------------------------------------------------------------------------
// start-up tools

CoverageStore::DatumFile CoverageStore::read_datum_file(FileOps& files,
                                                        const std::string& state_dir, Datum& out) {
  const std::string path = state_dir + "/map.datum";
  const int fd = files.open(path.c_str(), O_RDONLY, 0);
  if (fd == -ENOENT) return DatumFile::kMissing;
  if (fd < 0) return DatumFile::kUnreadable;
  std::uint8_t d[kDatumBytes + 1];
  const std::int64_t n = read_full(files, fd, d, sizeof d);
  files.close(fd);
  if (n < 0) return DatumFile::kUnreadable;
  return decode_datum(d, n, out) ? DatumFile::kValid : DatumFile::kCorrupt;
}

int CoverageStore::write_datum_file(FileOps& files, const std::string& state_dir,
                                    const Datum& datum) {
  std::uint8_t d[kDatumBytes];
  encode_datum(datum, d);
  const std::string path = state_dir + "/map.datum";
  const std::string tmp = path + ".tmp";
  const char* op = "";
  return write_atomically(files, tmp.c_str(), path.c_str(), state_dir.c_str(), d, sizeof d, op);
}

}  // namespace fg::io
