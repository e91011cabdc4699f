#include "j1939/request.h"

namespace fg::j1939 {

RequestStatus decode_request(const bus::CanFrame& frame, std::uint8_t our_address, Request& out) {
  if (!frame.extended) return RequestStatus::kNotRequest;
  const Id id = decode_id(frame.id);
  if (id.pgn != kPgnRequest) return RequestStatus::kNotRequest;
  // Without an address (null) only global requests can be meant for us.
  const bool to_us = our_address < kNullAddress && id.destination == our_address;
  if (!to_us && id.destination != kGlobalAddress) return RequestStatus::kOtherNode;
  // 3..8 bytes: the PGN, then padding (0xFF on most nodes), which is ignored.
  std::uint32_t pgn = 0;
  if (frame.fd || frame.len > bus::kClassicMaxLen || id.source == kGlobalAddress ||
      !parse_request(frame.data.data(), frame.len, pgn) || pgn > kPgnMax ||
      (id.source == kNullAddress && pgn != kPgnAddressClaimed)) {
    return RequestStatus::kMalformed;
  }
  out.pgn = pgn;
  out.requester = id.source;
  out.destination = id.destination;
  return RequestStatus::kOk;
}

void make_ack(AckControl control, std::uint32_t pgn, std::uint8_t requester, std::uint8_t source,
              bus::CanFrame& out) {
  out = bus::CanFrame{};
  out.id = encode_id({kAckPriority, kPgnAcknowledgement, source, kGlobalAddress});
  out.len = bus::kClassicMaxLen;
  out.data.fill(0xFF);
  out.data[0] = static_cast<std::uint8_t>(control);
  out.data[4] = requester;
  out.data[5] = static_cast<std::uint8_t>(pgn & 0xFFu);
  out.data[6] = static_cast<std::uint8_t>((pgn >> 8) & 0xFFu);
  out.data[7] = static_cast<std::uint8_t>((pgn >> 16) & 0xFFu);
}

bool RequestQueue::push(const PendingResponse& r) {
  for (std::size_t i = 0; i < size_; ++i) {
    const PendingResponse& p = ring_[(head_ + i) % kCapacity];
    if (p.pgn == r.pgn && p.requester == r.requester && p.action == r.action) {
      counters_.merged.inc();
      return true;
    }
  }
  if (size_ == kCapacity) {
    counters_.overflow.inc();
    return false;
  }
  ring_[(head_ + size_) % kCapacity] = r;
  ++size_;
  counters_.pushed.inc();
  return true;
}

bool RequestQueue::pop(core::TimeUs now_us, PendingResponse& out) {
  while (size_ > 0) {
    const PendingResponse& p = ring_[head_];
    head_ = (head_ + 1) % kCapacity;
    --size_;
    // received_us in the future (a receive stamp ahead of the cycle's clock) counts as fresh.
    if (now_us > p.received_us && now_us - p.received_us > max_age_us_) {
      counters_.expired.inc();
      continue;
    }
    out = p;
    counters_.popped.inc();
    return true;
  }
  return false;
}

std::size_t RequestQueue::take(core::TimeUs now_us, PendingResponse* out, std::size_t max) {
  std::size_t n = 0;
  while (n < max && pop(now_us, out[n])) ++n;
  return n;
}

bool RequestAnswerLimiter::Bucket::take(core::TimeUs now_us) {
  if (!started_) {
    started_ = true;
    last_us_ = now_us;
  } else if (now_us > last_us_) {
    // Clamped so that the product cannot overflow; 1000 s fill any bucket anyway.
    const std::uint64_t since_us = now_us - last_us_;
    const std::uint64_t dt_us = since_us < 1'000'000'000u ? since_us : 1'000'000'000u;
    const std::uint64_t room = cap_ - level_;
    const std::uint64_t add = dt_us * per_s_;  // tokens/s x us = micro-tokens
    level_ += add < room ? add : room;
    last_us_ = now_us;
  }  // a clock that steps back refills nothing
  if (level_ < kUnit) return false;
  level_ -= kUnit;
  return true;
}

AnswerDecision RequestAnswerLimiter::decide(bool destination_specific, core::TimeUs now_us) {
  if (answers_.take(now_us)) {
    counters_.answered.inc();
    return AnswerDecision::kAnswer;
  }
  // The busy bucket is consulted (and refilled) only for requests that may be NACKed.
  if (destination_specific && busy_.take(now_us)) {
    counters_.busy_nacked.inc();
    return AnswerDecision::kBusyNack;
  }
  counters_.dropped.inc();
  return AnswerDecision::kDrop;
}

}  // namespace fg::j1939
