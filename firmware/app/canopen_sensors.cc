#include "app/canopen_sensors.h"

#include <cmath>

#include "app/receive_time.h"
#include "core/math.h"

namespace fg::app {

std::unique_ptr<CanopenSensors> CanopenSensors::create(const Config& config, bus::CanPort& port,
                                                       Ingest& ingest,
                                                       UltrasonicChannel* ultrasonic,
                                                       DaemonCounters& counters) {
  if (config.canopen.sensors.empty()) return nullptr;
  auto out =
      std::unique_ptr<CanopenSensors>(new CanopenSensors(port, ingest, ultrasonic, counters));
  for (const CanopenSensorSettings& c : config.canopen.sensors) {
    out->nodes_.add({static_cast<std::uint8_t>(c.node_id),
                     static_cast<std::uint32_t>(c.tpdo_cob_id), c.heartbeat_timeout_us});
    canopen::PdoMapping mapping;
    mapping.set(c.mapping.data(), c.mapping_count);
    Sensor& s = out->sensors_[static_cast<std::size_t>(out->nodes_.count() - 1)];
    s.kind = c.kind;
    s.min_bytes = mapping.bytes();
    if (c.kind == CanopenSensorKind::kInclinometer) {
      // CiA 410's 16-bit slopes if mapped, else its 32-bit ones (resolve.cc: one pair is).
      const bool wide = mapping.offset_of(0x6010, 0, s.slope_bits) < 0;
      s.long_offset = mapping.offset_of(wide ? 0x6110 : 0x6010, 0, s.slope_bits);
      s.lateral_offset = mapping.offset_of(wide ? 0x6120 : 0x6020, 0, s.slope_bits);
      s.rad_per_count = c.resolution_rad;
      s.cos_yaw = std::cos(c.mount_yaw_rad);
      s.sin_yaw = std::sin(c.mount_yaw_rad);
      ingest.use_sensor_attitude();
    } else {
      s.distance_offset =
          mapping.offset_of(static_cast<std::uint16_t>(c.distance_index),
                            static_cast<std::uint8_t>(c.distance_subindex), s.distance_bits);
      s.m_per_count = c.distance_scale_m;
      s.ultrasonic_sensor = static_cast<std::uint8_t>(c.ultrasonic_sensor);
      s.max_range_m =
          config.ultrasonic.sensors[static_cast<std::size_t>(c.ultrasonic_sensor)].max_range_m;
    }
  }
  return out;
}

bool CanopenSensors::on_frame(const bus::CanFrame& frame, core::TimeUs now_us) {
  int node = -1;
  if (nodes_.on_frame(frame, now_us, node) != canopen::RemoteNodes::Frame::kPdo) {
    return node >= 0;
  }
  const Sensor& s = sensors_[static_cast<std::size_t>(node)];
  if (frame.len < s.min_bytes) {
    counters_.canopen_pdos_malformed.inc();
    return true;
  }
  if (s.kind == CanopenSensorKind::kInclinometer) {
    on_inclinometer(s, frame, now_us);
  } else {
    on_distance(s, frame, now_us);
  }
  return true;
}

void CanopenSensors::on_inclinometer(const Sensor& s, const bus::CanFrame& frame,
                                     core::TimeUs now_us) {
  const double along = s.rad_per_count * static_cast<double>(canopen::read_signed(
                                             frame, s.long_offset, s.slope_bits));
  const double across = s.rad_per_count * static_cast<double>(canopen::read_signed(
                                              frame, s.lateral_offset, s.slope_bits));
  if (std::fabs(along) > core::kPi / 2 || std::fabs(across) > core::kPi / 2) {
    counters_.canopen_values_implausible.inc();  // no axis tilts past the vertical
    return;
  }
  // The slopes of the sensor's x (nose up positive) and y (left side up positive) axes, turned
  // by its mount into the machine's: exact for a mount at a multiple of 90 deg, to first order
  // in the slopes between.
  proto::Attitude a;
  a.pitch_valid = a.roll_valid = true;
  a.pitch_rad = along * s.cos_yaw - across * s.sin_yaw;  // bow up positive
  a.roll_rad = along * s.sin_yaw + across * s.cos_yaw;   // left up = starboard down positive
  attitude_ = a;
  counters_.canopen_pdos_used.inc();
  ingest_.on_sensor_attitude(a, frame, now_us);
}

void CanopenSensors::on_distance(const Sensor& s, const bus::CanFrame& frame, core::TimeUs now_us) {
  const std::int64_t raw = canopen::read_signed(frame, s.distance_offset, s.distance_bits);
  if (raw <= 0) {  // no sensor measures nothing or less: a fault value
    counters_.canopen_values_implausible.inc();
    return;
  }
  sensor::RangeReading r;
  r.sensor = s.ultrasonic_sensor;
  r.range_m = s.m_per_count * static_cast<double>(raw);
  r.valid = r.range_m <= s.max_range_m;  // beyond (0x7FFFFFFF): no echo within the cone
  r.stamp_us = received_at(frame, now_us);
  counters_.canopen_pdos_used.inc();
  ultrasonic_->take(r, now_us);
}

}  // namespace fg::app
