// The pose a sensor's ISM is given for a measurement at time t: base_link in odom (the frame
// the local grid is kept in), predicted to t, with the uncertainty that matters for mapping.
#pragma once

#include "core/clock.h"
#include "pose/ekf.h"
#include "pose/pose.h"

namespace fg::pose {

/// base_link in odom at `t_us` (the filter must not have passed `t_us`). The odom covariance
/// grows without bound while driving (that is what GNSS re-anchors); where map->odom is
/// anchored, the map pose's GNSS-bounded covariance is used instead, rotated into odom.
/// Constant time.
PoseEstimate sensor_pose(const Ekf& ekf, core::TimeUs t_us);

}  // namespace fg::pose
