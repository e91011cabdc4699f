#include "app/config.h"

#include <cmath>
#include <fstream>
#include <functional>
#include <iomanip>
#include <set>
#include <sstream>
#include <tuple>

#define TOML_EXCEPTIONS 0
#define TOML_HEADER_ONLY 1
#include <toml++/toml.h>

namespace fg::app {
namespace {

enum class Kind { kInt, kFloat, kBool, kFloatArray, kString };

struct Field {
  const char* key;
  Kind kind;
  double min;
  double max;
  const char* unit;
  const char* doc;
  std::function<void(Config&, const std::vector<double>&)> set;  // scalars arrive as size 1
  std::function<std::string(const Config&)> show;                // default value, for docs
  std::function<void(Config&, const std::string&)> set_text = nullptr;  // kString only
};

std::string num(double v) {
  std::ostringstream s;
  if (std::abs(v) < 1e15 && v == std::floor(v)) {
    s << static_cast<long long>(v);
  } else {
    s << std::setprecision(10) << v;
  }
  return s.str();
}

constexpr double kDegToRad = 3.141592653589793 / 180.0;

core::TimeUs ms_to_us(double ms) { return static_cast<core::TimeUs>(std::llround(ms * 1000.0)); }
double us_to_ms(core::TimeUs us) { return static_cast<double>(us) / 1000.0; }

template <typename T>
T to(double v) {
  return static_cast<T>(std::llround(v));
}

/// Index of the grid layer called `name`, -1 if there is none.
int layer_named(const Config& c, const std::string& name) {
  for (int i = 0; i < c.grid.layer_count; ++i) {
    if (c.grid.layers[static_cast<std::size_t>(i)].name == name) return i;
  }
  return -1;
}

const std::vector<Field>& schema() {
  static const std::vector<Field> fields = {
      {"j1939.preferred_address", Kind::kInt, 0, 253, "", "Source address claimed first.",
       [](Config& c, const auto& v) { c.preferred_address = to<std::uint8_t>(v[0]); },
       [](const Config& c) { return num(c.preferred_address); }},
      {"j1939.name.identity_number", Kind::kInt, 0, 2097151, "", "NAME identity number (serial).",
       [](Config& c, const auto& v) { c.name.identity_number = to<std::uint32_t>(v[0]); },
       [](const Config& c) { return num(c.name.identity_number); }},
      {"j1939.name.manufacturer_code", Kind::kInt, 0, 2047, "", "NAME manufacturer code.",
       [](Config& c, const auto& v) { c.name.manufacturer_code = to<std::uint16_t>(v[0]); },
       [](const Config& c) { return num(c.name.manufacturer_code); }},
      {"j1939.name.ecu_instance", Kind::kInt, 0, 7, "", "NAME ECU instance.",
       [](Config& c, const auto& v) { c.name.ecu_instance = to<std::uint8_t>(v[0]); },
       [](const Config& c) { return num(c.name.ecu_instance); }},
      {"j1939.name.function_instance", Kind::kInt, 0, 31, "", "NAME function instance.",
       [](Config& c, const auto& v) { c.name.function_instance = to<std::uint8_t>(v[0]); },
       [](const Config& c) { return num(c.name.function_instance); }},
      {"j1939.name.function", Kind::kInt, 0, 255, "", "NAME function.",
       [](Config& c, const auto& v) { c.name.function = to<std::uint8_t>(v[0]); },
       [](const Config& c) { return num(c.name.function); }},
      {"j1939.name.vehicle_system", Kind::kInt, 0, 127, "", "NAME vehicle system (device class).",
       [](Config& c, const auto& v) { c.name.vehicle_system = to<std::uint8_t>(v[0]); },
       [](const Config& c) { return num(c.name.vehicle_system); }},
      {"j1939.name.vehicle_system_instance", Kind::kInt, 0, 15, "", "NAME vehicle system instance.",
       [](Config& c, const auto& v) { c.name.vehicle_system_instance = to<std::uint8_t>(v[0]); },
       [](const Config& c) { return num(c.name.vehicle_system_instance); }},
      {"j1939.name.industry_group", Kind::kInt, 0, 7, "", "NAME industry group (2 = agricultural).",
       [](Config& c, const auto& v) { c.name.industry_group = to<std::uint8_t>(v[0]); },
       [](const Config& c) { return num(c.name.industry_group); }},
      {"j1939.name.arbitrary_address_capable", Kind::kBool, 0, 1, "",
       "May move to a free address in 128..247 after losing a contention.",
       [](Config& c, const auto& v) { c.name.arbitrary_address_capable = v[0] != 0.0; },
       [](const Config& c) { return std::string(c.name.arbitrary_address_capable ? "true" : "false"); }},
      {"ingest.speed_source_address", Kind::kInt, -1, 253, "",
       "Node whose WBSD, GBSD and MSS are used; -1 = learned: the node that claimed an address and sends plausible WBSD, alone (docs/reliability.md).",
       [](Config& c, const auto& v) { c.speed_source = to<int>(v[0]); },
       [](const Config& c) { return num(c.speed_source); }},
      {"ingest.heading_source_address", Kind::kInt, -1, 253, "",
       "Node whose heading, rate of turn and attitude are used; -1 = learned from the heading (docs/reliability.md).",
       [](Config& c, const auto& v) { c.heading_source = to<int>(v[0]); },
       [](const Config& c) { return num(c.heading_source); }},
      {"ingest.implement_source_address", Kind::kInt, -1, 253, "",
       "Node whose process data (DDI 161) is used; -1 = learned (docs/reliability.md).",
       [](Config& c, const auto& v) { c.implement_source = to<int>(v[0]); },
       [](const Config& c) { return num(c.implement_source); }},
      {"cycle.period_ms", Kind::kInt, 2, 100, "ms", "Period of the cyclic executive.",
       [](Config& c, const auto& v) { c.cycle_period_us = ms_to_us(v[0]); },
       [](const Config& c) { return num(us_to_ms(c.cycle_period_us)); }},
      {"publish.status_period_ms", Kind::kInt, 50, 5000, "ms", "Period of FG_ProcessedAreaStatus.",
       [](Config& c, const auto& v) { c.status_period_us = ms_to_us(v[0]); },
       [](const Config& c) { return num(us_to_ms(c.status_period_us)); }},
      {"publish.diagnostics_period_ms", Kind::kInt, 100, 60000, "ms", "Period of FG_Diagnostics.",
       [](Config& c, const auto& v) { c.diagnostics_period_us = ms_to_us(v[0]); },
       [](const Config& c) { return num(us_to_ms(c.diagnostics_period_us)); }},
      {"publish.hints_period_ms", Kind::kInt, 50, 5000, "ms", "Period of FG_SectionHints.",
       [](Config& c, const auto& v) { c.summaries.hints_period_us = ms_to_us(v[0]); },
       [](const Config& c) { return num(us_to_ms(c.summaries.hints_period_us)); }},
      {"publish.pose_period_ms", Kind::kInt, 50, 5000, "ms", "Period of FG_MachinePose.",
       [](Config& c, const auto& v) { c.summaries.pose_period_us = ms_to_us(v[0]); },
       [](const Config& c) { return num(us_to_ms(c.summaries.pose_period_us)); }},
      {"publish.layer_stats_period_ms", Kind::kInt, 200, 60000, "ms",
       "Period of FG_LayerStats (one frame per grid layer).",
       [](Config& c, const auto& v) { c.summaries.layer_stats_period_us = ms_to_us(v[0]); },
       [](const Config& c) { return num(us_to_ms(c.summaries.layer_stats_period_us)); }},
      {"summaries.coverage_cells", Kind::kInt, 1, 16, "cells",
       "Coverage-map cells per side of one summary cell of the tile view (docs/summaries.md).",
       [](Config& c, const auto& v) { c.summaries.coverage_cells = to<int>(v[0]); },
       [](const Config& c) { return num(c.summaries.coverage_cells); }},
      {"summaries.tile_period_ms", Kind::kInt, 50, 10000, "ms",
       "At most one tile message per subscriber and period, outside full refreshes.",
       [](Config& c, const auto& v) { c.summaries.tile_period_us = ms_to_us(v[0]); },
       [](const Config& c) { return num(us_to_ms(c.summaries.tile_period_us)); }},
      {"summaries.subscription_timeout_ms", Kind::kInt, 1000, 600000, "ms",
       "A tile subscription lapses this long after its last subscribe / renew / request.",
       [](Config& c, const auto& v) { c.summaries.subscription_timeout_us = ms_to_us(v[0]); },
       [](const Config& c) { return num(us_to_ms(c.summaries.subscription_timeout_us)); }},
      {"summaries.bus_budget_percent", Kind::kFloat, 0.5, 50, "%",
       "Share of the ISOBUS all of fieldgridd's traffic stays within (tiles get what the periodic messages leave).",
       [](Config& c, const auto& v) { c.summaries.bus_budget_percent = v[0]; },
       [](const Config& c) { return num(c.summaries.bus_budget_percent); }},
      {"summaries.busy_bus_percent", Kind::kFloat, 10, 100, "%",
       "Above this measured bus load the tile budget shrinks linearly, to a tenth at 100 %.",
       [](Config& c, const auto& v) { c.summaries.busy_bus_percent = v[0]; },
       [](const Config& c) { return num(c.summaries.busy_bus_percent); }},
      {"summaries.bitrate", Kind::kInt, 10000, 1000000, "bit/s", "ISOBUS bitrate the load is measured against.",
       [](Config& c, const auto& v) { c.summaries.bitrate = to<std::int32_t>(v[0]); },
       [](const Config& c) { return num(c.summaries.bitrate); }},
      {"hints.latency_ms", Kind::kInt, 0, 10000, "ms",
       "Section switching latency: the hints look speed x latency ahead of the working line.",
       [](Config& c, const auto& v) { c.summaries.hint_latency_us = ms_to_us(v[0]); },
       [](const Config& c) { return num(us_to_ms(c.summaries.hint_latency_us)); }},
      {"hints.processed_fraction", Kind::kFloat, 0.05, 1, "",
       "A section is 'processed ahead' when at least this share of its width there is in the global map.",
       [](Config& c, const auto& v) { c.summaries.hint_processed_fraction = v[0]; },
       [](const Config& c) { return num(c.summaries.hint_processed_fraction); }},
      {"diagnostics.sensor_timeout_ms", Kind::kInt, 100, 60000, "ms",
       "DM1: an enabled LiDAR / camera / ultrasonic input silent this long is an active fault.",
       [](Config& c, const auto& v) { c.summaries.sensor_timeout_us = ms_to_us(v[0]); },
       [](const Config& c) { return num(us_to_ms(c.summaries.sensor_timeout_us)); }},
      {"ingest.gnss_source_address", Kind::kInt, -1, 253, "",
       "Node whose GNSS position (129025 / 129029) is used; -1 = learned (docs/reliability.md).",
       [](Config& c, const auto& v) { c.gnss_source = to<int>(v[0]); },
       [](const Config& c) { return num(c.gnss_source); }},
      {"ingest.speed_source_name", Kind::kString, 0, 0, "\"\" or a NAME in hex, e.g. \"0xA00086000C0001F0\"",
       "J1939 NAME of the node whose WBSD, GBSD and MSS are used, wherever it claims (wins over the address); \"\" = none.",
       nullptr,
       [](const Config& c) { return "\"" + c.speed_source_name_text + "\""; },
       [](Config& c, const std::string& v) { c.speed_source_name_text = v; }},
      {"ingest.heading_source_name", Kind::kString, 0, 0, "\"\" or a NAME in hex, e.g. \"0xA00086000C0001F0\"",
       "J1939 NAME of the node whose heading, rate of turn and attitude are used, wherever it claims (wins over the address); \"\" = none.",
       nullptr,
       [](const Config& c) { return "\"" + c.heading_source_name_text + "\""; },
       [](Config& c, const std::string& v) { c.heading_source_name_text = v; }},
      {"ingest.gnss_source_name", Kind::kString, 0, 0, "\"\" or a NAME in hex, e.g. \"0xA00086000C0001F0\"",
       "J1939 NAME of the node whose 129025 and 129029 are used, wherever it claims (wins over the address); \"\" = none.",
       nullptr,
       [](const Config& c) { return "\"" + c.gnss_source_name_text + "\""; },
       [](Config& c, const std::string& v) { c.gnss_source_name_text = v; }},
      {"ingest.implement_source_name", Kind::kString, 0, 0, "\"\" or a NAME in hex, e.g. \"0xA00086000C0001F0\"",
       "J1939 NAME of the node whose process data are used, wherever it claims (wins over the address); \"\" = none.",
       nullptr,
       [](const Config& c) { return "\"" + c.implement_source_name_text + "\""; },
       [](Config& c, const std::string& v) { c.implement_source_name_text = v; }},
      {"pose.speed_timeout_ms", Kind::kInt, 100, 10000, "ms",
       "Speed older than this invalidates the pose: mapping stops (fault counted).",
       [](Config& c, const auto& v) { c.pose.speed_timeout_us = ms_to_us(v[0]); },
       [](const Config& c) { return num(us_to_ms(c.pose.speed_timeout_us)); }},
      {"pose.heading_timeout_ms", Kind::kInt, 100, 10000, "ms",
       "Heading older than this invalidates the pose: mapping stops (fault counted).",
       [](Config& c, const auto& v) { c.pose.heading_timeout_us = ms_to_us(v[0]); },
       [](const Config& c) { return num(us_to_ms(c.pose.heading_timeout_us)); }},
      {"pose.yaw_rate_timeout_ms", Kind::kInt, 20, 5000, "ms",
       "A rate of turn (127251) older than this is not used for prediction.",
       [](Config& c, const auto& v) { c.pose.yaw_rate_timeout_us = ms_to_us(v[0]); },
       [](const Config& c) { return num(us_to_ms(c.pose.yaw_rate_timeout_us)); }},
      {"pose.attitude_timeout_ms", Kind::kInt, 20, 5000, "ms",
       "Pitch / roll (127257) older than this count as missing (flat, larger sigma).",
       [](Config& c, const auto& v) { c.pose.attitude_timeout_us = ms_to_us(v[0]); },
       [](const Config& c) { return num(us_to_ms(c.pose.attitude_timeout_us)); }},
      {"pose.max_speed_mps", Kind::kFloat, 0.5, 40, "m/s",
       "Faster speed readings are rejected (counted); also bounds one footprint sweep.",
       [](Config& c, const auto& v) { c.pose.max_speed_mps = v[0]; },
       [](const Config& c) { return num(c.pose.max_speed_mps); }},
      {"pose.speed_sigma_wheel_mps", Kind::kFloat, 0.001, 5, "m/s",
       "1-sigma of wheel-based speed (WBSD; slip).",
       [](Config& c, const auto& v) { c.pose.speed_sigma_wheel_mps = v[0]; },
       [](const Config& c) { return num(c.pose.speed_sigma_wheel_mps); }},
      {"pose.speed_sigma_ground_mps", Kind::kFloat, 0.001, 5, "m/s",
       "1-sigma of ground-based speed (GBSD, radar).",
       [](Config& c, const auto& v) { c.pose.speed_sigma_ground_mps = v[0]; },
       [](const Config& c) { return num(c.pose.speed_sigma_ground_mps); }},
      {"pose.heading_sigma_deg", Kind::kFloat, 0.01, 20, "deg", "1-sigma of true heading (127250).",
       [](Config& c, const auto& v) { c.pose.heading_sigma_rad = v[0] * kDegToRad; },
       [](const Config& c) { return num(c.pose.heading_sigma_rad / kDegToRad); }},
      {"pose.gnss_min_rank", Kind::kInt, 1, 5, "",
       "Worst fix that moves map->odom: 1 GNSS, 2 DGNSS, 3 precise, 4 RTK float, 5 RTK fixed.",
       [](Config& c, const auto& v) { c.pose.min_gnss_rank = to<int>(v[0]); },
       [](const Config& c) { return num(c.pose.min_gnss_rank); }},
      {"pose.gnss_sigma_rtk_fixed_m", Kind::kFloat, 0.001, 10, "m",
       "1-sigma of an RTK fixed position (others: float 0.3, precise 0.5, DGNSS 0.7, GNSS 2.5; "
       "x HDOP when > 1).",
       [](Config& c, const auto& v) { c.pose.gnss_sigma_rtk_fixed_m = v[0]; },
       [](const Config& c) { return num(c.pose.gnss_sigma_rtk_fixed_m); }},
      {"pose.antenna_x_m", Kind::kFloat, -20, 20, "m", "GNSS antenna ahead of the reference point.",
       [](Config& c, const auto& v) { c.pose.antenna_x_m = v[0]; },
       [](const Config& c) { return num(c.pose.antenna_x_m); }},
      {"pose.antenna_y_m", Kind::kFloat, -20, 20, "m", "GNSS antenna left of the reference point.",
       [](Config& c, const auto& v) { c.pose.antenna_y_m = v[0]; },
       [](const Config& c) { return num(c.pose.antenna_y_m); }},
      {"pose.origin_latitude_deg", Kind::kFloat, -90, 90, "deg",
       "Map origin (WGS84); with origin_longitude_deg. Unset: the first good fix.",
       [](Config& c, const auto& v) {
         c.pose.origin.latitude_deg = v[0];
         c.origin_latitude_set = true;
       },
       [](const Config& c) { return c.origin_latitude_set ? num(c.pose.origin.latitude_deg) : "unset"; }},
      {"pose.origin_longitude_deg", Kind::kFloat, -180, 180, "deg", "Map origin longitude.",
       [](Config& c, const auto& v) {
         c.pose.origin.longitude_deg = v[0];
         c.origin_longitude_set = true;
       },
       [](const Config& c) { return c.origin_longitude_set ? num(c.pose.origin.longitude_deg) : "unset"; }},
      {"pose.origin_height_m", Kind::kFloat, -1000, 10000, "m",
       "Map origin height above the WGS84 ellipsoid.",
       [](Config& c, const auto& v) { c.pose.origin.height_m = v[0]; },
       [](const Config& c) { return num(c.pose.origin.height_m); }},
      {"implement.section_widths_m", Kind::kFloatArray, 0.05, 50, "m",
       "Width of each section, section 1 (leftmost) first; 1..16 entries.",
       [](Config& c, const auto& v) {
         c.implement.section_count = static_cast<std::uint8_t>(v.size());
         c.implement.section_width_m.fill(0.0);
         for (std::size_t i = 0; i < v.size(); ++i) c.implement.section_width_m[i] = v[i];
       },
       [](const Config& c) {
         std::string s = "[";
         for (unsigned i = 0; i < c.implement.section_count; ++i) {
           s += (i ? ", " : "") + num(c.implement.section_width_m[i]);
         }
         return s + "]";
       }},
      {"implement.offset_longitudinal_m", Kind::kFloat, -50, 50, "m",
       "Working line ahead (+) or behind (-) the vehicle reference point.",
       [](Config& c, const auto& v) { c.implement.offset_longitudinal_m = v[0]; },
       [](const Config& c) { return num(c.implement.offset_longitudinal_m); }},
      {"implement.offset_lateral_m", Kind::kFloat, -50, 50, "m",
       "Implement centre left (+) or right (-) of the reference point.",
       [](Config& c, const auto& v) { c.implement.offset_lateral_m = v[0]; },
       [](const Config& c) { return num(c.implement.offset_lateral_m); }},
      {"implement.element_number", Kind::kInt, -1, 4095, "",
       "Process-data element number carrying the sections' DDI 161; -1 = any.",
       [](Config& c, const auto& v) { c.implement_element = to<int>(v[0]); },
       [](const Config& c) { return num(c.implement_element); }},
      {"implement.layer", Kind::kString, 0, 0, "a log_odds layer of grid.layers",
       "Log-odds grid layer the footprint ISM writes (must be in grid.layers).", nullptr,
       [](const Config& c) { return "\"" + c.implement_layer + "\""; },
       [](Config& c, const std::string& v) { c.implement_layer = v; }},
      {"implement.processed_probability", Kind::kFloat, 0.51, 0.999, "",
       "ISM probability of a swept cell in the local processed layer (Eq. 1 input).",
       [](Config& c, const auto& v) { c.implement.processed_probability = v[0]; },
       [](const Config& c) { return num(c.implement.processed_probability); }},
      {"implement.process_data_timeout_ms", Kind::kInt, 100, 60000, "ms",
       "Section states older than this count as off.",
       [](Config& c, const auto& v) { c.process_data_timeout_us = ms_to_us(v[0]); },
       [](const Config& c) { return num(us_to_ms(c.process_data_timeout_us)); }},
      {"grid.resolution_m", Kind::kFloat, 0.02, 2, "m",
       "Cell size of the rolling semantic grid (odom frame).",
       [](Config& c, const auto& v) { c.grid.resolution_m = v[0]; },
       [](const Config& c) { return num(c.grid.resolution_m); }},
      {"grid.size_cells", Kind::kInt, 16, grid::kMaxWindowSide, "cells",
       "Side of the square window; a power of two.",
       [](Config& c, const auto& v) { c.grid.side_cells = to<std::int32_t>(v[0]); },
       [](const Config& c) { return num(c.grid.side_cells); }},
      {"storage.enabled", Kind::kBool, 0, 1, "",
       "Persist the global processed-area map (snapshot + journal) and restore it at start.",
       [](Config& c, const auto& v) { c.storage_enabled = v[0] != 0.0; },
       [](const Config& c) { return std::string(c.storage_enabled ? "true" : "false"); }},
      {"storage.directory", Kind::kString, 0, 0, "a directory path",
       "State directory (created if missing); `--state-dir` overrides it.", nullptr,
       [](const Config& c) { return "\"" + c.storage_directory + "\""; },
       [](Config& c, const std::string& v) { c.storage_directory = v; }},
      {"storage.fsync_interval_ms", Kind::kInt, 50, 1000, "ms",
       "At most one journal fsync per interval: a power cut loses at most this much coverage "
       "(plus the writer's 50 ms poll).",
       [](Config& c, const auto& v) { c.storage_fsync_interval_us = ms_to_us(v[0]); },
       [](const Config& c) { return num(us_to_ms(c.storage_fsync_interval_us)); }},
      {"storage.snapshot_interval_s", Kind::kInt, 10, 86400, "s",
       "Full snapshot period (also when the journal passes 4 MiB); the journal restarts after it.",
       [](Config& c, const auto& v) { c.storage_snapshot_interval_us = ms_to_us(v[0] * 1000.0); },
       [](const Config& c) { return num(us_to_ms(c.storage_snapshot_interval_us) / 1000.0); }},
      {"lidar.enabled", Kind::kBool, 0, 1, "", "Map the downward LiDAR's scans from the sensor bus.",
       [](Config& c, const auto& v) { c.lidar.enabled = v[0] != 0.0; },
       [](const Config& c) { return std::string(c.lidar.enabled ? "true" : "false"); }},
      {"lidar.source_address", Kind::kInt, -1, 253, "", "Source of the scan frames; -1 = any.",
       [](Config& c, const auto& v) { c.lidar.source = to<int>(v[0]); },
       [](const Config& c) { return num(c.lidar.source); }},
      {"lidar.beam_count", Kind::kInt, 1, ism::kMaxLidarBeams, "", "Beams per scan.",
       [](Config& c, const auto& v) { c.lidar.geometry.beam_count = to<std::uint16_t>(v[0]); },
       [](const Config& c) { return num(c.lidar.geometry.beam_count); }},
      {"lidar.start_angle_deg", Kind::kFloat, -180, 180, "deg",
       "Angle gamma of beam 0 in the scan plane (counter-clockwise).",
       [](Config& c, const auto& v) { c.lidar.geometry.start_angle_rad = v[0] * kDegToRad; },
       [](const Config& c) { return num(c.lidar.geometry.start_angle_rad / kDegToRad); }},
      {"lidar.increment_deg", Kind::kFloat, 0.001, 5, "deg", "Angle between beams.",
       [](Config& c, const auto& v) { c.lidar.geometry.angle_increment_rad = v[0] * kDegToRad; },
       [](const Config& c) { return num(c.lidar.geometry.angle_increment_rad / kDegToRad); }},
      {"lidar.max_range_m", Kind::kFloat, 0.5, 65, "m", "Returns beyond are no-returns.",
       [](Config& c, const auto& v) { c.lidar.geometry.max_range_m = v[0]; },
       [](const Config& c) { return num(c.lidar.geometry.max_range_m); }},
      {"lidar.mount_x_m", Kind::kFloat, -20, 20, "m", "Sensor position in base_link (T of Eq. 3).",
       [](Config& c, const auto& v) { c.lidar.geometry.mount.x_m = v[0]; },
       [](const Config& c) { return num(c.lidar.geometry.mount.x_m); }},
      {"lidar.mount_y_m", Kind::kFloat, -20, 20, "m", "",
       [](Config& c, const auto& v) { c.lidar.geometry.mount.y_m = v[0]; },
       [](const Config& c) { return num(c.lidar.geometry.mount.y_m); }},
      {"lidar.mount_z_m", Kind::kFloat, -5, 10, "m", "",
       [](Config& c, const auto& v) { c.lidar.geometry.mount.z_m = v[0]; },
       [](const Config& c) { return num(c.lidar.geometry.mount.z_m); }},
      {"lidar.mount_roll_deg", Kind::kFloat, -180, 180, "deg", "Mount roll xi (URDF rpy).",
       [](Config& c, const auto& v) { c.lidar.geometry.mount.roll_rad = v[0] * kDegToRad; },
       [](const Config& c) { return num(c.lidar.geometry.mount.roll_rad / kDegToRad); }},
      {"lidar.mount_pitch_deg", Kind::kFloat, -90, 90, "deg",
       "Mount pitch phi, positive tilts the beams down.",
       [](Config& c, const auto& v) { c.lidar.geometry.mount.pitch_rad = v[0] * kDegToRad; },
       [](const Config& c) { return num(c.lidar.geometry.mount.pitch_rad / kDegToRad); }},
      {"lidar.mount_yaw_deg", Kind::kFloat, -180, 180, "deg", "",
       [](Config& c, const auto& v) { c.lidar.geometry.mount.yaw_rad = v[0] * kDegToRad; },
       [](const Config& c) { return num(c.lidar.geometry.mount.yaw_rad / kDegToRad); }},
      {"lidar.sigma_range_m", Kind::kFloat, 0, 1, "m", "Range noise sigma_s (Eq. 5).",
       [](Config& c, const auto& v) { c.lidar.geometry.noise.sigma_s_m = v[0]; },
       [](const Config& c) { return num(c.lidar.geometry.noise.sigma_s_m); }},
      {"lidar.sigma_pitch_deg", Kind::kFloat, 0, 10, "deg", "Mount pitch noise sigma_phi.",
       [](Config& c, const auto& v) { c.lidar.geometry.noise.sigma_phi_rad = v[0] * kDegToRad; },
       [](const Config& c) { return num(c.lidar.geometry.noise.sigma_phi_rad / kDegToRad); }},
      {"lidar.sigma_beam_deg", Kind::kFloat, 0, 10, "deg", "Beam angle noise sigma_gamma.",
       [](Config& c, const auto& v) { c.lidar.geometry.noise.sigma_gamma_rad = v[0] * kDegToRad; },
       [](const Config& c) { return num(c.lidar.geometry.noise.sigma_gamma_rad / kDegToRad); }},
      {"lidar.sigma_roll_deg", Kind::kFloat, 0, 10, "deg", "Mount roll noise sigma_xi.",
       [](Config& c, const auto& v) { c.lidar.geometry.noise.sigma_xi_rad = v[0] * kDegToRad; },
       [](const Config& c) { return num(c.lidar.geometry.noise.sigma_xi_rad / kDegToRad); }},
      {"lidar.sigma_translation_m", Kind::kFloat, 0, 1, "m", "Mount vibration sigma_x = sigma_y = sigma_z.",
       [](Config& c, const auto& v) {
         c.lidar.geometry.noise.sigma_x_m = c.lidar.geometry.noise.sigma_y_m =
             c.lidar.geometry.noise.sigma_z_m = v[0];
       },
       [](const Config& c) { return num(c.lidar.geometry.noise.sigma_x_m); }},
      {"lidar.mounting", Kind::kString, 0, 0, "\"downward\" or \"planar\"",
       "Downward-facing (Fig. 2: class per point, Eq. 3-6) or planar (free along each ray, "
       "occupied at the hit).",
       nullptr, [](const Config& c) { return "\"" + c.lidar.mounting + "\""; },
       [](Config& c, const std::string& v) { c.lidar.mounting = v; }},
      {"lidar.occupancy_layer", Kind::kString, 0, 0, "a layer of grid.layers",
       "Planar: the layer the ray model writes.", nullptr,
       [](const Config& c) { return "\"" + c.lidar.occupancy_layer + "\""; },
       [](Config& c, const std::string& v) { c.lidar.occupancy_layer = v; }},
      {"lidar.free_probability", Kind::kFloat, 0.01, 0.49, "",
       "Planar: ISM probability of the cells a ray passes.",
       [](Config& c, const auto& v) { c.lidar.free_probability = v[0]; },
       [](const Config& c) { return num(c.lidar.free_probability); }},
      {"lidar.hit_probability", Kind::kFloat, 0.51, 0.99, "",
       "Planar: ISM probability of the hit cell; at least as far from 0.5 as the free one.",
       [](Config& c, const auto& v) { c.lidar.hit_probability = v[0]; },
       [](const Config& c) { return num(c.lidar.hit_probability); }},
      {"lidar.no_return_clears", Kind::kBool, 0, 1, "",
       "Planar: a beam without a return clears its ray up to max_range_m.",
       [](Config& c, const auto& v) { c.lidar.no_return_clears = v[0] != 0.0; },
       [](const Config& c) { return std::string(c.lidar.no_return_clears ? "true" : "false"); }},
      {"lidar.model", Kind::kString, 0, 0, "\"full\" (Eq. 4-5), \"simplified\" (Eq. 6) or \"none\"",
       "Error propagation of the downward ISM; none maps each point into one cell (Fig. 3 right).",
       nullptr,
       [](const Config& c) { return "\"" + c.lidar.model + "\""; },
       [](Config& c, const std::string& v) { c.lidar.model = v; }},
      {"lidar.ground_layer", Kind::kString, 0, 0, "a layer of grid.layers or \"\"",
       "Layer of beams classed ground (class 1).", nullptr,
       [](const Config& c) { return "\"" + c.lidar.ground_layer + "\""; },
       [](Config& c, const std::string& v) { c.lidar.ground_layer = v; }},
      {"lidar.crop_layer", Kind::kString, 0, 0, "a layer of grid.layers or \"\"",
       "Layer of beams classed crop (class 2).", nullptr,
       [](const Config& c) { return "\"" + c.lidar.crop_layer + "\""; },
       [](Config& c, const std::string& v) { c.lidar.crop_layer = v; }},
      {"lidar.obstacle_layer", Kind::kString, 0, 0, "a layer of grid.layers or \"\"",
       "Layer of beams classed obstacle (class 3).", nullptr,
       [](const Config& c) { return "\"" + c.lidar.obstacle_layer + "\""; },
       [](Config& c, const std::string& v) { c.lidar.obstacle_layer = v; }},
      {"lidar.class_probability", Kind::kFloat, 0.51, 0.99, "",
       "Peak ISM probability of a beam's class at its point.",
       [](Config& c, const auto& v) { c.lidar.class_probability = v[0]; },
       [](const Config& c) { return num(c.lidar.class_probability); }},
      {"lidar.classify_by_height", Kind::kBool, 0, 1, "",
       "Beams sent without a class get one from the point's height above ground (ground / crop "
       "/ obstacle); else they are counted and skipped.",
       [](Config& c, const auto& v) { c.lidar.height.enabled = v[0] != 0.0; },
       [](const Config& c) { return std::string(c.lidar.height.enabled ? "true" : "false"); }},
      {"lidar.ground_z_m", Kind::kFloat, -5, 5, "m",
       "Ground height in the odom frame (base_link on flat ground: 0).",
       [](Config& c, const auto& v) { c.lidar.height.ground_z_m = v[0]; },
       [](const Config& c) { return num(c.lidar.height.ground_z_m); }},
      {"lidar.crop_min_height_m", Kind::kFloat, 0, 5, "m",
       "Points at least this high above ground are crop (with classify_by_height).",
       [](Config& c, const auto& v) { c.lidar.height.crop_min_m = v[0]; },
       [](const Config& c) { return num(c.lidar.height.crop_min_m); }},
      {"lidar.obstacle_min_height_m", Kind::kFloat, 0, 10, "m",
       "Points at least this high are obstacles; must exceed crop_min_height_m.",
       [](Config& c, const auto& v) { c.lidar.height.obstacle_min_m = v[0]; },
       [](const Config& c) { return num(c.lidar.height.obstacle_min_m); }},
      {"lidar.truncation_sigma", Kind::kFloat, 1, 5, "", "Splat radius in sigmas (Mahalanobis).",
       [](Config& c, const auto& v) { c.lidar.truncation_sigma = v[0]; },
       [](const Config& c) { return num(c.lidar.truncation_sigma); }},
      {"lidar.max_cells_per_splat", Kind::kInt, 1, 1024, "cells",
       "Cap on the cells one beam writes; beam_count x cap must fit one patch (65536).",
       [](Config& c, const auto& v) { c.lidar.max_cells_per_splat = to<std::uint16_t>(v[0]); },
       [](const Config& c) { return num(c.lidar.max_cells_per_splat); }},
      {"ultrasonic.enabled", Kind::kBool, 0, 1, "",
       "Map the ultrasonic / IR cone readings from the sensor bus ([[ultrasonic.sensors]]).",
       [](Config& c, const auto& v) { c.ultrasonic.enabled = v[0] != 0.0; },
       [](const Config& c) { return std::string(c.ultrasonic.enabled ? "true" : "false"); }},
      {"ultrasonic.source_address", Kind::kInt, -1, 253, "", "Source of the reading frames; -1 = any.",
       [](Config& c, const auto& v) { c.ultrasonic.source = to<int>(v[0]); },
       [](const Config& c) { return num(c.ultrasonic.source); }},
      {"ultrasonic.layer", Kind::kString, 0, 0, "a layer of grid.layers",
       "Layer the inverse particle filter writes.", nullptr,
       [](const Config& c) { return "\"" + c.ultrasonic.layer + "\""; },
       [](Config& c, const std::string& v) { c.ultrasonic.layer = v; }},
      {"ultrasonic.particles", Kind::kInt, 1, ism::kMaxParticles, "",
       "Particles drawn per reading (fixed cost per reading).",
       [](Config& c, const auto& v) { c.ultrasonic.ism.particles = to<std::uint32_t>(v[0]); },
       [](const Config& c) { return num(c.ultrasonic.ism.particles); }},
      {"ultrasonic.occupied_probability", Kind::kFloat, 0.51, 0.99, "",
       "ISM probability of a cell holding all particles of a reading.",
       [](Config& c, const auto& v) { c.ultrasonic.ism.p_occ = v[0]; },
       [](const Config& c) { return num(c.ultrasonic.ism.p_occ); }},
      {"ultrasonic.free_probability", Kind::kFloat, 0.01, 0.49, "",
       "ISM probability of the cone short of the echo.",
       [](Config& c, const auto& v) { c.ultrasonic.ism.p_free = v[0]; },
       [](const Config& c) { return num(c.ultrasonic.ism.p_free); }},
      {"ultrasonic.no_echo_clears", Kind::kBool, 0, 1, "",
       "A reading without an echo clears the cone up to the sensor's range.",
       [](Config& c, const auto& v) { c.ultrasonic.ism.no_echo_clears = v[0] != 0.0; },
       [](const Config& c) { return std::string(c.ultrasonic.ism.no_echo_clears ? "true" : "false"); }},
      {"camera.enabled", Kind::kBool, 0, 1, "", "Map the camera's label images (IPM, Eq. 7) from the sensor bus ([[camera.classes]]).",
       [](Config& c, const auto& v) { c.camera.enabled = v[0] != 0.0; },
       [](const Config& c) { return std::string(c.camera.enabled ? "true" : "false"); }},
      {"camera.source_address", Kind::kInt, -1, 253, "", "Source of the image / detection frames; -1 = any.",
       [](Config& c, const auto& v) { c.camera.source = to<int>(v[0]); },
       [](const Config& c) { return num(c.camera.source); }},
      {"camera.fx_px", Kind::kFloat, 1, 10000, "px", "Focal length x in label-image pixels.",
       [](Config& c, const auto& v) { c.camera.geometry.intrinsics.fx_px = v[0]; },
       [](const Config& c) { return num(c.camera.geometry.intrinsics.fx_px); }},
      {"camera.fy_px", Kind::kFloat, 1, 10000, "px", "Focal length y.",
       [](Config& c, const auto& v) { c.camera.geometry.intrinsics.fy_px = v[0]; },
       [](const Config& c) { return num(c.camera.geometry.intrinsics.fy_px); }},
      {"camera.cx_px", Kind::kFloat, -1000, 1000, "px", "Principal point x (pixel centres at integers).",
       [](Config& c, const auto& v) { c.camera.geometry.intrinsics.cx_px = v[0]; },
       [](const Config& c) { return num(c.camera.geometry.intrinsics.cx_px); }},
      {"camera.cy_px", Kind::kFloat, -1000, 1000, "px", "Principal point y.",
       [](Config& c, const auto& v) { c.camera.geometry.intrinsics.cy_px = v[0]; },
       [](const Config& c) { return num(c.camera.geometry.intrinsics.cy_px); }},
      {"camera.width_px", Kind::kInt, 1, ism::kMaxLabelWidth, "px", "Label image width.",
       [](Config& c, const auto& v) { c.camera.geometry.intrinsics.width = to<std::uint16_t>(v[0]); },
       [](const Config& c) { return num(c.camera.geometry.intrinsics.width); }},
      {"camera.height_px", Kind::kInt, 1, ism::kMaxLabelHeight, "px", "Label image height.",
       [](Config& c, const auto& v) { c.camera.geometry.intrinsics.height = to<std::uint16_t>(v[0]); },
       [](const Config& c) { return num(c.camera.geometry.intrinsics.height); }},
      {"camera.mount_x_m", Kind::kFloat, -20, 20, "m", "Camera position in base_link.",
       [](Config& c, const auto& v) { c.camera.geometry.mount.x_m = v[0]; },
       [](const Config& c) { return num(c.camera.geometry.mount.x_m); }},
      {"camera.mount_y_m", Kind::kFloat, -20, 20, "m", "",
       [](Config& c, const auto& v) { c.camera.geometry.mount.y_m = v[0]; },
       [](const Config& c) { return num(c.camera.geometry.mount.y_m); }},
      {"camera.mount_z_m", Kind::kFloat, 0.1, 10, "m", "",
       [](Config& c, const auto& v) { c.camera.geometry.mount.z_m = v[0]; },
       [](const Config& c) { return num(c.camera.geometry.mount.z_m); }},
      {"camera.mount_roll_deg", Kind::kFloat, -180, 180, "deg", "Camera attitude (URDF rpy; x along the optical axis).",
       [](Config& c, const auto& v) { c.camera.geometry.mount.roll_rad = v[0] * kDegToRad; },
       [](const Config& c) { return num(c.camera.geometry.mount.roll_rad / kDegToRad); }},
      {"camera.mount_pitch_deg", Kind::kFloat, -90, 90, "deg", "Positive tilts the optical axis down.",
       [](Config& c, const auto& v) { c.camera.geometry.mount.pitch_rad = v[0] * kDegToRad; },
       [](const Config& c) { return num(c.camera.geometry.mount.pitch_rad / kDegToRad); }},
      {"camera.mount_yaw_deg", Kind::kFloat, -180, 180, "deg", "",
       [](Config& c, const auto& v) { c.camera.geometry.mount.yaw_rad = v[0] * kDegToRad; },
       [](const Config& c) { return num(c.camera.geometry.mount.yaw_rad / kDegToRad); }},
      {"camera.plane", Kind::kString, 0, 0, "\"static\" or \"dynamic\"", "Flat plane fixed in base_link (start-up cell->pixel table) or levelled per frame by the pose's roll and pitch.", nullptr,
       [](const Config& c) { return "\"" + c.camera.plane + "\""; },
       [](Config& c, const std::string& v) { c.camera.plane = v; }},
      {"camera.max_range_m", Kind::kFloat, 1, 100, "m", "Mapped footprint (IPM and detections): horizontal distance from the camera's nadir.",
       [](Config& c, const auto& v) { c.camera.max_range_m = v[0]; },
       [](const Config& c) { return num(c.camera.max_range_m); }},
      {"camera.free_probability", Kind::kFloat, 0.01, 0.49, "", "IPM: visible cells without the class.",
       [](Config& c, const auto& v) { c.camera.free_probability = v[0]; },
       [](const Config& c) { return num(c.camera.free_probability); }},
      {"camera.cut_off", Kind::kBool, 0, 1, "", "IPM: cells behind an elevated class along an image column stay unknown (Fig. 6).",
       [](Config& c, const auto& v) { c.camera.cut_off = v[0] != 0.0; },
       [](const Config& c) { return std::string(c.camera.cut_off ? "true" : "false"); }},
      {"camera.cut_off_spread_px", Kind::kInt, 0, 16, "px",
       "IPM cut-off: a column's foot is the nearest foot within this many columns (perspective "
       "leans an upright object's edges).",
       [](Config& c, const auto& v) { c.camera.cut_off_spread_px = to<int>(v[0]); },
       [](const Config& c) { return num(c.camera.cut_off_spread_px); }},
      {"camera.detections", Kind::kBool, 0, 1, "", "Map detection lists as Gaussian blobs (Fig. 7) into their classes' layers.",
       [](Config& c, const auto& v) { c.camera.detections = v[0] != 0.0; },
       [](const Config& c) { return std::string(c.camera.detections ? "true" : "false"); }},
      {"camera.detection_sigma_range_m", Kind::kFloat, 0, 10, "m", "Blob range 1-sigma: a + b r, the constant a.",
       [](Config& c, const auto& v) { c.camera.noise.sigma_r_m = v[0]; },
       [](const Config& c) { return num(c.camera.noise.sigma_r_m); }},
      {"camera.detection_sigma_range_per_m", Kind::kFloat, 0, 1, "", "... and b.",
       [](Config& c, const auto& v) { c.camera.noise.sigma_r_per_m = v[0]; },
       [](const Config& c) { return num(c.camera.noise.sigma_r_per_m); }},
      {"camera.detection_sigma_angle_deg", Kind::kFloat, 0, 30, "deg", "Blob bearing 1-sigma: c + d |angle|, the constant c.",
       [](Config& c, const auto& v) { c.camera.noise.sigma_angle_rad = v[0] * kDegToRad; },
       [](const Config& c) { return num(c.camera.noise.sigma_angle_rad / kDegToRad); }},
      {"camera.detection_sigma_angle_per_rad", Kind::kFloat, 0, 1, "", "... and d.",
       [](Config& c, const auto& v) { c.camera.noise.sigma_angle_per_rad = v[0]; },
       [](const Config& c) { return num(c.camera.noise.sigma_angle_per_rad); }},
      {"camera.use_distance", Kind::kBool, 0, 1, "", "Place a detection at its sent distance along the box centre's ray (else by IPM of the box bottom).",
       [](Config& c, const auto& v) { c.camera.use_distance = v[0] != 0.0; },
       [](const Config& c) { return std::string(c.camera.use_distance ? "true" : "false"); }},
      {"camera.min_confidence", Kind::kFloat, 0, 0.99, "", "Detections below are ignored.",
       [](Config& c, const auto& v) { c.camera.min_confidence = v[0]; },
       [](const Config& c) { return num(c.camera.min_confidence); }},
      {"camera.contradicting", Kind::kBool, 0, 1, "", "Contradicting IPM: ground and crop plane ISMs combined by Dempster's rule (Eq. 8, Fig. 9).",
       [](Config& c, const auto& v) { c.camera.contradicting = v[0] != 0.0; },
       [](const Config& c) { return std::string(c.camera.contradicting ? "true" : "false"); }},
      {"camera.crop_height_m", Kind::kFloat, 0.05, 5, "m", "Crop plane height.",
       [](Config& c, const auto& v) { c.camera.crop_height_m = v[0]; },
       [](const Config& c) { return num(c.camera.crop_height_m); }},
      {"camera.sigma_crop_m", Kind::kFloat, 0.001, 2, "m", "Crop plane height 1-sigma (canopy spread) of Eq. 8.",
       [](Config& c, const auto& v) { c.camera.sigma_crop_m = v[0]; },
       [](const Config& c) { return num(c.camera.sigma_crop_m); }},
      {"camera.sigma_ground_m", Kind::kFloat, 0.001, 2, "m", "Ground plane height 1-sigma (unevenness).",
       [](Config& c, const auto& v) { c.camera.sigma_ground_m = v[0]; },
       [](const Config& c) { return num(c.camera.sigma_ground_m); }},
      {"camera.evidence_layer", Kind::kString, 0, 0, "an evidence layer of grid.layers", "Contradicting IPM: the combined masses.", nullptr,
       [](const Config& c) { return "\"" + c.camera.evidence_layer + "\""; },
       [](Config& c, const std::string& v) { c.camera.evidence_layer = v; }},
      {"camera.conflict_layer", Kind::kString, 0, 0, "a layer of grid.layers or \"\"", "Contradicting IPM: the conflict K of the two planes.", nullptr,
       [](const Config& c) { return "\"" + c.camera.conflict_layer + "\""; },
       [](Config& c, const std::string& v) { c.camera.conflict_layer = v; }},
      {"global_map.resolution_m", Kind::kFloat, 0.05, 5, "m",
       "Cell size of the global processed-area map.",
       [](Config& c, const auto& v) { c.global_map.resolution_m = v[0]; },
       [](const Config& c) { return num(c.global_map.resolution_m); }},
      {"global_map.width_cells", Kind::kInt, 16, 65536, "cells",
       "East-west cells; width x height <= 16777216 (the compile-time capacity).",
       [](Config& c, const auto& v) { c.global_map.width_cells = to<std::int32_t>(v[0]); },
       [](const Config& c) { return num(c.global_map.width_cells); }},
      {"global_map.height_cells", Kind::kInt, 16, 65536, "cells",
       "North-south cells; width x height <= 16777216.",
       [](Config& c, const auto& v) { c.global_map.height_cells = to<std::int32_t>(v[0]); },
       [](const Config& c) { return num(c.global_map.height_cells); }},
      {"global_map.frame", Kind::kString, 0, 0, "\"map\" or \"odom\"",
       "Frame of the global map: \"map\" = ENU at the GNSS datum, drawn only while GNSS anchors "
       "map->odom (steps before the anchor, or after a pose gap, are held and re-projected); "
       "\"odom\" = a machine without GNSS: this run's odom frame, not persistable "
       "(docs/reliability.md).",
       nullptr,
       [](const Config& c) { return std::string(c.global_map_odom ? "\"odom\"" : "\"map\""); },
       [](Config& c, const std::string& v) {
         c.global_map_frame_text = v;
         c.global_map_odom = v == "odom";
       }},
      {"global_map.confirm_timeout_ms", Kind::kInt, 200, 60000, "ms",
       "A held step of an anchored epoch waits at most this long for a GNSS fix before it is drawn "
       "with the latest map->odom (dead reckoning through a GNSS outage).",
       [](Config& c, const auto& v) { c.confirm_timeout_us = ms_to_us(v[0]); },
       [](const Config& c) { return num(us_to_ms(c.confirm_timeout_us)); }},
      {"gpio.enabled", Kind::kBool, 0, 1, "",
       "Drive the implement work switch, status LED and watchdog lines through libgpiod (docs/gpio.md).",
       [](Config& c, const auto& v) { c.gpio.enabled = v[0] != 0.0; },
       [](const Config& c) { return std::string(c.gpio.enabled ? "true" : "false"); }},
      {"gpio.chip", Kind::kString, 0, 0, "a chip name, path, number or label",
       "GPIO chip of the lines, e.g. \"gpiochip0\" or its label; a missing chip is a start-up error.",
       nullptr, [](const Config& c) { return "\"" + c.gpio.chip + "\""; },
       [](Config& c, const std::string& v) { c.gpio.chip = v; }},
      {"gpio.work_switch_line", Kind::kString, 0, 0, "a line name, or an offset such as \"3\"",
       "Implement work switch input: sections map only while it reads lowered (and process data says so).",
       nullptr, [](const Config& c) { return "\"" + c.gpio.work_switch_line + "\""; },
       [](Config& c, const std::string& v) { c.gpio.work_switch_line = v; }},
      {"gpio.work_switch_active_low", Kind::kBool, 0, 1, "",
       "The switch reads lowered at a low level (a switch to ground with a pull-up).",
       [](Config& c, const auto& v) { c.gpio.work_switch_active_low = v[0] != 0.0; },
       [](const Config& c) { return std::string(c.gpio.work_switch_active_low ? "true" : "false"); }},
      {"gpio.debounce_ms", Kind::kInt, 0, 1000, "ms",
       "The work switch changes state after its readings agreed this long.",
       [](Config& c, const auto& v) { c.gpio.debounce_us = ms_to_us(v[0]); },
       [](const Config& c) { return num(us_to_ms(c.gpio.debounce_us)); }},
      {"gpio.led_line", Kind::kString, 0, 0, "a line name or offset",
       "Status LED output (active high): blink patterns for claiming, ready, mapping, fault.",
       nullptr, [](const Config& c) { return "\"" + c.gpio.led_line + "\""; },
       [](Config& c, const std::string& v) { c.gpio.led_line = v; }},
      {"gpio.watchdog_line", Kind::kString, 0, 0, "a line name or offset, or \"\"",
       "External watchdog output, toggled every cycle; \"\" = none.",
       nullptr, [](const Config& c) { return "\"" + c.gpio.watchdog_line + "\""; },
       [](Config& c, const std::string& v) { c.gpio.watchdog_line = v; }},
  };
  return fields;
}

const char* kind_name(Kind k) {
  switch (k) {
    case Kind::kInt: return "integer";
    case Kind::kFloat: return "float";
    case Kind::kBool: return "bool";
    case Kind::kFloatArray: return "array of float";
    case Kind::kString: return "string";
  }
  return "?";
}

std::string range_text(const Field& f) {
  if (f.kind == Kind::kBool) return "true or false";
  if (f.kind == Kind::kString) return f.unit;  // string fields say what they name there
  return num(f.min) + " .. " + num(f.max) + (f.unit[0] ? std::string(" ") + f.unit : "");
}

void collect_keys(const toml::table& t, const std::string& prefix, std::vector<std::string>& out) {
  for (const auto& [k, node] : t) {
    const std::string key = prefix.empty() ? std::string(k.str()) : prefix + "." + std::string(k.str());
    if (const toml::table* sub = node.as_table()) {
      collect_keys(*sub, key, out);
    } else {
      out.push_back(key);
    }
  }
}

bool read_number(const toml::node& n, Kind kind, double& out) {
  if (kind == Kind::kInt) {
    if (const auto v = n.value_exact<std::int64_t>()) {
      out = static_cast<double>(*v);
      return true;
    }
    return false;
  }
  if (const auto v = n.value<double>()) {  // integers are accepted where floats are
    out = *v;
    return true;
  }
  return false;
}

std::string show_node(const toml::node& n) {
  if (const auto f = n.value_exact<double>()) return num(*f);  // shortest, not 17 digits
  std::ostringstream s;
  n.visit([&s](const auto& v) { s << v; });
  return s.str();
}

/// A number of an array-of-tables entry (`key` = "table[k].name"): false and an error naming
/// the key, the value and the range when it is not a number in [lo, hi].
bool read_table_number(const std::string& key, const toml::node& value, Kind kind, double lo,
                       double hi, double& out, std::vector<std::string>& errors) {
  if (read_number(value, kind, out) && out >= lo && out <= hi) return true;
  errors.push_back(key + " = " + show_node(value) + ": allowed " + num(lo) + " .. " + num(hi));
  return false;
}

void check_cross_field(Config& c, std::vector<std::string>& errors) {
  std::string grid_error;
  if (!grid::validate(c.grid, grid_error)) errors.push_back(grid_error);
  const int layer = layer_named(c, c.implement_layer);
  if (layer < 0 || c.grid.layers[static_cast<std::size_t>(layer)].kind != grid::LayerKind::kLogOdds) {
    errors.push_back("implement.layer = \"" + c.implement_layer +
                     "\": must name a log_odds layer of grid.layers");
  } else {
    // A swept cell must read as processed, and its value must lie inside the layer's clamps.
    const grid::LayerSpec& ls = c.grid.layers[static_cast<std::size_t>(layer)];
    const double p = c.implement.processed_probability;
    if (p < ls.occupied_p || p > ls.clamp_max_p) {
      errors.push_back("implement.processed_probability = " + num(p) + ": allowed " +
                       num(ls.occupied_p) + " .. " + num(ls.clamp_max_p) +
                       " (the occupied_probability .. clamp_max_probability of layer \"" +
                       ls.name + "\")");
    }
  }
  const double periodic_percent = 100.0 * periodic_bits_per_s(c) / c.summaries.bitrate;
  if (periodic_percent >= c.summaries.bus_budget_percent) {
    errors.push_back("summaries.bus_budget_percent = " + num(c.summaries.bus_budget_percent) +
                     ": the periodic messages alone (heartbeat and the publish.* periods) need " +
                     num(std::ceil(periodic_percent * 10.0) / 10.0) +
                     " % of the bus; allowed: more than that, or longer publish.* periods");
  }
  for (auto [key, text, name] : {std::make_tuple("speed", &c.speed_source_name_text, &c.speed_source_name),
                                 std::make_tuple("heading", &c.heading_source_name_text, &c.heading_source_name),
                                 std::make_tuple("gnss", &c.gnss_source_name_text, &c.gnss_source_name),
                                 std::make_tuple("implement", &c.implement_source_name_text,
                                                 &c.implement_source_name)}) {
    *name = 0;
    if (text->empty()) continue;
    const bool hex = text->size() > 2 && text->size() <= 18 && (*text)[0] == '0' &&
                     ((*text)[1] == 'x' || (*text)[1] == 'X') &&
                     text->find_first_not_of("0123456789abcdefABCDEF", 2) == std::string::npos;
    if (hex) *name = std::stoull(text->substr(2), nullptr, 16);
    if (*name == 0) {
      errors.push_back(std::string("ingest.") + key + "_source_name = \"" + *text +
                       "\": allowed \"\" or a non-zero 64-bit NAME in hex (\"0x\" and 1 .. 16 digits)");
    }
  }
  if (c.global_map_frame_text != "map" && c.global_map_frame_text != "odom") {
    errors.push_back("global_map.frame = \"" + c.global_map_frame_text +
                     "\": allowed \"map\" or \"odom\"");
  } else if (c.global_map_odom && c.storage_enabled) {
    errors.push_back("global_map.frame = \"odom\" with storage.enabled = true: an odom map "
                     "cannot be restored (every run starts a new odom frame); set "
                     "storage.enabled = false, or use \"map\" with GNSS");
  }
  const auto cells = static_cast<std::int64_t>(c.global_map.width_cells) * c.global_map.height_cells;
  if (cells > grid::CoverageMap::kMaxCells) {
    errors.push_back("global_map.width_cells x global_map.height_cells = " + num(static_cast<double>(cells)) +
                     ": exceeds the capacity of " + num(grid::CoverageMap::kMaxCells) + " cells");
  }
  // The footprint ISM bounds its cost per section; a config must not be able to exceed it.
  const double finest = std::min(c.grid.resolution_m, c.global_map.resolution_m);
  const double step_m = c.pose.max_speed_mps * kLongestSweepS;
  for (unsigned s = 0; s < c.implement.section_count; ++s) {
    const double w = c.implement.section_width_m[s];
    const double cells_per_step = (w + 2 * finest) * (step_m + 2 * finest) / (finest * finest);
    if (cells_per_step > static_cast<double>(ism::ImplementFootprint::kMaxCellsPerSection)) {
      errors.push_back("implement.section_widths_m[" + num(s) + "] = " + num(w) +
                       ": with pose.max_speed_mps = " + num(c.pose.max_speed_mps) + " and a " + num(finest) +
                       " m cell one sweep could touch " + num(std::ceil(cells_per_step)) +
                       " cells, over the per-section bound of " +
                       num(ism::ImplementFootprint::kMaxCellsPerSection));
      break;
    }
  }
  if (c.camera.enabled) {
    std::string why;
    ism::IpmConfig ic;
    ism::BboxConfig bc;
    ism::ContradictingConfig cc;
    if (!camera_ipm_config(c, ic, why)) errors.push_back(why);
    else if (c.camera.detections && !camera_bbox_config(c, bc, why)) errors.push_back(why);
    else if (c.camera.contradicting && !camera_contradicting_config(c, cc, why)) errors.push_back(why);
  }
  if (c.ultrasonic.enabled) {
    ism::UltrasonicConfig uc;
    std::string why;
    if (!ultrasonic_ism_config(c, uc, why)) errors.push_back(why);
  }
  gpio::validate(c.gpio, errors);
  if (c.origin_latitude_set != c.origin_longitude_set) {
    errors.push_back(std::string("pose.origin_") + (c.origin_latitude_set ? "longitude" : "latitude") +
                     "_deg: missing; a fixed map origin needs both pose.origin_latitude_deg and "
                     "pose.origin_longitude_deg");
  }
  if (c.lidar.enabled) {
    std::string why;
    if (c.lidar.mounting == "downward") {
      ism::DownwardConfig dc;
      if (!lidar_ism_config(c, dc, why)) errors.push_back(why);
    } else if (c.lidar.mounting == "planar") {
      ism::PlanarConfig pc;
      if (!planar_ism_config(c, pc, why)) errors.push_back(why);
    } else {
      errors.push_back("lidar.mounting = \"" + c.lidar.mounting +
                       "\": allowed \"downward\" or \"planar\"");
    }
  }
  // All sections of one sweep form one patch of the local layer.
  double total_m = 0.0;
  for (unsigned s = 0; s < c.implement.section_count; ++s) total_m += c.implement.section_width_m[s];
  const double res = c.grid.resolution_m;
  const double patch_cells = (total_m + 2 * res) * (step_m + 2 * res) / (res * res);
  if (patch_cells > static_cast<double>(grid::IsmPatch::kMaxCells)) {
    errors.push_back("implement.section_widths_m: a " + num(total_m) + " m implement with pose.max_speed_mps = " +
                     num(c.pose.max_speed_mps) + " could sweep " + num(std::ceil(patch_cells)) +
                     " cells of grid.resolution_m = " + num(res) + " in one cycle, over the patch capacity of " +
                     num(grid::IsmPatch::kMaxCells));
  }
}

/// Keys of one [[ultrasonic.sensors]] table (the n-th table is sensor index n on the bus).
struct SensorField {
  const char* key;
  double min, max;
  double scale;  ///< config unit -> SI (degrees -> radians)
  double ism::RangeSensorModel::*member;
  double ism::RangeSensorMount::*mount;
  const char* doc;
};
const SensorField kSensorFields[] = {
    {"mount_x_m", -20, 20, 1.0, nullptr, &ism::RangeSensorMount::x_m, "sensor ahead of the reference point"},
    {"mount_y_m", -20, 20, 1.0, nullptr, &ism::RangeSensorMount::y_m, "sensor left of the reference point"},
    {"mount_yaw_deg", -180, 180, kDegToRad, nullptr, &ism::RangeSensorMount::yaw_rad,
     "cone axis, counter-clockwise from forward"},
    {"half_angle_deg", 1, 80, kDegToRad, &ism::RangeSensorModel::half_angle_rad, nullptr,
     "half the beam width: the echo may come from anywhere inside"},
    {"min_range_m", 0, 10, 1.0, &ism::RangeSensorModel::min_range_m, nullptr,
     "blind zone: never freed, shorter echoes dropped"},
    {"max_range_m", 0.1, 20, 1.0, &ism::RangeSensorModel::max_range_m, nullptr, "longest echo"},
    {"sigma_range_m", 0, 1, 1.0, &ism::RangeSensorModel::sigma_range_abs_m, nullptr,
     "range 1-sigma, constant part"},
    {"sigma_range_relative", 0, 0.5, 1.0, &ism::RangeSensorModel::sigma_range_rel, nullptr,
     "range 1-sigma, part proportional to the range"},
    {"bearing_sigma_deg", 0.1, 80, kDegToRad, &ism::RangeSensorModel::bearing_sigma_rad, nullptr,
     "with bearing = \"gaussian\": spread about the axis"},
};

void parse_range_sensors(const toml::node& node, ism::UltrasonicConfig& cfg,
                         std::vector<std::string>& errors) {
  const toml::array* arr = node.as_array();
  if (arr == nullptr || arr->empty() || arr->size() > static_cast<std::size_t>(ism::kMaxRangeSensors)) {
    errors.push_back("ultrasonic.sensors: must be 1 .. " + num(ism::kMaxRangeSensors) +
                     " [[ultrasonic.sensors]] tables");
    return;
  }
  cfg.sensor_count = 0;
  for (std::size_t k = 0; k < arr->size(); ++k) {
    const std::string where = "ultrasonic.sensors[" + num(static_cast<double>(k)) + "]";
    const toml::table* t = (*arr)[k].as_table();
    if (t == nullptr) {
      errors.push_back(where + ": must be a table ([[ultrasonic.sensors]])");
      continue;
    }
    ism::RangeSensorModel m;
    for (const auto& [key, value] : *t) {
      const std::string name(key.str());
      if (name == "bearing") {
        const auto v = value.value_exact<std::string>();
        if (v && *v == "uniform") m.bearing = ism::BearingModel::kUniform;
        else if (v && *v == "gaussian") m.bearing = ism::BearingModel::kGaussian;
        else errors.push_back(where + ".bearing = " + show_node(value) + ": allowed \"uniform\" or \"gaussian\"");
        continue;
      }
      const SensorField* field = nullptr;
      for (const SensorField& sf : kSensorFields) field = name == sf.key ? &sf : field;
      if (field == nullptr) {
        errors.push_back(where + "." + name + ": unknown key (see docs/configuration.md)");
        continue;
      }
      double v = 0;
      if (!read_table_number(where + "." + name, value, Kind::kFloat, field->min, field->max, v,
                             errors)) {
        continue;
      }
      if (field->member != nullptr) m.*(field->member) = v * field->scale;
      else m.mount.*(field->mount) = v * field->scale;
    }
    cfg.sensors[static_cast<std::size_t>(cfg.sensor_count++)] = m;
  }
}

void parse_camera_classes(const toml::node& node, std::vector<CameraClassSettings>& out,
                          std::vector<std::string>& errors) {
  const toml::array* arr = node.as_array();
  if (arr == nullptr || arr->empty() || arr->size() > static_cast<std::size_t>(ism::kMaxCameraClasses)) {
    errors.push_back("camera.classes: must be 1 .. " + num(ism::kMaxCameraClasses) +
                     " [[camera.classes]] tables");
    return;
  }
  out.clear();
  for (std::size_t k = 0; k < arr->size(); ++k) {
    const std::string where = "camera.classes[" + num(static_cast<double>(k)) + "]";
    const toml::table* t = (*arr)[k].as_table();
    if (t == nullptr) {
      errors.push_back(where + ": must be a table ([[camera.classes]])");
      continue;
    }
    CameraClassSettings cls;
    for (const auto& [key, value] : *t) {
      const std::string name(key.str());
      double v = 0;
      if (name == "id") {
        if (read_table_number(where + ".id", value, Kind::kInt, 1, 254, v, errors)) {
          cls.id = static_cast<int>(v);
        }
      } else if (name == "probability") {
        if (read_table_number(where + ".probability", value, Kind::kFloat, 0.51, 0.99, v, errors)) {
          cls.probability = v;
        }
      } else if (name == "elevated") {
        if (const auto b = value.value_exact<bool>()) cls.elevated = *b;
        else errors.push_back(where + ".elevated = " + show_node(value) + ": expected true or false");
      } else if (name == "layer" || name == "surface") {
        const auto sv = value.value_exact<std::string>();
        if (!sv) {
          errors.push_back(where + "." + name + " = " + show_node(value) + ": expected a string");
        } else if (name == "layer") {
          cls.layer = *sv;
        } else if (*sv == "crop" || *sv == "ground" || sv->empty()) {
          cls.surface = *sv;
        } else {
          errors.push_back(where + ".surface = " + show_node(value) +
                           ": allowed \"crop\", \"ground\" or \"\"");
        }
      } else {
        errors.push_back(where + "." + name + ": unknown key (see docs/configuration.md)");
      }
    }
    if (cls.id == 0) errors.push_back(where + ": needs an id");
    out.push_back(cls);
  }
}

/// Keys of one [[grid.layers]] table.
struct LayerField {
  const char* key;
  double min, max;
  double grid::LayerSpec::*member;
  const char* doc;
};
const LayerField kLayerFields[] = {
    {"clamp_min_probability", 0.001, 0.499, &grid::LayerSpec::clamp_min_p,
     "log_odds: lower clamp (OctoMap-like) so the cell stays updatable"},
    {"clamp_max_probability", 0.501, 0.999, &grid::LayerSpec::clamp_max_p, "log_odds: upper clamp"},
    {"occupied_probability", 0.501, 0.999, &grid::LayerSpec::occupied_p,
     "at or above: occupied (state, tile view, layer area)"},
    {"free_probability", 0.001, 0.499, &grid::LayerSpec::free_p, "at or below: free"},
    {"conflict_threshold", 0.01, 1.0, &grid::LayerSpec::conflict,
     "evidence: recent Dempster conflict (average of the last ~8 combinations) at or above: conflict"},
};

void parse_layers(const toml::node& node, grid::GridSpec& spec, std::vector<std::string>& errors) {
  const toml::array* arr = node.as_array();
  if (arr == nullptr || arr->empty() || arr->size() > static_cast<std::size_t>(grid::kMaxLayers)) {
    errors.push_back("grid.layers: must be 1 .. " + num(grid::kMaxLayers) + " [[grid.layers]] tables");
    return;
  }
  spec.layer_count = 0;
  for (std::size_t k = 0; k < arr->size(); ++k) {
    const std::string where = "grid.layers[" + num(static_cast<double>(k)) + "]";
    const toml::table* t = (*arr)[k].as_table();
    if (t == nullptr) {
      errors.push_back(where + ": must be a table ([[grid.layers]])");
      continue;
    }
    grid::LayerSpec ls;
    for (const auto& [key, value] : *t) {
      const std::string name(key.str());
      if (name == "name") {
        if (const auto v = value.value_exact<std::string>()) ls.name = *v;
        else errors.push_back(where + ".name = " + show_node(value) + ": expected a string");
        continue;
      }
      if (name == "kind") {
        const auto v = value.value_exact<std::string>();
        if (v && *v == "log_odds") ls.kind = grid::LayerKind::kLogOdds;
        else if (v && *v == "evidence") ls.kind = grid::LayerKind::kEvidence;
        else errors.push_back(where + ".kind = " + show_node(value) + ": allowed \"log_odds\" or \"evidence\"");
        continue;
      }
      const LayerField* field = nullptr;
      for (const LayerField& lf : kLayerFields) field = name == lf.key ? &lf : field;
      if (field == nullptr) {
        errors.push_back(where + "." + name + ": unknown key (see docs/configuration.md)");
        continue;
      }
      double v = 0;
      if (!read_table_number(where + "." + name, value, Kind::kFloat, field->min, field->max, v,
                             errors)) {
        continue;
      }
      ls.*(field->member) = v;
    }
    if (ls.name.empty()) errors.push_back(where + ": needs a name");
    if (spec.layer_count < grid::kMaxLayers) spec.layers[static_cast<std::size_t>(spec.layer_count++)] = ls;
  }
}

}  // namespace

Config default_config() {
  Config c;
  c.name.identity_number = 1;
  c.name.manufacturer_code = 1407;
  c.name.function = 130;
  c.name.industry_group = 2;
  c.name.arbitrary_address_capable = true;
  c.implement.section_count = 8;
  for (unsigned i = 0; i < 8; ++i) c.implement.section_width_m[i] = 1.5;
  c.grid.layer_count = 1;
  c.grid.layers[0].name = "processed";
  return c;
}

bool parse_config(const std::string& toml_text, const std::string& source_name, Config& out,
                  std::vector<std::string>& errors) {
  const std::size_t errors_before = errors.size();
  toml::parse_result parsed = toml::parse(toml_text, source_name);
  if (!parsed) {
    const auto& e = parsed.error();
    errors.push_back(source_name + ":" + num(e.source().begin.line) + ":" +
                     num(e.source().begin.column) + ": " + std::string(e.description()));
    return false;
  }
  const toml::table& root = parsed.table();
  Config c = default_config();
  std::set<std::string> known;
  for (const Field& f : schema()) {
    known.insert(f.key);
    const toml::node_view<const toml::node> view = root.at_path(f.key);
    if (!view) continue;  // keep the default
    const toml::node& node = *view.node();
    std::vector<double> values;
    bool type_ok = true;
    if (f.kind == Kind::kString) {
      if (const auto text = node.value_exact<std::string>()) {
        f.set_text(c, *text);
      } else {
        errors.push_back(std::string(f.key) + " = " + show_node(node) + ": expected a string");
      }
      continue;
    }
    if (f.kind == Kind::kBool) {
      if (const auto b = node.value_exact<bool>()) values.push_back(*b ? 1.0 : 0.0);
      else type_ok = false;
    } else if (f.kind == Kind::kFloatArray) {
      const toml::array* arr = node.as_array();
      if (arr == nullptr || arr->empty() || arr->size() > proto::kMaxSections) {
        errors.push_back(std::string(f.key) + " = " + show_node(node) + ": must be an array of 1 .. " +
                         num(proto::kMaxSections) + " numbers, each " + range_text(f));
        continue;
      }
      for (const toml::node& item : *arr) {
        double v = 0;
        if (!read_number(item, Kind::kFloat, v)) type_ok = false;
        values.push_back(v);
      }
    } else {
      double v = 0;
      type_ok = read_number(node, f.kind, v);
      values.push_back(v);
    }
    if (!type_ok) {
      errors.push_back(std::string(f.key) + " = " + show_node(node) + ": expected " +
                       kind_name(f.kind) + ", allowed " + range_text(f));
      continue;
    }
    bool in_range = true;
    for (double v : values) in_range = in_range && std::isfinite(v) && v >= f.min && v <= f.max;
    if (!in_range) {
      errors.push_back(std::string(f.key) + " = " + show_node(node) + ": out of range, allowed " +
                       range_text(f));
      continue;
    }
    f.set(c, values);
  }
  known.insert("grid.layers");
  if (const toml::node_view<const toml::node> layers = root.at_path("grid.layers")) {
    parse_layers(*layers.node(), c.grid, errors);
  }
  known.insert("camera.classes");
  if (const toml::node_view<const toml::node> classes = root.at_path("camera.classes")) {
    parse_camera_classes(*classes.node(), c.camera.classes, errors);
  }
  known.insert("ultrasonic.sensors");
  if (const toml::node_view<const toml::node> sensors = root.at_path("ultrasonic.sensors")) {
    parse_range_sensors(*sensors.node(), c.ultrasonic.ism, errors);
  }
  std::vector<std::string> present;
  collect_keys(root, "", present);
  for (const std::string& key : present) {
    if (known.count(key) == 0) errors.push_back(key + ": unknown key (see docs/configuration.md)");
  }
  c.pose.has_origin = c.origin_latitude_set && c.origin_longitude_set;
  if (errors.size() == errors_before) check_cross_field(c, errors);
  if (errors.size() != errors_before) return false;
  out = c;
  return true;
}

bool lidar_ism_config(const Config& c, ism::DownwardConfig& out, std::string& error) {
  const LidarSettings& l = c.lidar;
  out = ism::DownwardConfig{};
  out.geometry = l.geometry;
  if (l.model == "full") {
    out.model = ism::ErrorModel::kFull;
  } else if (l.model == "simplified") {
    out.model = ism::ErrorModel::kSimplified;
  } else if (l.model == "none") {
    out.model = ism::ErrorModel::kNone;
  } else {
    error = "lidar.model = \"" + l.model + "\": allowed \"full\", \"simplified\" or \"none\"";
    return false;
  }
  out.truncation_sigma = l.truncation_sigma;
  out.max_cells_per_splat = l.max_cells_per_splat;
  out.height = l.height;
  if (l.height.enabled && !(l.height.crop_min_m < l.height.obstacle_min_m)) {
    error = "lidar.obstacle_min_height_m = " + num(l.height.obstacle_min_m) +
            ": must exceed lidar.crop_min_height_m = " + num(l.height.crop_min_m);
    return false;
  }
  const std::pair<const char*, const std::string*> classes[] = {
      {"lidar.ground_layer", &l.ground_layer},
      {"lidar.crop_layer", &l.crop_layer},
      {"lidar.obstacle_layer", &l.obstacle_layer}};
  for (std::uint8_t k = 0; k < 3; ++k) {
    const std::string& name = *classes[k].second;
    if (name.empty()) continue;
    const int layer = layer_named(c, name);
    if (layer < 0) {
      error = std::string(classes[k].first) + " = \"" + name + "\": not a layer of grid.layers";
      return false;
    }
    ism::LidarClass& e = out.classes.entries[static_cast<std::size_t>(out.classes.count++)];
    e.class_id = static_cast<std::uint8_t>(k + 1);
    e.layer = static_cast<std::int8_t>(layer);
    e.probability = l.class_probability;
  }
  if (out.classes.count == 0) {
    error = "lidar.enabled = true: map at least one of lidar.ground_layer, lidar.crop_layer, "
            "lidar.obstacle_layer";
    return false;
  }
  std::string why;
  if (!ism::DownwardLidarIsm::validate(out, why)) {
    error = "lidar: " + why;
    return false;
  }
  return true;
}

bool planar_ism_config(const Config& c, ism::PlanarConfig& out, std::string& error) {
  const LidarSettings& l = c.lidar;
  out = ism::PlanarConfig{};
  out.geometry = l.geometry;
  out.layer = layer_named(c, l.occupancy_layer);
  if (out.layer < 0) {
    error = "lidar.occupancy_layer = \"" + l.occupancy_layer + "\": not a layer of grid.layers";
    return false;
  }
  out.p_free = l.free_probability;
  out.p_occ = l.hit_probability;
  out.no_return_clears = l.no_return_clears;
  std::string why;
  if (!ism::PlanarLidarIsm::validate(out, why)) {
    error = "lidar: " + why;
    return false;
  }
  return true;
}

bool ultrasonic_ism_config(const Config& c, ism::UltrasonicConfig& out, std::string& error) {
  out = c.ultrasonic.ism;
  out.layer = layer_named(c, c.ultrasonic.layer);
  if (out.layer < 0) {
    error = "ultrasonic.layer = \"" + c.ultrasonic.layer + "\": not a layer of grid.layers";
    return false;
  }
  std::string why;
  if (!ism::UltrasonicIpfIsm::validate(out, why)) {
    error = "ultrasonic: " + why;
    return false;
  }
  return true;
}

namespace {
/// [[camera.classes]] as the ISMs' table; false and a message for an unknown layer.
bool camera_classes(const Config& c, ism::CameraClassTable& out, std::string& error) {
  out = ism::CameraClassTable{};
  for (std::size_t k = 0; k < c.camera.classes.size(); ++k) {
    const CameraClassSettings& s = c.camera.classes[k];
    ism::CameraClass& e = out.entries[static_cast<std::size_t>(out.count++)];
    e.class_id = static_cast<std::uint8_t>(s.id);
    e.p_class = s.probability;
    e.elevated = s.elevated;
    e.layer = -1;
    if (!s.layer.empty()) {
      const int l = layer_named(c, s.layer);
      if (l < 0) {
        error = "camera.classes[" + num(static_cast<double>(k)) + "].layer = \"" + s.layer +
                "\": not a layer of grid.layers";
        return false;
      }
      e.layer = static_cast<std::int8_t>(l);
    }
  }
  return true;
}

bool camera_plane(const Config& c, ism::PlaneMode& out, std::string& error) {
  if (c.camera.plane == "static") out = ism::PlaneMode::kStatic;
  else if (c.camera.plane == "dynamic") out = ism::PlaneMode::kDynamic;
  else {
    error = "camera.plane = \"" + c.camera.plane + "\": allowed \"static\" or \"dynamic\"";
    return false;
  }
  return true;
}
}  // namespace

bool camera_ipm_config(const Config& c, ism::IpmConfig& out, std::string& error) {
  out = ism::IpmConfig{};
  out.camera = c.camera.geometry;
  if (c.camera.classes.empty()) {
    error = "camera.enabled = true: needs at least one [[camera.classes]] table";
    return false;
  }
  if (!camera_plane(c, out.plane, error) || !camera_classes(c, out.classes, error)) return false;
  out.p_free = c.camera.free_probability;
  out.cut_off = c.camera.cut_off;
  out.cut_off_spread_px = c.camera.cut_off_spread_px;
  out.max_range_m = c.camera.max_range_m;
  out.lut_resolution_m = c.grid.resolution_m / 2;  // half a grid cell (camera_ipm.h)
  std::string why;
  if (!ism::IpmIsm::validate(out, why)) {
    error = "camera: " + why;
    return false;
  }
  return true;
}

bool camera_bbox_config(const Config& c, ism::BboxConfig& out, std::string& error) {
  out = ism::BboxConfig{};
  out.camera = c.camera.geometry;
  if (!camera_plane(c, out.plane, error) || !camera_classes(c, out.classes, error)) return false;
  out.noise = c.camera.noise;
  out.use_distance = c.camera.use_distance;
  out.min_confidence = c.camera.min_confidence;
  out.max_range_m = c.camera.max_range_m;  // the same mapped footprint as the IPM
  std::string why;
  if (!ism::BboxIsm::validate(out, why)) {
    error = "camera.detections: " + why;
    return false;
  }
  return true;
}

bool camera_contradicting_config(const Config& c, ism::ContradictingConfig& out,
                                 std::string& error) {
  out = ism::ContradictingConfig{};
  out.camera = c.camera.geometry;
  if (!camera_plane(c, out.plane, error)) return false;
  out.crop_classes.count = out.ground_classes.count = 0;
  for (const CameraClassSettings& s : c.camera.classes) {
    ism::ClassList& list = s.surface == "crop" ? out.crop_classes : out.ground_classes;
    if (s.surface.empty()) continue;
    list.ids[static_cast<std::size_t>(list.count++)] = static_cast<std::uint8_t>(s.id);
  }
  out.crop_height_m = c.camera.crop_height_m;
  out.sigma_crop_m = c.camera.sigma_crop_m;
  out.sigma_ground_m = c.camera.sigma_ground_m;
  out.max_range_m = c.camera.max_range_m;
  out.lut_resolution_m = c.grid.resolution_m / 2;
  out.evidence_layer = layer_named(c, c.camera.evidence_layer);
  if (out.evidence_layer < 0) {
    error = "camera.evidence_layer = \"" + c.camera.evidence_layer + "\": not a layer of grid.layers";
    return false;
  }
  if (!c.camera.conflict_layer.empty()) {
    out.conflict_layer = layer_named(c, c.camera.conflict_layer);
    if (out.conflict_layer < 0) {
      error = "camera.conflict_layer = \"" + c.camera.conflict_layer + "\": not a layer of grid.layers";
      return false;
    }
  }
  std::string why;
  if (!ism::ContradictingIpmIsm::validate(out, why)) {
    error = "camera.contradicting: " + why;
    return false;
  }
  return true;
}

bool load_config(const std::string& path, Config& out, std::vector<std::string>& errors) {
  std::ifstream in(path);
  if (!in) {
    errors.push_back(path + ": cannot read the configuration file");
    return false;
  }
  std::ostringstream text;
  text << in.rdbuf();
  return parse_config(text.str(), path, out, errors);
}

std::string config_reference_markdown() {
  const Config d = default_config();
  std::string s = "| key | type | default | allowed | meaning |\n|---|---|---|---|---|\n";
  for (const Field& f : schema()) {
    s += std::string("| `") + f.key + "` | " + kind_name(f.kind) + " | `" + f.show(d) + "` | " +
         range_text(f) + " | " + f.doc + " |\n";
  }
  s += "\nEach `[[grid.layers]]` table (1 .. " + num(grid::kMaxLayers) +
       " of them; default: one log_odds layer `processed`) takes:\n\n"
       "| key | type | default | allowed | meaning |\n|---|---|---|---|---|\n"
       "| `name` | string | (required) | 1 .. 23 characters, unique | layer name |\n"
       "| `kind` | string | `\"log_odds\"` | `\"log_odds\"`, `\"evidence\"` | Bayes (Eq. 1) or "
       "Dempster-Shafer layer |\n";
  const grid::LayerSpec defaults;
  for (const LayerField& lf : kLayerFields) {
    s += std::string("| `") + lf.key + "` | float | `" + num(defaults.*(lf.member)) + "` | " +
         num(lf.min) + " .. " + num(lf.max) + " | " + lf.doc + " |\n";
  }
  s += "\nEach `[[camera.classes]]` table (1 .. " + num(ism::kMaxCameraClasses) +
       ") names one class id of the label images and detections:\n\n"
       "| key | type | default | allowed | meaning |\n|---|---|---|---|---|\n"
       "| `id` | integer | (required) | 1 .. 254 | class id on the wire |\n"
       "| `layer` | string | `\"\"` | a layer of grid.layers or \"\" | layer of the class (\"\": not "
       "mapped) |\n"
       "| `probability` | float | `0.7` | 0.51 .. 0.99 | ISM probability of a cell showing it |\n"
       "| `elevated` | bool | `false` | true or false | stands up from the ground: IPM cut-off "
       "behind it |\n"
       "| `surface` | string | `\"\"` | \"crop\", \"ground\", \"\" | contradicting IPM: what the "
       "class is |\n";
  s += "\nEach `[[ultrasonic.sensors]]` table (1 .. " + num(ism::kMaxRangeSensors) +
       "; the n-th table is sensor index n of the reading frames) takes:\n\n"
       "| key | type | default | allowed | meaning |\n|---|---|---|---|---|\n"
       "| `bearing` | string | `\"uniform\"` | `\"uniform\"`, `\"gaussian\"` | where in the cone "
       "the echo is drawn |\n";
  const ism::RangeSensorModel model;
  for (const SensorField& sf : kSensorFields) {
    const double v = sf.member != nullptr ? model.*(sf.member) : model.mount.*(sf.mount);
    s += std::string("| `") + sf.key + "` | float | `" + num(v / sf.scale) + "` | " +
         num(sf.min) + " .. " + num(sf.max) + " | " + sf.doc + " |\n";
  }
  return s;
}

double periodic_bits_per_s(const Config& c) {
  constexpr double kFrameBits = 160.0;  // 8-byte extended frame, worst-case stuffing (bus/bus_load.h)
  auto per_s = [](core::TimeUs period_us) { return 1e6 / static_cast<double>(period_us); };
  const double frames = 10.0  // heartbeat, 100 ms
                        + per_s(c.status_period_us) + per_s(c.summaries.hints_period_us) +
                        per_s(c.summaries.pose_period_us) +
                        5.0 * per_s(c.diagnostics_period_us)  // diagnostics, bus / cycle health,
                                                              // map integrity, input trust
                        + 1.0                                 // DM1 (single frame), 1 s
                        + c.grid.layer_count * per_s(c.summaries.layer_stats_period_us);
  return frames * kFrameBits;
}

}  // namespace fg::app
