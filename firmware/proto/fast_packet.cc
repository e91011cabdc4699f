#include "proto/fast_packet.h"

#include "j1939/id.h"

namespace fg::proto {

FastPacketAssembler::Session* FastPacketAssembler::find(std::uint32_t pgn, std::uint8_t source) {
  for (Session& s : sessions_) {
    if (s.active && s.pgn == pgn && s.source == source) return &s;
  }
  return nullptr;
}

FastPacketAssembler::Session* FastPacketAssembler::free_slot() {
  for (Session& s : sessions_) {
    if (!s.active) return &s;
  }
  return nullptr;
}

std::size_t FastPacketAssembler::active_sessions() const {
  std::size_t n = 0;
  for (const Session& s : sessions_) n += s.active ? 1u : 0u;
  return n;
}

void FastPacketAssembler::expire(core::TimeUs now_us) {
  for (Session& s : sessions_) {
    if (s.active && now_us > s.last_us && now_us - s.last_us > timeout_us_) {
      s.active = false;
      counters_.aborted_timeout.inc();
    }
  }
}

bool FastPacketAssembler::accept(const bus::CanFrame& f, core::TimeUs now_us,
                                 FastPacketMessage& out) {
  const j1939::Id id = j1939::decode_id(f.id);
  return accept(id.pgn, id.source, f.data.data(), f.len, now_us, out);
}

bool FastPacketAssembler::accept(std::uint32_t pgn, std::uint8_t source, const std::uint8_t* data,
                                 std::uint8_t len, core::TimeUs now_us, FastPacketMessage& out) {
  counters_.frames.inc();
  expire(now_us);
  if (len < 1) {
    counters_.aborted_short_frame.inc();
    return false;
  }
  const auto sequence = static_cast<std::uint8_t>(data[0] >> 5);
  const auto frame_no = static_cast<std::uint8_t>(data[0] & 0x1Fu);
  Session* s = find(pgn, source);

  if (frame_no == 0) {
    if (s != nullptr) {
      counters_.aborted_restarted.inc();
      s->active = false;
    }
    if (len < 2) {
      counters_.aborted_short_frame.inc();
      return false;
    }
    const std::uint8_t total = data[1];
    if (total == 0 || total > kFastPacketMaxPayload) {
      counters_.bad_length.inc();
      return false;
    }
    const std::uint8_t first = total < 6 ? total : 6;
    if (len < 2 + first) {
      counters_.aborted_short_frame.inc();
      return false;
    }
    if (total == first) {  // a single-frame fast packet: no session needed
      out.pgn = pgn;
      out.source = source;
      out.len = total;
      out.completed_us = now_us;
      for (std::size_t i = 0; i < first; ++i) out.data[i] = data[2 + i];
      counters_.completed.inc();
      return true;
    }
    s = free_slot();
    if (s == nullptr) {
      counters_.no_free_session.inc();
      return false;
    }
    s->active = true;
    s->pgn = pgn;
    s->source = source;
    s->sequence = sequence;
    s->next_frame = 1;
    s->total_len = total;
    s->received = first;
    s->last_us = now_us;
    for (std::size_t i = 0; i < first; ++i) s->data[i] = data[2 + i];
    return false;
  }

  if (s == nullptr) {
    counters_.orphan_frames.inc();
    return false;
  }
  if (sequence != s->sequence) {
    s->active = false;
    counters_.aborted_new_sequence.inc();
    return false;
  }
  if (frame_no != s->next_frame) {
    s->active = false;
    counters_.aborted_out_of_order.inc();
    return false;
  }
  const std::uint8_t remaining = static_cast<std::uint8_t>(s->total_len - s->received);
  const std::uint8_t n = remaining < 7 ? remaining : 7;
  if (len < 1 + n) {
    s->active = false;
    counters_.aborted_short_frame.inc();
    return false;
  }
  for (std::size_t i = 0; i < n; ++i) s->data[s->received + i] = data[1 + i];
  s->received = static_cast<std::uint8_t>(s->received + n);
  s->next_frame = static_cast<std::uint8_t>(s->next_frame + 1);
  s->last_us = now_us;
  if (s->received < s->total_len) return false;
  out.pgn = pgn;
  out.source = source;
  out.len = s->total_len;
  out.completed_us = now_us;
  out.data = s->data;
  s->active = false;
  counters_.completed.inc();
  return true;
}

std::size_t encode_fast_packet(std::uint32_t pgn, std::uint8_t priority, std::uint8_t source,
                               std::uint8_t sequence, const std::uint8_t* payload, std::size_t len,
                               bus::CanFrame* frames, std::size_t max_frames) {
  if (len == 0 || len > kFastPacketMaxPayload) return 0;
  const std::size_t count = len <= 6 ? 1 : 1 + (len - 6 + 6) / 7;
  if (count > max_frames) return 0;
  const std::uint32_t id = j1939::encode_id({priority, pgn, source, j1939::kGlobalAddress});
  std::size_t offset = 0;
  for (std::size_t n = 0; n < count; ++n) {
    bus::CanFrame& f = frames[n];
    f = bus::CanFrame{};
    f.id = id;
    f.len = 8;
    f.data.fill(0xFF);
    f.data[0] = static_cast<std::uint8_t>(((sequence & 0x7u) << 5) | (n & 0x1Fu));
    std::size_t at = 1;
    if (n == 0) {
      f.data[1] = static_cast<std::uint8_t>(len);
      at = 2;
    }
    for (; at < 8 && offset < len; ++at) f.data[at] = payload[offset++];
  }
  return count;
}

}  // namespace fg::proto
