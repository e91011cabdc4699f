#include "grid/polygon_raster.h"

#include <gtest/gtest.h>

#include <map>
#include <random>
#include <utility>

namespace fg::grid {
namespace {

using Cells = std::map<std::pair<std::int64_t, std::int64_t>, int>;

Cells raster(const Vec2* pts, int n, const Lattice& lat) {
  Cells cells;
  rasterize_polygon(pts, n, lat, -1000, 1000, -1000, 1000, 1 << 20,
                    [&](std::int64_t i, std::int64_t j) {
                      ++cells[{i, j}];
                    });
  return cells;
}

TEST(PolygonRaster, AxisAlignedRectangleCoversExactCells) {
  const Lattice lat{0.0, 0.0, 0.25};
  const Vec2 rect[4] = {{-6, 0}, {6, 0}, {6, 100}, {-6, 100}};
  const Cells c = raster(rect, 4, lat);
  EXPECT_EQ(c.size(), 48u * 400u);  // 12 m x 100 m at 0.25 m
  EXPECT_EQ(c.count({-24, 0}), 1u);
  EXPECT_EQ(c.count({23, 399}), 1u);
  EXPECT_EQ(c.count({24, 0}), 0u);
}

TEST(PolygonRaster, RotatedRectangleAreaWithinEdgeQuantisation) {
  const Lattice lat{0.0, 0.0, 0.1};
  const double c = std::cos(0.3), s = std::sin(0.3);
  auto rot = [&](double x, double y) { return Vec2{c * x - s * y, s * x + c * y}; };
  const Vec2 rect[4] = {rot(0, 0), rot(10, 0), rot(10, 4), rot(0, 4)};
  const double area = static_cast<double>(raster(rect, 4, lat).size()) * 0.01;
  EXPECT_NEAR(area, 40.0, 0.4);
}

TEST(PolygonRaster, SharedEdgesPartitionThePlane) {
  // A strip cut into random quads that share exact edge points: every cell centre inside the
  // strip belongs to exactly one quad — the property that makes consecutive sweeps seamless.
  std::mt19937 rng(42);
  std::uniform_real_distribution<double> jitter(-0.15, 0.15);  // keeps the quads simple
  const Lattice lat{0.0, 0.0, 0.2};
  Vec2 left{jitter(rng), 0}, right{5 + jitter(rng), jitter(rng)};
  Cells total;
  for (int k = 1; k <= 60; ++k) {
    const Vec2 nl{jitter(rng) + 0.1 * k, k * 0.37 + jitter(rng)};
    const Vec2 nr{5 + jitter(rng) + 0.1 * k, k * 0.37 + jitter(rng)};
    const Vec2 quad[4] = {left, right, nr, nl};
    for (const auto& [cell, n] : raster(quad, 4, lat)) total[cell] += n;
    left = nl;
    right = nr;
  }
  for (const auto& [cell, n] : total) ASSERT_EQ(n, 1) << cell.first << "," << cell.second;
  // ~60 x 0.37 m x 5 m of strip at 0.04 m2 a cell.
  EXPECT_NEAR(static_cast<double>(total.size()) * 0.04, 60 * 0.37 * 5, 6.0);
}

TEST(PolygonRaster, RespectsClipAndCap) {
  const Lattice lat{0.0, 0.0, 1.0};
  const Vec2 rect[4] = {{0, 0}, {10, 0}, {10, 10}, {0, 10}};
  std::int64_t n = rasterize_polygon(rect, 4, lat, 2, 5, 0, 3, 1000, [](auto, auto) {});
  EXPECT_EQ(n, 9);
  n = rasterize_polygon(rect, 4, lat, 0, 10, 0, 10, 7, [](auto, auto) {});
  EXPECT_EQ(n, 7);
}

TEST(PolygonRaster, DegenerateQuadCoversNothing) {
  const Lattice lat{0.0, 0.0, 0.25};
  const Vec2 line[4] = {{0, 0}, {5, 0}, {5, 0}, {0, 0}};
  EXPECT_TRUE(raster(line, 4, lat).empty());
}

}  // namespace
}  // namespace fg::grid
