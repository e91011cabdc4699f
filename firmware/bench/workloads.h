// Deterministic measurement workloads of the benchmarks: grid configurations and the ISM patches
// of a 541-beam LiDAR scan, a 20 k-cell camera footprint, a full-window evidence pass and a
// capacity-sized patch, each also in the form the naive baselines take; and the scans, poses
// and ISM configurations of a LiDAR drive (lidar_bench.cc).
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "bench/baselines.h"
#include "grid/ism_patch.h"
#include "grid/semantic_grid.h"
#include "ism/lidar/lidar_downward.h"
#include "ism/lidar/lidar_planar.h"
#include "sensor/lidar_scan.h"

namespace fg::bench {

inline constexpr double kResolutionM = 0.2;
inline constexpr int kLogOddsLayers = 4;
inline constexpr int kEvidenceLayers = 1;
inline constexpr int kEvidenceLayer = kLogOddsLayers;  ///< index of the evidence layer
inline constexpr int kLidarBeams = 541;
inline constexpr std::uint32_t kCameraCells = 20000;

/// The benchmark window: `side` x `side` at 0.2 m, 4 log-odds layers + 1 evidence layer.
grid::GridSpec bench_spec(std::int32_t side);

/// The scroll benchmarks' full layer set: kMaxLayers = 8 layers, 7 log-odds + 1 evidence
/// (the evidence layer is the last one), `side` x `side` at 0.2 m.
inline constexpr int kScrollLogOddsLayers = 7;
inline constexpr int kScrollEvidenceLayers = 1;
grid::GridSpec scroll_spec(std::int32_t side);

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

/// The dense region of the dense-fusion benches: kDenseSide x kDenseSide = 65 536 distinct cells
/// (IsmPatch::kMaxRowCells), cells [-128, 128)^2 around the window origin: all of a 256 window,
/// the central quarter of a 512 window. Its rows start on a tile boundary.
inline constexpr std::int32_t kDenseSide = 256;
/// The dense region as kDenseSide per-cell rows (IsmPatch::add_row), probabilities 0.1 .. 0.9 per
/// cell (`invert` mirrors them), row j = -128 + r is patch row r; the naive twin lists the
/// same cells in the same order.
LogOddsWorkload dense_rows_workload(int layer, bool invert);
/// The dense region as kDenseSide constant spans (IsmPatch::add_span), one of kDenseSide cells
/// per row, one probability 0.1 .. 0.9 per span (`invert` mirrors them).
LogOddsWorkload dense_spans_workload(int layer, bool invert);

/// Evidence patches covering every cell of a `side` window in raster order, at most
/// IsmPatch::kMaxCells entries each (a 512^2 window takes 4), and their naive twin.
/// `seed` varies the masses: m(O), m(F) in 0 .. 0.6, m(O) + m(F) <= 0.9.
struct EvidenceWorkload {
  std::vector<std::unique_ptr<grid::IsmPatch>> patches;
  std::vector<NaiveEvidenceGrid::Entry> naive;
};
EvidenceWorkload evidence_workload(int layer, std::int32_t side, std::uint32_t seed);

// ---- LiDAR drive (lidar_bench.cc) ------------------------------------------------------------
// The downward scanner of the Fig. 3 experiment (hil_tests/test_fig3_lidar.py, the one daemon
// configuration that maps LiDAR): 541 beams over 90 deg, 1.5 m ahead of and 2 m above the
// reference point, pitched 30 deg down: the scan line lies ~5 m ahead, 8 m wide. The tractor
// drives north at 4 m/s over flat ground with crop rows running north (the simulator's
// FieldWorld: 0.75 m pitch, 0.3 m wide, 0.5 m tall), one scan every 8 cm (50 Hz). Seen at up
// to 45 deg off the vertical plane, the rows hide most of the 0.45 m gaps: 454 of the 541
// beams end on crop (ranges 3.0 .. 4.8 m).

inline constexpr int kLidarScanHz = 50;
inline constexpr double kLidarSpeedMps = 4.0;
/// Scans of one drive (16 m, inside both windows); the benches then reset the maps and restart.
inline constexpr std::uint32_t kLidarDriveScans = 200;
inline constexpr int kLidarGroundLayer = 1;  ///< of lidar_downward_spec()
inline constexpr int kLidarCropLayer = 2;
inline constexpr std::uint8_t kLidarGroundClass = 1;  ///< class bytes of the scans
inline constexpr std::uint8_t kLidarCropClass = 2;

/// The Fig. 3 daemon grid: 2 cm cells, 1024 x 1024 (20.5 m), layers processed, ground, crop.
grid::GridSpec lidar_downward_spec();
/// The planar ISM's grid: 5 cm cells, 1024 x 1024 (51 m), one layer. At 2 cm one scan
/// (~220 cells per ray) would overflow its 65 536-entry patch.
grid::GridSpec lidar_planar_spec();
/// The Fig. 3 ISM configuration with error model `model`: sigma_range 0.02 m, sigma_pitch
/// 0.02 rad, sigma_beam 0.005 rad, sigma_roll 0.01 rad, mount vibration 0.01 m, truncation 2
/// sigma, at most 121 cells per splat; class 1 (ground) and 2 (crop), P = 0.8, with the
/// complement written into the other layer.
ism::DownwardConfig lidar_downward_config(ism::ErrorModel model);
/// The same scanner through the planar ray model (p_free 0.4, p_occ 0.7).
ism::PlanarConfig lidar_planar_config();

struct LidarDrive {
  /// kLidarScanHz scans (one second of range noise, sigma 0.02 m), used in turn: the rows run
  /// along the drive, so the scans differ by their noise only.
  std::vector<sensor::LidarScan> scans;
  const sensor::LidarScan& scan(std::uint32_t k) const { return scans[k % scans.size()]; }
  /// Pose of scan k (k < kLidarDriveScans): x = 0, y = -12 m + 8 cm k, heading north, with the
  /// daemon's default pose uncertainty (sigma 0.05 m in x and y, 0.5 deg in yaw).
  pose::PoseEstimate pose(std::uint32_t k) const;
};
/// Built on first use (ray casting of every beam against the rows and the ground).
const LidarDrive& lidar_drive();

}  // namespace fg::bench
