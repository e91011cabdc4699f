// The new field: the store archives the old map at the marker and restarts the current map
// empty; a power cut at any step of it leaves the old field either current or whole in an
// archive (io/coverage_store.h, "New field").
#include <gtest/gtest.h>

#include <cstdint>
#include <vector>

#include "core/clock.h"
#include "io/coverage_store.h"
#include "io/mem_file_ops.h"

namespace fg::io {
namespace {

using testing::MemFileOps;

CoverageStore::Config small(std::uint32_t archives = 3) {
  CoverageStore::Config c;
  c.state_dir = "state";
  c.width_cells = 16;
  c.height_cells = 16;
  c.ring_capacity = 64;
  c.records_per_block = 8;
  c.field_archives = archives;
  return c;
}

std::vector<std::uint8_t> restored(MemFileOps& ops, core::FakeClock& clock) {
  CoverageStore s(small(), ops, clock);
  s.restore();
  return {s.cells(), s.cells() + s.cell_count()};
}

TEST(StoreNewField, ArchivesTheOldMapAndStartsEmptyWithLaterChangesInTheNewField) {
  MemFileOps ops;
  core::FakeClock clock;
  CoverageStore s(small(), ops, clock);
  EXPECT_EQ(s.restore().last_archive, 0u);
  s.record_change(5, 1);
  s.record_change(6, 2);
  ASSERT_TRUE(s.request_new_field());
  EXPECT_FALSE(s.request_new_field());  // one at a time
  s.record_change(7, 1);                // the new field's
  EXPECT_TRUE(s.new_field_pending());
  s.writer_step(clock.now_us());
  EXPECT_FALSE(s.new_field_pending());
  EXPECT_EQ(s.last_archive_number(), 1u);
  EXPECT_EQ(s.counters().archives_written, 1u);
  CoverageStore::Archive a;
  ASSERT_TRUE(CoverageStore::read_archive_file(ops, "state", 0, a));
  EXPECT_EQ(a.number, 1u);
  EXPECT_EQ(a.processed_cells, 2u);
  EXPECT_EQ(a.cells[5], 1);
  EXPECT_EQ(a.cells[6], 2);
  EXPECT_EQ(a.cells[7], 0);
  s.finish(clock.now_us());
  const std::vector<std::uint8_t> now = restored(ops, clock);
  EXPECT_EQ(now[5], 0);
  EXPECT_EQ(now[6], 0);
  EXPECT_EQ(now[7], 1);
}

TEST(StoreNewField, TheOldestArchiveIsReplacedAndNumbersGoOnAfterARestart) {
  MemFileOps ops;
  core::FakeClock clock;
  for (std::uint32_t n = 1; n <= 5; ++n) {
    CoverageStore s(small(3), ops, clock);
    EXPECT_EQ(s.restore().last_archive, n - 1);
    s.record_change(n, static_cast<std::uint8_t>(n));
    ASSERT_TRUE(s.request_new_field());
    s.writer_step(clock.now_us());
    EXPECT_EQ(s.last_archive_number(), n);
    s.finish(clock.now_us());
  }
  // Slots 0, 1, 2 hold archives 4, 5, 3.
  const std::uint32_t want[3] = {4, 5, 3};
  for (std::uint32_t slot = 0; slot < 3; ++slot) {
    CoverageStore::Archive a;
    ASSERT_TRUE(CoverageStore::read_archive_file(ops, "state", slot, a));
    EXPECT_EQ(a.number, want[slot]);
    EXPECT_EQ(a.cells[want[slot]], want[slot]);
    EXPECT_EQ(a.processed_cells, 1u);
  }
  EXPECT_FALSE(ops.has("state/archive-3.field"));
}

TEST(StoreNewField, AFailedArchiveKeepsTheOldFieldCurrentAndIsRetried) {
  MemFileOps ops;
  core::FakeClock clock;
  CoverageStore s(small(), ops, clock);
  s.restore();
  s.record_change(3, 1);
  s.writer_step(clock.now_us());
  ops.read_only = true;
  ASSERT_TRUE(s.request_new_field());
  s.record_change(4, 1);
  s.writer_step(clock.now_us());
  EXPECT_TRUE(s.new_field_pending());
  EXPECT_EQ(s.counters().archive_failures, 1u);
  EXPECT_TRUE(s.faults().storage);
  ops.read_only = false;
  clock.advance_us(s.config().retry_interval_us);
  s.writer_step(clock.now_us());
  EXPECT_FALSE(s.new_field_pending());
  CoverageStore::Archive a;
  ASSERT_TRUE(CoverageStore::read_archive_file(ops, "state", 0, a));
  EXPECT_EQ(a.cells[3], 1);
  EXPECT_EQ(a.cells[4], 0);  // the new field's change is not in the old one
  s.finish(clock.now_us());
  const std::vector<std::uint8_t> now = restored(ops, clock);
  EXPECT_EQ(now[3], 0);
  EXPECT_EQ(now[4], 1);
}

// A power cut after every possible number of file mutations of the archive step: the restart
// finds the old field current, or whole in archive 1 with the current map empty.
TEST(StoreNewField, APowerCutAtAnyStepLosesNothingOfTheOldField) {
  bool cut_before_done = false, cut_after_archive = false;
  for (long cut = 0;; ++cut) {
    MemFileOps ops;
    core::FakeClock clock;
    {
      CoverageStore s(small(), ops, clock);
      s.restore();
      for (std::uint32_t k = 0; k < 20; ++k) s.record_change(k, 1);
      s.writer_step(clock.now_us());
      s.finish(clock.now_us());
    }
    CoverageStore s(small(), ops, clock);
    s.restore();
    for (std::uint32_t k = 20; k < 30; ++k) s.record_change(k, 2);  // journal only
    s.writer_step(clock.now_us());
    ops.mutations_until_cut = cut;
    ASSERT_TRUE(s.request_new_field());
    s.record_change(100, 1);  // the new field's
    s.writer_step(clock.now_us());
    const bool done = !s.new_field_pending() && !ops.read_only;
    ops.read_only = false;
    ops.mutations_until_cut = -1;

    const std::vector<std::uint8_t> now = restored(ops, clock);
    CoverageStore::Archive a;
    const bool archived = CoverageStore::read_archive_file(ops, "state", 0, a);
    auto old_field = [](const std::uint8_t* c) {
      for (std::uint32_t k = 0; k < 30; ++k) {
        if (c[k] != (k < 20 ? 1 : 2)) return false;
      }
      return c[100] == 0;
    };
    if (archived) {
      EXPECT_EQ(a.number, 1u) << cut;
      EXPECT_TRUE(old_field(a.cells.get())) << cut;
      cut_after_archive = cut_after_archive || !done;
    }
    EXPECT_TRUE(old_field(now.data()) || (archived && now[0] == 0 && now[29] == 0)) << cut;
    cut_before_done = cut_before_done || !archived;
    if (done) break;
    ASSERT_LT(cut, 100);
  }
  EXPECT_TRUE(cut_before_done);
  EXPECT_TRUE(cut_after_archive);  // a cut between the archive's rename and the new snapshot
}

}  // namespace
}  // namespace fg::io
