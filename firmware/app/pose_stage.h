// The pose stage: the cycle's inputs in arrival order into the estimator, each sensor's
// pending measurement given its pose at its own time, and the footprint's sweep ends (steps)
// queued for the map stage and the anchor gate. Fixed memory; bounded by the receive budget.
#pragma once

#include <array>
#include <cstdint>

#include "app/anchor_gate.h"
#include "app/config.h"
#include "app/daemon_counters.h"
#include "app/ingest.h"
#include "app/sensor_channel.h"
#include "gpio/panel.h"
#include "pose/ekf.h"
#include "pose/pose.h"

namespace fg::app {

class PoseStage {
 public:
  /// Footprint sweeps per cycle: bounds the map stage. A cycle sweeps once at its end and once
  /// at each section change it received; under a flood of changes, later sweeps are merged
  /// into the last one (counted).
  static constexpr int kMaxStepsPerCycle = 8;

  /// One sweep end for the map stage's local sweep: where the machine was (odom) and what was
  /// working up to there; `valid` false = the pose was lost (the footprint restarts). The same
  /// step goes to the anchor gate for the global map.
  struct Step {
    pose::Pose2 local;
    std::uint16_t sections;
    bool valid;
    ism::PoseSpread spread;  ///< across the heading, for the processed layer's blur
  };

  PoseStage(const Config& config, AnchorGate& gate, DaemonCounters& counters);
  /// The work switch gates the sections (nullptr: none). Start-up use.
  void attach_gpio(const gpio::Panel* panel) { gpio_ = panel; }

  void run(Ingest& ingest, const SensorChannels& channels, core::TimeUs now_us);

  const std::array<Step, kMaxStepsPerCycle>& steps() const { return steps_; }
  int step_count() const { return step_count_; }
  const pose::Ekf& ekf() const { return ekf_; }
  bool pose_valid() const { return pose_valid_; }
  /// Sections reported working by fresh process data (bit i = section i+1); stale = none, and
  /// none while an attached work switch reads raised.
  std::uint16_t sections_on(core::TimeUs now_us) const;
  /// map->odom for the global map: the filter's (map frame) or the identity (odom frame).
  pose::Transform2 map_from_odom(bool& valid) const;
  /// The odom pose of the latest step, and whether it was valid.
  const pose::Pose2& last_step_pose() const { return last_step_pose_; }
  bool last_step_valid() const { return last_step_valid_; }
  // What the DM1 faults watch: when each input last arrived.
  core::TimeUs last_speed_us() const { return last_speed_us_; }
  core::TimeUs last_heading_us() const { return last_heading_us_; }
  /// Receive time of the latest section states, 0 before the first.
  core::TimeUs sections_at_us() const { return have_sections_ ? sections_at_us_ : 0; }
  /// The latest valid speed reading (m/s, unsigned).
  double last_speed_mps() const { return last_speed_mps_; }

 private:
  void apply(const Input& in);
  void apply_fix(const Input& in);
  /// Queues a sweep end at `t_us` (not before the previous one) with the sections working up
  /// to it, or a pose break when the estimator is not valid; both also go to the anchor gate.
  void push_step(core::TimeUs t_us, std::uint16_t sections);
  ism::PoseSpread spread_at(const pose::PoseEstimate& odom, core::TimeUs t_us) const;

  const Config& config_;
  AnchorGate& gate_;
  DaemonCounters& counters_;
  const gpio::Panel* gpio_ = nullptr;
  pose::Ekf ekf_;
  std::array<Step, kMaxStepsPerCycle> steps_{};
  int step_count_ = 0;
  bool pose_valid_ = false;
  core::TimeUs last_speed_us_ = 0;  ///< latest speed input: sweeps end there (no extrapolation)
  core::TimeUs last_heading_us_ = 0;
  double last_speed_mps_ = 0.0;
  core::TimeUs last_step_us_ = 0;
  pose::Pose2 last_step_pose_{};  ///< odom pose of the latest valid step
  bool last_step_valid_ = false;
  std::uint16_t sections_on_ = 0;
  core::TimeUs sections_at_us_ = 0;
  bool have_sections_ = false;
};

}  // namespace fg::app
