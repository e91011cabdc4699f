// fieldgrid_codec: drives the firmware's message codecs from text so a Python test can hold
// them against the DBC. One request a line on stdin, one answer a line on stdout:
//   encode <Message> <Signal>=<value> ...   ->  <frame id hex> <data hex>
//   decode <Message> <data hex>             ->  <ok|not_available|malformed> <Signal>=<value> ...
// Signal names are the DBC's. A tool, not the daemon: it may allocate.
//
// Navigation messages outside the DBC (hil_tests/test_navigation_agreement.py):
//   encode GnssPositionData <Field>=<value> ...  ->  <frame id hex> <129029 payload hex>
//       a field left out is sent as not available (Days and Seconds, Latitude and Longitude
//       go together); CorrectionAge=<s> adds one reference station
//   decode GnssPositionData <payload hex>    ->  <status> <Field>=<value> ... (with ...Valid=0|1)
//   fpencode <pgn> <priority> <source> <sequence> <payload hex>
//                                            ->  <frame id hex> <data hex> (one pair per frame)
//   fpdecode <frame id hex> <data hex> ...   ->  ok message=<pgn>,<source>,<payload hex> ...
//       <counter>=<n> ...  (a fresh assembler; frame k received at k ms)
//   enu <lat0> <lon0> <h0> <lat> <lon> <h>   ->  <east> <north> <up>   (pose/geodesy.h)
//   geodetic <lat0> <lon0> <h0> <e> <n> <u>  ->  <lat> <lon> <h>
//
// Camera and ultrasonic sensor-bus frames (proto/camera_frames.h,
// hil_tests/test_camera_frames_agreement.py); frame k of a decode request is received at k ms:
//   labelencode <seq> <width> <height> <pixels hex, row-major>
//                                            ->  <frame id hex> <data hex> ... | none
//   labelframe <data hex>                    ->  ok Sequence= Width= Height= Row= Column= Last=
//                                                Runs=<class>:<length>,... | malformed
//   labeldecode <data hex> ...               ->  ok image=<seq>,<w>,<h>,<stamp us>,<row received
//       0|1 per row>,<pixels hex, missing rows ff> ... <counter>=<n> ...  (a fresh assembler,
//       flushed at the end)
//   detencode <seq> <class>,<conf>,<umin>,<vmin>,<umax>,<vmax>,<dist mm> ...  (raw wire values)
//                                            ->  <frame id hex> <data hex> ... | none
//   detframe <data hex>                      ->  ok Sequence= Count= First= N= Det_<k>=<raw,...>
//                                                | malformed
//   detdecode <data hex> ...                 ->  ok list=<seq>,<stamp us>,<count>,<detection>/...
//       with a detection <class>,<confidence>,<umin>,<vmin>,<umax>,<vmax>,<has distance>,<m>;
//       then <counter>=<n> ...  (a fresh assembler, flushed at the end)
//   usencode <sensor> <seq> <status> <range mm>  ->  <frame id hex> <data hex>
//   usdecode <data hex> ...                  ->  ok frame=<ok|malformed>[,<sensor>,<seq>,<status>,
//       <range mm>] [reading=<sensor>,<valid>,<range m>,<stamp us>] ... <counter>=<n> ...
#include <array>
#include <cstdio>
#include <iostream>
#include <map>
#include <memory>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "core/limits.h"
#include "j1939/address_claimer.h"
#include "j1939/heartbeat.h"
#include "j1939/id.h"
#include "j1939/name.h"
#include "pose/geodesy.h"
#include "proto/camera_frames.h"
#include "proto/fast_packet.h"
#include "proto/lidar_frames.h"
#include "proto/messages.h"
#include "proto/navigation.h"
#include "sensor/camera_frame.h"
#include "sensor/range_reading.h"

namespace {

using fg::bus::CanFrame;
using Signals = std::map<std::string, double>;
namespace proto = fg::proto;

double get(const Signals& s, const std::string& key, double fallback = 0.0) {
  const auto it = s.find(key);
  return it == s.end() ? fallback : it->second;
}

template <typename T>
T as(double v) {
  return static_cast<T>(v);
}

const char* status_name(proto::Decode d) {
  switch (d) {
    case proto::Decode::kOk: return "ok";
    case proto::Decode::kNotAvailable: return "not_available";
    case proto::Decode::kMalformed: return "malformed";
  }
  return "?";
}

bool encode(const std::string& msg, const Signals& s, CanFrame& f) {
  if (msg == "WheelBasedSpeedDistance") {
    proto::WheelBasedSpeedDistance v;
    v.speed_valid = v.distance_valid = true;
    v.speed_mps = get(s, "WheelBasedSpeed");
    v.distance_m = get(s, "WheelBasedDistance");
    v.max_time_of_tractor_power_min = as<std::uint8_t>(get(s, "MaxTimeOfTractorPower", 255));
    v.direction = static_cast<proto::Direction>(as<std::uint8_t>(get(s, "MachineDirection", 3)));
    v.key_switch_state = as<std::uint8_t>(get(s, "KeySwitchState", 3));
    v.start_stop_state = as<std::uint8_t>(get(s, "StartStopState", 3));
    v.operator_direction_reversed = as<std::uint8_t>(get(s, "OperatorDirectionReversed", 3));
    f = proto::encode_wbsd(v, 0xF0);
  } else if (msg == "VehicleHeading") {
    proto::VehicleHeading v;
    v.sid = as<std::uint8_t>(get(s, "HeadingSID", 255));
    v.heading_valid = v.deviation_valid = v.variation_valid = true;
    v.heading_rad = get(s, "Heading");
    v.deviation_rad = get(s, "Deviation");
    v.variation_rad = get(s, "Variation");
    v.reference =
        static_cast<proto::HeadingReference>(as<std::uint8_t>(get(s, "HeadingReference")));
    f = proto::encode_vehicle_heading(v, 0x1C);
  } else if (msg == "ProcessData") {
    proto::ProcessData v;
    v.command = as<std::uint8_t>(get(s, "PD_Command", 3));
    v.element_number = as<std::uint16_t>(get(s, "PD_ElementNumber"));
    v.ddi = as<std::uint16_t>(get(s, "PD_DDI"));
    if (v.ddi == proto::kDdiActualCondensedWorkState1To16) {
      std::uint32_t packed = 0;
      for (unsigned i = 0; i < fg::core::kMaxSections; ++i) {
        const auto st = as<std::uint32_t>(get(s, "SectionState_" + std::to_string(i + 1), 3));
        packed |= (st & 3u) << (2 * i);
      }
      v.value = static_cast<std::int32_t>(packed);
    }
    f = proto::encode_process_data(v, 0x86, 0xFF);
  } else if (msg == "AddressClaimed") {
    fg::j1939::NameFields n;
    n.identity_number = as<std::uint32_t>(get(s, "IdentityNumber"));
    n.manufacturer_code = as<std::uint16_t>(get(s, "ManufacturerCode"));
    n.ecu_instance = as<std::uint8_t>(get(s, "EcuInstance"));
    n.function_instance = as<std::uint8_t>(get(s, "FunctionInstance"));
    n.function = as<std::uint8_t>(get(s, "Function"));
    n.vehicle_system = as<std::uint8_t>(get(s, "VehicleSystem"));
    n.vehicle_system_instance = as<std::uint8_t>(get(s, "VehicleSystemInstance"));
    n.industry_group = as<std::uint8_t>(get(s, "IndustryGroup"));
    n.arbitrary_address_capable = get(s, "ArbitraryAddressCapable") != 0.0;
    f = fg::j1939::AddressClaimer::claim_frame(fg::j1939::pack_name(n), 0x80);
  } else if (msg == "Heartbeat") {
    // The firmware's heartbeat sequence: 251 first, then 0, 1, ... Step it to the value asked.
    const auto want = as<unsigned>(get(s, "HeartbeatSequence", 251));
    fg::j1939::Heartbeat hb;
    const unsigned calls = want == 251 ? 1 : want + 2;
    for (unsigned i = 0; i < calls; ++i) hb.due(i * fg::j1939::kHeartbeatPeriodUs + 1, 0x80, f);
  } else if (msg == "FG_ProcessedAreaStatus") {
    proto::ProcessedAreaStatus v;
    v.processed_area_m2 = get(s, "ProcessedArea");
    v.overlap_area_m2 = get(s, "OverlapArea");
    for (unsigned i = 0; i < fg::core::kMaxSections; ++i) {
      if (get(s, "SectionOn_" + std::to_string(i + 1)) != 0.0) {
        v.sections_on = static_cast<std::uint16_t>(v.sections_on | (1u << i));
      }
    }
    f = proto::encode_processed_area_status(v, 0x80);
  } else if (msg == "FG_Diagnostics") {
    proto::Diagnostics v;
    v.rx_malformed = as<std::uint32_t>(get(s, "RxMalformed"));
    v.rx_not_available = as<std::uint32_t>(get(s, "RxNotAvailable"));
    v.rx_unknown_pgn = as<std::uint32_t>(get(s, "RxUnknownPgn"));
    v.deadline_overruns = as<std::uint32_t>(get(s, "DeadlineOverruns"));
    v.section_count = as<std::uint8_t>(get(s, "SectionCount"));
    v.pose_valid = get(s, "PoseValid") != 0.0;
    v.mapping_active = get(s, "MappingActive") != 0.0;
    v.storage_fault = get(s, "StorageFault") != 0.0;
    f = proto::encode_diagnostics(v, 0x80);
  } else if (msg == "LidarScanFrame") {  // sensor bus, layout in docs/sensor-frames.md
    proto::LidarFrame v;
    v.sequence = as<std::uint8_t>(get(s, "Sequence"));
    v.first_beam = as<std::uint16_t>(get(s, "FirstBeam"));
    v.count = as<std::uint8_t>(get(s, "Count"));
    v.last = get(s, "Last") != 0.0;
    for (unsigned k = 0; k < v.count && k < proto::kLidarBeamsPerFrame; ++k) {
      v.range_mm[k] = as<std::uint16_t>(get(s, "Range_" + std::to_string(k)));
      v.class_id[k] = as<std::uint8_t>(get(s, "Class_" + std::to_string(k)));
    }
    f = proto::encode_lidar_frame(v, 0x30);
  } else if (msg == "FG_MapIntegrity") {
    proto::MapIntegrity v;
    v.gnss_gated = as<std::uint32_t>(get(s, "GnssGated"));
    v.anchor_resets = as<std::uint32_t>(get(s, "AnchorResets"));
    v.sweeps_held_back = as<std::uint32_t>(get(s, "SweepsHeldBack"));
    v.sweeps_restarted = as<std::uint32_t>(get(s, "SweepsRestarted"));
    v.held_area_m2 = get(s, "HeldArea");
    v.dropped_area_m2 = get(s, "DroppedArea");
    v.anchor = static_cast<proto::MapAnchor>(as<std::uint8_t>(get(s, "MapAnchor")));
    f = proto::encode_map_integrity(v, 0x80);
  } else if (msg == "FG_InputTrust") {
    proto::InputTrust v;
    v.address_violations = as<std::uint32_t>(get(s, "AddressViolations"));
    v.rx_unclaimed = as<std::uint32_t>(get(s, "RxUnclaimed"));
    v.rx_implausible = as<std::uint32_t>(get(s, "RxImplausible"));
    v.source_conflicts = as<std::uint32_t>(get(s, "SourceConflicts"));
    v.odometry_drops = as<std::uint32_t>(get(s, "OdometryDrops"));
    v.speed_scale_percent = get(s, "SpeedScale");
    v.sensor = static_cast<proto::SpeedSensorInUse>(as<std::uint8_t>(get(s, "SpeedSensor")));
    f = proto::encode_input_trust(v, 0x80);
  } else if (msg == "FG_LayerRefused") {
    proto::LayerRefused v;
    v.layer_index = as<std::uint8_t>(get(s, "LayerIndex"));
    v.refused_cells = as<std::uint32_t>(get(s, "RefusedCells"));
    v.patches_refused = as<std::uint32_t>(get(s, "PatchesRefused"));
    f = proto::encode_layer_refused(v, 0x80);
  } else if (msg == "FG_PriorAck") {
    proto::PriorAck v;
    v.result = as<std::uint8_t>(get(s, "Result"));
    v.layer = as<std::uint8_t>(get(s, "LayerIndex"));
    v.tx = as<std::int16_t>(get(s, "TileX"));
    v.ty = as<std::int16_t>(get(s, "TileY"));
    v.sequence = as<std::uint8_t>(get(s, "Sequence"));
    f = proto::encode_prior_ack(v, 0x80, 0xA0);
  } else if (msg == "FG_MapSchedule") {
    proto::MapSchedule v;
    v.deferred_cycles = as<std::uint32_t>(get(s, "DeferredCycles"));
    v.late_steps = as<std::uint32_t>(get(s, "LateSteps"));
    v.dropped = as<std::uint32_t>(get(s, "DroppedMeasurements"));
    v.latency_available = true;
    v.latency_max_ms = get(s, "LatencyMax");
    f = proto::encode_map_schedule(v, 0x80);
  } else if (msg == "FG_BusHealth") {
    proto::BusHealth v;
    v.rx_overflow = as<std::uint32_t>(get(s, "RxOverflow"));
    v.tx_failed = as<std::uint32_t>(get(s, "TxFailed"));
    v.rx_foreign_source = as<std::uint32_t>(get(s, "RxForeignSource"));
    v.rx_budget_hits = as<std::uint32_t>(get(s, "RxBudgetHits"));
    v.pose_faults = as<std::uint32_t>(get(s, "PoseFaults"));
    v.map_outside_or_truncated = as<std::uint32_t>(get(s, "MapOutsideOrTruncated"));
    f = proto::encode_bus_health(v, 0x80);
  } else if (msg == "FG_LayerStats") {
    proto::LayerStats v;
    v.layer_index = as<std::uint8_t>(get(s, "LayerIndex"));
    v.occupied_cells = as<std::uint32_t>(get(s, "OccupiedCells"));
    v.free_cells = as<std::uint32_t>(get(s, "FreeCells"));
    v.patches_fused = as<std::uint16_t>(get(s, "PatchesFused"));
    f = proto::encode_layer_stats(v, 0x80);
  } else if (msg == "FG_CycleHealth") {
    proto::CycleHealth v;
    v.cycle_mean_ms = get(s, "CycleMeanTime");
    v.cycle_max_ms = get(s, "CycleMaxTime");
    v.bus_load_percent = get(s, "BusLoad");
    v.own_bus_load_percent = get(s, "OwnBusLoad");
    v.blocks_pending = as<std::uint32_t>(get(s, "BlocksPending"));
    v.tp_aborts = as<std::uint32_t>(get(s, "TpAborts"));
    v.throttled = get(s, "Throttled") != 0.0;
    f = proto::encode_cycle_health(v, 0x80);
  } else if (msg == "FG_SectionHints") {
    proto::SectionHints v;
    for (unsigned i = 0; i < fg::core::kMaxSections; ++i) {
      v.hints[i] = static_cast<proto::SectionHint>(
          as<std::uint8_t>(get(s, "SectionHint_" + std::to_string(i + 1))));
    }
    v.look_ahead_m = get(s, "LookAheadDistance");
    f = proto::encode_section_hints(v, 0x80);
  } else if (msg == "FG_MachinePose") {
    proto::MachinePose v;
    v.valid = true;
    v.x_m = get(s, "PoseX");
    v.y_m = get(s, "PoseY");
    v.heading_rad = get(s, "PoseHeading");
    f = proto::encode_machine_pose(v, 0x80);
  } else if (msg == "GroundBasedSpeedDistance") {
    proto::GroundBasedSpeedDistance v;
    v.speed_valid = v.distance_valid = true;
    v.speed_mps = get(s, "GroundBasedSpeed");
    v.distance_m = get(s, "GroundBasedDistance");
    v.direction =
        static_cast<proto::Direction>(as<std::uint8_t>(get(s, "GroundBasedDirection", 3)));
    f = proto::encode_gbsd(v, 0xF0);
  } else if (msg == "MachineSelectedSpeed") {
    proto::MachineSelectedSpeed v;
    v.speed_valid = v.distance_valid = true;
    v.speed_mps = get(s, "MachineSelectedSpeed");
    v.distance_m = get(s, "MachineSelectedDistance");
    v.exit_reason_code = as<std::uint8_t>(get(s, "MssExitReasonCode", 63));
    v.direction = static_cast<proto::Direction>(as<std::uint8_t>(get(s, "MssDirection", 3)));
    v.source = static_cast<proto::SpeedSource>(as<std::uint8_t>(get(s, "MssSpeedSource", 7)));
    v.limit_status = as<std::uint8_t>(get(s, "MssLimitStatus", 7));
    f = proto::encode_mss(v, 0xF0);
  } else if (msg == "RateOfTurn") {
    proto::RateOfTurn v;
    v.sid = as<std::uint8_t>(get(s, "RateOfTurnSID", 255));
    v.rate_valid = true;
    v.rate_rad_s = get(s, "RateOfTurn");
    f = proto::encode_rate_of_turn(v, 0x1C);
  } else if (msg == "Attitude") {
    proto::Attitude v;
    v.sid = as<std::uint8_t>(get(s, "AttitudeSID", 255));
    v.yaw_valid = v.pitch_valid = v.roll_valid = true;
    v.yaw_rad = get(s, "AttitudeYaw");
    v.pitch_rad = get(s, "AttitudePitch");
    v.roll_rad = get(s, "AttitudeRoll");
    f = proto::encode_attitude(v, 0x1C);
  } else if (msg == "PositionRapid") {
    proto::PositionRapid v;
    v.valid = true;
    v.latitude_deg = get(s, "Latitude");
    v.longitude_deg = get(s, "Longitude");
    f = proto::encode_position_rapid(v, 0x1C);
  } else {
    return false;
  }
  return true;
}

bool decode(const std::string& msg, const CanFrame& f, std::ostream& out) {
  auto put = [&out](const std::string& k, double v) { out << ' ' << k << '=' << v; };
  if (msg == "WheelBasedSpeedDistance") {
    proto::WheelBasedSpeedDistance v;
    out << status_name(proto::decode_wbsd(f, v));
    put("WheelBasedSpeed", v.speed_mps);
    put("WheelBasedDistance", v.distance_m);
    put("MaxTimeOfTractorPower", v.max_time_of_tractor_power_min);
    put("MachineDirection", static_cast<double>(v.direction));
    put("KeySwitchState", v.key_switch_state);
    put("StartStopState", v.start_stop_state);
    put("OperatorDirectionReversed", v.operator_direction_reversed);
  } else if (msg == "VehicleHeading") {
    proto::VehicleHeading v;
    out << status_name(proto::decode_vehicle_heading(f, v));
    put("HeadingSID", v.sid);
    put("Heading", v.heading_rad);
    put("Deviation", v.deviation_rad);
    put("Variation", v.variation_rad);
    put("HeadingReference", static_cast<double>(v.reference));
  } else if (msg == "ProcessData") {
    proto::ProcessData v;
    out << status_name(proto::decode_process_data(f, v));
    put("PD_Command", v.command);
    put("PD_ElementNumber", v.element_number);
    put("PD_DDI", v.ddi);
    if (v.ddi == proto::kDdiActualCondensedWorkState1To16) {
      for (unsigned i = 0; i < fg::core::kMaxSections; ++i) {
        put("SectionState_" + std::to_string(i + 1),
            static_cast<double>(proto::condensed_section(v.value, i)));
      }
    }
  } else if (msg == "AddressClaimed") {
    const std::uint64_t raw = fg::j1939::AddressClaimer::name_of(f);
    const auto n = fg::j1939::unpack_name(raw);
    out << (f.len == 8 ? "ok" : "malformed");
    put("IdentityNumber", n.identity_number);
    put("ManufacturerCode", n.manufacturer_code);
    put("EcuInstance", n.ecu_instance);
    put("FunctionInstance", n.function_instance);
    put("Function", n.function);
    put("NameReserved", static_cast<double>((raw >> 48) & 1u));  // always 0 from us
    put("VehicleSystem", n.vehicle_system);
    put("VehicleSystemInstance", n.vehicle_system_instance);
    put("IndustryGroup", n.industry_group);
    put("ArbitraryAddressCapable", n.arbitrary_address_capable ? 1 : 0);
  } else if (msg == "Request") {
    std::uint32_t pgn = 0;
    out << (fg::j1939::parse_request(f.data.data(), f.len, pgn) ? "ok" : "malformed");
    put("RequestedPGN", pgn);
  } else if (msg == "FG_ProcessedAreaStatus") {
    proto::ProcessedAreaStatus v;
    out << status_name(proto::decode_processed_area_status(f, v));
    put("ProcessedArea", v.processed_area_m2);
    put("OverlapArea", v.overlap_area_m2);
    for (unsigned i = 0; i < fg::core::kMaxSections; ++i) {
      put("SectionOn_" + std::to_string(i + 1), (static_cast<unsigned>(v.sections_on) >> i) & 1u);
    }
  } else if (msg == "FG_Diagnostics") {
    proto::Diagnostics v;
    out << status_name(proto::decode_diagnostics(f, v));
    put("RxMalformed", v.rx_malformed);
    put("RxNotAvailable", v.rx_not_available);
    put("RxUnknownPgn", v.rx_unknown_pgn);
    put("DeadlineOverruns", v.deadline_overruns);
    put("SectionCount", v.section_count);
    put("PoseValid", v.pose_valid ? 1 : 0);
    put("MappingActive", v.mapping_active ? 1 : 0);
    put("StorageFault", v.storage_fault ? 1 : 0);
  } else if (msg == "LidarScanFrame") {
    proto::LidarFrame v;
    const proto::Decode d = proto::decode_lidar_frame(f, v);
    out << status_name(d);
    if (d == proto::Decode::kOk) {
      put("Sequence", v.sequence);
      put("FirstBeam", v.first_beam);
      put("Count", v.count);
      put("Last", v.last ? 1 : 0);
      for (unsigned k = 0; k < v.count; ++k) {
        put("Range_" + std::to_string(k), v.range_mm[k]);
        put("Class_" + std::to_string(k), v.class_id[k]);
      }
    }
  } else if (msg == "FG_MapIntegrity") {
    proto::MapIntegrity v;
    out << status_name(proto::decode_map_integrity(f, v));
    put("GnssGated", v.gnss_gated);
    put("AnchorResets", v.anchor_resets);
    put("SweepsHeldBack", v.sweeps_held_back);
    put("SweepsRestarted", v.sweeps_restarted);
    put("HeldArea", v.held_area_m2);
    put("DroppedArea", v.dropped_area_m2);
    put("MapAnchor", static_cast<unsigned>(v.anchor));
  } else if (msg == "FG_InputTrust") {
    proto::InputTrust v;
    out << status_name(proto::decode_input_trust(f, v));
    put("AddressViolations", v.address_violations);
    put("RxUnclaimed", v.rx_unclaimed);
    put("RxImplausible", v.rx_implausible);
    put("SourceConflicts", v.source_conflicts);
    put("OdometryDrops", v.odometry_drops);
    put("SpeedScale", v.speed_scale_percent);
    put("SpeedSensor", static_cast<unsigned>(v.sensor));
  } else if (msg == "FG_LayerRefused") {
    proto::LayerRefused v;
    out << status_name(proto::decode_layer_refused(f, v));
    put("LayerIndex", static_cast<unsigned>(v.layer_index));
    put("RefusedCells", v.refused_cells);
    put("PatchesRefused", v.patches_refused);
  } else if (msg == "FG_Command" && f.len > 0 && f.data[0] == proto::kFieldCommandPriorList) {
    proto::PriorListCommand v;
    out << status_name(proto::decode_prior_list_command(f, v));
    put("Command", static_cast<unsigned>(proto::kFieldCommandPriorList));
    put("PriorLayer", static_cast<unsigned>(v.layer));
    put("PriorStart", v.start);
    put("PriorMaxEntries", static_cast<unsigned>(v.max_entries));
  } else if (msg == "FG_Command") {  // the new field command; subscriptions: summary/
    proto::FieldCommand v;
    out << status_name(proto::decode_field_command(f, v));
    put("Command", v.command);
  } else if (msg == "FG_MapSchedule") {
    proto::MapSchedule v;
    out << status_name(proto::decode_map_schedule(f, v));
    put("DeferredCycles", v.deferred_cycles);
    put("LateSteps", v.late_steps);
    put("DroppedMeasurements", v.dropped);
    put("LatencyMax", v.latency_available ? v.latency_max_ms : 6553.5);  // raw 0xFFFF
  } else if (msg == "FG_BusHealth") {
    proto::BusHealth v;
    out << status_name(proto::decode_bus_health(f, v));
    put("RxOverflow", v.rx_overflow);
    put("TxFailed", v.tx_failed);
    put("RxForeignSource", v.rx_foreign_source);
    put("RxBudgetHits", v.rx_budget_hits);
    put("PoseFaults", v.pose_faults);
    put("MapOutsideOrTruncated", v.map_outside_or_truncated);
  } else if (msg == "FG_LayerStats") {
    proto::LayerStats v;
    out << status_name(proto::decode_layer_stats(f, v));
    put("LayerIndex", v.layer_index);
    put("OccupiedCells", v.occupied_cells);
    put("FreeCells", v.free_cells);
    put("PatchesFused", v.patches_fused);
  } else if (msg == "FG_CycleHealth") {
    proto::CycleHealth v;
    out << status_name(proto::decode_cycle_health(f, v));
    put("CycleMeanTime", v.cycle_mean_ms);
    put("CycleMaxTime", v.cycle_max_ms);
    put("BusLoad", v.bus_load_percent);
    put("OwnBusLoad", v.own_bus_load_percent);
    put("BlocksPending", v.blocks_pending);
    put("TpAborts", v.tp_aborts);
    put("Throttled", v.throttled ? 1 : 0);
  } else if (msg == "FG_SectionHints") {
    proto::SectionHints v;
    out << status_name(proto::decode_section_hints(f, v));
    for (unsigned i = 0; i < fg::core::kMaxSections; ++i) {
      put("SectionHint_" + std::to_string(i + 1), static_cast<unsigned>(v.hints[i]));
    }
    put("LookAheadDistance", v.look_ahead_m);
  } else if (msg == "FG_MachinePose") {
    proto::MachinePose v;
    out << status_name(proto::decode_machine_pose(f, v));
    put("PoseX", v.x_m);
    put("PoseY", v.y_m);
    put("PoseHeading", v.heading_rad);
  } else if (msg == "GroundBasedSpeedDistance") {
    proto::GroundBasedSpeedDistance v;
    out << status_name(proto::decode_gbsd(f, v));
    put("GroundBasedSpeed", v.speed_mps);
    put("GroundBasedDistance", v.distance_m);
    put("GroundBasedDirection", static_cast<double>(v.direction));
  } else if (msg == "MachineSelectedSpeed") {
    proto::MachineSelectedSpeed v;
    out << status_name(proto::decode_mss(f, v));
    put("MachineSelectedSpeed", v.speed_mps);
    put("MachineSelectedDistance", v.distance_m);
    put("MssExitReasonCode", v.exit_reason_code);
    put("MssDirection", static_cast<double>(v.direction));
    put("MssSpeedSource", static_cast<double>(v.source));
    put("MssLimitStatus", v.limit_status);
  } else if (msg == "RateOfTurn") {
    proto::RateOfTurn v;
    out << status_name(proto::decode_rate_of_turn(f, v));
    put("RateOfTurnSID", v.sid);
    put("RateOfTurn", v.rate_rad_s);
  } else if (msg == "Attitude") {
    proto::Attitude v;
    out << status_name(proto::decode_attitude(f, v));
    put("AttitudeSID", v.sid);
    put("AttitudeYaw", v.yaw_rad);
    put("AttitudePitch", v.pitch_rad);
    put("AttitudeRoll", v.roll_rad);
  } else if (msg == "PositionRapid") {
    proto::PositionRapid v;
    out << status_name(proto::decode_position_rapid(f, v));
    put("Latitude", v.latitude_deg);
    put("Longitude", v.longitude_deg);
  } else {
    return false;
  }
  return true;
}

bool parse_hex(const std::string& hex, CanFrame& f) {
  if (hex.size() % 2 != 0 || hex.size() / 2 > f.data.size()) return false;
  f.len = static_cast<std::uint8_t>(hex.size() / 2);
  for (std::size_t i = 0; i < f.len; ++i) {
    f.data[i] = static_cast<std::uint8_t>(std::stoul(hex.substr(2 * i, 2), nullptr, 16));
  }
  return true;
}

// ---- navigation messages outside the DBC ---------------------------------------------------
std::string to_hex(const std::uint8_t* d, std::size_t n) {
  std::string out;
  char buf[4];
  for (std::size_t i = 0; i < n; ++i) {
    std::snprintf(buf, sizeof buf, "%02x", d[i]);
    out += buf;
  }
  return out;
}

bool parse_bytes(const std::string& hex, std::vector<std::uint8_t>& out) {
  if (hex.size() % 2 != 0) return false;
  out.clear();
  for (std::size_t i = 0; i < hex.size(); i += 2) {
    out.push_back(static_cast<std::uint8_t>(std::stoul(hex.substr(i, 2), nullptr, 16)));
  }
  return true;
}

std::string id_hex(std::uint32_t id) {
  char buf[16];
  std::snprintf(buf, sizeof buf, "%08X", id);
  return buf;
}

Signals read_signals(std::istream& in) {
  Signals s;
  std::string kv;
  while (in >> kv) {
    const auto eq = kv.find('=');
    if (eq != std::string::npos) s[kv.substr(0, eq)] = std::stod(kv.substr(eq + 1));
  }
  return s;
}

std::string encode_gnss(const Signals& s) {
  const auto has = [&s](const char* k) { return s.count(k) != 0; };
  proto::GnssPosition v;
  v.sid = as<std::uint8_t>(get(s, "SID", 255));
  v.date_time_valid = has("Days") && has("Seconds");
  v.days_since_1970 = as<std::uint16_t>(get(s, "Days", 0xFFFF));
  v.seconds_since_midnight = get(s, "Seconds");
  v.position_valid = has("Latitude") && has("Longitude");
  v.latitude_deg = get(s, "Latitude");
  v.longitude_deg = get(s, "Longitude");
  v.altitude_valid = has("Altitude");
  v.altitude_m = get(s, "Altitude");
  v.gnss_type = as<std::uint8_t>(get(s, "GnssType", 15));
  v.method = static_cast<proto::GnssMethod>(as<std::uint8_t>(get(s, "Method", 15)));
  v.integrity = as<std::uint8_t>(get(s, "Integrity", 3));
  v.satellites = as<std::uint8_t>(get(s, "Satellites", 255));
  v.hdop_valid = has("Hdop");
  v.hdop = get(s, "Hdop");
  v.pdop_valid = has("Pdop");
  v.pdop = get(s, "Pdop");
  v.geoidal_separation_valid = has("GeoidalSeparation");
  v.geoidal_separation_m = get(s, "GeoidalSeparation");
  v.correction_age_valid = has("CorrectionAge");
  v.correction_age_s = get(s, "CorrectionAge");
  std::array<std::uint8_t, proto::kFastPacketMaxLen> payload{};
  const std::size_t n = proto::encode_gnss_position(v, payload);
  const std::uint32_t id =
      fg::j1939::encode_id({3, proto::kPgnGnssPositionData, 0x1C, fg::j1939::kGlobalAddress});
  return id_hex(id) + ' ' + to_hex(payload.data(), n);
}

void decode_gnss(const std::vector<std::uint8_t>& d, std::ostream& out) {
  auto put = [&out](const char* k, double v) { out << ' ' << k << '=' << v; };
  proto::GnssPosition v;
  out << status_name(proto::decode_gnss_position(d.data(), d.size(), v));
  put("SID", v.sid);
  put("DateTimeValid", v.date_time_valid ? 1 : 0);
  put("Days", v.days_since_1970);
  put("Seconds", v.seconds_since_midnight);
  put("PositionValid", v.position_valid ? 1 : 0);
  put("Latitude", v.latitude_deg);
  put("Longitude", v.longitude_deg);
  put("AltitudeValid", v.altitude_valid ? 1 : 0);
  put("Altitude", v.altitude_m);
  put("GnssType", v.gnss_type);
  put("Method", static_cast<double>(v.method));
  put("Integrity", v.integrity);
  put("Satellites", v.satellites);
  put("HdopValid", v.hdop_valid ? 1 : 0);
  put("Hdop", v.hdop);
  put("PdopValid", v.pdop_valid ? 1 : 0);
  put("Pdop", v.pdop);
  put("GeoidalSeparationValid", v.geoidal_separation_valid ? 1 : 0);
  put("GeoidalSeparation", v.geoidal_separation_m);
  put("ReferenceStations", v.reference_stations);
  put("CorrectionAgeValid", v.correction_age_valid ? 1 : 0);
  put("CorrectionAge", v.correction_age_s);
}

std::string fast_packet_encode(std::istream& in) {
  unsigned pgn = 0, priority = 0, source = 0, sequence = 0;
  std::string hex;
  std::vector<std::uint8_t> payload;
  if (!(in >> pgn >> priority >> source >> sequence >> hex) || !parse_bytes(hex, payload)) {
    return "error bad request";
  }
  std::array<CanFrame, proto::kFastPacketMaxFrames> frames{};
  const std::size_t n = proto::encode_fast_packet(
      pgn, static_cast<std::uint8_t>(priority), static_cast<std::uint8_t>(source),
      static_cast<std::uint8_t>(sequence), payload.data(), payload.size(), frames.data(),
      frames.size());
  if (n == 0) return "error bad length";
  std::string out;
  for (std::size_t i = 0; i < n; ++i) {
    if (i > 0) out += ' ';
    out += id_hex(frames[i].id) + ' ' + to_hex(frames[i].data.data(), frames[i].len);
  }
  return out;
}

std::string fast_packet_decode(std::istream& in) {
  proto::FastPacketAssembler assembler;
  std::ostringstream out;
  out << "ok";
  std::string id_text, hex;
  fg::core::TimeUs t = 0;
  while (in >> id_text >> hex) {
    CanFrame f;
    f.id = static_cast<std::uint32_t>(std::stoul(id_text, nullptr, 16));
    if (!parse_hex(hex, f)) return "error bad frame";
    proto::FastPacketMessage m;
    if (assembler.accept(f, t, m)) {
      out << " message=" << m.pgn << ',' << static_cast<unsigned>(m.source) << ','
          << to_hex(m.data.data(), m.len);
    }
    t += 1000;
  }
  const proto::FastPacketAssembler::Counters& c = assembler.counters();
  out << " frames=" << c.frames.value() << " completed=" << c.completed.value()
      << " aborted_out_of_order=" << c.aborted_out_of_order.value()
      << " aborted_new_sequence=" << c.aborted_new_sequence.value()
      << " aborted_restarted=" << c.aborted_restarted.value()
      << " aborted_timeout=" << c.aborted_timeout.value()
      << " aborted_short_frame=" << c.aborted_short_frame.value()
      << " orphan_frames=" << c.orphan_frames.value() << " bad_length=" << c.bad_length.value()
      << " no_free_session=" << c.no_free_session.value();
  return out.str();
}

std::string geodesy(const std::string& verb, std::istream& in) {
  double lat0 = 0, lon0 = 0, h0 = 0, a = 0, b = 0, c = 0;
  if (!(in >> lat0 >> lon0 >> h0 >> a >> b >> c)) return "error bad request";
  const fg::pose::LocalEnu enu({lat0, lon0, h0});
  std::ostringstream out;
  out.precision(17);
  if (verb == "enu") {
    const Eigen::Vector3d p = enu.to_enu({a, b, c});
    out << p.x() << ' ' << p.y() << ' ' << p.z();
  } else {
    const fg::pose::Geodetic g = enu.to_geodetic(Eigen::Vector3d(a, b, c));
    out << g.latitude_deg << ' ' << g.longitude_deg << ' ' << g.height_m;
  }
  return out.str();
}

/// Answers the requests listed at the top for messages outside the DBC; false for others.
bool navigation_request(const std::string& line, std::ostream& out) {
  std::istringstream in(line);
  std::string verb, msg;
  in >> verb;
  if (verb == "fpencode") {
    out << fast_packet_encode(in) << '\n';
  } else if (verb == "fpdecode") {
    out << fast_packet_decode(in) << '\n';
  } else if (verb == "enu" || verb == "geodetic") {
    out << geodesy(verb, in) << '\n';
  } else if ((verb == "encode" || verb == "decode") && (in >> msg) && msg == "GnssPositionData") {
    if (verb == "encode") {
      out << encode_gnss(read_signals(in)) << '\n';
      return true;
    }
    std::string hex;
    std::vector<std::uint8_t> payload;
    if (!(in >> hex) || !parse_bytes(hex, payload)) {
      out << "error bad request\n";
      return true;
    }
    decode_gnss(payload, out);
    out << '\n';
  } else {
    return false;
  }
  return true;
}

// ---- camera and ultrasonic sensor-bus frames ------------------------------------------------

std::string frame_hex(const CanFrame& f) {
  return id_hex(f.id) + ' ' + to_hex(f.data.data(), f.len);
}

/// Reads the data fields of FD (or classic) frames, one hex word each.
bool read_frames(std::istream& in, std::vector<CanFrame>& frames) {
  std::string hex;
  while (in >> hex) {
    CanFrame f;
    if (!parse_hex(hex, f)) return false;
    f.fd = f.len > 8;
    frames.push_back(f);
  }
  return true;
}

std::vector<unsigned> split_numbers(const std::string& text, char sep) {
  std::vector<unsigned> out;
  std::istringstream in(text);
  std::string item;
  while (std::getline(in, item, sep)) out.push_back(static_cast<unsigned>(std::stoul(item)));
  return out;
}

std::string label_encode(std::istream& in) {
  unsigned seq = 0, width = 0, height = 0;
  std::string hex;
  std::vector<std::uint8_t> pixels;
  if (!(in >> seq >> width >> height)) return "error bad request";
  if (!(in >> hex)) hex.clear();
  if (!parse_bytes(hex, pixels) || pixels.size() != width * height ||
      width > fg::sensor::kMaxLabelWidth || height > fg::sensor::kMaxLabelHeight) {
    return "error bad request";
  }
  auto image = std::make_unique<fg::sensor::LabelImage>();
  image->width = static_cast<std::uint16_t>(width);
  image->height = static_cast<std::uint16_t>(height);
  for (unsigned v = 0; v < height; ++v) {
    for (unsigned u = 0; u < width; ++u) {
      image->labels[v * fg::sensor::kMaxLabelWidth + u] = pixels[v * width + u];
    }
  }
  proto::LabelImageEncoder encoder(*image, static_cast<std::uint8_t>(seq),
                                   proto::kDefaultCameraAddress);
  std::string out;
  CanFrame f;
  while (encoder.next(f)) out += (out.empty() ? "" : " ") + frame_hex(f);
  return out.empty() ? "none" : out;
}

std::string label_frame(std::istream& in) {
  std::vector<CanFrame> frames;
  if (!read_frames(in, frames) || frames.size() != 1) return "error bad request";
  proto::LabelFrame v;
  if (proto::decode_label_frame(frames[0], v) != proto::Decode::kOk) return "malformed";
  std::ostringstream out;
  out << "ok Sequence=" << unsigned{v.sequence} << " Width=" << unsigned{v.width}
      << " Height=" << unsigned{v.height} << " Row=" << unsigned{v.row}
      << " Column=" << unsigned{v.column} << " Last=" << (v.last ? 1 : 0) << " Runs=";
  for (unsigned k = 0; k < v.run_count; ++k) {
    out << (k ? "," : "") << unsigned{v.runs[k].class_id} << ':' << unsigned{v.runs[k].length};
  }
  return out.str();
}

void put_image(const fg::sensor::LabelImage& img, std::ostream& out) {
  out << " image=" << img.sequence << ',' << img.width << ',' << img.height << ',' << img.stamp_us
      << ',';
  for (unsigned v = 0; v < img.height; ++v) out << (img.row_received[v] ? '1' : '0');
  out << ',';
  for (unsigned v = 0; v < img.height; ++v) {
    out << to_hex(&img.labels[v * fg::sensor::kMaxLabelWidth], img.width);
  }
}

std::string label_decode(std::istream& in) {
  std::vector<CanFrame> frames;
  if (!read_frames(in, frames)) return "error bad request";
  proto::LabelImageAssembler assembler;
  auto image = std::make_unique<fg::sensor::LabelImage>();
  std::ostringstream out;
  out << "ok";
  fg::core::TimeUs t = 0;
  for (const CanFrame& f : frames) {
    if (assembler.accept(f, t, *image)) put_image(*image, out);
    if (assembler.pending() && assembler.flush(*image)) put_image(*image, out);
    t += 1000;
  }
  if (assembler.flush(*image)) put_image(*image, out);
  const auto& c = assembler.counters();
  out << " frames=" << c.frames.value() << " malformed=" << c.malformed.value()
      << " out_of_order=" << c.out_of_order.value() << " images=" << c.images.value()
      << " images_incomplete=" << c.images_incomplete.value()
      << " lost_rows=" << c.lost_rows.value();
  return out.str();
}

std::string detection_encode(std::istream& in) {
  unsigned seq = 0;
  if (!(in >> seq)) return "error bad request";
  fg::sensor::DetectionList list;
  std::string item;
  while (in >> item) {
    const std::vector<unsigned> raw_fields = split_numbers(item, ',');
    if (raw_fields.size() != 7 || list.count >= fg::sensor::kMaxDetections) {
      return "error bad request";
    }
    proto::DetectionRaw raw;
    raw.class_id = as<std::uint8_t>(raw_fields[0]);
    raw.confidence = as<std::uint8_t>(raw_fields[1]);
    raw.u_min = as<std::uint16_t>(raw_fields[2]);
    raw.v_min = as<std::uint16_t>(raw_fields[3]);
    raw.u_max = as<std::uint16_t>(raw_fields[4]);
    raw.v_max = as<std::uint16_t>(raw_fields[5]);
    raw.distance_mm = as<std::uint16_t>(raw_fields[6]);
    list.detections[static_cast<std::size_t>(list.count++)] = proto::to_detection(raw);
  }
  std::array<CanFrame, proto::kMaxDetectionFrames> frames{};
  const std::size_t n = proto::encode_detection_list(list, static_cast<std::uint8_t>(seq),
                                                     proto::kDefaultCameraAddress, frames);
  std::string out;
  for (std::size_t i = 0; i < n; ++i) out += (i ? " " : "") + frame_hex(frames[i]);
  return n == 0 ? "none" : out;
}

std::string detection_frame(std::istream& in) {
  std::vector<CanFrame> frames;
  if (!read_frames(in, frames) || frames.size() != 1) return "error bad request";
  proto::DetectionFrame v;
  if (proto::decode_detection_frame(frames[0], v) != proto::Decode::kOk) return "malformed";
  std::ostringstream out;
  out << "ok Sequence=" << unsigned{v.sequence} << " Count=" << unsigned{v.count}
      << " First=" << unsigned{v.first} << " N=" << unsigned{v.n};
  for (unsigned k = 0; k < v.n; ++k) {
    const proto::DetectionRaw& d = v.detections[k];
    out << " Det_" << k << '=' << unsigned{d.class_id} << ',' << unsigned{d.confidence} << ','
        << d.u_min << ',' << d.v_min << ',' << d.u_max << ',' << d.v_max << ',' << d.distance_mm;
  }
  return out.str();
}

void put_list(const fg::sensor::DetectionList& list, std::ostream& out) {
  out << " list=" << list.sequence << ',' << list.stamp_us << ',' << list.count;
  for (int i = 0; i < list.count; ++i) {
    const fg::sensor::Detection& d = list.detections[static_cast<std::size_t>(i)];
    out << (i ? '/' : ',') << unsigned{d.class_id} << ',' << d.confidence << ',' << d.u_min << ','
        << d.v_min << ',' << d.u_max << ',' << d.v_max << ',' << (d.has_distance ? 1 : 0) << ','
        << d.distance_m;
  }
}

std::string detection_decode(std::istream& in) {
  std::vector<CanFrame> frames;
  if (!read_frames(in, frames)) return "error bad request";
  proto::DetectionAssembler assembler;
  fg::sensor::DetectionList list;
  std::ostringstream out;
  out.precision(17);
  out << "ok";
  fg::core::TimeUs t = 0;
  for (const CanFrame& f : frames) {
    if (assembler.accept(f, t, list)) put_list(list, out);
    if (assembler.pending() && assembler.flush(list)) put_list(list, out);
    t += 1000;
  }
  if (assembler.flush(list)) put_list(list, out);
  const auto& c = assembler.counters();
  out << " frames=" << c.frames.value() << " malformed=" << c.malformed.value()
      << " out_of_order=" << c.out_of_order.value() << " lists=" << c.lists.value()
      << " lists_incomplete=" << c.lists_incomplete.value()
      << " detections_lost=" << c.detections_lost.value();
  return out.str();
}

std::string ultrasonic_encode(std::istream& in) {
  unsigned sensor = 0, seq = 0, status = 0, range = 0;
  if (!(in >> sensor >> seq >> status >> range)) return "error bad request";
  proto::UltrasonicFrame v;
  v.sensor = as<std::uint8_t>(sensor);
  v.sequence = as<std::uint8_t>(seq);
  v.status = static_cast<proto::UltrasonicStatus>(status);
  v.range_mm = as<std::uint16_t>(range);
  return frame_hex(proto::encode_ultrasonic_frame(v, proto::kDefaultUltrasonicAddress));
}

std::string ultrasonic_decode(std::istream& in) {
  std::vector<CanFrame> frames;
  if (!read_frames(in, frames)) return "error bad request";
  proto::UltrasonicReceiver receiver;
  std::ostringstream out;
  out.precision(17);
  out << "ok";
  fg::core::TimeUs t = 0;
  for (const CanFrame& f : frames) {
    proto::UltrasonicFrame v;
    if (proto::decode_ultrasonic_frame(f, v) == proto::Decode::kOk) {
      out << " frame=ok," << unsigned{v.sensor} << ',' << unsigned{v.sequence} << ','
          << static_cast<unsigned>(v.status) << ',' << v.range_mm;
    } else {
      out << " frame=malformed";
    }
    fg::sensor::RangeReading r;
    if (receiver.accept(f, t, r)) {
      out << " reading=" << unsigned{r.sensor} << ',' << (r.valid ? 1 : 0) << ',' << r.range_m
          << ',' << r.stamp_us;
    }
    t += 1000;
  }
  const auto& c = receiver.counters();
  out << " frames=" << c.frames.value() << " malformed=" << c.malformed.value()
      << " readings=" << c.readings.value() << " no_echo=" << c.no_echo.value()
      << " faults=" << c.faults.value() << " lost=" << c.lost.value()
      << " repeated=" << c.repeated.value();
  return out.str();
}

/// Answers the camera / ultrasonic requests listed at the top; false for others.
bool camera_request(const std::string& line, std::ostream& out) {
  std::istringstream in(line);
  std::string verb;
  in >> verb;
  try {
    if (verb == "labelencode") {
      out << label_encode(in) << '\n';
    } else if (verb == "labelframe") {
      out << label_frame(in) << '\n';
    } else if (verb == "labeldecode") {
      out << label_decode(in) << '\n';
    } else if (verb == "detencode") {
      out << detection_encode(in) << '\n';
    } else if (verb == "detframe") {
      out << detection_frame(in) << '\n';
    } else if (verb == "detdecode") {
      out << detection_decode(in) << '\n';
    } else if (verb == "usencode") {
      out << ultrasonic_encode(in) << '\n';
    } else if (verb == "usdecode") {
      out << ultrasonic_decode(in) << '\n';
    } else {
      return false;
    }
  } catch (const std::exception&) {  // std::stoul on a bad number
    out << "error bad request\n";
  }
  return true;
}

}  // namespace

int main() {
  std::cout.precision(17);
  std::string line;
  while (std::getline(std::cin, line)) {
    if (navigation_request(line, std::cout) || camera_request(line, std::cout)) {
      std::cout.flush();
      continue;
    }
    std::istringstream in(line);
    std::string verb, msg;
    in >> verb >> msg;
    CanFrame f;
    if (verb == "encode") {
      Signals s;
      std::string kv;
      while (in >> kv) {
        const auto eq = kv.find('=');
        if (eq != std::string::npos) s[kv.substr(0, eq)] = std::stod(kv.substr(eq + 1));
      }
      if (!encode(msg, s, f)) {
        std::cout << "error unknown message " << msg << '\n';
        continue;
      }
      char buf[16];
      std::snprintf(buf, sizeof buf, "%08X", f.id);
      std::cout << buf << ' ';
      for (std::size_t i = 0; i < f.len; ++i) {
        std::snprintf(buf, sizeof buf, "%02x", f.data[i]);
        std::cout << buf;
      }
      std::cout << '\n';
    } else if (verb == "decode") {
      std::string hex;
      in >> hex;
      if (!parse_hex(hex, f) || !decode(msg, f, std::cout)) std::cout << "error bad request";
      std::cout << '\n';
    } else if (!verb.empty()) {
      std::cout << "error unknown verb " << verb << '\n';
    }
    std::cout.flush();
  }
  return 0;
}
