// Ultrasonic / IR cone sensors on the sensor bus (ultrasonic.enabled): each reading of a cycle
// kept with the pose at its receive time, all mapped in the map stage through the inverse
// particle filter ISM (one patch of at most particles + cone cells each).
#pragma once

#include <array>
#include <memory>

#include "app/config.h"
#include "app/sensor_channel.h"
#include "ism/ultrasonic/ultrasonic_ipf.h"
#include "proto/camera_frames.h"
#include "sensor/range_reading.h"

namespace fg::app {

class UltrasonicChannel final : public SensorChannel {
 public:
  /// Readings mapped per cycle: 16 sensors at 10 Hz send ~2 a cycle; more in one cycle are
  /// dropped and counted.
  static constexpr int kMaxReadingsPerCycle = 16;

  /// Null unless ultrasonic.enabled (the configuration was validated at load).
  static std::unique_ptr<UltrasonicChannel> create(const Config& config, GridWriter& writer,
                                                   DaemonCounters& counters);

  bool on_frame(const bus::CanFrame& frame, const j1939::Id& id, core::TimeUs now_us) override;
  void capture_poses(const pose::Ekf& ekf, core::TimeUs t_us) override;
  void map(GridWriter& writer) override;

  const ism::UltrasonicIpfIsm& ism() const { return *ism_; }

 private:
  struct Pending {
    sensor::RangeReading reading;
    bool pose_needed;
    pose::PoseEstimate pose;
  };
  UltrasonicChannel(const Config& config, const ism::UltrasonicConfig& ism, grid::IsmPatch* patch,
                    DaemonCounters& counters);

  std::unique_ptr<ism::UltrasonicIpfIsm> ism_;
  grid::IsmPatch* patch_;
  proto::UltrasonicReceiver receiver_;
  std::array<Pending, kMaxReadingsPerCycle> readings_{};
  int count_ = 0;
};

}  // namespace fg::app
