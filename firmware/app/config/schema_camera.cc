// Schema rows of [camera] and [[camera.classes]].
#include "app/config/schema.h"

namespace fg::app::schema {

std::vector<Row<Config>> camera_geometry_keys() {
  return {
      flag(
          "camera.enabled",
          "Map the camera's label images (IPM, Eq. 7) from the sensor bus ([[camera.classes]]).",
          [](auto& c) -> auto& { return c.camera.enabled; }),
      number(
          "camera.source_address", -1, 253, kNone,
          "Source of the image / detection frames; -1 = any.",
          [](auto& c) -> auto& { return c.camera.source_address; }),
      number(
          "camera.fx_px", 1, 10000, kPx, "Focal length x in label-image pixels.",
          [](auto& c) -> auto& { return c.camera.fx_px; }),
      number(
          "camera.fy_px", 1, 10000, kPx, "Focal length y.",
          [](auto& c) -> auto& { return c.camera.fy_px; }),
      number(
          "camera.cx_px", -1000, 1000, kPx, "Principal point x (pixel centres at integers).",
          [](auto& c) -> auto& { return c.camera.cx_px; }),
      number(
          "camera.cy_px", -1000, 1000, kPx, "Principal point y.",
          [](auto& c) -> auto& { return c.camera.cy_px; }),
      number(
          "camera.width_px", 1, sensor::kMaxLabelWidth, kPx, "Label image width.",
          [](auto& c) -> auto& { return c.camera.width_px; }),
      number(
          "camera.height_px", 1, sensor::kMaxLabelHeight, kPx, "Label image height.",
          [](auto& c) -> auto& { return c.camera.height_px; }),
      number(
          "camera.image_rate_hz", 0.1, 60, kHz,
          "Label images a second the schedule check plans for.",
          [](auto& c) -> auto& { return c.camera.image_rate_hz; }),
      number(
          "camera.detection_rate_hz", 0.1, 60, kHz,
          "Detection lists a second the schedule check plans for (camera.detections).",
          [](auto& c) -> auto& { return c.camera.detection_rate_hz; }),
      number(
          "camera.mount_x_m", -20, 20, kM, "Camera position in base_link.",
          [](auto& c) -> auto& { return c.camera.mount_x_m; }),
      number(
          "camera.mount_y_m", -20, 20, kM, "", [](auto& c) -> auto& { return c.camera.mount_y_m; }),
      number(
          "camera.mount_z_m", 0.1, 10, kM, "", [](auto& c) -> auto& { return c.camera.mount_z_m; }),
      number(
          "camera.mount_roll_deg", -180, 180, kDeg,
          "Camera attitude (URDF rpy; x along the optical axis).",
          [](auto& c) -> auto& { return c.camera.mount_roll_rad; }),
      number(
          "camera.mount_pitch_deg", -90, 90, kDeg, "Positive tilts the optical axis down.",
          [](auto& c) -> auto& { return c.camera.mount_pitch_rad; }),
      number(
          "camera.mount_yaw_deg", -180, 180, kDeg, "",
          [](auto& c) -> auto& { return c.camera.mount_yaw_rad; }),
      choice("camera.plane", "\"static\" or \"dynamic\"",
             "Flat plane fixed in base_link (start-up cell->pixel table) or levelled per frame by "
             "the pose's roll and pitch.",
             [](auto& c) -> auto& { return c.camera.plane; },
             {{"static", ism::PlaneMode::kStatic}, {"dynamic", ism::PlaneMode::kDynamic}}),
      number(
          "camera.max_range_m", 1, 100, kM,
          "Mapped footprint (IPM and detections): horizontal distance from the camera's nadir.",
          [](auto& c) -> auto& { return c.camera.max_range_m; }),
  };
}

std::vector<Row<Config>> camera_ism_keys() {
  return {
      number(
          "camera.free_probability", 0.01, 0.49, kNone, "IPM: visible cells without the class.",
          [](auto& c) -> auto& { return c.camera.free_probability; }),
      flag(
          "camera.cut_off",
          "IPM: cells behind an elevated class along an image column stay unknown (Fig. 6).",
          [](auto& c) -> auto& { return c.camera.cut_off; }),
      number(
          "camera.cut_off_spread_px", 0, 16, kPx,
          "IPM cut-off: a column's foot is the nearest foot within this many columns (perspective "
          "leans an upright object's edges).",
          [](auto& c) -> auto& { return c.camera.cut_off_spread_px; }),
      flag(
          "camera.detections",
          "Map detection lists as Gaussian blobs (Fig. 7) into their classes' layers.",
          [](auto& c) -> auto& { return c.camera.detections; }),
      number(
          "camera.detection_sigma_range_m", 0, 10, kM,
          "Blob range 1-sigma: a + b r, the constant a.",
          [](auto& c) -> auto& { return c.camera.detection_sigma_range_m; }),
      number(
          "camera.detection_sigma_range_per_m", 0, 1, kNone, "... and b.",
          [](auto& c) -> auto& { return c.camera.detection_sigma_range_per_m; }),
      number(
          "camera.detection_sigma_angle_deg", 0, 30, kDeg,
          "Blob bearing 1-sigma: c + d |angle|, the constant c.",
          [](auto& c) -> auto& { return c.camera.detection_sigma_angle_rad; }),
      number(
          "camera.detection_sigma_angle_per_rad", 0, 1, kNone, "... and d.",
          [](auto& c) -> auto& { return c.camera.detection_sigma_angle_per_rad; }),
      flag(
          "camera.use_distance",
          "Place a detection at its sent distance along the box centre's ray (else by IPM of the "
          "box bottom).",
          [](auto& c) -> auto& { return c.camera.use_distance; }),
      number(
          "camera.min_confidence", 0, 0.99, kNone, "Detections below are ignored.",
          [](auto& c) -> auto& { return c.camera.min_confidence; }),
      flag(
          "camera.contradicting",
          "Contradicting IPM: ground and crop plane ISMs combined by Dempster's rule (Eq. 8, Fig. "
          "9).",
          [](auto& c) -> auto& { return c.camera.contradicting; }),
      number(
          "camera.crop_height_m", 0.05, 5, kM, "Crop plane height.",
          [](auto& c) -> auto& { return c.camera.crop_height_m; }),
      number(
          "camera.sigma_crop_m", 0.001, 2, kM,
          "Crop plane height 1-sigma (canopy spread) of Eq. 8.",
          [](auto& c) -> auto& { return c.camera.sigma_crop_m; }),
      number(
          "camera.sigma_ground_m", 0.001, 2, kM, "Ground plane height 1-sigma (unevenness).",
          [](auto& c) -> auto& { return c.camera.sigma_ground_m; }),
      text(
          "camera.evidence_layer", "an evidence layer of grid.layers",
          "Contradicting IPM: the combined masses.",
          [](auto& c) -> auto& { return c.camera.evidence_layer; }),
      text(
          "camera.conflict_layer", "a layer of grid.layers or \"\"",
          "Contradicting IPM: the conflict K of the two planes.",
          [](auto& c) -> auto& { return c.camera.conflict_layer; }),
  };
}

TableArray<CameraClassSettings> camera_classes_table() {
  using C = CameraClassSettings;
  TableArray<C> t;
  t.key = "camera.classes";
  t.max_count = ism::kMaxCameraClasses;
  t.about = ") names one class id of the label images and detections:";
  t.rows = {
      required(number<C>(
          "id", 1, 254, kNone, "class id on the wire", [](auto& k) -> auto& { return k.id; })),
      text<C>(
          "layer", "a layer of grid.layers or \"\"", "layer of the class (\"\": not mapped)",
          [](auto& k) -> auto& { return k.layer; }),
      number<C>(
          "probability", 0.51, 0.99, kNone, "ISM probability of a cell showing it",
          [](auto& k) -> auto& { return k.probability; }),
      flag<C>(
          "elevated", "stands up from the ground: IPM cut-off behind it",
          [](auto& k) -> auto& { return k.elevated; }),
      choice<C>("surface", "\"crop\", \"ground\", \"\"", "contradicting IPM: what the class is",
                [](auto& k) -> auto& { return k.surface; },
                {{"crop", CameraSurface::kCrop},
                 {"ground", CameraSurface::kGround},
                 {"", CameraSurface::kNone}}),
  };
  t.store = [](Config& c, std::vector<C>&& classes) { c.camera.classes = std::move(classes); };
  return t;
}

}  // namespace fg::app::schema
