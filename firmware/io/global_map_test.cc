// The global map: tiles written as the window leaves them and read as it comes back, priors
// entering the grid, a late tile filled, corrupt and foreign tiles set aside, the disk budget.
#include "io/global_map.h"

#include <gtest/gtest.h>

#include <array>
#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <functional>
#include <map>
#include <random>
#include <set>
#include <thread>

#include "io/crc32.h"
#include "io/mem_file_ops.h"
#include "io/store_test_support.h"

namespace fg::io {
namespace {

using testing::TempDir;

constexpr TileDatum kDatum{52.1, 8.6, 90.0};

grid::GridSpec grid_spec() {
  grid::GridSpec g;
  g.resolution_m = 0.1;
  g.side_cells = 64;  // 6.4 m window
  g.layer_count = 3;
  g.layers[0].name = "obstacle";
  g.layers[1].name = "crop";
  g.layers[2].name = "traces";
  g.layers[2].kind = grid::LayerKind::kEvidence;
  return g;
}

TileStore::Config store_config(const std::string& dir, TileEncoding encoding) {
  TileStore::Config c;
  c.state_dir = dir;
  c.layer_count = 3;
  c.layers[0] = {"obstacle", 0.1, encoding, 64};
  c.layers[1] = {"crop", 0.1, encoding, 64};
  c.layers[2] = {"traces", 0.1, TileEncoding::kMass8, 64};
  c.poll_period_us = 1'000;
  return c;
}

GlobalMap::Config map_config() {
  GlobalMap::Config c;
  c.layer_count = 3;
  c.layers[0] = {0, true, false};
  c.layers[1] = {1, false, false};  // prior only
  c.layers[2] = {2, true, false};   // evidence
  c.margin_m = 2.0;
  c.flush_interval_us = 1'000'000;
  return c;
}

/// One rig: a grid, a store over `dir` and the global map, anchored at (x, y, yaw).
struct Rig {
  Rig(const std::string& dir, TileEncoding encoding, double x = 0.37, double y = -0.21,
      double yaw = 0.0, const TileDatum& datum = kDatum, GlobalMap::Config mc = map_config())
      : grid(grid_spec()),
        store(sized(store_config(dir, encoding), mc), files),
        map(mc, store, grid) {
    map.set_map_from_local(x, y, yaw, true);
    grid.reinitialize();  // as the daemon starts: every cell enters before the store is open
    store.start();
    map.set_datum(datum);
    settle();
  }
  static TileStore::Config sized(TileStore::Config c, const GlobalMap::Config& mc) {
    c.buffers = GlobalMap::buffers_needed(grid_spec(), c, mc.margin_m, mc.max_requests_per_cycle);
    return c;
  }
  /// Steps until the store has answered everything (the loads of a new place).
  void settle() {
    // Real time for the storage thread (it runs at a lower priority): up to 5 s.
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(5);
    for (int k = 0; std::chrono::steady_clock::now() < deadline; ++k) {
      now_us += 10'000;
      map.step(now_us);
      if (store.ready() && map.outstanding() == 0 && map.unfilled_cells(0) == 0 &&
          map.unfilled_cells(1) == 0 && map.unfilled_cells(2) == 0 && k > 2)
        return;
      std::this_thread::sleep_for(std::chrono::microseconds(500));
    }
    FAIL() << "the store did not answer";
  }
  /// Drives the window centre from (x0, y) to (x1, y) in 0.2 m steps, a cycle each.
  void drive(double x0, double x1, double y) {
    const double step = x1 > x0 ? 0.2 : -0.2;
    for (double x = x0; step > 0 ? x <= x1 : x >= x1; x += step) {
      grid.recenter(x, y);
      now_us += 20'000;
      map.step(now_us);
    }
    settle();
  }
  PosixFileOps files;
  grid::SemanticGrid grid;
  TileStore store;
  GlobalMap map;
  core::TimeUs now_us = 0;
};

/// Local cells (i, j) with values: a pattern of obstacles and free cells around the origin.
std::map<std::pair<int, int>, std::int16_t> paint(grid::SemanticGrid& g) {
  std::map<std::pair<int, int>, std::int16_t> cells;
  std::mt19937 rng(7);
  std::uniform_int_distribution<int> v(-2000, 3000);
  for (int j = -20; j < 20; ++j)
    for (int i = -20; i < 20; ++i)
      if ((i * 7 + j * 3) % 5 == 0) {
        const auto d = static_cast<std::int16_t>(v(rng));
        g.add_log_odds(0, i, j, d);
        cells[{i, j}] = g.log_odds(0, i, j);
      }
  return cells;
}

void write_prior_tile(const TileStore& store, int layer, std::int32_t tx, std::int32_t ty,
                      const std::function<std::uint8_t(int, int)>& q) {
  TileBuffer b;
  write_tile_header(b, TileEncoding::kProbability8, TileKind::kPrior, 0.1, tx, ty, kDatum,
                    store.layer_crc(layer), 0);
  for (int cj = 0; cj < kMapTileSide; ++cj)
    for (int ci = 0; ci < kMapTileSide; ++ci) b.payload()[cj * kMapTileSide + ci] = q(ci, cj);
  const std::size_t n = tile_file_bytes(TileEncoding::kProbability8);
  const std::uint32_t crc = crc32(b.bytes.data(), n - 4);
  std::memcpy(b.bytes.data() + n - 4, &crc, 4);
  const std::string path = store.tile_path(layer, TileKind::kPrior, tx, ty);
  std::filesystem::create_directories(std::filesystem::path(path).parent_path());
  testing::write_bytes(path, std::vector<std::uint8_t>(b.bytes.begin(), b.bytes.begin() + n));
}

TEST(TileIndex, InsertEraseAndLookupAgreeWithASet) {
  TileStore::Index index(500);
  std::set<std::pair<int, int>> ref;
  std::mt19937 rng(3);
  std::uniform_int_distribution<int> c(-20, 20);
  for (int k = 0; k < 20000; ++k) {
    const int x = c(rng), y = c(rng);
    if (rng() % 3 == 0) {
      EXPECT_EQ(index.erase(x, y), ref.erase({x, y}) == 1);
    } else if (ref.size() < 500) {
      EXPECT_EQ(index.insert(x, y), ref.insert({x, y}).second);
    }
    ASSERT_EQ(index.size(), ref.size());
  }
  for (int x = -20; x <= 20; ++x)
    for (int y = -20; y <= 20; ++y) EXPECT_EQ(index.contains(x, y), ref.count({x, y}) == 1);
  while (index.size() < 500) index.insert(c(rng) + 100, c(rng));
  EXPECT_FALSE(index.insert(1000, 1000)) << "the index is bounded by max_tiles";
}

TEST(TileFile, ACorruptOrForeignTileIsRecognised) {
  TileBuffer b;
  write_tile_header(b, TileEncoding::kLogOdds16, TileKind::kSeen, 0.1, -3, 12, kDatum, 77, 5);
  const std::size_t n = tile_file_bytes(TileEncoding::kLogOdds16);
  const std::uint32_t crc = crc32(b.bytes.data(), n - 4);
  std::memcpy(b.bytes.data() + n - 4, &crc, 4);
  auto check = [&](const TileBuffer& t, std::size_t size, std::int32_t tx, TileDatum d,
                   std::uint32_t layer) {
    return check_tile(t, size, TileEncoding::kLogOdds16, TileKind::kSeen, 0.1, tx, 12, d, layer);
  };
  EXPECT_EQ(check(b, n, -3, kDatum, 77), TileCheck::kOk);
  EXPECT_EQ(check(b, n - 1, -3, kDatum, 77), TileCheck::kCorrupt);
  EXPECT_EQ(check(b, n, -2, kDatum, 77), TileCheck::kForeign) << "another place";
  EXPECT_EQ(check(b, n, -3, kDatum, 78), TileCheck::kForeign) << "another layer";
  EXPECT_EQ(check(b, n, -3, TileDatum{52.1001, 8.6, 90.0}, 77), TileCheck::kForeign);
  TileBuffer flipped = b;
  flipped.payload()[100] ^= 0x10;
  EXPECT_EQ(check(flipped, n, -3, kDatum, 77), TileCheck::kCorrupt);
}

TEST(TileFile, TheRunLengthFormExpandsToTheFileByteForByte) {
  for (const TileEncoding enc :
       {TileEncoding::kProbability8, TileEncoding::kLogOdds16, TileEncoding::kMass8}) {
    TileBuffer b;
    write_tile_header(b, enc, TileKind::kPrior, 0.1, 7, -9, kDatum, 77, 0);
    const std::size_t n = tile_file_bytes(enc);
    // Runs of every length up to 300 (two runs above 255), across rows, and single cells.
    std::mt19937 rng(5);
    for (std::size_t k = 0; k < n - kTileHeaderBytes - 4;) {
      const std::size_t run = 1 + rng() % 300;
      const auto v = static_cast<std::uint8_t>(rng());
      for (std::size_t j = 0; j < run && k < n - kTileHeaderBytes - 4; ++j) b.payload()[k++] = v;
    }
    const std::uint32_t crc = crc32(b.bytes.data(), n - 4);
    std::memcpy(b.bytes.data() + n - 4, &crc, 4);
    const std::vector<std::uint8_t> file(b.bytes.begin(), b.bytes.begin() + n);
    const std::vector<std::uint8_t> runs = testing::run_length_form(file);
    ASSERT_LT(runs.size(), n);
    std::array<std::uint8_t, kMaxTileFileBytes> out{};
    ASSERT_EQ(expand_tile_runs(runs.data(), runs.size(), out.data()), n);
    EXPECT_TRUE(std::equal(file.begin(), file.end(), out.begin())) << static_cast<int>(enc);
    TileHeader h;
    EXPECT_TRUE(parse_tile(out.data(), n, h));
  }
}

TEST(TileFile, AMalformedRunLengthFormIsRefused) {
  TileBuffer b;
  write_tile_header(b, TileEncoding::kProbability8, TileKind::kPrior, 0.1, 0, 0, kDatum, 77, 0);
  const std::size_t n = tile_file_bytes(TileEncoding::kProbability8);
  const std::vector<std::uint8_t> file(b.bytes.begin(), b.bytes.begin() + n);
  const std::vector<std::uint8_t> runs = testing::run_length_form(file);  // all zero
  ASSERT_EQ(runs.size(), kTileHeaderBytes + 17 * 2 + 4) << "16 runs of 255 and one of 16";
  std::array<std::uint8_t, kMaxTileFileBytes> out{};
  ASSERT_EQ(expand_tile_runs(runs.data(), runs.size(), out.data()), n);
  auto expands = [&](std::vector<std::uint8_t> m) {
    return expand_tile_runs(m.data(), m.size(), out.data());
  };
  std::vector<std::uint8_t> m = runs;
  m[3] = 'L';
  EXPECT_EQ(expands(m), 0u) << "the raw magic";
  m = runs;
  m[8] = 9;
  EXPECT_EQ(expands(m), 0u) << "no such encoding";
  m = runs;
  m[kTileHeaderBytes] = 0;
  EXPECT_EQ(expands(m), 0u) << "a count of 0";
  m = runs;
  m[kTileHeaderBytes] = 254;
  EXPECT_EQ(expands(m), 0u) << "one cell short";
  m = runs;
  m[kTileHeaderBytes + 32] = 17;
  EXPECT_EQ(expands(m), 0u) << "one cell over";
  m = runs;
  m.insert(m.end() - 4, 0x00);
  EXPECT_EQ(expands(m), 0u) << "a byte left over";
  m = runs;
  m.erase(m.end() - 5);
  EXPECT_EQ(expands(m), 0u) << "a run cut short";
  m.assign(runs.begin(), runs.begin() + kTileHeaderBytes + 4);
  EXPECT_EQ(expands(m), 0u) << "no runs";
}

// The test: drive out of the window and back; the layer's cells equal what they were.
TEST(GlobalMap, ReturningToAPlaceRestoresWhatTheMachineSawThere) {
  for (const TileEncoding enc : {TileEncoding::kLogOdds16, TileEncoding::kProbability8}) {
    TempDir dir;
    Rig rig(dir.path(), enc);
    const auto cells = paint(rig.grid);
    rig.drive(0.0, 40.0, 0.0);  // 40 m east: every painted cell left the window
    for (const auto& [c, v] : cells) ASSERT_FALSE(rig.grid.contains(c.first, c.second));
    rig.drive(40.0, 0.0, 0.0);
    int compared = 0;
    for (const auto& [c, v] : cells) {
      const std::int16_t back = rig.grid.log_odds(0, c.first, c.second);
      if (enc == TileEncoding::kLogOdds16) {
        EXPECT_EQ(back, v) << c.first << "," << c.second;
      } else {  // within the quantum: 1/254 in probability (half a code each way)
        EXPECT_NEAR(grid::to_probability(back), grid::to_probability(v), 0.5 / 254 + 1e-4)
            << c.first << "," << c.second;
      }
      ++compared;
    }
    EXPECT_EQ(compared, static_cast<int>(cells.size()));
    EXPECT_GT(rig.map.counters().tiles_written.value(), 0u);
    EXPECT_GT(rig.map.counters().tiles_loaded.value(), 0u);
    EXPECT_EQ(rig.map.counters().lost_cells.value(), 0u);
    EXPECT_TRUE(rig.map.finish(2'000'000));
  }
}

TEST(GlobalMap, WhatTheMachineSawSurvivesARestart) {
  TempDir dir;
  std::map<std::pair<int, int>, std::int16_t> cells;
  {
    Rig rig(dir.path(), TileEncoding::kLogOdds16);
    cells = paint(rig.grid);
    ASSERT_TRUE(rig.map.finish(2'000'000));  // a clean stop writes the resident tiles
  }
  Rig rig(dir.path(), TileEncoding::kLogOdds16);
  for (const auto& [c, v] : cells) EXPECT_EQ(rig.grid.log_odds(0, c.first, c.second), v);
  EXPECT_GT(rig.map.counters().filled_cells.value(), 0u) << "the start is filled when tiles come";
  rig.map.finish(2'000'000);
}

TEST(GlobalMap, WithoutAStopTheChangesOfTheLastFlushIntervalAtMostAreLost) {
  TempDir dir;
  std::map<std::pair<int, int>, std::int16_t> cells;
  const std::string path = dir.path() + "/tiles/obstacle/seen/-1_-1.tile";
  {
    Rig rig(dir.path(), TileEncoding::kLogOdds16);
    cells = paint(rig.grid);
    // 6 m east: the painted cells (|x| < 2 m) leave the window, but their tiles stay resident
    // (within the margin and its hysteresis), so only the flush writes them.
    rig.drive(0.0, 6.0, 0.0);
    for (int k = 0; k < 60; ++k) {  // 1.2 s of cycles
      rig.now_us += 20'000;
      rig.map.step(rig.now_us);
    }
    rig.settle();
    EXPECT_TRUE(std::filesystem::exists(path));
    rig.store.stop();  // kill -9: no finish()
  }
  Rig rig(dir.path(), TileEncoding::kLogOdds16);
  for (const auto& [c, v] : cells) EXPECT_EQ(rig.grid.log_odds(0, c.first, c.second), v);
  rig.map.finish(2'000'000);
}

// A power cut at any point of the writes (memory files: every mutation after the cut fails)
// leaves only whole tiles: a restart finds none corrupt, and what was written before is there.
TEST(GlobalMap, APowerCutAtAnyWriteLeavesOnlyWholeTiles) {
  for (const long cut : {3L, 10L, 25L, 60L, 150L, 400L}) {
    testing::MemFileOps files;
    const GlobalMap::Config mc = map_config();
    TileStore::Config sc = Rig::sized(store_config("state", TileEncoding::kLogOdds16), mc);
    std::map<std::pair<int, int>, std::int16_t> cells;
    {
      grid::SemanticGrid g(grid_spec());
      TileStore store(sc, files);
      GlobalMap map(mc, store, g);
      map.set_map_from_local(0.37, -0.21, 0.0, true);
      g.reinitialize();
      store.start();
      map.set_datum(kDatum);
      core::TimeUs now = 0;
      const auto open_by = std::chrono::steady_clock::now() + std::chrono::seconds(5);
      for (int k = 0; k < 50 || (!(store.ready() && map.outstanding() == 0) &&
                                 std::chrono::steady_clock::now() < open_by);
           ++k) {
        now += 20'000;
        map.step(now);
        std::this_thread::sleep_for(std::chrono::microseconds(300));
      }
      cells = paint(g);
      files.mutations_until_cut = cut;
      for (double x = 0.0; x <= 40.0; x += 0.2) {
        g.recenter(x, 0.0);
        now += 20'000;
        map.step(now);
        std::this_thread::sleep_for(std::chrono::microseconds(200));
      }
      store.stop();  // the power is gone: no finish()
    }
    files.read_only = false;
    files.mutations_until_cut = -1;
    grid::SemanticGrid g(grid_spec());
    TileStore store(sc, files);
    GlobalMap map(mc, store, g);
    map.set_map_from_local(0.37, -0.21, 0.0, true);
    g.reinitialize();
    store.start();
    map.set_datum(kDatum);
    core::TimeUs now = 0;
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(5);
    for (int k = 0;
         !(store.ready() && map.outstanding() == 0 && map.unfilled_cells(0) == 0 && k > 2) &&
         std::chrono::steady_clock::now() < deadline;
         ++k) {
      now += 20'000;
      map.step(now);
      std::this_thread::sleep_for(std::chrono::microseconds(500));
    }
    EXPECT_EQ(store.counters().corrupt_tiles.value(), 0u) << "cut after " << cut;
    for (const std::string& name : files.list("state/tiles/obstacle/seen"))
      EXPECT_EQ(name.find(".tmp"), std::string::npos) << name << ": a cut write is removed";
    int restored = 0;
    for (const auto& [c, v] : cells) restored += g.log_odds(0, c.first, c.second) == v ? 1 : 0;
    std::printf("power cut after %ld mutations: %d of %zu painted cells restored, %zu files\n", cut,
                restored, cells.size(), files.list("state/tiles/obstacle/seen").size());
    if (cut >= 400) {
      EXPECT_EQ(restored, static_cast<int>(cells.size()));
    }
    map.finish(1'000'000);
  }
}

TEST(GlobalMap, APriorEntersTheGridAndFusesWithLiveEvidence) {
  TempDir dir;
  {
    Rig rig(dir.path(), TileEncoding::kProbability8);
    rig.map.finish(1'000'000);
    // Tile (0, 0) of the crop layer: a crop row (p = 0.9) along ci = 10..12, elsewhere 0.2.
    write_prior_tile(rig.store, 1, 0, 0, [](int ci, int) {
      return static_cast<std::uint8_t>(ci >= 10 && ci <= 12 ? 1 + std::lround(0.9 * 254)
                                                            : 1 + std::lround(0.2 * 254));
    });
  }
  Rig rig(dir.path(), TileEncoding::kProbability8, 0.0, 0.0);
  // Map cell (gi, gj) = local cell (gi, gj) at the identity: ci 10..12 of tile 0 is crop.
  EXPECT_NEAR(grid::to_probability(rig.grid.log_odds(1, 11, 5)), 0.9, 0.005);
  EXPECT_NEAR(grid::to_probability(rig.grid.log_odds(1, 20, 5)), 0.2, 0.005);
  EXPECT_EQ(rig.grid.log_odds(1, -5, 5), 0) << "no prior west of the tile";
  EXPECT_EQ(rig.map.prior_tiles(1), 1u);
  // Live evidence against the prior: one free reading (0.3) on the crop row.
  rig.grid.add_log_odds(1, 11, 5, grid::to_log_odds(0.3));
  const double fused = grid::to_probability(rig.grid.log_odds(1, 11, 5));
  EXPECT_NEAR(fused, 0.9 * 0.3 / (0.9 * 0.3 + 0.1 * 0.7), 0.01) << "Eq. 1: prior x reading";
  rig.map.finish(1'000'000);
}

TEST(GlobalMap, ACellThatEnteredBeforeItsTileWasLoadedIsFilledWhenItArrives) {
  TempDir dir;
  {
    Rig rig(dir.path(), TileEncoding::kProbability8);
    rig.map.finish(1'000'000);
    write_prior_tile(rig.store, 1, 1, 0, [](int, int) { return std::uint8_t{1 + 229}; });
  }
  Rig rig(dir.path(), TileEncoding::kProbability8, 0.0, 0.0);
  // Jump so that tile (1, 0) (x 6.4 .. 12.8 m) is in the window at once: its cells enter before
  // it is resident, take unknown, get live evidence, and then the prior is added.
  rig.grid.recenter(8.0, 2.0);
  rig.grid.add_log_odds(1, 80, 20, grid::to_log_odds(0.7));
  const auto filled_before = rig.map.counters().filled_cells.value();
  rig.settle();
  EXPECT_GT(rig.map.counters().filled_cells.value(), filled_before);
  const double p_prior = 229.0 / 254.0;
  EXPECT_NEAR(grid::to_probability(rig.grid.log_odds(1, 81, 20)), p_prior, 0.005);
  EXPECT_NEAR(grid::to_probability(rig.grid.log_odds(1, 80, 20)),
              p_prior * 0.7 / (p_prior * 0.7 + (1 - p_prior) * 0.3), 0.01);
  rig.map.finish(1'000'000);
}

// The HIL drive found it: cells that enter while map <- odom is not anchored (a GNSS gap)
// took unknown for good. They are marked and get their value once the frame is back.
TEST(GlobalMap, CellsThatEnterWhileTheFrameIsNotAnchoredGetTheirValueWhenItIsBack) {
  TempDir dir;
  {
    Rig rig(dir.path(), TileEncoding::kProbability8);
    rig.map.finish(1'000'000);
    for (int tx = -2; tx <= 2; ++tx)
      write_prior_tile(rig.store, 1, tx, 0, [](int, int) { return std::uint8_t{1 + 229}; });
  }
  Rig rig(dir.path(), TileEncoding::kProbability8, 0.0, 0.0);
  const double p_prior = 229.0 / 254.0;
  ASSERT_NEAR(grid::to_probability(rig.grid.log_odds(1, 20, 5)), p_prior, 0.005);
  rig.map.set_map_from_local(0.0, 0.0, 0.0, false);  // the anchor is lost ...
  for (double x = 0.2; x <= 4.0; x += 0.2) {         // ... while 4 m of cells enter
    rig.grid.recenter(x, 0.0);
    rig.now_us += 20'000;
    rig.map.step(rig.now_us);
  }
  EXPECT_EQ(rig.grid.log_odds(1, 60, 5), 0) << "unknown while it cannot be placed";
  EXPECT_GT(rig.map.unfilled_cells(1), 0u);
  rig.map.set_map_from_local(0.0, 0.0, 0.0, true);
  rig.settle();
  EXPECT_EQ(rig.map.unfilled_cells(1), 0u);
  for (std::int64_t i = 40; i < 70; ++i)
    EXPECT_NEAR(grid::to_probability(rig.grid.log_odds(1, i, 5)), p_prior, 0.005) << i;
  rig.map.finish(1'000'000);
}

/// The crop layer's prior of the re-anchor tests: crop rows (p = 0.9) every 10 map cells of a
/// tile, 0.2 between, over tiles x -2 .. 2, y -2 .. 1.
void write_crop_rows(const std::string& dir) {
  Rig rig(dir, TileEncoding::kProbability8);
  rig.map.finish(1'000'000);
  for (int tx = -2; tx <= 2; ++tx)
    for (int ty = -2; ty <= 1; ++ty)
      write_prior_tile(rig.store, 1, tx, ty, [](int ci, int) {
        return static_cast<std::uint8_t>(ci % 10 == 0 ? 1 + std::lround(0.9 * 254)
                                                      : 1 + std::lround(0.2 * 254));
      });
}
/// The prior of map cell `map_i` (any row) in write_crop_rows().
double crop_rows_prior(std::int64_t map_i) {
  return ((map_i % kMapTileSide + kMapTileSide) % kMapTileSide) % 10 == 0 ? 0.9 : 0.2;
}
double probability(const grid::SemanticGrid& g, int layer, std::int64_t i, std::int64_t j) {
  return grid::to_probability(g.log_odds(layer, i, j));
}

// The HIL drive found it under load: the EKF re-initialised map <- odom (an anchor reset) and
// the window's cells kept what they were given in the old frame. A re-anchor is a jump of the
// window in the map frame: every cell leaves in the old frame and enters again in the new one.
TEST(GlobalMap, AReanchorPlacesTheWindowAgainInTheNewFrame) {
  TempDir dir;
  write_crop_rows(dir.path());
  Rig rig(dir.path(), TileEncoding::kProbability8, 0.0, 0.0);
  const auto p = [&](int layer, std::int64_t i, std::int64_t j) {
    return probability(rig.grid, layer, i, j);
  };
  ASSERT_NEAR(p(1, 10, 5), 0.9, 0.005);
  ASSERT_NEAR(p(1, 13, 5), 0.2, 0.005);
  // What the machine saw of the written layer, local cell (3, 3): obstacle.
  rig.grid.add_log_odds(0, 3, 3, 2000);
  // Re-anchored: map = local + 0.3 m east. Local cell 7 now lies over map cell 10 (crop).
  rig.map.set_map_from_local(0.3, 0.0, 0.0, true, 1);
  rig.now_us += 20'000;
  rig.map.step(rig.now_us);
  rig.settle();
  EXPECT_EQ(rig.map.counters().reanchors.value(), 1u);
  for (std::int64_t i = -20; i < 20; ++i)
    EXPECT_NEAR(p(1, i, 5), crop_rows_prior(i + 3), 0.005) << "local cell " << i;
  // The obstacle was written where the old frame put it, map cell (3, 3): now local (0, 3).
  EXPECT_NEAR(p(0, 0, 3), grid::to_probability(2000), 0.01);
  EXPECT_EQ(rig.grid.log_odds(0, 3, 3), 0);
  // The same epoch again, or a frame that moves within it, places nothing again.
  rig.map.set_map_from_local(0.31, 0.0, 0.0, true, 1);
  rig.now_us += 20'000;
  rig.map.step(rig.now_us);
  EXPECT_EQ(rig.map.counters().reanchors.value(), 1u);
  rig.map.finish(1'000'000);
}

// A re-anchor comes after a spell in which the frame was not anchored (the EKF gates the fixes
// that jumped before it initialises again): the cells that entered meanwhile were never placed.
// They keep their live evidence and get the new frame's value from the refill. An evidence
// layer moves with the rest, and a frame that jumps within its epoch is a re-anchor too.
TEST(GlobalMap, AtAReanchorCellsNeverPlacedKeepTheirEvidenceAndEvidenceLayersMoveToo) {
  TempDir dir;
  write_crop_rows(dir.path());
  Rig rig(dir.path(), TileEncoding::kProbability8, 0.0, 0.0);
  const auto p = [&](int layer, std::int64_t i, std::int64_t j) {
    return probability(rig.grid, layer, i, j);
  };
  const auto crop = crop_rows_prior;
  // What the machine saw of the evidence layer ("traces", written): local cell (3, 3).
  rig.grid.combine_evidence(2, 3, 3, grid::to_mass(0.8, 0.0));
  // The anchor is lost while 2 m of cells enter; one of them gets a live reading (0.7).
  rig.map.set_map_from_local(0.0, 0.0, 0.0, false, 0);
  for (double x = 0.2; x <= 2.0; x += 0.2) {
    rig.grid.recenter(x, 0.0);
    rig.now_us += 20'000;
    rig.map.step(rig.now_us);
  }
  ASSERT_GT(rig.map.unfilled_cells(1), 0u);
  rig.grid.add_log_odds(1, 40, 5, grid::to_log_odds(0.7));
  // Re-anchored 0.3 m east: local cell i lies over map cell i + 3.
  rig.map.set_map_from_local(0.3, 0.0, 0.0, true, 1);
  rig.settle();
  EXPECT_EQ(rig.map.counters().reanchors.value(), 1u);
  EXPECT_EQ(rig.map.counters().lost_cells.value(), 0u);
  const double q = crop(43);
  EXPECT_NEAR(p(1, 40, 5), q * 0.7 / (q * 0.7 + (1 - q) * 0.3), 0.01)
      << "never placed: its evidence kept, the new frame's prior added";
  for (std::int64_t i = -10; i < 50; ++i) {
    if (i == 40) continue;
    EXPECT_NEAR(p(1, i, 5), crop(i + 3), 0.005) << "local cell " << i;
  }
  // The evidence was written at map cell (3, 3), which is local (0, 3) now.
  EXPECT_NEAR(rig.grid.evidence(2, 0, 3).m.o / 65535.0, 0.8, 0.003);
  EXPECT_EQ(rig.grid.evidence(2, 3, 3).m.o, 0);
  // Within the epoch, the frame jumps 3 m north (GNSS back after a long outage): placed again.
  rig.map.set_map_from_local(0.3, 3.0, 0.0, true, 1);
  rig.settle();
  EXPECT_EQ(rig.map.counters().reanchors.value(), 2u);
  EXPECT_NEAR(rig.grid.evidence(2, 0, -27).m.o / 65535.0, 0.8, 0.003) << "map (3, 3)";
  rig.map.finish(1'000'000);
}

// Evidence layers: mass8 tiles; a prior enters as masses, and live evidence that disagrees
// with it is combined by Dempster's rule, so the disagreement shows as conflict.
TEST(GlobalMap, AnEvidencePriorAndLiveEvidenceThatDisagreeShowAsConflict) {
  TempDir dir;
  {
    Rig rig(dir.path(), TileEncoding::kProbability8);
    rig.map.finish(1'000'000);
    // Tile (0, 0) of "traces": m(O) = 0.8 (204 / 255) in its west half, vacuous in the east.
    TileBuffer b;
    write_tile_header(b, TileEncoding::kMass8, TileKind::kPrior, 0.1, 0, 0, kDatum,
                      rig.store.layer_crc(2), 0);
    for (int cj = 0; cj < kMapTileSide; ++cj)
      for (int ci = 0; ci < kMapTileSide; ++ci) {
        b.payload()[2 * (cj * kMapTileSide + ci)] = ci < 32 ? 204 : 0;
        b.payload()[2 * (cj * kMapTileSide + ci) + 1] = 0;
      }
    const std::size_t n = tile_file_bytes(TileEncoding::kMass8);
    const std::uint32_t crc = crc32(b.bytes.data(), n - 4);
    std::memcpy(b.bytes.data() + n - 4, &crc, 4);
    const std::string path = rig.store.tile_path(2, TileKind::kPrior, 0, 0);
    std::filesystem::create_directories(std::filesystem::path(path).parent_path());
    testing::write_bytes(path, std::vector<std::uint8_t>(b.bytes.begin(), b.bytes.begin() + n));
  }
  Rig rig(dir.path(), TileEncoding::kProbability8, 0.0, 0.0);
  const grid::EvidenceCell& with_prior = rig.grid.evidence(2, 10, 10);
  EXPECT_NEAR(with_prior.m.o / 65535.0, 0.8, 1e-4);
  EXPECT_EQ(with_prior.k, 0);
  // The same live reading, "free" with 0.7, on a cell with the prior and one without.
  const grid::Mass free_reading = grid::to_mass(0.0, 0.7);
  rig.grid.combine_evidence(2, 10, 10, free_reading);
  rig.grid.combine_evidence(2, -10, 10, free_reading);  // tile (-1, 0): no prior
  const grid::EvidenceCell& a = rig.grid.evidence(2, 10, 10);
  const grid::EvidenceCell& c = rig.grid.evidence(2, -10, 10);
  const double conflict = 0.8 * 0.7;  // K = m_prior(O) m_live(F)
  EXPECT_NEAR(a.k / 65535.0, conflict / 8, 0.002) << "the recent conflict: K / 8";
  EXPECT_NEAR(a.m.o / 65535.0, 0.8 * 0.3 / (1 - conflict), 0.002);
  EXPECT_NEAR(a.m.f / 65535.0, 0.2 * 0.7 / (1 - conflict), 0.002);
  EXPECT_EQ(c.k, 0) << "no prior, nothing to disagree with";
  EXPECT_NEAR(c.m.f / 65535.0, 0.7, 1e-4);
  // What the machine saw in an evidence layer comes back within the mass8 quantum.
  rig.drive(0.0, 40.0, 0.0);
  rig.drive(40.0, 0.0, 0.0);
  EXPECT_NEAR(rig.grid.evidence(2, 10, 10).m.o / 65535.0, 0.8 * 0.3 / (1 - conflict), 0.003);
  EXPECT_NEAR(rig.grid.evidence(2, -10, 10).m.f / 65535.0, 0.7, 0.003);
  rig.map.finish(1'000'000);
}

// A prior delivered (over the bus) for a tile already around the machine takes effect at once
// in a prior-only layer: the window's cells get the new prior with their live evidence kept.
TEST(GlobalMap, ADeliveredPriorTakesEffectAtOnceAroundTheMachine) {
  TempDir dir;
  Rig rig(dir.path(), TileEncoding::kProbability8, 0.0, 0.0);
  ASSERT_EQ(rig.grid.log_odds(1, 10, 10), 0) << "no prior yet";
  rig.grid.add_log_odds(1, 12, 10, grid::to_log_odds(0.7));  // live evidence before it comes
  auto deliver = [&](std::uint8_t q) {
    TileBuffer b;
    write_tile_header(b, TileEncoding::kProbability8, TileKind::kPrior, 0.1, 0, 0, kDatum,
                      rig.store.layer_crc(1), 0);
    for (std::size_t k = 0; k < kMapTileCells; ++k) b.payload()[k] = q;
    const std::size_t n = tile_file_bytes(TileEncoding::kProbability8);
    const std::uint32_t crc = crc32(b.bytes.data(), n - 4);
    std::memcpy(b.bytes.data() + n - 4, &crc, 4);
    GlobalMap::PriorAnswer refusal;
    ASSERT_TRUE(rig.map.deliver_prior(b.bytes.data(), n, 7, refusal));
    rig.settle();
    GlobalMap::PriorAnswer a;
    ASSERT_TRUE(rig.map.take_prior_answer(a));
    EXPECT_EQ(a.result, GlobalMap::PriorResult::kStored);
  };
  deliver(1 + 229);  // p = 229 / 254
  const double p1 = 229.0 / 254.0;
  EXPECT_NEAR(grid::to_probability(rig.grid.log_odds(1, 10, 10)), p1, 0.005);
  EXPECT_NEAR(grid::to_probability(rig.grid.log_odds(1, 12, 10)),
              p1 * 0.7 / (p1 * 0.7 + (1 - p1) * 0.3), 0.01);
  EXPECT_EQ(rig.grid.log_odds(1, -10, 10), 0) << "another tile";
  deliver(1 + 51);  // replaced: p = 51 / 254, the old prior taken out
  const double p2 = 51.0 / 254.0;
  EXPECT_NEAR(grid::to_probability(rig.grid.log_odds(1, 10, 10)), p2, 0.005);
  EXPECT_NEAR(grid::to_probability(rig.grid.log_odds(1, 12, 10)),
              p2 * 0.7 / (p2 * 0.7 + (1 - p2) * 0.3), 0.01);
  EXPECT_EQ(rig.map.counters().priors_adopted.value(), 2u);
  EXPECT_EQ(rig.map.prior_tiles(1), 1u);
  rig.map.finish(1'000'000);
}

TEST(GlobalMap, ACorruptTileIsSetAsideAndStartsEmpty) {
  TempDir dir;
  std::string path;
  {
    Rig rig(dir.path(), TileEncoding::kLogOdds16);
    paint(rig.grid);
    ASSERT_TRUE(rig.map.finish(2'000'000));
    path = rig.store.tile_path(0, TileKind::kSeen, 0, 0);
  }
  auto bytes = testing::read_bytes(path);
  ASSERT_EQ(bytes.size(), tile_file_bytes(TileEncoding::kLogOdds16));
  bytes[500] ^= 0xFF;
  testing::write_bytes(path, bytes);
  Rig rig(dir.path(), TileEncoding::kLogOdds16);
  EXPECT_EQ(rig.store.counters().corrupt_tiles.value(), 1u);
  EXPECT_TRUE(std::filesystem::exists(path + ".rejected-1"));
  // Its cells are unknown (the tile starts empty); the other tiles are restored.
  EXPECT_EQ(rig.grid.log_odds(0, 5, 5), 0);
  rig.map.finish(2'000'000);
}

TEST(GlobalMap, AStoreOfAnotherDatumIsSetAsideNotMixedIn) {
  TempDir dir;
  {
    Rig rig(dir.path(), TileEncoding::kLogOdds16);
    paint(rig.grid);
    ASSERT_TRUE(rig.map.finish(2'000'000));
  }
  Rig rig(dir.path(), TileEncoding::kLogOdds16, 0.37, -0.21, 0.0, TileDatum{52.2, 8.6, 90.0});
  EXPECT_EQ(rig.store.counters().foreign_stores.value(), 1u);
  EXPECT_TRUE(std::filesystem::exists(dir.path() + "/tiles.rejected-1/datum"));
  for (int j = -20; j < 20; ++j)
    for (int i = -20; i < 20; ++i) ASSERT_EQ(rig.grid.log_odds(0, i, j), 0);
  rig.map.finish(2'000'000);
}

TEST(GlobalMap, TheDiskBudgetRefusesNewTilesOrEvictsTheFarthestOfACacheLayer) {
  for (const bool cache : {false, true}) {
    TempDir dir;
    GlobalMap::Config mc = map_config();
    mc.layers[0].cache = cache;
    TileStore::Config sc = store_config(dir.path(), TileEncoding::kProbability8);
    sc.layers[0].max_tiles = 12;  // the resident neighbourhood (3 x 3) fits, the drive not
    PosixFileOps files;
    grid::SemanticGrid g(grid_spec());
    sc.buffers = GlobalMap::buffers_needed(grid_spec(), sc, mc.margin_m, mc.max_requests_per_cycle);
    TileStore store(sc, files);
    GlobalMap map(mc, store, g);
    map.set_map_from_local(0.0, 0.0, 0.0, true);
    store.start();
    map.set_datum(kDatum);
    core::TimeUs now = 0;
    // A 120 m drive marking a band of cells: 2 x 19 tiles of 6.4 m along the way.
    for (double x = 0.0; x < 120.0; x += 0.2) {
      g.recenter(x, 0.0);
      const std::int64_t i = static_cast<std::int64_t>(std::floor(x / 0.1));
      for (std::int64_t j = -5; j < 5; ++j) g.add_log_odds(0, i, j, 1500);
      now += 20'000;
      map.step(now);
      std::this_thread::sleep_for(std::chrono::microseconds(200));
    }
    map.finish(2'000'000);
    int files_on_disk = 0;
    for (const auto& e : std::filesystem::directory_iterator(dir.path() + "/tiles/obstacle/seen"))
      files_on_disk += e.path().extension() == ".tile" ? 1 : 0;
    EXPECT_LE(files_on_disk, 12) << "cache " << cache;
    EXPECT_GE(files_on_disk, 8) << "cache " << cache;
    if (cache) {
      EXPECT_GT(map.counters().cache_evictions.value(), 0u);
      EXPECT_EQ(map.counters().budget_refusals.value(), 0u);
    } else {
      EXPECT_GT(map.counters().budget_refusals.value(), 0u);
      EXPECT_EQ(map.counters().cache_evictions.value(), 0u);
    }
  }
}

// map <- odom rotated: cells are resampled (nearest) both ways, so two local cells can meet in
// one map cell and a painted cell's neighbour may win it. Most come back exactly.
TEST(GlobalMap, InARotatedFrameMostCellsComeBackExactly) {
  TempDir dir;
  Rig rig(dir.path(), TileEncoding::kLogOdds16, 3.3, -1.7, 0.3);
  const auto cells = paint(rig.grid);
  rig.drive(0.0, 40.0, 0.0);
  rig.drive(40.0, 0.0, 0.0);
  int exact = 0;
  for (const auto& [c, v] : cells) exact += rig.grid.log_odds(0, c.first, c.second) == v ? 1 : 0;
  const double share = static_cast<double>(exact) / static_cast<double>(cells.size());
  std::printf("rotated frame (0.3 rad): %.1f %% of %zu painted cells back exactly\n", 100.0 * share,
              cells.size());
  EXPECT_GT(share, 0.7);
  rig.map.finish(2'000'000);
}

}  // namespace
}  // namespace fg::io
