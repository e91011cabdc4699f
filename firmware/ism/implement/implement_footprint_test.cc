#include "ism/implement/implement_footprint.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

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

// ---- the probabilistic application model: the local layer's edges blurred by the pose's
// lateral uncertainty, held against a Monte-Carlo reference of the crisp sweep.

ImplementGeometry trailed_twelve_metres() {
  ImplementGeometry g = twelve_metres();
  g.offset_longitudinal_m = -3.0;  // a heading error moves the working line laterally too
  return g;
}

constexpr std::uint16_t kTwoRuns = 0xE7;  // sections 1-3 and 6-8: four outer edges

/// The chance (0..1) that local cell (i, j) was processed, read back from its log-odds.
double processed_chance(const grid::SemanticGrid& local, std::int64_t i, std::int64_t j,
                        double p_processed) {
  const double p = grid::to_probability(local.log_odds(0, i, j));
  return (p - 0.5) / (p_processed - 0.5);
}

/// A straight pass north along x = 0 from y = -10 to 10 m in 0.4 m steps.
void drive_local(ImplementFootprint& fp, grid::SemanticGrid& local, const PoseSpread& spread,
                 std::uint16_t on) {
  for (int k = 0; k <= 50; ++k) {
    const pose::Pose2 q{0.0, -10.0 + 0.4 * k, kPi / 2};
    local.recenter(q.x_m, 0.0);
    fp.sweep_local(q, on, local, spread);
  }
}

TEST(ImplementFootprint, BlurredEdgesFollowAMonteCarloReferenceOfTheCrispSweep) {
  const ImplementGeometry geometry = trailed_twelve_metres();
  const double sigma_lateral = 0.3;
  const double sigma_yaw = 0.02;
  const PoseSpread spread{sigma_lateral * sigma_lateral, 0.0, sigma_yaw * sigma_yaw};
  grid::SemanticGrid local{processed_layer_spec()};
  ImplementFootprint fp{geometry, 0};
  drive_local(fp, local, spread, kTwoRuns);

  // Reference: the crisp sweep of the same pass, every pose moved by one draw of the error
  // (lateral, yaw), counted in a pass-count map on the same 0.2 m cells: 1000 draws.
  constexpr int kDraws = 1000;
  constexpr int kBatch = 250;  // pass counts saturate at 255
  grid::CoverageMap counts{{0.2, 256, 256}};
  ImplementFootprint crisp{geometry, 0};
  std::mt19937 rng(7);
  std::normal_distribution<double> lateral(0.0, sigma_lateral);
  std::normal_distribution<double> yaw(0.0, sigma_yaw);
  const grid::Lattice& lat = local.lattice();
  const grid::Lattice& clat = counts.lattice();
  const auto j_row = static_cast<std::int64_t>(std::floor(0.1 / lat.resolution_m));  // y = 0.1
  std::vector<int> covered(80, 0);  // cells x = -8 .. 8 m
  for (int batch = 0; batch < kDraws / kBatch; ++batch) {
    counts.clear();
    for (int d = 0; d < kBatch; ++d) {
      const double e = lateral(rng);
      const double t = yaw(rng);
      crisp.reset_global();
      for (int k = 0; k <= 50; ++k) {
        // heading north: the left normal is -x
        const pose::Pose2 q{-e, -10.0 + 0.4 * k, kPi / 2 + t};
        crisp.sweep_global(q, pose::Transform2{}, 0, kTwoRuns, counts);
      }
    }
    for (int c = 0; c < 80; ++c) {
      const double x = -8.0 + 0.2 * (c + 0.5);
      const auto ci = static_cast<std::int64_t>(std::floor((x - clat.origin_x_m) / 0.2));
      const auto cj = static_cast<std::int64_t>(std::floor((0.1 - clat.origin_y_m) / 0.2));
      covered[static_cast<std::size_t>(c)] += counts.passes(ci, cj);
    }
  }
  int soft = 0;
  double worst = 0.0;
  for (int c = 0; c < 80; ++c) {
    const double x = -8.0 + 0.2 * (c + 0.5);
    const auto i = static_cast<std::int64_t>(std::floor((x - lat.origin_x_m) / lat.resolution_m));
    const double reference = covered[static_cast<std::size_t>(c)] / static_cast<double>(kDraws);
    const double isM = processed_chance(local, i, j_row, geometry.processed_probability);
    worst = std::max(worst, std::abs(isM - reference));
    if (reference > 0.05 && reference < 0.95) ++soft;
  }
  std::printf("blur against the Monte-Carlo reference: worst difference %.3f, %d soft cells\n",
              worst, soft);
  // 1000 draws: the reference's standard error is at most 0.016; a ProbU8 step is 0.01 here
  EXPECT_LT(worst, 0.06);
  EXPECT_GE(soft, 4 * 2);  // sigma 0.31 m = 1.5 cells: at least two soft cells an edge
}

TEST(ImplementFootprint, BlurBelowHalfACellIsTheCrispSweep) {
  // RTK: sigma 3 cm on 0.2 m cells
  grid::SemanticGrid blurred{processed_layer_spec()};
  grid::SemanticGrid crisp{processed_layer_spec()};
  ImplementFootprint a{trailed_twelve_metres(), 0};
  ImplementFootprint b{trailed_twelve_metres(), 0};
  drive_local(a, blurred, {0.03 * 0.03, 0.0, 0.001 * 0.001}, kTwoRuns);
  drive_local(b, crisp, {}, kTwoRuns);
  const std::int64_t i0 = crisp.window_i0();
  const std::int64_t j0 = crisp.window_j0();
  int processed = 0;
  for (std::int64_t j = j0; j < j0 + crisp.side(); ++j) {
    for (std::int64_t i = i0; i < i0 + crisp.side(); ++i) {
      ASSERT_EQ(blurred.log_odds(0, i, j), crisp.log_odds(0, i, j)) << i << "," << j;
      processed += crisp.log_odds(0, i, j) > 0;
    }
  }
  EXPECT_GT(processed, 1000);
}

TEST(ImplementFootprint, BlurIsCappedAndNothingLiesBeyondThreeSigma) {
  // Dead reckoning for minutes: sigma 5 m, capped at blur_max_sigma_m = 1 m.
  const ImplementGeometry geometry = trailed_twelve_metres();
  grid::SemanticGrid local{processed_layer_spec()};
  ImplementFootprint fp{geometry, 0};
  drive_local(fp, local, {25.0, 0.0, 0.0}, 0xFF);
  const grid::Lattice& lat = local.lattice();
  const auto j = static_cast<std::int64_t>(std::floor(0.1 / lat.resolution_m));
  const auto chance_at = [&](double x) {
    const auto i = static_cast<std::int64_t>(std::floor((x - lat.origin_x_m) / lat.resolution_m));
    return processed_chance(local, i, j, geometry.processed_probability);
  };
  // the right edge at x = +6 m (heading north, section 8 east): Phi(-1) = 0.16 one sigma out
  EXPECT_NEAR(chance_at(6.0 + 1.0 + 0.1), 0.16, 0.03);
  EXPECT_NEAR(chance_at(6.0 - 1.0 - 0.1), 0.84, 0.03);
  EXPECT_NEAR(chance_at(0.1), 1.0, 0.01);
  EXPECT_EQ(chance_at(6.0 + 3.3), 0.0);  // beyond the band: untouched
}

}  // namespace
}  // namespace fg::ism
