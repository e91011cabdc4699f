// Fuzz target: every single-frame decoder of proto/messages.h and proto/navigation.h, and the
// 129029 payload decoder. Input: byte 0 picks the message (modulo kMessages), the rest is the
// frame's data (its length is the frame's length, up to 64) or the 129029 payload.
//
// Checked for every input:
// - the decoder reads nothing past the frame's length and leaves no field of its output stale:
//   decoding the same frame with the unused bytes of its 64-byte buffer 0x00 (into a fresh
//   value) and 0xFF (into a value another frame decoded to) gives the same status and values;
// - whatever is not kMalformed holds only values inside their documented ranges, all finite;
// - a kOk decode re-encoded (where an encoder exists) carries the message's PGN and decodes
//   to kOk with the same values (the 1e-16 deg coordinates of 129029 to 1e-13 deg).
#include <array>
#include <cstdint>
#include <cstring>

#include "core/limits.h"
#include "core/math.h"
#include "fuzz/fuzz_check.h"
#include "j1939/id.h"
#include "proto/messages.h"
#include "proto/navigation.h"

namespace fg::proto {
namespace {

// Bounds as the decoders compute them (largest raw value x scale, which may round a last bit
// above the decimal figure documented).
using core::kTwoPi;
constexpr double kSpeedMax = 0xFAFF * 0.001;
constexpr double kDistanceMax = 0xFAFFFFFFu * 0.001;
constexpr double kAngle16Max = 31416 * 1e-4;
constexpr double kDopMax = kGnssDopRawMax * 0.01;
constexpr double kPoseMaxM = 0x7FFFFE * 0.01;

bus::CanFrame frame_of(const std::uint8_t* data, std::size_t size, std::uint8_t fill) {
  bus::CanFrame f;
  f.data.fill(fill);
  f.len = static_cast<std::uint8_t>(size < bus::kFdMaxLen ? size : bus::kFdMaxLen);
  std::memcpy(f.data.data(), data, f.len);
  return f;
}

std::uint32_t pgn_of(const bus::CanFrame& f) { return j1939::decode_id(f.id).pgn; }

// ---- value equality per message (doubles compared exactly: decoding is deterministic) --------
bool same(const WheelBasedSpeedDistance& a, const WheelBasedSpeedDistance& b) {
  return a.speed_valid == b.speed_valid && a.speed_mps == b.speed_mps &&
         a.distance_valid == b.distance_valid && a.distance_m == b.distance_m &&
         a.max_time_of_tractor_power_min == b.max_time_of_tractor_power_min &&
         a.direction == b.direction && a.key_switch_state == b.key_switch_state &&
         a.start_stop_state == b.start_stop_state &&
         a.operator_direction_reversed == b.operator_direction_reversed;
}
bool same(const VehicleHeading& a, const VehicleHeading& b) {
  return a.sid == b.sid && a.heading_valid == b.heading_valid && a.heading_rad == b.heading_rad &&
         a.deviation_valid == b.deviation_valid && a.deviation_rad == b.deviation_rad &&
         a.variation_valid == b.variation_valid && a.variation_rad == b.variation_rad &&
         a.reference == b.reference;
}
bool same(const ProcessData& a, const ProcessData& b) {
  return a.command == b.command && a.element_number == b.element_number && a.ddi == b.ddi &&
         a.value == b.value;
}
bool same(const ProcessedAreaStatus& a, const ProcessedAreaStatus& b) {
  return a.processed_area_m2 == b.processed_area_m2 && a.overlap_area_m2 == b.overlap_area_m2 &&
         a.sections_on == b.sections_on;
}
bool same(const Diagnostics& a, const Diagnostics& b) {
  return a.rx_malformed == b.rx_malformed && a.rx_not_available == b.rx_not_available &&
         a.rx_unknown_pgn == b.rx_unknown_pgn && a.deadline_overruns == b.deadline_overruns &&
         a.section_count == b.section_count && a.pose_valid == b.pose_valid &&
         a.mapping_active == b.mapping_active && a.storage_fault == b.storage_fault;
}
bool same(const BusHealth& a, const BusHealth& b) {
  return a.rx_overflow == b.rx_overflow && a.tx_failed == b.tx_failed &&
         a.rx_foreign_source == b.rx_foreign_source && a.rx_budget_hits == b.rx_budget_hits &&
         a.pose_faults == b.pose_faults && a.map_outside_or_truncated == b.map_outside_or_truncated;
}
bool same(const LayerStats& a, const LayerStats& b) {
  return a.layer_index == b.layer_index && a.occupied_cells == b.occupied_cells &&
         a.free_cells == b.free_cells && a.patches_fused == b.patches_fused;
}
bool same(const CycleHealth& a, const CycleHealth& b) {
  return a.cycle_mean_ms == b.cycle_mean_ms && a.cycle_max_ms == b.cycle_max_ms &&
         a.bus_load_percent == b.bus_load_percent &&
         a.own_bus_load_percent == b.own_bus_load_percent && a.blocks_pending == b.blocks_pending &&
         a.tp_aborts == b.tp_aborts && a.throttled == b.throttled;
}
bool same(const SectionHints& a, const SectionHints& b) {
  return a.hints == b.hints && a.look_ahead_m == b.look_ahead_m;
}
bool same(const MachinePose& a, const MachinePose& b) {
  return a.valid == b.valid && a.x_m == b.x_m && a.y_m == b.y_m && a.heading_rad == b.heading_rad;
}
bool same(const GroundBasedSpeedDistance& a, const GroundBasedSpeedDistance& b) {
  return a.speed_valid == b.speed_valid && a.speed_mps == b.speed_mps &&
         a.distance_valid == b.distance_valid && a.distance_m == b.distance_m &&
         a.direction == b.direction;
}
bool same(const MachineSelectedSpeed& a, const MachineSelectedSpeed& b) {
  return a.speed_valid == b.speed_valid && a.speed_mps == b.speed_mps &&
         a.distance_valid == b.distance_valid && a.distance_m == b.distance_m &&
         a.exit_reason_code == b.exit_reason_code && a.direction == b.direction &&
         a.source == b.source && a.limit_status == b.limit_status;
}
bool same(const RateOfTurn& a, const RateOfTurn& b) {
  return a.sid == b.sid && a.rate_valid == b.rate_valid && a.rate_rad_s == b.rate_rad_s;
}
bool same(const Attitude& a, const Attitude& b) {
  return a.sid == b.sid && a.yaw_valid == b.yaw_valid && a.yaw_rad == b.yaw_rad &&
         a.pitch_valid == b.pitch_valid && a.pitch_rad == b.pitch_rad &&
         a.roll_valid == b.roll_valid && a.roll_rad == b.roll_rad;
}
bool same(const PositionRapid& a, const PositionRapid& b) {
  return a.valid == b.valid && a.latitude_deg == b.latitude_deg &&
         a.longitude_deg == b.longitude_deg;
}
bool same(const FieldCommand& a, const FieldCommand& b) { return a.command == b.command; }
bool same(const MapIntegrity& a, const MapIntegrity& b) {
  return a.gnss_gated == b.gnss_gated && a.anchor_resets == b.anchor_resets &&
         a.sweeps_held_back == b.sweeps_held_back && a.sweeps_restarted == b.sweeps_restarted &&
         a.held_area_m2 == b.held_area_m2 && a.dropped_area_m2 == b.dropped_area_m2 &&
         a.anchor == b.anchor;
}
bool same(const InputTrust& a, const InputTrust& b) {
  return a.address_violations == b.address_violations && a.rx_unclaimed == b.rx_unclaimed &&
         a.rx_implausible == b.rx_implausible && a.source_conflicts == b.source_conflicts &&
         a.odometry_drops == b.odometry_drops && a.speed_scale_percent == b.speed_scale_percent &&
         a.sensor == b.sensor;
}
bool same(const LayerRefused& a, const LayerRefused& b) {
  return a.layer_index == b.layer_index && a.refused_cells == b.refused_cells &&
         a.patches_refused == b.patches_refused;
}
bool same(const MapSchedule& a, const MapSchedule& b) {
  return a.deferred_cycles == b.deferred_cycles && a.late_steps == b.late_steps &&
         a.dropped == b.dropped && a.latency_available == b.latency_available &&
         a.latency_max_ms == b.latency_max_ms;
}

// ---- documented ranges of what decoded (any status but kMalformed) -----------------------
void check_speed(bool speed_valid, double speed, bool distance_valid, double distance) {
  FUZZ_CHECK(speed_valid ? (std::isfinite(speed) && speed >= 0 && speed <= kSpeedMax)
                         : speed == 0.0);
  FUZZ_CHECK(distance_valid ? (std::isfinite(distance) && distance >= 0 && distance <= kDistanceMax)
                            : distance == 0.0);
}
void check(const WheelBasedSpeedDistance& v) {
  check_speed(v.speed_valid, v.speed_mps, v.distance_valid, v.distance_m);
  FUZZ_CHECK(!(v.speed_valid && v.direction == Direction::kError));
}
void check(const GroundBasedSpeedDistance& v) {
  check_speed(v.speed_valid, v.speed_mps, v.distance_valid, v.distance_m);
  FUZZ_CHECK(!(v.speed_valid && v.direction == Direction::kError));
}
void check(const MachineSelectedSpeed& v) {
  check_speed(v.speed_valid, v.speed_mps, v.distance_valid, v.distance_m);
  FUZZ_CHECK(!(v.speed_valid && v.direction == Direction::kError));
  const auto s = static_cast<unsigned>(v.source);
  FUZZ_CHECK(s <= 4 || s == 7);
}
void check_angle(bool valid, double rad, double max) {
  FUZZ_CHECK(valid ? (std::isfinite(rad) && rad >= -max && rad <= max) : rad == 0.0);
}
void check(const VehicleHeading& v, Decode d) {
  FUZZ_CHECK(v.heading_valid
                 ? (std::isfinite(v.heading_rad) && v.heading_rad >= 0.0 && v.heading_rad < kTwoPi)
                 : v.heading_rad == 0.0);
  check_angle(v.deviation_valid, v.deviation_rad, kAngle16Max);
  check_angle(v.variation_valid, v.variation_rad, kAngle16Max);
  if (d == Decode::kOk) {
    FUZZ_CHECK(v.heading_valid);
    const double t = true_heading_rad(v);
    FUZZ_CHECK(std::isfinite(t) && t >= 0.0 && t < kTwoPi);
    FUZZ_CHECK(v.reference == HeadingReference::kTrue ||
               (v.reference == HeadingReference::kMagnetic && v.variation_valid));
  }
}
void check(const RateOfTurn& v) { check_angle(v.rate_valid, v.rate_rad_s, kRateOfTurnMaxRadS); }
void check(const Attitude& v, Decode d) {
  check_angle(v.yaw_valid, v.yaw_rad, kAngle16Max);
  check_angle(v.pitch_valid, v.pitch_rad, kAttitudePitchRawMax * 1e-4);
  check_angle(v.roll_valid, v.roll_rad, kAngle16Max);
  if (d == Decode::kOk) FUZZ_CHECK(v.pitch_valid && v.roll_valid);
}
void check(const PositionRapid& v, Decode d) {
  FUZZ_CHECK(v.valid == (d == Decode::kOk));
  FUZZ_CHECK_RANGE(v.latitude_deg, -90.0, 90.0);
  FUZZ_CHECK_RANGE(v.longitude_deg, -180.0, 180.0);
}
void check(const GnssPosition& v, Decode d) {
  FUZZ_CHECK(v.position_valid == (d == Decode::kOk) ||
             (d == Decode::kNotAvailable && v.method == GnssMethod::kNotAvailable));
  FUZZ_CHECK_RANGE(v.latitude_deg, -90.0, 90.0);
  FUZZ_CHECK_RANGE(v.longitude_deg, -180.0, 180.0);
  FUZZ_CHECK(v.altitude_valid ? (std::isfinite(v.altitude_m) && v.altitude_m >= kGnssAltitudeMinM &&
                                 v.altitude_m <= kGnssAltitudeMaxM)
                              : v.altitude_m == 0.0);
  FUZZ_CHECK(v.hdop_valid ? (std::isfinite(v.hdop) && v.hdop >= 0.0 && v.hdop <= kDopMax)
                          : v.hdop == 0.0);
  FUZZ_CHECK(v.pdop_valid ? (std::isfinite(v.pdop) && v.pdop >= 0.0 && v.pdop <= kDopMax)
                          : v.pdop == 0.0);
  FUZZ_CHECK(v.satellites <= kGnssMaxSatellites || v.satellites >= 0xFE);
  FUZZ_CHECK_RANGE(v.geoidal_separation_m, -kGnssGeoidalSeparationMaxM, kGnssGeoidalSeparationMaxM);
  FUZZ_CHECK_RANGE(v.seconds_since_midnight, 0.0, 863999999 * 1e-4);
  FUZZ_CHECK_RANGE(v.correction_age_s, 0.0, 0xFFFC * 0.01);
  const auto m = static_cast<unsigned>(v.method);
  FUZZ_CHECK(m <= 8 || m == 15);
  FUZZ_CHECK(v.gnss_type <= 15 && v.integrity <= 3);
}
void check(const ProcessedAreaStatus& v) {
  FUZZ_CHECK_RANGE(v.processed_area_m2, 0.0, static_cast<double>(kAreaFieldMax));
  FUZZ_CHECK_RANGE(v.overlap_area_m2, 0.0, static_cast<double>(kAreaFieldMax));
}
void check(const CycleHealth& v) {
  FUZZ_CHECK_RANGE(v.cycle_mean_ms, 0.0, 4095 * 0.01);
  FUZZ_CHECK_RANGE(v.cycle_max_ms, 0.0, 4095 * 0.01);
  FUZZ_CHECK_RANGE(v.bus_load_percent, 0.0, 1000 * 0.1);
  FUZZ_CHECK_RANGE(v.own_bus_load_percent, 0.0, 1000 * 0.1);
  FUZZ_CHECK(v.blocks_pending < 1024 && v.tp_aborts < 256);
}
void check(const SectionHints& v) { FUZZ_CHECK_RANGE(v.look_ahead_m, 0.0, 0xFAFF * 0.01); }
void check(const MachinePose& v, Decode d) {
  FUZZ_CHECK(v.valid == (d == Decode::kOk));
  FUZZ_CHECK_RANGE(v.x_m, -kPoseMaxM, kPoseMaxM);
  FUZZ_CHECK_RANGE(v.y_m, -kPoseMaxM, kPoseMaxM);
  FUZZ_CHECK(std::isfinite(v.heading_rad) && v.heading_rad >= 0.0 && v.heading_rad < kTwoPi);
}
void check(const Diagnostics& v) { FUZZ_CHECK(v.section_count <= core::kMaxSections); }
void check(const BusHealth& v) {
  FUZZ_CHECK(v.rx_overflow < 4096 && v.tx_failed < 4096 && v.rx_foreign_source < 4096 &&
             v.rx_budget_hits < 4096 && v.pose_faults < 256 && v.map_outside_or_truncated < 256);
}
void check(const LayerStats& v) {
  FUZZ_CHECK(v.occupied_cells < (1u << 20) && v.free_cells < (1u << 20));
}
void check(const ProcessData& v) { FUZZ_CHECK(v.command <= 15 && v.element_number <= 4095); }
void check(const MapIntegrity& v) {
  FUZZ_CHECK(v.gnss_gated < 4096 && v.anchor_resets < 256 && v.sweeps_held_back < 4096 &&
             v.sweeps_restarted < 256);
  FUZZ_CHECK_RANGE(v.held_area_m2, 0.0, 1023.0);
  FUZZ_CHECK_RANGE(v.dropped_area_m2, 0.0, 1023.0);
  FUZZ_CHECK(static_cast<unsigned>(v.anchor) <= 3);
}
void check(const InputTrust& v) {
  FUZZ_CHECK(v.address_violations < 256 && v.rx_unclaimed < 4096 && v.rx_implausible < 4096 &&
             v.source_conflicts < 256 && v.odometry_drops < 256);
  FUZZ_CHECK_RANGE(v.speed_scale_percent, -102.41, 102.36);  // 12-bit raw x 0.05, rounded
  FUZZ_CHECK(static_cast<unsigned>(v.sensor) <= 7);
}
void check(const LayerRefused& v) { FUZZ_CHECK(v.patches_refused < (1u << 16)); }
void check(const FieldCommand& v) { FUZZ_CHECK(v.command == kFieldCommandNewField); }
void check(const MapSchedule& v) {
  FUZZ_CHECK(v.deferred_cycles < (1u << 16) && v.late_steps < (1u << 16) && v.dropped < (1u << 16));
  FUZZ_CHECK(v.latency_available ? v.latency_max_ms >= 0.0 && v.latency_max_ms <= 0xFFFE * 0.1
                                 : v.latency_max_ms == 0.0);
}

// Dispatch helpers: Check(v) / Check(v, d) whichever exists.
template <class T>
auto check_any(const T& v, Decode d, int) -> decltype(check(v, d)) {
  check(v, d);
}
template <class T>
void check_any(const T& v, Decode, long) {
  check(v);
}

/// Decodes `data` as message T with `decode`; `reencode(v)` returns the frame an encoder makes
/// of v (or nothing: pass nullptr), `pgn` its PGN.
template <class T, class DecodeFn, class EncodeFn>
void single_frame(const std::uint8_t* data, std::size_t size, DecodeFn decode, EncodeFn encode,
                  std::uint32_t pgn) {
  const bus::CanFrame low = frame_of(data, size, 0x00);
  const bus::CanFrame high = frame_of(data, size, 0xFF);
  T a{};
  T b{};
  // b first holds what another frame decoded to: a decoder must not leave a field stale.
  bus::CanFrame other = high;
  for (std::size_t i = 0; i < 8; ++i) other.data[i] = static_cast<std::uint8_t>(~other.data[i]);
  other.len = 8;
  decode(other, b);
  const Decode da = decode(low, a);
  const Decode db = decode(high, b);
  FUZZ_CHECK(da == db);  // bytes past the length must not matter
  if (da == Decode::kMalformed) return;
  FUZZ_CHECK(same(a, b));
  FUZZ_CHECK(low.len == 8);  // every message here is 8 bytes
  check_any(a, da, 0);
  if (da != Decode::kOk) return;
  const bus::CanFrame g = encode(a);
  FUZZ_CHECK(g.len == 8 && g.extended && !g.fd);
  FUZZ_CHECK(pgn_of(g) == pgn);
  T c{};
  FUZZ_CHECK(decode(g, c) == Decode::kOk);
  FUZZ_CHECK(same(a, c));
}

void gnss(const std::uint8_t* data, std::size_t size) {
  GnssPosition a;
  const Decode d = decode_gnss_position(size == 0 ? nullptr : data, size, a);
  if (d == Decode::kMalformed) return;
  FUZZ_CHECK(size >= kGnssPositionMinLen &&
             size >= kGnssPositionMinLen + 4u * a.reference_stations);
  check(a, d);
  if (d != Decode::kOk) return;
  std::array<std::uint8_t, kFastPacketMaxLen> buf{};
  const std::size_t len = encode_gnss_position(a, buf);
  FUZZ_CHECK(len == kGnssPositionMinLen + (a.correction_age_valid ? 4u : 0u));
  GnssPosition c;
  FUZZ_CHECK(decode_gnss_position(buf.data(), len, c) == Decode::kOk);
  FUZZ_CHECK(a.sid == c.sid && a.date_time_valid == c.date_time_valid);
  if (a.date_time_valid) {
    FUZZ_CHECK(a.days_since_1970 == c.days_since_1970);
    FUZZ_CHECK(a.seconds_since_midnight == c.seconds_since_midnight);
  }
  FUZZ_CHECK(c.position_valid && std::fabs(a.latitude_deg - c.latitude_deg) <= 1e-13 &&
             std::fabs(a.longitude_deg - c.longitude_deg) <= 1e-13);
  FUZZ_CHECK(a.altitude_valid == c.altitude_valid && a.altitude_m == c.altitude_m);
  FUZZ_CHECK(a.gnss_type == c.gnss_type && a.method == c.method && a.integrity == c.integrity &&
             a.satellites == c.satellites);
  FUZZ_CHECK(a.hdop_valid == c.hdop_valid && a.hdop == c.hdop);
  FUZZ_CHECK(a.pdop_valid == c.pdop_valid && a.pdop == c.pdop);
  FUZZ_CHECK(a.geoidal_separation_valid == c.geoidal_separation_valid &&
             a.geoidal_separation_m == c.geoidal_separation_m);
  FUZZ_CHECK(a.correction_age_valid == c.correction_age_valid &&
             a.correction_age_s == c.correction_age_s);
}

// Kinds 0..15 as the first byte modulo 16 (the corpus and its findings were written so); the
// messages added since take the kinds 16..20 themselves.
constexpr unsigned kMessages = 16;
constexpr unsigned kLaterKinds = 5;
constexpr std::uint8_t kSa = 0x1C;  // source address of re-encoded frames

void run(unsigned which, const std::uint8_t* d, std::size_t n) {
  switch (which) {
    case 0:
      return single_frame<WheelBasedSpeedDistance>(
          d, n, decode_wbsd, [](const auto& v) { return encode_wbsd(v, kSa); },
          kPgnWheelBasedSpeedDistance);
    case 1:
      return single_frame<VehicleHeading>(
          d, n, decode_vehicle_heading,
          [](const auto& v) { return encode_vehicle_heading(v, kSa); }, kPgnVehicleHeading);
    case 2:
      return single_frame<ProcessData>(
          d, n, decode_process_data,
          [](const auto& v) { return encode_process_data(v, kSa, 0x80); }, kPgnProcessData);
    case 3:
      return single_frame<ProcessedAreaStatus>(
          d, n, decode_processed_area_status,
          [](const auto& v) { return encode_processed_area_status(v, kSa); },
          kPgnProcessedAreaStatus);
    case 4:
      return single_frame<Diagnostics>(
          d, n, decode_diagnostics, [](const auto& v) { return encode_diagnostics(v, kSa); },
          kPgnDiagnostics);
    case 5:
      return single_frame<BusHealth>(
          d, n, decode_bus_health, [](const auto& v) { return encode_bus_health(v, kSa); },
          kPgnBusHealth);
    case 6:
      return single_frame<LayerStats>(
          d, n, decode_layer_stats, [](const auto& v) { return encode_layer_stats(v, kSa); },
          kPgnLayerStats);
    case 7:
      return single_frame<CycleHealth>(
          d, n, decode_cycle_health, [](const auto& v) { return encode_cycle_health(v, kSa); },
          kPgnCycleHealth);
    case 8:
      return single_frame<SectionHints>(
          d, n, decode_section_hints, [](const auto& v) { return encode_section_hints(v, kSa); },
          kPgnSectionHints);
    case 9:
      return single_frame<MachinePose>(
          d, n, decode_machine_pose, [](const auto& v) { return encode_machine_pose(v, kSa); },
          kPgnMachinePose);
    case 10:
      return single_frame<GroundBasedSpeedDistance>(
          d, n, decode_gbsd, [](const auto& v) { return encode_gbsd(v, kSa); },
          kPgnGroundBasedSpeedDistance);
    case 11:
      return single_frame<MachineSelectedSpeed>(
          d, n, decode_mss, [](const auto& v) { return encode_mss(v, kSa); },
          kPgnMachineSelectedSpeed);
    case 12:
      return single_frame<RateOfTurn>(
          d, n, decode_rate_of_turn, [](const auto& v) { return encode_rate_of_turn(v, kSa); },
          kPgnRateOfTurn);
    case 13:
      return single_frame<Attitude>(
          d, n, decode_attitude, [](const auto& v) { return encode_attitude(v, kSa); },
          kPgnAttitude);
    case 14:
      return single_frame<PositionRapid>(
          d, n, decode_position_rapid, [](const auto& v) { return encode_position_rapid(v, kSa); },
          kPgnPositionRapid);
    case 16:
      return single_frame<MapIntegrity>(
          d, n, decode_map_integrity, [](const auto& v) { return encode_map_integrity(v, kSa); },
          kPgnMapIntegrity);
    case 17:
      return single_frame<InputTrust>(
          d, n, decode_input_trust, [](const auto& v) { return encode_input_trust(v, kSa); },
          kPgnInputTrust);
    case 18:
      return single_frame<LayerRefused>(
          d, n, decode_layer_refused, [](const auto& v) { return encode_layer_refused(v, kSa); },
          kPgnLayerRefused);
    case 19:
      return single_frame<MapSchedule>(
          d, n, decode_map_schedule, [](const auto& v) { return encode_map_schedule(v, kSa); },
          kPgnMapSchedule);
    case 20:
      return single_frame<FieldCommand>(
          d, n, decode_field_command,
          [](const auto& v) { return encode_field_command(v, kSa, 0x80); }, kPgnFieldCommand);
    default: return gnss(d, n);
  }
}

}  // namespace
}  // namespace fg::proto

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  const unsigned kind = data[0];
  const bool later =
      kind >= fg::proto::kMessages && kind < fg::proto::kMessages + fg::proto::kLaterKinds;
  fg::proto::run(later ? kind : kind % fg::proto::kMessages, data + 1, size - 1);
  return 0;
}
