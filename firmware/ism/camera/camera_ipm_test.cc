#include "ism/camera/camera_ipm.h"

#include <gtest/gtest.h>

#include <map>
#include <memory>
#include <utility>

#include "ism/camera/camera_test_support.h"
#include "sensor/camera_frame.h"

namespace fg::ism {
namespace {

using testing::camera_grid_spec;
using testing::camera_pose;
using testing::kCrop;
using testing::kGround;
using testing::kPerson;
using Cells = std::map<std::pair<std::int64_t, std::int64_t>, int>;

IpmConfig ipm_config(PlaneMode mode = PlaneMode::kDynamic) {
  IpmConfig c;
  c.plane = mode;
  c.max_range_m = 14.0;
  c.classes.count = 3;
  c.classes.entries[0] = {kGround, 0, 0.7, false};
  c.classes.entries[1] = {kPerson, 1, 0.8, true};
  c.classes.entries[2] = {kCrop, 1, 0.75, false};  // a flat marker in the person layer
  return c;
}

struct Rig {
  explicit Rig(const IpmConfig& c, double res = 0.1) : grid(camera_grid_spec(res)), ism(c) {
    for (int l = 0; l < 2; ++l) {
      patch[static_cast<std::size_t>(l)] = std::make_unique<grid::IsmPatch>();
      set[static_cast<std::size_t>(l)] = patch[static_cast<std::size_t>(l)].get();
    }
  }
  std::uint32_t insert(const sensor::LabelImage& img, const pose::PoseEstimate& p) {
    for (int l = 0; l < 2; ++l)
      set[static_cast<std::size_t>(l)]->reset(static_cast<std::uint8_t>(l), true);
    return ism.insert(img, p, grid, set);
  }
  Cells cells(int layer) const {
    Cells out;
    const grid::IsmPatch& p = *set[static_cast<std::size_t>(layer)];
    for (std::uint32_t k = 0; k < p.size(); ++k) out[{p[k].i, p[k].j}] = p[k].a;
    return out;
  }
  grid::SemanticGrid grid;
  IpmIsm ism;
  std::array<std::unique_ptr<grid::IsmPatch>, 2> patch;
  PatchSet set{};
};

/// Cells of `c` whose centre (base_link of a yaw-0 pose at (x0, y0)) is in the box.
template <typename F>
void for_cells_in(const Cells& c, double res, double x0, double y0, double xa, double xb, double ya,
                  double yb, F&& f) {
  for (const auto& [ij, q] : c) {
    const double x = (ij.first + 0.5) * res - x0, y = (ij.second + 0.5) * res - y0;
    if (x >= xa && x <= xb && y >= ya && y <= yb) f(q);
  }
}
int count_in(const Cells& c, double res, double x0, double y0, double xa, double xb, double ya,
             double yb) {
  int n = 0;
  for_cells_in(c, res, x0, y0, xa, xb, ya, yb, [&](int) { ++n; });
  return n;
}

/// A 0.6 m wide, 1.8 m tall person standing 8 m ahead of base_link (and `left` m to the left)
/// on grass.
std::unique_ptr<sensor::LabelImage> person_image(const CameraModel& cam, const pose::Pose3& pose,
                                                 double left = 0.0) {
  const Eigen::Vector3d lo = pose.position + Eigen::Vector3d(8.0, left - 0.3, 0.0);
  const Eigen::Vector3d hi = pose.position + Eigen::Vector3d(8.4, left + 0.3, 1.8);
  return testing::render(cam, pose,
                         [&](const Eigen::Vector3d& o, const Eigen::Vector3d& d) -> std::uint8_t {
                           double t0 = 0.0, t1 = 1e9;  // slab test
                           for (int a = 0; a < 3; ++a) {
                             if (std::fabs(d[a]) < 1e-12) {
                               if (o[a] < lo[a] || o[a] > hi[a]) t0 = 2e9;
                               continue;
                             }
                             double ta = (lo[a] - o[a]) / d[a], tb = (hi[a] - o[a]) / d[a];
                             if (ta > tb) std::swap(ta, tb);
                             t0 = std::max(t0, ta);
                             t1 = std::min(t1, tb);
                           }
                           Eigen::Vector3d g;
                           const bool ground = testing::ground_hit(o, d, g);
                           if (t0 <= t1 && (!ground || t0 < (g - o).norm())) return kPerson;
                           return ground ? kGround : sensor::kLabelBackground;
                         });
}

TEST(CameraIpm, Fig5ValuesAndOnePatchPerLayer) {
  Rig rig(ipm_config());
  const pose::PoseEstimate p = camera_pose(25.6, 25.6, 0.0);
  rig.grid.recenter(25.6, 25.6);
  // Left half of the image grass, right half background.
  auto img = testing::render(
      rig.ism.camera(), p.pose,
      [](const Eigen::Vector3d& o, const Eigen::Vector3d& d) -> std::uint8_t {
        Eigen::Vector3d g;
        return testing::ground_hit(o, d, g) && g.y() > 25.6 ? kGround : sensor::kLabelBackground;
      });
  const std::uint32_t n = rig.insert(*img, p);
  const Cells grass = rig.cells(0), person = rig.cells(1);
  EXPECT_EQ(n, grass.size() + person.size());
  EXPECT_EQ(grass.size(), person.size());  // every visible cell once in each layer
  const int q_free = grid::to_prob_u8(0.4), q_grass = grid::to_prob_u8(0.7);
  EXPECT_EQ(count_in(grass, 0.1, 25.6, 25.6, 4.0, 12.0, 0.3, 3.0), [&] {
    int k = 0;
    for_cells_in(grass, 0.1, 25.6, 25.6, 4.0, 12.0, 0.3, 3.0, [&](int q) { k += q == q_grass; });
    return k;
  }());
  for_cells_in(grass, 0.1, 25.6, 25.6, 4.0, 12.0, -3.0, -0.3, [&](int q) { EXPECT_EQ(q, q_free); });
  for (const auto& [ij, q] : person) EXPECT_EQ(q, q_free);
  // Not visible: behind the vehicle, beyond the range.
  EXPECT_EQ(count_in(grass, 0.1, 25.6, 25.6, -10.0, 0.0, -10.0, 10.0), 0);
  EXPECT_EQ(count_in(grass, 0.1, 25.6, 25.6, 16.0, 30.0, -10.0, 10.0), 0);
  EXPECT_GT(count_in(grass, 0.1, 25.6, 25.6, 4.0, 12.0, 0.3, 3.0), 500);
  // Fused with distinct_cells: one update per cell.
  const grid::FuseResult r = rig.grid.fuse(*rig.set[0]);
  EXPECT_EQ(r.applied, grass.size());
  EXPECT_EQ(r.duplicates, 0u);
}

TEST(CameraIpm, CutOffBehindAnElevatedObject) {
  for (bool cut : {true, false}) {
    IpmConfig c = ipm_config();
    c.cut_off = cut;
    Rig rig(c);
    const pose::PoseEstimate p = camera_pose(25.6, 25.6, 0.0);
    rig.grid.recenter(25.6, 25.6);
    auto img = person_image(rig.ism.camera(), p.pose);
    rig.insert(*img, p);
    const Cells grass = rig.cells(0), person = rig.cells(1);
    const int q_free = grid::to_prob_u8(0.4), q_person = grid::to_prob_u8(0.8);
    // In front of the person: visible, not person.
    int front = 0;
    for_cells_in(person, 0.1, 25.6, 25.6, 4.0, 7.6, -0.2, 0.2, [&](int q) {
      EXPECT_EQ(q, q_free);
      ++front;
    });
    EXPECT_GT(front, 50);
    // At its foot: person.
    int foot = 0;
    for_cells_in(person, 0.1, 25.6, 25.6, 7.8, 8.6, -0.25, 0.25,
                 [&](int q) { foot += q == q_person; });
    EXPECT_GT(foot, 3);
    // Beside it, behind: grass as usual.
    int beside = 0;
    for_cells_in(grass, 0.1, 25.6, 25.6, 9.5, 13.0, 2.0, 3.0,
                 [&](int q) { beside += q == grid::to_prob_u8(0.7); });
    EXPECT_GT(beside, 100);
    const int behind_person = count_in(person, 0.1, 25.6, 25.6, 9.0, 13.5, -0.15, 0.15);
    const int behind_grass = count_in(grass, 0.1, 25.6, 25.6, 9.0, 13.5, -0.15, 0.15);
    if (cut) {
      // Behind it: unknown in every layer (not written), not stretched.
      EXPECT_EQ(behind_person, 0);
      EXPECT_EQ(behind_grass, 0);
      EXPECT_GT(rig.ism.counters().cells_cut_off.value(), 100u);
    } else {
      // Without the cut-off the person is stretched over the whole range behind it.
      EXPECT_GT(behind_person, 100);
      for_cells_in(person, 0.1, 25.6, 25.6, 9.0, 13.5, -0.15, 0.15,
                   [&](int q) { EXPECT_EQ(q, q_person); });
    }
  }
}

TEST(CameraIpm, LeaningSilhouetteEdgesAreCutOffToo) {
  // Off the optical axis the person's vertical edges lean in the image (the verticals of a
  // down-pitched camera converge below it): edge columns hold only upper-body pixels, whose
  // ground projection lies metres behind the person. Taking the foot from the neighbouring
  // columns cuts them off.
  const int q_person = grid::to_prob_u8(0.8);
  int stray[2] = {0, 0};
  for (int spread : {0, 2}) {
    IpmConfig c = ipm_config();
    c.cut_off_spread_px = spread;
    Rig rig(c);
    const pose::PoseEstimate p = camera_pose(25.6, 25.6, 0.0);
    rig.grid.recenter(25.6, 25.6);
    auto img = person_image(rig.ism.camera(), p.pose, -3.0);  // 3 m to the right
    rig.insert(*img, p);
    for_cells_in(rig.cells(1), 0.1, 25.6, 25.6, 9.0, 14.0, -6.0, 0.0,
                 [&](int q) { stray[spread / 2] += q == q_person; });
    int foot = 0;
    for_cells_in(rig.cells(1), 0.1, 25.6, 25.6, 7.8, 8.6, -3.3, -2.7,
                 [&](int q) { foot += q == q_person; });
    EXPECT_GT(foot, 3) << spread;
  }
  EXPECT_GT(stray[0], 0);  // per column: person cells behind the person
  EXPECT_EQ(stray[1], 0);  // with the spread: none
}

TEST(CameraIpm, MissingRowsAreNotWritten) {
  Rig rig(ipm_config());
  const pose::PoseEstimate p = camera_pose(25.6, 25.6, 0.0);
  rig.grid.recenter(25.6, 25.6);
  auto img =
      testing::render(rig.ism.camera(), p.pose,
                      [](const Eigen::Vector3d&, const Eigen::Vector3d&) { return kGround; });
  rig.insert(*img, p);
  const std::size_t full = rig.cells(0).size();
  for (int v = 60; v < 80; ++v) {
    img->row_received[static_cast<std::size_t>(v)] = false;
    for (int u = 0; u < 160; ++u)
      img->labels[static_cast<std::size_t>(v) * sensor::kMaxLabelWidth +
                  static_cast<std::size_t>(u)] = sensor::kLabelMissing;
  }
  rig.insert(*img, p);
  EXPECT_LT(rig.cells(0).size(), full);
  EXPECT_EQ(rig.cells(0).size() + rig.ism.counters().cells_missing.value(), full);
  // Wrong size: refused.
  img->width = 80;
  EXPECT_EQ(rig.insert(*img, p), 0u);
  EXPECT_EQ(rig.ism.counters().image_rejected.value(), 1u);
}

TEST(CameraIpm, StaticLutAndDynamicHomographyWriteTheSamePatch) {
  IpmConfig s = ipm_config(PlaneMode::kStatic), d = ipm_config(PlaneMode::kDynamic);
  s.lut_resolution_m = 0.05;
  Rig a(s, 0.05), b(d, 0.05);
  const pose::PoseEstimate p = camera_pose(12.8, 12.8, 0.0);
  a.grid.recenter(12.8, 12.8);
  b.grid.recenter(12.8, 12.8);
  auto img = person_image(a.ism.camera(), p.pose);
  a.insert(*img, p);
  b.insert(*img, p);
  ASSERT_GT(a.set[0]->size(), 10000u);
  EXPECT_EQ(a.cells(0), b.cells(0));
  EXPECT_EQ(a.cells(1), b.cells(1));
}

TEST(CameraIpm, DynamicPlaneFollowsThePitchStaticDoesNot) {
  // A flat 0.5 m marker 10 m ahead, seen with the vehicle pitched 3 deg nose-down.
  const pose::PoseEstimate p = camera_pose(25.6, 25.6, 0.0, 0.0, 0.05);
  double centroid[2] = {0, 0};
  for (PlaneMode mode : {PlaneMode::kDynamic, PlaneMode::kStatic}) {
    Rig rig(ipm_config(mode));
    rig.grid.recenter(25.6, 25.6);
    auto img = testing::render(
        rig.ism.camera(), p.pose,
        [](const Eigen::Vector3d& o, const Eigen::Vector3d& d) -> std::uint8_t {
          Eigen::Vector3d g;
          if (!testing::ground_hit(o, d, g)) return sensor::kLabelBackground;
          return g.x() > 35.6 && g.x() < 36.1 && std::fabs(g.y() - 25.6) < 0.25 ? kCrop : kGround;
        });
    rig.insert(*img, p);
    double sx = 0;
    int n = 0;
    for (const auto& [ij, q] : rig.cells(1)) {
      if (q != grid::to_prob_u8(0.75)) continue;
      sx += (ij.first + 0.5) * 0.1 - 25.6;
      ++n;
    }
    ASSERT_GT(n, 0);
    centroid[mode == PlaneMode::kStatic] = sx / n;
  }
  EXPECT_NEAR(centroid[0], 10.25, 0.1);
  EXPECT_GT(std::fabs(centroid[1] - 10.25), 1.0);
}

TEST(CameraIpm, ValidateNamesTheField) {
  std::string error;
  EXPECT_TRUE(IpmIsm::validate(ipm_config(), error)) << error;
  IpmConfig c = ipm_config();
  c.p_free = 0.6;
  EXPECT_FALSE(IpmIsm::validate(c, error));
  EXPECT_NE(error.find("ipm.p_free"), std::string::npos);
  c = ipm_config();
  c.classes.entries[1].p_class = 0.4;
  EXPECT_FALSE(IpmIsm::validate(c, error));
  EXPECT_NE(error.find("ipm.classes[1].p_class"), std::string::npos);
  c = ipm_config(PlaneMode::kStatic);
  c.lut_resolution_m = 0.01;
  c.max_range_m = 40.0;
  EXPECT_FALSE(IpmIsm::validate(c, error));
  EXPECT_NE(error.find("ipm.lut_resolution_m"), std::string::npos);
  c = ipm_config();
  c.max_cells = 0;
  EXPECT_FALSE(IpmIsm::validate(c, error));
  EXPECT_NE(error.find("ipm.max_cells"), std::string::npos);
}

}  // namespace
}  // namespace fg::ism
