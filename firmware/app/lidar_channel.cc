#include "app/lidar_channel.h"

#include "pose/sensor_pose.h"

namespace fg::app {

LidarChannel::LidarChannel(const Config& config, DaemonCounters& counters)
    : SensorChannel(Fault::kLidarMissing, config.lidar.source_address, config.pose.speed_timeout_us,
                    counters),
      assembler_(config.lidar.beam_count),
      scan_(std::make_unique<sensor::LidarScan>()) {}

std::unique_ptr<LidarChannel> LidarChannel::create(const Config& config, GridWriter& writer,
                                                   DaemonCounters& counters) {
  if (!config.lidar.enabled) return nullptr;
  std::unique_ptr<LidarChannel> c(new LidarChannel(config, counters));
  if (config.lidar.mounting == LidarMounting::kDownward) {
    const ism::DownwardConfig& dc = config.resolved.lidar_downward;
    c->downward_ = std::make_unique<ism::DownwardLidarIsm>(dc);
    for (int k = 0; k < dc.classes.count; ++k) {
      const int layer = dc.classes.entries[static_cast<std::size_t>(k)].layer;
      c->patches_[static_cast<std::size_t>(layer)] = writer.patch_for(layer);
    }
  } else {
    const ism::PlanarConfig& pc = config.resolved.lidar_planar;
    c->planar_ = std::make_unique<ism::PlanarLidarIsm>(pc);
    grid::IsmPatch* patch = writer.patch_for(pc.layer);
    c->planar_->reserve(*patch);
    c->patches_[static_cast<std::size_t>(pc.layer)] = patch;
  }
  return c;
}

bool LidarChannel::on_frame(const bus::CanFrame& frame, const j1939::Id& id, core::TimeUs now_us) {
  if (id.pgn != proto::kPgnLidarScan) return false;
  proto::LidarFrame f;
  if (proto::decode_lidar_frame(frame, f) != proto::Decode::kOk) {
    counters().sensor_rx_malformed.inc();
    return true;
  }
  if (!from_source(id.source, now_us)) return true;
  const bool had_pending = pending_;
  if (assembler_.accept(f, now_us, *scan_)) {
    if (had_pending) counters().lidar_scans_dropped.inc();  // the older one was overwritten
    pending_ = true;
    pose_needed_ = true;
    // The beams were measured when the scan's frames arrived, not when the cycle drained them.
    scan_time_us_ = received_at(frame, now_us);
    heard(now_us);
  }
  return true;
}

void LidarChannel::capture_poses(const pose::Ekf& ekf, core::TimeUs t_us) {
  if (pose_needed_ && scan_time_us_ < t_us) {
    pose_ = pose::sensor_pose(ekf, scan_time_us_);
    pose_needed_ = false;
  }
}

void LidarChannel::map(GridWriter& writer) {
  if (!pending_) return;
  pending_ = false;
  if (!pose_.valid) {  // no guessed poses: a scan without a fresh pose is dropped
    counters().lidar_scans_dropped.inc();
    return;
  }
  grid::SemanticGrid& grid = writer.grid();
  grid.recenter(pose_.pose.position.x(), pose_.pose.position.y());
  // The planar ISM writes each cell once (distinct); the downward splats overlap.
  writer.fuse_set(patches_, planar_ != nullptr, [&](const ism::PatchSet& set) {
    if (downward_) {
      downward_->insert(*scan_, pose_, grid, set);
    } else {
      planar_->insert(*scan_, pose_, grid, *set[static_cast<std::size_t>(planar_->config().layer)]);
    }
  });
  counters().lidar_scans_mapped.inc();
}

}  // namespace fg::app
