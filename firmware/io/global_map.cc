#include "io/global_map.h"

#include <algorithm>
#include <chrono>
#include <cstring>
#include <thread>

namespace fg::io {
namespace {

std::int32_t floor_to_i32(double v) { return static_cast<std::int32_t>(std::floor(v)); }

/// Tiles per side a neighbourhood spans at most: the window's map-frame bounding box (any
/// rotation: side x sqrt 2) plus the margins, one more for misalignment, two for hysteresis.
std::int32_t tiles_spanned(const grid::GridSpec& g, double resolution_m, double margin_m) {
  const double extent_m = g.side_cells * g.resolution_m * std::sqrt(2.0) + 2.0 * margin_m;
  return static_cast<std::int32_t>(std::ceil(extent_m / (kMapTileSide * resolution_m))) + 3;
}

}  // namespace

std::int32_t GlobalMap::table_side(const grid::GridSpec& grid, double resolution_m,
                                   double margin_m) {
  std::int32_t side = 1;
  while (side < tiles_spanned(grid, resolution_m, margin_m)) side *= 2;
  return side;
}

std::uint32_t GlobalMap::resident_tiles_max(const grid::GridSpec& grid, double resolution_m,
                                            double margin_m) {
  const auto t = static_cast<std::uint32_t>(tiles_spanned(grid, resolution_m, margin_m));
  return t * t;
}

std::uint32_t GlobalMap::buffers_needed(const grid::GridSpec& grid, const TileStore::Config& store,
                                        double margin_m, std::uint32_t max_requests_per_cycle) {
  std::uint32_t n = 0;
  for (int l = 0; l < store.layer_count; ++l) {
    n += 2 *
         resident_tiles_max(grid, store.layers[static_cast<std::size_t>(l)].resolution_m, margin_m);
  }
  // Flush copies in flight: a cycle's requests, answered within a few cycles; priors
  // delivered over the bus and being written.
  return n + 4 * max_requests_per_cycle + kMaxPriorsInFlight;
}

GlobalMap::GlobalMap(const Config& config, TileStore& store, grid::SemanticGrid& grid)
    : config_(config), store_(store), grid_(grid), free_(new std::uint32_t[store.buffer_count()]) {
  for (std::uint32_t b = store.buffer_count(); b > 0; --b) free_[free_count_++] = b - 1;
  // probability8: q = 0 unknown, else p = (q - 1) / 254; bounds are the midpoints between
  // neighbouring codes' log-odds, so encoding rounds to the nearest code.
  p8_to_log_odds_[0] = 0;
  for (int q = 1; q < 256; ++q)
    p8_to_log_odds_[static_cast<std::size_t>(q)] =
        q == 128 ? std::int16_t{0} : grid::to_log_odds((q - 1) / 254.0);
  for (int q = 1; q < 255; ++q)
    p8_bounds_[static_cast<std::size_t>(q - 1)] =
        static_cast<std::int16_t>((p8_to_log_odds_[static_cast<std::size_t>(q)] +
                                   p8_to_log_odds_[static_cast<std::size_t>(q + 1)]) /
                                  2);
  p8_bounds_[254] = 32767;
  for (int k = 0; k < config_.layer_count; ++k) {
    Layer& l = layers_[static_cast<std::size_t>(k)];
    const TileStore::LayerConfig& sc = store.config().layers[static_cast<std::size_t>(k)];
    l.config = config_.layers[static_cast<std::size_t>(k)];
    l.encoding = sc.encoding;
    l.evidence = grid.spec().layers[static_cast<std::size_t>(l.config.grid_layer)].kind ==
                 grid::LayerKind::kEvidence;
    l.resolution_m = sc.resolution_m;
    l.side = table_side(grid.spec(), sc.resolution_m, config_.margin_m);
    l.entries.reset(new Entry[static_cast<std::size_t>(l.side) * static_cast<std::size_t>(l.side)]);
    const std::size_t cells =
        static_cast<std::size_t>(grid.side()) * static_cast<std::size_t>(grid.side());
    l.unfilled.reset(new std::uint64_t[(cells + 63) / 64]());
    l.source = std::make_unique<Source>(*this, k);
    grid.set_prior(l.config.grid_layer, l.source.get());
  }
}

// ---- look-ups (constant time) -----------------------------------------------------------------

GlobalMap::Entry& GlobalMap::slot(Layer& l, std::int32_t tx, std::int32_t ty) const {
  const std::int32_t m = l.side - 1;
  return l.entries[static_cast<std::size_t>(ty & m) * static_cast<std::size_t>(l.side) +
                   static_cast<std::size_t>(tx & m)];
}

GlobalMap::Entry* GlobalMap::find(Layer& l, std::int32_t tx, std::int32_t ty) const {
  Entry& e = slot(l, tx, ty);
  return e.used && e.tx == tx && e.ty == ty ? &e : nullptr;
}

void GlobalMap::map_cell(const Layer& l, std::int64_t i, std::int64_t j, std::int64_t& gi,
                         std::int64_t& gj) const {
  const grid::Lattice& g = grid_.lattice();
  const double lx = g.origin_x_m + (static_cast<double>(i) + 0.5) * g.resolution_m;
  const double ly = g.origin_y_m + (static_cast<double>(j) + 0.5) * g.resolution_m;
  double x = 0.0, y = 0.0;
  frame_.apply(lx, ly, x, y);
  gi = static_cast<std::int64_t>(std::floor(x / l.resolution_m));
  gj = static_cast<std::int64_t>(std::floor(y / l.resolution_m));
}

std::int16_t GlobalMap::decode(const Layer& l, const std::uint8_t* payload, std::size_t k) const {
  if (l.encoding == TileEncoding::kProbability8) return p8_to_log_odds_[payload[k]];
  std::int16_t v;
  std::memcpy(&v, payload + 2 * k, 2);
  return v;
}

void GlobalMap::encode(const Layer& l, std::uint8_t* payload, std::size_t k, std::int16_t v) const {
  if (l.encoding == TileEncoding::kProbability8) {
    // Nearest code: the first q whose upper bound is >= v (8 steps).
    const auto it = std::lower_bound(p8_bounds_.begin(), p8_bounds_.end(), v);
    payload[k] =
        v == 0 ? std::uint8_t{0} : static_cast<std::uint8_t>(1 + (it - p8_bounds_.begin()));
    return;
  }
  std::memcpy(payload + 2 * k, &v, 2);
}

bool GlobalMap::tile_cell(Layer& l, std::int64_t i, std::int64_t j, Entry*& e,
                          std::size_t& k) const {
  if (!frame_.valid() || !store_.ready()) return false;
  std::int64_t gi = 0, gj = 0;
  map_cell(l, i, j, gi, gj);
  const auto tx = static_cast<std::int32_t>(grid::floor_div(gi, kMapTileSide));
  const auto ty = static_cast<std::int32_t>(grid::floor_div(gj, kMapTileSide));
  e = find(l, tx, ty);
  if (e == nullptr || e->pending()) return false;
  k = static_cast<std::size_t>((gj - std::int64_t{ty} * kMapTileSide) * kMapTileSide +
                               (gi - std::int64_t{tx} * kMapTileSide));
  return true;
}

namespace {
// mass8: a byte per mass, m = b / 255; 255 x 257 = 65535, so decoding is exact for codes.
grid::Mass decode_mass(const std::uint8_t* p, std::size_t k) {
  return {static_cast<std::uint16_t>(p[2 * k] * 257u),
          static_cast<std::uint16_t>(p[2 * k + 1] * 257u)};
}
std::array<std::uint8_t, 2> encode_mass(const grid::Mass& m) {
  auto o = static_cast<std::uint32_t>((m.o * 255u + 32767u) / 65535u);
  auto f = static_cast<std::uint32_t>((m.f * 255u + 32767u) / 65535u);
  if (o + f > 255) (o > f ? o : f) -= 1;  // rounding both up may pass one
  return {static_cast<std::uint8_t>(o), static_cast<std::uint8_t>(f)};
}
bool vacuous(const grid::Mass& m) { return m.o == 0 && m.f == 0; }
}  // namespace

bool GlobalMap::stored_mass(Layer& l, std::int64_t i, std::int64_t j, grid::Mass& m) const {
  Entry* e = nullptr;
  std::size_t k = 0;
  if (!tile_cell(l, i, j, e, k)) return false;
  m = grid::kVacuous;
  if (e->seen_buf != kNone) m = decode_mass(store_.buffer(e->seen_buf).payload(), k);
  if (vacuous(m) && e->prior_buf != kNone)
    m = decode_mass(store_.buffer(e->prior_buf).payload(), k);
  return true;
}

grid::Mass GlobalMap::entering_mass(int layer, std::int64_t i, std::int64_t j) {
  Layer& l = layers_[static_cast<std::size_t>(layer)];
  grid::Mass m;
  if (stored_mass(l, i, j, m)) {
    mark(l, i, j, false);
    return m;
  }
  if (mark(l, i, j, true)) counters_.late_cells.inc();
  return grid::kVacuous;
}

void GlobalMap::store_mass(int layer, std::int64_t i, std::int64_t j, grid::Mass m, bool leaving) {
  Layer& l = layers_[static_cast<std::size_t>(layer)];
  if (unfilled(l, i, j)) {
    if (!leaving) return;
    mark(l, i, j, false);
    grid::Mass before;
    if (!stored_mass(l, i, j, before)) {
      if (l.config.write && !vacuous(m)) counters_.lost_cells.inc();
      return;
    }
    std::uint16_t conflict = 0;
    m = grid::combine(m, before, conflict);
  }
  if (!l.config.write) return;
  Entry* e = nullptr;
  std::size_t k = 0;
  if (!tile_cell(l, i, j, e, k) || e->seen_failed || e->seen_buf == kNone) {
    if (leaving && !vacuous(m))
      (!frame_.valid() || !store_.ready() ? counters_.unplaced_cells : counters_.lost_cells).inc();
    return;
  }
  const std::array<std::uint8_t, 2> b = encode_mass(m);
  put_seen(l, *e, k, b.data());
}

void GlobalMap::put_seen(const Layer& l, Entry& e, std::size_t k, const std::uint8_t* bytes) {
  const std::size_t n = l.encoding == TileEncoding::kProbability8 ? 1 : 2;
  std::uint8_t* cell = store_.buffer(e.seen_buf).payload() + k * n;
  if (std::memcmp(cell, bytes, n) == 0) return;
  std::memcpy(cell, bytes, n);
  if (!e.dirty) e.dirty_since_us = now_us_;
  e.dirty = true;
}

bool GlobalMap::stored_value(Layer& l, std::int64_t i, std::int64_t j, std::int16_t& v) const {
  Entry* e = nullptr;
  std::size_t k = 0;
  if (!tile_cell(l, i, j, e, k)) return false;
  v = 0;
  if (e->seen_buf != kNone) v = decode(l, store_.buffer(e->seen_buf).payload(), k);
  if (v == 0 && e->prior_buf != kNone) v = decode(l, store_.buffer(e->prior_buf).payload(), k);
  return true;
}

std::int16_t GlobalMap::entering_value(int layer, std::int64_t i, std::int64_t j) {
  Layer& l = layers_[static_cast<std::size_t>(layer)];
  std::int16_t v = 0;
  if (stored_value(l, i, j, v)) {
    mark(l, i, j, false);  // the slot's earlier cell may have been marked (reinitialize)
    return v;
  }
  // Not placeable now (frame not anchored, store not open, tile not resident or loading):
  // unknown for now, marked; the refill adds the value once it can be had.
  if (mark(l, i, j, true)) counters_.late_cells.inc();
  return 0;
}

bool GlobalMap::mark(Layer& l, std::int64_t i, std::int64_t j, bool on) {
  const std::int64_t m = grid_.side() - 1;
  const auto bit = static_cast<std::size_t>((j & m) * grid_.side() + (i & m));
  std::uint64_t& w = l.unfilled[bit / 64];
  const std::uint64_t b = std::uint64_t{1} << (bit % 64);
  const bool was = (w & b) != 0;
  if (was == on) return false;
  w ^= b;
  on ? ++l.unfilled_count : --l.unfilled_count;
  return true;
}

void GlobalMap::store_value(int layer, std::int64_t i, std::int64_t j, std::int16_t v,
                            bool leaving) {
  Layer& l = layers_[static_cast<std::size_t>(layer)];
  // A cell still waiting for its entering value: the sweep leaves it alone; a leaver gets the
  // value added here, as the refill would have (or is lost if even now it cannot be had).
  if (unfilled(l, i, j)) {
    if (!leaving) return;
    mark(l, i, j, false);
    std::int16_t before = 0;
    if (!stored_value(l, i, j, before)) {
      if (l.config.write && v != 0) counters_.lost_cells.inc();
      return;
    }
    v = static_cast<std::int16_t>(std::clamp(v + before, -32767, 32767));
  }
  if (!l.config.write) return;
  Entry* e = nullptr;
  std::size_t k = 0;
  if (!tile_cell(l, i, j, e, k) || e->seen_failed || e->seen_buf == kNone) {
    if (leaving && v != 0)
      (!frame_.valid() || !store_.ready() ? counters_.unplaced_cells : counters_.lost_cells).inc();
    return;
  }
  std::array<std::uint8_t, 2> bytes{};
  encode(l, bytes.data(), 0, v);
  put_seen(l, *e, k, bytes.data());
}

std::int16_t GlobalMap::Source::prior_log_odds(std::int64_t i, std::int64_t j) const {
  return map_.entering_value(layer_, i, j);
}
void GlobalMap::Source::prior_row(std::int64_t i, std::int64_t j, std::uint32_t n,
                                  std::int16_t* out) const {
  for (std::uint32_t k = 0; k < n; ++k)
    out[k] = map_.entering_value(layer_, i + static_cast<std::int64_t>(k), j);
}
void GlobalMap::Source::fold(std::int64_t i, std::int64_t j, std::int16_t log_odds) {
  map_.store_value(layer_, i, j, log_odds, true);
}
void GlobalMap::Source::fold_row(std::int64_t i, std::int64_t j, std::uint32_t n,
                                 const std::int16_t* values) {
  for (std::uint32_t k = 0; k < n; ++k)
    map_.store_value(layer_, i + static_cast<std::int64_t>(k), j, values[k], true);
}
void GlobalMap::Source::prior_mass_row(std::int64_t i, std::int64_t j, std::uint32_t n,
                                       grid::Mass* out) const {
  for (std::uint32_t k = 0; k < n; ++k)
    out[k] = map_.entering_mass(layer_, i + static_cast<std::int64_t>(k), j);
}
void GlobalMap::Source::fold_mass_row(std::int64_t i, std::int64_t j, std::uint32_t n,
                                      const grid::EvidenceCell* cells) {
  for (std::uint32_t k = 0; k < n; ++k)
    map_.store_mass(layer_, i + static_cast<std::int64_t>(k), j, cells[k].m, true);
}

// ---- the frame ----------------------------------------------------------------------------------

void GlobalMap::set_map_from_local(double x_m, double y_m, double yaw_rad, bool valid,
                                   std::uint32_t epoch) {
  frame_.set(x_m, y_m, yaw_rad, valid);
  if (valid) epoch_ = epoch;
}

// ---- the cycle ----------------------------------------------------------------------------------

std::uint32_t GlobalMap::take_buffer() { return free_count_ == 0 ? kNone : free_[--free_count_]; }
void GlobalMap::give_buffer(std::uint32_t b) { free_[free_count_++] = b; }

void GlobalMap::blank_seen(int layer, Entry& e) {
  const Layer& l = layers_[static_cast<std::size_t>(layer)];
  std::memset(store_.buffer(e.seen_buf).payload(), 0, payload_bytes(l.encoding));
}

bool GlobalMap::adopt_prior(int layer, Entry& e, std::uint32_t b) {
  Layer& l = layers_[static_cast<std::size_t>(layer)];
  if (l.config.write || e.pending() || !frame_.valid() || (l.evidence && e.prior_buf != kNone))
    return false;
  const std::uint8_t* fresh = store_.buffer(b).payload();
  const std::uint8_t* old = e.prior_buf != kNone ? store_.buffer(e.prior_buf).payload() : nullptr;
  // The tile's rectangle taken to the local frame, clipped to the window.
  const grid::Lattice& g = grid_.lattice();
  const double tile_m = kMapTileSide * l.resolution_m;
  double minx = 1e300, maxx = -1e300, miny = 1e300, maxy = -1e300;
  for (int c = 0; c < 4; ++c) {
    double x = 0.0, y = 0.0;
    frame_.invert((e.tx + (c & 1)) * tile_m, (e.ty + (c >> 1)) * tile_m, x, y);
    minx = std::min(minx, x);
    maxx = std::max(maxx, x);
    miny = std::min(miny, y);
    maxy = std::max(maxy, y);
  }
  auto cell = [&](double v, double origin) {
    return static_cast<std::int64_t>(std::floor((v - origin) / g.resolution_m));
  };
  const std::int64_t i0 = std::max(grid_.window_i0(), cell(minx, g.origin_x_m));
  const std::int64_t i1 = std::min(grid_.window_i0() + grid_.side() - 1, cell(maxx, g.origin_x_m));
  const std::int64_t j0 = std::max(grid_.window_j0(), cell(miny, g.origin_y_m));
  const std::int64_t j1 = std::min(grid_.window_j0() + grid_.side() - 1, cell(maxy, g.origin_y_m));
  const int gl = l.config.grid_layer;
  for (std::int64_t j = j0; j <= j1; ++j) {
    for (std::int64_t i = i0; i <= i1; ++i) {
      std::int64_t gi = 0, gj = 0;
      map_cell(l, i, j, gi, gj);
      if (grid::floor_div(gi, kMapTileSide) != e.tx || grid::floor_div(gj, kMapTileSide) != e.ty)
        continue;
      if (unfilled(l, i, j)) continue;  // the refill gives it the new value
      const auto k =
          static_cast<std::size_t>((gj - std::int64_t{e.ty} * kMapTileSide) * kMapTileSide +
                                   (gi - std::int64_t{e.tx} * kMapTileSide));
      if (l.evidence) {
        const grid::Mass m = decode_mass(fresh, k);
        if (!vacuous(m)) grid_.combine_evidence(gl, i, j, m);
      } else {
        const int delta = decode(l, fresh, k) - (old != nullptr ? decode(l, old, k) : 0);
        if (delta != 0) grid_.add_log_odds(gl, i, j, static_cast<std::int16_t>(delta));
      }
    }
  }
  if (e.prior_buf != kNone) give_buffer(e.prior_buf);
  e.prior_buf = b;
  counters_.priors_adopted.inc();
  return true;
}

void GlobalMap::step(core::TimeUs now_us) {
  now_us_ = now_us;
  requests_this_cycle_ = 0;
  priors_this_cycle_ = 0;
  if (!store_.ready()) return;
  take_answers(now_us);
  if (!frame_.valid()) return;  // the window cannot be placed: residency stays as it was
  const grid::Lattice& g = grid_.lattice();
  const double cx =
      g.origin_x_m + (static_cast<double>(grid_.window_i0()) + grid_.side() / 2.0) * g.resolution_m;
  const double cy =
      g.origin_y_m + (static_cast<double>(grid_.window_j0()) + grid_.side() / 2.0) * g.resolution_m;
  frame_.apply(cx, cy, machine_x_m_, machine_y_m_);
  // A re-anchor: the cells leave in the old frame before its tiles may be evicted.
  const bool reanchored = placement_.reanchor(frame_, epoch_, cx, cy);
  if (reanchored) {
    const grid::MapFromLocal now = frame_;
    frame_ = placement_.frame();
    for (int k = 0; k < config_.layer_count; ++k) leave_window(k);
    frame_ = now;
    counters_.reanchors.inc();
  }
  placement_.place(frame_, epoch_);
  for (int k = 0; k < config_.layer_count; ++k) {
    update_neighbourhood(k);
    Layer& l = layers_[static_cast<std::size_t>(k)];
    if (reanchored) enter_window(k);
    if (l.config.write) sweep(k, config_.sweep_rows_per_cycle);
    flush(k, now_us);
    refill(k);
  }
}

void GlobalMap::take_answers(core::TimeUs now_us) {
  TileStore::Done done;
  while (store_.poll(done)) {
    --outstanding_;
    const TileStore::Request& r = done.request;
    Layer& l = layers_[r.layer];
    if (r.op == TileStore::Op::kRemove) continue;
    if (r.op == TileStore::Op::kWrite && r.kind == TileKind::kPrior) {
      Entry* resident = find(l, r.tx, r.ty);
      if (done.result != TileStore::Result::kOk || resident == nullptr ||
          !adopt_prior(r.layer, *resident, r.buffer))
        give_buffer(r.buffer);
      for (PriorWrite& w : prior_writes_) {
        if (!w.used || w.buffer != r.buffer) continue;
        w.used = false;
        if (done.result == TileStore::Result::kOk) {
          w.answer.result = PriorResult::kStored;
        } else {
          w.answer.result = PriorResult::kStorageError;
          counters_.store_errors.inc();
          if (w.inserted) store_.index(r.layer, TileKind::kPrior).erase(r.tx, r.ty);
        }
        // At most kMaxPriorsInFlight are written at a time: the ring has room.
        prior_answers_[(prior_answer_head_ + prior_answer_count_) % kMaxPriorsInFlight] = w.answer;
        ++prior_answer_count_;
        break;
      }
      continue;
    }
    if (r.op == TileStore::Op::kWrite) {
      give_buffer(r.buffer);
      if (done.result == TileStore::Result::kOk) {
        counters_.tiles_written.inc();
      } else {
        counters_.store_errors.inc();
        // Still resident: write it again at the next flush.
        if (Entry* e = find(l, r.tx, r.ty); e != nullptr && !e->dirty) {
          e->dirty = true;
          e->dirty_since_us = now_us;
        }
      }
      continue;
    }
    Entry* e = find(l, r.tx, r.ty);
    const bool prior = r.kind == TileKind::kPrior;
    if (e == nullptr || (prior ? e->prior_buf : e->seen_buf) != r.buffer ||
        !(prior ? e->prior_pending : e->seen_pending)) {
      give_buffer(r.buffer);  // evicted while it was loading
      continue;
    }
    (prior ? e->prior_pending : e->seen_pending) = false;
    const bool gone = done.result == TileStore::Result::kMissing ||
                      done.result == TileStore::Result::kCorrupt ||
                      done.result == TileStore::Result::kForeign;
    if (done.result == TileStore::Result::kOk) {
      counters_.tiles_loaded.inc();
    } else if (done.result == TileStore::Result::kError) {
      counters_.store_errors.inc();
    }
    if (gone) store_.index(r.layer, r.kind).erase(r.tx, r.ty);
    if (prior) {
      if (done.result != TileStore::Result::kOk) {
        give_buffer(e->prior_buf);
        e->prior_buf = kNone;
      }
    } else if (gone) {
      blank_seen(r.layer, *e);  // set aside by the store: the tile starts empty
    } else if (done.result == TileStore::Result::kError) {
      e->seen_failed = true;  // never written over: the file may still be good
    }
  }
}

void GlobalMap::sweep(int layer, std::uint32_t rows) {
  Layer& l = layers_[static_cast<std::size_t>(layer)];
  const int g = l.config.grid_layer;
  for (std::uint32_t r = 0; r < rows; ++r) {
    const std::int64_t j = grid_.window_j0() + l.sweep_row;
    for (std::int64_t i = grid_.window_i0(); i < grid_.window_i0() + grid_.side(); ++i) {
      if (l.evidence) {
        store_mass(layer, i, j, grid_.evidence(g, i, j).m, false);
      } else {
        store_value(layer, i, j, grid_.log_odds(g, i, j), false);
      }
    }
    l.sweep_row = (l.sweep_row + 1) % grid_.side();
  }
}

void GlobalMap::leave_window(int layer) {
  const Layer& l = layers_[static_cast<std::size_t>(layer)];
  const int g = l.config.grid_layer;
  for (std::int64_t j = grid_.window_j0(); j < grid_.window_j0() + grid_.side(); ++j) {
    for (std::int64_t i = grid_.window_i0(); i < grid_.window_i0() + grid_.side(); ++i) {
      if (unfilled(l, i, j)) continue;  // never placed: the refill places it in the new frame
      if (l.evidence) {
        store_mass(layer, i, j, grid_.evidence(g, i, j).m, true);
      } else {
        store_value(layer, i, j, grid_.log_odds(g, i, j), true);
      }
    }
  }
}

void GlobalMap::enter_window(int layer) {
  Layer& l = layers_[static_cast<std::size_t>(layer)];
  const int g = l.config.grid_layer;
  for (std::int64_t j = grid_.window_j0(); j < grid_.window_j0() + grid_.side(); ++j) {
    for (std::int64_t i = grid_.window_i0(); i < grid_.window_i0() + grid_.side(); ++i) {
      if (unfilled(l, i, j)) continue;
      if (l.evidence) {
        grid_.set_evidence(g, i, j, entering_mass(layer, i, j));
      } else {
        grid_.set_log_odds(g, i, j, entering_value(layer, i, j));
      }
    }
  }
}

void GlobalMap::update_neighbourhood(int layer) {
  Layer& l = layers_[static_cast<std::size_t>(layer)];
  const grid::Lattice& g = grid_.lattice();
  const double tile_m = kMapTileSide * l.resolution_m;
  double minx = 1e300, maxx = -1e300, miny = 1e300, maxy = -1e300;
  for (int c = 0; c < 4; ++c) {
    const double lx =
        g.origin_x_m +
        static_cast<double>(grid_.window_i0() + ((c & 1) != 0 ? grid_.side() : 0)) * g.resolution_m;
    const double ly =
        g.origin_y_m +
        static_cast<double>(grid_.window_j0() + ((c & 2) != 0 ? grid_.side() : 0)) * g.resolution_m;
    double x = 0.0, y = 0.0;
    frame_.apply(lx, ly, x, y);
    minx = std::min(minx, x);
    maxx = std::max(maxx, x);
    miny = std::min(miny, y);
    maxy = std::max(maxy, y);
  }
  l.tx0 = floor_to_i32((minx - config_.margin_m) / tile_m);
  l.tx1 = floor_to_i32((maxx + config_.margin_m) / tile_m);
  l.ty0 = floor_to_i32((miny - config_.margin_m) / tile_m);
  l.ty1 = floor_to_i32((maxy + config_.margin_m) / tile_m);
  // Evict first, so that a jump frees the slots and buffers the new place needs.
  const std::size_t n = static_cast<std::size_t>(l.side) * static_cast<std::size_t>(l.side);
  for (std::size_t s = 0; s < n; ++s) {
    Entry& e = l.entries[s];
    if (e.used && (e.tx < l.tx0 - 1 || e.tx > l.tx1 + 1 || e.ty < l.ty0 - 1 || e.ty > l.ty1 + 1))
      evict(layer, e);
  }
  for (std::int32_t ty = l.ty0; ty <= l.ty1; ++ty)
    for (std::int32_t tx = l.tx0; tx <= l.tx1; ++tx)
      if (find(l, tx, ty) == nullptr) admit(layer, tx, ty);
}

void GlobalMap::evict(int layer, Entry& e) {
  if (e.dirty && !e.seen_pending && !e.seen_failed) {
    if (requests_this_cycle_ >= config_.max_requests_per_cycle) return;  // next cycle
    e.dirty = false;
    if (write_tile(layer, e, e.seen_buf)) {
      e.seen_buf = kNone;  // the store's until it answers
    } else if (e.dirty) {
      return;  // the ring is full: it stays resident, evicted next cycle
    }          // else refused at the disk budget: dropped (counted)
  }
  // A buffer still loading is the store's: its answer finds no entry and frees it.
  if (e.prior_buf != kNone && !e.prior_pending) give_buffer(e.prior_buf);
  if (e.seen_buf != kNone && !e.seen_pending) give_buffer(e.seen_buf);
  e = Entry{};
}

void GlobalMap::admit(int layer, std::int32_t tx, std::int32_t ty) {
  Layer& l = layers_[static_cast<std::size_t>(layer)];
  Entry& e = slot(l, tx, ty);
  if (e.used) return;  // its slot still holds a tile being evicted: next cycle
  const bool has_prior = store_.index(layer, TileKind::kPrior).contains(tx, ty);
  const bool has_seen = l.config.write && store_.index(layer, TileKind::kSeen).contains(tx, ty);
  const std::uint32_t loads = (has_prior ? 1u : 0u) + (has_seen ? 1u : 0u);
  const std::uint32_t buffers = (has_prior ? 1u : 0u) + (l.config.write ? 1u : 0u);
  if (requests_this_cycle_ + loads > config_.max_requests_per_cycle ||
      store_.request_room() < loads)
    return;  // next cycle
  if (free_count_ < buffers) {
    counters_.buffer_shortages.inc();
    return;
  }
  e = Entry{};
  e.tx = tx;
  e.ty = ty;
  e.used = true;
  if (has_prior) {
    e.prior_buf = take_buffer();
    store_.submit({TileStore::Op::kLoad, static_cast<std::uint8_t>(layer), TileKind::kPrior, tx, ty,
                   e.prior_buf});
    e.prior_pending = true;
  }
  if (l.config.write) {
    e.seen_buf = take_buffer();
    if (has_seen) {
      store_.submit({TileStore::Op::kLoad, static_cast<std::uint8_t>(layer), TileKind::kSeen, tx,
                     ty, e.seen_buf});
      e.seen_pending = true;
    } else {
      blank_seen(layer, e);
    }
  }
  outstanding_ += loads;
  requests_this_cycle_ += loads;
}

bool GlobalMap::write_tile(int layer, Entry& e, std::uint32_t buffer) {
  Layer& l = layers_[static_cast<std::size_t>(layer)];
  TileStore::Index& index = store_.index(layer, TileKind::kSeen);
  if (!index.contains(e.tx, e.ty)) {
    if (index.size() >= index.max_tiles() && !(l.config.cache && make_room(layer))) {
      counters_.budget_refusals.inc();
      return false;
    }
  }
  write_tile_header(store_.buffer(buffer), l.encoding, TileKind::kSeen, l.resolution_m, e.tx, e.ty,
                    store_.datum(), store_.layer_crc(layer), ++sequence_);
  if (!store_.submit({TileStore::Op::kWrite, static_cast<std::uint8_t>(layer), TileKind::kSeen,
                      e.tx, e.ty, buffer})) {
    e.dirty = true;
    return false;
  }
  index.insert(e.tx, e.ty);
  ++outstanding_;
  ++requests_this_cycle_;
  return true;
}

bool GlobalMap::make_room(int layer) {
  // The stored tile farthest from the machine is the one least likely to be needed soon.
  Layer& l = layers_[static_cast<std::size_t>(layer)];
  TileStore::Index& index = store_.index(layer, TileKind::kSeen);
  const double tile_m = kMapTileSide * l.resolution_m;
  double best = -1.0;
  std::int32_t bx = 0, by = 0;
  index.for_each([&](std::int32_t tx, std::int32_t ty) {
    if (find(l, tx, ty) != nullptr) return;  // resident: in use
    const double dx = (tx + 0.5) * tile_m - machine_x_m_;
    const double dy = (ty + 0.5) * tile_m - machine_y_m_;
    if (dx * dx + dy * dy > best) {
      best = dx * dx + dy * dy;
      bx = tx;
      by = ty;
    }
  });
  if (best < 0.0) return false;
  if (!store_.submit(
          {TileStore::Op::kRemove, static_cast<std::uint8_t>(layer), TileKind::kSeen, bx, by, 0}))
    return false;
  index.erase(bx, by);
  ++outstanding_;
  ++requests_this_cycle_;
  counters_.cache_evictions.inc();
  return true;
}

void GlobalMap::flush(int layer, core::TimeUs now_us) {
  Layer& l = layers_[static_cast<std::size_t>(layer)];
  const std::size_t n = static_cast<std::size_t>(l.side) * static_cast<std::size_t>(l.side);
  for (std::size_t s = 0; s < n; ++s) {
    Entry& e = l.entries[s];
    if (!e.used || !e.dirty || e.seen_pending || e.seen_failed) continue;
    if (now_us - e.dirty_since_us < config_.flush_interval_us) continue;
    if (requests_this_cycle_ >= config_.max_requests_per_cycle) return;
    // A copy goes to the store; the resident tile stays writable for the cycle.
    const std::uint32_t b = take_buffer();
    if (b == kNone) {
      counters_.buffer_shortages.inc();
      return;
    }
    std::memcpy(store_.buffer(b).payload(), store_.buffer(e.seen_buf).payload(),
                payload_bytes(l.encoding));
    e.dirty = false;
    if (!write_tile(layer, e, b)) give_buffer(b);
  }
}

void GlobalMap::refill(int layer) {
  Layer& l = layers_[static_cast<std::size_t>(layer)];
  if (l.unfilled_count == 0) return;
  const int g = l.config.grid_layer;
  // Rows from a cursor, whole words of the bitmap at a time: a lap of the window costs
  // side^2 / 64 word tests plus the marked cells.
  const std::int32_t side = grid_.side();
  for (std::uint32_t r = 0; r < config_.refill_rows_per_cycle && l.unfilled_count != 0; ++r) {
    const std::int64_t j = grid_.window_j0() + l.refill_row;
    l.refill_row = (l.refill_row + 1) % side;
    const std::int64_t m = side - 1;
    for (std::int64_t i = grid_.window_i0(); i < grid_.window_i0() + side; ++i) {
      const auto bit = static_cast<std::size_t>((j & m) * side + (i & m));
      if (bit % 64 == 0 && l.unfilled[bit / 64] == 0 && i + 63 < grid_.window_i0() + side) {
        i += 63;  // a clear word: 64 cells at once
        continue;
      }
      if ((l.unfilled[bit / 64] & (std::uint64_t{1} << (bit % 64))) == 0) continue;
      if (l.evidence) {
        grid::Mass prior;
        if (!stored_mass(l, i, j, prior)) continue;  // not yet: a later lap
        mark(l, i, j, false);
        if (!vacuous(prior)) grid_.combine_evidence(g, i, j, prior);  // Dempster: conflict shows
      } else {
        std::int16_t v = 0;
        if (!stored_value(l, i, j, v)) continue;
        mark(l, i, j, false);
        if (v != 0) grid_.add_log_odds(g, i, j, v);
      }
      counters_.filled_cells.inc();
    }
  }
}

bool GlobalMap::deliver_prior(const std::uint8_t* data, std::size_t len, std::uint32_t ticket,
                              PriorAnswer& refusal) {
  refusal = PriorAnswer{};
  refusal.ticket = ticket;
  TileHeader h;
  if (!parse_tile(data, len, h)) {
    // Echo what the header says, if it has one, so that the sender can tell its tile.
    if (len >= 28) {
      std::memcpy(&refusal.tx, data + 20, 4);
      std::memcpy(&refusal.ty, data + 24, 4);
    }
    refusal.result = PriorResult::kCorrupt;
    return false;
  }
  refusal.tx = h.tx;
  refusal.ty = h.ty;
  int layer = -1;
  for (int k = 0; k < config_.layer_count; ++k)
    if (store_.layer_crc(k) == h.layer_crc) layer = k;
  if (layer < 0) {
    refusal.result = PriorResult::kUnknownLayer;
    return false;
  }
  refusal.layer = static_cast<std::uint8_t>(layer);
  const Layer& l = layers_[static_cast<std::size_t>(layer)];
  if (h.kind != TileKind::kPrior) {
    refusal.result = PriorResult::kNotPrior;
    return false;
  }
  if (h.encoding != l.encoding || !(std::fabs(h.resolution_m - l.resolution_m) <= 1e-9)) {
    refusal.result = PriorResult::kWrongFormat;
    return false;
  }
  if (h.tx < -32768 || h.tx > 32767 || h.ty < -32768 || h.ty > 32767) {
    refusal.result = PriorResult::kOutOfRange;
    return false;
  }
  if (!store_.ready()) {
    refusal.result = PriorResult::kNoDatum;
    return false;
  }
  if (!h.datum.same(store_.datum())) {
    refusal.result = PriorResult::kOtherDatum;
    return false;
  }
  TileStore::Index& index = store_.index(layer, TileKind::kPrior);
  const bool held = index.contains(h.tx, h.ty);
  if (!held && index.size() >= index.max_tiles()) {
    refusal.result = PriorResult::kStoreFull;
    return false;
  }
  PriorWrite* w = nullptr;
  for (PriorWrite& p : prior_writes_)
    if (!p.used) w = &p;
  if (w == nullptr || priors_this_cycle_ >= kMaxPriorsPerCycle || store_.request_room() == 0 ||
      free_count_ == 0) {
    refusal.result = PriorResult::kBusy;
    return false;
  }
  const std::uint32_t b = take_buffer();
  std::memcpy(store_.buffer(b).bytes.data(), data, len);
  if (!store_.submit({TileStore::Op::kWrite, static_cast<std::uint8_t>(layer), TileKind::kPrior,
                      h.tx, h.ty, b})) {
    give_buffer(b);
    refusal.result = PriorResult::kBusy;
    return false;
  }
  // In the index from now on: a tile admitted before the write is answered is loaded after it
  // (the store takes requests in order).
  if (!held) index.insert(h.tx, h.ty);
  ++outstanding_;
  ++priors_this_cycle_;
  w->used = true;
  w->inserted = !held;
  w->buffer = b;
  w->answer = refusal;
  w->answer.result = PriorResult::kStored;
  return true;
}

bool GlobalMap::take_prior_answer(PriorAnswer& out) {
  if (prior_answer_count_ == 0) return false;
  out = prior_answers_[prior_answer_head_];
  prior_answer_head_ = (prior_answer_head_ + 1) % kMaxPriorsInFlight;
  --prior_answer_count_;
  return true;
}

bool GlobalMap::finish(core::TimeUs timeout_us) {
  bool ok = true;
  if (store_.ready()) {
    const std::uint32_t errors_before = counters_.store_errors.value();
    const std::uint32_t refusals_before = counters_.budget_refusals.value();
    for (int k = 0; k < config_.layer_count; ++k) {
      Layer& l = layers_[static_cast<std::size_t>(k)];
      // The window's cells first: they have not left, so no tile holds them yet.
      if (frame_.valid() && l.config.write) sweep(k, static_cast<std::uint32_t>(grid_.side()));
      const std::size_t n = static_cast<std::size_t>(l.side) * static_cast<std::size_t>(l.side);
      for (std::size_t s = 0; s < n; ++s) {
        Entry& e = l.entries[s];
        if (!e.used || !e.dirty || e.seen_pending || e.seen_failed) continue;
        // The resident buffer itself: nothing writes it any more. A full ring drains first.
        for (;;) {
          e.dirty = false;
          if (write_tile(k, e, e.seen_buf)) {
            e.seen_buf = kNone;  // the store's now
            break;
          }
          if (!e.dirty) break;  // refused at the disk budget (counted)
          take_answers(now_us_);
          std::this_thread::sleep_for(std::chrono::milliseconds(1));
        }
      }
    }
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::microseconds(timeout_us);
    while (outstanding_ != 0 && std::chrono::steady_clock::now() < deadline) {
      take_answers(now_us_);
      if (outstanding_ != 0) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    ok = outstanding_ == 0 && counters_.store_errors.value() == errors_before &&
         counters_.budget_refusals.value() == refusals_before;
  }
  store_.stop();
  return ok;
}

std::uint32_t GlobalMap::prior_tiles(int layer) const {
  const Layer& l = layers_[static_cast<std::size_t>(layer)];
  std::uint32_t n = 0;
  for (std::size_t s = 0; s < static_cast<std::size_t>(l.side) * static_cast<std::size_t>(l.side);
       ++s)
    n += l.entries[s].used && l.entries[s].prior_buf != kNone ? 1u : 0u;
  return n;
}

}  // namespace fg::io
