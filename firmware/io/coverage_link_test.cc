#include "io/coverage_link.h"

#include <gtest/gtest.h>

#include "io/store_test_support.h"

namespace fg::io {
namespace {

TEST(CoverageLink, RestoredStoreLoadsIntoTheLiveMap) {
  testing::TempDir d;
  const grid::CoverageMap::Config mc{0.5, 40, 30};
  core::FakeClock clock;
  PosixFileOps ops;
  {
    CoverageStore store(store_config_for(mc, d.path()), ops, clock);
    store.restore();
    store.record_change(5, 1);
    store.record_change(77, 3);
    store.record_change(1199, 255);
    store.writer_step(clock.now_us());
    ASSERT_TRUE(store.snapshot_now(clock.now_us()));
  }
  CoverageStore store(store_config_for(mc, d.path()), ops, clock);
  store.restore();
  grid::CoverageMap m(mc);
  ASSERT_TRUE(load_map(m, store));
  EXPECT_EQ(m.passes(5, 0), 1);
  EXPECT_EQ(m.passes(37, 1), 3);
  EXPECT_EQ(m.processed_cells(), 3);
  EXPECT_EQ(m.overlap_cells(), 2);
  grid::CoverageMap other({0.5, 40, 31});
  EXPECT_FALSE(load_map(other, store));
}

}  // namespace
}  // namespace fg::io
