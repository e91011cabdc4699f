// The kernels of the instruction-count tables (docs/performance.md, "Instruction counts"), the
// limit loop of dense fusion, and the check of the dense run path against the entry path.
// Shared by fg_bench (`--kernel`, x86-64 under callgrind) and kernel_count.cc (built by
// tools/insn_count.sh for aarch64, where Google Benchmark is not available, run under qemu).
#pragma once

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "bench/baselines.h"
#include "bench/workloads.h"
#include "grid/ism_patch.h"
#include "grid/semantic_grid.h"

namespace fg::bench {

// ---- the limit of dense fusion -------------------------------------------------------------
// int16 cells += int16 increments, clamped to the layer's bounds, over kDenseSide^2 = 65 536
// contiguous cells: a plain loop GCC auto-vectorises (SSE2, no -march: 8 lanes of paddw,
// pmaxsw, pminsw per vector; checked with -fopt-info-vec). No state accounting, tile flags,
// clipping or storage wrap: the memory/compute floor of the operation fuse() performs on a
// dense patch. The constant-span variant adds one value per row of kDenseSide cells.
__attribute__((noinline)) inline void limit_add_clamp(std::int16_t* __restrict cells,
                                                      const std::int16_t* __restrict inc,
                                                      std::uint32_t n, std::int16_t lo,
                                                      std::int16_t hi) {
  for (std::uint32_t k = 0; k < n; ++k) {
    const auto s = static_cast<std::int16_t>(cells[k] + inc[k]);
    cells[k] = std::min(std::max(s, lo), hi);
  }
}
__attribute__((noinline)) inline void limit_add_clamp_rows(std::int16_t* __restrict cells,
                                                           const std::int16_t* __restrict row_inc,
                                                           std::int16_t lo, std::int16_t hi) {
  constexpr auto n = static_cast<std::uint32_t>(kDenseSide);  // rows of n cells, no epilogue
  for (std::uint32_t r = 0; r < n; ++r) {
    const std::int16_t v = row_inc[r];
    std::int16_t* c = cells + static_cast<std::size_t>(r) * n;
    for (std::uint32_t k = 0; k < n; ++k) {
      const auto s = static_cast<std::int16_t>(c[k] + v);
      c[k] = std::min(std::max(s, lo), hi);
    }
  }
}

/// The increments a dense patch applies, in the limit loops' layouts: per cell (rows, patch
/// order = row-major over the region) or per row (spans).
inline std::vector<std::int16_t> dense_increments(const grid::IsmPatch& p) {
  std::vector<std::int16_t> inc;
  if (p.row_count() != 0) {
    inc.assign(p.row_values(), p.row_values() + p.cell_count());
  } else {
    for (std::uint32_t k = 0; k < p.span_count(); ++k)
      inc.push_back(grid::log_odds_table()[static_cast<grid::ProbU8>(p.span(k).a)]);
  }
  return inc;
}

struct Clamps {
  std::int16_t lo, hi;
};
inline Clamps layer_clamps(const grid::GridSpec& spec, int layer) {
  const grid::LayerSpec& ls = spec.layers[static_cast<std::size_t>(layer)];
  return {grid::to_log_odds(ls.clamp_min_p), grid::to_log_odds(ls.clamp_max_p)};
}

/// One application of a dense patch's increments by the limit loop.
inline void apply_limit(std::int16_t* cells, const std::vector<std::int16_t>& inc, bool spans,
                        Clamps c) {
  constexpr auto n = static_cast<std::uint32_t>(kDenseSide);
  if (spans) {
    limit_add_clamp_rows(cells, inc.data(), c.lo, c.hi);
  } else {
    limit_add_clamp(cells, inc.data(), n * n, c.lo, c.hi);
  }
}

// ---- the dense run path against the entry path ----------------------------------------------

/// The dense rows and spans fused as runs (the vector path, 8 tile rows at a time where it can)
/// and as the same cells in single entries (the per-cell reference path) on a 256 and a 512
/// window, 0 1 0 0 1 (1 = mirrored) after each of several moves that put the storage-row and
/// tile-ring wraps at other places in the runs. Returns the differences in cells, area counts,
/// changed tiles and fuse results, and prints one line.
inline std::int64_t check_dense_runs() {
  std::int64_t bad = 0, fused = 0;
  auto tiles = [](grid::SemanticGrid& g) {
    std::set<std::pair<std::int64_t, std::int64_t>> t;
    g.for_each_changed_tile(0, [&t](std::int64_t ti, std::int64_t tj, grid::CellState) {
      t.insert({ti, tj});
    });
    return t;
  };
  for (const bool spans : {false, true}) {
    const LogOddsWorkload w[2] = {
        spans ? dense_spans_workload(0, false) : dense_rows_workload(0, false),
        spans ? dense_spans_workload(0, true) : dense_rows_workload(0, true)};
    std::unique_ptr<grid::IsmPatch> twin[2];
    for (int m = 0; m < 2; ++m) {
      twin[m] = std::make_unique<grid::IsmPatch>();
      twin[m]->reset(0, /*distinct_cells=*/true);
      for (const NaiveEntry& e : w[m].naive)
        twin[m]->add(e.i, e.j, static_cast<grid::ProbU8>(e.p * 256.0f));
    }
    for (const std::int32_t side : {256, 512}) {
      grid::SemanticGrid runs(bench_spec(side)), cells(bench_spec(side));
      const std::int64_t moves[][2] = {{0, 0}, {3, 0}, {13, 5}, {100, -9}, {-77, 2}, {-31, 1}};
      std::int64_t di = 0, dj = 0;
      for (const auto& mv : moves) {
        di += mv[0];
        dj += mv[1];
        const double x = (static_cast<double>(di) + 0.5) * kResolutionM;
        const double y = (static_cast<double>(dj) + 0.5) * kResolutionM;
        bad += runs.recenter(x, y) != cells.recenter(x, y);
        bad += tiles(runs) != tiles(cells);
        for (const int m : {0, 1, 0, 0, 1}) {
          const grid::FuseResult a = runs.fuse(*w[m].patch), b = cells.fuse(*twin[m]);
          bad += a.applied != b.applied || a.outside != b.outside;
          bad += runs.occupied_cells(0) != cells.occupied_cells(0);
          bad += runs.free_cells(0) != cells.free_cells(0);
          bad += tiles(runs) != tiles(cells);
          fused += a.applied;
        }
        for (std::int64_t j = runs.window_j0(); j < runs.window_j0() + side; ++j) {
          for (std::int64_t i = runs.window_i0(); i < runs.window_i0() + side; ++i)
            bad += runs.log_odds(0, i, j) != cells.log_odds(0, i, j);
        }
      }
    }
  }
  std::printf(
      "dense rows and spans as runs vs the same cells as entries, 256x256 and 512x512, 6 moves x "
      "5 fusions (%lld cells): differences in cells, counts, changed tiles, results: %lld\n",
      static_cast<long long>(fused), static_cast<long long>(bad));
  return bad;
}

// ---- single kernels, a fixed number of times ------------------------------------------------

/// The kernels of the instruction-count tables: what one iteration of each does.
struct Kernel {
  const char* name;
  const char* what;
};
inline constexpr Kernel kKernels[] = {
    {"fuse_dense_rows/256", "fuse() of 256 per-cell rows (65 536 cells), 256x256 window"},
    {"fuse_dense_rows/512", "fuse() of 256 per-cell rows (65 536 cells), 512x512 window"},
    {"fuse_dense_spans/256", "fuse() of 256 constant spans (65 536 cells), 256x256 window"},
    {"fuse_dense_spans/512", "fuse() of 256 constant spans (65 536 cells), 512x512 window"},
    {"limit_rows", "the limit loop over the 65 536 cells, increments per cell"},
    {"limit_spans", "the limit loop over the 65 536 cells, increments per row"},
    {"scroll8_1row/512", "recenter() by 1 row, 8 layers 512x512 (512 cells enter)"},
    {"scroll8_10row/512", "recenter() by 10 rows, 8 layers 512x512 (5 120 cells enter)"},
    {"scroll8_50row/512", "recenter() by 50 rows, 8 layers 512x512 (25 600 cells enter)"},
    {"full_copy/512", "one copy of the 8 layers 512x512 (5 MiB)"},
};

/// Keeps the kernels' results live without an output whose cost depends on the values.
inline volatile std::uint64_t kernel_sink = 0;

/// Sets kernel `name` up, then runs `iterations` iterations of it (the fusions and scrolls
/// alternate like the benchmarks: mirrored patch, scroll back). Returns false for an unknown
/// name. The difference of two runs' instruction counts is the iterations' count exactly.
inline bool run_kernel(const std::string& name, long iterations) {
  const std::string op = name.substr(0, name.find('/'));
  const std::int32_t side =
      name.size() > 4 && name.compare(name.size() - 4, 4, "/256") == 0 ? 256 : 512;
  std::uint64_t sum = 0;
  if (op == "fuse_dense_rows" || op == "fuse_dense_spans") {
    const bool spans = op == "fuse_dense_spans";
    grid::SemanticGrid g(bench_spec(side));
    const LogOddsWorkload w[2] = {
        spans ? dense_spans_workload(0, false) : dense_rows_workload(0, false),
        spans ? dense_spans_workload(0, true) : dense_rows_workload(0, true)};
    for (long k = 0; k < iterations; ++k) sum += g.fuse(*w[k & 1].patch).applied;
  } else if (op == "limit_rows" || op == "limit_spans") {
    const bool spans = op == "limit_spans";
    const Clamps c = layer_clamps(bench_spec(side), 0);
    std::vector<std::int16_t> cells(static_cast<std::size_t>(kDenseSide) * kDenseSide, 0);
    const std::vector<std::int16_t> inc[2] = {
        dense_increments(
            *(spans ? dense_spans_workload(0, false) : dense_rows_workload(0, false)).patch),
        dense_increments(
            *(spans ? dense_spans_workload(0, true) : dense_rows_workload(0, true)).patch)};
    for (long k = 0; k < iterations; ++k) apply_limit(cells.data(), inc[k & 1], spans, c);
    sum = static_cast<std::uint16_t>(cells[12345]);
  } else if (op.compare(0, 8, "scroll8_") == 0) {
    const long rows = std::strtol(op.c_str() + 8, nullptr, 10);
    grid::SemanticGrid g(scroll_spec(side));
    const double y[2] = {(static_cast<double>(rows) + 0.5) * kResolutionM, 0.5 * kResolutionM};
    for (long k = 0; k < iterations; ++k)
      sum += static_cast<std::uint64_t>(g.recenter(0.5 * kResolutionM, y[k & 1]));
  } else if (op == "full_copy") {
    FullCopyWindow c(side, kScrollLogOddsLayers, kScrollEvidenceLayers);
    for (long k = 0; k < iterations; ++k) c.copy();
    sum = c.data()[c.bytes() / 2];
  } else {
    return false;
  }
  kernel_sink = sum;
  return true;
}

/// `--kernel=NAME [--iterations=N]` (N = 1 unless given): runs one kernel N times, prints
/// nothing, exits 0 (2 for an unknown name, with the list). `--check`: check_dense_runs(),
/// exit 1 on a difference. Returns -1 if argv has neither flag.
inline int kernel_main(int argc, char** argv) {
  const char* kernel = nullptr;
  long iterations = 1;
  bool check = false;
  for (int a = 1; a < argc; ++a) {
    if (std::strncmp(argv[a], "--kernel=", 9) == 0) kernel = argv[a] + 9;
    if (std::strncmp(argv[a], "--iterations=", 13) == 0)
      iterations = std::strtol(argv[a] + 13, nullptr, 10);
    check = check || std::strcmp(argv[a], "--check") == 0;
  }
  if (check) return check_dense_runs() == 0 ? 0 : 1;
  if (kernel == nullptr) return -1;
  if (run_kernel(kernel, iterations)) return 0;
  std::fprintf(stderr, "unknown kernel '%s'; kernels:\n", kernel);
  for (const Kernel& k : kKernels) std::fprintf(stderr, "  %-22s %s\n", k.name, k.what);
  return 2;
}

}  // namespace fg::bench
