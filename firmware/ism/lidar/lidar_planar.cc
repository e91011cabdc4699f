#include "ism/lidar/lidar_planar.h"

#include <algorithm>

#include "core/math.h"
#include "grid/evidence.h"
#include "grid/log_odds.h"
#include "ism/geometry.h"
#include "sensor/lidar_scan.h"

namespace fg::ism {
namespace {

// floor and ceil to integers without a libm call (x86-64's baseline has no roundsd); the
// arguments are cell coordinates, far inside the int64 range.
std::int64_t floor_i(double x) {
  const auto t = static_cast<std::int64_t>(x);
  return t - (static_cast<double>(t) > x);
}
std::int64_t ceil_i(double x) {
  const auto t = static_cast<std::int64_t>(x);
  return t + (static_cast<double>(t) < x);
}

}  // namespace

bool PlanarLidarIsm::validate(const PlanarConfig& c, std::string& error) {
  const LidarGeometry& g = c.geometry;
  if (g.beam_count == 0 || g.beam_count > sensor::kMaxLidarBeams) {
    error = "lidar: beam_count " + std::to_string(g.beam_count) + " not in 1.." +
            std::to_string(sensor::kMaxLidarBeams);
    return false;
  }
  if (!std::isfinite(g.start_angle_rad) || !std::isfinite(g.angle_increment_rad)) {
    error = "lidar: start_angle / angle_increment must be finite";
    return false;
  }
  if (!(g.min_range_m >= 0.0) || !(g.max_range_m > g.min_range_m) || g.max_range_m > 65.535) {
    error = "lidar: need 0 <= min_range_m < max_range_m <= 65.535";
    return false;
  }
  if (c.layer < 0 || c.layer >= grid::kMaxLayers) {
    error = "lidar: layer not in 0..7";
    return false;
  }
  if (!(c.p_free > 0.0 && c.p_free < 0.5) || !(c.p_occ > 0.5 && c.p_occ < 1.0)) {
    error = "lidar: need 0 < p_free < 0.5 < p_occ < 1";
    return false;
  }
  if (!(c.resolution_m >= 0.005 && c.resolution_m <= 10.0)) {
    error = "lidar: the grid resolution must be in 0.005 .. 10 m";
    return false;
  }
  if (max_spans(c) > grid::IsmPatch::kMaxSpans) {
    error = "a scan of beam_count = " + std::to_string(g.beam_count) +
            " beams to max_range_m = " + std::to_string(g.max_range_m) +
            " at grid.resolution_m = " + std::to_string(c.resolution_m) + " may need " +
            std::to_string(max_spans(c)) + " free spans, over the " +
            std::to_string(grid::IsmPatch::kMaxSpans) +
            " a patch holds: shorten max_range_m, use fewer beams or a coarser grid";
    return false;
  }
  const int q_occ = grid::to_prob_u8(c.p_occ), q_free = grid::to_prob_u8(c.p_free);
  if (q_occ - grid::kProbUnknown < grid::kProbUnknown - q_free) {
    error =
        "lidar: p_occ must be at least as informative as p_free (|p_occ - 0.5| >= "
        "|0.5 - p_free|) so that a hit wins over a neighbouring ray's free in one scan";
    return false;
  }
  return true;
}

std::uint64_t PlanarLidarIsm::max_crossings(const PlanarConfig& c) {
  const LidarGeometry& g = c.geometry;
  const double cells = g.max_range_m / c.resolution_m;
  const auto radial = static_cast<std::uint64_t>(std::ceil(cells)) + 1;
  const auto between =
      static_cast<std::uint64_t>(std::ceil(cells * (1.0 + std::fabs(g.angle_increment_rad)))) + 1;
  const std::uint64_t beams = g.beam_count;
  return (beams + 1) * radial + (beams > 0 ? beams - 1 : 0) * between;
}

std::uint64_t PlanarLidarIsm::max_spans(const PlanarConfig& c) {
  // Spans are disjoint and hold a cell each: no more than the cells of the field of view's
  // sector of the max_range disc (+ a ring of boundary cells).
  const LidarGeometry& g = c.geometry;
  const double cells = g.max_range_m / c.resolution_m + 1.0;
  const double fov = std::min(2.0 * core::kPi, g.beam_count * std::fabs(g.angle_increment_rad));
  const auto sector =
      static_cast<std::uint64_t>(std::ceil(0.5 * fov * cells * cells + (fov + 2.0) * cells));
  return std::min(max_crossings(c) / 2 + g.beam_count, sector);
}

PlanarLidarIsm::PlanarLidarIsm(const PlanarConfig& config)
    : config_(config),
      r_mount_(rotation_rpy(config.geometry.mount.roll_rad, config.geometry.mount.pitch_rad,
                            config.geometry.mount.yaw_rad)),
      t_mount_(config.geometry.mount.x_m, config.geometry.mount.y_m, config.geometry.mount.z_m),
      q_free_(grid::to_prob_u8(config.p_free)),
      q_occ_(grid::to_prob_u8(config.p_occ)),
      m_free_(grid::to_mass(0.0, 1.0 - 2.0 * config.p_free)),
      m_occ_(grid::to_mass(2.0 * config.p_occ - 1.0, 0.0)),
      crossings_(new float[max_crossings(config)]),
      crossing_capacity_(max_crossings(config)) {
  for (std::uint32_t k = 0; k < config.geometry.beam_count && k < sensor::kMaxLidarBeams; ++k) {
    const double a = config.geometry.start_angle_rad + k * config.geometry.angle_increment_rad;
    cos_[k] = std::cos(a);
    sin_[k] = std::sin(a);
  }
}

void PlanarLidarIsm::add_edge(double ua, double va, double ub, double vb, std::int32_t side) {
  // Lower end first, so the crossings do not depend on the direction an edge is walked.
  if (vb < va || (vb == va && ub < ua)) {
    std::swap(ua, ub);
    std::swap(va, vb);
  }
  // Rows whose centre r + 0.5 is in [va, vb), inside the window.
  const std::int64_t r0 = std::max<std::int64_t>(ceil_i(va - 0.5), 0);
  const std::int64_t r1 = std::min<std::int64_t>(ceil_i(vb - 0.5), side);
  if (r1 <= r0) return;
  edges_[edge_count_++] = {ua, va, (ub - ua) / (vb - va), static_cast<std::int32_t>(r0),
                           static_cast<std::int32_t>(r1)};
  edge_lo_ = std::min(edge_lo_, static_cast<std::int32_t>(r0));
  edge_hi_ = std::max(edge_hi_, static_cast<std::int32_t>(r1) - 1);
  // Counted as a difference (+1 at r0, -1 at r1), summed once per scan in insert().
  ++row_start_[static_cast<std::size_t>(r0)];
  --row_start_[static_cast<std::size_t>(r1)];
}

std::uint32_t PlanarLidarIsm::fill_row(std::int32_t r, const grid::SemanticGrid& grid,
                                       bool log_odds, grid::IsmPatch& patch, const Hit*& hit,
                                       const Hit* hits_end) {
  const auto ru = static_cast<std::size_t>(r);
  float* xs = crossings_.get() + row_start_[ru];
  const std::uint32_t n = row_fill_[ru];
  for (std::uint32_t a = 1; a < n; ++a) {  // insertion sort: a row has a few crossings
    const float x = xs[a];
    std::uint32_t b = a;
    for (; b > 0 && xs[b - 1] > x; --b) xs[b] = xs[b - 1];
    xs[b] = x;
  }
  const std::int64_t j = grid.window_j0() + r;
  while (hit != hits_end && hit->j < j) ++hit;
  const std::int64_t i0 = grid.window_i0();
  const std::int64_t side = grid.side();
  std::uint32_t written = 0;
  auto add = [&](std::int64_t b, std::int64_t e) {
    if (e <= b) return;
    const bool ok = log_odds ? patch.add_span(b, e, j, q_free_) : patch.add_span(b, e, j, m_free_);
    if (ok) {
      written += static_cast<std::uint32_t>(e - b);
    } else {
      counters_.patch_full.inc(static_cast<std::uint32_t>(e - b));
    }
  };
  for (std::uint32_t k = 0; k + 1 < n; k += 2) {
    // Cells whose centre c + 0.5 is in [x0, x1), inside the window.
    std::int64_t b = std::max<std::int64_t>(ceil_i(static_cast<double>(xs[k]) - 0.5), 0);
    const std::int64_t e =
        std::min<std::int64_t>(ceil_i(static_cast<double>(xs[k + 1]) - 0.5), side);
    b += i0;
    const std::int64_t end = e + i0;
    // The hits of this row inside the span cut it (they are occupied, not free).
    while (hit != hits_end && hit->j == j && hit->i < b) ++hit;
    while (hit != hits_end && hit->j == j && hit->i < end) {
      add(b, hit->i);
      b = hit->i + 1;
      ++hit;
    }
    add(b, end);
  }
  return written;
}

std::uint32_t PlanarLidarIsm::insert(const sensor::LidarScan& scan, const pose::PoseEstimate& pose,
                                     const grid::SemanticGrid& grid, grid::IsmPatch& patch) {
  if (!pose.valid) {
    counters_.pose_invalid.inc();
    return 0;
  }
  counters_.scans.inc();
  const LidarGeometry& g = config_.geometry;
  const pose::Pose3& base = pose.pose;
  const Eigen::Matrix3d r = rotation_rpy(base.roll_rad, base.pitch_rad, base.yaw_rad);
  const Eigen::Matrix3d r_sensor = r * r_mount_;
  const Eigen::Vector3d origin = r * t_mount_ + base.position;
  const std::uint32_t n =
      scan.beam_count < sensor::kMaxLidarBeams ? scan.beam_count : sensor::kMaxLidarBeams;
  const bool log_odds =
      grid.spec().layers[static_cast<std::size_t>(config_.layer)].kind == grid::LayerKind::kLogOdds;
  const grid::Lattice& lat = grid.lattice();
  std::uint32_t written = 0, hit_count = 0;
  const double inv = 1.0 / lat.resolution_m;
  const double i0 = static_cast<double>(grid.window_i0()),
               j0 = static_cast<double>(grid.window_j0());
  auto u_of = [&](double x) { return (x - lat.origin_x_m) * inv - i0; };
  auto v_of = [&](double y) { return (y - lat.origin_y_m) * inv - j0; };

  // Pass 1: end points; hits go into the patch (entries) and the row-sorted hit list. Counted
  // in registers, not through the members' memory in the loop.
  std::uint32_t skipped = 0, cleared = 0, hits = 0;
  for (std::uint32_t k = 0; k < n; ++k) {
    End& end = ends_[k];
    end.used = false;
    const sensor::LidarBeam& beam = scan.beams[k];
    const std::uint32_t index = static_cast<std::uint32_t>(scan.first_beam) + k;
    if (beam.status == sensor::BeamStatus::kMissing || index >= g.beam_count) {
      ++skipped;
      continue;
    }
    double range = beam.range_m();
    const bool hit = beam.status == sensor::BeamStatus::kValid && range <= g.max_range_m;
    if ((hit && range < g.min_range_m) || (!hit && !config_.no_return_clears)) {
      ++skipped;
      continue;
    }
    if (!hit) range = g.max_range_m;
    const double bx = range * cos_[index], by = range * sin_[index];
    const double ex = r_sensor(0, 0) * bx + r_sensor(0, 1) * by + origin.x();
    const double ey = r_sensor(1, 0) * bx + r_sensor(1, 1) * by + origin.y();
    end = {u_of(ex), v_of(ey), true};
    if (!hit) {
      ++cleared;
      continue;
    }
    ++hits;
    const std::int64_t i = floor_i((ex - lat.origin_x_m) / lat.resolution_m);
    const std::int64_t j = floor_i((ey - lat.origin_y_m) / lat.resolution_m);
    if (grid.contains(i, j)) hits_[hit_count++] = {j, i};
  }
  counters_.beams_skipped.inc(skipped);
  counters_.beams_clear.inc(cleared);
  counters_.beams_hit.inc(hits);
  // The hit cells by row (counting sort), by column within a row, each once: the entries of
  // the patch (distinct cells), and the cells the free spans leave out. Within a row a bit per
  // column sorts and deduplicates them: O(hits + the row's words), no comparisons (a wall
  // along a row puts hundreds of hits in it).
  const std::int32_t side = grid.side();
  // Only the rows between the first and the last hit are walked (a scan spans a few of them).
  std::fill(row_start_.begin(), row_start_.begin() + side + 1, 0u);
  std::int32_t hit_lo = side, hit_hi = -1;
  for (std::uint32_t k = 0; k < hit_count; ++k) {
    const auto row = static_cast<std::int32_t>(hits_[k].j - grid.window_j0());
    hit_lo = std::min(hit_lo, row);
    hit_hi = std::max(hit_hi, row);
    ++row_start_[static_cast<std::size_t>(row) + 1];
  }
  for (std::int32_t row = hit_lo; row <= hit_hi; ++row) {
    row_start_[static_cast<std::size_t>(row) + 1] += row_start_[static_cast<std::size_t>(row)];
  }
  std::fill(row_fill_.begin(), row_fill_.begin() + side, 0u);
  for (std::uint32_t k = 0; k < hit_count; ++k) {
    const auto ru = static_cast<std::size_t>(hits_[k].j - grid.window_j0());
    sorted_hits_[row_start_[ru] + row_fill_[ru]++] = hits_[k];
  }
  const std::int64_t wi0 = grid.window_i0();
  std::uint32_t unique = 0;
  for (std::int32_t row = hit_lo; row <= hit_hi; ++row) {
    const auto ru = static_cast<std::size_t>(row);
    if (row_fill_[ru] == 0) continue;
    const Hit* first = sorted_hits_.data() + row_start_[ru];
    const Hit* last = first + row_fill_[ru];
    std::size_t w_lo = row_bits_.size(), w_hi = 0;
    for (const Hit* h = first; h < last; ++h) {
      const auto c = static_cast<std::size_t>(h->i - wi0);
      row_bits_[c / 64] |= std::uint64_t{1} << (c % 64);
      w_lo = std::min(w_lo, c / 64);
      w_hi = std::max(w_hi, c / 64);
    }
    const std::int64_t j = first->j;
    for (std::size_t w = w_lo; w <= w_hi; ++w) {
      for (std::uint64_t bits = row_bits_[w]; bits != 0; bits &= bits - 1) {
        const std::int64_t i = wi0 + static_cast<std::int64_t>(64 * w) + __builtin_ctzll(bits);
        hits_[unique++] = {j, i};
        if (log_odds ? patch.add(i, j, q_occ_) : patch.add(i, j, m_occ_)) ++written;
      }
      row_bits_[w] = 0;
    }
  }
  hit_count = unique;

  // Pass 2: the edges of the fans (runs of used beams) in window cell units, counted by row.
  std::fill(row_start_.begin(), row_start_.begin() + side + 1, 0u);
  edge_count_ = 0;
  edge_lo_ = side;
  edge_hi_ = -1;
  const double uo = u_of(origin.x()), vo = v_of(origin.y());
  auto beam_edge = [&](std::uint32_t a, std::uint32_t b) {
    add_edge(ends_[a].u, ends_[a].v, ends_[b].u, ends_[b].v, side);
  };
  // A whole-circle scanner's last beam neighbours its first: the beams are walked from an
  // unused one, wrapping; with none unused the polygon is the ring of end points alone.
  const double inc = std::fabs(g.angle_increment_rad);
  const bool circle =
      scan.first_beam == 0 && n == g.beam_count && n * inc > 2.0 * core::kPi - 0.5 * inc;
  std::uint32_t start = 0;
  while (circle && start < n && ends_[start].used) ++start;
  // (start + k) mod n for k <= n without a division (an integer divide per edge costs more
  // than the rest of the edge).
  auto at = [&](std::uint32_t k) { return start + k >= n ? start + k - n : start + k; };
  if (circle && start == n) {
    start = 0;
    for (std::uint32_t b = 0; b < n; ++b) beam_edge(b, at(b + 1));
  } else {
    for (std::uint32_t k = 0; k < n;) {
      if (!ends_[at(k)].used) {
        ++k;
        continue;
      }
      std::uint32_t last = k;
      while (last + 1 < n && ends_[at(last + 1)].used) ++last;
      if (last == k) {
        counters_.beams_isolated.inc();
      } else {
        add_edge(uo, vo, ends_[at(k)].u, ends_[at(k)].v, side);
        for (std::uint32_t b = k; b < last; ++b) beam_edge(at(b), at(b + 1));
        add_edge(ends_[at(last)].u, ends_[at(last)].v, uo, vo, side);
      }
      k = last + 1;
    }
  }
  // The differences to crossings per row, to the first crossing of each row (the last row's
  // end at edge_hi_ + 1, which held the edges ending there).
  std::uint32_t in_row = 0, crossings = 0;
  for (std::int32_t row = edge_lo_; row <= edge_hi_; ++row) {
    in_row += row_start_[static_cast<std::size_t>(row)];
    row_start_[static_cast<std::size_t>(row)] = crossings;
    crossings += in_row;
  }
  if (edge_hi_ >= edge_lo_) row_start_[static_cast<std::size_t>(edge_hi_) + 1] = crossings;
  if (crossings > crossing_capacity_) {  // another grid than configured: free space refused
    counters_.patch_full.inc(crossings);
    return written;
  }

  // Pass 3: the crossings of each row, then its spans. The edges come in beam order, so a row's
  // crossings come by angle about the sensor: x descending in the rows on one side of it
  // (above it for beams counter-clockwise in the world). Those rows are filled from their end,
  // which hands fill_row's insertion sort nearly sorted rows; the order never changes results.
  const bool ccw =
      (r_sensor(0, 0) * r_sensor(1, 1) - r_sensor(0, 1) * r_sensor(1, 0)) * g.angle_increment_rad >
      0.0;
  std::fill(row_fill_.begin(), row_fill_.begin() + side, 0u);
  for (std::uint32_t k = 0; k < edge_count_; ++k) {
    const Edge& e = edges_[k];
    for (std::int32_t row = e.r0; row < e.r1; ++row) {
      const auto ru = static_cast<std::size_t>(row);
      const double x = e.u0 + (static_cast<double>(row) + 0.5 - e.v0) * e.slope;
      const bool reverse = (static_cast<double>(row) + 0.5 > vo) == ccw;
      const std::uint32_t slot =
          reverse ? row_start_[ru + 1] - 1 - row_fill_[ru] : row_start_[ru] + row_fill_[ru];
      ++row_fill_[ru];
      crossings_[slot] = static_cast<float>(x);
    }
  }
  const Hit* hit = hits_.data();
  const Hit* hits_end = hits_.data() + hit_count;
  for (std::int32_t row = edge_lo_; row <= edge_hi_; ++row) {
    if (row_fill_[static_cast<std::size_t>(row)] >= 2) {
      written += fill_row(row, grid, log_odds, patch, hit, hits_end);
    }
  }
  return written;
}

}  // namespace fg::ism
