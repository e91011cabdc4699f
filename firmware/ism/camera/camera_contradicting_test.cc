#include "ism/camera/camera_contradicting.h"

#include <gtest/gtest.h>

#include <cstdio>
#include <memory>

#include "ism/camera/camera_test_support.h"
#include "sensor/camera_frame.h"

namespace fg::ism {
namespace {

using testing::camera_grid_spec;
using testing::camera_pose;
using testing::kCrop;
using testing::kGround;

constexpr double kCropHeight = 0.5;
constexpr double kTrackHalfWidth = 0.25;
constexpr double kTrackOffset = 0.9;  ///< tracks at y = +-0.9 m of the drive line (1.8 m gauge)

ContradictingConfig tramline_config(PlaneMode mode = PlaneMode::kDynamic) {
  ContradictingConfig c;
  c.camera.mount = MountPose{0.5, 0.0, 1.5, 0.0, 0.3, 0.0};  // the paper's 1.5 m camera
  c.plane = mode;
  c.crop_height_m = kCropHeight;
  c.evidence_layer = 2;
  c.conflict_layer = 3;
  c.max_range_m = 10.0;
  return c;
}

/// Crop canopy at 0.5 m everywhere except two bare tracks along x at y = y0 +- 0.9 m.
/// A ray over a track drops into it and sees its floor, or the crop wall beside it.
std::unique_ptr<sensor::LabelImage> tramline_image(const CameraModel& cam, const pose::Pose3& pose,
                                                   double y0) {
  auto track_of = [y0](double y) {
    for (double c : {y0 - kTrackOffset, y0 + kTrackOffset}) {
      if (std::fabs(y - c) < kTrackHalfWidth) return c;
    }
    return 1e9;
  };
  return testing::render(cam, pose,
                         [&](const Eigen::Vector3d& o, const Eigen::Vector3d& d) -> std::uint8_t {
                           if (!(d.z() < -1e-9)) return sensor::kLabelBackground;
                           const Eigen::Vector3d top = o + ((kCropHeight - o.z()) / d.z()) * d;
                           const double track = track_of(top.y());
                           if (track > 1e8) return kCrop;
                           const Eigen::Vector3d floor = o + (-o.z() / d.z()) * d;
                           return std::fabs(floor.y() - track) < kTrackHalfWidth ? kGround : kCrop;
                         });
}

struct Rig {
  explicit Rig(const ContradictingConfig& c) : grid(camera_grid_spec(0.1)), ism(c) {
    ev = std::make_unique<grid::IsmPatch>();
    cf = std::make_unique<grid::IsmPatch>();
    set[2] = ev.get();
    set[3] = cf.get();
  }
  std::uint32_t insert(const sensor::LabelImage& img, const pose::PoseEstimate& p) {
    ev->reset(2, true);
    cf->reset(3, true);
    return ism.insert(img, p, grid, set);
  }
  grid::SemanticGrid grid;
  ContradictingIpmIsm ism;
  std::unique_ptr<grid::IsmPatch> ev, cf;
  PatchSet set{};
};

TEST(CameraContradicting, ReliabilityFollowsEq8) {
  const ContradictingIpmIsm ism(tramline_config());
  // sigma_d = d / h * sigma_h; alpha = L^2 / (L^2 + sigma_d^2), L = 0.5 m.
  EXPECT_NEAR(ism.reliability(0.0, 1.5, 0.5), 1.0, 1e-15);
  EXPECT_NEAR(ism.reliability(10.0, 1.5, 0.5), 0.25 / (0.25 + 100.0 / 9.0), 1e-15);
  EXPECT_NEAR(ism.reliability(1.5, 1.5, 0.5), 0.5, 1e-15);  // sigma_d = L
}

/// Double-precision Dempster's rule on {O, F}.
struct DMass {
  double o = 0, f = 0;
};
DMass dempster(const DMass& a, const DMass& b, double& k) {
  const double at = 1 - a.o - a.f, bt = 1 - b.o - b.f;
  k = a.o * b.f + a.f * b.o;
  const double o = a.o * b.o + a.o * bt + at * b.o, f = a.f * b.f + a.f * bt + at * b.f;
  return {o / (1 - k), f / (1 - k)};
}

TEST(CameraContradicting, CombinationMatchesADoublePrecisionReference) {
  Rig rig(tramline_config());
  const pose::PoseEstimate p = camera_pose(25.6, 25.6, 0.0);
  rig.grid.recenter(25.6, 25.6);
  auto img = tramline_image(rig.ism.camera(), p.pose, 25.6);
  rig.insert(*img, p);
  ASSERT_GT(rig.ev->size(), 3000u);
  const auto views = rig.ism.views(p.pose);
  const ContradictingConfig& c = rig.ism.config();
  std::uint32_t checked = 0, conflicting = 0;
  double worst_m = 0.0, worst_k = 0.0;
  std::uint32_t ci = 0;
  for (std::uint32_t n = 0; n < rig.ev->size(); ++n) {
    const grid::IsmPatch::Entry& e = (*rig.ev)[n];
    const double x = (e.i + 0.5) * 0.1, y = (e.j + 0.5) * 0.1;
    const double d = std::hypot(x - views[0].nadir_odom.x(), y - views[0].nadir_odom.y());
    DMass m[2];
    for (int pl = 0; pl < 2; ++pl) {
      double lo, hi;
      if (!row_span(views[static_cast<std::size_t>(pl)], y, lo, hi) || x < lo || x > hi) continue;
      const PackedPixel px = rig.ism.pixel(pl, views[static_cast<std::size_t>(pl)], x, y);
      const std::uint8_t label = img->at(px & 0xFF, static_cast<std::uint16_t>(px >> 8));
      const double alpha =
          rig.ism.reliability(d, views[static_cast<std::size_t>(pl)].camera_height_m,
                              pl == 0 ? c.sigma_ground_m : c.sigma_crop_m);
      if (label == kCrop) m[pl].o = c.crop_mass * alpha;
      if (label == kGround) m[pl].f = c.ground_mass * alpha;
    }
    double k = 0.0;
    const DMass ref = dempster(m[0], m[1], k);
    worst_m =
        std::max({worst_m, std::fabs(e.a / 65535.0 - ref.o), std::fabs(e.b / 65535.0 - ref.f)});
    ++checked;
    // The conflict patch has an entry for each cell where both planes committed.
    const double both = (m[0].o + m[0].f) * (m[1].o + m[1].f);
    if (std::round(both * 65535.0) > 0) {
      ASSERT_LT(ci, rig.cf->size());
      const grid::IsmPatch::Entry& q = (*rig.cf)[ci++];
      ASSERT_EQ(q.i, e.i);
      ASSERT_EQ(q.j, e.j);
      const double p_ref = 0.5 + (c.p_conflict - 0.5) * (2 * k - both);
      worst_k = std::max(worst_k, std::fabs(q.a / 256.0 - p_ref));
      conflicting += k > 0.1;
    }
  }
  EXPECT_EQ(ci, rig.cf->size());
  EXPECT_EQ(checked, rig.ev->size());
  EXPECT_GT(conflicting, 50u);  // the reference saw real conflicts, not only agreement
  EXPECT_LT(worst_m, 4.0 / 65535.0);
  EXPECT_LT(worst_k, 0.5 / 256.0 + 1e-4);
}

TEST(CameraContradicting, TramlinesShowAsConflict) {
  for (PlaneMode mode : {PlaneMode::kDynamic, PlaneMode::kStatic}) {
    Rig rig(tramline_config(mode));
    const double y0 = 25.6;
    rig.grid.recenter(25.6, y0);
    // Drive 10 m along the tramline, one image every 0.5 m.
    for (int f = 0; f < 20; ++f) {
      const pose::PoseEstimate p = camera_pose(10.0 + 0.5 * f, y0, 0.0);
      auto img = tramline_image(rig.ism.camera(), p.pose, y0);
      rig.insert(*img, p);
      rig.grid.fuse(*rig.ev);
      rig.grid.fuse(*rig.cf);
    }
    // Score the driven stretch that every frame saw well: x 22 .. 28 (4 .. 10 m ahead of the
    // first frames' cameras, 2.5 .. 8.5 m of the last).
    int near_n = 0, near_c = 0, far_n = 0, far_c = 0, rows = 0, rows_both = 0;
    for (std::int64_t i = 220; i < 280; ++i) {
      bool track_hit[2] = {false, false};
      for (std::int64_t j = 0; j < 512; ++j) {
        const double y = (j + 0.5) * 0.1 - y0;
        if (std::fabs(y) > 3.0) continue;
        const double to_track = std::min(std::fabs(y - kTrackOffset), std::fabs(y + kTrackOffset));
        const bool conflict = rig.grid.probability(3, i, j) > 0.6;
        if (to_track <= 0.6) {
          ++near_n;
          near_c += conflict;
          if (conflict) track_hit[y > 0] = true;
        } else if (to_track >= 0.8) {
          ++far_n;
          far_c += conflict;
        }
      }
      ++rows;
      rows_both += track_hit[0] && track_hit[1];
    }
    const double near = static_cast<double>(near_c) / near_n,
                 far = static_cast<double>(far_c) / far_n;
    std::printf(
        "[ tramline %s ] conflict cells: %.1f %% within 0.6 m of a track, %.2f %% 0.8 m or more "
        "away; "
        "%d of %d rows show both tracks\n",
        mode == PlaneMode::kStatic ? "static" : "dynamic", 100 * near, 100 * far, rows_both, rows);
    // The conflict is a band of ~0.2-0.3 m at the track edges (of the 1.2 m scored per track).
    EXPECT_GT(near, 0.12);
    EXPECT_LT(far, 0.01);
    EXPECT_GE(rows_both, rows * 95 / 100);  // continuous along both tramlines
  }
}

TEST(CameraContradicting, ValidateNamesTheField) {
  std::string error;
  EXPECT_TRUE(ContradictingIpmIsm::validate(tramline_config(), error)) << error;
  ContradictingConfig c = tramline_config();
  c.crop_height_m = 1.6;  // above the camera
  EXPECT_FALSE(ContradictingIpmIsm::validate(c, error));
  EXPECT_NE(error.find("contradicting.crop_height_m"), std::string::npos);
  c = tramline_config();
  c.conflict_layer = c.evidence_layer;
  EXPECT_FALSE(ContradictingIpmIsm::validate(c, error));
  EXPECT_NE(error.find("contradicting.conflict_layer"), std::string::npos);
  c = tramline_config();
  c.ground_classes.ids[0] = kCrop;
  EXPECT_FALSE(ContradictingIpmIsm::validate(c, error));
  EXPECT_NE(error.find("crop_classes and ground_classes"), std::string::npos);
}

}  // namespace
}  // namespace fg::ism
