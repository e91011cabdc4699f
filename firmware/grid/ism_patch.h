// One measurement = one ISM patch: the bounded local P(m | z_t, x_t) of a scan, image or
// detection list for ONE layer, fused into the grid once per cell (see SemanticGrid::fuse).
//
// A patch holds what ISMs really produce, in three forms:
//   entries  single cells (hits, splats); a cell may repeat, the most informative value wins;
//   spans    runs of cells in one row with one value (a scan's free space, a dense region);
//   rows     runs of cells in one row with a value per cell (a camera footprint), stored as
//            log-odds increments so the fusion is one vector add + clamp per cell.
// Spans and rows are the producer's promise of distinct cells: no cell is in two of them, nor
// in a span or row and an entry (fuse() relies on it and does not check: the grid fuses them
// row by row with vector code, the once-per-cell rule holds by construction).
#pragma once

#include <array>
#include <cstdint>
#include <memory>

#include "grid/evidence.h"
#include "grid/log_odds.h"

namespace fg::grid {

class IsmPatch {
 public:
  /// Capacity: a 541-beam splat or a 20 k-cell camera footprint fits with room to spare.
  static constexpr std::uint32_t kMaxCells = 1u << 16;
  /// Spans: a patch holds kDefaultSpans unless a producer reserves more at start-up (the
  /// planar LiDAR reserves its worst case, PlanarLidarIsm::max_spans(); a 541-beam 20 m scan at
  /// 0.1 m may need 95 k, typically ~1 k); kMaxSpans caps what a configuration may ask (8 MiB).
  static constexpr std::uint32_t kDefaultSpans = 1u << 12;
  static constexpr std::uint32_t kMaxSpans = 1u << 19;
  static constexpr std::uint32_t kMaxRows = 1u << 12;
  static constexpr std::uint32_t kMaxRowCells = 1u << 16;

  struct Entry {
    std::int32_t i;  ///< world cell index (odom frame)
    std::int32_t j;
    std::uint16_t a;  ///< log-odds layer: ProbU8; evidence layer: m(O)
    std::uint16_t b;  ///< evidence layer: m(F)
  };

  /// Cells [i, i + n) of row j with one value (log-odds layer: ProbU8 in a; evidence: m(O), m(F)).
  struct Span {
    std::int32_t i;
    std::int32_t j;
    std::uint32_t n;
    std::uint16_t a;
    std::uint16_t b;
  };
  /// Cells [i, i + n) of row j with the log-odds increments row_values()[offset .. + n).
  struct Row {
    std::int32_t i;
    std::int32_t j;
    std::uint32_t n;
    std::uint32_t offset;
  };

  IsmPatch() : spans_(new Span[kDefaultSpans]), span_capacity_(kDefaultSpans) {}
  /// Grows the span table to at least `spans` (<= kMaxSpans). Start-up only: allocates, and
  /// drops the spans held.
  void reserve_spans(std::uint32_t spans) {
    if (spans <= span_capacity_) return;
    spans_.reset(new Span[spans]);
    span_capacity_ = spans;
    spans_size_ = 0;
  }
  std::uint32_t span_capacity() const { return span_capacity_; }

  /// Empties the patch and targets layer `layer`. `distinct_cells` is the producer's promise
  /// that no entry's cell is added twice (a camera footprint from a per-cell table, a dense
  /// region): fuse() then skips its duplicate check and makes one pass instead of two.
  /// Constant time.
  void reset(std::uint8_t layer, bool distinct_cells = false) {
    layer_ = layer;
    size_ = 0;
    spans_size_ = 0;
    rows_size_ = 0;
    row_cells_ = 0;
    overflows_ = 0;
    distinct_ = distinct_cells;
  }
  /// Adds an ISM probability for a log-odds layer. Constant time; false (and counted) when full.
  bool add(std::int64_t i, std::int64_t j, ProbU8 p) { return push(i, j, p, 0); }
  /// Adds a mass for an evidence layer (m(F) is cut so that m(O) + m(F) <= 1). Constant time;
  /// false (and counted) when full.
  bool add(std::int64_t i, std::int64_t j, const Mass& m) {
    const std::uint32_t f = m.o + m.f > kMassOne ? kMassOne - m.o : m.f;
    return push(i, j, m.o, static_cast<std::uint16_t>(f));
  }

  /// Adds the span [i_begin, i_end) of row j with probability p (log-odds layer) or mass m
  /// (evidence layer). Empty spans are ignored. Constant time; false (and counted, by cells)
  /// when the span table is full.
  bool add_span(std::int64_t i_begin, std::int64_t i_end, std::int64_t j, ProbU8 p) {
    return push_span(i_begin, i_end, j, p, 0);
  }
  bool add_span(std::int64_t i_begin, std::int64_t i_end, std::int64_t j, const Mass& m) {
    const std::uint32_t f = m.o + m.f > kMassOne ? kMassOne - m.o : m.f;
    return push_span(i_begin, i_end, j, m.o, static_cast<std::uint16_t>(f));
  }
  /// Adds cells [i, i + n) of row j with probabilities q[0 .. n) for a log-odds layer (an
  /// evidence layer refuses them: SemanticGrid::fuse counts them as wrong_kind). Converted to
  /// increments here. O(n); false (and counted) when the row table or its cells are full.
  bool add_row(std::int64_t i, std::int64_t j, std::uint32_t n, const ProbU8* q) {
    if (n == 0) return true;
    if (!row_fits(n)) {
      refuse(n);
      return false;
    }
    const LogOddsTable& table = log_odds_table();
    for (std::uint32_t k = 0; k < n; ++k) row_values_[row_cells_ + k] = table[q[k]];
    rows_[rows_size_++] = {static_cast<std::int32_t>(i), static_cast<std::int32_t>(j), n,
                           row_cells_};
    row_cells_ += n;
    return true;
  }

  /// True if a row of n cells fits the row table (a producer with entries to fall back on
  /// asks first instead of having the row refused). Constant time.
  bool row_fits(std::uint32_t n) const {
    return rows_size_ < kMaxRows && kMaxRowCells - row_cells_ >= n;
  }

  std::uint8_t layer() const { return layer_; }
  bool distinct_cells() const { return distinct_; }
  std::uint32_t size() const { return size_; }
  const Entry& operator[](std::uint32_t k) const { return entries_[k]; }
  std::uint32_t span_count() const { return spans_size_; }
  const Span& span(std::uint32_t k) const { return spans_[k]; }
  std::uint32_t row_count() const { return rows_size_; }
  const Row& row(std::uint32_t k) const { return rows_[k]; }
  const std::int16_t* row_values() const { return row_values_.data(); }
  /// Cells of the entries, spans and rows (before clipping to the window).
  std::uint64_t cell_count() const {
    std::uint64_t cells = size_ + row_cells_;
    for (std::uint32_t k = 0; k < spans_size_; ++k) cells += spans_[k].n;
    return cells;
  }
  /// Cells refused because a table was full, since the last reset() (saturates).
  std::uint32_t overflows() const { return overflows_; }

 private:
  void refuse(std::uint32_t n) { overflows_ = overflows_ + n < n ? ~0u : overflows_ + n; }
  bool push(std::int64_t i, std::int64_t j, std::uint16_t a, std::uint16_t b) {
    if (size_ == kMaxCells) {
      refuse(1);
      return false;
    }
    entries_[size_++] = {static_cast<std::int32_t>(i), static_cast<std::int32_t>(j), a, b};
    return true;
  }

  bool push_span(std::int64_t i_begin, std::int64_t i_end, std::int64_t j, std::uint16_t a,
                 std::uint16_t b) {
    if (i_end <= i_begin) return true;
    const auto n = static_cast<std::uint32_t>(i_end - i_begin);
    if (spans_size_ == span_capacity_) {
      refuse(n);
      return false;
    }
    spans_[spans_size_++] = {static_cast<std::int32_t>(i_begin), static_cast<std::int32_t>(j), n, a,
                             b};
    return true;
  }

  std::uint8_t layer_ = 0;
  bool distinct_ = false;
  std::uint32_t size_ = 0;
  std::uint32_t spans_size_ = 0;
  std::uint32_t rows_size_ = 0;
  std::uint32_t row_cells_ = 0;
  std::uint32_t overflows_ = 0;
  std::array<Entry, kMaxCells> entries_;
  std::unique_ptr<Span[]> spans_;
  std::uint32_t span_capacity_;
  std::array<Row, kMaxRows> rows_;
  std::array<std::int16_t, kMaxRowCells> row_values_;
};

}  // namespace fg::grid
