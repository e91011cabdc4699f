#include "ism/ultrasonic/ultrasonic_ipf.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <memory>
#include <random>
#include <set>
#include <utility>
#include <vector>

#include "core/allocation_counter_test_support.h"
#include "core/math.h"
#include "sensor/range_reading.h"

namespace fg::ism {
namespace {

using core::kDegToRad;
using core::kPi;
constexpr double kRes = 0.1;

grid::GridSpec spec(double res = kRes, grid::LayerKind kind = grid::LayerKind::kLogOdds) {
  grid::GridSpec s;
  s.resolution_m = res;
  s.side_cells = 256;
  s.layer_count = 1;
  s.layers[0].name = "obstacle";
  s.layers[0].kind = kind;
  return s;
}

/// The sensor: 30 deg half-angle cone, sigma_r = 2 cm + 1 %, 4 m. The model's
/// properties are tested on the one-reading cone model unless a test says otherwise.
UltrasonicConfig config(double mount_yaw_rad = 90.0 * kDegToRad,
                        RangeModel model = RangeModel::kCone) {
  UltrasonicConfig c;
  c.model = model;
  c.sensors[0].mount = {0.5, 0.0, mount_yaw_rad};
  c.sensors[0].half_angle_rad = 30.0 * kDegToRad;
  c.sensors[0].min_range_m = 0.15;
  c.sensors[0].max_range_m = 4.0;
  c.sensors[0].sigma_range_abs_m = 0.02;
  c.sensors[0].sigma_range_rel = 0.01;
  return c;
}

pose::PoseEstimate pose_at(double x, double y, double yaw, double sigma_xy = 0.02,
                           double sigma_yaw = 0.005) {
  pose::PoseEstimate p;
  p.valid = true;
  p.pose.position = {x, y, 0.0};
  p.pose.yaw_rad = yaw;
  p.covariance(0, 0) = p.covariance(1, 1) = sigma_xy * sigma_xy;
  p.covariance(5, 5) = sigma_yaw * sigma_yaw;
  return p;
}

struct Point {
  double x, y;
};

/// Every cell a patch writes, as entries: the particle cells, then the free spans' cells.
std::vector<grid::IsmPatch::Entry> cells_of(const grid::IsmPatch& patch) {
  std::vector<grid::IsmPatch::Entry> cells;
  for (std::uint32_t e = 0; e < patch.size(); ++e) cells.push_back(patch[e]);
  for (std::uint32_t k = 0; k < patch.span_count(); ++k) {
    const grid::IsmPatch::Span& sp = patch.span(k);
    for (std::uint32_t c = 0; c < sp.n; ++c) {
      cells.push_back({sp.i + static_cast<std::int32_t>(c), sp.j, sp.a, sp.b});
    }
  }
  return cells;
}

bool same_cells(const std::vector<grid::IsmPatch::Entry>& a,
                const std::vector<grid::IsmPatch::Entry>& b) {
  return a.size() == b.size() &&
         std::memcmp(a.data(), b.data(), a.size() * sizeof(grid::IsmPatch::Entry)) == 0;
}

/// The echo a noise-free sensor would return: the range of the nearest point in the cone and
/// in [min, max], else no echo.
sensor::RangeReading ideal_reading(const UltrasonicConfig& c, const pose::PoseEstimate& p,
                                   const std::vector<Point>& targets, core::TimeUs stamp) {
  const RangeSensorModel& s = c.sensors[0];
  const double cy = std::cos(p.pose.yaw_rad), sy = std::sin(p.pose.yaw_rad);
  const double ax = p.pose.position.x() + cy * s.mount.x_m - sy * s.mount.y_m;
  const double ay = p.pose.position.y() + sy * s.mount.x_m + cy * s.mount.y_m;
  sensor::RangeReading r;
  r.sensor = 0;
  r.stamp_us = stamp;
  r.valid = false;
  r.range_m = 0.0;
  for (const Point& target : targets) {
    const double d = std::hypot(target.x - ax, target.y - ay);
    const double bearing = core::wrap_angle(std::atan2(target.y - ay, target.x - ax) -
                                            (p.pose.yaw_rad + s.mount.yaw_rad));
    if (std::fabs(bearing) <= s.half_angle_rad && d >= s.min_range_m && d <= s.max_range_m &&
        (!r.valid || d < r.range_m)) {
      r.valid = true;
      r.range_m = d;
    }
  }
  return r;
}
sensor::RangeReading ideal_reading(const UltrasonicConfig& c, const pose::PoseEstimate& p,
                                   Point target, core::TimeUs stamp) {
  return ideal_reading(c, p, std::vector<Point>{target}, stamp);
}

std::pair<std::int64_t, std::int64_t> cell_of(Point p, double res = kRes) {
  return {static_cast<std::int64_t>(std::floor(p.x / res)),
          static_cast<std::int64_t>(std::floor(p.y / res))};
}

double centre_distance(std::int64_t i, std::int64_t j, Point p, double res = kRes) {
  return std::hypot((i + 0.5) * res - p.x, (j + 0.5) * res - p.y);
}

/// Distance from the truth to the farthest centre of the cells holding the layer's highest
/// log-odds (ties all count), or infinity if nothing is occupied. "Within one cell radius" means
/// <= kRes: the argmax is the truth's cell or an edge neighbour whose centre is within one cell
/// size of the truth.
double argmax_distance(const grid::SemanticGrid& g, Point truth) {
  std::int16_t best = 0;
  for (std::int64_t j = g.window_j0(); j < g.window_j0() + g.side(); ++j)
    for (std::int64_t i = g.window_i0(); i < g.window_i0() + g.side(); ++i)
      best = std::max(best, g.log_odds(0, i, j));
  if (best <= 0) return INFINITY;
  double worst = 0.0;
  for (std::int64_t j = g.window_j0(); j < g.window_j0() + g.side(); ++j)
    for (std::int64_t i = g.window_i0(); i < g.window_i0() + g.side(); ++i)
      if (g.log_odds(0, i, j) == best) worst = std::max(worst, centre_distance(i, j, truth));
  return worst;
}

/// Share of the positive log-odds ("occupied mass") on cells whose centre is within `radius`.
double mass_within(const grid::SemanticGrid& g, Point truth, double radius) {
  double near = 0.0, all = 0.0;
  for (std::int64_t j = g.window_j0(); j < g.window_j0() + g.side(); ++j) {
    for (std::int64_t i = g.window_i0(); i < g.window_i0() + g.side(); ++i) {
      const double l = std::max<double>(0, g.log_odds(0, i, j));
      all += l;
      if (centre_distance(i, j, truth) <= radius) near += l;
    }
  }
  return all > 0 ? near / all : 0.0;
}

// ---- convergence: a point obstacle seen from a moving vehicle -----------------------------

constexpr int kMaxEchoes = 64;

/// Distance from (x, y) to the nearest target point.
double nearest_target(const std::vector<Point>& targets, double x, double y) {
  double best = INFINITY;
  for (const Point& t : targets) best = std::min(best, std::hypot(x - t.x, y - t.y));
  return best;
}

/// The figures of docs/ultrasonic.md on a map after a drive: cells that claim occupancy
/// (p >= 0.55) farther than 0.25 m from every target are false; cells in the grid's occupied
/// state (p >= 0.65) within 0.15 m of one are converged.
const std::int16_t kClaimsOccupied = grid::to_log_odds(0.55);
struct MapFigures {
  double false_area_m2 = 0.0;
  int converged = 0;
  int free_cells = 0;
};
MapFigures map_figures(const grid::SemanticGrid& g, const std::vector<Point>& targets) {
  MapFigures f;
  for (std::int64_t j = g.window_j0(); j < g.window_j0() + g.side(); ++j) {
    for (std::int64_t i = g.window_i0(); i < g.window_i0() + g.side(); ++i) {
      const grid::CellState st = g.state(0, i, j);
      f.free_cells += st == grid::CellState::kFree;
      if (g.log_odds(0, i, j) < kClaimsOccupied) continue;
      const double d = nearest_target(targets, (i + 0.5) * kRes, (j + 0.5) * kRes);
      if (d > 0.25) f.false_area_m2 += kRes * kRes;
      if (d <= 0.15 && st == grid::CellState::kOccupied) ++f.converged;
    }
  }
  return f;
}

struct DriveResult {
  int echoes = 0;
  std::array<double, kMaxEchoes> distance{};  ///< argmax_distance after each echo
  double mass_03 = 0.0;                       ///< occupied mass within 0.3 m after the pass
  MapFigures map;                             ///< after the pass
  /// Echoes after which the argmax stays within `radius` until the end of the pass; 0: never.
  int converged_after(double radius) const {
    int k = echoes;
    while (k > 0 && distance[static_cast<std::size_t>(k - 1)] <= radius + 1e-9) --k;
    return k == echoes ? 0 : k + 1;
  }
};

/// 2 m/s east along y = 0, 10 Hz readings, from x = -4 m to +3 m past an obstacle at
/// (0.37, 2.04) (off the cell centres). Range noise is the model's Gaussian sigma_r; the pose is
/// the true one and its covariance (2 cm, 0.3 deg) is sampled by the ISM.
constexpr double kDriveM = 7.0;
const Point kTruth{0.37, 2.04};

DriveResult drive(const UltrasonicConfig& c, std::uint64_t noise_seed,
                  const std::vector<Point>& targets = {kTruth}) {
  const Point truth = targets[0];
  grid::SemanticGrid g(spec());
  UltrasonicIpfIsm ism(c);
  auto patch = std::make_unique<grid::IsmPatch>();
  std::mt19937_64 noise(noise_seed);
  std::normal_distribution<double> n01;
  DriveResult out;
  for (int k = 0; k <= 35; ++k) {
    const pose::PoseEstimate p = pose_at(-4.0 + 0.2 * k, 0.0, 0.0);
    sensor::RangeReading r =
        ideal_reading(c, p, targets, 1'000'000 + 100'000u * static_cast<unsigned>(k));
    if (r.valid) {
      const RangeSensorModel& s = c.sensors[0];
      r.range_m += (s.sigma_range_abs_m + s.sigma_range_rel * r.range_m) * n01(noise);
    }
    patch->reset(0, true);
    ism.insert(r, p, g, *patch);
    g.fuse(*patch);
    if (r.valid && out.echoes < kMaxEchoes) {
      out.distance[static_cast<std::size_t>(out.echoes++)] = argmax_distance(g, truth);
    }
  }
  out.mass_03 = mass_within(g, truth, 0.3);
  out.map = map_figures(g, targets);
  return out;
}

struct Figures {
  int echoes = 0;
  int one_cell = 0;     ///< seeds whose argmax ends the pass within one cell radius
  int within_03 = 0;    ///< ... within 0.3 m
  int worst_to_02 = 0;  ///< most echoes any seed needed to stay within 0.2 m (0: one never did)
  double median_to_01 = 0;
  double min_mass = 1.0;
  double mean_error_m = 0;     ///< argmax distance after the pass, mean over the seeds
  double mean_false_m2 = 0;    ///< false occupied area, mean
  double converged_per_m = 0;  ///< converged cells per metre driven, mean
  double mean_free_cells = 0;
};

Figures measure(double mount_yaw_deg, const char* name, RangeModel model = RangeModel::kCone) {
  Figures f;
  int to_01[20];
  for (int seed = 1; seed <= 20; ++seed) {
    UltrasonicConfig c = config(mount_yaw_deg * kDegToRad, model);
    c.seed = static_cast<std::uint64_t>(seed) * 7919;
    const DriveResult r = drive(c, static_cast<std::uint64_t>(seed));
    f.echoes = r.echoes;
    f.one_cell += r.distance[static_cast<std::size_t>(r.echoes - 1)] <= kRes + 1e-9;
    f.within_03 += r.distance[static_cast<std::size_t>(r.echoes - 1)] <= 0.3;
    const int k02 = r.converged_after(0.2);
    f.worst_to_02 = (k02 == 0 || f.worst_to_02 < 0) ? -1 : std::max(f.worst_to_02, k02);
    const int k01 = r.converged_after(kRes);
    to_01[seed - 1] = k01 == 0 ? 1000 : k01;
    f.min_mass = std::min(f.min_mass, r.mass_03);
    f.mean_error_m += std::min(r.distance[static_cast<std::size_t>(r.echoes - 1)], 10.0) / 20;
    f.mean_false_m2 += r.map.false_area_m2 / 20;
    f.converged_per_m += r.map.converged / kDriveM / 20;
    f.mean_free_cells += r.map.free_cells / 20.0;
  }
  std::sort(to_01, to_01 + 20);
  f.median_to_01 = 0.5 * (to_01[9] + to_01[10]);
  std::printf(
      "[ figure ] %s, %s: %d echoes per pass; after the pass the argmax is within one cell "
      "radius in %d/20 seeds, within 0.3 m in %d/20; echoes to stay within 0.2 m: worst "
      "seed %d (-1: some seed never); to stay within one cell radius: median %.1f "
      "(1000: most seeds never); occupied mass within 0.3 m >= %.0f %%; peak error %.3f m, "
      "false occupied %.3f m2, converged %.2f cells/m, %.0f free cells (means)\n",
      model == RangeModel::kFilter ? "filter" : "cone", name, f.echoes, f.one_cell, f.within_03,
      f.worst_to_02, f.median_to_01, 100.0 * f.min_mass, f.mean_error_m, f.mean_false_m2,
      f.converged_per_m, f.mean_free_cells);
  return f;
}

// The convergence figures of docs/ultrasonic.md. Sideways, the obstacle is seen from both sides
// of abeam (+-30 deg), so the arcs cross and the argmax settles in the truth's cell or the
// neighbour towards it; the residual is the noisy range (sigma_r ~ 4 cm) over crossing angles of
// at most 30 deg: sigma_r / sin(30 deg) ~ 8 cm along the track, about one cell.
TEST(UltrasonicIpf, PointObstacleConcentratesAtTheTruthLookingSideways) {
  const Figures f = measure(90.0, "sideways, 30 deg half-angle, 2 m/s, 10 Hz");
  EXPECT_EQ(f.echoes, 12);
  EXPECT_GE(f.one_cell, 18);
  EXPECT_GE(f.worst_to_02, 1);
  EXPECT_LE(f.worst_to_02, 12);
  EXPECT_LE(f.median_to_01, 8.0);
  EXPECT_GE(f.min_mass, 0.9);
}

// Looking 45 deg forward the obstacle is seen only while approaching: the arcs all tilt the same
// way and stay nearly tangent along the diagonal, so the peak is a ridge two cells long and the
// echoes' share outside later cones is never cleared. Weaker figures, guarded as measured.
TEST(UltrasonicIpf, PointObstacleLooking45DegForwardStaysNearTheTruth) {
  const Figures f = measure(45.0, "45 deg forward, 30 deg half-angle, 2 m/s, 10 Hz");
  EXPECT_EQ(f.echoes, 14);
  EXPECT_GE(f.one_cell, 8);
  EXPECT_GE(f.within_03, 18);
  EXPECT_GE(f.min_mass, 0.3);
}

// The SIR filter against the cone model on the same drives (same range noise, same seeds):
// its particles persist, so an echo's evidence goes where the earlier readings agree instead
// of onto the whole arc. Figures in docs/ultrasonic.md; with the filter off (model = cone) the
// filter's bounds fail.
TEST(UltrasonicIpf, FilterLocalisesAPointBetterThanTheConeModel) {
  for (const double yaw : {90.0, 45.0}) {
    const char* name = yaw == 90.0 ? "sideways" : "45 deg forward";
    const Figures cone = measure(yaw, name, RangeModel::kCone);
    const Figures filter = measure(yaw, name, RangeModel::kFilter);
    std::printf(
        "[ figure ] %s, filter / cone: peak error %.2f, false occupied area %.2f, "
        "converged cells per metre %.2f\n",
        name, filter.mean_error_m / cone.mean_error_m,
        filter.mean_false_m2 / std::max(cone.mean_false_m2, 1e-9),
        filter.converged_per_m / std::max(cone.converged_per_m, 1e-9));
    EXPECT_EQ(filter.echoes, cone.echoes);
    EXPECT_GE(filter.within_03, 19) << name;
    EXPECT_LE(filter.mean_error_m, cone.mean_error_m + 0.005) << name;
    // In one pass the cone model's arcs never reach the occupied state; the filter's do.
    EXPECT_EQ(cone.converged_per_m, 0.0) << name;
    EXPECT_GE(filter.converged_per_m, 0.2) << name;
    if (yaw == 90.0) {  // half the echoes to settle within one cell radius, no more false cells
      EXPECT_LE(filter.median_to_01, 0.5 * cone.median_to_01);
      EXPECT_GE(filter.one_cell, cone.one_cell - 1);
      EXPECT_LE(filter.mean_false_m2, cone.mean_false_m2 + 0.002);
    } else {  // the ridge of nearly tangent arcs: more seeds within one cell, a few false cells
      EXPECT_GE(filter.one_cell, cone.one_cell + 2);
      EXPECT_LE(filter.mean_false_m2, 0.06);
    }
  }
}

// Free space is half of what the ISM says: the cone short of the echo. After the sideways pass
// the strip between the track and the obstacle is free in both models, and what a cone wrongly
// marks along its arcs is cleared by later cones. Without the free-space update these fail.
TEST(UltrasonicIpf, FreeSpaceClearsTheConesShortOfTheEcho) {
  for (const RangeModel model : {RangeModel::kCone, RangeModel::kFilter}) {
    UltrasonicConfig c = config(90.0 * kDegToRad, model);
    c.seed = 7919;
    grid::SemanticGrid g(spec());
    UltrasonicIpfIsm ism(c);
    auto patch = std::make_unique<grid::IsmPatch>();
    std::mt19937_64 noise(1);
    std::normal_distribution<double> n01;
    for (int k = 0; k <= 35; ++k) {
      const pose::PoseEstimate p = pose_at(-4.0 + 0.2 * k, 0.0, 0.0);
      sensor::RangeReading r = ideal_reading(c, p, kTruth, 1'000'000 + 100'000u * k);
      if (r.valid) r.range_m += (0.02 + 0.01 * r.range_m) * n01(noise);
      patch->reset(0, true);
      ism.insert(r, p, g, *patch);
      g.fuse(*patch);
    }
    int strip = 0, strip_free = 0;
    for (std::int64_t j = 5; j < 16; ++j) {  // y 0.5 .. 1.6 m: between the track and the post
      for (std::int64_t i = -10; i < 20; ++i) {
        ++strip;
        strip_free += g.state(0, i, j) == grid::CellState::kFree;
      }
    }
    const MapFigures f = map_figures(g, {kTruth});
    std::printf("[ figure ] %s: %d of %d strip cells free, false occupied %.2f m2, %d free cells\n",
                model == RangeModel::kFilter ? "filter" : "cone", strip_free, strip,
                f.false_area_m2, f.free_cells);
    EXPECT_GE(strip_free, strip * 9 / 10);
    EXPECT_GT(f.free_cells, 1500);
    EXPECT_LE(f.false_area_m2, model == RangeModel::kFilter ? 0.05 : 0.2);
  }
}

// A headland fence: a line of reflectors 2 m to the left, 2 m long. The cone's arcs bend towards
// the track, the filter keeps its mass on the line.
TEST(UltrasonicIpf, FilterKeepsAFenceOnItsLine) {
  std::vector<Point> fence;
  for (int k = 0; k <= 40; ++k) fence.push_back({-1.0 + 0.05 * k, 2.04});
  double false_m2[2] = {0, 0}, converged[2] = {0, 0};
  for (const RangeModel model : {RangeModel::kCone, RangeModel::kFilter}) {
    const int m = model == RangeModel::kFilter;
    for (int seed = 1; seed <= 10; ++seed) {
      UltrasonicConfig c = config(90.0 * kDegToRad, model);
      c.seed = static_cast<std::uint64_t>(seed) * 7919;
      const DriveResult r = drive(c, static_cast<std::uint64_t>(seed), fence);
      false_m2[m] += r.map.false_area_m2 / 10;
      converged[m] += r.map.converged / kDriveM / 10;
    }
    std::printf("[ figure ] fence, %s: false occupied %.3f m2, converged %.2f cells/m\n",
                m ? "filter" : "cone", false_m2[m], converged[m]);
  }
  EXPECT_LE(false_m2[1], false_m2[0] + 0.005);
  EXPECT_EQ(converged[0], 0.0);
  EXPECT_GE(converged[1], 0.7);
}

// The filter's particles persist across readings and gather at the surface; the window's
// recentring recycles those that leave it (they carry no weight and are replaced by the next
// echo's resampling).
TEST(UltrasonicIpf, FilterCarriesItsParticlesAndRecyclesWhatLeavesTheWindow) {
  UltrasonicConfig c = config(90.0 * kDegToRad, RangeModel::kFilter);
  grid::SemanticGrid g(spec());
  UltrasonicIpfIsm ism(c);
  auto patch = std::make_unique<grid::IsmPatch>();
  auto weight_near = [&](Point t, double radius) {
    double near = 0.0, all = 0.0;
    for (std::uint32_t q = 0; q < c.particles; ++q) {
      const UltrasonicIpfIsm::Particle& p = ism.particles(0)[q];
      all += p.w;
      if (std::hypot(p.x_m - t.x, p.y_m - t.y) <= radius) near += p.w;
    }
    return all > 0 ? near / all : 0.0;
  };
  EXPECT_EQ(weight_near(kTruth, 100.0), 0.0);  // no particle before the first echo
  double after_first = 0.0;
  int echoes = 0;
  for (int k = 0; k <= 22; ++k) {  // to x = 0.4: the post abeam, in view until the end
    const pose::PoseEstimate p = pose_at(-4.0 + 0.2 * k, 0.0, 0.0);
    const sensor::RangeReading r = ideal_reading(c, p, kTruth, 1'000'000 + 100'000u * k);
    patch->reset(0, true);
    ism.insert(r, p, g, *patch);
    g.fuse(*patch);
    if (r.valid && ++echoes == 1) after_first = weight_near(kTruth, 0.15);
  }
  const double after_pass = weight_near(kTruth, 0.15);
  std::printf(
      "[ figure ] filter: particle weight within 0.15 m of the post after the first echo "
      "%.3f, after %d echoes %.3f\n",
      after_first, echoes, after_pass);
  EXPECT_LT(after_first, 0.2);  // the first echo's set is the cone's arc
  // The readings agreed: the set gathers on the post (a fifth of every echo's set is fresh).
  EXPECT_GT(after_pass, 3.0 * after_first);
  EXPECT_EQ(ism.counters().recycled.value(), 0u);

  // The window moves 20 m east: every particle is outside it and is recycled by the next echo,
  // which then starts a fresh set in its cone.
  g.recenter(20.0, 0.0);
  const pose::PoseEstimate p = pose_at(19.6, 0.0, 0.0);
  const sensor::RangeReading r{0, true, 2.0, 9'000'000};
  patch->reset(0, true);
  ism.insert(r, p, g, *patch);
  EXPECT_EQ(ism.counters().recycled.value(), c.particles);
  for (std::uint32_t q = 0; q < c.particles; ++q) {
    const UltrasonicIpfIsm::Particle& pt = ism.particles(0)[q];
    EXPECT_NEAR(std::hypot(pt.x_m - 20.1, pt.y_m), 2.0, 0.3) << q;
  }
}

TEST(UltrasonicIpf, FilterGivesTheSamePatchesForTheSameReadings) {
  auto run = [](const UltrasonicConfig& c) {
    grid::SemanticGrid g(spec());
    UltrasonicIpfIsm ism(c);
    auto patch = std::make_unique<grid::IsmPatch>();
    std::vector<grid::IsmPatch::Entry> all;
    for (int k = 0; k <= 35; ++k) {
      const pose::PoseEstimate p = pose_at(-4.0 + 0.2 * k, 0.0, 0.0);
      patch->reset(0, true);
      ism.insert(ideal_reading(c, p, kTruth, 100'000u * k), p, g, *patch);
      const auto cells = cells_of(*patch);
      all.insert(all.end(), cells.begin(), cells.end());
    }
    return all;
  };
  UltrasonicConfig c = config(90.0 * kDegToRad, RangeModel::kFilter);
  const auto a = run(c);
  EXPECT_GT(a.size(), 1000u);
  EXPECT_TRUE(same_cells(a, run(c)));
  c.seed ^= 1;
  EXPECT_FALSE(same_cells(a, run(c)));
}

// ---- the model's properties ----------------------------------------------------------------

TEST(UltrasonicIpf, SameReadingSameSeedGivesTheSamePatchWhateverCameBefore) {
  const UltrasonicConfig c = config();
  grid::SemanticGrid g(spec());
  UltrasonicIpfIsm fresh(c), used(c);
  auto a = std::make_unique<grid::IsmPatch>(), b = std::make_unique<grid::IsmPatch>();
  const pose::PoseEstimate p = pose_at(0.3, 0.1, 0.2);
  for (int k = 0; k < 7; ++k) {  // call history that must not matter
    sensor::RangeReading other{0, true, 1.0 + 0.3 * k, static_cast<core::TimeUs>(k)};
    b->reset(0);
    used.insert(other, p, g, *b);
  }
  const sensor::RangeReading r{0, true, 2.2, 123'456};
  a->reset(0);
  b->reset(0);
  ASSERT_GT(fresh.insert(r, p, g, *a), 0u);
  used.insert(r, p, g, *b);
  EXPECT_TRUE(same_cells(cells_of(*a), cells_of(*b)));

  auto differs = [&](const UltrasonicConfig& c2, const sensor::RangeReading& r2) {
    UltrasonicIpfIsm other(c2);
    b->reset(0);
    other.insert(r2, p, g, *b);
    return !same_cells(cells_of(*a), cells_of(*b));
  };
  UltrasonicConfig seeded = c;
  seeded.seed ^= 1;
  EXPECT_TRUE(differs(seeded, r));
  sensor::RangeReading later = r;
  later.stamp_us += 1;
  EXPECT_TRUE(differs(c, later));
}

TEST(UltrasonicIpf, FreeSpaceNeverCoversTheReflectorsCell) {
  // Random poses, targets anywhere in the cone, range noise within the free margin (2 sigma).
  std::mt19937_64 rng(42);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (const double res : {0.05, 0.1, 0.2}) {
    UltrasonicConfig c = config(30.0 * kDegToRad);
    c.sensors[0].bearing = BearingModel::kGaussian;
    grid::SemanticGrid g(spec(res));
    UltrasonicIpfIsm ism(c);
    auto patch = std::make_unique<grid::IsmPatch>();
    int freed_cells = 0;
    for (int trial = 0; trial < 500; ++trial) {
      const pose::PoseEstimate p = pose_at(2.0 * u(rng), 2.0 * u(rng), kPi * u(rng));
      const RangeSensorModel& s = c.sensors[0];
      const double yaw = p.pose.yaw_rad;
      const double ax = p.pose.position.x() + std::cos(yaw) * s.mount.x_m;
      const double ay = p.pose.position.y() + std::sin(yaw) * s.mount.x_m;
      const double d = 0.3 + 3.6 * (0.5 + 0.5 * u(rng));
      const double b = yaw + s.mount.yaw_rad + s.half_angle_rad * u(rng);
      const Point target{ax + d * std::cos(b), ay + d * std::sin(b)};
      const double sigma = s.sigma_range_abs_m + s.sigma_range_rel * d;
      const sensor::RangeReading r{0, true, std::min(s.max_range_m, d + 2.0 * sigma * u(rng)),
                                   static_cast<core::TimeUs>(trial)};
      patch->reset(0);
      ism.insert(r, p, g, *patch);
      const auto [ti, tj] = cell_of(target, res);
      for (const grid::IsmPatch::Entry& en : cells_of(*patch)) {
        if (en.a < grid::kProbUnknown) ++freed_cells;
        ASSERT_FALSE(en.i == ti && en.j == tj && en.a < grid::kProbUnknown)
            << "res " << res << " trial " << trial << ": the reflector's cell was freed";
      }
    }
    EXPECT_GT(freed_cells, 500) << res;  // the sectors did free space
  }
}

TEST(UltrasonicIpf, CellsWrittenStayWithinTheBoundAndAreDistinct) {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (const double res : {0.05, 0.1, 0.2, 0.1001}) {  // 0.1001: the filter
    UltrasonicConfig c =
        config(90.0 * kDegToRad, res == 0.1001 ? RangeModel::kFilter : RangeModel::kCone);
    c.particles = kMaxParticles;
    c.sensors[0].half_angle_rad = 30.0 * kDegToRad;
    grid::SemanticGrid g(spec(res));
    UltrasonicIpfIsm ism(c);
    const std::uint32_t bound = ism.max_cells_written(res);
    auto patch = std::make_unique<grid::IsmPatch>();
    std::uint32_t most = 0, most_spans = 0;
    for (int trial = 0; trial < 200; ++trial) {
      const bool echo = trial % 4 != 0;
      const sensor::RangeReading r{0, echo, 0.15 + 3.85 * u(rng), static_cast<core::TimeUs>(trial)};
      patch->reset(0);
      const std::uint32_t n = ism.insert(r, pose_at(0.0, 0.0, 2.0 * kPi * u(rng)), g, *patch);
      const std::vector<grid::IsmPatch::Entry> written = cells_of(*patch);
      ASSERT_EQ(n, written.size());
      ASSERT_LE(n, bound) << "res " << res;
      ASSERT_LE(patch->span_count(), ism.max_spans(res)) << "res " << res;
      ASSERT_EQ(patch->overflows(), 0u);
      most = std::max(most, n);
      most_spans = std::max(most_spans, patch->span_count());
      std::uint32_t occupied = 0;
      std::set<std::pair<std::int32_t, std::int32_t>> cells;
      for (const grid::IsmPatch::Entry& en : written) {
        occupied += en.a > grid::kProbUnknown;
        ASSERT_TRUE(cells.insert({en.i, en.j}).second) << "duplicate cell";
      }
      ASSERT_LE(occupied, c.particles);
      if (!echo) {
        ASSERT_EQ(occupied, 0u);
      }
    }
    std::printf(
        "[ figure ] res %.2f m: at most %u cells per reading (bound %u), %u spans (bound "
        "%u)\n",
        res, most, bound, most_spans, ism.max_spans(res));
  }
}

TEST(UltrasonicIpf, ParticleCellsInsideTheFreeSectorAreHolesInItsSpans) {
  // No free margin: the free sector reaches to within a cell of the echo, so the range noise
  // puts many particles inside it. Their cells are never freed (the spans skip them), also
  // those whose few particles carry no information and are not written.
  UltrasonicConfig c = config(0.0);
  c.free_margin_sigma = 0.0;
  c.sample_pose = false;
  c.particles = kMaxParticles;
  const double res = 0.05;
  grid::SemanticGrid g(spec(res));
  UltrasonicIpfIsm ism(c);
  auto patch = std::make_unique<grid::IsmPatch>();
  int inside = 0, silent = 0;
  for (int trial = 0; trial < 20; ++trial) {
    const double r = 1.0 + 0.15 * trial;
    patch->reset(0, true);
    ism.insert({0, true, r, static_cast<core::TimeUs>(trial)}, pose_at(0.0, 0.0, 0.0), g, *patch);
    std::set<std::pair<std::int32_t, std::int32_t>> freed, particles;
    for (const grid::IsmPatch::Entry& en : cells_of(*patch)) {
      auto& set = en.a < grid::kProbUnknown ? freed : particles;
      ASSERT_TRUE(set.insert({en.i, en.j}).second) << "a cell twice";
    }
    // Cells in the free sector's radius that hold particles: written, or silent (unwritten).
    const double ax = 0.5, ay = 0.0, r_out = r - res * std::sqrt(0.5);
    for (const auto& [i, j] : particles) {
      ASSERT_EQ(freed.count({i, j}), 0u);
      inside += std::hypot((i + 0.5) * res - ax, (j + 0.5) * res - ay) < r_out;
    }
    for (const auto& [i, j] : freed) {
      ASSERT_EQ(particles.count({i, j}), 0u);
    }
    // A cell inside the radius and the cone with particles but not written: a silent hole.
    for (std::int32_t j = -80; j < 80; ++j) {
      for (std::int32_t i = 0; i < 120; ++i) {
        const double x = (i + 0.5) * res - ax, y = (j + 0.5) * res - ay;
        const double d = std::hypot(x, y);
        if (d > r_out - res || d < r_out - 4 * res || std::fabs(std::atan2(y, x)) > 0.4) continue;
        silent += freed.count({i, j}) == 0 && particles.count({i, j}) == 0;
      }
    }
  }
  std::printf("[ figure ] particle cells inside the free radius: %d written, %d silent holes\n",
              inside, silent);
  EXPECT_GT(inside, 100);
  EXPECT_GT(silent, 0);
}

TEST(UltrasonicIpf, OneEchoCarriesOneDetectionOfEvidence) {
  // Mass normalisation: sum over cells of (p - 0.5) = p_occ - 0.5 up to the ProbU8 rounding,
  // and a cone so narrow that every particle lands in one cell gives that cell p_occ.
  UltrasonicConfig c = config(0.0);
  c.sample_pose = false;
  c.particles = 1000;
  grid::SemanticGrid g(spec());
  auto patch = std::make_unique<grid::IsmPatch>();
  {
    UltrasonicIpfIsm ism(c);
    patch->reset(0);
    ism.insert({0, true, 2.5, 1}, pose_at(0.0, 0.0, 0.0), g, *patch);
    double evidence = 0.0;
    int cells = 0;
    for (const grid::IsmPatch::Entry& en : cells_of(*patch)) {
      if (en.a <= grid::kProbUnknown) continue;
      evidence += (en.a - grid::kProbUnknown) / 256.0;
      ++cells;
    }
    EXPECT_GT(cells, 10);  // the arc spans 2 * 30 deg * 2.5 m = 2.6 m
    EXPECT_NEAR(evidence, c.p_occ - 0.5, cells / 512.0 + 0.02);
  }
  c.sensors[0].half_angle_rad = 0.2 * kDegToRad;
  c.sensors[0].sigma_range_abs_m = 0.001;
  c.sensors[0].sigma_range_rel = 0.0;
  UltrasonicIpfIsm narrow(c);
  patch->reset(0);
  narrow.insert({0, true, 1.05, 2}, pose_at(0.0, 0.05, 0.0), g, *patch);  // (1.55, 0.05): mid-cell
  std::uint32_t occupied = 0;
  for (const grid::IsmPatch::Entry& en : cells_of(*patch)) {
    if (en.a <= grid::kProbUnknown) continue;
    ++occupied;
    EXPECT_EQ(en.a, grid::to_prob_u8(c.p_occ));
  }
  EXPECT_EQ(occupied, 1u);
}

TEST(UltrasonicIpf, GaussianBearingConcentratesOnTheAxis) {
  auto axis_share = [](BearingModel model) {
    UltrasonicConfig c = config(0.0);
    c.sample_pose = false;
    c.particles = kMaxParticles;
    c.sensors[0].half_angle_rad = 30.0 * kDegToRad;
    c.sensors[0].bearing = model;
    c.sensors[0].bearing_sigma_rad = 10.0 * kDegToRad;
    grid::SemanticGrid g(spec(0.05));
    UltrasonicIpfIsm ism(c);
    auto patch = std::make_unique<grid::IsmPatch>();
    patch->reset(0);
    ism.insert({0, true, 3.0, 9}, pose_at(0.0, 0.0, 0.0), g, *patch);
    double near = 0.0, all = 0.0;
    for (const grid::IsmPatch::Entry& en : cells_of(*patch)) {
      if (en.a <= grid::kProbUnknown) continue;
      const double bearing = std::atan2((en.j + 0.5) * 0.05, (en.i + 0.5) * 0.05 - 0.5);
      const double w = en.a - grid::kProbUnknown;
      EXPECT_LE(std::fabs(bearing), 30.0 * kDegToRad + 0.03);  // truncated to the cone
      all += w;
      if (std::fabs(bearing) < 10.0 * kDegToRad) near += w;
    }
    return near / all;
  };
  const double uniform = axis_share(BearingModel::kUniform);
  const double gaussian = axis_share(BearingModel::kGaussian);
  EXPECT_NEAR(uniform, 1.0 / 3.0, 0.08);
  EXPECT_NEAR(gaussian, 0.68 / 0.9973, 0.08);  // +-1 sigma of a 3-sigma truncated normal
}

TEST(UltrasonicIpf, NoEchoFreesTheConeToTheConfiguredDepth) {
  UltrasonicConfig c = config(0.0);
  c.sample_pose = false;
  c.sensors[0].no_echo_range_m = 2.0;
  grid::SemanticGrid g(spec());
  UltrasonicIpfIsm ism(c);
  auto patch = std::make_unique<grid::IsmPatch>();
  patch->reset(0);
  const std::uint32_t n = ism.insert({0, false, 0.0, 5}, pose_at(0.0, 0.0, 0.0), g, *patch);
  ASSERT_GT(n, 50u);
  ASSERT_EQ(patch->size(), 0u);  // no echo: free spans only
  double farthest = 0.0;
  for (const grid::IsmPatch::Entry& en : cells_of(*patch)) {
    EXPECT_EQ(en.a, grid::to_prob_u8(c.p_free));
    farthest = std::max(farthest, std::hypot((en.i + 0.5) * kRes - 0.5, (en.j + 0.5) * kRes));
  }
  EXPECT_LE(farthest, 2.0 - kRes * std::sqrt(0.5));  // whole cells inside the 2 m sector
  EXPECT_GT(farthest, 1.8);
  EXPECT_EQ(ism.counters().no_echo.value(), 1u);

  c.no_echo_clears = false;
  UltrasonicIpfIsm quiet(c);
  patch->reset(0);
  EXPECT_EQ(quiet.insert({0, false, 0.0, 5}, pose_at(0.0, 0.0, 0.0), g, *patch), 0u);
  EXPECT_TRUE(cells_of(*patch).empty());
}

TEST(UltrasonicIpf, EvidenceLayersGetMasses) {
  UltrasonicConfig c = config(0.0);
  grid::SemanticGrid g(spec(kRes, grid::LayerKind::kEvidence));
  UltrasonicIpfIsm ism(c);
  auto patch = std::make_unique<grid::IsmPatch>();
  patch->reset(0);
  ism.insert({0, true, 2.0, 5}, pose_at(0.0, 0.0, 0.0), g, *patch);
  int occ = 0, free_cells = 0;
  for (const grid::IsmPatch::Entry& en : cells_of(*patch)) {
    if (en.a > 0) {
      EXPECT_EQ(en.b, 0);
      ++occ;
    } else {
      EXPECT_EQ(en.b, grid::to_mass(0.0, 1.0 - 2.0 * c.p_free).f);
      ++free_cells;
    }
  }
  EXPECT_GT(occ, 5);
  EXPECT_GT(free_cells, 50);
  EXPECT_GT(g.fuse(*patch).applied, 0u);
}

TEST(UltrasonicIpf, RejectsWhatItCannotMapAndCountsIt) {
  UltrasonicIpfIsm ism(config());
  grid::SemanticGrid g(spec());
  auto patch = std::make_unique<grid::IsmPatch>();
  patch->reset(0);
  const pose::PoseEstimate p = pose_at(0, 0, 0);
  EXPECT_EQ(ism.insert({3, true, 1.0, 1}, p, g, *patch), 0u);  // unknown sensor
  EXPECT_EQ(ism.insert({0, true, 0.1, 1}, p, g, *patch), 0u);  // blind zone
  EXPECT_EQ(ism.insert({0, true, 4.5, 1}, p, g, *patch), 0u);  // beyond max
  EXPECT_EQ(ism.insert({0, true, std::nan(""), 1}, p, g, *patch), 0u);
  pose::PoseEstimate stale = p;
  stale.valid = false;
  EXPECT_EQ(ism.insert({0, true, 1.0, 1}, stale, g, *patch), 0u);
  EXPECT_TRUE(cells_of(*patch).empty());
  EXPECT_EQ(ism.counters().rejected.value(), 4u);
  EXPECT_EQ(ism.counters().pose_invalid.value(), 1u);
  EXPECT_EQ(ism.counters().readings.value(), 0u);
}

TEST(UltrasonicIpf, ValidateNamesTheField) {
  std::string error;
  EXPECT_TRUE(UltrasonicIpfIsm::validate(config(), error)) << error;
  auto rejects = [&](UltrasonicConfig c, const char* what) {
    error.clear();
    EXPECT_FALSE(UltrasonicIpfIsm::validate(c, error)) << what;
    EXPECT_NE(error.find(what), std::string::npos) << error;
  };
  UltrasonicConfig c = config();
  c.particles = kMaxParticles + 1;
  rejects(c, "particles");
  c = config();
  c.sensor_count = 0;
  rejects(c, "sensor_count");
  c = config();
  c.p_occ = 0.5;
  rejects(c, "p_occ");
  c = config();
  c.sensors[0].half_angle_rad = 85.0 * kDegToRad;
  rejects(c, "sensors[0].half_angle_rad");
  c = config();
  c.sensors[0].max_range_m = 0.1;
  rejects(c, "sensors[0].min_range_m");
  c = config();
  c.sensors[0].bearing = BearingModel::kGaussian;
  c.sensors[0].bearing_sigma_rad = 0.0;
  rejects(c, "bearing_sigma_rad");
  c = config();
  c.sensors[0].no_echo_range_m = 5.0;
  rejects(c, "no_echo_range_m");
  c = config();
  c.inject_share = 1.5;
  rejects(c, "inject_share");
  c = config();
  c.jitter_m = -0.1;
  rejects(c, "jitter_m");
}

TEST(UltrasonicIpf, InsertAndFuseAllocateNothing) {
  for (const RangeModel model : {RangeModel::kCone, RangeModel::kFilter}) {
    const UltrasonicConfig c = config(45.0 * kDegToRad, model);
    grid::SemanticGrid g(spec());
    UltrasonicIpfIsm ism(c);  // kFilter's particle sets: allocated here, at start-up
    auto patch = std::make_unique<grid::IsmPatch>();
    const std::vector<Point> truth{{0.37, 2.04}};
    fg::testing::allocations_reset();
    fg::testing::allocations_arm(true);
    for (int k = 0; k < 40; ++k) {
      const pose::PoseEstimate p = pose_at(-4.0 + 0.2 * k, 0.0, 0.0);
      patch->reset(0, true);
      ism.insert(ideal_reading(c, p, truth, static_cast<core::TimeUs>(k)), p, g, *patch);
      g.fuse(*patch);
    }
    fg::testing::allocations_arm(false);
    EXPECT_EQ(fg::testing::allocations(), 0);
    EXPECT_GT(ism.counters().readings.value(), 5u);
  }
}

}  // namespace
}  // namespace fg::ism

namespace fg::ism {
namespace {

// ---- the HIL's scene (hil_tests/test_ultrasonic_filter.py), without the bus ----------------

struct Disc {
  double x, y, r;
};
/// CameraScene.headland_edge(): four fence posts 1, 2, 3 and 3.8 m left of the left cone and
/// eight round bales whose faces are 2 m right of the right one, beside a pass north on x = 0.
const std::vector<Disc> kHeadland = {{-2.1, 8.0, 0.1},  {-3.1, 14.0, 0.1}, {-4.1, 20.0, 0.1},
                                     {-4.9, 26.0, 0.1}, {3.6, 10.0, 0.6},  {3.6, 12.0, 0.6},
                                     {3.6, 14.0, 0.6},  {3.6, 16.0, 0.6},  {3.6, 18.0, 0.6},
                                     {3.6, 20.0, 0.6},  {3.6, 22.0, 0.6},  {3.6, 24.0, 0.6}};

/// The simulator's four cones (DEFAULT_MOUNTS): two forward on the front, two sideways on
/// the cab; 20 deg half-angle, 4 m, 2 cm + 1 %.
UltrasonicConfig headland_config(RangeModel model, std::uint64_t seed) {
  UltrasonicConfig c;
  c.model = model;
  c.seed = seed;
  c.sensor_count = 4;
  const RangeSensorMount mounts[4] = {
      {3.5, 0.5, 0.0}, {3.5, -0.5, 0.0}, {2.0, 1.0, kPi / 2}, {2.0, -1.0, -kPi / 2}};
  for (int k = 0; k < 4; ++k) {
    RangeSensorModel& s = c.sensors[static_cast<std::size_t>(k)];
    s.mount = mounts[k];
    s.half_angle_rad = 20.0 * kDegToRad;
  }
  return c;
}

/// The nearest point of a disc inside a cone (apex a, axis angle `axis`, half-angle h): the
/// point facing the apex when the centre's bearing is inside, else where an edge ray enters
/// the disc. Infinity when the cone misses the disc. As the simulator's cone_distance.
double cone_distance(double ax, double ay, double axis, double h, const Disc& d) {
  const double dx = d.x - ax, dy = d.y - ay, dist = std::hypot(dx, dy);
  if (dist <= d.r) return 0.0;
  double best = INFINITY;
  if (std::fabs(core::wrap_angle(std::atan2(dy, dx) - axis)) <= h) best = dist - d.r;
  for (const double edge : {axis - h, axis + h}) {
    const double along = dx * std::cos(edge) + dy * std::sin(edge);
    const double perp = -dx * std::sin(edge) + dy * std::cos(edge);
    if (along > 0.0 && std::fabs(perp) <= d.r) {
      best = std::min(best, along - std::sqrt(d.r * d.r - perp * perp));
    }
  }
  return best;
}

struct SceneFigures {
  double peak_error_m = 0.0;  ///< mean over the objects and seeds
  double false_area_m2 = 0.0;
  double converged_per_m = 0.0;
};

/// One 32 m pass north at 2 m/s, every cone read at 10 Hz with Gaussian range noise; the
/// figures of the HIL test on the map: the highest cell within 1 m of each object's surface
/// and its distance to it, cells claiming occupancy (p >= 0.55) more than 0.25 m outside every
/// surface, occupied cells within 0.15 m of one per metre.
SceneFigures headland_drive(RangeModel model, std::uint64_t seed, double res) {
  const UltrasonicConfig c = headland_config(model, seed * 7919);
  grid::GridSpec gs = spec(res);
  gs.side_cells = static_cast<std::int32_t>(std::llround(51.2 / res));
  grid::SemanticGrid g(gs);
  UltrasonicIpfIsm ism(c);
  auto patch = std::make_unique<grid::IsmPatch>();
  ism.reserve(*patch, res);
  std::mt19937_64 noise(seed);
  std::normal_distribution<double> n01;
  const double yaw = kPi / 2;
  for (int k = 0; k <= 160; ++k) {
    const pose::PoseEstimate p = pose_at(0.0, 0.2 * k, yaw);
    for (int s = 0; s < c.sensor_count; ++s) {
      const RangeSensorModel& m = c.sensors[static_cast<std::size_t>(s)];
      const double ax = -m.mount.y_m, ay = 0.2 * k + m.mount.x_m;  // heading north
      double range = INFINITY;
      for (const Disc& d : kHeadland) {
        range = std::min(range, cone_distance(ax, ay, yaw + m.mount.yaw_rad, m.half_angle_rad, d));
      }
      sensor::RangeReading r;
      r.sensor = static_cast<std::uint8_t>(s);
      r.stamp_us = 1'000'000 + 100'000u * static_cast<unsigned>(k) + 1000u * s;
      r.valid = range <= m.max_range_m;
      r.range_m =
          r.valid ? range + (m.sigma_range_abs_m + m.sigma_range_rel * range) * n01(noise) : 0.0;
      if (r.valid && r.range_m < m.min_range_m) continue;
      patch->reset(0, true);
      ism.insert(r, p, g, *patch);
      g.fuse(*patch);
    }
  }
  SceneFigures f;
  std::vector<std::pair<std::int16_t, double>> peak(kHeadland.size(), {0, 1.0});
  for (std::int64_t j = std::llround(4.0 / res); j < std::llround(30.0 / res); ++j) {
    for (std::int64_t i = std::llround(-6.0 / res); i < std::llround(6.0 / res); ++i) {
      const double x = (i + 0.5) * res, y = (j + 0.5) * res;
      std::size_t o = 0;
      double dist = INFINITY;
      for (std::size_t q = 0; q < kHeadland.size(); ++q) {
        const double d = std::hypot(x - kHeadland[q].x, y - kHeadland[q].y) - kHeadland[q].r;
        if (d < dist) dist = d, o = q;
      }
      const std::int16_t l = g.log_odds(0, i, j);
      if (dist <= 1.0 && l > peak[o].first) peak[o] = {l, std::fabs(dist)};
      if (l >= kClaimsOccupied && dist > 0.25) f.false_area_m2 += res * res;
      if (g.state(0, i, j) == grid::CellState::kOccupied && dist <= 0.15) f.converged_per_m += 1;
    }
  }
  for (const auto& [l, e] : peak) f.peak_error_m += e / static_cast<double>(peak.size());
  f.converged_per_m /= 32.0 / (kRes * kRes / (res * res));  // in 0.1 m cells
  return f;
}

SceneFigures headland_figures(RangeModel model, double res = kRes) {
  constexpr int kSeeds = 20;
  SceneFigures mean;
  for (int seed = 1; seed <= kSeeds; ++seed) {
    const SceneFigures f = headland_drive(model, static_cast<std::uint64_t>(seed), res);
    mean.peak_error_m += f.peak_error_m / kSeeds;
    mean.false_area_m2 += f.false_area_m2 / kSeeds;
    mean.converged_per_m += f.converged_per_m / kSeeds;
  }
  std::printf(
      "[ figure ] headland scene, %s, %.3f m cells, 20 seeds: peak error %.4f m, false "
      "occupied %.3f m2, converged %.2f cells/m\n",
      model == RangeModel::kFilter ? "filter" : "cone", res, mean.peak_error_m, mean.false_area_m2,
      mean.converged_per_m);
  return mean;
}

// The HIL drive's scene and cones, deterministic and over 20 seeds (the HIL test has two, and
// its timing varies the figures by +-0.015 m). The filter converges and leaves less false area;
// its peak error is on par (measured 0.091 against 0.095 m; the cell quantisation alone is
// ~0.05 m here, and the post at 3.8 m, seen only near abeam at the end of the range, costs
// both models 0.4 m). With the filter replaced by the cone model the convergence and false
// area bounds fail.
TEST(UltrasonicIpf, FilterConvergesOnTheHeadlandSceneWithLessFalseAreaThanTheConeModel) {
  const SceneFigures cone = headland_figures(RangeModel::kCone);
  const SceneFigures filter = headland_figures(RangeModel::kFilter);
  std::printf("[ figure ] headland scene, filter / cone: peak error %.2f, false occupied %.2f\n",
              filter.peak_error_m / cone.peak_error_m, filter.false_area_m2 / cone.false_area_m2);
  EXPECT_LE(cone.converged_per_m, 0.1);
  EXPECT_GE(filter.converged_per_m, 1.0);
  EXPECT_LE(filter.false_area_m2, 0.85 * cone.false_area_m2);
  EXPECT_LE(filter.peak_error_m, cone.peak_error_m + 0.005);
}

// The same drives on finer cells, where the grid no longer hides where each model puts its
// evidence: the filter's highest cell is nearer the surface than the cone model's, and more so
// the finer the cells (measured 0.84x at 0.05 m, 0.60x at 0.025 m; 0.96x at 0.1 m above). The
// cone model spreads each reading's mass over its arc, so on small cells its argmax wanders
// along the arcs; the filter's particles gather where the readings agree. With the filter
// replaced by the cone model both ratios are 1 and the test fails.
TEST(UltrasonicIpf, OnFinerCellsTheFiltersPeakIsNearerTheSurfaceThanTheConeModels) {
  for (const auto& [res, bound] : {std::pair{0.05, 0.9}, std::pair{0.025, 0.7}}) {
    const SceneFigures cone = headland_figures(RangeModel::kCone, res);
    const SceneFigures filter = headland_figures(RangeModel::kFilter, res);
    std::printf("[ figure ] headland scene, %.3f m cells: filter / cone peak error %.2f\n", res,
                filter.peak_error_m / cone.peak_error_m);
    EXPECT_LE(filter.peak_error_m, bound * cone.peak_error_m) << res;
  }
}

}  // namespace
}  // namespace fg::ism
