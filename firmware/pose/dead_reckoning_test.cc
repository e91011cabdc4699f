#include "pose/dead_reckoning.h"

#include <gtest/gtest.h>

#include <cmath>

namespace fg::pose {
namespace {

constexpr double kPi = 3.141592653589793;

proto::WheelBasedSpeedDistance wheel(double speed, double distance,
                                     proto::Direction dir = proto::Direction::kForward) {
  proto::WheelBasedSpeedDistance w;
  w.speed_valid = w.distance_valid = true;
  w.speed_mps = speed;
  w.distance_m = distance;
  w.direction = dir;
  return w;
}

TEST(DeadReckoning, IntegratesDistanceAlongHeading) {
  DeadReckoning dr({});
  core::TimeUs t = 1'000'000;
  dr.on_heading(kPi / 2, t);  // east
  dr.on_wheel(wheel(2, 100.0), t);
  for (int k = 1; k <= 50; ++k) {
    t += 100'000;
    dr.on_heading(kPi / 2, t);
    dr.on_wheel(wheel(2, 100.0 + 0.2 * k), t);
  }
  EXPECT_NEAR(dr.pose().x_m, 10.0, 1e-9);
  EXPECT_NEAR(dr.pose().y_m, 0.0, 1e-9);
  EXPECT_TRUE(dr.valid(t));
  EXPECT_FALSE(dr.valid(t + 600'000));
}

TEST(DeadReckoning, SemicircleEndsWhereGeometrySays) {
  // Right U-turn of radius 5 m starting north at the origin: ends at (10, 0) heading south.
  DeadReckoning dr({});
  const int steps = 40;
  const double r = 5.0;
  core::TimeUs t = 1'000'000;
  dr.on_heading(0.0, t);
  dr.on_wheel(wheel(4, 0.0), t);
  for (int k = 1; k <= steps; ++k) {
    t += 100'000;
    const double turned = kPi * k / steps;
    dr.on_heading(turned, t);
    dr.on_wheel(wheel(4, r * turned), t);
  }
  EXPECT_NEAR(dr.pose().x_m, 10.0, 0.01);
  EXPECT_NEAR(dr.pose().y_m, 0.0, 0.01);
  EXPECT_NEAR(dr.pose().yaw_rad, -kPi / 2, 1e-9);
}

TEST(DeadReckoning, ReverseAndWrapAndJumps) {
  DeadReckoning dr({});
  core::TimeUs t = 1'000'000;
  dr.on_heading(0.0, t);  // north
  dr.on_wheel(wheel(1, proto::kWbsdDistanceWrapM - 0.5), t);
  t += 100'000;
  dr.on_wheel(wheel(1, 0.5), t);  // wrapped: +1 m
  EXPECT_NEAR(dr.pose().y_m, 1.0, 1e-6);
  t += 100'000;
  dr.on_wheel(wheel(1, 1.0, proto::Direction::kReverse), t);
  EXPECT_NEAR(dr.pose().y_m, 0.5, 1e-6);
  t += 100'000;
  dr.on_wheel(wheel(1, 100.0), t);  // 99 m in 100 ms: rejected
  EXPECT_NEAR(dr.pose().y_m, 0.5, 1e-6);
  EXPECT_EQ(dr.counters().distance_jumps.value(), 1u);
}

TEST(DeadReckoning, SpeedFallbackWhenDistanceNotAvailable) {
  DeadReckoning dr({});
  core::TimeUs t = 1'000'000;
  dr.on_heading(0.0, t);
  auto w = wheel(2.0, 0.0);
  w.distance_valid = false;
  dr.on_wheel(w, t);
  t += 100'000;
  dr.on_heading(0.0, t);
  dr.on_wheel(w, t);
  EXPECT_NEAR(dr.pose().y_m, 0.2, 1e-9);
  EXPECT_EQ(dr.counters().speed_fallbacks.value(), 1u);
}

TEST(DeadReckoning, DistanceAfterASpeedFallbackIsNotCountedTwice) {
  DeadReckoning dr({});
  core::TimeUs t = 1'000'000;
  dr.on_heading(0.0, t);
  dr.on_wheel(wheel(4.0, 10.0), t);
  for (int k = 1; k <= 5; ++k) {  // 0.5 s with distance not available
    t += 100'000;
    dr.on_heading(0.0, t);
    auto w = wheel(4.0, 0.0);
    w.distance_valid = false;
    dr.on_wheel(w, t);
  }
  EXPECT_NEAR(dr.pose().y_m, 2.0, 1e-9);
  for (int k = 1; k <= 5; ++k) {  // the odometer is back, 2 m further on
    t += 100'000;
    dr.on_heading(0.0, t);
    dr.on_wheel(wheel(4.0, 12.0 + 0.4 * k), t);
  }
  EXPECT_NEAR(dr.pose().y_m, 2.0 + 1.6, 1e-9);  // the first odometer value is a new baseline
}

TEST(DeadReckoning, StaleHeadingDropsMotion) {
  DeadReckoning dr({});
  core::TimeUs t = 1'000'000;
  dr.on_heading(0.0, t);
  dr.on_wheel(wheel(1, 0.0), t);
  t += 700'000;
  dr.on_wheel(wheel(1, 0.7), t);
  EXPECT_EQ(dr.pose().y_m, 0.0);
  EXPECT_EQ(dr.counters().steps_without_heading.value(), 1u);
  EXPECT_FALSE(dr.valid(t));
}

}  // namespace
}  // namespace fg::pose
