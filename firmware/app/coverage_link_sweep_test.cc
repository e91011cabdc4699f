// The change sink on the sweeps of a real implement footprint (app/footprint_test_support.h).
#include "io/coverage_link.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "app/footprint_test_support.h"
#include "core/math.h"
#include "io/store_test_support.h"

namespace fg::io {
namespace {

using core::kPi;

std::vector<std::uint8_t> cells_of(const grid::CoverageMap& m) {
  std::vector<std::uint8_t> out;
  for (std::int64_t j = 0; j < m.height(); ++j) {
    for (std::int64_t i = 0; i < m.width(); ++i) out.push_back(m.passes(i, j));
  }
  return out;
}

TEST(CoverageLink, ChangeSinkHandsEveryChangeOfRealSweepsToTheStore) {
  testing::TempDir d;
  const grid::CoverageMap::Config mc{0.25, 512, 512};
  auto sc = store_config_for(mc, d.path());
  sc.ring_capacity = 1u << 14;
  core::FakeClock clock;
  PosixFileOps ops;
  CoverageStore store(sc, ops, clock);
  store.restore();
  grid::CoverageMap map(mc);
  StoreChangeSink sink(store);
  map.set_change_sink(&sink);
  app::testing::FootprintRig rig;
  // A figure of eight (crossing itself: overlap), steps up to ~0.3 m, sections toggling.
  for (int k = 0; k < 1500; ++k) {
    const double a = k * 0.004;
    pose::Pose2 p{30.0 * std::sin(2 * a), 25.0 * std::sin(a), a + kPi / 2};
    const std::uint16_t on = (k / 100) % 3 == 1 ? 0x0F : 0xFF;
    rig.sweep(p, on, map);
    if (k % 5 == 0) {
      clock.advance_us(50'000);
      store.writer_step(clock.now_us());
    }
  }
  store.writer_step(clock.now_us());
  EXPECT_GT(map.overlap_cells(), 100);
  EXPECT_EQ(store.counters().ring_overflows, 0u);
  const std::vector<std::uint8_t> shadow(store.cells(), store.cells() + store.cell_count());
  EXPECT_EQ(shadow, cells_of(map));
}

}  // namespace
}  // namespace fg::io
