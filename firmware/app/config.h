// Daemon configuration: a TOML file validated at start-up against one schema table
// (app/config/schema_*.cc, one row per key), which also generates docs/configuration.md
// (`fieldgridd --print-config-reference`). Start-up code: it may allocate; nothing here runs in
// the cycle.
//
// Naming: Config has one member per TOML section (`config.publish` is [publish]), and a field is
// named after its key (`publish.hints_period_ms` is `config.publish.hints_period_us`). The unit
// suffix names what the field holds: keys in ms or s hold microseconds (`_us`), keys in degrees
// hold radians (`_rad`). A section (or table entry) that a library takes as it is, is that
// library's struct, with the library's member names: [pose] extends pose::Ekf::Config
// (pose.gnss_min_rank is min_gnss_rank), [grid] is grid::GridSpec (grid.size_cells is
// side_cells, [[grid.layers]] are grid::LayerSpec: clamp_min_probability is clamp_min_p ...),
// [implement] extends ism::ImplementGeometry (implement.section_widths_m is section_count +
// section_width_m), [global_map] extends grid::CoverageMap::Config, j1939.name is
// j1939::NameFields and [gpio] is gpio::GpioConfig.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "core/clock.h"
#include "gpio/gpio_config.h"
#include "grid/coverage_map.h"
#include "grid/semantic_grid.h"
#include "io/tile_store.h"
#include "ism/camera/camera_bbox.h"
#include "ism/camera/camera_contradicting.h"
#include "ism/camera/camera_ipm.h"
#include "ism/implement/implement_footprint.h"
#include "ism/lidar/lidar_downward.h"
#include "ism/lidar/lidar_planar.h"
#include "ism/ultrasonic/ultrasonic_ipf.h"
#include "j1939/name.h"
#include "pose/ekf.h"

namespace fg::app {

/// [j1939]: the node's NAME and the address it claims first.
struct J1939Settings {
  std::uint8_t preferred_address = 128;
  j1939::NameFields name;
};

/// [ingest] (docs/reliability.md, "Sources"): where each input group is taken from. An address
/// of -1 = learned; a NAME (0 = none) wins over the address.
struct IngestSettings {
  int speed_source_address = -1;      ///< WBSD / GBSD / MSS
  int heading_source_address = -1;    ///< heading / rate of turn / attitude
  int implement_source_address = -1;  ///< process data
  int gnss_source_address = -1;       ///< 129025 / 129029
  std::uint64_t speed_source_name = 0;
  std::uint64_t heading_source_name = 0;
  std::uint64_t gnss_source_name = 0;
  std::uint64_t implement_source_name = 0;
};

/// [cycle]: the executive's period and the map stage's share of it (docs/performance.md,
/// "Bounded time").
struct CycleSettings {
  core::TimeUs period_us = 10'000;
  double map_budget_percent = 15.0;  ///< sensor ISM work a cycle runs; the rest waits a cycle
  double cost_scale = 1.0;           ///< ECU CPU time / calibration host time of the same work
};

/// [publish]: periods of the messages fieldgridd always sends.
struct PublishSettings {
  core::TimeUs status_period_us = 200'000;
  core::TimeUs diagnostics_period_us = 1'000'000;
  core::TimeUs hints_period_us = 200'000;
  core::TimeUs pose_period_us = 200'000;
  core::TimeUs layer_stats_period_us = 1'000'000;
};

/// [summaries]: the tile view and the bus-load budget (docs/summaries.md).
struct SummarySettings {
  int coverage_cells = 4;  ///< coverage cells per summary cell side
  core::TimeUs tile_period_us = 500'000;
  core::TimeUs subscription_timeout_us = 10'000'000;
  double bus_budget_percent = 5.0;
  double busy_bus_percent = 70.0;
  std::int32_t bitrate = 250'000;
};

/// [hints]: the section hints.
struct HintSettings {
  core::TimeUs latency_us = 1'000'000;
  double processed_fraction = 0.5;
};

/// [diagnostics]: DM1.
struct DiagnosticSettings {
  core::TimeUs sensor_timeout_us = 1'000'000;  ///< a sensor-bus input this old is missing
};

/// [pose]: the estimator's configuration. The origin keys are kept as written; parse_config
/// sets the estimator's `origin` and `has_origin` from them (and the daemon may replace those
/// with the stored origin).
struct PoseSettings : pose::Ekf::Config {
  std::optional<double> origin_latitude_deg;  ///< unset: the first good fix is the origin
  std::optional<double> origin_longitude_deg;
  double origin_height_m = 0.0;
};

/// [implement]: the footprint geometry and the process data it follows.
struct ImplementSettings : ism::ImplementGeometry {
  int element_number = -1;          ///< process-data element number of the sections, -1 = any
  std::string layer = "processed";  ///< log-odds layer the footprint ISM writes
  core::TimeUs process_data_timeout_us = 2'000'000;
};

/// [storage]: persistence of the global processed-area map.
struct StorageSettings {
  bool enabled = true;
  std::string directory = "/var/lib/fieldgrid";
  core::TimeUs fsync_interval_us = 500'000;
  core::TimeUs snapshot_interval_us = 300'000'000;
  std::uint32_t field_archives = 8;      ///< previous fields kept (new field command)
  double new_field_max_speed_mps = 0.5;  ///< a new field is refused while the machine is faster
};

enum class LidarMounting : std::uint8_t { kDownward, kPlanar };

/// [lidar]: the LiDAR on the sensor bus, downward-facing (paper Fig. 2) or planar; disabled
/// unless configured. Its ISM configuration is built at load (Config::resolved).
struct LidarSettings {
  bool enabled = false;
  int source_address = -1;  ///< source address of the scan frames, -1 = any
  std::uint16_t beam_count = sensor::kMaxLidarBeams;
  double scan_rate_hz = 25.0;  ///< scans a second the schedule check plans for
  double start_angle_rad = -2.356194490192345;
  double increment_rad = 0.004363323129985824;
  double max_range_m = 30.0;
  double mount_x_m = 0.0;
  double mount_y_m = 0.0;
  double mount_z_m = 0.0;
  double mount_roll_rad = 0.0;
  double mount_pitch_rad = 0.0;
  double mount_yaw_rad = 0.0;
  double sigma_range_m = 0.02;
  double sigma_pitch_rad = 0.0;
  double sigma_beam_rad = 0.0;
  double sigma_roll_rad = 0.0;
  double sigma_translation_m = 0.0;
  LidarMounting mounting = LidarMounting::kDownward;
  // planar
  std::string occupancy_layer;
  double free_probability = 0.4;
  double hit_probability = 0.7;
  bool no_return_clears = false;
  // downward
  ism::ErrorModel model = ism::ErrorModel::kFull;
  std::string ground_layer;    ///< layer of class 1 (ground), "" = not mapped
  std::string crop_layer;      ///< layer of class 2 (crop)
  std::string obstacle_layer;  ///< layer of class 3 (obstacle)
  double class_probability = 0.8;
  bool classify_by_height = false;  ///< class of beams sent without one (class byte 0)
  double ground_z_m = 0.0;
  double crop_min_height_m = 0.05;
  double obstacle_min_height_m = 1.2;
  double truncation_sigma = 3.0;
  std::uint16_t max_cells_per_splat = 64;
  bool clip_occluded = true;  ///< visibility-aware splat (ism::DownwardConfig)
};

/// One [[ultrasonic.sensors]] table: the n-th is sensor index n of the reading frames.
struct UltrasonicSensorSettings {
  double mount_x_m = 0.0;
  double mount_y_m = 0.0;
  double mount_yaw_rad = 0.0;
  double half_angle_rad = 0.3490658503988659;
  double min_range_m = 0.15;
  double max_range_m = 4.0;
  double sigma_range_m = 0.02;
  double sigma_range_relative = 0.01;
  ism::BearingModel bearing = ism::BearingModel::kUniform;
  double bearing_sigma_rad = 0.17453292519943295;
};

/// [ultrasonic]: ultrasonic / IR cone sensors on the sensor bus (inverse particle filter,
/// paper III.A.3). Its ISM configuration is built at load (Config::resolved).
struct UltrasonicSettings {
  bool enabled = false;
  int source_address = -1;  ///< source address of the reading frames, -1 = any
  std::string layer;        ///< grid layer the readings write
  std::uint32_t particles = 256;
  double reading_rate_hz = 10.0;  ///< readings a second per sensor, for the schedule check
  double occupied_probability = 0.9;
  double free_probability = 0.4;
  bool no_echo_clears = true;
  ism::RangeModel model = ism::RangeModel::kFilter;
  double inject_share = 0.2;  ///< filter: share of an echo's particles drawn fresh
  double jitter_m = 0.02;     ///< filter: roughening of the resampled particles
  std::vector<UltrasonicSensorSettings> sensors =
      std::vector<UltrasonicSensorSettings>(1);  ///< start-up only
};

/// What a class is to the contradicting IPM.
enum class CameraSurface : std::uint8_t { kNone, kCrop, kGround };

/// One [[camera.classes]] table: a label / detection class and what the camera ISMs do with it.
struct CameraClassSettings {
  int id = 0;                ///< class id in the label images and detections (1..254)
  std::string layer;         ///< layer of the class, "" = not mapped (cut-off / surface only)
  double probability = 0.7;  ///< ISM probability of a cell showing the class
  bool elevated = false;     ///< stands up from the ground: IPM cut-off behind it (Fig. 6)
  CameraSurface surface = CameraSurface::kNone;
};

/// [camera]: the camera on the sensor bus (label images and detection lists, paper III.A.2).
/// Its ISM configurations are built at load (Config::resolved).
struct CameraSettings {
  bool enabled = false;
  int source_address = -1;  ///< source address of the image / detection frames, -1 = any
  double fx_px = 138.6;
  double fy_px = 138.6;
  double cx_px = 79.5;
  double cy_px = 59.5;
  std::uint16_t width_px = sensor::kMaxLabelWidth;
  std::uint16_t height_px = sensor::kMaxLabelHeight;
  double image_rate_hz = 5.0;       ///< label images a second the schedule check plans for
  double detection_rate_hz = 10.0;  ///< detection lists a second (camera.detections)
  double mount_x_m = 1.0;
  double mount_y_m = 0.0;
  double mount_z_m = 2.0;
  double mount_roll_rad = 0.0;
  double mount_pitch_rad = 0.4363323129985824;
  double mount_yaw_rad = 0.0;
  ism::PlaneMode plane = ism::PlaneMode::kDynamic;
  double max_range_m = 15.0;
  double free_probability = 0.4;
  bool cut_off = true;
  int cut_off_spread_px = 2;
  std::vector<CameraClassSettings> classes;  ///< start-up only
  bool detections = false;                   ///< map detection lists as Gaussian blobs (Fig. 7)
  double detection_sigma_range_m = 0.1;
  double detection_sigma_range_per_m = 0.05;
  double detection_sigma_angle_rad = 0.01;
  double detection_sigma_angle_per_rad = 0.05;
  bool use_distance = true;
  double min_confidence = 0.3;
  bool contradicting = false;  ///< contradicting IPM (Eq. 8, Fig. 9)
  double crop_height_m = 0.5;
  double sigma_crop_m = 0.15;
  double sigma_ground_m = 0.05;
  std::string evidence_layer;
  std::string conflict_layer;
};

/// global_map.frame: "map" = ENU at the GNSS datum, "odom" = a machine without GNSS.
enum class MapFrame : std::uint8_t { kMap, kOdom };

/// [global_map]: the global processed-area map.
/// A global layer's tile encoding as configured: auto = probability8 for a log_odds layer,
/// mass8 for an evidence layer.
enum class GlobalEncoding : std::uint8_t { kAuto, kProbability8, kLogOdds16, kMass8 };

/// One [[global_map.layers]] table: a grid layer kept beyond the window in the tile store
/// (docs/maps.md): what the ECU saw there, and a prior imported for it.
struct GlobalLayerSettings {
  std::string layer;          ///< a [[grid.layers]] name
  bool write = true;          ///< the ECU stores what it saw; false: the prior only
  bool cache = false;         ///< at max_tiles, drop the farthest stored tile instead of refusing
  double resolution_m = 0.0;  ///< 0: the grid's
  GlobalEncoding encoding = GlobalEncoding::kAuto;
  int max_tiles = 16384;  ///< per kind (seen, prior): bounds the layer's disk use
  /// Resolved at load: the encoding of the layer's tiles.
  io::TileEncoding tile_encoding = io::TileEncoding::kProbability8;
};

struct GlobalMapSettings : grid::CoverageMap::Config {
  MapFrame frame = MapFrame::kMap;
  core::TimeUs confirm_timeout_us = 2'000'000;
  double tile_margin_m = 10.0;           ///< tiles loaded this far beyond the window
  core::TimeUs tile_flush_us = 500'000;  ///< a changed tile is written at least this often
  double delivery_bus_percent = 10.0;    ///< share of the bit rate for transfers to us
  std::vector<GlobalLayerSettings> layers;
};

inline constexpr int kMaxCanopenSensors = 8;     ///< canopen::RemoteNodes::kMaxNodes
inline constexpr int kMaxPdoMappingEntries = 8;  ///< canopen::PdoMapping::kMaxEntries

/// What a CANopen sensor node is to the ECU (docs/canopen.md, "CANopen sensors").
enum class CanopenSensorKind : std::uint8_t {
  kInclinometer,  ///< CiA 410: its slopes are the pose's pitch and roll
  kDistance,  ///< a distance (ultrasonic / IR) sensor: readings of an [[ultrasonic.sensors]] cone
};

/// One [[canopen.sensors]] table: a node on the sensor bus the ECU starts, watches and takes
/// the TPDO of.
struct CanopenSensorSettings {
  int node_id = 0;
  CanopenSensorKind kind = CanopenSensorKind::kInclinometer;
  int tpdo_cob_id = 0;  ///< 0: 180h + node id (TPDO1)
  /// The TPDO's mapping as the sensor's EDS lists it (1A0xh, index << 16 | sub << 8 | bits);
  /// count 0: the kind's default (canopen_default_mapping).
  std::array<std::uint32_t, kMaxPdoMappingEntries> mapping{};
  std::uint8_t mapping_count = 0;
  core::TimeUs heartbeat_timeout_us = 1'500'000;   ///< 0: the heartbeat is not watched
  double resolution_rad = 0.00017453292519943296;  ///< inclinometer: a slope's count, 0.01 deg
  double mount_yaw_rad = 0.0;   ///< inclinometer: its x axis, counter-clockwise from forward
  int ultrasonic_sensor = 0;    ///< distance: the [[ultrasonic.sensors]] index of its cone
  int distance_index = 0x9130;  ///< distance: the object of the distance (CiA 404 AI input PV)
  int distance_subindex = 1;
  double distance_scale_m = 0.001;  ///< distance: metres per count
};

/// [canopen]: the ECU as a CANopen node on the sensor bus (docs/canopen.md).
struct CanopenSettings {
  bool enabled = false;
  std::uint8_t node_id = 16;
  core::TimeUs heartbeat_period_us = 1'000'000;  ///< 1017h; 0 = no heartbeat
  core::TimeUs unlock_timeout_us = 60'000'000;   ///< how long a written unlock key holds
  double write_max_speed_mps = 0.1;              ///< faster: configuration writes are refused
  std::vector<CanopenSensorSettings> sensors;    ///< start-up only; none by default
};

/// Not keys: what parse_config builds once from the validated keys, layer names resolved to
/// grid layers. Each is set while its sensor (and option) is enabled; the channels construct
/// their ISMs from these.
struct ResolvedConfig {
  ism::DownwardConfig lidar_downward;  ///< lidar.mounting = "downward"
  ism::PlanarConfig lidar_planar;      ///< lidar.mounting = "planar"
  ism::UltrasonicConfig ultrasonic;
  ism::IpmConfig camera_ipm;
  ism::BboxConfig camera_bbox;                    ///< camera.detections
  ism::ContradictingConfig camera_contradicting;  ///< camera.contradicting
};

/// [vt]: the tractor's Universal Terminal (ISO 11783-6; docs/isobus-vt.md).
struct VtSettings {
  bool enabled = false;
  std::string object_pool = "/usr/share/fieldgrid/vt/default.fgvp";  ///< `fieldgrid vt pool`
  double picture_cell_m = 2.0;      ///< one coverage-picture cell on the ground
  double bus_budget_percent = 5.0;  ///< commands to the VT and their responses
  double upload_bus_percent = 25.0;  ///< the pool's transfer, once per pool version
};

/// [tc]: the tractor's task controller (ISO 11783-10; docs/isobus-tc.md).
struct TcSettings {
  bool enabled = false;
  double bus_budget_percent = 3.2;  ///< values, answers and acknowledgements to the TC
};

struct Config {
  J1939Settings j1939;
  IngestSettings ingest;
  CycleSettings cycle;
  PublishSettings publish;
  SummarySettings summaries;
  HintSettings hints;
  DiagnosticSettings diagnostics;
  PoseSettings pose;
  ImplementSettings implement;
  grid::GridSpec grid;
  StorageSettings storage;
  LidarSettings lidar;
  UltrasonicSettings ultrasonic;
  CameraSettings camera;
  GlobalMapSettings global_map;
  gpio::GpioConfig gpio;  ///< gpio.*: work switch, status LED, watchdog (docs/gpio.md)
  CanopenSettings canopen;
  VtSettings vt;
  TcSettings tc;
  ResolvedConfig resolved;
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
/// "Limits of the TOML reader"). Empty text is valid: every key at its default. On success
/// `out.resolved` holds the enabled sensors' ISM configurations. Time: linear in the text (at
/// most kMaxConfigBytes) times the schema's key count.
bool parse_config(const std::string& toml_text, const std::string& source_name, Config& out,
                  std::vector<std::string>& errors);

/// Reads `path` and parses it: what the daemon and `--check-config` both do. Errors name the
/// path: missing or unreadable, not a regular file (directory, FIFO, device: never opened for
/// long, never read), larger than kMaxConfigBytes (checked before reading; at most the bound
/// + 1 bytes are read). An empty file is valid (all defaults).
bool load_config(const std::string& path, Config& out, std::vector<std::string>& errors);

/// One row of the schema table, as the reference lists it (for tests and tools).
struct ConfigKeyInfo {
  std::string key;   ///< "pose.max_speed_mps"
  std::string kind;  ///< "integer", "float", "bool", "array of float" or "string"
  double min = 0;    ///< allowed range of numbers
  double max = 0;
  std::string allowed;  ///< allowed text of the reference ("0.5 .. 40 m/s", "a directory path")
};
std::vector<ConfigKeyInfo> config_keys();

/// The value of schema key `key` in `config`, written as the reference writes defaults;
/// "" for a key the schema does not have.
std::string config_value_text(const Config& config, const std::string& key);

/// Markdown tables of every key (name, type, default, allowed range, meaning), then of the
/// keys of each array of tables.
std::string config_reference_markdown();

}  // namespace fg::app
