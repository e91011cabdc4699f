// Scan-line rasterisation of a small polygon into grid cells by the cell-centre rule.
//
// A cell is inside when its centre is inside the polygon, with half-open edges (a centre on
// a left/bottom edge is in, on a right/top edge is out). Two polygons that share an edge, with
// bit-identical end points, therefore never both claim a cell and leave no gap between them:
// consecutive footprint sweeps and neighbouring sections partition the plane exactly.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>

namespace fg::grid {

struct Vec2 {
  double x = 0.0;
  double y = 0.0;
};

/// Axis-aligned cell lattice: cell (i, j) spans [ox + i*res, ox + (i+1)*res) x (same in y).
struct Lattice {
  double origin_x_m = 0.0;
  double origin_y_m = 0.0;
  double resolution_m = 1.0;
};

inline constexpr int kMaxPolygonVertices = 8;

/// Calls visit(i, j) once for every cell whose centre lies inside the polygon `pts[0..n)`
/// (n <= kMaxPolygonVertices, any winding, self-intersections by the even-odd rule), limited
/// to i in [i_min, i_max), j in [j_min, j_max) and to at most `max_cells` visits.
/// Cost: O(rows x n log n + cells visited). No allocation. Returns the number of visits.
template <typename Visit>
std::int64_t rasterize_polygon(const Vec2* pts, int n, const Lattice& lat, std::int64_t i_min,
                               std::int64_t i_max, std::int64_t j_min, std::int64_t j_max,
                               std::int64_t max_cells, Visit&& visit) {
  if (n < 3 || n > kMaxPolygonVertices) return 0;
  double y_lo = pts[0].y, y_hi = pts[0].y;
  for (int k = 1; k < n; ++k) {
    y_lo = std::min(y_lo, pts[k].y);
    y_hi = std::max(y_hi, pts[k].y);
  }
  const double inv = 1.0 / lat.resolution_m;
  // Rows whose centre y_c satisfies y_lo <= y_c < y_hi.
  std::int64_t j0 = static_cast<std::int64_t>(std::ceil((y_lo - lat.origin_y_m) * inv - 0.5));
  std::int64_t j1 = static_cast<std::int64_t>(std::ceil((y_hi - lat.origin_y_m) * inv - 0.5));
  j0 = std::max(j0, j_min);
  j1 = std::min(j1, j_max);
  std::int64_t visited = 0;
  double xs[kMaxPolygonVertices];
  for (std::int64_t j = j0; j < j1; ++j) {
    const double yc = lat.origin_y_m + (static_cast<double>(j) + 0.5) * lat.resolution_m;
    int count = 0;
    for (int k = 0; k < n; ++k) {
      // Canonical orientation (lower end first) so a shared edge gives the same x in both
      // polygons that use it, whichever direction each walks it.
      Vec2 a = pts[k];
      Vec2 b = pts[(k + 1) % n];
      if (b.y < a.y || (b.y == a.y && b.x < a.x)) std::swap(a, b);
      if (a.y <= yc && yc < b.y) xs[count++] = a.x + (yc - a.y) * (b.x - a.x) / (b.y - a.y);
    }
    std::sort(xs, xs + count);
    for (int k = 0; k + 1 < count; k += 2) {
      std::int64_t i0 = static_cast<std::int64_t>(std::ceil((xs[k] - lat.origin_x_m) * inv - 0.5));
      std::int64_t i1 =
          static_cast<std::int64_t>(std::ceil((xs[k + 1] - lat.origin_x_m) * inv - 0.5));
      i0 = std::max(i0, i_min);
      i1 = std::min(i1, i_max);
      for (std::int64_t i = i0; i < i1; ++i) {
        if (visited >= max_cells) return visited;
        visit(i, j);
        ++visited;
      }
    }
  }
  return visited;
}

}  // namespace fg::grid
