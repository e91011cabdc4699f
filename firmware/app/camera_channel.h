// The camera on the sensor bus (camera.enabled): label images and detection lists assembled
// in the receive stage, mapped in the map stage with the pose at their receive time: images
// through the IPM (Eq. 7) and, when configured, the contradicting IPM (Eq. 8), a band of the
// footprint per step (the cost model sizes the bands to the map budget), possibly over several
// cycles; lists through the blob ISM (Fig. 7), one step each. One image and one list wait
// while another is mapped; a newer one replaces the waiting one (counted as dropped).
#pragma once

#include <memory>

#include "app/config.h"
#include "app/cost_model.h"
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
  static std::unique_ptr<CameraChannel> create(const Config& config, const CostModel& costs,
                                               GridWriter& writer, DaemonCounters& counters);

  bool on_frame(const bus::CanFrame& frame, const j1939::Id& id, core::TimeUs now_us) override;
  void capture_poses(const pose::Ekf& ekf, core::TimeUs t_us) override;
  bool ready() const override { return next() != Work::kNone; }
  core::TimeUs ready_stamp_us() const override;
  core::TimeUs next_step_cost_us() const override;
  bool step(GridWriter& writer) override;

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
  enum class Work : std::uint8_t { kNone, kImage, kList };
  CameraChannel(const Config& config, const CostModel& costs, DaemonCounters& counters);
  /// What the next step maps: the image being mapped, or else the older of a waiting image
  /// and a waiting list.
  Work next() const;
  bool image_ready() const { return image_state_.pending && !image_state_.pose_needed; }
  bool list_ready() const { return list_state_.pending && !list_state_.pose_needed; }
  /// One band of the image being mapped (started from the waiting one first).
  bool image_step(GridWriter& writer);
  void map_list(GridWriter& writer);

  std::unique_ptr<ism::IpmIsm> ipm_;
  std::unique_ptr<ism::BboxIsm> bbox_;
  std::unique_ptr<ism::ContradictingIpmIsm> contradicting_;
  ism::PatchSet ipm_patches_{};
  ism::PatchSet bbox_patches_{};
  ism::PatchSet contradicting_patches_{};
  proto::LabelImageAssembler label_assembler_;
  proto::DetectionAssembler detection_assembler_;
  std::unique_ptr<sensor::LabelImage> image_;  ///< the waiting image (the assembler fills it)
  std::unique_ptr<sensor::DetectionList> detections_;
  Pending image_state_;
  Pending list_state_;
  // The image being mapped: parts [0, ipm_bands) are IPM bands, then contradicting bands.
  std::unique_ptr<sensor::LabelImage> active_image_;
  Pending active_state_;  ///< pending = an image is being mapped
  std::uint32_t next_part_ = 0;
  std::uint32_t ipm_bands_ = 1;
  std::uint32_t contradicting_bands_ = 0;
  core::TimeUs ipm_band_us_ = 0, contradicting_band_us_ = 0, list_us_ = 0;
};

}  // namespace fg::app
