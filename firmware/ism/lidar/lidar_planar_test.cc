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
