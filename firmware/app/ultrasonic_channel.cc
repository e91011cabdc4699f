#include "app/ultrasonic_channel.h"

#include "pose/sensor_pose.h"

namespace fg::app {

UltrasonicChannel::UltrasonicChannel(const Config& config, const ism::UltrasonicConfig& ism,
                                     grid::IsmPatch* patch, core::TimeUs step_cost_us,
                                     DaemonCounters& counters)
    : SensorChannel(Fault::kUltrasonicMissing, config.ultrasonic.source_address,
                    config.pose.speed_timeout_us, counters),
      ism_(std::make_unique<ism::UltrasonicIpfIsm>(ism)),
      patch_(patch),
      step_cost_us_(step_cost_us) {}

std::unique_ptr<UltrasonicChannel> UltrasonicChannel::create(const Config& config,
                                                             const CostModel& costs,
                                                             GridWriter& writer,
                                                             DaemonCounters& counters) {
  if (!config.ultrasonic.enabled) return nullptr;
  const ism::UltrasonicConfig& uc = config.resolved.ultrasonic;
  grid::IsmPatch* patch = writer.patch_for(uc.layer);
  auto channel = std::unique_ptr<UltrasonicChannel>(
      new UltrasonicChannel(config, uc, patch, costs.reading_us(), counters));
  channel->ism_->reserve(*patch, writer.grid().lattice().resolution_m);  // the free spans
  return channel;
}

bool UltrasonicChannel::on_frame(const bus::CanFrame& frame, const j1939::Id& id,
                                 core::TimeUs now_us) {
  if (id.pgn != proto::kPgnUltrasonic) return false;
  if (!from_source(id.source, now_us)) return true;
  sensor::RangeReading r;
  if (!receiver_.accept(frame, now_us, r)) return true;  // fault / malformed: counted
  r.stamp_us = received_at(frame, now_us);
  take(r, now_us);
  return true;
}

void UltrasonicChannel::take(const sensor::RangeReading& r, core::TimeUs now_us) {
  if (count_ == kMaxPendingReadings) {
    counters().range_readings_dropped.inc();
    return;
  }
  at(count_++) = {r, true, {}};
  heard(now_us);
}

void UltrasonicChannel::capture_poses(const pose::Ekf& ekf, core::TimeUs t_us) {
  for (int k = 0; k < count_; ++k) {
    Pending& p = at(k);
    if (p.pose_needed && p.reading.stamp_us < t_us) {
      p.pose = pose::sensor_pose(ekf, p.reading.stamp_us);
      p.pose_needed = false;
    }
  }
}

bool UltrasonicChannel::ready() const { return count_ != 0 && !front().pose_needed; }

core::TimeUs UltrasonicChannel::ready_stamp_us() const { return front().reading.stamp_us; }

bool UltrasonicChannel::step(GridWriter& writer) {
  const Pending& p = front();
  head_ = (head_ + 1) % kMaxPendingReadings;
  --count_;
  if (!p.pose.valid) {  // no guessed poses
    counters().range_readings_dropped.inc();
    return true;
  }
  patch_->reset(static_cast<std::uint8_t>(ism_->config().layer), true);  // distinct cells
  ism_->insert(p.reading, p.pose, writer.grid(), *patch_);
  writer.fuse(*patch_);
  counters().range_readings_mapped.inc();
  return true;
}

}  // namespace fg::app
