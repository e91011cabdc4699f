// Test support for the camera ISM tests: grids, poses and label images rendered from the same
// camera model by ray casting a synthetic world.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <memory>
#include <tuple>
#include <vector>

#include "grid/semantic_grid.h"
#include "ism/camera/camera_model.h"
#include "ism/geometry.h"
#include "pose/pose.h"
#include "sensor/camera_frame.h"

namespace fg::ism::testing {

/// Every cell of a patch as an entry, sorted by (row, column): its entries, and its rows with
/// each increment mapped back to the ProbU8 it came from (the IPM writes runs of adjacent cells
/// as rows; q = 0 and 1 share an increment and read as 1). Distinct-cell patches only.
inline std::vector<grid::IsmPatch::Entry> patch_cells(const grid::IsmPatch& p) {
  std::vector<grid::IsmPatch::Entry> out;
  for (std::uint32_t k = 0; k < p.size(); ++k) out.push_back(p[k]);
  const grid::LogOddsTable& table = grid::log_odds_table();
  for (std::uint32_t r = 0; r < p.row_count(); ++r) {
    const grid::IsmPatch::Row& row = p.row(r);
    for (std::uint32_t c = 0; c < row.n; ++c) {
      const std::int16_t increment = p.row_values()[row.offset + c];
      unsigned q = 1;
      while (q < 255 && table[static_cast<grid::ProbU8>(q)] != increment) ++q;
      out.push_back(
          {row.i + static_cast<std::int32_t>(c), row.j, static_cast<std::uint16_t>(q), 0});
    }
  }
  std::sort(out.begin(), out.end(),
            [](const auto& a, const auto& b) { return std::tie(a.j, a.i) < std::tie(b.j, b.i); });
  return out;
}

inline constexpr std::uint8_t kGround = 1;
inline constexpr std::uint8_t kCrop = 2;
inline constexpr std::uint8_t kPerson = 3;

/// Layers: 0 grass/ground (log-odds), 1 person (log-odds), 2 crop evidence, 3 conflict (log-odds).
inline grid::GridSpec camera_grid_spec(double resolution_m = 0.1, std::int32_t side = 512) {
  grid::GridSpec s;
  s.resolution_m = resolution_m;
  s.side_cells = side;
  s.layer_count = 4;
  s.layers[0].name = "ground";
  s.layers[1].name = "person";
  s.layers[2].name = "crop";
  s.layers[2].kind = grid::LayerKind::kEvidence;
  s.layers[3].name = "conflict";
  return s;
}

inline pose::PoseEstimate camera_pose(double x, double y, double yaw, double roll = 0.0,
                                      double pitch = 0.0) {
  pose::PoseEstimate p;
  p.pose.position = Eigen::Vector3d(x, y, 0.0);
  p.pose.yaw_rad = yaw;
  p.pose.roll_rad = roll;
  p.pose.pitch_rad = pitch;
  p.valid = true;
  return p;
}

/// Label image of `camera` at `pose`: label(origin, direction) of each pixel centre's ray in
/// odom (the pose's full attitude). All rows received.
template <typename Label>
std::unique_ptr<sensor::LabelImage> render(const CameraModel& camera, const pose::Pose3& pose,
                                           Label&& label) {
  auto img = std::make_unique<sensor::LabelImage>();
  const PinholeIntrinsics& k = camera.geometry().intrinsics;
  img->width = k.width;
  img->height = k.height;
  const Eigen::Matrix3d r = rotation_rpy(pose.roll_rad, pose.pitch_rad, pose.yaw_rad);
  const Eigen::Vector3d o = r * camera.position_base() + pose.position;
  for (int v = 0; v < k.height; ++v) {
    img->row_received[static_cast<std::size_t>(v)] = true;
    for (int u = 0; u < k.width; ++u) {
      const Eigen::Vector3d d = r * camera.ray_base(Eigen::Vector2d(u, v));
      img->labels[static_cast<std::size_t>(v) * sensor::kMaxLabelWidth +
                  static_cast<std::size_t>(u)] = label(o, d);
    }
  }
  return img;
}

/// Ground point of a ray (z = 0), false if it does not go down.
inline bool ground_hit(const Eigen::Vector3d& o, const Eigen::Vector3d& d, Eigen::Vector3d& p) {
  if (!(d.z() < -1e-9)) return false;
  p = o + (-o.z() / d.z()) * d;
  return true;
}

}  // namespace fg::ism::testing
