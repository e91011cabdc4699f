#include "ism/camera/camera_bbox.h"

#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>
#include <memory>
#include <random>

#include "core/math.h"
#include "ism/camera/camera_test_support.h"
#include "sensor/camera_frame.h"

namespace fg::ism {
namespace {

using testing::camera_grid_spec;
using testing::camera_pose;
using testing::kPerson;

BboxConfig bbox_config() {
  BboxConfig c;
  c.classes.count = 1;
  c.classes.entries[0] = {kPerson, 1, 0.85, true};
  return c;
}

/// The box a 0.6 m wide, 1.8 m tall person standing at base_link (x, y) makes in the image.
sensor::Detection person_box(const CameraModel& cam, double x, double y, double confidence = 1.0) {
  sensor::Detection d;
  d.class_id = kPerson;
  d.confidence = confidence;
  Eigen::Vector2d foot, head, left, right;
  EXPECT_TRUE(cam.project(Eigen::Vector3d(x, y, 0.0), foot));
  EXPECT_TRUE(cam.project(Eigen::Vector3d(x, y, 1.8), head));
  // Half width at the foot's depth, along the image rows.
  const Eigen::Vector3d c =
      cam.r_base_optical().transpose() * (Eigen::Vector3d(x, y, 0.0) - cam.position_base());
  const double half_px = 0.3 * cam.geometry().intrinsics.fx_px / c.z();
  d.u_min = foot.x() - half_px;
  d.u_max = foot.x() + half_px;
  d.v_min = head.y();
  d.v_max = foot.y();
  return d;
}

TEST(CameraBbox, BottomCentreLandsOnTheFootPoint) {
  const BboxIsm ism(bbox_config());
  const pose::PoseEstimate p = camera_pose(20.0, 30.0, 0.8);
  const sensor::Detection d = person_box(ism.camera(), 9.0, 1.5);
  Blob b;
  ASSERT_TRUE(ism.estimate(d, p, b));
  const Eigen::Vector2d expected =
      Eigen::Vector2d(20.0, 30.0) + Eigen::Rotation2Dd(0.8) * Eigen::Vector2d(9.0, 1.5);
  EXPECT_LT((b.centre - expected).norm(), 1e-9);
  EXPECT_NEAR(b.width_m, 0.6, 1e-9);
  EXPECT_NEAR(b.range_m, std::hypot(8.0, 1.5), 1e-9);  // from the camera's nadir (x = 1)
  EXPECT_NEAR(b.angle_rad, std::atan2(1.5, 8.0), 1e-9);
}

TEST(CameraBbox, DistanceAlongTheCentreRay) {
  const BboxIsm ism(bbox_config());
  const pose::PoseEstimate p = camera_pose(0.0, 0.0, 0.0);
  sensor::Detection d = person_box(ism.camera(), 7.0, -1.0);
  const Eigen::Vector2d centre(0.5 * (d.u_min + d.u_max), 0.5 * (d.v_min + d.v_max));
  const Eigen::Vector3d ray = ism.camera().ray_base(centre);
  d.has_distance = true;
  d.distance_m = 6.5;
  Blob b;
  ASSERT_TRUE(ism.estimate(d, p, b));
  const Eigen::Vector3d expected = ism.camera().position_base() + 6.5 * ray;
  EXPECT_LT((b.centre - expected.head<2>()).norm(), 1e-9);
}

TEST(CameraBbox, CovarianceMatchesMonteCarloOfRangeAngleAndExtent) {
  BboxConfig c = bbox_config();
  c.add_pose_covariance = false;
  c.noise = BboxNoise{0.1, 0.06, 0.01, 0.08};
  const BboxIsm ism(c);
  const double yaw = 0.4;
  const pose::PoseEstimate p = camera_pose(3.0, 4.0, yaw);
  std::mt19937_64 rng(7);
  for (const auto& [x, y] : {std::pair{9.0, 2.5}, std::pair{6.0, -1.5}, std::pair{12.0, 0.0}}) {
    Blob b;
    ASSERT_TRUE(ism.estimate(person_box(ism.camera(), x, y), p, b));
    // Sample the model: range and angle noise about the camera's nadir, plus a point of the
    // cylinder's disc (uniform), rotated into odom.
    const Eigen::Vector2d nadir(1.0, 0.0);
    const double r0 = std::hypot(x - 1.0, y), beta0 = std::atan2(y, x - 1.0);
    const double sr = 0.1 + 0.06 * r0, sa = 0.01 + 0.08 * std::fabs(beta0);
    std::normal_distribution<double> nr(r0, sr), na(beta0, sa);
    std::uniform_real_distribution<double> uni(0.0, 1.0);
    const int n = 400000;
    Eigen::Vector2d mean = Eigen::Vector2d::Zero();
    Eigen::Matrix2d m2 = Eigen::Matrix2d::Zero();
    const Eigen::Rotation2Dd rot(yaw);
    for (int k = 0; k < n; ++k) {
      const double r = nr(rng), a = na(rng);
      const double rho = 0.5 * b.width_m * std::sqrt(uni(rng)), phi = core::kTwoPi * uni(rng);
      const Eigen::Vector2d q = rot * (nadir + r * Eigen::Vector2d(std::cos(a), std::sin(a)) +
                                       rho * Eigen::Vector2d(std::cos(phi), std::sin(phi)));
      mean += q;
      m2 += q * q.transpose();
    }
    mean /= n;
    const Eigen::Matrix2d sample = m2 / n - mean * mean.transpose();
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> es(b.cov), ss(sample);
    for (int e = 0; e < 2; ++e) {
      EXPECT_NEAR(ss.eigenvalues()(e) / es.eigenvalues()(e), 1.0, 0.05) << x << " " << y;
    }
    EXPECT_LT((sample - b.cov).norm() / b.cov.norm(), 0.05);
  }
}

TEST(CameraBbox, BlobAboveHalfInTheClassLayerOnly) {
  BboxConfig c = bbox_config();
  c.max_cells_per_blob = 300;
  BboxIsm ism(c);
  grid::SemanticGrid grid(camera_grid_spec(0.1));
  grid.recenter(25.6, 25.6);
  auto patch = std::make_unique<grid::IsmPatch>();
  PatchSet set{};
  set[1] = patch.get();
  patch->reset(1);
  const pose::PoseEstimate p = camera_pose(25.6, 25.6, 0.0);
  sensor::DetectionList list;
  list.count = 3;
  list.detections[0] = person_box(ism.camera(), 8.0, 0.0, 0.9);
  list.detections[1] = person_box(ism.camera(), 12.0, 3.0, 0.1);  // below min_confidence
  list.detections[2] = person_box(ism.camera(), 6.0, -2.0, 1.0);
  list.detections[2].class_id = 9;  // not mapped
  const std::uint32_t n = ism.insert(list, p, grid, set);
  EXPECT_EQ(n, patch->size());
  EXPECT_GT(n, 20u);
  EXPECT_LE(n, 300u);
  int peak = 0;
  for (std::uint32_t k = 0; k < patch->size(); ++k) {
    EXPECT_GE((*patch)[k].a, grid::kProbUnknown);
    peak = std::max<int>(peak, (*patch)[k].a);
  }
  EXPECT_EQ(peak, grid::to_prob_u8(0.5 + 0.35 * 0.9));
  EXPECT_EQ(ism.counters().detections_mapped.value(), 1u);
  EXPECT_EQ(ism.counters().detections_low_confidence.value(), 1u);
  EXPECT_EQ(ism.counters().detections_unmapped.value(), 1u);
  grid.fuse(*patch);
  EXPECT_GT(grid.probability(1, static_cast<std::int64_t>((25.6 + 8.0) / 0.1), 256), 0.5);
}

TEST(CameraBbox, ValidateNamesTheField) {
  std::string error;
  EXPECT_TRUE(BboxIsm::validate(bbox_config(), error)) << error;
  BboxConfig c = bbox_config();
  c.noise.sigma_angle_per_rad = -1.0;
  EXPECT_FALSE(BboxIsm::validate(c, error));
  EXPECT_NE(error.find("bbox.sigma_angle_per_rad"), std::string::npos);
  c = bbox_config();
  c.classes.entries[0].layer = -1;
  EXPECT_FALSE(BboxIsm::validate(c, error));
  EXPECT_NE(error.find("bbox.classes[0].layer"), std::string::npos);
}

}  // namespace
}  // namespace fg::ism
