#include "summary/publisher.h"

#include <cstring>

namespace fg::summary {
namespace {

constexpr std::size_t kMaxNameBytes = 32;

void put16(std::uint8_t* p, std::uint32_t v) {
  p[0] = static_cast<std::uint8_t>(v);
  p[1] = static_cast<std::uint8_t>(v >> 8);
}
void put32(std::uint8_t* p, std::uint32_t v) {
  for (int i = 0; i < 4; ++i) p[i] = static_cast<std::uint8_t>(v >> (8 * i));
}
void put_f32(std::uint8_t* p, double v) {
  const float f = static_cast<float>(v);
  std::uint32_t bits = 0;
  std::memcpy(&bits, &f, 4);
  put32(p, bits);
}
void put_f64(std::uint8_t* p, double v) {
  std::uint64_t bits = 0;
  std::memcpy(&bits, &v, 8);
  for (int i = 0; i < 8; ++i) p[i] = static_cast<std::uint8_t>(bits >> (8 * i));
}
std::uint32_t pow2_at_least(std::uint32_t n) {
  std::uint32_t p = 2;
  while (p < n) p <<= 1;
  return p;
}

}  // namespace

Publisher::Publisher(TileView& view, const LayoutInfo& layout, PublisherConfig config)
    : view_(view),
      layout_(layout),
      config_(config),
      coverage_ids_(static_cast<std::size_t>(view.coverage_blocks_x()) *
                    static_cast<std::size_t>(view.coverage_blocks_y())),
      // The padded window spans side/8 + 1 tiles: at most that / 8 + 2 blocks a side.
      ring_blocks_(static_cast<std::int32_t>(pow2_at_least(static_cast<std::uint32_t>(
          (layout.local_side_cells / grid::kTileSide + 1) / kBlockSide + 2)))),
      ids_(coverage_ids_ + static_cast<std::size_t>(view.layer_count()) *
                               static_cast<std::size_t>(ring_blocks_) *
                               static_cast<std::size_t>(ring_blocks_)),
      words_((ids_ + 63) / 64),
      max_records_((j1939::TransportProtocol::kMaxPayload - kTilesHeaderBytes) / kBlockRecordBytes),
      buffer_(new std::uint8_t[j1939::TransportProtocol::kMaxPayload]()) {
  for (Subscriber& s : subs_) {
    s.pending.reset(new std::uint64_t[words_]());
    s.flight.reset(new std::uint32_t[max_records_]());
  }
  view_.set_listener(this);
}

std::size_t Publisher::local_id(int layer, std::int64_t bx, std::int64_t by) const {
  const std::int64_t m = ring_blocks_ - 1;
  return coverage_ids_ +
         static_cast<std::size_t>(layer) * static_cast<std::size_t>(ring_blocks_ * ring_blocks_) +
         static_cast<std::size_t>((by & m) * ring_blocks_ + (bx & m));
}

bool Publisher::resolve(std::size_t id, std::uint8_t& layer, std::int64_t& bx,
                        std::int64_t& by) const {
  if (id < coverage_ids_) {
    layer = kCoverageLayer;
    bx = static_cast<std::int64_t>(id) % view_.coverage_blocks_x();
    by = static_cast<std::int64_t>(id) / view_.coverage_blocks_x();
    return true;
  }
  const std::size_t rel = id - coverage_ids_;
  const auto per_layer = static_cast<std::size_t>(ring_blocks_ * ring_blocks_);
  layer = static_cast<std::uint8_t>(1 + rel / per_layer);
  const auto slot = static_cast<std::int64_t>(rel % per_layer);
  const std::int64_t sx = slot % ring_blocks_, sy = slot / ring_blocks_;
  // The one window block that maps to this slot, if any.
  const std::int64_t x0 = view_.window_block_x0(), y0 = view_.window_block_y0();
  const std::int64_t m = ring_blocks_ - 1;
  bx = x0 + ((sx - x0) & m);
  by = y0 + ((sy - y0) & m);
  return bx < x0 + view_.window_blocks() && by < y0 + view_.window_blocks();
}

void Publisher::mark(Subscriber& s, std::size_t id) {
  const std::uint64_t bit = 1ull << (id % 64);
  if ((s.pending[id / 64] & bit) != 0) return;
  s.pending[id / 64] |= bit;
  ++s.pending_count;
}

void Publisher::on_block_changed(std::uint8_t layer, std::int64_t bx, std::int64_t by) {
  const std::size_t id = layer == kCoverageLayer
                             ? static_cast<std::size_t>(by * view_.coverage_blocks_x() + bx)
                             : local_id(layer - 1, bx, by);
  for (Subscriber& s : subs_) {
    if (s.active && subscribed(s, layer)) mark(s, id);
  }
}

void Publisher::mark_all_nonzero(Subscriber& s) {
  for (std::size_t id = 0; id < ids_; ++id) {
    std::uint8_t layer = 0;
    std::int64_t bx = 0, by = 0;
    if (!resolve(id, layer, bx, by) || !subscribed(s, layer)) continue;
    if (view_.block_nonzero(layer, bx, by)) mark(s, id);
  }
}

void Publisher::start_refresh(Subscriber& s) {
  std::memset(s.pending.get(), 0, words_ * sizeof(std::uint64_t));
  s.pending_count = 0;
  mark_all_nonzero(s);
  s.layout_owed = true;
  s.refresh_start_owed = true;
  s.refreshing = true;
  s.cursor = 0;
  counters_.refreshes.inc();
}

bool Publisher::subscribe(std::uint8_t source, std::uint32_t max_transfer, std::uint16_t layer_mask,
                          bool refresh, core::TimeUs now_us) {
  Subscriber* slot = nullptr;
  for (Subscriber& s : subs_) {
    if (s.active && s.address == source) slot = &s;
  }
  const bool is_new = slot == nullptr;
  if (is_new) {
    for (Subscriber& s : subs_) {
      if (!s.active && !s.in_flight) {
        slot = &s;
        break;
      }
    }
  }
  if (slot == nullptr) {
    counters_.subscriptions_refused.inc();
    return false;
  }
  Subscriber& s = *slot;
  const std::uint32_t limit = max_transfer == 0 ? kDefaultMaxTransfer : max_transfer;
  s.max_transfer = limit < j1939::kTpMinPayload ? static_cast<std::uint32_t>(j1939::kTpMinPayload)
                   : limit > j1939::TransportProtocol::kMaxPayload
                       ? static_cast<std::uint32_t>(j1939::TransportProtocol::kMaxPayload)
                       : limit;
  s.expires_us = now_us + config_.subscription_timeout_us;
  if (is_new || s.layer_mask != layer_mask) {
    s.active = true;
    s.address = source;
    s.layer_mask = layer_mask;
    s.window_sent = false;
    refresh = true;
  }
  if (refresh) start_refresh(s);
  return true;
}

CommandResult Publisher::on_command(const std::uint8_t* data, std::size_t len, std::uint8_t source,
                                    core::TimeUs now_us) {
  if (len != 8) {
    counters_.commands_malformed.inc();
    return CommandResult::kMalformed;
  }
  switch (data[0]) {
    case kCmdSubscribe: {
      const std::uint32_t max_transfer = static_cast<std::uint32_t>(data[2] | (data[3] << 8));
      const auto mask = static_cast<std::uint16_t>(data[4] | (data[5] << 8));
      return subscribe(source, max_transfer, mask, (data[1] & 0x01u) != 0, now_us)
                 ? CommandResult::kDone
                 : CommandResult::kRefused;
    }
    case kCmdRefresh:
      for (Subscriber& s : subs_) {
        if (s.active && s.address == source) {
          start_refresh(s);
          return CommandResult::kDone;
        }
      }
      return CommandResult::kRefused;
    case kCmdUnsubscribe:
      for (Subscriber& s : subs_) {
        if (s.active && s.address == source) s.active = false;
      }
      return CommandResult::kDone;
    default: counters_.commands_malformed.inc(); return CommandResult::kMalformed;
  }
}

void Publisher::set_datum(double lat_deg, double lon_deg, double height_m) {
  layout_.datum_lat_deg = lat_deg;
  layout_.datum_lon_deg = lon_deg;
  layout_.datum_height_m = height_m;
  for (Subscriber& s : subs_) {
    if (s.active) start_refresh(s);
  }
}

int Publisher::subscribers() const {
  int n = 0;
  for (const Subscriber& s : subs_) n += s.active ? 1 : 0;
  return n;
}

std::size_t Publisher::pending_blocks() const {
  std::size_t n = 0;
  for (const Subscriber& s : subs_) n += s.active ? s.pending_count : 0;
  return n;
}

std::size_t Publisher::encode_layout(std::uint16_t sequence, std::uint8_t* out) const {
  out[0] = kKindLayout;
  put16(out + 1, sequence);
  out[3] = 1;  // layout version
  out[4] = static_cast<std::uint8_t>(layout_.layer_count);
  out[5] = static_cast<std::uint8_t>(view_.coverage_cells());
  put16(out + 6, static_cast<std::uint32_t>(layout_.coverage_width_cells));
  put16(out + 8, static_cast<std::uint32_t>(layout_.coverage_height_cells));
  put_f32(out + 10, layout_.coverage_resolution_m);
  put_f32(out + 14, layout_.local_resolution_m);
  put16(out + 18, static_cast<std::uint32_t>(layout_.local_side_cells));
  put_f64(out + 20, layout_.datum_lat_deg);
  put_f64(out + 28, layout_.datum_lon_deg);
  put_f32(out + 36, layout_.datum_height_m);
  std::size_t n = 40;
  for (int l = 0; l < layout_.layer_count; ++l) {
    const std::string& name = layout_.layer_names[static_cast<std::size_t>(l)];
    const std::size_t len = name.size() < kMaxNameBytes ? name.size() : kMaxNameBytes;
    out[n++] = layout_.layer_kinds[static_cast<std::size_t>(l)];
    out[n++] = static_cast<std::uint8_t>(len);
    std::memcpy(out + n, name.data(), len);
    n += len;
  }
  return n;
}

std::size_t Publisher::write_header(std::uint8_t* out, std::uint16_t sequence, std::uint8_t flags,
                                    std::uint16_t blocks) const {
  const TileWindow& w = view_.window();
  out[0] = kKindTiles;
  put16(out + 1, sequence);
  out[3] = flags;
  put16(out + 4, blocks);
  put32(out + 6, static_cast<std::uint32_t>(static_cast<std::int32_t>(w.tile_i0)));
  put32(out + 10, static_cast<std::uint32_t>(static_cast<std::int32_t>(w.tile_j0)));
  put16(out + 14, static_cast<std::uint32_t>(w.side_tiles));
  return kTilesHeaderBytes;
}

std::size_t Publisher::write_record(std::uint8_t* out, std::uint8_t layer, std::int64_t bx,
                                    std::int64_t by) const {
  out[0] = layer;
  put16(out + 1, static_cast<std::uint32_t>(static_cast<std::int16_t>(bx)));
  put16(out + 3, static_cast<std::uint32_t>(static_cast<std::int16_t>(by)));
  const BlockStates b = view_.block(layer, bx, by);
  std::memcpy(out + 5, b.data(), kBlockBytes);
  return kBlockRecordBytes;
}

std::size_t Publisher::build_tiles(Subscriber& s) {
  const std::size_t capacity =
      (s.max_transfer - kTilesHeaderBytes) / kBlockRecordBytes < max_records_
          ? (s.max_transfer - kTilesHeaderBytes) / kBlockRecordBytes
          : max_records_;
  std::size_t n = kTilesHeaderBytes;
  std::size_t records = 0;
  bool wrapped = false;
  // At most one pass over the id space, from the cursor, a bit word at a time.
  std::size_t w = s.cursor / 64;
  std::uint64_t mask = ~0ull << (s.cursor % 64);
  for (std::size_t step = 0; step <= words_ && records < capacity; ++step) {
    std::uint64_t bits = s.pending[w] & mask;
    mask = ~0ull;
    while (bits != 0 && records < capacity) {
      const std::size_t id = w * 64 + static_cast<std::size_t>(__builtin_ctzll(bits));
      bits &= bits - 1;
      s.pending[w] &= ~(1ull << (id % 64));
      --s.pending_count;
      s.cursor = id + 1;
      std::uint8_t layer = 0;
      std::int64_t bx = 0, by = 0;
      if (!resolve(id, layer, bx, by)) continue;  // left the window: absent on both sides
      n += write_record(buffer_.get() + n, layer, bx, by);
      s.flight[records++] = static_cast<std::uint32_t>(id);
    }
    if (records >= capacity) break;
    s.cursor = ++w * 64;
    if (w == words_) {
      w = 0;
      s.cursor = 0;
      wrapped = true;
      if (s.pending_count == 0) break;
    }
  }
  if (s.cursor >= ids_) {
    s.cursor = 0;
    wrapped = true;
  }
  std::uint8_t flags = 0;
  if (s.refresh_start_owed) flags |= kFlagRefreshStart;
  if (s.refreshing && wrapped) flags |= kFlagRefreshEnd;
  write_header(buffer_.get(), s.sequence, flags, static_cast<std::uint16_t>(records));
  s.flight_count = records;
  return n;
}

void Publisher::follow_transfer(Subscriber& s, const j1939::TransportProtocol& tp) {
  if (!s.in_flight) return;
  const j1939::TxOutcome o = tp.outcome(s.handle);
  if (o == j1939::TxOutcome::kInProgress) return;
  s.in_flight = false;
  if (o == j1939::TxOutcome::kDone) {
    counters_.messages_sent.inc();
    s.flight_count = 0;
    return;
  }
  counters_.messages_failed.inc();
  // The next message retries this one under the same sequence number (the receiver most likely
  // never got it; if it did, a repeated number is not a gap): blocks go back, a layout is owed.
  --s.sequence;
  if (!s.active) return;
  if (s.flight_is_layout || s.refreshing || s.flight_refresh_flags != 0) {
    start_refresh(s);  // a refresh is layout + start .. end: it starts over as a whole
    s.flight_count = 0;
    return;
  }
  for (std::size_t k = 0; k < s.flight_count; ++k) mark(s, s.flight[k]);
  s.flight_count = 0;
}

bool Publisher::start_message(Subscriber& s, core::TimeUs now_us, j1939::TransportProtocol& tp) {
  std::size_t len = 0;
  bool tiles = false;
  if (s.layout_owed) {
    len = encode_layout(s.sequence, buffer_.get());
    s.flight_count = 0;
  } else {
    const bool local = (s.layer_mask & ~1u) != 0 && view_.layer_count() > 0;
    const bool window_moved = local && (!s.window_sent || !(s.sent_window == view_.window()));
    if (s.pending_count == 0 && !window_moved && !s.refresh_start_owed) return false;
    if (!s.refreshing && now_us < s.next_tiles_us) return false;
    len = build_tiles(s);
    tiles = true;
  }
  const j1939::TxHandle h = tp.send(kPgnProprietaryA, s.address, buffer_.get(), len, now_us);
  if (!h.valid()) {  // the transport is busy: put the blocks back, try again later
    for (std::size_t k = 0; k < s.flight_count; ++k) mark(s, s.flight[k]);
    s.flight_count = 0;
    return false;
  }
  s.handle = h;
  s.in_flight = true;
  s.flight_is_layout = !tiles;
  s.flight_refresh_flags =
      tiles ? static_cast<std::uint8_t>(buffer_[3] & (kFlagRefreshStart | kFlagRefreshEnd)) : 0;
  ++s.sequence;
  if (!tiles) {
    s.layout_owed = false;
    return true;
  }
  if (s.refresh_start_owed) s.refresh_start_owed = false;
  if ((buffer_[3] & kFlagRefreshEnd) != 0) s.refreshing = false;
  s.sent_window = view_.window();
  s.window_sent = true;
  s.next_tiles_us = now_us + config_.tile_period_us;
  return true;
}

void Publisher::poll(core::TimeUs now_us, j1939::TransportProtocol& tp, bool may_start) {
  for (Subscriber& s : subs_) {
    follow_transfer(s, tp);
    if (s.active && now_us >= s.expires_us) {
      s.active = false;
      counters_.subscriptions_lapsed.inc();
    }
  }
  if (!may_start) return;
  for (int k = 0; k < kMaxSubscribers; ++k) {
    Subscriber& s = subs_[static_cast<std::size_t>((rotate_ + k) % kMaxSubscribers)];
    if (!s.active || s.in_flight) continue;
    if (start_message(s, now_us, tp)) {
      rotate_ = (rotate_ + k + 1) % kMaxSubscribers;
      return;
    }
  }
}

bool Publisher::write_dump(std::FILE* f) const {
  std::unique_ptr<std::uint8_t[]> buf(new std::uint8_t[64 + 34 * grid::kMaxLayers]);
  const std::size_t layout_len = encode_layout(0, buf.get());
  std::uint8_t word[10];
  bool ok = std::fputs("FGTILES 1\n", f) >= 0;
  put32(word, static_cast<std::uint32_t>(layout_len));
  ok = ok && std::fwrite(word, 1, 4, f) == 4 &&
       std::fwrite(buf.get(), 1, layout_len, f) == layout_len;
  const TileWindow& w = view_.window();
  put32(word, static_cast<std::uint32_t>(static_cast<std::int32_t>(w.tile_i0)));
  put32(word + 4, static_cast<std::uint32_t>(static_cast<std::int32_t>(w.tile_j0)));
  put16(word + 8, static_cast<std::uint32_t>(w.side_tiles));
  ok = ok && std::fwrite(word, 1, 10, f) == 10;
  // Count first, then the records (two passes: no buffer of the whole view).
  std::uint32_t count = 0;
  for (int pass = 0; pass < 2 && ok; ++pass) {
    if (pass == 1) {
      put32(word, count);
      ok = std::fwrite(word, 1, 4, f) == 4;
    }
    for (std::size_t id = 0; id < ids_ && ok; ++id) {
      std::uint8_t layer = 0;
      std::int64_t bx = 0, by = 0;
      if (!resolve(id, layer, bx, by) || !view_.block_nonzero(layer, bx, by)) continue;
      if (pass == 0) {
        ++count;
        continue;
      }
      std::uint8_t rec[kBlockRecordBytes];
      write_record(rec, layer, bx, by);
      ok = std::fwrite(rec, 1, kBlockRecordBytes, f) == kBlockRecordBytes;
    }
  }
  return ok;
}

}  // namespace fg::summary
