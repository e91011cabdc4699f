// The naive implementations a reviewer would compare fieldgrid against, in the same binary.
//
// They do the same job with the textbook approach and no tricks, but they are not strawmen:
// buffers are preallocated (costmap_2d allocates its temporary on every updateOrigin), the
// float log-odds grid clamps like fieldgrid does, and the Dempster grid keeps the conflict
// channel too. Bookkeeping fieldgrid does on top (occupied-area counts, tile changed flags)
// has no counterpart here.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>

#include "grid/evidence.h"

namespace fg::bench {

/// One ISM value as a naive pipeline carries it: the cell and a float probability.
struct NaiveEntry {
  std::int32_t i;
  std::int32_t j;
  float p;
};

/// Float log-odds layer over a fixed (non-circular) window. Every entry of a measurement is an
/// independent Bayes update (no update marker); each update takes log(p / (1 - p)), reads the
/// probability back with exp and clamps in probability space.
class NaiveLogOddsGrid {
 public:
  NaiveLogOddsGrid(std::int32_t side, std::int64_t i0, std::int64_t j0, float clamp_min_p,
                   float clamp_max_p)
      : side_(side), i0_(i0), j0_(j0), p_min_(clamp_min_p), p_max_(clamp_max_p),
        l_min_(std::log(clamp_min_p / (1.0f - clamp_min_p))),
        l_max_(std::log(clamp_max_p / (1.0f - clamp_max_p))),
        cells_(static_cast<std::size_t>(side) * static_cast<std::size_t>(side), 0.0f) {}

  void update(const NaiveEntry* entries, std::size_t n) {
    for (std::size_t k = 0; k < n; ++k) {
      const NaiveEntry& e = entries[k];
      const std::int64_t di = e.i - i0_, dj = e.j - j0_;
      if (di < 0 || dj < 0 || di >= side_ || dj >= side_) continue;
      float& l = cells_[static_cast<std::size_t>(dj * side_ + di)];
      const float v = l + std::log(e.p / (1.0f - e.p));
      const float p = 1.0f / (1.0f + std::exp(-v));
      l = p < p_min_ ? l_min_ : (p > p_max_ ? l_max_ : v);
    }
  }
  float log_odds(std::int64_t i, std::int64_t j) const {
    return cells_[static_cast<std::size_t>((j - j0_) * side_ + (i - i0_))];
  }
  const float* data() const { return cells_.data(); }

 private:
  std::int32_t side_;
  std::int64_t i0_, j0_;
  float p_min_, p_max_, l_min_, l_max_;
  std::vector<float> cells_;
};

/// Double-precision Dempster-Shafer layer: per cell m(O), m(F) and the accumulated conflict k
/// (m(Theta) = 1 - m(O) - m(F)), combined by Dempster's rule with a division per cell.
class NaiveEvidenceGrid {
 public:
  using Cell = std::array<double, 3>;  ///< m(O), m(F), k
  struct Entry {
    std::int32_t i;
    std::int32_t j;
    double o;
    double f;
  };

  NaiveEvidenceGrid(std::int32_t side, std::int64_t i0, std::int64_t j0)
      : side_(side), i0_(i0), j0_(j0),
        cells_(static_cast<std::size_t>(side) * static_cast<std::size_t>(side), Cell{0.0, 0.0, 0.0}) {}

  void combine(const Entry* entries, std::size_t n) {
    for (std::size_t k = 0; k < n; ++k) {
      const Entry& e = entries[k];
      const std::int64_t di = e.i - i0_, dj = e.j - j0_;
      if (di < 0 || dj < 0 || di >= side_ || dj >= side_) continue;
      Cell& c = cells_[static_cast<std::size_t>(dj * side_ + di)];
      const double at = 1.0 - c[0] - c[1], bt = 1.0 - e.o - e.f;
      const double clash = c[0] * e.f + c[1] * e.o;
      const double denom = 1.0 - clash;
      if (denom <= 0.0) {
        c[2] = 1.0;
        continue;
      }
      const double o = (c[0] * e.o + c[0] * bt + at * e.o) / denom;
      const double f = (c[1] * e.f + c[1] * bt + at * e.f) / denom;
      c[0] = o;
      c[1] = f;
      c[2] = 1.0 - (1.0 - c[2]) * (1.0 - clash);
    }
  }
  std::vector<Cell>& cells() { return cells_; }
  const Cell& cell(std::int64_t i, std::int64_t j) const {
    return cells_[static_cast<std::size_t>((j - j0_) * side_ + (i - i0_))];
  }

 private:
  std::int32_t side_;
  std::int64_t i0_, j0_;
  std::vector<Cell> cells_;
};

/// costmap_2d `updateOrigin` scrolling on the same layer set and cell sizes as fieldgrid
/// (int16 log-odds layers, 6-byte evidence cells): per layer, copy the region that stays into a
/// temporary buffer, clear the whole window to the prior, copy the region back at its new
/// place. Row-major, row by row (costmap_2d's copyMapRegion). Buffers are preallocated.
class CopyClearCopyWindow {
 public:
  CopyClearCopyWindow(std::int32_t side, int log_odds_layers, int evidence_layers)
      : side_(side), cells_(static_cast<std::size_t>(side) * static_cast<std::size_t>(side)),
        tmp_lo_(cells_), tmp_ev_(cells_) {
    for (int l = 0; l < log_odds_layers; ++l) lo_.emplace_back(cells_, std::int16_t{0});
    for (int l = 0; l < evidence_layers; ++l) ev_.emplace_back(cells_, grid::EvidenceCell{});
    i0_ = -side / 2;
    j0_ = -side / 2;
  }

  /// Moves the window origin to (new_i0, new_j0). Cost: O(window x layers) whatever the shift.
  void update_origin(std::int64_t new_i0, std::int64_t new_j0) {
    const std::int64_t di = new_i0 - i0_, dj = new_j0 - j0_;
    i0_ = new_i0;
    j0_ = new_j0;
    // Overlap in old-window coordinates; its size.
    const std::int64_t ox = std::max<std::int64_t>(0, di), oy = std::max<std::int64_t>(0, dj);
    const std::int64_t w = side_ - (di < 0 ? -di : di), h = side_ - (dj < 0 ? -dj : dj);
    for (auto& layer : lo_) move_layer(layer, tmp_lo_, ox, oy, w, h, di, dj, std::int16_t{0});
    for (auto& layer : ev_) move_layer(layer, tmp_ev_, ox, oy, w, h, di, dj, grid::EvidenceCell{});
  }
  const std::int16_t* log_odds_data(int layer) const { return lo_[static_cast<std::size_t>(layer)].data(); }
  std::int16_t* log_odds_layer(int layer) { return lo_[static_cast<std::size_t>(layer)].data(); }

 private:
  template <typename T>
  void move_layer(std::vector<T>& layer, std::vector<T>& tmp, std::int64_t ox, std::int64_t oy,
                  std::int64_t w, std::int64_t h, std::int64_t di, std::int64_t dj, T prior) {
    const auto s = static_cast<std::size_t>(side_);
    const bool overlap = w > 0 && h > 0;
    if (overlap) {
      for (std::int64_t r = 0; r < h; ++r) {  // copy out the region that stays
        std::memcpy(&tmp[static_cast<std::size_t>(r) * static_cast<std::size_t>(w)],
                    &layer[static_cast<std::size_t>(oy + r) * s + static_cast<std::size_t>(ox)],
                    static_cast<std::size_t>(w) * sizeof(T));
      }
    }
    std::fill(layer.begin(), layer.end(), prior);  // clear the window
    if (!overlap) return;
    // New coordinates of the region: old minus the shift.
    const std::int64_t nx = ox - di, ny = oy - dj;
    for (std::int64_t r = 0; r < h; ++r) {  // copy back
      std::memcpy(&layer[static_cast<std::size_t>(ny + r) * s + static_cast<std::size_t>(nx)],
                  &tmp[static_cast<std::size_t>(r) * static_cast<std::size_t>(w)],
                  static_cast<std::size_t>(w) * sizeof(T));
    }
  }

  std::int32_t side_;
  std::size_t cells_;
  std::int64_t i0_, j0_;
  std::vector<std::vector<std::int16_t>> lo_;
  std::vector<std::vector<grid::EvidenceCell>> ev_;
  std::vector<std::int16_t> tmp_lo_;
  std::vector<grid::EvidenceCell> tmp_ev_;
};

}  // namespace fg::bench
