#include "proto/messages.h"

#include <algorithm>
#include <cmath>

#include "core/counter.h"
#include "core/limits.h"
#include "core/math.h"
#include "j1939/id.h"

namespace fg::proto {
namespace {

static_assert(core::kMaxSections == 16, "the DBC's section fields carry 16 sections");

std::uint32_t get_le(const bus::CanFrame& f, std::size_t byte, std::size_t n) {
  std::uint32_t v = 0;
  for (std::size_t i = n; i-- > 0;) v = (v << 8) | f.data[byte + i];
  return v;
}

void put_le(bus::CanFrame& f, std::size_t byte, std::size_t n, std::uint32_t v) {
  for (std::size_t i = 0; i < n; ++i) f.data[byte + i] = static_cast<std::uint8_t>(v >> (8 * i));
}

/// The whole frame as one little-endian 64-bit word, for bit-packed messages.
std::uint64_t get_u64(const bus::CanFrame& f) {
  std::uint64_t packed = 0;
  for (std::size_t i = 8; i-- > 0;) packed = (packed << 8) | f.data[i];
  return packed;
}
void put_u64(bus::CanFrame& f, std::uint64_t packed) {
  for (std::size_t i = 0; i < 8; ++i) f.data[i] = static_cast<std::uint8_t>(packed >> (8 * i));
}
std::uint32_t bits_of(std::uint64_t packed, unsigned at, unsigned bits) {
  return static_cast<std::uint32_t>((packed >> at) & ((1ull << bits) - 1));
}
constexpr std::int32_t kPoseRawMax = 0x7FFFFE;  // 0x7FFFFF = not available

bus::CanFrame frame(std::uint8_t priority, std::uint32_t pgn, std::uint8_t source,
                    std::uint8_t destination = j1939::kGlobalAddress) {
  bus::CanFrame f;
  f.id = j1939::encode_id({priority, pgn, source, destination});
  f.len = 8;
  f.data.fill(0xFF);
  return f;
}

/// Rounds a non-negative physical value to raw units, clamped to [0, max_raw].
std::uint32_t to_raw(double value, double scale, std::uint32_t max_raw) {
  const double raw = std::round(value / scale);
  if (!(raw > 0.0)) return 0;
  return raw >= static_cast<double>(max_raw) ? max_raw : static_cast<std::uint32_t>(raw);
}

/// Rounds an angle to raw 1e-4 rad, clamped to the +-pi the decoder (and the DBC) accept.
std::uint16_t to_raw_angle16(double value_rad) {
  const double raw = std::round(value_rad / 1e-4);
  const double clamped = raw < -31416.0 ? -31416.0 : (raw > 31416.0 ? 31416.0 : raw);
  return static_cast<std::uint16_t>(static_cast<std::int16_t>(clamped));
}

/// J1939 range classes of an n-byte parameter: valid, reserved (malformed), error/n.a.
enum class Range { kValid, kReserved, kNotAvailable };
Range classify(std::uint32_t raw, std::size_t bytes) {
  const std::uint32_t top = raw >> (8 * (bytes - 1));  // most significant byte
  if (top <= 0xFA) return Range::kValid;
  return top >= 0xFE ? Range::kNotAvailable : Range::kReserved;
}

}  // namespace

// ---- WBSD ----------------------------------------------------------------------------------
Decode decode_wbsd(const bus::CanFrame& f, WheelBasedSpeedDistance& out) {
  if (f.len != 8) return Decode::kMalformed;
  out = WheelBasedSpeedDistance{};
  const std::uint32_t speed = get_le(f, 0, 2);
  const std::uint32_t distance = get_le(f, 2, 4);
  const Range rs = classify(speed, 2);
  const Range rd = classify(distance, 4);
  if (rs == Range::kReserved || rd == Range::kReserved) return Decode::kMalformed;
  out.speed_valid = rs == Range::kValid;
  out.speed_mps = out.speed_valid ? speed * 0.001 : 0.0;
  out.distance_valid = rd == Range::kValid;
  out.distance_m = out.distance_valid ? distance * 0.001 : 0.0;
  out.max_time_of_tractor_power_min = f.data[6];
  out.direction = static_cast<Direction>(f.data[7] & 0x3u);
  out.key_switch_state = static_cast<std::uint8_t>((f.data[7] >> 2) & 0x3u);
  out.start_stop_state = static_cast<std::uint8_t>((f.data[7] >> 4) & 0x3u);
  out.operator_direction_reversed = static_cast<std::uint8_t>((f.data[7] >> 6) & 0x3u);
  if (out.direction == Direction::kError) {  // the speed's sign is unknown: not used
    out.speed_valid = false;
    out.speed_mps = 0.0;
  }
  return (out.speed_valid && out.distance_valid) ? Decode::kOk : Decode::kNotAvailable;
}

bus::CanFrame encode_wbsd(const WheelBasedSpeedDistance& v, std::uint8_t source) {
  bus::CanFrame f = frame(3, kPgnWheelBasedSpeedDistance, source);
  put_le(f, 0, 2, v.speed_valid ? to_raw(v.speed_mps, 0.001, 0xFAFF) : 0xFFFFu);
  put_le(f, 2, 4, v.distance_valid ? to_raw(v.distance_m, 0.001, 0xFAFFFFFFu) : 0xFFFFFFFFu);
  f.data[6] = v.max_time_of_tractor_power_min;
  f.data[7] = static_cast<std::uint8_t>(
      (static_cast<unsigned>(v.direction) & 0x3u) | ((v.key_switch_state & 0x3u) << 2) |
      ((v.start_stop_state & 0x3u) << 4) | ((v.operator_direction_reversed & 0x3u) << 6));
  return f;
}

// ---- Vehicle heading -----------------------------------------------------------------------
namespace {
constexpr std::uint32_t kHeadingRawMax = 62831;  // 2*pi / 1e-4, exclusive of 2*pi
constexpr std::int32_t kAngleRawMax = 31416;     // pi / 1e-4

Decode decode_angle16(std::uint32_t raw, bool& valid, double& rad) {
  const auto s = static_cast<std::int16_t>(static_cast<std::uint16_t>(raw));
  valid = false;
  rad = 0.0;
  if (s == 0x7FFF || s == 0x7FFE) return Decode::kNotAvailable;
  if (s > kAngleRawMax || s < -kAngleRawMax) return Decode::kMalformed;
  valid = true;
  rad = s * 1e-4;
  return Decode::kOk;
}
}  // namespace

Decode decode_vehicle_heading(const bus::CanFrame& f, VehicleHeading& out) {
  if (f.len != 8) return Decode::kMalformed;
  out = VehicleHeading{};
  out.sid = f.data[0];
  const std::uint32_t heading = get_le(f, 1, 2);
  Decode status = Decode::kOk;
  if (heading >= 0xFFFE) {  // error, n.a.
    status = Decode::kNotAvailable;
  } else if (heading > kHeadingRawMax) {  // 2 pi and beyond, and the reserved 0xFFFD
    return Decode::kMalformed;
  } else {
    out.heading_valid = true;
    out.heading_rad = heading * 1e-4;
  }
  const Decode dev = decode_angle16(get_le(f, 3, 2), out.deviation_valid, out.deviation_rad);
  const Decode var = decode_angle16(get_le(f, 5, 2), out.variation_valid, out.variation_rad);
  if (dev == Decode::kMalformed || var == Decode::kMalformed) return Decode::kMalformed;
  out.reference = static_cast<HeadingReference>(f.data[7] & 0x3u);
  switch (out.reference) {
    case HeadingReference::kTrue: break;
    case HeadingReference::kMagnetic:
      if (!out.variation_valid) status = Decode::kNotAvailable;
      break;
    case HeadingReference::kError:
    case HeadingReference::kNotAvailable: status = Decode::kNotAvailable; break;
  }
  return status;
}

double true_heading_rad(const VehicleHeading& v) {
  double h = v.heading_rad;
  if (v.reference == HeadingReference::kMagnetic) h += v.variation_rad;
  h = std::fmod(h, core::kTwoPi);
  return h < 0.0 ? h + core::kTwoPi : h;
}

bus::CanFrame encode_vehicle_heading(const VehicleHeading& v, std::uint8_t source) {
  bus::CanFrame f = frame(2, kPgnVehicleHeading, source);
  f.data[0] = v.sid;
  std::uint32_t heading = 0xFFFF;
  if (v.heading_valid) {
    double h = std::fmod(v.heading_rad, core::kTwoPi);
    if (h < 0.0) h += core::kTwoPi;
    heading = to_raw(h, 1e-4, kHeadingRawMax + 1);
    if (heading > kHeadingRawMax) heading = 0;  // rounded up to 2*pi: that is north again
  }
  put_le(f, 1, 2, heading);
  put_le(f, 3, 2, v.deviation_valid ? to_raw_angle16(v.deviation_rad) : 0x7FFFu);
  put_le(f, 5, 2, v.variation_valid ? to_raw_angle16(v.variation_rad) : 0x7FFFu);
  f.data[7] = static_cast<std::uint8_t>(0xFCu | (static_cast<unsigned>(v.reference) & 0x3u));
  return f;
}

// ---- Process data --------------------------------------------------------------------------
Decode decode_process_data(const bus::CanFrame& f, ProcessData& out) {
  if (f.len != 8) return Decode::kMalformed;
  out.command = f.data[0] & 0x0Fu;
  out.element_number = static_cast<std::uint16_t>((f.data[0] >> 4) | (f.data[1] << 4));
  out.ddi = static_cast<std::uint16_t>(get_le(f, 2, 2));
  out.value = static_cast<std::int32_t>(get_le(f, 4, 4));
  return Decode::kOk;
}

bus::CanFrame encode_process_data(const ProcessData& v, std::uint8_t source,
                                  std::uint8_t destination) {
  bus::CanFrame f = frame(3, kPgnProcessData, source, destination);
  f.data[0] = static_cast<std::uint8_t>((v.command & 0x0Fu) | ((v.element_number & 0x0Fu) << 4));
  f.data[1] = static_cast<std::uint8_t>((v.element_number >> 4) & 0xFFu);
  put_le(f, 2, 2, v.ddi);
  put_le(f, 4, 4, static_cast<std::uint32_t>(v.value));
  return f;
}

// ---- Processed-area status -----------------------------------------------------------------
bus::CanFrame encode_processed_area_status(const ProcessedAreaStatus& v, std::uint8_t source) {
  bus::CanFrame f = frame(6, kPgnProcessedAreaStatus, source);
  put_le(f, 0, 3, to_raw(v.processed_area_m2, 1.0, kAreaFieldMax));
  put_le(f, 3, 3, to_raw(v.overlap_area_m2, 1.0, kAreaFieldMax));
  put_le(f, 6, 2, v.sections_on);
  return f;
}

Decode decode_processed_area_status(const bus::CanFrame& f, ProcessedAreaStatus& out) {
  if (f.len != 8) return Decode::kMalformed;
  const std::uint32_t processed = get_le(f, 0, 3);
  const std::uint32_t overlap = get_le(f, 3, 3);
  const Range rp = classify(processed, 3);
  const Range ro = classify(overlap, 3);
  if (rp == Range::kReserved || ro == Range::kReserved) return Decode::kMalformed;
  out = ProcessedAreaStatus{};  // an area flagged error / n.a. reads 0
  out.processed_area_m2 = rp == Range::kValid ? processed : 0.0;
  out.overlap_area_m2 = ro == Range::kValid ? overlap : 0.0;
  out.sections_on = static_cast<std::uint16_t>(get_le(f, 6, 2));
  return rp == Range::kValid && ro == Range::kValid ? Decode::kOk : Decode::kNotAvailable;
}

// ---- Diagnostics ---------------------------------------------------------------------------
bus::CanFrame encode_diagnostics(const Diagnostics& v, std::uint8_t source) {
  bus::CanFrame f = frame(7, kPgnDiagnostics, source);
  put_le(f, 0, 2, core::saturate_to_bits(v.rx_malformed, 16));
  put_le(f, 2, 2, core::saturate_to_bits(v.rx_not_available, 16));
  put_le(f, 4, 2, core::saturate_to_bits(v.rx_unknown_pgn, 16));
  f.data[6] = static_cast<std::uint8_t>(core::saturate_to_bits(v.deadline_overruns, 8));
  f.data[7] =
      static_cast<std::uint8_t>((v.section_count & 0x1Fu) | (v.pose_valid ? 0x20u : 0u) |
                                (v.mapping_active ? 0x40u : 0u) | (v.storage_fault ? 0x80u : 0u));
  return f;
}

Decode decode_diagnostics(const bus::CanFrame& f, Diagnostics& out) {
  if (f.len != 8 || (f.data[7] & 0x1Fu) > core::kMaxSections) return Decode::kMalformed;
  out.rx_malformed = get_le(f, 0, 2);
  out.rx_not_available = get_le(f, 2, 2);
  out.rx_unknown_pgn = get_le(f, 4, 2);
  out.deadline_overruns = f.data[6];
  out.section_count = f.data[7] & 0x1Fu;
  out.pose_valid = (f.data[7] & 0x20u) != 0;
  out.mapping_active = (f.data[7] & 0x40u) != 0;
  out.storage_fault = (f.data[7] & 0x80u) != 0;
  return Decode::kOk;
}

// ---- Bus health ----------------------------------------------------------------------------
bus::CanFrame encode_bus_health(const BusHealth& v, std::uint8_t source) {
  bus::CanFrame f = frame(7, kPgnBusHealth, source);
  const std::uint64_t packed =
      static_cast<std::uint64_t>(core::saturate_to_bits(v.rx_overflow, 12)) |
      (static_cast<std::uint64_t>(core::saturate_to_bits(v.tx_failed, 12)) << 12) |
      (static_cast<std::uint64_t>(core::saturate_to_bits(v.rx_foreign_source, 12)) << 24) |
      (static_cast<std::uint64_t>(core::saturate_to_bits(v.rx_budget_hits, 12)) << 36) |
      (static_cast<std::uint64_t>(core::saturate_to_bits(v.pose_faults, 8)) << 48) |
      (static_cast<std::uint64_t>(core::saturate_to_bits(v.map_outside_or_truncated, 8)) << 56);
  put_u64(f, packed);
  return f;
}

Decode decode_bus_health(const bus::CanFrame& f, BusHealth& out) {
  if (f.len != 8) return Decode::kMalformed;
  const std::uint64_t packed = get_u64(f);
  out.rx_overflow = bits_of(packed, 0, 12);
  out.tx_failed = bits_of(packed, 12, 12);
  out.rx_foreign_source = bits_of(packed, 24, 12);
  out.rx_budget_hits = bits_of(packed, 36, 12);
  out.pose_faults = bits_of(packed, 48, 8);
  out.map_outside_or_truncated = bits_of(packed, 56, 8);
  return Decode::kOk;
}

// ---- Layer statistics ----------------------------------------------------------------------
bus::CanFrame encode_layer_stats(const LayerStats& v, std::uint8_t source) {
  bus::CanFrame f = frame(7, kPgnLayerStats, source);
  const std::uint64_t packed =
      static_cast<std::uint64_t>(v.layer_index) |
      (static_cast<std::uint64_t>(core::saturate_to_bits(v.occupied_cells, 20)) << 8) |
      (static_cast<std::uint64_t>(core::saturate_to_bits(v.free_cells, 20)) << 28) |
      (static_cast<std::uint64_t>(v.patches_fused) << 48);
  put_u64(f, packed);
  return f;
}

Decode decode_layer_stats(const bus::CanFrame& f, LayerStats& out) {
  if (f.len != 8) return Decode::kMalformed;
  const std::uint64_t packed = get_u64(f);
  out.layer_index = static_cast<std::uint8_t>(bits_of(packed, 0, 8));
  out.occupied_cells = bits_of(packed, 8, 20);
  out.free_cells = bits_of(packed, 28, 20);
  out.patches_fused = static_cast<std::uint16_t>(bits_of(packed, 48, 16));
  return Decode::kOk;
}

// ---- Layer refusals ------------------------------------------------------------------------
bus::CanFrame encode_layer_refused(const LayerRefused& v, std::uint8_t source) {
  bus::CanFrame f = frame(7, kPgnLayerRefused, source);
  const std::uint64_t packed =
      static_cast<std::uint64_t>(v.layer_index) |
      (static_cast<std::uint64_t>(v.refused_cells) << 8) |
      (static_cast<std::uint64_t>(core::saturate_to_bits(v.patches_refused, 16)) << 40) |
      (0xFFull << 56);  // reserved
  put_u64(f, packed);
  return f;
}

Decode decode_layer_refused(const bus::CanFrame& f, LayerRefused& out) {
  if (f.len != 8) return Decode::kMalformed;
  const std::uint64_t packed = get_u64(f);
  out.layer_index = static_cast<std::uint8_t>(bits_of(packed, 0, 8));
  out.refused_cells = bits_of(packed, 8, 32);
  out.patches_refused = bits_of(packed, 40, 16);
  return Decode::kOk;
}

// ---- Map schedule --------------------------------------------------------------------------
bus::CanFrame encode_map_schedule(const MapSchedule& v, std::uint8_t source) {
  bus::CanFrame f = frame(7, kPgnMapSchedule, source);
  const std::uint64_t latency =
      v.latency_available ? to_raw(v.latency_max_ms, 0.1, 0xFFFE) : 0xFFFFu;
  const std::uint64_t packed = static_cast<std::uint64_t>(v.deferred_cycles & 0xFFFFu) |
                               (static_cast<std::uint64_t>(v.late_steps & 0xFFFFu) << 16) |
                               (static_cast<std::uint64_t>(v.dropped & 0xFFFFu) << 32) |
                               (latency << 48);
  put_u64(f, packed);
  return f;
}

Decode decode_map_schedule(const bus::CanFrame& f, MapSchedule& out) {
  if (f.len != 8) return Decode::kMalformed;
  const std::uint64_t packed = get_u64(f);
  out.deferred_cycles = bits_of(packed, 0, 16);
  out.late_steps = bits_of(packed, 16, 16);
  out.dropped = bits_of(packed, 32, 16);
  const std::uint32_t latency = bits_of(packed, 48, 16);
  out.latency_available = latency != 0xFFFFu;
  out.latency_max_ms = out.latency_available ? latency * 0.1 : 0.0;
  return Decode::kOk;
}

// ---- Cycle health --------------------------------------------------------------------------
bus::CanFrame encode_cycle_health(const CycleHealth& v, std::uint8_t source) {
  bus::CanFrame f = frame(7, kPgnCycleHealth, source);
  const std::uint64_t packed =
      static_cast<std::uint64_t>(to_raw(v.cycle_mean_ms, 0.01, 4095)) |
      (static_cast<std::uint64_t>(to_raw(v.cycle_max_ms, 0.01, 4095)) << 12) |
      (static_cast<std::uint64_t>(to_raw(v.bus_load_percent, 0.1, 1000)) << 24) |
      (static_cast<std::uint64_t>(to_raw(v.own_bus_load_percent, 0.1, 1000)) << 34) |
      (static_cast<std::uint64_t>(core::saturate_to_bits(v.blocks_pending, 10)) << 44) |
      (static_cast<std::uint64_t>(core::saturate_to_bits(v.tp_aborts, 8)) << 54) |
      (static_cast<std::uint64_t>(v.throttled ? 1 : 0) << 62) | (1ull << 63);
  put_u64(f, packed);
  return f;
}

Decode decode_cycle_health(const bus::CanFrame& f, CycleHealth& out) {
  if (f.len != 8) return Decode::kMalformed;
  const std::uint64_t packed = get_u64(f);
  const std::uint32_t load = bits_of(packed, 24, 10);
  const std::uint32_t own = bits_of(packed, 34, 10);
  if (load > 1000 || own > 1000) return Decode::kMalformed;
  out.cycle_mean_ms = bits_of(packed, 0, 12) * 0.01;
  out.cycle_max_ms = bits_of(packed, 12, 12) * 0.01;
  out.bus_load_percent = load * 0.1;
  out.own_bus_load_percent = own * 0.1;
  out.blocks_pending = bits_of(packed, 44, 10);
  out.tp_aborts = bits_of(packed, 54, 8);
  out.throttled = bits_of(packed, 62, 1) != 0;
  return Decode::kOk;
}

// ---- Section hints -------------------------------------------------------------------------
bus::CanFrame encode_section_hints(const SectionHints& v, std::uint8_t source) {
  bus::CanFrame f = frame(6, kPgnSectionHints, source);
  std::uint32_t states = 0;
  for (unsigned i = 0; i < core::kMaxSections; ++i) {
    states |= (static_cast<std::uint32_t>(v.hints[i]) & 0x3u) << (2 * i);
  }
  put_le(f, 0, 4, states);
  put_le(f, 4, 2, to_raw(v.look_ahead_m, 0.01, 0xFAFF));
  return f;
}

Decode decode_section_hints(const bus::CanFrame& f, SectionHints& out) {
  if (f.len != 8) return Decode::kMalformed;
  const std::uint32_t states = get_le(f, 0, 4);
  for (unsigned i = 0; i < core::kMaxSections; ++i) {
    out.hints[i] = static_cast<SectionHint>((states >> (2 * i)) & 0x3u);
  }
  const std::uint32_t raw = get_le(f, 4, 2);
  const Range r = classify(raw, 2);
  if (r == Range::kReserved) return Decode::kMalformed;
  out.look_ahead_m = r == Range::kValid ? raw * 0.01 : 0.0;
  return r == Range::kValid ? Decode::kOk : Decode::kNotAvailable;
}

// ---- Machine pose --------------------------------------------------------------------------
bus::CanFrame encode_machine_pose(const MachinePose& v, std::uint8_t source) {
  bus::CanFrame f = frame(6, kPgnMachinePose, source);
  auto position = [&](double m) -> std::uint32_t {
    if (!v.valid) return 0x7FFFFF;
    const double raw = std::round(m / 0.01);
    const double c = raw < -kPoseRawMax ? -kPoseRawMax : (raw > kPoseRawMax ? kPoseRawMax : raw);
    return static_cast<std::uint32_t>(static_cast<std::int32_t>(c)) & 0xFFFFFFu;
  };
  put_le(f, 0, 3, position(v.x_m));
  put_le(f, 3, 3, position(v.y_m));
  double h = std::fmod(v.heading_rad, core::kTwoPi);
  if (h < 0.0) h += core::kTwoPi;
  put_le(f, 6, 2, v.valid ? std::min<std::uint32_t>(to_raw(h, 1e-4, 62831), 62831) : 0xFFFF);
  return f;
}

Decode decode_machine_pose(const bus::CanFrame& f, MachinePose& out) {
  if (f.len != 8) return Decode::kMalformed;
  const std::uint32_t rx = get_le(f, 0, 3);
  const std::uint32_t ry = get_le(f, 3, 3);
  const std::uint32_t rh = get_le(f, 6, 2);
  out = MachinePose{};
  if (rx == 0x7FFFFF || ry == 0x7FFFFF || rh == 0xFFFF) return Decode::kNotAvailable;
  if (rh > 62831) return Decode::kMalformed;
  auto sign24 = [](std::uint32_t raw) { return static_cast<std::int32_t>(raw << 8) >> 8; };
  // -0x800000 and -0x7FFFFF lie beyond the +-kPoseRawMax the encoder clamps to: reserved
  if (sign24(rx) < -kPoseRawMax || sign24(ry) < -kPoseRawMax) return Decode::kMalformed;
  out.valid = true;
  out.x_m = sign24(rx) * 0.01;
  out.y_m = sign24(ry) * 0.01;
  out.heading_rad = rh * 1e-4;
  return Decode::kOk;
}

// ---- Map integrity -------------------------------------------------------------------------
bus::CanFrame encode_map_integrity(const MapIntegrity& v, std::uint8_t source) {
  bus::CanFrame f = frame(7, kPgnMapIntegrity, source);
  const std::uint64_t packed =
      static_cast<std::uint64_t>(core::saturate_to_bits(v.gnss_gated, 12)) |
      (static_cast<std::uint64_t>(core::saturate_to_bits(v.anchor_resets, 8)) << 12) |
      (static_cast<std::uint64_t>(core::saturate_to_bits(v.sweeps_held_back, 12)) << 20) |
      (static_cast<std::uint64_t>(core::saturate_to_bits(v.sweeps_restarted, 8)) << 32) |
      (static_cast<std::uint64_t>(to_raw(v.held_area_m2, 1.0, 1023)) << 40) |
      (static_cast<std::uint64_t>(to_raw(v.dropped_area_m2, 1.0, 1023)) << 50) |
      (static_cast<std::uint64_t>(static_cast<unsigned>(v.anchor) & 0x3u) << 60) | (3ull << 62);
  put_u64(f, packed);
  return f;
}

Decode decode_map_integrity(const bus::CanFrame& f, MapIntegrity& out) {
  if (f.len != 8) return Decode::kMalformed;
  const std::uint64_t packed = get_u64(f);
  out.gnss_gated = bits_of(packed, 0, 12);
  out.anchor_resets = bits_of(packed, 12, 8);
  out.sweeps_held_back = bits_of(packed, 20, 12);
  out.sweeps_restarted = bits_of(packed, 32, 8);
  out.held_area_m2 = bits_of(packed, 40, 10);
  out.dropped_area_m2 = bits_of(packed, 50, 10);
  out.anchor = static_cast<MapAnchor>(bits_of(packed, 60, 2));
  return Decode::kOk;
}

// ---- Input trust ---------------------------------------------------------------------------
bus::CanFrame encode_input_trust(const InputTrust& v, std::uint8_t source) {
  bus::CanFrame f = frame(7, kPgnInputTrust, source);
  const double raw = std::round(v.speed_scale_percent / 0.05);
  const double clamped = raw < -2048.0 ? -2048.0 : (raw > 2047.0 ? 2047.0 : raw);
  const auto scale = static_cast<std::uint32_t>(static_cast<std::int32_t>(clamped)) & 0xFFFu;
  const std::uint64_t packed =
      static_cast<std::uint64_t>(core::saturate_to_bits(v.address_violations, 8)) |
      (static_cast<std::uint64_t>(core::saturate_to_bits(v.rx_unclaimed, 12)) << 8) |
      (static_cast<std::uint64_t>(core::saturate_to_bits(v.rx_implausible, 12)) << 20) |
      (static_cast<std::uint64_t>(core::saturate_to_bits(v.source_conflicts, 8)) << 32) |
      (static_cast<std::uint64_t>(core::saturate_to_bits(v.odometry_drops, 8)) << 40) |
      (static_cast<std::uint64_t>(scale) << 48) |
      (static_cast<std::uint64_t>(static_cast<unsigned>(v.sensor) & 0x7u) << 60) | (1ull << 63);
  put_u64(f, packed);
  return f;
}

Decode decode_input_trust(const bus::CanFrame& f, InputTrust& out) {
  if (f.len != 8) return Decode::kMalformed;
  const std::uint64_t packed = get_u64(f);
  out.address_violations = bits_of(packed, 0, 8);
  out.rx_unclaimed = bits_of(packed, 8, 12);
  out.rx_implausible = bits_of(packed, 20, 12);
  out.source_conflicts = bits_of(packed, 32, 8);
  out.odometry_drops = bits_of(packed, 40, 8);
  const auto raw = static_cast<std::int32_t>(bits_of(packed, 48, 12) << 20) >> 20;
  out.speed_scale_percent = raw * 0.05;
  out.sensor = static_cast<SpeedSensorInUse>(bits_of(packed, 60, 3));  // 3..6 reserved
  return Decode::kOk;
}

// ---- Field command --------------------------------------------------------------------------
Decode decode_field_command(const bus::CanFrame& f, FieldCommand& out) {
  out = FieldCommand{};
  if (f.len != 8 || f.data[0] != kFieldCommandNewField) return Decode::kMalformed;
  for (std::size_t i = 1; i < 8; ++i) {
    if (f.data[i] != 0xFF) return Decode::kMalformed;
  }
  out.command = f.data[0];
  return Decode::kOk;
}

bus::CanFrame encode_field_command(const FieldCommand& v, std::uint8_t source,
                                   std::uint8_t destination) {
  bus::CanFrame f = frame(6, kPgnFieldCommand, source, destination);
  f.data[0] = v.command;
  return f;
}

bus::CanFrame encode_prior_ack(const PriorAck& v, std::uint8_t source, std::uint8_t destination) {
  bus::CanFrame f = frame(6, kPgnFieldCommand, source, destination);
  f.data[0] = kPriorAckCode;
  f.data[1] = v.result;
  f.data[2] = v.layer;
  f.data[3] = static_cast<std::uint8_t>(static_cast<std::uint16_t>(v.tx) & 0xFF);
  f.data[4] = static_cast<std::uint8_t>(static_cast<std::uint16_t>(v.tx) >> 8);
  f.data[5] = static_cast<std::uint8_t>(static_cast<std::uint16_t>(v.ty) & 0xFF);
  f.data[6] = static_cast<std::uint8_t>(static_cast<std::uint16_t>(v.ty) >> 8);
  f.data[7] = v.sequence;
  return f;
}

Decode decode_prior_ack(const bus::CanFrame& f, PriorAck& out) {
  out = PriorAck{};
  if (f.len != 8 || f.data[0] != kPriorAckCode) return Decode::kMalformed;
  out.result = f.data[1];
  out.layer = f.data[2];
  out.tx = static_cast<std::int16_t>(static_cast<std::uint16_t>(f.data[3] | (f.data[4] << 8)));
  out.ty = static_cast<std::int16_t>(static_cast<std::uint16_t>(f.data[5] | (f.data[6] << 8)));
  out.sequence = f.data[7];
  return Decode::kOk;
}

Decode decode_prior_list_command(const bus::CanFrame& f, PriorListCommand& out) {
  out = PriorListCommand{};
  if (f.len != 8 || f.data[0] != kFieldCommandPriorList) return Decode::kMalformed;
  out.layer = f.data[1];
  out.start = static_cast<std::uint32_t>(f.data[2]) | (static_cast<std::uint32_t>(f.data[3]) << 8) |
              (static_cast<std::uint32_t>(f.data[4]) << 16) |
              (static_cast<std::uint32_t>(f.data[5]) << 24);
  out.max_entries = static_cast<std::uint16_t>(f.data[6] | (f.data[7] << 8));
  return Decode::kOk;
}

bus::CanFrame encode_prior_list_command(const PriorListCommand& v, std::uint8_t source,
                                        std::uint8_t destination) {
  bus::CanFrame f = frame(6, kPgnFieldCommand, source, destination);
  f.data[0] = kFieldCommandPriorList;
  f.data[1] = v.layer;
  for (std::size_t k = 0; k < 4; ++k) f.data[2 + k] = static_cast<std::uint8_t>(v.start >> (8 * k));
  f.data[6] = static_cast<std::uint8_t>(v.max_entries & 0xFF);
  f.data[7] = static_cast<std::uint8_t>(v.max_entries >> 8);
  return f;
}

}  // namespace fg::proto
