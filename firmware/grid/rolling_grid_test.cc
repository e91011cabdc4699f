#include "grid/rolling_grid.h"

#include <gtest/gtest.h>

#include <map>
#include <random>

namespace fg::grid {
namespace {

TEST(RollingGrid, ScrollKeepsCellsThatStayAndClearsEntering) {
  RollingGrid g({1.0, 16});
  EXPECT_EQ(g.window_i0(), -8);
  g.mark_processed(0, 0);
  g.mark_processed(7, 7);
  g.mark_processed(-8, -8);
  // Move 3 cells east: columns -8..-6 leave, 8..10 enter (cleared).
  EXPECT_EQ(g.recenter(3.5, 0.5), 3 * 16);
  EXPECT_EQ(g.window_i0(), -5);
  EXPECT_TRUE(g.contains(0, 0));
  EXPECT_EQ(g.processed(0, 0), 1);
  EXPECT_EQ(g.processed(7, 7), 1);
  EXPECT_FALSE(g.contains(-8, -8));
  // The storage slot of (-8,-8) now holds entering cell (8,-8): must be clear.
  EXPECT_EQ(g.processed(8, -8), 0);
}

TEST(RollingGrid, ScrollThenQueryEqualsQueryAtTranslatedCoordinates) {
  // Property: mark a random pattern, scroll randomly, and every cell still inside holds its
  // value; every cell that entered is 0.
  std::mt19937 rng(7);
  RollingGrid g({0.5, 64});
  std::map<std::pair<std::int64_t, std::int64_t>, int> truth;
  double x = 0, y = 0;
  std::uniform_int_distribution<int> step(-6, 6);
  for (int round = 0; round < 200; ++round) {
    for (int k = 0; k < 20; ++k) {
      const std::int64_t i = g.window_i0() + rng() % 64;
      const std::int64_t j = g.window_j0() + rng() % 64;
      g.mark_processed(i, j);
      ++truth[{i, j}];
    }
    x += step(rng) * 0.5;
    y += step(rng) * 0.5;
    g.recenter(x, y);
    for (std::int64_t j = g.window_j0(); j < g.window_j0() + 64; ++j) {
      for (std::int64_t i = g.window_i0(); i < g.window_i0() + 64; ++i) {
        const auto it = truth.find({i, j});
        ASSERT_EQ(g.processed(i, j), it == truth.end() ? 0 : it->second) << i << "," << j;
      }
    }
    // Forget truth that left the window: it must not reappear when we come back.
    for (auto it = truth.begin(); it != truth.end();) {
      it = g.contains(it->first.first, it->first.second) ? std::next(it) : truth.erase(it);
    }
  }
}

TEST(RollingGrid, CostIsProportionalToEnteringCells) {
  RollingGrid g({1.0, 256});
  EXPECT_EQ(g.recenter(0.5, 0.5), 0);
  EXPECT_EQ(g.recenter(1.5, 0.5), 256);        // one column
  EXPECT_EQ(g.recenter(1.5, 10.5), 10 * 256);  // ten rows
  EXPECT_EQ(g.recenter(1000.0, 0.5), 256 * 256);  // jump: whole window, once
}

}  // namespace
}  // namespace fg::grid
