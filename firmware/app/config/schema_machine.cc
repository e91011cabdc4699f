// Schema rows of the machine: [pose], [implement], [grid] with [[grid.layers]], [storage].
#include "app/config/schema.h"

namespace fg::app::schema {

std::vector<Row<Config>> pose_keys() {
  return {
      number(
          "pose.speed_timeout_ms", 100, 10000, kMs,
          "Speed older than this invalidates the pose: mapping stops (fault counted).",
          [](auto& c) -> auto& { return c.pose.speed_timeout_us; }),
      number(
          "pose.heading_timeout_ms", 100, 10000, kMs,
          "Heading older than this invalidates the pose: mapping stops (fault counted).",
          [](auto& c) -> auto& { return c.pose.heading_timeout_us; }),
      number(
          "pose.yaw_rate_timeout_ms", 20, 5000, kMs,
          "A rate of turn (127251) older than this is not used for prediction.",
          [](auto& c) -> auto& { return c.pose.yaw_rate_timeout_us; }),
      number(
          "pose.attitude_timeout_ms", 20, 5000, kMs,
          "Pitch / roll (127257) older than this count as missing (flat, larger sigma).",
          [](auto& c) -> auto& { return c.pose.attitude_timeout_us; }),
      number(
          "pose.max_speed_mps", 0.5, 40, kMps,
          "Faster speed readings are rejected (counted); also bounds one footprint sweep.",
          [](auto& c) -> auto& { return c.pose.max_speed_mps; }),
      number(
          "pose.speed_sigma_wheel_mps", 0.001, 5, kMps,
          "1-sigma of wheel-based speed (WBSD; slip).",
          [](auto& c) -> auto& { return c.pose.speed_sigma_wheel_mps; }),
      number(
          "pose.speed_sigma_ground_mps", 0.001, 5, kMps,
          "1-sigma of ground-based speed (GBSD, radar).",
          [](auto& c) -> auto& { return c.pose.speed_sigma_ground_mps; }),
      number(
          "pose.heading_sigma_deg", 0.01, 20, kDeg, "1-sigma of true heading (127250).",
          [](auto& c) -> auto& { return c.pose.heading_sigma_rad; }),
      number(
          "pose.gnss_min_rank", 1, 5, kNone,
          "Worst fix that moves map->odom: 1 GNSS, 2 DGNSS, 3 precise, 4 RTK float, 5 RTK fixed.",
          [](auto& c) -> auto& { return c.pose.min_gnss_rank; }),
      number(
          "pose.gnss_sigma_rtk_fixed_m", 0.001, 10, kM,
          "1-sigma of an RTK fixed position (others: float 0.3, precise 0.5, DGNSS 0.7, GNSS 2.5; "
          "x HDOP when > 1).",
          [](auto& c) -> auto& { return c.pose.gnss_sigma_rtk_fixed_m; }),
      number(
          "pose.antenna_x_m", -20, 20, kM, "GNSS antenna ahead of the reference point.",
          [](auto& c) -> auto& { return c.pose.antenna_x_m; }),
      number(
          "pose.antenna_y_m", -20, 20, kM, "GNSS antenna left of the reference point.",
          [](auto& c) -> auto& { return c.pose.antenna_y_m; }),
      optional_number(
          "pose.origin_latitude_deg", -90, 90, kGeoDeg,
          "Map origin (WGS84); with origin_longitude_deg. Unset: the first good fix.",
          [](auto& c) -> auto& { return c.pose.origin_latitude_deg; }),
      optional_number(
          "pose.origin_longitude_deg", -180, 180, kGeoDeg, "Map origin longitude.",
          [](auto& c) -> auto& { return c.pose.origin_longitude_deg; }),
      number(
          "pose.origin_height_m", -1000, 10000, kM, "Map origin height above the WGS84 ellipsoid.",
          [](auto& c) -> auto& { return c.pose.origin_height_m; }),
  };
}

std::vector<Row<Config>> implement_grid_storage_keys() {
  return {
      section_widths(
          "implement.section_widths_m", 0.05, 50, kM,
          "Width of each section, section 1 (leftmost) first; 1..16 entries.",
          [](auto& c) -> auto& { return c.implement; }),
      number(
          "implement.offset_longitudinal_m", -50, 50, kM,
          "Working line ahead (+) or behind (-) the vehicle reference point.",
          [](auto& c) -> auto& { return c.implement.offset_longitudinal_m; }),
      number(
          "implement.offset_lateral_m", -50, 50, kM,
          "Implement centre left (+) or right (-) of the reference point.",
          [](auto& c) -> auto& { return c.implement.offset_lateral_m; }),
      number(
          "implement.element_number", -1, 4095, kNone,
          "Process-data element number carrying the sections' DDI 161; -1 = any.",
          [](auto& c) -> auto& { return c.implement.element_number; }),
      text(
          "implement.layer", "a log_odds layer of grid.layers",
          "Log-odds grid layer the footprint ISM writes (must be in grid.layers).",
          [](auto& c) -> auto& { return c.implement.layer; }),
      number(
          "implement.processed_probability", 0.51, 0.999, kNone,
          "ISM probability of a swept cell in the local processed layer (Eq. 1 input).",
          [](auto& c) -> auto& { return c.implement.processed_probability; }),
      number(
          "implement.blur_max_sigma_m", 0, 5, kM,
          "Cap of the 1-sigma blur of the local processed layer's edges by the pose covariance "
          "(the global map stays crisp); 0 = crisp.",
          [](auto& c) -> auto& { return c.implement.blur_max_sigma_m; }),
      number(
          "implement.process_data_timeout_ms", 100, 60000, kMs,
          "Section states older than this count as off.",
          [](auto& c) -> auto& { return c.implement.process_data_timeout_us; }),
      number(
          "grid.resolution_m", 0.02, 2, kM, "Cell size of the rolling semantic grid (odom frame).",
          [](auto& c) -> auto& { return c.grid.resolution_m; }),
      number(
          "grid.size_cells", 16, grid::kMaxWindowSide, kCells,
          "Side of the square window; a power of two.",
          [](auto& c) -> auto& { return c.grid.side_cells; }),
      flag(
          "storage.enabled",
          "Persist the global processed-area map (snapshot + journal) and restore it at start.",
          [](auto& c) -> auto& { return c.storage.enabled; }),
      text(
          "storage.directory", "a directory path",
          "State directory (created if missing); `--state-dir` overrides it.",
          [](auto& c) -> auto& { return c.storage.directory; }),
      number(
          "storage.fsync_interval_ms", 50, 1000, kMs,
          "At most one journal fsync per interval: a power cut loses at most this much coverage "
          "(plus the writer's 50 ms poll).",
          [](auto& c) -> auto& { return c.storage.fsync_interval_us; }),
      number(
          "storage.snapshot_interval_s", 10, 86400, kS,
          "Full snapshot period (also when the journal passes 4 MiB); the journal restarts after "
          "it.",
          [](auto& c) -> auto& { return c.storage.snapshot_interval_us; }),
      number(
          "storage.field_archives", 1, 64, kNone,
          "Maps of previous fields kept in the state directory (new field command, "
          "docs/messages.md): the oldest is replaced.",
          [](auto& c) -> auto& { return c.storage.field_archives; }),
      number(
          "storage.new_field_max_speed_mps", 0, 5, kMps,
          "A new field command is refused (NACK) while the machine is faster: a pass is not "
          "split between two fields.",
          [](auto& c) -> auto& { return c.storage.new_field_max_speed_mps; }),
  };
}

TableArray<grid::LayerSpec> grid_layers_table() {
  using L = grid::LayerSpec;
  TableArray<L> t;
  t.key = "grid.layers";
  t.max_count = grid::kMaxLayers;
  t.about = " of them; default: one log_odds layer `processed`) takes:";
  t.rows = {
      required(text<L>(
          "name", "1 .. 23 characters, unique", "layer name",
          [](auto& l) -> auto& { return l.name; })),
      choice<L>(
          "kind", "`\"log_odds\"`, `\"evidence\"`", "Bayes (Eq. 1) or Dempster-Shafer layer",
          [](auto& l) -> auto& { return l.kind; },
          {{"log_odds", grid::LayerKind::kLogOdds}, {"evidence", grid::LayerKind::kEvidence}}),
      number<L>(
          "clamp_min_probability", 0.001, 0.499, kNone,
          "log_odds: lower clamp (OctoMap-like) so the cell stays updatable",
          [](auto& l) -> auto& { return l.clamp_min_p; }),
      number<L>(
          "clamp_max_probability", 0.501, 0.999, kNone, "log_odds: upper clamp",
          [](auto& l) -> auto& { return l.clamp_max_p; }),
      number<L>(
          "occupied_probability", 0.501, 0.999, kNone,
          "at or above: occupied (state, tile view, layer area)",
          [](auto& l) -> auto& { return l.occupied_p; }),
      number<L>(
          "free_probability", 0.001, 0.499, kNone, "at or below: free",
          [](auto& l) -> auto& { return l.free_p; }),
      number<L>(
          "conflict_threshold", 0.01, 1.0, kNone,
          "evidence: recent Dempster conflict (average of the last ~8 combinations) at or "
          "above: conflict",
          [](auto& l) -> auto& { return l.conflict; }),
  };
  t.store = [](Config& c, std::vector<L>&& layers) {
    c.grid.layer_count = 0;
    for (L& l : layers)
      c.grid.layers[static_cast<std::size_t>(c.grid.layer_count++)] = std::move(l);
  };
  return t;
}

}  // namespace fg::app::schema
