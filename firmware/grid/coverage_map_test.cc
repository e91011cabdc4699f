#include "grid/coverage_map.h"

#include <gtest/gtest.h>

namespace fg::grid {
namespace {

TEST(CoverageMap, CountsProcessedAndOverlapIncrementally) {
  CoverageMap m({0.5, 64, 32});
  EXPECT_DOUBLE_EQ(m.lattice().origin_x_m, -16.0);
  EXPECT_DOUBLE_EQ(m.lattice().origin_y_m, -8.0);
  m.add_pass(3, 4);
  m.add_pass(3, 4);
  m.add_pass(3, 4);
  m.add_pass(5, 5);
  EXPECT_EQ(m.passes(3, 4), 3);
  EXPECT_EQ(m.processed_cells(), 2);
  EXPECT_EQ(m.overlap_cells(), 1);
  EXPECT_DOUBLE_EQ(m.processed_area_m2(), 0.5);
  EXPECT_DOUBLE_EQ(m.overlap_area_m2(), 0.25);
}

TEST(CoverageMap, SaturatesAndCountsOutside) {
  CoverageMap m({1.0, 16, 16});
  for (int k = 0; k < 300; ++k) m.add_pass(0, 0);
  EXPECT_EQ(m.passes(0, 0), 255);
  EXPECT_EQ(m.overlap_cells(), 1);
  m.add_pass(-1, 0);
  m.add_pass(16, 3);
  EXPECT_EQ(m.passes_outside(), 2u);
  EXPECT_EQ(m.passes(-1, 0), 0);
  EXPECT_EQ(m.processed_cells(), 1);
}

}  // namespace
}  // namespace fg::grid
