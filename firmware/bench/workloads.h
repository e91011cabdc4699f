// Deterministic measurement workloads of the benchmarks: grid configurations and the ISM patches
// of a 541-beam LiDAR scan, a 20 k-cell camera footprint, a full-window evidence pass and a
// capacity-sized patch, each also in the form the naive baselines take.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "bench/baselines.h"
#include "grid/ism_patch.h"
#include "grid/semantic_grid.h"

namespace fg::bench {

inline constexpr double kResolutionM = 0.2;
inline constexpr int kLogOddsLayers = 4;
inline constexpr int kEvidenceLayers = 1;
inline constexpr int kEvidenceLayer = kLogOddsLayers;  ///< index of the evidence layer
inline constexpr int kLidarBeams = 541;
inline constexpr std::uint32_t kCameraCells = 20000;

/// The benchmark window: `side` x `side` at 0.2 m, 4 log-odds layers + 1 evidence layer.
grid::GridSpec bench_spec(std::int32_t side);

/// A log-odds patch and its naive twin (same cells, same probabilities, same order).
struct LogOddsWorkload {
  std::unique_ptr<grid::IsmPatch> patch;
  std::vector<NaiveEntry> naive;
};

/// 541 beams over 270 deg from the window centre, ranges 3 .. 19 m; each beam splats a 5 x 5
/// Gaussian (sigma 0.2 m, peak `hit ? 0.9 : 0.1`) around its end point, so neighbouring beams
/// overlap heavily (0.5 deg apart is 0.03 .. 0.17 m at those ranges, cells are 0.2 m).
LogOddsWorkload lidar_workload(int layer, bool hit);

/// A camera footprint (inverse perspective mapping) of exactly 20,000 distinct cells: a
/// trapezoid ahead of the window centre, probabilities 0.1 .. 0.9 (`invert` mirrors them).
LogOddsWorkload camera_workload(int layer, bool invert);

/// `count` distinct cells of a `side` window in a shuffled order (cache-hostile), probabilities
/// 0.1 .. 0.9: the bound of one fuse call when count = IsmPatch::kMaxCells.
LogOddsWorkload scattered_workload(int layer, std::int32_t side, std::uint32_t count, bool invert);

/// Evidence patches covering every cell of a `side` window in raster order, at most
/// IsmPatch::kMaxCells entries each (a 512^2 window takes 4), and their naive twin.
/// `seed` varies the masses: m(O), m(F) in 0 .. 0.6, m(O) + m(F) <= 0.9.
struct EvidenceWorkload {
  std::vector<std::unique_ptr<grid::IsmPatch>> patches;
  std::vector<NaiveEvidenceGrid::Entry> naive;
};
EvidenceWorkload evidence_workload(int layer, std::int32_t side, std::uint32_t seed);

}  // namespace fg::bench
