// The odometry (speed sensors and heading) checked against GNSS and against itself, and each
// speed sensor's scale estimated from GNSS (docs/pose.md, "Slip and cross-checks").
//
// Slip is a bias, not noise: a wheel that slips 5 % reads 5 % fast for as long as the soil
// stays the same, so the odom track stretches and map->odom has to absorb a systematic drift
// (with RTK the gate then rejects good fixes; with DGNSS the map pose wanders across track).
// Each speed sensor therefore gets a scale k (true speed = k x reported), estimated over GNSS
// windows: between two accepted fixes at least window_min_m apart (and 30 fix sigmas), on a
// track that turned less than max_turn_rad, the ratio of the GNSS chord to the distance the
// sensor reported is one measurement of k (variance 2 sigma^2 / d^2), fused by a scalar Kalman
// filter with a random walk per window (slip changes with the soil).
//
// Cross-checks:
// - against GNSS: a window ratio further than `disagreement` from 1 (default 30 %, more than a
//   tractor slips) means the sensor is wrong (a radar seeing wet grass, a foreign value): it is
//   dropped for drop_us (readings refused; the filter then uses the next sensor, or has none)
//   and the window counts as a disagreement (DM1). The same window compares the heading with
//   the GNSS course: further apart than course_disagreement_rad (reversing accounted for)
//   drops the heading for drop_us.
// - against each other (with or without GNSS): two sensors fresh together whose scaled speeds
//   differ by more than max(disagreement_mps, disagreement x speed) for disagreement_hold_us
//   are both dropped, unless GNSS confirmed one of them within confirm_us (then only the
//   other): without a reference the filter cannot tell which is right, and mapping stops
//   rather than guess (fail safe, DM1). A later GNSS window that agrees with a sensor takes
//   it back at once.
//
// Fixed size, no allocation; every call is constant time (kSensors sensors).
#pragma once

#include <array>
#include <cstdint>

#include <Eigen/Core>

#include "core/clock.h"
#include "core/counter.h"

namespace fg::pose {

class OdometryCheck {
 public:
  static constexpr int kSensors = 3;  ///< wheel, ground, machine selected (SpeedSensor order)

  struct Config {
    double window_min_m = 10.0;
    double max_turn_rad = 0.35;  ///< 20 degrees
    double disagreement = 0.3;
    double disagreement_mps = 0.5;
    double course_disagreement_rad = 0.35;  ///< 20 degrees
    core::TimeUs disagreement_hold_us = 1'000'000;
    core::TimeUs drop_us = 10'000'000;
    core::TimeUs confirm_us = 30'000'000;
    core::TimeUs max_gap_us = 500'000;  ///< a sensor silent longer leaves the window
    double scale_sigma0 = 0.05;         ///< prior: slip of about 5 %
    double scale_walk_sigma = 0.02;     ///< per window
    double scale_min = 0.7;
    double scale_max = 1.3;
    bool estimate_scale = true;  ///< false: k stays 1 (the cross-checks still run)
  };
  struct Counters {
    core::Counter windows;               ///< GNSS windows evaluated
    core::Counter speed_disagreements;   ///< a sensor against GNSS
    core::Counter pair_disagreements;    ///< two sensors against each other
    core::Counter course_disagreements;  ///< heading against the GNSS course
  };

  explicit OdometryCheck(const Config& config);

  /// Every reading of sensor `s` (reported, unscaled; signed) at `t_us`.
  void on_speed(int s, double reported_mps, core::TimeUs t_us);
  /// An accepted GNSS fix: the antenna in map and base_link's yaw in map at `t_us`.
  /// `signed_speed_mps` tells forward from reverse for the course check.
  void on_fix(const Eigen::Vector2d& antenna_map, double yaw_map_rad, double sigma_m,
              double signed_speed_mps, core::TimeUs t_us);
  /// A pose gap or a re-initialised anchor: the next fix opens a new window.
  void restart() { window_open_ = false; }

  double scale(int s) const { return sensors_[static_cast<std::size_t>(s)].k; }
  double scale_sigma(int s) const;
  /// Readings of `s` may be used at `t_us` (not dropped by a cross-check).
  bool speed_usable(int s, core::TimeUs t_us) const {
    return t_us >= sensors_[static_cast<std::size_t>(s)].dropped_until_us;
  }
  bool heading_usable(core::TimeUs t_us) const { return t_us >= heading_dropped_until_us_; }
  /// A cross-check dropped a speed sensor or the heading within drop_us (DM1).
  bool speed_disagrees(core::TimeUs t_us) const;
  bool course_disagrees(core::TimeUs t_us) const { return !heading_usable(t_us); }
  const Counters& counters() const { return counters_; }

 private:
  struct Sensor {
    bool have = false;
    double last_mps = 0.0;  ///< reported (unscaled)
    core::TimeUs last_us = 0;
    double travelled_m = 0.0;  ///< reported distance, integrated (zero-order hold)
    bool gap = false;          ///< silent for more than max_gap_us since the window opened
    double window_start_m = 0.0;
    bool in_window = false;
    double k = 1.0;
    double k_var = 0.0;
    core::TimeUs dropped_until_us = 0;
    core::TimeUs confirmed_until_us = 0;
  };
  /// Reported distance of `s` up to `t_us` (the last reading held), for window ends.
  double travelled_at(const Sensor& s, core::TimeUs t_us) const;
  void open_window(const Eigen::Vector2d& p, double yaw, core::TimeUs t_us);
  void compare_pair(int s, core::TimeUs t_us);
  /// Pair disagreement onset (0 = agreeing), indexed [lower sensor][higher sensor].
  std::array<std::array<core::TimeUs, kSensors>, kSensors> pair_since_us_{};

  Config config_;
  std::array<Sensor, kSensors> sensors_{};
  bool window_open_ = false;
  int window_sign_ = 0;           ///< direction of travel in the window (0 = not moving yet)
  bool window_reversed_ = false;  ///< the direction changed: chord and distance differ
  Eigen::Vector2d window_p_ = Eigen::Vector2d::Zero();
  double window_yaw_ = 0.0;
  core::TimeUs heading_dropped_until_us_ = 0;
  Counters counters_;
};

}  // namespace fg::pose
