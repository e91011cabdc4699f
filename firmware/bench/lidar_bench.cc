// LiDAR ISMs through fusion beside naive baselines (docs/performance.md, "LiDAR ISMs"): beams
// per second of the downward ISM with the full (Eq. 4-5) and the simplified (Eq. 6) error
// model and of the planar ray ISM, each ISM + SemanticGrid::fuse, one scan per iteration along
// the drive of workloads.h; and the cycle cost, one second of sensor data (50 scans) per
// iteration. fieldgrid runs as the daemon does (LidarChannel::map): patches allocated once,
// reset, insert, fuse; nothing allocates per scan.
#include "bench/lidar_bench.h"

#include <benchmark/benchmark.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <memory>
#include <string>
#include <utility>

#include "bench/baselines.h"
#include "bench/workloads.h"
#include "ism/patch_set.h"
#include "sensor/lidar_scan.h"

namespace fg::bench {
namespace {

using grid::IsmPatch;
using grid::SemanticGrid;

constexpr std::uint32_t kAgreementScans = 20;  ///< 1.6 m of the drive: cells see several scans

/// fieldgrid's downward pipeline: one patch per mapped layer.
class DownwardPipeline {
 public:
  explicit DownwardPipeline(ism::ErrorModel model)
      : grid_(lidar_downward_spec()), ism_(lidar_downward_config(model)) {
    const ism::ClassTable& classes = ism_.config().classes;
    for (int k = 0; k < classes.count; ++k) {
      const auto layer =
          static_cast<std::size_t>(classes.entries[static_cast<std::size_t>(k)].layer);
      if (!patches_[layer]) patches_[layer] = std::make_unique<IsmPatch>();
      set_[layer] = patches_[layer].get();
    }
  }
  void map(const sensor::LidarScan& scan, const pose::PoseEstimate& pose) {
    map_beams(scan, pose, scan.beam_count);
  }
  /// The first `beams` beams of the scan (the resumable insert's begin, add_beams, finish).
  void map_beams(const sensor::LidarScan& scan, const pose::PoseEstimate& pose,
                 std::uint32_t beams) {
    for (std::size_t l = 0; l < set_.size(); ++l) {
      if (set_[l] != nullptr) set_[l]->reset(static_cast<std::uint8_t>(l));
    }
    ism_.begin(scan, pose, grid_, set_);
    ism_.add_beams(scan, 0, beams);
    ism_.finish();
    for (const IsmPatch* p : set_) {
      if (p != nullptr) grid_.fuse(*p);
    }
  }
  void reset() { grid_.reinitialize(); }
  const SemanticGrid& grid() const { return grid_; }
  const ism::DownwardLidarIsm& ism() const { return ism_; }
  const IsmPatch& patch(int layer) const { return *set_[static_cast<std::size_t>(layer)]; }

 private:
  SemanticGrid grid_;
  ism::DownwardLidarIsm ism_;
  std::array<std::unique_ptr<IsmPatch>, grid::kMaxLayers> patches_;
  ism::PatchSet set_{};
};

class NaiveDownwardPipeline {
 public:
  explicit NaiveDownwardPipeline(ism::ErrorModel model)
      : ism_(lidar_downward_config(model), lidar_downward_spec(), -512, -512) {}
  void map(const sensor::LidarScan& scan, const pose::PoseEstimate& pose) {
    ism_.insert(scan, pose);
  }
  void reset() { ism_.clear(); }
  NaiveDownwardIsm& ism() { return ism_; }

 private:
  NaiveDownwardIsm ism_;
};

class PlanarPipeline {
 public:
  PlanarPipeline()
      : grid_(lidar_planar_spec()),
        ism_(lidar_planar_config()),
        patch_(std::make_unique<IsmPatch>()) {
    ism_.reserve(*patch_);
  }
  void map(const sensor::LidarScan& scan, const pose::PoseEstimate& pose) {
    patch_->reset(static_cast<std::uint8_t>(ism_.config().layer), true);  // distinct cells
    ism_.insert(scan, pose, grid_, *patch_);
    grid_.fuse(*patch_);
  }
  void reset() { grid_.reinitialize(); }
  const SemanticGrid& grid() const { return grid_; }
  const IsmPatch& patch() const { return *patch_; }

 private:
  SemanticGrid grid_;
  ism::PlanarLidarIsm ism_;
  std::unique_ptr<IsmPatch> patch_;
};

class NaivePlanarPipeline {
 public:
  NaivePlanarPipeline() : ism_(lidar_planar_config(), lidar_planar_spec(), -512, -512) {}
  void map(const sensor::LidarScan& scan, const pose::PoseEstimate& pose) {
    ism_.insert(scan, pose);
  }
  void reset() { ism_.clear(); }
  const NaivePlanarIsm& ism() const { return ism_; }

 private:
  NaivePlanarIsm ism_;
};

// ---- agreement -------------------------------------------------------------------------------

/// Both fuse the same ProbU8 values: fieldgrid's table rounds each increment to 1/1024.
constexpr double kUpdateTolerance = 0.5 / grid::kLogOddsScale;

struct Difference {
  double max_abs = 0.0;
  long long cells = 0;    ///< cells either side wrote
  long long beyond = 0;   ///< |difference| above the tolerance
  long long fg_only = 0;  ///< of those: fieldgrid more certain of "free" (a cell it alone saw)
};

/// Over the window of `g`, with `updates` updates' worth of tolerance.
template <typename Naive>
Difference compare(const SemanticGrid& g, int layer, const Naive& n, std::uint32_t updates) {
  const double tolerance = updates * kUpdateTolerance;
  Difference d;
  for (std::int64_t j = g.window_j0(); j < g.window_j0() + g.side(); ++j) {
    for (std::int64_t i = g.window_i0(); i < g.window_i0() + g.side(); ++i) {
      const double a = g.log_odds(layer, i, j) / grid::kLogOddsScale;
      const double b = static_cast<double>(n.log_odds(i, j));
      if (a == 0.0 && b == 0.0) continue;
      ++d.cells;
      const double diff = std::fabs(a - b);
      d.max_abs = std::max(d.max_abs, diff);
      if (diff <= tolerance) continue;
      ++d.beyond;
      d.fg_only += a < b;
    }
  }
  return d;
}

void print_downward_agreement(ism::ErrorModel model, const char* name) {
  const LidarDrive& drive = lidar_drive();
  DownwardPipeline f(model);
  NaiveDownwardPipeline n(model);
  const sensor::LidarScan& scan = drive.scan(0);
  const pose::PoseEstimate pose = drive.pose(0);
  double point = 0.0, cov = 0.0;
  for (std::uint32_t b = 0; b < scan.beam_count; ++b) {
    const double range = scan.beams[b].range_m();
    const ism::PointEstimate e = f.ism().estimate(b, range, pose);
    const NaiveDownwardIsm::Estimate m = n.ism().estimate(b, range, pose);
    point = std::max(point, (e.p_odom - m.p_odom).norm());
    cov = std::max(cov, (e.cov_xy - m.cov_xy).norm() / e.cov_xy.norm());
  }
  for (std::uint32_t k = 0; k < kAgreementScans; ++k) {
    f.map(drive.scan(k), drive.pose(k));
    n.map(drive.scan(k), drive.pose(k));
  }
  const ism::DownwardLidarIsm::Counters& c = f.ism().counters();
  std::printf(
      "downward %s: beam point max |fieldgrid - baseline| = %.1e m, xy covariance %.1e "
      "(relative); %.0f splat cells/beam (%u of %u splats shrunk to the cap, %u stopped "
      "by it), merged into %u entries per layer and scan\n",
      name, point, cov, static_cast<double>(c.splat_cells.value()) / c.beams_used.value(),
      c.splats_shrunk.value(), c.beams_used.value(), c.splats_capped.value(),
      f.patch(kLidarCropLayer).size());
  for (int layer : {kLidarGroundLayer, kLidarCropLayer}) {
    const Difference d = compare(f.grid(), layer, n.ism().grid(layer), kAgreementScans);
    std::printf(
        "  %s layer after %u scans: %lld cells, max |log-odds fieldgrid - baseline| = %.5f "
        "(table rounding %.5f per update), %lld cells beyond %u updates' worth\n",
        f.grid().spec().layers[static_cast<std::size_t>(layer)].name.c_str(), kAgreementScans,
        d.cells, d.max_abs, kUpdateTolerance, d.beyond, kAgreementScans);
  }
}

void print_planar_agreement() {
  // One scan: the ray march's cells against the polygon fill's (a different model: the fill
  // also covers the cells between diverging rays and leaves out those a ray only grazes).
  const LidarDrive& drive = lidar_drive();
  PlanarPipeline f;
  NaivePlanarPipeline n;
  f.map(drive.scan(0), drive.pose(0));
  n.map(drive.scan(0), drive.pose(0));
  const Difference d = compare(f.grid(), lidar_planar_config().layer, n.ism().grid(), 1);
  std::printf(
      "planar, 1 scan: %u patch entries (%.0f cells/ray, %u refused), %lld cells mapped; "
      "%lld (%.1f %%) only fieldgrid's polygon fill maps (between diverging rays), %lld other "
      "cells differ by more than %.5f (ray cells outside the polygon: grazed, not inside)\n",
      f.patch().size(), static_cast<double>(f.patch().size()) / kLidarBeams, f.patch().overflows(),
      d.cells, d.fg_only, 100.0 * d.fg_only / d.cells, d.beyond - d.fg_only, kUpdateTolerance);
}

// ---- benchmarks ------------------------------------------------------------------------------

/// `scans` scans per iteration along the drive, from its start on an empty map: each scan lands
/// on cells the last few scans mapped and on new ones, as on a real drive. When the drive ends,
/// the map is reset with the timer paused and the drive restarts.
template <typename Pipeline>
void run_drive(benchmark::State& st, Pipeline& p, int scans) {
  const LidarDrive& drive = lidar_drive();
  std::uint32_t k = 0;
  for (auto _ : st) {
    for (int s = 0; s < scans; ++s) {
      if (k == kLidarDriveScans) {
        st.PauseTiming();
        p.reset();
        k = 0;
        st.ResumeTiming();
      }
      p.map(drive.scan(k), drive.pose(k));
      ++k;
    }
    benchmark::ClobberMemory();
  }
  const double beams = static_cast<double>(kLidarBeams) * scans;
  st.SetItemsProcessed(st.iterations() * static_cast<std::int64_t>(beams));
  st.counters["beams/s"] = benchmark::Counter(beams, benchmark::Counter::kIsIterationInvariantRate);
}

/// CPU seconds per scan and per second of sensor data, for an iteration of kLidarScanHz scans
/// (grid_bench.cc's cycle table reads them).
void cycle_counters(benchmark::State& st) {
  using C = benchmark::Counter;
  const auto per_time = C::Flags(C::kIsIterationInvariantRate | C::kInvert);
  st.counters["per_scan"] = C(kLidarScanHz, per_time);
  st.counters["per_s_of_data"] = C(1.0, per_time);
}

}  // namespace

void print_lidar_agreement() {
  const sensor::LidarScan& scan = lidar_drive().scan(0);
  int crop = 0;
  double lo = 1e9, hi = 0.0;
  for (std::uint32_t b = 0; b < scan.beam_count; ++b) {
    crop += scan.beams[b].class_id == kLidarCropClass;
    lo = std::min(lo, scan.beams[b].range_m());
    hi = std::max(hi, scan.beams[b].range_m());
  }
  std::printf("\n== LiDAR baseline agreement (drive of %u scans at %d Hz, %.0f m/s) ==\n",
              kLidarDriveScans, kLidarScanHz, kLidarSpeedMps);
  std::printf("scan: %u beams, %d on crop, ranges %.2f .. %.2f m\n", scan.beam_count, crop, lo, hi);
  print_downward_agreement(ism::ErrorModel::kFull, "full");
  print_downward_agreement(ism::ErrorModel::kSimplified, "simplified");
  print_planar_agreement();
}

void register_lidar() {
  auto reg = [](const std::string& name, auto fn) {
    benchmark::RegisterBenchmark(name.c_str(), fn)->Unit(benchmark::kMillisecond);
  };
  const std::pair<const char*, ism::ErrorModel> models[] = {
      {"full", ism::ErrorModel::kFull}, {"simplified", ism::ErrorModel::kSimplified}};
  for (const auto& [name, model] : models) {
    const std::string op = std::string("lidar_") + name + "_2cm/1024";
    const ism::ErrorModel m = model;
    reg(op + "/fieldgrid", [m](benchmark::State& st) {
      DownwardPipeline p(m);
      run_drive(st, p, 1);
    });
    reg(op + "/baseline", [m](benchmark::State& st) {
      NaiveDownwardPipeline p(m);
      run_drive(st, p, 1);
    });
  }
  // The daemon's cost model (cost = a + b x beams): the first n beams of each scan of the
  // drive, reset + begin + add_beams + finish + fuse, full model; n = 0 is the fixed cost.
  for (const std::uint32_t n : {0u, 68u, 135u, 270u, 541u}) {
    const std::string name = "lidar_full_2cm_beams/" + std::to_string(n) + "/fieldgrid";
    benchmark::RegisterBenchmark(name.c_str(), [n](benchmark::State& st) {
      DownwardPipeline p(ism::ErrorModel::kFull);
      const LidarDrive& drive = lidar_drive();
      std::uint32_t k = 0;
      for (auto _ : st) {
        if (k == kLidarDriveScans) {
          st.PauseTiming();
          p.reset();
          k = 0;
          st.ResumeTiming();
        }
        p.map_beams(drive.scan(k), drive.pose(k), n);
        ++k;
      }
      st.counters["beams"] = n;
    })->Unit(benchmark::kMicrosecond);
  }
  reg("lidar_planar_5cm/1024/fieldgrid", [](benchmark::State& st) {
    PlanarPipeline p;
    run_drive(st, p, 1);
  });
  reg("lidar_planar_5cm/1024/baseline", [](benchmark::State& st) {
    NaivePlanarPipeline p;
    run_drive(st, p, 1);
  });
  reg("lidar_cycle_50hz_2cm/1024/fieldgrid", [](benchmark::State& st) {
    DownwardPipeline p(ism::ErrorModel::kFull);
    run_drive(st, p, kLidarScanHz);
    cycle_counters(st);
  });
  reg("lidar_cycle_50hz_2cm/1024/baseline", [](benchmark::State& st) {
    NaiveDownwardPipeline p(ism::ErrorModel::kFull);
    run_drive(st, p, kLidarScanHz);
    cycle_counters(st);
  });
}

}  // namespace fg::bench
