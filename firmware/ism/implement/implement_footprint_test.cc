#include "ism/implement/implement_footprint.h"

#include <gtest/gtest.h>

#include <cmath>

namespace fg::ism {
namespace {

using core::kPi;

ImplementGeometry twelve_metres() {
  ImplementGeometry g;
  g.section_count = 8;
  for (unsigned i = 0; i < 8; ++i) g.section_width_m[i] = 1.5;
  return g;
}

grid::GridSpec processed_layer_spec() {
  grid::GridSpec s;
  s.resolution_m = 0.2;
  s.side_cells = 256;
  s.layer_count = 1;
  s.layers[0].name = "processed";
  return s;
}

struct Rig {
  grid::CoverageMap global{{0.25, 2048, 2048}};
  grid::SemanticGrid local{processed_layer_spec()};
  ImplementFootprint fp{twelve_metres(), 0};

  /// Drives from (x, y) along yaw for `length` m in `step` m increments.
  pose::Pose2 drive(pose::Pose2 p, double length, double step, std::uint16_t on) {
    const int n = static_cast<int>(std::lround(length / step));
    for (int k = 0; k <= n; ++k) {
      pose::Pose2 q = p;
      q.x_m += std::cos(p.yaw_rad) * step * k;
      q.y_m += std::sin(p.yaw_rad) * step * k;
      local.recenter(q.x_m, q.y_m);
      fp.sweep(q, on, global, local);
      if (k == n) return q;
    }
    return p;
  }
};

TEST(ImplementFootprint, StraightPassCoversWidthTimesLength) {
  Rig r;
  r.drive({0.0, 0.0, kPi / 2}, 100.0, 0.4, 0xFF);
  EXPECT_NEAR(r.global.processed_area_m2(), 1200.0, 1200.0 * 0.005);
  EXPECT_EQ(r.global.overlap_cells(), 0);
}

TEST(ImplementFootprint, NoGapsAtSpeedAndNoDoubleCountOnCurves) {
  // 5 m steps (50 m/s at 10 Hz) along a 40 m radius curve: still one pass everywhere.
  Rig r;
  const double radius = 40.0;
  for (int k = 0; k <= 20; ++k) {
    const double a = 5.0 * k / radius;
    pose::Pose2 q{radius * (1 - std::cos(a)), radius * std::sin(a), kPi / 2 - a};
    r.fp.sweep(q, 0xFF, r.global, r.local);
  }
  EXPECT_EQ(r.global.overlap_cells(), 0);
  EXPECT_NEAR(r.global.processed_area_m2(), 12.0 * 100.0, 12.0);  // annulus sector = w x arc
}

TEST(ImplementFootprint, ReturnPassOverlappingByTwoMetres) {
  Rig r;
  r.drive({0.0, 0.0, kPi / 2}, 100.0, 0.4, 0xFF);
  r.fp.reset();
  r.drive({10.0, 100.0, -kPi / 2}, 100.0, 0.4, 0xFF);
  EXPECT_NEAR(r.global.processed_area_m2(), 2200.0, 2200.0 * 0.005);
  EXPECT_NEAR(r.global.overlap_area_m2(), 200.0, 200.0 * 0.01);
}

TEST(ImplementFootprint, PoseCorrectionsBackwardsAreNoOverlap) {
  // A straight pass whose map pose is pulled back 0.6 m every 2 m (late GNSS fixes), then
  // 10 s standing with +-0.1 m jitter along the heading: one pass everywhere.
  Rig r;
  for (int k = 0; k <= 250; ++k) {
    const double y = 0.4 * k - ((k % 5 == 4) ? 0.6 : 0.0);
    r.fp.sweep({0.0, y, kPi / 2}, 0xFF, r.global, r.local);
  }
  for (int k = 0; k < 100; ++k) {
    r.fp.sweep({0.0, 100.0 + ((k % 2) ? 0.1 : -0.1), kPi / 2}, 0xFF, r.global, r.local);
  }
  EXPECT_EQ(r.global.overlap_cells(), 0);
  EXPECT_NEAR(r.global.processed_area_m2(), 12.0 * 100.1, 12.0 * 100.1 * 0.005);
  EXPECT_GE(r.fp.counters().held_back.value(), 50u + 50u);
}

TEST(ImplementFootprint, ReversingKeepsTheFurthestEdge) {
  // 20 m forward, 5 m back, 10 m forward (sections on throughout): 25 m of strip, once.
  Rig r;
  pose::Pose2 p = r.drive({0.0, 0.0, kPi / 2}, 20.0, 0.5, 0xFF);
  for (int k = 1; k <= 10; ++k) r.fp.sweep({0.0, 20.0 - 0.5 * k, kPi / 2}, 0xFF, r.global, r.local);
  p.y_m = 15.0;
  r.drive(p, 10.0, 0.5, 0xFF);
  EXPECT_EQ(r.global.overlap_cells(), 0);
  EXPECT_NEAR(r.global.processed_area_m2(), 12.0 * 25.0, 12.0 * 25.0 * 0.005);
  // The way back to the edge (15 -> 20 m) is held too: 10 steps back + 10 forward.
  EXPECT_EQ(r.fp.counters().held_back.value(), 20u);
}

TEST(ImplementFootprint, ATurnAfterReversingRestartsTheEdgeWhereTheMachineIs) {
  // 20 m north, 5 m back (held at y = 20), then heading east at (0, 15) and 10 m east, sections
  // on throughout. The east strip (y 9..21) starts at x = 0: it adds 120 m2, 66 of them over
  // the north strip. Without the restart the first east sweep joins the held east-west edge at
  // y = 20 to the north-south edge at x = 0, counting ground between them a second time.
  Rig r;
  const pose::Pose2 p = r.drive({0.0, 0.0, kPi / 2}, 20.0, 0.5, 0xFF);
  for (int k = 1; k <= 10; ++k) r.fp.sweep({0.0, 20.0 - 0.5 * k, kPi / 2}, 0xFF, r.global, r.local);
  EXPECT_EQ(r.fp.counters().held_back.value(), 10u);
  r.drive({p.x_m, 15.0, 0.0}, 10.0, 0.5, 0xFF);
  EXPECT_EQ(r.fp.counters().restarted.value(), 1u);
  EXPECT_NEAR(r.global.processed_area_m2(), 240.0 + 120.0 - 66.0, 294.0 * 0.01);
  EXPECT_NEAR(r.global.overlap_area_m2(), 66.0, 66.0 * 0.03);
}

TEST(ImplementFootprint, SectionsOffProduceNoArea) {
  Rig r;
  pose::Pose2 p = r.drive({0.0, 0.0, kPi / 2}, 25.0, 0.5, 0xFF);
  p = r.drive(p, 50.0, 0.5, 0xF0);  // sections 1-4 (left half) off
  r.drive(p, 25.0, 0.5, 0xFF);
  EXPECT_NEAR(r.global.processed_area_m2(), 900.0, 900.0 * 0.005);
  // Left half at y = 50 is empty, right half processed (map origin is the centre cell).
  const grid::Lattice& lat = r.global.lattice();
  auto cell = [&](double x, double y) {
    return r.global.passes(static_cast<std::int64_t>(std::floor((x - lat.origin_x_m) / 0.25)),
                           static_cast<std::int64_t>(std::floor((y - lat.origin_y_m) / 0.25)));
  };
  EXPECT_EQ(cell(-3.0, 50.0), 0);
  EXPECT_EQ(cell(3.0, 50.0), 1);
  EXPECT_EQ(cell(-3.0, 10.0), 1);
  EXPECT_EQ(r.fp.counters().truncated.value(), 0u);
}

TEST(ImplementFootprint, WritesOnePatchPerSweepIntoTheLocalProcessedLayer) {
  Rig r;
  r.drive({0.0, 0.0, 0.0}, 10.0, 0.2, 0x01);  // east, only section 1 (left = north side)
  // Section 1 spans y in [4.5, 6] of a heading-east implement.
  auto local = [&](double x, double y) {
    return r.local.log_odds(0, static_cast<std::int64_t>(std::floor(x / 0.2)),
                            static_cast<std::int64_t>(std::floor(y / 0.2)));
  };
  EXPECT_EQ(local(5.0, 5.0), grid::LogOddsTable()[grid::to_prob_u8(0.9)]);  // exactly one update
  EXPECT_EQ(local(5.0, 3.0), 0);
  EXPECT_EQ(local(5.0, -5.0), 0);
  EXPECT_NEAR(r.local.occupied_area_m2(0), 1.5 * 10.0, 0.2 * 10.0);  // +- one row of cells
}

TEST(ImplementFootprint, FirstSweepAfterResetOnlyRecordsPose) {
  Rig r;
  r.fp.sweep({0, 0, kPi / 2}, 0xFF, r.global, r.local);
  r.fp.reset();
  r.fp.sweep({0, 50, kPi / 2}, 0xFF, r.global, r.local);
  EXPECT_EQ(r.global.processed_cells(), 0);
}

TEST(ImplementFootprint, GlobalAndLocalMapsFollowTheirOwnFrames) {
  // The global map in `map`, the local grid in `odom`: map = odom shifted by (60, 20) m.
  Rig r;
  pose::Transform2 map_from_odom{60.0, 20.0, 0.0};
  const grid::Lattice& lat = r.global.lattice();
  auto passes_at = [&](double x, double y) {
    return r.global.passes(
        static_cast<std::int64_t>(std::floor((x - lat.origin_x_m) / lat.resolution_m)),
        static_cast<std::int64_t>(std::floor((y - lat.origin_y_m) / lat.resolution_m)));
  };
  for (int k = 0; k <= 100; ++k) {
    const pose::Pose2 odom{0.0, 0.4 * k, kPi / 2};
    r.local.recenter(odom.x_m, odom.y_m);
    r.fp.sweep_local(odom, 0xFF, r.local);
    r.fp.sweep_global(odom, map_from_odom, 1, 0xFF, r.global);
  }
  EXPECT_NEAR(r.global.processed_area_m2(), 480.0, 480.0 * 0.01);  // 12 m x 40 m
  EXPECT_EQ(passes_at(60.1, 20.0 + 30.1), 1);
  EXPECT_EQ(passes_at(0.1, 30.1), 0);
  EXPECT_GT(r.local.log_odds(0, 0, static_cast<std::int64_t>(std::floor(30.0 / 0.2))), 0);

  // The map frame jumps by 1 m east (GNSS re-anchoring: a new epoch): the global sweep restarts
  // at the new place (nothing is swept across the jump), the local one goes on; the next step
  // is drawn in the new frame (x 55 .. 67).
  map_from_odom.x_m = 61.0;
  const double before = r.global.processed_area_m2();
  pose::Pose2 next{0.0, 40.4, kPi / 2};
  r.fp.sweep_local(next, 0xFF, r.local);
  r.fp.sweep_global(next, map_from_odom, 2, 0xFF, r.global);
  EXPECT_EQ(r.global.processed_area_m2(), before);
  EXPECT_EQ(r.fp.counters().jumped.value(), 1u);
  EXPECT_GT(r.local.log_odds(0, 0, static_cast<std::int64_t>(std::floor(40.3 / 0.2))), 0);
  next.y_m = 40.8;
  r.fp.sweep_global(next, map_from_odom, 2, 0xFF, r.global);
  EXPECT_EQ(passes_at(66.5, 60.6), 1);
  EXPECT_EQ(passes_at(54.5, 60.6), 0);
  EXPECT_EQ(r.global.overlap_cells(), 0);
  // Without a new epoch, a change of 5 m (GNSS back after a long outage) is a jump too.
  map_from_odom.x_m = 66.0;
  next.y_m = 41.2;
  r.fp.sweep_global(next, map_from_odom, 2, 0xFF, r.global);
  EXPECT_EQ(r.fp.counters().jumped.value(), 2u);
  EXPECT_EQ(passes_at(70.5, 61.0), 0);
}

TEST(ImplementFootprint, SmallCorrectionsOfTheMapFrameAreSweptAndBackwardOnesHeld) {
  // map->odom settles by 2 cm a step, forward then back (a late fix): one pass everywhere.
  Rig r;
  for (int k = 0; k <= 250; ++k) {
    const pose::Transform2 t{0.0, (k < 125 ? 0.02 * k : 0.02 * (250 - k)), 0.0};
    r.fp.sweep_global({0.0, 0.4 * k, kPi / 2}, t, 1, 0xFF, r.global);
  }
  EXPECT_EQ(r.global.overlap_cells(), 0);
  EXPECT_EQ(r.fp.counters().jumped.value(), 0u);
  EXPECT_NEAR(r.global.processed_area_m2(), 12.0 * 100.0, 12.0 * 100.0 * 0.005);
}

}  // namespace
}  // namespace fg::ism

#include "core/math.h"
#include "grid/coverage_prior.h"

namespace fg::ism {
namespace {

TEST(ImplementFootprint, WindowRoundTripWithTheGlobalLinkLosesAndAddsNothing) {
  // The daemon's wiring: the processed layer's prior is the global map. Drive a pass on a
  // diagonal (resolutions 0.2 / 0.25 m disagree at the edges), move the window far away and
  // back: the global area must not change, and the returning cells show as processed.
  Rig r;
  grid::CoveragePrior link(r.global, r.local.lattice(), grid::to_log_odds(0.9));
  r.local.set_prior(0, &link);
  r.drive({0.67, 0.0, 0.79}, 30.0, 0.4, 0xFF);
  const std::int64_t cells = r.global.processed_cells();
  EXPECT_NEAR(r.global.processed_area_m2(), 12.0 * 30.0, 12.0 * 0.5);
  r.local.recenter(400.0, 0.0);
  r.local.recenter(10.0, 10.0);
  EXPECT_EQ(r.global.processed_cells(), cells);
  EXPECT_EQ(r.global.overlap_cells(), 0);
  const grid::Lattice& lat = r.local.lattice();
  const auto i =
      static_cast<std::int64_t>(std::floor((0.67 + 10.0 * std::cos(0.79)) / lat.resolution_m));
  const auto j = static_cast<std::int64_t>(std::floor(10.0 * std::sin(0.79) / lat.resolution_m));
  EXPECT_EQ(r.local.state(0, i, j), grid::CellState::kOccupied);
}

}  // namespace
}  // namespace fg::ism
