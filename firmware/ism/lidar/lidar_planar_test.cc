#include "ism/lidar/lidar_planar.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <numeric>
#include <random>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "core/math.h"
#include "ism/geometry.h"
#include "sensor/lidar_scan.h"

namespace fg::ism {
namespace {

using core::kPi;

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
    patch->reset(0, true);  // the planar ISM writes distinct cells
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

/// Beams [first, last] at `range_mm`, the others missing.
sensor::LidarScan fan(std::uint16_t first, std::uint16_t last, std::uint16_t range_mm) {
  sensor::LidarScan s = beams({});
  for (std::uint16_t k = first; k <= last; ++k)
    s.beams[k] = {range_mm, 0, sensor::BeamStatus::kValid};
  return s;
}

const std::int16_t kFreeOnce = grid::LogOddsTable()[grid::to_prob_u8(0.3)];
const std::int16_t kHitOnce = grid::LogOddsTable()[grid::to_prob_u8(0.7)];

TEST(LidarPlanarIsm, FreeInsideTheFanOccupiedAtTheHitsUnknownBeyond) {
  PlanarRig r;
  PlanarLidarIsm ism(planar_config());
  // Beams 170 .. 190 = -10 .. +10 deg around east, 3 m, from (0.05, 0.05): hits in column 30.
  const std::uint32_t n = r.run(ism, fan(170, 190, 3000), pose_at(0.05, 0.05, 0));
  EXPECT_GT(n, 100u);
  for (int i = 1; i < 29; ++i) EXPECT_EQ(r.grid.log_odds(0, i, 0), kFreeOnce) << i;  // once
  EXPECT_EQ(r.grid.log_odds(0, 30, 0), kHitOnce);
  EXPECT_EQ(r.grid.log_odds(0, 20, 2), kFreeOnce);  // 2 m east, 0.2 m north: inside
  EXPECT_EQ(r.grid.log_odds(0, 10, 5), 0);          // 27 deg: outside the fan
  EXPECT_EQ(r.grid.log_odds(0, 31, 0), 0);          // beyond: unknown
  EXPECT_EQ(r.grid.log_odds(0, 35, 0), 0);
  EXPECT_EQ(r.grid.log_odds(0, -5, 0), 0);  // behind the sensor
  // Every cell written exactly once: the grid holds one free or one hit increment, or nothing.
  std::int64_t free = 0;
  for (std::int64_t j = -128; j < 128; ++j) {
    for (std::int64_t i = -128; i < 128; ++i) {
      const std::int16_t l = r.grid.log_odds(0, i, j);
      ASSERT_TRUE(l == 0 || l == kFreeOnce || l == kHitOnce) << i << "," << j << ": " << l;
      free += l == kFreeOnce;
    }
  }
  // The fan's area: 20 deg of a 3 m disc, 1.57 m^2 = 157 cells at 0.1 m.
  EXPECT_NEAR(static_cast<double>(free), 157.0, 12.0);
  EXPECT_EQ(ism.counters().beams_hit.value(), 21u);
}

TEST(LidarPlanarIsm, NoReturnBeamsClearOnlyWhenConfigured) {
  sensor::LidarScan s;
  s.beam_count = 360;
  for (std::size_t k = 0; k < 360; ++k) {
    s.beams[k] = k % 2 ? sensor::LidarBeam{9500, 0, sensor::BeamStatus::kValid}
                       // beyond max range (8 m)
                       : sensor::LidarBeam{0, 0, sensor::BeamStatus::kNoReturn};
  }
  EXPECT_FALSE(PlanarConfig{}.no_return_clears);  // the safe default
  {
    PlanarRig r;
    PlanarLidarIsm strict(planar_config());
    EXPECT_EQ(r.run(strict, s, pose_at(0.0, 0.0, 0.3)), 0u);  // a dropout is no information
    EXPECT_EQ(strict.counters().beams_skipped.value(), 360u);
  }
  PlanarConfig c = planar_config();
  c.no_return_clears = true;
  PlanarLidarIsm ism(c);
  PlanarRig r;
  r.run(ism, s, pose_at(0.0, 0.0, 0.3));
  EXPECT_EQ(r.grid.occupied_cells(0), 0);
  EXPECT_EQ(r.grid.state(0, 50, 0), grid::CellState::kFree);  // 5 m east
  EXPECT_EQ(r.grid.state(0, -50, 30), grid::CellState::kFree);
  EXPECT_EQ(r.grid.log_odds(0, 90, 0), 0);  // 9 m: beyond max range
  EXPECT_EQ(ism.counters().beams_clear.value(), 360u);
  EXPECT_EQ(ism.counters().beams_hit.value(), 0u);
}

TEST(LidarPlanarIsm, ADropoutBreaksTheFanAndLeavesItsSectorUnknown) {
  PlanarRig r;
  PlanarLidarIsm ism(planar_config());
  sensor::LidarScan s = fan(0, 359, 5000);
  for (std::uint16_t k = 175; k <= 185; ++k) s.beams[k].status = sensor::BeamStatus::kMissing;
  s.beams[199].status = s.beams[201].status = sensor::BeamStatus::kMissing;  // 200 alone
  s.beams[300].status = sensor::BeamStatus::kNoReturn;  // a dropout: not cleared through
  r.run(ism, s, pose_at(0.05, 0.05, 0));
  EXPECT_EQ(r.grid.log_odds(0, 30, 0), 0);          // east, inside the missing sector
  EXPECT_EQ(r.grid.log_odds(0, 0, 30), kFreeOnce);  // north
  EXPECT_EQ(r.grid.log_odds(0, -30, 0), kFreeOnce);
  EXPECT_EQ(ism.counters().beams_isolated.value(), 1u);
  // Beam 200 (+20 deg) still marks its hit.
  EXPECT_EQ(r.grid.log_odds(
                0, static_cast<std::int64_t>(std::floor((0.05 + 5 * std::cos(0.349066)) / 0.1)),
                static_cast<std::int64_t>(std::floor((0.05 + 5 * std::sin(0.349066)) / 0.1))),
            kHitOnce);
}

TEST(LidarPlanarIsm, AHitWinsOverAnotherBeamsFreeInTheSameCell) {
  // Beam 180 hits a thin pole at 3 m; its neighbours pass beside it and return at 6 m: the
  // fan covers the pole's cell, which stays occupied, written once.
  for (const grid::LayerKind kind : {grid::LayerKind::kLogOdds, grid::LayerKind::kEvidence}) {
    PlanarRig r(kind);
    PlanarLidarIsm ism(planar_config());
    sensor::LidarScan s = fan(178, 182, 6000);
    s.beams[180] = {3000, 0, sensor::BeamStatus::kValid};
    r.run(ism, s, pose_at(0.05, 0.01, 0));
    EXPECT_EQ(r.grid.state(0, 30, 0), grid::CellState::kOccupied);
    EXPECT_EQ(r.grid.state(0, 20, 0), grid::CellState::kFree);
    EXPECT_EQ(r.grid.state(0, 45, 0), grid::CellState::kUnknown);  // in the pole's shadow
    EXPECT_EQ(r.grid.state(0, 50, 1), grid::CellState::kFree);     // beside it, 1.7 deg
  }
  std::string e;
  PlanarConfig bad = planar_config();
  bad.p_free = 0.2;  // more informative than p_occ = 0.7: free would outweigh hits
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
  r.run(ism, fan(178, 182, 2000), pose_at(0.05, 0.05, kPi / 2));
  EXPECT_EQ(r.grid.state(0, -20, 10), grid::CellState::kOccupied);
  EXPECT_EQ(r.grid.state(0, -10, 10), grid::CellState::kFree);
}

// The fill against its definition: a cell is free iff its centre is inside a triangle (sensor,
// end k, end k + 1) of neighbouring used beams and it is no hit cell; random scans with
// dropouts, misses and short returns, over the whole circle (beam 359 neighbours beam 0).
TEST(LidarPlanarIsm, FreeCellsAreExactlyTheCentresInsideTheFans) {
  std::mt19937 rng(5);
  std::uniform_int_distribution<int> range(300, 7900), status(0, 19);
  for (int round = 0; round < 20; ++round) {
    PlanarRig r;
    PlanarLidarIsm ism(planar_config());
    sensor::LidarScan s = fan(0, 359, 1000);
    for (auto& b : s.beams) {
      b.range_mm = static_cast<std::uint16_t>(range(rng));
      const int st = status(rng);
      b.status = st == 0 ? sensor::BeamStatus::kMissing
                         : (st == 1 ? sensor::BeamStatus::kNoReturn : sensor::BeamStatus::kValid);
    }
    const double ox = 0.013 + 0.1 * round / 20.0, oy = -0.021, yaw = 0.1 * round;
    r.run(ism, s, pose_at(ox, oy, yaw));
    struct P {
      double x, y;
    };
    std::vector<std::pair<P, P>> tris;
    std::set<std::pair<std::int64_t, std::int64_t>> hit_cells;
    auto end_of = [&](int k) {
      const double a = -kPi + k * 2 * kPi / 360 + yaw,
                   d = s.beams[static_cast<std::size_t>(k)].range_m();
      return P{ox + d * std::cos(a), oy + d * std::sin(a)};
    };
    auto used = [&](int k) {
      return k < 360 && s.beams[static_cast<std::size_t>(k)].status == sensor::BeamStatus::kValid;
    };
    for (int k = 0; k < 360; ++k) {
      if (!used(k)) continue;
      const P e = end_of(k);
      hit_cells.insert({static_cast<std::int64_t>(std::floor(e.x / 0.1)),
                        static_cast<std::int64_t>(std::floor(e.y / 0.1))});
      if (used((k + 1) % 360)) tris.push_back({e, end_of((k + 1) % 360)});  // a whole circle
    }
    auto inside = [&](double x, double y) {
      for (const auto& [a, b] : tris) {
        auto cross = [](P p, P q, double x_, double y_) {
          return (q.x - p.x) * (y_ - p.y) - (q.y - p.y) * (x_ - p.x);
        };
        const P o{ox, oy};
        const double c1 = cross(o, a, x, y), c2 = cross(a, b, x, y), c3 = cross(b, o, x, y);
        if ((c1 > 0 && c2 > 0 && c3 > 0) || (c1 < 0 && c2 < 0 && c3 < 0)) return true;
      }
      return false;
    };
    int wrong = 0;
    for (std::int64_t j = -90; j < 90; ++j) {
      for (std::int64_t i = -90; i < 90; ++i) {
        const std::int16_t l = r.grid.log_odds(0, i, j);
        const bool hit = hit_cells.count({i, j}) != 0;
        const bool want_free = !hit && inside((i + 0.5) * 0.1, (j + 0.5) * 0.1);
        ASSERT_TRUE(l == 0 || l == kFreeOnce || l == kHitOnce) << i << "," << j;
        if (hit) {
          ASSERT_EQ(l, kHitOnce) << i << "," << j;
        } else {
          wrong += (l == kFreeOnce) != want_free;
        }
      }
    }
    EXPECT_EQ(wrong, 0) << round;
  }
}

// The room: 541 beams over 270 deg to 20 m at 0.1 m cells. The daemon reserves
// max_spans() in the layer's patch; the fullest scan (every beam at 18 m) then fits whole.
PlanarConfig room_config() {
  PlanarConfig c;
  c.geometry.beam_count = 541;
  c.geometry.start_angle_rad = -0.75 * kPi;
  c.geometry.angle_increment_rad = 1.5 * kPi / 540;
  c.geometry.max_range_m = 20.0;
  c.resolution_m = 0.1;
  c.p_free = 0.3;  // one scan makes a cell free
  c.p_occ = 0.7;
  return c;
}

/// Many spans: pairs of beams at 10 m and 18 m in turn, so most rows cross ~100 notches.
sensor::LidarScan picket_fence() {
  sensor::LidarScan s;
  s.beam_count = 541;
  for (std::size_t k = 0; k < 541; ++k) {
    s.beams[k] = {static_cast<std::uint16_t>(k % 4 < 2 ? 18000 : 10000), 0,
                  sensor::BeamStatus::kValid};
  }
  return s;
}

TEST(LidarPlanarIsm, AConfiguredScanAlwaysFits) {
  grid::GridSpec spec = obstacle_layer();
  spec.side_cells = 512;
  grid::SemanticGrid grid(spec);
  const PlanarConfig c = room_config();
  std::string e;
  ASSERT_TRUE(PlanarLidarIsm::validate(c, e)) << e;
  EXPECT_LT(PlanarLidarIsm::max_spans(c), grid::IsmPatch::kMaxSpans);
  PlanarLidarIsm ism(c);
  auto patch = std::make_unique<grid::IsmPatch>();
  ism.reserve(*patch);
  sensor::LidarScan s = picket_fence();
  patch->reset(0, true);
  ism.insert(s, pose_at(0.01, 0.02, 0), grid, *patch);
  EXPECT_EQ(ism.counters().patch_full.value(), 0u);
  EXPECT_GT(patch->span_count(), grid::IsmPatch::kDefaultSpans);
  EXPECT_LE(patch->span_count(), PlanarLidarIsm::max_spans(c));
  // Every beam at 18 m: a 270 deg sector, 763 m^2 = 76.3 k cells, all free but the hits.
  for (auto& b : s.beams) b.range_mm = 18000;
  patch->reset(0, true);
  ism.insert(s, pose_at(0.01, 0.02, 0), grid, *patch);
  const grid::FuseResult f = grid.fuse(*patch);
  EXPECT_EQ(ism.counters().patch_full.value(), 0u);
  EXPECT_EQ(f.outside, 0u);
  EXPECT_NEAR(static_cast<double>(grid.free_cells(0)), 76341.0, 0.01 * 76341.0);
  EXPECT_EQ(grid.occupied_cells(0),
            static_cast<std::int64_t>(patch->size()) - static_cast<std::int64_t>(f.duplicates));
  // A configuration whose worst case exceeds what a patch may hold is refused, naming why.
  PlanarConfig fine = c;
  fine.resolution_m = 0.02;
  EXPECT_FALSE(PlanarLidarIsm::validate(fine, e));
  EXPECT_NE(e.find("grid.resolution_m = 0.02"), std::string::npos) << e;
}

TEST(LidarPlanarIsm, AFullPatchRefusesFreeSpansNeverHits) {
  grid::GridSpec spec = obstacle_layer();
  spec.side_cells = 512;
  grid::SemanticGrid grid(spec);
  PlanarLidarIsm ism(room_config());
  auto patch = std::make_unique<grid::IsmPatch>();  // kDefaultSpans: not reserved
  sensor::LidarScan s = picket_fence();
  auto reserved = std::make_unique<grid::IsmPatch>();
  ism.reserve(*reserved);
  reserved->reset(0, true);
  ism.insert(s, pose_at(0.01, 0.02, 0), grid, *reserved);
  ASSERT_EQ(ism.counters().patch_full.value(), 0u);
  const std::uint32_t hit_cells = reserved->size();
  EXPECT_GT(hit_cells, 500u);  // 541 beams, a few ending in one cell
  patch->reset(0, true);
  ism.insert(s, pose_at(0.01, 0.02, 0), grid, *patch);
  EXPECT_GT(ism.counters().patch_full.value(), 0u);
  EXPECT_EQ(patch->span_count(), grid::IsmPatch::kDefaultSpans);
  EXPECT_EQ(patch->size(), hit_cells);  // every hit
  // A grid finer than configured (scratch sized for 5 m cells): the free space is refused.
  PlanarConfig coarse = room_config();
  coarse.resolution_m = 5.0;
  PlanarLidarIsm wrong_grid(coarse);
  patch->reset(0, true);
  wrong_grid.insert(s, pose_at(0.01, 0.02, 0), grid, *patch);
  EXPECT_GT(wrong_grid.counters().patch_full.value(), 0u);
  EXPECT_EQ(patch->span_count(), 0u);
  EXPECT_EQ(patch->size(), hit_cells);
}

/// A 20 x 16 m room off the lattice with a box in it (walls along rows and columns: hundreds
/// of hits in a row, several beams in one cell), scanned as the bench does: 1 cm noise, mm
/// ranges, 0.5 % dropouts, no return beyond max range.
sensor::LidarScan room_scan(const PlanarConfig& c, const Eigen::Matrix3d& r_sensor,
                            const Eigen::Vector3d& origin, std::mt19937& rng) {
  struct Seg {
    double x0, y0, x1, y1;
  };
  std::vector<Seg> segs;
  auto box = [&](double x0, double y0, double x1, double y1) {
    const double d = 0.037;
    segs.push_back({x0 + d, y0 + d, x1 + d, y0 + d});
    segs.push_back({x1 + d, y0 + d, x1 + d, y1 + d});
    segs.push_back({x1 + d, y1 + d, x0 + d, y1 + d});
    segs.push_back({x0 + d, y1 + d, x0 + d, y0 + d});
  };
  box(-10.0, -8.0, 10.0, 8.0);
  box(3.0, -3.0, 4.2, -1.5);
  std::normal_distribution<double> noise(0.0, 0.01);
  std::bernoulli_distribution dropout(0.005);
  sensor::LidarScan s;
  s.beam_count = c.geometry.beam_count;
  for (std::uint16_t k = 0; k < s.beam_count; ++k) {
    const double a = c.geometry.start_angle_rad + k * c.geometry.angle_increment_rad;
    const Eigen::Vector3d d = r_sensor * Eigen::Vector3d(std::cos(a), std::sin(a), 0.0);
    double best = 1e9;
    for (const Seg& g : segs) {
      const double ex = g.x1 - g.x0, ey = g.y1 - g.y0, den = d.x() * ey - d.y() * ex;
      if (std::fabs(den) < 1e-12) continue;
      const double wx = g.x0 - origin.x(), wy = g.y0 - origin.y();
      const double t = (wx * ey - wy * ex) / den, u = (wx * d.y() - wy * d.x()) / den;
      if (t > 0.0 && u >= 0.0 && u <= 1.0) best = std::min(best, t);
    }
    const long mm = std::lround((best + noise(rng)) * 1000.0);
    const bool lost = dropout(rng) || mm >= 20000;
    s.beams[k] = {static_cast<std::uint16_t>(lost ? 0 : mm), 0,
                  lost ? sensor::BeamStatus::kNoReturn : sensor::BeamStatus::kValid};
  }
  return s;
}

// The patch of room scans against the definition, cell by cell: the entries are the distinct
// hit cells, the spans disjoint and exactly the cells whose centre is inside a triangle
// (sensor, end k, end k + 1) of neighbouring returns, less the hit cells. From poses all over
// the room, with the beams counter-clockwise and (upside-down mount) clockwise in the world:
// the row sort, the hit bitmap and the fill direction each see both orders.
TEST(LidarPlanarIsm, RoomScanPatchesAreTheDefinition) {
  grid::GridSpec spec = obstacle_layer();
  spec.side_cells = 512;
  grid::SemanticGrid grid(spec);
  grid.recenter(0.0, 0.0);
  const std::int64_t i0 = grid.window_i0(), j0 = grid.window_j0();
  const auto side = static_cast<std::size_t>(grid.side());
  auto patch = std::make_unique<grid::IsmPatch>();
  std::mt19937 rng(17);
  const struct {
    double x, y, yaw, roll;
  } cases[] = {{0.31, 0.22, 0.4, 0.0}, {-4.1, 2.7, 2.0, 0.0},
               {6.0, -5.0, -2.5, 0.0}, {0.05, 0.05, kPi / 2 + 0.0123, 0},
               {-8.5, 6.9, -0.7, 0.0}, {2.2, -1.3, 1.0, kPi},
               {-6.6, -4.4, 3.0, kPi}};
  for (const auto& t : cases) {
    PlanarConfig c = room_config();
    c.geometry.mount = {0.3, 0.0, 0.4, t.roll, 0.0, 0.0};
    PlanarLidarIsm ism(c);
    ism.reserve(*patch);
    const pose::PoseEstimate p = pose_at(t.x, t.y, t.yaw);
    const Eigen::Matrix3d r = rotation_rpy(0.0, 0.0, t.yaw);
    const Eigen::Matrix3d r_sensor = r * rotation_rpy(t.roll, 0.0, 0.0);
    const Eigen::Vector3d o = r * Eigen::Vector3d(0.3, 0.0, 0.4) + p.pose.position;
    const sensor::LidarScan s = room_scan(c, r_sensor, o, rng);
    patch->reset(0, true);
    ism.insert(s, p, grid, *patch);
    // The definition, as the ISM computes end points.
    struct P {
      double x, y;
    };
    std::vector<P> ends(541);
    std::vector<bool> used(541);
    std::set<std::pair<std::int64_t, std::int64_t>> hits;
    for (std::size_t k = 0; k < 541; ++k) {
      used[k] = s.beams[k].status == sensor::BeamStatus::kValid;
      const double a =
          c.geometry.start_angle_rad + static_cast<double>(k) * c.geometry.angle_increment_rad;
      const double bx = s.beams[k].range_m() * std::cos(a), by = s.beams[k].range_m() * std::sin(a);
      ends[k] = {r_sensor(0, 0) * bx + r_sensor(0, 1) * by + o.x(),
                 r_sensor(1, 0) * bx + r_sensor(1, 1) * by + o.y()};
      if (used[k]) {
        hits.insert({static_cast<std::int64_t>(std::floor(ends[k].x / 0.1)),
                     static_cast<std::int64_t>(std::floor(ends[k].y / 0.1))});
      }
    }
    std::vector<std::uint8_t> want(side * side, 0), got(side * side, 0);
    auto at = [&](std::int64_t i, std::int64_t j) {
      return static_cast<std::size_t>(j - j0) * side + static_cast<std::size_t>(i - i0);
    };
    auto cross = [](P a, P b, double x, double y) {
      return (b.x - a.x) * (y - a.y) - (b.y - a.y) * (x - a.x);
    };
    const P op{o.x(), o.y()};
    for (std::size_t k = 0; k + 1 < 541; ++k) {
      if (!used[k] || !used[k + 1]) continue;
      const P a = ends[k], b = ends[k + 1];
      const auto lo_i = static_cast<std::int64_t>(std::floor(std::min({op.x, a.x, b.x}) / 0.1));
      const auto hi_i = static_cast<std::int64_t>(std::floor(std::max({op.x, a.x, b.x}) / 0.1));
      const auto lo_j = static_cast<std::int64_t>(std::floor(std::min({op.y, a.y, b.y}) / 0.1));
      const auto hi_j = static_cast<std::int64_t>(std::floor(std::max({op.y, a.y, b.y}) / 0.1));
      for (std::int64_t j = lo_j; j <= hi_j; ++j) {
        for (std::int64_t i = lo_i; i <= hi_i; ++i) {
          const double x = (i + 0.5) * 0.1, y = (j + 0.5) * 0.1;
          const double c1 = cross(op, a, x, y), c2 = cross(a, b, x, y), c3 = cross(b, op, x, y);
          if ((c1 > 0 && c2 > 0 && c3 > 0) || (c1 < 0 && c2 < 0 && c3 < 0)) want[at(i, j)] = 1;
        }
      }
    }
    for (const auto& [i, j] : hits) want[at(i, j)] = 2;
    // The patch: each hit cell once as an entry, by rows then columns; spans disjoint.
    ASSERT_EQ(patch->size(), hits.size());
    for (std::uint32_t k = 0; k < patch->size(); ++k) {
      const grid::IsmPatch::Entry& e = (*patch)[k];
      ASSERT_EQ(hits.count({e.i, e.j}), 1u) << e.i << "," << e.j;
      if (k > 0) {
        const grid::IsmPatch::Entry& b = (*patch)[k - 1];
        ASSERT_TRUE(e.j > b.j || (e.j == b.j && e.i > b.i)) << k;
      }
      got[at(e.i, e.j)] = 2;
    }
    for (std::uint32_t k = 0; k < patch->span_count(); ++k) {
      const grid::IsmPatch::Span& sp = patch->span(k);
      for (std::int64_t i = sp.i; i < sp.i + static_cast<std::int64_t>(sp.n); ++i) {
        ASSERT_EQ(got[at(i, sp.j)], 0) << i << "," << sp.j;
        got[at(i, sp.j)] = 1;
      }
    }
    std::size_t wrong = 0, free = 0;
    for (std::size_t q = 0; q < want.size(); ++q) {
      wrong += want[q] != got[q];
      free += want[q] == 1;
    }
    EXPECT_EQ(wrong, 0u) << t.x << "," << t.y;
    EXPECT_GT(free, 10000u);  // most of the room
    EXPECT_EQ(ism.counters().patch_full.value(), 0u);
  }
}

TEST(LidarPlanarIsm, InvalidPoseAndMissingBeamsWriteNothing) {
  PlanarRig r;
  PlanarLidarIsm ism(planar_config());
  pose::PoseEstimate p = pose_at(0, 0, 0);
  p.valid = false;
  EXPECT_EQ(r.run(ism, fan(179, 181, 3000), p), 0u);
  EXPECT_EQ(ism.counters().pose_invalid.value(), 1u);
  EXPECT_EQ(r.run(ism, beams({}), pose_at(0, 0, 0)), 0u);
  EXPECT_EQ(ism.counters().beams_skipped.value(), 360u);
}

}  // namespace
}  // namespace fg::ism
