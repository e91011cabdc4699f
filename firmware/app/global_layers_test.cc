// [[global_map.layers]] through the daemon: the configuration's checks, and a prior tile in
// the state directory entering the local grid where GNSS puts the machine (the datum from the
// EKF's origin, the frame from map <- odom).
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <thread>

#include "app/config.h"
#include "app/daemon_test_support.h"
#include "app/faults.h"
#include "io/crc32.h"
#include "io/global_map.h"
#include "io/store_test_support.h"

namespace fg::app {
namespace {

constexpr const char* kToml = R"(
[pose]
origin_latitude_deg = 52.0
origin_longitude_deg = 10.0
origin_height_m = 100.0
[[grid.layers]]
name = "processed"
[[grid.layers]]
name = "crop"
[[global_map.layers]]
layer = "crop"
write = false
)";

std::vector<std::string> errors_of(const std::string& toml) {
  Config c;
  std::vector<std::string> errors;
  parse_config(toml, "t.toml", c, errors);
  return errors;
}

TEST(GlobalLayersConfig, EachLayerIsAGridLayerOnceWithItsKindsEncodingInTheMapFrame) {
  EXPECT_TRUE(errors_of(kToml).empty());
  const std::string base =
      "[[grid.layers]]\nname = \"processed\"\n[[grid.layers]]\nname = "
      "\"crop\"\n[[grid.layers]]\nname = \"ev\"\nkind = \"evidence\"\n";
  auto first = [](const std::vector<std::string>& e) { return e.empty() ? "" : e[0]; };
  EXPECT_EQ(first(errors_of(base + "[[global_map.layers]]\nlayer = \"weeds\"\n")),
            "global_map.layers[0].layer = \"weeds\": not a [[grid.layers]] name");
  EXPECT_TRUE(errors_of(base + "[[global_map.layers]]\nlayer = \"ev\"\n").empty())
      << "an evidence layer: mass8 tiles (auto)";
  EXPECT_EQ(first(errors_of(base + "[[global_map.layers]]\nlayer = \"ev\"\nencoding = "
                                   "\"log_odds16\"\n")),
            "global_map.layers[0].encoding: layer \"ev\" is an evidence layer; allowed: "
            "\"mass8\" or \"auto\"");
  EXPECT_NE(first(errors_of(base + "[[global_map.layers]]\nlayer = \"processed\"\n"))
                .find("the implement's processed layer is global already"),
            std::string::npos);
  EXPECT_EQ(
      first(errors_of(base + "[[global_map.layers]]\nlayer = \"crop\"\n[[global_map.layers]]\n"
                             "layer = \"crop\"\n")),
      "global_map.layers[1].layer = \"crop\": already global_map.layers[0]");
  EXPECT_NE(first(errors_of(base + "[[global_map.layers]]\nlayer = \"crop\"\nmax_tiles = 16\n"))
                .find("neighbourhood needs up to"),
            std::string::npos);
  EXPECT_NE(first(errors_of(base + "[global_map]\nframe = \"odom\"\n[storage]\nenabled = "
                                   "false\n[[global_map.layers]]\nlayer = \"crop\"\n"))
                .find("need global_map.frame = \"map\""),
            std::string::npos);
  EXPECT_NE(first(errors_of(base + "[[global_map.layers]]\nlayer = \"crop\"\nencoding = "
                                   "\"mass8\"\n"))
                .find("is a log_odds layer"),
            std::string::npos);
}

/// The machine stands until the storage thread has answered every load and the window has its
/// values (real time, up to 5 s: the thread runs at a lower priority).
void settle_tiles(testing::DaemonRig<>& rig) {
  rig.tractor.speed_mps = 0.0;
  const io::GlobalMap* g = rig.daemon().global_layers();
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(5);
  for (int k = 0; std::chrono::steady_clock::now() < deadline; ++k) {
    rig.run(1);
    bool done = k > 5 && g->store().ready() && g->outstanding() == 0;
    for (int l = 0; l < g->layer_count(); ++l) done = done && g->unfilled_cells(l) == 0;
    if (done) return;
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  ADD_FAILURE() << "the tile store did not settle";
}

/// A prior tile of layer `crop` at 0.2 m: a crop row (p 0.9) at ci 32, 0.2 elsewhere.
void write_prior(const io::TileStore& store, std::int32_t tx, std::int32_t ty) {
  io::TileBuffer b;
  io::write_tile_header(b, io::TileEncoding::kProbability8, io::TileKind::kPrior, 0.2, tx, ty,
                        {52.0, 10.0, 100.0}, store.layer_crc(0), 0);
  for (int cj = 0; cj < io::kMapTileSide; ++cj)
    for (int ci = 0; ci < io::kMapTileSide; ++ci)
      b.payload()[cj * io::kMapTileSide + ci] =
          static_cast<std::uint8_t>(1 + std::lround((ci == 32 ? 0.9 : 0.2) * 254));
  const std::size_t n = io::tile_file_bytes(io::TileEncoding::kProbability8);
  const std::uint32_t crc = io::crc32(b.bytes.data(), n - 4);
  std::memcpy(b.bytes.data() + n - 4, &crc, 4);
  const std::string path = store.tile_path(0, io::TileKind::kPrior, tx, ty);
  std::filesystem::create_directories(std::filesystem::path(path).parent_path());
  io::testing::write_bytes(path, std::vector<std::uint8_t>(b.bytes.begin(), b.bytes.begin() + n));
}

TEST(DaemonGlobalLayers, APriorTileEntersTheGridWhereGnssPutsTheMachine) {
  io::testing::TempDir dir;
  testing::DaemonRig<> rig(testing::DaemonRig<>::config_from(kToml));
  const Config& config = testing::DaemonRig<>::config_from(kToml);
  io::TileStore::Config tc;
  tc.state_dir = dir.path();
  tc.layer_count = 1;
  tc.layers[0] = {"crop", 0.2, io::TileEncoding::kProbability8, 16384};
  tc.buffers = io::GlobalMap::buffers_needed(config.grid, tc, config.global_map.tile_margin_m,
                                             io::GlobalMap::Config{}.max_requests_per_cycle);
  io::PosixFileOps files;
  io::TileStore store(tc, files);
  write_prior(store, 7, 0);  // map x 89.6 .. 102.4, y 0 .. 12.8: the row at x 96.0 .. 96.2
  // A damaged tile the drive passes: set aside, DM1 520214.
  write_prior(store, 7, -1);
  const std::string damaged = store.tile_path(0, io::TileKind::kPrior, 7, -1);
  std::vector<std::uint8_t> bytes = io::testing::read_bytes(damaged);
  bytes[100] ^= 0x40;
  io::testing::write_bytes(damaged, bytes);
  rig.daemon().attach_tiles(&store);
  store.start();
  rig.feed_navigation = true;
  rig.nav.start_east_m = 100.0;  // odom (0, 0) is map (100, -50)
  rig.nav.start_north_m = -50.0;
  rig.start();
  for (int k = 0; k < 1500; ++k) {  // 60 m north at 4 m/s: map y -50 .. 10
    rig.run(1);
    if (k % 50 == 0) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  settle_tiles(rig);
  const io::GlobalMap* g = rig.daemon().global_layers();
  ASSERT_NE(g, nullptr);
  EXPECT_EQ(g->counters().tiles_loaded.value(), 1u);
  EXPECT_EQ(g->store().counters().corrupt_tiles.value(), 1u);
  EXPECT_TRUE(std::filesystem::exists(damaged + ".rejected-1"));
  EXPECT_TRUE(rig.daemon().faults().active(static_cast<std::size_t>(Fault::kTilesSetAside)));
  EXPECT_FALSE(rig.daemon().faults().active(static_cast<std::size_t>(Fault::kTilesFailing)));
  EXPECT_EQ(g->prior_tiles(0), 1u);
  // Map (96.1, 6.4) is odom (-3.9, 56.4): local cell (-20, 282) of the 0.2 m grid.
  const grid::SemanticGrid& local = rig.daemon().local_grid();
  const int crop = local.layer_index("crop");
  auto p_at = [&](double x_map, double y_map) {
    const double x = x_map - 100.0, y = y_map + 50.0;
    return grid::to_probability(local.log_odds(crop, static_cast<std::int64_t>(std::floor(x / 0.2)),
                                               static_cast<std::int64_t>(std::floor(y / 0.2))));
  };
  EXPECT_NEAR(p_at(96.1, 6.4), 0.9, 0.05) << "the crop row, where the raster has it";
  EXPECT_NEAR(p_at(98.1, 6.4), 0.2, 0.01);
  EXPECT_NEAR(p_at(96.1, 14.0), 0.5, 1e-3) << "north of the tile: no prior";
  EXPECT_NEAR(p_at(105.1, 6.4), 0.5, 1e-3) << "east of the tile: no prior";
  EXPECT_TRUE(rig.daemon().global_layers()->finish(2'000'000));
}

}  // namespace
}  // namespace fg::app

namespace fg::app {
namespace {

constexpr const char* kSeenToml = R"(
[pose]
origin_latitude_deg = 52.0
origin_longitude_deg = 10.0
origin_height_m = 100.0
[[grid.layers]]
name = "processed"
[[grid.layers]]
name = "obstacle"
[[global_map.layers]]
layer = "obstacle"
)";

/// One run of the daemon over `dir`'s tile store: `drive(rig)` drives it, then it stops as
/// fieldgridd does (GlobalMap::finish).
template <typename Drive>
void run_daemon(const std::string& dir, Drive&& drive) {
  const Config config = testing::DaemonRig<>::config_from(kSeenToml);
  testing::DaemonRig<> rig(config);
  io::TileStore::Config tc;
  tc.state_dir = dir;
  tc.layer_count = 1;
  tc.layers[0] = {"obstacle", 0.2, io::TileEncoding::kProbability8, 16384};
  tc.buffers = io::GlobalMap::buffers_needed(config.grid, tc, config.global_map.tile_margin_m,
                                             io::GlobalMap::Config{}.max_requests_per_cycle);
  io::PosixFileOps files;
  io::TileStore store(tc, files);
  rig.daemon().attach_tiles(&store);
  store.start();
  rig.feed_navigation = true;
  rig.start();
  drive(rig);
  ASSERT_TRUE(rig.daemon().global_layers()->finish(2'000'000));
}

void cycles(testing::DaemonRig<>& rig, int n) {
  for (int k = 0; k < n; ++k) {
    rig.run(1);
    if (k % 25 == 0) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
}

// What the machine saw in a global layer is written as its cells leave the window and read
// back when the window comes there again, by the daemon, across a restart.
TEST(DaemonGlobalLayers, WhatTheMachineSawComesBackWhenItReturns) {
  io::testing::TempDir dir;
  std::vector<std::pair<std::int64_t, std::int64_t>> painted;
  std::vector<std::int16_t> values;
  run_daemon(dir.path(), [&](testing::DaemonRig<>& rig) {
    cycles(rig, 300);  // 12 m north, anchored
    grid::SemanticGrid& g = rig.daemon().grid_writer().grid();
    const int layer = g.layer_index("obstacle");
    // Obstacles seen around odom (0, 5) (= map (0, 5): the drive starts at the datum).
    for (std::int64_t j = 20; j < 30; ++j)
      for (std::int64_t i = -8; i < 8; i += 3) {
        g.add_log_odds(layer, i, j, static_cast<std::int16_t>(600 + 40 * (i + j)));
        painted.emplace_back(i, j);
        values.push_back(g.log_odds(layer, i, j));
      }
    cycles(rig, 2500);  // 100 m further north: the painted cells left long ago
    EXPECT_FALSE(rig.daemon().local_grid().contains(0, 25));
    EXPECT_GT(rig.daemon().global_layers()->counters().tiles_written.value(), 0u);
  });
  run_daemon(dir.path(), [&](testing::DaemonRig<>& rig) {
    cycles(rig, 100);  // the start again: the window holds them
    settle_tiles(rig);
    const grid::SemanticGrid& g = rig.daemon().local_grid();
    const int layer = g.layer_index("obstacle");
    for (std::size_t k = 0; k < painted.size(); ++k) {
      const auto [i, j] = painted[k];
      EXPECT_NEAR(grid::to_probability(g.log_odds(layer, i, j)), grid::to_probability(values[k]),
                  0.5 / 254 + 1e-4)
          << i << "," << j;
    }
    EXPECT_EQ(rig.daemon().global_layers()->counters().lost_cells.value(), 0u);
  });
}

}  // namespace
}  // namespace fg::app
