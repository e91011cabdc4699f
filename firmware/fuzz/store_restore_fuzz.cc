// Fuzz target: CoverageStore::restore() on a state directory built from the input, served from
// memory (MemFileOps: no disk I/O). Input format: io/store_fuzz_test_support.h.
//
// Raw mode (the files are the input) checks, independently of the store's code:
//   - nothing crashes; every cell is inside the 16 x 16 geometry (the shadow's size) and the
//     processed count is the number of non-zero cells;
//   - nothing is invented: a cell differs from the snapshot's value (or 0) only where the
//     journal's bytes hold that (cell, count) record somewhere;
//   - nothing corrupt is accepted: a loaded snapshot or datum passes an independent check of
//     magic, version, geometry and CRC; with require_datum no cell is used without a datum;
//   - restore is idempotent: after one writer step a second restore gives the same cells, finds
//     nothing wrong any more (what was kept was made durable, what was bad set aside) and reads
//     the same fault record.
// Generated mode (the real store writes a datum, a snapshot and journal blocks, the input damages
// them with bit flips, zeroed blocks and a truncation; CRC-32 detects every such error) checks
// that nothing valid is lost: the restored map is exactly the snapshot plus every intact block,
// and damage followed by intact blocks is reported as a damaged journal.
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <vector>

#include "core/clock.h"
#include "io/coverage_store.h"
#include "io/crc32.h"
#include "io/mem_file_ops.h"
#include "io/store_fuzz_test_support.h"

#define STORE_CHECK(cond)                                                                 \
  do {                                                                                    \
    if (!(cond)) {                                                                        \
      std::fprintf(stderr, "%s:%d: STORE_CHECK failed: %s\n", __FILE__, __LINE__, #cond); \
      std::abort();                                                                       \
    }                                                                                     \
  } while (0)

namespace {

using fg::io::CoverageStore;
using fg::io::testing::MemFileOps;
namespace fz = fg::io::fuzzing;
using Bytes = std::vector<std::uint8_t>;

constexpr CoverageStore::Datum kDatum{48.25, 11.5, 512.0};

std::uint32_t le32(const std::uint8_t* p) {
  return static_cast<std::uint32_t>(p[0] | p[1] << 8 | p[2] << 16) |
         static_cast<std::uint32_t>(p[3]) << 24;
}
std::uint64_t le64(const std::uint8_t* p) {
  return le32(p) | static_cast<std::uint64_t>(le32(p + 4)) << 32;
}

/// The snapshot format checked from its description, not from the store's code.
bool snapshot_ok(const Bytes& s, const CoverageStore::Config& c, std::uint64_t& generation) {
  const std::size_t cells = fz::kCells;
  if (s.size() != 48 + cells + 4) return false;
  double res;
  const std::uint64_t res_bits = le64(&s[8]);
  std::memcpy(&res, &res_bits, sizeof res);
  if (std::memcmp(s.data(), "FGCS", 4) != 0 || s[4] != 1 || s[5] != 0 || s[6] != 48 || s[7] != 0 ||
      res != c.resolution_m || le32(&s[16]) != static_cast<std::uint32_t>(c.width_cells) ||
      le32(&s[20]) != static_cast<std::uint32_t>(c.height_cells) || le64(&s[32]) != cells) {
    return false;
  }
  generation = le64(&s[24]);
  return fg::io::crc32(s.data(), 48 + cells) == le32(&s[48 + cells]);
}

bool datum_ok(const Bytes& d, CoverageStore::Datum& out) {
  if (d.size() != 36 || std::memcmp(d.data(), "FGDT", 4) != 0 || d[4] != 1 || d[5] != 0 ||
      d[6] != 36 || d[7] != 0 || fg::io::crc32(d.data(), 32) != le32(&d[32])) {
    return false;
  }
  std::uint64_t b[3] = {le64(&d[8]), le64(&d[16]), le64(&d[24])};
  std::memcpy(&out.latitude_deg, &b[0], 8);
  std::memcpy(&out.longitude_deg, &b[1], 8);
  std::memcpy(&out.height_m, &b[2], 8);
  return true;
}

std::int64_t nonzero(const std::uint8_t* cells) {
  std::int64_t n = 0;
  for (std::size_t k = 0; k < fz::kCells; ++k) n += cells[k] != 0;
  return n;
}

/// One writer step (persists what restore decided: the fault record, nothing else is pending),
/// then a second restore from the same files: same cells, nothing wrong found, same record.
void check_second_restore(CoverageStore& first, const CoverageStore::Config& c, MemFileOps& ops,
                          fg::core::FakeClock& clock) {
  clock.advance_us(10'000);
  first.writer_step(clock.now_us());
  const Bytes cells(first.cells(), first.cells() + first.cell_count());
  const CoverageStore::FaultCounts recorded = first.recorded_faults();
  CoverageStore again(c, ops, clock);
  const CoverageStore::RestoreReport r = again.restore();
  STORE_CHECK(Bytes(again.cells(), again.cells() + again.cell_count()) == cells);
  STORE_CHECK(r.snapshot != CoverageStore::SnapshotState::kRejected);
  STORE_CHECK(!r.journal_rejected && !r.journal_corrupt && !r.torn_tail && r.blocks_lost == 0);
  STORE_CHECK(!r.datum_rejected && !r.map_without_datum && !r.fault_record_rejected);
  STORE_CHECK(r.processed_cells == nonzero(cells.data()));
  for (std::size_t k = 0; k < CoverageStore::kFaultKinds; ++k) {
    STORE_CHECK(r.recorded_faults.count[k] == recorded.count[k]);
  }
}

void raw(const std::uint8_t* data, std::size_t size, bool require_datum) {
  const fz::StateFiles f = fz::decode_raw(data, size);
  MemFileOps ops;
  ops.add_dir(fz::kDir);
  for (int k = 0; k < fz::kKinds; ++k) {
    if (f.present[k]) ops.put(fz::file_name(static_cast<fz::FileKind>(k)), f.bytes[k]);
  }
  const CoverageStore::Config c = fz::config(require_datum);
  fg::core::FakeClock clock;
  CoverageStore store(c, ops, clock);
  const CoverageStore::RestoreReport r = store.restore();
  const std::uint8_t* cells = store.cells();
  STORE_CHECK(store.cell_count() == fz::kCells);
  STORE_CHECK(r.processed_cells == nonzero(cells));

  // Nothing corrupt accepted.
  std::uint64_t generation = 0;
  const bool snap_valid =
      f.present[fz::kSnapshot] && snapshot_ok(f.bytes[fz::kSnapshot], c, generation);
  if (r.snapshot == CoverageStore::SnapshotState::kLoaded) {
    STORE_CHECK(snap_valid);
    STORE_CHECK(r.generation == generation);
  }
  CoverageStore::Datum d;
  const bool datum_valid = f.present[fz::kDatum] && datum_ok(f.bytes[fz::kDatum], d);
  STORE_CHECK(r.datum_present == datum_valid);
  if (r.datum_present) {
    STORE_CHECK(std::memcmp(&r.datum, &d, sizeof d) == 0);
  }
  if (require_datum) STORE_CHECK(r.processed_cells == 0 || r.datum_present);
  if (snap_valid && !r.map_without_datum)
    STORE_CHECK(r.snapshot == CoverageStore::SnapshotState::kLoaded);
  if (r.map_without_datum) STORE_CHECK(r.processed_cells == 0 && r.set_aside_cells > 0);

  // Nothing invented: every cell is the snapshot's (or 0), or a record the journal holds.
  std::vector<bool> held(fz::kCells * 256, false);
  const Bytes& j = f.bytes[fz::kJournal];
  for (std::size_t o = 0; o + 5 <= j.size(); ++o) {
    const std::uint32_t index = le32(&j[o]);
    if (index < fz::kCells) held[index * 256 + j[o + 4]] = true;
  }
  const bool snapshot_used = r.snapshot == CoverageStore::SnapshotState::kLoaded;
  for (std::size_t k = 0; k < fz::kCells; ++k) {
    const std::uint8_t base = snapshot_used ? f.bytes[fz::kSnapshot][48 + k] : 0;
    if (cells[k] != base) STORE_CHECK(held[k * 256 + cells[k]]);
  }
  if (r.blocks_replayed == 0) {
    for (std::size_t k = 0; k < fz::kCells; ++k) {
      STORE_CHECK(cells[k] == (snapshot_used ? f.bytes[fz::kSnapshot][48 + k] : 0));
    }
  }
  check_second_restore(store, c, ops, clock);
}

struct Block {
  std::size_t begin = 0, end = 0;  ///< bytes in the journal
  bool damaged = false;
};

void generated(const std::uint8_t* data, std::size_t size, bool require_datum) {
  std::size_t at = 1;
  auto u8 = [&]() -> std::uint8_t { return at < size ? data[at++] : 0; };
  auto u16 = [&]() -> unsigned { return u8() | static_cast<unsigned>(u8()) << 8; };
  std::uint32_t rng = 0x9E3779B9u ^ u8();
  auto next = [&] {
    rng ^= rng << 13;
    rng ^= rng >> 17;
    rng ^= rng << 5;
    return rng;
  };
  const int nblocks = 1 + u8() % 24;
  const int snapshot_after = u8();
  const CoverageStore::Config c = fz::config(require_datum);
  MemFileOps ops;
  ops.add_dir(fz::kDir);
  fg::core::FakeClock clock;
  std::vector<Block> blocks;  // of the journal generation the snapshot (if any) starts
  {
    CoverageStore store(c, ops, clock);
    store.restore();
    store.set_datum(kDatum);
    clock.advance_us(10'000);
    store.writer_step(clock.now_us());
    std::vector<std::uint8_t> live(fz::kCells, 0);
    for (int b = 0; b < nblocks; ++b) {
      if (b == snapshot_after) {
        STORE_CHECK(store.snapshot_now(clock.now_us()));
        blocks.clear();
      }
      const std::size_t before = ops.get(fz::file_name(fz::kJournal)).size();
      const int n = 1 + static_cast<int>(next() % 8);
      for (int k = 0; k < n; ++k) {
        const std::uint32_t index = next() % fz::kCells;
        ++live[index];
        store.record_change(index, live[index]);
      }
      clock.advance_us(10'000);
      store.writer_step(clock.now_us());
      const std::size_t after = ops.get(fz::file_name(fz::kJournal)).size();
      STORE_CHECK(after > before);  // one block per step
      blocks.push_back({before, after, false});
    }
  }
  Bytes snap = ops.get(fz::file_name(fz::kSnapshot));
  Bytes journal = ops.get(fz::file_name(fz::kJournal));
  Bytes datum = ops.get(fz::file_name(fz::kDatum));
  const bool has_snapshot = ops.has(fz::file_name(fz::kSnapshot));
  const Bytes original_journal = journal;

  // Damage: at most 4 single-bit flips in all (CRC-32 has Hamming distance 5 at these block
  // sizes: every such error is detected), whole blocks zeroed, one truncation.
  bool snapshot_damaged = false, datum_damaged = false, journal_bits = false;
  std::size_t flips = 0;
  for (int op = 0; op < 8 && at + 6 <= size; ++op) {
    const std::uint8_t kind = u8() % 5;
    const unsigned a = u16(), b = u16();
    const std::uint8_t bit = static_cast<std::uint8_t>(1u << (u8() % 8));
    if (kind == 0 && !journal.empty() && flips < 4) {
      const std::size_t p = a % journal.size();
      journal[p] ^= bit;
      ++flips;
    } else if (kind == 1 && !blocks.empty()) {
      const std::size_t i = a % blocks.size();
      const std::size_t last = i + b % (blocks.size() - i);
      for (std::size_t k = i; k <= last; ++k) {
        for (std::size_t p = blocks[k].begin; p < blocks[k].end && p < journal.size(); ++p)
          journal[p] = 0;
      }
    } else if (kind == 2) {
      journal.resize(a % (journal.size() + 1));
    } else if (kind == 3 && has_snapshot && flips < 4) {
      snap[a % snap.size()] ^= bit;
      ++flips;
      snapshot_damaged = true;
    } else if (kind == 4 && !datum.empty() && flips < 4) {
      datum[a % datum.size()] ^= bit;
      ++flips;
      datum_damaged = true;
    }
  }
  // What changed, from the bytes (two flips of one bit cancel): a block is damaged when a byte
  // of it differs or the truncation cut it.
  for (Block& blk : blocks) {
    for (std::size_t p = blk.begin; p < blk.end && !blk.damaged; ++p) {
      const bool changed = p >= journal.size() || journal[p] != original_journal[p];
      blk.damaged = changed;
      journal_bits |= changed && p < journal.size();
    }
  }
  snapshot_damaged = has_snapshot && snap != ops.get(fz::file_name(fz::kSnapshot));
  datum_damaged = datum != ops.get(fz::file_name(fz::kDatum));
  ops.put(fz::file_name(fz::kJournal), journal);
  if (has_snapshot) ops.put(fz::file_name(fz::kSnapshot), snap);
  ops.put(fz::file_name(fz::kDatum), datum);

  // The expected map: the snapshot's cells, then every intact block in order.
  Bytes expected(fz::kCells, 0);
  std::size_t intact = 0;
  bool intact_after_damage = false, seen_damage = false;
  if (!snapshot_damaged) {
    if (has_snapshot) std::memcpy(expected.data(), snap.data() + 48, fz::kCells);
    for (const Block& blk : blocks) {
      if (blk.damaged) {
        seen_damage = true;
        continue;
      }
      ++intact;
      intact_after_damage |= seen_damage;
      for (std::size_t p = blk.begin + CoverageStore::kBlockHeaderBytes; p + 5 <= blk.end; p += 5) {
        expected[le32(&original_journal[p])] = original_journal[p + 4];
      }
    }
  }
  const bool set_aside = require_datum && datum_damaged && nonzero(expected.data()) > 0;
  if (set_aside) expected.assign(fz::kCells, 0);

  CoverageStore store(c, ops, clock);
  const CoverageStore::RestoreReport r = store.restore();
  STORE_CHECK(Bytes(store.cells(), store.cells() + store.cell_count()) == expected);
  STORE_CHECK(r.processed_cells == nonzero(expected.data()));
  STORE_CHECK(r.map_without_datum == set_aside);
  if (!snapshot_damaged) {
    STORE_CHECK(r.blocks_replayed == intact);
    if (!set_aside && intact_after_damage) STORE_CHECK(r.journal_corrupt);
    if (!journal_bits && !set_aside) STORE_CHECK(!r.journal_corrupt && !r.journal_rejected);
  } else {
    STORE_CHECK(r.snapshot == CoverageStore::SnapshotState::kRejected);
  }
  check_second_restore(store, c, ops, clock);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  const bool require_datum = (data[0] & 4) != 0;
  if ((data[0] & 3) == 1) {
    generated(data, size, require_datum);
  } else {
    raw(data, size, require_datum);
  }
  return 0;
}
