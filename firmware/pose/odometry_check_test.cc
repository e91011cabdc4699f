#include "pose/odometry_check.h"

#include <gtest/gtest.h>

#include <cmath>

#include "core/math.h"

namespace fg::pose {
namespace {

constexpr int kWheel = 0;
constexpr int kGround = 1;
constexpr double kNorth = core::kHalfPi;

/// A straight drive north at `true_mps`; the wheel reports (1 + slip) x, the radar `radar_x`
/// times the true speed (negative: not sent); a fix (exact) every `fix_every` of the 100 ms ticks.
struct Drive {
  OdometryCheck check{OdometryCheck::Config{}};
  core::TimeUs t = 1'000'000;
  double y = 0.0;
  void run(double seconds, double true_mps, double slip, double radar_x = -1.0, int fix_every = 1,
           double sigma_m = 0.03) {
    const int ticks = static_cast<int>(std::lround(seconds * 10.0));
    for (int k = 0; k < ticks; ++k) {
      t += 100'000;
      y += true_mps * 0.1;
      check.on_speed(kWheel, true_mps * (1.0 + slip), t);
      if (radar_x >= 0.0) check.on_speed(kGround, true_mps * radar_x, t + 1000);
      if (k % fix_every == 0) {
        check.on_fix({0.0, y}, kNorth, sigma_m, true_mps, t + 2000);
      }
    }
  }
};

TEST(OdometryCheck, AFivePercentSlippingWheelIsScaledFromRtkWindows) {
  Drive d;
  d.run(30.0, 4.0, 0.05);  // 120 m
  // True speed = k x reported: k = 1 / 1.05.
  EXPECT_NEAR(d.check.scale(kWheel), 1.0 / 1.05, 0.002);
  EXPECT_LT(d.check.scale_sigma(kWheel), 0.01);
  EXPECT_GE(d.check.counters().windows.value(), 10u);
  EXPECT_TRUE(d.check.speed_usable(kWheel, d.t));
  EXPECT_FALSE(d.check.speed_disagrees(d.t));
}

TEST(OdometryCheck, DgnssNeedsLongerWindowsButConvergesToo) {
  Drive d;
  d.run(120.0, 4.0, 0.05, -1.0, 1, 0.7);  // 480 m, fixes of 0.7 m (exact here)
  EXPECT_NEAR(d.check.scale(kWheel), 1.0 / 1.05, 0.003);
  EXPECT_LE(d.check.counters().windows.value(), 480u / 21u + 1u);  // 30 sigma = 21 m windows
}

TEST(OdometryCheck, ARadarReadingFarFromGnssIsDroppedAndTheWheelKept) {
  Drive d;
  d.run(10.0, 4.0, 0.0, 0.5);  // the radar says half the speed
  EXPECT_FALSE(d.check.speed_usable(kGround, d.t));
  EXPECT_TRUE(d.check.speed_usable(kWheel, d.t));
  EXPECT_TRUE(d.check.speed_disagrees(d.t));
  EXPECT_GE(d.check.counters().speed_disagreements.value(), 1u);
}

TEST(OdometryCheck, WithoutGnssTwoSensorsThatDisagreeAreBothDropped) {
  Drive d;
  for (int k = 0; k < 30; ++k) {  // 3 s: wheel 4 m/s, radar 2 m/s, no fix at all
    d.t += 100'000;
    d.check.on_speed(kWheel, 4.0, d.t);
    d.check.on_speed(kGround, 2.0, d.t + 1000);
  }
  EXPECT_FALSE(d.check.speed_usable(kWheel, d.t));
  EXPECT_FALSE(d.check.speed_usable(kGround, d.t));
  EXPECT_EQ(d.check.counters().pair_disagreements.value(), 1u);
}

TEST(OdometryCheck, AfterGnssConfirmedOneSensorOnlyTheOtherIsDropped) {
  Drive d;
  d.run(10.0, 4.0, 0.0, 1.0);     // both agree with GNSS: confirmed
  for (int k = 0; k < 30; ++k) {  // then GNSS is lost and the radar goes wrong
    d.t += 100'000;
    d.check.on_speed(kWheel, 4.0, d.t);
    d.check.on_speed(kGround, 0.0, d.t + 1000);
  }
  // Both were confirmed: neither can be trusted over the other.
  EXPECT_FALSE(d.check.speed_usable(kGround, d.t));
  EXPECT_FALSE(d.check.speed_usable(kWheel, d.t));
}

TEST(OdometryCheck, SlipWithinTheBoundIsNoDisagreement) {
  Drive d;
  d.run(20.0, 4.0, 0.2, 1.0);  // the wheel slips 20 %, the radar is right
  EXPECT_TRUE(d.check.speed_usable(kWheel, d.t));
  EXPECT_TRUE(d.check.speed_usable(kGround, d.t));
  EXPECT_EQ(d.check.counters().pair_disagreements.value(), 0u);
  EXPECT_NEAR(d.check.scale(kWheel), 1.0 / 1.2, 0.005);
}

TEST(OdometryCheck, AHeadingThatDisagreesWithTheGnssCourseIsDropped) {
  OdometryCheck check{OdometryCheck::Config{}};
  core::TimeUs t = 0;
  for (int k = 0; k < 100; ++k) {  // driving east, the heading says north
    t += 100'000;
    check.on_speed(kWheel, 4.0, t);
    check.on_fix({0.4 * k, 0.0}, kNorth, 0.03, 4.0, t);
  }
  EXPECT_FALSE(check.heading_usable(t));
  EXPECT_GE(check.counters().course_disagreements.value(), 1u);
}

TEST(OdometryCheck, ReversingIsNoDisagreementAndNoScaleMeasurement) {
  OdometryCheck check{OdometryCheck::Config{}};
  core::TimeUs t = 0;
  double y = 0.0;
  for (int k = 0; k < 200; ++k) {  // 5 s forward, 5 s back, repeated: chord << distance
    t += 100'000;
    const double v = (k / 50) % 2 == 0 ? 2.0 : -2.0;
    y += v * 0.1;
    check.on_speed(kWheel, v, t);
    check.on_fix({0.0, y}, kNorth, 0.03, v, t);
  }
  EXPECT_TRUE(check.speed_usable(kWheel, t));
  EXPECT_TRUE(check.heading_usable(t));
  EXPECT_NEAR(check.scale(kWheel), 1.0, 0.01);
}

}  // namespace
}  // namespace fg::pose
