// The LiDAR on the sensor bus (lidar.enabled): scan frames assembled in the receive stage,
// the latest complete scan mapped once in the map stage with the pose at the time its last
// frame arrived, through the downward (Eq. 3-6) or the planar ray ISM.
#pragma once

#include <memory>

#include "app/config.h"
#include "app/sensor_channel.h"
#include "ism/lidar/lidar_downward.h"
#include "ism/lidar/lidar_planar.h"
#include "proto/lidar_frames.h"
#include "sensor/lidar_scan.h"

namespace fg::app {

class LidarChannel final : public SensorChannel {
 public:
  /// Null unless lidar.enabled (the configuration was validated at load).
  static std::unique_ptr<LidarChannel> create(const Config& config, GridWriter& writer,
                                              DaemonCounters& counters);

  bool on_frame(const bus::CanFrame& frame, const j1939::Id& id, core::TimeUs now_us) override;
  void capture_poses(const pose::Ekf& ekf, core::TimeUs t_us) override;
  void map(GridWriter& writer) override;

  /// Null unless lidar.mounting is "downward" (resp. "planar").
  const ism::DownwardLidarIsm* downward() const { return downward_.get(); }
  const ism::PlanarLidarIsm* planar() const { return planar_.get(); }

 private:
  LidarChannel(const Config& config, DaemonCounters& counters);

  std::unique_ptr<ism::DownwardLidarIsm> downward_;
  std::unique_ptr<ism::PlanarLidarIsm> planar_;
  ism::PatchSet patches_{};  ///< one per mapped layer
  proto::LidarScanAssembler assembler_;
  std::unique_ptr<sensor::LidarScan> scan_;
  bool pending_ = false;
  core::TimeUs scan_time_us_ = 0;  ///< receive time of the frame that completed the scan
  bool pose_needed_ = false;       ///< pose stage: capture the pose at scan_time_us_
  pose::PoseEstimate pose_;
};

}  // namespace fg::app
