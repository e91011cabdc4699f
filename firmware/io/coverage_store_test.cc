#include "io/coverage_store.h"

#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <vector>

#include "io/store_test_support.h"

namespace fg::io {
namespace {

using testing::FaultyFileOps;
using testing::TempDir;

constexpr std::int32_t kW = 64;
constexpr std::int32_t kH = 48;

CoverageStore::Config small_config(const std::string& dir) {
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

/// A live map (the truth) plus a store driven by hand with a fake clock, as the daemon would.
struct Rig {
  explicit Rig(const CoverageStore::Config& c, FileOps* ops = nullptr)
      : config(c),
        live(static_cast<std::size_t>(c.width_cells * c.height_cells), 0),
        store(c, ops != nullptr ? *ops : posix, clock) {
    report = store.restore();
    std::memcpy(live.data(), store.cells(), live.size());
  }
  /// One more pass over `index`, recorded like the cycle would.
  void pass(std::uint32_t index) {
    if (live[index] != 255) ++live[index];
    store.record_change(index, live[index]);
  }
  void random_passes(int n, std::mt19937& rng) {
    std::uniform_int_distribution<std::uint32_t> cell(0,
                                                      static_cast<std::uint32_t>(live.size() - 1));
    for (int k = 0; k < n; ++k) pass(cell(rng));
  }
  void step(core::TimeUs dt_us = 10'000) {
    clock.advance_us(dt_us);
    store.resync_step([this](std::int64_t i, std::int64_t j) {
      return live[static_cast<std::size_t>(j * config.width_cells + i)];
    });
    store.writer_step(clock.now_us());
  }
  std::vector<std::uint8_t> shadow() const {
    return {store.cells(), store.cells() + store.cell_count()};
  }

  CoverageStore::Config config;
  core::FakeClock clock;
  PosixFileOps posix;
  std::vector<std::uint8_t> live;
  CoverageStore store;
  CoverageStore::RestoreReport report;
};

std::vector<std::uint8_t> restored(const CoverageStore::Config& c,
                                   CoverageStore::RestoreReport* report = nullptr) {
  Rig r(c);
  if (report != nullptr) *report = r.report;
  return r.shadow();
}

TEST(CoverageStore, ValidateRejectsBadConfigs) {
  TempDir d;
  EXPECT_EQ(CoverageStore::validate(small_config(d.path())), "");
  auto c = small_config(d.path());
  c.ring_capacity = 1000;
  EXPECT_NE(CoverageStore::validate(c), "");
  c = small_config(d.path());
  c.records_per_block = CoverageStore::kMaxRecordsPerBlock + 1;
  EXPECT_NE(CoverageStore::validate(c), "");
  c = small_config("");
  EXPECT_NE(CoverageStore::validate(c), "");
}

TEST(CoverageStore, MissingFilesAreAFreshStart) {
  TempDir d;
  Rig r(small_config(d.path() + "/state"));  // the directory is created
  EXPECT_EQ(r.report.snapshot, CoverageStore::SnapshotState::kMissing);
  EXPECT_EQ(r.report.generation, 0u);
  EXPECT_EQ(r.report.processed_cells, 0);
  EXPECT_EQ(r.store.counters().files_rejected, 0u);
  EXPECT_FALSE(r.store.faults().storage);
}

TEST(CoverageStore, JournalRoundTrip) {
  TempDir d;
  const auto c = small_config(d.path());
  std::mt19937 rng(1);
  std::vector<std::uint8_t> truth;
  std::uint32_t r_blocks = 0;
  {
    Rig r(c);
    for (int k = 0; k < 50; ++k) {
      r.random_passes(100, rng);  // a little less when a cell repeats within a step
      r.step();
    }
    truth = r.live;
    EXPECT_GE(r.store.counters().blocks_written, 100u);  // 64-record blocks: two per step
    EXPECT_EQ(r.store.counters().ring_overflows, 0u);
    r_blocks = r.store.counters().blocks_written;
  }
  CoverageStore::RestoreReport rep;
  EXPECT_EQ(restored(c, &rep), truth);
  EXPECT_EQ(rep.snapshot, CoverageStore::SnapshotState::kMissing);
  EXPECT_EQ(rep.blocks_replayed, r_blocks);
  EXPECT_FALSE(rep.torn_tail);
}

TEST(CoverageStore, SnapshotPlusJournalReplay) {
  TempDir d;
  const auto c = small_config(d.path());
  std::mt19937 rng(2);
  std::vector<std::uint8_t> truth;
  {
    Rig r(c);
    r.random_passes(500, rng);
    r.step();
    ASSERT_TRUE(r.store.snapshot_now(r.clock.now_us()));
    EXPECT_EQ(r.store.generation(), 1u);
    r.random_passes(300, rng);
    r.step();
    truth = r.live;
  }
  CoverageStore::RestoreReport rep;
  EXPECT_EQ(restored(c, &rep), truth);
  EXPECT_EQ(rep.snapshot, CoverageStore::SnapshotState::kLoaded);
  EXPECT_EQ(rep.generation, 1u);
  EXPECT_GT(rep.blocks_replayed, 0u);
  // A restart continues the same generation and sequence: restore again after more changes.
  {
    Rig r(c);
    r.random_passes(100, rng);
    r.step();
    truth = r.live;
  }
  EXPECT_EQ(restored(c), truth);
}

TEST(CoverageStore, SnapshotsOnJournalSizeAndPeriod) {
  TempDir d;
  auto c = small_config(d.path());
  c.snapshot_journal_bytes = 2000;
  std::mt19937 rng(3);
  Rig r(c);
  for (int k = 0; k < 100; ++k) {
    r.random_passes(20, rng);
    r.step();
  }
  EXPECT_GE(r.store.counters().snapshots, 5u);
  EXPECT_EQ(r.store.generation(), r.store.counters().snapshots);
  EXPECT_EQ(restored(c), r.live);

  TempDir d2;
  auto p = small_config(d2.path());
  p.snapshot_interval_us = 1'000'000;
  Rig q(p);
  for (int k = 0; k < 500; ++k) q.step();  // 5 s
  EXPECT_EQ(q.store.counters().snapshots, 5u);
}

TEST(CoverageStore, FsyncRateIsBounded) {
  TempDir d;
  const auto c = small_config(d.path());  // fsync every 500 ms at most
  std::mt19937 rng(4);
  Rig r(c);
  for (int k = 0; k < 500; ++k) {  // 5 s of cycles, changes every cycle
    r.random_passes(3, rng);
    r.step();
  }
  EXPECT_GE(r.store.counters().fsyncs, 9u);
  EXPECT_LE(r.store.counters().fsyncs, 10u);
}

TEST(CoverageStore, TornLastBlockIsIgnoredAndCutOff) {
  TempDir d;
  const auto c = small_config(d.path());
  std::mt19937 rng(5);
  std::vector<std::uint8_t> before_last;
  {
    Rig r(c);
    r.random_passes(200, rng);
    r.step();
    before_last = r.live;
    r.random_passes(10, rng);  // one last small block
    r.step();
  }
  auto journal = testing::read_bytes(d.file("coverage.journal"));
  journal.resize(journal.size() - 3);  // the crash hit mid-write
  testing::write_bytes(d.file("coverage.journal"), journal);
  {
    Rig r(c);
    EXPECT_TRUE(r.report.torn_tail);
    EXPECT_EQ(r.shadow(), before_last);
    EXPECT_EQ(r.store.counters().files_rejected, 0u);
    EXPECT_EQ(r.store.counters().journal_torn_tails, 1u);
    EXPECT_FALSE(r.store.faults().journal_rejected);
    r.random_passes(50, rng);  // appended after the cut: must be readable next time
    r.step();
    before_last = r.live;
  }
  CoverageStore::RestoreReport rep;
  EXPECT_EQ(restored(c, &rep), before_last);
  EXPECT_FALSE(rep.torn_tail);
}

// Was "...SetAsideKeepingWhatPrecedesIt": replay stopped at the bad block and dropped the ten
// intact blocks after it. Now the scan resynchronises: only block 2's records are lost.
TEST(CoverageStore, CorruptBlockMidJournalIsSkippedAndEveryIntactBlockReplayed) {
  TempDir d;
  const auto c = small_config(d.path());
  std::mt19937 rng(8);
  std::vector<std::vector<std::uint8_t>> after_step;  // the live map after each block
  {
    Rig r(c);
    for (int b = 0; b < 13; ++b) {
      r.random_passes(20, rng);  // one block each
      r.step();
      after_step.push_back(r.live);
    }
  }
  auto journal = testing::read_bytes(d.file("coverage.journal"));
  const std::size_t block_bytes =
      CoverageStore::kBlockHeaderBytes + 20 * CoverageStore::kRecordBytes;
  ASSERT_EQ(journal.size(), 13 * block_bytes);
  // The truth without block 2: block 2's cells keep block 1's values unless a later block
  // changed them again (records carry absolute counts).
  std::vector<std::uint8_t> expected = after_step[12];
  for (std::size_t k = 0; k < expected.size(); ++k) {
    bool later = false;
    for (int b = 3; b < 13; ++b) later |= after_step[b][k] != after_step[b - 1][k];
    if (!later && after_step[2][k] != after_step[1][k]) expected[k] = after_step[1][k];
  }
  ASSERT_NE(expected, after_step[12]);
  journal[2 * block_bytes + CoverageStore::kBlockHeaderBytes + 7] ^= 0x10;  // a bit in block 2
  testing::write_bytes(d.file("coverage.journal"), journal);
  {
    Rig r(c);
    EXPECT_TRUE(r.report.journal_corrupt);
    EXPECT_FALSE(r.report.torn_tail);
    EXPECT_EQ(r.report.blocks_replayed, 12u);
    EXPECT_EQ(r.report.blocks_lost, 1u);
    EXPECT_EQ(r.report.damaged_regions, 1u);
    EXPECT_EQ(r.report.bytes_skipped, block_bytes);
    EXPECT_EQ(r.shadow(), expected);
    EXPECT_TRUE(r.store.faults().journal_rejected);
    EXPECT_EQ(r.store.counters().files_rejected, 1u);
    EXPECT_EQ(r.store.counters().snapshots, 1u);  // the kept blocks made durable at once
  }
  EXPECT_TRUE(testing::read_bytes(d.file("coverage.journal.rejected-1")).size() == journal.size());
  CoverageStore::RestoreReport rep;
  EXPECT_EQ(restored(c, &rep), expected);
  EXPECT_EQ(rep.snapshot, CoverageStore::SnapshotState::kLoaded);
  EXPECT_FALSE(rep.journal_corrupt);
}

TEST(CoverageStore, ZeroFilledTailAfterPowerCutIsTorn) {
  TempDir d;
  const auto c = small_config(d.path());
  std::mt19937 rng(6);
  std::vector<std::uint8_t> truth;
  {
    Rig r(c);
    r.random_passes(100, rng);
    r.step();
    truth = r.live;
  }
  auto journal = testing::read_bytes(d.file("coverage.journal"));
  journal.resize(journal.size() + 4096, 0);
  testing::write_bytes(d.file("coverage.journal"), journal);
  CoverageStore::RestoreReport rep;
  EXPECT_EQ(restored(c, &rep), truth);
  EXPECT_TRUE(rep.torn_tail);
  EXPECT_FALSE(rep.journal_rejected);
}

TEST(CoverageStore, CorruptSnapshotIsSetAsideAndStartIsEmpty) {
  TempDir d;
  const auto c = small_config(d.path());
  std::mt19937 rng(7);
  {
    Rig r(c);
    r.random_passes(300, rng);
    r.step();
    ASSERT_TRUE(r.store.snapshot_now(r.clock.now_us()));
    r.random_passes(30, rng);
    r.step();
  }
  auto snap = testing::read_bytes(d.file("coverage.snap"));
  snap[CoverageStore::kSnapshotHeaderBytes + 100] ^= 0x01;  // one bit of the payload
  testing::write_bytes(d.file("coverage.snap"), snap);
  {
    Rig r(c);
    EXPECT_EQ(r.report.snapshot, CoverageStore::SnapshotState::kRejected);
    EXPECT_EQ(r.report.processed_cells, 0);
    EXPECT_EQ(r.report.generation, 0u);
    EXPECT_EQ(r.store.counters().files_rejected, 2u);  // the snapshot and its journal
    EXPECT_TRUE(r.store.faults().snapshot_rejected);
    EXPECT_TRUE(r.store.faults().journal_rejected);
    // Set aside, never deleted: the bytes are still there under the new name.
    EXPECT_EQ(testing::read_bytes(d.file("coverage.snap.rejected-1")), snap);
    EXPECT_TRUE(std::filesystem::exists(d.file("coverage.journal.rejected-1")));
    EXPECT_FALSE(std::filesystem::exists(d.file("coverage.snap")));
    // The fresh map persists normally.
    r.random_passes(20, rng);
    r.step();
    EXPECT_EQ(restored(c), r.live);
  }
  // A second rejection gets the next free name.
  testing::write_bytes(d.file("coverage.snap"), {1, 2, 3});
  CoverageStore::RestoreReport rep;
  restored(c, &rep);
  EXPECT_EQ(rep.snapshot, CoverageStore::SnapshotState::kRejected);
  EXPECT_TRUE(std::filesystem::exists(d.file("coverage.snap.rejected-2")));
}

TEST(CoverageStore, ForeignFilesAreRejected) {
  TempDir d;
  auto c = small_config(d.path());
  std::mt19937 rng(8);
  {
    Rig r(c);
    r.random_passes(100, rng);
    r.step();
    ASSERT_TRUE(r.store.snapshot_now(r.clock.now_us()));
  }
  // Geometry mismatch: the same files, another configured width.
  auto other = c;
  other.width_cells = kW + 1;
  {
    Rig r(other);
    EXPECT_EQ(r.report.snapshot, CoverageStore::SnapshotState::kRejected);
    EXPECT_EQ(r.report.processed_cells, 0);
    EXPECT_GE(r.store.counters().files_rejected, 1u);
    EXPECT_TRUE(std::filesystem::exists(d.file("coverage.snap.rejected-1")));
  }
  // A wrong resolution, a wrong version and plain garbage are foreign too.
  for (int variant = 0; variant < 3; ++variant) {
    TempDir e;
    auto ce = small_config(e.path());
    {
      Rig r(ce);
      r.random_passes(50, rng);
      r.step();
      ASSERT_TRUE(r.store.snapshot_now(r.clock.now_us()));
    }
    auto snap = testing::read_bytes(e.file("coverage.snap"));
    if (variant == 0) ce.resolution_m = 0.25;
    if (variant == 1) snap[4] = 2;  // version
    if (variant == 2) std::fill(snap.begin(), snap.end(), 0x5A);
    testing::write_bytes(e.file("coverage.snap"), snap);
    CoverageStore::RestoreReport rep;
    restored(ce, &rep);
    EXPECT_EQ(rep.snapshot, CoverageStore::SnapshotState::kRejected) << variant;
    EXPECT_EQ(rep.processed_cells, 0) << variant;
  }
  // A foreign journal (no snapshot) is set aside as well.
  TempDir f;
  testing::write_bytes(f.file("coverage.journal"), std::vector<std::uint8_t>(100, 0x42));
  CoverageStore::RestoreReport rep;
  restored(small_config(f.path()), &rep);
  EXPECT_TRUE(rep.journal_rejected);
  EXPECT_TRUE(std::filesystem::exists(f.file("coverage.journal.rejected-1")));
}

TEST(CoverageStore, JournalOfAnotherGenerationIsIgnored) {
  TempDir d;
  const auto c = small_config(d.path());
  std::mt19937 rng(9);
  std::vector<std::uint8_t> at_snapshot, gen0_journal, gen1_journal;
  {
    Rig r(c);
    r.random_passes(100, rng);
    r.step();
    gen0_journal = testing::read_bytes(d.file("coverage.journal"));
    r.random_passes(100, rng);
    r.step();
    ASSERT_TRUE(r.store.snapshot_now(r.clock.now_us()));
    at_snapshot = r.live;
    r.random_passes(100, rng);
    r.step();
    gen1_journal = testing::read_bytes(d.file("coverage.journal"));
  }
  // Stale: the crash came between the snapshot's rename and the journal reset.
  testing::write_bytes(d.file("coverage.journal"), gen0_journal);
  CoverageStore::RestoreReport rep;
  EXPECT_EQ(restored(c, &rep), at_snapshot);
  EXPECT_TRUE(rep.stale_journal);
  EXPECT_FALSE(rep.journal_rejected);
  EXPECT_EQ(rep.blocks_replayed, 0u);

  // Newer than the snapshot (the snapshot was replaced by hand with generation 0 = none):
  // set aside, the snapshot alone is used.
  std::filesystem::remove(d.file("coverage.snap"));
  testing::write_bytes(d.file("coverage.journal"), gen1_journal);
  Rig r(c);
  EXPECT_TRUE(r.report.journal_rejected);
  EXPECT_EQ(r.report.processed_cells, 0);
  EXPECT_TRUE(std::filesystem::exists(d.file("coverage.journal.rejected-1")));
}

TEST(CoverageStore, RingOverflowThenResyncRestoresExactly) {
  TempDir d;
  auto c = small_config(d.path());
  c.ring_capacity = 64;
  c.resync_cells_per_cycle = 100;
  std::mt19937 rng(10);
  Rig r(c);
  r.random_passes(1000, rng);  // the writer is "stalled": nothing drains
  EXPECT_GT(r.store.counters().ring_overflows, 900u);
  EXPECT_TRUE(r.store.resync_pending());
  int cycles = 0;
  while (r.store.resync_pending() && cycles < 10'000) {
    r.random_passes(2, rng);  // the field keeps being worked during the lap
    r.step();
    ++cycles;
  }
  EXPECT_FALSE(r.store.resync_pending());
  r.step();
  EXPECT_EQ(r.store.counters().resync_laps, 1u);
  EXPECT_GE(r.store.counters().resync_cells, static_cast<std::uint32_t>(kW * kH));
  EXPECT_EQ(r.shadow(), r.live);
  EXPECT_EQ(restored(c), r.live);
}

TEST(CoverageStore, StorageErrorsAreCountedAndRepaired) {
  TempDir d;
  const auto c = small_config(d.path());
  FaultyFileOps ops;
  std::mt19937 rng(11);
  std::vector<std::uint8_t> truth;
  {
    Rig r(c, &ops);
    r.random_passes(100, rng);
    r.step();
    ops.fail_writes = true;  // disk full: the block write tears, then nothing is written
    ops.error = ENOSPC;
    for (int k = 0; k < 300; ++k) {  // 3 s: retries fail too
      r.random_passes(5, rng);
      r.step();
    }
    const auto bad = r.store.counters();
    EXPECT_TRUE(r.store.faults().storage);
    EXPECT_GE(bad.write_errors, 3u);  // the first failure + a retry per second
    EXPECT_LE(bad.write_errors, 5u);
    EXPECT_EQ(bad.ring_overflows, 0u);  // the writer kept draining into its shadow
    ops.fail_writes = false;
    ops.error = EIO;
    for (int k = 0; k < 120; ++k) {
      r.random_passes(5, rng);
      r.step();
    }
    EXPECT_FALSE(r.store.faults().storage);
    EXPECT_GE(r.store.counters().snapshots, 1u);  // the repair
    // fsync failures (EIO) follow the same path.
    ops.fail_fsync = true;
    for (int k = 0; k < 100; ++k) {
      r.random_passes(5, rng);
      r.step();
    }
    EXPECT_TRUE(r.store.faults().storage);
    EXPECT_GT(r.store.counters().write_errors, bad.write_errors);
    ops.fail_fsync = false;
    for (int k = 0; k < 200; ++k) {
      r.random_passes(5, rng);
      r.step();
    }
    EXPECT_FALSE(r.store.faults().storage);
    truth = r.live;
  }
  CoverageStore::RestoreReport rep;
  EXPECT_EQ(restored(c, &rep), truth);
  EXPECT_EQ(rep.snapshot, CoverageStore::SnapshotState::kLoaded);
  EXPECT_FALSE(std::filesystem::exists(d.file("coverage.snap.tmp")));
}

TEST(CoverageStore, UnwritableDirectoryAtStartKeepsRunning) {
  TempDir d;
  auto c = small_config(d.file("missing/deeper"));  // mkdir of one level fails
  Rig r(c);
  EXPECT_TRUE(r.store.faults().storage);
  EXPECT_GE(r.store.counters().write_errors, 1u);
  std::mt19937 rng(12);
  for (int k = 0; k < 300; ++k) {
    r.random_passes(5, rng);
    r.step();
  }
  EXPECT_TRUE(r.store.faults().storage);
  EXPECT_EQ(r.shadow(), r.live);                     // nothing lost in memory
  std::filesystem::create_directories(c.state_dir);  // the card is back
  for (int k = 0; k < 150; ++k) r.step();
  EXPECT_FALSE(r.store.faults().storage);
  EXPECT_EQ(restored(c), r.live);
}

TEST(CoverageStore, DatumIsPersistedOnceAndRestored) {
  TempDir d;
  const auto c = small_config(d.path());
  const CoverageStore::Datum datum{52.123456789, 10.987654321, 101.25};
  {
    Rig r(c);
    EXPECT_FALSE(r.report.datum_present);
    EXPECT_FALSE(r.store.datum_persisted());
    r.store.set_datum(datum);
    r.step();
    EXPECT_TRUE(r.store.datum_persisted());
    EXPECT_EQ(std::filesystem::file_size(d.file("map.datum")), 36u);
    const auto written = r.store.counters().bytes_written;
    r.store.set_datum(datum);  // the same datum again: nothing to write
    r.step();
    EXPECT_EQ(r.store.counters().bytes_written, written);
  }
  CoverageStore::RestoreReport rep;
  restored(c, &rep);
  ASSERT_TRUE(rep.datum_present);
  EXPECT_EQ(rep.datum.latitude_deg, datum.latitude_deg);  // bit-exact
  EXPECT_EQ(rep.datum.longitude_deg, datum.longitude_deg);
  EXPECT_EQ(rep.datum.height_m, datum.height_m);
  EXPECT_FALSE(std::filesystem::exists(d.file("map.datum.tmp")));
}

TEST(CoverageStore, CorruptDatumIsSetAsideAndAFailedWriteIsRetried) {
  TempDir d;
  const auto c = small_config(d.path());
  {
    FaultyFileOps ops;
    Rig r(c, &ops);
    ops.fail_writes = true;
    ops.error = ENOSPC;
    r.store.set_datum({52.0, 10.0, 100.0});
    r.step();
    EXPECT_FALSE(r.store.datum_persisted());
    EXPECT_TRUE(r.store.faults().storage);
    ops.fail_writes = false;
    for (int k = 0; k < 150; ++k) r.step();  // the retry after retry_interval
    EXPECT_TRUE(r.store.datum_persisted());
  }
  {  // flip one byte: the CRC fails
    std::fstream f(d.file("map.datum"), std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(9);
    f.put('\x55');
  }
  CoverageStore::RestoreReport rep;
  restored(c, &rep);
  EXPECT_FALSE(rep.datum_present);
  EXPECT_TRUE(rep.datum_rejected);
  EXPECT_TRUE(std::filesystem::exists(d.file("map.datum.rejected-1")));
}

TEST(CoverageStore, InvalidIndexIsCounted) {
  TempDir d;
  Rig r(small_config(d.path()));
  r.store.record_change(kW * kH, 1);
  EXPECT_EQ(r.store.counters().invalid_changes, 1u);
}

TEST(CoverageStore, WriterThreadPersistsEverythingAtStop) {
  TempDir d;
  auto c = small_config(d.path());
  c.poll_period_us = 2'000;
  c.snapshot_on_stop = true;
  core::SteadyClock clock;
  PosixFileOps ops;
  std::vector<std::uint8_t> live(static_cast<std::size_t>(kW * kH), 0);
  std::mt19937 rng(13);
  {
    CoverageStore store(c, ops, clock);
    store.restore();
    ASSERT_TRUE(store.start());
    EXPECT_FALSE(store.start());
    std::uniform_int_distribution<std::uint32_t> cell(0, kW * kH - 1);
    for (int k = 0; k < 200'000; ++k) {
      const std::uint32_t i = cell(rng);
      if (live[i] != 255) ++live[i];
      store.record_change(i, live[i]);
      if (k % 64 == 0) {
        store.resync_step([&](std::int64_t x, std::int64_t y) {
          return live[static_cast<std::size_t>(y * kW + x)];
        });
      }
    }
    while (store.resync_pending()) {
      store.resync_step([&](std::int64_t x, std::int64_t y) {
        return live[static_cast<std::size_t>(y * kW + x)];
      });
    }
    store.stop();
    EXPECT_EQ(std::vector<std::uint8_t>(store.cells(), store.cells() + store.cell_count()), live);
    EXPECT_GE(store.counters().snapshots, 1u);
  }
  EXPECT_EQ(restored(c), live);
}

}  // namespace
}  // namespace fg::io
