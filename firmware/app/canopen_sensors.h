// The CANopen sensors of [[canopen.sensors]] on the sensor bus: their nodes mastered
// (canopen::RemoteNodes: NMT start, heartbeat consumer) and each TPDO decoded through its
// mapping into the input it is — an inclinometer's slopes the pose's attitude (queued by the
// ingest in order with the ISOBUS inputs, the bus's 127257 then foreign), a distance a reading
// of its [[ultrasonic.sensors]] cone. A node silent past its heartbeat timeout is DM1 520213.
// Fixed memory, constant time per frame (docs/canopen.md, "CANopen sensors").
#pragma once

#include <array>
#include <cstdint>
#include <memory>

#include "app/config.h"
#include "app/daemon_counters.h"
#include "app/ingest.h"
#include "app/ultrasonic_channel.h"
#include "bus/can_port.h"
#include "canopen/remote_nodes.h"
#include "proto/navigation.h"

namespace fg::app {

class CanopenSensors {
 public:
  /// Null unless [[canopen.sensors]] lists a node (the configuration was validated at load:
  /// an inclinometer maps its slopes, a distance sensor its distance and names a cone of the
  /// enabled ultrasonic channel, which must then be non-null).
  static std::unique_ptr<CanopenSensors> create(const Config& config, bus::CanPort& port,
                                                Ingest& ingest, UltrasonicChannel* ultrasonic,
                                                DaemonCounters& counters);

  void start(core::TimeUs now_us) { nodes_.start(now_us); }
  /// True when the frame was a watched node's (heartbeat, boot-up or TPDO), consumed here.
  bool on_frame(const bus::CanFrame& frame, core::TimeUs now_us);
  void poll(core::TimeUs now_us) { nodes_.poll(now_us); }

  const canopen::RemoteNodes& nodes() const { return nodes_; }
  /// The inclinometer's latest attitude (NMEA 2000 signs: pitch bow up, roll starboard down).
  const proto::Attitude& attitude() const { return attitude_; }

 private:
  struct Sensor {
    CanopenSensorKind kind = CanopenSensorKind::kInclinometer;
    int min_bytes = 0;  ///< the mapping's length: a shorter TPDO is malformed
    // inclinometer: where the slopes are, and how its axes turn into the machine's
    int long_offset = 0, lateral_offset = 0, slope_bits = 16;
    double rad_per_count = 0.0, cos_yaw = 1.0, sin_yaw = 0.0;
    // distance
    int distance_offset = 0, distance_bits = 32;
    double m_per_count = 0.001, max_range_m = 0.0;
    std::uint8_t ultrasonic_sensor = 0;
  };
  CanopenSensors(bus::CanPort& port, Ingest& ingest, UltrasonicChannel* ultrasonic,
                 DaemonCounters& counters)
      : nodes_(port), ingest_(ingest), ultrasonic_(ultrasonic), counters_(counters) {}
  void on_inclinometer(const Sensor& s, const bus::CanFrame& frame, core::TimeUs now_us);
  void on_distance(const Sensor& s, const bus::CanFrame& frame, core::TimeUs now_us);

  canopen::RemoteNodes nodes_;
  std::array<Sensor, canopen::RemoteNodes::kMaxNodes> sensors_{};
  Ingest& ingest_;
  UltrasonicChannel* ultrasonic_;
  DaemonCounters& counters_;
  proto::Attitude attitude_;
};

static_assert(kMaxCanopenSensors == canopen::RemoteNodes::kMaxNodes);
static_assert(kMaxPdoMappingEntries == canopen::PdoMapping::kMaxEntries);

}  // namespace fg::app
