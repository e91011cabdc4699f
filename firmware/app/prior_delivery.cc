#include "app/prior_delivery.h"

#include <cstring>

#include "proto/messages.h"
#include "summary/publisher.h"

namespace fg::app {
namespace {
void put_u32(std::uint8_t* p, std::uint32_t v) {
  for (int k = 0; k < 4; ++k) p[k] = static_cast<std::uint8_t>(v >> (8 * k));
}
void put_i16(std::uint8_t* p, std::int32_t v) {
  const auto u = static_cast<std::uint16_t>(static_cast<std::int16_t>(v));
  p[0] = static_cast<std::uint8_t>(u & 0xFF);
  p[1] = static_cast<std::uint8_t>(u >> 8);
}
std::int16_t clamp_i16(std::int32_t v) {
  return static_cast<std::int16_t>(v < -32768 ? -32768 : v > 32767 ? 32767 : v);
}
}  // namespace

bool PriorDelivery::on_message(const j1939::TransportMessage& m) {
  if (m.pgn != summary::kPgnProprietaryA || m.len < 4) return false;
  const bool runs = std::memcmp(m.data, "FGTR", 4) == 0;
  if (!runs && std::memcmp(m.data, "FGTL", 4) != 0) return false;
  counters_.prior_tiles_received.inc();
  if (runs) counters_.prior_tiles_run_length.inc();
  // The ticket: the sender's address and our count, so the ack goes back to the sender.
  const std::uint32_t ticket = (received_ << 8) | m.source;
  ++received_;
  io::GlobalMap::PriorAnswer a;
  a.ticket = ticket;
  if (m.len >= 28) {  // the header's place, for a refusal's ack
    std::memcpy(&a.tx, m.data + 20, 4);
    std::memcpy(&a.ty, m.data + 24, 4);
  }
  const std::uint8_t* tile = m.data;
  std::size_t len = m.len;
  if (runs) {
    len = io::expand_tile_runs(m.data, m.len, expanded_.data());
    tile = expanded_.data();
  }
  io::GlobalMap* g = map_.global_layers();
  if (len == 0 || g == nullptr) {
    // Runs that do not make a tile; or no [[global_map.layers]].
    a.result = len == 0 ? io::GlobalMap::PriorResult::kCorrupt
                        : io::GlobalMap::PriorResult::kUnknownLayer;
    queue_ack(a);
    return true;
  }
  if (!g->deliver_prior(tile, len, ticket, a)) queue_ack(a);
  return true;
}

void PriorDelivery::queue_ack(const io::GlobalMap::PriorAnswer& a) {
  if (a.result == io::GlobalMap::PriorResult::kStored)
    counters_.prior_tiles_stored.inc();
  else
    counters_.prior_tiles_refused.inc();
  if (ack_count_ == kAckRing) return;  // cannot happen: <= 4 messages + 8 answers a cycle
  acks_[(ack_head_ + ack_count_) % kAckRing] = {static_cast<std::uint8_t>(a.ticket & 0xFF), a};
  ++ack_count_;
}

bool PriorDelivery::take_ack(std::uint8_t sa, bus::CanFrame& out) {
  if (io::GlobalMap* g = map_.global_layers(); g != nullptr) {
    io::GlobalMap::PriorAnswer a;
    while (ack_count_ < kAckRing && g->take_prior_answer(a)) queue_ack(a);
  }
  if (ack_count_ == 0) return false;
  const PendingAck& p = acks_[ack_head_];
  ack_head_ = (ack_head_ + 1) % kAckRing;
  --ack_count_;
  proto::PriorAck ack;
  ack.result = static_cast<std::uint8_t>(p.answer.result);
  ack.layer = p.answer.layer;
  ack.tx = clamp_i16(p.answer.tx);
  ack.ty = clamp_i16(p.answer.ty);
  ack.sequence = static_cast<std::uint8_t>((p.answer.ticket >> 8) & 0xFF);
  out = proto::encode_prior_ack(ack, sa, p.destination);
  return true;
}

bool PriorDelivery::on_list_command(const bus::CanFrame& frame, std::uint8_t source,
                                    core::TimeUs now_us) {
  proto::PriorListCommand cmd;
  if (proto::decode_prior_list_command(frame, cmd) != proto::Decode::kOk) return false;
  // A requester's new request replaces its pending one; else a free slot (else the oldest).
  ReportRequest* slot = nullptr;
  for (ReportRequest& r : reports_)
    if (r.used && r.requester == source) slot = &r;
  for (ReportRequest& r : reports_)
    if (slot == nullptr && !r.used) slot = &r;
  if (slot == nullptr) {
    slot = &reports_[0];
    for (ReportRequest& r : reports_)
      if (r.asked_us < slot->asked_us) slot = &r;
    counters_.prior_reports_dropped.inc();
  }
  *slot = {true,
           source,
           cmd.layer,
           cmd.start,
           cmd.max_entries == 0 ? kReportMaxEntries : cmd.max_entries,
           now_us};
  return true;
}

std::size_t PriorDelivery::build_report(std::uint8_t layer, std::uint32_t start,
                                        std::uint32_t max_entries, std::uint8_t* out) const {
  const io::GlobalMap* g = map_.global_layers();
  std::uint8_t status = kStatusOk;
  if (g == nullptr || layer >= g->layer_count())
    status = kStatusNoLayer;
  else if (!g->store_ready())
    status = kStatusNoDatum;
  std::memset(out, 0, kReportHeaderBytes);
  out[0] = proto::kPriorReportKind;
  out[1] = layer;
  out[2] = status;
  out[3] = 0xFF;
  put_u32(out + 12, start);
  std::uint32_t count = 0;
  if (status != kStatusNoLayer) put_u32(out + 4, g->layer_crc(layer));
  if (status == kStatusOk) {
    const io::TileStore::Index& index = g->prior_index(layer);
    put_u32(out + 8, index.size());
    const std::uint32_t limit = max_entries < kReportMaxEntries ? max_entries : kReportMaxEntries;
    std::uint32_t k = 0;
    index.for_each([&](std::int32_t tx, std::int32_t ty) {
      if (k++ < start || count >= limit) return;
      std::uint8_t* e = out + kReportHeaderBytes + 4 * static_cast<std::size_t>(count);
      put_i16(e, tx);
      put_i16(e + 2, ty);
      ++count;
    });
  }
  out[16] = static_cast<std::uint8_t>(count & 0xFF);
  out[17] = static_cast<std::uint8_t>(count >> 8);
  return kReportHeaderBytes + 4 * static_cast<std::size_t>(count);
}

void PriorDelivery::poll_report(j1939::TransportProtocol& tp, core::TimeUs now_us) {
  for (std::size_t n = 0; n < reports_.size(); ++n) {
    ReportRequest& r = reports_[(report_rotate_ + n) % reports_.size()];
    if (!r.used) continue;
    if (now_us - r.asked_us > kReportGiveUpUs) {
      r.used = false;
      counters_.prior_reports_dropped.inc();
      continue;
    }
    const std::size_t len = build_report(r.layer, r.start, r.max_entries, report_.data());
    // One report a cycle, sent or not (a refused send is retried next cycle).
    report_rotate_ = (report_rotate_ + n + 1) % reports_.size();
    if (tp.send(summary::kPgnProprietaryA, r.requester, report_.data(), len, now_us).valid()) {
      r.used = false;
      counters_.prior_reports_sent.inc();
    }
    return;
  }
}

}  // namespace fg::app
