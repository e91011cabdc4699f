// Bounding-box detections to Gaussian blobs (paper III.A.2, Fig. 7).
//
// ## Position
// With a distance from the sensor (Detection::has_distance, use_distance): the point at that
// range (from the camera centre) along the ray through the box centre. Otherwise IPM: the box's
// bottom centre ((u_min + u_max) / 2, v_max) on the ground plane (Eq. 7, the object stands on
// the ground there). Box coordinates are continuous pixels like the intrinsics (integers at
// pixel centres). Planes follow PlaneMode as in the IPM.
//
// ## Covariance (in the flat plane FP, then rotated into odom)
// Polar about the camera's nadir: range r (horizontal), bearing beta; angle = beta minus the
// azimuth of the optical axis, so "angle from the optical axis" in the plane.
//   sigma_r     = sigma_r_m + sigma_r_per_m * r
//   sigma_angle = sigma_angle_rad + sigma_angle_per_rad * |angle|
//   Sigma_polar = R(beta) diag(sigma_r^2, (r sigma_angle)^2) R(beta)^T   (first order)
// Extent: the object is a cylinder of diameter w = box width (px) x depth / fx at that range;
// its ground cross-section is a uniform disc of radius w / 2, whose covariance is (w/2)^2 / 4 I
// = w^2 / 16 I, added to Sigma_polar (position noise convolved with the disc).
// Pose (add_pose_covariance): J P J^T of the rigid transform, as the LiDAR ISM (yaw lever arm).
//
// ## Blob
// splat_gaussian (ism/splat.h): cells within Mahalanobis k = truncation_sigma, at most
// max_cells_per_blob (k shrunk to fit, then a hard stop), weight w in [0, 1] (1 in the centre
// cell, 0 at k): p = 1/2 + (p_peak - 1/2) w with p_peak = 1/2 + (p_class - 1/2) confidence, so
// the blob is above 0.5 and a confidence of 1 peaks at p_class. Only the class layer is
// written (nothing says the space around a detection is free). Evidence layers: m(O) = 2p - 1.
// One patch per detection list per layer; blobs of one list that overlap are resolved by
// SemanticGrid::fuse (the most informative value per cell), so reset with distinct_cells false.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <string>

#include "core/counter.h"
#include "grid/semantic_grid.h"
#include "ism/camera/camera_ipm.h"
#include "ism/camera/camera_model.h"
#include "ism/patch_set.h"
#include "pose/pose.h"
#include "sensor/camera_frame.h"

namespace fg::ism {

struct BboxNoise {
  double sigma_r_m = 0.1;             ///< a of sigma_r = a + b r
  double sigma_r_per_m = 0.05;        ///< b (5 % of the range)
  double sigma_angle_rad = 0.01;      ///< c of sigma_angle = c + d |angle|
  double sigma_angle_per_rad = 0.05;  ///< d
};

struct BboxConfig {
  CameraGeometry camera;
  PlaneMode plane = PlaneMode::kDynamic;
  CameraClassTable classes;  ///< class_id -> layer, p_class (elevated is not used here)
  BboxNoise noise;
  bool use_distance = true;  ///< use Detection::distance_m when given
  bool add_extent = true;    ///< + w^2 / 16 I
  bool add_pose_covariance = true;
  double min_confidence = 0.3;    ///< detections below are ignored, [0, 1)
  double max_range_m = 30.0;      ///< detections farther (horizontal) are ignored
  double truncation_sigma = 3.0;  ///< k, (0, 6]
  std::uint16_t max_cells_per_blob = 400;
};

/// The blob of one detection, in odom.
struct Blob {
  Eigen::Vector2d centre = Eigen::Vector2d::Zero();
  Eigen::Matrix2d cov = Eigen::Matrix2d::Zero();
  double range_m = 0.0;    ///< horizontal distance from the camera's nadir
  double angle_rad = 0.0;  ///< from the optical axis, in the plane
  double width_m = 0.0;    ///< the cylinder's diameter
};

class BboxIsm {
 public:
  struct Counters {
    core::Counter lists;
    core::Counter pose_invalid;
    core::Counter detections_mapped;
    core::Counter detections_unmapped;  ///< class without a layer, or no patch for it
    core::Counter detections_low_confidence;
    core::Counter detections_invalid;  ///< malformed box, above the horizon, out of range
    core::Counter blobs_shrunk;
    core::Counter blobs_capped;
    core::Counter cells_outside;  ///< blob cells outside the grid window
    core::Counter patch_full;
  };

  static bool validate(const BboxConfig& config, std::string& error);
  explicit BboxIsm(const BboxConfig& config);

  /// Blob of detection `d` at `pose` (without the class checks); false when the box is
  /// malformed, its ground point is not in front of the camera, or beyond max_range_m.
  /// Constant time (~500 flops, a few trig calls).
  bool estimate(const sensor::Detection& d, const pose::PoseEstimate& pose, Blob& blob) const;

  /// Splats every usable detection of `list` into patches[its class layer] (appends; the
  /// caller resets with distinct_cells false, and fuses). Cost per detection: constant +
  /// at most max_cells_per_blob cells; kMaxDetections per list. No allocation.
  /// Returns the patch entries written.
  std::uint32_t insert(const sensor::DetectionList& list, const pose::PoseEstimate& pose,
                       const grid::SemanticGrid& grid, const PatchSet& patches);

  const BboxConfig& config() const { return config_; }
  const CameraModel& camera() const { return camera_; }
  const Counters& counters() const { return counters_; }

 private:
  BboxConfig config_;
  CameraModel camera_;
  std::array<std::int8_t, 256> entry_of_class_{};  ///< index into config_.classes, -1 none
  Counters counters_;
};

}  // namespace fg::ism
