// The CANopen sensors of [[canopen.sensors]] through a cycling daemon (docs/canopen.md,
// "CANopen sensors"): the nodes started, an inclinometer's TPDO as the pose's attitude (the
// ISOBUS 127257 then foreign), a distance sensor's as its cone's readings, bad PDOs counted and
// dropped, a heartbeat loss as DM1 520213; and the configuration's errors in words.
#include "app/canopen_sensors.h"

#include <cmath>
#include <cstring>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "app/daemon_test_support.h"
#include "core/math.h"

namespace fg::app {
namespace {

constexpr std::uint8_t kInclinometer = 32;
constexpr std::uint8_t kDistance = 33;

bus::CanFrame pdo(std::uint8_t node, std::initializer_list<std::uint8_t> bytes) {
  bus::CanFrame f = canopen::make_frame(canopen::kTpdo1Base + node, 0);
  for (std::uint8_t b : bytes) f.data[f.len++] = b;
  return f;
}

bus::CanFrame slopes(std::int16_t along, std::int16_t across) {
  const auto a = static_cast<std::uint16_t>(along), c = static_cast<std::uint16_t>(across);
  return pdo(kInclinometer, {static_cast<std::uint8_t>(a), static_cast<std::uint8_t>(a >> 8),
                             static_cast<std::uint8_t>(c), static_cast<std::uint8_t>(c >> 8)});
}

bus::CanFrame distance(std::int32_t mm) {
  const auto v = static_cast<std::uint32_t>(mm);
  return pdo(kDistance, {static_cast<std::uint8_t>(v), static_cast<std::uint8_t>(v >> 8),
                         static_cast<std::uint8_t>(v >> 16), static_cast<std::uint8_t>(v >> 24)});
}

bus::CanFrame heartbeat(std::uint8_t node, canopen::NmtState s) {
  bus::CanFrame f = canopen::make_frame(canopen::kHeartbeatBase + node, 1);
  f.data[0] = static_cast<std::uint8_t>(s);
  return f;
}

std::string toml(const std::string& inclinometer_extra = "") {
  return "[storage]\nenabled = false\n[canopen]\nenabled = true\nnode_id = 34\n"
         "[[canopen.sensors]]\nnode_id = 32\nkind = \"inclinometer\"\n"
         "heartbeat_timeout_ms = 300\n" +
         inclinometer_extra +
         "[[canopen.sensors]]\nnode_id = 33\nkind = \"distance\"\nultrasonic_sensor = 1\n"
         "heartbeat_timeout_ms = 0\n"
         "[grid]\n[[grid.layers]]\nname = \"processed\"\n[[grid.layers]]\nname = \"obstacle\"\n"
         "[ultrasonic]\nenabled = true\nlayer = \"obstacle\"\n"
         "[[ultrasonic.sensors]]\nmount_yaw_deg = 90\n[[ultrasonic.sensors]]\nmax_range_m = 3\n";
}

class CanopenSensorsTest : public ::testing::Test {
 protected:
  void start(const std::string& text = toml()) {
    rig_.create(testing::DaemonRig<>::config_from(text), true);
    rig_.feed_navigation = true;  // its 127257 says level: the inclinometer must win
    rig_.start();
  }
  /// `cycles` cycles with the inclinometer's heartbeat (operational) and `frame` every 5th.
  void run(int cycles, const bus::CanFrame& frame, bool heartbeats = true) {
    rig_.run(
        cycles,
        [&](int k) {
          if (k % 5 == 0) rig_.sensor.inject(frame);
          if (heartbeats && k % 10 == 0) {
            rig_.sensor.inject(heartbeat(kInclinometer, canopen::NmtState::kOperational));
          }
        },
        [](int) {});
  }
  bool started(std::uint8_t node) const {
    for (std::size_t i = 0; i < rig_.sensor.sent_count(); ++i) {
      const bus::CanFrame& f = rig_.sensor.sent(i);
      if (f.id == 0 && f.len == 2 && f.data[0] == 0x01 && f.data[1] == node) return true;
    }
    return false;
  }
  pose::Pose3 attitude() { return rig_.daemon().estimator().odom_pose(rig_.clock.now_us()).pose; }
  bool lost_fault() {
    return rig_.daemon().faults().active(static_cast<std::size_t>(Fault::kCanopenSensorLost));
  }
  testing::DaemonRig<> rig_;
};

TEST_F(CanopenSensorsTest, EveryNodeIsStartedAtStartAndOnItsBootUp) {
  start();
  EXPECT_TRUE(started(kInclinometer));
  EXPECT_TRUE(started(kDistance));
  rig_.sensor.clear_sent();
  run(1, heartbeat(kDistance, canopen::NmtState::kBootUp));
  EXPECT_TRUE(started(kDistance));
  EXPECT_FALSE(started(kInclinometer));  // operational: left alone
}

TEST_F(CanopenSensorsTest, TheInclinometerIsThePosesAttitudeNotTheIsobus127257) {
  start();
  run(100, slopes(300, -250));  // 3.00 deg nose up, 2.50 deg left side down
  const CanopenSensors* s = rig_.daemon().canopen_sensors();
  ASSERT_NE(s, nullptr);
  EXPECT_EQ(rig_.daemon().counters().canopen_pdos_used.value(), 20u);
  // REP-103: pitch nose down positive, roll right side down positive.
  EXPECT_NEAR(core::rad_to_deg(attitude().pitch_rad), -3.0, 1e-9);
  EXPECT_NEAR(core::rad_to_deg(attitude().roll_rad), -2.5, 1e-9);
  EXPECT_GE(rig_.daemon().counters().rx_foreign_source.value(), 9u);  // the level 127257s
}

TEST_F(CanopenSensorsTest, AnInclinometerTurnedByItsMountGivesTheMachinesAngles) {
  start(toml("mount_yaw_deg = 90\nresolution_deg = 0.001\n"));  // its x axis points left
  run(20, slopes(3000, -2500));  // the left side 3 deg up, the nose 2.5 deg up
  EXPECT_NEAR(core::rad_to_deg(attitude().pitch_rad), -2.5, 1e-9);
  EXPECT_NEAR(core::rad_to_deg(attitude().roll_rad), 3.0, 1e-9);
}

TEST_F(CanopenSensorsTest, BadPdosAreCountedAndDropped) {
  start();
  run(20, slopes(300, -250));
  run(20, pdo(kInclinometer, {0x10, 0x27}));  // two bytes of four
  run(20, slopes(9001, 0));                   // 90.01 deg: past the vertical
  EXPECT_EQ(rig_.daemon().counters().canopen_pdos_malformed.value(), 4u);
  EXPECT_EQ(rig_.daemon().counters().canopen_values_implausible.value(), 4u);
  EXPECT_NEAR(core::rad_to_deg(attitude().pitch_rad), -3.0, 1e-9);  // the good one holds
  run(20, distance(0));                                             // a fault value
  run(20, distance(-5));                                            // no distance is negative
  EXPECT_EQ(rig_.daemon().counters().canopen_values_implausible.value(), 12u);
  EXPECT_EQ(rig_.daemon().counters().canopen_pdos_used.value(), 4u);
}

TEST_F(CanopenSensorsTest, ADistanceIsAReadingOfItsConeAndBeyondItsRangeNoEcho) {
  start();
  run(100, distance(1500));
  const std::uint32_t echoes = rig_.daemon().counters().range_readings_mapped.value();
  EXPECT_GE(echoes, 15u);  // 20 sent; the first without a pose yet
  EXPECT_EQ(rig_.daemon().counters().canopen_pdos_used.value(), 20u);
  run(50, distance(0x7FFFFFFF));  // no echo within the sensor's 3 m: it clears its cone
  EXPECT_EQ(rig_.daemon().counters().range_readings_mapped.value(), echoes + 10);
  // Without the CANopen sensor nothing reaches the cone.
  testing::DaemonRig<> bare(testing::DaemonRig<>::config_from(
                                "[storage]\nenabled = false\n[grid]\n[[grid.layers]]\nname = "
                                "\"processed\"\n[[grid.layers]]\nname = \"obstacle\"\n"
                                "[ultrasonic]\nenabled = true\nlayer = \"obstacle\"\n"),
                            true);
  bare.start();
  bare.run(
      100,
      [&](int k) {
        if (k % 5 == 0) bare.sensor.inject(distance(1500));
      },
      [](int) {});
  EXPECT_EQ(bare.daemon().counters().range_readings_mapped.value(), 0u);
}

TEST_F(CanopenSensorsTest, AHeartbeatLossIsDm1UntilTheNodeIsHeardAgain) {
  start();
  run(100, slopes(300, -250));
  EXPECT_FALSE(lost_fault());
  run(19, slopes(300, -250), false);  // 280 ms since the last heartbeat (cycle 90 of 100)
  EXPECT_FALSE(lost_fault());
  run(3, slopes(300, -250), false);
  EXPECT_TRUE(lost_fault());
  EXPECT_EQ(rig_.daemon().canopen_sensors()->nodes().counters().heartbeat_losses.value(), 1u);
  run(2, slopes(300, -250));
  EXPECT_FALSE(lost_fault());
}

/// The configuration's first error for `text`.
std::string error_of(const std::string& text) {
  Config c;
  std::vector<std::string> errors;
  if (parse_config(text, "t.toml", c, errors)) return "";
  return errors.empty() ? "?" : errors.front();
}

TEST(CanopenSensorsConfig, ErrorsNameTheTableTheKeyAndWhatIsAllowed) {
  const std::string on = "[canopen]\nenabled = true\n";
  EXPECT_EQ(error_of("[[canopen.sensors]]\nnode_id = 32\n"),
            "canopen.sensors: needs canopen.enabled = true (and a --sensor channel)");
  EXPECT_EQ(error_of(on + "[[canopen.sensors]]\nkind = \"inclinometer\"\n"),
            "canopen.sensors[0]: needs a node_id");
  EXPECT_EQ(error_of(on + "[[canopen.sensors]]\nnode_id = 16\n"),
            "canopen.sensors[0].node_id = 16: canopen.node_id is the ECU's");
  EXPECT_EQ(error_of(on + "[[canopen.sensors]]\nnode_id = 128\n"),
            "canopen.sensors[0].node_id = 128: allowed 1 .. 127");
  EXPECT_EQ(error_of(on + "[[canopen.sensors]]\nnode_id = 32\n[[canopen.sensors]]\nnode_id = 32\n"),
            "canopen.sensors[1]: node_id 32 / tpdo_cob_id 0x1A0 already used by "
            "canopen.sensors[0]");
  EXPECT_EQ(error_of(on + "[[canopen.sensors]]\nnode_id = 32\ntpdo_cob_id = 0x620\n"),
            "canopen.sensors[0].tpdo_cob_id = 0x620: allowed 0x181 .. 0x57F (the PDO COB-ids)");
  EXPECT_EQ(error_of(on + "[[canopen.sensors]]\nnode_id = 32\nmapping = [0x60100010]\n"),
            "canopen.sensors[0].mapping: an inclinometer's TPDO must map the slopes, 6010h and "
            "6020h (16 bit) or 6110h and 6120h (32 bit)");
  EXPECT_EQ(error_of(on + "[[canopen.sensors]]\nnode_id = 32\nmapping = [0x6010000C]\n"),
            "canopen.sensors[0].mapping: each entry 8, 16 or 32 bits long (its low byte), 64 bits "
            "in all at most");
  EXPECT_EQ(error_of(on + "[[canopen.sensors]]\nnode_id = 32\nmapping = [0x60100010, 1.5]\n"),
            "canopen.sensors[0].mapping = [ 0x60100010, 1.5 ]: expected integers, allowed 0 .. "
            "4294967295");
  EXPECT_EQ(error_of(on + "[[canopen.sensors]]\nnode_id = 33\nkind = \"distance\"\n"),
            "canopen.sensors[0].ultrasonic_sensor = 0: must be a sensor of [[ultrasonic.sensors]] "
            "(0 .. 0) with ultrasonic.enabled = true");
  EXPECT_EQ(error_of(on + "[[canopen.sensors]]\nnode_id = 33\nkind = \"sonar\"\n"),
            "canopen.sensors[0].kind = 'sonar': allowed \"inclinometer\" or \"distance\"");
  EXPECT_EQ(error_of(on + "[[canopen.sensors]]\nnode_id = 32\n[[canopen.sensors]]\nnode_id = 40\n"),
            "canopen.sensors[1]: a second inclinometer; the pose takes one attitude source");
  EXPECT_EQ(error_of(toml()), "");
}

}  // namespace
}  // namespace fg::app
