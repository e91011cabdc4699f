// The scan geometry and ISM configuration shared by the downward (lidar_downward.h) and planar
// (lidar_planar.h) LiDAR ISMs; the scan itself is sensor/lidar_scan.h, the mount
// ism/geometry.h.
#pragma once

#include <array>
#include <cstdint>

#include "core/math.h"
#include "ism/geometry.h"
#include "sensor/lidar_scan.h"

namespace fg::ism {

/// Classes the ISMs can map to layers (entries of ClassTable).
inline constexpr int kMaxLidarClasses = 8;

/// 1-sigma noise of Eq. 5 (paper III.A.1). Angles in radians, lengths in metres.
struct LidarNoise {
  double sigma_s_m = 0.02;       ///< range S
  double sigma_phi_rad = 0.0;    ///< mount pitch phi (vehicle pitching, vibration)
  double sigma_gamma_rad = 0.0;  ///< beam angle gamma (encoder, yaw vibration)
  double sigma_xi_rad = 0.0;     ///< mount roll xi (vehicle rolling)
  double sigma_x_m = 0.0;        ///< translation of the sensor (vibration), base_link axes
  double sigma_y_m = 0.0;
  double sigma_z_m = 0.0;
};

/// Scan geometry: beam b (0 .. beam_count-1) has angle start_angle_rad + b * angle_increment_rad,
/// counter-clockwise about the sensor's z axis from its x axis (ROS LaserScan convention).
struct LidarGeometry {
  double start_angle_rad = core::deg_to_rad(-135.0);
  double angle_increment_rad = core::deg_to_rad(0.25);
  std::uint16_t beam_count = sensor::kMaxLidarBeams;
  MountPose mount;
  LidarNoise noise;
  double min_range_m = 0.05;  ///< returns below are invalid (lens, dust)
  double max_range_m = 30.0;  ///< returns above are treated as no-return; planar rays end here
};

/// Maps a class byte to a grid layer and the classifier's confidence P(class | beam).
struct LidarClass {
  std::uint8_t class_id = sensor::kNoClass;
  std::int8_t layer = -1;    ///< grid layer index, -1 = entry unused
  double probability = 0.8;  ///< peak ISM probability of the class layer, in (0.5, 1)
};
struct ClassTable {
  int count = 0;
  std::array<LidarClass, kMaxLidarClasses> entries{};
};

/// Classification from the point's height above ground when a beam carries sensor::kNoClass:
/// h = z_odom - ground_z_m; h < crop_min_m: ground_class; h < obstacle_min_m: crop_class;
/// else obstacle_class. The classes then go through the ClassTable like sensor classes.
struct HeightClassifier {
  bool enabled = false;
  double ground_z_m = 0.0;  ///< ground height in odom
  double crop_min_m = 0.05;
  double obstacle_min_m = 1.2;
  std::uint8_t ground_class = 1;
  std::uint8_t crop_class = 2;
  std::uint8_t obstacle_class = 3;
};

}  // namespace fg::ism
