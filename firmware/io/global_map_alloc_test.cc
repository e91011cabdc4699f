// Zero heap allocations while the global map runs loaded: the window driving over stored and
// prior tiles (loads, evictions with writes, flushes, fills) on both threads. The allocation
// hooks are in core/allocation_counter_test_support.h (this binary only).
#include <gtest/gtest.h>

#include <chrono>
#include <thread>

#include "core/allocation_counter_test_support.h"
#include "io/global_map.h"
#include "io/store_test_support.h"

namespace fg::io {
namespace {

TEST(GlobalMapAllocation, DrivingOverStoredTilesAllocatesNothing) {
  testing::TempDir dir;
  grid::GridSpec g;
  g.resolution_m = 0.1;
  g.side_cells = 256;
  g.layer_count = 1;
  g.layers[0].name = "obstacle";
  TileStore::Config sc;
  sc.state_dir = dir.path();
  sc.layer_count = 1;
  sc.layers[0] = {"obstacle", 0.1, TileEncoding::kProbability8, 4096};
  sc.poll_period_us = 1'000;
  GlobalMap::Config mc;
  mc.layer_count = 1;
  mc.layers[0] = {0, true, false};
  sc.buffers = GlobalMap::buffers_needed(g, sc, mc.margin_m, mc.max_requests_per_cycle);
  PosixFileOps files;
  grid::SemanticGrid grid(g);
  TileStore store(sc, files);
  GlobalMap map(mc, store, grid);
  map.set_map_from_local(0.0, 0.0, 0.0, true);
  store.start();
  map.set_datum({52.0, 8.0, 80.0});
  core::TimeUs now = 0;
  // A lap out and back: the way back loads every tile the way out wrote.
  auto lap = [&](double y) {
    for (int k = 0; k <= 1200; ++k) {
      const double x = k <= 600 ? k * 0.2 : (1200 - k) * 0.2;
      grid.recenter(x, y);
      const auto i = static_cast<std::int64_t>(x / 0.1);
      for (std::int64_t j = -40; j < 40; j += 3) grid.add_log_odds(0, i, j, 900);
      now += 20'000;
      map.step(now);
      std::this_thread::sleep_for(std::chrono::microseconds(100));
    }
  };
  lap(0.0);  // warm-up: the thread's first directory listing and paths
  const std::uint32_t loaded = map.counters().tiles_loaded.value();
  fg::testing::allocations_reset();
  fg::testing::allocations_arm(true);
  lap(0.0);
  fg::testing::allocations_arm(false);
  EXPECT_EQ(fg::testing::allocations(), 0);
  EXPECT_GT(map.counters().tiles_loaded.value(), loaded + 20) << "the lap loaded stored tiles";
  EXPECT_GT(map.counters().tiles_written.value(), 20u);
  EXPECT_TRUE(map.finish(2'000'000));
}

}  // namespace
}  // namespace fg::io
