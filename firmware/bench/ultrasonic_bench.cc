// Inverse particle filter ISM through fusion beside a naive baseline (docs/performance.md,
// "Inverse particle filter"): particles per second of UltrasonicIpfIsm::insert +
// SemanticGrid::fuse over one pass of the convergence test's drive (a sideways 30 deg cone at
// 2 m/s, 10 Hz, past a point obstacle: 36 readings, 12 echoes), one pass per iteration on a
// fresh map. The baseline is what one writes first: std::mt19937_64 with
// std::normal_distribution, a std::unordered_map of particle counts per reading, Eigen's LLT
// for the pose, a bounding-box scan with atan2 / hypot for the free cone and a float log-odds
// grid updated with std::log. Same model, same mapping, its own random stream: the agreement
// compares statistics (argmax cell, mass near the truth, free cells), not bytes.
#include "bench/ultrasonic_bench.h"

#include <benchmark/benchmark.h>

#include <Eigen/Cholesky>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <memory>
#include <random>
#include <string>
#include <unordered_map>
#include <vector>

#include "core/math.h"
#include "ism/ultrasonic/ultrasonic_ipf.h"
#include "sensor/range_reading.h"

namespace fg::bench {
namespace {

using core::kPi;
constexpr double kRes = 0.1;
constexpr std::int32_t kSide = 256;
constexpr int kReadings = 36;
struct Truth {
  double x = 0.37, y = 2.04;
};

grid::GridSpec us_spec() {
  grid::GridSpec s;
  s.resolution_m = kRes;
  s.side_cells = kSide;
  s.layer_count = 1;
  s.layers[0].name = "obstacle";
  return s;
}

ism::UltrasonicConfig us_config(std::uint32_t particles,
                                ism::RangeModel model = ism::RangeModel::kCone) {
  ism::UltrasonicConfig c;
  c.model = model;
  c.sensors[0].mount = {0.5, 0.0, kPi / 2};
  c.sensors[0].half_angle_rad = 30.0 * kPi / 180.0;
  c.particles = particles;
  return c;
}

/// The pass: poses every 0.2 m along y = 0 and the echo of the obstacle with Gaussian range noise.
struct Pass {
  std::array<pose::PoseEstimate, kReadings> poses;
  std::array<sensor::RangeReading, kReadings> readings;
  int echoes = 0;
};

const Pass& pass() {
  static const Pass p = [] {
    Pass out;
    const ism::RangeSensorModel s = us_config(1).sensors[0];
    std::mt19937_64 noise(1);
    std::normal_distribution<double> n01;
    const Truth t;
    for (int k = 0; k < kReadings; ++k) {
      pose::PoseEstimate& e = out.poses[static_cast<std::size_t>(k)];
      e.valid = true;
      e.pose.position = {-4.0 + 0.2 * k, 0.0, 0.0};
      e.pose.yaw_rad = 0.0;
      e.covariance(0, 0) = e.covariance(1, 1) = 0.02 * 0.02;
      e.covariance(5, 5) = 0.005 * 0.005;
      const double ax = e.pose.position.x() + s.mount.x_m;
      const double d = std::hypot(t.x - ax, t.y);
      const double b = std::atan2(t.y, t.x - ax) - s.mount.yaw_rad;
      sensor::RangeReading& r = out.readings[static_cast<std::size_t>(k)];
      r.stamp_us = 1'000'000u + 100'000u * static_cast<unsigned>(k);
      r.valid = std::fabs(b) <= s.half_angle_rad && d <= s.max_range_m;
      r.range_m = r.valid ? d + (s.sigma_range_abs_m + s.sigma_range_rel * d) * n01(noise) : 0.0;
      out.echoes += r.valid;
    }
    return out;
  }();
  return p;
}

/// fieldgrid's ISM: the one-reading cone model, or (kFilter) the SIR filter.
template <ism::RangeModel kModel = ism::RangeModel::kCone>
class Pipeline {
 public:
  explicit Pipeline(std::uint32_t particles)
      : grid_(us_spec()),
        ism_(us_config(particles, kModel)),
        patch_(std::make_unique<grid::IsmPatch>()) {}
  void map(const sensor::RangeReading& r, const pose::PoseEstimate& p) {
    patch_->reset(0, true);
    ism_.insert(r, p, grid_, *patch_);
    grid_.fuse(*patch_);
  }
  void reset() {  // a fresh map, and for the filter fresh particle sets (outside the timing)
    grid_.reinitialize();
    ism_ = ism::UltrasonicIpfIsm(ism_.config());
  }
  double log_odds(std::int64_t i, std::int64_t j) const {
    return grid_.log_odds(0, i, j) / grid::kLogOddsScale;
  }

 private:
  grid::SemanticGrid grid_;
  ism::UltrasonicIpfIsm ism_;
  std::unique_ptr<grid::IsmPatch> patch_;
};

/// The naive twin: same model and mapping, standard-library sampling and containers.
class NaivePipeline {
 public:
  explicit NaivePipeline(std::uint32_t particles)
      : config_(us_config(particles)), cells_(static_cast<std::size_t>(kSide) * kSide, 0.0f) {}
  void map(const sensor::RangeReading& r, const pose::PoseEstimate& pose) {
    const ism::RangeSensorModel& s = config_.sensors[0];
    std::mt19937_64 rng(config_.seed ^ r.stamp_us);
    std::normal_distribution<double> n01;
    std::uniform_real_distribution<double> bearing(-s.half_angle_rad, s.half_angle_rad);
    Eigen::Matrix3d cov;
    const int idx[3] = {0, 1, 5};
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) cov(a, b) = pose.covariance(idx[a], idx[b]);
    const Eigen::Matrix3d l = cov.llt().matrixL();
    const double yaw = pose.pose.yaw_rad, bx = pose.pose.position.x(), by = pose.pose.position.y();
    auto origin = [&](double x, double y, double th, double& ox, double& oy) {
      ox = x + std::cos(th) * s.mount.x_m - std::sin(th) * s.mount.y_m;
      oy = y + std::sin(th) * s.mount.x_m + std::cos(th) * s.mount.y_m;
    };
    std::unordered_map<std::int64_t, int> counts;
    const double sigma_r = s.sigma_range_abs_m + s.sigma_range_rel * r.range_m;
    if (r.valid) {
      for (std::uint32_t k = 0; k < config_.particles; ++k) {
        const double rho = std::max(0.0, r.range_m + sigma_r * n01(rng));
        const double beta = bearing(rng);
        const Eigen::Vector3d d = l * Eigen::Vector3d(n01(rng), n01(rng), n01(rng));
        double ox, oy;
        origin(bx + d.x(), by + d.y(), yaw + d.z(), ox, oy);
        const double dir = yaw + d.z() + s.mount.yaw_rad + beta;
        const auto i = static_cast<std::int64_t>(std::floor((ox + rho * std::cos(dir)) / kRes));
        const auto j = static_cast<std::int64_t>(std::floor((oy + rho * std::sin(dir)) / kRes));
        if (inside(i, j)) ++counts[key(i, j)];
      }
      for (const auto& [k, n] : counts) {
        const double p = 0.5 + (config_.p_occ - 0.5) * n / config_.particles;
        update(k, p);
      }
    }
    // Free cone: every cell of the bounding box, tested with hypot / atan2.
    const double sigma_pos = std::sqrt(std::max(cov(0, 0), cov(1, 1))) +
                             std::hypot(s.mount.x_m, s.mount.y_m) * std::sqrt(cov(2, 2));
    const double kf = config_.free_margin_sigma;
    const double margin = kRes * std::sqrt(0.5) + kf * sigma_pos;
    const double half = s.half_angle_rad - kf * std::sqrt(cov(2, 2));
    const double r_free = (r.valid ? r.range_m - kf * sigma_r : s.max_range_m) - margin;
    double ax, ay;
    origin(bx, by, yaw, ax, ay);
    const double axis = yaw + s.mount.yaw_rad;
    for (auto j = static_cast<std::int64_t>(std::floor((ay - r_free) / kRes));
         j * kRes <= ay + r_free; ++j) {
      for (auto i = static_cast<std::int64_t>(std::floor((ax - r_free) / kRes));
           i * kRes <= ax + r_free; ++i) {
        const double cx = (i + 0.5) * kRes - ax, cy = (j + 0.5) * kRes - ay;
        const double d = std::hypot(cx, cy);
        const double off = std::fabs(std::remainder(std::atan2(cy, cx) - axis, 2 * kPi));
        // Distance to the nearer cone edge: d sin(half - off) (the disc test of fieldgrid).
        if (d > r_free || d < s.min_range_m + margin || off > half ||
            d * std::sin(half - off) < margin)
          continue;
        if (!inside(i, j) || counts.count(key(i, j)) != 0) continue;
        update(key(i, j), config_.p_free);
      }
    }
  }
  void reset() { std::fill(cells_.begin(), cells_.end(), 0.0f); }
  double log_odds(std::int64_t i, std::int64_t j) const { return cells_[slot(key(i, j))]; }

 private:
  static constexpr std::int64_t kHalf = kSide / 2;
  static bool inside(std::int64_t i, std::int64_t j) {
    return i >= -kHalf && j >= -kHalf && i < kHalf && j < kHalf;
  }
  static std::int64_t key(std::int64_t i, std::int64_t j) {
    return (i + kHalf) * kSide + (j + kHalf);
  }
  static std::size_t slot(std::int64_t k) { return static_cast<std::size_t>(k); }
  void update(std::int64_t k, double p) {
    float& c = cells_[slot(k)];
    const float lo = static_cast<float>(std::log(0.12 / 0.88)),
                hi = static_cast<float>(std::log(0.97 / 0.03));
    c = std::clamp(c + static_cast<float>(std::log(p / (1.0 - p))), lo, hi);
  }
  ism::UltrasonicConfig config_;
  std::vector<float> cells_;
};

struct Stats {
  std::int64_t ai = 0, aj = 0;  ///< argmax cell
  double near = 0, mass = 0;    ///< positive log-odds within 0.3 m of the truth, and in total
  int free_cells = 0;
};

template <typename P>
Stats stats(const P& p) {
  Stats s;
  double best = 0.0;
  const Truth t;
  for (std::int64_t j = -kSide / 2; j < kSide / 2; ++j) {
    for (std::int64_t i = -kSide / 2; i < kSide / 2; ++i) {
      const double l = p.log_odds(i, j);
      s.free_cells += l < 0;
      if (l <= 0) continue;
      s.mass += l;
      if (std::hypot((i + 0.5) * kRes - t.x, (j + 0.5) * kRes - t.y) <= 0.3) s.near += l;
      if (l > best) best = l, s.ai = i, s.aj = j;
    }
  }
  return s;
}

template <typename P>
void run_pass(P& p) {
  const Pass& ps = pass();
  for (int k = 0; k < kReadings; ++k)
    p.map(ps.readings[static_cast<std::size_t>(k)], ps.poses[static_cast<std::size_t>(k)]);
}

template <typename P>
void bench_pass(benchmark::State& st, std::uint32_t particles) {
  P p(particles);
  for (auto _ : st) {
    st.PauseTiming();
    p.reset();
    st.ResumeTiming();
    run_pass(p);
    benchmark::ClobberMemory();
  }
  const double n = static_cast<double>(pass().echoes) * particles;
  st.SetItemsProcessed(st.iterations() * static_cast<std::int64_t>(n));
  using C = benchmark::Counter;
  st.counters["per_reading"] = C(kReadings, C::Flags(C::kIsIterationInvariantRate | C::kInvert));
}

}  // namespace

void print_ultrasonic_agreement() {
  const Truth t;
  std::printf(
      "\n== Ultrasonic baseline agreement (one pass: %d readings, %d echoes, truth (%.2f, %.2f)) "
      "==\n",
      kReadings, pass().echoes, t.x, t.y);
  for (const std::uint32_t n : {256u, 1024u}) {
    Pipeline<> f(n);
    NaivePipeline b(n);
    run_pass(f);
    run_pass(b);
    const Stats sf = stats(f), sb = stats(b);
    auto dist = [&](const Stats& s) {
      return std::hypot((s.ai + 0.5) * kRes - t.x, (s.aj + 0.5) * kRes - t.y);
    };
    std::printf(
        "N %4u: argmax fieldgrid (%lld, %lld) %.3f m from the truth, baseline (%lld, %lld) %.3f m; "
        "mass within 0.3 m %.1f %% / %.1f %%; total mass %.2f / %.2f; free cells %d / %d\n",
        n, static_cast<long long>(sf.ai), static_cast<long long>(sf.aj), dist(sf),
        static_cast<long long>(sb.ai), static_cast<long long>(sb.aj), dist(sb),
        100.0 * sf.near / sf.mass, 100.0 * sb.near / sb.mass, sf.mass, sb.mass, sf.free_cells,
        sb.free_cells);
  }
}

void register_ultrasonic() {
  for (const std::uint32_t n : {256u, 1024u}) {
    const std::string op = "ultrasonic_ipf_n" + std::to_string(n) + "/256";
    benchmark::RegisterBenchmark((op + "/fieldgrid").c_str(), [n](benchmark::State& st) {
      bench_pass<Pipeline<>>(st, n);
    })->Unit(benchmark::kMicrosecond);
    benchmark::RegisterBenchmark((op + "/baseline").c_str(), [n](benchmark::State& st) {
      bench_pass<NaivePipeline>(st, n);
    })->Unit(benchmark::kMicrosecond);
    // The SIR filter against fieldgrid's own cone model (its baseline) on the same pass.
    const std::string sir = "ultrasonic_sir_n" + std::to_string(n) + "/256";
    benchmark::RegisterBenchmark((sir + "/fieldgrid").c_str(), [n](benchmark::State& st) {
      bench_pass<Pipeline<ism::RangeModel::kFilter>>(st, n);
    })->Unit(benchmark::kMicrosecond);
    benchmark::RegisterBenchmark((sir + "/baseline").c_str(), [n](benchmark::State& st) {
      bench_pass<Pipeline<ism::RangeModel::kCone>>(st, n);
    })->Unit(benchmark::kMicrosecond);
  }
}

}  // namespace fg::bench
