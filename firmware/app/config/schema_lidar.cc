// Schema rows of [lidar]: the scan geometry and mount, then the two ISMs.
#include "app/config/schema.h"

namespace fg::app::schema {

std::vector<Row<Config>> lidar_geometry_keys() {
  return {
      flag(
          "lidar.enabled", "Map the downward LiDAR's scans from the sensor bus.",
          [](auto& c) -> auto& { return c.lidar.enabled; }),
      number(
          "lidar.source_address", -1, 253, kNone, "Source of the scan frames; -1 = any.",
          [](auto& c) -> auto& { return c.lidar.source_address; }),
      number(
          "lidar.beam_count", 1, sensor::kMaxLidarBeams, kNone, "Beams per scan.",
          [](auto& c) -> auto& { return c.lidar.beam_count; }),
      number(
          "lidar.scan_rate_hz", 0.1, 100, kHz,
          "Scans a second the schedule check plans for (faster scans wait or are dropped, "
          "counted).",
          [](auto& c) -> auto& { return c.lidar.scan_rate_hz; }),
      number(
          "lidar.start_angle_deg", -180, 180, kDeg,
          "Angle gamma of beam 0 in the scan plane (counter-clockwise).",
          [](auto& c) -> auto& { return c.lidar.start_angle_rad; }),
      number(
          "lidar.increment_deg", 0.001, 5, kDeg, "Angle between beams.",
          [](auto& c) -> auto& { return c.lidar.increment_rad; }),
      number(
          "lidar.max_range_m", 0.5, 65, kM, "Returns beyond are no-returns.",
          [](auto& c) -> auto& { return c.lidar.max_range_m; }),
      number(
          "lidar.mount_x_m", -20, 20, kM, "Sensor position in base_link (T of Eq. 3).",
          [](auto& c) -> auto& { return c.lidar.mount_x_m; }),
      number(
          "lidar.mount_y_m", -20, 20, kM, "", [](auto& c) -> auto& { return c.lidar.mount_y_m; }),
      number(
          "lidar.mount_z_m", -5, 10, kM, "", [](auto& c) -> auto& { return c.lidar.mount_z_m; }),
      number(
          "lidar.mount_roll_deg", -180, 180, kDeg, "Mount roll xi (URDF rpy).",
          [](auto& c) -> auto& { return c.lidar.mount_roll_rad; }),
      number(
          "lidar.mount_pitch_deg", -90, 90, kDeg, "Mount pitch phi, positive tilts the beams down.",
          [](auto& c) -> auto& { return c.lidar.mount_pitch_rad; }),
      number(
          "lidar.mount_yaw_deg", -180, 180, kDeg, "",
          [](auto& c) -> auto& { return c.lidar.mount_yaw_rad; }),
      number(
          "lidar.sigma_range_m", 0, 1, kM, "Range noise sigma_s (Eq. 5).",
          [](auto& c) -> auto& { return c.lidar.sigma_range_m; }),
      number(
          "lidar.sigma_pitch_deg", 0, 10, kDeg, "Mount pitch noise sigma_phi.",
          [](auto& c) -> auto& { return c.lidar.sigma_pitch_rad; }),
      number(
          "lidar.sigma_beam_deg", 0, 10, kDeg, "Beam angle noise sigma_gamma.",
          [](auto& c) -> auto& { return c.lidar.sigma_beam_rad; }),
      number(
          "lidar.sigma_roll_deg", 0, 10, kDeg, "Mount roll noise sigma_xi.",
          [](auto& c) -> auto& { return c.lidar.sigma_roll_rad; }),
      number(
          "lidar.sigma_translation_m", 0, 1, kM, "Mount vibration sigma_x = sigma_y = sigma_z.",
          [](auto& c) -> auto& { return c.lidar.sigma_translation_m; }),
  };
}

std::vector<Row<Config>> lidar_model_keys() {
  return {
      choice("lidar.mounting", "\"downward\" or \"planar\"",
             "Downward-facing (Fig. 2: class per point, Eq. 3-6) or planar (free along each ray, "
             "occupied at the hit).",
             [](auto& c) -> auto& { return c.lidar.mounting; },
             {{"downward", LidarMounting::kDownward}, {"planar", LidarMounting::kPlanar}}),
      text(
          "lidar.occupancy_layer", "a layer of grid.layers",
          "Planar: the layer the ray model writes.",
          [](auto& c) -> auto& { return c.lidar.occupancy_layer; }),
      number(
          "lidar.free_probability", 0.01, 0.49, kNone,
          "Planar: ISM probability of the cells a ray passes.",
          [](auto& c) -> auto& { return c.lidar.free_probability; }),
      number(
          "lidar.hit_probability", 0.51, 0.99, kNone,
          "Planar: ISM probability of the hit cell; at least as far from 0.5 as the free one.",
          [](auto& c) -> auto& { return c.lidar.hit_probability; }),
      flag(
          "lidar.no_return_clears",
          "Planar: a beam without a return is a vertex of the free polygon at max_range_m (off: "
          "a dropout may be a black or wet surface or a gap, and clearing through it erases "
          "what lies behind a wall).",
          [](auto& c) -> auto& { return c.lidar.no_return_clears; }),
      choice("lidar.model", "\"full\" (Eq. 4-5), \"simplified\" (Eq. 6) or \"none\"",
             "Error propagation of the downward ISM; none maps each point into one cell (Fig. 3 "
             "right).",
             [](auto& c) -> auto& { return c.lidar.model; },
             {{"full", ism::ErrorModel::kFull},
              {"simplified", ism::ErrorModel::kSimplified},
              {"none", ism::ErrorModel::kNone}}),
      text(
          "lidar.ground_layer", "a layer of grid.layers or \"\"",
          "Layer of beams classed ground (class 1).",
          [](auto& c) -> auto& { return c.lidar.ground_layer; }),
      text(
          "lidar.crop_layer", "a layer of grid.layers or \"\"",
          "Layer of beams classed crop (class 2).",
          [](auto& c) -> auto& { return c.lidar.crop_layer; }),
      text(
          "lidar.obstacle_layer", "a layer of grid.layers or \"\"",
          "Layer of beams classed obstacle (class 3).",
          [](auto& c) -> auto& { return c.lidar.obstacle_layer; }),
      number(
          "lidar.class_probability", 0.51, 0.99, kNone,
          "Peak ISM probability of a beam's class at its point.",
          [](auto& c) -> auto& { return c.lidar.class_probability; }),
      flag(
          "lidar.classify_by_height",
          "Beams sent without a class get one from the point's height above ground (ground / crop "
          "/ obstacle); else they are counted and skipped.",
          [](auto& c) -> auto& { return c.lidar.classify_by_height; }),
      number(
          "lidar.ground_z_m", -5, 5, kM,
          "Ground height in the odom frame (base_link on flat ground: 0).",
          [](auto& c) -> auto& { return c.lidar.ground_z_m; }),
      number(
          "lidar.crop_min_height_m", 0, 5, kM,
          "Points at least this high above ground are crop (with classify_by_height).",
          [](auto& c) -> auto& { return c.lidar.crop_min_height_m; }),
      number(
          "lidar.obstacle_min_height_m", 0, 10, kM,
          "Points at least this high are obstacles; must exceed crop_min_height_m.",
          [](auto& c) -> auto& { return c.lidar.obstacle_min_height_m; }),
      number(
          "lidar.truncation_sigma", 1, 5, kNone, "Splat radius in sigmas (Mahalanobis).",
          [](auto& c) -> auto& { return c.lidar.truncation_sigma; }),
      number(
          "lidar.max_cells_per_splat", 1, 1024, kCells,
          "Cap on the cells one beam writes; beam_count x cap must fit one patch (65536).",
          [](auto& c) -> auto& { return c.lidar.max_cells_per_splat; }),
      flag(
          "lidar.clip_occluded",
          "Downward, the visibility-aware splat: across the scan line a point's class spreads "
          "only up to its neighbouring returns and never into a stretch the scan did not see (a "
          "crop row's shadow); off: over the whole covariance ellipse.",
          [](auto& c) -> auto& { return c.lidar.clip_occluded; }),
  };
}

}  // namespace fg::app::schema
