#include "grid/coverage_map.h"

#include <gtest/gtest.h>

#include <utility>
#include <vector>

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

namespace fg::grid {
namespace {

struct RecordingSink final : CoverageChangeSink {
  std::vector<std::pair<std::uint32_t, std::uint8_t>> changes;
  void on_pass_change(std::uint32_t index, std::uint8_t passes) override {
    changes.emplace_back(index, passes);
  }
};

TEST(CoverageMap, ReportsEveryChangeAndLoadsARestoredMap) {
  CoverageMap m({1.0, 16, 16});
  RecordingSink sink;
  m.set_change_sink(&sink);
  m.add_pass(2, 3);
  m.add_pass(2, 3);
  m.add_pass(-5, 0);  // outside: no change
  ASSERT_EQ(sink.changes.size(), 2u);
  EXPECT_EQ(sink.changes[1], (std::pair<std::uint32_t, std::uint8_t>{3 * 16 + 2, 2}));
  for (int k = 0; k < 300; ++k) m.add_pass(0, 0);
  EXPECT_EQ(sink.changes.size(), 2u + 255u);  // saturated passes change nothing
  std::vector<std::uint8_t> restored(m.cells(), m.cells() + m.cell_count());
  CoverageMap n({1.0, 16, 16});
  EXPECT_FALSE(n.load_passes(restored.data(), restored.size() - 1));
  ASSERT_TRUE(n.load_passes(restored.data(), restored.size()));
  EXPECT_EQ(n.processed_cells(), m.processed_cells());
  EXPECT_EQ(n.overlap_cells(), m.overlap_cells());
  EXPECT_EQ(n.passes(2, 3), 2);
  // A new field: every cell back to 0 passes, the counts too, the sink not told.
  const std::size_t told = sink.changes.size();
  m.clear();
  EXPECT_EQ(m.processed_cells(), 0);
  EXPECT_EQ(m.overlap_cells(), 0);
  EXPECT_EQ(m.passes(2, 3), 0);
  EXPECT_EQ(m.passes(0, 0), 0);
  EXPECT_EQ(sink.changes.size(), told);
  m.add_pass(2, 3);
  EXPECT_EQ(m.processed_cells(), 1);
}

}  // namespace
}  // namespace fg::grid

#include "grid/coverage_prior.h"

namespace fg::grid {
namespace {

TEST(CoveragePrior, SeedsEnteringCellsFromTheGlobalMap) {
  CoverageMap global({0.5, 64, 64});  // map origin at the centre: x, y in [-16, 16)
  const Lattice local{0.0, 0.0, 0.25};
  CoveragePrior link(global, local, 2000);
  global.add_pass(32 + 4, 32 + 2);             // global cell around x = 2..2.5, y = 1..1.5
  EXPECT_EQ(link.prior_log_odds(8, 4), 2000);  // local cell centre (2.125, 1.125)
  EXPECT_EQ(link.prior_log_odds(0, 0), 0);
  link.fold(8, 4, 3000);  // leaving cells add nothing: the sweep already wrote the global map
  EXPECT_EQ(global.processed_cells(), 1);
}

}  // namespace
}  // namespace fg::grid
