#include "app/config.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <functional>
#include <iomanip>
#include <set>
#include <sstream>
#include <string_view>
#include <tuple>

#define TOML_EXCEPTIONS 0
#define TOML_HEADER_ONLY 1
#include <toml++/toml.h>

#include "core/limits.h"
#include "sensor/camera_frame.h"
#include "sensor/lidar_scan.h"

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
      {"lidar.beam_count", Kind::kInt, 1, sensor::kMaxLidarBeams, "", "Beams per scan.",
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
      {"camera.width_px", Kind::kInt, 1, sensor::kMaxLabelWidth, "px", "Label image width.",
       [](Config& c, const auto& v) { c.camera.geometry.intrinsics.width = to<std::uint16_t>(v[0]); },
       [](const Config& c) { return num(c.camera.geometry.intrinsics.width); }},
      {"camera.height_px", Kind::kInt, 1, sensor::kMaxLabelHeight, "px", "Label image height.",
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

// --- The TOML guard: a lexical pre-scan before toml++ sees the text ------------------------
//
// toml++ 3.3 (Debian's, header-only) reaches a failed assert (Debug) or undefined behaviour
// (Release: __builtin_unreachable / __builtin_assume) on some malformed input: a table header
// whose first character after '[' / '[[' is neither a key character nor a quote (`[[[a]]`,
// `[=]`), and every non-ASCII character in U+00A1..U+0499, U+1462..U+185B, U+1C56..U+204F or
// U+2D8E..U+3187 that reaches its Unicode-whitespace test: any such character outside strings
// and comments (after a bare key, a number, in a date-time lookahead ...), after a backslash,
// and first after a line-ending backslash. So the text must first be TOML on the lexical level:
// valid UTF-8 without 4-byte sequences or control characters (but tab, LF, CR LF), headers,
// keys, `=`, strings, value tokens, arrays and inline tables in their places, non-ASCII only
// inside strings and comments. toml++ then only builds the tree and checks what is left (number
// and date syntax, duplicate keys). Cost: one pass over the text, recursion at most
// kMaxNesting deep; start-up only. docs/configuration.md, "Limits of the TOML reader".

constexpr int kMaxNesting = 16;       ///< arrays / inline tables within each other
constexpr int kMaxKeySegments = 8;    ///< a.b.c: toml++ recurses per segment (200000 overflow)

bool is_bare_key_char(unsigned char c) {
  return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' ||
         c == '-';
}

bool is_bare_key(std::string_view s) {
  if (s.empty()) return false;
  for (const char ch : s) {
    if (!is_bare_key_char(static_cast<unsigned char>(ch))) return false;
  }
  return true;
}

bool has_control_character(std::string_view s) {
  for (const char ch : s) {
    const auto c = static_cast<unsigned char>(ch);
    if (c < 0x20 || c == 0x7F) return true;
  }
  return false;
}

/// `bytes`: the size, or 0 when only "more than the limit" is known.
std::string too_large(const std::string& source, std::size_t bytes) {
  const std::string limit = num(static_cast<double>(kMaxConfigBytes));
  return source + ": too large (" + (bytes != 0 ? num(static_cast<double>(bytes)) : "more than " + limit) +
         " bytes), a configuration file is at most " + limit + " bytes (1 MiB)";
}

/// Characters of the unquoted values: numbers, booleans, inf / nan, dates and times.
bool is_token_char(unsigned char c) {
  return is_bare_key_char(c) || c == '+' || c == '.' || c == ':';
}

bool is_digit(char c) { return c >= '0' && c <= '9'; }
bool is_hex_digit(char c) { return is_digit(c) || (c >= 'a' && c <= 'f') || (c >= 'A' && c <= 'F'); }
bool is_oct_digit(char c) { return c >= '0' && c <= '7'; }
bool is_bin_digit(char c) { return c == '0' || c == '1'; }

/// Digits `digit` at s[i..], underscores only between two digits; false when there is none.
bool digit_run(std::string_view s, std::size_t& i, bool (*digit)(char)) {
  if (i >= s.size() || !digit(s[i])) return false;
  for (++i; i < s.size();) {
    if (digit(s[i])) {
      ++i;
    } else if (s[i] == '_' && i + 1 < s.size() && digit(s[i + 1])) {
      i += 2;
    } else {
      break;
    }
  }
  return true;
}

/// Exactly n decimal digits at s[i..], then `then` (0: nothing).
bool fixed_digits(std::string_view s, std::size_t& i, std::size_t n, char then = 0) {
  for (std::size_t k = 0; k < n; ++k, ++i) {
    if (i >= s.size() || !is_digit(s[i])) return false;
  }
  if (then == 0) return true;
  if (i >= s.size() || s[i] != then) return false;
  ++i;
  return true;
}

/// HH:MM:SS[.fraction] at s[i..].
bool time_part(std::string_view s, std::size_t& i) {
  if (!fixed_digits(s, i, 2, ':') || !fixed_digits(s, i, 2, ':') || !fixed_digits(s, i, 2)) return false;
  if (i < s.size() && s[i] == '.') {
    const std::size_t begin = ++i;
    while (i < s.size() && is_digit(s[i])) ++i;
    return i > begin;
  }
  return true;
}

/// An unquoted TOML 1.0 value: boolean, integer (decimal, 0x, 0o, 0b), float, inf / nan,
/// offset or local date-time, local date, local time. toml++ 3.3 asserts on some malformed ones
/// (`1979-05-27T:32:00`), so only these reach it; it checks the ranges (month 13) itself.
bool is_value_token(std::string_view s) {
  if (s == "true" || s == "false") return true;
  std::size_t i = 0;
  if (s.size() >= 10 && s[4] == '-') {  // a date, perhaps with a time
    if (!fixed_digits(s, i, 4, '-') || !fixed_digits(s, i, 2, '-') || !fixed_digits(s, i, 2)) return false;
    if (i == s.size()) return true;
    if (s[i] != 'T' && s[i] != 't' && s[i] != ' ') return false;
    if (!time_part(s, ++i)) return false;
    if (i == s.size()) return true;
    if (s[i] == 'Z' || s[i] == 'z') return i + 1 == s.size();
    if (s[i] != '+' && s[i] != '-') return false;
    ++i;
    return fixed_digits(s, i, 2, ':') && fixed_digits(s, i, 2) && i == s.size();
  }
  if (s.size() >= 8 && s[2] == ':') return time_part(s, i) && i == s.size();
  const bool sign = !s.empty() && (s[0] == '+' || s[0] == '-');
  if (sign) ++i;
  if (s.substr(i) == "inf" || s.substr(i) == "nan") return true;
  if (!sign && s.size() > 2 && s[0] == '0' && (s[1] == 'x' || s[1] == 'o' || s[1] == 'b')) {
    i = 2;
    const bool ok = digit_run(s, i, s[1] == 'x' ? is_hex_digit : s[1] == 'o' ? is_oct_digit : is_bin_digit);
    return ok && i == s.size();
  }
  if (i < s.size() && s[i] == '0') {
    ++i;  // no leading zeros: "0" alone, then '.', 'e' or the end
  } else if (!digit_run(s, i, is_digit)) {
    return false;
  }
  if (i == s.size()) return true;  // an integer
  if (s[i] == '.' && !digit_run(s, ++i, is_digit)) return false;
  if (i < s.size() && (s[i] == 'e' || s[i] == 'E')) {
    ++i;
    if (i < s.size() && (s[i] == '+' || s[i] == '-')) ++i;
    if (!digit_run(s, i, is_digit)) return false;
  }
  return i == s.size();
}

class TomlGuard {
 public:
  TomlGuard(std::string_view text, const std::string& source) : t_(text), source_(source) {}

  /// True when the text passes; else false and one message "source:line:column: problem".
  bool check(std::string& error) {
    if (t_.substr(0, 3) == "\xEF\xBB\xBF") i_ = 3;  // a leading BOM, skipped by toml++ too
    const bool ok = characters() && document();
    if (!ok) error = error_;
    return ok;
  }

 private:
  static constexpr const char* kLimit =
      " (a limit of fieldgridd's TOML reader, see docs/configuration.md)";

  bool eof() const { return i_ >= t_.size(); }
  unsigned char at(std::size_t k) const {
    return k < t_.size() ? static_cast<unsigned char>(t_[k]) : 0;
  }
  unsigned char cur() const { return at(i_); }
  bool newline() const { return cur() == '\n' || cur() == '\r'; }  // CR is always CR LF here

  /// Bytes of the (valid, by characters()) UTF-8 sequence starting with lead byte `c`.
  static std::size_t seq_len(unsigned char c) { return c < 0x80 ? 1u : c < 0xE0 ? 2u : 3u; }
  void next() { i_ += eof() ? 0u : seq_len(cur()); }
  void next_line() { i_ += cur() == '\r' ? 2u : 1u; }
  void skip_blank() {
    while (cur() == ' ' || cur() == '\t') ++i_;
  }

  bool fail(std::size_t at_byte, const std::string& what) {
    std::size_t line = 1, col = 1;
    for (std::size_t k = t_.substr(0, 3) == "\xEF\xBB\xBF" ? 3u : 0u; k < at_byte && k < t_.size(); ++k) {
      const auto c = static_cast<unsigned char>(t_[k]);
      if (c == '\n') {
        ++line;
        col = 1;
      } else if ((c & 0xC0) != 0x80) {
        ++col;
      }
    }
    error_ = source_ + ":" + std::to_string(line) + ":" + std::to_string(col) + ": " + what;
    return false;
  }

  /// What is at the current position, for "expected X, saw Y".
  std::string seen() const {
    if (eof()) return "the end of the file";
    if (newline()) return "the end of the line";
    const unsigned char c = cur();
    if (c < 0x80) return std::string("'") + static_cast<char>(c) + "'";
    const unsigned c1 = at(i_ + 1) & 0x3Fu, c2 = at(i_ + 2) & 0x3Fu;
    const unsigned cp = seq_len(c) == 2 ? (c & 0x1Fu) << 6 | c1 : (c & 0x0Fu) << 12 | c1 << 6 | c2;
    char name[16];
    std::snprintf(name, sizeof name, "U+%04X '", cp);
    return name + std::string(t_.substr(i_, seq_len(c))) +
           "' (non-ASCII characters are allowed only in strings and comments)";
  }
  bool expected(const std::string& what) { return fail(i_, "expected " + what + ", saw " + seen()); }

  /// Pass 1: UTF-8 without 4-byte sequences, no control characters but tab, LF and CR LF.
  bool characters() {
    for (std::size_t k = i_; k < t_.size();) {
      const unsigned char c = at(k);
      if (c == '\r' && at(k + 1) != '\n') {
        return fail(k, "a carriage return (CR) must be followed by a line feed");
      }
      if (c == 0) return fail(k, "a NUL byte (is this a text file?)");
      if ((c < 0x20 && c != '\t' && c != '\n' && c != '\r') || c == 0x7F) {
        char hex[8];
        std::snprintf(hex, sizeof hex, "U+%04X", static_cast<unsigned>(c));
        return fail(k, std::string("control character ") + hex + " (only tab and line ends are allowed)");
      }
      if (c < 0x80) {
        ++k;
        continue;
      }
      const unsigned char c1 = at(k + 1), c2 = at(k + 2);
      const auto cont = [](unsigned char b) { return (b & 0xC0) == 0x80; };
      if (c >= 0xC2 && c <= 0xDF && cont(c1)) {
        k += 2;
      } else if (c >= 0xE0 && c <= 0xEF && cont(c1) && cont(c2) && !(c == 0xE0 && c1 < 0xA0) &&
                 !(c == 0xED && c1 >= 0xA0)) {  // no overlong forms, no surrogates
        k += 3;
      } else if (c >= 0xF0 && c <= 0xF4) {
        return fail(k, std::string("a 4-byte UTF-8 sequence (a character above U+FFFF, e.g. an "
                                   "emoji)") + kLimit);
      } else {
        char hex[8];
        std::snprintf(hex, sizeof hex, "0x%02X", static_cast<unsigned>(c));
        return fail(k, std::string("invalid UTF-8 (byte ") + hex + "); the file must be UTF-8 text");
      }
    }
    return true;
  }

  /// Pass 2: the document, line by line.
  bool document() {
    while (true) {
      skip_blank();
      if (eof()) return true;
      if (newline()) {
        next_line();
        continue;
      }
      if (cur() == '#') {
        comment();
        continue;
      }
      if (cur() == '[') {
        if (!header()) return false;
      } else if (!key_value(0)) {
        return false;
      }
      skip_blank();
      if (cur() == '#') comment();
      if (!eof() && !newline()) return expected("the end of the line");
    }
  }

  void comment() {  // '#' to the end of the line; its characters passed characters()
    while (!eof() && !newline()) next();
  }

  bool header() {
    ++i_;  // '['
    const bool array_of_tables = cur() == '[';
    if (array_of_tables) ++i_;
    skip_blank();
    if (!key(array_of_tables ? "a key after '[['" : "a key after '['")) return false;
    if (cur() != ']') {
      return expected(array_of_tables ? "']]' to close the header" : "']' to close the header");
    }
    ++i_;
    if (array_of_tables) {
      if (cur() != ']') return expected("']]' to close the header");
      ++i_;
    }
    return true;
  }

  /// A key: bare or quoted (one line) segments joined by '.'; blanks after it are skipped.
  bool key(const char* what) {
    for (int segments = 1;; ++segments) {
      if (segments > kMaxKeySegments) {
        return fail(i_, "a dotted key of more than " + std::to_string(kMaxKeySegments) + " parts" + kLimit);
      }
      if (is_bare_key_char(cur())) {
        while (is_bare_key_char(cur())) ++i_;
      } else if (cur() == '"' || cur() == '\'') {
        if (at(i_ + 1) == cur() && at(i_ + 2) == cur()) {
          return fail(i_, "a key cannot be a multi-line string");
        }
        if (!(cur() == '"' ? basic_string() : literal_string())) return false;
      } else {
        return expected(what);
      }
      skip_blank();
      if (cur() != '.') return true;
      ++i_;
      skip_blank();
      what = "a key after '.'";
    }
  }

  bool key_value(int depth) {
    if (!key("a key, a [table] or a comment")) return false;
    if (cur() != '=') return expected("'=' after the key");
    ++i_;
    skip_blank();
    return value(depth);
  }

  bool value(int depth) {
    const unsigned char c = cur();
    const bool triple = at(i_ + 1) == c && at(i_ + 2) == c;
    if (c == '"') return triple ? multi_line_basic_string() : basic_string();
    if (c == '\'') return triple ? multi_line_literal_string() : literal_string();
    if (c == '[' || c == '{') {
      if (depth >= kMaxNesting) {
        return fail(i_, "arrays and inline tables nested more than " + std::to_string(kMaxNesting) +
                            " deep" + kLimit);
      }
      return c == '[' ? array(depth + 1) : inline_table(depth + 1);
    }
    if (!is_token_char(c)) return expected("a value");
    const std::size_t begin = i_;
    while (is_token_char(cur())) ++i_;
    // A date and a time may be separated by a space (1979-05-27 07:32:00).
    // toml++ then scans on past the space and asserts when the time is one digit (`... 0]`).
    const std::string_view token = t_.substr(begin, i_ - begin);
    const auto digit = [](char d) { return d >= '0' && d <= '9'; };
    bool date = token.size() == 10 && digit(token[0]) && token[4] == '-' && token[7] == '-';
    for (const char d : token) date = date && (digit(d) || d == '-');
    if (date && cur() == ' ' && digit(static_cast<char>(at(i_ + 1)))) {
      if (!is_token_char(at(i_ + 2))) return fail(i_ + 1, "expected a time after the date and the space");
      ++i_;
      while (is_token_char(cur())) ++i_;
    }
    if (!is_value_token(t_.substr(begin, i_ - begin))) {
      return fail(begin, "'" + std::string(t_.substr(begin, i_ - begin)) +
                             "' is not a value (a number, true or false, a date or time; a "
                             "string needs quotes)");
    }
    return true;
  }

  /// After a value inside an array: blanks, line ends and comments.
  void skip_blank_lines() {
    while (true) {
      skip_blank();
      if (newline()) {
        next_line();
      } else if (cur() == '#') {
        comment();
      } else {
        return;
      }
    }
  }

  bool array(int depth) {
    ++i_;  // '['
    while (true) {
      skip_blank_lines();
      if (cur() == ']') break;
      if (!value(depth)) return false;
      skip_blank_lines();
      if (cur() == ',') {
        ++i_;
        continue;
      }
      if (cur() != ']') return expected("',' or ']' in the array");
      break;
    }
    ++i_;
    return true;
  }

  bool inline_table(int depth) {  // on one line (TOML 1.0), arrays inside may span lines
    ++i_;  // '{'
    skip_blank();
    if (cur() == '}') {
      ++i_;
      return true;
    }
    while (true) {
      if (!key_value(depth)) return false;
      skip_blank();
      if (cur() == ',') {
        ++i_;
        skip_blank();
        continue;
      }
      if (cur() != '}') return expected("',' or '}' in the inline table");
      ++i_;
      return true;
    }
  }

  bool unterminated(std::size_t begin, const char* what) {
    return fail(begin, std::string("unterminated ") + what);
  }

  bool basic_string() {  // "...", escapes; toml++ checks what follows the backslash
    const std::size_t begin = i_++;
    while (true) {
      if (eof() || newline()) {
        return unterminated(begin, "string (\"...\" ends on its line; \"\"\"...\"\"\" may span lines)");
      }
      if (cur() == '"') {
        ++i_;
        return true;
      }
      if (cur() == '\\') {
        ++i_;
        if (eof() || newline() || cur() >= 0x80) return expected("an escape sequence after '\\'");
      }
      next();
    }
  }

  bool multi_line_basic_string() {
    const std::size_t begin = i_;
    i_ += 3;
    while (true) {
      if (eof()) return unterminated(begin, "multi-line string");
      if (cur() == '"') {
        std::size_t run = 0;
        while (cur() == '"') {
          ++i_;
          ++run;
        }
        if (run >= 3) {
          i_ -= run > 5 ? run - 5 : 0;  // toml++ closes on the 5th quote at most
          return true;
        }
        continue;
      }
      if (cur() != '\\') {
        if (newline()) next_line();
        else next();
        continue;
      }
      ++i_;  // '\'
      if (cur() == ' ' || cur() == '\t' || newline()) {  // a line-ending backslash
        skip_blank();
        if (!newline()) return fail(i_, "a line-ending backslash must be the last character on its line");
        while (cur() == ' ' || cur() == '\t' || newline()) {
          if (newline()) next_line();
          else ++i_;
        }
        if (cur() >= 0x80) {
          return fail(i_, std::string("a non-ASCII character first after a line-ending backslash") + kLimit);
        }
        continue;
      }
      if (eof() || cur() >= 0x80) return expected("an escape sequence after '\\'");
      ++i_;
    }
  }

  bool literal_string() {  // '...', no escapes
    const std::size_t begin = i_++;
    while (true) {
      if (eof() || newline()) return unterminated(begin, "literal string ('...' ends on its line)");
      if (cur() == '\'') {
        ++i_;
        return true;
      }
      next();
    }
  }

  bool multi_line_literal_string() {
    const std::size_t begin = i_;
    i_ += 3;
    while (true) {
      if (eof()) return unterminated(begin, "multi-line literal string");
      if (cur() == '\'') {
        std::size_t run = 0;
        while (cur() == '\'') {
          ++i_;
          ++run;
        }
        if (run >= 3) {
          i_ -= run > 5 ? run - 5 : 0;
          return true;
        }
        continue;
      }
      if (newline()) next_line();
      else next();
    }
  }

  std::string_view t_;
  const std::string& source_;
  std::size_t i_ = 0;
  std::string error_;
};

/// `text` as a one-line TOML basic string: "...", with escapes.
std::string quoted(std::string_view text) {
  std::string s = "\"";
  for (const char ch : text) {
    const auto c = static_cast<unsigned char>(ch);
    const char* short_escape = c == '"' ? "\\\"" : c == '\\' ? "\\\\" : c == '\n' ? "\\n" : c == '\t' ? "\\t"
                             : c == '\r' ? "\\r" : nullptr;
    if (short_escape != nullptr) {
      s += short_escape;
    } else if (c < 0x20 || c == 0x7F) {
      char escape[8];
      std::snprintf(escape, sizeof escape, "\\u%04X", static_cast<unsigned>(c));
      s += escape;
    } else {
      s += ch;
    }
  }
  return s + "\"";
}

/// A string value in a message, on one line: 'text' as toml++ writes it when it can, else
/// "..." with escapes (toml++ would write a multi-line string over several lines).
std::string string_text(std::string_view text) {
  if (text.find('\'') == std::string_view::npos && !has_control_character(text)) {
    return "'" + std::string(text) + "'";
  }
  return quoted(text);
}

/// A key segment as TOML would write it: bare, or in double quotes when it is not a bare key.
std::string key_text(std::string_view segment) {
  return is_bare_key(segment) ? std::string(segment) : quoted(segment);
}

/// The node at the schema key `dotted` ("pose.max_speed_mps"), found segment by segment with
/// exact names: a quoted key holding a dot ("pose.max_speed_mps" = 1) is one segment and does
/// not match. nullptr when absent (or a parent is not a table).
const toml::node* find_key(const toml::table& root, std::string_view dotted) {
  const toml::node* node = &root;
  while (true) {
    const std::size_t dot = dotted.find('.');
    const toml::table* table = node->as_table();
    if (table == nullptr) return nullptr;
    node = table->get(dotted.substr(0, dot));
    if (node == nullptr || dot == std::string_view::npos) return node;
    dotted.remove_prefix(dot + 1);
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
  // Arrays and tables are written here, not by toml++ 3.3: its formatter sizes them with
  // size_t(log10(v)) of each float, undefined for |v| < 1 or a non-finite v (found by
  // fuzz_config: `section_widths_m = [1, 0.01]`). Strings too: toml++ writes a multi-line one
  // over several lines (fuzz_config), a message is one line. Depth: the guard's bounds.
  if (const toml::array* a = n.as_array()) {
    std::string s = "[";
    for (std::size_t k = 0; k < a->size(); ++k) s += (k ? ", " : " ") + show_node((*a)[k]);
    return s + (a->empty() ? "]" : " ]");
  }
  if (const toml::table* t = n.as_table()) {
    std::string s = "{";
    for (const auto& [k, v] : *t) s += (s.size() > 1 ? ", " : " ") + key_text(k.str()) + " = " + show_node(v);
    return s + (t->empty() ? "}" : " }");
  }
  if (const auto f = n.value_exact<double>()) return num(*f);  // shortest, not 17 digits
  if (const auto text = n.value_exact<std::string>()) return string_text(*text);
  std::ostringstream s;
  n.visit([&s](const auto& v) { s << v; });
  return s.str();
}

/// The tables of arrays of tables, read by their own parsers.
constexpr const char* kTableArrays[] = {"grid.layers", "camera.classes", "ultrasonic.sensors"};

/// True when `path` ("pose", "j1939.name") holds schema keys: a table the schema knows.
bool is_schema_table(const std::string& path) {
  const std::string prefix = path + ".";
  for (const Field& f : schema()) {
    if (std::string_view(f.key).substr(0, prefix.size()) == prefix) return true;
  }
  for (const char* key : kTableArrays) {
    if (std::string_view(key).substr(0, prefix.size()) == prefix) return true;
  }
  return false;
}

/// Every key of `table` (at `prefix`) that the schema did not read is an error naming it: an
/// unknown key or table, a quoted name that is not a bare key (a dot in it is not a path), a
/// value where the schema has a table. `read`: the schema keys found (applied, or their error
/// reported). Recursion: schema tables only (3 deep).
void check_keys(const toml::table& table, const std::string& prefix, const std::set<std::string>& read,
                std::vector<std::string>& errors) {
  for (const auto& [k, node] : table) {
    const std::string key = (prefix.empty() ? "" : prefix + ".") + key_text(k.str());
    if (!is_bare_key(k.str())) {
      errors.push_back(key + ": unknown key; a key is letters, digits, '_' and '-', and a quoted "
                             "name is one key, its dots are no path (see docs/configuration.md)");
    } else if (read.count(key) != 0) {
      continue;
    } else if (is_schema_table(key)) {
      if (const toml::table* sub = node.as_table()) {
        check_keys(*sub, key, read, errors);
      } else {
        errors.push_back(key + " = " + show_node(node) + ": expected a table ([" + key + "])");
      }
    } else {
      errors.push_back(key + (node.is_table() ? ": unknown table" : ": unknown key") +
                       " (see docs/configuration.md)");
    }
  }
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
        errors.push_back(where + "." + key_text(name) + ": unknown key (see docs/configuration.md)");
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
        errors.push_back(where + "." + key_text(name) + ": unknown key (see docs/configuration.md)");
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
        const auto v = value.value_exact<std::string>();
        if (!v) errors.push_back(where + ".name = " + show_node(value) + ": expected a string");
        else if (has_control_character(*v)) {
          errors.push_back(where + ".name = " + show_node(value) + ": holds a control character");
        }
        else ls.name = *v;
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
        errors.push_back(where + "." + key_text(name) + ": unknown key (see docs/configuration.md)");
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
  if (toml_text.size() > kMaxConfigBytes) {
    errors.push_back(too_large(source_name, toml_text.size()));
    return false;
  }
  std::string guard_error;
  if (!TomlGuard(toml_text, source_name).check(guard_error)) {
    errors.push_back(guard_error);
    return false;
  }
  toml::parse_result parsed = toml::parse(toml_text, source_name);
  if (!parsed) {
    const auto& e = parsed.error();
    errors.push_back(source_name + ":" + num(e.source().begin.line) + ":" +
                     num(e.source().begin.column) + ": " + std::string(e.description()));
    return false;
  }
  const toml::table& root = parsed.table();
  Config c = default_config();
  std::set<std::string> read;  // schema keys present: applied, or their error reported
  for (const Field& f : schema()) {
    const toml::node* found = find_key(root, f.key);
    if (found == nullptr) continue;  // keep the default
    read.insert(f.key);
    const toml::node& node = *found;
    std::vector<double> values;
    bool type_ok = true;
    if (f.kind == Kind::kString) {
      // A string key may be "" only where its allowed text says so ("... or \"\""): an empty
      // directory, device, line or layer name is a mistake, not "none".
      if (const auto text = node.value_exact<std::string>()) {
        if (text->empty() && std::strstr(f.unit, "\"\"") == nullptr) {
          errors.push_back(std::string(f.key) + " = \"\": empty, allowed " + range_text(f));
        } else if (has_control_character(*text)) {
          errors.push_back(std::string(f.key) + " = " + show_node(node) +
                           ": holds a control character, allowed " + range_text(f));
        } else {
          f.set_text(c, *text);
        }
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
      if (arr == nullptr || arr->empty() || arr->size() > core::kMaxSections) {
        errors.push_back(std::string(f.key) + " = " + show_node(node) + ": must be an array of 1 .. " +
                         num(core::kMaxSections) + " numbers, each " + range_text(f));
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
  if (const toml::node* layers = find_key(root, "grid.layers")) {
    read.insert("grid.layers");
    parse_layers(*layers, c.grid, errors);
  }
  if (const toml::node* classes = find_key(root, "camera.classes")) {
    read.insert("camera.classes");
    parse_camera_classes(*classes, c.camera.classes, errors);
  }
  if (const toml::node* sensors = find_key(root, "ultrasonic.sensors")) {
    read.insert("ultrasonic.sensors");
    parse_range_sensors(*sensors, c.ultrasonic.ism, errors);
  }
  check_keys(root, "", read, errors);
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

namespace {
/// The file's text, at most kMaxConfigBytes: a regular file only, its size checked before it
/// is read, at most the bound + 1 bytes read (a file growing meanwhile, or one whose size
/// fstat does not tell, as in /proc, still stops there). O_NONBLOCK: opening a FIFO must not
/// wait for a writer. False and a message naming the path and the problem.
bool read_config_file(const std::string& path, std::string& text, std::vector<std::string>& errors) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC | O_NOCTTY);
  if (fd < 0) {
    const int e = errno;  // a missing file keeps the short message it always had
    errors.push_back(path + ": cannot read the configuration file" +
                     (e == ENOENT ? std::string() : std::string(": ") + std::strerror(e)));
    return false;
  }
  struct Closer {
    int fd;
    ~Closer() { ::close(fd); }
  } closer{fd};
  struct stat st {};
  if (::fstat(fd, &st) != 0) {
    errors.push_back(path + ": cannot read the configuration file: " + std::strerror(errno));
    return false;
  }
  if (!S_ISREG(st.st_mode)) {
    const char* what = S_ISDIR(st.st_mode)    ? "a directory"
                       : S_ISFIFO(st.st_mode) ? "a FIFO"
                       : S_ISCHR(st.st_mode)  ? "a character device"
                       : S_ISBLK(st.st_mode)  ? "a block device"
                       : S_ISSOCK(st.st_mode) ? "a socket"
                                              : "not a file";
    errors.push_back(path + ": is " + what + "; the configuration must be a regular file");
    return false;
  }
  if (st.st_size > static_cast<off_t>(kMaxConfigBytes)) {
    errors.push_back(too_large(path, static_cast<std::size_t>(st.st_size)));
    return false;
  }
  // The size fstat gives + 1 (to see a file that grew meanwhile), doubled while it fills up,
  // to the bound + 1 at most: a small file costs a small buffer, not a zeroed MiB.
  text.assign(std::max<std::size_t>(4096, static_cast<std::size_t>(st.st_size) + 1), '\0');
  std::size_t total = 0;
  while (true) {
    if (total == text.size()) {
      if (text.size() > kMaxConfigBytes) break;  // bound + 1 bytes read: too large
      text.resize(std::min(2 * text.size(), kMaxConfigBytes + 1));
    }
    const ssize_t n = ::read(fd, &text[total], text.size() - total);
    if (n == 0) break;
    if (n < 0) {
      if (errno == EINTR) continue;
      errors.push_back(path + ": cannot read the configuration file: " + std::strerror(errno));
      return false;
    }
    total += static_cast<std::size_t>(n);
  }
  if (total > kMaxConfigBytes) {  // grew after fstat, or a size fstat did not tell
    errors.push_back(too_large(path, 0));
    return false;
  }
  text.resize(total);
  return true;
}
}  // namespace

bool load_config(const std::string& path, Config& out, std::vector<std::string>& errors) {
  std::string text;
  return read_config_file(path, text, errors) && parse_config(text, path, out, errors);
}

std::vector<ConfigKeyInfo> config_keys() {
  std::vector<ConfigKeyInfo> keys;
  for (const Field& f : schema()) keys.push_back({f.key, kind_name(f.kind), f.min, f.max, range_text(f)});
  return keys;
}

std::string config_value_text(const Config& config, const std::string& key) {
  for (const Field& f : schema()) {
    if (key == f.key) return f.show(config);
  }
  return "";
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
