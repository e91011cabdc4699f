// The coverage store under damage and loss: journal blocks damaged anywhere (resynchronised),
// a missing or corrupt datum (the map set aside), the state directory removed while running,
// a failed final save, and the persisted fault record.
#include <gtest/gtest.h>

#include <chrono>
#include <cstring>
#include <filesystem>
#include <random>
#include <thread>
#include <vector>

#include "core/sanitizer_scale_test_support.h"
#include "io/coverage_store.h"
#include "io/crc32.h"
#include "io/mem_file_ops.h"
#include "io/store_fuzz_test_support.h"
#include "io/store_test_support.h"

namespace fg::io {
namespace {

using testing::FaultyFileOps;
using testing::MemFileOps;
using testing::TempDir;
using Kind = CoverageStore::FaultKind;

constexpr std::int32_t kW = 64;
constexpr std::int32_t kH = 48;
constexpr std::size_t kCells = static_cast<std::size_t>(kW * kH);
const CoverageStore::Datum kDatum{52.1, 10.2, 101.5};

CoverageStore::Config config_in(const std::string& dir) {
  CoverageStore::Config c;
  c.state_dir = dir;
  c.resolution_m = 0.5;
  c.width_cells = kW;
  c.height_cells = kH;
  c.ring_capacity = 1024;
  c.records_per_block = 64;
  c.snapshot_interval_us = 3'600'000'000;
  c.snapshot_journal_bytes = 1u << 30;
  c.snapshot_on_stop = false;
  return c;
}

/// A live map plus a store driven by hand on a fake clock, on any FileOps.
struct Rig {
  Rig(const CoverageStore::Config& c, FileOps& ops)
      : config(c), live(kCells, 0), store(c, ops, clock) {
    report = store.restore();
    std::memcpy(live.data(), store.cells(), live.size());
  }
  void set(std::uint32_t index, std::uint8_t passes) {
    live[index] = passes;
    store.record_change(index, passes);
  }
  void pass(std::uint32_t index) {
    set(index, static_cast<std::uint8_t>(live[index] == 255 ? 255 : live[index] + 1));
  }
  void random_passes(int n, std::mt19937& rng) {
    std::uniform_int_distribution<std::uint32_t> cell(0, kCells - 1);
    for (int k = 0; k < n; ++k) pass(cell(rng));
  }
  void step(core::TimeUs dt_us = 10'000) {
    clock.advance_us(dt_us);
    store.resync_step([this](std::int64_t i, std::int64_t j) {
      return live[static_cast<std::size_t>(j * kW + i)];
    });
    store.writer_step(clock.now_us());
  }
  std::vector<std::uint8_t> shadow() const {
    return {store.cells(), store.cells() + store.cell_count()};
  }
  std::int64_t processed() const {
    std::int64_t n = 0;
    for (std::uint8_t v : live) n += v != 0;
    return n;
  }

  CoverageStore::Config config;
  core::FakeClock clock;
  std::vector<std::uint8_t> live;
  CoverageStore store;
  CoverageStore::RestoreReport report;
};

std::vector<std::uint8_t> restore_in(const CoverageStore::Config& c, FileOps& ops,
                                     CoverageStore::RestoreReport* report = nullptr) {
  Rig r(c, ops);
  if (report != nullptr) *report = r.report;
  return r.shadow();
}

constexpr std::size_t kBlock20 =
    CoverageStore::kBlockHeaderBytes + 20 * CoverageStore::kRecordBytes;

/// `blocks` journal blocks of 20 records each, block b setting cells 20 b .. 20 b + 19 to 1
/// (so each block's cells are its own), after a datum. Returns the live map.
std::vector<std::uint8_t> write_blocks(const CoverageStore::Config& c, FileOps& ops, int blocks) {
  Rig r(c, ops);
  r.store.set_datum(kDatum);
  r.step();
  for (int b = 0; b < blocks; ++b) {
    for (std::uint32_t k = 0; k < 20; ++k) r.set(static_cast<std::uint32_t>(20 * b) + k, 1);
    r.step();
  }
  EXPECT_EQ(r.store.counters().blocks_written, static_cast<std::uint32_t>(blocks));
  return r.live;
}

std::int64_t cells_of_blocks(const std::vector<std::uint8_t>& m, int first, int last) {
  std::int64_t n = 0;
  for (int b = first; b <= last; ++b) {
    for (int k = 0; k < 20; ++k) n += m[static_cast<std::size_t>(20 * b + k)] != 0;
  }
  return n;
}

// ---- journal damage (resynchronisation) ----------------------------------------------------

TEST(StoreJournalDamage, FlippedMagicOfTheFirstBlockLosesOnlyThatBlock) {
  MemFileOps ops;
  const auto c = config_in("state");
  write_blocks(c, ops, 10);
  auto j = ops.get("state/coverage.journal");
  ASSERT_EQ(j.size(), 10 * kBlock20);
  j[0] ^= 0x01;  // "FGJ1" -> "GGJ1": before, the whole journal was taken as foreign
  ops.put("state/coverage.journal", j);
  CoverageStore::RestoreReport rep;
  const auto m = restore_in(c, ops, &rep);
  EXPECT_TRUE(rep.journal_corrupt);  // a damaged header: a fault, not a torn tail
  EXPECT_FALSE(rep.journal_rejected);
  EXPECT_FALSE(rep.torn_tail);
  EXPECT_EQ(rep.blocks_replayed, 9u);
  EXPECT_EQ(rep.blocks_lost, 1u);
  EXPECT_EQ(rep.bytes_skipped, kBlock20);
  EXPECT_EQ(rep.processed_cells, 180);  // 180 of 200 cells (was 0 of 200)
  EXPECT_EQ(cells_of_blocks(m, 0, 0), 0);
  EXPECT_EQ(cells_of_blocks(m, 1, 9), 180);
  EXPECT_TRUE(ops.has("state/coverage.journal.rejected-1"));  // the damaged file, kept
  EXPECT_EQ(ops.get("state/coverage.journal.rejected-1"), j);
  EXPECT_EQ(rep.recorded_faults.of(Kind::kJournalDamaged), 1u);
}

TEST(StoreJournalDamage, EveryBlockButTheDamagedOneIsReplayedWhereverTheDamageIs) {
  for (int damaged = 0; damaged < 10; ++damaged) {
    for (std::size_t at : {std::size_t{0}, std::size_t{5}, std::size_t{17}, std::size_t{22},
                           std::size_t{27}, std::size_t{28}, std::size_t{60}, kBlock20 - 1}) {
      MemFileOps ops;
      const auto c = config_in("s");
      write_blocks(c, ops, 10);
      auto j = ops.get("s/coverage.journal");
      j[static_cast<std::size_t>(damaged) * kBlock20 + at] ^= 0x40;
      ops.put("s/coverage.journal", j);
      CoverageStore::RestoreReport rep;
      const auto m = restore_in(c, ops, &rep);
      SCOPED_TRACE(::testing::Message() << "block " << damaged << " byte " << at);
      EXPECT_EQ(rep.blocks_replayed, 9u);
      EXPECT_EQ(cells_of_blocks(m, damaged, damaged), 0);
      EXPECT_EQ(rep.processed_cells, 180);
      if (damaged < 9) {
        EXPECT_TRUE(rep.journal_corrupt);  // damage followed by intact blocks
        EXPECT_EQ(rep.blocks_lost, 1u);
      } else if (at < 8) {
        EXPECT_TRUE(rep.journal_corrupt);  // the last block's header no longer starts a block
      } else {
        // A bad CRC in the last block looks like a crash mid-write: a torn tail, no fault.
        EXPECT_TRUE(rep.torn_tail);
        EXPECT_FALSE(rep.journal_corrupt);
      }
    }
  }
}

TEST(StoreJournalDamage, ZeroedRunAcrossBlocksLosesOnlyTheBlocksItTouches) {
  MemFileOps ops;
  const auto c = config_in("s");
  write_blocks(c, ops, 10);
  auto j = ops.get("s/coverage.journal");
  std::fill(j.begin() + 3 * kBlock20 + 50, j.begin() + 5 * kBlock20 + 10, 0);  // blocks 3, 4, 5
  ops.put("s/coverage.journal", j);
  CoverageStore::RestoreReport rep;
  const auto m = restore_in(c, ops, &rep);
  EXPECT_TRUE(rep.journal_corrupt);
  EXPECT_EQ(rep.blocks_replayed, 7u);
  EXPECT_EQ(rep.blocks_lost, 3u);
  EXPECT_EQ(rep.bytes_skipped, 3 * kBlock20);
  EXPECT_EQ(cells_of_blocks(m, 0, 2), 60);
  EXPECT_EQ(cells_of_blocks(m, 3, 5), 0);
  EXPECT_EQ(cells_of_blocks(m, 6, 9), 80);
}

TEST(StoreJournalDamage, ASkippedBlockKeepsTheOlderValueOfItsCells) {
  MemFileOps ops;
  const auto c = config_in("s");
  {
    Rig r(c, ops);
    r.store.set_datum(kDatum);
    r.set(7, 1);
    r.step();
    ASSERT_TRUE(r.store.snapshot_now(r.clock.now_us()));  // cell 7 = 1 in the snapshot
    r.set(7, 2);
    r.step();  // block 0
    r.set(7, 3);
    r.set(8, 1);
    r.step();  // block 1: lost below
    r.set(9, 1);
    r.step();  // block 2
  }
  auto j = ops.get("s/coverage.journal");
  const std::size_t b0 = CoverageStore::kBlockHeaderBytes + CoverageStore::kRecordBytes;
  j[b0 + 30] ^= 0x01;  // inside block 1's records
  ops.put("s/coverage.journal", j);
  CoverageStore::RestoreReport rep;
  const auto m = restore_in(c, ops, &rep);
  EXPECT_EQ(m[7], 2);  // block 0's value, never block 1's lost 3
  EXPECT_EQ(m[8], 0);
  EXPECT_EQ(m[9], 1);
  EXPECT_EQ(rep.blocks_lost, 1u);
}

TEST(StoreJournalDamage, GarbageBeyondOneBlockAtTheEndIsDamageNotATornTail) {
  MemFileOps ops;
  const auto c = config_in("s");
  write_blocks(c, ops, 4);
  auto j = ops.get("s/coverage.journal");
  const std::size_t intact = j.size();
  std::mt19937 rng(3);
  for (int k = 0; k < 2000; ++k) j.push_back(static_cast<std::uint8_t>(rng() | 1));
  ops.put("s/coverage.journal", j);
  CoverageStore::RestoreReport rep;
  const auto m = restore_in(c, ops, &rep);
  EXPECT_TRUE(rep.journal_corrupt);
  EXPECT_FALSE(rep.torn_tail);
  EXPECT_EQ(rep.blocks_replayed, 4u);
  EXPECT_EQ(rep.bytes_skipped, j.size() - intact);
  EXPECT_EQ(cells_of_blocks(m, 0, 3), 80);
  // A torn block (its start, then the end of the file) is normal.
  MemFileOps torn;
  write_blocks(c, torn, 4);
  auto t = torn.get("s/coverage.journal");
  t.insert(t.end(), t.begin(), t.begin() + 40);  // the first 40 bytes of a fifth block
  torn.put("s/coverage.journal", t);
  restore_in(c, torn, &rep);
  EXPECT_TRUE(rep.torn_tail);
  EXPECT_FALSE(rep.journal_corrupt);
  EXPECT_EQ(rep.torn_tail_bytes, 40u);
  EXPECT_FALSE(rep.recorded_faults.any());
}

TEST(StoreJournalDamage, ACopiedOrOutOfOrderBlockIsSkipped) {
  MemFileOps ops;
  const auto c = config_in("s");
  write_blocks(c, ops, 6);
  auto j = ops.get("s/coverage.journal");
  // Block 1 copied after block 4: its sequence is not higher than 4's, so it is not applied
  // again (it would set nothing new here, but an old value must never return).
  std::vector<std::uint8_t> copy(j.begin() + kBlock20, j.begin() + 2 * kBlock20);
  j.insert(j.begin() + 5 * kBlock20, copy.begin(), copy.end());
  ops.put("s/coverage.journal", j);
  CoverageStore::RestoreReport rep;
  const auto m = restore_in(c, ops, &rep);
  EXPECT_EQ(rep.blocks_replayed, 6u);
  EXPECT_EQ(rep.blocks_lost, 0u);
  EXPECT_TRUE(rep.journal_corrupt);
  EXPECT_EQ(rep.bytes_skipped, kBlock20);
  EXPECT_EQ(cells_of_blocks(m, 0, 5), 120);
}

TEST(StoreJournalDamage, RestoreStaysLinearOnAJournalFullOfFalseBlockHeaders) {
  // Worst case for a resynchronising scan: every 28 bytes a header with our magic, geometry and
  // generation claiming 8192 records (40 KiB) with a wrong CRC. Checking each candidate by
  // re-reading its records would cost ~1500x the file; prefix CRC registers make it one pass.
  MemFileOps ops;
  const auto c = config_in("s");
  write_blocks(c, ops, 2);
  auto j = ops.get("s/coverage.journal");
  std::vector<std::uint8_t> fake(j.begin(), j.begin() + CoverageStore::kBlockHeaderBytes);
  fake[16] = 99;    // sequence
  fake[20] = 0x00;  // count = 8192
  fake[21] = 0x20;
  fake[22] = fake[23] = 0;
  fake[24] ^= 0xFF;  // CRC wrong
  const std::size_t garbage_bytes =
      static_cast<std::size_t>(fg::testing::sanitizer_scaled(4 << 20, 8));
  std::vector<std::uint8_t> big(j.begin(), j.begin() + kBlock20);  // block 0
  while (big.size() < garbage_bytes) big.insert(big.end(), fake.begin(), fake.end());
  big.insert(big.end(), j.begin() + kBlock20, j.end());  // block 1 after the garbage
  ops.put("s/coverage.journal", big);
  const auto t0 = std::chrono::steady_clock::now();
  CoverageStore::RestoreReport rep;
  const auto m = restore_in(c, ops, &rep);
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf("restore of a %.1f MiB journal of false headers: %.0f ms\n", big.size() / 1048576.0,
              s * 1e3);
  EXPECT_EQ(rep.blocks_replayed, 2u);
  EXPECT_EQ(cells_of_blocks(m, 0, 1), 40);
  EXPECT_TRUE(rep.journal_corrupt);
  EXPECT_LT(s, 3.0);  // quadratic re-reading: ~6 GB of CRC, minutes here
}

TEST(StoreJournalDamage, StaleBlocksAfterTheCurrentOnesAreIgnoredWithoutAFault) {
  // A power cut after a snapshot can leave the old generation's blocks behind the new ones
  // (the truncation not yet on disk): they are stale, not damage.
  MemFileOps ops;
  const auto c = config_in("s");
  std::vector<std::uint8_t> old_journal, truth;
  {
    Rig r(c, ops);
    r.store.set_datum(kDatum);
    for (int b = 0; b < 5; ++b) {
      for (std::uint32_t k = 0; k < 20; ++k) r.set(static_cast<std::uint32_t>(20 * b) + k, 1);
      r.step();
    }
    old_journal = ops.get("s/coverage.journal");
    ASSERT_TRUE(r.store.snapshot_now(r.clock.now_us()));
    for (std::uint32_t k = 0; k < 20; ++k) r.set(500 + k, 2);
    r.step();
    truth = r.live;
  }
  auto j = ops.get("s/coverage.journal");
  j.insert(j.end(), old_journal.begin() + static_cast<std::ptrdiff_t>(j.size()), old_journal.end());
  ops.put("s/coverage.journal", j);
  CoverageStore::RestoreReport rep;
  EXPECT_EQ(restore_in(c, ops, &rep), truth);
  EXPECT_FALSE(rep.journal_corrupt);
  EXPECT_FALSE(rep.journal_rejected);
  EXPECT_EQ(rep.damaged_regions, 0u);
}

// ---- datum ---------------------------------------------------------------------------------

TEST(StoreDatum, AMapWithoutItsDatumIsSetAsideAndTheOperatorCanRestoreIt) {
  MemFileOps ops;
  auto c = config_in("s");
  c.require_datum = true;
  std::vector<std::uint8_t> truth;
  {
    Rig r(c, ops);
    r.store.set_datum(kDatum);
    r.set(3, 1);
    r.step();
    ASSERT_TRUE(r.store.snapshot_now(r.clock.now_us()));
    r.set(4, 2);
    r.step();
    truth = r.live;
  }
  ASSERT_EQ(ops.unlink("s/map.datum"), 0);  // deleted: the cells' frame is unknown
  {
    Rig r(c, ops);
    EXPECT_TRUE(r.report.map_without_datum);
    EXPECT_EQ(r.report.set_aside_cells, 2);
    EXPECT_EQ(r.report.processed_cells, 0);  // never shown as coverage somewhere else
    EXPECT_EQ(r.shadow(), std::vector<std::uint8_t>(kCells, 0));
    EXPECT_EQ(r.report.set_aside, "coverage.snap.rejected-1 coverage.journal.rejected-1");
    EXPECT_TRUE(r.store.faults().datum_rejected);
    EXPECT_TRUE(r.store.faults().snapshot_rejected);  // the daemon's storage fault today
    EXPECT_EQ(r.report.recorded_faults.of(Kind::kDatumSetAside), 1u);
    r.step();  // the writer writes the fault record
  }
  // The operator's way back: move the files back, write the datum they belong to.
  ASSERT_EQ(ops.rename("s/coverage.snap.rejected-1", "s/coverage.snap"), 0);
  ASSERT_EQ(ops.rename("s/coverage.journal.rejected-1", "s/coverage.journal"), 0);
  CoverageStore::Datum d;
  EXPECT_EQ(CoverageStore::read_datum_file(ops, "s", d), CoverageStore::DatumFile::kMissing);
  ASSERT_EQ(CoverageStore::write_datum_file(ops, "s", kDatum), 0);
  EXPECT_EQ(CoverageStore::read_datum_file(ops, "s", d), CoverageStore::DatumFile::kValid);
  CoverageStore::RestoreReport rep;
  EXPECT_EQ(restore_in(c, ops, &rep), truth);
  EXPECT_TRUE(rep.datum_present);
  EXPECT_FALSE(rep.map_without_datum);
  EXPECT_EQ(rep.recorded_faults.of(Kind::kDatumSetAside), 1u);  // still on record
}

TEST(StoreDatum, ACorruptDatumSetsAsideTheMapWithIt) {
  MemFileOps ops;
  auto c = config_in("s");
  c.require_datum = true;
  write_blocks(c, ops, 3);  // journal only (generation 0)
  auto d = ops.get("s/map.datum");
  d[12] ^= 0x08;  // the latitude shifted: the CRC fails
  ops.put("s/map.datum", d);
  CoverageStore::RestoreReport rep;
  restore_in(c, ops, &rep);
  EXPECT_TRUE(rep.datum_rejected);
  EXPECT_TRUE(rep.map_without_datum);
  EXPECT_EQ(rep.processed_cells, 0);
  EXPECT_EQ(rep.set_aside_cells, 60);
  EXPECT_TRUE(ops.has("s/map.datum.rejected-1"));
  EXPECT_TRUE(ops.has("s/coverage.journal.rejected-1"));
  CoverageStore::Datum out;
  ops.put("s/map.datum", d);
  EXPECT_EQ(CoverageStore::read_datum_file(ops, "s", out), CoverageStore::DatumFile::kCorrupt);
}

TEST(StoreDatum, WithoutRequireDatumTheMapIsKept) {
  // The store alone (its own tests, tools) does not insist; the daemon sets require_datum.
  MemFileOps ops;
  const auto c = config_in("s");
  const auto truth = write_blocks(c, ops, 3);
  ASSERT_EQ(ops.unlink("s/map.datum"), 0);
  CoverageStore::RestoreReport rep;
  EXPECT_EQ(restore_in(c, ops, &rep), truth);
  EXPECT_FALSE(rep.map_without_datum);
}

TEST(StoreDatum, NoCellReachesTheDiskBeforeItsDatum) {
  MemFileOps ops;
  auto c = config_in("s");
  c.require_datum = true;
  Rig r(c, ops);
  for (std::uint32_t k = 0; k < 30; ++k) r.set(k, 1);  // swept before the datum was handed
  for (int k = 0; k < 20; ++k) r.step();
  EXPECT_EQ(r.store.counters().blocks_written, 0u);
  EXPECT_EQ(r.store.counters().snapshots, 0u);
  EXPECT_FALSE(r.store.faults().storage);  // held, not failing
  EXPECT_TRUE(ops.get("s/coverage.journal").empty());
  r.store.set_datum(kDatum);
  r.step();
  EXPECT_TRUE(ops.has("s/map.datum"));
  EXPECT_EQ(r.store.counters().snapshots, 1u);  // the held cells, with their datum
  r.set(40, 1);
  r.step();
  EXPECT_EQ(r.store.counters().blocks_written, 1u);
  const auto truth = r.live;
  CoverageStore::RestoreReport rep;
  EXPECT_EQ(restore_in(c, ops, &rep), truth);
  EXPECT_TRUE(rep.datum_present);
}

// ---- the state directory removed while running ---------------------------------------------

TEST(StoreStateDirLoss, RemovedDirectoryIsRecreatedAndRewrittenFromTheShadow) {
  TempDir d;
  const auto c = config_in(d.file("state"));
  PosixFileOps ops;
  std::mt19937 rng(21);
  Rig r(c, ops);
  r.store.set_datum(kDatum);
  for (int k = 0; k < 30; ++k) {
    r.random_passes(20, rng);
    r.step();
  }
  ASSERT_TRUE(r.store.snapshot_now(r.clock.now_us()));
  r.random_passes(20, rng);
  r.step();
  std::filesystem::remove_all(c.state_dir);  // rm -rf while the writer runs
  r.random_passes(20, rng);
  r.step();
  EXPECT_TRUE(r.store.faults().storage);  // raised ...
  EXPECT_TRUE(r.store.faults().state_dir_lost);
  EXPECT_EQ(r.store.counters().state_dir_losses, 1u);
  EXPECT_TRUE(std::filesystem::exists(c.state_dir + "/coverage.snap"));  // ... and repaired
  EXPECT_TRUE(std::filesystem::exists(c.state_dir + "/map.datum"));
  for (int k = 0; k < 250; ++k) {
    r.random_passes(5, rng);
    r.step();
  }
  EXPECT_FALSE(r.store.faults().storage);        // cleared after fault_min_active (2 s)
  EXPECT_TRUE(r.store.faults().state_dir_lost);  // latched for the run
  EXPECT_EQ(r.store.counters().state_dir_losses, 1u);
  EXPECT_EQ(r.store.recorded_faults().of(Kind::kStateDirLost), 1u);
  const auto truth = r.live;
  CoverageStore::RestoreReport rep;
  PosixFileOps ops2;
  EXPECT_EQ(restore_in(c, ops2, &rep), truth);  // the map on disk is the live map
  EXPECT_TRUE(rep.datum_present);
  EXPECT_EQ(rep.recorded_faults.of(Kind::kStateDirLost), 1u);
  EXPECT_EQ(rep.recorded_faults.of(Kind::kWriteErrors), 0u);
}

TEST(StoreStateDirLoss, AReplacedDirectoryKeepsItsForeignFilesAside) {
  MemFileOps ops;
  ops.add_dir("card");
  const auto c = config_in("card/state");
  Rig r(c, ops);
  r.store.set_datum(kDatum);
  r.set(1, 1);
  r.step();
  ops.remove_all("card/state");
  ops.add_dir("card/state");  // another card, with another map on it
  ops.put("card/state/coverage.snap", {1, 2, 3});
  r.set(2, 1);
  r.step();
  EXPECT_EQ(ops.get("card/state/coverage.snap.rejected-1"), (std::vector<std::uint8_t>{1, 2, 3}));
  EXPECT_EQ(r.store.counters().state_dir_losses, 1u);
  CoverageStore::RestoreReport rep;
  EXPECT_EQ(restore_in(c, ops, &rep), r.live);
}

TEST(StoreStateDirLoss, AFileRemovedOrReplacedUnderTheWriterIsRewritten) {
  for (const char* name : {"coverage.journal", "coverage.snap", "map.datum"}) {
    for (bool replace : {false, true}) {
      SCOPED_TRACE(::testing::Message() << name << (replace ? " replaced" : " removed"));
      MemFileOps ops;
      const auto c = config_in("s");
      Rig r(c, ops);
      r.store.set_datum(kDatum);
      r.set(1, 1);
      r.step();
      ASSERT_TRUE(r.store.snapshot_now(r.clock.now_us()));
      r.set(2, 1);
      r.step();
      const std::string path = std::string("s/") + name;
      ops.unlink(path.c_str());
      if (replace) ops.put(path, {9, 9, 9});
      r.set(3, 1);
      r.step();
      EXPECT_EQ(r.store.counters().state_dir_losses, 1u);
      EXPECT_EQ(ops.has(path + ".rejected-1"), replace);
      CoverageStore::RestoreReport rep;
      EXPECT_EQ(restore_in(c, ops, &rep), r.live);
      EXPECT_TRUE(rep.datum_present);
    }
  }
}

TEST(StoreStateDirLoss, AMissingParentIsRetriedUntilItIsBack) {
  MemFileOps ops;
  ops.add_dir("mnt");
  const auto c = config_in("mnt/state");
  Rig r(c, ops);
  r.store.set_datum(kDatum);
  r.set(1, 1);
  r.step();
  ops.remove_all("mnt/state");
  ops.remove_all("mnt");  // the card is gone
  for (int k = 0; k < 300; ++k) {
    r.set(static_cast<std::uint32_t>(k + 10), 1);
    r.step();
  }
  EXPECT_TRUE(r.store.faults().storage);
  EXPECT_EQ(r.store.counters().state_dir_losses, 1u);  // one loss, however many retries
  ops.add_dir("mnt");
  for (int k = 0; k < 300; ++k) r.step();
  EXPECT_FALSE(r.store.faults().storage);
  CoverageStore::RestoreReport rep;
  EXPECT_EQ(restore_in(c, ops, &rep), r.live);
}

// ---- the final save ------------------------------------------------------------------------

TEST(StoreFinalSave, AFailedFinalSaveIsReportedAndKeepsThePreviousSnapshot) {
  TempDir d;
  auto c = config_in(d.path());
  c.snapshot_on_stop = true;
  FaultyFileOps ops;
  std::mt19937 rng(31);
  std::vector<std::uint8_t> before;
  {
    Rig r(c, ops);
    r.store.set_datum(kDatum);
    r.random_passes(200, rng);
    r.step();
    ASSERT_TRUE(r.store.snapshot_now(r.clock.now_us()));
    before = testing::read_bytes(d.file("coverage.snap"));
    r.random_passes(200, rng);
    ops.fail_writes = true;  // a read-only remount under the daemon
    ops.error = EROFS;
    const auto rep = r.store.finish(r.clock.now_us());
    EXPECT_FALSE(rep.saved);
    EXPECT_FALSE(rep.snapshot_written);
    EXPECT_EQ(rep.error, EROFS);
    EXPECT_STREQ(rep.operation, "write");
    EXPECT_TRUE(r.store.faults().final_save_failed);
  }
  EXPECT_EQ(testing::read_bytes(d.file("coverage.snap")), before);  // never a partial one
  EXPECT_FALSE(std::filesystem::exists(d.file("coverage.snap.tmp")));
}

TEST(StoreFinalSave, ASnapshotFailingAfterTheJournalWasSyncedLosesNothing) {
  MemFileOps ops;
  auto c = config_in("s");
  c.snapshot_on_stop = true;
  std::vector<std::uint8_t> truth;
  {
    Rig r(c, ops);
    r.store.set_datum(kDatum);
    for (std::uint32_t k = 0; k < 300; ++k) r.set(k, 1);
    r.step();
    truth = r.live;
    ops.capacity_bytes = ops.used_bytes() + 100;  // the journal is written, no room for a snapshot
    const auto rep = r.store.finish(r.clock.now_us());
    EXPECT_TRUE(rep.saved);  // the fsynced journal holds it all
    EXPECT_FALSE(rep.snapshot_written);
    EXPECT_EQ(rep.error, ENOSPC);
  }
  ops.capacity_bytes = static_cast<std::size_t>(-1);
  EXPECT_EQ(restore_in(c, ops), truth);
}

TEST(StoreFinalSave, AResyncUnfinishedAtStopIsCompletedFromTheLiveMap) {
  for (bool give_live : {false, true}) {
    MemFileOps ops;
    auto c = config_in("s");
    c.ring_capacity = 64;
    std::vector<std::uint8_t> truth;
    {
      Rig r(c, ops);
      r.store.set_datum(kDatum);
      r.step();
      for (std::uint32_t k = 0; k < 500; ++k) r.set(k, 1);  // overflows the ring
      ASSERT_TRUE(r.store.resync_pending());
      truth = r.live;
      const auto rep = r.store.finish(r.clock.now_us(), give_live ? r.live.data() : nullptr);
      EXPECT_EQ(rep.saved, give_live);
      if (!give_live) {
        EXPECT_STREQ(rep.operation, "resync incomplete");
      }
    }
    if (give_live) {
      EXPECT_EQ(restore_in(c, ops), truth);
    }
  }
}

TEST(StoreFinalSave, TheWriterThreadReportsTheOutcomeOfStop) {
  TempDir d;
  auto c = config_in(d.path());
  c.poll_period_us = 2'000;
  c.snapshot_on_stop = true;
  core::SteadyClock clock;
  FaultyFileOps ops;
  CoverageStore store(c, ops, clock);
  store.restore();
  store.set_datum(kDatum);
  ASSERT_TRUE(store.start());
  for (std::uint32_t k = 0; k < 100; ++k) store.record_change(k, 1);
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  ops.fail_writes = true;
  ops.fail_fsync = true;
  ops.error = EIO;
  for (std::uint32_t k = 100; k < 200; ++k) store.record_change(k, 1);
  const auto rep = store.stop();
  EXPECT_FALSE(rep.saved);
  EXPECT_EQ(rep.error, EIO);
  EXPECT_FALSE(store.stop().saved);  // idempotent
  EXPECT_TRUE(store.faults().final_save_failed);
}

// ---- the fault record ----------------------------------------------------------------------

TEST(StoreFaultRecord, FaultsStayOnRecordAcrossRestartsUntilCleared) {
  MemFileOps ops;
  const auto c = config_in("s");
  write_blocks(c, ops, 3);
  ops.put("s/coverage.snap", {1, 2, 3});  // set aside at the next start
  {
    Rig r(c, ops);
    EXPECT_EQ(r.report.recorded_faults.of(Kind::kSnapshotSetAside), 1u);
    r.step();  // the writer persists the record
  }
  EXPECT_EQ(ops.get("s/storage.faults").size(), CoverageStore::kFaultRecordBytes);
  {
    Rig r(c, ops);  // a clean start: the earlier fault is still reported
    EXPECT_EQ(r.report.snapshot, CoverageStore::SnapshotState::kMissing);
    EXPECT_FALSE(r.store.faults().snapshot_rejected);  // not this run's
    EXPECT_EQ(r.report.recorded_faults.of(Kind::kSnapshotSetAside), 1u);
    EXPECT_EQ(r.store.recorded_faults().of(Kind::kSnapshotSetAside), 1u);
    r.step();
  }
  ops.put("s/coverage.snap", {4, 5, 6});
  {
    Rig r(c, ops);
    EXPECT_EQ(r.report.recorded_faults.of(Kind::kSnapshotSetAside), 2u);
    r.store.clear_previous_faults();                                       // DM3
    EXPECT_EQ(r.store.recorded_faults().of(Kind::kSnapshotSetAside), 2u);  // the writer does it
    r.step();
    EXPECT_FALSE(r.store.recorded_faults().any());
  }
  Rig r(c, ops);
  EXPECT_FALSE(r.report.recorded_faults.any());
}

TEST(StoreFaultRecord, ACorruptRecordIsSetAsideAndStartsFromZero) {
  MemFileOps ops;
  const auto c = config_in("s");
  {
    Rig r(c, ops);
    ops.put("s/coverage.journal", std::vector<std::uint8_t>(64, 0x42));
  }
  {
    Rig r(c, ops);
    EXPECT_EQ(r.report.recorded_faults.of(Kind::kJournalDamaged), 1u);
    r.step();
  }
  auto rec = ops.get("s/storage.faults");
  rec[13] ^= 0x01;
  ops.put("s/storage.faults", rec);
  CoverageStore::RestoreReport rep;
  restore_in(c, ops, &rep);
  EXPECT_TRUE(rep.fault_record_rejected);
  EXPECT_FALSE(rep.recorded_faults.any());
  EXPECT_TRUE(ops.has("s/storage.faults.rejected-1"));
}

TEST(StoreFaultRecord, AFinalSaveFailingOnAFullDiskIsStillRecorded) {
  MemFileOps ops;
  auto c = config_in("s");
  c.snapshot_on_stop = true;
  {
    Rig r(c, ops);
    r.store.set_datum(kDatum);
    r.step();  // the datum and a zero record: the record's room is taken now
    EXPECT_TRUE(ops.has("s/storage.faults"));
    ops.capacity_bytes = ops.used_bytes();  // full
    for (std::uint32_t k = 0; k < 300; ++k) r.set(k, 1);
    const auto rep = r.store.finish(r.clock.now_us());
    EXPECT_FALSE(rep.saved);
    EXPECT_EQ(rep.error, ENOSPC);
  }
  ops.capacity_bytes = static_cast<std::size_t>(-1);
  CoverageStore::RestoreReport rep;
  restore_in(c, ops, &rep);
  EXPECT_EQ(rep.recorded_faults.of(Kind::kFinalSaveFailed), 1u);  // overwritten in place
  EXPECT_EQ(rep.recorded_faults.of(Kind::kWriteErrors), 1u);
  EXPECT_FALSE(rep.fault_record_rejected);
}

TEST(StoreFaultRecord, WriteErrorsCountOncePerEpisode) {
  TempDir d;
  const auto c = config_in(d.path());
  FaultyFileOps ops;
  Rig r(c, ops);
  std::mt19937 rng(41);
  for (int episode = 0; episode < 2; ++episode) {
    ops.fail_writes = true;
    for (int k = 0; k < 300; ++k) {  // 3 s of failing writes and retries
      r.random_passes(3, rng);
      r.step();
    }
    ops.fail_writes = false;
    for (int k = 0; k < 300; ++k) r.step();
    EXPECT_FALSE(r.store.faults().storage);
  }
  EXPECT_GE(r.store.counters().write_errors, 6u);
  EXPECT_EQ(r.store.recorded_faults().of(Kind::kWriteErrors), 2u);
  CoverageStore::RestoreReport rep;
  PosixFileOps posix;
  EXPECT_EQ(restore_in(c, posix, &rep), r.live);
  EXPECT_EQ(rep.recorded_faults.of(Kind::kWriteErrors), 2u);
}

// ---- the seed corpus of the store_restore fuzz target -----------------------------------------

/// The files the real store leaves in its directory after `blocks` steps (a snapshot after
/// `snapshot_after` of them), in the fuzz target's raw input format.
fuzzing::StateFiles real_state(int blocks, int snapshot_after, bool with_fault) {
  MemFileOps ops;
  ops.add_dir(fuzzing::kDir);
  core::FakeClock clock;
  const auto c = fuzzing::config(true);
  {
    if (with_fault) ops.put("state/coverage.snap", {1, 2, 3});  // recorded as set aside
    CoverageStore store(c, ops, clock);
    store.restore();
    store.set_datum(kDatum);
    std::uint8_t live[fuzzing::kCells] = {};
    for (int b = 0; b < blocks; ++b) {
      if (b == snapshot_after) {
        EXPECT_TRUE(store.snapshot_now(clock.now_us()));
      }
      for (int k = 0; k < 6; ++k) {
        const auto i = static_cast<std::uint32_t>((b * 37 + k * 11) % fuzzing::kCells);
        store.record_change(i, ++live[i]);
      }
      clock.advance_us(10'000);
      store.writer_step(clock.now_us());
    }
  }
  fuzzing::StateFiles f;
  for (int k = 0; k < fuzzing::kKinds; ++k) {
    const char* name = fuzzing::file_name(static_cast<fuzzing::FileKind>(k));
    f.present[k] = ops.has(name);
    f.bytes[k] = ops.get(name);
  }
  return f;
}

TEST(StoreRestoreCorpus, SeedInputsAreRealStoreFiles) {
  std::vector<std::pair<std::string, std::vector<std::uint8_t>>> seeds;
  const auto clean = real_state(12, 5, false);
  ASSERT_TRUE(clean.present[fuzzing::kSnapshot] && clean.present[fuzzing::kJournal] &&
              clean.present[fuzzing::kDatum]);
  EXPECT_EQ(clean.bytes[fuzzing::kJournal].size() % (CoverageStore::kBlockHeaderBytes + 6 * 5), 0u);
  seeds.push_back({"raw-clean", fuzzing::encode_raw(clean, true)});
  seeds.push_back({"raw-clean-no-require", fuzzing::encode_raw(clean, false)});
  auto flipped = clean;
  flipped.bytes[fuzzing::kJournal][CoverageStore::kBlockHeaderBytes + 6 * 5 + 40] ^= 0x04;
  seeds.push_back({"raw-flipped-block", fuzzing::encode_raw(flipped, true)});
  auto magic = clean;
  magic.bytes[fuzzing::kJournal][0] ^= 0x01;
  seeds.push_back({"raw-first-magic", fuzzing::encode_raw(magic, true)});
  auto torn = clean;
  torn.bytes[fuzzing::kJournal].resize(torn.bytes[fuzzing::kJournal].size() - 9);
  seeds.push_back({"raw-torn-tail", fuzzing::encode_raw(torn, true)});
  auto no_datum = clean;
  no_datum.present[fuzzing::kDatum] = false;
  seeds.push_back({"raw-no-datum", fuzzing::encode_raw(no_datum, true)});
  const auto journal_only = real_state(7, 99, false);
  EXPECT_FALSE(journal_only.present[fuzzing::kSnapshot]);
  seeds.push_back({"raw-journal-only", fuzzing::encode_raw(journal_only, true)});
  const auto with_record = real_state(3, 1, true);
  EXPECT_TRUE(with_record.present[fuzzing::kFaultRecord]);
  seeds.push_back({"raw-fault-record", fuzzing::encode_raw(with_record, false)});
  auto stale = clean;
  stale.bytes[fuzzing::kJournal] = journal_only.bytes[fuzzing::kJournal];  // generation 0 < 1
  seeds.push_back({"raw-stale-journal", fuzzing::encode_raw(stale, true)});
  seeds.push_back({"raw-empty", {0}});
  // Generated mode: seed, blocks, snapshot_after, damage ops (op, a, b, bit).
  seeds.push_back({"gen-flip", {1, 7, 12, 4, 0, 0x50, 0, 0, 0, 3}});
  seeds.push_back({"gen-zero-blocks-require", {5, 9, 20, 255, 1, 2, 0, 1, 0, 0}});
  seeds.push_back({"gen-truncate-and-flip", {1, 3, 16, 8, 2, 0x80, 1, 0, 0, 0, 0, 9, 0, 0, 0, 6}});
  seeds.push_back({"gen-datum", {5, 4, 10, 3, 4, 7, 0, 0, 0, 1}});
  seeds.push_back({"gen-snapshot", {1, 2, 10, 3, 3, 100, 0, 0, 0, 2}});

  // Each seed decodes to the files it was made from.
  const auto back = fuzzing::decode_raw(seeds[0].second.data(), seeds[0].second.size());
  for (int k = 0; k < fuzzing::kKinds; ++k) {
    EXPECT_EQ(back.present[k], clean.present[k]);
    EXPECT_EQ(back.bytes[k], clean.bytes[k]);
  }
  // FIELDGRID_WRITE_STORE_CORPUS=firmware/fuzz/corpus/store_restore writes them (review, commit).
  if (const char* dir = std::getenv("FIELDGRID_WRITE_STORE_CORPUS")) {
    for (const auto& [name, bytes] : seeds)
      testing::write_bytes(std::string(dir) + "/" + name, bytes);
  }
}

}  // namespace
}  // namespace fg::io
