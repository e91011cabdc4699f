// One sensor on the sensor bus (a LiDAR, a camera, the ultrasonic array): its frames'
// assembly and source latch (receive stage), the pose at each measurement's time (pose
// stage), its ISMs and their patches (map stage), and when it was last heard (DM1). A new
// sensor kind is one more channel; the daemon's stages only iterate over them.
// Everything is allocated at start-up; the cycle calls allocate nothing.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

#include "app/daemon_counters.h"
#include "app/faults.h"
#include "app/grid_writer.h"
#include "app/receive_time.h"
#include "app/source_latch.h"
#include "bus/can_port.h"
#include "core/clock.h"
#include "j1939/id.h"
#include "pose/ekf.h"

namespace fg::app {

class SensorChannel {
 public:
  SensorChannel(Fault missing, int source, core::TimeUs release_us, DaemonCounters& counters)
      : missing_(missing), source_(source, release_us), counters_(counters) {}
  virtual ~SensorChannel() = default;
  SensorChannel(const SensorChannel&) = delete;
  SensorChannel& operator=(const SensorChannel&) = delete;

  /// Receive stage: a sensor-bus frame with identifier `id`. False when it is not this
  /// channel's (another sensor's traffic).
  virtual bool on_frame(const bus::CanFrame& frame, const j1939::Id& id, core::TimeUs now_us) = 0;
  /// Pose stage: the pose of each pending measurement taken before `t_us`, while the filter
  /// has not passed it.
  virtual void capture_poses(const pose::Ekf& ekf, core::TimeUs t_us) = 0;
  /// Map stage, one step at a time (the map stage runs the oldest measurement's next step
  /// while the cycle's map budget holds its estimated cost; docs/performance.md, "Bounded
  /// time"). Whether a measurement waits for its next step with its pose captured.
  virtual bool ready() const = 0;
  /// Of the ready measurement: when it was measured (the oldest goes first) and the cost
  /// model's estimate of its next step (the budget admits it or leaves it for the next cycle).
  virtual core::TimeUs ready_stamp_us() const = 0;
  virtual core::TimeUs next_step_cost_us() const = 0;
  /// Runs that step: a whole measurement or a part of one (a range of beams, a band of an
  /// image), each part fused as it is done. Returns true when it finished the measurement.
  virtual bool step(GridWriter& writer) = 0;

  /// The DM1 fault of this sensor falling silent, and when a measurement last arrived.
  Fault missing_fault() const { return missing_; }
  core::TimeUs last_heard_us() const { return last_heard_us_; }

 protected:
  /// Whether a frame from `source` is this sensor's (SourceLatch); counts what is not.
  bool from_source(std::uint8_t source, core::TimeUs now_us) {
    if (source_.accept(source, now_us)) return true;
    counters_.rx_foreign_source.inc();
    return false;
  }
  void heard(core::TimeUs now_us) { last_heard_us_ = now_us; }
  DaemonCounters& counters() { return counters_; }

 private:
  Fault missing_;
  SourceLatch source_;
  DaemonCounters& counters_;
  core::TimeUs last_heard_us_ = 0;
};

/// The daemon's sensor channels, in the order they map (fixed capacity).
class SensorChannels {
 public:
  static constexpr std::size_t kCapacity = 8;

  /// Adds `channel` (null: the sensor is not configured). Start-up only.
  void add(SensorChannel* channel) {
    if (channel != nullptr && count_ < kCapacity) items_[count_++] = channel;
  }
  /// Receive stage: the frame to the channel whose PGN it is; other traffic is ignored.
  void on_frame(const bus::CanFrame& frame, core::TimeUs now_us) {
    if (!frame.extended) return;
    const j1939::Id id = j1939::decode_id(frame.id);
    for (SensorChannel* c : *this) {
      if (c->on_frame(frame, id, now_us)) return;
    }
  }
  std::size_t index_of(const SensorChannel* c) const {
    std::size_t k = 0;
    while (k < count_ && items_[k] != c) ++k;
    return k;
  }
  SensorChannel* const* begin() const { return items_.data(); }
  SensorChannel* const* end() const { return items_.data() + count_; }

 private:
  std::array<SensorChannel*, kCapacity> items_{};
  std::size_t count_ = 0;
};

}  // namespace fg::app
