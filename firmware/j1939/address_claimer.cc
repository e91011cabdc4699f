#include "j1939/address_claimer.h"

#include "j1939/id.h"
#include "j1939/name.h"
#include "j1939/request.h"

namespace fg::j1939 {
std::uint64_t AddressClaimer::name_of(const bus::CanFrame& f) {
  std::uint64_t v = 0;
  for (std::size_t i = 8; i-- > 0;) v = (v << 8) | f.data[i];
  return v;
}

namespace {

/// splitmix64: spreads every NAME bit over the seed, so ECUs that differ only in their
/// instance, function or manufacturer still get different claim delays.
std::uint64_t mix(std::uint64_t z) {
  z += 0x9E3779B97F4A7C15ull;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  z ^= z >> 31;
  return z != 0 ? z : 0x9E3779B97F4A7C15ull;  // xorshift must not start at 0
}

}  // namespace

AddressClaimer::AddressClaimer(std::uint64_t name, std::uint8_t preferred,
                               bool request_claims_when_settled)
    : name_(name),
      preferred_(preferred),
      address_(preferred),
      request_claims_(request_claims_when_settled),
      prng_(mix(name)) {}

core::TimeUs AddressClaimer::random_delay_us() {
  prng_ ^= prng_ << 13;
  prng_ ^= prng_ >> 7;
  prng_ ^= prng_ << 17;
  return (prng_ >> 56) * kRandomDelayStepUs;
}

bus::CanFrame AddressClaimer::claim_frame(std::uint64_t name, std::uint8_t source) {
  bus::CanFrame f;
  f.id = encode_id({6, kPgnAddressClaimed, source, kGlobalAddress});
  f.len = 8;
  for (std::size_t i = 0; i < 8; ++i) f.data[i] = static_cast<std::uint8_t>(name >> (8 * i));
  return f;
}

bus::CanFrame AddressClaimer::request_frame(std::uint32_t pgn, std::uint8_t source,
                                            std::uint8_t destination) {
  bus::CanFrame f;
  f.id = encode_id({6, kPgnRequest, source, destination});
  f.len = 3;
  f.data[0] = static_cast<std::uint8_t>(pgn & 0xFFu);
  f.data[1] = static_cast<std::uint8_t>((pgn >> 8) & 0xFFu);
  f.data[2] = static_cast<std::uint8_t>((pgn >> 16) & 0xFFu);
  return f;
}

std::uint64_t AddressClaimer::name_at(std::uint8_t address) const {
  const bool holding = state_ == State::kClaiming || state_ == State::kClaimed;
  const bool ours = address == address_ && holding;
  if (ours) return name_;
  return address < kNullAddress ? owners_[address] : 0;
}

std::uint8_t AddressClaimer::address_of(std::uint64_t name) const {
  if (name == 0) return kNullAddress;
  if (name == name_) {
    const bool holding = state_ == State::kClaiming || state_ == State::kClaimed;
    return holding ? address_ : kNullAddress;
  }
  for (std::size_t a = 0; a < kNullAddress; ++a) {
    if (owners_[a] == name) return static_cast<std::uint8_t>(a);
  }
  return kNullAddress;
}

void AddressClaimer::on_address_violation(core::TimeUs now_us) {
  if (state_ != State::kClaimed) return;  // not ours yet: the claim itself settles it
  counters_.address_violations.inc();
  violation_seen_ = true;
  last_violation_us_ = now_us;
  violation_claim_owed_ = true;
}

bool AddressClaimer::violation_recent(core::TimeUs now_us) const {
  if (!violation_seen_) return false;
  return now_us < last_violation_us_ || now_us - last_violation_us_ < kViolationRecentUs;
}

void AddressClaimer::forget_violation() {
  // The rate limit (violation_claim_us_) stays: found by fuzzing, a violation, a lost claim and
  // a new one settled 250 ms later allowed a second violation claim within the second.
  violation_seen_ = false;
  violation_claim_owed_ = false;
}

void AddressClaimer::start(core::TimeUs now_us) {
  address_ = preferred_;
  state_ = State::kWaitingToClaim;
  deadline_us_ = now_us + random_delay_us();
}

void AddressClaimer::send_claim(core::TimeUs now_us, bus::CanPort& tx) {
  state_ = State::kClaiming;
  claim_unsent_ = !tx.send(claim_frame(name_, address_));
  if (claim_unsent_) {
    counters_.send_retries.inc();
    return;
  }
  deadline_us_ = now_us + kClaimSettleUs;
  answer_owed_ = false;  // the claim itself answers whatever was owed
  answered_ = true;
  last_answer_us_ = now_us;
}

void AddressClaimer::answer(core::TimeUs now_us, bus::CanPort& tx) {
  if (answer_owed_) {
    counters_.answers_merged.inc();
    return;
  }
  answer_owed_ = true;
  send_owed_answer(now_us, tx);
}

void AddressClaimer::send_owed_answer(core::TimeUs now_us, bus::CanPort& tx) {
  if (!answer_owed_ || (answered_ && now_us < last_answer_us_ + kClaimAnswerGapUs)) return;
  if (!tx.send(claim_frame(name_, address_))) {
    counters_.send_retries.inc();
    return;
  }
  answer_owed_ = false;
  answered_ = true;
  last_answer_us_ = now_us;
}

void AddressClaimer::release(std::uint64_t name) {
  for (std::uint64_t& owner : owners_) {
    if (owner == name) owner = 0;
  }
}

void AddressClaimer::lose(core::TimeUs now_us, bus::CanPort& tx) {
  counters_.contentions_lost.inc();
  forget_violation();
  claim_request_owed_ = false;
  if (name_arbitrary_capable(name_)) {
    // Next address after the current one, wrapping inside the self-configurable range, that
    // nobody holds or whose holder we would beat (a higher NAME).
    const unsigned span = kArbitraryLast - kArbitraryFirst + 1u;
    const unsigned start = (address_ >= kArbitraryFirst && address_ <= kArbitraryLast)
                               ? static_cast<unsigned>(address_ - kArbitraryFirst) + 1u
                               : 0u;
    for (unsigned k = 0; k < span; ++k) {
      const auto candidate = static_cast<std::uint8_t>(kArbitraryFirst + (start + k) % span);
      const std::uint64_t owner = owners_[candidate];
      if (candidate != address_ && (owner == 0 || owner > name_)) {
        address_ = candidate;
        send_claim(now_us, tx);
        return;
      }
    }
  }
  address_ = kNullAddress;
  state_ = State::kCannotClaim;
  claim_unsent_ = false;
  answer_owed_ = false;
  cannot_claim_due_us_ = now_us + random_delay_us() + 1;  // +1: 0 means "none pending"
}

void AddressClaimer::on_frame(const bus::CanFrame& frame, core::TimeUs now_us, bus::CanPort& tx) {
  if (!frame.extended || state_ == State::kIdle) return;
  const Id id = decode_id(frame.id);
  if (id.pgn == kPgnAddressClaimed) {
    if (frame.len != 8) {
      counters_.malformed.inc();
      return;
    }
    if (id.source == kGlobalAddress) {  // no node claims the global address
      counters_.malformed.inc();
      return;
    }
    const std::uint64_t their_name = name_of(frame);
    if (their_name == name_) {  // our ports never hand us our own frames: this is a twin
      counters_.duplicate_name.inc();
      return;
    }
    release(their_name);
    if (id.source >= kNullAddress) return;  // cannot claim: it holds nothing now
    owners_[id.source] = their_name;
    const bool contending =
        id.source == address_ && (state_ == State::kClaiming || state_ == State::kClaimed);
    if (!contending) return;
    if (name_ < their_name) {  // lower NAME wins: re-assert our claim
      counters_.contentions_won.inc();
      answer(now_us, tx);
    } else {
      lose(now_us, tx);
    }
    return;
  }
  if (id.pgn == kPgnRequest) {
    // The same rules as the daemon's (3..8 bytes, no FD, source 0xFE only for 0xEE00); to us
    // (while we have an address) or to everyone.
    Request r;
    const RequestStatus st = decode_request(frame, address_, r);
    if (st == RequestStatus::kMalformed) {
      counters_.malformed.inc();
      return;
    }
    if (st != RequestStatus::kOk || r.pgn != kPgnAddressClaimed) return;
    counters_.requests_answered.inc();
    if (state_ == State::kCannotClaim) {
      // One pending answer at a time: a flood must not postpone it for ever.
      if (cannot_claim_due_us_ == 0) cannot_claim_due_us_ = now_us + random_delay_us() + 1;
    } else if (state_ == State::kClaiming || state_ == State::kClaimed) {
      answer(now_us, tx);
    }
  }
}

void AddressClaimer::poll(core::TimeUs now_us, bus::CanPort& tx) {
  switch (state_) {
    case State::kWaitingToClaim:
      if (now_us >= deadline_us_) send_claim(now_us, tx);
      break;
    case State::kClaiming:
      if (claim_unsent_) {
        send_claim(now_us, tx);
        break;
      }
      send_owed_answer(now_us, tx);
      if (now_us < deadline_us_) break;
      state_ = State::kClaimed;
      claim_request_owed_ = request_claims_;
      [[fallthrough]];  // the request goes out in the poll that settles
    case State::kClaimed:
      send_owed_answer(now_us, tx);  // an answer or re-assertion the gap or the port delayed
      if (violation_claim_owed_ &&
          (!violation_claim_sent_ || now_us >= violation_claim_us_ + kViolationClaimIntervalUs)) {
        if (tx.send(claim_frame(name_, address_))) {
          violation_claim_owed_ = false;
          violation_claim_sent_ = true;
          violation_claim_us_ = now_us;
          counters_.violation_claims.inc();
        } else {
          counters_.send_retries.inc();
        }
      }
      if (claim_request_owed_) {
        if (tx.send(request_frame(kPgnAddressClaimed, address_, kGlobalAddress))) {
          claim_request_owed_ = false;
          counters_.claim_requests_sent.inc();
          // J1939-81: the requester of a global request answers it too (our own frames do not
          // come back). AgIsoStack++ takes a node silent 755 ms after it as gone. Not an
          // answer to others: it does not hold back the next one (a contention's, at once).
          self_answer_owed_ = true;
        } else {
          counters_.send_retries.inc();
        }
      }
      if (self_answer_owed_ && tx.send(claim_frame(name_, address_))) self_answer_owed_ = false;
      break;
    case State::kCannotClaim:
      if (cannot_claim_due_us_ != 0 && now_us >= cannot_claim_due_us_) {
        if (tx.send(claim_frame(name_, kNullAddress))) cannot_claim_due_us_ = 0;
      }
      break;
    case State::kIdle: break;
  }
}

}  // namespace fg::j1939
