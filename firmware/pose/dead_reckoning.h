// Planar pose by dead reckoning from wheel-based distance (or speed x dt) and true heading,
// in the map frame (x east, y north, yaw counter-clockwise from east). The pose estimator
// replaces it; its interface (pose + validity) is what the mapping stages consume.
#pragma once

#include <cstdint>

#include "core/clock.h"
#include "core/counter.h"
#include "proto/messages.h"

namespace fg::pose {

struct Pose2 {
  double x_m = 0.0;
  double y_m = 0.0;
  double yaw_rad = 1.5707963267948966;  ///< ENU: pi/2 = facing north
};

class DeadReckoning {
 public:
  struct Config {
    core::TimeUs speed_timeout_us = 500'000;
    core::TimeUs heading_timeout_us = 500'000;
    double max_step_m = 5.0;  ///< larger distance jumps between two messages are rejected
  };
  struct Counters {
    core::Counter distance_jumps;   ///< implausible distance deltas rejected
    core::Counter speed_fallbacks;  ///< steps integrated from speed x dt (distance n.a.)
    core::Counter steps_without_heading;  ///< motion dropped because the heading was stale
  };

  explicit DeadReckoning(const Config& config) : config_(config) {}

  /// Feeds a decoded true heading (clockwise from north). Constant time.
  void on_heading(double heading_rad, core::TimeUs now_us);
  /// Feeds a decoded WBSD (fields flagged invalid are not used). Constant time.
  void on_wheel(const proto::WheelBasedSpeedDistance& wbsd, core::TimeUs now_us);

  /// Fresh speed and heading at `now_us`: only then may the pose be mapped with.
  bool valid(core::TimeUs now_us) const;
  const Pose2& pose() const { return pose_; }
  const Counters& counters() const { return counters_; }
  /// Signed speed from the last valid WBSD (reverse negative).
  double speed_mps() const { return speed_mps_; }

 private:
  Config config_;
  Pose2 pose_;
  Counters counters_;
  bool have_heading_ = false;
  double yaw_rad_ = 1.5707963267948966;       ///< latest heading as ENU yaw
  double yaw_at_last_step_ = 1.5707963267948966;
  core::TimeUs heading_at_us_ = 0;
  bool have_distance_ = false;
  double last_distance_m_ = 0.0;
  bool have_wheel_ = false;
  core::TimeUs wheel_at_us_ = 0;
  double speed_mps_ = 0.0;
};

}  // namespace fg::pose
