#include "app/config/resolve.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>

#include "app/config/schema.h"
#include "app/cost_model.h"
#include "canopen/remote_nodes.h"
#include "io/global_map.h"

namespace fg::app::schema {
namespace {

/// Index of the grid layer called `name`, -1 if there is none.
int layer_named(const Config& c, const std::string& name) {
  for (int i = 0; i < c.grid.layer_count; ++i) {
    if (c.grid.layers[static_cast<std::size_t>(i)].name == name) return i;
  }
  return -1;
}

std::string not_a_layer(const std::string& key, const std::string& name) {
  return key + " = \"" + name + "\": not a layer of grid.layers";
}

void check_implement_layer(const Config& c, std::vector<std::string>& errors) {
  const int layer = layer_named(c, c.implement.layer);
  if (layer < 0 ||
      c.grid.layers[static_cast<std::size_t>(layer)].kind != grid::LayerKind::kLogOdds) {
    errors.push_back("implement.layer = \"" + c.implement.layer +
                     "\": must name a log_odds layer of grid.layers");
    return;
  }
  // A swept cell must read as processed, and its value must lie inside the layer's clamps.
  const grid::LayerSpec& ls = c.grid.layers[static_cast<std::size_t>(layer)];
  const double p = c.implement.processed_probability;
  if (p < ls.occupied_p || p > ls.clamp_max_p) {
    errors.push_back("implement.processed_probability = " + num(p) + ": allowed " +
                     num(ls.occupied_p) + " .. " + num(ls.clamp_max_p) +
                     " (the occupied_probability .. clamp_max_probability of layer \"" + ls.name +
                     "\")");
  }
}

void check_bus_budget(const Config& c, std::vector<std::string>& errors) {
  const double periodic_percent = 100.0 * periodic_bits_per_s(c) / c.summaries.bitrate;
  if (periodic_percent >= c.summaries.bus_budget_percent) {
    errors.push_back("summaries.bus_budget_percent = " + num(c.summaries.bus_budget_percent) +
                     ": the periodic messages alone (heartbeat and the publish.* periods) need " +
                     num(std::ceil(periodic_percent * 10.0) / 10.0) +
                     " % of the bus; allowed: more than that, or longer publish.* periods");
  }
}

void check_global_map(const Config& c, std::vector<std::string>& errors) {
  if (c.global_map.frame == MapFrame::kOdom && c.storage.enabled) {
    errors.push_back(
        "global_map.frame = \"odom\" with storage.enabled = true: an odom map "
        "cannot be restored (every run starts a new odom frame); set "
        "storage.enabled = false, or use \"map\" with GNSS");
  }
  const auto cells =
      static_cast<std::int64_t>(c.global_map.width_cells) * c.global_map.height_cells;
  if (cells > grid::CoverageMap::kMaxCells) {
    errors.push_back(
        "global_map.width_cells x global_map.height_cells = " + num(static_cast<double>(cells)) +
        ": exceeds the capacity of " + num(grid::CoverageMap::kMaxCells) + " cells");
  }
}

/// [[global_map.layers]]: each a grid layer once, not the processed layer (it has the
/// pass-count map), in the "map" frame with storage on; the encoding fits the layer's kind;
/// resolution 0 = the grid's; max_tiles must hold the window's neighbourhood.
void resolve_global_layers(Config& c, std::vector<std::string>& errors) {
  for (std::size_t k = 0; k < c.global_map.layers.size(); ++k) {
    GlobalLayerSettings& g = c.global_map.layers[k];
    const std::string where = "global_map.layers[" + num(static_cast<double>(k)) + "]";
    int index = -1;
    for (int l = 0; l < c.grid.layer_count; ++l)
      if (c.grid.layers[static_cast<std::size_t>(l)].name == g.layer) index = l;
    if (index < 0) {
      errors.push_back(where + ".layer = \"" + g.layer + "\": not a [[grid.layers]] name");
      continue;
    }
    const bool evidence =
        c.grid.layers[static_cast<std::size_t>(index)].kind == grid::LayerKind::kEvidence;
    switch (g.encoding) {
      case GlobalEncoding::kAuto:
        g.tile_encoding = evidence ? io::TileEncoding::kMass8 : io::TileEncoding::kProbability8;
        break;
      case GlobalEncoding::kProbability8: g.tile_encoding = io::TileEncoding::kProbability8; break;
      case GlobalEncoding::kLogOdds16: g.tile_encoding = io::TileEncoding::kLogOdds16; break;
      case GlobalEncoding::kMass8: g.tile_encoding = io::TileEncoding::kMass8; break;
    }
    if (evidence != (g.tile_encoding == io::TileEncoding::kMass8)) {
      errors.push_back(where + ".encoding: layer \"" + g.layer + "\" is " +
                       (evidence ? "an evidence layer; allowed: \"mass8\" or \"auto\""
                                 : "a log_odds layer; allowed: \"probability8\", "
                                   "\"log_odds16\" or \"auto\""));
    }
    if (g.layer == c.implement.layer) {
      errors.push_back(where + ".layer = \"" + g.layer +
                       "\": the implement's processed layer is global already (the pass-count "
                       "map); allowed: another log_odds layer");
    }
    for (std::size_t j = 0; j < k; ++j)
      if (c.global_map.layers[j].layer == g.layer)
        errors.push_back(where + ".layer = \"" + g.layer + "\": already global_map.layers[" +
                         num(static_cast<double>(j)) + "]");
    if (g.resolution_m == 0.0) g.resolution_m = c.grid.resolution_m;
    if (g.resolution_m < 0.01) {
      errors.push_back(where + ".resolution_m = " + num(g.resolution_m) +
                       ": allowed 0 (the grid's) or 0.01 .. 5 m");
    }
    const double resident = static_cast<double>(
        io::GlobalMap::resident_tiles_max(c.grid, g.resolution_m, c.global_map.tile_margin_m));
    if (g.resolution_m >= 0.01 && static_cast<double>(g.max_tiles) < resident) {
      errors.push_back(where + ".max_tiles = " + num(g.max_tiles) +
                       ": the window's neighbourhood needs up to " + num(resident) +
                       " resident tiles; allowed: at least that");
    }
  }
  if (c.global_map.layers.empty()) return;
  if (c.global_map.frame != MapFrame::kMap || !c.storage.enabled) {
    errors.push_back(
        "global_map.layers: need global_map.frame = \"map\" and storage.enabled = true (tiles "
        "are stored in the map frame, at the GNSS datum)");
  }
}

/// The footprint ISM bounds its cost per section; a config must not be able to exceed it.
void check_section_bound(const Config& c, std::vector<std::string>& errors) {
  const double finest = std::min(c.grid.resolution_m, c.global_map.resolution_m);
  const double step_m = c.pose.max_speed_mps * kLongestSweepS;
  for (unsigned s = 0; s < c.implement.section_count; ++s) {
    const double w = c.implement.section_width_m[s];
    const double cells_per_step = (w + 2 * finest) * (step_m + 2 * finest) / (finest * finest);
    if (cells_per_step > static_cast<double>(ism::ImplementFootprint::kMaxCellsPerSection)) {
      errors.push_back("implement.section_widths_m[" + num(s) + "] = " + num(w) +
                       ": with pose.max_speed_mps = " + num(c.pose.max_speed_mps) + " and a " +
                       num(finest) + " m cell one sweep could touch " +
                       num(std::ceil(cells_per_step)) + " cells, over the per-section bound of " +
                       num(ism::ImplementFootprint::kMaxCellsPerSection));
      return;
    }
  }
}

/// All sections of one sweep form one patch of the local layer.
void check_patch_capacity(const Config& c, std::vector<std::string>& errors) {
  double total_m = 0.0;
  for (unsigned s = 0; s < c.implement.section_count; ++s)
    total_m += c.implement.section_width_m[s];
  const double step_m = c.pose.max_speed_mps * kLongestSweepS;
  const double res = c.grid.resolution_m;
  const double patch_cells = (total_m + 2 * res) * (step_m + 2 * res) / (res * res);
  if (patch_cells > static_cast<double>(grid::IsmPatch::kMaxCells)) {
    errors.push_back("implement.section_widths_m: a " + num(total_m) +
                     " m implement with pose.max_speed_mps = " + num(c.pose.max_speed_mps) +
                     " could sweep " + num(std::ceil(patch_cells)) +
                     " cells of grid.resolution_m = " + num(res) +
                     " in one cycle, over the patch capacity of " + num(grid::IsmPatch::kMaxCells));
  }
}

void check_origin(const PoseSettings& p, std::vector<std::string>& errors) {
  if (p.origin_latitude_deg.has_value() != p.origin_longitude_deg.has_value()) {
    errors.push_back(std::string("pose.origin_") +
                     (p.origin_latitude_deg.has_value() ? "longitude" : "latitude") +
                     "_deg: missing; a fixed map origin needs both pose.origin_latitude_deg and "
                     "pose.origin_longitude_deg");
  }
}

// --- The ISM configurations: false and a message naming the key when one cannot be built ----

ism::LidarGeometry lidar_geometry(const LidarSettings& l) {
  ism::LidarGeometry g;  // min_range_m is the library's
  g.start_angle_rad = l.start_angle_rad;
  g.angle_increment_rad = l.increment_rad;
  g.beam_count = l.beam_count;
  g.mount = {l.mount_x_m,      l.mount_y_m,       l.mount_z_m,
             l.mount_roll_rad, l.mount_pitch_rad, l.mount_yaw_rad};
  g.noise.sigma_s_m = l.sigma_range_m;
  g.noise.sigma_phi_rad = l.sigma_pitch_rad;
  g.noise.sigma_gamma_rad = l.sigma_beam_rad;
  g.noise.sigma_xi_rad = l.sigma_roll_rad;
  g.noise.sigma_x_m = g.noise.sigma_y_m = g.noise.sigma_z_m = l.sigma_translation_m;
  g.max_range_m = l.max_range_m;
  return g;
}

bool build_lidar_downward(const Config& c, ism::DownwardConfig& out, std::string& error) {
  const LidarSettings& l = c.lidar;
  out = ism::DownwardConfig{};
  out.geometry = lidar_geometry(l);
  out.model = l.model;
  out.truncation_sigma = l.truncation_sigma;
  out.max_cells_per_splat = l.max_cells_per_splat;
  out.clip_occluded = l.clip_occluded;
  out.height.enabled = l.classify_by_height;
  out.height.ground_z_m = l.ground_z_m;
  out.height.crop_min_m = l.crop_min_height_m;
  out.height.obstacle_min_m = l.obstacle_min_height_m;
  if (l.classify_by_height && !(l.crop_min_height_m < l.obstacle_min_height_m)) {
    error = "lidar.obstacle_min_height_m = " + num(l.obstacle_min_height_m) +
            ": must exceed lidar.crop_min_height_m = " + num(l.crop_min_height_m);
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
      error = not_a_layer(classes[k].first, name);
      return false;
    }
    ism::LidarClass& e = out.classes.entries[static_cast<std::size_t>(out.classes.count++)];
    e.class_id = static_cast<std::uint8_t>(k + 1);
    e.layer = static_cast<std::int8_t>(layer);
    e.probability = l.class_probability;
  }
  if (out.classes.count == 0) {
    error =
        "lidar.enabled = true: map at least one of lidar.ground_layer, lidar.crop_layer, "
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

bool build_lidar_planar(const Config& c, ism::PlanarConfig& out, std::string& error) {
  const LidarSettings& l = c.lidar;
  out = ism::PlanarConfig{};
  out.geometry = lidar_geometry(l);
  out.layer = layer_named(c, l.occupancy_layer);
  if (out.layer < 0) {
    error = not_a_layer("lidar.occupancy_layer", l.occupancy_layer);
    return false;
  }
  out.p_free = l.free_probability;
  out.p_occ = l.hit_probability;
  out.no_return_clears = l.no_return_clears;
  out.resolution_m = c.grid.resolution_m;
  std::string why;
  if (!ism::PlanarLidarIsm::validate(out, why)) {
    error = "lidar: " + why;
    return false;
  }
  return true;
}

bool build_ultrasonic(const Config& c, ism::UltrasonicConfig& out, std::string& error) {
  const UltrasonicSettings& u = c.ultrasonic;
  out = ism::UltrasonicConfig{};
  out.sensor_count = static_cast<int>(u.sensors.size());  // at most kMaxRangeSensors (its table)
  for (std::size_t k = 0; k < u.sensors.size(); ++k) {
    const UltrasonicSensorSettings& s = u.sensors[k];
    ism::RangeSensorModel& m = out.sensors[k];
    m = ism::RangeSensorModel{};
    m.mount = {s.mount_x_m, s.mount_y_m, s.mount_yaw_rad};
    m.half_angle_rad = s.half_angle_rad;
    m.min_range_m = s.min_range_m;
    m.max_range_m = s.max_range_m;
    m.sigma_range_abs_m = s.sigma_range_m;
    m.sigma_range_rel = s.sigma_range_relative;
    m.bearing = s.bearing;
    m.bearing_sigma_rad = s.bearing_sigma_rad;
  }
  out.particles = u.particles;
  out.p_occ = u.occupied_probability;
  out.p_free = u.free_probability;
  out.no_echo_clears = u.no_echo_clears;
  out.model = u.model;
  out.inject_share = u.inject_share;
  out.jitter_m = u.jitter_m;
  out.layer = layer_named(c, u.layer);
  if (out.layer < 0) {
    error = not_a_layer("ultrasonic.layer", u.layer);
    return false;
  }
  std::string why;
  if (!ism::UltrasonicIpfIsm::validate(out, why)) {
    error = "ultrasonic: " + why;
    return false;
  }
  return true;
}

ism::CameraGeometry camera_geometry(const CameraSettings& s) {
  ism::CameraGeometry g;
  g.intrinsics = {s.fx_px, s.fy_px, s.cx_px, s.cy_px, s.width_px, s.height_px};
  g.mount = {s.mount_x_m,      s.mount_y_m,       s.mount_z_m,
             s.mount_roll_rad, s.mount_pitch_rad, s.mount_yaw_rad};
  return g;
}

/// [[camera.classes]] as the ISMs' table; false and a message for an unknown layer.
bool camera_class_table(const Config& c, ism::CameraClassTable& out, std::string& error) {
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
        error = not_a_layer("camera.classes[" + num(static_cast<double>(k)) + "].layer", s.layer);
        return false;
      }
      e.layer = static_cast<std::int8_t>(l);
    }
  }
  return true;
}

bool build_camera_ipm(const Config& c, ism::IpmConfig& out, std::string& error) {
  out = ism::IpmConfig{};
  out.camera = camera_geometry(c.camera);
  if (c.camera.classes.empty()) {
    error = "camera.enabled = true: needs at least one [[camera.classes]] table";
    return false;
  }
  out.plane = c.camera.plane;
  if (!camera_class_table(c, out.classes, error)) return false;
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

bool build_camera_bbox(const Config& c, ism::BboxConfig& out, std::string& error) {
  out = ism::BboxConfig{};
  out.camera = camera_geometry(c.camera);
  out.plane = c.camera.plane;
  if (!camera_class_table(c, out.classes, error)) return false;
  out.noise = {c.camera.detection_sigma_range_m, c.camera.detection_sigma_range_per_m,
               c.camera.detection_sigma_angle_rad, c.camera.detection_sigma_angle_per_rad};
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

bool build_camera_contradicting(const Config& c, ism::ContradictingConfig& out,
                                std::string& error) {
  out = ism::ContradictingConfig{};
  out.camera = camera_geometry(c.camera);
  out.plane = c.camera.plane;
  out.crop_classes.count = out.ground_classes.count = 0;
  for (const CameraClassSettings& s : c.camera.classes) {
    if (s.surface == CameraSurface::kNone) continue;
    ism::ClassList& list =
        s.surface == CameraSurface::kCrop ? out.crop_classes : out.ground_classes;
    list.ids[static_cast<std::size_t>(list.count++)] = static_cast<std::uint8_t>(s.id);
  }
  out.crop_height_m = c.camera.crop_height_m;
  out.sigma_crop_m = c.camera.sigma_crop_m;
  out.sigma_ground_m = c.camera.sigma_ground_m;
  out.max_range_m = c.camera.max_range_m;
  out.lut_resolution_m = c.grid.resolution_m / 2;
  out.evidence_layer = layer_named(c, c.camera.evidence_layer);
  if (out.evidence_layer < 0) {
    error = not_a_layer("camera.evidence_layer", c.camera.evidence_layer);
    return false;
  }
  if (!c.camera.conflict_layer.empty()) {
    out.conflict_layer = layer_named(c, c.camera.conflict_layer);
    if (out.conflict_layer < 0) {
      error = not_a_layer("camera.conflict_layer", c.camera.conflict_layer);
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

void resolve_camera(Config& c, std::vector<std::string>& errors) {
  std::string why;
  ResolvedConfig& r = c.resolved;
  if (!build_camera_ipm(c, r.camera_ipm, why)) {
    errors.push_back(why);
  } else if (c.camera.detections && !build_camera_bbox(c, r.camera_bbox, why)) {
    errors.push_back(why);
  } else if (c.camera.contradicting &&
             !build_camera_contradicting(c, r.camera_contradicting, why)) {
    errors.push_back(why);
  }
}

void resolve_lidar(Config& c, std::vector<std::string>& errors) {
  std::string why;
  const bool ok = c.lidar.mounting == LidarMounting::kDownward
                      ? build_lidar_downward(c, c.resolved.lidar_downward, why)
                      : build_lidar_planar(c, c.resolved.lidar_planar, why);
  if (!ok) errors.push_back(why);
}

std::string hex(std::uint32_t v) {
  char text[16];
  std::snprintf(text, sizeof text, "0x%X", v);
  return text;
}

/// [[canopen.sensors]]: the defaults that depend on the node (COB-id, mapping) filled in, and
/// every table checked against the node's other keys and the tables before it.
void resolve_canopen_sensors(Config& c, std::vector<std::string>& errors) {
  std::vector<CanopenSensorSettings>& sensors = c.canopen.sensors;
  if (!sensors.empty() && !c.canopen.enabled) {
    errors.push_back("canopen.sensors: needs canopen.enabled = true (and a --sensor channel)");
    return;
  }
  int inclinometers = 0;
  for (std::size_t k = 0; k < sensors.size(); ++k) {
    CanopenSensorSettings& s = sensors[k];
    const std::string where = "canopen.sensors[" + num(static_cast<double>(k)) + "]";
    const auto id = static_cast<std::uint32_t>(s.node_id);
    if (s.tpdo_cob_id == 0) s.tpdo_cob_id = static_cast<int>(canopen::kTpdo1Base + id);
    if (s.node_id == c.canopen.node_id) {
      errors.push_back(where + ".node_id = " + num(s.node_id) + ": canopen.node_id is the ECU's");
    }
    if (s.tpdo_cob_id < 0x181 || s.tpdo_cob_id > 0x57F) {
      errors.push_back(where + ".tpdo_cob_id = " + hex(static_cast<std::uint32_t>(s.tpdo_cob_id)) +
                       ": allowed 0x181 .. 0x57F (the PDO COB-ids)");
    }
    for (std::size_t j = 0; j < k; ++j) {
      if (sensors[j].node_id == s.node_id || sensors[j].tpdo_cob_id == s.tpdo_cob_id) {
        errors.push_back(where + ": node_id " + num(s.node_id) + " / tpdo_cob_id " +
                         hex(static_cast<std::uint32_t>(s.tpdo_cob_id)) +
                         " already used by canopen.sensors[" + num(static_cast<double>(j)) + "]");
      }
    }
    const bool inclinometer = s.kind == CanopenSensorKind::kInclinometer;
    const auto distance_entry = static_cast<std::uint32_t>(s.distance_index) << 16 |
                                static_cast<std::uint32_t>(s.distance_subindex) << 8 | 32u;
    if (s.mapping_count == 0) {  // the kind's default: CiA 410's TPDO1, or a 32-bit distance
      s.mapping = inclinometer
                      ? std::array<std::uint32_t, kMaxPdoMappingEntries>{0x60100010, 0x60200010}
                      : std::array<std::uint32_t, kMaxPdoMappingEntries>{distance_entry};
      s.mapping_count = inclinometer ? 2 : 1;
    }
    canopen::PdoMapping mapping;
    if (!mapping.set(s.mapping.data(), s.mapping_count)) {
      errors.push_back(where + ".mapping: each entry 8, 16 or 32 bits long (its low byte), " +
                       "64 bits in all at most");
      continue;
    }
    int bits = 0;
    if (inclinometer) {
      ++inclinometers;
      const bool slopes16 =
          mapping.offset_of(0x6010, 0, bits) >= 0 && mapping.offset_of(0x6020, 0, bits) >= 0;
      const bool slopes32 =
          mapping.offset_of(0x6110, 0, bits) >= 0 && mapping.offset_of(0x6120, 0, bits) >= 0;
      if (!slopes16 && !slopes32) {
        errors.push_back(where + ".mapping: an inclinometer's TPDO must map the slopes, " +
                         "6010h and 6020h (16 bit) or 6110h and 6120h (32 bit)");
      }
      if (inclinometers == 2) {
        errors.push_back(where + ": a second inclinometer; the pose takes one attitude source");
      }
    } else {
      if (mapping.offset_of(static_cast<std::uint16_t>(s.distance_index),
                            static_cast<std::uint8_t>(s.distance_subindex), bits) < 0 ||
          bits == 8) {
        errors.push_back(where + ".mapping: does not map the distance " +
                         hex(static_cast<std::uint32_t>(s.distance_index)) + ":" +
                         num(s.distance_subindex) + " as 16 or 32 bits (distance_index, " +
                         "distance_subindex)");
      }
      if (!c.ultrasonic.enabled ||
          s.ultrasonic_sensor >= static_cast<int>(c.ultrasonic.sensors.size())) {
        errors.push_back(where + ".ultrasonic_sensor = " + num(s.ultrasonic_sensor) +
                         ": must be a sensor of [[ultrasonic.sensors]] (0 .. " +
                         num(static_cast<double>(c.ultrasonic.sensors.size()) - 1) +
                         ") with ultrasonic.enabled = true");
      }
    }
  }
}

}  // namespace

void check_and_resolve(Config& c, std::vector<std::string>& errors) {
  std::string grid_error;
  if (!grid::validate(c.grid, grid_error)) errors.push_back(grid_error);
  check_implement_layer(c, errors);
  check_bus_budget(c, errors);
  check_global_map(c, errors);
  check_section_bound(c, errors);
  if (c.camera.enabled) resolve_camera(c, errors);
  if (c.ultrasonic.enabled) {
    std::string why;
    if (!build_ultrasonic(c, c.resolved.ultrasonic, why)) errors.push_back(why);
  }
  resolve_canopen_sensors(c, errors);
  resolve_global_layers(c, errors);
  gpio::validate(c.gpio, errors);
  check_origin(c.pose, errors);
  if (c.lidar.enabled) resolve_lidar(c, errors);
  check_patch_capacity(c, errors);
  if (errors.empty()) check_schedule(c, errors);  // from the resolved sensors
  // The estimator's origin: both coordinates, or the first good fix.
  c.pose.has_origin =
      c.pose.origin_latitude_deg.has_value() && c.pose.origin_longitude_deg.has_value();
  c.pose.origin = {c.pose.origin_latitude_deg.value_or(0.0),
                   c.pose.origin_longitude_deg.value_or(0.0), c.pose.origin_height_m};
}

}  // namespace fg::app::schema
