#include "ism/lidar/lidar_planar.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <numeric>
#include <random>
#include <utility>
#include <vector>

#include "core/math.h"
#include "sensor/lidar_scan.h"

namespace fg::ism {
namespace {

using core::kPi;
using Cell = std::pair<std::int64_t, std::int64_t>;

std::vector<Cell> dda(const grid::Lattice& lat, double x0, double y0, double x1, double y1,
                      std::uint32_t cap = 1u << 20) {
  std::vector<Cell> out;
  traverse_ray(lat, x0, y0, x1, y1, cap, [&](std::int64_t i, std::int64_t j) {
    out.emplace_back(i, j);
    return true;
  });
  return out;
}

// ---- reference 1: exact rational arithmetic for end points on a 1/4-cell lattice ------------
// Cell of a point = (floor u, floor v). Events are the parameters t where the segment meets a
// grid line; the reference evaluates the cell exactly at every event point and at the midpoint
// of every interval between events (integers only), and removes consecutive repeats. This is
// the definition "every cell containing a point of the segment" with half-open cells.

struct Frac {
  std::int64_t n, d;  // d > 0
  bool operator<(const Frac& o) const {
    return static_cast<__int128>(n) * o.d < static_cast<__int128>(o.n) * d;
  }
  bool operator==(const Frac& o) const {
    return static_cast<__int128>(n) * o.d == static_cast<__int128>(o.n) * d;
  }
};

std::int64_t floor_div(__int128 a, __int128 b) {  // b > 0
  __int128 q = a / b;
  if ((a % b != 0) && (a < 0)) --q;
  return static_cast<std::int64_t>(q);
}

/// End points in quarter cells: u = U / 4.
std::vector<Cell> reference_exact(std::int64_t U0, std::int64_t V0, std::int64_t U1,
                                  std::int64_t V1) {
  const std::int64_t DU = U1 - U0, DV = V1 - V0;
  std::vector<Frac> ts{{0, 1}, {1, 1}};
  auto add_crossings = [&ts](std::int64_t A0, std::int64_t DA) {
    if (DA == 0) return;
    const std::int64_t lo = std::min(A0, A0 + DA), hi = std::max(A0, A0 + DA);
    for (std::int64_t k = floor_div(lo, 4); k * 4 <= hi; ++k) {
      // 4k = A0 + t DA  ->  t = (4k - A0) / DA
      Frac t{4 * k - A0, DA};
      if (t.d < 0) t = {-t.n, -t.d};
      if (t.n > 0 && t.n < t.d) ts.push_back(t);
    }
  };
  add_crossings(U0, DU);
  add_crossings(V0, DV);
  std::sort(ts.begin(), ts.end());
  ts.erase(std::unique(ts.begin(), ts.end()), ts.end());
  auto cell_at = [&](const Frac& t) {
    // u = (U0 + t DU) / 4 = (U0 d + n DU) / (4 d)
    const __int128 d4 = static_cast<__int128>(4) * t.d;
    return Cell{floor_div(static_cast<__int128>(U0) * t.d + static_cast<__int128>(t.n) * DU, d4),
                floor_div(static_cast<__int128>(V0) * t.d + static_cast<__int128>(t.n) * DV, d4)};
  };
  std::vector<Cell> out;
  auto push = [&out](const Cell& c) {
    if (out.empty() || out.back() != c) out.push_back(c);
  };
  for (std::size_t k = 0; k < ts.size(); ++k) {
    push(cell_at(ts[k]));
    if (k + 1 < ts.size()) {
      const Frac mid{ts[k].n * ts[k + 1].d + ts[k + 1].n * ts[k].d, 2 * ts[k].d * ts[k + 1].d};
      push(cell_at(mid));
    }
  }
  return out;
}

// ---- reference 2: floating-point rays, events sorted, cells of interval midpoints -----------
std::vector<Cell> reference_float(const grid::Lattice& lat, double x0, double y0, double x1,
                                  double y1) {
  const double u0 = (x0 - lat.origin_x_m) / lat.resolution_m,
               v0 = (y0 - lat.origin_y_m) / lat.resolution_m;
  const double u1 = (x1 - lat.origin_x_m) / lat.resolution_m,
               v1 = (y1 - lat.origin_y_m) / lat.resolution_m;
  std::vector<double> ts{0.0, 1.0};
  auto add = [&ts](double a0, double a1) {
    if (a0 == a1) return;
    for (double k = std::floor(std::min(a0, a1)) + 1; k <= std::max(a0, a1); k += 1.0) {
      const double t = (k - a0) / (a1 - a0);
      if (t > 0 && t < 1) ts.push_back(t);
    }
  };
  add(u0, u1);
  add(v0, v1);
  std::sort(ts.begin(), ts.end());
  std::vector<Cell> out;
  auto push = [&out](const Cell& c) {
    if (out.empty() || out.back() != c) out.push_back(c);
  };
  push({static_cast<std::int64_t>(std::floor(u0)), static_cast<std::int64_t>(std::floor(v0))});
  for (std::size_t k = 0; k + 1 < ts.size(); ++k) {
    const double t = 0.5 * (ts[k] + ts[k + 1]);
    push({static_cast<std::int64_t>(std::floor(u0 + t * (u1 - u0))),
          static_cast<std::int64_t>(std::floor(v0 + t * (v1 - v0)))});
  }
  push({static_cast<std::int64_t>(std::floor(u1)), static_cast<std::int64_t>(std::floor(v1))});
  return out;
}

TEST(LidarRay, HandPickedCases) {
  const grid::Lattice lat{0.0, 0.0, 1.0};
  const std::vector<Cell> axis{{0, 0}, {1, 0}, {2, 0}, {3, 0}};
  EXPECT_EQ(dda(lat, 0.5, 0.5, 3.5, 0.5), axis);
  EXPECT_EQ(dda(lat, 0.5, 1.0, 2.5, 1.0),
            (std::vector<Cell>{{0, 1}, {1, 1}, {2, 1}}));  // on a line
  EXPECT_EQ(dda(lat, 2.5, 1.0, 0.5, 1.0), (std::vector<Cell>{{2, 1}, {1, 1}, {0, 1}}));
  EXPECT_EQ(dda(lat, 1.0, 2.5, 1.0, 0.5), (std::vector<Cell>{{1, 2}, {1, 1}, {1, 0}}));
  EXPECT_EQ(dda(lat, 0.5, 0.5, 3.5, 3.5), (std::vector<Cell>{{0, 0}, {1, 1}, {2, 2}, {3, 3}}));
  EXPECT_EQ(dda(lat, 3.5, 3.5, 0.5, 0.5), (std::vector<Cell>{{3, 3}, {2, 2}, {1, 1}, {0, 0}}));
  // Mixed signs: the corner point belongs to the side cell on the positive side.
  EXPECT_EQ(dda(lat, 0.5, 3.5, 3.5, 0.5),
            (std::vector<Cell>{{0, 3}, {1, 3}, {1, 2}, {2, 2}, {2, 1}, {3, 1}, {3, 0}}));
  EXPECT_EQ(dda(lat, 3.5, 0.5, 0.5, 3.5),
            (std::vector<Cell>{{3, 0}, {3, 1}, {2, 1}, {2, 2}, {1, 2}, {1, 3}, {0, 3}}));
  EXPECT_EQ(dda(lat, 0.0, 0.0, 2.0, 4.0),
            (std::vector<Cell>{{0, 0}, {0, 1}, {1, 2}, {1, 3}, {2, 4}}));  // slope 2, corners
  EXPECT_EQ(dda(lat, 3.0, 0.5, 1.5, 0.5),
            (std::vector<Cell>{{3, 0}, {2, 0}, {1, 0}}));  // start on a line
  EXPECT_EQ(dda(lat, 0.5, 0.5, 2.0, 0.5),
            (std::vector<Cell>{{0, 0}, {1, 0}, {2, 0}}));                // end on a line
  EXPECT_EQ(dda(lat, 0.3, 0.7, 0.3, 0.7), (std::vector<Cell>{{0, 0}}));  // zero length
  EXPECT_EQ(dda(lat, -0.5, -0.5, -3.5, -0.5),
            (std::vector<Cell>{{-1, -1}, {-2, -1}, {-3, -1}, {-4, -1}}));
  EXPECT_EQ(dda(lat, 0.5, 0.5, 3.5, 0.5, 2), (std::vector<Cell>{{0, 0}, {1, 0}}));  // cap
}

TEST(LidarRay, MatchesTheExactReferenceOnLatticeAlignedRays) {
  // End points on a quarter-cell lattice: corners, grid lines and axis-aligned rays are common.
  std::mt19937_64 rng(21);
  std::uniform_int_distribution<std::int64_t> q(-40, 40);
  const grid::Lattice lat{-0.5, 0.25, 0.5};  // origin on the quarter lattice, exact in binary
  int corners = 0;
  for (int n = 0; n < 20000; ++n) {
    std::int64_t U0 = q(rng), V0 = q(rng), U1 = q(rng), V1 = q(rng);
    if (n % 5 == 0) V1 = V0;  // axis-aligned
    if (n % 5 == 1) U1 = U0;
    if (n % 5 == 2) {
      U0 -= U0 % 4;
      V0 -= V0 % 4;
      V1 = V0 + (U1 - U0);
    }  // diagonal from a corner
    if (n % 5 == 3) {
      V1 = V0 - (U1 - U0);
    }  // anti-diagonal
    const std::vector<Cell> ref = reference_exact(U0, V0, U1, V1);
    const auto x = [&](std::int64_t U) { return lat.origin_x_m + lat.resolution_m * U / 4.0; };
    const auto y = [&](std::int64_t V) { return lat.origin_y_m + lat.resolution_m * V / 4.0; };
    const std::vector<Cell> got = dda(lat, x(U0), y(V0), x(U1), y(V1));
    ASSERT_EQ(got, ref) << "ray (" << U0 << "," << V0 << ")->(" << U1 << "," << V1 << ") /4";
    for (std::size_t k = 1; k < got.size(); ++k) {
      corners += got[k].first != got[k - 1].first && got[k].second != got[k - 1].second;
    }
  }
  EXPECT_GT(corners, 1000);  // the diagonal cases really went through corners
}

TEST(LidarRay, MatchesTheFloatReferenceOnRandomRays) {
  std::mt19937_64 rng(22);
  std::uniform_real_distribution<double> u(-30.0, 30.0), a(-kPi, kPi), len(0.0, 25.0);
  const grid::Lattice lat{0.013, -0.071, 0.2};
  for (int n = 0; n < 20000; ++n) {
    const double x0 = u(rng), y0 = u(rng), th = a(rng), l = len(rng);
    const double x1 = x0 + l * std::cos(th), y1 = y0 + l * std::sin(th);
    const std::vector<Cell> got = dda(lat, x0, y0, x1, y1);
    ASSERT_EQ(got, reference_float(lat, x0, y0, x1, y1)) << n;
    // 4-connected except at corners, and within the stated bound.
    const Cell& s = got.front();
    const Cell& e = got.back();
    EXPECT_LE(got.size(), static_cast<std::size_t>(std::llabs(e.first - s.first) +
                                                   std::llabs(e.second - s.second) + 1));
  }
}

// ---- the planar ISM ---------------------------------------------------------------------------

grid::GridSpec obstacle_layer(grid::LayerKind kind = grid::LayerKind::kLogOdds) {
  grid::GridSpec s;
  s.resolution_m = 0.1;
  s.side_cells = 256;
  s.layer_count = 1;
  s.layers[0].name = "obstacle";
  s.layers[0].kind = kind;
  return s;
}

PlanarConfig planar_config() {
  PlanarConfig c;
  c.geometry.beam_count = 360;
  c.geometry.start_angle_rad = -kPi;
  c.geometry.angle_increment_rad = 2 * kPi / 360;
  c.geometry.max_range_m = 8.0;
  c.geometry.mount = {0.0, 0.0, 0.5, 0.0, 0.0, 0.0};
  c.p_free = 0.3;  // exactly as informative as p_occ: the tie rule decides (hit wins)
  c.p_occ = 0.7;
  return c;
}

pose::PoseEstimate pose_at(double x, double y, double yaw) {
  pose::PoseEstimate p;
  p.valid = true;
  p.pose.position = {x, y, 0.0};
  p.pose.yaw_rad = yaw;
  return p;
}

struct PlanarRig {
  grid::SemanticGrid grid;
  std::unique_ptr<grid::IsmPatch> patch = std::make_unique<grid::IsmPatch>();
  explicit PlanarRig(grid::LayerKind kind = grid::LayerKind::kLogOdds)
      : grid(obstacle_layer(kind)) {
    grid.recenter(0.0, 0.0);
  }
  std::uint32_t run(PlanarLidarIsm& ism, const sensor::LidarScan& s, const pose::PoseEstimate& p) {
    patch->reset(0);
    const std::uint32_t n = ism.insert(s, p, grid, *patch);
    grid.fuse(*patch);
    return n;
  }
};

sensor::LidarScan beams(std::initializer_list<std::pair<std::uint16_t, sensor::LidarBeam>> list) {
  sensor::LidarScan s;
  s.first_beam = 0;
  s.beam_count = 360;
  for (auto& b : s.beams) b.status = sensor::BeamStatus::kMissing;
  for (const auto& [k, b] : list) s.beams[k] = b;
  return s;
}

TEST(LidarPlanarIsm, FreeAlongTheRayOccupiedAtTheHitUnknownBeyond) {
  PlanarRig r;
  PlanarLidarIsm ism(planar_config());
  // Beam 180 = angle 0 (east); sensor at (0.05, 0.05), a hit at 3 m: x = 3.05 -> cell 30.
  const std::uint32_t n =
      r.run(ism, beams({{180, {3000, 0, sensor::BeamStatus::kValid}}}), pose_at(0.05, 0.05, 0));
  EXPECT_EQ(n, 31u);
  for (int i = 0; i < 30; ++i) EXPECT_EQ(r.grid.state(0, i, 0), grid::CellState::kFree) << i;
  EXPECT_EQ(r.grid.state(0, 30, 0), grid::CellState::kOccupied);
  EXPECT_NEAR(r.grid.probability(0, 30, 0), 0.7, 0.01);
  EXPECT_NEAR(r.grid.probability(0, 10, 0), 0.3, 0.01);
  EXPECT_EQ(r.grid.log_odds(0, 31, 0), 0);  // beyond: unknown
  EXPECT_EQ(r.grid.log_odds(0, 10, 1), 0);
  EXPECT_EQ(ism.counters().beams_hit.value(), 1u);
}

TEST(LidarPlanarIsm, MaxRangeAndNoReturnBeamsOnlyClear) {
  PlanarRig r;
  PlanarLidarIsm ism(planar_config());
  sensor::LidarScan s;
  s.beam_count = 360;
  for (std::size_t k = 0; k < 360; ++k) {
    s.beams[k] = k % 2 ? sensor::LidarBeam{9500, 0, sensor::BeamStatus::kValid}
                       // beyond max range (8 m)
                       : sensor::LidarBeam{0, 0, sensor::BeamStatus::kNoReturn};
  }
  r.run(ism, s, pose_at(0.0, 0.0, 0.3));
  EXPECT_EQ(r.grid.occupied_cells(0), 0);
  EXPECT_EQ(r.grid.state(0, 50, 0), grid::CellState::kFree);  // 5 m east
  EXPECT_EQ(r.grid.state(0, -50, 30), grid::CellState::kFree);
  EXPECT_EQ(r.grid.log_odds(0, 90, 0), 0);  // 9 m: beyond max range
  EXPECT_EQ(ism.counters().beams_clear.value(), 360u);
  EXPECT_EQ(ism.counters().beams_hit.value(), 0u);
  // Without no_return_clears a no-return is no information at all.
  PlanarConfig c = planar_config();
  c.no_return_clears = false;
  PlanarLidarIsm strict(c);
  PlanarRig r2;
  EXPECT_EQ(r2.run(strict, beams({{0, {0, 0, sensor::BeamStatus::kNoReturn}}}), pose_at(0, 0, 0)),
            0u);
}

TEST(LidarPlanarIsm, AHitWinsOverAnotherBeamsFreeInTheSameCell) {
  // Beam 180 hits a thin pole at 3 m; beam 181 (1 deg to the left) passes through the pole's
  // cell and returns at 6 m. The pole cell is occupied after the scan, whatever the beam order.
  for (const grid::LayerKind kind : {grid::LayerKind::kLogOdds, grid::LayerKind::kEvidence}) {
    for (int order = 0; order < 2; ++order) {
      PlanarConfig c = planar_config();
      c.geometry.mount.yaw_rad = 0.0;
      PlanarRig r(kind);
      PlanarLidarIsm ism(c);
      // From (0.05, 0.01): beam 181 at 1 deg is at y = 0.01 + 3.05 * 0.01745 = 0.063 at x = 3.05,
      // i.e. inside the pole cell (30, 0).
      sensor::LidarScan s = order == 0 ? beams({{180, {3000, 0, sensor::BeamStatus::kValid}},
                                                {181, {6000, 0, sensor::BeamStatus::kValid}}})
                                       : beams({{181, {6000, 0, sensor::BeamStatus::kValid}},
                                                {180, {3000, 0, sensor::BeamStatus::kValid}}});
      r.run(ism, s, pose_at(0.05, 0.01, 0));
      EXPECT_EQ(r.grid.state(0, 30, 0), grid::CellState::kOccupied) << order;
      EXPECT_EQ(r.grid.state(0, 20, 0), grid::CellState::kFree);
    }
  }
  std::string e;
  PlanarConfig bad = planar_config();
  bad.p_free = 0.2;  // more informative than p_occ = 0.7: free would erase hits
  EXPECT_FALSE(PlanarLidarIsm::validate(bad, e));
  EXPECT_TRUE(PlanarLidarIsm::validate(planar_config(), e)) << e;
  EXPECT_TRUE(PlanarLidarIsm::validate(PlanarConfig{}, e)) << e;  // the defaults
}

TEST(LidarPlanarIsm, RotatedMountAndPose) {
  PlanarConfig c = planar_config();
  c.geometry.mount = {1.0, 0.0, 0.5, 0.0, 0.0, kPi / 2};  // 1 m ahead, looking left
  PlanarRig r;
  PlanarLidarIsm ism(c);
  // Base at (0.05, 0.05) facing north: sensor at (0.05, 1.05) looking west; beam 180 = 2 m.
  r.run(ism, beams({{180, {2000, 0, sensor::BeamStatus::kValid}}}), pose_at(0.05, 0.05, kPi / 2));
  EXPECT_EQ(r.grid.state(0, -20, 10), grid::CellState::kOccupied);
  EXPECT_EQ(r.grid.state(0, -10, 10), grid::CellState::kFree);
}

TEST(LidarPlanarIsm, AFullPatchLosesFreeCellsNeverHits) {
  // 1081 beams x 25 m at 5 cm: far more free cells than one patch holds.
  grid::GridSpec spec = obstacle_layer();
  spec.resolution_m = 0.05;
  spec.side_cells = 1024;
  grid::SemanticGrid grid(spec);
  grid.recenter(0, 0);
  PlanarConfig c = planar_config();
  c.geometry.beam_count = 1081;
  c.geometry.start_angle_rad = -kPi;
  c.geometry.angle_increment_rad = 2 * kPi / 1081;
  c.geometry.max_range_m = 30.0;
  PlanarLidarIsm ism(c);
  sensor::LidarScan s;
  s.beam_count = 1081;
  for (auto& b : s.beams) b = {25000, 0, sensor::BeamStatus::kValid};
  auto patch = std::make_unique<grid::IsmPatch>();
  patch->reset(0);
  ism.insert(s, pose_at(0.01, 0.02, 0), grid, *patch);
  EXPECT_EQ(patch->size(), grid::IsmPatch::kMaxCells);
  EXPECT_GT(ism.counters().patch_full.value(), 0u);
  const grid::ProbU8 q_occ = grid::to_prob_u8(0.7);
  std::uint32_t hits = 0;
  for (std::uint32_t k = 0; k < patch->size(); ++k) hits += (*patch)[k].a == q_occ;
  EXPECT_EQ(hits, 1081u);
}

TEST(LidarPlanarIsm, InvalidPoseAndMissingBeamsWriteNothing) {
  PlanarRig r;
  PlanarLidarIsm ism(planar_config());
  pose::PoseEstimate p = pose_at(0, 0, 0);
  p.valid = false;
  EXPECT_EQ(r.run(ism, beams({{180, {3000, 0, sensor::BeamStatus::kValid}}}), p), 0u);
  EXPECT_EQ(ism.counters().pose_invalid.value(), 1u);
  EXPECT_EQ(r.run(ism, beams({}), pose_at(0, 0, 0)), 0u);
  EXPECT_EQ(ism.counters().beams_skipped.value(), 360u);
}

}  // namespace
}  // namespace fg::ism
