// The map against a hostile bus and lost inputs (docs/reliability.md): the daemon on a fake
// ISOBUS with the simulated tractor, navigation node and implement, and what goes wrong.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>

#include "app/daemon.h"
#include "app/daemon_test_support.h"
#include "io/coverage_store.h"
#include "j1939/address_claimer.h"
#include "j1939/diagnostics.h"
#include "j1939/id.h"
#include "j1939/request.h"
#include "j1939/transport.h"

namespace fg::app {
namespace {

constexpr std::uint8_t kForeign = 0x2A;    ///< claims an address, sends valid-looking garbage
constexpr std::uint8_t kUnclaimed = 0x33;  ///< never claims

/// Valid-looking frames with random values, from foreign nodes and from our own address.
struct Flood {
  std::mt19937 rng{12};
  bool claimed = false;
  std::uint8_t fp_sequence = 0;

  double uniform(double lo, double hi) {
    return std::uniform_real_distribution<double>(lo, hi)(rng);
  }

  template <typename Port>
  void burst(Port& port, std::uint8_t own_address) {
    if (!claimed) {
      port.inject(testing::claim_of(kForeign));
      claimed = true;
    }
    for (std::uint8_t sa : {kForeign, kUnclaimed, own_address}) {
      proto::WheelBasedSpeedDistance w;
      w.speed_valid = w.distance_valid = true;
      w.speed_mps = uniform(0.0, 20.0);
      w.distance_m = uniform(0.0, 1e6);
      w.direction = proto::Direction::kForward;
      if (sa != kForeign) port.inject(proto::encode_wbsd(w, sa));  // the foreign node sends no WBSD
      proto::GroundBasedSpeedDistance g;
      g.speed_valid = g.distance_valid = true;
      g.speed_mps = uniform(0.0, 20.0);
      g.distance_m = uniform(0.0, 1e6);
      g.direction = proto::Direction::kForward;
      port.inject(proto::encode_gbsd(g, sa));
      proto::MachineSelectedSpeed m;
      m.speed_valid = m.distance_valid = true;
      m.speed_mps = uniform(0.0, 20.0);
      m.distance_m = uniform(0.0, 1e6);
      m.direction = proto::Direction::kForward;
      m.source = proto::SpeedSource::kGroundBased;
      port.inject(proto::encode_mss(m, sa));
      proto::VehicleHeading h;
      h.heading_valid = true;
      h.heading_rad = uniform(0.0, 6.28);
      h.reference = proto::HeadingReference::kTrue;
      port.inject(proto::encode_vehicle_heading(h, sa));
      proto::PositionRapid p;
      p.valid = true;
      p.latitude_deg = 52.0 + uniform(-0.01, 0.01);  // within a kilometre: "valid-looking"
      p.longitude_deg = 10.0 + uniform(-0.01, 0.01);
      port.inject(proto::encode_position_rapid(p, sa));
    }
    // And a 129029 with a fix of the best quality, from the foreign node.
    proto::GnssPosition q;
    q.position_valid = q.altitude_valid = q.hdop_valid = true;
    q.latitude_deg = 52.0 + uniform(-0.01, 0.01);
    q.longitude_deg = 10.0 + uniform(-0.01, 0.01);
    q.altitude_m = 100.0;
    q.method = proto::GnssMethod::kRtkFixed;
    q.satellites = 20;
    q.hdop = 0.5;
    std::array<std::uint8_t, proto::kFastPacketMaxLen> payload{};
    const std::size_t len = proto::encode_gnss_position(q, payload);
    std::array<bus::CanFrame, proto::kFastPacketMaxFrames> frames{};
    const std::size_t n =
        proto::encode_fast_packet(proto::kPgnGnssPositionData, 3, kForeign, fp_sequence,
                                  payload.data(), len, frames.data(), frames.size());
    fp_sequence = static_cast<std::uint8_t>((fp_sequence + 1) % 8);
    for (std::size_t i = 0; i < n; ++i) port.inject(frames[i]);
  }
};

/// The reference machine (learned sources, global map in `map`) driving north at 4 m/s from
/// 100 m east, 50 m south of the configured origin, GNSS exact.
struct Field {
  Config config = default_config();
  testing::DaemonRig<bus::BasicFakeCanPort<1024, 256>> rig;
  core::FakeClock& clock = rig.clock;
  bus::BasicFakeCanPort<1024, 256>& port = rig.isobus;
  Daemon* daemon = nullptr;  ///< made by start()
  testing::Tractor& tractor = rig.tractor;
  testing::Navigation& nav = rig.nav;
  bool gnss = true;
  bool navigation_frames = true;  ///< heading and speed from the tractor (a dropout: false)
  Flood* flood = nullptr;
  std::vector<bus::CanFrame> sent;

  explicit Field(bool configure_origin = true) {
    config.storage.enabled = false;
    if (configure_origin) {
      config.pose.has_origin = true;
      config.pose.origin = {52.0, 10.0, 100.0};
    }
    nav.start_east_m = 100.0;
    nav.start_north_m = -50.0;
  }
  /// Starts the daemon and stands 1 s (it claims, the nodes claim, it learns its sources).
  Daemon& start() {
    daemon = &rig.create(config);
    rig.start();
    tractor.speed_mps = 0.0;
    run(1.0);
    tractor.speed_mps = 4.0;
    return *daemon;
  }
  /// Cycles of 10 ms for `seconds`; the nodes send every 100 ms.
  void run(double seconds) {
    rig.feed_navigation = gnss;
    rig.feed_tractor = navigation_frames;
    const int cycles = static_cast<int>(std::lround(seconds * 100.0));
    rig.run(
        cycles,
        [this](int) {
          if (!navigation_frames && rig.feeding()) {  // the machine moves on, unheard
            const double step = tractor.speed_mps * 0.1;
            tractor.distance_m += step;
            tractor.y_m += step;
          }
          if (flood != nullptr && (clock.now_us() / 10'000) % 5 == 0) {
            flood->burst(port, daemon->claimer().address());
          }
        },
        [this](int) {
          for (std::size_t i = 0; i < port.sent_count(); ++i) sent.push_back(port.sent(i));
        });
  }
  /// Passes of the global cell under map point (x, y).
  int passes(double x, double y) const {
    const grid::CoverageMap& g = daemon->coverage();
    const grid::Lattice& lat = g.lattice();
    return g.passes(static_cast<std::int64_t>(std::floor((x - lat.origin_x_m) / lat.resolution_m)),
                    static_cast<std::int64_t>(std::floor((y - lat.origin_y_m) / lat.resolution_m)));
  }
  /// Hints of the last FG_SectionHints sent.
  proto::SectionHints last_hints() const {
    proto::SectionHints h;
    for (auto it = sent.rbegin(); it != sent.rend(); ++it) {
      if (j1939::decode_id(it->id).pgn == proto::kPgnSectionHints) {
        proto::decode_section_hints(*it, h);
        break;
      }
    }
    return h;
  }
};

TEST(Trust, AFloodOfForeignSpeedHeadingAndGnssLeavesTheAreaWithinOnePercent) {
  Field f;
  Flood flood;
  f.flood = &flood;
  Daemon& d = f.start();  // the flood runs from the start, while the daemon learns its sources
  f.run(25.0);            // 100 m north
  f.tractor.speed_mps = 0.0;
  f.run(1.0);
  const grid::CoverageMap& g = d.coverage();
  EXPECT_NEAR(g.processed_area_m2(), 1200.0, 12.0);
  EXPECT_LE(g.overlap_area_m2(), 12.0);
  EXPECT_EQ(f.passes(100.1, -50.0 + 50.1), 1);  // where GNSS put it
  EXPECT_EQ(d.speed_sources().source_address(f.clock.now_us()), 0xF0);
  EXPECT_EQ(d.navigation_sources().source_address(f.clock.now_us()), 0x1C);
  EXPECT_EQ(d.gnss_sources().source_address(f.clock.now_us()), 0x1C);
  EXPECT_GT(d.counters().rx_foreign_source.value() + d.rx_implausible(), 1000u);
  EXPECT_GT(d.counters().rx_unclaimed_source.value(), 1000u);
  EXPECT_GT(d.counters().rx_address_violations.value(), 1000u);
  EXPECT_EQ(d.estimator().counters().gnss_resets.value(), 0u);
}

TEST(Trust, FramesFromOurOwnAddressAreViolationsAnsweredByAReclaim) {
  Field f;
  Daemon& d = f.start();
  ASSERT_TRUE(d.claimer().claimed());
  const std::uint8_t us = d.claimer().address();
  f.sent.clear();
  proto::WheelBasedSpeedDistance w;
  w.speed_valid = w.distance_valid = true;
  w.speed_mps = 15.0;
  for (int k = 0; k < 50; ++k) f.port.inject(proto::encode_wbsd(w, us));  // a flood in one cycle
  f.run(0.5);
  EXPECT_EQ(d.counters().rx_address_violations.value(), 50u);
  EXPECT_EQ(d.claimer().counters().address_violations.value(), 50u);
  int claims = 0;
  for (const bus::CanFrame& fr : f.sent) {
    const j1939::Id id = j1939::decode_id(fr.id);
    claims += id.pgn == j1939::kPgnAddressClaimed && id.source == us;
  }
  EXPECT_EQ(claims, 1);  // re-asserted once, not once per frame
  EXPECT_NEAR(d.estimator().state()(pose::Ekf::kV), 4.0, 0.3);  // the tractor's, not 15 m/s
}

TEST(Trust, ASpeedAndHeadingDropoutWithGnssIsNeverBridged) {
  // 40 m, 2 s without speed and heading (the machine goes on 8 m, GNSS keeps coming), 40 m.
  Field f;
  Daemon& d = f.start();
  f.run(10.0);
  f.navigation_frames = false;
  f.run(2.0);
  EXPECT_FALSE(d.estimator().valid(f.clock.now_us()));
  f.navigation_frames = true;
  f.run(10.0);
  const grid::CoverageMap& g = d.coverage();
  // The 8 m of the gap are not known to be processed; everything else is, once, in place.
  EXPECT_NEAR(g.processed_area_m2(), 12.0 * 80.0, 12.0 * 1.5);
  EXPECT_LE(g.overlap_area_m2(), 1.0);
  const double y0 = -50.0;
  EXPECT_EQ(f.passes(100.1, y0 + 20.0), 1);
  EXPECT_EQ(f.passes(100.1, y0 + 70.0), 1);  // after the gap: where the machine was
  EXPECT_EQ(f.passes(100.1, y0 + 46.0), 0);  // inside the gap: not swept
  EXPECT_EQ(d.anchor_gate().counters().breaks.value(), 1u);
  EXPECT_EQ(d.anchor_gate().counters().dropped.value(), 0u);
}

TEST(Trust, DrivingBeforeTheFirstFixIsHeldAndDrawnWhereTheAnchorPutsIt) {
  // GNSS 10 s late: the first 40 m are held, then re-projected into the map frame.
  Field f;
  f.gnss = false;
  Daemon& d = f.start();
  f.run(10.0);
  EXPECT_EQ(d.coverage().processed_area_m2(), 0.0);  // nothing in a frame not anchored
  EXPECT_GT(d.anchor_gate().held_steps(), 80u);
  EXPECT_NEAR(d.anchor_gate().held_m2(), 12.0 * 40.0, 12.0 * 1.0);
  const proto::SectionHints h = f.last_hints();
  for (unsigned s = 0; s < 8; ++s) EXPECT_EQ(h.hints[s], proto::SectionHint::kNotAvailable);
  f.gnss = true;
  f.run(10.0);
  const grid::CoverageMap& g = d.coverage();
  EXPECT_NEAR(g.processed_area_m2(), 12.0 * 80.0, 12.0 * 1.0);
  EXPECT_LE(g.overlap_area_m2(), 1.0);
  EXPECT_EQ(f.passes(100.1, -50.0 + 10.0), 1);  // the held part, in the map frame
  EXPECT_EQ(f.passes(0.1, 10.0), 0);            // not in odom
  EXPECT_EQ(d.anchor_gate().counters().dropped.value(), 0u);
  EXPECT_GT(d.anchor_gate().counters().held.value(), 80u);
}

TEST(Trust, WithoutAConfiguredOriginTheFirstFixAnchorsHeldCoverageToo) {
  Field f(false);
  f.gnss = false;
  Daemon& d = f.start();
  f.run(6.0);
  f.gnss = true;
  f.run(10.0);
  // The first fix is the origin: the machine's start is 24 m behind it (6 s at 4 m/s).
  EXPECT_NEAR(d.coverage().processed_area_m2(), 12.0 * 64.0, 12.0 * 1.0);
  EXPECT_EQ(f.passes(0.1, -12.0), 1);
  EXPECT_LE(d.coverage().overlap_area_m2(), 1.0);
}

TEST(Trust, AGapBeforeAnyFixDropsWhatCannotBePlacedAndSaysSo) {
  Field f;
  f.gnss = false;
  Daemon& d = f.start();
  f.run(5.0);  // 20 m unanchored
  f.navigation_frames = false;
  f.run(2.0);  // a gap: the odom frame of those 20 m is lost for good
  f.navigation_frames = true;
  f.gnss = true;
  f.run(5.0);
  EXPECT_GT(d.anchor_gate().counters().dropped.value(), 40u);
  EXPECT_NEAR(d.anchor_gate().dropped_m2(), 12.0 * 20.0, 12.0 * 1.5);
  EXPECT_NEAR(d.coverage().processed_area_m2(), 12.0 * 20.0, 12.0 * 1.0);  // after the fix only
  EXPECT_EQ(f.passes(100.1, -50.0 + 10.0), 0);
}

TEST(Trust, NineDrivesWithNoisyFixesNeverReanchorMidPass) {
  // The stripe a re-anchoring left across a pass: with the slip estimated and every jump
  // restarted, no pass re-anchors, under RTK noise and under DGNSS noise, whatever the draw.
  for (const auto& [method, sigma] : {std::pair{proto::GnssMethod::kRtkFixed, 0.02},
                                      std::pair{proto::GnssMethod::kDgnssFix, 0.7}}) {
    for (unsigned seed = 1; seed <= 9; ++seed) {
      Field f;
      f.nav.method = method;
      f.nav.noise_m = sigma;
      f.nav.rng.seed(seed);
      Daemon& d = f.start();
      f.run(25.0);  // 100 m
      SCOPED_TRACE(::testing::Message() << "sigma " << sigma << " seed " << seed);
      EXPECT_EQ(d.estimator().counters().gnss_resets.value(), 0u);
      EXPECT_EQ(d.footprint().counters().jumped.value(), 0u);
      // A 100 m pass is 1200 m2; DGNSS noise (0.7 m a fix) moves the swath's ends too.
      const double tolerance = sigma < 0.1 ? 12.0 : 24.0;
      EXPECT_NEAR(d.coverage().processed_area_m2(), 1200.0, tolerance);
      EXPECT_LE(d.coverage().overlap_area_m2(), tolerance);
      std::printf("noisy drive: sigma %.2f m seed %u: %.1f m2, overlap %.1f m2\n", sigma, seed,
                  d.coverage().processed_area_m2(), d.coverage().overlap_area_m2());
    }
  }
}

TEST(Trust, AFixTypeSlipFromRtkToDgnssIsNoJumpSweptAndNoStripe) {
  // 50 m under RTK, then DGNSS whose positions sit 0.8 m east: map->odom moves over to it in
  // small steps, each swept or held, none across a jump.
  Field f;
  Daemon& d = f.start();
  f.run(12.5);
  f.nav.method = proto::GnssMethod::kDgnssFix;
  f.nav.offset_east_m = 0.8;
  f.run(12.5);
  EXPECT_EQ(d.estimator().counters().gnss_resets.value(), 0u);
  EXPECT_NEAR(d.coverage().processed_area_m2(), 1200.0, 12.0);
  EXPECT_LE(d.coverage().overlap_area_m2(), 12.0);
  for (double y = 2.0; y < 98.0; y += 1.0) {  // no stripe across the pass
    EXPECT_EQ(f.passes(100.1, -50.0 + y), 1) << y;
  }
}

/// Frames the daemon sent of `pgn` (and, for an acknowledgement, with this control byte).
int count_sent(const std::vector<bus::CanFrame>& sent, std::uint32_t pgn, int control = -1) {
  int n = 0;
  for (const bus::CanFrame& f : sent) {
    if (j1939::decode_id(f.id).pgn != pgn) continue;
    if (control < 0 || f.data[0] == control) ++n;
  }
  return n;
}

TEST(Trust, ARequestFloodIsAnsweredWithinTheBusBudget) {
  Field f;
  Daemon& d = f.start();
  const std::uint8_t us = d.claimer().address();
  f.sent.clear();
  // 1000 requests a second for FG_Diagnostics, sent to us, padded to 8 bytes as many nodes do.
  for (int k = 0; k < 1000; ++k) {
    bus::CanFrame r = j1939::AddressClaimer::request_frame(proto::kPgnDiagnostics, 0x2B, us);
    r.len = 8;
    for (std::size_t i = 3; i < 8; ++i) r.data[i] = 0xFF;
    for (int q = 0; q < 10; ++q) f.port.inject(r);
    f.run(0.01);
  }
  const int answers = count_sent(f.sent, proto::kPgnDiagnostics) - 10;  // less the periodic ones
  const int busy = count_sent(f.sent, j1939::kPgnAcknowledgement,
                              static_cast<int>(j1939::AckControl::kCannotRespond));
  EXPECT_GE(answers, 150);           // they are answered (padded requests included) ...
  EXPECT_LE(answers, 10 + 20 * 10);  // ... within the answer rate
  EXPECT_GE(busy, 1);
  EXPECT_LE(busy, 5 + 5 * 10);
  const std::uint32_t own = d.bus_load().own_load_permille(f.clock.now_us());
  std::printf("request flood: %d answers, %d busy NACKs in 10 s, own bus load %.1f %%\n", answers,
              busy, own / 10.0);
  EXPECT_LT(own, 50u);  // the 5 % budget
}

TEST(Trust, StorageFaultsOfEarlierRunsAreDm2UntilADm3ClearsThem) {
  Field f;
  io::CoverageStore::FaultCounts history;
  history.count[static_cast<std::size_t>(io::CoverageStore::FaultKind::kSnapshotSetAside)] = 2;
  history.count[static_cast<std::size_t>(io::CoverageStore::FaultKind::kDatumSetAside)] = 1;
  f.daemon = &f.rig.create(f.config);
  f.daemon->load_storage_history(history);
  f.rig.start();
  f.run(1.0);
  const std::uint8_t us = f.daemon->claimer().address();
  auto dm2 = [&] {
    f.sent.clear();
    f.port.inject(j1939::AddressClaimer::request_frame(j1939::kPgnDm2, 0x2B, us));
    f.run(0.05);
    for (const bus::CanFrame& fr : f.sent) {
      if (j1939::decode_id(fr.id).pgn == j1939::kPgnDm2) return fr;
    }
    return bus::CanFrame{};
  };
  // Two DTCs: more than one frame, so DM2 goes by BAM; its announcement names DM2.
  f.sent.clear();
  f.port.inject(j1939::AddressClaimer::request_frame(j1939::kPgnDm2, 0x2B, us));
  f.run(0.05);
  bool announced = false;
  for (const bus::CanFrame& fr : f.sent) {
    announced |= j1939::decode_id(fr.id).pgn == j1939::kPgnTpCm && fr.data[0] == j1939::kTpBam &&
                 (fr.data[5] | fr.data[6] << 8 | fr.data[7] << 16) == j1939::kPgnDm2;
  }
  EXPECT_TRUE(announced);
  f.run(1.0);
  f.port.inject(j1939::AddressClaimer::request_frame(j1939::kPgnDm3, 0x2B, us));
  f.run(0.05);
  EXPECT_EQ(
      count_sent(f.sent, j1939::kPgnAcknowledgement, static_cast<int>(j1939::AckControl::kAck)), 1);
  const bus::CanFrame cleared = dm2();  // single frame: no DTC
  EXPECT_EQ(cleared.len, 8u);
  EXPECT_EQ(cleared.data[2] | cleared.data[3] << 8, 0);  // SPN 0 = none
}

}  // namespace
}  // namespace fg::app
