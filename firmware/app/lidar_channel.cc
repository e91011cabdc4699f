#include "app/lidar_channel.h"

#include "pose/sensor_pose.h"

namespace fg::app {

LidarChannel::LidarChannel(const Config& config, const CostModel& costs, DaemonCounters& counters)
    : SensorChannel(Fault::kLidarMissing, config.lidar.source_address, config.pose.speed_timeout_us,
                    counters),
      beams_per_step_(costs.lidar_beams_per_step()),
      split_(beams_per_step_ < config.lidar.beam_count),
      full_step_us_(costs.lidar_step_us(costs.lidar_beams_per_step())),
      write_out_us_(costs.lidar_write_out_us()),
      visibility_us_(costs.lidar_visibility_us()),
      assembler_(config.lidar.beam_count) {
  for (Slot& s : slots_) s.scan = std::make_unique<sensor::LidarScan>();
}

std::unique_ptr<LidarChannel> LidarChannel::create(const Config& config, const CostModel& costs,
                                                   GridWriter& writer, DaemonCounters& counters) {
  if (!config.lidar.enabled) return nullptr;
  std::unique_ptr<LidarChannel> c(new LidarChannel(config, costs, counters));
  if (config.lidar.mounting == LidarMounting::kDownward) {
    const ism::DownwardConfig& dc = config.resolved.lidar_downward;
    c->downward_ = std::make_unique<ism::DownwardLidarIsm>(dc);
    for (int k = 0; k < dc.classes.count; ++k) {
      const int layer = dc.classes.entries[static_cast<std::size_t>(k)].layer;
      auto l = static_cast<std::size_t>(layer);
      if (c->split_ && !c->own_patches_[l]) c->own_patches_[l] = std::make_unique<grid::IsmPatch>();
      c->patches_[l] = c->split_ ? c->own_patches_[l].get() : writer.patch_for(layer);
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
  // The next free slot, or with a full queue the newest waiting one (never the head, which may
  // be being mapped).
  const bool full = count_ == kQueue;
  Slot& s = slot(full ? kQueue - 1 : count_);
  if (assembler_.accept(f, now_us, *s.scan)) {
    if (full) {
      counters().lidar_scans_dropped.inc();  // the waiting one was overwritten
    } else {
      ++count_;
    }
    // The beams were measured when the scan's frames arrived, not when the cycle drained them.
    s.t_us = received_at(frame, now_us);
    s.pose_needed = true;
    heard(now_us);
  }
  return true;
}

void LidarChannel::capture_poses(const pose::Ekf& ekf, core::TimeUs t_us) {
  for (int k = 0; k < count_; ++k) {
    Slot& s = slot(k);
    if (s.pose_needed && s.t_us < t_us) {
      s.pose = pose::sensor_pose(ekf, s.t_us);
      s.pose_needed = false;
    }
  }
}

core::TimeUs LidarChannel::next_step_cost_us() const {
  if (planar_) return full_step_us_;
  // The scan and its write-out at once.
  if (!split_) return visibility_us_ + full_step_us_ + write_out_us_;
  const Slot& s = slots_[static_cast<std::size_t>(head_)];
  const std::uint32_t left = s.scan->beam_count - (mapping_ ? next_beam_ : 0);
  if (left == 0) return write_out_us_;
  const core::TimeUs first = mapping_ ? 0 : visibility_us_;  // begin's pass over the scan
  return first + (left >= beams_per_step_ ? full_step_us_ : full_step_us_ * left / beams_per_step_);
}

void LidarChannel::pop() {
  mapping_ = false;
  head_ = (head_ + 1) % kQueue;
  --count_;
}

bool LidarChannel::step(GridWriter& writer) {
  Slot& s = slot(0);
  grid::SemanticGrid& grid = writer.grid();
  if (!mapping_) {
    if (!s.pose.valid) {  // no guessed poses: a scan without a fresh pose is dropped
      counters().lidar_scans_dropped.inc();
      pop();
      return true;
    }
    grid.recenter(s.pose.pose.position.x(), s.pose.pose.position.y());
    if (planar_) {  // one step; each cell written once (distinct)
      writer.fuse_set(patches_, true, [&](const ism::PatchSet& set) {
        planar_->insert(*s.scan, s.pose, grid,
                        *set[static_cast<std::size_t>(planar_->config().layer)]);
      });
      counters().lidar_scans_mapped.inc();
      pop();
      return true;
    }
    for (std::size_t l = 0; l < patches_.size(); ++l) {
      if (patches_[l] != nullptr)
        patches_[l]->reset(static_cast<std::uint8_t>(l));  // splats overlap
    }
    downward_->begin(*s.scan, s.pose, grid, patches_);
    mapping_ = true;
    next_beam_ = 0;
  }
  const std::uint32_t n = s.scan->beam_count;
  if (next_beam_ < n) {
    const std::uint32_t end = n - next_beam_ > beams_per_step_ ? next_beam_ + beams_per_step_ : n;
    downward_->add_beams(*s.scan, next_beam_, end);
    next_beam_ = end;
    if (end < n || split_) return false;  // a split scan writes out in a step of its own
  }
  downward_->finish();
  for (const grid::IsmPatch* p : patches_) {
    if (p != nullptr) writer.fuse(*p);
  }
  counters().lidar_scans_mapped.inc();
  pop();
  return true;
}

}  // namespace fg::app
