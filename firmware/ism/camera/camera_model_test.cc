#include "ism/camera/camera_model.h"

#include <gtest/gtest.h>

#include <set>
#include <utility>

#include "core/math.h"
#include "ism/camera/camera_test_support.h"

namespace fg::ism {
namespace {

using testing::camera_pose;

TEST(CameraModel, OpticalFrameLooksForwardAndDown) {
  const CameraModel cam{CameraGeometry{}};
  // Optical z along base x, tilted down by the mount pitch; optical x = right = -base y.
  const Eigen::Vector3d z = cam.r_base_optical().col(2);
  EXPECT_NEAR(z.x(), std::cos(core::deg_to_rad(25.0)), 1e-12);
  EXPECT_NEAR(z.z(), -std::sin(core::deg_to_rad(25.0)), 1e-12);
  EXPECT_NEAR(cam.r_base_optical().col(0).y(), -1.0, 1e-12);
  Eigen::Vector2d uv;
  ASSERT_TRUE(cam.project(Eigen::Vector3d(6.0, 0.0, 0.0), uv));
  EXPECT_NEAR(uv.x(), 79.5, 1e-9);  // straight ahead: central column
  ASSERT_TRUE(cam.project(Eigen::Vector3d(6.0, 1.0, 0.0), uv));
  EXPECT_LT(uv.x(), 79.5);  // left of the vehicle: left in the image
  EXPECT_FALSE(cam.project(Eigen::Vector3d(-3.0, 0.0, 0.0), uv));
}

TEST(CameraModel, PixelGroundPixelRoundTrip) {
  const CameraModel cam{CameraGeometry{}};
  const std::pair<double, double> attitudes[] = {{0.0, 0.0}, {0.06, -0.04}, {-0.1, 0.08}};
  double worst = 0.0;
  int checked = 0;
  for (const auto& [roll, pitch] : attitudes) {
    for (double h : {0.0, 0.5}) {
      const Eigen::Matrix3d hom = cam.homography(h, roll, pitch);
      const Eigen::Matrix3d r_fp_base = level_rotation(roll, pitch);
      for (double v = 40.0; v < 120.0; v += 3.7) {
        for (double u = -0.5; u < 160.0; u += 4.3) {
          Eigen::Vector2d xy, uv, uv3;
          ASSERT_TRUE(pixel_to_plane(hom, Eigen::Vector2d(u, v), xy)) << u << " " << v;
          ASSERT_TRUE(plane_to_pixel(hom, xy, uv));
          // Eq. 7 as a homography equals the full projection of the 3D plane point.
          ASSERT_TRUE(cam.project(r_fp_base.transpose() * Eigen::Vector3d(xy.x(), xy.y(), h), uv3));
          worst = std::max(
              {worst, (uv - Eigen::Vector2d(u, v)).norm(), (uv3 - Eigen::Vector2d(u, v)).norm()});
          ++checked;
        }
      }
    }
  }
  EXPECT_GT(checked, 1000);
  EXPECT_LT(worst, 1e-9);
}

TEST(CameraModel, PixelAboveTheHorizonHasNoGroundPoint) {
  const CameraModel cam{CameraGeometry{}};
  Eigen::Vector2d xy;
  EXPECT_FALSE(pixel_to_plane(cam.homography(0.0, 0.0, 0.0), Eigen::Vector2d(80.0, -100.0), xy));
}

TEST(CameraModel, Eq8PaperExample) {
  // d = horizontal distance of the feature from the camera's nadir on the assumed plane,
  // h = camera height above that plane, sigma_h = the plane's height error (here the crop
  // height neglected by a ground-plane IPM): 10 / 1.5 * 0.5 = 3.33 m, the paper's "3 m".
  EXPECT_NEAR(eq8_depth_sigma(10.0, 1.5, 0.5), 10.0 / 3.0, 1e-12);
  // Geometry: the pixel seeing the ground 10 m ahead sees the crop top (0.5 m) 3.33 m nearer.
  CameraGeometry g;
  g.mount = MountPose{0.0, 0.0, 1.5, 0.0, 0.2, 0.0};
  const CameraModel cam{g};
  Eigen::Vector2d uv, on_crop;
  ASSERT_TRUE(plane_to_pixel(cam.homography(0.0, 0.0, 0.0), Eigen::Vector2d(10.0, 0.0), uv));
  ASSERT_TRUE(pixel_to_plane(cam.homography(0.5, 0.0, 0.0), uv, on_crop));
  EXPECT_NEAR(10.0 - on_crop.x(), eq8_depth_sigma(10.0, 1.5, 0.5), 1e-9);
  EXPECT_GT(10.0 - on_crop.x(), 3.0);
  EXPECT_LT(10.0 - on_crop.x(), 3.5);
}

/// Brute force: every window cell whose centre projects into the image, deep and near enough.
std::set<std::pair<std::int64_t, std::int64_t>> brute_force_visible(const CameraModel& cam,
                                                                    const pose::Pose3& pose,
                                                                    const grid::Lattice& lat,
                                                                    std::int64_t side, double range,
                                                                    double min_depth) {
  std::set<std::pair<std::int64_t, std::int64_t>> out;
  const Eigen::Matrix3d r = rotation_rpy(0.0, 0.0, pose.yaw_rad);
  const Eigen::Vector3d cam_odom = r * cam.position_base() + pose.position;
  for (std::int64_t j = 0; j < side; ++j) {
    for (std::int64_t i = 0; i < side; ++i) {
      const double x = lat.origin_x_m + (i + 0.5) * lat.resolution_m,
                   y = lat.origin_y_m + (j + 0.5) * lat.resolution_m;
      if (std::hypot(x - cam_odom.x(), y - cam_odom.y()) > range) continue;
      const Eigen::Vector3d p_base = r.transpose() * (Eigen::Vector3d(x, y, 0.0) - pose.position);
      const Eigen::Vector3d c = cam.r_base_optical().transpose() * (p_base - cam.position_base());
      Eigen::Vector2d uv;
      if (c.z() < min_depth || !cam.project(p_base, uv)) continue;
      if (uv.x() < -0.5 || uv.x() > 159.5 || uv.y() < -0.5 || uv.y() > 119.5) continue;
      out.insert({i, j});
    }
  }
  return out;
}

TEST(CameraFootprint, EveryVisibleCellExactlyOnce) {
  const CameraModel cam{CameraGeometry{}};
  const grid::Lattice lat{0.0, 0.0, 0.1};
  for (double yaw : {0.0, 0.7, 2.5, -1.9}) {
    const pose::Pose3 pose = camera_pose(12.8, 12.8, yaw).pose;
    const PlaneView v = make_plane_view(cam, 0.0, pose, PlaneMode::kStatic, 12.0, 0.5);
    std::set<std::pair<std::int64_t, std::int64_t>> seen;
    bool capped = false;
    int repeats = 0;
    const std::uint32_t n = for_each_visible_cell(
        v, lat, 0, 256, 0, 256, 65536, capped, [&](std::int64_t i, std::int64_t j, double, double) {
          repeats += !seen.insert({i, j}).second;
        });
    EXPECT_FALSE(capped);
    EXPECT_EQ(repeats, 0);
    EXPECT_EQ(n, seen.size());
    const auto expected = brute_force_visible(cam, pose, lat, 256, 12.0, 0.5);
    // Identical up to cells whose centre lies within rounding of a border.
    std::size_t differ = 0;
    for (const auto& c : expected) differ += seen.count(c) == 0;
    for (const auto& c : seen) differ += expected.count(c) == 0;
    EXPECT_GT(seen.size(), 4000u) << yaw;
    EXPECT_LE(differ, 2u) << yaw;
  }
}

TEST(CameraFootprint, CapStopsFarRowsFirst) {
  const CameraModel cam{CameraGeometry{}};
  const grid::Lattice lat{0.0, 0.0, 0.1};
  const PlaneView v = make_plane_view(cam, 0.0, camera_pose(12.8, 12.8, core::kHalfPi).pose,
                                      PlaneMode::kStatic, 12.0, 0.5);
  bool capped = false;
  double far = 0.0;
  const std::uint32_t n = for_each_visible_cell(
      v, lat, 0, 256, 0, 256, 500, capped,
      [&](std::int64_t, std::int64_t, double, double y) { far = std::max(far, y - 12.8); });
  EXPECT_TRUE(capped);
  EXPECT_EQ(n, 500u);
  EXPECT_LT(far, 5.0);  // facing north: the kept rows are the near ones
}

TEST(StaticPixelLut, EqualsPerFrameHomographyAtZeroAttitude) {
  const CameraModel cam{CameraGeometry{}};
  const double res = 0.05;
  const StaticPixelLut lut(cam, 0.0, 12.0, 0.5, res);
  EXPECT_LT(lut.cells(), StaticPixelLut::kMaxCells);
  const grid::Lattice lat{0.0, 0.0, res};
  auto compare = [&](const pose::Pose3& pose, std::uint32_t& same, std::uint32_t& total,
                     int& worst) {
    const PlaneView v = make_plane_view(cam, 0.0, pose, PlaneMode::kDynamic, 12.0, 0.5);
    bool capped = false;
    same = total = 0;
    worst = 0;
    for_each_visible_cell(
        v, lat, 0, 1024, 0, 1024, 65536, capped,
        [&](std::int64_t, std::int64_t, double x, double y) {
          const PackedPixel a = lut.at(v.fp_from_odom_x.dot(Eigen::Vector3d(x, y, 1.0)),
                                       v.fp_from_odom_y.dot(Eigen::Vector3d(x, y, 1.0)));
          const PackedPixel b = view_pixel(v, x, y);
          ASSERT_NE(a, kNoPixel);
          ++total;
          same += a == b;
          worst =
              std::max({worst, std::abs((a & 0xFF) - (b & 0xFF)), std::abs((a >> 8) - (b >> 8))});
        });
  };
  std::uint32_t same = 0, total = 0;
  int worst = 0;
  // Grid aligned with base_link (yaw 0, position on the lattice): table centres = cell centres.
  compare(camera_pose(25.6, 25.6, 0.0).pose, same, total, worst);
  EXPECT_GT(total, 20000u);
  EXPECT_EQ(same, total);
  // Any other yaw: the nearest table cell's pixel. A table cell (5 cm) is up to ~1.8 px at the
  // footprint's near edge (2.7 m slant range), so at most 2 px off there, less farther away.
  compare(camera_pose(25.63, 25.58, 0.6).pose, same, total, worst);
  EXPECT_LE(worst, 2);
  EXPECT_GT(static_cast<double>(same) / total, 0.6);
}

TEST(CameraModel, ValidateNamesTheField) {
  std::string error;
  CameraGeometry g;
  EXPECT_TRUE(CameraModel::validate(g, error));
  g.intrinsics.fx_px = 0.0;
  EXPECT_FALSE(CameraModel::validate(g, error));
  EXPECT_NE(error.find("camera.fx_px"), std::string::npos);
  g = CameraGeometry{};
  g.intrinsics.width = 200;
  EXPECT_FALSE(CameraModel::validate(g, error));
  EXPECT_NE(error.find("camera.width"), std::string::npos);
  g = CameraGeometry{};
  g.mount.z_m = 0.0;
  EXPECT_FALSE(CameraModel::validate(g, error));
  EXPECT_NE(error.find("camera.mount_z_m"), std::string::npos);
  EXPECT_FALSE(validate_footprint("ipm", 12.0, 0.5, 70000, error));
  EXPECT_NE(error.find("ipm.max_cells"), std::string::npos);
}

}  // namespace
}  // namespace fg::ism
