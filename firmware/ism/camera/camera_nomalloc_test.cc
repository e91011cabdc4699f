// No heap allocation in the camera ISMs' insert + fuse after construction. The allocation
// hooks are in core/allocation_counter_test_support.h (this translation unit only).
#include <gtest/gtest.h>

#include <memory>

#include "ism/camera/camera_bbox.h"
#include "ism/camera/camera_contradicting.h"
#include "ism/camera/camera_ipm.h"
#include "ism/camera/camera_test_support.h"
#include "sensor/camera_frame.h"
// Last: it defines posix_memalign, which Eigen's headers declare first.
#include "core/allocation_counter_test_support.h"

namespace fg::ism {
namespace {

using testing::camera_pose;

TEST(CameraAllocation, InsertAndFuseAllocateNothing) {
  grid::SemanticGrid grid(testing::camera_grid_spec(0.1));
  grid.recenter(25.6, 25.6);
  std::array<std::unique_ptr<grid::IsmPatch>, 4> patches;
  PatchSet set{};
  for (std::size_t l = 0; l < 4; ++l) {
    patches[l] = std::make_unique<grid::IsmPatch>();
    set[l] = patches[l].get();
  }
  IpmConfig ic;
  ic.classes.count = 2;
  ic.classes.entries[0] = {testing::kGround, 0, 0.7, false};
  ic.classes.entries[1] = {testing::kPerson, 1, 0.8, true};
  IpmIsm dynamic_ipm(ic);
  ic.plane = PlaneMode::kStatic;
  IpmIsm static_ipm(ic);
  BboxConfig bc;
  bc.classes.count = 1;
  bc.classes.entries[0] = {testing::kPerson, 1, 0.8, true};
  BboxIsm bbox(bc);
  ContradictingConfig cc;
  cc.evidence_layer = 2;
  cc.conflict_layer = 3;
  ContradictingIpmIsm contradicting(cc);

  auto img =
      testing::render(dynamic_ipm.camera(), camera_pose(25.6, 25.6, 0.3).pose,
                      [](const Eigen::Vector3d& o, const Eigen::Vector3d& d) -> std::uint8_t {
                        Eigen::Vector3d g;
                        if (!testing::ground_hit(o, d, g)) return sensor::kLabelBackground;
                        if (std::fabs(g.y() - 27.0) < 0.3) return testing::kPerson;
                        return std::fmod(g.y(), 3.0) < 0.5 ? testing::kGround : testing::kCrop;
                      });
  auto list = std::make_unique<sensor::DetectionList>();
  list->count = 4;
  for (int k = 0; k < 4; ++k) {
    sensor::Detection& d = list->detections[static_cast<std::size_t>(k)];
    d.class_id = testing::kPerson;
    d.confidence = 0.9;
    d.u_min = 20.0 + 30 * k;
    d.u_max = d.u_min + 12.0;
    d.v_min = 50.0;
    d.v_max = 90.0 + k;
    d.has_distance = k % 2 == 1;
    d.distance_m = 8.0;
  }

  auto cycle = [&](int frame) {
    const pose::PoseEstimate p = camera_pose(25.6 + 0.1 * frame, 25.6, 0.3, 0.01, -0.02);
    for (std::size_t l = 0; l < 4; ++l) set[l]->reset(static_cast<std::uint8_t>(l), l != 1);
    (frame % 2 ? static_ipm : dynamic_ipm).insert(*img, p, grid, set);
    bbox.insert(*list, p, grid, set);
    for (std::size_t l = 0; l < 2; ++l) grid.fuse(*set[l]);
    set[2]->reset(2, true);
    set[3]->reset(3, true);
    contradicting.insert(*img, p, grid, set);
    grid.fuse(*set[2]);
    grid.fuse(*set[3]);
  };
  cycle(0);  // warm up (function-local statics, e.g. the splat exp table)
  fg::testing::allocations_reset();
  fg::testing::allocations_arm(true);
  for (int f = 1; f <= 20; ++f) cycle(f);
  fg::testing::allocations_arm(false);
  EXPECT_EQ(fg::testing::allocations(), 0);
  // The loop really mapped.
  EXPECT_GT(dynamic_ipm.counters().cells_mapped.value(), 50000u);
  EXPECT_GT(static_ipm.counters().cells_mapped.value(), 50000u);
  EXPECT_GT(static_ipm.counters().cells_cut_off.value(), 0u);
  EXPECT_GE(bbox.counters().detections_mapped.value(), 40u);
  EXPECT_GT(contradicting.counters().cells_mapped.value(), 50000u);
}

}  // namespace
}  // namespace fg::ism
