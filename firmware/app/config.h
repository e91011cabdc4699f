// Daemon configuration: a TOML file validated at start-up against one schema table, which also
// generates docs/configuration.md (`fieldgridd --print-config-reference`). Start-up code: it
// may allocate; nothing here runs in the cycle.
#pragma once

#include <string>
#include <vector>

#include "core/clock.h"
#include "grid/coverage_map.h"
#include "gpio/gpio_config.h"
#include "grid/semantic_grid.h"
#include "ism/implement/implement_footprint.h"
#include "ism/lidar/lidar_downward.h"
#include "ism/lidar/lidar_planar.h"
#include "ism/camera/camera_bbox.h"
#include "ism/camera/camera_contradicting.h"
#include "ism/camera/camera_ipm.h"
#include "ism/ultrasonic/ultrasonic_ipf.h"
#include "j1939/name.h"
#include "pose/ekf.h"

namespace fg::app {

/// The LiDAR on the sensor bus: downward-facing (paper Fig. 2) or planar; disabled unless
/// configured.
struct LidarSettings {
  bool enabled = false;
  int source = -1;  ///< source address of the scan frames, -1 = any
  std::string mounting = "downward";  ///< "downward" (Eq. 3-6) or "planar" (ray model)
  ism::LidarGeometry geometry;
  std::string model = "full";  ///< "full" (Eq. 4-5), "simplified" (Eq. 6), "none" (Fig. 3 right)
  std::string ground_layer;    ///< layer of class 1 (ground), "" = not mapped
  std::string crop_layer;      ///< layer of class 2 (crop)
  std::string obstacle_layer;  ///< layer of class 3 (obstacle)
  double class_probability = 0.8;
  ism::HeightClassifier height;  ///< class of beams sent without one (class byte 0)
  double truncation_sigma = 3.0;
  std::uint16_t max_cells_per_splat = 64;
  // planar
  std::string occupancy_layer;  ///< layer of the planar ray model
  double free_probability = 0.4;
  double hit_probability = 0.7;
  bool no_return_clears = true;
};

/// Ultrasonic / IR cone sensors on the sensor bus (inverse particle filter, paper III.A.3).
struct UltrasonicSettings {
  bool enabled = false;
  int source = -1;  ///< source address of the reading frames, -1 = any
  std::string layer;  ///< grid layer the readings write
  ism::UltrasonicConfig ism;  ///< sensors (from [[ultrasonic.sensors]]), particles, p_occ ...
};

/// One [[camera.classes]] table: a label / detection class and what the camera ISMs do with it.
struct CameraClassSettings {
  int id = 0;                 ///< class id in the label images and detections (1..254)
  std::string layer;          ///< layer of the class, "" = not mapped (cut-off / surface only)
  double probability = 0.7;   ///< ISM probability of a cell showing the class
  bool elevated = false;      ///< stands up from the ground: IPM cut-off behind it (Fig. 6)
  std::string surface;        ///< contradicting IPM: "crop", "ground" or "" (neither)
};

/// The camera on the sensor bus (label images and detection lists, paper III.A.2).
struct CameraSettings {
  bool enabled = false;
  int source = -1;  ///< source address of the image / detection frames, -1 = any
  ism::CameraGeometry geometry;
  std::string plane = "dynamic";  ///< "static" (cell->pixel table) or "dynamic" (per frame)
  double max_range_m = 15.0;
  double free_probability = 0.4;
  bool cut_off = true;
  int cut_off_spread_px = 2;
  std::vector<CameraClassSettings> classes;  ///< start-up only
  bool detections = false;  ///< map detection lists as Gaussian blobs (Fig. 7)
  ism::BboxNoise noise;
  bool use_distance = true;
  double min_confidence = 0.3;
  bool contradicting = false;  ///< contradicting IPM (Eq. 8, Fig. 9)
  double crop_height_m = 0.5;
  double sigma_crop_m = 0.15;
  double sigma_ground_m = 0.05;
  std::string evidence_layer;
  std::string conflict_layer;
};

/// Summaries, section hints, DM1 and the bus-load budget (docs/summaries.md).
struct SummarySettings {
  int coverage_cells = 4;  ///< coverage cells per summary cell side
  core::TimeUs tile_period_us = 500'000;
  core::TimeUs subscription_timeout_us = 10'000'000;
  double bus_budget_percent = 5.0;
  double busy_bus_percent = 70.0;
  std::int32_t bitrate = 250'000;
  core::TimeUs hints_period_us = 200'000;
  core::TimeUs pose_period_us = 200'000;
  core::TimeUs layer_stats_period_us = 1'000'000;
  core::TimeUs hint_latency_us = 1'000'000;
  double hint_processed_fraction = 0.5;
  core::TimeUs sensor_timeout_us = 1'000'000;  ///< DM1: a sensor-bus input this old is missing
};

struct Config {
  j1939::NameFields name;
  std::uint8_t preferred_address = 128;
  core::TimeUs cycle_period_us = 10'000;
  core::TimeUs status_period_us = 200'000;
  core::TimeUs diagnostics_period_us = 1'000'000;
  core::TimeUs process_data_timeout_us = 2'000'000;
  // Input sources (docs/reliability.md, "Sources"): a configured address, or -1 = learned.
  int speed_source = -1;      ///< source address of WBSD / GBSD / MSS
  int heading_source = -1;    ///< source address of heading / rate of turn / attitude
  int implement_source = -1;  ///< source address of process data
  int implement_element = -1; ///< process-data element number of the sections, -1 = any
  int gnss_source = -1;       ///< source address of 129025 / 129029
  // ingest.*_source_name: the node's J1939 NAME (0 = none), wins over the address; parsed from
  // the *_text (hex) by the cross-field check.
  std::uint64_t speed_source_name = 0;
  std::uint64_t heading_source_name = 0;
  std::uint64_t gnss_source_name = 0;
  std::uint64_t implement_source_name = 0;
  std::string speed_source_name_text, heading_source_name_text, gnss_source_name_text,
      implement_source_name_text;
  pose::Ekf::Config pose;
  bool origin_latitude_set = false;   ///< pose.origin_* present: a fixed map origin
  bool origin_longitude_set = false;
  ism::ImplementGeometry implement;
  std::string implement_layer = "processed";  ///< log-odds layer the footprint ISM writes
  grid::GridSpec grid;
  grid::CoverageMap::Config global_map;
  bool global_map_odom = false;             ///< global_map.frame = "odom" (no GNSS)
  std::string global_map_frame_text = "map";  ///< as written, validated cross-field
  core::TimeUs confirm_timeout_us = 2'000'000;  ///< global_map.confirm_timeout_ms
  bool storage_enabled = true;
  std::string storage_directory = "/var/lib/fieldgrid";
  core::TimeUs storage_fsync_interval_us = 500'000;
  core::TimeUs storage_snapshot_interval_us = 300'000'000;
  LidarSettings lidar;
  UltrasonicSettings ultrasonic;
  CameraSettings camera;
  SummarySettings summaries;
  gpio::GpioConfig gpio;  ///< gpio.*: work switch, status LED, watchdog (docs/gpio.md)
};

/// The longest motion one footprint sweep must cover: the pose stage sweeps every cycle, and a
/// cycle up to this late still fits the per-sweep bounds (a later one is capped and counted).
inline constexpr double kLongestSweepS = 0.1;

/// Bits per second of the messages fieldgridd always sends at the configured periods (heartbeat,
/// status, hints, pose, diagnostics, bus and cycle health, DM1, layer statistics), each frame at
/// its worst-case length: what the bus-load budget must hold before any tile is sent.
double periodic_bits_per_s(const Config& c);

/// Defaults: the 12 m / 8-section implement of the reference machine.
Config default_config();

/// The largest configuration text / file accepted (docs/configuration.md).
inline constexpr std::size_t kMaxConfigBytes = 1024 * 1024;

/// Parses and validates TOML text. On failure returns false and appends one message per
/// problem to `errors`, each naming the key, the value and the allowed range (or the parse
/// error with its line). Unknown keys are errors (typos must not pass silently), and so is a
/// quoted key that is not a bare name ("pose.max_speed_mps" = 1 is one key with a dot). The
/// text first passes a lexical guard against toml++ 3.3's defects (docs/configuration.md,
/// "Limits of the TOML reader"). Empty text is valid: every key at its default. Time: linear
/// in the text (at most kMaxConfigBytes) times the schema's key count.
bool parse_config(const std::string& toml_text, const std::string& source_name, Config& out,
                  std::vector<std::string>& errors);

/// Reads `path` and parses it: what the daemon and `--check-config` both do. Errors name the
/// path: missing or unreadable, not a regular file (directory, FIFO, device: never opened for
/// long, never read), larger than kMaxConfigBytes (checked before reading; at most the bound
/// + 1 bytes are read). An empty file is valid (all defaults).
bool load_config(const std::string& path, Config& out, std::vector<std::string>& errors);

/// One row of the schema table, as the reference lists it (for tests and tools).
struct ConfigKeyInfo {
  std::string key;      ///< "pose.max_speed_mps"
  std::string kind;     ///< "integer", "float", "bool", "array of float" or "string"
  double min = 0;       ///< allowed range of numbers
  double max = 0;
  std::string allowed;  ///< allowed text of the reference ("0.5 .. 40 m/s", "a directory path")
};
std::vector<ConfigKeyInfo> config_keys();

/// The value of schema key `key` in `config`, written as the reference writes defaults;
/// "" for a key the schema does not have.
std::string config_value_text(const Config& config, const std::string& key);

/// The downward LiDAR ISM's configuration for `config` (layer names resolved against
/// grid.layers). False and a message naming the key when it cannot be built. Start-up only.
bool lidar_ism_config(const Config& config, ism::DownwardConfig& out, std::string& error);

/// The planar LiDAR ISM's configuration (lidar.mounting = "planar"). As lidar_ism_config.
bool planar_ism_config(const Config& config, ism::PlanarConfig& out, std::string& error);

/// The ultrasonic ISM's configuration (layer name resolved). As lidar_ism_config.
bool ultrasonic_ism_config(const Config& config, ism::UltrasonicConfig& out, std::string& error);

/// The camera ISMs' configurations (layers resolved); false and a message naming the key.
bool camera_ipm_config(const Config& config, ism::IpmConfig& out, std::string& error);
bool camera_bbox_config(const Config& config, ism::BboxConfig& out, std::string& error);
bool camera_contradicting_config(const Config& config, ism::ContradictingConfig& out,
                                 std::string& error);

/// Markdown table of every key: name, type, default, allowed range, unit, meaning.
std::string config_reference_markdown();

}  // namespace fg::app
