// The tile view's part of fg_bench: what publishing the coverage map costs the cycle.
//
// tile_publish_500ms: 500 ms of driving (50 cycles) at 4 m/s with a 12 m implement on the
// default 4096 x 4096 map at 0.25 m: the passes, then the tile view's bounded update every cycle
// (dirty blocks only), against a baseline that finds the changed blocks by recomputing and
// comparing every block of the map once per 500 ms (what a tracker without dirty flags must do).
// tile_refresh_mark / tile_message_16k_build: the publisher's two heaviest cycles, over a map
// half covered: a full refresh marking every non-zero block, and one 16 KiB ETP message built.
#include <benchmark/benchmark.h>

#include <cstdio>
#include <memory>
#include <vector>

#include "bench/summary_bench.h"
#include "bus/fake_can_port.h"
#include "grid/coverage_map.h"
#include "grid/semantic_grid.h"
#include "j1939/transport.h"
#include "summary/publisher.h"
#include "summary/tile_view.h"

namespace fg::bench {
namespace {

constexpr std::int32_t kMapCells = 4096;
constexpr int kCoverageCells = 4;
constexpr int kCyclesPerPeriod = 50;
constexpr int kRowsPerPeriod = 8;    ///< 2 m at 0.25 m
constexpr int kImplementCells = 48;  ///< 12 m

grid::GridSpec local_spec() {
  grid::GridSpec s;
  s.side_cells = 256;
  s.layer_count = 1;
  s.layers[0].name = "processed";
  return s;
}

/// A machine driving north through the map, one 500 ms period per call.
struct Drive {
  std::int64_t row = 100;
  std::int64_t col = 1000;
  void period(grid::CoverageMap& map) {
    for (int r = 0; r < kRowsPerPeriod; ++r, ++row) {
      if (row >= kMapCells - 100) {
        row = 100;
        col += kImplementCells;
      }
      for (int c = 0; c < kImplementCells; ++c) map.add_pass(col + c, row);
    }
  }
};

/// Counts the listener's changes (fieldgrid) so both sides can be held against each other.
struct Changes : summary::BlockListener {
  std::size_t n = 0;
  void on_block_changed(std::uint8_t, std::int64_t, std::int64_t) override { ++n; }
};

/// The baseline: every block recomputed from the map and compared with the published copy.
struct NaiveView {
  const grid::CoverageMap& map;
  std::int32_t bw = kMapCells / kCoverageCells / summary::kBlockSide;
  std::vector<summary::BlockStates> published;
  explicit NaiveView(const grid::CoverageMap& m)
      : map(m), published(static_cast<std::size_t>(bw) * static_cast<std::size_t>(bw)) {}
  std::size_t scan() {
    std::size_t changed = 0;
    for (std::int64_t by = 0; by < bw; ++by) {
      for (std::int64_t bx = 0; bx < bw; ++bx) {
        summary::BlockStates b{};
        for (int v = 0; v < summary::kBlockSide; ++v) {
          for (int u = 0; u < summary::kBlockSide; ++u) {
            int n1 = 0, n2 = 0;
            for (int j = 0; j < kCoverageCells; ++j) {
              for (int i = 0; i < kCoverageCells; ++i) {
                const std::uint8_t p = map.passes((bx * 8 + u) * kCoverageCells + i,
                                                  (by * 8 + v) * kCoverageCells + j);
                n1 += p >= 1;
                n2 += p >= 2;
              }
            }
            const int k = v * 8 + u;
            b[static_cast<std::size_t>(k / 4)] =
                static_cast<std::uint8_t>(b[static_cast<std::size_t>(k / 4)] |
                                          (summary::coverage_state(n1, n2, 16) << (2 * (k % 4))));
          }
        }
        summary::BlockStates& old = published[static_cast<std::size_t>(by * bw + bx)];
        if (b != old) {
          old = b;
          ++changed;
        }
      }
    }
    return changed;
  }
};

void publish_fieldgrid(benchmark::State& st) {
  auto map =
      std::make_unique<grid::CoverageMap>(grid::CoverageMap::Config{0.25, kMapCells, kMapCells});
  auto local = std::make_unique<grid::SemanticGrid>(local_spec());
  summary::TileView view(*map, *local, kCoverageCells);
  map->set_change_sink(&view);
  Changes changes;
  view.set_listener(&changes);
  while (view.update(*local, -1, 1 << 20) > 0) {
  }
  Drive drive;
  for (auto _ : st) {
    drive.period(*map);
    for (int c = 0; c < kCyclesPerPeriod; ++c) view.update(*local, 0, 64);
  }
  st.counters["blocks_changed_per_period"] =
      benchmark::Counter(static_cast<double>(changes.n) / static_cast<double>(st.iterations()));
}

void publish_baseline(benchmark::State& st) {
  auto map =
      std::make_unique<grid::CoverageMap>(grid::CoverageMap::Config{0.25, kMapCells, kMapCells});
  NaiveView naive(*map);
  naive.scan();
  Drive drive;
  std::size_t changed = 0;
  for (auto _ : st) {
    drive.period(*map);
    changed += naive.scan();
  }
  st.counters["blocks_changed_per_period"] =
      benchmark::Counter(static_cast<double>(changed) / static_cast<double>(st.iterations()));
}

/// A half-covered map with its view published, a publisher with one subscriber and that
/// subscriber's transport on the other end of an in-memory bus.
struct Refresh {
  std::unique_ptr<grid::CoverageMap> map =
      std::make_unique<grid::CoverageMap>(grid::CoverageMap::Config{0.25, kMapCells, kMapCells});
  std::unique_ptr<grid::SemanticGrid> local = std::make_unique<grid::SemanticGrid>(local_spec());
  std::unique_ptr<summary::TileView> view;
  std::unique_ptr<summary::Publisher> publisher;
  std::unique_ptr<j1939::TransportProtocol> ecu = std::make_unique<j1939::TransportProtocol>(0x80);
  std::unique_ptr<j1939::TransportProtocol> gateway =
      std::make_unique<j1939::TransportProtocol>(0xA0);
  std::unique_ptr<bus::BasicFakeCanPort<64, 512>> ecu_port =
      std::make_unique<bus::BasicFakeCanPort<64, 512>>();
  std::unique_ptr<bus::BasicFakeCanPort<64, 512>> gw_port =
      std::make_unique<bus::BasicFakeCanPort<64, 512>>();
  core::TimeUs now = 1'000'000;
  Refresh() {
    view = std::make_unique<summary::TileView>(*map, *local, kCoverageCells);
    map->set_change_sink(view.get());
    for (std::int64_t j = 0; j < kMapCells / 2; ++j) {
      for (std::int64_t i = 0; i < kMapCells; i += 2) map->add_pass(i, j);
    }
    while (view->update(*local, 0, 1 << 20) > 0) {
    }
    summary::LayoutInfo layout;
    layout.coverage_width_cells = layout.coverage_height_cells = kMapCells;
    layout.local_side_cells = 256;
    layout.layer_count = 1;
    layout.layer_names[0] = "processed";
    publisher = std::make_unique<summary::Publisher>(*view, layout, summary::PublisherConfig{});
    publisher->subscribe(0xA0, 16384, summary::kAllLayers, true, now);
  }
  /// Runs both transports until the message in flight is delivered (10 ms steps).
  void deliver() {
    for (int k = 0; k < 2000 && ecu->active_tx_sessions() > 0; ++k) {
      now += 10'000;
      ecu->poll(now, *ecu_port);
      gateway->poll(now, *gw_port);
      while (ecu_port->sent_count() > 0 || gw_port->sent_count() > 0) {
        for (std::size_t i = 0; i < ecu_port->sent_count(); ++i)
          gateway->on_frame(ecu_port->sent(i), now, *gw_port);
        ecu_port->clear_sent();
        for (std::size_t i = 0; i < gw_port->sent_count(); ++i)
          ecu->on_frame(gw_port->sent(i), now, *ecu_port);
        gw_port->clear_sent();
      }
      while (gateway->front_message() != nullptr) gateway->pop_message();
    }
    publisher->poll(now, *ecu, false);  // follows the finished transfer
  }
};

void refresh_mark(benchmark::State& st) {
  Refresh r;
  for (auto _ : st) r.publisher->subscribe(0xA0, 16384, summary::kAllLayers, true, r.now);
  st.counters["blocks_marked"] =
      benchmark::Counter(static_cast<double>(r.publisher->pending_blocks()));
}

void message_build(benchmark::State& st) {
  Refresh r;
  r.publisher->poll(r.now, *r.ecu, true);  // the layout
  r.deliver();
  std::size_t built = 0;
  for (auto _ : st) {
    st.PauseTiming();
    if (r.publisher->pending_blocks() < 779)
      r.publisher->subscribe(0xA0, 16384, summary::kAllLayers, true, r.now);
    const std::size_t before = r.publisher->pending_blocks();
    st.ResumeTiming();
    r.publisher->poll(r.now, *r.ecu, true);  // builds up to 779 blocks (16 KiB), hands them to ETP
    st.PauseTiming();
    built += before - r.publisher->pending_blocks();
    r.deliver();
    st.ResumeTiming();
  }
  st.counters["blocks_per_message"] =
      benchmark::Counter(static_cast<double>(built) / static_cast<double>(st.iterations()));
}

}  // namespace

void print_summary_agreement() {
  auto map =
      std::make_unique<grid::CoverageMap>(grid::CoverageMap::Config{0.25, kMapCells, kMapCells});
  auto local = std::make_unique<grid::SemanticGrid>(local_spec());
  summary::TileView view(*map, *local, kCoverageCells);
  map->set_change_sink(&view);
  Changes changes;
  NaiveView naive(*map);
  while (view.update(*local, -1, 1 << 20) > 0) {
  }
  naive.scan();
  view.set_listener(&changes);
  Drive drive;
  std::size_t naive_changed = 0, differing = 0;
  for (int p = 0; p < 40; ++p) {
    drive.period(*map);
    for (int c = 0; c < kCyclesPerPeriod; ++c) view.update(*local, 0, 64);
    naive_changed += naive.scan();
  }
  for (std::int64_t by = 0; by < naive.bw; ++by) {
    for (std::int64_t bx = 0; bx < naive.bw; ++bx) {
      differing += view.block(summary::kCoverageLayer, bx, by) !=
                   naive.published[static_cast<std::size_t>(by * naive.bw + bx)];
    }
  }
  std::printf("\n== Tile view agreement (20 s of driving, 4096x4096 map) ==\n");
  std::printf(
      "changed blocks reported: fieldgrid %zu, baseline %zu; blocks differing at the end: %zu\n",
      changes.n, naive_changed, differing);
}

void register_summary() {
  benchmark::RegisterBenchmark("tile_publish_500ms/4096/fieldgrid", publish_fieldgrid)
      ->Unit(benchmark::kMicrosecond);
  benchmark::RegisterBenchmark("tile_publish_500ms/4096/baseline", publish_baseline)
      ->Unit(benchmark::kMicrosecond);
  benchmark::RegisterBenchmark("tile_refresh_mark/4096", refresh_mark)
      ->Unit(benchmark::kMicrosecond);
  benchmark::RegisterBenchmark("tile_message_16k_build/4096", message_build)
      ->Unit(benchmark::kMicrosecond);
}

}  // namespace fg::bench
