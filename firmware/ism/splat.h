// The bounded Gaussian splat of the LiDAR points (ism/lidar/lidar_downward.h, "Splat") and the
// camera detection blobs (ism/camera/camera_bbox.h): for each cell whose centre has Mahalanobis
// distance d <= k from the point,
//   w(d) = (exp(-d^2/2) - exp(-k^2/2)) / (1 - exp(-k^2/2)),
// 1 in the cell holding the point, exactly 0 at the truncation boundary (no step).
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>

#include "core/math.h"
#include "grid/polygon_raster.h"

namespace fg::ism {

/// w(d^2) above for truncation k (k2 = k^2): 1 at 0, 0 at and beyond k.
/// The reference definition (two std::exp); splat_gaussian evaluates it with splat_exp.
inline double splat_weight(double d2, double k2);

/// exp(-u) for 0 <= u < kSplatExpMax (d^2 / 2 inside k <= 6 sigma): exp(-n / 32) from a
/// table (577 doubles, 4.5 KiB, built once) times the degree-6 Taylor polynomial of exp(-r),
/// 0 <= r < 1/32. Relative error < 1e-14 (truncation 6e-15 + rounding); inline, where
/// std::exp is a libm call per splat cell. Outside the range: std::exp.
inline constexpr double kSplatExpMax = 18.0;
inline double splat_exp(double u);

/// Visits visit(i, j, w) for the cell containing `centre` (w = 1) and every other cell of `lat`
/// whose centre lies within Mahalanobis distance k of `centre` under `cov` with w > 0, at most
/// `max_cells` visits in all. k is reduced when the ellipse has more than max_cells cells
/// (`shrunk` set). A non-positive-definite `cov` visits the centre cell only.
/// w is splat_weight's with splat_exp for its exponentials (|error| < 2e-13 in the tests: the
/// ProbU8 values the ISM derives were identical in all 4.9 M cells compared).
/// Cost: O(visits + rows of the ellipse); no allocation, no libm call per cell. Returns the
/// visits.
template <typename Visit>
std::uint32_t splat_gaussian(const Eigen::Vector2d& centre, const Eigen::Matrix2d& cov, double k,
                             std::uint32_t max_cells, const grid::Lattice& lat, bool& shrunk,
                             bool& capped, Visit&& visit);

inline double splat_weight(double d2, double k2) {
  if (d2 >= k2) return 0.0;
  const double c = std::exp(-0.5 * k2);
  return (std::exp(-0.5 * d2) - c) / (1.0 - c);
}

namespace detail {
inline constexpr int kSplatExpPerUnit = 32;
using SplatExpTable =
    std::array<double, static_cast<std::size_t>(kSplatExpMax) * kSplatExpPerUnit + 1>;
inline const SplatExpTable& splat_exp_table() {
  static const SplatExpTable table = [] {
    SplatExpTable t{};
    for (std::size_t n = 0; n < t.size(); ++n) {
      t[n] = std::exp(-static_cast<double>(n) / kSplatExpPerUnit);
    }
    return t;
  }();
  return table;
}
/// floor / ceil of a double well inside the int64 range, without libm.
inline std::int64_t floor_i64(double x) {
  const auto t = static_cast<std::int64_t>(x);
  return t - (x < static_cast<double>(t));
}
inline std::int64_t ceil_i64(double x) {
  const auto t = static_cast<std::int64_t>(x);
  return t + (x > static_cast<double>(t));
}
}  // namespace detail

namespace detail {
/// splat_exp for 0 <= u < kSplatExpMax (the caller checks).
inline double splat_exp_in_range(const SplatExpTable& table, double u) {
  const int n = static_cast<int>(u * kSplatExpPerUnit);
  const double r = u - static_cast<double>(n) * (1.0 / kSplatExpPerUnit);  // exact
  const double r2 = r * r;  // Estrin: a shorter dependency chain than Horner
  const double poly = (1.0 - r) + r2 * (0.5 - r * (1.0 / 6)) +
                      (r2 * r2) * ((1.0 / 24 - r * (1.0 / 120)) + r2 * (1.0 / 720));
  return table[static_cast<std::size_t>(n)] * poly;
}
}  // namespace detail

inline double splat_exp(double u) {
  if (!(u >= 0.0 && u < kSplatExpMax)) return std::exp(-u);
  return detail::splat_exp_in_range(detail::splat_exp_table(), u);
}

template <typename Visit>
std::uint32_t splat_gaussian(const Eigen::Vector2d& centre, const Eigen::Matrix2d& cov, double k,
                             std::uint32_t max_cells, const grid::Lattice& lat, bool& shrunk,
                             bool& capped, Visit&& visit) {
  shrunk = false;
  capped = false;
  if (max_cells == 0) return 0;
  const double res = lat.resolution_m;
  const double inv_res = 1.0 / res;
  const std::int64_t ic = detail::floor_i64((centre.x() - lat.origin_x_m) * inv_res);
  const std::int64_t jc = detail::floor_i64((centre.y() - lat.origin_y_m) * inv_res);
  visit(ic, jc, 1.0);
  std::uint32_t visits = 1;
  const double sxx = cov(0, 0), syy = cov(1, 1), sxy = 0.5 * (cov(0, 1) + cov(1, 0));
  const double det = sxx * syy - sxy * sxy;
  if (!(sxx > 0.0) || !(syy > 0.0) || !(det > 1e-18) || !(k > 0.0)) return visits;
  // Shrink k so that the ellipse area in cells fits the cap.
  const double cells = core::kPi * k * k * std::sqrt(det) * inv_res * inv_res;
  if (cells > static_cast<double>(max_cells)) {
    k *= std::sqrt(static_cast<double>(max_cells) / cells);
    shrunk = true;
  }
  const double k2 = k * k;
  // Inside the ellipse 0 <= d^2 < k^2, so one check per splat selects the table (k <= 6).
  const detail::SplatExpTable& exp_table = detail::splat_exp_table();
  const bool in_table = k2 < 2.0 * kSplatExpMax;
  auto gauss = [&](double u) {
    return in_table ? detail::splat_exp_in_range(exp_table, u < 0.0 ? 0.0 : u) : std::exp(-u);
  };
  const double floor_w =
      in_table ? detail::splat_exp_in_range(exp_table, 0.5 * k2) : std::exp(-0.5 * k2);
  const double scale_w = 1.0 / (1.0 - floor_w);
  const double a = syy / det, b = -sxy / det, c = sxx / det;  // information matrix
  const double inv_a = 1.0 / a;
  const double hy = k * std::sqrt(syy);
  const std::int64_t j_lo = detail::ceil_i64((centre.y() - hy - lat.origin_y_m) * inv_res - 0.5);
  const std::int64_t j_hi = detail::floor_i64((centre.y() + hy - lat.origin_y_m) * inv_res - 0.5);
  // Rows from the point outwards: jc, jc+1, jc-1, jc+2, ... so the hard cap drops far rows.
  const std::int64_t reach = std::max(j_hi - jc, jc - j_lo);
  for (std::int64_t r = 0; r <= reach; ++r) {
    for (int side = 0; side < (r == 0 ? 1 : 2); ++side) {
      const std::int64_t j = side == 0 ? jc + r : jc - r;
      if (j < j_lo || j > j_hi) continue;
      const double dy = lat.origin_y_m + (static_cast<double>(j) + 0.5) * res - centre.y();
      // a dx^2 + 2 b dy dx + c dy^2 <= k^2
      const double disc = b * b * dy * dy - a * (c * dy * dy - k2);
      if (disc < 0.0) continue;
      const double sq = std::sqrt(disc);
      // The span is widened by a cell each side: membership is decided by d2 < k2 alone.
      const double x_lo = centre.x() + (-b * dy - sq) * inv_a;
      const double x_hi = centre.x() + (-b * dy + sq) * inv_a;
      const std::int64_t i_lo = detail::ceil_i64((x_lo - lat.origin_x_m) * inv_res - 0.5) - 1;
      const std::int64_t i_hi = detail::floor_i64((x_hi - lat.origin_x_m) * inv_res - 0.5) + 1;
      const double by = 2.0 * b * dy, cyy = c * dy * dy;  // d2 = dx (a dx + 2 b dy) + c dy^2
      for (std::int64_t i = i_lo; i <= i_hi; ++i) {
        if (i == ic && j == jc) continue;
        const double dx = lat.origin_x_m + (static_cast<double>(i) + 0.5) * res - centre.x();
        const double d2 = dx * (a * dx + by) + cyy;
        if (!(d2 < k2)) continue;
        const double w = (gauss(0.5 * d2) - floor_w) * scale_w;
        if (!(w > 0.0)) continue;
        if (visits >= max_cells) {
          capped = true;
          return visits;
        }
        visit(i, j, w);
        ++visits;
      }
    }
  }
  return visits;
}

}  // namespace fg::ism
