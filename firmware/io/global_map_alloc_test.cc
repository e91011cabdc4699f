// Zero heap allocations while the global map runs loaded: the window driving over stored and
// prior tiles (loads, evictions with writes, flushes, fills) on both threads. The allocation
// hooks are in core/allocation_counter_test_support.h (this binary only).
#include <gtest/gtest.h>

#include <chrono>
#include <cstring>
#include <thread>

#include "core/allocation_counter_test_support.h"
#include "io/crc32.h"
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

TEST(GlobalMapAllocation, DeliveringPriorTilesAllocatesNothing) {
  testing::TempDir dir;
  grid::GridSpec g;
  g.resolution_m = 0.1;
  g.side_cells = 256;
  g.layer_count = 1;
  g.layers[0].name = "crop";
  TileStore::Config sc;
  sc.state_dir = dir.path();
  sc.layer_count = 1;
  sc.layers[0] = {"crop", 0.1, TileEncoding::kProbability8, 4096};
  sc.poll_period_us = 1'000;
  GlobalMap::Config mc;
  mc.layer_count = 1;
  mc.layers[0] = {0, false, false};
  sc.buffers = GlobalMap::buffers_needed(g, sc, mc.margin_m, mc.max_requests_per_cycle);
  PosixFileOps files;
  grid::SemanticGrid grid(g);
  TileStore store(sc, files);
  GlobalMap map(mc, store, grid);
  map.set_map_from_local(0.0, 0.0, 0.0, true);
  store.start();
  map.set_datum({52.0, 8.0, 80.0});
  const std::size_t n = tile_file_bytes(TileEncoding::kProbability8);
  TileBuffer tile;
  std::memset(tile.payload(), 200, kMapTileCells);
  core::TimeUs now = 0;
  std::uint32_t stored = 0;
  auto deliver = [&](std::int32_t tx0) {
    for (std::int32_t tx = tx0; tx < tx0 + 40; ++tx) {
      write_tile_header(tile, TileEncoding::kProbability8, TileKind::kPrior, 0.1, tx, 90,
                        {52.0, 8.0, 80.0}, store.layer_crc(0), 0);
      const std::uint32_t crc = crc32(tile.bytes.data(), n - 4);
      std::memcpy(tile.bytes.data() + n - 4, &crc, 4);
      GlobalMap::PriorAnswer a;
      for (;;) {  // busy: the next cycle
        now += 20'000;
        map.step(now);
        while (map.take_prior_answer(a)) stored += a.result == GlobalMap::PriorResult::kStored;
        if (map.deliver_prior(tile.bytes.data(), n, 0, a)) break;
        EXPECT_EQ(a.result, GlobalMap::PriorResult::kBusy);
        std::this_thread::sleep_for(std::chrono::microseconds(200));
      }
    }
  };
  // Real time for the storage thread (lower priority): a loaded machine may take a while.
  auto until = [](int seconds) {
    return std::chrono::steady_clock::now() + std::chrono::seconds(seconds);
  };
  for (const auto deadline = until(5);
       !store.ready() && std::chrono::steady_clock::now() < deadline;) {
    map.step(now += 20'000);
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  deliver(-200);  // warm-up
  fg::testing::allocations_reset();
  fg::testing::allocations_arm(true);
  deliver(100);
  for (const auto deadline = until(5);
       stored < 80 && std::chrono::steady_clock::now() < deadline;) {
    map.step(now += 20'000);
    GlobalMap::PriorAnswer a;
    while (map.take_prior_answer(a)) stored += a.result == GlobalMap::PriorResult::kStored;
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  fg::testing::allocations_arm(false);
  EXPECT_EQ(fg::testing::allocations(), 0);
  EXPECT_EQ(stored, 80u);
  EXPECT_EQ(map.prior_index(0).size(), 80u);
  EXPECT_TRUE(map.finish(2'000'000));
}

}  // namespace
}  // namespace fg::io
