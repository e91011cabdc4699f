// Codecs of every single-frame message in dbc/fieldgrid.dbc, SI units on this side, J1939
// scalings only here. A cross-language test (hil_tests/test_dbc_agreement.py) proves these
// agree with the DBC as cantools reads it. All functions: constant time, no allocation.
#pragma once

#include <array>
#include <cstdint>

#include "bus/can_frame.h"
#include "core/limits.h"

namespace fg::proto {

inline constexpr std::uint32_t kPgnWheelBasedSpeedDistance = 0xFE48;
inline constexpr std::uint32_t kPgnVehicleHeading = 0x1F112;  // NMEA 2000 127250
inline constexpr std::uint32_t kPgnProcessData = 0xCB00;
inline constexpr std::uint32_t kPgnProcessedAreaStatus = 0xFF10;
inline constexpr std::uint32_t kPgnDiagnostics = 0xFF11;
inline constexpr std::uint32_t kPgnBusHealth = 0xFF12;
inline constexpr std::uint32_t kPgnLayerStats = 0xFF13;
inline constexpr std::uint32_t kPgnCycleHealth = 0xFF14;
inline constexpr std::uint32_t kPgnSectionHints = 0xFF15;
inline constexpr std::uint32_t kPgnMachinePose = 0xFF16;
inline constexpr std::uint32_t kPgnMapIntegrity = 0xFF17;
inline constexpr std::uint32_t kPgnInputTrust = 0xFF18;
inline constexpr std::uint32_t kPgnLayerRefused = 0xFF19;
inline constexpr std::uint32_t kPgnMapSchedule = 0xFF1A;

/// Result of decoding a received frame.
enum class Decode : std::uint8_t {
  kOk,            ///< every used value valid
  kNotAvailable,  ///< well-formed, but a used value is flagged error / not available
  kMalformed,     ///< wrong length or a value outside its defined range: frame ignored
};

// ---- ISO 11783-7 wheel-based speed and distance (0xFE48) ----------------------------------
enum class Direction : std::uint8_t { kReverse = 0, kForward = 1, kError = 2, kNotAvailable = 3 };

struct WheelBasedSpeedDistance {
  bool speed_valid = false;
  double speed_mps = 0.0;
  bool distance_valid = false;
  double distance_m = 0.0;  ///< cumulative, wraps at kWbsdDistanceWrapM
  std::uint8_t max_time_of_tractor_power_min = 0xFF;
  Direction direction = Direction::kNotAvailable;
  std::uint8_t key_switch_state = 3;
  std::uint8_t start_stop_state = 3;
  std::uint8_t operator_direction_reversed = 3;
};
inline constexpr double kWbsdDistanceWrapM = 4211081.216;  // 0xFAFFFFFF mm + 1 mm

/// kMalformed: length other than 8, a reserved speed (0xFB00..0xFDFF) or distance
/// (0xFB000000..0xFDFFFFFF). kNotAvailable: speed or distance error / n.a., or the direction
/// flagged error (the speed's sign is unknown, so speed_valid is false); a direction n.a. is
/// taken as forward (many tractors send none). The other bytes (unused) are not checked.
Decode decode_wbsd(const bus::CanFrame& f, WheelBasedSpeedDistance& out);
bus::CanFrame encode_wbsd(const WheelBasedSpeedDistance& v, std::uint8_t source);

// ---- NMEA 2000 vehicle heading (127250) -----------------------------------------------------
enum class HeadingReference : std::uint8_t {
  kTrue = 0,
  kMagnetic = 1,
  kError = 2,
  kNotAvailable = 3
};

struct VehicleHeading {
  std::uint8_t sid = 0xFF;
  bool heading_valid = false;
  double heading_rad = 0.0;  ///< clockwise from north, [0, 2*pi)
  bool deviation_valid = false;
  double deviation_rad = 0.0;
  bool variation_valid = false;
  double variation_rad = 0.0;  ///< east positive
  HeadingReference reference = HeadingReference::kNotAvailable;
};

/// kOk only when a TRUE heading is known: a magnetic one is corrected by the variation, and
/// without a variation it is kNotAvailable. Heading raw 0xFFFE / 0xFFFF (error / n.a.):
/// kNotAvailable; 62832 .. 0xFFFD (2 pi and beyond, reserved) or an angle beyond +-pi:
/// kMalformed.
Decode decode_vehicle_heading(const bus::CanFrame& f, VehicleHeading& out);
bus::CanFrame encode_vehicle_heading(const VehicleHeading& v, std::uint8_t source);
/// The true heading (clockwise from north) a kOk decode stands for.
double true_heading_rad(const VehicleHeading& v);

// ---- ISO 11783-10 process data (0xCB00) ------------------------------------------------------
inline constexpr std::uint8_t kPdCommandValue = 3;
inline constexpr std::uint16_t kDdiActualCondensedWorkState1To16 = 161;

enum class SectionState : std::uint8_t { kOff = 0, kOn = 1, kError = 2, kNotInstalled = 3 };

struct ProcessData {
  std::uint8_t command = kPdCommandValue;
  std::uint16_t element_number = 0;  ///< 12 bits
  std::uint16_t ddi = 0;
  std::int32_t value = 0;
};

Decode decode_process_data(const bus::CanFrame& f, ProcessData& out);
bus::CanFrame encode_process_data(const ProcessData& v, std::uint8_t source,
                                  std::uint8_t destination);
/// Section `index` (0 = section 1, leftmost) of a condensed work state value.
constexpr SectionState condensed_section(std::int32_t value, unsigned index) {
  return static_cast<SectionState>((static_cast<std::uint32_t>(value) >> (2u * index)) & 0x3u);
}

// ---- fieldgrid processed-area status (Proprietary B 0xFF10) ---------------------------------
inline constexpr std::uint32_t kAreaFieldMax = 16449535;  // 0xFAFFFF; above: error / n.a.

struct ProcessedAreaStatus {
  double processed_area_m2 = 0.0;
  double overlap_area_m2 = 0.0;
  std::uint16_t sections_on = 0;  ///< bit i = section i+1 working
};

bus::CanFrame encode_processed_area_status(const ProcessedAreaStatus& v, std::uint8_t source);
/// An area 0xFB0000..0xFDFFFF (reserved): kMalformed; 0xFExxxx / 0xFFxxxx: kNotAvailable (it
/// reads 0).
Decode decode_processed_area_status(const bus::CanFrame& f, ProcessedAreaStatus& out);

// ---- fieldgrid diagnostics (Proprietary B 0xFF11) --------------------------------------------
struct Diagnostics {
  std::uint32_t rx_malformed = 0;       ///< saturates at 16 bits on the bus
  std::uint32_t rx_not_available = 0;   ///< saturates at 16 bits
  std::uint32_t rx_unknown_pgn = 0;     ///< saturates at 16 bits
  std::uint32_t deadline_overruns = 0;  ///< saturates at 8 bits
  std::uint8_t section_count = 0;
  bool pose_valid = false;
  bool mapping_active = false;
  bool storage_fault = false;  ///< persistence failing now, or a file was set aside at start
};

bus::CanFrame encode_diagnostics(const Diagnostics& v, std::uint8_t source);
/// A section count above core::kMaxSections: kMalformed.
Decode decode_diagnostics(const bus::CanFrame& f, Diagnostics& out);

// ---- fieldgrid bus health (Proprietary B 0xFF12) ---------------------------------------------
/// The counters that say whether the ECU hears and is heard; each saturates on the bus.
struct BusHealth {
  std::uint32_t rx_overflow = 0;        ///< frames the OS dropped before we read them (12 bits)
  std::uint32_t tx_failed = 0;          ///< frames the port refused (12 bits)
  std::uint32_t rx_foreign_source = 0;  ///< used PGNs from a node other than the source (12)
  std::uint32_t rx_budget_hits = 0;     ///< drains stopped at the per-cycle limit (12 bits)
  std::uint32_t pose_faults =
      0;  ///< pose losses (speed or heading timed out) + rejected speeds (8 bits)
  std::uint32_t map_outside_or_truncated = 0;  ///< passes off the map / capped sweeps (8 bits)
};

bus::CanFrame encode_bus_health(const BusHealth& v, std::uint8_t source);
Decode decode_bus_health(const bus::CanFrame& f, BusHealth& out);

// ---- fieldgrid layer statistics (Proprietary B 0xFF13), one frame per local layer -----------
struct LayerStats {
  std::uint8_t layer_index = 0;
  std::uint32_t occupied_cells = 0;  ///< saturates at 20 bits
  std::uint32_t free_cells = 0;      ///< saturates at 20 bits
  std::uint16_t patches_fused = 0;   ///< wraps
};

bus::CanFrame encode_layer_stats(const LayerStats& v, std::uint8_t source);
Decode decode_layer_stats(const bus::CanFrame& f, LayerStats& out);

// ---- fieldgrid layer refusals (Proprietary B 0xFF19), one frame per local layer, after
// FG_LayerStats: the cells ISMs produced that a full patch table could not take (evidence lost).
struct LayerRefused {
  std::uint8_t layer_index = 0;
  std::uint32_t refused_cells = 0;    ///< since start, saturates at 32 bits
  std::uint32_t patches_refused = 0;  ///< patches that lost cells, saturates at 16 bits
};

bus::CanFrame encode_layer_refused(const LayerRefused& v, std::uint8_t source);
Decode decode_layer_refused(const bus::CanFrame& f, LayerRefused& out);

// ---- fieldgrid map schedule (Proprietary B 0xFF1A), with the diagnostics: what the map
// budget left to later cycles, steps that overran it, measurements dropped unmapped, and the
// longest time from a measurement to its last map step (docs/performance.md, "Bounded time").
struct MapSchedule {
  std::uint32_t deferred_cycles = 0;  ///< since start, modulo 2^16 (receivers take differences)
  std::uint32_t late_steps = 0;       ///< modulo 2^16
  std::uint32_t dropped = 0;          ///< scans, images, lists, readings; modulo 2^16
  bool latency_available = false;     ///< false: nothing was mapped since the last one (0xFFFF)
  double latency_max_ms = 0.0;        ///< 0.1 ms steps, saturates at 6553.4 ms
};

bus::CanFrame encode_map_schedule(const MapSchedule& v, std::uint8_t source);
Decode decode_map_schedule(const bus::CanFrame& f, MapSchedule& out);

// ---- fieldgrid cycle health (Proprietary B 0xFF14) -------------------------------------------
struct CycleHealth {
  double cycle_mean_ms = 0.0;  ///< 0.01 ms steps, saturates at 40.95 ms
  double cycle_max_ms = 0.0;
  double bus_load_percent = 0.0;  ///< 0.1 % steps, 0 .. 100
  double own_bus_load_percent = 0.0;
  std::uint32_t blocks_pending = 0;  ///< saturates at 10 bits
  std::uint32_t tp_aborts = 0;       ///< saturates at 8 bits
  bool throttled = false;
};

bus::CanFrame encode_cycle_health(const CycleHealth& v, std::uint8_t source);
Decode decode_cycle_health(const bus::CanFrame& f, CycleHealth& out);

// ---- fieldgrid section hints (Proprietary B 0xFF15), DDI 290-style condensed states ----------
enum class SectionHint : std::uint8_t {
  kWork = 0,            ///< ahead not processed
  kProcessedAhead = 1,  ///< ahead already processed: the section may switch off
  kNotAvailable = 2,    ///< no pose / outside the map
  kNotInstalled = 3,
};

struct SectionHints {
  std::array<SectionHint, core::kMaxSections> hints{};  ///< [0] = section 1 (leftmost)
  double look_ahead_m = 0.0;                            ///< 0.01 m steps, saturates at 642.55 m
};

bus::CanFrame encode_section_hints(const SectionHints& v, std::uint8_t source);
Decode decode_section_hints(const bus::CanFrame& f, SectionHints& out);

// ---- fieldgrid machine pose (Proprietary B 0xFF16) -------------------------------------------
struct MachinePose {
  bool valid = false;        ///< false: x, y and heading sent as not available
  double x_m = 0.0;          ///< map frame, east; 0.01 m steps, clamped to +-83886.06 m
  double y_m = 0.0;          ///< north
  double heading_rad = 0.0;  ///< clockwise from north, [0, 2 pi)
};

bus::CanFrame encode_machine_pose(const MachinePose& v, std::uint8_t source);
/// x or y raw 0x7FFFFF or heading 0xFFFF: kNotAvailable; x or y below -83886.06 m (raw
/// 0x800000, 0x800001) or a heading beyond 62831: kMalformed.
Decode decode_machine_pose(const bus::CanFrame& f, MachinePose& out);

// ---- fieldgrid map integrity (Proprietary B 0xFF17) ------------------------------------------
/// Whether the global map is drawn in an anchored frame (docs/reliability.md).
enum class MapAnchor : std::uint8_t {
  kAnchored = 0,     ///< map frame, GNSS anchors map->odom: coverage is drawn
  kNotAnchored = 1,  ///< map frame, no anchor for the present: coverage is held
  kOdomFrame = 2,    ///< global_map.frame = "odom" (no GNSS)
  kNotAvailable = 3,
};

/// What the pose filter and the footprint refused, and what the map holds back. Counters
/// saturate on the bus.
struct MapIntegrity {
  std::uint32_t gnss_gated = 0;        ///< fixes rejected by the filter's gate (12 bits)
  std::uint32_t anchor_resets = 0;     ///< map->odom re-initialised after rejections (8 bits)
  std::uint32_t sweeps_held_back = 0;  ///< sweeps not made: the pose stepped back (12 bits)
  std::uint32_t sweeps_restarted = 0;  ///< sweeps not made: turned too far or the map frame
                                       ///< jumped (8 bits)
  double held_area_m2 = 0.0;     ///< area waiting for an anchor, 1 m2 steps, saturates at 1023
  double dropped_area_m2 = 0.0;  ///< area never anchored (not drawn), saturates at 1023
  MapAnchor anchor = MapAnchor::kNotAvailable;
};

bus::CanFrame encode_map_integrity(const MapIntegrity& v, std::uint8_t source);
Decode decode_map_integrity(const bus::CanFrame& f, MapIntegrity& out);

// ---- fieldgrid input trust (Proprietary B 0xFF18) --------------------------------------------
/// Speed sensor the pose filter uses (3 bits).
enum class SpeedSensorInUse : std::uint8_t {
  kWheel = 0,
  kGround = 1,
  kMachineSelected = 2,
  kNone = 7
};

/// What the daemon refused from the bus, and the speed calibration. Counters saturate.
struct InputTrust {
  std::uint32_t address_violations = 0;  ///< frames from our own address (8 bits)
  std::uint32_t rx_unclaimed = 0;        ///< used PGNs from an unclaimed address (12 bits)
  std::uint32_t rx_implausible = 0;      ///< frames their sender cannot have measured (12 bits)
  std::uint32_t source_conflicts = 0;    ///< two nodes qualified for one input (8 bits)
  std::uint32_t odometry_drops = 0;      ///< speed / heading dropped by a cross-check (8 bits)
  double speed_scale_percent = 0.0;      ///< (k - 1) x 100 of the sensor in use, 0.05 % steps,
                                         ///< clamped to -102.4 .. 102.35
  SpeedSensorInUse sensor = SpeedSensorInUse::kNone;
};

bus::CanFrame encode_input_trust(const InputTrust& v, std::uint8_t source);
Decode decode_input_trust(const bus::CanFrame& f, InputTrust& out);

// ---- fieldgrid field command: Proprietary A (0xEF00) to the ECU, command byte 0x04 --------
// The gateway's "start a new field" (docs/messages.md): the ECU archives the global map and
// starts an empty one, and answers with an acknowledgement (PGN 0xE800, app/new_field.h).
// Bytes 1..7 are 0xFF: with the command byte they make a random frame unlikely to be taken for
// one. Commands 0x01..0x03 of the same PGN are the tile subscriptions (summary/publisher.h).
inline constexpr std::uint32_t kPgnFieldCommand = 0xEF00;
inline constexpr std::uint8_t kFieldCommandNewField = 0x04;

struct FieldCommand {
  std::uint8_t command = kFieldCommandNewField;
};

/// kMalformed: length other than 8, a command other than kFieldCommandNewField, or a byte
/// 1..7 other than 0xFF. The destination is the caller's to check.
Decode decode_field_command(const bus::CanFrame& f, FieldCommand& out);
bus::CanFrame encode_field_command(const FieldCommand& v, std::uint8_t source,
                                   std::uint8_t destination);

// ---- prior tiles over the bus (docs/maps.md, "Delivery over the bus") ----------------------
// FG_PriorTile: a whole tile file (v1, kind prior) by ETP on Proprietary A (0xEF00) to the ECU;
// its first bytes are the magic "FGTL". FG_PriorAck: the ECU's answer, one frame on 0xEF00 to
// the sender, byte 0 kPriorAckCode (the tile summaries' kinds are 0x10 and 0x20, the commands
// 0x01..0x05: none is taken for another). FG_Command 0x05 (prior list) asks for the tiles a
// layer holds; the ECU answers by TP / ETP on 0xEF00 with a message of kind kPriorReportKind
// (app/prior_delivery.h has its layout).
inline constexpr std::uint8_t kPriorAckCode = 0x30;
inline constexpr std::uint8_t kPriorReportKind = 0x31;
inline constexpr std::uint8_t kFieldCommandPriorList = 0x05;

struct PriorAck {
  std::uint8_t result = 0;  ///< io::GlobalMap::PriorResult
  std::uint8_t layer = 0xFF;
  std::int16_t tx = 0, ty = 0;
  std::uint8_t sequence = 0;  ///< the ECU's count of prior tiles received, modulo 256
};
/// [0x30, result, layer, tx i16, ty i16, sequence]; priority 6, from `source` to `destination`.
bus::CanFrame encode_prior_ack(const PriorAck& v, std::uint8_t source, std::uint8_t destination);
/// kMalformed: length other than 8 or byte 0 other than kPriorAckCode.
Decode decode_prior_ack(const bus::CanFrame& f, PriorAck& out);

struct PriorListCommand {
  std::uint8_t layer = 0;
  std::uint32_t start = 0;        ///< the first tile listed (the index's order)
  std::uint16_t max_entries = 0;  ///< at most this many tiles (0: as many as fit in 16384 B)
};
/// [0x05, layer, start u32, max_entries u16]. kMalformed: length other than 8 or byte 0 other
/// than kFieldCommandPriorList.
Decode decode_prior_list_command(const bus::CanFrame& f, PriorListCommand& out);
bus::CanFrame encode_prior_list_command(const PriorListCommand& v, std::uint8_t source,
                                        std::uint8_t destination);

}  // namespace fg::proto
