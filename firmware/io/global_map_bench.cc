// Figures of the global tile store (docs/maps.md, docs/performance.md), not pass/fail: bytes
// per tile and per hectare, the disk use of a 50 ha field, the cost of a cycle's step() against
// the grid's own recenter() in the same run (the baseline), and whether a machine at 20 m/s
// ever reaches a tile that is not loaded yet (late cells after the start), and a re-anchor's step
// against the grid's own jump.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <thread>
#include <vector>

#include "io/global_map.h"
#include "io/store_test_support.h"

namespace {

using Clock = std::chrono::steady_clock;
double us_since(Clock::time_point t) {
  return std::chrono::duration<double, std::micro>(Clock::now() - t).count();
}

}  // namespace

int main() {
  using namespace fg::io;
  std::printf("tile: %d x %d cells\n", kMapTileSide, kMapTileSide);
  for (const auto& [name, enc] : {std::pair{"probability8", TileEncoding::kProbability8},
                                  std::pair{"log_odds16", TileEncoding::kLogOdds16}}) {
    const double per_tile = static_cast<double>(tile_file_bytes(enc));
    const double tiles_per_ha = 1e4 / (kMapTileSide * 0.1 * kMapTileSide * 0.1);
    std::printf("%-13s %6.0f B/tile  %6.2f MB/ha at 0.1 m  %6.1f MB for 50 ha at 0.1 m\n", name,
                per_tile, per_tile * tiles_per_ha / 1e6, 50 * per_tile * tiles_per_ha / 1e6);
  }

  testing::TempDir dir;
  fg::grid::GridSpec g;
  g.resolution_m = 0.1;
  g.side_cells = 512;  // 51.2 m window
  g.layer_count = 1;
  g.layers[0].name = "obstacle";
  TileStore::Config sc;
  sc.state_dir = dir.path();
  sc.layer_count = 1;
  sc.layers[0] = {"obstacle", 0.1, TileEncoding::kProbability8, 16384};
  sc.poll_period_us = 10'000;
  GlobalMap::Config mc;
  mc.layer_count = 1;
  mc.layers[0] = {0, true, false};
  sc.buffers = GlobalMap::buffers_needed(g, sc, mc.margin_m, mc.max_requests_per_cycle);
  PosixFileOps files;
  fg::grid::SemanticGrid grid(g);
  TileStore store(sc, files);
  GlobalMap map(mc, store, grid);
  std::printf("window %d cells at %.1f m, margin %.0f m: %u tile buffers (%.1f MB)\n",
              g.side_cells, g.resolution_m, mc.margin_m, sc.buffers,
              sc.buffers * sizeof(TileBuffer) / 1e6);
  map.set_map_from_local(0.0, 0.0, 0.0, true);
  store.start();
  map.set_datum({52.0, 8.0, 80.0});
  fg::core::TimeUs now = 0;
  // 20 m/s at a 20 ms cycle: 0.4 m a cycle, paced in real time so the storage thread has the
  // time it would have on the machine. Out 400 m (writing) and back (loading what was written).
  std::vector<double> step_us, recenter_us;
  std::uint32_t late_after_start = 0;
  for (int k = 0; k <= 2000; ++k) {
    const double x = k <= 1000 ? k * 0.4 : (2000 - k) * 0.4;
    auto t0 = Clock::now();
    grid.recenter(x, 0.0);
    recenter_us.push_back(us_since(t0));
    const auto i = static_cast<std::int64_t>(x / 0.1);
    for (std::int64_t j = -200; j < 200; j += 2) grid.add_log_odds(0, i, j, 900);
    now += 20'000;
    if (k == 50) late_after_start = map.counters().late_cells.value();
    t0 = Clock::now();
    map.step(now);
    step_us.push_back(us_since(t0));
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  auto pct = [](std::vector<double> v, double p) {
    std::sort(v.begin(), v.end());
    return v[static_cast<std::size_t>(p * static_cast<double>(v.size() - 1))];
  };
  std::printf("step(): median %.1f us, p99 %.1f us, max %.1f us; recenter(): median %.1f us, "
              "max %.1f us (step / recenter median %.2f)\n",
              pct(step_us, 0.5), pct(step_us, 0.99), pct(step_us, 1.0), pct(recenter_us, 0.5),
              pct(recenter_us, 1.0), pct(step_us, 0.5) / std::max(pct(recenter_us, 0.5), 1e-3));
  const auto& c = map.counters();
  std::printf("20 m/s, 800 m: %u tiles written, %u loaded, late cells after the start %u, "
              "lost %u, buffer shortages %u\n",
              c.tiles_written.value(), c.tiles_loaded.value(),
              c.late_cells.value() - late_after_start, c.lost_cells.value(),
              c.buffer_shortages.value());
  // A re-anchor (map <- odom initialised again, 1 m away): the window leaves and enters again
  // in one step. Baseline: the grid's own jump (recenter() farther than its side), which
  // rewrites the window once too.
  const auto late_before = c.late_cells.value();
  map.set_map_from_local(1.0, 0.5, 0.0, true, 1);
  now += 20'000;
  auto t0 = Clock::now();
  map.step(now);
  const double reanchor_us = us_since(t0);
  int cycles = 0;
  for (; map.unfilled_cells(0) != 0 && cycles < 500; ++cycles) {
    now += 20'000;
    map.step(now);
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  const auto late_reanchor = c.late_cells.value() - late_before;
  t0 = Clock::now();
  grid.recenter(1000.0, 0.0);
  const double jump_us = us_since(t0);
  std::printf("re-anchor: step() %.0f us (grid jump %.0f us, ratio %.2f), %u cells late, all "
              "filled after %d cycles\n",
              reanchor_us, jump_us, reanchor_us / std::max(jump_us, 1e-3), late_reanchor, cycles);
  const bool ok = map.finish(5'000'000);
  std::printf("finish: %s\n", ok ? "every tile written" : "FAILED");
  return ok ? 0 : 1;
}
