#include "app/daemon.h"

#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <cstdio>

#include "app/daemon_test_support.h"
#include "core/math.h"
#include "j1939/id.h"
#include "pose/sensor_pose.h"

namespace fg::app {
namespace {

class DaemonTest : public ::testing::Test {
 protected:
  /// Runs cycles every 10 ms for `duration_us`, feeding the tractor every 100 ms if `feed`.
  void run(core::TimeUs duration_us, bool feed = true) {
    rig_.feed_tractor = feed;
    rig_.run(
        static_cast<int>((duration_us + rig_.kCycleUs - 1) / rig_.kCycleUs), [](int) {},
        [this](int) {
          for (std::size_t i = 0; i < port_.sent_count(); ++i) record(port_.sent(i));
        });
  }
  void record(const bus::CanFrame& f) {
    const j1939::Id id = j1939::decode_id(f.id);
    if (id.pgn == j1939::kPgnHeartbeat) ++heartbeats_;
    if (id.pgn == proto::kPgnProcessedAreaStatus) {
      ++statuses_;
      proto::decode_processed_area_status(f, last_status_);
    }
    if (id.pgn == proto::kPgnDiagnostics) {
      ++diagnostics_;
      proto::decode_diagnostics(f, last_diag_);
    }
  }

  testing::DaemonRig<bus::FakeCanPort> rig_{testing::no_gnss_config()};
  core::FakeClock& clock_ = rig_.clock;
  bus::FakeCanPort& port_ = rig_.isobus;
  Daemon& daemon_ = rig_.daemon();
  testing::Tractor& tractor_ = rig_.tractor;
  int heartbeats_ = 0, statuses_ = 0, diagnostics_ = 0;
  proto::ProcessedAreaStatus last_status_;
  proto::Diagnostics last_diag_;
};

TEST_F(DaemonTest, ClaimsThenPublishesAtTheirRates) {
  daemon_.start(clock_.now_us());
  run(400'000, false);
  ASSERT_TRUE(daemon_.claimer().claimed());
  EXPECT_EQ(daemon_.claimer().address(), 128);
  heartbeats_ = statuses_ = diagnostics_ = 0;
  run(5'000'000, false);
  EXPECT_EQ(heartbeats_, 50);
  EXPECT_EQ(statuses_, 25);
  EXPECT_EQ(diagnostics_, 5);
  EXPECT_EQ(last_diag_.section_count, 8);
  EXPECT_FALSE(last_diag_.pose_valid);
}

TEST_F(DaemonTest, StraightPassMapsTwelveMetresTimesDistance) {
  daemon_.start(clock_.now_us());
  run(25'000'000);  // 4 m/s for 25 s = 100 m
  EXPECT_NEAR(daemon_.coverage().processed_area_m2(), 1200.0, 12.0);
  EXPECT_EQ(daemon_.coverage().overlap_cells(), 0);
  EXPECT_NEAR(last_status_.processed_area_m2, 1200.0, 24.0);  // up to 200 ms old
  EXPECT_EQ(last_status_.sections_on, 0xFF);
  EXPECT_TRUE(last_diag_.pose_valid);
  EXPECT_TRUE(last_diag_.mapping_active);
  EXPECT_EQ(daemon_.counters().rx_malformed.value(), 0u);
  EXPECT_EQ(daemon_.counters().rx_not_available.value(), 0u);
}

TEST_F(DaemonTest, SectionsOffProduceNoArea) {
  daemon_.start(clock_.now_us());
  tractor_.sections_on = 0;
  run(10'000'000);
  EXPECT_EQ(daemon_.coverage().processed_cells(), 0);
  tractor_.sections_on = 0x0F;
  run(10'000'000);
  EXPECT_NEAR(daemon_.coverage().processed_area_m2(), 6.0 * 40.0, 6.0);
}

TEST_F(DaemonTest, GarbageChangesOnlyCounters) {
  daemon_.start(clock_.now_us());
  run(2'000'000);
  const double area_before = daemon_.coverage().processed_area_m2();
  const pose::Ekf::StateVector state_before = daemon_.estimator().state();
  const std::uint64_t speed_updates_before = daemon_.estimator().counters().speed_updates.value();
  const std::uint64_t heading_updates_before =
      daemon_.estimator().counters().heading_updates.value();
  bus::CanFrame short_wbsd = proto::encode_wbsd({}, 0xF0);
  short_wbsd.len = 5;
  bus::CanFrame wild_heading = proto::encode_vehicle_heading({}, 0x1C);
  wild_heading.data[1] = 0x00;
  wild_heading.data[2] = 0xF6;  // 62976 x 1e-4 rad > 2 pi
  proto::WheelBasedSpeedDistance na;
  bus::CanFrame na_wbsd = proto::encode_wbsd(na, 0xF0);  // speed and distance n.a.
  bus::CanFrame unknown;
  unknown.id = j1939::encode_id({6, 0xFEF1, 0x00, 0xFF});
  unknown.len = 8;
  bus::CanFrame standard;
  standard.extended = false;
  standard.id = 0x123;
  standard.len = 8;
  for (const auto& f : {short_wbsd, wild_heading, na_wbsd, unknown, standard}) port_.inject(f);
  daemon_.cycle(clock_.now_us());
  EXPECT_EQ(daemon_.counters().rx_malformed.value(), 2u);
  EXPECT_EQ(daemon_.counters().rx_not_available.value(), 1u);
  EXPECT_EQ(daemon_.counters().rx_unknown_pgn.value(), 2u);
  EXPECT_EQ(daemon_.coverage().processed_area_m2(), area_before);
  // Nothing reached the estimator: it only predicted over the 10 ms of the cycle.
  EXPECT_EQ(daemon_.estimator().state()(pose::Ekf::kV), state_before(pose::Ekf::kV));
  EXPECT_EQ(daemon_.estimator().counters().speed_updates.value(), speed_updates_before);
  EXPECT_EQ(daemon_.estimator().counters().heading_updates.value(), heading_updates_before);
}

TEST_F(DaemonTest, StalePoseStopsMappingAndResumesWithoutBridging) {
  daemon_.start(clock_.now_us());
  run(5'000'000);
  const double area = daemon_.coverage().processed_area_m2();
  const std::uint64_t faults = daemon_.estimator().counters().pose_invalidations.value();
  run(2'000'000, false);  // bus silent: nothing is mapped beyond the last speed reading
  EXPECT_FALSE(daemon_.mapping_active());
  EXPECT_FALSE(last_diag_.pose_valid);
  EXPECT_EQ(daemon_.coverage().processed_area_m2(), area);
  EXPECT_EQ(daemon_.estimator().counters().pose_invalidations.value(), faults + 1);
  run(5'000'000);  // resumes where it stopped: 20 m more, nothing swept across the gap
  EXPECT_TRUE(daemon_.mapping_active());
  EXPECT_EQ(daemon_.estimator().counters().resumes.value(), 1u);
  EXPECT_NEAR(daemon_.coverage().processed_area_m2(), area + 12.0 * 20.0, 12.0 * 1.0);
}

TEST_F(DaemonTest, UsesOneSourcePerInputAndCountsOthers) {
  daemon_.start(clock_.now_us());
  run(2'000'000);
  const double area = daemon_.coverage().processed_area_m2();
  // A second odometer (another source address) 40 m ahead must not move the pose.
  proto::WheelBasedSpeedDistance w;
  w.speed_valid = w.distance_valid = true;
  w.speed_mps = 4.0;
  w.distance_m = tractor_.distance_m + 2.0;
  w.direction = proto::Direction::kForward;
  port_.inject(proto::encode_wbsd(w, 0x2A));
  proto::ProcessData pd;
  pd.ddi = proto::kDdiActualCondensedWorkState1To16;
  pd.value = 0;  // a second boom reporting all off
  port_.inject(proto::encode_process_data(pd, 0x99, 0xFF));
  run(20'000, false);
  EXPECT_EQ(daemon_.counters().rx_foreign_source.value(), 2u);
  EXPECT_EQ(daemon_.sections_on(clock_.now_us()), 0xFF);
  EXPECT_EQ(daemon_.coverage().processed_area_m2(), area);
}

TEST_F(DaemonTest, SectionStatesFlaggedErrorAreIgnored) {
  daemon_.start(clock_.now_us());
  run(1'000'000);
  proto::ProcessData pd;
  pd.ddi = proto::kDdiActualCondensedWorkState1To16;
  pd.value = static_cast<std::int32_t>(0xFFFF0000u | 0x5556u);  // section 1 "error", rest on
  port_.inject(proto::encode_process_data(pd, 0x86, 0xFF));
  run(20'000, false);
  EXPECT_EQ(daemon_.counters().rx_not_available.value(), 1u);
  EXPECT_EQ(daemon_.sections_on(clock_.now_us()), 0xFF);  // the last good states stand
}

TEST_F(DaemonTest, SectionSwitchAppliesAtItsReceiveTime) {
  // Eight ticks arrive in one cycle, stamped 100 ms apart: the sweep up to the switch (in
  // tick 5) uses the old states, the rest the new ones, although all are drained at once.
  daemon_.start(clock_.now_us());
  tractor_.sections_on = 0;
  run(1'000'000);
  const core::TimeUs t0 = clock_.now_us();
  for (int k = 1; k <= 4; ++k) tractor_.tick(port_, 100'000, t0 + 100'000 * k);  // off
  tractor_.sections_on = 0xFF;
  for (int k = 5; k <= 8; ++k) tractor_.tick(port_, 100'000, t0 + 100'000 * k);  // on
  clock_.advance_us(810'000);
  daemon_.cycle(clock_.now_us());
  // On from tick 5 to the last speed reading (tick 8): 0.3 s x 4 m/s = 1.2 m; one sweep per
  // cycle with the final states would give 3.2 m.
  EXPECT_NEAR(daemon_.coverage().processed_area_m2(), 12.0 * 1.2, 12.0 * 0.1);
  EXPECT_EQ(daemon_.counters().steps_coalesced.value(), 0u);
}

TEST_F(DaemonTest, AFloodOfSectionSwitchesIsSweptInBoundedSteps) {
  daemon_.start(clock_.now_us());
  run(1'000'000);
  const double area = daemon_.coverage().processed_area_m2();
  // 20 switches in one cycle (a chattering boom), stamped 5 ms apart after a speed reading.
  const core::TimeUs t0 = clock_.now_us();
  tractor_.tick(port_, 100'000, t0 + 1'000);
  for (int k = 0; k < 20; ++k) {
    proto::ProcessData pd;
    pd.element_number = 1;
    pd.ddi = proto::kDdiActualCondensedWorkState1To16;
    const std::uint32_t states = (k % 2 == 0) ? 0xFFFF0000u : 0xFFFF5555u;  // off / on
    pd.value = static_cast<std::int32_t>(states);
    testing::Tractor::inject(port_, proto::encode_process_data(pd, 0x86, 0xFF),
                             t0 + 2'000 + 5'000 * static_cast<core::TimeUs>(k));
  }
  clock_.advance_us(100'000);
  daemon_.cycle(clock_.now_us());
  // 20 sweeps at the switches: 7 kept, the other 13 merged into the 8th (12 merges).
  EXPECT_EQ(daemon_.counters().steps_coalesced.value(), 12u);
  // Never more than the whole implement over the distance driven (4 m/s x 0.1 s).
  EXPECT_LE(daemon_.coverage().processed_area_m2() - area, 12.0 * 0.4 + 1.0);
}

TEST_F(DaemonTest, PassesOffTheGlobalMapAreCounted) {
  Config c = testing::no_gnss_config();
  c.global_map.width_cells = 64;  // 16 m x 16 m around the start
  c.global_map.height_cells = 64;
  testing::DaemonRig<bus::FakeCanPort> rig(c, false, 1);
  Daemon& d = rig.daemon();
  rig.start();
  rig.run(500);  // 20 m north: off the map after ~8 m
  EXPECT_GT(d.coverage().passes_outside(), 100u);
  EXPECT_LE(d.coverage().processed_area_m2(), 16.0 * 16.0);
}

TEST_F(DaemonTest, DrainLimitBoundsTheReceiveStage) {
  daemon_.start(clock_.now_us());
  bus::CanFrame unknown;
  unknown.id = j1939::encode_id({6, 0xFEF1, 0x00, 0xFF});
  unknown.len = 8;
  bus::BasicFakeCanPort<256, 64> busy;
  Daemon d(testing::no_gnss_config(), busy, nullptr, clock_);
  for (int k = 0; k < 200; ++k) busy.inject(unknown);
  d.cycle(clock_.now_us());
  EXPECT_EQ(d.counters().rx_unknown_pgn.value(),
            static_cast<std::uint32_t>(Daemon::kMaxRxFramesPerCycle));
  EXPECT_EQ(d.counters().rx_budget_hits.value(), 1u);
  EXPECT_EQ(busy.pending(), 200u - Daemon::kMaxRxFramesPerCycle);
}

TEST(DaemonGnss, GnssAnchorsTheGlobalMapNotTheLocalGrid) {
  testing::DaemonRig<> rig(
      testing::DaemonRig<>::config_from("[pose]\norigin_latitude_deg = 52.0\norigin_longitude_deg "
                                        "= 10.0\norigin_height_m = 100.0\n"));
  Daemon& d = rig.daemon();
  testing::Navigation& nav = rig.nav;
  rig.feed_navigation = true;
  nav.start_east_m = 100.0;  // the machine starts 100 m east and 50 m south of the origin
  nav.start_north_m = -50.0;
  rig.start();
  auto run = [&](int cycles) { rig.run(cycles); };
  run(2'500);  // 100 m north
  const grid::CoverageMap& g = d.coverage();
  const grid::Lattice& lat = g.lattice();
  auto passes_at = [&](double x, double y) {
    return g.passes(static_cast<std::int64_t>(std::floor((x - lat.origin_x_m) / lat.resolution_m)),
                    static_cast<std::int64_t>(std::floor((y - lat.origin_y_m) / lat.resolution_m)));
  };
  EXPECT_NEAR(g.processed_area_m2(), 1200.0, 12.0);
  EXPECT_EQ(passes_at(100.1, 0.1), 1);  // in the map frame, where GNSS put it
  EXPECT_EQ(passes_at(0.1, 50.1), 0);   // not where odom would have it
  const pose::Transform2Estimate m = d.estimator().map_from_odom();
  ASSERT_TRUE(m.valid);
  EXPECT_NEAR(m.transform.x_m, 100.0, 0.05);
  EXPECT_NEAR(m.transform.y_m, -50.0, 0.05);
  EXPECT_GT(d.estimator().counters().gnss_updates.value(), 200u);  // 129025 at 10 Hz
  const grid::SemanticGrid& local = d.local_grid();
  auto processed_local = [&](double x, double y) {
    return local.log_odds(d.processed_layer(), static_cast<std::int64_t>(std::floor(x / 0.2)),
                          static_cast<std::int64_t>(std::floor(y / 0.2)));
  };
  EXPECT_GT(processed_local(0.1, 95.1), 0);  // the local grid stays in odom

  // GNSS jumps 3 m east (a new correction source): gated, then map->odom re-anchors; the
  // global map continues at the new place, the pose never went invalid.
  nav.offset_east_m = 3.0;
  int cycles = 0;
  while (d.estimator().counters().gnss_resets.value() == 0 && cycles < 1'000) {
    run(1);
    ++cycles;
  }
  ASSERT_EQ(d.estimator().counters().gnss_resets.value(), 1u);
  run(2);
  // The re-anchor moved the window on the map: the local processed layer shows what the map
  // holds under each cell's new place, also for the cells that entered before it.
  {
    const pose::Transform2 t = d.estimator().map_from_odom().transform;
    const double res = local.lattice().resolution_m;
    int disagree = 0, processed = 0;
    for (std::int64_t j = local.window_j0(); j < local.window_j0() + local.side(); ++j) {
      for (std::int64_t i = local.window_i0(); i < local.window_i0() + local.side(); ++i) {
        const pose::Pose2 c = t.apply({(static_cast<double>(i) + 0.5) * res,
                                       (static_cast<double>(j) + 0.5) * res, 0.0});
        const bool in_map = passes_at(c.x_m, c.y_m) > 0;
        if ((passes_at(c.x_m - res, c.y_m) > 0) != in_map ||
            (passes_at(c.x_m + res, c.y_m) > 0) != in_map)
          continue;  // a swath edge
        processed += in_map ? 1 : 0;
        disagree += (local.log_odds(d.processed_layer(), i, j) > 0) != in_map ? 1 : 0;
      }
    }
    EXPECT_GT(processed, 5'000);
    EXPECT_EQ(disagree, 0);
  }
  run(1'000 - cycles - 2);  // 40 m
  EXPECT_EQ(d.estimator().counters().gnss_resets.value(), 1u);
  EXPECT_NEAR(d.estimator().map_from_odom().transform.x_m, 103.0, 0.05);
  EXPECT_EQ(d.estimator().counters().pose_invalidations.value(), 0u);
  // 30 m on (odom y 130 = map y 80) the swath spans x 97..109 in the map, no longer 94..106.
  EXPECT_EQ(passes_at(97.2, 80.0), 1);
  EXPECT_EQ(passes_at(94.2, 80.0), 0);
  EXPECT_NEAR(g.processed_area_m2(), 1200.0 + 12.0 * 40.0, 12.0 * 3.0 + 12.0);
  EXPECT_GT(processed_local(0.1, 135.1), 0);  // the local grid did not jump
}

/// A 60 m drive north with GNSS of `method` (fixes with noise of `noise_m`) on 5 cm cells; the
/// local processed layer's chance of "processed" across the right edge at odom y = 50 m, from
/// x = 5 to 7 m (the edge at 6 m), and the lateral sigma the estimator reports.
constexpr double kEdgeCellM = 0.05;
struct EdgeProfile {
  std::array<double, 40> chance{};
  double sigma_m = 0.0;
};

EdgeProfile edge_after_a_drive(proto::GnssMethod method, double noise_m) {
  testing::DaemonRig<> rig(testing::DaemonRig<>::config_from(
      "[pose]\norigin_latitude_deg = 52.0\norigin_longitude_deg = 10.0\norigin_height_m = "
      "100.0\n[grid]\nresolution_m = 0.05\nsize_cells = 1024\n"));
  Daemon& d = rig.daemon();
  rig.feed_navigation = true;
  rig.nav.method = method;
  rig.nav.noise_m = noise_m;
  rig.start();
  rig.run(1'500);  // 60 m north at 4 m/s
  EdgeProfile out;
  const grid::SemanticGrid& local = d.local_grid();
  const auto j = static_cast<std::int64_t>(std::floor(50.01 / kEdgeCellM));
  for (std::size_t c = 0; c < out.chance.size(); ++c) {
    const double x = 5.0 + kEdgeCellM * (static_cast<double>(c) + 0.5);
    const auto i = static_cast<std::int64_t>(std::floor(x / kEdgeCellM));
    const double p = grid::to_probability(local.log_odds(d.processed_layer(), i, j));
    out.chance[c] = (p - 0.5) / (0.9 - 0.5);
  }
  const pose::PoseEstimate e = d.estimator().map_pose(rig.clock.now_us());
  out.sigma_m = std::sqrt(e.covariance(0, 0));  // heading north: the lateral axis is x
  return out;
}

TEST(DaemonGnss, TheLocalProcessedLayerIsBlurredByThePoseSigmaNotAtRtk) {
  // RTK fixed (3 cm): below half a cell, the edge is crisp, every cell 0 or 1.
  const EdgeProfile rtk = edge_after_a_drive(proto::GnssMethod::kRtkFixed, 0.0);
  for (const double c : rtk.chance)
    EXPECT_TRUE(std::abs(c) < 0.01 || std::abs(c - 1.0) < 0.01) << c;
  EXPECT_LT(rtk.sigma_m, 0.1);
  // DGNSS (0.7 m a fix, noisy): the edge softens by the estimator's own sigma. The 16 % and
  // 84 % points of Phi lie one sigma either side of the edge.
  const EdgeProfile dgnss = edge_after_a_drive(proto::GnssMethod::kDgnssFix, 0.5);
  ASSERT_GT(dgnss.sigma_m, 2.0 * kEdgeCellM);
  const auto crossing = [&](double level) {  // x where the chance falls through `level`
    for (std::size_t c = 1; c < dgnss.chance.size(); ++c) {
      const double a = dgnss.chance[c - 1];
      const double b = dgnss.chance[c];
      if (a >= level && b < level) {
        return 5.0 + kEdgeCellM * (static_cast<double>(c) + (a - level) / (a - b) - 0.5);
      }
    }
    return -1.0;
  };
  const double width = crossing(0.16) - crossing(0.84);
  std::printf("DGNSS: estimator sigma %.3f m, edge 84-16 %% width %.3f m (2 sigma %.3f)\n",
              dgnss.sigma_m, width, 2.0 * dgnss.sigma_m);
  EXPECT_NEAR(width, 2.0 * dgnss.sigma_m, kEdgeCellM + 0.15 * dgnss.sigma_m);
  EXPECT_NEAR(crossing(0.5), 6.0, kEdgeCellM);  // centred on the crisp edge (odom: no GNSS noise)
}

}  // namespace
}  // namespace fg::app

#include "proto/lidar_frames.h"

namespace fg::app {
namespace {

/// Runs a 2 s drive north at 4 m/s with a downward LiDAR (541 beams, mounted 2 m up at the
/// front, pitched 30 deg down, every beam on flat ground classed crop) and returns the daemon's
/// crop layer's occupied cell count; `model` is lidar.model.
struct LidarRun {
  std::int64_t crop_cells = 0;      ///< crop layer occupied
  std::int64_t informed_cells = 0;  ///< crop layer not unknown
  std::int64_t ground_cells = 0;    ///< ground layer occupied
  std::uint32_t scans_mapped = 0;
  double min_y = 1e9, max_y = -1e9;
};

LidarRun run_lidar(const std::string& model, std::uint8_t class_id = 2,
                   const std::string& extra = "") {
  const std::string text = R"(
[grid]
resolution_m = 0.1
size_cells = 512
[[grid.layers]]
name = "processed"
[[grid.layers]]
name = "crop"
[[grid.layers]]
name = "ground"
[lidar]
enabled = true
beam_count = 541
start_angle_deg = -45
increment_deg = 0.16666667
mount_x_m = 1.5
mount_z_m = 2.0
mount_pitch_deg = 30
sigma_range_m = 0.02
sigma_pitch_deg = 1.0
sigma_beam_deg = 0.3
crop_layer = "crop"
ground_layer = "ground"
model = ")" + model + "\"\n" +
                           extra;
  testing::DaemonRig<> rig(testing::DaemonRig<>::config_from(text), true, 1);
  Daemon& d = rig.daemon();
  rig.tractor.heading_rad = 0.0;  // north
  rig.start();
  const double pitch = 30.0 * core::kPi / 180.0;
  std::uint8_t seq = 0;
  rig.run(300, [&](int k) {
    if (k > 50 && k % 4 == 0) {  // 25 Hz once the pose is valid
      for (unsigned first = 0; first < 541; first += proto::kLidarBeamsPerFrame) {
        proto::LidarFrame f;
        f.sequence = seq;
        f.first_beam = static_cast<std::uint16_t>(first);
        f.count = static_cast<std::uint8_t>(std::min(proto::kLidarBeamsPerFrame, 541u - first));
        for (unsigned b = 0; b < f.count; ++b) {
          const double gamma = (-45.0 + (first + b) * (90.0 / 540.0)) * core::kPi / 180.0;
          const double range = 2.0 / (std::sin(pitch) * std::cos(gamma));
          f.range_mm[b] = static_cast<std::uint16_t>(std::lround(range * 1000.0));
          f.class_id[b] = class_id;  // 2 = crop, 0 = none sent
        }
        f.last = first + f.count >= 541;
        rig.sensor.inject(proto::encode_lidar_frame(f, 0x30));
      }
      ++seq;
    }
  });
  LidarRun r;
  const grid::SemanticGrid& g = d.local_grid();
  r.ground_cells = g.occupied_cells(g.layer_index("ground"));
  const int crop = g.layer_index("crop");
  for (std::int64_t j = g.window_j0(); j < g.window_j0() + g.side(); ++j) {
    for (std::int64_t i = g.window_i0(); i < g.window_i0() + g.side(); ++i) {
      const grid::CellState st = g.state(crop, i, j);
      r.informed_cells += st != grid::CellState::kUnknown;
      if (st != grid::CellState::kOccupied) continue;
      ++r.crop_cells;
      const double y = (static_cast<double>(j) + 0.5) * 0.1;
      r.min_y = std::min(r.min_y, y);
      r.max_y = std::max(r.max_y, y);
    }
  }
  r.scans_mapped = d.counters().lidar_scans_mapped.value();
  EXPECT_EQ(d.counters().sensor_rx_malformed.value(), 0u);
  return r;
}

TEST(DaemonLidar, ScansFromTheSensorBusLandWhereTheGeometrySays) {
  const LidarRun full = run_lidar("full");
  EXPECT_EQ(full.ground_cells, 0);  // every beam said crop: ground only gets the complement
  EXPECT_GT(full.scans_mapped, 50u);
  // The scan line is 1.5 + 2 / tan(30 deg) = 4.96 m ahead of the reference point, which drove
  // from y ~ 2 m (first scan, 0.5 s in) to 12 m; splats add a few sigma either side.
  EXPECT_GT(full.min_y, 2.0 + 4.96 - 1.0);
  EXPECT_LT(full.max_y, 12.0 + 4.96 + 1.0);
  EXPECT_GT(full.crop_cells, 1000);
}

TEST(DaemonLidar, BeamsWithoutAClassAreClassifiedByHeightWhenConfigured) {
  // Flat ground, no class byte: with the height rule every point is ground; without it the
  // beams are skipped.
  const LidarRun by_height = run_lidar("full", 0, "classify_by_height = true\n");
  EXPECT_GT(by_height.ground_cells, 1000);
  EXPECT_EQ(by_height.crop_cells, 0);
  const LidarRun skipped = run_lidar("full", 0);
  EXPECT_EQ(skipped.ground_cells, 0);
  EXPECT_EQ(skipped.crop_cells, 0);
}

TEST(DaemonLidar, ErrorPropagationInformsFarMoreCellsThanPointMapping) {
  const LidarRun full = run_lidar("full");
  const LidarRun none = run_lidar("none");
  EXPECT_GT(none.crop_cells, 100);
  // The paper's Fig. 3 in miniature: scan lines 16 cm apart (4 m/s at 25 Hz) over 10 cm cells
  // leave about every third row empty with point mapping; the splats fill them and the edges.
  EXPECT_GT(full.crop_cells * 2, 3 * none.crop_cells);
  std::printf(
      "lidar: occupied crop cells with error propagation %lld, point mapping %lld; "
      "informed %lld vs %lld\n",
      static_cast<long long>(full.crop_cells), static_cast<long long>(none.crop_cells),
      static_cast<long long>(full.informed_cells), static_cast<long long>(none.informed_cells));
}

TEST(DaemonLidar, PlanarScannerMarksTheWallOccupiedAndTheWayFree) {
  // A horizontal scanner 1.5 m ahead of the reference point, facing a wall 5 m ahead of it
  // (y = 6.5 m, the machine standing at the origin facing north): free up to the wall,
  // occupied at it, unknown behind.
  const Config c = testing::DaemonRig<>::config_from(R"(
[grid]
resolution_m = 0.1
size_cells = 256
[[grid.layers]]
name = "processed"
[[grid.layers]]
name = "obstacles"
[lidar]
enabled = true
mounting = "planar"
occupancy_layer = "obstacles"
beam_count = 541
start_angle_deg = -45
increment_deg = 0.16666667
mount_x_m = 1.5
mount_z_m = 0.5
max_range_m = 20
)");
  testing::DaemonRig<> rig(c, true, 1);
  Daemon& d = rig.daemon();
  ASSERT_NE(d.planar_lidar(), nullptr);
  ASSERT_EQ(d.lidar(), nullptr);
  testing::Tractor& tractor = rig.tractor;
  tractor.speed_mps = 0.0;
  rig.start();
  std::uint8_t seq = 0;
  rig.run(100, [&](int k) {
    if (k > 20 && k % 4 == 0) {
      for (unsigned first = 0; first < 541; first += proto::kLidarBeamsPerFrame) {
        proto::LidarFrame f;
        f.sequence = seq;
        f.first_beam = static_cast<std::uint16_t>(first);
        f.count = static_cast<std::uint8_t>(std::min(proto::kLidarBeamsPerFrame, 541u - first));
        for (unsigned b = 0; b < f.count; ++b) {
          const double gamma = (-45.0 + (first + b) * (90.0 / 540.0)) * core::kPi / 180.0;
          f.range_mm[b] = static_cast<std::uint16_t>(std::lround(5.0 / std::cos(gamma) * 1000.0));
        }
        f.last = first + f.count >= 541;
        rig.sensor.inject(proto::encode_lidar_frame(f, 0x30));
      }
      ++seq;
    }
  });
  ASSERT_GT(d.counters().lidar_scans_mapped.value(), 10u);
  const grid::SemanticGrid& g = d.local_grid();
  const int layer = g.layer_index("obstacles");
  auto at = [&](double x, double y) {
    return g.state(layer, static_cast<std::int64_t>(std::floor(x / 0.1)),
                   static_cast<std::int64_t>(std::floor(y / 0.1)));
  };
  EXPECT_EQ(at(0.05, 6.55), grid::CellState::kOccupied);   // the wall, straight ahead
  EXPECT_EQ(at(-3.05, 6.55), grid::CellState::kOccupied);  // and at 31 deg left
  EXPECT_EQ(at(0.05, 4.05), grid::CellState::kFree);       // the way to it
  EXPECT_EQ(at(1.05, 4.05), grid::CellState::kFree);
  EXPECT_EQ(at(3.05, 2.05), grid::CellState::kUnknown);  // outside the +-45 deg field of view
  EXPECT_EQ(at(0.05, 7.55), grid::CellState::kUnknown);  // behind it
  EXPECT_EQ(d.planar_lidar()->counters().beams_hit.value(),
            541u * d.counters().lidar_scans_mapped.value());
}

TEST(DaemonUltrasonic, ReadingsOfAPostConcentrateAtThePost) {
  // A sideways ultrasonic sensor (30 deg half-angle) passes a post 2 m to the left of the track
  // at 2 m/s, 10 readings a second: the inverse particle filter's arcs intersect at the post.
  const Config c = testing::DaemonRig<>::config_from(R"(
[grid]
resolution_m = 0.1
size_cells = 256
[[grid.layers]]
name = "processed"
[[grid.layers]]
name = "obstacles"
[ultrasonic]
enabled = true
layer = "obstacles"
[[ultrasonic.sensors]]
mount_yaw_deg = 90
half_angle_deg = 30
max_range_m = 4
sigma_range_m = 0.02
sigma_range_relative = 0.01
)");
  testing::DaemonRig<> rig(c, true, 1);
  Daemon& d = rig.daemon();
  ASSERT_NE(d.ultrasonic(), nullptr);
  testing::Tractor& tractor = rig.tractor;
  tractor.heading_rad = 0.0;  // north, along x = 0
  tractor.speed_mps = 2.0;
  const double post_x = -2.0, post_y = 6.05;  // left of the track
  rig.start();
  std::uint8_t seq = 0;
  double odom_origin_y = -1.0;  // odom starts where the first frames put the machine
  rig.run(600, [&](int k) {     // 6 s: y 0 .. 12 m
    if (k % 10 == 0) {
      if (odom_origin_y < 0.0) odom_origin_y = tractor.y_m;
      const double dx = post_x - tractor.x_m, dy = post_y - tractor.y_m;
      // The sensor looks west (yaw +90 deg from north); the post is in the cone within 30 deg.
      const double off_axis = std::atan2(std::fabs(dy), std::fabs(dx));
      proto::UltrasonicFrame f;
      f.sequence = seq++;
      if (off_axis <= 30.0 * core::kPi / 180.0) {
        f.status = proto::UltrasonicStatus::kEcho;
        f.range_mm = static_cast<std::uint16_t>(std::lround(std::hypot(dx, dy) * 1000.0));
      }
      testing::Tractor::inject(rig.sensor, proto::encode_ultrasonic_frame(f, 0x32),
                               rig.clock.now_us());
    }
  });
  EXPECT_GT(d.counters().range_readings_mapped.value(), 50u);
  EXPECT_EQ(d.counters().range_readings_dropped.value(), 0u);
  EXPECT_GT(d.ultrasonic()->counters().readings.value(), 5u);
  // The most occupied cell of the layer is the post's cell or a neighbour.
  const grid::SemanticGrid& g = d.local_grid();
  const int layer = g.layer_index("obstacles");
  std::int16_t best = 0;
  double bx = 0, by = 0;
  for (std::int64_t j = g.window_j0(); j < g.window_j0() + g.side(); ++j) {
    for (std::int64_t i = g.window_i0(); i < g.window_i0() + g.side(); ++i) {
      if (g.log_odds(layer, i, j) > best) {
        best = g.log_odds(layer, i, j);
        bx = (static_cast<double>(i) + 0.5) * 0.1;
        by = (static_cast<double>(j) + 0.5) * 0.1;
      }
    }
  }
  EXPECT_GT(best, 0);
  EXPECT_LE(std::hypot(bx - post_x, by - (post_y - odom_origin_y)), 0.15) << bx << " " << by;
  // The track the sensor looked across before and after the post is free.
  EXPECT_EQ(g.state(layer, static_cast<std::int64_t>(std::floor(-1.0 / 0.1)),
                    static_cast<std::int64_t>(std::floor(1.0 / 0.1))),
            grid::CellState::kFree);
}

/// A label image of flat ground (class 1) with a person (class 4: a cylinder of radius 0.25 m,
/// 1.8 m high) standing at `person` in base_link, rendered with the daemon's camera model.
sensor::LabelImage render_person(const ism::CameraModel& camera, const Eigen::Vector2d& person) {
  sensor::LabelImage img;
  img.width = camera.geometry().intrinsics.width;
  img.height = camera.geometry().intrinsics.height;
  const Eigen::Vector3d o = camera.position_base();
  for (std::uint16_t v = 0; v < img.height; ++v) {
    img.row_received[v] = true;
    for (std::uint16_t u = 0; u < img.width; ++u) {
      const Eigen::Vector3d d = camera.ray_base(Eigen::Vector2d(u, v));
      std::uint8_t label = sensor::kLabelBackground;
      // Ray against the cylinder's side (x - px)^2 + (y - py)^2 = r^2, 0 <= z <= 1.8.
      const double ox = o.x() - person.x(), oy = o.y() - person.y();
      const double a = d.x() * d.x() + d.y() * d.y(), b = 2 * (ox * d.x() + oy * d.y());
      const double c = ox * ox + oy * oy - 0.25 * 0.25, disc = b * b - 4 * a * c;
      const double t_cyl = disc >= 0 ? (-b - std::sqrt(disc)) / (2 * a) : -1.0;
      const double t_ground = d.z() < 0 ? -o.z() / d.z() : -1.0;
      if (t_cyl > 0 && o.z() + t_cyl * d.z() >= 0 && o.z() + t_cyl * d.z() <= 1.8 &&
          (t_ground < 0 || t_cyl < t_ground)) {
        label = 4;
      } else if (t_ground > 0 && t_ground * std::hypot(d.x(), d.y()) < 30.0) {
        label = 1;
      }
      img.labels[static_cast<std::size_t>(v) * sensor::kMaxLabelWidth + u] = label;
    }
  }
  return img;
}

TEST(DaemonCamera, APersonIsOneBlobAtItsFootAndNothingIsStretchedBehindIt) {
  const Config c = testing::DaemonRig<>::config_from(R"(
[grid]
resolution_m = 0.1
size_cells = 512
[[grid.layers]]
name = "processed"
[[grid.layers]]
name = "ground"
[[grid.layers]]
name = "human"
[camera]
enabled = true
[[camera.classes]]
id = 1
layer = "ground"
[[camera.classes]]
id = 4
layer = "human"
elevated = true
)");
  testing::DaemonRig<> rig(c, true, 1);
  Daemon& d = rig.daemon();
  ASSERT_NE(d.camera_ipm(), nullptr);
  testing::Tractor& tractor = rig.tractor;
  tractor.speed_mps = 0.0;  // standing, facing north (base_link x = north)
  const ism::CameraModel camera(c.resolved.camera_ipm.camera);
  const Eigen::Vector2d person_base(10.0, 0.0);  // 10 m ahead
  const sensor::LabelImage img = render_person(camera, person_base);
  rig.start();
  std::uint8_t seq = 0;
  rig.run(100, [&](int k) {
    if (k > 20 && k % 20 == 0) {  // 5 Hz
      proto::LabelImageEncoder enc(img, seq++, 0x31);
      bus::CanFrame f;
      while (enc.next(f)) testing::Tractor::inject(rig.sensor, f, rig.clock.now_us());
    }
  });
  ASSERT_GE(d.counters().camera_images_mapped.value(), 3u);
  const grid::SemanticGrid& g = d.local_grid();
  const int human = g.layer_index("human");
  // The person (north of the machine: odom y = base_link x) is occupied at its foot, as one
  // compact blob; behind it (farther north) every layer stays unknown.
  double sx = 0, sy = 0;
  int n = 0;
  double max_extent = 0;
  for (std::int64_t j = g.window_j0(); j < g.window_j0() + g.side(); ++j) {
    for (std::int64_t i = g.window_i0(); i < g.window_i0() + g.side(); ++i) {
      if (g.state(human, i, j) != grid::CellState::kOccupied) continue;
      const double x = (static_cast<double>(i) + 0.5) * 0.1,
                   y = (static_cast<double>(j) + 0.5) * 0.1;
      sx += x;
      sy += y;
      ++n;
      max_extent = std::max(max_extent, std::hypot(x - (-person_base.y()), y - person_base.x()));
    }
  }
  ASSERT_GT(n, 0);
  EXPECT_LE(std::hypot(sx / n - (-person_base.y()), sy / n - person_base.x()), 0.5);
  EXPECT_LE(max_extent, 1.0);  // compact: no cell of the blob farther than 1 m from the person
  auto state = [&](int layer, double x, double y) {
    return g.state(layer, static_cast<std::int64_t>(std::floor(x / 0.1)),
                   static_cast<std::int64_t>(std::floor(y / 0.1)));
  };
  for (const double behind : {11.0, 13.0, 16.0}) {
    EXPECT_EQ(state(human, 0.05, behind), grid::CellState::kUnknown) << behind;
    EXPECT_EQ(state(g.layer_index("ground"), 0.05, behind), grid::CellState::kUnknown) << behind;
  }
  EXPECT_EQ(state(g.layer_index("ground"), 0.05, 7.0), grid::CellState::kOccupied);  // in front
  EXPECT_EQ(state(human, 0.05, 7.0), grid::CellState::kFree);
}

/// What a detector sends for a person (a cylinder of radius 0.25 m, 1.8 m high) standing at
/// `person` in base_link: the box from the foot and head on its axis, 0.5 m wide at the axis'
/// depth, and the distance from the camera centre to the axis at half height.
sensor::Detection detect_person(const ism::CameraModel& camera, const Eigen::Vector2d& person) {
  sensor::Detection d;
  d.class_id = 4;
  d.confidence = 0.9;
  Eigen::Vector2d foot, head;
  EXPECT_TRUE(camera.project(Eigen::Vector3d(person.x(), person.y(), 0.0), foot));
  EXPECT_TRUE(camera.project(Eigen::Vector3d(person.x(), person.y(), 1.8), head));
  const Eigen::Vector3d axis(person.x(), person.y(), 0.9);
  const double depth = (camera.r_base_optical().transpose() * (axis - camera.position_base())).z();
  const double half_px = 0.25 * camera.geometry().intrinsics.fx_px / depth;
  d.u_min = 0.5 * (foot.x() + head.x()) - half_px;
  d.u_max = 0.5 * (foot.x() + head.x()) + half_px;
  d.v_min = head.y();
  d.v_max = foot.y();
  d.has_distance = true;
  d.distance_m = (axis - camera.position_base()).norm();
  return d;
}

/// The blob of a log-odds layer about odom point `at`: its cells with log-odds > 0 within 3 m,
/// the log-odds-weighted centroid and standard deviations along and across `radial` (a unit
/// vector), and the cells occupied.
struct BlobMoments {
  int occupied = 0;
  double error_m = 0, sigma_along_m = 0, sigma_across_m = 0;
};
BlobMoments blob_moments(const grid::SemanticGrid& g, int layer, const Eigen::Vector2d& at,
                         const Eigen::Vector2d& radial) {
  const grid::Lattice& lat = g.lattice();
  double w = 0;
  Eigen::Vector2d m1 = Eigen::Vector2d::Zero();
  Eigen::Matrix2d m2 = Eigen::Matrix2d::Zero();
  BlobMoments b;
  for (std::int64_t j = g.window_j0(); j < g.window_j0() + g.side(); ++j) {
    for (std::int64_t i = g.window_i0(); i < g.window_i0() + g.side(); ++i) {
      const Eigen::Vector2d c(lat.origin_x_m + (static_cast<double>(i) + 0.5) * lat.resolution_m,
                              lat.origin_y_m + (static_cast<double>(j) + 0.5) * lat.resolution_m);
      const double l = g.log_odds(layer, i, j);
      if (l <= 0 || (c - at).norm() > 3.0) continue;
      w += l;
      m1 += l * c;
      m2 += l * c * c.transpose();
      b.occupied += g.state(layer, i, j) == grid::CellState::kOccupied;
    }
  }
  if (w == 0) return b;
  const Eigen::Vector2d mean = m1 / w;
  const Eigen::Matrix2d cov = m2 / w - mean * mean.transpose();
  const Eigen::Vector2d across(-radial.y(), radial.x());
  b.error_m = (mean - at).norm();
  b.sigma_along_m = std::sqrt(radial.dot(cov * radial));
  b.sigma_across_m = std::sqrt(across.dot(cov * across));
  return b;
}

/// A camera sending detection lists only, people mapped into the "human" layer (0.1 m cells).
constexpr const char* kDetectionsOnly = R"(
[grid]
resolution_m = 0.1
size_cells = 512
[[grid.layers]]
name = "processed"
[[grid.layers]]
name = "human"
[camera]
enabled = true
detections = true
detection_sigma_range_m = 0.05
detection_sigma_range_per_m = 0.02
[[camera.classes]]
id = 4
layer = "human"
elevated = true
)";

// Fig. 7 through the daemon, detection lists only (no label image: the IPM cannot see the
// people): two people, 5 m and 14 m from the camera (camera.max_range_m 15), each one blob at its
// place whose spread is the blob ISM's range-dependent covariance, the nearer one tighter.
TEST(DaemonCamera, DetectedPeopleAreBlobsThatAreTighterWhenNearer) {
  const Config c = testing::DaemonRig<>::config_from(kDetectionsOnly);
  testing::DaemonRig<> rig(c, true, 1);
  Daemon& d = rig.daemon();
  ASSERT_NE(d.camera_bbox(), nullptr);
  rig.tractor.speed_mps = 0.0;  // standing, facing north (base_link x = odom y)
  // Heading and attitude from the navigation node: without them the pose's 4 deg yaw sigma
  // would dominate the far blob (and shrink it to max_cells_per_blob).
  rig.feed_navigation = true;
  const ism::CameraModel camera(c.resolved.camera_bbox.camera);
  const std::array<Eigen::Vector2d, 2> people{Eigen::Vector2d(6.0, 0.5),
                                              Eigen::Vector2d(15.0, -1.5)};
  sensor::DetectionList list;
  list.count = 2;
  for (std::size_t k = 0; k < 2; ++k) list.detections[k] = detect_person(camera, people[k]);
  rig.start();
  std::uint8_t seq = 0;
  // The blob ISM's covariance of each person at the pose of each list (the standing machine's
  // heading uncertainty grows): the four blobs' mixture has their mean covariance.
  std::array<Eigen::Matrix2d, 2> model_cov{Eigen::Matrix2d::Zero(), Eigen::Matrix2d::Zero()};
  // Four lists: the blobs' log-odds (4 x the ISM's, 3.0 at the centre) stay below the clamp
  // (3.48), so their moments are the ISM's.
  rig.run(100, [&](int k) {
    if (k > 20 && k % 10 == 0 && seq < 4) {
      const pose::PoseEstimate pose = pose::sensor_pose(d.estimator(), rig.clock.now_us());
      for (std::size_t q = 0; q < 2; ++q) {
        ism::Blob b;
        EXPECT_TRUE(pose.valid && d.camera_bbox()->estimate(list.detections[q], pose, b));
        model_cov[q] += b.cov / 4.0;
      }
      std::array<bus::CanFrame, proto::kMaxDetectionFrames> frames;
      const std::size_t n = proto::encode_detection_list(list, seq++, 0x31, frames);
      for (std::size_t f = 0; f < n; ++f) {
        testing::Tractor::inject(rig.sensor, frames[f], rig.clock.now_us());
      }
    }
  });
  ASSERT_EQ(d.counters().camera_lists_mapped.value(), 4u);
  EXPECT_EQ(d.camera_bbox()->counters().detections_mapped.value(), 8u);
  EXPECT_EQ(d.counters().camera_images_mapped.value(), 0u);
  EXPECT_EQ(d.camera_bbox()->counters().blobs_shrunk.value(), 0u);  // whole 3-sigma ellipses
  const grid::SemanticGrid& g = d.local_grid();
  const int human = g.layer_index("human");
  const ism::BboxNoise& n = c.resolved.camera_bbox.noise;
  std::array<BlobMoments, 2> blob;
  for (std::size_t k = 0; k < 2; ++k) {
    const Eigen::Vector2d at(-people[k].y(), people[k].x());  // odom: x east = -base_link y
    const Eigen::Vector2d from_nadir = at - Eigen::Vector2d(0.0, camera.position_base().x());
    const double r = from_nadir.norm();
    blob[k] = blob_moments(g, human, at, from_nadir / r);
    // The model: the blob ISM's covariance (camera_bbox.h: polar a + b r and r (c + d |angle|),
    // the 0.5 m cylinder's disc, the pose's heading and position uncertainty), then the
    // weighted spread of its truncated splat (splat.h's w(d) over the 3-sigma ellipse: 0.94
    // sigma, the integral of x^2 w over that of w) and the cells' own res^2 / 12.
    const Eigen::Matrix2d& cov = model_cov[k];
    const Eigen::Vector2d u = from_nadir / r, v(-u.y(), u.x());
    const double cell = 0.1 * 0.1 / 12.0;
    const double along = std::sqrt(0.94 * 0.94 * u.dot(cov * u) + cell),
                 across = std::sqrt(0.94 * 0.94 * v.dot(cov * v) + cell);
    const double sigma_r = n.sigma_r_m + n.sigma_r_per_m * r;
    std::printf(
        "[ person %.1f m ] centroid %.3f m off, spread along %.3f (model %.3f, sigma_r %.3f) "
        "across %.3f (model %.3f) m, %d cells occupied\n",
        r, blob[k].error_m, blob[k].sigma_along_m, along, sigma_r, blob[k].sigma_across_m, across,
        blob[k].occupied);
    EXPECT_GT(blob[k].occupied, 0) << r;
    EXPECT_LE(blob[k].error_m, 0.1) << r;
    EXPECT_NEAR(blob[k].sigma_along_m, along, 0.1 * along) << r;
    EXPECT_NEAR(blob[k].sigma_across_m, across, 0.1 * across) << r;
  }
  EXPECT_LT(blob[0].sigma_along_m, 0.7 * blob[1].sigma_along_m);  // nearer: tighter
  EXPECT_LT(blob[0].sigma_across_m, blob[1].sigma_across_m);
}

// A moving machine (4 m/s north): a list each 100 ms of a person 0.5 m right of the track, boxed
// from the true pose at the list's instant (between the tractor's 100 ms ticks too), from 14 m
// down to 4 m. The blobs land on the person: the daemon places a list with the pose at its
// arrival (a lag of 0.1 s would put them 0.4 m short).
TEST(DaemonCamera, DetectionsFromAMovingMachineLandWhereThePersonStands) {
  const Config c = testing::DaemonRig<>::config_from(kDetectionsOnly);
  testing::DaemonRig<> rig(c, true, 1);
  Daemon& d = rig.daemon();
  rig.feed_navigation = true;
  const ism::CameraModel camera(c.resolved.camera_bbox.camera);
  rig.start();
  std::uint8_t seq = 0;
  double origin_y = -1.0, tick_y = 0.0;  // odom starts where the first frames put the machine
  core::TimeUs tick_us = 0;
  const Eigen::Vector2d person(0.5, 16.0);  // odom
  rig.run(300, [&](int k) {
    if (rig.feeding()) {  // the tractor's position is that of its tick
      tick_y = rig.tractor.y_m;
      tick_us = rig.clock.now_us();
    }
    if (origin_y < 0.0) origin_y = rig.tractor.y_m;
    if (k <= 20 || k % 10 != 5) return;  // 10 Hz, half-way between the ticks
    const double y =
        tick_y - origin_y +
        rig.tractor.speed_mps * 1e-6 * static_cast<double>(rig.clock.now_us() - tick_us);
    const Eigen::Vector2d base(person.y() - y, -person.x());
    if (base.x() < 4.0 || base.x() > 15.0) return;
    sensor::DetectionList list;
    list.count = 1;
    list.detections[0] = detect_person(camera, base);
    std::array<bus::CanFrame, proto::kMaxDetectionFrames> frames;
    const std::size_t n = proto::encode_detection_list(list, seq++, 0x31, frames);
    for (std::size_t f = 0; f < n; ++f) {
      testing::Tractor::inject(rig.sensor, frames[f], rig.clock.now_us());
    }
  });
  EXPECT_GE(d.counters().camera_lists_mapped.value(), 25u);
  const grid::SemanticGrid& g = d.local_grid();
  const BlobMoments b = blob_moments(g, g.layer_index("human"), person, Eigen::Vector2d(0, 1));
  std::printf("[ moving ] %llu lists, log-odds-weighted centroid %.3f m from the person\n",
              static_cast<unsigned long long>(d.counters().camera_lists_mapped.value()), b.error_m);
  EXPECT_GT(b.occupied, 0);
  EXPECT_LE(b.error_m, 0.05);
}
}  // namespace
}  // namespace fg::app
