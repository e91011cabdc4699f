// Ultrasonic / IR cone sensors on the sensor bus (ultrasonic.enabled): each reading kept with
// the pose at its receive time and mapped, one step a reading, in the map stage through the
// inverse particle filter ISM (one patch of at most particles + cone cells each).
#pragma once

#include <array>
#include <memory>

#include "app/config.h"
#include "app/cost_model.h"
#include "app/sensor_channel.h"
#include "ism/ultrasonic/ultrasonic_ipf.h"
#include "proto/camera_frames.h"
#include "sensor/range_reading.h"

namespace fg::app {

class UltrasonicChannel final : public SensorChannel {
 public:
  /// Readings waiting for the map stage: 16 sensors at 10 Hz send ~2 a cycle, all 16 at once
  /// in a burst, which the map budget may spread over a few cycles; a reading that finds the
  /// queue full is dropped and counted.
  static constexpr int kMaxPendingReadings = 32;

  /// Null unless ultrasonic.enabled (the configuration was validated at load).
  static std::unique_ptr<UltrasonicChannel> create(const Config& config, const CostModel& costs,
                                                   GridWriter& writer, DaemonCounters& counters);

  bool on_frame(const bus::CanFrame& frame, const j1939::Id& id, core::TimeUs now_us) override;
  /// A reading from elsewhere than the reading frames (a CANopen distance sensor,
  /// app/canopen_sensors.h), its stamp set and its sensor index one of [[ultrasonic.sensors]].
  void take(const sensor::RangeReading& r, core::TimeUs now_us);
  void capture_poses(const pose::Ekf& ekf, core::TimeUs t_us) override;
  bool ready() const override;
  core::TimeUs ready_stamp_us() const override;
  core::TimeUs next_step_cost_us() const override { return step_cost_us_; }
  bool step(GridWriter& writer) override;

  const ism::UltrasonicIpfIsm& ism() const { return *ism_; }

 private:
  struct Pending {
    sensor::RangeReading reading;
    bool pose_needed;
    pose::PoseEstimate pose;
  };
  UltrasonicChannel(const Config& config, const ism::UltrasonicConfig& ism, grid::IsmPatch* patch,
                    core::TimeUs step_cost_us, DaemonCounters& counters);
  Pending& at(int k) {
    return readings_[static_cast<std::size_t>((head_ + k) % kMaxPendingReadings)];
  }
  const Pending& front() const { return readings_[static_cast<std::size_t>(head_)]; }

  std::unique_ptr<ism::UltrasonicIpfIsm> ism_;
  grid::IsmPatch* patch_;
  core::TimeUs step_cost_us_;
  proto::UltrasonicReceiver receiver_;
  std::array<Pending, kMaxPendingReadings> readings_{};  ///< a ring, oldest at head_
  int head_ = 0;
  int count_ = 0;
};

}  // namespace fg::app
