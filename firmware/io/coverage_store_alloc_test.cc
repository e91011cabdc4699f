// Zero heap allocations in the steady state of the coverage store: record_change and
// resync_step (the cycle thread's calls) and writer_step including journal blocks, fsyncs and
// snapshots. The allocation hooks are in core/allocation_counter_test_support.h (this binary only).
#include <gtest/gtest.h>

#include <cerrno>
#include <cstdlib>
#include <new>
#include <vector>

#include "core/allocation_counter_test_support.h"
#include "io/coverage_store.h"
#include "io/store_test_support.h"

namespace fg::io {
namespace {

TEST(CoverageStoreAllocation, SteadyStateAllocatesNothing) {
  testing::TempDir dir;
  CoverageStore::Config c;
  c.state_dir = dir.path();
  c.width_cells = 1024;
  c.height_cells = 1024;
  c.ring_capacity = 1u << 12;
  c.snapshot_journal_bytes = 64u << 10;  // several snapshots during the measurement
  c.resync_cells_per_cycle = 4096;
  core::FakeClock clock;
  PosixFileOps ops;
  CoverageStore store(c, ops, clock);
  store.restore();
  std::vector<std::uint8_t> live(store.cell_count(), 0);
  const auto read = [&live](std::int64_t i, std::int64_t j) {
    return live[static_cast<std::size_t>(j * 1024 + i)];
  };
  std::uint32_t x = 12345;
  auto cycle = [&](int changes) {
    for (int k = 0; k < changes; ++k) {
      x = x * 1664525u + 1013904223u;
      const std::uint32_t i = x >> 12;
      if (live[i] != 255) ++live[i];
      store.record_change(i, live[i]);
    }
    store.resync_step(read);
  };

  fg::testing::allocations_reset();
  fg::testing::allocations_arm(true);
  for (int k = 0; k < 20'000; ++k) {
    cycle(k % 1000 == 0 ? 6000 : 20);  // now and then more than the ring holds: overflow
    if (k % 5 == 0) {
      clock.advance_us(50'000);
      store.writer_step(clock.now_us());
    }
  }
  fg::testing::allocations_arm(false);

  EXPECT_EQ(fg::testing::allocations(), 0);
  const auto n = store.counters();
  EXPECT_GT(n.ring_overflows, 0u);
  EXPECT_GT(n.resync_cells, 1'000'000u);
  EXPECT_GT(n.blocks_written, 1000u);
  EXPECT_GT(n.fsyncs, 100u);
  EXPECT_GE(n.snapshots, 3u);
  EXPECT_EQ(n.write_errors, 0u);
}

}  // namespace
}  // namespace fg::io
