// The daemon with a serial GNSS receiver (--gnss) on a pseudo-terminal pair: the NMEA 0183 a
// test writes into the master goes through the port's non-blocking reads, the sentence
// assembler and the pose inputs into the estimator, as on the machine.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>

#include "app/daemon_test_support.h"
#include "app/gnss_serial_test_support.h"
#include "bus/pty_test_support.h"
#include "bus/serial_port.h"
#include "core/math.h"

namespace fg::app {
namespace {

using testing::DaemonRig;
using testing::SerialReceiver;

Config origin_config() {
  return DaemonRig<>::config_from(
      "[pose]\norigin_latitude_deg = 52.0\norigin_longitude_deg = 10.0\norigin_height_m = 100.0\n");
}

/// A pty pair whose slave is the daemon's serial GNSS port, opened and attached: what the
/// tests' receiver writes into the master, the daemon reads.
struct SerialLink {
  bus::PtyPair pty;
  bus::SerialPort port{bus::SerialSpec{pty.slave_path(), 115200}};
  explicit SerialLink(Daemon& d) {
    if (pty.ok() && port.open() == 0) d.attach_gnss(&port);
  }
  bool ok() const { return pty.ok() && port.is_open(); }
};

/// Drives `cycles` cycles; on every feeding cycle (10 Hz) the receiver sends an epoch of where
/// the tractor is, then the tractor its next 100 ms (as the navigation node's fixes come first).
/// Returns the time of the last epoch.
core::TimeUs drive(DaemonRig<>& rig, bus::PtyPair& pty, SerialReceiver& rx, int cycles) {
  rig.feed_tractor = false;
  core::TimeUs last_us = 0;
  rig.run(cycles, [&](int) {
    if (rig.feeding()) {
      ASSERT_TRUE(rx.send(pty, rig.tractor));
      rig.tractor.tick(rig.isobus, 100'000, rig.clock.now_us());
      last_us = rig.clock.now_us();
    }
  });
  return last_us;
}

TEST(DaemonSerialGnss, TheMapPoseFollowsTheNmeaPositions) {
  DaemonRig<> rig(origin_config());
  Daemon& d = rig.daemon();
  SerialLink link(d);
  ASSERT_TRUE(link.ok()) << link.port.failed_step();
  SerialReceiver rx;
  rx.start_east_m = 100.0;  // the machine starts 100 m east and 50 m south of the origin
  rx.start_north_m = -50.0;
  rig.start();
  drive(rig, link.pty, rx, 1'000);                               // 40 m north at 4 m/s
  rx.corrupt_next = true;                                        // one GGA hit by noise
  const core::TimeUs last_us = drive(rig, link.pty, rx, 1'500);  // 60 m more

  const pose::Transform2Estimate m = d.estimator().map_from_odom();
  ASSERT_TRUE(m.valid);
  EXPECT_NEAR(m.transform.x_m, 100.0, 0.05);
  EXPECT_NEAR(m.transform.y_m, -50.0, 0.05);
  // At the last epoch the tractor was where it is now less its last 100 ms (0.4 m north).
  const pose::PoseEstimate p = d.estimator().map_pose(last_us);
  ASSERT_TRUE(p.valid);
  EXPECT_NEAR(p.pose.position.x(), 100.0 + rig.tractor.x_m, 0.05);
  EXPECT_NEAR(p.pose.position.y(), -50.0 + rig.tractor.y_m - 0.4, 0.05);
  // RTK fixed: the map pose's sigma is centimetres (DGNSS would give decimetres).
  EXPECT_LT(std::sqrt(p.covariance(0, 0)), 0.05);
  // 250 epochs, one GGA corrupted: 249 fixes from 250 x (RMC + GGA) - 1 sentences.
  const proto::Nmea0183Reader::Counters& n = d.nmea_counters();
  EXPECT_EQ(n.checksum_errors.value(), 1u);
  EXPECT_EQ(n.sentences_ok.value(), 499u);
  EXPECT_EQ(n.unsupported.value(), 250u);  // GSV
  EXPECT_EQ(n.malformed.value(), 0u);
  EXPECT_EQ(n.overlong.value(), 0u);
  EXPECT_EQ(d.estimator().counters().gnss_updates.value(), 249u);
  EXPECT_EQ(d.estimator().counters().gnss_gated.value(), 0u);
  // The global map is drawn where the fixes put the machine.
  EXPECT_NEAR(d.coverage().processed_area_m2(), 1200.0, 12.0);
  const grid::Lattice& lat = d.coverage().lattice();
  EXPECT_EQ(d.coverage().passes(
                static_cast<std::int64_t>(std::floor((100.1 - lat.origin_x_m) / lat.resolution_m)),
                static_cast<std::int64_t>(std::floor((0.1 - lat.origin_y_m) / lat.resolution_m))),
            1);
  EXPECT_EQ(d.counters().gnss_read_errors.value(), 0u);
}

TEST(DaemonSerialGnss, FollowsReceiversOfOneToTwentyHertz) {
  for (const int hz : {1, 5, 20}) {
    DaemonRig<> rig(origin_config());
    Daemon& d = rig.daemon();
    SerialLink link(d);
    ASSERT_TRUE(link.ok());
    SerialReceiver rx;
    rig.feed_tractor = false;
    const int epoch_cycles = 100 / hz;                              // 10 ms cycles
    const int tick_cycles = epoch_cycles < 10 ? epoch_cycles : 10;  // WBSD at 10 Hz or faster
    rig.start();
    rig.run(2'000, [&](int k) {  // 20 s, 80 m north
      if (k % tick_cycles != 0) return;
      if (k % epoch_cycles == 0) {
        ASSERT_TRUE(rx.send(link.pty, rig.tractor));
      }
      rig.tractor.tick(rig.isobus, static_cast<core::TimeUs>(tick_cycles) * 10'000,
                       rig.clock.now_us());
    });
    const pose::Transform2Estimate m = d.estimator().map_from_odom();
    ASSERT_TRUE(m.valid) << hz;
    EXPECT_NEAR(m.transform.x_m, 0.0, 0.05) << hz;
    EXPECT_NEAR(m.transform.y_m, 0.0, 0.05) << hz;
    EXPECT_EQ(d.estimator().counters().gnss_updates.value(), static_cast<unsigned>(20 * hz)) << hz;
    EXPECT_EQ(d.nmea_counters().sentences_ok.value(), static_cast<unsigned>(2 * 20 * hz)) << hz;
    EXPECT_NEAR(d.coverage().processed_area_m2(), 80.0 * 12.0, 20.0) << hz;
  }
}

TEST(DaemonSerialGnss, TheFixQualityIsTheRank) {
  // GGA quality 1 (autonomous GPS) is rank 1, below pose.gnss_min_rank 2: never anchors.
  DaemonRig<> rig(origin_config());
  SerialLink link(rig.daemon());
  ASSERT_TRUE(link.ok());
  SerialReceiver rx;
  rx.quality = 1;
  rig.start();
  drive(rig, link.pty, rx, 300);
  EXPECT_FALSE(rig.daemon().estimator().map_from_odom().valid);
  EXPECT_EQ(rig.daemon().estimator().counters().gnss_below_threshold.value(), 30u);
  // Quality 2 (DGPS), rank 2: anchors at the next fix.
  rx.quality = 2;
  drive(rig, link.pty, rx, 100);
  EXPECT_TRUE(rig.daemon().estimator().map_from_odom().valid);
  EXPECT_EQ(rig.daemon().estimator().counters().gnss_updates.value(), 10u);
}

TEST(DaemonSerialGnss, TheGstSigmaIsTheFixesSigmaWithinOneFixQuality) {
  // DGNSS (quality 2): the method's sigma is 0.7 m; the receiver's GST says 0.05 m.
  const auto map_sigma = [](DaemonRig<>& rig, bool gst) {
    SerialLink link(rig.daemon());
    EXPECT_TRUE(link.ok());
    SerialReceiver rx;
    rx.quality = 2;
    rx.gst_sigma_m = gst ? 0.05 : -1.0;
    rig.start();
    const core::TimeUs last_us = drive(rig, link.pty, rx, 600);
    return std::sqrt(rig.daemon().estimator().map_pose(last_us).covariance(0, 0));
  };
  DaemonRig<> with_gst(origin_config()), without(origin_config());
  const double measured = map_sigma(with_gst, true);
  const double table = map_sigma(without, false);
  EXPECT_LT(measured, 0.05);
  EXPECT_GT(table, 0.1);  // 0.7 m fixes, filtered over 60 epochs
  EXPECT_LT(measured, table / 4) << measured << " vs " << table;
  const pose::Ekf::Counters& c = with_gst.daemon().estimator().counters();
  EXPECT_EQ(c.gnss_updates.value(), 60u);
  EXPECT_EQ(c.gnss_measured_sigma.value(), 59u);  // the first GGA had no GST before it
  EXPECT_EQ(without.daemon().estimator().counters().gnss_measured_sigma.value(), 0u);
}

TEST(DaemonSerialGnss, AGstOfAnotherFixQualityIsNotTaken) {
  DaemonRig<> rig(origin_config());
  SerialLink link(rig.daemon());
  ASSERT_TRUE(link.ok());
  SerialReceiver rx;
  rx.gst_sigma_m = 0.01;  // RTK fixed
  rig.start();
  drive(rig, link.pty, rx, 100);
  const pose::Ekf::Counters& c = rig.daemon().estimator().counters();
  EXPECT_EQ(c.gnss_measured_sigma.value(), 9u);
  rx.quality = 5;  // RTK float from the next epoch: its GGA must not take the fixed one's GST
  drive(rig, link.pty, rx, 100);
  EXPECT_EQ(c.gnss_measured_sigma.value(), 18u);  // 9 of 10: the first float fix without
}

TEST(DaemonSerialGnss, TheSerialReceiverIsTheOnlyGnssSource) {
  DaemonRig<> rig(origin_config());
  rig.feed_navigation = true;  // a navigation node with its own 129025 / 129029, 3 m off
  rig.nav.offset_east_m = 3.0;
  SerialLink link(rig.daemon());
  ASSERT_TRUE(link.ok());
  SerialReceiver rx;
  rig.start();
  drive(rig, link.pty, rx, 500);
  const pose::Transform2Estimate m = rig.daemon().estimator().map_from_odom();
  ASSERT_TRUE(m.valid);
  EXPECT_NEAR(m.transform.x_m, 0.0, 0.05);  // the serial receiver's, not the bus's 3 m
  EXPECT_EQ(rig.daemon().estimator().counters().gnss_gated.value(), 0u);
  EXPECT_GE(rig.daemon().counters().rx_foreign_source.value(), 50u);  // 129025 at 10 Hz
}

TEST(DaemonSerialGnss, HeadingFromThsOnlyWhileNoBusHeadingIsFresh) {
  DaemonRig<> rig(origin_config());
  rig.tractor.send_heading = false;  // the receiver is the compass
  rig.tractor.heading_rad = core::deg_to_rad(30.0);
  Daemon& d = rig.daemon();
  SerialLink link(d);
  ASSERT_TRUE(link.ok());
  SerialReceiver rx;
  rx.heading = true;
  rig.start();
  drive(rig, link.pty, rx, 500);
  ASSERT_TRUE(d.estimator().valid(rig.clock.now_us()));              // speed + the THS heading
  EXPECT_EQ(d.estimator().counters().heading_updates.value(), 49u);  // the first starts it
  // REP-103 yaw = pi/2 - heading.
  EXPECT_NEAR(d.estimator().state()(pose::Ekf::kYaw), core::deg_to_rad(60.0), 1e-3);
  EXPECT_EQ(d.counters().gnss_heading_superseded.value(), 0u);
  // The tractor's 127250 comes back: it is the heading, the receiver's is counted and unused.
  rig.tractor.send_heading = true;
  drive(rig, link.pty, rx, 200);
  EXPECT_EQ(d.counters().gnss_heading_superseded.value(), 20u);
  EXPECT_EQ(d.estimator().counters().heading_updates.value(), 69u);
}

TEST(DaemonSerialGnss, AVanishedReceiverIsCountedAndReopenedOnceASecond) {
  // The port opens a symlink, as a udev name (/dev/gnss0 -> ttyUSB0) that follows a replug.
  const std::string link = ::testing::TempDir() + "fg_gnss_" + std::to_string(getpid());
  std::filesystem::remove(link);
  auto pty = std::make_unique<bus::PtyPair>();
  ASSERT_TRUE(pty->ok());
  std::filesystem::create_symlink(pty->slave_path(), link);
  DaemonRig<> rig(origin_config());
  bus::SerialPort port({link, 115200});
  ASSERT_EQ(port.open(), 0);
  Daemon& d = rig.daemon();
  d.attach_gnss(&port);
  SerialReceiver rx;
  rig.start();
  drive(rig, *pty, rx, 100);
  EXPECT_EQ(d.estimator().counters().gnss_updates.value(), 10u);
  pty.reset();  // unplugged
  rig.run(150, [&](int) {
    if (rig.feeding()) rig.tractor.tick(rig.isobus, 100'000, rig.clock.now_us());
  });
  EXPECT_EQ(d.counters().gnss_read_errors.value(), 1u);
  EXPECT_EQ(d.counters().gnss_reopens.value(), 0u);  // tried at 1 s: the device is gone
  EXPECT_FALSE(port.is_open());
  // Plugged in again (a new tty behind the same name): reopened at the next try, fixes flow.
  auto again = std::make_unique<bus::PtyPair>();
  ASSERT_TRUE(again->ok());
  std::filesystem::remove(link);
  std::filesystem::create_symlink(again->slave_path(), link);
  rig.run(100, [&](int) {
    if (!rig.feeding()) return;
    if (port.is_open()) {
      ASSERT_TRUE(rx.send(*again, rig.tractor));
    }
    rig.tractor.tick(rig.isobus, 100'000, rig.clock.now_us());
  });
  EXPECT_EQ(d.counters().gnss_reopens.value(), 1u);
  EXPECT_TRUE(port.is_open());
  drive(rig, *again, rx, 100);
  EXPECT_GE(d.estimator().counters().gnss_updates.value(), 20u);
  EXPECT_EQ(d.counters().gnss_read_errors.value(), 1u);
  std::filesystem::remove(link);
}

}  // namespace
}  // namespace fg::app
