// The camera on the sensor bus (camera.enabled): label images and detection lists assembled
// in the receive stage, the latest of each mapped once in the map stage with the pose at its
// receive time: images through the IPM (Eq. 7) and, when configured, the contradicting IPM
// (Eq. 8); lists through the blob ISM (Fig. 7).
#pragma once

#include <memory>

#include "app/config.h"
#include "app/sensor_channel.h"
#include "ism/camera/camera_bbox.h"
#include "ism/camera/camera_contradicting.h"
#include "ism/camera/camera_ipm.h"
#include "proto/camera_frames.h"
#include "sensor/camera_frame.h"

namespace fg::app {

class CameraChannel final : public SensorChannel {
 public:
  /// Null unless camera.enabled (the configuration was validated at load).
  static std::unique_ptr<CameraChannel> create(const Config& config, GridWriter& writer,
                                               DaemonCounters& counters);

  bool on_frame(const bus::CanFrame& frame, const j1939::Id& id, core::TimeUs now_us) override;
  void capture_poses(const pose::Ekf& ekf, core::TimeUs t_us) override;
  void map(GridWriter& writer) override;

  const ism::IpmIsm& ipm() const { return *ipm_; }
  /// Null unless camera.detections (camera.contradicting).
  const ism::BboxIsm* bbox() const { return bbox_.get(); }
  const ism::ContradictingIpmIsm* contradicting() const { return contradicting_.get(); }

 private:
  /// A complete image or list waiting for the map stage.
  struct Pending {
    bool pending = false;
    bool pose_needed = false;
    core::TimeUs t_us = 0;
    pose::PoseEstimate pose;
  };
  CameraChannel(const Config& config, DaemonCounters& counters);
  void map_image(GridWriter& writer);
  void map_list(GridWriter& writer);

  std::unique_ptr<ism::IpmIsm> ipm_;
  std::unique_ptr<ism::BboxIsm> bbox_;
  std::unique_ptr<ism::ContradictingIpmIsm> contradicting_;
  ism::PatchSet ipm_patches_{};
  ism::PatchSet bbox_patches_{};
  ism::PatchSet contradicting_patches_{};
  proto::LabelImageAssembler label_assembler_;
  proto::DetectionAssembler detection_assembler_;
  std::unique_ptr<sensor::LabelImage> image_;
  std::unique_ptr<sensor::DetectionList> detections_;
  Pending image_state_;
  Pending list_state_;
};

}  // namespace fg::app
