#include "app/camera_channel.h"

#include "pose/sensor_pose.h"

namespace fg::app {

CameraChannel::CameraChannel(const Config& config, DaemonCounters& counters)
    : SensorChannel(Fault::kCameraMissing, config.camera.source_address,
                    config.pose.speed_timeout_us, counters) {}

std::unique_ptr<CameraChannel> CameraChannel::create(const Config& config, GridWriter& writer,
                                                     DaemonCounters& counters) {
  if (!config.camera.enabled) return nullptr;
  const ism::IpmConfig& ic = config.resolved.camera_ipm;
  std::unique_ptr<CameraChannel> c(new CameraChannel(config, counters));
  c->ipm_ = std::make_unique<ism::IpmIsm>(ic);
  c->image_ = std::make_unique<sensor::LabelImage>();
  for (int k = 0; k < ic.classes.count; ++k) {
    const int layer = ic.classes.entries[static_cast<std::size_t>(k)].layer;
    if (layer >= 0) c->ipm_patches_[static_cast<std::size_t>(layer)] = writer.patch_for(layer);
  }
  if (config.camera.detections) {
    c->bbox_ = std::make_unique<ism::BboxIsm>(config.resolved.camera_bbox);
    c->detections_ = std::make_unique<sensor::DetectionList>();
    c->bbox_patches_ = c->ipm_patches_;  // the same class table
  }
  if (config.camera.contradicting) {
    const ism::ContradictingConfig& cc = config.resolved.camera_contradicting;
    c->contradicting_ = std::make_unique<ism::ContradictingIpmIsm>(cc);
    for (const int layer : {cc.evidence_layer, cc.conflict_layer}) {
      if (layer >= 0) {
        c->contradicting_patches_[static_cast<std::size_t>(layer)] = writer.patch_for(layer);
      }
    }
  }
  return c;
}

bool CameraChannel::on_frame(const bus::CanFrame& frame, const j1939::Id& id, core::TimeUs now_us) {
  const bool label = id.pgn == proto::kPgnLabelImage;
  if (!label && id.pgn != proto::kPgnDetections) return false;
  if (!from_source(id.source, now_us)) return true;
  const core::TimeUs t = received_at(frame, now_us);
  // A newer image (list) replaces one not yet mapped: the map stage takes one a cycle.
  Pending& state = label ? image_state_ : list_state_;
  const bool done = label
                        ? label_assembler_.accept(frame, now_us, *image_)
                        : (detections_ && detection_assembler_.accept(frame, now_us, *detections_));
  if (!done) return true;  // more frames to come, or malformed (the assembler counts)
  if (state.pending) counters().camera_dropped.inc();
  state = {true, true, t, {}};
  heard(now_us);
  return true;
}

void CameraChannel::capture_poses(const pose::Ekf& ekf, core::TimeUs t_us) {
  for (Pending* c : {&image_state_, &list_state_}) {
    if (c->pose_needed && c->t_us < t_us) {
      c->pose = pose::sensor_pose(ekf, c->t_us);
      c->pose_needed = false;
    }
  }
}

void CameraChannel::map(GridWriter& writer) {
  map_image(writer);
  map_list(writer);
}

void CameraChannel::map_image(GridWriter& writer) {
  if (!image_state_.pending) return;
  image_state_.pending = false;
  if (!image_state_.pose.valid) {
    counters().camera_dropped.inc();
    return;
  }
  const pose::PoseEstimate& pose = image_state_.pose;
  grid::SemanticGrid& grid = writer.grid();
  // Each IPM cell is written once per layer; the contradicting IPM likewise.
  writer.fuse_set(ipm_patches_, true,
                  [&](const ism::PatchSet& set) { ipm_->insert(*image_, pose, grid, set); });
  if (contradicting_) {
    writer.fuse_set(contradicting_patches_, true, [&](const ism::PatchSet& set) {
      contradicting_->insert(*image_, pose, grid, set);
    });
  }
  counters().camera_images_mapped.inc();
}

void CameraChannel::map_list(GridWriter& writer) {
  if (!list_state_.pending) return;
  list_state_.pending = false;
  if (!list_state_.pose.valid) {
    counters().camera_dropped.inc();
    return;
  }
  // Blobs of one list may overlap: most informative wins within the patch.
  grid::SemanticGrid& grid = writer.grid();
  writer.fuse_set(bbox_patches_, false, [&](const ism::PatchSet& set) {
    bbox_->insert(*detections_, list_state_.pose, grid, set);
  });
  counters().camera_lists_mapped.inc();
}

}  // namespace fg::app
