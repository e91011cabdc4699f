// The maximum configured load, checked for what it is, not for its time: max_load.toml passes
// the daemon's own parser with the issue's figures, and a short run of the load through the
// daemon (bench/max_load.h, what fg_bench_daemon measures) really exercises every sensor, the
// subscribed gateway and the filled receive budget, so the benchmark cannot silently stop
// loading the daemon.
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "app/config.h"
#include "app/daemon.h"
#include "bench/max_load.h"
#include "grid/semantic_grid.h"
#include "ism/lidar/lidar_downward.h"
#include "ism/ultrasonic/ultrasonic_ipf.h"

namespace fg::bench {
namespace {

app::Config max_load_config() {
  app::Config c;
  std::vector<std::string> errors;
  const bool ok = app::load_config(FIELDGRID_MAX_LOAD_TOML, c, errors);
  for (const std::string& e : errors) ADD_FAILURE() << e;
  EXPECT_TRUE(ok);
  return c;
}

int layer_named(const app::Config& c, const std::string& name) {
  for (int l = 0; l < c.grid.layer_count; ++l) {
    if (c.grid.layers[static_cast<std::size_t>(l)].name == name) return l;
  }
  return -1;
}

TEST(MaxLoadConfig, TheFileHoldsTheIssueFigures) {
  const app::Config c = max_load_config();
  // 2 cm cells, a 1024^2 window, 8 layers (the grid's capacity).
  EXPECT_DOUBLE_EQ(c.grid.resolution_m, 0.02);
  EXPECT_EQ(c.grid.side_cells, 1024);
  EXPECT_EQ(c.grid.layer_count, 8);
  EXPECT_EQ(c.grid.layer_count, grid::kMaxLayers);
  // The downward LiDAR with the Fig. 3 settings (hil_tests/test_fig3_lidar.py).
  EXPECT_TRUE(c.lidar.enabled);
  EXPECT_EQ(c.lidar.mounting, app::LidarMounting::kDownward);
  EXPECT_EQ(c.lidar.beam_count, 541);
  EXPECT_NEAR(c.lidar.start_angle_rad, -0.25 * 3.141592653589793, 1e-12);
  EXPECT_NEAR(c.lidar.increment_rad * 540, 0.5 * 3.141592653589793, 1e-12);
  EXPECT_DOUBLE_EQ(c.lidar.mount_x_m, 1.5);
  EXPECT_DOUBLE_EQ(c.lidar.mount_z_m, 2.0);
  EXPECT_NEAR(c.lidar.mount_pitch_rad, 30.0 * 3.141592653589793 / 180.0, 1e-12);
  EXPECT_DOUBLE_EQ(c.lidar.sigma_range_m, 0.02);
  EXPECT_NEAR(c.lidar.sigma_pitch_rad, 0.02, 1e-12);
  EXPECT_NEAR(c.lidar.sigma_beam_rad, 0.005, 1e-12);
  EXPECT_NEAR(c.lidar.sigma_roll_rad, 0.01, 1e-12);
  EXPECT_DOUBLE_EQ(c.lidar.sigma_translation_m, 0.01);
  EXPECT_EQ(c.lidar.max_cells_per_splat, 121);
  EXPECT_EQ(c.lidar.model, ism::ErrorModel::kFull);
  EXPECT_EQ(c.resolved.lidar_downward.classes.count, 2);
  // Label images through the IPM and the contradicting IPM, detection lists.
  EXPECT_TRUE(c.camera.enabled);
  EXPECT_TRUE(c.camera.contradicting);
  EXPECT_TRUE(c.camera.detections);
  EXPECT_EQ(c.camera.width_px, 160);
  EXPECT_EQ(c.camera.height_px, 120);
  EXPECT_EQ(c.resolved.camera_contradicting.evidence_layer, layer_named(c, "canopy"));
  EXPECT_EQ(c.resolved.camera_contradicting.conflict_layer, layer_named(c, "conflict"));
  EXPECT_EQ(c.resolved.camera_contradicting.crop_classes.count, 1);
  EXPECT_EQ(c.resolved.camera_contradicting.ground_classes.count, 1);
  ASSERT_EQ(c.camera.classes.size(), 4u);
  EXPECT_EQ(c.resolved.camera_ipm.classes.count, 4);
  int elevated = 0;
  for (const app::CameraClassSettings& k : c.camera.classes) elevated += k.elevated;
  EXPECT_EQ(elevated, 2);  // the IPM's cut-off pass runs
  // 16 ultrasonic sensors x 1024 particles (both the ISM's capacity).
  EXPECT_TRUE(c.ultrasonic.enabled);
  EXPECT_EQ(c.ultrasonic.sensors.size(), 16u);
  EXPECT_EQ(c.resolved.ultrasonic.sensor_count, ism::kMaxRangeSensors);
  EXPECT_EQ(c.ultrasonic.particles, 1024u);
  EXPECT_EQ(c.resolved.ultrasonic.particles, ism::kMaxParticles);
  // An 8-section implement.
  EXPECT_EQ(c.implement.section_count, 8u);
  // Every ISM writes a layer of its own kind; every layer is written.
  EXPECT_GE(layer_named(c, "range"), 0);
  EXPECT_EQ(c.resolved.ultrasonic.layer, layer_named(c, "range"));
  EXPECT_EQ(c.grid.layers[static_cast<std::size_t>(layer_named(c, "canopy"))].kind,
            grid::LayerKind::kEvidence);
  // The inputs are the simulated nodes'.
  EXPECT_EQ(c.ingest.speed_source_address, 0xF0);
  EXPECT_EQ(c.ingest.heading_source_address, 0x1C);
  EXPECT_EQ(c.ingest.gnss_source_address, 0x1C);
  EXPECT_EQ(c.ingest.implement_source_address, 0x86);
  EXPECT_EQ(c.lidar.source_address, MaxLoad::kLidarAddress);
  EXPECT_EQ(c.camera.source_address, MaxLoad::kCameraAddress);
  EXPECT_EQ(c.ultrasonic.source_address, MaxLoad::kUltrasonicAddress);
}

// The simulator's rates (bench/max_load.h): 50, 5 and 10 Hz at 10 ms cycles, all aligned.
static_assert(MaxLoad::kCycleUs == 10'000);
static_assert(MaxLoad::kScanPeriodCycles * MaxLoad::kCycleUs == 20'000);
static_assert(MaxLoad::kImagePeriodCycles * MaxLoad::kCycleUs == 200'000);
static_assert(MaxLoad::kListPeriodCycles * MaxLoad::kCycleUs == 100'000);
static_assert(MaxLoad::kRangePeriodCycles * MaxLoad::kCycleUs == 100'000);
static_assert(MaxLoad::kAlignedPeriodCycles % MaxLoad::kScanPeriodCycles == 0 &&
              MaxLoad::kAlignedPeriodCycles % MaxLoad::kImagePeriodCycles == 0 &&
              MaxLoad::kAlignedPeriodCycles % MaxLoad::kListPeriodCycles == 0 &&
              MaxLoad::kAlignedPeriodCycles % MaxLoad::kRangePeriodCycles == 0 &&
              MaxLoad::kAlignedPeriodCycles % MaxLoad::kNodePeriodCycles == 0);

TEST(MaxLoad, AShortRunExercisesEverySensorTheGatewayAndTheReceiveBudget) {
  // On a clock that stands still every step fits its cycle: what arrives is mapped in it.
  const core::FakeClock frozen;
  MaxLoad load(max_load_config(), -1, {}, &frozen);
  load.start();
  constexpr int kWarmUp = 100;  // claim (<= 0.4 s), a valid pose, the subscription
  // The filled receive budget is ~4x what a 250 kbit/s bus carries: the daemon's bus meter reads
  // ~400 % and its tile budget shrinks to a tenth, so the layout message (the subscription's
  // first) takes ~3 s; 5 s leave room.
  constexpr int kCycles = 500;
  std::vector<MaxLoadCycle> run;
  for (int k = 0; k < kWarmUp; ++k) run.push_back(load.cycle());
  const app::Daemon& d = load.daemon();
  const app::DaemonCounters& c = d.counters();
  const std::uint64_t dropped =
      c.lidar_scans_dropped.value() + c.camera_dropped.value() + c.range_readings_dropped.value();
  for (int k = kWarmUp; k < kCycles; ++k) run.push_back(load.cycle());
  const MaxLoad::Fed& fed = load.fed();
  ASSERT_TRUE(d.claimer().claimed());

  // Every frame is decoded: nothing malformed, and the sensor bus is drained each cycle.
  EXPECT_EQ(c.sensor_rx_malformed.value(), 0u);
  EXPECT_EQ(c.rx_malformed.value(), 0u);
  int aligned = 0, backlog = 0, budget_filled = 0;
  for (int k = kWarmUp; k < kCycles; ++k) {
    const MaxLoadCycle& r = run[static_cast<std::size_t>(k)];
    backlog += r.sensor_backlog;
    budget_filled += r.isobus_frames >= app::Daemon::kMaxRxFramesPerCycle;
    if (k % MaxLoad::kAlignedPeriodCycles == 0) {
      // The worst cycle happens: a scan, an image, a list and the 16 readings together, with
      // the ISOBUS nodes' frames.
      EXPECT_TRUE(r.everything()) << "cycle " << k << ": " << r.scans << " scans, " << r.images
                                  << " images, " << r.lists << " lists, " << r.readings
                                  << " readings";
      EXPECT_TRUE(r.nodes);
      aligned += r.everything();
    }
    // Outside the aligned cycles the measurements come at their own rates only.
    EXPECT_EQ(r.fed_scans, k % MaxLoad::kScanPeriodCycles == 0 ? 1 : 0) << "cycle " << k;
    EXPECT_EQ(r.fed_images, k % MaxLoad::kImagePeriodCycles == 0 ? 1 : 0) << "cycle " << k;
    EXPECT_EQ(r.fed_lists, k % MaxLoad::kListPeriodCycles == 0 ? 1 : 0) << "cycle " << k;
    EXPECT_EQ(r.fed_readings, k % MaxLoad::kRangePeriodCycles == 0 ? 16 : 0) << "cycle " << k;
    EXPECT_EQ(r.scans, r.fed_scans) << "cycle " << k;
    EXPECT_EQ(r.images, r.fed_images) << "cycle " << k;
    EXPECT_EQ(r.lists, r.fed_lists) << "cycle " << k;
    EXPECT_EQ(r.readings, r.fed_readings) << "cycle " << k;
    EXPECT_FALSE(r.deferred) << "cycle " << k;
  }
  EXPECT_EQ(aligned, (kCycles - kWarmUp) / MaxLoad::kAlignedPeriodCycles);
  EXPECT_EQ(backlog, 0);
  EXPECT_EQ(budget_filled, kCycles - kWarmUp);  // the ISOBUS receive budget, every cycle

  // The sensors were fused (after the warm-up nothing was dropped).
  EXPECT_GT(c.lidar_scans_mapped.value(), 100u);
  EXPECT_GT(c.camera_images_mapped.value(), 8u);
  EXPECT_GT(c.camera_lists_mapped.value(), 16u);
  EXPECT_GT(c.range_readings_mapped.value(), 16u * 16u);
  EXPECT_EQ(
      c.lidar_scans_dropped.value() + c.camera_dropped.value() + c.range_readings_dropped.value(),
      dropped);
  ASSERT_NE(d.lidar(), nullptr);
  EXPECT_GT(d.lidar()->counters().beams_used.value(), 100u * 500u);
  ASSERT_NE(d.camera_ipm(), nullptr);
  EXPECT_GT(d.camera_ipm()->counters().cells_mapped.value(), 8u * 10'000u);
  EXPECT_GT(d.camera_ipm()->counters().cells_cut_off.value(), 0u);  // the person and the post
  ASSERT_NE(d.camera_contradicting(), nullptr);
  EXPECT_GT(d.camera_contradicting()->counters().cells_mapped.value(), 8u * 10'000u);
  ASSERT_NE(d.camera_bbox(), nullptr);
  EXPECT_GT(d.camera_bbox()->counters().detections_mapped.value(), 16u * 20u);
  ASSERT_NE(d.ultrasonic(), nullptr);
  EXPECT_GT(d.ultrasonic()->counters().readings.value(), 16u * 12u);  // 12 of 16 echo
  EXPECT_GT(d.ultrasonic()->counters().no_echo.value(), 16u * 4u);
  EXPECT_GT(d.coverage().processed_area_m2(), 100.0);  // the 12 m implement swept

  // The foreign frames were read and counted, one count each.
  EXPECT_GT(fed.foreign_frames, static_cast<std::uint64_t>(kCycles) * 40u);
  EXPECT_EQ(c.rx_unknown_pgn.value() + c.rx_foreign_source.value(), fed.foreign_frames);
  EXPECT_GT(c.rx_foreign_source.value(), 0u);

  // The gateway subscribed and tile summaries reached it through the transport.
  EXPECT_EQ(fed.requests, 1u);
  EXPECT_GE(fed.renewals, 1u);
  EXPECT_GE(d.publisher().counters().refreshes.value(), 1u);
  EXPECT_TRUE(d.throttled());  // the busy bus
  EXPECT_GT(fed.to_gateway_frames, 10u);
  EXPECT_GE(d.publisher().counters().messages_sent.value(), 1u);
  EXPECT_GE(fed.gateway_messages, 1u);
}

/// A stage clock that moves `tick_us` at every reading: the map budget's decisions become a
/// function of how often the daemon reads it, the same on every machine and build.
class TickingClock final : public core::Clock {
 public:
  explicit TickingClock(core::TimeUs tick_us) : tick_us_(tick_us) {}
  core::TimeUs now_us() const override { return t_ += tick_us_; }

 private:
  core::TimeUs tick_us_;
  mutable core::TimeUs t_ = 0;
};

std::uint64_t mapped(const app::DaemonCounters& c) {
  return c.lidar_scans_mapped.value() + c.camera_images_mapped.value() +
         c.camera_lists_mapped.value() + c.range_readings_mapped.value();
}

TEST(MaxLoad, WorkOverTheMapBudgetWaitsAndLandsWhereItWasMeasured) {
  const app::Config config = max_load_config();
  const core::FakeClock frozen;
  TickingClock ticking(120);  // ~4 steps a cycle: the bursts wait a few cycles
  MaxLoad at_once(config, -1, {}, &frozen);
  MaxLoad budgeted(config, -1, {}, &ticking);
  at_once.start();
  budgeted.start();
  const app::Daemon& a = at_once.daemon();
  const app::Daemon& b = budgeted.daemon();
  // Run until the budgeted daemon has caught up with everything the other mapped at once, at a
  // cycle past the warm-up and several bursts (the machine drives 4 m/s meanwhile).
  int k = 0;
  bool caught_up = false;
  while (k < 600 && !caught_up) {
    at_once.cycle();
    const MaxLoadCycle r = budgeted.cycle();
    ++k;
    caught_up = k > 250 && !r.deferred && mapped(b.counters()) == mapped(a.counters());
  }
  ASSERT_TRUE(caught_up) << "after " << k << " cycles: mapped " << mapped(b.counters()) << " of "
                         << mapped(a.counters()) << ", dropped "
                         << b.counters().lidar_scans_dropped.value() << " scans "
                         << b.counters().camera_dropped.value() << " camera "
                         << b.counters().range_readings_dropped.value() << " readings, deferred "
                         << b.counters().map_deferred.value();
  EXPECT_EQ(a.counters().map_deferred.value(), 0u);
  EXPECT_GT(b.counters().map_deferred.value(), 20u);  // the budget did defer work
  EXPECT_GE(b.map_latency_worst_us(), 20'000u);       // ... for two cycles and more
  EXPECT_LE(b.map_latency_worst_us(), 200'000u);      // ... and not for long
  const app::DaemonCounters& bc = b.counters();
  EXPECT_EQ(bc.lidar_scans_dropped.value() + bc.camera_dropped.value() +
                bc.range_readings_dropped.value(),
            a.counters().lidar_scans_dropped.value() + a.counters().camera_dropped.value() +
                a.counters().range_readings_dropped.value());

  // Each measurement was mapped with the pose of its measurement time: the same grid, away from
  // the window's edges (where cells fused later may still be inside the moving window).
  const grid::SemanticGrid& ga = a.local_grid();
  const grid::SemanticGrid& gb = b.local_grid();
  ASSERT_EQ(ga.window_i0(), gb.window_i0());
  ASSERT_EQ(ga.window_j0(), gb.window_j0());
  constexpr std::int64_t kMargin = 75;  // 1.5 m
  std::int64_t informed = 0, differ = 0;
  for (int l = 0; l < ga.spec().layer_count; ++l) {
    const bool evidence =
        ga.spec().layers[static_cast<std::size_t>(l)].kind == grid::LayerKind::kEvidence;
    for (std::int64_t j = ga.window_j0() + kMargin; j < ga.window_j0() + ga.side() - kMargin; ++j) {
      for (std::int64_t i = ga.window_i0() + kMargin; i < ga.window_i0() + ga.side() - kMargin;
           ++i) {
        if (evidence) {
          const grid::EvidenceCell& x = ga.evidence(l, i, j);
          const grid::EvidenceCell& y = gb.evidence(l, i, j);
          informed += x.m.o != 0 || x.m.f != 0;
          differ += x.m.o != y.m.o || x.m.f != y.m.f || x.k != y.k;
        } else {
          informed += ga.log_odds(l, i, j) != 0;
          differ += ga.log_odds(l, i, j) != gb.log_odds(l, i, j);
        }
      }
    }
  }
  EXPECT_GT(informed, 100'000);
  EXPECT_EQ(differ, 0) << "of " << informed << " informed cells";
}

}  // namespace
}  // namespace fg::bench
