// The LiDAR on the sensor bus (lidar.enabled): scan frames assembled in the receive stage,
// each complete scan mapped in the map stage with the pose at the time its last frame
// arrived, through the downward (Eq. 3-6) or the planar ray ISM. A downward scan larger than
// a step of the cost model is mapped a range of beams per step, over as many cycles as the
// map budget needs, into patches of its own that are fused when its last beam is in. Up to
// kQueue scans wait meanwhile; a scan completing while the queue is full replaces the newest
// waiting one (counted as dropped).
#pragma once

#include <array>
#include <memory>

#include "app/config.h"
#include "app/cost_model.h"
#include "app/sensor_channel.h"
#include "ism/lidar/lidar_downward.h"
#include "ism/lidar/lidar_planar.h"
#include "proto/lidar_frames.h"
#include "sensor/lidar_scan.h"

namespace fg::app {

class LidarChannel final : public SensorChannel {
 public:
  /// Scans held: the one being mapped and those waiting (80 ms at 50 Hz: a burst of camera
  /// and ultrasonic work ahead of them in the map budget does not drop scans).
  static constexpr int kQueue = 4;

  /// Null unless lidar.enabled (the configuration was validated at load).
  static std::unique_ptr<LidarChannel> create(const Config& config, const CostModel& costs,
                                              GridWriter& writer, DaemonCounters& counters);

  bool on_frame(const bus::CanFrame& frame, const j1939::Id& id, core::TimeUs now_us) override;
  void capture_poses(const pose::Ekf& ekf, core::TimeUs t_us) override;
  bool ready() const override {
    return count_ > 0 && (mapping_ || !slots_[static_cast<std::size_t>(head_)].pose_needed);
  }
  core::TimeUs ready_stamp_us() const override {
    return slots_[static_cast<std::size_t>(head_)].t_us;
  }
  core::TimeUs next_step_cost_us() const override;
  bool step(GridWriter& writer) override;

  /// Null unless lidar.mounting is "downward" (resp. "planar").
  const ism::DownwardLidarIsm* downward() const { return downward_.get(); }
  const ism::PlanarLidarIsm* planar() const { return planar_.get(); }

 private:
  /// A complete scan, its receive time and the pose the pose stage captured for it.
  struct Slot {
    std::unique_ptr<sensor::LidarScan> scan;
    core::TimeUs t_us = 0;
    bool pose_needed = false;
    pose::PoseEstimate pose;
  };
  LidarChannel(const Config& config, const CostModel& costs, DaemonCounters& counters);
  Slot& slot(int k) { return slots_[static_cast<std::size_t>((head_ + k) % kQueue)]; }
  /// The mapped (or dropped) scan leaves the queue.
  void pop();

  std::uint32_t beams_per_step_;
  bool split_;                  ///< ranges of beams, then the write-out in a step of its own
  core::TimeUs full_step_us_;   ///< estimate of a step of beams_per_step_ beams
  core::TimeUs write_out_us_;   ///< estimate of a scan's write-out and fusion
  core::TimeUs visibility_us_;  ///< estimate of begin's visibility pass (the first step)
  std::unique_ptr<ism::DownwardLidarIsm> downward_;
  std::unique_ptr<ism::PlanarLidarIsm> planar_;
  ism::PatchSet patches_{};  ///< one per mapped layer
  /// The patches of a scan split over steps (held between cycles, so not the shared ones).
  std::array<std::unique_ptr<grid::IsmPatch>, grid::kMaxLayers> own_patches_{};
  proto::LidarScanAssembler assembler_;
  std::array<Slot, kQueue> slots_{};  ///< a ring from head_, count_ scans
  int head_ = 0;
  int count_ = 0;
  bool mapping_ = false;  ///< the head scan is being mapped, from beam next_beam_ on
  std::uint32_t next_beam_ = 0;
};

}  // namespace fg::app
