// fg_bench: the grid engine's and the LiDAR ISMs' (lidar_bench.cc) figures beside naive
// baselines, in one process.
//
//   fg_bench [--memory] [Google Benchmark flags]
//   fg_bench --kernel=NAME [--iterations=N] | --check
//
// Prints the memory footprint table, the agreement of each baseline with fieldgrid (so the
// baselines provably compute the same thing), the Google Benchmark run, then a ratio table
// (median CPU time of fieldgrid vs the baseline), the same against MRPT where it was built in
// (mrpt_bench.cc) and the cycle cost of the benchmarks that map sensor scans. `--memory` prints
// the memory table only. The run fails (exit 1) if the MRPT peer's start-up check fails or the
// dense run path differs from the entry path (kernel_runs.h, check_dense_runs). `--kernel` runs
// one kernel N times and nothing else, for instruction counts (tools/insn_count.sh); `--check`
// runs check_dense_runs only.
// Defaults unless given: --benchmark_repetitions=10 --benchmark_min_time=0.1
// --benchmark_enable_random_interleaving=true (repetitions of fieldgrid and its baseline are
// interleaved, so slow drift of a shared machine hits both)
// --benchmark_display_aggregates_only=true.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "bench/baselines.h"
#include "bench/kernel_runs.h"
#include "bench/lidar_bench.h"
#include "bench/mrpt_bench.h"
#include "bench/summary_bench.h"
#include "bench/ultrasonic_bench.h"
#include "bench/workloads.h"
#include "grid/coverage_map.h"
#include "grid/coverage_prior.h"
#include "grid/semantic_grid.h"
#include "ism/implement/implement_footprint.h"

namespace fg::bench {
namespace {

using grid::FuseResult;
using grid::IsmPatch;
using grid::SemanticGrid;

constexpr std::int32_t kSides[] = {256, 512};
constexpr double kCyclePeriodMs = 10.0;  ///< the daemon's default cycle.period_ms
constexpr std::uint32_t kEvidenceSeedPrior = 1, kEvidenceSeedMeasure = 2;

// ---- memory footprint --------------------------------------------------------------------

double kib(double bytes) { return bytes / 1024.0; }

void print_memory_table() {
  std::printf("\n== Memory footprint (bytes allocated once at start-up) ==\n\n");
  std::printf(
      "| window | cells | log-odds layer | evidence layer | patch scratch | tile flags/layer |"
      " grid_bytes (heap) | sizeof(SemanticGrid) | total static |\n");
  std::printf("|---|---:|---:|---:|---:|---:|---:|---:|---:|\n");
  for (std::int32_t side : {256, 512, 1024}) {
    const grid::GridSpec spec = bench_spec(side);
    const double cells = static_cast<double>(side) * side;
    const double lo = cells * grid::bytes_per_cell(grid::LayerKind::kLogOdds);
    const double ev = cells * grid::bytes_per_cell(grid::LayerKind::kEvidence);
    const double scratch = cells * sizeof(std::uint32_t);
    const double tiles = std::pow(2.0 * side / grid::kTileSide, 2.0);
    const double heap = static_cast<double>(grid::grid_bytes(spec));
    const double run_row = static_cast<double>(side) * sizeof(std::int16_t);  // priors of a run
    const double check =
        kLogOddsLayers * (lo + tiles) + kEvidenceLayers * (ev + tiles) + scratch + run_row;
    const double total = heap + sizeof(SemanticGrid);
    std::printf(
        "| %dx%d, 4 LO + 1 EV | %.0f | %.0f KiB | %.0f KiB | %.0f KiB | %.0f KiB | %.1f KiB%s |"
        " %zu B | %.2f MiB (%.0f %% of the %zu MiB budget) |\n",
        side, side, cells, kib(lo), kib(ev), kib(scratch), kib(tiles), kib(heap),
        heap == check ? "" : " (!= sum of parts)", sizeof(SemanticGrid), total / (1024.0 * 1024.0),
        100.0 * heap / grid::kGridBudgetBytes, grid::kGridBudgetBytes >> 20);
  }
  std::printf(
      "\nPer cell: log-odds %zu B, evidence %zu B (m(O), m(F), k), patch scratch %zu B; "
      "tile flags 1 B per %dx%d tile over a 2x-side tile ring.\n",
      grid::bytes_per_cell(grid::LayerKind::kLogOdds),
      grid::bytes_per_cell(grid::LayerKind::kEvidence), sizeof(std::uint32_t), grid::kTileSide,
      grid::kTileSide);
  std::printf("sizeof(IsmPatch) = %zu B (%.0f KiB: %u entries x %zu B), one per ISM.\n",
              sizeof(IsmPatch), kib(sizeof(IsmPatch)), IsmPatch::kMaxCells,
              sizeof(IsmPatch::Entry));
  std::printf("sizeof(ImplementFootprint) = %zu B + its heap IsmPatch %zu B.\n",
              sizeof(ism::ImplementFootprint), sizeof(IsmPatch));

  std::printf("\n| global map | resolution | cells | bytes | fits kMaxCells (%lld = 16 Mi) |\n",
              static_cast<long long>(grid::CoverageMap::kMaxCells));
  std::printf("|---|---:|---:|---:|---|\n");
  for (double ha : {100.0, 200.0}) {
    for (double res : {0.25, 0.5}) {
      const double cells = std::ceil(ha * 1e4 / (res * res));
      std::printf("| %.0f ha | %.2f m | %.0f | %.1f MiB + sizeof(CoverageMap) %zu B | %s |\n", ha,
                  res, cells, cells / (1024.0 * 1024.0), sizeof(grid::CoverageMap),
                  cells <= static_cast<double>(grid::CoverageMap::kMaxCells) ? "yes" : "NO");
    }
  }
  std::printf("| default 4096 x 4096 | 0.25 m | %lld | 16.0 MiB | yes (%.1f ha) |\n",
              4096ll * 4096ll, 4096.0 * 4096.0 * 0.0625 / 1e4);
}

// ---- baseline agreement (correctness of the comparison) ----------------------------------

/// False if the dense run path differs from the entry path (check_dense_runs): fails the run.
bool print_agreement() {
  std::printf("\n== Baseline agreement (one application each, 256x256) ==\n");
  {
    SemanticGrid g(bench_spec(256));
    const LogOddsWorkload w = lidar_workload(0, true);
    const FuseResult r = g.fuse(*w.patch);
    std::printf(
        "lidar patch: %u beams, %u entries, %u distinct cells fused (%u duplicates the "
        "baseline applies as extra updates)\n",
        static_cast<unsigned>(kLidarBeams), w.patch->size(), r.applied, r.duplicates);
  }
  {
    // Camera patch: distinct cells, so the update marker changes nothing and both must agree.
    SemanticGrid g(bench_spec(256));
    const LogOddsWorkload w = camera_workload(0, false);
    NaiveLogOddsGrid n(256, g.window_i0(), g.window_j0(), 0.12f, 0.97f);
    g.fuse(*w.patch);
    n.update(w.naive.data(), w.naive.size());
    double worst = 0.0;
    for (const NaiveEntry& e : w.naive) {
      worst = std::max(
          worst, std::fabs(g.log_odds(0, e.i, e.j) / grid::kLogOddsScale - n.log_odds(e.i, e.j)));
    }
    std::printf(
        "camera patch: max |log-odds fieldgrid - float baseline| = %.5f (quantum 1/1024 = %.5f)\n",
        worst, 1.0 / grid::kLogOddsScale);
  }
  {
    SemanticGrid g(bench_spec(256));
    NaiveEvidenceGrid n(256, g.window_i0(), g.window_j0());
    for (std::uint32_t seed : {kEvidenceSeedPrior, kEvidenceSeedMeasure}) {
      const EvidenceWorkload w = evidence_workload(kEvidenceLayer, 256, seed);
      for (const auto& p : w.patches) g.fuse(*p);
      n.combine(w.naive.data(), w.naive.size());
    }
    double worst = 0.0, worst_k = 0.0;
    for (std::int64_t j = g.window_j0(); j < g.window_j0() + 256; ++j) {
      for (std::int64_t i = g.window_i0(); i < g.window_i0() + 256; ++i) {
        const grid::EvidenceCell& c = g.evidence(kEvidenceLayer, i, j);
        const auto& d = n.cell(i, j);
        worst =
            std::max({worst, std::fabs(c.m.o / 65535.0 - d[0]), std::fabs(c.m.f / 65535.0 - d[1])});
        worst_k = std::max(worst_k, std::fabs(c.k / 65535.0 - d[2]));
      }
    }
    std::printf(
        "Dempster, 2 passes: max |mass fieldgrid - double baseline| = %.2e, conflict %.2e "
        "(quantum 1/65535 = %.2e)\n",
        worst, worst_k, 1.0 / 65535.0);
  }
  {
    // Scrolling: after the same moves, fieldgrid, the copy-clear-copy baseline and a shift done
    // by hand hold the same values at the same cells.
    SemanticGrid g(bench_spec(256));
    CopyClearCopyWindow c(256, kLogOddsLayers, kEvidenceLayers);
    const LogOddsWorkload w = camera_workload(0, false);
    g.fuse(*w.patch);
    std::int64_t i0 = g.window_i0(), j0 = g.window_j0();
    std::vector<std::int16_t> expect(256 * 256);
    for (std::int64_t j = 0; j < 256; ++j) {
      for (std::int64_t i = 0; i < 256; ++i)
        expect[static_cast<std::size_t>(j * 256 + i)] = g.log_odds(0, i0 + i, j0 + j);
    }
    std::copy(expect.begin(), expect.end(), c.log_odds_layer(0));
    const std::int64_t moves[][2] = {{0, 10}, {0, -3}, {0, 1}, {7, -20}};
    for (const auto& m : moves) {
      i0 += m[0];
      j0 += m[1];
      g.recenter((static_cast<double>(i0 + 128) + 0.5) * kResolutionM,
                 (static_cast<double>(j0 + 128) + 0.5) * kResolutionM);
      c.update_origin(i0, j0);
      std::vector<std::int16_t> next(256 * 256, 0);
      for (std::int64_t j = 0; j < 256; ++j) {
        for (std::int64_t i = 0; i < 256; ++i) {
          const std::int64_t oi = i + m[0], oj = j + m[1];
          if (oi >= 0 && oj >= 0 && oi < 256 && oj < 256) {
            next[static_cast<std::size_t>(j * 256 + i)] =
                expect[static_cast<std::size_t>(oj * 256 + oi)];
          }
        }
      }
      expect.swap(next);
    }
    std::int64_t bad_fg = 0, bad_base = 0;
    for (std::int64_t j = 0; j < 256; ++j) {
      for (std::int64_t i = 0; i < 256; ++i) {
        const std::int16_t e = expect[static_cast<std::size_t>(j * 256 + i)];
        bad_fg += g.log_odds(0, i0 + i, j0 + j) != e;
        bad_base += c.log_odds_data(0)[j * 256 + i] != e;
      }
    }
    std::printf(
        "scroll, 4 moves: cells differing from a shifted copy: fieldgrid %lld, baseline %lld\n",
        static_cast<long long>(bad_fg), static_cast<long long>(bad_base));
  }
  // Dense fusion: fuse() of the dense rows / spans and the limit loop give the same cells, and
  // the grid's incremental area counts match a recount.
  for (const bool spans : {false, true}) {
    for (std::int32_t side : kSides) {
      SemanticGrid g(bench_spec(side));
      const Clamps c = layer_clamps(g.spec(), 0);
      std::vector<std::int16_t> limit(static_cast<std::size_t>(kDenseSide) * kDenseSide, 0);
      const LogOddsWorkload w[2] = {
          spans ? dense_spans_workload(0, false) : dense_rows_workload(0, false),
          spans ? dense_spans_workload(0, true) : dense_rows_workload(0, true)};
      const std::vector<std::int16_t> inc[2] = {dense_increments(*w[0].patch),
                                                dense_increments(*w[1].patch)};
      std::uint32_t applied = 0;
      for (int k = 0; k < 5; ++k) {  // 0 1 0 0 1: some cells reach a clamp, others swing back
        const unsigned m = (k == 1 || k == 4) ? 1u : 0u;
        applied += g.fuse(*w[m].patch).applied;
        apply_limit(limit.data(), inc[m], spans, c);
      }
      std::int64_t differ = 0, occupied = 0, free = 0;
      for (std::int64_t j = g.window_j0(); j < g.window_j0() + side; ++j) {
        for (std::int64_t i = g.window_i0(); i < g.window_i0() + side; ++i) {
          const grid::CellState st = g.state(0, i, j);
          occupied += st == grid::CellState::kOccupied;
          free += st == grid::CellState::kFree;
          const std::int64_t li = i + kDenseSide / 2, lj = j + kDenseSide / 2;
          const bool in = li >= 0 && lj >= 0 && li < kDenseSide && lj < kDenseSide;
          const std::int16_t e = in ? limit[static_cast<std::size_t>(lj * kDenseSide + li)] : 0;
          differ += g.log_odds(0, i, j) != e;
        }
      }
      std::printf(
          "dense %s, %dx%d, 5 fusions: %u cells applied, cells differing from the limit loop "
          "%lld; area counts occupied %lld / recount %lld, free %lld / recount %lld\n",
          spans ? "spans" : "rows", side, side, applied, static_cast<long long>(differ),
          static_cast<long long>(g.occupied_cells(0)), static_cast<long long>(occupied),
          static_cast<long long>(g.free_cells(0)), static_cast<long long>(free));
    }
  }
  // The 8-layer scroll window: row and column shifts of the benches keep every layer's values
  // (a dense patch in layer 6) where a shifted copy has them, and report their entering cells.
  {
    constexpr std::int32_t side = 512;
    SemanticGrid g(scroll_spec(side));
    const LogOddsWorkload w = dense_rows_workload(kScrollLogOddsLayers - 1, false);
    g.fuse(*w.patch);
    const std::int64_t i0 = g.window_i0(), j0 = g.window_j0();
    auto value = [&](std::int64_t i, std::int64_t j) {
      const std::int64_t li = i + kDenseSide / 2, lj = j + kDenseSide / 2;
      if (li < 0 || lj < 0 || li >= kDenseSide || lj >= kDenseSide) return std::int16_t{0};
      const std::int16_t inc =
          w.patch->row_values()[static_cast<std::size_t>(lj * kDenseSide + li)];
      const Clamps c = layer_clamps(g.spec(), kScrollLogOddsLayers - 1);
      return std::min(std::max(inc, c.lo), c.hi);
    };
    const std::int64_t moves[][2] = {{0, 1}, {0, 10}, {0, 50}, {1, 0}, {10, 0}, {-11, -61}};
    std::int64_t di = 0, dj = 0, bad = 0;
    // The cells in every window so far: [ki0, ki1) x [kj0, kj1) kept their value.
    std::int64_t ki0 = i0, ki1 = i0 + side, kj0 = j0, kj1 = j0 + side;
    std::string entered;
    for (const auto& m : moves) {
      di += m[0];
      dj += m[1];
      ki0 = std::max(ki0, i0 + di);
      ki1 = std::min(ki1, i0 + di + side);
      kj0 = std::max(kj0, j0 + dj);
      kj1 = std::min(kj1, j0 + dj + side);
      const std::int64_t n = g.recenter((static_cast<double>(di) + 0.5) * kResolutionM,
                                        (static_cast<double>(dj) + 0.5) * kResolutionM);
      entered += " " + std::to_string(n);
      for (std::int64_t j = j0 + dj; j < j0 + dj + side; ++j) {
        for (std::int64_t i = i0 + di; i < i0 + di + side; ++i) {
          // Cells in every window so far keep their value; the others entered unknown.
          const bool kept = i >= ki0 && j >= kj0 && i < ki1 && j < kj1;
          bad += g.log_odds(kScrollLogOddsLayers - 1, i, j) != (kept ? value(i, j) : 0);
        }
      }
    }
    std::printf(
        "scroll, 8 layers (7 LO + 1 EV) 512x512, moves +1 row, +10, +50, +1 col, +10, back: "
        "entered%s cells; cells differing from a shifted copy %lld\n",
        entered.c_str(), static_cast<long long>(bad));
  }
  return check_dense_runs() == 0;
}

// ---- benchmarks --------------------------------------------------------------------------

using Workload = LogOddsWorkload (*)(int layer, std::int32_t side, bool flip);

LogOddsWorkload lidar(int layer, std::int32_t, bool flip) { return lidar_workload(layer, !flip); }
LogOddsWorkload camera(int layer, std::int32_t, bool flip) { return camera_workload(layer, flip); }
LogOddsWorkload full_patch(int layer, std::int32_t side, bool flip) {
  return scattered_workload(layer, side, IsmPatch::kMaxCells, flip);
}
LogOddsWorkload dense_rows(int layer, std::int32_t, bool flip) {
  return dense_rows_workload(layer, flip);
}
LogOddsWorkload dense_spans(int layer, std::int32_t, bool flip) {
  return dense_spans_workload(layer, flip);
}

// Log-odds fusion: even iterations fuse the measurement, odd ones its mirror (p -> 1 - p), so
// cells swing between states instead of resting at a clamp (the bookkeeping path is taken).
void fuse_fieldgrid(benchmark::State& st, std::int32_t side, Workload make, double beams) {
  SemanticGrid g(bench_spec(side));
  const LogOddsWorkload w[2] = {make(0, side, false), make(0, side, true)};
  unsigned k = 0;
  for (auto _ : st) {
    FuseResult r = g.fuse(*w[k & 1u].patch);
    benchmark::DoNotOptimize(r);
    benchmark::ClobberMemory();
    ++k;
  }
  // Items are cells: entries, and the cells of spans and rows.
  const auto entries = static_cast<std::int64_t>(w[0].patch->cell_count());
  st.SetItemsProcessed(st.iterations() * entries);
  if (beams > 0)
    st.counters["beams/s"] = benchmark::Counter(beams * static_cast<double>(st.iterations()),
                                                benchmark::Counter::kIsRate);
}

void fuse_baseline(benchmark::State& st, std::int32_t side, Workload make, double beams) {
  NaiveLogOddsGrid n(side, -side / 2, -side / 2, 0.12f, 0.97f);
  const LogOddsWorkload w[2] = {make(0, side, false), make(0, side, true)};
  unsigned k = 0;
  for (auto _ : st) {
    const auto& e = w[k & 1u].naive;
    n.update(e.data(), e.size());
    benchmark::DoNotOptimize(n.data());
    benchmark::ClobberMemory();
    ++k;
  }
  const auto entries = static_cast<std::int64_t>(w[0].naive.size());
  st.SetItemsProcessed(st.iterations() * entries);
  if (beams > 0)
    st.counters["beams/s"] = benchmark::Counter(beams * static_cast<double>(st.iterations()),
                                                benchmark::Counter::kIsRate);
}

// Full-window Dempster pass from a realistic state: each iteration restores the state left by
// one earlier pass (timer paused), then combines a pass covering every cell.
void dempster_fieldgrid(benchmark::State& st, std::int32_t side) {
  SemanticGrid g(bench_spec(side));
  const EvidenceWorkload prior = evidence_workload(kEvidenceLayer, side, kEvidenceSeedPrior);
  const EvidenceWorkload measure = evidence_workload(kEvidenceLayer, side, kEvidenceSeedMeasure);
  for (auto _ : st) {
    st.PauseTiming();
    g.reinitialize();
    for (const auto& p : prior.patches) g.fuse(*p);
    st.ResumeTiming();
    for (const auto& p : measure.patches) {
      FuseResult r = g.fuse(*p);
      benchmark::DoNotOptimize(r);
    }
    benchmark::ClobberMemory();
  }
  st.SetItemsProcessed(st.iterations() * side * side);
}

void dempster_baseline(benchmark::State& st, std::int32_t side) {
  NaiveEvidenceGrid n(side, -side / 2, -side / 2);
  const EvidenceWorkload prior = evidence_workload(kEvidenceLayer, side, kEvidenceSeedPrior);
  const EvidenceWorkload measure = evidence_workload(kEvidenceLayer, side, kEvidenceSeedMeasure);
  n.combine(prior.naive.data(), prior.naive.size());
  const std::vector<NaiveEvidenceGrid::Cell> state = n.cells();
  for (auto _ : st) {
    st.PauseTiming();
    n.cells() = state;
    st.ResumeTiming();
    n.combine(measure.naive.data(), measure.naive.size());
    benchmark::DoNotOptimize(n.cells().data());
    benchmark::ClobberMemory();
  }
  st.SetItemsProcessed(st.iterations() * side * side);
}

// The combination arithmetic alone, without the grid around it: fieldgrid's integer rule
// (grid::combine_into, two 64-bit divisions per cell) vs the double rule, over flat arrays of
// `cells` cells. Separates the cost of the rule from the cost of fuse's bookkeeping.
void combine_kernel_fieldgrid(benchmark::State& st, std::int32_t side) {
  const EvidenceWorkload prior = evidence_workload(kEvidenceLayer, side, kEvidenceSeedPrior);
  const EvidenceWorkload measure = evidence_workload(kEvidenceLayer, side, kEvidenceSeedMeasure);
  std::vector<grid::EvidenceCell> start(prior.naive.size()), cells;
  std::vector<grid::Mass> b(measure.naive.size());
  for (std::size_t k = 0; k < start.size(); ++k) {
    const IsmPatch& p = *prior.patches[k / IsmPatch::kMaxCells];
    const auto& e = p[static_cast<std::uint32_t>(k % IsmPatch::kMaxCells)];
    grid::combine_into(start[k], grid::Mass{e.a, e.b});
    const auto& m = (*measure.patches[k / IsmPatch::kMaxCells])[static_cast<std::uint32_t>(
        k % IsmPatch::kMaxCells)];
    b[k] = grid::Mass{m.a, m.b};
  }
  for (auto _ : st) {
    st.PauseTiming();
    cells = start;
    st.ResumeTiming();
    for (std::size_t k = 0; k < cells.size(); ++k) grid::combine_into(cells[k], b[k]);
    benchmark::DoNotOptimize(cells.data());
    benchmark::ClobberMemory();
  }
  st.SetItemsProcessed(st.iterations() * side * side);
}

// Scrolling by `rows` cells in y, alternating direction so every iteration really moves.
void scroll_fieldgrid(benchmark::State& st, std::int32_t side, std::int64_t rows, bool with_prior) {
  SemanticGrid g(bench_spec(side));
  std::unique_ptr<grid::CoverageMap> map;
  std::unique_ptr<grid::CoveragePrior> prior;
  if (with_prior) {  // the production shape: the processed layer is linked to the global map
    map = std::make_unique<grid::CoverageMap>(grid::CoverageMap::Config{});
    for (std::int64_t j = -400; j < 400; ++j) {
      for (std::int64_t i = 2000; i < 2048; ++i) map->add_pass(i, j + 2048);
    }
    prior = std::make_unique<grid::CoveragePrior>(*map, g.lattice(), grid::to_log_odds(0.9));
    g.set_prior(1, prior.get());
    g.reinitialize();
  }
  const double x = 0.5 * kResolutionM;
  const double y[2] = {(static_cast<double>(rows) + 0.5) * kResolutionM, 0.5 * kResolutionM};
  unsigned k = 0;
  std::int64_t entered = 0;
  for (auto _ : st) {
    entered += g.recenter(x, y[k & 1u]);
    benchmark::ClobberMemory();
    ++k;
  }
  benchmark::DoNotOptimize(entered);
  st.SetItemsProcessed(entered);
}

void scroll_baseline(benchmark::State& st, std::int32_t side, std::int64_t rows) {
  CopyClearCopyWindow c(side, kLogOddsLayers, kEvidenceLayers);
  const std::int64_t i0 = -side / 2, j0[2] = {-side / 2 + rows, -side / 2};
  unsigned k = 0;
  for (auto _ : st) {
    c.update_origin(i0, j0[k & 1u]);
    benchmark::DoNotOptimize(c.log_odds_data(0));
    benchmark::ClobberMemory();
    ++k;
  }
  st.SetItemsProcessed(st.iterations() * rows * side);
}

// Dense fusion's limit: the limit loop on the increments of the same patches, mirrored on odd
// iterations like fuse_fieldgrid.
void fuse_limit(benchmark::State& st, std::int32_t side, Workload make, bool spans) {
  const Clamps c = layer_clamps(bench_spec(side), 0);
  std::vector<std::int16_t> cells(static_cast<std::size_t>(kDenseSide) * kDenseSide, 0);
  const std::vector<std::int16_t> inc[2] = {dense_increments(*make(0, side, false).patch),
                                            dense_increments(*make(0, side, true).patch)};
  unsigned k = 0;
  for (auto _ : st) {
    apply_limit(cells.data(), inc[k & 1u], spans, c);
    benchmark::DoNotOptimize(cells.data());
    benchmark::ClobberMemory();
    ++k;
  }
  st.SetItemsProcessed(st.iterations() * kDenseSide * kDenseSide);
}

// Scrolling the 8-layer window (scroll_spec: 7 log-odds + 1 evidence layer, no priors) by
// `rows` rows in y or `cols` columns in x, alternating direction so every iteration moves.
void scroll8_fieldgrid(benchmark::State& st, std::int32_t side, std::int64_t rows,
                       std::int64_t cols) {
  SemanticGrid g(scroll_spec(side));
  const double x[2] = {(static_cast<double>(cols) + 0.5) * kResolutionM, 0.5 * kResolutionM};
  const double y[2] = {(static_cast<double>(rows) + 0.5) * kResolutionM, 0.5 * kResolutionM};
  unsigned k = 0;
  std::int64_t entered = 0;
  for (auto _ : st) {
    entered += g.recenter(x[k & 1u], y[k & 1u]);
    benchmark::ClobberMemory();
    ++k;
  }
  benchmark::DoNotOptimize(entered);
  st.SetItemsProcessed(entered);
  st.counters["entering"] =
      static_cast<double>(entered) /
      static_cast<double>(std::max<benchmark::IterationCount>(1, st.iterations()));
}

// (a) A copying grid: one copy of all 8 layers' cells per scroll, whatever the shift.
void scroll8_full_copy(benchmark::State& st, std::int32_t side, std::int64_t rows,
                       std::int64_t cols) {
  FullCopyWindow c(side, kScrollLogOddsLayers, kScrollEvidenceLayers);
  for (auto _ : st) {
    c.copy();
    benchmark::DoNotOptimize(c.data());
    benchmark::ClobberMemory();
  }
  st.SetItemsProcessed(st.iterations() * (rows + cols) * side);
  st.counters["entering"] = static_cast<double>((rows + cols) * side);
}

// (b) costmap_2d's copy-clear-copy on the same 8 layers.
void scroll8_copy_clear_copy(benchmark::State& st, std::int32_t side, std::int64_t rows,
                             std::int64_t cols) {
  CopyClearCopyWindow c(side, kScrollLogOddsLayers, kScrollEvidenceLayers);
  const std::int64_t i0[2] = {-side / 2 + cols, -side / 2}, j0[2] = {-side / 2 + rows, -side / 2};
  unsigned k = 0;
  for (auto _ : st) {
    c.update_origin(i0[k & 1u], j0[k & 1u]);
    benchmark::DoNotOptimize(c.log_odds_data(0));
    benchmark::ClobberMemory();
    ++k;
  }
  st.SetItemsProcessed(st.iterations() * (rows + cols) * side);
  st.counters["entering"] = static_cast<double>((rows + cols) * side);
}

void register_all() {
  auto reg = [](const std::string& name, auto fn) {
    benchmark::RegisterBenchmark(name.c_str(), fn)->Unit(benchmark::kMicrosecond);
  };
  for (std::int32_t side : kSides) {
    const std::string s = "/" + std::to_string(side);
    reg("fuse_lidar541" + s + "/fieldgrid",
        [side](benchmark::State& st) { fuse_fieldgrid(st, side, lidar, kLidarBeams); });
    reg("fuse_lidar541" + s + "/baseline",
        [side](benchmark::State& st) { fuse_baseline(st, side, lidar, kLidarBeams); });
    reg("fuse_camera20k" + s + "/fieldgrid",
        [side](benchmark::State& st) { fuse_fieldgrid(st, side, camera, 0); });
    reg("fuse_camera20k" + s + "/baseline",
        [side](benchmark::State& st) { fuse_baseline(st, side, camera, 0); });
    reg("fuse_full65536" + s + "/fieldgrid",
        [side](benchmark::State& st) { fuse_fieldgrid(st, side, full_patch, 0); });
    reg("fuse_full65536" + s + "/baseline",
        [side](benchmark::State& st) { fuse_baseline(st, side, full_patch, 0); });
    // Dense fusion: 65 536 distinct cells as per-cell rows and as constant spans, beside the
    // float baseline and the limit loop.
    reg("fuse_dense_rows65536" + s + "/fieldgrid",
        [side](benchmark::State& st) { fuse_fieldgrid(st, side, dense_rows, 0); });
    reg("fuse_dense_rows65536" + s + "/baseline",
        [side](benchmark::State& st) { fuse_baseline(st, side, dense_rows, 0); });
    reg("fuse_dense_rows65536" + s + "/limit",
        [side](benchmark::State& st) { fuse_limit(st, side, dense_rows, false); });
    reg("fuse_dense_spans65536" + s + "/fieldgrid",
        [side](benchmark::State& st) { fuse_fieldgrid(st, side, dense_spans, 0); });
    reg("fuse_dense_spans65536" + s + "/baseline",
        [side](benchmark::State& st) { fuse_baseline(st, side, dense_spans, 0); });
    reg("fuse_dense_spans65536" + s + "/limit",
        [side](benchmark::State& st) { fuse_limit(st, side, dense_spans, true); });
    reg("dempster_window" + s + "/fieldgrid",
        [side](benchmark::State& st) { dempster_fieldgrid(st, side); });
    reg("dempster_window" + s + "/baseline",
        [side](benchmark::State& st) { dempster_baseline(st, side); });
    // The same baseline, against the bare integer rule (no fuse bookkeeping).
    reg("dempster_rule_only" + s + "/fieldgrid",
        [side](benchmark::State& st) { combine_kernel_fieldgrid(st, side); });
    reg("dempster_rule_only" + s + "/baseline",
        [side](benchmark::State& st) { dempster_baseline(st, side); });
    for (std::int64_t rows : {1, 10}) {
      const std::string op = "scroll_" + std::to_string(rows) + "row" + s;
      reg(op + "/fieldgrid",
          [side, rows](benchmark::State& st) { scroll_fieldgrid(st, side, rows, false); });
      reg(op + "/fieldgrid_prior",
          [side, rows](benchmark::State& st) { scroll_fieldgrid(st, side, rows, true); });
      reg(op + "/baseline",
          [side, rows](benchmark::State& st) { scroll_baseline(st, side, rows); });
    }
    // 8 layers: rows at both sides, columns (strided entering runs) at 512.
    struct Shift {
      std::int64_t rows, cols;
    };
    std::vector<Shift> shifts = {{1, 0}, {10, 0}, {50, 0}};
    if (side == 512) shifts.insert(shifts.end(), {{0, 1}, {0, 10}});
    for (const Shift& sh : shifts) {
      const std::string op =
          "scroll8_" + std::to_string(sh.rows + sh.cols) + (sh.rows != 0 ? "row" : "col") + s;
      reg(op + "/fieldgrid",
          [side, sh](benchmark::State& st) { scroll8_fieldgrid(st, side, sh.rows, sh.cols); });
      reg(op + "/full_copy",
          [side, sh](benchmark::State& st) { scroll8_full_copy(st, side, sh.rows, sh.cols); });
      reg(op + "/copy_clear_copy", [side, sh](benchmark::State& st) {
        scroll8_copy_clear_copy(st, side, sh.rows, sh.cols);
      });
    }
  }
}

// ---- ratio table -------------------------------------------------------------------------

/// Console output as usual, plus the per-benchmark median / mean / stddev CPU time (ns).
class RatioReporter : public benchmark::ConsoleReporter {
 public:
  struct Figures {
    double median_ns = 0, mean_ns = 0, stddev_ns = 0, items_per_s = 0;
    double scan_s = 0, data_s = 0;  ///< CPU s per sensor scan / per s of sensor data, if mapped
    double entering = 0;            ///< scroll8 benches: cells entering per scroll
  };

  void ReportRuns(const std::vector<Run>& runs) override {
    ConsoleReporter::ReportRuns(runs);
    for (const Run& r : runs) {
      if (r.error_occurred) continue;
      Figures& f = figures_[r.run_name.function_name];
      const double ns = r.GetAdjustedCPUTime() * to_ns(r.time_unit);
      auto counter = [&r](const char* key) {
        const auto c = r.counters.find(key);
        return c == r.counters.end() ? 0.0 : c->second.value;
      };
      const bool single = r.run_type == Run::RT_Iteration && r.repetitions <= 1;
      if (single || r.aggregate_name == "median") {
        f.median_ns = ns;
        if (single) f.mean_ns = ns;
        f.items_per_s = counter("items_per_second");
        f.scan_s = counter("per_scan");
        f.data_s = counter("per_s_of_data");
        f.entering = counter("entering");
      } else if (r.aggregate_name == "mean") {
        f.mean_ns = ns;
      } else if (r.aggregate_name == "stddev") {
        f.stddev_ns = ns;
      }
    }
  }

  void print_ratios() const {
    std::printf("\n== fieldgrid vs baseline (median CPU time per operation, same process) ==\n\n");
    std::printf(
        "| operation | window | fieldgrid | baseline | baseline / fieldgrid | fieldgrid items/s | "
        "cv fieldgrid / baseline |\n");
    std::printf("|---|---|---:|---:|---:|---:|---:|\n");
    for (const auto& [name, f] : figures_) {
      const auto slash = name.rfind('/');
      const std::string key = name.substr(0, slash), variant = name.substr(slash + 1);
      if (variant == "baseline" || variant == "limit") continue;
      const auto b = figures_.find(key + "/baseline");
      if (b == figures_.end()) continue;
      const auto op_end = key.find('/');
      const std::string op =
          key.substr(0, op_end) + (variant == "fieldgrid" ? "" : " (" + variant + ")");
      const std::string side = key.substr(op_end + 1);
      std::printf("| %s | %sx%s | %s | %s | %.2fx | %s | %.1f %% / %.1f %% |\n", op.c_str(),
                  side.c_str(), side.c_str(), pretty(f.median_ns).c_str(),
                  pretty(b->second.median_ns).c_str(), b->second.median_ns / f.median_ns,
                  rate(f.items_per_s).c_str(), cv(f), cv(b->second));
    }
    std::printf("\nratio > 1: fieldgrid is faster; cv = stddev / mean over the repetitions.\n");
  }

  /// Dense fusion against its limit loop (`<op>/limit`): throughput and fieldgrid's share of it.
  void print_limits() const {
    bool header = false;
    for (const auto& [name, f] : figures_) {
      const auto slash = name.rfind('/');
      if (name.substr(slash + 1) != "limit") continue;
      const std::string key = name.substr(0, slash);
      const auto g = figures_.find(key + "/fieldgrid");
      if (g == figures_.end()) continue;
      if (!header) {
        std::printf("\n== Dense fusion vs the limit loop (median CPU time, same process) ==\n\n");
        std::printf(
            "| operation | window | fieldgrid | limit loop | fieldgrid Gcell/s | limit Gcell/s | "
            "fieldgrid %% of limit | cv fieldgrid / limit |\n");
        std::printf("|---|---|---:|---:|---:|---:|---:|---:|\n");
        header = true;
      }
      const auto op_end = key.find('/');
      const std::string side = key.substr(op_end + 1);
      std::printf("| %s | %sx%s | %s | %s | %.2f | %.2f | %.0f %% | %.1f %% / %.1f %% |\n",
                  key.substr(0, op_end).c_str(), side.c_str(), side.c_str(),
                  pretty(g->second.median_ns).c_str(), pretty(f.median_ns).c_str(),
                  g->second.items_per_s / 1e9, f.items_per_s / 1e9,
                  100.0 * f.median_ns / g->second.median_ns, cv(g->second), cv(f));
    }
    if (header)
      std::printf("\nlimit: int16 add + clamp over the same 65 536 cells, auto-vectorised.\n");
  }

  /// The 8-layer scroll benches against a full copy and copy-clear-copy.
  void print_scroll8() const {
    bool header = false;
    for (const auto& [name, f] : figures_) {
      const auto slash = name.rfind('/');
      if (name.compare(0, 8, "scroll8_") != 0 || name.substr(slash + 1) != "fieldgrid") continue;
      const std::string key = name.substr(0, slash);
      const auto fc = figures_.find(key + "/full_copy");
      const auto ccc = figures_.find(key + "/copy_clear_copy");
      if (fc == figures_.end() || ccc == figures_.end() || !(f.entering > 0)) continue;
      if (!header) {
        std::printf(
            "\n== Scrolling, 8 layers (7 log-odds + 1 evidence; median CPU time per scroll) "
            "==\n\n");
        std::printf(
            "| shift | window | fieldgrid | entering cells | ns / entering cell | ns / entering "
            "layer-cell | full copy | copy-clear-copy | full copy / scroll | "
            "copy-clear-copy / scroll | cv fieldgrid |\n");
        std::printf("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
        header = true;
      }
      const auto op_end = key.find('/');
      const std::string side = key.substr(op_end + 1);
      const double per_cell = f.median_ns / f.entering;
      auto ratio = [](double r) {
        char buf[32];
        std::snprintf(buf, sizeof buf, r >= 10.0 ? "%.0fx" : "%.1fx", r);
        return std::string(buf);
      };
      std::printf("| %s | %sx%s | %s | %.0f | %.2f | %.2f | %s | %s | %s | %s | %.1f %% |\n",
                  key.substr(8, op_end - 8).c_str(), side.c_str(), side.c_str(),
                  pretty(f.median_ns).c_str(), f.entering, per_cell, per_cell / 8.0,
                  pretty(fc->second.median_ns).c_str(), pretty(ccc->second.median_ns).c_str(),
                  ratio(fc->second.median_ns / f.median_ns).c_str(),
                  ratio(ccc->second.median_ns / f.median_ns).c_str(), cv(f));
    }
    if (header) std::printf("\nratio > 1: fieldgrid's scroll is cheaper.\n");
  }

  /// Benchmarks with an `<op>/mrpt` peer (mrpt_bench.cc): one scan per iteration, so the
  /// median CPU time is the time per scan and items are beams.
  void print_peers() const {
    bool header = false;
    for (const auto& [name, f] : figures_) {
      const auto slash = name.rfind('/');
      if (name.substr(slash + 1) != "fieldgrid") continue;
      const auto m = figures_.find(name.substr(0, slash) + "/mrpt");
      if (m == figures_.end()) continue;
      if (!header) {
        std::printf("\n== fieldgrid vs MRPT (median CPU time per scan, same process) ==\n\n");
        std::printf(
            "| operation | fieldgrid per scan | MRPT per scan | MRPT / fieldgrid | fieldgrid "
            "beams/s | MRPT beams/s | cv fieldgrid / MRPT |\n");
        std::printf("|---|---:|---:|---:|---:|---:|---:|\n");
        header = true;
      }
      std::printf("| %s | %s | %s | %.2fx | %s | %s | %.1f %% / %.1f %% |\n",
                  name.substr(0, slash).c_str(), pretty(f.median_ns).c_str(),
                  pretty(m->second.median_ns).c_str(), m->second.median_ns / f.median_ns,
                  rate(f.items_per_s).c_str(), rate(m->second.items_per_s).c_str(), cv(f),
                  cv(m->second));
    }
    if (header) std::printf("\nratio > 1: fieldgrid is faster.\n");
  }

  /// Benchmarks that map sensor scans: median CPU per scan against the cycle (the daemon fuses
  /// at most one scan per cycle) and per second of sensor data.
  void print_cycle() const {
    bool header = false;
    for (const auto& [name, f] : figures_) {
      if (!(f.scan_s > 0)) continue;
      if (!header) {
        std::printf("\n== Cycle cost (median CPU time) ==\n\n");
        std::printf("| benchmark | per scan | of a %.0f ms cycle | per second of sensor data |\n",
                    kCyclePeriodMs);
        std::printf("|---|---:|---:|---:|\n");
        header = true;
      }
      std::printf("| %s | %.2f ms | %.0f %% | %.0f ms |\n", name.c_str(), f.scan_s * 1e3,
                  100.0 * f.scan_s * 1e3 / kCyclePeriodMs, f.data_s * 1e3);
    }
  }

 private:
  static double to_ns(benchmark::TimeUnit u) {
    switch (u) {
      case benchmark::kNanosecond: return 1.0;
      case benchmark::kMicrosecond: return 1e3;
      case benchmark::kMillisecond: return 1e6;
      case benchmark::kSecond: return 1e9;
    }
    return 1.0;
  }
  static std::string rate(double per_s) {
    char buf[32];
    if (per_s >= 1e6)
      std::snprintf(buf, sizeof buf, "%.1f M/s", per_s / 1e6);
    else
      std::snprintf(buf, sizeof buf, "%.1f k/s", per_s / 1e3);
    return buf;
  }
  static double cv(const Figures& f) {
    return f.mean_ns > 0 ? 100.0 * f.stddev_ns / f.mean_ns : 0.0;
  }
  static std::string pretty(double ns) {
    char buf[32];
    if (ns >= 1e6)
      std::snprintf(buf, sizeof buf, "%.2f ms", ns / 1e6);
    else if (ns >= 1e3)
      std::snprintf(buf, sizeof buf, "%.1f us", ns / 1e3);
    else
      std::snprintf(buf, sizeof buf, "%.0f ns", ns);
    return buf;
  }
  std::map<std::string, Figures> figures_;
};

}  // namespace
}  // namespace fg::bench

int main(int argc, char** argv) {
  if (const int rc = fg::bench::kernel_main(argc, argv); rc >= 0) return rc;
  static std::string defaults[] = {"--benchmark_repetitions=10", "--benchmark_min_time=0.1",
                                   "--benchmark_enable_random_interleaving=true",
                                   "--benchmark_display_aggregates_only=true"};
  bool memory_only = false;
  std::vector<char*> args{argv[0]};
  for (std::string& d : defaults) {
    const std::string flag = d.substr(0, d.find('='));
    bool given = false;
    for (int a = 1; a < argc; ++a)
      given = given || std::strncmp(argv[a], flag.c_str(), flag.size()) == 0;
    if (!given) args.push_back(d.data());
  }
  for (int a = 1; a < argc; ++a) {
    if (std::strcmp(argv[a], "--memory") == 0) {
      memory_only = true;
    } else {
      args.push_back(argv[a]);
    }
  }
  fg::bench::print_memory_table();
  if (memory_only) return 0;
  const bool dense_runs_ok = fg::bench::print_agreement();
  fg::bench::print_lidar_agreement();
  fg::bench::print_ultrasonic_agreement();
  fg::bench::print_summary_agreement();
  if (!fg::bench::print_mrpt_agreement() || !dense_runs_ok) return 1;
  std::printf("\n");
  std::fflush(stdout);

  fg::bench::register_all();
  fg::bench::register_lidar();
  fg::bench::register_ultrasonic();
  fg::bench::register_summary();
  fg::bench::register_mrpt();
  int n = static_cast<int>(args.size());
  benchmark::Initialize(&n, args.data());
  if (benchmark::ReportUnrecognizedArguments(n, args.data())) return 1;
  fg::bench::RatioReporter reporter;
  benchmark::RunSpecifiedBenchmarks(&reporter);
  reporter.print_ratios();
  reporter.print_limits();
  reporter.print_scroll8();
  reporter.print_peers();
  reporter.print_cycle();
  benchmark::Shutdown();
  return 0;
}
