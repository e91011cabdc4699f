#include "app/daemon.h"

#include <gtest/gtest.h>

#include "app/daemon_test_support.h"
#include "j1939/id.h"

namespace fg::app {
namespace {

class DaemonTest : public ::testing::Test {
 protected:
  DaemonTest() : daemon_(default_config(), port_, nullptr, clock_) {}

  /// Runs cycles every 10 ms for `duration_us`, feeding the tractor every 100 ms if `feed`.
  void run(core::TimeUs duration_us, bool feed = true) {
    const core::TimeUs end = clock_.now_us() + duration_us;
    while (clock_.now_us() < end) {
      clock_.advance_us(10'000);
      if (feed && (clock_.now_us() / 10'000) % 10 == 0) tractor_.tick(port_, 100'000);
      daemon_.cycle(clock_.now_us());
      for (std::size_t i = 0; i < port_.sent_count(); ++i) record(port_.sent(i));
      port_.clear_sent();
    }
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

  core::FakeClock clock_{10'000'000};
  bus::FakeCanPort port_;
  Daemon daemon_;
  testing::Tractor tractor_;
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
  const pose::Pose2 pose_before = daemon_.dead_reckoning().pose();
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
  EXPECT_EQ(daemon_.dead_reckoning().pose().x_m, pose_before.x_m);
  EXPECT_EQ(daemon_.dead_reckoning().pose().y_m, pose_before.y_m);
}

TEST_F(DaemonTest, StalePoseStopsMappingAndResumesWithoutBridging) {
  daemon_.start(clock_.now_us());
  run(5'000'000);
  const double area = daemon_.coverage().processed_area_m2();
  run(2'000'000, false);  // bus silent
  EXPECT_FALSE(daemon_.mapping_active());
  EXPECT_EQ(daemon_.coverage().processed_area_m2(), area);
  // Moved 3 m while we heard nothing (a plausible step, so dead reckoning takes it): only the
  // footprint reset keeps the sweep from bridging the gap.
  tractor_.distance_m += 3.0;
  run(5'000'000);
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

TEST_F(DaemonTest, SectionSwitchAppliesFromTheStepAfterIt) {
  // Switch and pose steps arrive in one cycle: every step before the switch is swept with the
  // old states, every step after it with the new ones.
  daemon_.start(clock_.now_us());
  tractor_.sections_on = 0;
  run(1'000'000);
  for (int k = 0; k < 4; ++k) tractor_.tick(port_, 100'000);  // 1.6 m, sections off
  tractor_.sections_on = 0xFF;
  for (int k = 0; k < 4; ++k) tractor_.tick(port_, 100'000);  // 1.6 m, sections on
  clock_.advance_us(10'000);
  daemon_.cycle(clock_.now_us());
  // Each tick sends heading, WBSD, then process data: the switch lands after the 5th step, so
  // 3 steps of 0.4 m are swept with the sections on (one sweep per cycle would give 3.2 m).
  EXPECT_NEAR(daemon_.coverage().processed_area_m2(), 12.0 * 1.2, 2.0);
  EXPECT_EQ(daemon_.counters().steps_coalesced.value(), 0u);
}

TEST_F(DaemonTest, AFloodOfSpeedFramesIsSweptInBoundedSteps) {
  daemon_.start(clock_.now_us());
  run(1'000'000);
  const double area = daemon_.coverage().processed_area_m2();
  for (int k = 0; k < 20; ++k) tractor_.tick(port_, 20'000);  // 20 WBSD in one cycle
  clock_.advance_us(10'000);
  daemon_.cycle(clock_.now_us());
  EXPECT_EQ(daemon_.counters().steps_coalesced.value(), 12u);  // 20 steps, 8 sweeps
  // Merging keeps the area: 20 x 0.08 m of a straight drive.
  EXPECT_NEAR(daemon_.coverage().processed_area_m2() - area, 12.0 * 1.6, 12.0 * 0.5);
}

TEST_F(DaemonTest, PassesOffTheGlobalMapAreCounted) {
  Config c = default_config();
  c.global_map.width_cells = 64;  // 16 m x 16 m around the start
  c.global_map.height_cells = 64;
  bus::FakeCanPort port;
  Daemon d(c, port, nullptr, clock_);
  d.start(clock_.now_us());
  for (int k = 0; k < 500; ++k) {  // 20 m north: off the map after ~8 m
    clock_.advance_us(10'000);
    if (k % 10 == 0) tractor_.tick(port, 100'000);
    d.cycle(clock_.now_us());
    port.clear_sent();
  }
  EXPECT_GT(d.coverage().passes_outside(), 100u);
  EXPECT_LE(d.coverage().processed_area_m2(), 16.0 * 16.0);
}

TEST_F(DaemonTest, DrainLimitBoundsTheReceiveStage) {
  daemon_.start(clock_.now_us());
  bus::CanFrame unknown;
  unknown.id = j1939::encode_id({6, 0xFEF1, 0x00, 0xFF});
  unknown.len = 8;
  bus::BasicFakeCanPort<256, 64> busy;
  Daemon d(default_config(), busy, nullptr, clock_);
  for (int k = 0; k < 200; ++k) busy.inject(unknown);
  d.cycle(clock_.now_us());
  EXPECT_EQ(d.counters().rx_unknown_pgn.value(), static_cast<std::uint32_t>(Daemon::kMaxRxFramesPerCycle));
  EXPECT_EQ(d.counters().rx_budget_hits.value(), 1u);
  EXPECT_EQ(busy.pending(), 200u - Daemon::kMaxRxFramesPerCycle);
}

}  // namespace
}  // namespace fg::app
