// The map stage's cost model (docs/performance.md, "Bounded time"): what each step of a
// sensor's work costs, estimated from the configuration as a + b x (cells or beams or
// particles), with constants calibrated on the reference host by fg_bench_daemon (it prints
// each step's measured time beside its estimate) and multiplied by cycle.cost_scale for a
// slower ECU. The map stage runs a step only while its estimate fits the cycle's map budget,
// the rest waits for the next cycle; work too large for one step is split (a scan into ranges
// of beams, an image into bands) so that one step takes at most kStepShare of the budget. The
// schedule check refuses a configuration whose steps, or whose sustained sensor load at the
// configured rates, do not fit. Built once at start-up; the estimates are constant time.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "core/clock.h"

namespace fg::app {

struct Config;

class CostModel {
 public:
  /// The map stage's share of each cycle is planned to at most this fraction of the budget
  /// (the rest absorbs bursts: an image, a scan and 16 readings landing together).
  static constexpr double kMaxSustainedShare = 0.8;
  /// The largest share of the budget one step is sized to. Small steps pack a cycle well (a
  /// step that does not fit waits whole) and bound how far a slow step runs past the budget;
  /// each step costs a few µs of set-up (a band's plan, a LiDAR step's fixed part).
  static constexpr double kStepShare = 0.25;
  /// The worst receive + pose + publish stages of a cycle on the reference host, for the check
  /// that the map budget leaves them room within the period.
  static constexpr double kOtherStagesUs = 600.0;

  /// `config` validated and resolved (Config::resolved set for every enabled sensor).
  explicit CostModel(const Config& config);

  /// The map stage's budget a cycle.
  core::TimeUs budget_us() const { return budget_us_; }

  /// Downward or planar LiDAR: beams per step and a step's estimate (a planar scan is one).
  std::uint32_t lidar_beams_per_step() const { return lidar_beams_per_step_; }
  core::TimeUs lidar_step_us(std::uint32_t beams) const;
  /// Downward LiDAR: the write-out of a scan's merge cache and the fusion of its patches (its
  /// own step when the scan is split, else part of the one step); 0 for a planar LiDAR.
  core::TimeUs lidar_write_out_us() const;
  /// Downward LiDAR: the visibility pass over a scan (lidar.clip_occluded), part of its first
  /// step; 0 without it.
  core::TimeUs lidar_visibility_us() const;
  /// Label images: bands per image of the IPM (and of the contradicting IPM) and one band's
  /// estimate; detection lists are one step.
  std::uint32_t ipm_bands() const { return ipm_bands_; }
  core::TimeUs ipm_band_us() const { return us(ipm_band_); }
  std::uint32_t contradicting_bands() const { return contradicting_bands_; }
  core::TimeUs contradicting_band_us() const { return us(contradicting_band_); }
  core::TimeUs detection_list_us() const { return us(list_); }
  /// One ultrasonic reading.
  core::TimeUs reading_us() const { return us(reading_); }

  /// Estimated map-stage time a second at the configured sensor rates.
  double sustained_us_per_s() const { return sustained_us_per_s_; }
  /// The largest step any sensor can ask for, and what it is (with the keys that size it).
  double largest_step_us() const { return largest_step_; }
  const char* largest_step() const { return largest_step_name_; }

 private:
  core::TimeUs us(double estimate) const;
  void consider(double step, const char* name);

  double scale_;
  core::TimeUs budget_us_;
  bool lidar_planar_ = false;
  double lidar_step_fixed_ = 0.0, lidar_beam_ = 0.0, lidar_write_out_ = 0.0;
  double lidar_visibility_ = 0.0;
  std::uint32_t lidar_beams_per_step_ = 1;
  std::uint32_t ipm_bands_ = 1, contradicting_bands_ = 1;
  double ipm_band_ = 0.0, contradicting_band_ = 0.0, list_ = 0.0, reading_ = 0.0;
  double sustained_us_per_s_ = 0.0;
  double largest_step_ = 0.0;
  const char* largest_step_name_ = "none";
};

/// Appends an error naming the keys to change when the configured sensors do not fit the map
/// budget: a step larger than the budget, a sustained load above kMaxSustainedShare of it, or
/// a budget that leaves the other stages no room within cycle.period_ms.
void check_schedule(const Config& config, std::vector<std::string>& errors);

}  // namespace fg::app
