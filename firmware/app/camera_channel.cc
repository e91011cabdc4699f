#include "app/camera_channel.h"

#include "pose/sensor_pose.h"

namespace fg::app {

CameraChannel::CameraChannel(const Config& config, const CostModel& costs, DaemonCounters& counters)
    : SensorChannel(Fault::kCameraMissing, config.camera.source_address,
                    config.pose.speed_timeout_us, counters),
      ipm_bands_(costs.ipm_bands()),
      contradicting_bands_(config.camera.contradicting ? costs.contradicting_bands() : 0),
      ipm_band_us_(costs.ipm_band_us()),
      contradicting_band_us_(costs.contradicting_band_us()),
      list_us_(costs.detection_list_us()) {}

std::unique_ptr<CameraChannel> CameraChannel::create(const Config& config, const CostModel& costs,
                                                     GridWriter& writer, DaemonCounters& counters) {
  if (!config.camera.enabled) return nullptr;
  const ism::IpmConfig& ic = config.resolved.camera_ipm;
  std::unique_ptr<CameraChannel> c(new CameraChannel(config, costs, counters));
  c->ipm_ = std::make_unique<ism::IpmIsm>(ic);
  c->image_ = std::make_unique<sensor::LabelImage>();
  c->active_image_ = std::make_unique<sensor::LabelImage>();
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
  // A newer image (list) replaces the one waiting for the map stage.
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

CameraChannel::Work CameraChannel::next() const {
  if (active_state_.pending) return Work::kImage;
  const bool image = image_ready(), list = list_ready();
  if (image && list) return image_state_.t_us <= list_state_.t_us ? Work::kImage : Work::kList;
  return image ? Work::kImage : list ? Work::kList : Work::kNone;
}

core::TimeUs CameraChannel::ready_stamp_us() const {
  if (active_state_.pending) return active_state_.t_us;
  return next() == Work::kList ? list_state_.t_us : image_state_.t_us;
}

core::TimeUs CameraChannel::next_step_cost_us() const {
  if (next() == Work::kList) return list_us_;
  const std::uint32_t part = active_state_.pending ? next_part_ : 0;
  return part < ipm_bands_ ? ipm_band_us_ : contradicting_band_us_;
}

bool CameraChannel::step(GridWriter& writer) {
  if (next() == Work::kList) {
    map_list(writer);
    return true;
  }
  return image_step(writer);
}

bool CameraChannel::image_step(GridWriter& writer) {
  if (!active_state_.pending) {
    image_state_.pending = false;
    if (!image_state_.pose.valid) {
      counters().camera_dropped.inc();
      return true;
    }
    image_.swap(active_image_);  // the assembler fills the other buffer meanwhile
    active_state_ = image_state_;
    active_state_.pending = true;
    next_part_ = 0;
  }
  const pose::PoseEstimate& pose = active_state_.pose;
  grid::SemanticGrid& grid = writer.grid();
  // Each IPM cell is written once per layer, each band a disjoint set of cells; the
  // contradicting IPM likewise.
  if (next_part_ < ipm_bands_) {
    const ism::Band band{static_cast<int>(next_part_), static_cast<int>(ipm_bands_)};
    writer.fuse_set(ipm_patches_, true, [&](const ism::PatchSet& set) {
      ipm_->insert(*active_image_, pose, grid, set, band);
    });
  } else {
    const ism::Band band{static_cast<int>(next_part_ - ipm_bands_),
                         static_cast<int>(contradicting_bands_)};
    writer.fuse_set(contradicting_patches_, true, [&](const ism::PatchSet& set) {
      contradicting_->insert(*active_image_, pose, grid, set, band);
    });
  }
  if (++next_part_ < ipm_bands_ + contradicting_bands_) return false;
  active_state_.pending = false;
  counters().camera_images_mapped.inc();
  return true;
}

void CameraChannel::map_list(GridWriter& writer) {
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
