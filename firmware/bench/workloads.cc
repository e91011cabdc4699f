#include "bench/workloads.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <stdexcept>

namespace fg::bench {
namespace {

constexpr double kPi = 3.14159265358979323846;

void add_log_odds(LogOddsWorkload& w, std::int64_t i, std::int64_t j, double p) {
  const grid::ProbU8 q = grid::to_prob_u8(p);
  w.patch->add(i, j, q);
  // The naive pipeline gets the same quantised probability, so both fuse the same evidence.
  w.naive.push_back({static_cast<std::int32_t>(i), static_cast<std::int32_t>(j),
                     static_cast<float>(q) / 256.0f});
}

/// `distinct`: the producer knows each cell comes once (a camera footprint does; overlapping
/// LiDAR splats do not, and the worst-case bound is measured without the promise).
LogOddsWorkload make(int layer, bool distinct = false) {
  LogOddsWorkload w;
  w.patch = std::make_unique<grid::IsmPatch>();
  w.patch->reset(static_cast<std::uint8_t>(layer), distinct);
  return w;
}

}  // namespace

grid::GridSpec bench_spec(std::int32_t side) {
  grid::GridSpec s;
  s.resolution_m = kResolutionM;
  s.side_cells = side;
  s.layer_count = kLogOddsLayers + kEvidenceLayers;
  const char* names[] = {"obstacle", "processed", "crop_row", "person", "ipm_evidence"};
  for (int l = 0; l < s.layer_count; ++l) {
    grid::LayerSpec& ls = s.layers[static_cast<std::size_t>(l)];
    ls.name = names[l];
    ls.kind = l < kLogOddsLayers ? grid::LayerKind::kLogOdds : grid::LayerKind::kEvidence;
  }
  std::string error;
  if (!grid::validate(s, error)) throw std::runtime_error(error);
  return s;
}

LogOddsWorkload lidar_workload(int layer, bool hit) {
  LogOddsWorkload w = make(layer);
  const double sigma = 0.2, peak = 0.4;  // p = 0.5 +- 0.4 exp(-d^2 / 2 sigma^2)
  for (int b = 0; b < kLidarBeams; ++b) {
    const double a = (-135.0 + 0.5 * b) * kPi / 180.0;
    // A smooth field boundary with some clutter: 3 .. 19 m.
    const double r = 11.0 + 6.0 * std::sin(3.0 * a) + 2.0 * std::sin(17.0 * a);
    const double x = r * std::cos(a), y = r * std::sin(a);
    const auto ci = static_cast<std::int64_t>(std::floor(x / kResolutionM));
    const auto cj = static_cast<std::int64_t>(std::floor(y / kResolutionM));
    for (std::int64_t dj = -2; dj <= 2; ++dj) {
      for (std::int64_t di = -2; di <= 2; ++di) {
        const double cx = (static_cast<double>(ci + di) + 0.5) * kResolutionM;
        const double cy = (static_cast<double>(cj + dj) + 0.5) * kResolutionM;
        const double d2 = (cx - x) * (cx - x) + (cy - y) * (cy - y);
        const double g = peak * std::exp(-d2 / (2.0 * sigma * sigma));
        add_log_odds(w, ci + di, cj + dj, hit ? 0.5 + g : 0.5 - g);
      }
    }
  }
  return w;
}

LogOddsWorkload camera_workload(int layer, bool invert) {
  LogOddsWorkload w = make(layer, /*distinct=*/true);
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> prob(0.1, 0.9);
  // Rows 2 m .. ahead of the centre, half width growing from 8 m with distance, clipped to the
  // 256-cell window (+-128 cells), until exactly kCameraCells cells.
  for (std::int64_t j = 10; w.patch->size() < kCameraCells; ++j) {
    const auto half = std::min<std::int64_t>(127, 40 + (j - 10) * 4 / 5);
    for (std::int64_t i = -half; i < half && w.patch->size() < kCameraCells; ++i) {
      const double p = prob(rng);
      add_log_odds(w, i, j, invert ? 1.0 - p : p);
    }
  }
  return w;
}

LogOddsWorkload scattered_workload(int layer, std::int32_t side, std::uint32_t count, bool invert) {
  LogOddsWorkload w = make(layer);
  std::vector<std::int64_t> cells(static_cast<std::size_t>(side) * static_cast<std::size_t>(side));
  for (std::size_t k = 0; k < cells.size(); ++k) cells[k] = static_cast<std::int64_t>(k);
  std::mt19937 rng(13);
  std::shuffle(cells.begin(), cells.end(), rng);
  std::uniform_real_distribution<double> prob(0.1, 0.9);
  for (std::uint32_t k = 0; k < count && k < cells.size(); ++k) {
    const std::int64_t i = cells[k] % side - side / 2, j = cells[k] / side - side / 2;
    const double p = prob(rng);
    add_log_odds(w, i, j, invert ? 1.0 - p : p);
  }
  return w;
}

EvidenceWorkload evidence_workload(int layer, std::int32_t side, std::uint32_t seed) {
  EvidenceWorkload w;
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> mass(0.0, 0.6);
  for (std::int64_t j = -side / 2; j < side / 2; ++j) {
    for (std::int64_t i = -side / 2; i < side / 2; ++i) {
      if (w.patches.empty() || w.patches.back()->size() == grid::IsmPatch::kMaxCells) {
        w.patches.push_back(std::make_unique<grid::IsmPatch>());
        w.patches.back()->reset(static_cast<std::uint8_t>(layer), /*distinct=*/true);
      }
      const double o = mass(rng);
      const double f = std::min(mass(rng), 0.9 - o);
      const grid::Mass m = grid::to_mass(o, f);
      w.patches.back()->add(i, j, m);
      w.naive.push_back({static_cast<std::int32_t>(i), static_cast<std::int32_t>(j),
                         m.o / double{grid::kMassOne}, m.f / double{grid::kMassOne}});
    }
  }
  return w;
}

}  // namespace fg::bench
